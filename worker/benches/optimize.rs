//! Speed of the `optimize` solver (issue 6). Prints ratios against baselines measured in this
//! process:
//! - cost evaluations per second of the parallel finite-difference gradient on an 80-parameter
//!   problem whose single evaluation costs about as much as a 4 s engine simulation (a toy load
//!   step at a 50 us step, a few ms), on 1 thread vs all threads;
//! - evaluations the projected-gradient baseline needs to reach the cost the quasi-Newton
//!   solver converges to (80-variable separable problem, and the toy load step at a coarse
//!   step so the run stays short).

use std::time::Instant;

use calib_worker::optimize::problem::{Parametrisation, TimeGrid, TransientProblem};
use calib_worker::optimize::solver::{
    SolverOptions, SolverResult, gradient, minimize, minimize_projected_gradient,
};
use calib_worker::optimize::testproblems::{Separable, ToyLoadStep};
use calib_worker::progress::{CancelFlag, Ctx, Silent};

fn toy(dt: f64) -> ToyLoadStep {
    ToyLoadStep {
        par: Parametrisation::new(TimeGrid::with_step([0.3, 2.3], 0.1), 4),
        dt,
    }
}

fn start(p: &ToyLoadStep) -> Vec<f64> {
    p.par.sample(&ToyLoadStep::reference)
}

/// Gradient evaluations per second on a pool of `threads`.
fn gradient_rate(p: &ToyLoadStep, threads: usize, reps: usize) -> f64 {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let x = start(p);
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    pool.install(|| {
        let t = Instant::now();
        for _ in 0..reps {
            std::hint::black_box(gradient(p, &x, &SolverOptions::default(), &ctx).unwrap());
        }
        reps as f64 * (p.n() + 1) as f64 / t.elapsed().as_secs_f64()
    })
}

/// Evaluations the baseline needed to reach `cost`, or None.
fn evaluations_to_reach(r: &SolverResult, cost: f64) -> Option<usize> {
    r.history
        .iter()
        .find(|h| h.cost <= cost)
        .map(|h| h.evaluations)
}

fn compare(name: &str, p: &dyn TransientProblem, x0: &[f64], baseline_iterations: usize) {
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    let t = Instant::now();
    let qn = minimize(
        p,
        x0,
        &SolverOptions {
            max_iterations: 1000,
            ..Default::default()
        },
        &ctx,
    )
    .unwrap();
    let t_qn = t.elapsed().as_secs_f64();
    let o = SolverOptions {
        max_iterations: baseline_iterations,
        ..Default::default()
    };
    let base = minimize_projected_gradient(p, x0, &o, &ctx).unwrap();
    println!(
        "{name}: quasi-Newton {} iterations, {} evaluations, cost {:.6e} -> {:.6e} ({:?}, {:.2} s)",
        qn.iterations, qn.evaluations, qn.start_cost, qn.cost, qn.termination, t_qn
    );
    // The cost both reach: the quasi-Newton optimum if the baseline gets there, else the
    // baseline's best, which the quasi-Newton history reaches earlier.
    match evaluations_to_reach(&base, qn.cost) {
        Some(e) => println!(
            "  projected gradient reaches it after {e} evaluations: {:.1}x the quasi-Newton's",
            e as f64 / qn.evaluations as f64
        ),
        None => {
            let qn_e = evaluations_to_reach(&qn, base.cost).unwrap_or(qn.evaluations);
            println!(
                "  projected gradient stops at {:.6e} after {} evaluations ({} iterations, {:?}); the quasi-Newton \
                 solver reaches that cost after {qn_e}: ratio > {:.1}x",
                base.cost,
                base.evaluations,
                base.iterations,
                base.termination,
                base.evaluations as f64 / qn_e as f64
            );
        }
    }
}

fn main() {
    let threads = rayon::current_num_threads();
    let heavy = toy(70e-6);
    let x = start(&heavy);
    let t = Instant::now();
    let c = heavy.cost(&x);
    println!(
        "toy load step, 80 parameters, dt 70 us: one evaluation {:.2} ms (cost {c:.4} g)",
        t.elapsed().as_secs_f64() * 1e3
    );
    let one = gradient_rate(&heavy, 1, 3);
    let all = gradient_rate(&heavy, threads, 3);
    println!(
        "FD gradient (81 evaluations): {one:.0} evaluations/s on 1 thread, {all:.0} on {threads}: {:.2}x",
        all / one
    );
    println!(
        "  => one forward-difference gradient of 80 parameters takes {:.2} s on {threads} threads",
        81.0 / all
    );
    // The same problem at a coarse step converges in about as many evaluations; at this
    // evaluation cost that is the wall time of case 1 with all four inputs at 100 ms.
    let light = toy(2e-3);
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    let r = minimize(&light, &start(&light), &SolverOptions::default(), &ctx).unwrap();
    println!(
        "  => converging (80 parameters, {} evaluations) at {:.1} ms each: about {:.0} s on {threads} threads",
        r.evaluations,
        1e3 / one,
        r.evaluations as f64 / all
    );

    compare(
        "separable, 80 variables",
        &Separable::new(80),
        &[0.0; 80],
        3000,
    );
    compare(
        "toy load step, 80 parameters, dt 2 ms",
        &light,
        &start(&light),
        300,
    );
}
