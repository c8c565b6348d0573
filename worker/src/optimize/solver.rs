//! Bound-constrained quasi-Newton solver for the NLP (7.58): min J(q) over q in [q_lb, q_ub].
//!
//! The thesis solves (7.58) by SQP (MATLAB `fmincon`) with finite-difference gradients
//! (7.3.3). With bounds as the only constraints, an SQP step is the box-constrained quadratic
//! subproblem min g'd + d'Bd/2, lb <= q + d <= ub. This solver treats it as L-BFGS-B does, with
//! a dense Hessian approximation (n <= a few hundred): the generalised Cauchy point along the
//! projected gradient path picks the variables that go to a bound, the free ones minimise the
//! model exactly (Cholesky of B_FF), and the result is projected into the box. B is a damped
//! BFGS approximation (Powell damping keeps it positive definite, as in SQP). A backtracking
//! Armijo line search (with a few doubling trials when the full step is accepted: each costs one
//! evaluation, a gradient costs n) guarantees descent. Variables are scaled internally to their
//! range (ub - lb where finite), so a rail pressure in Pa and a valve position in [0, 1] are
//! equally conditioned.
//!
//! Gradients are the problem's own ([`Differences::Exact`], the default: the engine problem's
//! is exact, by reverse-mode differentiation of the simulation), or the thesis's
//! forward or central differences; the n (or 2n) perturbed evaluations are independent and
//! run on the rayon pool (the thesis's 8-computer cluster) through
//! [`TransientProblem::costs_along_axes`], which the engine problem overrides to restart each
//! perturbed run where its segment begins. Results do not depend on the thread count: each
//! perturbed cost is computed alone and collected in order, and the engine's exact gradient
//! does the same work on any pool (two halves of the run recorded on two threads).
//!
//! Guarantees (tested): the returned point is inside the bounds and its cost is never above the
//! start (only Armijo-decreasing steps are accepted), the same bits come out for any thread count,
//! and the run stops on `max_iterations`, a small projected gradient, small progress, or cancel.

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::nlp::TransientProblem;
use crate::progress::{Cancelled, Ctx};

/// How gradients are formed.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Differences {
    /// The problem's own gradient ([`TransientProblem::cost_gradient`]: the engine's is exact,
    /// by reverse-mode differentiation of the simulation); forward differences for a problem
    /// without one.
    #[default]
    Exact,
    /// (J(q + h e_i) - J(q)) / h: n evaluations per gradient.
    Forward,
    /// (J(q + h e_i) - J(q - h e_i)) / 2h: 2n evaluations, O(h^2) error.
    Central,
}

/// Solver settings. Tolerances refer to the scaled variables (each bounded variable mapped to
/// a unit range).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SolverOptions {
    pub max_iterations: usize,
    /// Stop when the infinity norm of the scaled projected gradient, q - P(q - g), is below this.
    pub gradient_tolerance: f64,
    /// The gradient tolerance on every grid but the finest in a coarse-to-fine refinement
    /// ([`super::problem::refine`]; the larger of the two applies): a coarse grid's optimum is
    /// only the start of the next grid, which moves it again, so converging it further than
    /// the finer grid's first steps do is wasted work (on the load step, 1e-3 stops the 0.4 s
    /// grid at 24 iterations instead of 41, within 0.003 % of its optimum).
    #[serde(default = "coarse_gradient_tolerance")]
    pub coarse_gradient_tolerance: f64,
    /// Stop when an iteration lowers the cost by less than this fraction of max(|J|, 1e-12).
    pub progress_tolerance: f64,
    pub differences: Differences,
    /// Finite-difference step relative to the variable's range (its magnitude, at least 1, for
    /// unbounded variables). `None`: 1e-7 forward (about sqrt of machine epsilon), 1e-5 central.
    pub fd_step: Option<f64>,
}

impl Default for SolverOptions {
    fn default() -> Self {
        SolverOptions {
            max_iterations: 200,
            gradient_tolerance: 1e-5,
            coarse_gradient_tolerance: coarse_gradient_tolerance(),
            progress_tolerance: 1e-10,
            differences: Differences::Exact,
            fd_step: None,
        }
    }
}

fn coarse_gradient_tolerance() -> f64 {
    1e-3
}

/// Why the solver stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Termination {
    MaxIterations,
    /// First-order optimality: the projected gradient is below the tolerance.
    ProjectedGradient,
    /// An iteration improved the cost by less than the progress tolerance.
    SmallProgress,
    /// No step along the quasi-Newton or the steepest-descent direction lowered the cost
    /// (typically finite-difference noise at the optimum).
    LineSearchFailed,
    /// The cost at the start is not finite; nothing was done.
    NonFiniteStart,
    /// The job's wall-clock limit passed: the best point so far is the result.
    TimeLimit,
}

/// One iteration of the cost history.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct IterationRecord {
    pub iteration: usize,
    pub cost: f64,
    /// Cost evaluations so far (including those of the gradients).
    pub evaluations: usize,
    pub projected_gradient: f64,
}

/// The solution and its statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SolverResult {
    pub x: Vec<f64>,
    pub cost: f64,
    pub start_cost: f64,
    pub iterations: usize,
    pub evaluations: usize,
    /// Entry 0 is the start; one entry per iteration after it.
    pub history: Vec<IterationRecord>,
    pub termination: Termination,
}

/// Minimises `problem` from `x0` (projected into the bounds first) by the projected quasi-Newton
/// method of the module documentation.
pub fn minimize(
    problem: &dyn TransientProblem,
    x0: &[f64],
    options: &SolverOptions,
    ctx: &Ctx,
) -> Result<SolverResult, Cancelled> {
    run(problem, x0, options, ctx, Method::QuasiNewton)
}

/// The baseline: projected gradient descent with the same gradients, line search and stopping
/// rules, the first trial step doubling the last accepted one. For comparisons only.
pub fn minimize_projected_gradient(
    problem: &dyn TransientProblem,
    x0: &[f64],
    options: &SolverOptions,
    ctx: &Ctx,
) -> Result<SolverResult, Cancelled> {
    run(problem, x0, options, ctx, Method::ProjectedGradient)
}

/// The finite-difference gradient of `problem` at x (in the original units), as the solver forms
/// it: perturbed evaluations in parallel, steps relative to the variable ranges, one-sided at
/// the bounds. For gradient checks against a central-difference reference.
pub fn gradient(
    problem: &dyn TransientProblem,
    x: &[f64],
    options: &SolverOptions,
    ctx: &Ctx,
) -> Result<Vec<f64>, Cancelled> {
    let mut s = Scaled::new(problem);
    let z: Vec<f64> = x.iter().zip(&s.scale).map(|(x, sc)| x / sc).collect();
    let f = s.cost(&z);
    let gz = s.gradient(&z, f, options, ctx)?;
    Ok(gz.iter().zip(&s.scale).map(|(g, sc)| g / sc).collect())
}

#[derive(Clone, Copy, PartialEq)]
enum Method {
    QuasiNewton,
    ProjectedGradient,
}

/// The problem seen in scaled coordinates z = x / scale, with an evaluation counter.
struct Scaled<'a> {
    problem: &'a dyn TransientProblem,
    scale: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    evaluations: usize,
}

impl<'a> Scaled<'a> {
    fn new(problem: &'a dyn TransientProblem) -> Self {
        let (lb, ub) = problem.bounds();
        assert!(
            lb.len() == problem.n() && ub.len() == problem.n(),
            "bounds of the wrong length"
        );
        let scale: Vec<f64> = lb
            .iter()
            .zip(&ub)
            .map(|(l, u)| {
                if (u - l).is_finite() && u > l {
                    u - l
                } else {
                    1.0
                }
            })
            .collect();
        let lo = lb.iter().zip(&scale).map(|(l, s)| l / s).collect();
        let hi = ub.iter().zip(&scale).map(|(u, s)| u / s).collect();
        Scaled {
            problem,
            scale,
            lo,
            hi,
            evaluations: 0,
        }
    }

    fn unscale(&self, z: &[f64]) -> Vec<f64> {
        z.iter().zip(&self.scale).map(|(z, s)| z * s).collect()
    }

    fn cost(&mut self, z: &[f64]) -> f64 {
        self.evaluations += 1;
        finite_or_inf(self.problem.cost(&self.unscale(z)))
    }

    fn project(&self, z: &mut [f64]) {
        for ((z, lo), hi) in z.iter_mut().zip(&self.lo).zip(&self.hi) {
            *z = z.clamp(*lo, *hi);
        }
    }

    /// Gradient at z (cost f there): the problem's exact one when asked for and available
    /// (counted as one evaluation), else by finite differences, perturbed evaluations in
    /// parallel. A step that would leave the bounds is taken the other way (forward) or made
    /// one-sided (central).
    fn gradient(
        &mut self,
        z: &[f64],
        f: f64,
        options: &SolverOptions,
        ctx: &Ctx,
    ) -> Result<Vec<f64>, Cancelled> {
        if options.differences == Differences::Exact
            && let Some((_, g)) = self
                .problem
                .cost_gradient(&self.unscale(z), ctx.cancel_flag())
        {
            ctx.check()?;
            self.evaluations += 1;
            return Ok(g
                .iter()
                .zip(&self.scale)
                .map(|(g, sc)| if g.is_finite() { g * sc } else { 0.0 })
                .collect());
        }
        let rel = options.fd_step.unwrap_or(match options.differences {
            Differences::Forward | Differences::Exact => 1e-7,
            Differences::Central => 1e-5,
        });
        let n = z.len();
        // Per variable: the step h and which perturbed points it needs (in scaled units).
        let plan: Vec<(f64, Vec<f64>)> = (0..n)
            .map(|i| {
                let range = if (self.hi[i] - self.lo[i]).is_finite() {
                    self.hi[i] - self.lo[i]
                } else {
                    z[i].abs().max(1.0)
                };
                let h = rel * range;
                let up_ok = z[i] + h <= self.hi[i];
                let down_ok = z[i] - h >= self.lo[i];
                let points = match options.differences {
                    Differences::Central if up_ok && down_ok => vec![z[i] + h, z[i] - h],
                    _ if up_ok => vec![z[i] + h],
                    _ if down_ok => vec![z[i] - h],
                    _ => vec![],
                };
                (h, points)
            })
            .collect();
        let scale = &self.scale;
        let moves: Vec<(usize, f64)> = plan
            .iter()
            .enumerate()
            .flat_map(|(i, (_, points))| points.iter().map(move |&v| (i, v * scale[i])))
            .collect();
        let x = self.unscale(z);
        let costs: Vec<f64> = self
            .problem
            .costs_along_axes(&x, &moves, ctx.cancel_flag())
            .into_iter()
            .map(finite_or_inf)
            .collect();
        let mut next = 0;
        let per: Vec<(f64, usize)> = plan
            .iter()
            .enumerate()
            .map(|(i, (h, points))| {
                let c = &costs[next..next + points.len()];
                next += points.len();
                let d = match points.len() {
                    2 => (c[0] - c[1]) / (2.0 * h),
                    1 if points[0] > z[i] => (c[0] - f) / h,
                    1 => (f - c[0]) / h,
                    _ => 0.0,
                };
                (if d.is_finite() { d } else { 0.0 }, points.len())
            })
            .collect();
        ctx.check()?;
        self.evaluations += per.iter().map(|p| p.1).sum::<usize>();
        Ok(per.into_iter().map(|p| p.0).collect())
    }
}

fn finite_or_inf(v: f64) -> f64 {
    if v.is_finite() { v } else { f64::INFINITY }
}

/// Infinity norm of z - P(z - g).
fn projected_gradient_norm(z: &[f64], g: &[f64], lo: &[f64], hi: &[f64]) -> f64 {
    (0..z.len())
        .map(|i| (z[i] - (z[i] - g[i]).clamp(lo[i], hi[i])).abs())
        .fold(0.0, f64::max)
}

/// Generalised Cauchy point (Byrd, Lu, Nocedal, Zhu 1995, the L-BFGS-B step): the first local
/// minimiser of the quadratic model m(x) = g'(x - z) + (x - z)'B(x - z)/2 along the projected
/// steepest-descent path P(z - t g), found segment by segment between the breakpoints where
/// variables reach their bounds. Returns the Cauchy point and which variables sit on a bound.
fn cauchy_point(
    b: &DMatrix<f64>,
    z: &[f64],
    g: &[f64],
    lo: &[f64],
    hi: &[f64],
) -> (Vec<f64>, Vec<bool>) {
    let n = z.len();
    let breakpoint = |i: usize| {
        if g[i] < 0.0 {
            (z[i] - hi[i]) / g[i]
        } else if g[i] > 0.0 {
            (z[i] - lo[i]) / g[i]
        } else {
            f64::INFINITY
        }
    };
    let t_break: Vec<f64> = (0..n).map(breakpoint).collect();
    let mut order: Vec<usize> = (0..n)
        .filter(|&i| t_break[i] > 0.0 && t_break[i].is_finite())
        .collect();
    order.sort_by(|&a, &c| t_break[a].total_cmp(&t_break[c]).then(a.cmp(&c)));
    let mut at_bound: Vec<bool> = (0..n).map(|i| t_break[i] <= 0.0).collect();
    let mut d = DVector::from_iterator(n, (0..n).map(|i| if at_bound[i] { 0.0 } else { -g[i] }));
    let mut p = DVector::<f64>::zeros(n);
    let gv = DVector::from_column_slice(g);
    let mut t_prev = 0.0;
    let mut next = 0;
    loop {
        let t_next = order.get(next).map_or(f64::INFINITY, |&i| t_break[i]);
        let bd = b * &d;
        let f1 = gv.dot(&d) + p.dot(&bd);
        let f2 = d.dot(&bd);
        if f1 >= 0.0 || d.iter().all(|v| *v == 0.0) {
            break;
        }
        let dt = if f2 > 0.0 { -f1 / f2 } else { f64::INFINITY };
        if dt < t_next - t_prev {
            p += &d * dt;
            break;
        }
        if !t_next.is_finite() {
            // Unbounded descent of a non-convex model along the path: stop at a unit-length
            // step in the largest component (the line search shortens it if needed).
            let dmax = d.amax().max(1e-300);
            p += &d * (1.0 / dmax);
            break;
        }
        p += &d * (t_next - t_prev);
        t_prev = t_next;
        // Every variable whose breakpoint is t_next now sits on its bound.
        while next < order.len() && t_break[order[next]] <= t_next {
            let i = order[next];
            at_bound[i] = true;
            d[i] = 0.0;
            next += 1;
        }
    }
    let mut xc: Vec<f64> = (0..n).map(|i| z[i] + p[i]).collect();
    for i in 0..n {
        if at_bound[i] {
            xc[i] = if g[i] > 0.0 { lo[i] } else { hi[i] };
        }
        xc[i] = xc[i].clamp(lo[i], hi[i]);
    }
    (xc, at_bound)
}

/// The quasi-Newton step of the box-constrained QP subproblem min g'd + d'Bd/2, lb <= z + d <=
/// ub (the SQP subproblem with bounds only): the Cauchy point fixes the variables it puts on a
/// bound; the free ones minimise the model exactly (B_FF d_F = -g_F - B_FA d_A, Cholesky), and the
/// result is projected into the box. Falls back to the Cauchy step when that is not a descent
/// direction. Returns the step d (z + d is feasible).
fn quasi_newton_step(b: &DMatrix<f64>, z: &[f64], g: &[f64], lo: &[f64], hi: &[f64]) -> Vec<f64> {
    let n = z.len();
    let (xc, fixed) = cauchy_point(b, z, g, lo, hi);
    let cauchy: Vec<f64> = (0..n).map(|i| xc[i] - z[i]).collect();
    let free: Vec<usize> = (0..n).filter(|&i| !fixed[i]).collect();
    if free.is_empty() {
        return cauchy;
    }
    let bff = DMatrix::from_fn(free.len(), free.len(), |r, c| b[(free[r], free[c])]);
    let rhs = DVector::from_iterator(
        free.len(),
        free.iter().map(|&i| {
            -g[i]
                - (0..n)
                    .filter(|&j| fixed[j])
                    .map(|j| b[(i, j)] * cauchy[j])
                    .sum::<f64>()
        }),
    );
    let Some(chol) = bff.cholesky() else {
        return cauchy;
    };
    let df = chol.solve(&rhs);
    let mut d = cauchy.clone();
    for (k, &i) in free.iter().enumerate() {
        d[i] = (z[i] + df[k]).clamp(lo[i], hi[i]) - z[i];
    }
    let slope: f64 = d.iter().zip(g).map(|(d, g)| d * g).sum();
    if slope < 0.0 && d.iter().all(|v| v.is_finite()) {
        d
    } else {
        cauchy
    }
}

/// Damped BFGS update of the Hessian approximation (Powell damping keeps B positive definite
/// whatever the curvature along s, as in SQP methods).
fn damped_bfgs(b: &mut DMatrix<f64>, s: &[f64], y: &[f64]) {
    let s = DVector::from_column_slice(s);
    let y = DVector::from_column_slice(y);
    let bs = &*b * &s;
    let sbs = s.dot(&bs);
    if sbs.is_nan() || sbs <= 1e-300 {
        return;
    }
    let sy = s.dot(&y);
    let theta = if sy >= 0.2 * sbs {
        1.0
    } else {
        0.8 * sbs / (sbs - sy)
    };
    let r = &y * theta + &bs * (1.0 - theta);
    let sr = s.dot(&r);
    if sr.is_nan() || sr <= 1e-300 {
        return;
    }
    *b += &r * r.transpose() / sr - &bs * bs.transpose() / sbs;
}

/// Outcome of a line search: the accepted point and its cost.
struct Step {
    z: Vec<f64>,
    f: f64,
    alpha: f64,
}

/// Where a line search starts: the point, its cost and gradient.
struct Base<'a> {
    z: &'a [f64],
    f: f64,
    g: &'a [f64],
}

impl Base<'_> {
    /// The point P(z + alpha d) on the projection arc and the decrease g'(z_a - z) the
    /// Armijo test compares against.
    fn arc_point(&self, s: &Scaled, d: &[f64], alpha: f64) -> (Vec<f64>, f64) {
        let mut za: Vec<f64> = self.z.iter().zip(d).map(|(z, d)| z + alpha * d).collect();
        s.project(&mut za);
        let decrease: f64 = self
            .g
            .iter()
            .zip(za.iter().zip(self.z))
            .map(|(g, (a, b))| g * (a - b))
            .sum();
        (za, decrease)
    }
}

/// Armijo search along the projection arc P(z + alpha d), from `alpha0`: accept when
/// f(z_a) <= f + 1e-4 g'(z_a - z) and f(z_a) < f, halving alpha (at most 40 trials). With
/// `extrapolate`, a first trial that is accepted is followed by doubled steps (at most 4) as
/// long as they keep lowering the cost: one evaluation each, against n for a gradient, so
/// an underestimated step is cheaper to stretch here than to repeat in another iteration.
/// The first trial and the first doubled one are evaluated at once (rayon's `join`, so on two
/// threads when there are two): the search takes the same steps as one trial at a time and
/// spends one evaluation more when the first trial fails.
fn line_search(
    s: &mut Scaled,
    base: Base,
    d: &[f64],
    alpha0: f64,
    extrapolate: bool,
    ctx: &Ctx,
) -> Result<Option<Step>, Cancelled> {
    let (z, f) = (base.z, base.f);
    let trial = |s: &mut Scaled, alpha: f64| -> (Vec<f64>, f64, f64) {
        let (za, decrease) = base.arc_point(s, d, alpha);
        if za.iter().zip(z).all(|(a, b)| a == b) {
            return (za, f, decrease);
        }
        let fa = s.cost(&za);
        (za, fa, decrease)
    };
    let accepted = |fa: f64, decrease: f64| fa < f && fa <= f + 1e-4 * decrease;
    // the first trial and its doubling together, the doubling kept for the extrapolation
    let paired = |s: &mut Scaled, alpha: f64| {
        let (first, second) = (
            base.arc_point(s, d, alpha),
            base.arc_point(s, d, 2.0 * alpha),
        );
        let moves = |za: &[f64]| !za.iter().zip(z).all(|(a, b)| a == b);
        let cost = |za: &[f64]| {
            if moves(za) {
                finite_or_inf(s.problem.cost(&s.unscale(za)))
            } else {
                f
            }
        };
        let (f1, f2) = rayon::join(|| cost(&first.0), || cost(&second.0));
        s.evaluations += usize::from(moves(&first.0)) + usize::from(moves(&second.0));
        ((first.0, f1, first.1), (second.0, f2, second.1))
    };
    let mut doubled = None;
    let mut alpha = alpha0;
    for k in 0..40 {
        ctx.check()?;
        let (za, fa, decrease) = if extrapolate && k == 0 {
            let (first, second) = paired(s, alpha);
            doubled = Some(second);
            first
        } else {
            trial(s, alpha)
        };
        if za.iter().zip(z).all(|(a, b)| a == b) {
            return Ok(None);
        }
        if accepted(fa, decrease) {
            let mut best = Step {
                z: za,
                f: fa,
                alpha,
            };
            if extrapolate && k == 0 {
                for _ in 0..4 {
                    ctx.check()?;
                    let a = 2.0 * best.alpha;
                    let (zb, fb, decrease) = match doubled.take() {
                        Some(t) => t,
                        None => trial(s, a),
                    };
                    if zb == best.z || !(accepted(fb, decrease) && fb < best.f) {
                        break;
                    }
                    best = Step {
                        z: zb,
                        f: fb,
                        alpha: a,
                    };
                }
            }
            return Ok(Some(best));
        }
        alpha *= 0.5;
    }
    Ok(None)
}

fn run(
    problem: &dyn TransientProblem,
    x0: &[f64],
    options: &SolverOptions,
    ctx: &Ctx,
    method: Method,
) -> Result<SolverResult, Cancelled> {
    let n = problem.n();
    assert_eq!(
        x0.len(),
        n,
        "start point has {} entries, the problem {n}",
        x0.len()
    );
    let (lb, ub) = problem.bounds();
    let mut s = Scaled::new(problem);

    let mut z: Vec<f64> = x0.iter().zip(&s.scale).map(|(x, sc)| x / sc).collect();
    s.project(&mut z);
    ctx.check()?;
    let mut f = s.cost(&z);
    let start_cost = f;
    let finish = |s: &Scaled, z: &[f64], f: f64, history: Vec<IterationRecord>, termination| {
        let x = s.unscale(z);
        // Unscaling may round a value just past its bound: clamp to the original bounds.
        let x = x
            .iter()
            .enumerate()
            .map(|(i, v)| v.clamp(lb[i], ub[i]))
            .collect();
        SolverResult {
            x,
            cost: f,
            start_cost,
            iterations: history.len().saturating_sub(1),
            evaluations: s.evaluations,
            history,
            termination,
        }
    };
    if !f.is_finite() {
        return Ok(finish(&s, &z, f, Vec::new(), Termination::NonFiniteStart));
    }
    let mut g = s.gradient(&z, f, options, ctx)?;
    let mut pg = projected_gradient_norm(&z, &g, &s.lo, &s.hi);
    let record = |iteration, f, evaluations, pg| IterationRecord {
        iteration,
        cost: f,
        evaluations,
        projected_gradient: pg,
    };
    let mut history = vec![record(0, f, s.evaluations, pg)];
    let mut b = DMatrix::<f64>::identity(n, n);
    let mut fresh_b = true;
    let mut last_alpha = 1.0;
    let mut termination = Termination::MaxIterations;
    for iteration in 1..=options.max_iterations {
        ctx.check()?;
        if ctx.time_up() {
            termination = Termination::TimeLimit;
            break;
        }
        if pg <= options.gradient_tolerance {
            termination = Termination::ProjectedGradient;
            break;
        }
        // The projected-gradient arc P(z - alpha g).
        let steepest: Vec<f64> = g.iter().map(|g| -g).collect();
        let gmax = steepest.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        let (mut d, mut alpha0) = match method {
            Method::QuasiNewton => {
                if fresh_b {
                    // B0 = |g|_inf I: the first step moves the largest component by one range.
                    b = DMatrix::identity(n, n) * gmax.max(1e-300);
                }
                (quasi_newton_step(&b, &z, &g, &s.lo, &s.hi), 1.0)
            }
            Method::ProjectedGradient => {
                let a = if iteration == 1 {
                    0.1 / gmax.max(1e-300)
                } else {
                    2.0 * last_alpha
                };
                (steepest.clone(), a)
            }
        };
        let extrapolate = method == Method::QuasiNewton;
        let mut step = line_search(
            &mut s,
            Base { z: &z, f, g: &g },
            &d,
            alpha0,
            extrapolate,
            ctx,
        )?;
        if step.is_none() && method == Method::QuasiNewton {
            // Reset the Hessian approximation and retry along steepest descent.
            b = DMatrix::identity(n, n);
            fresh_b = true;
            d = steepest;
            alpha0 = 0.1 / gmax.max(1e-300);
            step = line_search(&mut s, Base { z: &z, f, g: &g }, &d, alpha0, false, ctx)?;
        }
        let Some(step) = step else {
            termination = Termination::LineSearchFailed;
            break;
        };
        let g_new = s.gradient(&step.z, step.f, options, ctx)?;
        if method == Method::QuasiNewton {
            let sv: Vec<f64> = step.z.iter().zip(&z).map(|(a, b)| a - b).collect();
            let yv: Vec<f64> = g_new.iter().zip(&g).map(|(a, b)| a - b).collect();
            if fresh_b {
                // Initial Hessian B0 = (s'y / s's) I, the mean curvature along the first step.
                // Underestimating curvature costs a few cheap backtracking evaluations; the
                // larger Shanno-Phua (y'y / s'y) makes the low-curvature directions crawl, and
                // every crawling iteration costs a whole gradient (n evaluations).
                let sy: f64 = sv.iter().zip(&yv).map(|(a, b)| a * b).sum();
                let ss: f64 = sv.iter().map(|v| v * v).sum();
                if sy > 0.0 && ss > 0.0 {
                    b = DMatrix::identity(n, n) * (sy / ss);
                }
                fresh_b = false;
            }
            damped_bfgs(&mut b, &sv, &yv);
        }
        last_alpha = step.alpha;
        let improvement = f - step.f;
        let f_old = f;
        z = step.z;
        f = step.f;
        g = g_new;
        pg = projected_gradient_norm(&z, &g, &s.lo, &s.hi);
        history.push(record(iteration, f, s.evaluations, pg));
        let converged = pg <= options.gradient_tolerance;
        ctx.report(
            iteration as f64 / options.max_iterations as f64,
            "optimize",
            || format!("iteration {iteration}: cost {f:.6e}"),
            &[
                ("cost", f),
                ("iteration", iteration as f64),
                ("evaluations", s.evaluations as f64),
                ("projected_gradient", pg),
            ],
        );
        if converged {
            termination = Termination::ProjectedGradient;
            break;
        }
        if improvement <= options.progress_tolerance * f_old.abs().max(1e-12) {
            termination = Termination::SmallProgress;
            break;
        }
    }
    Ok(finish(&s, &z, f, history, termination))
}
