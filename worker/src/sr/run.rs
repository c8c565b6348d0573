//! One `sr` run: rows prepared per dataset (lags, split), the search or a refit, simplification
//! of the hall of fame, the Pareto front of validation error against size, and the result.

use std::collections::BTreeMap;
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::eval::{Data, Evaluator};
use super::expr::{Expr, Func, Node};
use super::format;
use super::gp::{self, GenerationStats, GpSettings, StopReason};
use super::interval::{self, Validity};
use super::local_search::{Effort, LocalSearch, Method, fit_all, fitness};
use super::params::{Split, SrParams};
use super::refine;
use super::simplify::{Simplified, simplify};
use super::tree::Grammar;
use crate::method::{DatasetInput, JobError, Output};
use crate::progress::Ctx;
use crate::rng::Rng;
use crate::spec::SpecError;

/// Error measures of one dataset's rows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FitStats {
    pub rows: usize,
    pub mse: f64,
    pub rmse: f64,
    pub mae: f64,
    /// Coefficient of determination 1 - SSE / SST.
    pub r2: f64,
}

/// Measured and predicted values, for regression plots (Fig. 5.7, 5.8).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Points {
    pub measured: Vec<f64>,
    pub predicted: Vec<f64>,
}

/// The formula's fit on one dataset (one row of Table 5.4 plus errors).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DatasetFit {
    pub dataset_id: String,
    pub name: String,
    /// k1, k2, ... -> calibrated value, for the parameters the formula uses.
    pub parameters: BTreeMap<String, f64>,
    pub train: FitStats,
    pub validation: Option<FitStats>,
    /// Rows held out by `test_fraction`: seen by neither the search nor any fit.
    pub test: Option<FitStats>,
    pub train_points: Points,
    pub validation_points: Points,
    /// (Empty in results stored before held-out test rows existed.)
    #[serde(default)]
    pub test_points: Points,
    /// Each input's range [min, max] over the rows the job used (training and validation).
    /// The formula was checked on this box widened by `validity_margin` of each range on both
    /// sides (`sr::interval`). Empty in results stored before the check existed.
    #[serde(default)]
    pub validity_box: BTreeMap<String, [f64; 2]>,
    /// The formula with these parameters has no pole, sign change of a log/pow/sqrt base or
    /// overflow anywhere in `validity_box` (always true for a searched formula unless
    /// `refuse_invalid` is off; a given formula in refit mode is reported, not refused).
    /// False (not known) in results stored before the check existed.
    #[serde(default)]
    pub valid_on_box: bool,
}

/// The reported formula in every notation (text, LaTeX, sympy, C) with its symbol map.
pub use super::format::Formula;

/// One point of the Pareto front of error against size (Fig. 5.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct ParetoPoint {
    pub nodes: usize,
    /// The size the front is ordered by and `max_nodes` bounds ([`Formula::size`]; 0 in
    /// results stored before it).
    #[serde(default)]
    pub size: usize,
    pub text: String,
    /// The formula in LaTeX (math mode), as `Formula::latex` (empty in results stored before).
    #[serde(default)]
    pub latex: String,
    /// The reported formula (`formula`): the front member the selection rule chose.
    #[serde(default)]
    pub chosen: bool,
    /// Sum of the datasets' MSEs on training rows (thesis Sec. 5.5).
    pub train_fitness: f64,
    /// The same on validation rows (the training value if there are none).
    pub validation_fitness: f64,
    /// Per dataset: k-name -> value.
    pub parameters: Vec<BTreeMap<String, f64>>,
}

/// One training fraction of the sweep (Fig. 5.6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SweepPoint {
    pub train_fraction: f64,
    /// Per dataset, in the order of `datasets`.
    pub train_r2: Vec<f64>,
    pub validation_r2: Vec<f64>,
}

/// How much work the job did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Counts {
    pub generations: usize,
    pub trees_evaluated: u64,
    /// Offspring identical to a parent-population member, whose fit was reused.
    pub duplicates_reused: u64,
    pub local_search_calls: u64,
    pub local_search_evaluations: u64,
    /// Tree nodes x rows evaluated in forward passes (the interpreter's unit of work).
    pub node_evaluations: u64,
    pub elapsed_s: f64,
    /// Rows dropped per dataset: the first max-lag rows and rows with non-finite values.
    pub rows_dropped: Vec<usize>,
}

/// Result of an `sr` job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct SrResult {
    pub formula: Formula,
    pub datasets: Vec<DatasetFit>,
    pub train_fitness: f64,
    pub validation_fitness: Option<f64>,
    pub pareto_front: Vec<ParetoPoint>,
    pub history: Vec<GenerationStats>,
    pub stop: Option<StopReason>,
    pub train_fraction_sweep: Vec<SweepPoint>,
    pub counts: Counts,
    pub settings: SrParams,
    /// The local-search budget actually used (the default when not given).
    pub local_search_iterations: usize,
}

/// One dataset's usable rows: variables (inputs then lags) and target, all rows.
pub(super) struct Prepared {
    pub(super) cols: Vec<Vec<f64>>,
    pub(super) y: Vec<f64>,
    validation_flag: Option<Vec<bool>>,
    dropped: usize,
}

pub(super) fn prepare(p: &SrParams, input: &DatasetInput) -> Result<Prepared, SpecError> {
    let t = &input.table;
    let col = |name: &str, field: &str| -> Result<&[f64], SpecError> {
        t.column(name)
            .ok_or_else(|| SpecError::missing_column(field, &input.id, name))
    };
    let max_lag = p.lags.values().flatten().copied().max().unwrap_or(0);
    let mut sources: Vec<(&[f64], usize)> = Vec::new();
    for (i, name) in p.inputs.iter().enumerate() {
        sources.push((col(name, &format!("params.inputs[{i}]"))?, 0));
    }
    for (name, lags) in &p.lags {
        let c = col(name, &format!("params.lags.{name}"))?;
        sources.extend(lags.iter().map(|&d| (c, d)));
    }
    let target = col(&p.target, "params.target")?;
    let flag = match &p.split {
        Split::Column(c) => Some(col(c, "params.split.column")?),
        _ => None,
    };
    let rows: Vec<usize> = (max_lag..t.rows())
        .filter(|&r| target[r].is_finite() && sources.iter().all(|(c, d)| c[r - d].is_finite()))
        .collect();
    Ok(Prepared {
        cols: sources
            .iter()
            .map(|(c, d)| rows.iter().map(|&r| c[r - d]).collect())
            .collect(),
        y: rows.iter().map(|&r| target[r]).collect(),
        validation_flag: flag.map(|f| rows.iter().map(|&r| f[r] != 0.0).collect()),
        dropped: t.rows() - rows.len(),
    })
}

/// Training and validation row indices among `pool` (ascending row indices) of one prepared
/// dataset.
fn split_rows(
    p: &SrParams,
    d: &Prepared,
    pool: &[usize],
    fraction: f64,
    rng: &mut Rng,
) -> (Vec<usize>, Vec<usize>) {
    if let Some(flag) = &d.validation_flag {
        return pool.iter().partition(|&&r| !flag[r]);
    }
    let n = pool.len();
    let n_train = ((n as f64 * fraction).round() as usize).clamp(1.min(n), n);
    let mut idx = pool.to_vec();
    if p.split == Split::Random {
        rng.shuffle(&mut idx);
    }
    let val = idx.split_off(n_train);
    (idx, val)
}

/// The rows `test_fraction` holds out (ascending) and the others: the last rows for an
/// `ordered` split, seeded random rows otherwise.
pub(super) fn test_rows(p: &SrParams, n: usize, rng: &mut Rng) -> (Vec<usize>, Vec<usize>) {
    let Some(f) = p.test_fraction else {
        return ((0..n).collect(), vec![]);
    };
    let n_test = ((n as f64 * f).round() as usize).min(n);
    let mut idx: Vec<usize> = (0..n).collect();
    if p.split != Split::Ordered {
        rng.shuffle(&mut idx);
        let mut test = idx.split_off(n - n_test);
        idx.sort_unstable();
        test.sort_unstable();
        return (idx, test);
    }
    let test = idx.split_off(n - n_test);
    (idx, test)
}

/// The power of ten the search divides a column by so that its largest magnitude is in
/// [1, 10): the thesis's random constants and parameter starts in [-1, 1] (4.2) are then on the
/// data's scale whatever its units. 1 where the largest magnitude already is in [0.1, 10].
fn decade(max_abs: f64) -> f64 {
    if !max_abs.is_finite() || max_abs == 0.0 || (0.1..=10.0).contains(&max_abs) {
        1.0
    } else {
        10f64.powi(max_abs.log10().floor() as i32)
    }
}

/// A searched tree over inputs `x_i / sx[i]` and target `y / sy` written in the data's own
/// units: every scaled variable becomes `x_i * (1 / sx[i])` and the root is multiplied by `sy`
/// (exact; simplification then folds the factors into neighbouring parameters where it can).
fn unscale(e: &Expr, sx: &[f64], sy: f64) -> Expr {
    let mut nodes = Vec::with_capacity(e.len() + 4);
    for n in &e.nodes {
        nodes.push(*n);
        if let Node::Var(i) = n
            && sx[*i as usize] != 1.0
        {
            nodes.extend([Node::Const(1.0 / sx[*i as usize]), Node::Func(Func::Mul)]);
        }
    }
    if sy != 1.0 {
        nodes.extend([Node::Const(sy), Node::Func(Func::Mul)]);
    }
    Expr::new(nodes)
}

/// Boxes and magnitude limit of each dataset's `pool` rows.
fn validity_of(prepared: &[Prepared], pools: &[Vec<usize>]) -> Validity {
    let boxed: Vec<(Vec<Vec<f64>>, Vec<f64>)> = prepared
        .iter()
        .zip(pools)
        .map(|(d, pool)| {
            (
                d.cols
                    .iter()
                    .map(|c| pool.iter().map(|&r| c[r]).collect())
                    .collect(),
                pool.iter().map(|&r| d.y[r]).collect(),
            )
        })
        .collect();
    Validity::new(
        &boxed
            .iter()
            .map(|(c, y)| (c.iter().map(Vec::as_slice).collect(), y.as_slice()))
            .collect::<Vec<_>>(),
    )
}

fn data(d: &Prepared, rows: &[usize]) -> Data {
    let refs: Vec<&[f64]> = d.cols.iter().map(Vec::as_slice).collect();
    Data::select(&refs, &d.y, rows)
}

pub(super) fn stats(y: &[f64], f: &[f64]) -> FitStats {
    let n = y.len().max(1) as f64;
    let mean = y.iter().sum::<f64>() / n;
    let sse: f64 = y.iter().zip(f).map(|(a, b)| (a - b) * (a - b)).sum();
    let sst: f64 = y.iter().map(|a| (a - mean) * (a - mean)).sum();
    let mse = sse / n;
    FitStats {
        rows: y.len(),
        mse,
        rmse: mse.sqrt(),
        mae: y.iter().zip(f).map(|(a, b)| (a - b).abs()).sum::<f64>() / n,
        r2: if sst > 0.0 { 1.0 - sse / sst } else { f64::NAN },
    }
}

fn named(e: &Expr, params: &[f64]) -> BTreeMap<String, f64> {
    e.params_used()
        .iter()
        .map(|&k| (format!("k{}", k + 1), params[k as usize]))
        .collect()
}

/// Refit mode: the given formula's parameters from `starts` starts (the first at `initial` if
/// given, the others random in [-1, 1]), the best kept per dataset (LM polishes after NM).
fn refit(
    p: &SrParams,
    e: &Expr,
    train: &[Data],
    seed: u64,
    starts: u64,
    initial: Option<&[f64]>,
) -> (Vec<Vec<f64>>, f64, Effort) {
    let ls = LocalSearch {
        method: p.local_search,
        iterations: p.iterations().max(50),
    };
    let mut effort = Effort::default();
    let mut ev = Evaluator::new();
    let mut best: Vec<Vec<f64>> = Vec::new();
    for (i, d) in train.iter().enumerate() {
        // Room for the two linear-scaling parameters a simplified formula may still carry.
        let width = p.max_params + 2;
        let mut best_d = (f64::INFINITY, vec![0.0; width]);
        for s in 0..starts {
            let mut rng = Rng::derive(seed, &[0x5EF1, i as u64, s]);
            let mut start: Vec<f64> = (0..width).map(|_| rng.range(-1.0, 1.0)).collect();
            if let (0, Some(init)) = (s, initial) {
                start[..init.len().min(width)].copy_from_slice(&init[..init.len().min(width)]);
            }
            let mut ps = vec![start];
            let mut f = fit_all(
                &mut ev,
                e,
                std::slice::from_ref(d),
                &mut ps,
                ls,
                &mut effort,
            );
            if ls.method == Method::NelderMead && f.is_finite() {
                let lm = LocalSearch {
                    method: Method::LevenbergMarquardt,
                    iterations: 100,
                };
                f = fit_all(
                    &mut ev,
                    e,
                    std::slice::from_ref(d),
                    &mut ps,
                    lm,
                    &mut effort,
                );
            }
            if f < best_d.0 {
                best_d = (f, ps.remove(0));
            }
        }
        best.push(best_d.1);
    }
    let f = fitness(&mut ev, e, train, &best);
    (best, f, effort)
}

/// The Pareto front of validation error against size of `scored` (sorted by size, then error)
/// and the index in it of the reported formula: the smallest whose error exceeds the best's by
/// at most `margin(i, best)` (an absolute margin for front member i, e.g. a standard error)
/// or the relative `tolerance`, whichever is wider. Errors below `floor` (the targets' scale at
/// f64 precision, [`Data::mse_floor`]) are equal: rounding does not decide between an exact
/// formula and a larger one.
fn pareto_choice<T>(
    scored: Vec<(T, f64)>,
    size: impl Fn(&T) -> usize,
    floor: f64,
    tolerance: f64,
    mut margin: impl FnMut(&[(T, f64)], usize, usize) -> f64,
) -> (Vec<(T, f64)>, usize) {
    let eff = |v: f64| v.max(floor);
    let mut front: Vec<(T, f64)> = Vec::new();
    for (s, v) in scored {
        if front.last().is_none_or(|(_, best)| eff(v) < eff(*best)) {
            if front.last().is_some_and(|(f, _)| size(f) == size(&s)) {
                front.pop();
            }
            front.push((s, v));
        }
    }
    // the front's errors fall with size: its last member is the best
    let best = front.len() - 1;
    let min_val = eff(front[best].1);
    let chosen = (0..front.len())
        .find(|&i| {
            let allowed = (min_val * tolerance).max(margin(&front, i, best));
            eff(front[i].1) <= min_val + allowed + 1e-300
        })
        .expect("front holds the minimum");
    (front, chosen)
}

/// The standard error of the difference between two formulas' validation errors (sums of
/// per-dataset MSEs), from their paired squared residuals: sqrt(sum_d var_k(r_a,k - r_b,k) /
/// n_d), with `a` and `b` per dataset the squared residuals of each row. Selecting the smallest
/// formula within one such error of the best is the one-standard-error rule of
/// cross-validated model choice (Breiman et al. 1984; Hastie, Tibshirani and Friedman, The
/// Elements of Statistical Learning, 2nd ed., sec. 7.10): a difference the validation rows
/// cannot resolve does not buy a larger formula.
pub(super) fn paired_standard_error(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(ra, rb)| {
            let n = ra.len();
            if n < 2 {
                return 0.0;
            }
            let d = || ra.iter().zip(rb).map(|(x, y)| x - y);
            let mean = d().sum::<f64>() / n as f64;
            let var = d().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1) as f64;
            var / n as f64
        })
        .sum::<f64>()
        .sqrt()
}

/// Squared residuals per dataset of `e` with per-dataset `params` on `datasets`.
fn squared_residuals(
    ev: &mut Evaluator,
    e: &Expr,
    params: &[Vec<f64>],
    datasets: &[Data],
) -> Vec<Vec<f64>> {
    let mut f = Vec::new();
    datasets
        .iter()
        .zip(params)
        .map(|(d, p)| {
            ev.predict(e, d, p, &mut f);
            d.y()
                .iter()
                .zip(&f)
                .map(|(y, f)| (y - f) * (y - f))
                .collect()
        })
        .collect()
}

/// What the final refit of a front member is judged by: validation error within the
/// selection rule's margin of the formula it came from, and validity over the box.
struct Judge<'a> {
    p: &'a SrParams,
    validity: &'a Validity,
    val: &'a [Data],
    floor: f64,
}

impl Judge<'_> {
    /// The formula `s` (validation fitness `v`) refitted from several starts
    /// ([`refine::multistart`], kept if its training fitness is lower and it is valid) and the
    /// chain of its accepted near-neutral prunings ([`refine::prune`]): a pruned formula is
    /// accepted if it is valid over the box (with `refuse_invalid`) and its validation fitness
    /// exceeds the refitted formula's by at most `selection_tolerance` (relative) or
    /// `selection_standard_errors` paired standard errors, whichever is wider, errors below the
    /// floor equal (as in [`pareto_choice`]); or, whatever the validation rows say, if
    /// Schwarz's criterion on the training rows prefers it ([`schwarz_prefers_smaller`]): a
    /// part the training fit does not need is not kept on the strength of a validation gain
    /// of about one standard error, which chance gives a distractor one time in six.
    #[allow(clippy::too_many_arguments)]
    fn refine(
        &self,
        ev: &mut Evaluator,
        s: &Simplified,
        v: f64,
        train: &[Data],
        seed: u64,
        key: u64,
        stop: &dyn Fn() -> bool,
    ) -> Refined {
        let valid = |c: &Simplified| {
            !self.p.refuse_invalid || self.validity.check(&c.expr, &c.params).is_ok()
        };
        let mut base = (s.clone(), v);
        let ms = refine::multistart(ev, &s.expr, &s.params, train, seed, key, 4);
        if ms.fitness < s.fitness && valid(&ms) {
            let vm = fitness(ev, &ms.expr, self.val, &ms.params);
            if vm.is_finite() {
                base = (ms, vm);
            }
        }
        let eff = |x: f64| x.max(self.floor);
        let base_res = squared_residuals(ev, &base.0.expr, &base.0.params, self.val);
        let (tol, se) = (self.p.selection_tolerance, self.p.selection_standard_errors);
        let train_floor: f64 = train.iter().map(Data::mse_floor).sum();
        let train_rows: usize = train.iter().map(Data::rows).sum();
        let mut accept = |ev: &mut Evaluator, c: &Simplified| {
            if !valid(c) {
                return false;
            }
            let removed =
                base.0.expr.params_used().len() as f64 - c.expr.params_used().len() as f64;
            if schwarz_prefers_smaller(
                train_rows,
                (removed * train.len() as f64).max(1.0),
                base.0.fitness.max(train_floor),
                c.fitness.max(train_floor),
            ) {
                return true;
            }
            let vc = fitness(ev, &c.expr, self.val, &c.params);
            if !vc.is_finite() {
                return false;
            }
            let mut margin = tol * eff(base.1);
            if se > 0.0 {
                let res = squared_residuals(ev, &c.expr, &c.params, self.val);
                margin = margin.max(se * paired_standard_error(&res, &base_res));
            }
            eff(vc) <= eff(base.1) + margin + 1e-300
        };
        let chain = refine::prune(ev, &base.0, train, seed, key, &mut accept, stop)
            .into_iter()
            .map(|c| {
                let vc = fitness(ev, &c.expr, self.val, &c.params);
                (c, vc)
            })
            .collect();
        Refined {
            member: s.clone(),
            base,
            chain,
        }
    }
}

/// Whether Schwarz's criterion (BIC, n ln(MSE) + k ln(n) for Gaussian errors) prefers the
/// smaller of two nested fits on `rows` training rows: the larger one's `extra` parameters
/// (at least 1: every pruning removes structure) must lower n ln(MSE) by more than
/// `extra` ln(n). `mse_larger` and `mse_smaller` are the fits' training errors (floored).
fn schwarz_prefers_smaller(rows: usize, extra: f64, mse_larger: f64, mse_smaller: f64) -> bool {
    let n = rows.max(1) as f64;
    n * (mse_smaller / mse_larger).ln() <= extra * n.ln()
}

/// A front member after [`Judge::refine`]: the member, the member or its better refit, with validation
/// fitness, and its accepted prunings in order.
struct Refined {
    member: Simplified,
    base: (Simplified, f64),
    chain: Vec<(Simplified, f64)>,
}

/// One `sr` run: the search (or the refit), simplification, the front and the choice; with
/// `bound` the reported formula is the front's best of at most that size instead of the
/// selection rule's (`folds` chooses the bound by cross-validation).
pub(super) fn run_bounded(
    p: &SrParams,
    inputs: &[DatasetInput],
    seed: u64,
    ctx: &Ctx,
    bound: Option<usize>,
) -> Result<Output<SrResult>, JobError> {
    let start = Instant::now();
    let names = p.variable_names();
    let prepared: Vec<Prepared> = inputs
        .iter()
        .map(|d| prepare(p, d))
        .collect::<Result<_, _>>()?;
    let mut train = Vec::new();
    let mut val = Vec::new();
    let mut test = Vec::new();
    let mut split_idx = Vec::new();
    let mut pools = Vec::new();
    for (i, (d, input)) in prepared.iter().zip(inputs).enumerate() {
        let (pool, te) = test_rows(p, d.y.len(), &mut Rng::derive(seed, &[0x7E57, i as u64]));
        let mut rng = Rng::derive(seed, &[0x5917, i as u64]);
        let (tr, va) = split_rows(p, d, &pool, p.train_fraction, &mut rng);
        let field = if matches!(p.split, Split::Column(_)) {
            "params.split.column"
        } else {
            "params.train_fraction"
        };
        if tr.len() < 2 {
            return Err(SpecError::new(
                field,
                format!(
                    "dataset {} has {} training rows; at least 2 needed",
                    input.id,
                    tr.len()
                ),
            )
            .into());
        }
        train.push(data(d, &tr));
        val.push(data(d, &va));
        test.push(data(d, &te));
        split_idx.push((tr, va));
        pools.push(pool);
    }
    // The box of each dataset's rows the job uses (training and validation; not the test rows),
    // reported. The search's trees and the final candidates (simplified, refined, pruned) must
    // be valid on it widened by `validity_margin` (`guard`; the same box for a margin of 0).
    let validity = validity_of(&prepared, &pools);
    let guard = validity.widened(p.validity_margin);
    // Scale-free search: columns divided by powers of ten (`decade`), common to all datasets
    // (one structure); the found trees are written back in the data's units (`unscale`).
    let max_abs = |f: &dyn Fn(&Prepared) -> &[f64]| {
        prepared
            .iter()
            .zip(&pools)
            .flat_map(|(d, pool)| pool.iter().map(move |&r| f(d)[r].abs()))
            .fold(0.0, f64::max)
    };
    let sx: Vec<f64> = (0..names.len())
        .map(|i| decade(max_abs(&|d| &d.cols[i])))
        .collect();
    let sy = decade(max_abs(&|d| &d.y));
    let rescaled = sx.iter().any(|&s| s != 1.0) || sy != 1.0;
    let scaled_prepared: Option<Vec<Prepared>> = rescaled.then(|| {
        prepared
            .iter()
            .map(|d| Prepared {
                cols: d
                    .cols
                    .iter()
                    .zip(&sx)
                    .map(|(c, s)| c.iter().map(|v| v / s).collect())
                    .collect(),
                y: d.y.iter().map(|v| v / sy).collect(),
                validation_flag: None,
                dropped: 0,
            })
            .collect()
    });
    let search_prepared = scaled_prepared.as_deref().unwrap_or(&prepared);
    let has_validation = val.iter().all(|d| d.rows() > 0);
    let datasets = train.len();
    let mut ev = Evaluator::new();

    // Search (or the given formula), then the candidates: one per tree size.
    let (candidates, history, stop, mut counts) = if let Some(text) = &p.formula {
        let e = format::parse(text, &names, p.max_params)
            .map_err(|e| SpecError::new("params.formula", e.to_string()))?;
        ctx.report_now(0.0, "fitting", "fitting the given formula", &[]);
        let initial: Option<Vec<f64>> = p.formula_parameters.as_ref().map(|m| {
            let mut v = vec![0.0; p.max_params];
            for (k, value) in m {
                // Keys are k1..k_max (validated).
                if let Some(i) = k.strip_prefix('k').and_then(|n| n.parse::<usize>().ok()) {
                    v[i - 1] = *value;
                }
            }
            v
        });
        let (params, f, effort) = refit(p, &e, &train, seed, 8, initial.as_deref());
        ctx.check()?;
        let ind = gp::Individual {
            expr: e,
            params,
            fitness: f,
            valid: true,
        };
        let counts = Counts {
            generations: 0,
            trees_evaluated: 1,
            duplicates_reused: 0,
            local_search_calls: effort.calls,
            local_search_evaluations: effort.evaluations,
            node_evaluations: 0,
            elapsed_s: 0.0,
            rows_dropped: vec![],
        };
        (vec![ind], vec![], None, counts)
    } else {
        let settings = GpSettings {
            grammar: Grammar::new(&p.function_set(), names.len(), p.max_params)
                .with_weighted_variables(p.weighted_variables),
            population: p.population,
            generations: p.generations,
            max_nodes: p.max_nodes,
            initial_max_depth: p.initial_max_depth,
            local_search: LocalSearch {
                method: p.local_search,
                iterations: p.iterations(),
            },
            tournament_size: p.tournament_size,
            elite: p.elite,
            p_crossover: p.crossover_probability,
            p_point_mutation: p.point_mutation_probability,
            time_limit_s: p.time_limit_s,
            target_mse: p.target_mse.map(|t| t / (sy * sy)),
            linear_scaling: p.linear_scaling,
            validity: p
                .refuse_invalid
                .then(|| validity_of(search_prepared, &pools).widened(p.validity_margin)),
            names: names.clone(),
        };
        let search: Vec<Data> = match p.search_rows {
            Some(max) => split_idx
                .iter()
                .zip(search_prepared)
                .enumerate()
                .map(|(i, ((tr, _), d))| {
                    let mut rows = tr.clone();
                    if rows.len() > max {
                        Rng::derive(seed, &[0x5EA2, i as u64]).shuffle(&mut rows);
                        rows.truncate(max);
                        rows.sort_unstable();
                    }
                    data(d, &rows)
                })
                .collect(),
            None => split_idx
                .iter()
                .zip(search_prepared)
                .map(|((tr, _), d)| data(d, tr))
                .collect(),
        };
        let out = gp::evolve(&settings, &search, seed, ctx)?;
        let n = settings.grammar.params;
        let hof = out.hall_of_fame.into_iter().flatten().map(|mut ind| {
            if p.linear_scaling {
                ind.expr = gp::scaled(&ind.expr, n);
            }
            if rescaled {
                ind.expr = unscale(&ind.expr, &sx, sy);
            }
            ind
        });
        let counts = Counts {
            generations: out.history.len().saturating_sub(1),
            trees_evaluated: out.trees_evaluated,
            duplicates_reused: out.duplicates_reused,
            local_search_calls: out.effort.calls,
            local_search_evaluations: out.effort.evaluations,
            node_evaluations: out.node_evaluations,
            elapsed_s: 0.0,
            rows_dropped: vec![],
        };
        (hof.collect::<Vec<_>>(), out.history, Some(out.stop), counts)
    };
    if candidates.is_empty() {
        return Err(JobError::Failed(
            "no tree gave finite values on the training rows".into(),
        ));
    }

    // Simplify every candidate (in parallel, deterministic), then the Pareto front.
    ctx.report_now(
        0.95,
        "simplifying",
        format!("simplifying {} candidates", candidates.len()),
        &[],
    );
    let simplified: Vec<Simplified> = if p.formula.is_some() {
        candidates
            .iter()
            .map(|c| Simplified {
                expr: c.expr.clone(),
                params: c.params.clone(),
                fitness: c.fitness,
            })
            .collect()
    } else {
        candidates
            .par_iter()
            .map_init(Evaluator::new, |ev, c| {
                if ctx.is_cancelled() {
                    return Simplified {
                        expr: c.expr.clone(),
                        params: c.params.clone(),
                        fitness: c.fitness,
                    };
                }
                simplify(
                    ev,
                    &c.expr,
                    &c.params,
                    &train,
                    p.simplify_tolerance,
                    &|| ctx.is_cancelled(),
                )
            })
            .collect()
    };
    ctx.check()?;
    let val_or_train = if has_validation { &val } else { &train };
    let mut scored: Vec<(Simplified, f64)> = simplified
        .into_iter()
        .map(|s| (fitness(&mut ev, &s.expr, val_or_train, &s.params), s))
        .map(|(v, s)| (s, v))
        .collect();
    scored.retain(|(s, v)| s.fitness.is_finite() && v.is_finite());
    if scored.is_empty() {
        return Err(JobError::Failed(
            "no formula gave finite values on the validation rows".into(),
        ));
    }
    if p.formula.is_none() && p.refuse_invalid {
        // Simplification refits: keep only formulas still valid over the widened box.
        scored.retain(|(s, _)| guard.check(&s.expr, &s.params).is_ok());
        if scored.is_empty() {
            return Err(JobError::Failed(format!(
                "no formula found is valid on the inputs' observed box widened by validity_margin = {} of each range; a smaller margin or refuse_invalid: false allows them",
                p.validity_margin
            )));
        }
    }
    let by_size = |a: &(Simplified, f64), b: &(Simplified, f64)| {
        a.0.expr
            .complexity()
            .cmp(&b.0.expr.complexity())
            .then(a.1.total_cmp(&b.1))
    };
    scored.sort_by(by_size);
    let floor: f64 = val_or_train.iter().map(Data::mse_floor).sum();
    // Accepted prunings: a formula -> the end of its pruning chain (`Judge::refine`).
    let mut pruned_to: Vec<(Simplified, (Simplified, f64))> = Vec::new();
    if p.formula.is_none() {
        // The front's members refitted from several starts and pruned of near-neutral parts
        // (`refine`); the results join the candidates and the front is formed again.
        let (front, _) = pareto_choice(
            scored.clone(),
            |s| s.expr.complexity(),
            floor,
            0.0,
            |_, _, _| 0.0,
        );
        ctx.report_now(
            0.97,
            "simplifying",
            format!("refitting {} front members", front.len()),
            &[],
        );
        let judge = Judge {
            p,
            validity: &guard,
            val: val_or_train,
            floor,
        };
        let refined: Vec<Refined> = front
            .par_iter()
            .enumerate()
            .map_init(Evaluator::new, |ev, (i, (s, v))| {
                judge.refine(ev, s, *v, &train, seed, i as u64, &|| ctx.is_cancelled())
            })
            .collect();
        ctx.check()?;
        for r in refined {
            if let Some(last) = r.chain.last() {
                pruned_to.push((r.base.0.clone(), last.clone()));
                pruned_to.push((r.member.clone(), last.clone()));
                for c in &r.chain[..r.chain.len() - 1] {
                    pruned_to.push((c.0.clone(), last.clone()));
                }
            }
            scored.push(r.base);
            scored.extend(r.chain);
        }
        scored.sort_by(by_size);
    }
    let (mut front, mut chosen) = {
        let se = p.selection_standard_errors;
        let mut residuals: BTreeMap<usize, Vec<Vec<f64>>> = BTreeMap::new();
        let mut of = |front: &[(Simplified, f64)], i: usize| {
            residuals
                .entry(i)
                .or_insert_with(|| {
                    let s = &front[i].0;
                    squared_residuals(&mut ev, &s.expr, &s.params, val_or_train)
                })
                .clone()
        };
        pareto_choice(
            scored,
            |s| s.expr.complexity(),
            floor,
            p.selection_tolerance,
            |front, i, best| {
                if se > 0.0 {
                    se * paired_standard_error(&of(front, i), &of(front, best))
                } else {
                    0.0
                }
            },
        )
    };
    // The chosen formula's accepted pruning is reported instead (or the front member that
    // dominates it): the simple formula the data supports.
    if let Some((_, (to, vt))) = pruned_to.iter().find(|(from, _)| *from == front[chosen].0) {
        let eff = |v: f64| v.max(floor);
        let n = to.expr.complexity();
        match (0..front.len())
            .find(|&j| front[j].0.expr.complexity() <= n && eff(front[j].1) <= eff(*vt))
        {
            Some(j) => chosen = j,
            None => {
                // Not dominated: it takes its size's place on the front.
                front.retain(|(s, _)| s.expr.complexity() != n);
                chosen = front.partition_point(|(s, _)| s.expr.complexity() < n);
                front.insert(chosen, (to.clone(), *vt));
            }
        }
    }
    if let Some(b) = bound {
        chosen = front
            .iter()
            .rposition(|(s, _)| s.expr.complexity() <= b)
            .unwrap_or(0);
    }
    let (best, best_val) = front[chosen].clone();

    // Per-dataset fits of the chosen formula.
    let mut fits = Vec::new();
    for (i, input) in inputs.iter().enumerate() {
        let ps = &best.params[i];
        let (mut ft, mut fv, mut fx) = (vec![], vec![], vec![]);
        ev.predict(&best.expr, &train[i], ps, &mut ft);
        ev.predict(&best.expr, &val[i], ps, &mut fv);
        ev.predict(&best.expr, &test[i], ps, &mut fx);
        let validity_box = names
            .iter()
            .zip(&validity.boxes[i])
            .map(|(n, b)| (n.clone(), [b.lo, b.hi]))
            .collect();
        fits.push(DatasetFit {
            dataset_id: input.id.clone(),
            name: input.name.clone(),
            parameters: named(&best.expr, ps),
            train: stats(train[i].y(), &ft),
            validation: (val[i].rows() > 0).then(|| stats(val[i].y(), &fv)),
            test: (test[i].rows() > 0).then(|| stats(test[i].y(), &fx)),
            train_points: Points {
                measured: train[i].y().to_vec(),
                predicted: ft,
            },
            validation_points: Points {
                measured: val[i].y().to_vec(),
                predicted: fv,
            },
            test_points: Points {
                measured: test[i].y().to_vec(),
                predicted: fx,
            },
            validity_box,
            valid_on_box: interval::bounds(&best.expr, &validity.boxes[i], ps, f64::INFINITY)
                .is_ok(),
        });
    }

    // Training-fraction sweep (Fig. 5.6).
    let mut sweep = Vec::new();
    for (j, &frac) in p.train_fractions.iter().flatten().enumerate() {
        ctx.check()?;
        let mut point = SweepPoint {
            train_fraction: frac,
            train_r2: vec![],
            validation_r2: vec![],
        };
        for (i, d) in prepared.iter().enumerate() {
            let mut rng = Rng::derive(seed, &[0x5EE9, j as u64, i as u64]);
            let pr = SrParams {
                split: Split::Random,
                ..p.clone()
            };
            let flagless = Prepared {
                cols: d.cols.clone(),
                y: d.y.clone(),
                validation_flag: None,
                dropped: 0,
            };
            let (tr, va) = split_rows(&pr, &flagless, &pools[i], frac, &mut rng);
            let (dt, dv) = (data(d, &tr), data(d, &va));
            let (ps, _, _) = refit(
                p,
                &best.expr,
                std::slice::from_ref(&dt),
                seed ^ j as u64,
                4,
                Some(&best.params[i]),
            );
            let (mut ft, mut fv) = (vec![], vec![]);
            ev.predict(&best.expr, &dt, &ps[0], &mut ft);
            ev.predict(&best.expr, &dv, &ps[0], &mut fv);
            point.train_r2.push(stats(dt.y(), &ft).r2);
            point.validation_r2.push(if dv.rows() > 0 {
                stats(dv.y(), &fv).r2
            } else {
                f64::NAN
            });
        }
        sweep.push(point);
    }

    let formula = format::formula(&best.expr, &names);
    let pareto_front = front
        .iter()
        .enumerate()
        .map(|(i, (s, v))| ParetoPoint {
            nodes: s.expr.len(),
            size: s.expr.complexity(),
            text: format::text(&s.expr, &names),
            latex: format::latex(&s.expr, &names),
            chosen: i == chosen,
            train_fitness: s.fitness,
            validation_fitness: *v,
            parameters: (0..datasets)
                .map(|i| named(&s.expr, &s.params[i]))
                .collect(),
        })
        .collect();
    counts.elapsed_s = start.elapsed().as_secs_f64();
    counts.rows_dropped = prepared.iter().map(|d| d.dropped).collect();
    let result = SrResult {
        formula,
        datasets: fits,
        train_fitness: best.fitness,
        validation_fitness: has_validation.then_some(best_val),
        pareto_front,
        history,
        stop,
        train_fraction_sweep: sweep,
        counts,
        settings: p.clone(),
        local_search_iterations: p.iterations(),
    };
    ctx.report_now(
        1.0,
        "done",
        format!("best formula: {}", result.formula.text),
        &[("train_fitness", result.train_fitness)],
    );
    Ok(Output::new(result))
}

/// Evaluates a formula (text syntax) with the given parameters (`k1` -> value) on every row of
/// `table`, reading the inputs by name: a found model applied to new data, or one engine's
/// parameters on another engine's data (portability, Fig. 5.9). Lagged inputs are not built.
pub fn predict(
    formula: &str,
    inputs: &[String],
    parameters: &BTreeMap<String, f64>,
    table: &crate::table::Table,
) -> Result<Vec<f64>, SpecError> {
    let none = BTreeMap::new();
    super::eval::predict_table(formula, inputs, parameters, &none, table, "table")
        .map(|p| p.predicted)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn no_margin<T>(_: &[T], _: usize, _: usize) -> f64 {
        0.0
    }

    #[test]
    fn schwarz_charges_log_n_per_parameter() {
        // 210 rows: one parameter is worth ln(210) = 5.347 in n ln(MSE), a ratio of
        // exp(5.347 / 210) = 1.02579 in the MSE.
        assert!(schwarz_prefers_smaller(210, 1.0, 1.0, 1.0257));
        assert!(!schwarz_prefers_smaller(210, 1.0, 1.0, 1.0259));
        // Two parameters: the square of that ratio, 1.05225.
        assert!(schwarz_prefers_smaller(210, 2.0, 1.0, 1.0522));
        assert!(!schwarz_prefers_smaller(210, 2.0, 1.0, 1.0524));
        // Equal errors (e.g. both at the floor): the smaller fit.
        assert!(schwarz_prefers_smaller(90, 1.0, 1e-30, 1e-30));
    }

    /// An exact 15-node formula at 2.2e-32 against a 21-node one at 1.6e-32, both
    /// rounding on a target of scale 1: the smaller is reported. Above the floor the relative
    /// tolerance decides as before.
    #[test]
    fn errors_below_the_precision_floor_are_equal_in_selection() {
        let y: Vec<f64> = (0..90).map(|i| 1.0 + (i as f64 * 0.37).sin()).collect();
        let x = vec![0.0; 90];
        let d = Data::new(&[&x], &y);
        let floor = d.mse_floor();
        assert!(floor > 2.2e-32 && floor < 1e-26, "{floor}");
        let scored = vec![("a", 0.3), ("b", 2.2e-32), ("c", 1.6e-32), ("d", 1e-33)];
        let size = |s: &&str| s.as_bytes()[0] as usize;
        let (front, i) = pareto_choice(scored.clone(), size, floor, 0.01, no_margin);
        assert_eq!(front.iter().map(|f| f.0).collect::<Vec<_>>(), ["a", "b"]);
        assert_eq!(front[i].0, "b");
        // Without the floor (as before) the rounding decided for the larger formula.
        let (front, i) = pareto_choice(scored, size, 0.0, 0.01, no_margin);
        assert_eq!(front[i].0, "d");
        // Errors well above the floor: unchanged, the smallest within 1 %.
        let scored = vec![("a", 0.3), ("b", 0.1005), ("c", 0.1), ("d", 0.05)];
        let (front, i) = pareto_choice(scored, size, floor, 0.01, no_margin);
        assert_eq!(front.len(), 4);
        assert_eq!(front[i].0, "d");
        let scored = vec![("a", 0.3), ("b", 0.1005), ("c", 0.1)];
        let (front, i) = pareto_choice(scored, size, floor, 0.01, no_margin);
        assert_eq!(front[i].0, "b");
        // The floor scales with the target: y * 1e6 lifts it by 1e12.
        let big: Vec<f64> = y.iter().map(|v| v * 1e6).collect();
        let db = Data::new(&[&x], &big);
        assert!((db.mse_floor() / floor - 1e12).abs() < 1e-3);
    }

    /// The one-standard-error rule on hand-made residuals of two front members, a 5-node and a
    /// 9-node formula, on 90 validation rows. Noisy rows (unit noise, the small formula off by
    /// 0.1 noise-like per row): 2 % worse, within one standard error, so the small one is
    /// reported (the 1 % tolerance alone reported the large one). Noise-free rows where the
    /// small formula is biased by 1e-3: consistently worse, so the large one is reported.
    #[test]
    fn a_difference_within_one_standard_error_does_not_buy_a_larger_formula() {
        let mut rng = Rng::new(4);
        let noise: Vec<f64> = (0..90).map(|_| rng.normal()).collect();
        let wobble: Vec<f64> = (0..90).map(|_| 0.1 * rng.normal()).collect();
        let choose = |small: Vec<f64>, big: Vec<f64>, se: f64| {
            let mse = |r: &[f64]| r.iter().sum::<f64>() / r.len() as f64;
            let residuals = [vec![small.clone()], vec![big.clone()]];
            let scored = vec![(5usize, mse(&small)), (9, mse(&big))];
            let (front, i) = pareto_choice(
                scored,
                |s| *s,
                0.0,
                0.01,
                |_, i, b| se * paired_standard_error(&residuals[i], &residuals[b]),
            );
            assert_eq!(front.len(), 2, "{front:?}");
            front[i].0
        };
        let big: Vec<f64> = noise.iter().map(|e| e * e).collect();
        // scaled so the small formula is exactly 2 % worse
        let raw: Vec<f64> = noise
            .iter()
            .zip(&wobble)
            .map(|(e, w)| (e + w) * (e + w))
            .collect();
        let ratio = 1.02 * big.iter().sum::<f64>() / raw.iter().sum::<f64>();
        let small: Vec<f64> = raw.iter().map(|r| r * ratio).collect();
        let se = paired_standard_error(std::slice::from_ref(&small), std::slice::from_ref(&big));
        let gap = (small.iter().sum::<f64>() - big.iter().sum::<f64>()) / 90.0;
        assert!(
            gap < se,
            "the 2 % gap {gap} is within one standard error {se}"
        );
        assert_eq!(choose(small.clone(), big.clone(), 1.0), 5);
        assert_eq!(choose(small, big, 0.0), 9, "the tolerance alone");
        let exact: Vec<f64> = noise.iter().map(|e| (1e-9 * e).powi(2)).collect();
        let biased: Vec<f64> = noise.iter().map(|e| (1e-9 * e + 1e-3).powi(2)).collect();
        assert_eq!(choose(biased, exact, 1.0), 9);
    }

    /// A fit stored before held-out test rows and the validity check existed (no
    /// `test_points`, `validity_box`, `valid_on_box`) still reads back as the type.
    #[test]
    fn a_fit_stored_before_the_validity_fields_reads_back() {
        let stats = FitStats {
            rows: 3,
            mse: 0.5,
            rmse: 0.5f64.sqrt(),
            mae: 0.4,
            r2: 0.9,
        };
        let fit = DatasetFit {
            dataset_id: "ds_1".into(),
            name: "bench".into(),
            parameters: BTreeMap::from([("k1".into(), 2.0)]),
            train: stats.clone(),
            validation: Some(stats),
            test: None,
            train_points: Points {
                measured: vec![1.0, 2.0],
                predicted: vec![1.1, 1.9],
            },
            validation_points: Points::default(),
            test_points: Points::default(),
            validity_box: BTreeMap::new(),
            valid_on_box: false,
        };
        let mut v = serde_json::to_value(&fit).unwrap();
        for key in ["test_points", "validity_box", "valid_on_box"] {
            v.as_object_mut().unwrap().remove(key).unwrap();
        }
        let back: DatasetFit = serde_json::from_value(v).unwrap();
        assert_eq!(back, fit);
    }
}
