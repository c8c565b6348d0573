//! The fitness of one input subset (thesis 4.1, eqs. (4.3), (4.4) and (5.10)): per dataset a
//! network trained on the training rows and scored on the validation rows, summed over the
//! datasets and penalised when more inputs are selected than desired.
//!
//! The thesis speaks of one training and one validation set; here the validation rows serve both
//! the `trainlm` validation stop and the score, as in the thesis's two-way split. The thesis also
//! stores each subset's model output; only the fitness and scores are kept (the memo is for
//! avoiding repeats, and outputs of thousands of subsets would dominate the result's size).

use serde::{Deserialize, Serialize};

use super::network::{LmOptions, Mlp, Samples, train_lm};
use crate::progress::CancelFlag;
use crate::rng::Rng;

/// Stream key of the network starts (see [`Fitness::evaluate`]).
const START_KEY: u64 = 0x0053_5441_5254;

/// One dataset prepared for the fitness: every model column (always-in columns first, then the
/// candidates) scaled to [-1, 1] by the training rows' min and max (MATLAB's `mapminmax`), and
/// the target standardised by the training rows' mean and standard deviation, so the MSE is
/// in units of the target's variance and comparable across subsets and datasets.
#[derive(Debug, Clone)]
pub struct Prepared {
    /// Scaled model columns on the training rows, one `Vec` per column.
    train: Vec<Vec<f64>>,
    validation: Vec<Vec<f64>>,
    train_y: Vec<f64>,
    validation_y: Vec<f64>,
    /// Target mean and standard deviation on the training rows [target units].
    pub target_mean: f64,
    pub target_std: f64,
}

/// Scales `values` to [-1, 1] by `lo..hi`; a constant column (no spread on the training rows)
/// becomes all zeros, so it carries no information and cannot produce NaN.
fn map_min_max(values: &[f64], lo: f64, hi: f64) -> Vec<f64> {
    let span = hi - lo;
    if span.is_nan() || span <= 1e-12 * lo.abs().max(hi.abs()).max(1e-300) {
        return vec![0.0; values.len()];
    }
    values.iter().map(|v| 2.0 * (v - lo) / span - 1.0).collect()
}

impl Prepared {
    /// `columns`: the model columns (always-in first, then the candidates), `target`, and for
    /// every row whether it is a validation row. Needs at least two training rows and one
    /// validation row (the caller checks).
    pub fn new(columns: &[&[f64]], target: &[f64], is_validation: &[bool]) -> Self {
        let pick = |c: &[f64], val: bool| -> Vec<f64> {
            c.iter()
                .zip(is_validation)
                .filter(|(_, v)| **v == val)
                .map(|(x, _)| *x)
                .collect()
        };
        let (mut train, mut validation) = (Vec::new(), Vec::new());
        for c in columns {
            let t = pick(c, false);
            let lo = t.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = t.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            validation.push(map_min_max(&pick(c, true), lo, hi));
            train.push(map_min_max(&t, lo, hi));
        }
        let (ty, vy) = (pick(target, false), pick(target, true));
        let mean = ty.iter().sum::<f64>() / ty.len() as f64;
        let var = ty.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / ty.len() as f64;
        let std = if var.sqrt() > 1e-12 * mean.abs().max(1e-300) {
            var.sqrt()
        } else {
            1.0
        };
        let z = |v: &[f64]| v.iter().map(|x| (x - mean) / std).collect::<Vec<_>>();
        Prepared {
            train,
            validation,
            train_y: z(&ty),
            validation_y: z(&vy),
            target_mean: mean,
            target_std: std,
        }
    }

    pub fn train_rows(&self) -> usize {
        self.train_y.len()
    }

    pub fn validation_rows(&self) -> usize {
        self.validation_y.len()
    }
}

/// Row-major input matrix of the chosen columns.
fn gather(columns: &[Vec<f64>], chosen: &[usize], rows: usize) -> Vec<f64> {
    let mut x = Vec::with_capacity(rows * chosen.len());
    let picked: Vec<&[f64]> = chosen.iter().map(|&c| &columns[c][..rows]).collect();
    for k in 0..rows {
        x.extend(picked.iter().map(|c| c[k]));
    }
    x
}

/// How one subset does on one dataset (validation rows).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct Score {
    /// MSE of the standardised target (unit: target variance) (4.3) without the factor f.
    pub validation_mse: f64,
    /// The same MSE in the target's own units squared.
    pub validation_mse_units: f64,
    /// 1 - SSE / SST on the validation rows.
    pub r2: f64,
}

/// The fitness of one subset.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// J of (5.10): the sum of the datasets' validation MSEs times f (4.4).
    pub fitness: f64,
    /// The same sum without f (what the thesis's Pareto front, Fig. 5.4, plots).
    pub mse_sum: f64,
    /// Number of selected candidates (always-in columns not counted).
    pub selected: usize,
    /// One per dataset, in input order.
    pub scores: Vec<Score>,
}

/// Penalty factor f (4.4): 1 up to `n_desired` selected inputs, then n_sel - n_des + 1.
/// n_sel counts the selected candidates only, not the always-in operating point, as in thesis
/// 5.4 ("three, in addition to the operating point variables").
pub fn penalty(selected: usize, n_desired: usize) -> f64 {
    if selected <= n_desired {
        1.0
    } else {
        (selected - n_desired + 1) as f64
    }
}

/// Everything the fitness needs, shared read-only by the parallel evaluations.
#[derive(Debug, Clone)]
pub struct Fitness {
    /// Per dataset its folds: one split (train/validation rows), or k of k-fold
    /// cross-validation, each validating on its own rows once.
    pub datasets: Vec<Vec<Prepared>>,
    /// Number of always-in columns (the first model columns of every dataset).
    pub always_in: usize,
    pub n_desired: usize,
    pub hidden: usize,
    /// Network starts per dataset; the best by validation MSE counts.
    pub restarts: usize,
    pub lm: LmOptions,
    pub seed: u64,
}

impl Fitness {
    /// Networks trained per evaluated subset.
    pub fn networks_per_subset(&self) -> usize {
        self.restarts * self.datasets.iter().map(Vec::len).sum::<usize>()
    }

    /// Fitness of `subset` (one flag per candidate). Each start's initial weights come from a
    /// stream derived from the job seed, the dataset, the start and the subset's bits, so a subset
    /// always gets the same fitness whenever and on whichever thread it is evaluated.
    pub fn evaluate(&self, subset: &[bool], cancel: &CancelFlag) -> Evaluation {
        let chosen: Vec<usize> = (0..self.always_in)
            .chain(
                subset
                    .iter()
                    .enumerate()
                    .filter(|(_, b)| **b)
                    .map(|(i, _)| self.always_in + i),
            )
            .collect();
        let mut key = vec![START_KEY, 0, 0];
        key.extend(subset.chunks(64).map(|w| {
            w.iter()
                .enumerate()
                .fold(0u64, |a, (i, &b)| a | ((b as u64) << i))
        }));
        let mut scores = Vec::with_capacity(self.datasets.len());
        for (d, folds) in self.datasets.iter().enumerate() {
            // Per fold the best start's validation MSE; the dataset's score is their mean, its
            // R^2 pooled over the folds (1 - sum SSE / sum SST, in target units).
            let (mut mse_sum, mut units_sum, mut sse, mut sst) = (0.0, 0.0, 0.0, 0.0);
            for (f, data) in folds.iter().enumerate() {
                key[1] = d as u64 | (f as u64) << 32;
                let mse = self.best_start(data, &chosen, &mut key, cancel);
                let scale = data.target_std * data.target_std;
                let rows = data.validation_rows() as f64;
                let mean = data.validation_y.iter().sum::<f64>() / rows;
                mse_sum += mse;
                units_sum += mse * scale;
                sse += mse * rows * scale;
                sst += data
                    .validation_y
                    .iter()
                    .map(|v| (v - mean).powi(2))
                    .sum::<f64>()
                    * scale;
            }
            let k = folds.len() as f64;
            scores.push(Score {
                validation_mse: mse_sum / k,
                validation_mse_units: units_sum / k,
                r2: if sst > 0.0 { 1.0 - sse / sst } else { 0.0 },
            });
        }
        let mse_sum: f64 = scores.iter().map(|s| s.validation_mse).sum();
        let selected = subset.iter().filter(|b| **b).count();
        Evaluation {
            fitness: mse_sum * penalty(selected, self.n_desired),
            mse_sum,
            selected,
            scores,
        }
    }
}

impl Fitness {
    /// The lowest validation MSE of `restarts` networks on one split; `key[1]` names the
    /// dataset and fold, `key[2]` gets the start.
    fn best_start(
        &self,
        data: &Prepared,
        chosen: &[usize],
        key: &mut [u64],
        cancel: &CancelFlag,
    ) -> f64 {
        let (xt, xv) = (
            gather(&data.train, chosen, data.train_rows()),
            gather(&data.validation, chosen, data.validation_rows()),
        );
        let train = Samples {
            x: &xt,
            y: &data.train_y,
            inputs: chosen.len(),
        };
        let validation = Samples {
            x: &xv,
            y: &data.validation_y,
            inputs: chosen.len(),
        };
        let mut mse = f64::INFINITY;
        for start in 0..self.restarts {
            key[2] = start as u64;
            let net = Mlp::random(chosen.len(), self.hidden, &mut Rng::derive(self.seed, key));
            mse = mse.min(train_lm(net, train, validation, &self.lm, cancel).validation_mse);
        }
        mse
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn penalty_follows_4_4() {
        assert_eq!(penalty(0, 3), 1.0);
        assert_eq!(penalty(3, 3), 1.0);
        assert_eq!(penalty(4, 3), 2.0);
        assert_eq!(penalty(7, 3), 5.0);
    }

    fn fitness(rows: usize) -> Fitness {
        let mut rng = Rng::new(1);
        let driver: Vec<f64> = (0..rows).map(|_| rng.range(0.0, 10.0)).collect();
        let noise: Vec<f64> = (0..rows).map(|_| rng.range(0.0, 10.0)).collect();
        let constant = vec![4.2; rows];
        let y: Vec<f64> = driver
            .iter()
            .map(|d| 100.0 + 5.0 * (d / 3.0).sin())
            .collect();
        let is_val: Vec<bool> = (0..rows).map(|k| k % 3 == 0).collect();
        let cols: [&[f64]; 4] = [&driver, &driver, &noise, &constant];
        let data = Prepared::new(&cols, &y, &is_val);
        Fitness {
            datasets: vec![vec![data]],
            always_in: 0,
            n_desired: 2,
            hidden: 4,
            restarts: 2,
            lm: LmOptions::default(),
            seed: 7,
        }
    }

    #[test]
    fn the_driver_beats_the_distractor_and_constant_or_collinear_columns_stay_finite() {
        let f = fitness(150);
        let c = CancelFlag::new();
        let driver = f.evaluate(&[true, false, false, false], &c);
        let distractor = f.evaluate(&[false, false, true, false], &c);
        assert!(
            driver.fitness < 0.01 && distractor.fitness > 0.5,
            "{driver:?} {distractor:?}"
        );
        assert!(driver.scores[0].r2 > 0.99);
        let ratio = driver.scores[0].validation_mse_units / driver.scores[0].validation_mse;
        assert!((ratio - f.datasets[0][0].target_std.powi(2)).abs() < 1e-9);
        for subset in [
            [true, true, false, false],
            [false, false, false, true],
            [true, true, true, true],
            [false; 4],
        ] {
            let e = f.evaluate(&subset, &c);
            assert!(
                e.fitness.is_finite() && e.scores.iter().all(|s| s.r2.is_finite()),
                "{subset:?}: {e:?}"
            );
        }
        let all = f.evaluate(&[true; 4], &c);
        assert_eq!(
            all.fitness,
            all.mse_sum * 3.0,
            "four selected, two desired: f = 3"
        );
    }

    #[test]
    fn a_subset_always_gets_the_same_fitness() {
        let f = fitness(120);
        let c = CancelFlag::new();
        let a = f.evaluate(&[false, true, true, false], &c);
        let _ = f.evaluate(&[true, false, false, false], &c);
        let b = f.evaluate(&[false, true, true, false], &c);
        assert_eq!(a.fitness.to_bits(), b.fitness.to_bits());
    }
}
