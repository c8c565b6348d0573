//! The fitness model of the input selection (thesis 4.1): a feed-forward network with one
//! hidden layer of tanh neurons and a linear output, trained by Levenberg-Marquardt
//! backpropagation [25] with the damping schedule and validation stop of MATLAB's `trainlm`.
//!
//! Written by hand on nalgebra rather than with the `levenberg-marquardt` crate: that crate is
//! MINPACK's trust-region method, runs to convergence without a validation stop, and was ~40x
//! slower in a trial (research note `ivs-calibration-anchors.md`, section 3).

use nalgebra::{DMatrix, DVector};

use crate::progress::CancelFlag;
use crate::rng::Rng;

/// Rows of `inputs` values each, stored row-major, with one target per row.
#[derive(Debug, Clone, Copy)]
pub struct Samples<'a> {
    /// `rows * inputs` values; row `k` is `x[k*inputs .. (k+1)*inputs]`.
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub inputs: usize,
}

impl Samples<'_> {
    pub fn rows(&self) -> usize {
        self.y.len()
    }

    fn row(&self, k: usize) -> &[f64] {
        &self.x[k * self.inputs..(k + 1) * self.inputs]
    }
}

/// The `trainlm` settings (MATLAB defaults except `max_epochs`, see [`LmOptions::default`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmOptions {
    /// Initial damping mu.
    pub mu: f64,
    /// mu is multiplied by this after a step that lowered the training error.
    pub mu_dec: f64,
    /// ... and by this after a step that did not.
    pub mu_inc: f64,
    /// Training stops once mu exceeds this.
    pub mu_max: f64,
    /// Stop after this many epochs in a row without a new best validation error.
    pub max_fail: usize,
    /// Stop when the norm of the gradient of the training MSE falls below this.
    pub min_grad: f64,
    pub max_epochs: usize,
}

impl Default for LmOptions {
    /// `trainlm`'s mu = 1e-3, mu_dec = 0.1, mu_inc = 10, mu_max = 1e10, max_fail = 6,
    /// min_grad = 1e-7. `max_epochs` is 200 instead of 1000: with the validation stop a
    /// 5-neuron network on 300 rows stops after ~100-130 epochs either way; in the bench
    /// (`benches/ivs.rs`, 40 starts) the cap of 200 gave the same mean validation MSE to five
    /// digits as 1000 and saved ~25 % of the time.
    fn default() -> Self {
        LmOptions {
            mu: 1e-3,
            mu_dec: 0.1,
            mu_inc: 10.0,
            mu_max: 1e10,
            max_fail: 6,
            min_grad: 1e-7,
            max_epochs: 200,
        }
    }
}

/// MATLAB's `tansig`, 2 / (1 + exp(-2z)) - 1: the same function as tanh, about twice as fast
/// as libm's `tanh`, and saturating cleanly to +-1 (exp overflow gives -1, never NaN).
#[inline]
pub fn tansig(z: f64) -> f64 {
    2.0 / (1.0 + (-2.0 * z).exp()) - 1.0
}

/// A network y = c + sum_j v_j tanh(b_j + sum_i w_ji x_i) (one hidden layer, linear output).
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    pub inputs: usize,
    pub hidden: usize,
    /// Per hidden neuron j: `w_j0 .. w_j(inputs-1), b_j`; then `v_0 .. v_(hidden-1)`; then `c`.
    pub weights: Vec<f64>,
}

impl Mlp {
    /// Number of weights for a network of this shape.
    pub fn parameter_count(inputs: usize, hidden: usize) -> usize {
        hidden * (inputs + 1) + hidden + 1
    }

    /// Nguyen-Widrow initialisation (MATLAB's `initnw`) for inputs scaled to [-1, 1]: hidden
    /// weight vectors of norm 0.7 h^(1/n) with biases spread over the same range; output
    /// weights uniform in [-0.5, 0.5], output bias 0.
    pub fn random(inputs: usize, hidden: usize, rng: &mut Rng) -> Self {
        let beta = 0.7 * (hidden as f64).powf(1.0 / inputs.max(1) as f64);
        let mut weights = Vec::with_capacity(Self::parameter_count(inputs, hidden));
        for _ in 0..hidden {
            let w: Vec<f64> = (0..inputs).map(|_| rng.range(-1.0, 1.0)).collect();
            let norm = w.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
            weights.extend(w.iter().map(|v| beta * v / norm));
            weights.push(rng.range(-beta, beta));
        }
        weights.extend((0..hidden).map(|_| rng.range(-0.5, 0.5)));
        weights.push(0.0);
        Mlp {
            inputs,
            hidden,
            weights,
        }
    }

    /// The network output for one input row.
    pub fn predict(&self, x: &[f64]) -> f64 {
        let n = self.inputs;
        let out = &self.weights[self.hidden * (n + 1)..];
        let mut y = out[self.hidden];
        for (w, v) in self.weights.chunks_exact(n + 1).zip(&out[..self.hidden]) {
            let z = w[n] + w[..n].iter().zip(x).map(|(a, b)| a * b).sum::<f64>();
            y += v * tansig(z);
        }
        y
    }

    /// Mean square error on `data`.
    pub fn mse(&self, data: Samples) -> f64 {
        let sse: f64 = (0..data.rows())
            .map(|k| (data.y[k] - self.predict(data.row(k))).powi(2))
            .sum();
        sse / data.rows().max(1) as f64
    }

    /// The forward pass over `data`: residuals e = y - yhat into `e`, the hidden activations
    /// into `act` (row k's at `act[k*hidden..]`), and the sum of squared residuals. The same
    /// operations as [`Mlp::predict`] and [`Mlp::mse`], so the same bits.
    fn forward(&self, data: Samples, e: &mut [f64], act: &mut [f64]) -> f64 {
        let n = self.inputs;
        let h = self.hidden;
        let out = &self.weights[h * (n + 1)..];
        let mut sse = -0.0;
        for k in 0..data.rows() {
            let x = data.row(k);
            let mut y = out[h];
            for ((a, w), v) in act[k * h..(k + 1) * h]
                .iter_mut()
                .zip(self.weights.chunks_exact(n + 1))
                .zip(out)
            {
                *a = tansig(w[n] + w[..n].iter().zip(x).map(|(p, q)| p * q).sum::<f64>());
                y += v * *a;
            }
            e[k] = data.y[k] - y;
            sse += e[k].powi(2);
        }
        sse
    }

    /// The transposed Jacobian (d yhat / d weights)' (weights x rows, so that each row's
    /// derivatives are one contiguous column) from the activations of [`Mlp::forward`].
    fn jacobian(&self, data: Samples, act: &[f64], jt: &mut DMatrix<f64>) {
        let n = self.inputs;
        let h = self.hidden;
        let out = &self.weights[h * (n + 1)..];
        for k in 0..data.rows() {
            let x = data.row(k);
            let mut col = jt.column_mut(k);
            for (j, &a) in act[k * h..(k + 1) * h].iter().enumerate() {
                let d = out[j] * (1.0 - a * a);
                let base = j * (n + 1);
                for (i, &xi) in x.iter().enumerate() {
                    col[base + i] = d * xi;
                }
                col[base + n] = d;
                col[h * (n + 1) + j] = a;
            }
            col[h * (n + 2)] = 1.0;
        }
    }
}

/// J'J and J'e from the transposed Jacobian, accumulated into the upper triangle four rows at
/// a time (each pass over the triangle does four multiply-adds per load and store of an
/// accumulator instead of one: the row-by-row pass was memory-bound, issue 17), the remainder
/// row by row. No dependence on a BLAS's blocking: the same bits on every build profile.
fn normal_equations(jt: &DMatrix<f64>, e: &DVector<f64>) -> (DMatrix<f64>, DVector<f64>) {
    let p = jt.nrows();
    let m = jt.ncols();
    let mut upper = vec![0.0; p * p];
    let mut jte = DVector::zeros(p);
    // column-major storage: row k of J (column k of J') is contiguous
    let all = jt.as_slice();
    let col = |k: usize| &all[k * p..(k + 1) * p];
    let mut k = 0;
    while k + 4 <= m {
        let (r0, r1, r2, r3) = (col(k), col(k + 1), col(k + 2), col(k + 3));
        let (e0, e1, e2, e3) = (e[k], e[k + 1], e[k + 2], e[k + 3]);
        for a in 0..p {
            let (a0, a1, a2, a3) = (r0[a], r1[a], r2[a], r3[a]);
            let row = &mut upper[a * p + a..(a + 1) * p];
            for ((((acc, &b0), &b1), &b2), &b3) in row
                .iter_mut()
                .zip(&r0[a..])
                .zip(&r1[a..])
                .zip(&r2[a..])
                .zip(&r3[a..])
            {
                *acc += a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3;
            }
            jte[a] += a0 * e0 + a1 * e1 + a2 * e2 + a3 * e3;
        }
        k += 4;
    }
    for k in k..m {
        let r = col(k);
        for (a, &ra) in r.iter().enumerate() {
            for (acc, &rb) in upper[a * p + a..(a + 1) * p].iter_mut().zip(&r[a..]) {
                *acc += ra * rb;
            }
            jte[a] += ra * e[k];
        }
    }
    let jtj = DMatrix::from_fn(p, p, |i, j| {
        if i <= j {
            upper[i * p + j]
        } else {
            upper[j * p + i]
        }
    });
    (jtj, jte)
}

/// A trained network and how training went.
#[derive(Debug, Clone, PartialEq)]
pub struct Trained {
    /// The weights at the epoch of the lowest validation error (as `trainlm` returns them).
    pub net: Mlp,
    /// Validation MSE of `net`.
    pub validation_mse: f64,
    pub training_mse: f64,
    /// Epochs run, including those after the best one.
    pub epochs: usize,
}

/// Trains `net` by Levenberg-Marquardt: each epoch solves (J'J + mu I) dw = J'e by Cholesky and
/// adapts mu as `trainlm` does (x mu_dec after a step that lowers the training SSE, x mu_inc
/// and retry otherwise, stop once mu > mu_max). Stops after `max_fail` epochs without a new best
/// validation MSE, on `min_grad`, `max_epochs`, or when `cancel` is raised, and returns the
/// best-validation weights. Never returns a non-finite error: a step that produces one is
/// treated as a failed step, and the initial weights are finite.
pub fn train_lm(
    mut net: Mlp,
    train: Samples,
    validation: Samples,
    opts: &LmOptions,
    cancel: &CancelFlag,
) -> Trained {
    let p = net.weights.len();
    let m = train.rows();
    let h = net.hidden;
    let mut e = DVector::zeros(m);
    let mut act = vec![0.0; m * h];
    // the trial's forward pass, kept when the trial is accepted: the next epoch's Jacobian
    // needs exactly these activations and residuals (one forward pass per epoch saved)
    let mut e_trial = DVector::zeros(m);
    let mut act_trial = vec![0.0; m * h];
    let mut jt = DMatrix::zeros(p, m);
    let mut mu = opts.mu;
    let mut sse = net.forward(train, e.as_mut_slice(), &mut act) / m.max(1) as f64 * m as f64;
    let mut best = Trained {
        validation_mse: net.mse(validation),
        training_mse: sse / m.max(1) as f64,
        net: net.clone(),
        epochs: 0,
    };
    let mut fails = 0;
    let mut trial = net.clone();
    for epoch in 1..=opts.max_epochs {
        if cancel.is_cancelled() {
            break;
        }
        net.jacobian(train, &act, &mut jt);
        let (jtj, jte) = normal_equations(&jt, &e);
        if 2.0 * jte.norm() / (m.max(1) as f64) < opts.min_grad {
            break;
        }
        let mut stepped = false;
        while mu <= opts.mu_max {
            let mut a = jtj.clone();
            for i in 0..p {
                a[(i, i)] += mu;
            }
            if let Some(step) = a.cholesky().map(|c| c.solve(&jte)) {
                for ((t, w), s) in trial.weights.iter_mut().zip(&net.weights).zip(step.iter()) {
                    *t = w + s;
                }
                let new_sse = trial.forward(train, e_trial.as_mut_slice(), &mut act_trial)
                    / m.max(1) as f64
                    * m as f64;
                if new_sse.is_finite() && new_sse < sse {
                    std::mem::swap(&mut net, &mut trial);
                    std::mem::swap(&mut e, &mut e_trial);
                    std::mem::swap(&mut act, &mut act_trial);
                    sse = new_sse;
                    mu *= opts.mu_dec;
                    stepped = true;
                    break;
                }
            }
            mu *= opts.mu_inc;
        }
        best.epochs = epoch;
        if !stepped {
            break;
        }
        let val = net.mse(validation);
        if val < best.validation_mse {
            best.validation_mse = val;
            best.training_mse = sse / m as f64;
            best.net.weights.copy_from_slice(&net.weights);
            fails = 0;
        } else if val > best.validation_mse {
            // As `trainlm`: an equal validation error is neither a success nor a failure.
            fails += 1;
            if fails >= opts.max_fail {
                break;
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(rows: usize, rng: &mut Rng) -> (Vec<f64>, Vec<f64>) {
        let mut x = Vec::new();
        let mut y = Vec::new();
        for _ in 0..rows {
            let (a, b) = (rng.range(-1.0, 1.0), rng.range(-1.0, 1.0));
            x.extend([a, b]);
            y.push((2.0 * a).sin() + 0.5 * a * b);
        }
        (x, y)
    }

    #[test]
    fn lm_fits_a_smooth_function_to_low_error() {
        let mut rng = Rng::new(3);
        let (xt, yt) = grid(200, &mut rng);
        let (xv, yv) = grid(100, &mut rng);
        let train = Samples {
            x: &xt,
            y: &yt,
            inputs: 2,
        };
        let val = Samples {
            x: &xv,
            y: &yv,
            inputs: 2,
        };
        let var = yv.iter().map(|v| v * v).sum::<f64>() / yv.len() as f64;
        let net = Mlp::random(2, 5, &mut rng);
        let before = net.mse(val);
        let t = train_lm(net, train, val, &LmOptions::default(), &CancelFlag::new());
        assert!(
            t.validation_mse < 1e-3 * var,
            "validation MSE {} vs variance {var}",
            t.validation_mse
        );
        assert!(t.validation_mse < before / 100.0);
        assert!(t.epochs > 2 && t.epochs <= 200);
        assert_eq!(
            t.validation_mse,
            t.net.mse(val),
            "the returned weights are the best-validation weights"
        );
    }

    #[test]
    fn constant_and_duplicated_columns_give_finite_results_and_same_seed_same_bits() {
        let mut rng = Rng::new(5);
        let mut x = Vec::new();
        let mut y = Vec::new();
        for _ in 0..150 {
            let a = rng.range(-1.0, 1.0);
            x.extend([a, a, 0.0]);
            y.push(a * a);
        }
        let (train, val) = (
            Samples {
                x: &x[..300],
                y: &y[..100],
                inputs: 3,
            },
            Samples {
                x: &x[300..],
                y: &y[100..],
                inputs: 3,
            },
        );
        let run = || {
            train_lm(
                Mlp::random(3, 5, &mut Rng::new(9)),
                train,
                val,
                &LmOptions::default(),
                &CancelFlag::new(),
            )
        };
        let (a, b) = (run(), run());
        assert!(a.validation_mse.is_finite() && a.net.weights.iter().all(|w| w.is_finite()));
        assert!(a.validation_mse < 1e-2, "{}", a.validation_mse);
        let bits = |t: &Trained| {
            t.net
                .weights
                .iter()
                .map(|w| w.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a), bits(&b));
        assert_eq!(a.validation_mse.to_bits(), b.validation_mse.to_bits());
    }

    #[test]
    fn a_constant_target_and_no_inputs_stay_finite() {
        let x: Vec<f64> = vec![];
        let y = vec![1.0; 40];
        let s = Samples {
            x: &x,
            y: &y,
            inputs: 0,
        };
        let t = train_lm(
            Mlp::random(0, 3, &mut Rng::new(1)),
            s,
            s,
            &LmOptions::default(),
            &CancelFlag::new(),
        );
        assert!(
            t.validation_mse.is_finite() && t.validation_mse < 1e-6,
            "{}",
            t.validation_mse
        );
    }

    #[test]
    fn a_raised_cancel_flag_stops_training_at_once() {
        let mut rng = Rng::new(3);
        let (xt, yt) = grid(100, &mut rng);
        let s = Samples {
            x: &xt,
            y: &yt,
            inputs: 2,
        };
        let flag = CancelFlag::new();
        flag.cancel();
        let t = train_lm(
            Mlp::random(2, 5, &mut rng),
            s,
            s,
            &LmOptions::default(),
            &flag,
        );
        assert_eq!(t.epochs, 0);
    }
}
