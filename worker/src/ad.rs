//! The scalar the engine model is generic over, and reverse-mode algorithmic differentiation
//! of it: exact gradients of the optimisation cost through the integrator.
//!
//! [`Real`] is implemented by `f64` (every ordinary simulation: the generic code performs the
//! same floating-point operations in the same order as the plain `f64` code it replaced, so
//! results are the same bits) and by [`Var`], a value recorded on a thread-local [`Tape`]. A run
//! with `Var` inputs records every operation; one reverse sweep ([`gradient`]) then gives the
//! derivative of one output with respect to all inputs, at a cost of a few runs whatever the
//! number of inputs (reverse mode: the right mode for one cost and 20-80 parameters; forward
//! duals would carry one derivative lane per parameter through every operation).
//!
//! Branches and comparisons use values ([`Real::val`]), so the tape is the derivative of the
//! branch actually taken, which is the exact derivative of the discrete computation wherever it
//! is differentiable. Iterative solves are not differentiated through their iterations but by
//! the implicit function theorem at the converged value ([`Var::custom`]), and the linear solve
//! of the integrator by its own adjoint ([`Real::w_solve`]).
//!
//! What a recording costs is mostly the tape's size (24 bytes a node, written once and read
//! once), so it records as little as the derivative needs: a linear operation with a constant
//! only scales the [`Var`] (no node), a linear interpolation is one node ([`Real::lerp`]), an
//! edge of partial 0 is left out, and the integrator's solve is one block of N nodes whose
//! sweep is a matrix-vector product (`Solve`). The engine model's side of the same
//! (recomputing in the Jacobian's perturbed evaluations only what the perturbed state changes,
//! history lookups with the derivatives of the fields a step reads) is in `mvem::engine`.

use std::cell::RefCell;
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

use nalgebra::{Const, LU, SMatrix, SVector};

/// The size of the state the integrator's linear solve ([`Real::w_solve`]) is built for: the
/// engine model's number of ODE states (`mvem::engine::N` is this constant).
pub const N: usize = 12;
type Matrix = SMatrix<f64, N, N>;
type Lu = LU<f64, Const<N>, Const<N>>;

/// A real scalar the engine model is written over: `f64`, or [`Var`] for differentiation.
/// Mixed arithmetic takes the `f64` on the right (`x * 2.0`; `T::cst(1.0) - x` for the other
/// order).
pub trait Real:
    Copy
    + Debug
    + Default
    + PartialEq
    + 'static
    + From<f64>
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + AddAssign
    + SubAssign
{
    /// The cached factorisation of the integrator's matrix I - h J.
    type Lu: Debug + Clone;
    /// Whether operations are recorded (`Var`): code may skip derivative-only work otherwise.
    const TAPED: bool;
    /// A value of `v` whose derivative is sum_k d_k d(x_k) (`f64`: `v`).
    fn custom(v: f64, edges: &[(Self, f64)]) -> Self;
    /// Whether the value depends on no recorded input (always for `f64`).
    fn is_const(&self) -> bool;
    fn cst(v: f64) -> Self;
    fn val(self) -> f64;
    fn exp(self) -> Self;
    fn ln(self) -> Self;
    fn ln_1p(self) -> Self;
    fn sqrt(self) -> Self;
    fn sin(self) -> Self;
    fn cos(self) -> Self;
    fn powf(self, e: f64) -> Self;
    fn powi(self, e: i32) -> Self;
    /// `self` to a variable power.
    fn powr(self, e: Self) -> Self;
    fn abs(self) -> Self;
    /// `max`/`min` with a constant, `clamp`: the selected operand (as `f64::max` etc.).
    fn max(self, b: f64) -> Self;
    fn min(self, b: f64) -> Self;
    fn clamp(self, lo: f64, hi: f64) -> Self;
    fn max_r(self, b: Self) -> Self;
    fn min_r(self, b: Self) -> Self;
    /// `a / self` and `a - self`.
    fn rdiv(self, a: f64) -> Self {
        Self::cst(a) / self
    }
    fn rsub(self, a: f64) -> Self {
        Self::cst(a) - self
    }
    /// Linear interpolation `self + (b - self) f` (computed so), recorded as one operation of
    /// partials 1 - f and f (three as written): the delay lines' lookups and the actuators' lag.
    #[inline]
    fn lerp(self, b: Self, f: f64) -> Self {
        self + (b - self) * f
    }
    /// One step of the linearly implicit Euler scheme: with `jacobian` given, refactors
    /// A = I - h J into `lu`; returns A^-1 h f (h f when A is singular). The `Var` version
    /// records the adjoint of the solve, d(dy) = A^-1 (h df + h dJ dy).
    fn w_solve(
        lu: &mut Option<Self::Lu>,
        jacobian: Option<&[[Self; N]; N]>,
        h: f64,
        f: &[Self; N],
    ) -> [Self; N];
}

/// The trapezoidal integral of f(i) over the samples at times `t` [s]: sum over i of
/// (f(i-1) + f(i)) / 2 (t_i - t_(i-1)), summed from -0.0 in order as `f64`'s `sum` (so the `f64`
/// result is that of the plain loop). The one integral of the costs (7.59) and the virtual
/// sensor's error figures.
pub fn trapezoid<T: Real>(t: &[f64], f: impl Fn(usize) -> T) -> T {
    (1..t.len())
        .map(|i| (f(i - 1) + f(i)) * 0.5 * (t[i] - t[i - 1]))
        .fold(T::cst(-0.0), |a, b| a + b)
}

impl Real for f64 {
    type Lu = Lu;
    const TAPED: bool = false;
    #[inline]
    fn custom(v: f64, _edges: &[(f64, f64)]) -> Self {
        v
    }
    #[inline]
    fn is_const(&self) -> bool {
        true
    }
    #[inline]
    fn cst(v: f64) -> Self {
        v
    }
    #[inline]
    fn val(self) -> f64 {
        self
    }
    #[inline]
    fn exp(self) -> Self {
        f64::exp(self)
    }
    #[inline]
    fn ln(self) -> Self {
        f64::ln(self)
    }
    #[inline]
    fn ln_1p(self) -> Self {
        f64::ln_1p(self)
    }
    #[inline]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline]
    fn sin(self) -> Self {
        f64::sin(self)
    }
    #[inline]
    fn cos(self) -> Self {
        f64::cos(self)
    }
    #[inline]
    fn powf(self, e: f64) -> Self {
        f64::powf(self, e)
    }
    #[inline]
    fn powi(self, e: i32) -> Self {
        f64::powi(self, e)
    }
    #[inline]
    fn powr(self, e: Self) -> Self {
        f64::powf(self, e)
    }
    #[inline]
    fn abs(self) -> Self {
        f64::abs(self)
    }
    #[inline]
    fn max(self, b: f64) -> Self {
        f64::max(self, b)
    }
    #[inline]
    fn min(self, b: f64) -> Self {
        f64::min(self, b)
    }
    #[inline]
    fn clamp(self, lo: f64, hi: f64) -> Self {
        f64::clamp(self, lo, hi)
    }
    #[inline]
    fn max_r(self, b: Self) -> Self {
        f64::max(self, b)
    }
    #[inline]
    fn min_r(self, b: Self) -> Self {
        f64::min(self, b)
    }
    #[inline]
    fn rdiv(self, a: f64) -> Self {
        a / self
    }
    #[inline]
    fn rsub(self, a: f64) -> Self {
        a - self
    }
    fn w_solve(
        lu: &mut Option<Lu>,
        jacobian: Option<&[[f64; N]; N]>,
        h: f64,
        f: &[f64; N],
    ) -> [f64; N] {
        if let Some(j) = jacobian {
            let j = Matrix::from_fn(|r, c| j[c][r]);
            *lu = Some((Matrix::identity() - j * h).lu());
        }
        let f = SVector::<f64, N>::from_column_slice(f);
        let dy = lu
            .as_ref()
            .and_then(|lu| lu.solve(&(f * h)))
            .unwrap_or(f * h);
        dy.into()
    }
}

/// The root `value` of residual(x, p) = 0 as a function of the parameters p, by the implicit
/// function theorem: dx = -(dr/dp) dp / (dr/dx), with `residual` the residual at x = `value`
/// (recorded with x constant) and `slope` = dr/dx there. `f64`: `value`.
pub fn implicit<T: Real>(value: f64, residual: T, slope: f64) -> T {
    T::custom(value, &[(residual, -1.0 / slope)])
}

/// The derivative df/dx at x of a scalar function recorded on its own stretch of the thread's
/// tape (removed afterwards; f must use no other recorded value).
pub fn local_derivative(x: f64, f: impl FnOnce(Var) -> Var) -> f64 {
    let mark = Tape::len();
    let xv = Var::input(x);
    let y = f(xv);
    let d = if y.i == CONST || y.i < xv.i {
        0.0
    } else {
        TAPE.with(|t| {
            let t = &mut *t.borrow_mut();
            let (lo, hi) = (xv.i as usize, y.i as usize);
            let adj = &mut t.adj;
            adj.clear();
            adj.resize(hi + 1 - lo, 0.0);
            adj[hi - lo] = y.s;
            for k in (lo..=hi).rev() {
                let a = adj[k - lo];
                if a == 0.0 {
                    continue;
                }
                let node = &t.nodes[k];
                assert!(node.parent[0] != BLOCK, "no solve in a local derivative");
                for (p, d) in node.parent.iter().zip(node.partial) {
                    if let Some(slot) = (*p as usize).checked_sub(lo) {
                        adj[slot] += a * d;
                    }
                }
            }
            adj[0]
        })
    };
    TAPE.with(|t| t.borrow_mut().nodes.truncate(mark));
    d
}

/// f(x) of a function given on `f64` values only, as a leaf of the recording: its partial
/// derivatives by central differences (relative step 1e-5, about 1e-10 relative error for a
/// smooth f), for functions too expensive or too iterative to record (the combustion model).
/// `f64`: f(x) alone.
pub fn leaf<T: Real, const M: usize>(x: &[T; M], f: impl Fn(&[f64; M]) -> f64) -> T {
    let [y] = leaf_n(x, |v| [f(v)]);
    y
}

/// [`leaf`] of a function with `P` outputs (one set of differences for all).
pub fn leaf_n<T: Real, const M: usize, const P: usize>(
    x: &[T; M],
    f: impl Fn(&[f64; M]) -> [f64; P],
) -> [T; P] {
    let v = x.map(|x| x.val());
    let y = f(&v);
    if !T::TAPED {
        return y.map(T::cst);
    }
    let mut edges: [Vec<(T, f64)>; P] = std::array::from_fn(|_| Vec::with_capacity(M));
    for k in 0..M {
        if x[k].is_const() {
            continue;
        }
        let h = if v[k] == 0.0 { 1e-8 } else { 1e-5 * v[k].abs() };
        let (mut up, mut down) = (v, v);
        up[k] += h;
        down[k] -= h;
        let (fu, fd) = (f(&up), f(&down));
        for o in 0..P {
            edges[o].push((x[k], (fu[o] - fd[o]) / (up[k] - down[k])));
        }
    }
    std::array::from_fn(|o| T::custom(y[o], &edges[o]))
}

/// Index of a constant: node 0 of every tape, a sink without parents whose adjoint is never
/// read (constant operands point at it, so every node has exactly two parent slots).
const CONST: u32 = 0;

/// A value recorded on the thread's [`Tape`] (or a constant): `v` = s x_i with x_i the value of
/// node `i` as far as derivatives go, d v = s d x_i. The scale `s` carries the linear
/// operations with a constant (x c, x / c, -x, x + c, x - c, c - x) without recording a node:
/// a third of the operations of the engine model were one of them. 0 for a constant.
#[derive(Debug, Clone, Copy)]
pub struct Var {
    v: f64,
    s: f64,
    i: u32,
}

impl Default for Var {
    fn default() -> Var {
        Var::cst(0.0)
    }
}

impl PartialEq for Var {
    fn eq(&self, other: &Self) -> bool {
        self.v == other.v
    }
}

/// One recorded operation: two parents with their partial derivatives (a unary operation's
/// second parent is the sink [`CONST`] with partial 0; an operation with more operands is a
/// chain of such nodes, see [`Var::custom`]; the integrator's solve is a block of N nodes
/// whose first is a marker, [`BLOCK`]). Fixed-size nodes in one array: a recording pushes
/// 24 bytes per operation and allocates nothing once the array has grown, and the reverse sweep
/// reads the array backwards without indirection.
#[derive(Debug, Clone, Copy)]
struct Node {
    parent: [u32; 2],
    partial: [f64; 2],
}

const SINK: Node = Node {
    parent: [CONST; 2],
    partial: [0.0; 2],
};

/// The operations of one recording (node 0 the sink of constants), the integrator's solves
/// recorded as blocks ([`Solve`]) with the factorisations they use, and the adjoint buffer of
/// the reverse sweep, all kept across recordings on a thread.
#[derive(Debug, Default)]
pub struct Tape {
    nodes: Vec<Node>,
    solves: Vec<Solve>,
    factors: Vec<Factor>,
    adj: Vec<f64>,
}

thread_local! {
    static TAPE: RefCell<Tape> = const {
        RefCell::new(Tape {
            nodes: Vec::new(),
            solves: Vec::new(),
            factors: Vec::new(),
            adj: Vec::new(),
        })
    };
}

/// `parent[0]` of the first of the N nodes of a recorded solve (its `parent[1]` the index of
/// the [`Solve`]); the other N - 1 are placeholders without parents.
const BLOCK: u32 = u32::MAX;

/// One step of the integrator's solve, dy = h M f with M = (I - h J)^-1 ([`Real::w_solve`]),
/// recorded as one block of N output nodes: its adjoint is g = h M^T dy_bar, added to f
/// (f_bar += g) and to the Jacobian (J_bar_ab += g_a dy_b), from d dy = h M (df + dJ dy). The
/// N^2 + N^2 edges this has as single nodes take about 1 + N / 12 nodes' room as a block.
#[derive(Debug, Clone)]
struct Solve {
    /// The [`Factor`] of M and J.
    factor: u32,
    h: f64,
    dy: [f64; N],
    /// f as (node, scale) ([`Var`]).
    f: [(u32, f64); N],
}

/// A factorisation of I - h J in the recording: the inverse M and J's recorded entries as
/// (row a, column b, node, scale) ([`Var`]).
#[derive(Debug, Clone)]
struct Factor {
    inverse: Matrix,
    jacobian: Vec<(u8, u8, u32, f64)>,
}

impl Tape {
    #[inline]
    fn push(&mut self, node: Node) -> u32 {
        if self.nodes.is_empty() {
            self.nodes.push(SINK);
        }
        self.nodes.push(node);
        (self.nodes.len() - 1) as u32
    }

    /// Clears the thread's tape (its memory is kept for the next recording).
    pub fn clear() {
        TAPE.with(|t| {
            let mut t = t.borrow_mut();
            t.nodes.clear();
            t.nodes.push(SINK);
            t.solves.clear();
            t.factors.clear();
        });
    }

    /// Number of nodes on the thread's tape (the sink included).
    pub fn len() -> usize {
        TAPE.with(|t| t.borrow().nodes.len().max(1))
    }
}

/// d output / d input for each of `inputs` by one reverse sweep over the thread's tape.
pub fn gradient(output: Var, inputs: &[Var]) -> Vec<f64> {
    TAPE.with(|t| t.borrow_mut().sweep(&[(output, 1.0)], inputs))
}

impl Tape {
    /// sum_m w_m d output_m / d input for each of `inputs` (`seeds[m] = (output_m, w_m)`), by
    /// one reverse sweep over this tape: the vector-Jacobian product, which carries the adjoint
    /// of a recording that another one continues ([`Tape::replace`]).
    pub fn sweep(&mut self, seeds: &[(Var, f64)], inputs: &[Var]) -> Vec<f64> {
        let adj = &mut self.adj;
        adj.clear();
        let top = seeds.iter().map(|s| s.0.i as usize).max().unwrap_or(0);
        // room for the outputs of a solve that begins at or below the top
        adj.resize(top + 1 + N, 0.0);
        for &(v, w) in seeds {
            adj[v.i as usize] += w * v.s;
        }
        // An index loop: the iterator chain this was (enumerate, take, skip, rev) swept the same
        // tape in about 1.5 times the time.
        let nodes = &self.nodes[..(top + 1).min(self.nodes.len())];
        for k in (1..nodes.len()).rev() {
            let node = &nodes[k];
            if node.parent[0] == BLOCK {
                let solve = &self.solves[node.parent[1] as usize];
                solve.sweep(&self.factors[solve.factor as usize], k, adj);
                continue;
            }
            let a = adj[k];
            if a == 0.0 {
                continue;
            }
            adj[node.parent[0] as usize] += a * node.partial[0];
            adj[node.parent[1] as usize] += a * node.partial[1];
        }
        inputs
            .iter()
            .map(|x| {
                if x.i == CONST {
                    0.0
                } else {
                    adj.get(x.i as usize).copied().unwrap_or(0.0)
                }
            })
            .collect()
    }

    /// Makes `tape` the thread's tape and returns the one it replaces: a recording moves out of
    /// its thread to be swept elsewhere ([`Tape::sweep`]), and a tape's memory moves back in for
    /// the next recording. `Var`s refer to the tape they were recorded on.
    pub fn replace(tape: Tape) -> Tape {
        TAPE.with(|t| std::mem::replace(&mut *t.borrow_mut(), tape))
    }
}

impl Solve {
    /// The adjoint of the solve whose outputs are the nodes k..k + N: see [`Solve`].
    fn sweep(&self, factor: &Factor, k: usize, adj: &mut [f64]) {
        let bar = SVector::<f64, N>::from_column_slice(&adj[k..k + N]);
        if bar.iter().all(|&b| b == 0.0) {
            return;
        }
        let g = factor.inverse.tr_mul(&bar) * self.h;
        for (&(i, s), &ga) in self.f.iter().zip(g.iter()) {
            adj[i as usize] += ga * s;
        }
        for &(a, b, i, s) in &factor.jacobian {
            adj[i as usize] += g[a as usize] * self.dy[b as usize] * s;
        }
    }
}

impl Tape {
    /// Records a solve of outputs `dy` (see [`Solve`]): N nodes, the first the block's marker.
    fn push_solve(&mut self, factor: u32, h: f64, dy: [f64; N], f: &[Var; N]) -> [Var; N] {
        if self.nodes.is_empty() {
            self.nodes.push(SINK);
        }
        let first = self.nodes.len() as u32;
        self.nodes.push(Node {
            parent: [BLOCK, self.solves.len() as u32],
            partial: [0.0; 2],
        });
        self.nodes.extend([SINK; N - 1]);
        self.solves.push(Solve {
            factor,
            h,
            dy,
            f: f.map(|x| (x.i, x.s)),
        });
        std::array::from_fn(|r| Var::node(dy[r], first + r as u32))
    }

    /// Records a factorisation: its index.
    fn push_factor(&mut self, inverse: Matrix, jacobian: &[[Var; N]; N]) -> u32 {
        let mut entries = Vec::new();
        for (b, col) in jacobian.iter().enumerate() {
            for (a, x) in col.iter().enumerate() {
                if x.i != CONST && x.s != 0.0 {
                    entries.push((a as u8, b as u8, x.i, x.s));
                }
            }
        }
        self.factors.push(Factor {
            inverse,
            jacobian: entries,
        });
        (self.factors.len() - 1) as u32
    }
}

impl Var {
    /// An independent variable: a new node without parents.
    pub fn input(v: f64) -> Var {
        let i = TAPE.with(|t| t.borrow_mut().push(SINK));
        Var { v, s: 1.0, i }
    }

    /// The value `v` of derivative d x_i: a node's own value.
    #[inline]
    fn node(v: f64, i: u32) -> Var {
        Var { v, s: 1.0, i }
    }

    /// `self` linearly transformed to the value `v` of derivative `k` d self, without a node.
    #[inline]
    fn linear(self, v: f64, k: f64) -> Var {
        Var {
            v,
            s: self.s * k,
            i: self.i,
        }
    }

    /// A node of value `v` with the given parents and partial derivatives: for results of
    /// iterative solves (the implicit function theorem) and other hand-derived operations.
    /// More than two recorded parents become a chain: each node adds one parent to the
    /// previous (partial 1), the last is the result. Edges of partial 0 are left out.
    pub fn custom(v: f64, edges: &[(Var, f64)]) -> Var {
        // an edge of partial 0 adds nothing to the adjoint (the integrator's solve has many:
        // its matrix's inverse is block-sparse where the Jacobian is)
        let mut recorded = edges
            .iter()
            .map(|&(x, d)| (x, d * x.s))
            .filter(|(x, d)| x.i != CONST && *d != 0.0);
        let Some((first, d0)) = recorded.next() else {
            return Var::cst(v);
        };
        let i = TAPE.with(|t| {
            let mut t = t.borrow_mut();
            let (second, d1) = recorded.next().map_or((CONST, 0.0), |(x, d)| (x.i, d));
            let mut i = t.push(Node {
                parent: [first.i, second],
                partial: [d0, d1],
            });
            for (x, d) in recorded {
                i = t.push(Node {
                    parent: [i, x.i],
                    partial: [1.0, d],
                });
            }
            i
        });
        Var::node(v, i)
    }

    #[inline]
    fn unary(self, v: f64, d: f64) -> Var {
        if self.i == CONST {
            return Var::cst(v);
        }
        let i = TAPE.with(|t| {
            t.borrow_mut().push(Node {
                parent: [self.i, CONST],
                partial: [d * self.s, 0.0],
            })
        });
        Var::node(v, i)
    }

    /// As [`Var::unary`], the partial computed only if `self` is recorded (for partials that
    /// cost a call of their own).
    #[inline]
    fn unary_lazy(self, v: f64, d: impl FnOnce() -> f64) -> Var {
        if self.i == CONST {
            return Var::cst(v);
        }
        self.unary(v, d())
    }

    #[inline]
    fn binary(a: Var, b: Var, v: f64, da: f64, db: f64) -> Var {
        if a.i == CONST && b.i == CONST {
            return Var::cst(v);
        }
        if b.i == CONST {
            return a.unary(v, da);
        }
        if a.i == CONST {
            return b.unary(v, db);
        }
        let i = TAPE.with(|t| {
            t.borrow_mut().push(Node {
                parent: [a.i, b.i],
                partial: [da * a.s, db * b.s],
            })
        });
        Var::node(v, i)
    }
}

impl From<f64> for Var {
    fn from(v: f64) -> Var {
        Var::cst(v)
    }
}

impl Add for Var {
    type Output = Var;
    #[inline]
    fn add(self, b: Var) -> Var {
        Var::binary(self, b, self.v + b.v, 1.0, 1.0)
    }
}
impl Sub for Var {
    type Output = Var;
    #[inline]
    fn sub(self, b: Var) -> Var {
        Var::binary(self, b, self.v - b.v, 1.0, -1.0)
    }
}
impl Mul for Var {
    type Output = Var;
    #[inline]
    fn mul(self, b: Var) -> Var {
        Var::binary(self, b, self.v * b.v, b.v, self.v)
    }
}
impl Div for Var {
    type Output = Var;
    #[inline]
    fn div(self, b: Var) -> Var {
        let v = self.v / b.v;
        Var::binary(self, b, v, 1.0 / b.v, -v / b.v)
    }
}
impl Neg for Var {
    type Output = Var;
    #[inline]
    fn neg(self) -> Var {
        self.linear(-self.v, -1.0)
    }
}
impl Add<f64> for Var {
    type Output = Var;
    #[inline]
    fn add(self, b: f64) -> Var {
        self.linear(self.v + b, 1.0)
    }
}
impl Sub<f64> for Var {
    type Output = Var;
    #[inline]
    fn sub(self, b: f64) -> Var {
        self.linear(self.v - b, 1.0)
    }
}
impl Mul<f64> for Var {
    type Output = Var;
    #[inline]
    fn mul(self, b: f64) -> Var {
        self.linear(self.v * b, b)
    }
}
impl Div<f64> for Var {
    type Output = Var;
    #[inline]
    fn div(self, b: f64) -> Var {
        self.linear(self.v / b, 1.0 / b)
    }
}
impl AddAssign for Var {
    #[inline]
    fn add_assign(&mut self, b: Var) {
        *self = *self + b;
    }
}
impl SubAssign for Var {
    #[inline]
    fn sub_assign(&mut self, b: Var) {
        *self = *self - b;
    }
}

/// d(x^e)/dx = e x^(e-1) [-], from the power v = x^e already computed: e v / x, one division
/// instead of a second power (the power itself where x = 0 or v is not finite).
#[inline]
fn power_base_partial(x: f64, e: f64, v: f64) -> f64 {
    if x != 0.0 && v.is_finite() {
        e * v / x
    } else {
        e * x.powf(e - 1.0)
    }
}

/// The integrator's factorisation with the inverse and the Jacobian it was made of (for the
/// adjoint of the solve).
#[derive(Debug, Clone)]
pub struct VarLu {
    lu: Lu,
    inverse: Option<Matrix>,
    jacobian: [[Var; N]; N],
    /// Its [`Factor`] on the thread's tape, once a solve has used it.
    factor: Option<u32>,
}

impl VarLu {
    /// The factorisation of an `f64` run carried into a recording (its Jacobian a constant).
    pub fn lift(lu: &Lu) -> Self {
        VarLu {
            lu: *lu,
            inverse: lu.try_inverse(),
            jacobian: [[Var::cst(0.0); N]; N],
            factor: None,
        }
    }
}

impl Real for Var {
    type Lu = VarLu;
    const TAPED: bool = true;
    fn custom(v: f64, edges: &[(Var, f64)]) -> Self {
        Var::custom(v, edges)
    }
    fn is_const(&self) -> bool {
        self.i == CONST
    }
    #[inline]
    fn cst(v: f64) -> Self {
        Var {
            v,
            s: 0.0,
            i: CONST,
        }
    }
    #[inline]
    fn val(self) -> f64 {
        self.v
    }
    fn exp(self) -> Self {
        let v = self.v.exp();
        self.unary(v, v)
    }
    fn ln(self) -> Self {
        self.unary(self.v.ln(), 1.0 / self.v)
    }
    fn ln_1p(self) -> Self {
        self.unary(self.v.ln_1p(), 1.0 / (1.0 + self.v))
    }
    fn sqrt(self) -> Self {
        let v = self.v.sqrt();
        self.unary(v, 0.5 / v)
    }
    fn sin(self) -> Self {
        self.unary_lazy(self.v.sin(), || self.v.cos())
    }
    fn cos(self) -> Self {
        self.unary_lazy(self.v.cos(), || -self.v.sin())
    }
    fn powf(self, e: f64) -> Self {
        let v = self.v.powf(e);
        self.unary_lazy(v, || power_base_partial(self.v, e, v))
    }
    fn powi(self, e: i32) -> Self {
        let v = self.v.powi(e);
        self.unary_lazy(v, || power_base_partial(self.v, e as f64, v))
    }
    fn powr(self, e: Self) -> Self {
        let v = self.v.powf(e.v);
        let d_base = if self.i == CONST {
            0.0
        } else {
            power_base_partial(self.v, e.v, v)
        };
        let d_exponent = if e.i != CONST && self.v > 0.0 {
            v * self.v.ln()
        } else {
            0.0
        };
        Var::binary(self, e, v, d_base, d_exponent)
    }
    fn abs(self) -> Self {
        if self.v < 0.0 { -self } else { self }
    }
    fn max(self, b: f64) -> Self {
        if self.v.max(b) == self.v && !self.v.is_nan() {
            self
        } else {
            Var::cst(b)
        }
    }
    fn min(self, b: f64) -> Self {
        if self.v.min(b) == self.v && !self.v.is_nan() {
            self
        } else {
            Var::cst(b)
        }
    }
    fn clamp(self, lo: f64, hi: f64) -> Self {
        if self.v < lo {
            Var::cst(lo)
        } else if self.v > hi {
            Var::cst(hi)
        } else {
            self
        }
    }
    fn max_r(self, b: Self) -> Self {
        if self.v.max(b.v) == self.v && !self.v.is_nan() {
            self
        } else {
            b
        }
    }
    fn min_r(self, b: Self) -> Self {
        if self.v.min(b.v) == self.v && !self.v.is_nan() {
            self
        } else {
            b
        }
    }
    fn rdiv(self, a: f64) -> Self {
        let v = a / self.v;
        self.unary(v, -v / self.v)
    }
    fn rsub(self, a: f64) -> Self {
        self.linear(a - self.v, -1.0)
    }
    #[inline]
    fn lerp(self, b: Self, f: f64) -> Self {
        Var::binary(self, b, self.v + (b.v - self.v) * f, 1.0 - f, f)
    }
    fn w_solve(
        lu: &mut Option<VarLu>,
        jacobian: Option<&[[Var; N]; N]>,
        h: f64,
        f: &[Var; N],
    ) -> [Var; N] {
        if let Some(j) = jacobian {
            let jv = Matrix::from_fn(|r, c| j[c][r].v);
            let fac = (Matrix::identity() - jv * h).lu();
            *lu = Some(VarLu {
                inverse: fac.try_inverse(),
                lu: fac,
                jacobian: *j,
                factor: None,
            });
        }
        let fv = SVector::<f64, N>::from_fn(|r, _| f[r].v);
        let solved = lu
            .as_mut()
            .and_then(|c| c.lu.solve(&(fv * h)).map(|dy| (c, dy)));
        let Some((c, dy)) = solved else {
            return f.map(|x| x * h);
        };
        let Some(m) = c.inverse else {
            return f.map(|x| x * h);
        };
        // dy = A^-1 h f with A = I - h J: d dy = h M (df + dJ dy), recorded as one block
        // (Solve) whose sweep applies it transposed.
        TAPE.with(|t| {
            let mut t = t.borrow_mut();
            let factor = match c.factor {
                Some(k) => k,
                None => *c.factor.insert(t.push_factor(m, &c.jacobian)),
            };
            t.push_solve(factor, h, dy.into(), f)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn f<T: Real>(x: T, y: T) -> T {
        (x * y).exp() / (y.sqrt() + 1.0) + x.powf(2.5).max(0.1) - x.powr(y).rsub(3.0)
    }

    #[test]
    fn reverse_sweep_matches_hand_derivatives() {
        Tape::clear();
        let (x0, y0) = (0.7, 1.3);
        let (x, y) = (Var::input(x0), Var::input(y0));
        let z = f(x, y);
        assert_eq!(z.val(), f(x0, y0), "same bits as f64");
        let g = gradient(z, &[x, y]);
        let e = (x0 * y0).exp();
        let s = y0.sqrt() + 1.0;
        let dx = y0 * e / s + 2.5 * x0.powf(1.5) + y0 * x0.powf(y0 - 1.0);
        let dy = x0 * e / s - e / (s * s) * 0.5 / y0.sqrt() + x0.powf(y0) * x0.ln();
        assert!(
            (g[0] - dx).abs() < 1e-12 && (g[1] - dy).abs() < 1e-12,
            "{g:?}"
        );
    }

    #[test]
    fn a_recording_continued_on_another_tape_carries_its_adjoint_back() {
        // z = f(u, y) with u = x y + sin x: recorded whole on one tape, and in two parts, u
        // on a first tape moved off its thread, z on a second with u's value as an input;
        // the first tape swept with u's adjoint as the seed gives the same derivative.
        let (x0, y0) = (0.7, 1.3);
        Tape::clear();
        let (x, y) = (Var::input(x0), Var::input(y0));
        let u = x * y + x.sin();
        let whole = gradient(f(u, y), &[x, y]);
        Tape::clear();
        let (x, y) = (Var::input(x0), Var::input(y0));
        let u = x * y + x.sin();
        let mut first = Tape::replace(Tape::default());
        let (u2, y2) = (Var::input(u.val()), Var::input(y0));
        let z = f(u2, y2);
        let [du, dy2] = gradient(z, &[u2, y2])[..] else {
            unreachable!()
        };
        let carried = first.sweep(&[(u, du)], &[x, y]);
        let parts = [carried[0], carried[1] + dy2];
        for (a, b) in parts.iter().zip(&whole) {
            assert!((a - b).abs() <= 1e-15 * b.abs(), "{parts:?} vs {whole:?}");
        }
        // a seed on a constant or past the tape contributes nothing
        assert_eq!(first.sweep(&[(Var::cst(1.0), 1.0)], &[x]), vec![0.0]);
        assert_eq!(Tape::default().sweep(&[(u, 1.0)], &[x]), vec![0.0]);
    }

    #[test]
    fn linear_operations_with_constants_record_no_node() {
        Tape::clear();
        let x = Var::input(0.7);
        let before = Tape::len();
        let y = (-(x * 3.0 + 1.0) / 2.0).rsub(4.0) - 0.5;
        assert_eq!(Tape::len(), before, "scaled, not recorded");
        assert_eq!(y.val(), 4.0 - (-(0.7 * 3.0 + 1.0) / 2.0) - 0.5);
        let z = y * x + y.exp();
        let dz = 1.5 * 0.7 + y.val() + 1.5 * y.val().exp();
        assert!((gradient(z, &[x])[0] - dz).abs() < 1e-12);
        assert_eq!(gradient(y, &[x]), vec![1.5]);
        assert_eq!(local_derivative(0.3, |x| -(x * 4.0)), -4.0);
    }

    #[test]
    fn an_operation_of_many_operands_is_a_chain_with_the_same_derivative() {
        Tape::clear();
        let xs: Vec<Var> = (0..5).map(|k| Var::input(k as f64)).collect();
        let edges: Vec<(Var, f64)> = xs
            .iter()
            .enumerate()
            .map(|(k, &x)| (x, k as f64 + 0.5))
            .chain([(Var::cst(3.0), 7.0)])
            .collect();
        let before = Tape::len();
        let y = Var::custom(1.0, &edges);
        assert_eq!(
            Tape::len() - before,
            4,
            "five recorded operands: four nodes"
        );
        assert_eq!(gradient(y * 2.0, &xs), vec![1.0, 3.0, 5.0, 7.0, 9.0]);
        assert!(Var::custom(2.0, &[(Var::cst(1.0), 1.0)]).is_const());
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn the_adjoint_of_the_linear_solve_matches_differences() {
        // dy = (I - h J)^-1 h f with J and f depending on one input s.
        let h = 0.01;
        let run = |s: f64| -> f64 {
            let mut j = [[0.0; N]; N];
            let mut fv = [0.0; N];
            for c in 0..N {
                for r in 0..N {
                    j[c][r] =
                        ((r * 7 + c * 3) % 11) as f64 - 5.0 + if r == c { -50.0 * s } else { 0.0 };
                }
                fv[c] = (c as f64 + 1.0) * s.sin();
            }
            let mut lu = None;
            f64::w_solve(&mut lu, Some(&j), h, &fv).iter().sum()
        };
        Tape::clear();
        let s0 = 0.8;
        let s = Var::input(s0);
        let mut j = [[Var::cst(0.0); N]; N];
        let mut fv = [Var::cst(0.0); N];
        for c in 0..N {
            for r in 0..N {
                let base = Var::cst(((r * 7 + c * 3) % 11) as f64 - 5.0);
                j[c][r] = if r == c { base - s * 50.0 } else { base };
            }
            fv[c] = s.sin() * (c as f64 + 1.0);
        }
        let mut lu = None;
        let dy = Var::w_solve(&mut lu, Some(&j), h, &fv);
        let total = dy.iter().fold(Var::cst(0.0), |a, b| a + *b);
        assert_eq!(total.val(), run(s0));
        let g = gradient(total, &[s])[0];
        let d = 1e-5;
        let fd = (run(s0 + d) - run(s0 - d)) / (2.0 * d);
        assert!((g - fd).abs() < 1e-7 * fd.abs(), "{g} vs {fd}");
    }
}
