//! The solver's guarantees and its convergence on problems with known optima.

use std::sync::atomic::{AtomicUsize, Ordering};

use crate::optimize::problem::TransientProblem;
use crate::optimize::solver::*;
use crate::optimize::testproblems::{PlantedBox, Rosenbrock, Separable};
use crate::progress::{CancelFlag, Ctx, Recorder, Silent};

fn solve(p: &dyn TransientProblem, x0: &[f64], o: &SolverOptions) -> SolverResult {
    minimize(p, x0, o, &Ctx::new(&Silent, CancelFlag::new())).unwrap()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max)
}

/// Wraps a problem and panics if it is ever evaluated outside its bounds.
struct Fenced<'a>(&'a dyn TransientProblem);
impl TransientProblem for Fenced<'_> {
    fn n(&self) -> usize {
        self.0.n()
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        self.0.bounds()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        let (lb, ub) = self.0.bounds();
        for i in 0..x.len() {
            assert!(
                x[i] >= lb[i] && x[i] <= ub[i],
                "evaluated outside the bounds: x[{i}] = {}",
                x[i]
            );
        }
        self.0.cost(x)
    }
}

#[test]
fn unbounded_rosenbrock_reaches_all_ones() {
    let p = Rosenbrock::unbounded(2);
    let r = solve(
        &p,
        &[-1.2, 1.0],
        &SolverOptions {
            gradient_tolerance: 1e-7,
            ..Default::default()
        },
    );
    assert!(
        max_abs_diff(&r.x, &[1.0, 1.0]) < 1e-4,
        "{:?} after {} its, {:?}",
        r.x,
        r.iterations,
        r.termination
    );
    assert!(r.cost < 1e-8);
    assert!(r.iterations < 80, "{} iterations", r.iterations);
    let p = Rosenbrock::unbounded(10);
    let r = solve(
        &p,
        &[-1.0; 10],
        &SolverOptions {
            max_iterations: 500,
            ..Default::default()
        },
    );
    assert!(
        max_abs_diff(&r.x, &[1.0; 10]) < 1e-3,
        "{:?} {:?}",
        r.x,
        r.termination
    );
}

#[test]
fn bounded_rosenbrock_stops_on_the_bound() {
    // With x <= 0.5 the minimiser is x = 0.5, y = x^2 = 0.25, cost (1 - 0.5)^2 = 0.25.
    let p = Rosenbrock {
        lb: vec![-2.0, -2.0],
        ub: vec![0.5, 2.0],
    };
    let r = solve(&Fenced(&p), &[-1.2, 1.0], &SolverOptions::default());
    assert_eq!(r.x[0], 0.5);
    assert!((r.x[1] - 0.25).abs() < 1e-5, "{:?}", r.x);
    assert!((r.cost - 0.25).abs() < 1e-9);
    assert!(
        matches!(
            r.termination,
            Termination::ProjectedGradient | Termination::SmallProgress
        ),
        "{:?}",
        r.termination
    );
}

#[test]
fn bound_active_quadratic_hits_its_planted_solution() {
    let active = [0, -1, 0, 0, 1, 0, 0, 0, 0, 0];
    let p = PlantedBox::new(&active, 0.0);
    let r = solve(&Fenced(&p), &[0.5; 10], &SolverOptions::default());
    assert!(
        max_abs_diff(&r.x, &p.x_star) < 1e-5,
        "{:?} vs {:?}",
        r.x,
        p.x_star
    );
    assert_eq!(r.x[1], 0.0);
    assert_eq!(r.x[4], 1.0);
    assert_eq!(r.termination, Termination::ProjectedGradient);
    // A quasi-Newton method on a 10-d quadratic: a few tens of iterations at most.
    assert!(r.iterations <= 30, "{} iterations", r.iterations);
}

#[test]
fn optimum_on_many_bounds_is_found_exactly() {
    let active = [1, -1, -1, 0, 1, 1, -1, 0, 1, -1, 0, -1];
    let p = PlantedBox::new(&active, 5.0);
    let r = solve(&Fenced(&p), &[0.5; 12], &SolverOptions::default());
    for (i, &a) in active.iter().enumerate() {
        if a != 0 {
            assert_eq!(r.x[i], p.x_star[i], "variable {i} should sit on its bound");
        }
    }
    assert!(
        max_abs_diff(&r.x, &p.x_star) < 1e-4,
        "{:?} vs {:?}",
        r.x,
        p.x_star
    );
}

#[test]
fn eighty_variable_separable_problem_converges() {
    let p = Separable::new(80);
    let o = SolverOptions {
        max_iterations: 1000,
        progress_tolerance: 1e-14,
        ..Default::default()
    };
    let r = solve(&Fenced(&p), &vec![0.0; 80], &o);
    let best = p.cost(&p.solution());
    assert!(
        r.cost - best < 1e-9 * best,
        "{} vs {best}, {:?}",
        r.cost,
        r.termination
    );
    assert!(
        max_abs_diff(&r.x, &p.solution()) < 1e-2,
        "{:?}",
        r.termination
    );
    let at_bounds = p.solution().iter().filter(|v| v.abs() == 1.0).count();
    assert!(at_bounds >= 30);
    assert_eq!(r.x.iter().filter(|v| v.abs() == 1.0).count(), at_bounds);
    // Far fewer evaluations than the projected-gradient baseline needs for the same cost.
    let o = SolverOptions {
        max_iterations: 2000,
        ..Default::default()
    };
    let base = minimize_projected_gradient(
        &p,
        &vec![0.0; 80],
        &o,
        &Ctx::new(&Silent, CancelFlag::new()),
    )
    .unwrap();
    let reached = base
        .history
        .iter()
        .find(|h| h.cost <= r.cost)
        .map(|h| h.evaluations);
    assert!(
        reached.is_none_or(|e| e > 2 * r.evaluations),
        "baseline {reached:?} vs {}",
        r.evaluations
    );
}

#[test]
fn never_worse_than_the_start_and_never_outside_the_bounds() {
    // A start at the unconstrained optimum of a problem (all ones for Rosenbrock), starts on
    // the bounds, starts outside the bounds (projected) and a single iteration.
    let p = Rosenbrock {
        lb: vec![-1.5; 6],
        ub: vec![1.0; 6],
    };
    let starts: [Vec<f64>; 4] = [
        vec![1.0; 6],
        vec![-1.5; 6],
        vec![3.0, -4.0, 0.2, 0.9, -1.5, 1.0],
        vec![0.3; 6],
    ];
    for x0 in &starts {
        for max_iterations in [1, 3, 200] {
            let o = SolverOptions {
                max_iterations,
                ..Default::default()
            };
            for r in [
                solve(&Fenced(&p), x0, &o),
                minimize_projected_gradient(
                    &Fenced(&p),
                    x0,
                    &o,
                    &Ctx::new(&Silent, CancelFlag::new()),
                )
                .unwrap(),
            ] {
                let projected: Vec<f64> = x0.iter().map(|v| v.clamp(-1.5, 1.0)).collect();
                assert!(r.cost <= p.cost(&projected), "{x0:?}");
                assert_eq!(r.start_cost, p.cost(&projected));
                assert!(r.x.iter().all(|v| (-1.5..=1.0).contains(v)));
                assert_eq!(r.cost, p.cost(&r.x));
                assert!(r.history.windows(2).all(|w| w[1].cost <= w[0].cost));
                assert!(r.iterations <= max_iterations);
            }
        }
    }
}

#[test]
fn same_bits_with_one_and_two_threads() {
    let p = PlantedBox::new(&[0, 1, 0, -1, 0, 0, 1, 0], 2.0);
    let run = |threads: usize, differences| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let o = SolverOptions {
            differences,
            ..Default::default()
        };
        pool.install(|| solve(&p, &[0.3; 8], &o))
    };
    for d in [Differences::Forward, Differences::Central] {
        let (a, b) = (run(1, d), run(2, d));
        assert_eq!(a, b);
        assert!(a.iterations > 2);
    }
}

#[test]
fn stops_for_each_reason() {
    let p = Rosenbrock::unbounded(2);
    let r = solve(
        &p,
        &[-1.2, 1.0],
        &SolverOptions {
            max_iterations: 3,
            ..Default::default()
        },
    );
    assert_eq!(
        (r.termination, r.iterations),
        (Termination::MaxIterations, 3)
    );
    let r = solve(
        &p,
        &[-1.2, 1.0],
        &SolverOptions {
            progress_tolerance: 0.5,
            ..Default::default()
        },
    );
    assert_eq!(r.termination, Termination::SmallProgress);
    assert!(r.iterations < 20);
    let r = solve(&Linear, &[0.0, 1.0], &SolverOptions::default());
    assert_eq!(
        (r.termination, r.iterations, r.evaluations),
        (Termination::ProjectedGradient, 0, 3)
    );
    let r = solve(&Linear, &[0.5, 0.5], &SolverOptions::default());
    assert_eq!(
        (r.termination, r.x.as_slice()),
        (Termination::ProjectedGradient, [0.0, 1.0].as_slice())
    );
    let r = solve(&p, &[f64::NAN, 0.0], &SolverOptions::default());
    assert_eq!(r.termination, Termination::NonFiniteStart);
}

/// x0 - x1 on [0, 1]^2: minimum at the corner (0, 1), where the projected gradient is zero.
struct Linear;
impl TransientProblem for Linear {
    fn n(&self) -> usize {
        2
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![0.0; 2], vec![1.0; 2])
    }
    fn cost(&self, x: &[f64]) -> f64 {
        x[0] - x[1]
    }
}

/// Raises the cancel flag at its k-th evaluation, as a job's cancel request would mid-gradient.
struct CancelsAt {
    inner: Separable,
    flag: CancelFlag,
    at: usize,
    calls: AtomicUsize,
}
impl TransientProblem for CancelsAt {
    fn n(&self) -> usize {
        self.inner.n()
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        self.inner.bounds()
    }
    fn cost(&self, x: &[f64]) -> f64 {
        if self.calls.fetch_add(1, Ordering::SeqCst) + 1 == self.at {
            self.flag.cancel();
        }
        self.inner.cost(x)
    }
}

#[test]
fn cancel_stops_within_one_gradient() {
    let flag = CancelFlag::new();
    let p = CancelsAt {
        inner: Separable::new(40),
        flag: flag.clone(),
        at: 100,
        calls: AtomicUsize::new(0),
    };
    let ctx = Ctx::new(&Silent, flag);
    assert!(minimize(&p, &[0.0; 40], &SolverOptions::default(), &ctx).is_err());
    // Once cancelled, the remaining perturbed evaluations of that gradient are skipped.
    assert!(
        p.calls.load(Ordering::SeqCst) < 100 + 4,
        "{} calls",
        p.calls.load(Ordering::SeqCst)
    );
}

#[test]
fn reports_every_metric_and_keeps_the_history() {
    let rec = Recorder::default();
    let p = Separable::new(10);
    let r = minimize(
        &p,
        &[0.0; 10],
        &SolverOptions::default(),
        &Ctx::new(&rec, CancelFlag::new()),
    )
    .unwrap();
    let reports = rec.0.lock().unwrap();
    assert!(!reports.is_empty());
    for key in ["cost", "iteration", "evaluations", "projected_gradient"] {
        assert!(reports[0].metrics.contains_key(key), "missing {key}");
    }
    assert_eq!(reports[0].metrics["iteration"], 1.0);
    assert_eq!(r.history.len(), r.iterations + 1);
    assert_eq!(r.history.last().unwrap().evaluations, r.evaluations);
    assert_eq!(r.history[0].cost, r.start_cost);
    // Forward differences: n evaluations per gradient, plus at least one per line search.
    assert!(r.evaluations >= 1 + 10 * (r.iterations + 1) + r.iterations);
}

#[test]
fn forward_and_central_gradients_match_the_analytic_one() {
    let p = PlantedBox::new(&[0, 1, -1, 0, 0], 1.0);
    let x = [0.3, 0.999_999_99, 0.0, 0.7, 0.5];
    let n = 5;
    let h = 1e-7;
    // Analytic gradient: A (x - c) + 4 k (x - x*)^3.
    let r = nalgebra::DVector::from_iterator(n, (0..n).map(|i| x[i] - p.c[i]));
    let ar = &p.a * r;
    let exact: Vec<f64> = (0..n)
        .map(|i| ar[i] + 4.0 * (x[i] - p.x_star[i]).powi(3))
        .collect();
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    let fwd = gradient(&p, &x, &SolverOptions::default(), &ctx).unwrap();
    let cen = gradient(
        &p,
        &x,
        &SolverOptions {
            differences: Differences::Central,
            ..Default::default()
        },
        &ctx,
    )
    .unwrap();
    let scale = exact.iter().fold(1.0_f64, |m, v| m.max(v.abs()));
    assert!(
        max_abs_diff(&fwd, &exact) < 1e3 * h * scale,
        "{fwd:?} vs {exact:?}"
    );
    // Central on the interior variables; one-sided (forward accuracy) at the bounds.
    for i in [0, 3, 4] {
        assert!(
            (cen[i] - exact[i]).abs() < 1e-7 * scale,
            "{i}: {} vs {}",
            cen[i],
            exact[i]
        );
    }
    assert!(max_abs_diff(&cen, &exact) < 1e3 * h * scale);
}

#[test]
fn forward_gradient_agrees_with_central_reference_on_a_toy_load_step() {
    use crate::optimize::problem::{Parametrisation, TimeGrid};
    use crate::optimize::testproblems::ToyLoadStep;
    let p = ToyLoadStep {
        par: Parametrisation::new(TimeGrid::with_step([0.3, 2.3], 0.1), 4),
        dt: 2e-3,
    };
    let x = p.par.sample(&ToyLoadStep::reference);
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    let fwd = gradient(&p, &x, &SolverOptions::default(), &ctx).unwrap();
    let central = SolverOptions {
        differences: Differences::Central,
        fd_step: Some(1e-4),
        ..Default::default()
    };
    let reference = gradient(&p, &x, &central, &ctx).unwrap();
    // Compare in scaled units (gradient times variable range), as the solver sees them.
    let ranges: Vec<f64> = ToyLoadStep::BOUNDS
        .iter()
        .flat_map(|(l, u)| [u - l; 20])
        .collect();
    let scaled = |g: &[f64]| {
        g.iter()
            .zip(&ranges)
            .map(|(g, r)| g * r)
            .collect::<Vec<f64>>()
    };
    let (a, b) = (scaled(&fwd), scaled(&reference));
    let norm = b.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    assert!(norm > 1e-3, "the reference trajectory is not stationary");
    assert!(
        max_abs_diff(&a, &b) < 1e-4 * norm,
        "{} vs {norm}",
        max_abs_diff(&a, &b)
    );
}

#[test]
fn coarse_to_fine_on_a_four_input_toy_load_step() {
    use crate::optimize::problem::{TimeGrid, default_refinement, refine};
    use crate::optimize::testproblems::ToyLoadStep;
    let grids = default_refinement(TimeGrid::with_step([0.3, 2.3], 0.1));
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    let make = |par: &crate::optimize::problem::Parametrisation| ToyLoadStep {
        par: *par,
        dt: 2e-3,
    };
    let r = refine(
        &grids,
        4,
        &ToyLoadStep::reference,
        make,
        &SolverOptions::default(),
        &ctx,
    )
    .unwrap();
    assert_eq!(r.q.len(), 80);
    let costs: Vec<f64> = r.stages.iter().map(|s| s.result.cost).collect();
    assert!(costs.windows(2).all(|w| w[1] <= w[0]), "{costs:?}");
    // Each finer grid starts where the coarser one ended (nested grids: same trajectory).
    for w in r.stages.windows(2) {
        assert!((w[1].result.start_cost - w[0].result.cost).abs() <= 1e-12 * w[0].result.cost);
    }
    // The optimum beats the reference by a wide margin and lies inside the bounds.
    let start = r.stages[0].result.start_cost;
    assert!(r.cost < 0.7 * start, "{} vs {start}", r.cost);
    let (lb, ub) = make(&r.parametrisation).bounds();
    assert!(
        r.q.iter()
            .zip(lb.iter().zip(&ub))
            .all(|(q, (l, u))| q >= l && q <= u)
    );
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(32))]
    #[test]
    fn random_starts_never_end_worse_or_outside(
        x0 in proptest::collection::vec(-3.0f64..3.0, 4),
        max_iterations in 1usize..40,
    ) {
        let p = Rosenbrock { lb: vec![-1.5, -0.5, -1.0, 0.2], ub: vec![0.8, 1.5, 2.0, 0.9] };
        let r = solve(&Fenced(&p), &x0, &SolverOptions { max_iterations, ..Default::default() });
        let projected: Vec<f64> = x0.iter().enumerate().map(|(i, v)| v.clamp(p.lb[i], p.ub[i])).collect();
        proptest::prop_assert!(r.cost <= p.cost(&projected));
        proptest::prop_assert!(r.x.iter().enumerate().all(|(i, v)| *v >= p.lb[i] && *v <= p.ub[i]));
    }
}

#[test]
fn grids_before_the_finest_stop_at_the_coarse_tolerance() {
    // The toy load step on two grids: the coarse grid stops at the first iterate whose
    // projected gradient is below coarse_gradient_tolerance, the finest converges to
    // gradient_tolerance; with the coarse tolerance at 0 the coarse grid converges as far as the
    // finest (the rule before it), which takes more iterations there.
    use crate::optimize::problem::{TimeGrid, refine};
    use crate::optimize::testproblems::ToyLoadStep;
    let grids = [
        TimeGrid::with_step([0.3, 2.3], 0.4),
        TimeGrid::with_step([0.3, 2.3], 0.2),
    ];
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    let make = |par: &crate::optimize::problem::Parametrisation| ToyLoadStep {
        par: *par,
        dt: 2e-3,
    };
    let run = |coarse: f64| {
        let options = SolverOptions {
            coarse_gradient_tolerance: coarse,
            ..SolverOptions::default()
        };
        refine(&grids, 4, &ToyLoadStep::reference, make, &options, &ctx).unwrap()
    };
    let options = SolverOptions::default();
    assert_eq!(options.coarse_gradient_tolerance, 1e-3);
    let r = run(options.coarse_gradient_tolerance);
    let pg = |s: &crate::optimize::problem::RefinementStage| {
        s.result
            .history
            .iter()
            .map(|h| h.projected_gradient)
            .collect::<Vec<f64>>()
    };
    let first = pg(&r.stages[0]);
    assert_eq!(
        r.stages[0].result.termination,
        Termination::ProjectedGradient
    );
    assert!(*first.last().unwrap() <= 1e-3, "{first:?}");
    assert!(
        first[..first.len() - 1].iter().all(|&g| g > 1e-3),
        "stops at the first iterate below the coarse tolerance: {first:?}"
    );
    let last = r.stages[1].result.termination;
    assert!(
        last != Termination::ProjectedGradient || *pg(&r.stages[1]).last().unwrap() <= 1e-5,
        "the finest grid converges to the final tolerance"
    );
    let full = run(0.0);
    let first_full = pg(&full.stages[0]);
    assert!(
        full.stages[0].result.termination != Termination::ProjectedGradient
            || *first_full.last().unwrap() <= options.gradient_tolerance
    );
    assert!(full.stages[0].result.iterations > r.stages[0].result.iterations);
}
