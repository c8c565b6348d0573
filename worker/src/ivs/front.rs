//! The Pareto front of the selection (thesis 5.4, Fig. 5.4, Tables 5.2 and 5.3): the best
//! subsets for each number of inputs, and optionally the front of error against input cost.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::fitness::{Evaluation, Score};

/// How one subset does on one dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct DatasetScore {
    /// The dataset's id.
    pub dataset: String,
    #[serde(flatten)]
    pub score: Score,
}

/// One subset on a front.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FrontEntry {
    /// The selected candidates (the always-in columns are part of every model and not listed).
    pub inputs: Vec<String>,
    /// J (5.10) with the penalty f (4.4).
    pub fitness: f64,
    /// The sum of the datasets' validation MSEs without f (Fig. 5.4 plots this).
    pub mse_sum: f64,
    /// Total cost of `inputs` when costs were given.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub cost: Option<f64>,
    pub datasets: Vec<DatasetScore>,
}

/// The best subsets with `size` selected candidates, best first.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FrontSize {
    pub size: usize,
    pub entries: Vec<FrontEntry>,
}

/// Turns evaluated subsets into front entries.
pub struct FrontBuilder<'a> {
    pub candidates: &'a [String],
    pub dataset_ids: &'a [String],
    /// Cost per candidate (same order as `candidates`) when costs were given.
    pub costs: Option<Vec<f64>>,
}

impl FrontBuilder<'_> {
    fn cost(&self, subset: &[bool]) -> Option<f64> {
        self.costs.as_ref().map(|c| {
            subset
                .iter()
                .zip(c)
                .filter(|(b, _)| **b)
                .map(|(_, c)| c)
                .sum()
        })
    }

    pub fn entry(&self, subset: &[bool], e: &Evaluation) -> FrontEntry {
        FrontEntry {
            inputs: subset
                .iter()
                .zip(self.candidates)
                .filter(|(b, _)| **b)
                .map(|(_, n)| n.clone())
                .collect(),
            fitness: e.fitness,
            mse_sum: e.mse_sum,
            cost: self.cost(subset),
            datasets: self
                .dataset_ids
                .iter()
                .zip(&e.scores)
                .map(|(id, s)| DatasetScore {
                    dataset: id.clone(),
                    score: *s,
                })
                .collect(),
        }
    }

    /// For every size evaluated, from 0 (always-in columns only) up, the `top_k` lowest-error
    /// subsets of that size (ties broken by the bit string, so the order is fixed). Sizes never
    /// evaluated are left out, so every listed size has entries.
    pub fn by_size(&self, cache: &BTreeMap<Vec<bool>, Evaluation>, top_k: usize) -> Vec<FrontSize> {
        let largest = cache.values().map(|e| e.selected).max().unwrap_or(0);
        let mut sizes: Vec<Vec<(&Vec<bool>, &Evaluation)>> = vec![Vec::new(); largest + 1];
        for (s, e) in cache {
            sizes[e.selected].push((s, e));
        }
        sizes
            .into_iter()
            .enumerate()
            .filter(|(_, v)| !v.is_empty())
            .map(|(size, mut v)| {
                v.sort_by(|a, b| a.1.mse_sum.total_cmp(&b.1.mse_sum).then(a.0.cmp(b.0)));
                FrontSize {
                    size,
                    entries: v
                        .into_iter()
                        .take(top_k)
                        .map(|(s, e)| self.entry(s, e))
                        .collect(),
                }
            })
            .collect()
    }

    /// The subsets no other evaluated subset beats in both total cost and error (`mse_sum`),
    /// cheapest first. `None` without costs.
    pub fn by_cost(&self, cache: &BTreeMap<Vec<bool>, Evaluation>) -> Option<Vec<FrontEntry>> {
        self.costs.as_ref()?;
        let mut all: Vec<(f64, &Vec<bool>, &Evaluation)> = cache
            .iter()
            .map(|(s, e)| (self.cost(s).unwrap_or(0.0), s, e))
            .collect();
        all.sort_by(|a, b| {
            a.0.total_cmp(&b.0)
                .then(a.2.mse_sum.total_cmp(&b.2.mse_sum))
                .then(a.1.cmp(b.1))
        });
        let mut best = f64::INFINITY;
        let mut front = Vec::new();
        for (_, s, e) in all {
            if e.mse_sum < best {
                best = e.mse_sum;
                front.push(self.entry(s, e));
            }
        }
        Some(front)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn eval(mse: f64, selected: usize) -> Evaluation {
        let s = Score {
            validation_mse: mse,
            validation_mse_units: 4.0 * mse,
            r2: 1.0 - mse,
        };
        Evaluation {
            fitness: mse,
            mse_sum: mse,
            selected,
            scores: vec![s],
        }
    }

    #[test]
    fn fronts_by_size_and_by_cost() {
        let names: Vec<String> = ["a", "b", "c"].iter().map(|s| s.to_string()).collect();
        let ids = vec!["d1".to_string()];
        let mut cache = BTreeMap::new();
        cache.insert(vec![true, false, false], eval(0.5, 1));
        cache.insert(vec![false, true, false], eval(0.3, 1));
        cache.insert(vec![false, false, true], eval(0.9, 1));
        cache.insert(vec![true, true, false], eval(0.2, 2));
        cache.insert(vec![true, true, true], eval(0.25, 3));
        let b = FrontBuilder {
            candidates: &names,
            dataset_ids: &ids,
            costs: Some(vec![1.0, 10.0, 0.5]),
        };
        let front = b.by_size(&cache, 2);
        // Size 0 was never evaluated: it is left out, not listed empty.
        let sizes: Vec<usize> = front.iter().map(|f| f.size).collect();
        assert_eq!(sizes, vec![1, 2, 3]);
        assert!(front.iter().all(|f| !f.entries.is_empty()));
        assert_eq!(
            front[0]
                .entries
                .iter()
                .map(|e| e.inputs.clone())
                .collect::<Vec<_>>(),
            vec![vec!["b"], vec!["a"]]
        );
        assert_eq!(front[1].entries[0].cost, Some(11.0));
        assert_eq!(front[0].entries[0].datasets[0].dataset, "d1");
        let by_cost = b.by_cost(&cache).unwrap();
        let picked: Vec<(Vec<String>, f64)> = by_cost
            .iter()
            .map(|e| (e.inputs.clone(), e.cost.unwrap()))
            .collect();
        let want = |v: &[&str], c: f64| (v.iter().map(|s| s.to_string()).collect::<Vec<_>>(), c);
        assert_eq!(
            picked,
            vec![
                want(&["c"], 0.5),
                want(&["a"], 1.0),
                want(&["b"], 10.0),
                want(&["a", "b"], 11.0)
            ]
        );
        assert!(FrontBuilder { costs: None, ..b }.by_cost(&cache).is_none());
    }
}
