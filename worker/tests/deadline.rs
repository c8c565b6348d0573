//! The service's wall-clock limit: a `Ctx` deadline stops `ivs` and `optimize` early with their
//! best result so far (`sr`'s is tested in `tests/sr.rs`).

mod support {
    pub mod planted;
}

use std::time::{Duration, Instant};

use calib_worker::ivs::{Ivs, IvsParams};
use calib_worker::method::Method;
use calib_worker::optimize::Optimize;
use calib_worker::optimize::params::OptimizeParams;
use calib_worker::optimize::solver::Termination;
use calib_worker::progress::{CancelFlag, Ctx, Silent};
use support::planted::planted_input;

fn soon(ms: u64) -> Ctx<'static> {
    Ctx::new(&Silent, CancelFlag::new()).with_deadline(Instant::now() + Duration::from_millis(ms))
}

#[test]
fn ivs_keeps_the_generations_done_by_the_deadline() {
    let p = IvsParams {
        population: 60,
        generations: 100_000,
        restarts: 1,
        ..IvsParams::new("y")
    };
    let start = Instant::now();
    let r = Ivs::run(&p, &[planted_input("d", 200, 1)], 1, &soon(500))
        .unwrap()
        .result;
    assert!(
        !r.history.is_empty() && r.history.len() < 100_000,
        "{}",
        r.history.len()
    );
    assert!(!r.best.inputs.is_empty());
    assert!(start.elapsed() < Duration::from_secs(60));
}

#[test]
fn optimize_stops_on_its_current_grid_with_the_best_point() {
    let p: OptimizeParams = OptimizeParams {
        inputs: Some(vec!["u_vtg".into(), "u_egr".into()]),
        max_iterations: 1_000,
        ..OptimizeParams::default()
    };
    let start = Instant::now();
    let r = Optimize::run(&p, &[], 1, &soon(300)).unwrap().result;
    let last = r.stages.last().unwrap();
    assert_eq!(last.result.termination, Termination::TimeLimit);
    assert!(r.optimized_cost <= r.stages[0].result.start_cost);
    assert!(start.elapsed() < Duration::from_secs(60));
}
