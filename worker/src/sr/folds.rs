//! k-fold cross-validated choice of the formula's size (`folds`): one validation split of a
//! few hundred rows is a fragile basis for choosing between formulas. The search runs once per
//! fold on the other folds' rows; each fold's Pareto front (training error against size)
//! predicts the fold's own rows, which gives the cross-validated error of "the best formula
//! of size at most s" for every size bound s. The bound is chosen by the one-standard-error rule
//! (as the single-split selection), and the search on all rows reports its best formula within
//! that bound. The search itself must not see the rows that judge it: scoring the fronts of a
//! search on all rows by refitting their parameters per fold favours structures fitted to the
//! noise of the very rows they are scored on (tried: it chose a distractor column's term).
//! Hastie, Tibshirani and Friedman, The Elements of Statistical Learning, 2nd ed., 7.10.

use std::collections::BTreeMap;
use std::sync::Arc;

use super::eval::Data;
use super::params::{Split, SrParams};
use super::run::{Points, Prepared, SrResult, paired_standard_error, prepare, run_bounded, stats};
use crate::method::{DatasetInput, JobError, Output};
use crate::progress::{Ctx, Stage};
use crate::rng::Rng;
use crate::spec::SpecError;
use crate::table::Table;

/// Rows `rows` of one dataset's usable rows (`run::prepare`: inputs, target) as a dataset named
/// like `d`, with the job's column names.
fn subset(p: &SrParams, d: &DatasetInput, usable: &Prepared, rows: &[usize]) -> DatasetInput {
    let mut cols: Vec<(String, Vec<f64>)> = p
        .inputs
        .iter()
        .zip(&usable.cols)
        .map(|(n, c)| (n.clone(), rows.iter().map(|&r| c[r]).collect()))
        .collect();
    cols.push((
        p.target.clone(),
        rows.iter().map(|&r| usable.y[r]).collect(),
    ));
    DatasetInput {
        id: d.id.clone(),
        name: d.name.clone(),
        kind: d.kind,
        meta: d.meta.clone(),
        table: Arc::new(Table::from_columns(cols)),
    }
}

/// One fold's front: each member's size and, per dataset, its predictions of the fold's rows.
struct FoldFront {
    /// (size, per dataset the fold's rows measured and predicted), ascending in size.
    members: Vec<(usize, Vec<Points>)>,
}

impl FoldFront {
    /// Predictions of the best member of size at most `bound` (the front's error falls
    /// with size), if any.
    fn within(&self, bound: usize) -> Option<&[Points]> {
        self.members
            .iter()
            .rev()
            .find(|(n, _)| *n <= bound)
            .map(|(_, m)| m.as_slice())
    }
}

/// Runs an `sr` job with `folds` = k (see the module doc).
pub fn run(
    p: &SrParams,
    k: usize,
    inputs: &[DatasetInput],
    seed: u64,
    ctx: &Ctx,
) -> Result<Output<SrResult>, JobError> {
    let start = std::time::Instant::now();
    // Without lags (refused with folds) a dataset's usable rows are its rows with finite
    // inputs and target.
    let rows: Vec<Prepared> = inputs
        .iter()
        .map(|d| prepare(p, d))
        .collect::<Result<_, _>>()?;
    // The same held-out test rows as the final run draws (`run::test_rows`).
    let pools: Vec<Vec<usize>> = rows
        .iter()
        .enumerate()
        .map(|(i, r)| {
            super::run::test_rows(p, r.y.len(), &mut Rng::derive(seed, &[0x7E57, i as u64])).0
        })
        .collect();
    for (pool, d) in pools.iter().zip(inputs) {
        if pool.len() < 2 * k {
            return Err(SpecError::new(
                "params.folds",
                format!(
                    "dataset {} has {} rows for {k} folds; at least {} needed (2 per fold)",
                    d.id,
                    pool.len(),
                    2 * k
                ),
            )
            .into());
        }
    }
    // Fold f of dataset i: positions [f n / k, (f + 1) n / k) of its seeded order of rows
    // (file order for an `ordered` split: contiguous blocks).
    let orders: Vec<Vec<usize>> = pools
        .iter()
        .enumerate()
        .map(|(i, pool)| {
            let mut o = pool.clone();
            if p.split != Split::Ordered {
                Rng::derive(seed, &[0xF01D, i as u64]).shuffle(&mut o);
            }
            o
        })
        .collect();
    let fold_rows = |o: &[usize], f: usize| {
        let n = o.len();
        (f * n / k, (f + 1) * n / k)
    };
    // `time_limit_s` bounds the job: each of the k + 1 searches gets an equal share of the
    // time the ones before it left.
    let time_share = |search: usize| {
        p.time_limit_s.map(|limit| {
            let left = limit - start.elapsed().as_secs_f64();
            (left / (k + 1 - search) as f64).max(1e-3)
        })
    };
    let per_fold = |f: usize| SrParams {
        folds: None,
        test_fraction: None,
        train_fraction: 1.0,
        train_fractions: None,
        time_limit_s: time_share(f),
        ..p.clone()
    };
    let stage = |i: usize, prefix: String| Stage {
        parent: ctx.observer(),
        offset: i as f64 / (k + 1) as f64,
        share: 1.0 / (k + 1) as f64,
        prefix,
    };
    let names = p.variable_names();
    let none = BTreeMap::new();
    let mut fronts = Vec::new();
    let mut fold_counts = Vec::new();
    for f in 0..k {
        ctx.check()?;
        // Per dataset: the other folds' rows (the search's) and the fold's own.
        let (fit_inputs, held): (Vec<DatasetInput>, Vec<DatasetInput>) = orders
            .iter()
            .zip(&rows)
            .zip(inputs)
            .map(|((o, usable), d)| {
                let (a, b) = fold_rows(o, f);
                let mut rest = o[..a].to_vec();
                rest.extend_from_slice(&o[b..]);
                rest.sort_unstable();
                (subset(p, d, usable, &rest), subset(p, d, usable, &o[a..b]))
            })
            .unzip();
        let fold_seed = Rng::derive(seed, &[0xF01D, 0xFF, f as u64]).next_u64();
        let observer = stage(f, format!("fold {} of {k}: ", f + 1));
        let r = run_bounded(
            &per_fold(f),
            &fit_inputs,
            fold_seed,
            &ctx.with_observer(&observer),
            None,
        )?
        .result;
        fold_counts.push(r.counts.clone());
        let members = r
            .pareto_front
            .iter()
            .map(|m| {
                let per_dataset = held
                    .iter()
                    .zip(&m.parameters)
                    .map(|(h, ps)| {
                        let predicted =
                            super::eval::predict_table(&m.text, &names, ps, &none, &h.table, &h.id)
                                .map(|t| t.predicted)
                                .unwrap_or_else(|_| vec![f64::NAN; h.table.rows()]);
                        let measured = h.table.column(&p.target).expect("built").to_vec();
                        Points {
                            measured,
                            predicted,
                        }
                    })
                    .collect();
                (m.size, per_dataset)
            })
            .collect();
        fronts.push(FoldFront { members });
    }

    // The cross-validated error of each size bound every fold's front can meet.
    let mut bounds: Vec<usize> = fronts
        .iter()
        .flat_map(|f| f.members.iter().map(|(n, _)| *n))
        .collect();
    bounds.sort_unstable();
    bounds.dedup();
    let curve: Vec<(usize, Vec<Points>)> = bounds
        .into_iter()
        .filter_map(|b| {
            let mut pooled = vec![Points::default(); inputs.len()];
            for front in &fronts {
                for (acc, fold) in pooled.iter_mut().zip(front.within(b)?) {
                    acc.measured.extend_from_slice(&fold.measured);
                    acc.predicted.extend_from_slice(&fold.predicted);
                }
            }
            Some((b, pooled))
        })
        .collect();
    let squared = |pooled: &[Points]| -> Vec<Vec<f64>> {
        pooled
            .iter()
            .map(|d| {
                d.measured
                    .iter()
                    .zip(&d.predicted)
                    .map(|(m, f)| (m - f) * (m - f))
                    .collect()
            })
            .collect()
    };
    let error = |pooled: &[Points]| -> f64 {
        let e: f64 = squared(pooled)
            .iter()
            .map(|r| r.iter().sum::<f64>() / r.len().max(1) as f64)
            .sum();
        if e.is_finite() { e } else { f64::INFINITY }
    };
    // Errors below f64 precision of the targets are equal (`Data::mse_floor`, as in the
    // single-split selection): rounding does not decide between an exact formula and a larger one.
    let floor: f64 = rows
        .iter()
        .zip(&pools)
        .map(|(r, pool)| Data::select(&[], &r.y, pool).mse_floor())
        .sum();
    let errors: Vec<f64> = curve.iter().map(|(_, c)| error(c).max(floor)).collect();
    let best = (0..curve.len())
        .min_by(|&a, &b| errors[a].total_cmp(&errors[b]))
        .filter(|&i| errors[i].is_finite())
        .ok_or_else(|| {
            JobError::Failed("no fold's formulas gave finite values on its rows".into())
        })?;
    let best_res = squared(&curve[best].1);
    let chosen = (0..=best)
        .find(|&i| {
            let margin = (p.selection_tolerance * errors[best]).max(
                p.selection_standard_errors
                    * paired_standard_error(&squared(&curve[i].1), &best_res),
            );
            errors[i] <= errors[best] + margin
        })
        .expect("the best meets its own bound");
    let (bound, oof) = &curve[chosen];

    let observer = stage(k, format!("all rows, size at most {bound}: "));
    let all = SrParams {
        folds: None,
        train_fraction: 1.0,
        time_limit_s: time_share(k),
        ..p.clone()
    };
    let mut out = run_bounded(
        &all,
        inputs,
        seed,
        &ctx.with_observer(&observer),
        Some(*bound),
    )?;
    // The validation is the cross-validation: out-of-fold predictions of the chosen bound.
    let r = &mut out.result;
    let cv_error = |size: usize| {
        curve
            .iter()
            .rev()
            .zip(errors.iter().rev())
            .find(|((b, _), _)| *b <= size)
            .map_or(f64::INFINITY, |(_, e)| *e)
    };
    for point in &mut r.pareto_front {
        point.validation_fitness = cv_error(point.size);
    }
    for (fit, d) in r.datasets.iter_mut().zip(oof) {
        fit.validation = Some(stats(&d.measured, &d.predicted));
        fit.validation_points = d.clone();
    }
    r.validation_fitness = Some(errors[chosen]);
    // The work of every search.
    for c in &fold_counts {
        r.counts.trees_evaluated += c.trees_evaluated;
        r.counts.duplicates_reused += c.duplicates_reused;
        r.counts.local_search_calls += c.local_search_calls;
        r.counts.local_search_evaluations += c.local_search_evaluations;
        r.counts.node_evaluations += c.node_evaluations;
    }
    r.counts.elapsed_s = start.elapsed().as_secs_f64();
    r.settings = p.clone();
    Ok(out)
}
