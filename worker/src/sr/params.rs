//! `SrParams`: the typed parameters of an `sr` job, their defaults (Table 4.2) and refusals.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::expr::Func;
use super::format;
use super::local_search::Method;
use crate::meta::DatasetKind;
use crate::method::DatasetInfo;
use crate::spec::{SpecError, check, in_range};

/// How each dataset's rows are split into training and validation rows.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// A seeded random `train_fraction` of the rows trains, the rest validates.
    #[default]
    Random,
    /// The first `train_fraction` of the rows (in file order) trains, the rest validates: for
    /// chronological data, where random splits leak (autocorrelated neighbours).
    Ordered,
    /// Rows where this column is non-zero validate, the others train (`train_fraction` is
    /// then not used). E.g. a `year` flag column: train 2011-2012, validate 2013.
    Column(String),
}

/// Parameters of an `sr` job (thesis 4.2, Table 4.2, 5.5). Several datasets: one structure,
/// parameters calibrated per dataset, fitness = sum of the datasets' MSEs (thesis Sec. 5.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SrParams {
    /// Column to model (e.g. a correction factor gamma_NOx, 5.11).
    #[schemars(example = &"gamma_nox")]
    pub target: String,
    /// Input columns (terminals u_1..u_n).
    pub inputs: Vec<String>,
    /// Function set: add, sub, mul, div (protected, 4.5), pow (4.6), exp, neg, log, sqrt, square.
    #[serde(default = "default_functions")]
    pub functions: Vec<String>,
    /// Trees per generation.
    #[serde(default = "default_population")]
    #[schemars(range(min = 2, max = 1_000_000))]
    pub population: usize,
    /// Generations of the search.
    #[serde(default = "default_generations")]
    #[schemars(range(min = 0, max = 1_000_000))]
    pub generations: usize,
    /// Maximal tree size [nodes, with a weighted variable `k * x` counted as one node, as
    /// Operon counts its weighted leaves]; larger offspring are replaced by new random trees.
    #[serde(default = "default_max_nodes")]
    #[schemars(range(min = 1, max = 255))]
    pub max_nodes: usize,
    /// Number of parameters k1..k_n available as terminals.
    #[serde(default = "default_max_params")]
    #[schemars(range(min = 0, max = MAX_PARAMS))]
    pub max_params: usize,
    /// Initial maximal level (depth) of random trees and of tree-mutation subtrees.
    #[serde(default = "default_initial_max_depth")]
    #[schemars(range(min = 1, max = 16))]
    pub initial_max_depth: usize,
    /// Parameter calibration of each tree per dataset.
    #[serde(default = "default_local_search")]
    pub local_search: Method,
    /// Budget per tree and dataset: LM iterations (default 10) or NM evaluations (default 100).
    #[serde(default)]
    #[schemars(range(min = 1, max = 1_000_000))]
    pub local_search_iterations: Option<usize>,
    /// Share of the rows (after `test_fraction`) that trains; the rest validates (selection).
    #[serde(default = "default_train_fraction")]
    #[schemars(range(max = 1.0), extend("exclusiveMinimum" = 0))]
    pub train_fraction: f64,
    /// Share of each dataset's rows held out before anything else (seeded random rows; the
    /// last rows for an `ordered` split): never seen by the search, the selection or the
    /// fits, reported separately as `test`.
    #[serde(default)]
    #[schemars(extend("exclusiveMinimum" = 0, "exclusiveMaximum" = 1))]
    pub test_fraction: Option<f64>,
    /// Refuse trees that have a pole (a denominator that can be 0), a log/pow/sqrt base that
    /// changes sign or reaches a pole, an overflow, or values beyond 1e9 times the data's
    /// largest magnitude anywhere in the box of the inputs' observed ranges (interval
    /// arithmetic, not only on the rows; `sr::interval`); see also `validity_margin`.
    #[serde(default = "default_true")]
    pub refuse_invalid: bool,
    /// With `refuse_invalid`, the box the search and the final formula are checked on is each
    /// input's observed range widened by this share of the range on both sides, so that the
    /// formula stays valid somewhat beyond the rows: for data a model will extrapolate from (a
    /// temperature observed in [0.3, 37] degC may well reach 0; a range that starts at exactly
    /// 0, such as torque, keeps that bound). 0 (default) checks the observed box: a wider box
    /// also refuses true laws with a cusp just outside the rows (sqrt(x), x from 0.02). The
    /// reported validity box is the observed range.
    #[serde(default = "default_validity_margin")]
    #[schemars(range(min = 0.0, max = 10.0))]
    pub validity_margin: f64,
    /// How rows are split into training and validation: `random`, `ordered`, or
    /// `{"column": name}` (rows where the column is non-zero validate).
    #[serde(default)]
    pub split: Split,
    /// k-fold cross-validation chooses the formula's size instead of one validation split
    /// (small data, where one split is a fragile basis; `sr::folds`): the search runs on each
    /// fold's complement, the fronts predict their folds, and the search on all rows (after
    /// `test_fraction`) reports its best formula within the chosen size. k + 1 searches;
    /// `train_fraction` is then not used; folds are seeded random rows (contiguous blocks for
    /// an `ordered` split); not with a `column` split or `lags`.
    #[serde(default)]
    #[schemars(range(min = 2, max = 20))]
    pub folds: Option<usize>,
    /// Stop after this wall time [s] (with `folds`, of all its searches together; results
    /// then depend on the machine's speed).
    #[serde(default)]
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub time_limit_s: Option<f64>,
    /// Stop once the best training fitness (sum of the datasets' MSEs) is at most this.
    #[serde(default)]
    #[schemars(range(min = 0.0))]
    pub target_mse: Option<f64>,
    /// Time-delayed inputs (4.7, 4.8): input column -> delays in samples; each delay d adds
    /// the input `<column>_lag<d>` (the value d rows earlier). The first max-delay rows drop.
    #[serde(default)]
    pub lags: BTreeMap<String, Vec<usize>>,
    /// Refit mode: no search, only this formula's parameters fitted per dataset.
    #[serde(default)]
    pub formula: Option<String>,
    /// Refit mode: starting values of the formula's parameters (`{"k1": 8.36, ...}`, e.g. another
    /// engine's calibration); the refit starts there first, then from random points in [-1, 1].
    #[serde(default)]
    pub formula_parameters: Option<BTreeMap<String, f64>>,
    /// Training-fraction sweep of the final formula (Fig. 5.6): R^2 on training and validation
    /// rows when its parameters are refitted on each fraction of random rows.
    #[serde(default)]
    pub train_fractions: Option<Vec<f64>>,
    /// Trees per selection tournament, at most the population.
    #[serde(default = "default_tournament_size")]
    #[schemars(range(min = 1))]
    pub tournament_size: usize,
    /// Best individuals copied unchanged into the next generation ("keep best").
    #[serde(default = "default_elite")]
    pub elite: usize,
    /// Share of the offspring made by subtree crossover.
    #[serde(default = "default_crossover")]
    #[schemars(range(min = 0.0, max = 1.0))]
    pub crossover_probability: f64,
    /// Point mutation share; the rest of the offspring come from tree mutation.
    #[serde(default = "default_point_mutation")]
    #[schemars(range(min = 0.0, max = 1.0))]
    pub point_mutation_probability: f64,
    /// Evaluate every tree t as k_a + k_b t with two extra parameters per dataset (Operon's
    /// linear scaling; not in the thesis). Formulas then carry up to max_params + 2 parameters.
    #[serde(default)]
    pub linear_scaling: bool,
    /// Probability that a variable leaf of a new random tree is a weighted variable `k * x`
    /// with a parameter of its own while one of the max_params is free (Operon's leaves are
    /// all weighted; not in the thesis). 0 (default): bare variables, weights only by
    /// evolution. On the real sets of the `sr_real` bench 0.5 gave higher held-out R² on
    /// every set; on planted formulas with distractor columns it recovered fewer exactly.
    #[serde(default)]
    #[schemars(range(min = 0.0, max = 1.0))]
    pub weighted_variables: f64,
    /// The search's fitness uses a seeded random subset of at most this many training rows per
    /// dataset (large data); simplification and the reported fits use all training rows.
    #[serde(default)]
    pub search_rows: Option<usize>,
    /// Relative fitness loss a simplification step may cost.
    #[serde(default = "default_simplify_tolerance")]
    #[schemars(range(min = 0.0, max = 1.0))]
    pub simplify_tolerance: f64,
    /// The reported formula is the smallest on the Pareto front whose validation fitness is
    /// within this relative margin of the front's best (or within `selection_standard_errors`,
    /// whichever is wider).
    #[serde(default = "default_selection_tolerance")]
    #[schemars(range(min = 0.0, max = 1.0))]
    pub selection_tolerance: f64,
    /// ... or within this many standard errors of the difference to the best's validation
    /// error (from the paired squared residuals of the validation rows): the one-standard-error
    /// rule of model selection. 0 leaves the relative margin alone.
    #[serde(default = "default_selection_standard_errors")]
    #[schemars(range(min = 0.0, max = 10.0))]
    pub selection_standard_errors: f64,
}

fn default_functions() -> Vec<String> {
    ["add", "mul", "div", "exp", "pow"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}
fn default_population() -> usize {
    1000
}
fn default_generations() -> usize {
    100
}
fn default_max_nodes() -> usize {
    25
}
fn default_max_params() -> usize {
    8
}
fn default_initial_max_depth() -> usize {
    6
}
fn default_local_search() -> Method {
    Method::LevenbergMarquardt
}
fn default_true() -> bool {
    true
}
fn default_train_fraction() -> f64 {
    0.7
}
fn default_validity_margin() -> f64 {
    0.0
}
fn default_tournament_size() -> usize {
    5
}
fn default_elite() -> usize {
    1
}
fn default_crossover() -> f64 {
    0.6
}
fn default_point_mutation() -> f64 {
    0.2
}
fn default_simplify_tolerance() -> f64 {
    1e-3
}
fn default_selection_tolerance() -> f64 {
    0.01
}
fn default_selection_standard_errors() -> f64 {
    1.0
}

/// Most datasets one job takes.
pub const MAX_DATASETS: usize = 8;
pub use super::expr::MAX_PARAMS;

impl SrParams {
    /// A job with defaults for everything but target and inputs.
    pub fn new(target: &str, inputs: &[&str]) -> Self {
        SrParams {
            target: target.into(),
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            functions: default_functions(),
            population: default_population(),
            generations: default_generations(),
            max_nodes: default_max_nodes(),
            max_params: default_max_params(),
            initial_max_depth: default_initial_max_depth(),
            local_search: default_local_search(),
            local_search_iterations: None,
            train_fraction: default_train_fraction(),
            test_fraction: None,
            refuse_invalid: true,
            validity_margin: default_validity_margin(),
            split: Split::Random,
            folds: None,
            time_limit_s: None,
            target_mse: None,
            lags: BTreeMap::new(),
            formula: None,
            formula_parameters: None,
            train_fractions: None,
            tournament_size: default_tournament_size(),
            elite: default_elite(),
            crossover_probability: default_crossover(),
            point_mutation_probability: default_point_mutation(),
            linear_scaling: false,
            weighted_variables: 0.0,
            search_rows: None,
            simplify_tolerance: default_simplify_tolerance(),
            selection_tolerance: default_selection_tolerance(),
            selection_standard_errors: default_selection_standard_errors(),
        }
    }

    /// The parsed function set (after `validate`).
    pub fn function_set(&self) -> Vec<Func> {
        self.functions
            .iter()
            .filter_map(|f| Func::parse(f))
            .collect()
    }

    /// Names of the input variables the trees see: the inputs, then the lagged inputs.
    pub fn variable_names(&self) -> Vec<String> {
        let mut v = self.inputs.clone();
        for (col, lags) in &self.lags {
            v.extend(lags.iter().map(|d| format!("{col}_lag{d}")));
        }
        v
    }

    pub fn iterations(&self) -> usize {
        self.local_search_iterations
            .unwrap_or_else(|| self.local_search.default_iterations())
    }

    pub fn validate(&self) -> Result<(), SpecError> {
        check(!self.target.is_empty(), "params.target", || {
            "must name a column".into()
        })?;
        check(!self.inputs.is_empty(), "params.inputs", || {
            "must name at least one column".into()
        })?;
        check(self.inputs.len() <= 256, "params.inputs", || {
            "at most 256 inputs".into()
        })?;
        for (i, name) in self.inputs.iter().enumerate() {
            let field = format!("params.inputs[{i}]");
            check(!name.is_empty(), &field, || "must name a column".into())?;
            check(*name != self.target, &field, || {
                format!("`{name}` is the target")
            })?;
            check(!self.inputs[..i].contains(name), &field, || {
                format!("`{name}` is listed twice")
            })?;
        }
        check(!self.functions.is_empty(), "params.functions", || {
            "needs at least one function".into()
        })?;
        for (i, f) in self.functions.iter().enumerate() {
            let field = format!("params.functions[{i}]");
            let known: Vec<&str> = Func::ALL.iter().map(|f| f.name()).collect();
            check(Func::parse(f).is_some(), &field, || {
                format!("unknown function `{f}`; known: {}", known.join(", "))
            })?;
            check(!self.functions[..i].contains(f), &field, || {
                format!("`{f}` is listed twice")
            })?;
        }
        in_range(self.population, 2, 1_000_000, "params.population")?;
        in_range(self.generations, 0, 1_000_000, "params.generations")?;
        in_range(self.max_nodes, 1, 255, "params.max_nodes")?;
        in_range(self.max_params, 0, MAX_PARAMS, "params.max_params")?;
        in_range(self.initial_max_depth, 1, 16, "params.initial_max_depth")?;
        if let Some(n) = self.local_search_iterations {
            in_range(n, 1, 1_000_000, "params.local_search_iterations")?;
        }
        check(
            self.train_fraction > 0.0 && self.train_fraction <= 1.0,
            "params.train_fraction",
            || format!("must be in (0, 1], got {}", self.train_fraction),
        )?;
        if let Some(f) = self.test_fraction {
            check(f > 0.0 && f < 1.0, "params.test_fraction", || {
                format!("must be in (0, 1), got {f}")
            })?;
        }
        if let Split::Column(c) = &self.split {
            check(!c.is_empty(), "params.split.column", || {
                "must name a column".into()
            })?;
        }
        if let Some(t) = self.time_limit_s {
            check(t > 0.0 && t.is_finite(), "params.time_limit_s", || {
                format!("must be positive, got {t}")
            })?;
        }
        if let Some(t) = self.target_mse {
            check(t >= 0.0 && t.is_finite(), "params.target_mse", || {
                format!("must be >= 0, got {t}")
            })?;
        }
        for (col, lags) in &self.lags {
            let field = format!("params.lags.{col}");
            check(self.inputs.contains(col), &field, || {
                format!("`{col}` is not one of params.inputs")
            })?;
            check(!lags.is_empty(), &field, || {
                "needs at least one delay".into()
            })?;
            for (i, &d) in lags.iter().enumerate() {
                in_range(d, 1, 100_000, &format!("{field}[{i}]"))?;
                check(!lags[..i].contains(&d), &format!("{field}[{i}]"), || {
                    format!("delay {d} is listed twice")
                })?;
            }
        }
        let names = self.variable_names();
        for (i, n) in names.iter().enumerate().skip(self.inputs.len()) {
            check(!names[..i].contains(n), "params.lags", || {
                format!("lagged input `{n}` collides with an input")
            })?;
        }
        if let Some(f) = &self.formula {
            let e = format::parse(f, &names, self.max_params)
                .map_err(|e| SpecError::new("params.formula", format!("{e}")))?;
            check(e.complexity() <= self.max_nodes, "params.formula", || {
                format!(
                    "has size {} (nodes, a weighted variable k * x counting one), more than params.max_nodes = {}",
                    e.complexity(),
                    self.max_nodes
                )
            })?;
        }
        if let Some(m) = &self.formula_parameters {
            check(self.formula.is_some(), "params.formula_parameters", || {
                "needs params.formula".into()
            })?;
            for (k, v) in m {
                let field = format!("params.formula_parameters.{k}");
                let index = k.strip_prefix('k').and_then(|n| n.parse::<usize>().ok());
                check(
                    index.is_some_and(|i| {
                        (1..=self.max_params).contains(&i) && *k == format!("k{}", i)
                    }),
                    &field,
                    || format!("must be one of k1..k{}", self.max_params),
                )?;
                check(v.is_finite(), &field, || "must be finite".into())?;
            }
        }
        if let Some(fs) = &self.train_fractions {
            check(
                !fs.is_empty() && fs.len() <= 100,
                "params.train_fractions",
                || "1 to 100 fractions".into(),
            )?;
            for (i, &f) in fs.iter().enumerate() {
                check(
                    f > 0.0 && f < 1.0,
                    &format!("params.train_fractions[{i}]"),
                    || format!("must be in (0, 1), got {f}"),
                )?;
            }
        }
        in_range(
            self.tournament_size,
            1,
            self.population,
            "params.tournament_size",
        )?;
        in_range(self.elite, 0, self.population - 1, "params.elite")?;
        in_range(
            self.crossover_probability,
            0.0,
            1.0,
            "params.crossover_probability",
        )?;
        in_range(
            self.point_mutation_probability,
            0.0,
            1.0,
            "params.point_mutation_probability",
        )?;
        in_range(
            self.weighted_variables,
            0.0,
            1.0,
            "params.weighted_variables",
        )?;
        check(
            self.crossover_probability + self.point_mutation_probability <= 1.0,
            "params.point_mutation_probability",
            || "crossover and point mutation probabilities must sum to at most 1".into(),
        )?;
        in_range(
            self.simplify_tolerance,
            0.0,
            1.0,
            "params.simplify_tolerance",
        )?;
        in_range(
            self.selection_tolerance,
            0.0,
            1.0,
            "params.selection_tolerance",
        )?;
        in_range(
            self.selection_standard_errors,
            0.0,
            10.0,
            "params.selection_standard_errors",
        )?;
        in_range(self.validity_margin, 0.0, 10.0, "params.validity_margin")?;
        if let Some(k) = self.folds {
            in_range(k, 2, 20, "params.folds")?;
            check(
                !matches!(self.split, Split::Column(_)),
                "params.folds",
                || {
                    "k-fold selection draws its own validation rows; it cannot be combined with a column split".into()
                },
            )?;
            check(self.lags.is_empty(), "params.folds", || {
                "k-fold selection does not build lagged inputs; use lags without folds".into()
            })?;
        }
        Ok(())
    }

    /// Checks the datasets have every column the job reads; lags need time series.
    pub fn check_inputs(&self, datasets: &[DatasetInfo]) -> Result<(), SpecError> {
        check(
            (1..=MAX_DATASETS).contains(&datasets.len()),
            "datasets",
            || {
                format!(
                    "an sr job takes 1 to {MAX_DATASETS} datasets, got {}",
                    datasets.len()
                )
            },
        )?;
        for d in datasets {
            let has = |c: &str| d.columns.iter().any(|x| x == c);
            if !has(&self.target) {
                return Err(SpecError::missing_column(
                    "params.target",
                    &d.id,
                    &self.target,
                ));
            }
            for (i, c) in self.inputs.iter().enumerate() {
                if !has(c) {
                    return Err(SpecError::missing_column(
                        format!("params.inputs[{i}]"),
                        &d.id,
                        c,
                    ));
                }
            }
            if let Split::Column(c) = &self.split
                && !has(c)
            {
                return Err(SpecError::missing_column("params.split.column", &d.id, c));
            }
            if !self.lags.is_empty() && d.kind == DatasetKind::Static {
                return Err(SpecError::new(
                    "params.lags",
                    format!(
                        "dataset {} is static (one operating point per row); delays need time series",
                        d.id
                    ),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn refused(p: &SrParams) -> String {
        p.validate().expect_err("should be refused").field
    }

    #[test]
    fn defaults_are_table_4_2() {
        let p = SrParams::new("y", &["x1"]);
        assert_eq!(
            (
                p.population,
                p.generations,
                p.max_nodes,
                p.max_params,
                p.initial_max_depth
            ),
            (1000, 100, 25, 8, 6)
        );
        assert_eq!(
            p.function_set(),
            vec![Func::Add, Func::Mul, Func::Div, Func::Exp, Func::Pow]
        );
        p.validate().unwrap();
    }

    #[test]
    fn refusals_name_the_field() {
        let base = SrParams::new("y", &["x1", "x2"]);
        let with = |f: &dyn Fn(&mut SrParams)| {
            let mut p = base.clone();
            f(&mut p);
            refused(&p)
        };
        assert_eq!(with(&|p| p.target.clear()), "params.target");
        assert_eq!(with(&|p| p.inputs.clear()), "params.inputs");
        assert_eq!(with(&|p| p.inputs.push("x1".into())), "params.inputs[2]");
        assert_eq!(with(&|p| p.inputs.push("y".into())), "params.inputs[2]");
        assert_eq!(
            with(&|p| p.functions = vec!["add".into(), "sin".into()]),
            "params.functions[1]"
        );
        assert_eq!(
            with(&|p| p.functions = vec!["add".into(), "add".into()]),
            "params.functions[1]"
        );
        assert_eq!(with(&|p| p.functions.clear()), "params.functions");
        assert_eq!(with(&|p| p.population = 1), "params.population");
        assert_eq!(with(&|p| p.max_nodes = 0), "params.max_nodes");
        assert_eq!(with(&|p| p.max_params = 17), "params.max_params");
        assert_eq!(
            with(&|p| p.initial_max_depth = 0),
            "params.initial_max_depth"
        );
        assert_eq!(
            with(&|p| p.local_search_iterations = Some(0)),
            "params.local_search_iterations"
        );
        assert_eq!(with(&|p| p.train_fraction = 0.0), "params.train_fraction");
        assert_eq!(with(&|p| p.train_fraction = 1.5), "params.train_fraction");
        assert_eq!(
            with(&|p| p.test_fraction = Some(1.0)),
            "params.test_fraction"
        );
        assert_eq!(
            with(&|p| p.split = Split::Column(String::new())),
            "params.split.column"
        );
        assert_eq!(
            with(&|p| p.time_limit_s = Some(-1.0)),
            "params.time_limit_s"
        );
        assert_eq!(
            with(&|p| p.target_mse = Some(f64::NAN)),
            "params.target_mse"
        );
        assert_eq!(
            with(&|p| {
                p.lags.insert("z".into(), vec![1]);
            }),
            "params.lags.z"
        );
        assert_eq!(
            with(&|p| {
                p.lags.insert("x1".into(), vec![]);
            }),
            "params.lags.x1"
        );
        assert_eq!(
            with(&|p| {
                p.lags.insert("x1".into(), vec![0]);
            }),
            "params.lags.x1[0]"
        );
        assert_eq!(
            with(&|p| {
                p.lags.insert("x1".into(), vec![2, 2]);
            }),
            "params.lags.x1[1]"
        );
        assert_eq!(
            with(&|p| p.formula = Some("x1 + q".into())),
            "params.formula"
        );
        assert_eq!(
            with(&|p| p.formula = Some("k9 * x1".into())),
            "params.formula"
        );
        assert_eq!(
            with(&|p| {
                p.max_nodes = 5;
                p.formula = Some("x1 + x1 + x1 + x1".into());
            }),
            "params.formula"
        );
        assert_eq!(
            with(&|p| p.train_fractions = Some(vec![0.5, 1.0])),
            "params.train_fractions[1]"
        );
        let start = |k: &str, v: f64| Some([(k.to_string(), v)].into_iter().collect());
        assert_eq!(
            with(&|p| p.formula_parameters = start("k1", 1.0)),
            "params.formula_parameters"
        );
        let refit = |p: &mut SrParams| p.formula = Some("k1 * x1".into());
        assert_eq!(
            with(&|p| {
                refit(p);
                p.formula_parameters = start("k9", 1.0)
            }),
            "params.formula_parameters.k9"
        );
        assert_eq!(
            with(&|p| {
                refit(p);
                p.formula_parameters = start("q", 1.0)
            }),
            "params.formula_parameters.q"
        );
        assert_eq!(
            with(&|p| {
                refit(p);
                p.formula_parameters = start("k01", 1.0)
            }),
            "params.formula_parameters.k01"
        );
        assert_eq!(
            with(&|p| {
                refit(p);
                p.formula_parameters = start("k1", f64::NAN)
            }),
            "params.formula_parameters.k1"
        );
        assert_eq!(
            with(&|p| p.train_fractions = Some(vec![])),
            "params.train_fractions"
        );
        assert_eq!(with(&|p| p.tournament_size = 0), "params.tournament_size");
        assert_eq!(with(&|p| p.elite = 1000), "params.elite");
        assert_eq!(
            with(&|p| p.crossover_probability = 1.1),
            "params.crossover_probability"
        );
        assert_eq!(
            with(&|p| p.point_mutation_probability = 0.5),
            "params.point_mutation_probability"
        );
        assert_eq!(
            with(&|p| p.weighted_variables = 1.5),
            "params.weighted_variables"
        );
        assert_eq!(
            with(&|p| p.weighted_variables = f64::NAN),
            "params.weighted_variables"
        );
        assert_eq!(
            with(&|p| p.simplify_tolerance = -1.0),
            "params.simplify_tolerance"
        );
        assert_eq!(
            with(&|p| p.selection_tolerance = 2.0),
            "params.selection_tolerance"
        );
        assert_eq!(
            with(&|p| p.selection_standard_errors = -0.5),
            "params.selection_standard_errors"
        );
        assert_eq!(
            with(&|p| p.validity_margin = -0.1),
            "params.validity_margin"
        );
        assert_eq!(with(&|p| p.folds = Some(1)), "params.folds");
        assert_eq!(
            with(&|p| {
                p.folds = Some(5);
                p.split = Split::Column("year".into());
            }),
            "params.folds"
        );
        assert_eq!(
            with(&|p| {
                p.folds = Some(5);
                p.lags.insert("x1".into(), vec![1]);
            }),
            "params.folds"
        );
        let mut ok = base.clone();
        ok.lags.insert("x1".into(), vec![1, 3]);
        ok.formula = Some("x1_lag3 * k1 + x2".into());
        ok.validate().unwrap();
    }

    #[test]
    fn missing_columns_and_static_lags_are_refused() {
        let info = |cols: &[&str], kind| DatasetInfo {
            id: "ds1".into(),
            kind,
            columns: cols.iter().map(|s| s.to_string()).collect(),
            meta: None,
        };
        let p = SrParams::new("y", &["x1", "x2"]);
        let e = p
            .check_inputs(&[info(&["y", "x1"], DatasetKind::Table)])
            .unwrap_err();
        assert_eq!(
            (e.field.as_str(), e.column.as_deref()),
            ("params.inputs[1]", Some("x2"))
        );
        let e = p
            .check_inputs(&[info(&["x1", "x2"], DatasetKind::Table)])
            .unwrap_err();
        assert_eq!(e.field, "params.target");
        let mut q = p.clone();
        q.split = Split::Column("val".into());
        assert_eq!(
            q.check_inputs(&[info(&["y", "x1", "x2"], DatasetKind::Table)])
                .unwrap_err()
                .field,
            "params.split.column"
        );
        let mut q = p.clone();
        q.lags.insert("x1".into(), vec![1]);
        assert_eq!(
            q.check_inputs(&[info(&["y", "x1", "x2"], DatasetKind::Static)])
                .unwrap_err()
                .field,
            "params.lags"
        );
        q.check_inputs(&[info(&["y", "x1", "x2"], DatasetKind::Transient)])
            .unwrap();
        assert_eq!(
            p.check_inputs(&vec![info(&["y", "x1", "x2"], DatasetKind::Table); 9])
                .unwrap_err()
                .field,
            "datasets"
        );
    }
}
