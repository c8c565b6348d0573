//! Speed of the combustion and emission ground truth (the aim: thousands of evaluations per
//! second). Prints ratios against baselines measured in this process:
//! - against the closed-form part alone (ignition delay + Wiebe burn points, no pressure trace and
//!   no spray), to show what the trace and the spray cost;
//! - as a real-time factor for a 100 Hz transient with one evaluation per sample and cylinder
//!   charge (the virtual bench's heaviest use).

use std::hint::black_box;
use std::time::Instant;

use calib_worker::combustion::{
    Charge, EngineGeometry, combustion, cylinder, emissions, ignition, spray, wiebe,
};

fn charges() -> Vec<Charge> {
    (0..64)
        .map(|i| {
            let f = i as f64 / 63.0;
            Charge {
                n_e: 1000.0 + 3000.0 * f,
                m_f_cyc: (5.0 + 50.0 * (1.0 - f)) * 1e-6,
                p_ivc: (1.0 + 1.5 * f) * 1e5,
                temp_ivc: 300.0 + 40.0 * f,
                m_e: (0.5 + 0.6 * f) * 1e-3,
                x_bg: 0.3 * (1.0 - f),
                p_f: (300.0 + 1500.0 * f) * 1e5,
                u_soi: -3.0 + 13.0 * f,
            }
        })
        .collect()
}

fn time_per_call(reps: usize, cs: &[Charge], mut f: impl FnMut(&Charge) -> f64) -> f64 {
    let start = Instant::now();
    let mut acc = 0.0;
    for _ in 0..reps {
        for c in cs {
            acc += f(black_box(c));
        }
    }
    black_box(acc);
    start.elapsed().as_secs_f64() / (reps * cs.len()) as f64
}

fn main() {
    let geo = EngineGeometry::light_duty();
    let cs = charges();
    let full = time_per_call(300, &cs, |c| {
        let k = combustion(c, &geo);
        k.p_max + emissions(c, &k, 1.5).fsn
    });
    let closed_form = time_per_call(300, &cs, |c| {
        let tau = ignition::hardenberg_hase_deg(geo.mean_piston_speed(c.n_e), 900.0, 60e5, 52.0);
        let w = wiebe::DoubleWiebe::new(c.u_soi + tau, 50.0, wiebe::premixed_fraction(tau));
        w.angle_at(0.5) + w.angle_at(0.9)
    });
    let burn = wiebe::DoubleWiebe::new(-1.0, 55.0, 0.09);
    let trace = time_per_call(300, &cs, |c| {
        cylinder::PressureTrace::run(&geo, c.p_ivc, &burn, 1.2e3).p_max
    });
    let spray = time_per_call(300, &cs, |c| {
        spray::Spray::at(&geo, 860.0, 25.0, c.p_f, 0.2).lambda_lift_off
    });
    let per_second = 1.0 / full;
    let real_time_100hz = per_second / 100.0;
    println!(
        "combustion+emissions: {:.0} evaluations/s ({:.1} us each)",
        per_second,
        full * 1e6
    );
    println!(
        "ratio full / closed-form part (delay + 2 burn points): {:.1}",
        full / closed_form
    );
    println!(
        "share of the pressure trace: {:.2}, of the spray: {:.2}",
        trace / full,
        spray / full
    );
    println!(
        "real-time factor for a 100 Hz series (one evaluation per sample): {real_time_100hz:.0}"
    );
}
