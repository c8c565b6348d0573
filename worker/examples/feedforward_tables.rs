//! Regenerates the feed-forward tables of the baseline ECU (`EcuParams::vtg`, `EcuParams::egr`
//! in `mvem/params.rs`): at every (speed, load) point of a table's grid the engine is run under
//! the ECU with the fuel held at that load (m_f = load * full-load fuel, Fuel::Flow) for 12 s of
//! simulated time with quasi-static walls (as `Ecu::settle`), and the PI controllers' steady
//! outputs are what the table should hold. Prints the Rust literals of both tables of both
//! built-in engines, and the largest difference from the tables in the code.
//!
//! ```sh
//! cargo run -p calib-worker --example feedforward_tables
//! ```

use calib_worker::mvem::ecu::Ecu;
use calib_worker::mvem::maps::Map2;
use calib_worker::mvem::{Engine, EngineParams, Fuel, Sample, Settings};

/// The steady (VTG, EGR) commands of the ECU at speed `n` [rpm] and load fraction `load` [-]:
/// with the PI errors settled, the commands a feed-forward table should give by itself (the
/// VTG PI runs on 1 - u_vtg, `Ecu::command`, so both tables hold positions).
fn steady_commands(p: &EngineParams, n: f64, load: f64) -> (f64, f64) {
    let settings = Settings::default();
    let h = settings.step;
    let m_f_cyc = load * p.ecu.full_load.eval(n);
    let flow = m_f_cyc * p.cylinder.cylinders as f64 * n / 120.0;
    let mut ecu = Ecu {
        m_f_cyc,
        ..Ecu::default()
    };
    let start = Sample {
        m_ei: 1.0,
        ..Sample::default()
    };
    let mut cmd = ecu.command(p, &start, n, 0.0, 0.0, h);
    cmd.fuel = Fuel::Flow(flow);
    let mut engine = Engine::new(p.clone(), settings, &cmd);
    engine.quasi_static_walls = true;
    let mut s = engine.step(&cmd);
    for _ in 0..(12.0 / h).round() as usize {
        cmd = ecu.command(p, &s, n, 0.0, 0.0, h);
        cmd.fuel = Fuel::Flow(flow);
        s = engine.step(&cmd);
        ecu.observe(p, &s);
    }
    (cmd.u_vtg, cmd.u_egr)
}

/// Rounded as the literals are (three decimals).
fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

fn print_table(label: &str, values: &[Vec<f64>]) {
    println!("    {label}: values: vec![");
    for row in values {
        let cells: Vec<String> = row.iter().map(|v| format!("{v:?}")).collect();
        println!("        vec![{}],", cells.join(", "));
    }
    println!("    ],");
}

fn max_difference(a: &[Vec<f64>], b: &Map2) -> f64 {
    a.iter()
        .flatten()
        .zip(b.values.iter().flatten())
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn main() {
    for name in EngineParams::BUILTIN {
        let p = EngineParams::builtin(name).expect("a built-in engine");
        let grid = &p.ecu.vtg;
        assert_eq!(
            (&grid.speeds, &grid.loads),
            (&p.ecu.egr.speeds, &p.ecu.egr.loads)
        );
        let mut vtg = Vec::new();
        let mut egr = Vec::new();
        for &n in &grid.speeds {
            let (v, e): (Vec<f64>, Vec<f64>) = grid
                .loads
                .iter()
                .map(|&l| {
                    let (v, e) = steady_commands(&p, n, l);
                    (round3(v), round3(e))
                })
                .unzip();
            vtg.push(v);
            egr.push(e);
        }
        println!("{name}:");
        print_table("vtg", &vtg);
        print_table("egr", &egr);
        println!(
            "  largest difference from the code's tables: vtg {:.3}, egr {:.3}",
            max_difference(&vtg, &p.ecu.vtg),
            max_difference(&egr, &p.ecu.egr)
        );
    }
}
