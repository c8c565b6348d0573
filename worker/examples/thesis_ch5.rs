//! Thesis chapter 5 on the virtual test bench (draft).

#[path = "../tests/support/chapter5.rs"]
mod chapter5;

use std::time::Instant;

use calib_worker::ivs::IvsParams;

fn main() {
    let t0 = Instant::now();
    let sets = chapter5::derived_sets(
        std::env::var("TB")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(1),
    );
    println!(
        "derived: {:?} rows in {:.1} s",
        sets.iter().map(|d| d.table.rows()).collect::<Vec<_>>(),
        t0.elapsed().as_secs_f64()
    );
    println!("candidates: {:?}", chapter5::gamma_candidates(&sets));
    let pop: usize = std::env::var("POP")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let gens: usize = std::env::var("GENS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    for target in ["gamma_nox", "gamma_pm"] {
        let t = Instant::now();
        let p = IvsParams {
            population: pop,
            generations: gens,
            restarts: 2,
            ..IvsParams::new(target)
        };
        let seed: u64 = std::env::var("SEED")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(1);
        let r = chapter5::ivs(target, &sets, p, seed);
        println!(
            "{target}: {:.1} s, {} networks",
            t.elapsed().as_secs_f64(),
            r.networks_trained
        );
        let size: usize = std::env::var("SIZE")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(2);
        let mut inputs: Vec<String> = r.always_in.clone();
        inputs.extend(r.front[size].entries[0].inputs.clone());
        let names: Vec<&str> = inputs.iter().map(|s| s.as_str()).collect();
        let mut sp = calib_worker::sr::SrParams::new(target, &names);
        sp.population = std::env::var("SPOP")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(200);
        sp.generations = std::env::var("SGENS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(30);
        let t = Instant::now();
        let s = chapter5::sr(sp, &sets, seed);
        println!(
            "sr {:?}: {:.1} s {}",
            names,
            t.elapsed().as_secs_f64(),
            s.formula.text
        );
        for d in &s.datasets {
            println!(
                "   {} {:?} train r2 {:.3} val r2 {:.3}",
                d.name,
                d.parameters,
                d.train.r2,
                d.validation.as_ref().unwrap().r2
            );
        }
        for f in r.front.iter().skip(1).take(3) {
            for e in &f.entries {
                println!(
                    "  {} {:?} J {:.4} mse {:.4}/{:.4} r2 {:.3}/{:.3}",
                    f.size,
                    e.inputs,
                    e.fitness,
                    e.datasets[0].score.validation_mse_units,
                    e.datasets[1].score.validation_mse_units,
                    e.datasets[0].score.r2,
                    e.datasets[1].score.r2
                );
            }
        }
    }
}

#[allow(dead_code)]
fn sr_explore() {}
