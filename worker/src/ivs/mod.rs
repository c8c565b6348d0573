//! `ivs`: genetic input variable selection around a Levenberg-Marquardt neural network
//! (thesis 4.1 and 5.4, Table 4.1, eqs. (4.1)-(4.4) and (5.10)).
//!
//! Individuals are bit strings over the candidate columns; the always-in columns (by default the
//! operating point c_m, p_mf) are part of every model. The fitness of a subset is the validation
//! MSE of a 1-hidden-layer tanh network per dataset (engine), summed over the datasets and
//! penalised when more inputs are selected than desired. The result is the Pareto front of error
//! against number of inputs (Tables 5.2, 5.3), and against input cost when costs are given.

pub mod fitness;
pub mod front;
pub mod ga;
pub mod network;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::method::{DatasetInfo, DatasetInput, JobError, Method, Output};
use crate::progress::Ctx;
use crate::rng::Rng;
use crate::spec::{SpecError, check, in_range};

pub use fitness::{Evaluation, Score};
pub use front::{DatasetScore, FrontEntry, FrontSize};
pub use ga::{GenerationStats, Mutation};

/// Stream key of the random training/validation split.
const SPLIT_KEY: u64 = 0x0053_504C_4954;

/// Bookkeeping columns that are never default candidates.
const BOOKKEEPING: &[&str] = &["point_id", "base_map", "t"];

/// Whether `column` is an emission output (docs/data-format.md) or one of the scaled forms qss
/// derives from it (named by [`crate::qss::Output`]: `mu_nox`, `mu_nox0`, `gamma_nox`, ...):
/// never a default candidate, since for an emission target it would leak the target itself.
fn is_emission_output(column: &str) -> bool {
    use crate::qss::Output;
    [Output::Nox, Output::Pm].into_iter().any(|o| {
        column == o.column()
            || column == o.scaled_name()
            || column == o.base_name()
            || column == o.gamma_name()
    })
}

/// Whether a column is the unscaled quantity of a correction-factor target: for `gamma_<u>`
/// (5.6: gamma_u = u / u_0) the column `<u>` carries the target over the base map, e.g.
/// `dphi_soi_b50` for `gamma_dphi_soi_b50` (the combustion model's durations, 6.6).
fn leaks_target(target: &str, column: &str) -> bool {
    target.strip_prefix("gamma_") == Some(column)
}

/// Parameters of an `ivs` job. Defaults follow Table 4.1 and thesis 5.4.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct IvsParams {
    /// The column to model (e.g. `gamma_nox`).
    #[schemars(example = &"gamma_nox")]
    pub target: String,
    /// Columns the search chooses from. Default: every numeric column present in all datasets
    /// except the target, the always-in columns, the split column, bookkeeping columns
    /// (`point_id`, `base_map`, `t`), the outputs and their scaled forms (`nox`, `mu_nox`,
    /// `gamma_pm`, ...), base-map values `u0_*` (functions of the operating point) and, for a
    /// target `gamma_<u>`, the column `<u>` itself.
    #[serde(default)]
    pub candidates: Option<Vec<String>>,
    /// Columns in every model, never mutated. Default: those of `c_m`, `p_mf` present in every dataset.
    #[serde(default)]
    pub always_in: Option<Vec<String>>,
    /// n_des of (4.1), (4.2), (4.4): desired number of selected candidates, not counting the
    /// always-in columns (thesis 5.4: three in addition to the operating point).
    #[serde(default = "default_n_desired")]
    #[schemars(range(min = 1, max = 64))]
    pub n_desired: usize,
    /// Individuals per generation.
    #[serde(default = "default_population")]
    #[schemars(range(min = 4, max = 100_000))]
    pub population: usize,
    /// Generations evaluated, the initial population included.
    #[serde(default = "default_generations")]
    #[schemars(range(min = 1, max = 10_000))]
    pub generations: usize,
    /// Hidden neurons of each network (one tanh layer).
    #[serde(default = "default_hidden")]
    #[schemars(range(min = 1, max = 50))]
    pub hidden_neurons: usize,
    /// Network starts per subset and dataset; the best by validation MSE is the fitness.
    #[serde(default = "default_restarts")]
    #[schemars(range(min = 1, max = 50))]
    pub restarts: usize,
    /// Share of each dataset's rows used for training (the rest validates), drawn at random
    /// from the seed once per run so that every subset is judged on the same rows.
    #[serde(default = "default_train_fraction")]
    #[schemars(extend("exclusiveMinimum" = 0, "exclusiveMaximum" = 1))]
    pub train_fraction: f64,
    /// A column whose non-zero rows are the validation rows (e.g. a later year), instead of the
    /// random `train_fraction` split. Never a candidate.
    #[serde(default)]
    pub split_column: Option<String>,
    /// Folds of k-fold cross-validation. 1 (default, the thesis's two-way split): one split by
    /// `train_fraction` or `split_column`. k >= 2: each dataset's rows are dealt at random (from
    /// the seed) into k folds; each fold validates, once, networks trained on the other folds,
    /// and a subset's error on a dataset is the mean over the folds (its R^2 pooled over them).
    /// On small data one random split is a fragile basis for the selection; k folds judge every
    /// row, at k times the networks. Not with `split_column`.
    #[serde(default = "default_folds")]
    #[schemars(range(min = 1, max = 20))]
    pub folds: usize,
    /// Reading of the mutation rates (4.1), (4.2). Default `point`: in the recovery benchmark
    /// (`benches/ivs.rs`, planted inputs, 10 seeds, restarts 2) it found the planted subset in
    /// 10/10 runs at population 150 x 25 generations (`per_bit`: 9/10) while training ~6x fewer
    /// networks (415 vs 2368 unique subsets per run); at 80 x 20 the two were 6/10 and 7/10,
    /// `per_bit` then spending 5x the networks. Per network trained, `point` is the more reliable.
    #[serde(default = "default_mutation")]
    pub mutation: Mutation,
    /// Cost per candidate column (a cheap sensor costs less, thesis 5.4); candidates without an
    /// entry cost 0. When given, the result also has the front of error against total cost.
    #[serde(default)]
    pub costs: Option<BTreeMap<String, f64>>,
    /// Elitism fraction (Table 4.1: 0.1).
    #[serde(default = "default_elite")]
    #[schemars(range(min = 0.0, max = 0.9))]
    pub elite_fraction: f64,
    /// Crossover fraction (Table 4.1: 0.25). Both fractions are of the whole population; the
    /// rest, 0.65 by default (Table 4.1's mutation fraction), are mutation children.
    #[serde(default = "default_crossover")]
    #[schemars(range(min = 0.0, max = 1.0))]
    pub crossover_fraction: f64,
    /// Subsets per size on the front (Tables 5.2, 5.3 list up to 5 or so).
    #[serde(default = "default_top_k")]
    #[schemars(range(min = 1, max = 100))]
    pub top_k: usize,
    /// Epoch cap of one network's training.
    #[serde(default = "default_max_epochs")]
    #[schemars(range(min = 1, max = 10_000))]
    pub max_epochs: usize,
    /// Validation failures in a row that stop training (`trainlm`'s max_fail).
    #[serde(default = "default_max_fail")]
    #[schemars(range(min = 1, max = 1000))]
    pub max_fail: usize,
}

fn default_n_desired() -> usize {
    3
}
fn default_population() -> usize {
    500
}
fn default_generations() -> usize {
    100
}
fn default_hidden() -> usize {
    5
}
fn default_restarts() -> usize {
    3
}
fn default_folds() -> usize {
    1
}
fn default_train_fraction() -> f64 {
    0.7
}
fn default_mutation() -> Mutation {
    Mutation::Point
}
fn default_elite() -> f64 {
    0.1
}
fn default_crossover() -> f64 {
    0.25
}
fn default_top_k() -> usize {
    5
}
fn default_max_epochs() -> usize {
    network::LmOptions::default().max_epochs
}
fn default_max_fail() -> usize {
    network::LmOptions::default().max_fail
}

impl IvsParams {
    /// Params with the given target and every other field at its default.
    pub fn new(target: impl Into<String>) -> Self {
        IvsParams {
            target: target.into(),
            candidates: None,
            always_in: None,
            n_desired: default_n_desired(),
            population: default_population(),
            generations: default_generations(),
            hidden_neurons: default_hidden(),
            restarts: default_restarts(),
            train_fraction: default_train_fraction(),
            split_column: None,
            folds: default_folds(),
            mutation: default_mutation(),
            costs: None,
            elite_fraction: default_elite(),
            crossover_fraction: default_crossover(),
            top_k: default_top_k(),
            max_epochs: default_max_epochs(),
            max_fail: default_max_fail(),
        }
    }

    /// Range checks independent of the data.
    pub fn validate(&self) -> Result<(), SpecError> {
        check(!self.target.trim().is_empty(), "params.target", || {
            "must name a column".into()
        })?;
        let mut named: BTreeMap<&str, String> = BTreeMap::new();
        named.insert(&self.target, "params.target".into());
        let lists = [
            ("params.always_in", &self.always_in),
            ("params.candidates", &self.candidates),
        ];
        for (field, list) in lists {
            let Some(list) = list else { continue };
            check(
                field == "params.always_in" || !list.is_empty(),
                field,
                || "must not be empty".into(),
            )?;
            for (i, name) in list.iter().enumerate() {
                let path = format!("{field}[{i}]");
                check(!name.trim().is_empty(), &path, || {
                    "must name a column".into()
                })?;
                if let Some(other) = named.insert(name, path.clone()) {
                    return Err(SpecError::new(
                        path,
                        format!("`{name}` is already used as {other}"),
                    ));
                }
            }
        }
        if let Some(split) = &self.split_column {
            check(!split.trim().is_empty(), "params.split_column", || {
                "must name a column".into()
            })?;
            if let Some(other) = named.get(split.as_str()) {
                return Err(SpecError::new(
                    "params.split_column",
                    format!("`{split}` is already used as {other}"),
                ));
            }
        }
        in_range(self.n_desired, 1, 64, "params.n_desired")?;
        in_range(self.population, 4, 100_000, "params.population")?;
        in_range(self.generations, 1, 10_000, "params.generations")?;
        in_range(self.hidden_neurons, 1, 50, "params.hidden_neurons")?;
        in_range(self.restarts, 1, 50, "params.restarts")?;
        in_range(self.folds, 1, 20, "params.folds")?;
        check(
            self.folds == 1 || self.split_column.is_none(),
            "params.folds",
            || {
                "k-fold cross-validation deals the rows itself: give folds or split_column, not both".into()
            },
        )?;
        check(
            self.train_fraction > 0.0 && self.train_fraction < 1.0,
            "params.train_fraction",
            || {
                format!(
                    "must be strictly between 0 and 1, got {}",
                    self.train_fraction
                )
            },
        )?;
        in_range(self.elite_fraction, 0.0, 0.9, "params.elite_fraction")?;
        in_range(
            self.crossover_fraction,
            0.0,
            1.0,
            "params.crossover_fraction",
        )?;
        check(
            self.elite_fraction + self.crossover_fraction <= 1.0,
            "params.crossover_fraction",
            || {
                format!(
                    "elite_fraction + crossover_fraction must not exceed 1, got {}",
                    self.elite_fraction + self.crossover_fraction
                )
            },
        )?;
        in_range(self.top_k, 1, 100, "params.top_k")?;
        in_range(self.max_epochs, 1, 10_000, "params.max_epochs")?;
        in_range(self.max_fail, 1, 1000, "params.max_fail")?;
        for (name, cost) in self.costs.iter().flatten() {
            check(
                cost.is_finite() && *cost >= 0.0,
                &format!("params.costs.{name}"),
                || format!("must be a finite number >= 0, got {cost}"),
            )?;
        }
        Ok(())
    }

    /// Checks the columns against the datasets (in job order).
    pub fn check_inputs(&self, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        let columns: Vec<(&str, &[String])> = datasets
            .iter()
            .map(|d| (d.id.as_str(), d.columns.as_slice()))
            .collect();
        self.resolve(&columns).map(|_| ())
    }

    /// The always-in and candidate columns for datasets with these (id, columns).
    fn resolve(&self, datasets: &[(&str, &[String])]) -> Result<Resolved, SpecError> {
        let in_all = |name: &str| datasets.iter().all(|(_, c)| c.iter().any(|n| n == name));
        let require = |field: String, name: &str| -> Result<(), SpecError> {
            match datasets.iter().find(|(_, c)| !c.iter().any(|n| n == name)) {
                Some((id, _)) => Err(SpecError::missing_column(field, id, name)),
                None => Ok(()),
            }
        };
        require("params.target".into(), &self.target)?;
        if let Some(split) = &self.split_column {
            require("params.split_column".into(), split)?;
        }
        let always_in = match &self.always_in {
            Some(list) => {
                for (i, name) in list.iter().enumerate() {
                    require(format!("params.always_in[{i}]"), name)?;
                }
                list.clone()
            }
            None => ["c_m", "p_mf"]
                .iter()
                .filter(|n| {
                    in_all(n)
                        && **n != self.target
                        && !self.candidates.iter().flatten().any(|c| c == *n)
                })
                .map(|n| n.to_string())
                .collect(),
        };
        let candidates = match &self.candidates {
            Some(list) => {
                for (i, name) in list.iter().enumerate() {
                    require(format!("params.candidates[{i}]"), name)?;
                }
                list.clone()
            }
            None => {
                let first = datasets.first().map_or(&[][..], |(_, c)| c);
                let excluded = |n: &str| {
                    n == self.target
                        || always_in.iter().any(|a| a == n)
                        || self.split_column.as_deref() == Some(n)
                        || BOOKKEEPING.contains(&n)
                        || is_emission_output(n)
                        || n.starts_with("u0_")
                        || leaks_target(&self.target, n)
                };
                first
                    .iter()
                    .filter(|n| !excluded(n) && in_all(n))
                    .cloned()
                    .collect()
            }
        };
        check(!candidates.is_empty(), "params.candidates", || {
            "there is no candidate column to select from".into()
        })?;
        // With n_des = n_tot the rates (4.1), (4.2) are 1 and 0: the search could never drop an input.
        check(
            self.n_desired < candidates.len(),
            "params.n_desired",
            || {
                format!(
                    "must be less than the number of candidates ({}), got {}",
                    candidates.len(),
                    self.n_desired
                )
            },
        )?;
        for name in self.costs.iter().flat_map(|c| c.keys()) {
            check(
                candidates.contains(name),
                &format!("params.costs.{name}"),
                || format!("`{name}` is not a candidate column"),
            )?;
        }
        Ok(Resolved {
            always_in,
            candidates,
        })
    }
}

struct Resolved {
    always_in: Vec<String>,
    candidates: Vec<String>,
}

/// The settings a run used, resolved from the params.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct IvsSettings {
    pub n_desired: usize,
    pub population: usize,
    pub generations: usize,
    pub hidden_neurons: usize,
    pub restarts: usize,
    pub train_fraction: f64,
    pub split_column: Option<String>,
    /// Folds of the cross-validation (1: one split).
    #[serde(default = "default_folds")]
    pub folds: usize,
    pub mutation: Mutation,
    /// Individuals per generation kept, made by crossover, made by mutation.
    pub elite: usize,
    pub crossover: usize,
    pub mutants: usize,
    /// Mutation rates 0->1 (4.1) and 1->0 (4.2).
    pub r01: f64,
    pub r10: f64,
    pub max_epochs: usize,
    pub max_fail: usize,
    pub top_k: usize,
}

/// How a dataset was split, and the target's scale that turns normalised MSEs into units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DatasetSplit {
    pub dataset: String,
    /// Training and validation rows (with k folds: of the first fold; every row validates once).
    pub train_rows: usize,
    pub validation_rows: usize,
    /// Mean and standard deviation of the target on the (first fold's) training rows [target
    /// units].
    pub target_mean: f64,
    pub target_std: f64,
}

/// The result of an `ivs` job.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct IvsResult {
    pub target: String,
    pub always_in: Vec<String>,
    pub candidates: Vec<String>,
    pub settings: IvsSettings,
    pub datasets: Vec<DatasetSplit>,
    /// The subset with the lowest fitness J.
    pub best: FrontEntry,
    /// Per number of selected candidates evaluated, from 0 (always-in columns only) up, the
    /// `top_k` best subsets (validation MSE normalised and in target units, R^2). A size the
    /// search never evaluated is not listed; look sizes up with [`IvsResult::of_size`].
    pub front: Vec<FrontSize>,
    /// Subsets not beaten in both cost and error, cheapest first (only when costs were given).
    pub cost_front: Option<Vec<FrontEntry>>,
    /// Per generation: best and mean fitness, distinct subsets, cumulative counts.
    pub history: Vec<GenerationStats>,
    pub networks_trained: usize,
    pub cache_hits: usize,
    pub unique_subsets: usize,
    /// Columns left out of the default candidates because they cannot inform a model, each
    /// with the reason (constant in every dataset; a row counter).
    pub excluded: Vec<Excluded>,
}

impl IvsResult {
    /// The best subsets with `size` selected candidates, best first; `None` when the search
    /// evaluated no subset of that size.
    pub fn of_size(&self, size: usize) -> Option<&[FrontEntry]> {
        self.front
            .iter()
            .find(|f| f.size == size)
            .map(|f| f.entries.as_slice())
    }
}

/// A column left out of the default candidates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Excluded {
    pub column: String,
    pub reason: String,
}

/// Why a default candidate column carries no information about the operating point, if it
/// does not: the same value on every row of every dataset, or a row counter (integers that step
/// by one with the row order in every dataset, e.g. a measurement number).
fn uninformative(columns: &[&[f64]]) -> Option<String> {
    let constant = columns
        .iter()
        .all(|c| c.iter().all(|v| v.to_bits() == c[0].to_bits()));
    if constant && columns.iter().all(|c| !c.is_empty()) {
        let first = columns[0].first().copied().unwrap_or(f64::NAN);
        if columns.iter().all(|c| c[0].to_bits() == first.to_bits()) {
            return Some(format!("constant ({first}) on every row"));
        }
        return Some("constant on every row of each dataset".into());
    }
    let counter = columns
        .iter()
        .all(|c| c.len() > 2 && c[0].fract() == 0.0 && c.windows(2).all(|w| w[1] - w[0] == 1.0));
    counter.then(|| "a row counter (integers stepping by 1 with the row order)".into())
}

/// Which rows validate, per fold: with one fold the split column's non-zero rows or a seeded
/// random share; with k folds the rows dealt at random into k folds, each validating once.
fn validation_rows(
    p: &IvsParams,
    seed: u64,
    index: usize,
    input: &DatasetInput,
) -> Result<Vec<Vec<bool>>, SpecError> {
    let n = input.table.rows();
    let mut order: Vec<usize> = (0..n).collect();
    Rng::derive(seed, &[SPLIT_KEY, index as u64]).shuffle(&mut order);
    let folds: Vec<Vec<bool>> = match &p.split_column {
        Some(col) => {
            let c = input
                .table
                .column(col)
                .ok_or_else(|| SpecError::missing_column("params.split_column", &input.id, col))?;
            vec![c.iter().map(|v| *v != 0.0).collect()]
        }
        None if p.folds == 1 => {
            let train = ((p.train_fraction * n as f64).round() as usize)
                .max(2)
                .min(n.saturating_sub(1));
            let mut v = vec![true; n];
            order[..train].iter().for_each(|&k| v[k] = false);
            vec![v]
        }
        None => (0..p.folds)
            .map(|f| {
                let mut v = vec![false; n];
                order
                    .iter()
                    .skip(f)
                    .step_by(p.folds)
                    .for_each(|&k| v[k] = true);
                v
            })
            .collect(),
    };
    let field = match (&p.split_column, p.folds) {
        (Some(_), _) => "params.split_column",
        (None, 1) => "datasets",
        _ => "params.folds",
    };
    for (f, is_validation) in folds.iter().enumerate() {
        let val = is_validation.iter().filter(|v| **v).count();
        check(n - val >= 2 && val >= 1, field, || {
            let fold = if p.folds > 1 {
                format!(" in fold {} of {}", f + 1, p.folds)
            } else {
                String::new()
            };
            format!(
                "dataset {} gives {} training and {val} validation rows{fold}; at least 2 and 1 are needed",
                input.id,
                n - val
            )
        })?;
    }
    Ok(folds)
}

/// The `ivs` kind.
pub struct Ivs;

impl Method for Ivs {
    const KIND: &'static str = "ivs";
    /// One dataset per engine (5.10).
    const DATASETS: (usize, usize) = (1, 8);
    type Params = IvsParams;
    type Result = IvsResult;

    fn validate(p: &IvsParams) -> Result<(), SpecError> {
        p.validate()
    }

    fn check_inputs(p: &IvsParams, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        p.check_inputs(datasets)
    }

    /// Runs the selection on `inputs` (one per engine).
    fn run(
        p: &IvsParams,
        inputs: &[DatasetInput],
        seed: u64,
        ctx: &Ctx,
    ) -> Result<Output<IvsResult>, JobError> {
        run(p, seed, inputs, ctx)
    }
}

fn run(
    p: &IvsParams,
    seed: u64,
    inputs: &[DatasetInput],
    ctx: &Ctx,
) -> Result<Output<IvsResult>, JobError> {
    let columns: Vec<(&str, &[String])> = inputs
        .iter()
        .map(|d| (d.id.as_str(), d.table.names()))
        .collect();
    let mut r = p.resolve(&columns)?;
    let mut excluded = Vec::new();
    if p.candidates.is_none() {
        r.candidates.retain(|name| {
            let cols: Vec<&[f64]> = inputs
                .iter()
                .map(|d| d.table.column(name).expect("resolved columns exist"))
                .collect();
            match uninformative(&cols) {
                Some(reason) => {
                    excluded.push(Excluded {
                        column: name.clone(),
                        reason,
                    });
                    false
                }
                None => true,
            }
        });
        let n = r.candidates.len();
        check(p.n_desired < n, "params.candidates", || {
            format!(
                "{n} default candidates remain after leaving out constant columns and row counters \
                 ({}); n_desired ({}) must be less",
                excluded
                    .iter()
                    .map(|e| e.column.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
                p.n_desired
            )
        })?;
    }
    let mut prepared = Vec::new();
    let mut splits = Vec::new();
    for (d, input) in inputs.iter().enumerate() {
        let t = &input.table;
        let col = |name: &String| t.column(name).expect("resolved columns exist");
        let model: Vec<&[f64]> = r.always_in.iter().chain(&r.candidates).map(col).collect();
        let folds: Vec<fitness::Prepared> = validation_rows(p, seed, d, input)?
            .iter()
            .map(|is_validation| fitness::Prepared::new(&model, col(&p.target), is_validation))
            .collect();
        let first = &folds[0];
        splits.push(DatasetSplit {
            dataset: input.id.clone(),
            train_rows: first.train_rows(),
            validation_rows: first.validation_rows(),
            target_mean: first.target_mean,
            target_std: first.target_std,
        });
        prepared.push(folds);
    }
    let lm = network::LmOptions {
        max_epochs: p.max_epochs,
        max_fail: p.max_fail,
        ..Default::default()
    };
    let fit = fitness::Fitness {
        datasets: prepared,
        always_in: r.always_in.len(),
        n_desired: p.n_desired,
        hidden: p.hidden_neurons,
        restarts: p.restarts,
        lm,
        seed,
    };
    let elite = (p.elite_fraction * p.population as f64).round() as usize;
    let crossover =
        ((p.crossover_fraction * p.population as f64).round() as usize).min(p.population - elite);
    let ga = ga::GaSettings {
        population: p.population,
        generations: p.generations,
        elite,
        crossover,
        n_desired: p.n_desired,
        mutation: p.mutation,
        seed,
    };
    let outcome = ga::search(&ga, r.candidates.len(), &fit, ctx)?;
    let ids: Vec<String> = inputs.iter().map(|d| d.id.clone()).collect();
    let costs = p.costs.as_ref().map(|c| {
        r.candidates
            .iter()
            .map(|n| c.get(n).copied().unwrap_or(0.0))
            .collect()
    });
    let builder = front::FrontBuilder {
        candidates: &r.candidates,
        dataset_ids: &ids,
        costs,
    };
    let (best_bits, best_eval) = outcome
        .cache
        .iter()
        .min_by(|a, b| a.1.fitness.total_cmp(&b.1.fitness).then(a.0.cmp(b.0)))
        .expect("at least one generation was evaluated");
    let (r01, r10) = ga.rates(r.candidates.len());
    let result = IvsResult {
        target: p.target.clone(),
        best: builder.entry(best_bits, best_eval),
        front: builder.by_size(&outcome.cache, p.top_k),
        cost_front: builder.by_cost(&outcome.cache),
        always_in: r.always_in,
        candidates: r.candidates.clone(),
        settings: IvsSettings {
            n_desired: p.n_desired,
            population: p.population,
            generations: p.generations,
            hidden_neurons: p.hidden_neurons,
            restarts: p.restarts,
            train_fraction: p.train_fraction,
            split_column: p.split_column.clone(),
            folds: p.folds,
            mutation: p.mutation,
            elite,
            crossover,
            mutants: p.population - elite - crossover,
            r01,
            r10,
            max_epochs: p.max_epochs,
            max_fail: p.max_fail,
            top_k: p.top_k,
        },
        datasets: splits,
        history: outcome.history,
        networks_trained: outcome.networks,
        cache_hits: outcome.cache_hits,
        unique_subsets: outcome.cache.len(),
        excluded,
    };
    ctx.report_now(
        1.0,
        "done",
        format!(
            "{} subsets, {} networks",
            result.unique_subsets, result.networks_trained
        ),
        &[],
    );
    Ok(Output::new(result))
}

#[cfg(test)]
mod tests;
