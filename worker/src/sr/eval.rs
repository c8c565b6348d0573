//! The interpreter, the hot loop of the search: a postfix tree is evaluated over a chunk of
//! [`CHUNK`] rows at a time, node by node, into a reusable workspace (no allocation per node
//! or per chunk). Reverse-mode derivatives with respect to the parameters come from a second
//! sweep over the same chunk, so the Jacobian costs about two forward passes whatever the
//! number of parameters. Every entry point runs at the SIMD level the CPU has (AVX2 + FMA on
//! x86-64 where present), chosen at run time ([`dispatch`]), with the same bits at every level.

use std::collections::BTreeMap;

use pulp::{Simd, WithSimd};
use serde::{Deserialize, Serialize};

use super::expr::{Expr, Func, Node};
use crate::fastmath;
use crate::spec::SpecError;

/// Rows per chunk: small enough that the node values of a 60-node tree stay in L1.
pub const CHUNK: usize = 64;
type Lane = [f64; CHUNK];

/// The rows of one dataset the interpreter reads: input columns padded to whole chunks (by
/// repeating the last row, so padding stays finite) and the target.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Data {
    rows: usize,
    cols: Vec<Vec<f64>>,
    y: Vec<f64>,
}

impl Data {
    /// Rows `rows` of the given input columns and target.
    pub fn select(inputs: &[&[f64]], target: &[f64], rows: &[usize]) -> Data {
        let padded = rows.len().div_ceil(CHUNK) * CHUNK;
        let cols = inputs
            .iter()
            .map(|c| {
                let mut v: Vec<f64> = rows.iter().map(|&r| c[r]).collect();
                let last = v.last().copied().unwrap_or(0.0);
                v.resize(padded, last);
                v
            })
            .collect();
        Data {
            rows: rows.len(),
            cols,
            y: rows.iter().map(|&r| target[r]).collect(),
        }
    }

    /// All rows.
    pub fn new(inputs: &[&[f64]], target: &[f64]) -> Data {
        Data::select(inputs, target, &(0..target.len()).collect::<Vec<_>>())
    }

    pub fn rows(&self) -> usize {
        self.rows
    }

    pub fn y(&self) -> &[f64] {
        &self.y
    }

    pub fn inputs(&self) -> usize {
        self.cols.len()
    }

    /// The mean of input column `i` over the rows (padding excluded).
    pub fn column_mean(&self, i: usize) -> f64 {
        self.cols[i][..self.rows].iter().sum::<f64>() / self.rows.max(1) as f64
    }

    /// The smallest mean squared error that means anything for this target in f64: (64 eps
    /// rms(y))^2, with rms(y) the root mean square of the target (its scale, offset included).
    /// A formula of a few dozen nodes rounds to about that; errors below it are equal.
    pub fn mse_floor(&self) -> f64 {
        let n = self.y.len().max(1) as f64;
        let ms = self.y.iter().map(|v| v * v).sum::<f64>() / n;
        (64.0 * f64::EPSILON).powi(2) * ms
    }

    /// Variance of the target (population), for scale-free tolerances.
    pub fn y_variance(&self) -> f64 {
        let n = self.y.len().max(1) as f64;
        let mean = self.y.iter().sum::<f64>() / n;
        self.y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n
    }
}

/// Reusable buffers for evaluating one tree at a time.
#[derive(Debug, Default)]
pub struct Evaluator {
    vals: Vec<Lane>,
    adj: Vec<Lane>,
    jac: Vec<Lane>,
    kids: Vec<[usize; 2]>,
    has_param: Vec<bool>,
    /// Compact Jacobian column of each parameter index (usize::MAX if not differentiated).
    slot: Vec<usize>,
    /// Node evaluations done (nodes x rows), for throughput figures.
    pub node_evals: u64,
    /// Run the build's baseline code (SSE2 on x86-64) instead of the best level the CPU has:
    /// for tests and benches only; the results are the same bits either way.
    pub baseline_only: bool,
}

/// Runs `op` compiled for the best SIMD level the CPU has, detected at run time (pulp: AVX2 +
/// FMA "x86-64-v3" or AVX-512 "v4" on x86-64, NEON on aarch64, else the baseline), so one
/// binary serves every machine and `calib-worker` keeps `forbid(unsafe_code)` (the feature
/// check and the call into `#[target_feature]` code are pulp's). The chunk loops are plain
/// loops the compiler vectorises at whatever width the level gives; they use no `mul_add`,
/// and Rust never contracts `a * b + c` into a fused multiply-add, so every level computes
/// the same bits (tested).
#[inline(always)]
fn dispatch<Op: WithSimd>(baseline_only: bool, op: Op) -> Op::Output {
    if baseline_only {
        op.with_simd(pulp::Scalar::new())
    } else {
        pulp::Arch::new().dispatch(op)
    }
}

/// One interpreter entry point as a [`WithSimd`] operation: its body (an `#[inline(always)]`
/// method) is instantiated inside each level's `#[target_feature]` function.
macro_rules! kernel {
    ($name:ident { $($f:ident : $t:ty),* } -> $out:ty => $body:ident) => {
        struct $name<'a> {
            ev: &'a mut Evaluator,
            $($f: $t),*
        }
        impl WithSimd for $name<'_> {
            type Output = $out;
            #[inline(always)]
            fn with_simd<S: Simd>(self, _: S) -> $out {
                let $name { ev, $($f),* } = self;
                ev.$body($($f),*)
            }
        }
    };
}

kernel!(PredictK { e: &'a Expr, data: &'a Data, params: &'a [f64], out: &'a mut Vec<f64> } -> () => predict_body);
kernel!(SseK { e: &'a Expr, data: &'a Data, params: &'a [f64] } -> f64 => sse_body);
kernel!(NormalK {
    e: &'a Expr, data: &'a Data, params: &'a [f64], used: &'a [u8], jtj: &'a mut [f64], jtr: &'a mut [f64]
} -> f64 => normal_body);
kernel!(JacobianK { e: &'a Expr, data: &'a Data, params: &'a [f64], used: &'a [u8] } -> Vec<Vec<f64>> => jacobian_body);

impl Evaluator {
    pub fn new() -> Self {
        Self::default()
    }

    fn prepare(&mut self, e: &Expr) {
        let n = e.len();
        self.kids.clear();
        self.has_param.clear();
        let mut stack: Vec<usize> = Vec::with_capacity(8);
        for (i, node) in e.nodes.iter().enumerate() {
            let (k, hp) = match node.arity() {
                0 => ([0, 0], matches!(node, Node::Param(_))),
                1 => {
                    let a = stack.pop().expect("well formed");
                    ([a, 0], self.has_param[a])
                }
                _ => {
                    let b = stack.pop().expect("well formed");
                    let a = stack.pop().expect("well formed");
                    ([a, b], self.has_param[a] || self.has_param[b])
                }
            };
            self.kids.push(k);
            self.has_param.push(hp);
            stack.push(i);
        }
        if self.vals.len() < n {
            self.vals.resize(n, [0.0; CHUNK]);
            self.adj.resize(n, [0.0; CHUNK]);
        }
    }

    /// Forward sweep over the chunk starting at row `base`; the root's values end in `vals[n-1]`.
    #[inline(always)]
    fn forward(&mut self, e: &Expr, data: &Data, base: usize, params: &[f64]) {
        for (i, node) in e.nodes.iter().enumerate() {
            let (done, rest) = self.vals.split_at_mut(i);
            let out = &mut rest[0];
            match *node {
                Node::Var(v) => out.copy_from_slice(&data.cols[v as usize][base..base + CHUNK]),
                Node::Const(c) => *out = [c; CHUNK],
                Node::Param(p) => *out = [params[p as usize]; CHUNK],
                Node::Func(f) => {
                    let [ia, ib] = self.kids[i];
                    apply(f, &done[ia], &done[ib], out);
                }
            }
        }
        self.node_evals += (e.len() * CHUNK.min(data.rows - base)) as u64;
    }

    /// Reverse sweep: d root / d parameter into `jac[slot]` for the chunk just evaluated.
    #[inline(always)]
    fn backward(&mut self, e: &Expr) {
        let n = e.len();
        for j in self.jac.iter_mut() {
            *j = [0.0; CHUNK];
        }
        self.adj[n - 1] = [1.0; CHUNK];
        for i in (0..n).rev() {
            if !self.has_param[i] {
                continue;
            }
            match e.nodes[i] {
                Node::Param(p) => {
                    let s = self.slot[p as usize];
                    if s != usize::MAX {
                        let g = &self.adj[i];
                        let jac = &mut self.jac[s];
                        for r in 0..CHUNK {
                            jac[r] += g[r];
                        }
                    }
                }
                Node::Func(f) => {
                    let [ia, ib] = self.kids[i];
                    let (lo, hi) = self.adj.split_at_mut(i);
                    let g = &hi[0];
                    let v = &self.vals;
                    if f.arity() == 1 {
                        adjoint_unary(f, &v[ia], &v[i], g, &mut lo[ia]);
                    } else {
                        let (la, lb) = lo.split_at_mut(ib);
                        let (ga, gb) = (&mut la[ia], &mut lb[0]);
                        adjoint_binary(f, &v[ia], &v[ib], &v[i], g, ga, gb);
                    }
                }
                _ => {}
            }
        }
    }

    /// Predictions for every row of `data`.
    pub fn predict(&mut self, e: &Expr, data: &Data, params: &[f64], out: &mut Vec<f64>) {
        let baseline = self.baseline_only;
        dispatch(
            baseline,
            PredictK {
                ev: self,
                e,
                data,
                params,
                out,
            },
        )
    }

    /// Sum of squared residuals; +inf if any prediction is not finite.
    pub fn sse(&mut self, e: &Expr, data: &Data, params: &[f64]) -> f64 {
        let baseline = self.baseline_only;
        dispatch(
            baseline,
            SseK {
                ev: self,
                e,
                data,
                params,
            },
        )
    }

    /// Sum of squared residuals r = y - f and the Gauss-Newton normal equations J^T J (dense,
    /// `k x k` row-major into `jtj`) and J^T r (into `jtr`), J = d f / d params[used[..]].
    /// Returns +inf (and unspecified sums) if any prediction or derivative is not finite.
    pub fn normal_equations(
        &mut self,
        e: &Expr,
        data: &Data,
        params: &[f64],
        used: &[u8],
        jtj: &mut [f64],
        jtr: &mut [f64],
    ) -> f64 {
        let baseline = self.baseline_only;
        let op = NormalK {
            ev: self,
            e,
            data,
            params,
            used,
            jtj,
            jtr,
        };
        dispatch(baseline, op)
    }

    /// The full Jacobian d f / d params[used[j]] for every row: `out[j][row]` (tests, tools).
    pub fn jacobian(
        &mut self,
        e: &Expr,
        data: &Data,
        params: &[f64],
        used: &[u8],
    ) -> Vec<Vec<f64>> {
        let baseline = self.baseline_only;
        dispatch(
            baseline,
            JacobianK {
                ev: self,
                e,
                data,
                params,
                used,
            },
        )
    }

    #[inline(always)]
    fn predict_body(&mut self, e: &Expr, data: &Data, params: &[f64], out: &mut Vec<f64>) {
        self.prepare(e);
        out.clear();
        let n = e.len();
        for base in (0..data.rows).step_by(CHUNK) {
            self.forward(e, data, base, params);
            let valid = CHUNK.min(data.rows - base);
            out.extend_from_slice(&self.vals[n - 1][..valid]);
        }
    }

    #[inline(always)]
    fn sse_body(&mut self, e: &Expr, data: &Data, params: &[f64]) -> f64 {
        self.prepare(e);
        let n = e.len();
        let mut sse = 0.0;
        for base in (0..data.rows).step_by(CHUNK) {
            self.forward(e, data, base, params);
            let valid = CHUNK.min(data.rows - base);
            let f = &self.vals[n - 1][..valid];
            let y = &data.y[base..base + valid];
            let mut s = 0.0;
            for r in 0..valid {
                let d = y[r] - f[r];
                s += d * d;
            }
            sse += s;
        }
        if sse.is_finite() { sse } else { f64::INFINITY }
    }

    #[inline(always)]
    fn normal_body(
        &mut self,
        e: &Expr,
        data: &Data,
        params: &[f64],
        used: &[u8],
        jtj: &mut [f64],
        jtr: &mut [f64],
    ) -> f64 {
        let k = used.len();
        self.prepare(e);
        self.set_slots(params.len(), used);
        jtj[..k * k].fill(0.0);
        jtr[..k].fill(0.0);
        let n = e.len();
        let mut sse = 0.0;
        for base in (0..data.rows).step_by(CHUNK) {
            self.forward(e, data, base, params);
            self.backward(e);
            let valid = CHUNK.min(data.rows - base);
            let f = &self.vals[n - 1];
            let y = &data.y[base..base + valid];
            let mut res = [0.0; CHUNK];
            for r in 0..valid {
                res[r] = y[r] - f[r];
            }
            let mut s = -0.0;
            for d in res {
                s += d * d;
            }
            sse += s;
            for a in 0..k {
                let ja = &self.jac[a];
                let mut s = -0.0;
                for r in 0..valid {
                    s += ja[r] * res[r];
                }
                jtr[a] += s;
                for b in 0..=a {
                    let jb = &self.jac[b];
                    let mut s = -0.0;
                    for r in 0..valid {
                        s += ja[r] * jb[r];
                    }
                    jtj[a * k + b] += s;
                }
            }
        }
        for a in 0..k {
            for b in 0..a {
                jtj[b * k + a] = jtj[a * k + b];
            }
        }
        let finite = sse.is_finite() && jtj[..k * k].iter().chain(&jtr[..k]).all(|v| v.is_finite());
        if finite { sse } else { f64::INFINITY }
    }

    #[inline(always)]
    fn jacobian_body(
        &mut self,
        e: &Expr,
        data: &Data,
        params: &[f64],
        used: &[u8],
    ) -> Vec<Vec<f64>> {
        self.prepare(e);
        self.set_slots(params.len(), used);
        let mut out = vec![Vec::with_capacity(data.rows); used.len()];
        for base in (0..data.rows).step_by(CHUNK) {
            self.forward(e, data, base, params);
            self.backward(e);
            let valid = CHUNK.min(data.rows - base);
            for (j, col) in out.iter_mut().enumerate() {
                col.extend_from_slice(&self.jac[j][..valid]);
            }
        }
        out
    }

    fn set_slots(&mut self, n_params: usize, used: &[u8]) {
        self.slot.clear();
        self.slot.resize(
            n_params.max(used.iter().map(|&p| p as usize + 1).max().unwrap_or(0)),
            usize::MAX,
        );
        for (j, &p) in used.iter().enumerate() {
            self.slot[p as usize] = j;
        }
        if self.jac.len() < used.len() {
            self.jac.resize(used.len(), [0.0; CHUNK]);
        }
    }
}

/// One function on scalars, with exactly the semantics (and rounding) of the chunk loops.
pub fn apply_scalar(f: Func, a: f64, b: f64) -> f64 {
    let mut out = [0.0; CHUNK];
    let mut la = [0.0; CHUNK];
    let mut lb = [0.0; CHUNK];
    la[0] = a;
    lb[0] = b;
    apply(f, &la, &lb, &mut out);
    out[0]
}

/// Value of a tree without variables (constants and parameters only).
pub fn eval_scalar(nodes: &[Node], params: &[f64]) -> f64 {
    let mut stack: Vec<f64> = Vec::with_capacity(nodes.len());
    for n in nodes {
        let v = match *n {
            Node::Var(_) => f64::NAN,
            Node::Const(c) => c,
            Node::Param(p) => params[p as usize],
            Node::Func(f) => {
                let b = if f.arity() == 2 {
                    stack.pop().unwrap_or(f64::NAN)
                } else {
                    0.0
                };
                let a = stack.pop().unwrap_or(f64::NAN);
                apply_scalar(f, a, b)
            }
        };
        stack.push(v);
    }
    stack.pop().unwrap_or(f64::NAN)
}

/// One function over a chunk. For unary functions `b` is ignored.
#[allow(clippy::needless_range_loop)] // index loops: one shape the vectoriser reads at any width
#[inline(always)]
fn apply(f: Func, a: &Lane, b: &Lane, out: &mut Lane) {
    match f {
        Func::Add => {
            for r in 0..CHUNK {
                out[r] = a[r] + b[r]
            }
        }
        Func::Sub => {
            for r in 0..CHUNK {
                out[r] = a[r] - b[r]
            }
        }
        Func::Mul => {
            for r in 0..CHUNK {
                out[r] = a[r] * b[r]
            }
        }
        // (4.5): a / b, and a where b = 0.
        Func::Div => {
            for r in 0..CHUNK {
                out[r] = if b[r] == 0.0 { a[r] } else { a[r] / b[r] }
            }
        }
        // (4.6): exp(b log|a|).
        Func::Pow => {
            for r in 0..CHUNK {
                out[r] = fastmath::exp(b[r] * fastmath::ln(a[r].abs()))
            }
        }
        Func::Exp => {
            for r in 0..CHUNK {
                out[r] = fastmath::exp(a[r])
            }
        }
        Func::Neg => {
            for r in 0..CHUNK {
                out[r] = -a[r]
            }
        }
        Func::Log => {
            for r in 0..CHUNK {
                out[r] = if a[r] == 0.0 {
                    0.0
                } else {
                    fastmath::ln(a[r].abs())
                }
            }
        }
        Func::Sqrt => {
            for r in 0..CHUNK {
                out[r] = a[r].abs().sqrt()
            }
        }
        Func::Square => {
            for r in 0..CHUNK {
                out[r] = a[r] * a[r]
            }
        }
    }
}

/// ga = g * d f(a) / da.
#[allow(clippy::needless_range_loop)] // index loops: one shape the vectoriser reads at any width
#[inline(always)]
fn adjoint_unary(f: Func, a: &Lane, v: &Lane, g: &Lane, ga: &mut Lane) {
    match f {
        Func::Exp => {
            for r in 0..CHUNK {
                ga[r] = g[r] * v[r]
            }
        }
        Func::Neg => {
            for r in 0..CHUNK {
                ga[r] = -g[r]
            }
        }
        Func::Log => {
            for r in 0..CHUNK {
                ga[r] = if a[r] == 0.0 { 0.0 } else { g[r] / a[r] }
            }
        }
        // d sqrt|a| / da = sign(a) / (2 sqrt|a|).
        Func::Sqrt => {
            for r in 0..CHUNK {
                ga[r] = g[r] * a[r].signum() * 0.5 / v[r]
            }
        }
        Func::Square => {
            for r in 0..CHUNK {
                ga[r] = g[r] * 2.0 * a[r]
            }
        }
        _ => unreachable!("binary function in a unary slot"),
    }
}

/// ga = g * d f / da, gb = g * d f / db.
#[allow(clippy::needless_range_loop)] // index loops: one shape the vectoriser reads at any width
#[inline(always)]
fn adjoint_binary(f: Func, a: &Lane, b: &Lane, v: &Lane, g: &Lane, ga: &mut Lane, gb: &mut Lane) {
    match f {
        Func::Add => {
            *ga = *g;
            *gb = *g;
        }
        Func::Sub => {
            for r in 0..CHUNK {
                ga[r] = g[r];
                gb[r] = -g[r];
            }
        }
        Func::Mul => {
            for r in 0..CHUNK {
                ga[r] = g[r] * b[r];
                gb[r] = g[r] * a[r];
            }
        }
        // (4.5): where b = 0 the node is the identity in a and constant in b.
        Func::Div => {
            for r in 0..CHUNK {
                let zero = b[r] == 0.0;
                let inv = if zero { 1.0 } else { 1.0 / b[r] };
                ga[r] = g[r] * inv;
                gb[r] = if zero { 0.0 } else { -g[r] * v[r] * inv };
            }
        }
        // (4.6): v = exp(b log|a|); dv/da = v b / a, dv/db = v log|a|.
        Func::Pow => {
            for r in 0..CHUNK {
                ga[r] = g[r] * v[r] * b[r] / a[r];
                gb[r] = g[r] * v[r] * fastmath::ln(a[r].abs());
            }
        }
        _ => unreachable!("unary function in a binary slot"),
    }
}

/// A formula's predictions on a table, with the rows outside its validity box flagged.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TablePrediction {
    /// The variables the formula reads, in column order of the formula's inputs.
    pub variables: Vec<String>,
    /// One value per table row (NaN where an input is not finite).
    pub predicted: Vec<f64>,
    /// Per row: some variable lies outside its `[min, max]` in the box (or is not finite).
    pub outside_validity_box: Vec<bool>,
    /// Per variable: the rows outside its range.
    pub outside_by_variable: BTreeMap<String, usize>,
}

/// Evaluates `formula` (text syntax over `names`, parameters `k1`.. from `parameters`) on every
/// row of `table`, reading only the columns the formula uses, and flags the rows where a
/// variable leaves `validity_box` (variable -> [min, max]; a variable without a box is never
/// flagged). Refusals name the field: `formula`, `parameters`, or `dataset` for a missing column.
pub fn predict_table(
    formula: &str,
    names: &[String],
    parameters: &BTreeMap<String, f64>,
    validity_box: &BTreeMap<String, [f64; 2]>,
    table: &crate::table::Table,
    dataset_id: &str,
) -> Result<TablePrediction, SpecError> {
    let max_k = super::expr::MAX_PARAMS + 2;
    let e = super::format::parse(formula, names, max_k)
        .map_err(|err| SpecError::new("formula", err.to_string()))?;
    let used = e.vars_used();
    let zeros = vec![0.0; table.rows()];
    let mut cols: Vec<&[f64]> = vec![&zeros; names.len()];
    for &v in &used {
        let name = &names[v as usize];
        cols[v as usize] = table
            .column(name)
            .ok_or_else(|| SpecError::missing_column("dataset", dataset_id, name))?;
    }
    let mut params = vec![0.0; max_k];
    for k in e.params_used() {
        let name = format!("k{}", k + 1);
        params[k as usize] = *parameters
            .get(&name)
            .ok_or_else(|| SpecError::new("parameters", format!("no value for {name}")))?;
    }
    let data = Data::new(&cols, &zeros);
    let mut predicted = Vec::new();
    Evaluator::new().predict(&e, &data, &params, &mut predicted);
    let mut outside = vec![false; table.rows()];
    let mut by = BTreeMap::new();
    for &v in &used {
        let name = &names[v as usize];
        let col = cols[v as usize];
        let mut n = 0;
        if let Some(&[lo, hi]) = validity_box.get(name) {
            for (r, x) in col.iter().enumerate() {
                if !(lo..=hi).contains(x) {
                    outside[r] = true;
                    n += 1;
                }
            }
        }
        for (r, x) in col.iter().enumerate() {
            if !x.is_finite() {
                predicted[r] = f64::NAN;
            }
        }
        by.insert(name.clone(), n);
    }
    Ok(TablePrediction {
        variables: used.iter().map(|&v| names[v as usize].clone()).collect(),
        predicted,
        outside_validity_box: outside,
        outside_by_variable: by,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn f(x: Func) -> Node {
        Node::Func(x)
    }

    fn eval1(nodes: Vec<Node>, x: &[f64], params: &[f64]) -> Vec<f64> {
        let e = Expr::new(nodes);
        let cols: Vec<&[f64]> = vec![x];
        let d = Data::new(&cols, &vec![0.0; x.len()]);
        let mut out = vec![];
        Evaluator::new().predict(&e, &d, params, &mut out);
        out
    }

    #[test]
    fn hand_computed_values_of_every_function() {
        let x = [2.0, -3.0, 0.0];
        let v = Node::Var(0);
        let c = Node::Const;
        let close = |a: Vec<f64>, b: [f64; 3]| {
            for (p, q) in a.iter().zip(b) {
                assert!(
                    (p - q).abs() <= 1e-14 * q.abs().max(1.0) || (p.is_nan() && q.is_nan()),
                    "{a:?} vs {b:?}"
                );
            }
        };
        close(
            eval1(vec![v, c(1.5), f(Func::Add)], &x, &[]),
            [3.5, -1.5, 1.5],
        );
        close(
            eval1(vec![v, c(1.5), f(Func::Sub)], &x, &[]),
            [0.5, -4.5, -1.5],
        );
        close(
            eval1(vec![v, Node::Param(1), f(Func::Mul)], &x, &[0.0, 3.0]),
            [6.0, -9.0, 0.0],
        );
        // Protected division (4.5): 1.5 / x, and 1.5 where x = 0.
        close(
            eval1(vec![c(1.5), v, f(Func::Div)], &x, &[]),
            [0.75, -0.5, 1.5],
        );
        // Power (4.6): |x|^1.5 = exp(1.5 log|x|); 0^1.5 = exp(-inf) = 0.
        close(
            eval1(vec![v, c(1.5), f(Func::Pow)], &x, &[]),
            [2f64.powf(1.5), 3f64.powf(1.5), 0.0],
        );
        // 2^x, 0 ^ 0 = exp(0 * -inf) = NaN (such a tree gets the worst fitness).
        close(
            eval1(vec![c(2.0), v, f(Func::Pow)], &x, &[]),
            [4.0, 0.125, 1.0],
        );
        close(
            eval1(vec![v, v, f(Func::Pow)], &x, &[]),
            [4.0, 1.0 / 27.0, f64::NAN],
        );
        close(
            eval1(vec![v, f(Func::Exp)], &x, &[]),
            [2f64.exp(), (-3f64).exp(), 1.0],
        );
        close(eval1(vec![v, f(Func::Neg)], &x, &[]), [-2.0, 3.0, 0.0]);
        close(
            eval1(vec![v, f(Func::Log)], &x, &[]),
            [2f64.ln(), 3f64.ln(), 0.0],
        );
        close(
            eval1(vec![v, f(Func::Sqrt)], &x, &[]),
            [2f64.sqrt(), 3f64.sqrt(), 0.0],
        );
        close(eval1(vec![v, f(Func::Square)], &x, &[]), [4.0, 9.0, 0.0]);
    }

    /// The SIMD level detected at run time computes the same bits as the baseline build.
    #[test]
    fn every_simd_level_gives_the_same_bits() {
        use crate::sr::tree::Grammar;
        let mut rng = Rng::new(7);
        let cols: Vec<Vec<f64>> = (0..3)
            .map(|_| (0..150).map(|_| rng.range(-2.0, 2.0)).collect())
            .collect();
        let refs: Vec<&[f64]> = cols.iter().map(Vec::as_slice).collect();
        let d = Data::new(&refs, &cols[1]);
        let g = Grammar::new(&Func::ALL, 3, 4);
        let p = [0.7, -1.2, 0.3, 2.0];
        let (mut fast, mut base) = (Evaluator::new(), Evaluator::new());
        base.baseline_only = true;
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan());
        for _ in 0..400 {
            let e = g.random_tree(&mut rng, 7, 40);
            let (mut a, mut b) = (vec![], vec![]);
            fast.predict(&e, &d, &p, &mut a);
            base.predict(&e, &d, &p, &mut b);
            assert!(a.iter().zip(&b).all(|(x, y)| same(*x, *y)), "{e:?}");
            assert!(same(fast.sse(&e, &d, &p), base.sse(&e, &d, &p)));
            let used = e.params_used();
            let k = used.len();
            let (mut ja, mut ra, mut jb, mut rb) = (
                vec![0.0; k * k],
                vec![0.0; k],
                vec![0.0; k * k],
                vec![0.0; k],
            );
            let sa = fast.normal_equations(&e, &d, &p, &used, &mut ja, &mut ra);
            let sb = base.normal_equations(&e, &d, &p, &used, &mut jb, &mut rb);
            assert!(same(sa, sb));
            if sa.is_finite() {
                assert!(
                    ja.iter()
                        .zip(&jb)
                        .chain(ra.iter().zip(&rb))
                        .all(|(x, y)| same(*x, *y))
                );
            }
        }
    }

    #[test]
    fn table_predictions_read_only_used_columns_and_flag_rows_outside_the_box() {
        let t = crate::table::Table::from_columns(vec![
            ("a".into(), vec![1.0, 2.0, 3.0, f64::NAN]),
            ("b b".into(), vec![0.0, 1.0, 5.0, 1.0]),
        ]);
        let names: Vec<String> = ["a", "b b", "unused"].map(String::from).to_vec();
        let k = BTreeMap::from([("k1".to_string(), 2.0)]);
        let bx = BTreeMap::from([
            ("a".to_string(), [1.0, 2.5]),
            ("b b".to_string(), [0.0, 4.0]),
        ]);
        let p = predict_table("k1 * a / `b b`", &names, &k, &bx, &t, "ds").unwrap();
        assert_eq!(p.variables, ["a", "b b"]);
        assert_eq!(&p.predicted[..3], &[2.0, 4.0, 1.2]); // protected: 2 * 1 / 0 = 2
        assert!(p.predicted[3].is_nan());
        assert_eq!(p.outside_validity_box, [false, false, true, true]);
        assert_eq!(p.outside_by_variable["a"], 2);
        assert_eq!(p.outside_by_variable["b b"], 1);
        let no_box = predict_table("a", &names, &k, &BTreeMap::new(), &t, "ds").unwrap();
        assert!(no_box.outside_validity_box.iter().all(|o| !o));
        let e = predict_table("unused + a", &names, &k, &bx, &t, "ds").unwrap_err();
        assert_eq!(
            (e.field.as_str(), e.column.as_deref()),
            ("dataset", Some("unused"))
        );
        let e = predict_table("k2 * a", &names, &k, &bx, &t, "ds").unwrap_err();
        assert_eq!(e.field, "parameters");
        assert!(e.message.contains("k2"), "{e}");
        let e = predict_table("a +", &names, &k, &bx, &t, "ds").unwrap_err();
        assert_eq!(e.field, "formula");
    }

    #[test]
    fn many_rows_cross_chunks_and_sse_is_infinite_for_nan() {
        let x: Vec<f64> = (0..200).map(|i| i as f64 * 0.01 + 0.5).collect();
        let out = eval1(
            vec![Node::Var(0), Node::Param(0), Node::Func(Func::Pow)],
            &x,
            &[0.7],
        );
        assert_eq!(out.len(), 200);
        for (o, xi) in out.iter().zip(&x) {
            assert!((o - xi.powf(0.7)).abs() < 1e-14);
        }
        let zero = [Node::Var(0), Node::Var(0), Node::Func(Func::Sub)];
        let e = Expr::new([&zero[..], &zero[..], &[Node::Func(Func::Pow)]].concat()); // 0^0 = NaN
        let cols: Vec<&[f64]> = vec![&x];
        let d = Data::new(&cols, &x);
        assert_eq!(Evaluator::new().sse(&e, &d, &[]), f64::INFINITY);
    }

    /// Random trees over every function; reverse-mode derivatives against central differences.
    #[test]
    fn derivatives_match_finite_differences() {
        let mut rng = Rng::new(11);
        let x0: Vec<f64> = (0..150).map(|_| rng.range(0.3, 2.0)).collect();
        let x1: Vec<f64> = (0..150).map(|_| rng.range(-2.0, 2.0)).collect();
        let cols: Vec<&[f64]> = vec![&x0, &x1];
        let d = Data::new(&cols, &x0);
        let mut ev = Evaluator::new();
        let (k0, k1, v0, v1) = (Node::Param(0), Node::Param(1), Node::Var(0), Node::Var(1));
        let trees = [
            vec![v0, k0, f(Func::Pow), k1, v1, f(Func::Mul), f(Func::Add)],
            vec![
                v0,
                k0,
                f(Func::Add),
                v1,
                k1,
                f(Func::Mul),
                f(Func::Div),
                f(Func::Exp),
            ],
            vec![
                k0,
                v0,
                f(Func::Mul),
                f(Func::Log),
                k1,
                f(Func::Square),
                f(Func::Sub),
                f(Func::Sqrt),
            ],
            vec![
                v0,
                k0,
                f(Func::Mul),
                f(Func::Neg),
                k0,
                k1,
                f(Func::Pow),
                f(Func::Mul),
            ],
            vec![
                v0,
                k1,
                f(Func::Add),
                k0,
                f(Func::Pow),
                k1,
                v1,
                f(Func::Sub),
                f(Func::Div),
            ],
        ];
        for nodes in trees {
            let e = Expr::new(nodes);
            let p = [0.8, 1.3];
            let jac = ev.jacobian(&e, &d, &p, &[0, 1]);
            for j in 0..2 {
                let h = 1e-6;
                let (mut pp, mut pm) = (p, p);
                pp[j] += h;
                pm[j] -= h;
                let (mut fp, mut fm) = (vec![], vec![]);
                ev.predict(&e, &d, &pp, &mut fp);
                ev.predict(&e, &d, &pm, &mut fm);
                for r in 0..d.rows() {
                    let fd = (fp[r] - fm[r]) / (2.0 * h);
                    assert!(
                        (jac[j][r] - fd).abs() <= 1e-6 * fd.abs().max(1.0),
                        "{e:?} k{j} row {r}: {} vs {fd}",
                        jac[j][r]
                    );
                }
            }
            // Normal equations agree with the explicit Jacobian.
            let (mut jtj, mut jtr) = ([0.0; 4], [0.0; 2]);
            let sse = ev.normal_equations(&e, &d, &p, &[0, 1], &mut jtj, &mut jtr);
            let mut pred = vec![];
            ev.predict(&e, &d, &p, &mut pred);
            let r: Vec<f64> = d.y().iter().zip(&pred).map(|(y, f)| y - f).collect();
            assert!((sse - r.iter().map(|v| v * v).sum::<f64>()).abs() <= 1e-9 * sse.max(1.0));
            let j01: f64 = (0..d.rows()).map(|i| jac[0][i] * jac[1][i]).sum();
            let j0r: f64 = (0..d.rows()).map(|i| jac[0][i] * r[i]).sum();
            assert!((jtj[1] - j01).abs() <= 1e-9 * j01.abs().max(1.0) && jtj[1] == jtj[2]);
            assert!((jtr[0] - j0r).abs() <= 1e-9 * j0r.abs().max(1.0));
        }
    }
}
