//! Per-tree parameter calibration (thesis 4.2): the free parameters k1..k8 of one structure are
//! fitted separately for every dataset by minimising its sum of squared errors, either with the
//! Nelder-Mead simplex the thesis used or with Levenberg-Marquardt on the exact (reverse-mode)
//! Jacobian of the tree. The fitness of a structure is the sum of the datasets' MSEs (thesis Sec. 5.5).

use serde::{Deserialize, Serialize};

use super::eval::{Data, Evaluator};
use super::expr::Expr;

/// The local search used to calibrate parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// The thesis's simplex search [27].
    NelderMead,
    /// Damped Gauss-Newton with exact derivatives.
    LevenbergMarquardt,
}

impl Method {
    /// Default budget: LM iterations, or NM function evaluations.
    pub fn default_iterations(self) -> usize {
        match self {
            Method::LevenbergMarquardt => 10,
            Method::NelderMead => 100,
        }
    }
}

/// Which local search and how much of it per dataset and tree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LocalSearch {
    pub method: Method,
    /// LM iterations, or NM function evaluations.
    pub iterations: usize,
}

/// Work done by the local search, for the result's counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Effort {
    pub calls: u64,
    pub evaluations: u64,
}

/// Fits `params[used]` on one dataset and returns its SSE (+inf if the tree is not finite).
/// `iterations` bounds LM iterations or NM function evaluations.
pub fn fit(
    ev: &mut Evaluator,
    e: &Expr,
    data: &Data,
    params: &mut [f64],
    used: &[u8],
    ls: LocalSearch,
    effort: &mut Effort,
) -> f64 {
    let LocalSearch { method, iterations } = ls;
    effort.calls += 1;
    if used.is_empty() || iterations == 0 {
        effort.evaluations += 1;
        return ev.sse(e, data, params);
    }
    match method {
        Method::LevenbergMarquardt => {
            levenberg_marquardt(ev, e, data, params, used, iterations, effort)
        }
        Method::NelderMead => nelder_mead(ev, e, data, params, used, iterations, effort),
    }
}

/// Fits every dataset's parameters of one structure; the fitness (thesis Sec. 5.5) is the sum of the
/// datasets' MSEs (each dataset weighted equally), +inf if any is not finite.
pub fn fit_all(
    ev: &mut Evaluator,
    e: &Expr,
    datasets: &[Data],
    params: &mut [Vec<f64>],
    ls: LocalSearch,
    effort: &mut Effort,
) -> f64 {
    let used = e.params_used();
    let mut fitness = 0.0;
    for (d, p) in datasets.iter().zip(params.iter_mut()) {
        let sse = fit(ev, e, d, p, &used, ls, effort);
        fitness += sse / d.rows().max(1) as f64;
    }
    if fitness.is_finite() {
        fitness
    } else {
        f64::INFINITY
    }
}

/// Sum of the datasets' MSEs at the given parameters (no fitting).
pub fn fitness(ev: &mut Evaluator, e: &Expr, datasets: &[Data], params: &[Vec<f64>]) -> f64 {
    let f: f64 = datasets
        .iter()
        .zip(params)
        .map(|(d, p)| ev.sse(e, d, p) / d.rows().max(1) as f64)
        .sum();
    if f.is_finite() { f } else { f64::INFINITY }
}

/// Most parameters LM handles: k1..k16 plus the two linear-scaling parameters.
const MAX_K: usize = 18;

/// Levenberg-Marquardt. Each trial point is evaluated with its normal equations at once (one
/// forward and one reverse sweep), so an accepted step costs no extra pass.
fn levenberg_marquardt(
    ev: &mut Evaluator,
    e: &Expr,
    data: &Data,
    params: &mut [f64],
    used: &[u8],
    iterations: usize,
    effort: &mut Effort,
) -> f64 {
    let k = used.len();
    assert!(k <= MAX_K);
    let (mut jtj, mut jtr) = ([0.0; MAX_K * MAX_K], [0.0; MAX_K]);
    let (mut jtj_t, mut jtr_t) = ([0.0; MAX_K * MAX_K], [0.0; MAX_K]);
    let mut a = [0.0; MAX_K * MAX_K];
    let mut delta = [0.0; MAX_K];
    let mut trial = params.to_vec();
    let mut sse = ev.normal_equations(e, data, params, used, &mut jtj, &mut jtr);
    effort.evaluations += 1;
    if !sse.is_finite() {
        return f64::INFINITY;
    }
    let mut lambda = 1e-3;
    for _ in 0..iterations {
        let mut accepted = false;
        while lambda < 1e12 {
            // (J^T J + lambda diag(J^T J)) delta = J^T r, with a floor on the diagonal.
            let floor = 1e-12 * (0..k).map(|i| jtj[i * k + i]).fold(0.0, f64::max) + 1e-300;
            a[..k * k].copy_from_slice(&jtj[..k * k]);
            for i in 0..k {
                a[i * k + i] += lambda * jtj[i * k + i].max(floor);
            }
            delta[..k].copy_from_slice(&jtr[..k]);
            if cholesky_solve(&mut a[..k * k], &mut delta[..k], k) {
                trial.copy_from_slice(params);
                for (j, &p) in used.iter().enumerate() {
                    trial[p as usize] += delta[j];
                }
                let s = ev.normal_equations(e, data, &trial, used, &mut jtj_t, &mut jtr_t);
                effort.evaluations += 1;
                if s < sse {
                    accepted = true;
                    lambda = (lambda * 0.2).max(1e-12);
                    let improvement = sse - s;
                    params.copy_from_slice(&trial);
                    std::mem::swap(&mut jtj, &mut jtj_t);
                    std::mem::swap(&mut jtr, &mut jtr_t);
                    sse = s;
                    if improvement <= 1e-12 * s || s == 0.0 {
                        return s;
                    }
                    break;
                }
            }
            lambda *= 8.0;
        }
        if !accepted {
            break;
        }
    }
    sse
}

/// In-place Cholesky of the SPD matrix `a` (k x k row-major) and solve; false if not SPD.
fn cholesky_solve(a: &mut [f64], b: &mut [f64], k: usize) -> bool {
    for j in 0..k {
        let mut d = a[j * k + j];
        for m in 0..j {
            d -= a[j * k + m] * a[j * k + m];
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return false;
        }
        let d = d.sqrt();
        a[j * k + j] = d;
        for i in j + 1..k {
            let mut s = a[i * k + j];
            for m in 0..j {
                s -= a[i * k + m] * a[j * k + m];
            }
            a[i * k + j] = s / d;
        }
    }
    for i in 0..k {
        let mut s = b[i];
        for m in 0..i {
            s -= a[i * k + m] * b[m];
        }
        b[i] = s / a[i * k + i];
    }
    for i in (0..k).rev() {
        let mut s = b[i];
        for m in i + 1..k {
            s -= a[m * k + i] * b[m];
        }
        b[i] = s / a[i * k + i];
    }
    b.iter().all(|v| v.is_finite())
}

/// Nelder-Mead simplex (standard coefficients 1, 2, 0.5, 0.5) over `params[used]`, at most
/// `max_evals` evaluations; initial simplex steps of max(0.1 |x|, 0.1).
fn nelder_mead(
    ev: &mut Evaluator,
    e: &Expr,
    data: &Data,
    params: &mut [f64],
    used: &[u8],
    max_evals: usize,
    effort: &mut Effort,
) -> f64 {
    let k = used.len();
    let mut full = params.to_vec();
    let evals = std::cell::Cell::new(0usize);
    let mut f = |x: &[f64], full: &mut Vec<f64>| {
        for (j, &p) in used.iter().enumerate() {
            full[p as usize] = x[j];
        }
        evals.set(evals.get() + 1);
        let s = ev.sse(e, data, full);
        if s.is_nan() { f64::INFINITY } else { s }
    };
    let x0: Vec<f64> = used.iter().map(|&p| params[p as usize]).collect();
    let mut simplex: Vec<(Vec<f64>, f64)> = Vec::with_capacity(k + 1);
    let f0 = f(&x0, &mut full);
    simplex.push((x0.clone(), f0));
    for j in 0..k {
        let mut x = x0.clone();
        x[j] += (0.1 * x[j].abs()).max(0.1);
        let fx = f(&x, &mut full);
        simplex.push((x, fx));
    }
    let mut centroid = vec![0.0; k];
    let point = |c: &[f64], w: &[f64], t: f64| -> Vec<f64> {
        c.iter().zip(w).map(|(c, w)| c + t * (w - c)).collect()
    };
    while evals.get() < max_evals {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let (best, worst) = (simplex[0].1, simplex[k].1);
        if worst - best <= 1e-12 * best.abs() + 1e-300 && worst.is_finite() {
            break;
        }
        centroid.iter_mut().for_each(|c| *c = 0.0);
        for (x, _) in &simplex[..k] {
            for (c, v) in centroid.iter_mut().zip(x) {
                *c += v / k as f64;
            }
        }
        let xr = point(&centroid, &simplex[k].0, -1.0);
        let fr = f(&xr, &mut full);
        if fr < simplex[0].1 {
            let xe = point(&centroid, &simplex[k].0, -2.0);
            let fe = f(&xe, &mut full);
            simplex[k] = if fe < fr { (xe, fe) } else { (xr, fr) };
        } else if fr < simplex[k - 1].1 {
            simplex[k] = (xr, fr);
        } else {
            let (xc, fc) = if fr < simplex[k].1 {
                let xc = point(&centroid, &xr, 0.5);
                let fc = f(&xc, &mut full);
                (xc, fc)
            } else {
                let xc = point(&centroid, &simplex[k].0, 0.5);
                let fc = f(&xc, &mut full);
                (xc, fc)
            };
            if fc < simplex[k].1.min(fr) {
                simplex[k] = (xc, fc);
            } else {
                let x_best = simplex[0].0.clone();
                for s in simplex.iter_mut().skip(1) {
                    s.0 = point(&x_best, &s.0, 0.5);
                    s.1 = f(&s.0, &mut full);
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    effort.evaluations += evals.get() as u64;
    for (j, &p) in used.iter().enumerate() {
        params[p as usize] = simplex[0].0[j];
    }
    if simplex[0].1.is_finite() {
        simplex[0].1
    } else {
        f64::INFINITY
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::sr::expr::{Func, Node};

    /// y = k0 * x0^k1 + exp(k2 * x1): a known structure with three parameters.
    fn planted(k: [f64; 3], rng: &mut Rng) -> (Expr, Data) {
        let x0: Vec<f64> = (0..300).map(|_| rng.range(0.5, 2.0)).collect();
        let x1: Vec<f64> = (0..300).map(|_| rng.range(-1.0, 1.0)).collect();
        let y: Vec<f64> = x0
            .iter()
            .zip(&x1)
            .map(|(a, b)| k[0] * a.powf(k[1]) + (k[2] * b).exp())
            .collect();
        let f = Node::Func;
        let e = Expr::new(vec![
            Node::Param(0),
            Node::Var(0),
            Node::Param(1),
            f(Func::Pow),
            f(Func::Mul),
            Node::Param(2),
            Node::Var(1),
            f(Func::Mul),
            f(Func::Exp),
            f(Func::Add),
        ]);
        let cols: Vec<&[f64]> = vec![&x0, &x1];
        (e, Data::new(&cols, &y))
    }

    #[test]
    fn both_methods_recover_known_parameters_from_random_starts() {
        let mut rng = Rng::new(9);
        let truth = [1.7, -0.6, 0.8];
        let (e, data) = planted(truth, &mut rng);
        let mut ev = Evaluator::new();
        for (method, budget) in [
            (Method::LevenbergMarquardt, 100),
            (Method::NelderMead, 3000),
        ] {
            let mut best = (f64::INFINITY, vec![]);
            for start in 0..4 {
                let mut r = Rng::derive(1, &[start]);
                let mut p: Vec<f64> = (0..8).map(|_| r.range(-1.0, 1.0)).collect();
                let sse = fit(
                    &mut ev,
                    &e,
                    &data,
                    &mut p,
                    &[0, 1, 2],
                    LocalSearch {
                        method,
                        iterations: budget,
                    },
                    &mut Effort::default(),
                );
                if sse < best.0 {
                    best = (sse, p);
                }
            }
            for (j, t) in truth.iter().enumerate() {
                assert!(
                    (best.1[j] - t).abs() < 1e-5,
                    "{method:?}: k{j} = {} (sse {})",
                    best.1[j],
                    best.0
                );
            }
        }
    }

    #[test]
    fn fitness_is_the_sum_of_dataset_mses_with_parameters_per_dataset() {
        let mut rng = Rng::new(10);
        let (e, d1) = planted([1.7, -0.6, 0.8], &mut rng);
        let (_, d2) = planted([-2.5, 1.3, -0.4], &mut rng);
        let mut ev = Evaluator::new();
        let mut params = vec![vec![1.0, -0.5, 0.5, 0.0], vec![-1.0, 1.0, -0.5, 0.0]];
        let f = fit_all(
            &mut ev,
            &e,
            &[d1, d2],
            &mut params,
            LocalSearch {
                method: Method::LevenbergMarquardt,
                iterations: 100,
            },
            &mut Effort::default(),
        );
        assert!(f < 1e-20, "{f}");
        assert!(
            (params[0][0] - 1.7).abs() < 1e-8 && (params[1][0] + 2.5).abs() < 1e-8,
            "{params:?}"
        );
        assert!(
            (params[1][1] - 1.3).abs() < 1e-8 && (params[1][2] + 0.4).abs() < 1e-8,
            "{params:?}"
        );
    }

    #[test]
    fn non_finite_trees_get_infinite_fitness() {
        let x = vec![0.0, 1.0, 2.0];
        let cols: Vec<&[f64]> = vec![&x];
        let d = Data::new(&cols, &x);
        // x0 ^ (k0 - k0 * 1) : 0 ^ 0 = NaN on row 0 for every k0.
        let e = Expr::new(vec![
            Node::Var(0),
            Node::Param(0),
            Node::Param(0),
            Node::Func(Func::Sub),
            Node::Func(Func::Pow),
        ]);
        for m in [Method::LevenbergMarquardt, Method::NelderMead] {
            let mut p = vec![vec![0.3]];
            let f = fit_all(
                &mut Evaluator::new(),
                &e,
                std::slice::from_ref(&d),
                &mut p,
                LocalSearch {
                    method: m,
                    iterations: 20,
                },
                &mut Effort::default(),
            );
            assert_eq!(f, f64::INFINITY);
        }
    }
}
