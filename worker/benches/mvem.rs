//! Speed of the mean-value engine model: a 4 s load step 20 -> 80 % at 2250 rpm of the light-duty
//! engine under the series ECU, as a multiple of real time on one core, for the production
//! integrator and for the reference (fixed-step RK4 at 0.25 ms) measured in the same run.

use std::time::Instant;

use calib_worker::mvem::ecu::Ecu;
use calib_worker::mvem::{EngineParams, Method, Sample, Settings};

fn load_step(settings: Settings, reps: usize) -> (f64, Sample) {
    let p = EngineParams::light_duty();
    let (engine0, ecu0, s0) = Ecu::steady(&p, settings, 2250.0, 88.0);
    let h = settings.step;
    let mut best = f64::INFINITY;
    let mut last = s0;
    for _ in 0..reps {
        let (mut engine, mut ecu, mut s) = (engine0.clone(), ecu0, s0);
        let start = Instant::now();
        for k in 0..(4.0 / h).round() as usize {
            let torque = if (k as f64) * h < 0.5 { 88.0 } else { 352.0 };
            let cmd = ecu.command(&engine.p, &s, 2250.0, 0.0, torque, h);
            s = engine.step(&cmd);
            ecu.observe(&engine.p, &s);
        }
        best = best.min(start.elapsed().as_secs_f64());
        last = s;
    }
    (4.0 / best, last)
}

fn main() {
    let fast = Settings::default();
    let reference = Settings {
        step: 2.5e-4,
        method: Method::Rk4,
        ..Settings::default()
    };
    let (rt_fast, end_fast) = load_step(fast, 15);
    let (rt_ref, end_ref) = load_step(reference, 3);
    println!("mvem load step 20->80 % at 2250 rpm, 4 s simulated, best of the repetitions:");
    println!(
        "  linearly implicit Euler h = {} ms: {:.0}x real time",
        fast.step * 1e3,
        rt_fast
    );
    println!(
        "  reference RK4 h = 0.25 ms:          {:.0}x real time",
        rt_ref
    );
    println!("  speed-up over the reference: {:.1}x", rt_fast / rt_ref);
    println!(
        "  end state difference: p_2 {:.3} %, w_tc {:.3} %, torque {:.3} %",
        100.0 * (end_fast.p_2 / end_ref.p_2 - 1.0),
        100.0 * (end_fast.w_tc / end_ref.w_tc - 1.0),
        100.0 * (end_fast.torque / end_ref.torque - 1.0)
    );
}
