//! The fitness model of the input selection (thesis 4.1): a feed-forward network with one
//! hidden layer of tanh neurons and a linear output, trained by Levenberg-Marquardt
//! backpropagation [25] with the damping schedule and validation stop of MATLAB's `trainlm`.
//!
//! Written by hand rather than with the `levenberg-marquardt` crate: that crate is MINPACK's
//! trust-region method, runs to convergence without a validation stop, and was ~40x slower in
//! a trial. The linear algebra is written out on flat slices too (the normal equations, a
//! Cholesky factorisation in outer-product form, the two triangular solves): for the 10-60
//! weights of these networks nalgebra's dynamic-size Cholesky was 12 % of the training time
//! of the first hand-written version, and the flat loops are what the compiler vectorises.
//!
//! Where the time goes (bench `thesis`, the 720 networks of 3-10 inputs, p = 26-61 weights, of
//! the comparison with the baseline): ~13 epochs per training, ~2.1 mu trials per epoch (each
//! a Cholesky solve and a forward pass). J'J ~40 % of the time, the Cholesky solves ~23 %, the
//! trials' forward passes ~18 %, the Jacobian ~10 %, the validation passes ~3 %. Before J'J
//! was tiled and the forward pass ran by columns the same fit took ~1.6x as long (1.7x the
//! baseline's networks/s in the bench, now 2.6x), with J'J at 45 % and the forward passes at
//! 22 %. All of it gives the bits of the row-by-row version.
//!
//! A training runs compiled for the best SIMD level the CPU has (pulp's run-time dispatch, as
//! the sr interpreter does). The J'J kernel is written with pulp's vector types, every other
//! loop is plain scalar code that the compiler vectorises; all of them work across independent
//! elements only (no sum is split across lanes), no `mul_add`, and Rust never contracts
//! `a * b + c`, so every level computes the same bits (tested).

use crate::fastmath;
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

    #[inline(always)]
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

/// MATLAB's `tansig`, 2 / (1 + exp(-2z)) - 1: the same function as tanh, saturating cleanly
/// to +-1 (never NaN for a finite z). By the branch-free [`fastmath::exp`], so that the
/// activation loop over all rows vectorises.
#[inline(always)]
pub fn tansig(z: f64) -> f64 {
    2.0 / (1.0 + fastmath::exp(-2.0 * z)) - 1.0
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

    /// The network output for one input row (the operations of [`Mlp::forward`] for one row,
    /// so the same bits).
    pub fn predict(&self, x: &[f64]) -> f64 {
        let n = self.inputs;
        let (hidden, out) = self.weights.split_at(self.hidden * (n + 1));
        let mut y = out[self.hidden];
        for (w, v) in hidden.chunks_exact(n + 1).zip(out) {
            y += v * tansig(net_input(w, x));
        }
        y
    }

    /// Mean square error on `data` (the value training reports for the same weights).
    pub fn mse(&self, data: Samples) -> f64 {
        let cols = Columns::new(data);
        let mut e = vec![0.0; data.rows()];
        let mut act = vec![0.0; data.rows() * self.hidden];
        self.forward(&cols, &mut e, &mut act) / data.rows().max(1) as f64
    }

    /// The forward pass over `data`: residuals e = y - yhat into `e`, the hidden activations
    /// into `act` (neuron j's of all rows at `act[j*rows..]`), and the sum of squared
    /// residuals. Each stage is a loop over all rows (they vectorise): per neuron the net
    /// inputs one input column at a time, then the activations, then the outputs one neuron at
    /// a time. Every row's sums are in the order of [`Mlp::predict`].
    #[inline(always)]
    fn forward(&self, data: &Columns, e: &mut [f64], act: &mut [f64]) -> f64 {
        let n = self.inputs;
        let h = self.hidden;
        let m = data.y.len();
        let (hidden, out) = self.weights.split_at(h * (n + 1));
        for (z, w) in act
            .chunks_exact_mut(m.max(1))
            .zip(hidden.chunks_exact(n + 1))
        {
            z.fill(w[n]);
            for (&wi, x) in w.iter().zip(data.x.chunks_exact(m.max(1))) {
                for (zk, &xk) in z.iter_mut().zip(x) {
                    *zk += wi * xk;
                }
            }
        }
        for a in act.iter_mut() {
            *a = tansig(*a);
        }
        e.fill(out[h]);
        for (a, &v) in act.chunks_exact(m.max(1)).zip(out) {
            for (ek, &ak) in e.iter_mut().zip(a) {
                *ek += v * ak;
            }
        }
        let mut sse = 0.0;
        for (ek, &yk) in e.iter_mut().zip(data.y) {
            *ek = yk - *ek;
            sse += *ek * *ek;
        }
        sse
    }

    /// The Jacobian d yhat / d weights, row k's `weights.len()` derivatives at `jac[k*stride..]`
    /// (the `stride - weights.len()` values after them are left alone), from the activations
    /// of [`Mlp::forward`]; `d` is scratch for the hidden neurons' v_j (1 - a_j^2).
    #[inline(always)]
    fn jacobian(&self, data: Samples, act: &[f64], d: &mut [f64], jac: &mut [f64], stride: usize) {
        let n = self.inputs;
        let h = self.hidden;
        let m = data.rows();
        let out = &self.weights[h * (n + 1)..];
        for ((dj, aj), &v) in d
            .chunks_exact_mut(m.max(1))
            .zip(act.chunks_exact(m.max(1)))
            .zip(out)
        {
            for (dk, &a) in dj.iter_mut().zip(aj) {
                *dk = v * (1.0 - a * a);
            }
        }
        for (k, row) in jac.chunks_exact_mut(stride).take(m).enumerate() {
            let x = data.row(k);
            let (hid, rest) = row.split_at_mut(h * (n + 1));
            for (j, c) in hid.chunks_exact_mut(n + 1).enumerate() {
                let dk = d[j * m + k];
                for (ci, &xi) in c.iter_mut().zip(x) {
                    *ci = dk * xi;
                }
                c[n] = dk;
                rest[j] = act[j * m + k];
            }
            rest[h] = 1.0;
        }
    }
}

/// Samples stored by column: input i of all rows at `x[i*rows..(i+1)*rows]`.
struct Columns<'a> {
    x: Vec<f64>,
    y: &'a [f64],
}

impl<'a> Columns<'a> {
    fn new(data: Samples<'a>) -> Self {
        let m = data.rows();
        let mut x = vec![0.0; data.inputs * m];
        for k in 0..m {
            for (i, &v) in data.row(k).iter().enumerate() {
                x[i * m + k] = v;
            }
        }
        Columns { x, y: data.y }
    }
}

/// b_j + sum_i w_ji x_i for one neuron's weights `w` (inputs, then bias) and one row.
#[inline(always)]
fn net_input(w: &[f64], x: &[f64]) -> f64 {
    let (w, b) = w.split_at(w.len() - 1);
    let mut z = b[0];
    for (a, b) in w.iter().zip(x) {
        z += a * b;
    }
    z
}

/// One tile of J'J for [`normal_equations`]: rows a0..a0+4, N vectors of columns from b0
/// (both within the Jacobian's row `stride`), summed over all `m` Jacobian rows: four rows at
/// a time (`acc += a0*b0 + a1*b1 + a2*b2 + a3*b3`, lane by lane), the remainder one at a
/// time. The sums stay in registers; each Jacobian value loaded serves 4 or N vectors' entries.
#[inline(always)]
fn tile<S: pulp::Simd, const N: usize>(
    simd: S,
    jac: &[f64],
    stride: usize,
    m: usize,
    a0: usize,
    b0: usize,
) -> [[S::f64s; N]; 4] {
    let lanes = S::F64_LANES;
    let full = m / 4 * 4;
    let (vectors, _) = S::as_simd_f64s(&jac[..m * stride]);
    let mut acc = [[simd.splat_f64s(0.0); N]; 4];
    for (rows, rv) in jac[..full * stride]
        .chunks_exact(4 * stride)
        .zip(vectors.chunks_exact(4 * stride / lanes))
    {
        let b: [[S::f64s; N]; 4] = std::array::from_fn(|q| {
            let o = (q * stride + b0) / lanes;
            std::array::from_fn(|v| rv[o + v])
        });
        for (ai, acc) in acc.iter_mut().enumerate() {
            let x: [S::f64s; 4] =
                std::array::from_fn(|q| simd.splat_f64s(rows[q * stride + a0 + ai]));
            for (v, acc) in acc.iter_mut().enumerate() {
                let t = simd.add_f64s(
                    simd.add_f64s(
                        simd.add_f64s(simd.mul_f64s(x[0], b[0][v]), simd.mul_f64s(x[1], b[1][v])),
                        simd.mul_f64s(x[2], b[2][v]),
                    ),
                    simd.mul_f64s(x[3], b[3][v]),
                );
                *acc = simd.add_f64s(*acc, t);
            }
        }
    }
    for k in full..m {
        let o = (k * stride + b0) / lanes;
        for (ai, acc) in acc.iter_mut().enumerate() {
            let x = simd.splat_f64s(jac[k * stride + a0 + ai]);
            for (v, acc) in acc.iter_mut().enumerate() {
                *acc = simd.add_f64s(*acc, simd.mul_f64s(x, vectors[o + v]));
            }
        }
    }
    acc
}

/// The upper triangle of J'J and J'e (p = `jte.len()`) from the Jacobian (row k's p
/// derivatives at `jac[k*stride..]`, the values after them zero; `stride` a multiple of 4 and
/// of the vector width). J'J goes to `upper`, row a at `upper[a*stride..]`; some entries just
/// below the diagonal get values too, never read.
///
/// J'J by [`tile`]s of 4 rows x 2 vectors (x 1 vector where one is left at the end of a row),
/// written with pulp's vector types, lane by lane: a tile row starts at the vector holding its
/// diagonal entry. Each entry is the same sum in the same order at every vector width, and as
/// in a row-by-row pass over the triangle with four rows per step (the form before the tiles:
/// the compiler did not keep its accumulators in registers).
#[inline(always)]
fn normal_equations<S: pulp::Simd>(
    simd: S,
    jac: &[f64],
    stride: usize,
    e: &[f64],
    upper: &mut [f64],
    jte: &mut [f64],
) {
    let p = jte.len();
    let lanes = S::F64_LANES;
    debug_assert!(stride.is_multiple_of(lanes) && stride.is_multiple_of(4) && stride >= p);
    let m = e.len();
    let full = m / 4 * 4;
    let row = |k: usize| &jac[k * stride..(k + 1) * stride];
    let mut store = |a: usize, b0: usize, acc: &[S::f64s]| {
        if a < p {
            let out = &mut upper[a * stride + b0..a * stride + b0 + acc.len() * lanes];
            S::as_mut_simd_f64s(out).0.copy_from_slice(acc);
        }
    };
    for a0 in (0..p).step_by(4) {
        let mut b0 = a0 / lanes * lanes;
        while b0 + lanes < p {
            let acc = tile::<S, 2>(simd, jac, stride, m, a0, b0);
            for (ai, acc) in acc.iter().enumerate() {
                store(a0 + ai, b0, acc);
            }
            b0 += 2 * lanes;
        }
        if b0 < p {
            let acc = tile::<S, 1>(simd, jac, stride, m, a0, b0);
            for (ai, acc) in acc.iter().enumerate() {
                store(a0 + ai, b0, acc);
            }
        }
    }
    jte.fill(0.0);
    for k in (0..full).step_by(4) {
        let (r0, r1, r2, r3) = (row(k), row(k + 1), row(k + 2), row(k + 3));
        let (e0, e1, e2, e3) = (e[k], e[k + 1], e[k + 2], e[k + 3]);
        for (a, g) in jte.iter_mut().enumerate() {
            *g += r0[a] * e0 + r1[a] * e1 + r2[a] * e2 + r3[a] * e3;
        }
    }
    for (k, &ek) in e.iter().enumerate().skip(full) {
        for (g, &r) in jte.iter_mut().zip(row(k)) {
            *g += r * ek;
        }
    }
}

/// Solves A x = b for a symmetric positive definite A given by its upper triangle (row i at
/// `a[i*stride..]`, `stride` a multiple of 4 and >= p, the values after column p zero),
/// overwritten by the Cholesky factor R with A = R'R, then R'y = b and R x = y; `b` becomes x.
/// False (and `b` unspecified) when a pivot is not positive and finite.
///
/// The factorisation is the outer-product form (pivot i scales row i by 1/r_ii and subtracts
/// r_ik times it from each row k > i), with the pivots taken four at a time: the four are
/// applied to their own rows one by one, then to each row below in one pass along the row
/// (`v = (((v - f0*u0) - f1*u1) - f2*u2) - f3*u3`). Every entry receives the same
/// subtractions in the same order as with one pivot at a time, so the same bits. The passes
/// along rows below start at the multiple of 4 at or before the diagonal and run to `stride`,
/// in whole vectors: the few entries they touch below the diagonal are never read.
#[inline(always)]
fn cholesky_solve(a: &mut [f64], stride: usize, p: usize, b: &mut [f64]) -> bool {
    debug_assert!(stride.is_multiple_of(4) && stride >= p);
    for i0 in (0..p).step_by(4) {
        let i1 = p.min(i0 + 4);
        for i in i0..i1 {
            let d = a[i * stride + i];
            if !(d > 0.0 && d.is_finite()) {
                return false;
            }
            let r = d.sqrt();
            let (done, rest) = a.split_at_mut((i + 1) * stride);
            let row = &mut done[i * stride..];
            row[i] = r;
            for v in &mut row[i + 1..p] {
                *v /= r;
            }
            for (k, below) in (i + 1..i1).zip(rest.chunks_exact_mut(stride)) {
                let f = row[k];
                for (v, &u) in below[k..p].iter_mut().zip(&row[k..p]) {
                    *v -= f * u;
                }
            }
        }
        if i1 == p {
            break;
        }
        // i1 = i0 + 4 here, a multiple of 4, so every row below starts its pass at >= i1
        let (block, rest) = a.split_at_mut(i1 * stride);
        let u: [&[f64]; 4] =
            std::array::from_fn(|q| &block[(i0 + q) * stride..(i0 + q + 1) * stride]);
        for (k, below) in (i1..p).zip(rest.chunks_exact_mut(stride)) {
            let f = u.map(|u| u[k]);
            let j0 = k / 4 * 4;
            for ((((v, &u0), &u1), &u2), &u3) in below[j0..]
                .iter_mut()
                .zip(&u[0][j0..])
                .zip(&u[1][j0..])
                .zip(&u[2][j0..])
                .zip(&u[3][j0..])
            {
                *v = (((*v - f[0] * u0) - f[1] * u1) - f[2] * u2) - f[3] * u3;
            }
        }
    }
    // R'y = b, column by column of R' (rows of R)
    for i in 0..p {
        let row = &a[i * stride..i * stride + p];
        let y = b[i] / row[i];
        b[i] = y;
        for (bj, &r) in b[i + 1..].iter_mut().zip(&row[i + 1..]) {
            *bj -= r * y;
        }
    }
    // R x = y, from the last row up
    for i in (0..p).rev() {
        let row = &a[i * stride..i * stride + p];
        let mut s = b[i];
        for (&r, &x) in row[i + 1..].iter().zip(&b[i + 1..]) {
            s -= r * x;
        }
        b[i] = s / row[i];
    }
    true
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
    net: Mlp,
    train: Samples,
    validation: Samples,
    opts: &LmOptions,
    cancel: &CancelFlag,
) -> Trained {
    let op = Train {
        net,
        train,
        validation,
        opts,
        cancel,
    };
    if baseline_only() {
        pulp::WithSimd::with_simd(op, pulp::Scalar::new())
    } else {
        pulp::Arch::new().dispatch(op)
    }
}

#[cfg(test)]
thread_local! {
    /// Tests set this to train on the build's baseline instruction set (SSE2 on x86-64) and
    /// compare the bits with the best level's.
    static BASELINE_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

#[cfg(test)]
fn baseline_only() -> bool {
    BASELINE_ONLY.with(|b| b.get())
}

#[cfg(not(test))]
#[inline(always)]
fn baseline_only() -> bool {
    false
}

/// One training as a [`pulp::WithSimd`] operation: [`Train::run`] and everything it calls
/// are `#[inline(always)]`, so they are compiled inside each level's `#[target_feature]`
/// function.
struct Train<'a> {
    net: Mlp,
    train: Samples<'a>,
    validation: Samples<'a>,
    opts: &'a LmOptions,
    cancel: &'a CancelFlag,
}

impl pulp::WithSimd for Train<'_> {
    type Output = Trained;
    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, simd: S) -> Trained {
        self.run(simd)
    }
}

impl Train<'_> {
    #[inline(always)]
    fn run<S: pulp::Simd>(self, simd: S) -> Trained {
        let Train {
            mut net,
            train,
            validation,
            opts,
            cancel,
        } = self;
        let p = net.weights.len();
        let m = train.rows();
        let h = net.hidden;
        let (train_cols, val_cols) = (Columns::new(train), Columns::new(validation));
        let mut e = vec![0.0; m];
        let mut act = vec![0.0; m * h];
        // the trial's forward pass, kept when the trial is accepted: the next epoch's
        // Jacobian needs exactly these activations and residuals (one forward pass saved)
        let mut e_trial = vec![0.0; m];
        let mut act_trial = vec![0.0; m * h];
        let mut e_val = vec![0.0; validation.rows()];
        let mut act_val = vec![0.0; validation.rows() * h];
        let val_rows = validation.rows().max(1) as f64;
        // a multiple of 4 and of the tile width of `normal_equations`
        // the row stride of the Jacobian and of J'J: whole vectors for `normal_equations`,
        // groups of four for `cholesky_solve`
        let q = 4.max(S::F64_LANES);
        let stride = p.div_ceil(q) * q;
        let mut d = vec![0.0; m * h];
        let mut jac = vec![0.0; stride * m];
        let mut jtj = vec![0.0; stride * stride];
        let mut jte = vec![0.0; p];
        let mut a = vec![0.0; stride * stride];
        let mut step = vec![0.0; p];
        let mut mu = opts.mu;
        let mut sse = net.forward(&train_cols, &mut e, &mut act) / m.max(1) as f64 * m as f64;
        let mut best = Trained {
            validation_mse: net.forward(&val_cols, &mut e_val, &mut act_val) / val_rows,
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
            net.jacobian(train, &act, &mut d, &mut jac, stride);
            normal_equations(simd, &jac, stride, &e, &mut jtj, &mut jte);
            let grad_norm = jte.iter().map(|g| g * g).sum::<f64>().sqrt();
            if 2.0 * grad_norm / (m.max(1) as f64) < opts.min_grad {
                break;
            }
            let mut stepped = false;
            while mu <= opts.mu_max {
                a.copy_from_slice(&jtj);
                for i in 0..p {
                    a[i * stride + i] += mu;
                }
                step.copy_from_slice(&jte);
                if cholesky_solve(&mut a, stride, p, &mut step) {
                    for ((t, w), s) in trial.weights.iter_mut().zip(&net.weights).zip(&step) {
                        *t = w + s;
                    }
                    let new_sse = trial.forward(&train_cols, &mut e_trial, &mut act_trial)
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
            let val = net.forward(&val_cols, &mut e_val, &mut act_val) / val_rows;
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

    fn two_inputs<'a>(x: &'a [f64], y: &'a [f64]) -> Samples<'a> {
        Samples { x, y, inputs: 2 }
    }

    #[test]
    fn lm_fits_a_smooth_function_to_low_error() {
        let mut rng = Rng::new(3);
        let (xt, yt) = grid(200, &mut rng);
        let (xv, yv) = grid(100, &mut rng);
        let (train, val) = (two_inputs(&xt, &yt), two_inputs(&xv, &yv));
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

    #[test]
    fn tansig_is_tanh_and_saturates() {
        assert_eq!(tansig(-1e6), -1.0);
        assert_eq!(tansig(1e6), 1.0);
        assert_eq!(tansig(0.0), 0.0);
        for z in [-3.0, -0.3, 0.01, 0.3, 2.0] {
            assert!((tansig(z) - f64::tanh(z)).abs() < 1e-15, "{z}");
        }
    }

    #[test]
    fn cholesky_solve_recovers_a_hand_computed_solution() {
        // A = [[4, 2, 2], [2, 5, 3], [2, 3, 6]] (upper triangle given, stride 4), x = [1, -2, 3]
        let mut a = vec![
            4.0, 2.0, 2.0, 0.0, 0.0, 5.0, 3.0, 0.0, 0.0, 0.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        ];
        let mut b = vec![4.0 - 4.0 + 6.0, 2.0 - 10.0 + 9.0, 2.0 - 6.0 + 18.0];
        assert!(cholesky_solve(&mut a, 4, 3, &mut b));
        for (got, want) in b.iter().zip([1.0, -2.0, 3.0]) {
            assert!((got - want).abs() < 1e-14, "{b:?}");
        }
        // not positive definite
        let mut a = vec![1.0, 2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        assert!(!cholesky_solve(&mut a, 4, 2, &mut [1.0, 1.0]));
    }

    #[test]
    fn cholesky_solve_solves_a_random_system_of_several_pivot_blocks() {
        let mut rng = Rng::new(2);
        for p in [5usize, 8, 13] {
            let stride = p.div_ceil(4) * 4;
            // A = M'M + I
            let mat: Vec<f64> = (0..p * p).map(|_| rng.range(-1.0, 1.0)).collect();
            let full = |i: usize, j: usize| {
                (0..p).map(|k| mat[k * p + i] * mat[k * p + j]).sum::<f64>()
                    + if i == j { 1.0 } else { 0.0 }
            };
            let mut a = vec![0.0; stride * stride];
            for i in 0..p {
                for j in i..p {
                    a[i * stride + j] = full(i, j);
                }
            }
            let rhs: Vec<f64> = (0..p).map(|_| rng.range(-1.0, 1.0)).collect();
            let mut x = rhs.clone();
            assert!(cholesky_solve(&mut a, stride, p, &mut x));
            for (i, &r) in rhs.iter().enumerate() {
                let ax: f64 = (0..p).map(|j| full(i, j) * x[j]).sum();
                assert!((ax - r).abs() < 1e-12, "p {p}, row {i}: {ax} vs {r}");
            }
        }
    }

    #[test]
    fn every_simd_level_trains_to_the_same_bits() {
        let mut rng = Rng::new(11);
        let (xt, yt) = grid(203, &mut rng);
        let (xv, yv) = grid(61, &mut rng);
        let (train, val) = (two_inputs(&xt, &yt), two_inputs(&xv, &yv));
        let net = Mlp::random(2, 7, &mut rng);
        let opts = LmOptions::default();
        let fast = train_lm(net.clone(), train, val, &opts, &CancelFlag::new());
        BASELINE_ONLY.with(|b| b.set(true));
        let base = train_lm(net, train, val, &opts, &CancelFlag::new());
        BASELINE_ONLY.with(|b| b.set(false));
        assert!(fast.epochs > 5);
        assert_eq!(fast.epochs, base.epochs);
        assert_eq!(fast.validation_mse.to_bits(), base.validation_mse.to_bits());
        for (a, b) in fast.net.weights.iter().zip(&base.net.weights) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
        let row = [0.25, -0.5];
        assert_eq!(
            fast.net.predict(&row).to_bits(),
            base.net.predict(&row).to_bits()
        );
    }
}
