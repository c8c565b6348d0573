//! The optimisation problem the job implements with the engine model, the piecewise-constant
//! input parametrisation (7.57) inside an optimisation window, and coarse-to-fine grid
//! refinement (7.3.3).

use serde::{Deserialize, Serialize};

pub use super::nlp::TransientProblem;
use super::solver::{SolverOptions, SolverResult, minimize};
use crate::progress::{Cancelled, Ctx, Observer, Progress};

/// A uniform grid of `segments` intervals on the window [t0, t1] [s].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TimeGrid {
    pub t0: f64,
    pub t1: f64,
    pub segments: usize,
}

impl TimeGrid {
    /// The grid with the step closest to `step` [s] that divides the window (at least one
    /// segment).
    pub fn with_step(window: [f64; 2], step: f64) -> Self {
        let segments = ((window[1] - window[0]) / step).round().max(1.0) as usize;
        Self::with_segments(window, segments)
    }

    pub fn with_segments(window: [f64; 2], segments: usize) -> Self {
        assert!(
            window[1] > window[0] && segments > 0,
            "empty window or grid"
        );
        TimeGrid {
            t0: window[0],
            t1: window[1],
            segments,
        }
    }

    /// Segment length [s].
    pub fn step(&self) -> f64 {
        (self.t1 - self.t0) / self.segments as f64
    }

    /// The segment holding t, `None` outside [t0, t1) (t1 itself belongs to the last segment).
    pub fn segment_at(&self, t: f64) -> Option<usize> {
        if !(t >= self.t0 && t <= self.t1) {
            return None;
        }
        Some((((t - self.t0) / self.step()).floor() as usize).min(self.segments - 1))
    }

    /// Centre of segment k [s].
    pub fn midpoint(&self, k: usize) -> f64 {
        self.t0 + (k as f64 + 0.5) * self.step()
    }
}

/// Piecewise-constant ("stepwise", 7.3.3) parametrisation (7.57) of `channels` inputs on a time
/// grid: inside the window input c is q[c * segments + k] on segment k; outside it the input
/// follows its reference trajectory (the baseline ECU's), as do the inputs not optimised.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Parametrisation {
    pub grid: TimeGrid,
    pub channels: usize,
}

impl Parametrisation {
    pub fn new(grid: TimeGrid, channels: usize) -> Self {
        Parametrisation { grid, channels }
    }

    /// Number of parameters, channels x segments.
    pub fn n(&self) -> usize {
        self.channels * self.grid.segments
    }

    /// Index of channel c, segment k in q.
    pub fn index(&self, channel: usize, segment: usize) -> usize {
        channel * self.grid.segments + segment
    }

    /// Input `channel` at time t: the parameter of its segment inside the window, otherwise
    /// `reference` (the reference trajectory's value at t).
    pub fn input(&self, q: &[f64], channel: usize, t: f64, reference: f64) -> f64 {
        match self.grid.segment_at(t) {
            Some(k) => q[self.index(channel, k)],
            None => reference,
        }
    }

    /// Parameters sampling `reference(channel, t)` at the segment midpoints (how [`Self::resample`]
    /// carries an optimum to a finer grid).
    pub fn sample(&self, reference: &dyn Fn(usize, f64) -> f64) -> Vec<f64> {
        let mut q = vec![0.0; self.n()];
        for c in 0..self.channels {
            for k in 0..self.grid.segments {
                q[self.index(c, k)] = reference(c, self.grid.midpoint(k));
            }
        }
        q
    }

    /// Parameters holding the mean of `reference(channel, t)` over each segment (midpoint rule
    /// on `points` sub-intervals per segment): the start of the coarsest grid, the piecewise
    /// constant trajectory closest to the reference in the mean-square sense (on a coarse grid
    /// the value at a midpoint can be far from what the reference does over the segment).
    pub fn segment_means(&self, reference: &dyn Fn(usize, f64) -> f64, points: usize) -> Vec<f64> {
        let mut q = vec![0.0; self.n()];
        let h = self.grid.step() / points as f64;
        for c in 0..self.channels {
            for k in 0..self.grid.segments {
                let a = self.grid.t0 + k as f64 * self.grid.step();
                let sum: f64 = (0..points)
                    .map(|j| reference(c, a + (j as f64 + 0.5) * h))
                    .sum();
                q[self.index(c, k)] = sum / points as f64;
            }
        }
        q
    }

    /// q of this parametrisation expressed on `finer` (same window and channels): each fine
    /// segment takes the value at its midpoint. When the fine grid nests in this one (e.g.
    /// 0.4 -> 0.2 -> 0.1 s) the input trajectory, hence the cost, is unchanged.
    pub fn resample(&self, q: &[f64], finer: &Parametrisation) -> Vec<f64> {
        assert_eq!(
            self.channels, finer.channels,
            "resampling across different input sets"
        );
        finer.sample(&|c, t| self.input(q, c, t, f64::NAN))
    }

    /// Bounds of q from per-channel bounds (lower, upper).
    pub fn bounds(&self, per_channel: &[(f64, f64)]) -> (Vec<f64>, Vec<f64>) {
        assert_eq!(per_channel.len(), self.channels);
        let lb = (0..self.n())
            .map(|i| per_channel[i / self.grid.segments].0)
            .collect();
        let ub = (0..self.n())
            .map(|i| per_channel[i / self.grid.segments].1)
            .collect();
        (lb, ub)
    }
}

/// The default coarse-to-fine sequence for a final grid of N segments: ceil(N/4), ceil(N/2), N
/// segments (0.4, 0.2, 0.1 s for a 2 s window at 0.1 s, 5/10/20 segments), duplicates removed.
/// The thesis gives only the final 100 ms (7.3.3); three halvings is our choice.
pub fn default_refinement(final_grid: TimeGrid) -> Vec<TimeGrid> {
    let n = final_grid.segments;
    let mut counts = vec![n.div_ceil(4), n.div_ceil(2), n];
    counts.dedup();
    counts
        .into_iter()
        .map(|s| TimeGrid::with_segments([final_grid.t0, final_grid.t1], s))
        .collect()
}

/// One grid of a refinement run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct RefinementStage {
    pub grid: TimeGrid,
    pub result: SolverResult,
}

/// The result of [`refine`]: one stage per grid, and the optimum on the finest grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refinement {
    pub stages: Vec<RefinementStage>,
    pub parametrisation: Parametrisation,
    pub q: Vec<f64>,
    pub cost: f64,
}

impl Refinement {
    pub fn iterations(&self) -> usize {
        self.stages.iter().map(|s| s.result.iterations).sum()
    }
    pub fn evaluations(&self) -> usize {
        self.stages.iter().map(|s| s.result.evaluations).sum()
    }
}

/// Forwards a stage's solver progress to the job's context with the fraction made overall:
/// (stage + fraction) / stages, and the grid index among the metrics.
struct StageProgress<'a, 'b> {
    outer: &'a Ctx<'b>,
    stage: usize,
    stages: usize,
}

impl Observer for StageProgress<'_, '_> {
    fn observe(&self, p: &Progress) {
        let fraction = (self.stage as f64 + p.fraction.clamp(0.0, 1.0)) / self.stages as f64;
        let mut metrics: Vec<(&str, f64)> =
            p.metrics.iter().map(|(k, v)| (k.as_str(), *v)).collect();
        metrics.push(("stage", self.stage as f64));
        self.outer
            .report(fraction, &p.phase, || p.message.clone(), &metrics);
    }
}

/// Coarse-to-fine solution (7.3.3): the first grid starts from the cheaper of the reference
/// trajectory's mean over each of its segments ([`Parametrisation::segment_means`], 2 ms
/// sub-intervals for the 2 ms steps of the engine's commands) and its values at the segment
/// midpoints ([`Parametrisation::sample`]); each grid's optimum, resampled, starts the next finer grid.
/// `make(&parametrisation)` builds the problem on one grid. Grids must share the window.
pub fn refine<P: TransientProblem>(
    grids: &[TimeGrid],
    channels: usize,
    reference: &dyn Fn(usize, f64) -> f64,
    make: impl Fn(&Parametrisation) -> P,
    options: &SolverOptions,
    ctx: &Ctx,
) -> Result<Refinement, Cancelled> {
    assert!(!grids.is_empty(), "no grid to optimise on");
    let mut stages = Vec::with_capacity(grids.len());
    let mut previous: Option<(Parametrisation, Vec<f64>)> = None;
    for (i, grid) in grids.iter().enumerate() {
        let par = Parametrisation::new(*grid, channels);
        let problem = make(&par);
        let start = match &previous {
            // Two candidates for the coarsest grid, the cheaper one starts: the reference's mean
            // over each segment and its value at the midpoints (either can be far from the
            // reference's cost when a segment spans the load step).
            None => {
                let means =
                    par.segment_means(reference, (grid.step() / 2e-3).round().max(1.0) as usize);
                let midpoints = par.sample(reference);
                if problem.cost(&midpoints) < problem.cost(&means) {
                    midpoints
                } else {
                    means
                }
            }
            Some((p, q)) => p.resample(q, &par),
        };
        let stage = StageProgress {
            outer: ctx,
            stage: i,
            stages: grids.len(),
        };
        let inner = ctx.with_observer(&stage);
        let coarse = SolverOptions {
            gradient_tolerance: options
                .gradient_tolerance
                .max(options.coarse_gradient_tolerance),
            ..options.clone()
        };
        let last = i + 1 == grids.len();
        let result = minimize(
            &problem,
            &start,
            if last { options } else { &coarse },
            &inner,
        )?;
        ctx.report_now(
            (i + 1) as f64 / grids.len() as f64,
            "refine",
            format!("grid {:.3} s done: cost {:.6e}", grid.step(), result.cost),
            &[
                ("cost", result.cost),
                ("grid", grid.step()),
                ("evaluations", result.evaluations as f64),
            ],
        );
        previous = Some((par, result.x.clone()));
        stages.push(RefinementStage {
            grid: *grid,
            result,
        });
        // The job's time limit: the finest grid reached so far is the result.
        if ctx.time_up() {
            break;
        }
    }
    let (parametrisation, q) = previous.expect("at least one grid");
    let cost = stages.last().map(|s| s.result.cost).unwrap_or(f64::NAN);
    Ok(Refinement {
        stages,
        parametrisation,
        q,
        cost,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::progress::{CancelFlag, Silent};

    /// min over u of int_0^T (u(t) - g(t))^2 dt with u in [0, 1], u piecewise constant on the
    /// window [0.3, 2.3] and equal to the reference 0.5 outside it. Quadrature on a 1 ms grid.
    /// The exact optimum on each segment is clamp(mean of g over the segment, 0, 1).
    struct Tracking {
        par: Parametrisation,
    }
    const HORIZON: f64 = 2.6;
    const DT: f64 = 1e-3;
    fn target(t: f64) -> f64 {
        0.5 + 0.7 * (2.0 * std::f64::consts::PI * (t - 0.3) / 2.0).sin()
    }
    impl TransientProblem for Tracking {
        fn n(&self) -> usize {
            self.par.n()
        }
        fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
            self.par.bounds(&[(0.0, 1.0)])
        }
        fn cost(&self, q: &[f64]) -> f64 {
            let steps = (HORIZON / DT) as usize;
            (0..steps)
                .map(|i| {
                    let t = (i as f64 + 0.5) * DT;
                    (self.par.input(q, 0, t, 0.5) - target(t)).powi(2) * DT
                })
                .sum()
        }
    }

    fn l2_error_to_target(par: &Parametrisation, q: &[f64]) -> f64 {
        let steps = 2000;
        let h = 2.0 / steps as f64;
        let e: f64 = (0..steps)
            .map(|i| {
                let t = 0.3 + (i as f64 + 0.5) * h;
                (par.input(q, 0, t, f64::NAN) - target(t).clamp(0.0, 1.0)).powi(2) * h
            })
            .sum();
        e.sqrt()
    }

    #[test]
    fn grid_maps_times_to_segments() {
        let g = TimeGrid::with_step([0.3, 2.3], 0.1);
        assert_eq!(g.segments, 20);
        assert_eq!(g.segment_at(0.3), Some(0));
        assert_eq!(g.segment_at(0.45), Some(1));
        assert_eq!(g.segment_at(2.3), Some(19));
        assert_eq!(g.segment_at(0.2999), None);
        assert_eq!(g.segment_at(2.31), None);
        let counts: Vec<usize> = default_refinement(g).iter().map(|g| g.segments).collect();
        assert_eq!(counts, vec![5, 10, 20]);
    }

    #[test]
    fn segment_means_average_the_reference_over_each_segment() {
        // Grid 0.3-2.3 s in 0.4 s segments; channel 0 a step 0 -> 1 at 0.5 s, channel 1 the
        // ramp t: the first segment [0.3, 0.7] holds the step for half its length (mean 0.5,
        // where its midpoint 0.5 s samples 1); the midpoint rule is exact for the ramp.
        let par = Parametrisation::new(TimeGrid::with_step([0.3, 2.3], 0.4), 2);
        let reference = |c: usize, t: f64| if c == 1 { t } else { f64::from(t >= 0.5) };
        let q = par.segment_means(&reference, 200);
        assert_eq!(par.sample(&reference)[0], 1.0);
        assert!((q[0] - 0.5).abs() < 1e-12, "{q:?}");
        assert!(q[1..5].iter().all(|&v| v == 1.0), "{q:?}");
        for k in 0..5 {
            assert!((q[par.index(1, k)] - par.grid.midpoint(k)).abs() < 1e-12);
        }
    }

    #[test]
    fn nested_resampling_keeps_the_trajectory() {
        let coarse = Parametrisation::new(TimeGrid::with_segments([0.0, 2.0], 5), 2);
        let fine = Parametrisation::new(TimeGrid::with_segments([0.0, 2.0], 10), 2);
        let q: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let qf = coarse.resample(&q, &fine);
        for c in 0..2 {
            for i in 0..200 {
                let t = i as f64 * 0.01 + 0.005;
                assert_eq!(coarse.input(&q, c, t, -1.0), fine.input(&qf, c, t, -1.0));
            }
        }
        assert_eq!(
            fine.input(&qf, 1, 2.5, -1.0),
            -1.0,
            "outside the window: the reference"
        );
    }

    #[test]
    fn refinement_approaches_the_known_continuous_optimum() {
        let grids: Vec<TimeGrid> = [5, 10, 20, 40]
            .iter()
            .map(|&s| TimeGrid::with_segments([0.3, 2.3], s))
            .collect();
        let ctx = Ctx::new(&Silent, CancelFlag::new());
        let r = refine(
            &grids,
            1,
            &|_, _| 0.5,
            |p| Tracking { par: *p },
            &SolverOptions::default(),
            &ctx,
        )
        .unwrap();
        // Each stage is at its grid's exact optimum: clamp of the segment mean of g.
        for stage in &r.stages {
            let par = Parametrisation::new(stage.grid, 1);
            for k in 0..stage.grid.segments {
                let (a, h) = (
                    stage.grid.t0 + k as f64 * stage.grid.step(),
                    stage.grid.step(),
                );
                let m = 200;
                let mean: f64 = (0..m)
                    .map(|j| target(a + (j as f64 + 0.5) * h / m as f64))
                    .sum::<f64>()
                    / m as f64;
                let got = stage.result.x[par.index(0, k)];
                assert!(
                    (got - mean.clamp(0.0, 1.0)).abs() < 2e-3,
                    "grid {}: segment {k} {got} vs {mean}",
                    stage.grid.segments
                );
            }
        }
        // Costs fall monotonically along the nested refinement, and the trajectory approaches g.
        let costs: Vec<f64> = r.stages.iter().map(|s| s.result.cost).collect();
        assert!(costs.windows(2).all(|w| w[1] <= w[0]), "{costs:?}");
        let errors: Vec<f64> = r
            .stages
            .iter()
            .map(|s| l2_error_to_target(&Parametrisation::new(s.grid, 1), &s.result.x))
            .collect();
        assert!(errors.windows(2).all(|w| w[1] < 0.7 * w[0]), "{errors:?}");
        assert!(errors[3] < 0.05, "{errors:?}");
        assert_eq!(r.q.len(), 40);
        // Each finer stage started from the resampled coarser optimum: its start cost is the
        // coarser optimum's cost (nested grids).
        for w in r.stages.windows(2) {
            assert!((w[1].result.start_cost - w[0].result.cost).abs() < 1e-12);
        }
    }
}
