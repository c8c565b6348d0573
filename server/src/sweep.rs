//! Sweeps (docs/api.md, "Sweeps"): one job spec with a `sweep` field fans out into child jobs,
//! one per seed and input subset, that any worker claims like any other job; the parent (kind
//! `sweep`) holds no worker and ends with its last child (`store::sweeps`). Its result is
//! gathered from the children's own records and results when it is read, so it cannot say
//! other than they do.

use std::collections::BTreeSet;

use calib_worker::job::JobResult;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::error::Error;
use crate::store::Store;
use crate::store::jobs::{JobRecord, JobState};

/// The most children one sweep may have.
pub const MAX_CHILDREN: usize = 256;

/// The `sweep` field of a job spec: what the children vary.
#[derive(Debug, Clone, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// Seeds, one child each (per input subset); default: the spec's own `seed` alone.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub seeds: Vec<u64>,
    /// `sr` only: input subsets, each child's `params.inputs` (one child per subset and seed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inputs: Vec<Vec<String>>,
    /// `sr` only: take the input subsets from a succeeded `ivs` job's front instead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ivs_front: Option<IvsFront>,
}

/// Input subsets from an ivs job's front (thesis 5.10): for each number of selected inputs, its
/// `top` best subsets, each with the ivs job's always-in columns first.
#[derive(Debug, Clone, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct IvsFront {
    /// A succeeded ivs job's id.
    pub job: String,
    /// Best subsets taken per number of selected inputs.
    #[serde(default = "one")]
    #[schemars(range(min = 1))]
    pub top: usize,
    /// Only these numbers of selected inputs (default: every size on the front).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sizes: Vec<usize>,
}

fn one() -> usize {
    1
}

/// One child to queue: its seed and, for sr, its inputs with where they came from (the field
/// path a refusal of them names).
#[derive(Debug, Clone, PartialEq)]
pub struct ChildPlan {
    pub seed: u64,
    pub inputs: Option<(Vec<String>, String)>,
}

/// The children of a sweep over `seeds` and `subsets` (subset-major: every seed of the first
/// subset, then of the second...), or a refusal naming the field.
pub fn plan(
    kind: &str,
    spec_seed: u64,
    sweep: &SweepSpec,
    subsets: Vec<(Vec<String>, String)>,
) -> Result<Vec<ChildPlan>, Error> {
    if kind != "sr" && kind != "ivs" {
        return Err(Error::invalid(
            "sweep",
            format!("a sweep runs sr or ivs jobs, not {kind}"),
        ));
    }
    if kind != "sr" && (!sweep.inputs.is_empty() || sweep.ivs_front.is_some()) {
        return Err(Error::invalid(
            if sweep.inputs.is_empty() {
                "sweep.ivs_front"
            } else {
                "sweep.inputs"
            },
            "input subsets are swept for sr jobs only",
        ));
    }
    let mut seen = BTreeSet::new();
    for (i, s) in sweep.seeds.iter().enumerate() {
        if !seen.insert(*s) {
            return Err(Error::invalid(
                &format!("sweep.seeds[{i}]"),
                format!("seed {s} is given twice"),
            ));
        }
    }
    let seeds = if sweep.seeds.is_empty() {
        vec![spec_seed]
    } else {
        sweep.seeds.clone()
    };
    let subsets: Vec<Option<(Vec<String>, String)>> = if subsets.is_empty() {
        vec![None]
    } else {
        subsets.into_iter().map(Some).collect()
    };
    let n = seeds.len() * subsets.len();
    if n > MAX_CHILDREN {
        return Err(Error::invalid(
            "sweep",
            format!("the sweep would have {n} children, more than {MAX_CHILDREN}"),
        ));
    }
    if n < 2 {
        return Err(Error::invalid(
            "sweep",
            "a sweep needs at least two children (two seeds or two input subsets)",
        ));
    }
    Ok(subsets
        .iter()
        .flat_map(|sub| {
            seeds.iter().map(move |&seed| ChildPlan {
                seed,
                inputs: sub.clone(),
            })
        })
        .collect())
}

/// The given input subsets with their field paths; empty and repeated subsets are refused.
pub fn given_subsets(sweep: &SweepSpec) -> Result<Vec<(Vec<String>, String)>, Error> {
    if !sweep.inputs.is_empty() && sweep.ivs_front.is_some() {
        return Err(Error::invalid(
            "sweep.ivs_front",
            "give either `inputs` or `ivs_front`, not both",
        ));
    }
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for (k, s) in sweep.inputs.iter().enumerate() {
        let field = format!("sweep.inputs[{k}]");
        if s.is_empty() {
            return Err(Error::invalid(&field, "an input subset needs a column"));
        }
        if !seen.insert(s.clone()) {
            return Err(Error::invalid(&field, "this input subset is given twice"));
        }
        out.push((s.clone(), field));
    }
    Ok(out)
}

/// The input subsets of a succeeded ivs job's front (`ivs_front`), each the job's always-in
/// columns then the selected ones; empty and repeated subsets are left out.
pub fn front_subsets(
    front: &IvsFront,
    result: &calib_worker::ivs::IvsResult,
) -> Result<Vec<(Vec<String>, String)>, Error> {
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for size in &result.front {
        if !front.sizes.is_empty() && !front.sizes.contains(&size.size) {
            continue;
        }
        for e in size.entries.iter().take(front.top) {
            let mut inputs = result.always_in.clone();
            inputs.extend(e.inputs.iter().cloned());
            if inputs.is_empty() || !seen.insert(inputs.clone()) {
                continue;
            }
            out.push((inputs, "sweep.ivs_front".to_string()));
        }
    }
    if out.is_empty() {
        return Err(Error::invalid(
            "sweep.ivs_front",
            format!(
                "ivs job {} has no input subset of the sizes asked for",
                front.job
            ),
        ));
    }
    Ok(out)
}

/// Moves a refusal of a child's `params.inputs` to the sweep field its inputs came from.
pub fn child_refusal(e: Error, child: &ChildPlan) -> Error {
    match (e, &child.inputs) {
        (Error::Invalid(mut s), Some((_, field))) if s.field.starts_with("params.inputs") => {
            let rest = &s.field["params.inputs".len()..];
            s.field = if field.starts_with("sweep.inputs") {
                format!("{field}{rest}")
            } else {
                field.clone()
            };
            Error::Invalid(s)
        }
        (e, _) => e,
    }
}

/// A sweep's result: every child with its outcome and score, and the best child.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct SweepResult {
    /// The children's job kind (`sr` or `ivs`).
    pub kind: String,
    /// Every child, in the order they were queued (subset-major, then seed).
    pub children: Vec<ChildReport>,
    /// The child with the lowest validation error among those that succeeded (the first
    /// such in queue order on a tie); `null` when none succeeded with one.
    pub best: Option<String>,
    pub succeeded: usize,
    /// Children that failed or were cancelled, with their errors in `children`.
    pub failed: Vec<String>,
}

/// One child of a sweep.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct ChildReport {
    pub id: String,
    pub state: JobState,
    pub seed: u64,
    /// sr: the child's inputs; ivs: the best subset it selected (once succeeded).
    pub inputs: Option<Vec<String>>,
    /// sr: the validation fitness (sum of the datasets' validation MSEs, 5.5); ivs: the best
    /// subset's sum of validation MSEs (Fig. 5.4). `null` before success or without
    /// validation rows.
    pub validation_error: Option<f64>,
    /// sr: the training fitness; ivs: the best subset's fitness J (5.10).
    pub train_error: Option<f64>,
    /// sr: the chosen formula in text syntax.
    pub formula: Option<String>,
    /// Why the child failed.
    pub error: Option<String>,
    /// Whether this is the sweep's best child.
    pub best: bool,
}

/// The child's seed and inputs as its stored spec says.
fn spec_of(child: &JobRecord) -> (u64, Option<Vec<String>>) {
    let v: Value = serde_json::from_str(&child.spec_json).unwrap_or_default();
    let seed = v.get("seed").and_then(Value::as_u64).unwrap_or(0);
    let inputs = v
        .pointer("/params/inputs")
        .and_then(|i| serde_json::from_value(i.clone()).ok());
    (seed, inputs)
}

/// Gathers sweep `parent`'s result from its children's records and results.
pub async fn gather(store: &Store, parent: &JobRecord) -> Result<SweepResult, Error> {
    let kind = serde_json::from_str::<Value>(&parent.spec_json)
        .ok()
        .and_then(|v| v.get("kind").and_then(Value::as_str).map(String::from))
        .unwrap_or_default();
    let children = store.jobs_where(None, None, Some(&parent.id)).await?;
    let mut reports = Vec::with_capacity(children.len());
    for c in &children {
        let (seed, mut inputs) = spec_of(c);
        let mut r = ChildReport {
            id: c.id.clone(),
            state: c.state,
            seed,
            inputs: None,
            validation_error: None,
            train_error: None,
            formula: None,
            error: c.error.clone(),
            best: false,
        };
        if c.state == JobState::Succeeded
            && let Some(json) = store.result(&c.id).await?
        {
            match crate::results::load(&c.kind, json).await?.result {
                JobResult::Sr(s) => {
                    r.validation_error = s.validation_fitness.filter(|v| v.is_finite());
                    r.train_error = Some(s.train_fitness).filter(|v| v.is_finite());
                    r.formula = Some(s.formula.text.clone());
                }
                JobResult::Ivs(s) => {
                    let mut selected = s.always_in.clone();
                    selected.extend(s.best.inputs.iter().cloned());
                    inputs = Some(selected);
                    r.validation_error = Some(s.best.mse_sum).filter(|v| v.is_finite());
                    r.train_error = Some(s.best.fitness).filter(|v| v.is_finite());
                }
                _ => {}
            }
        }
        r.inputs = inputs;
        reports.push(r);
    }
    let best = best_index(&reports);
    if let Some(b) = best {
        reports[b].best = true;
    }
    Ok(SweepResult {
        kind,
        best: best.map(|b| reports[b].id.clone()),
        succeeded: reports
            .iter()
            .filter(|r| r.state == JobState::Succeeded)
            .count(),
        failed: reports
            .iter()
            .filter(|r| matches!(r.state, JobState::Failed | JobState::Cancelled))
            .map(|r| r.id.clone())
            .collect(),
        children: reports,
    })
}

/// The succeeded child with the lowest validation error, the first on a tie.
fn best_index(reports: &[ChildReport]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, r) in reports.iter().enumerate() {
        if r.state != JobState::Succeeded {
            continue;
        }
        if let Some(v) = r.validation_error
            && best.is_none_or(|(_, b)| v < b)
        {
            best = Some((i, v));
        }
    }
    best.map(|(i, _)| i)
}

#[cfg(test)]
mod tests;
