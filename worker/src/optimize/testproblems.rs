//! Synthetic problems with known optima for the solver's tests and benchmark.

use super::problem::TransientProblem;

/// Chained Rosenbrock function sum 100 (x_{i+1} - x_i^2)^2 + (1 - x_i)^2 within box bounds
/// (infinite for the unbounded variant). Unbounded minimum: all ones, cost 0.
pub struct Rosenbrock {
    pub lb: Vec<f64>,
    pub ub: Vec<f64>,
}

impl Rosenbrock {
    pub fn unbounded(n: usize) -> Self {
        Rosenbrock {
            lb: vec![f64::NEG_INFINITY; n],
            ub: vec![f64::INFINITY; n],
        }
    }
}

impl TransientProblem for Rosenbrock {
    fn n(&self) -> usize {
        self.lb.len()
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.lb.clone(), self.ub.clone())
    }
    fn cost(&self, x: &[f64]) -> f64 {
        x.windows(2)
            .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
            .sum()
    }
}

/// A convex problem with a planted KKT point x* in [lb, ub]: f = (x - c)'A(x - c)/2 +
/// quartic sum_i (x_i - x*_i)^4, A symmetric positive definite, c = x* - A^-1 g* with g* = 0
/// on the free variables, g* > 0 at lower and g* < 0 at upper bounds. The quartic term vanishes
/// with its gradient at x*, so x* is the unique minimiser.
pub struct PlantedBox {
    pub a: nalgebra::DMatrix<f64>,
    pub c: Vec<f64>,
    pub x_star: Vec<f64>,
    pub quartic: f64,
    pub lb: Vec<f64>,
    pub ub: Vec<f64>,
}

impl PlantedBox {
    /// `active[i]`: -1 at the lower bound, +1 at the upper, 0 free (at x*_i = 0.2 + 0.6 i/n).
    /// A = D M'M D + I-ish with a deterministic M, condition number ~1e2; bounds [0, 1].
    pub fn new(active: &[i8], quartic: f64) -> Self {
        let n = active.len();
        let m = nalgebra::DMatrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0 - 0.4);
        let d = nalgebra::DMatrix::from_fn(n, n, |i, j| {
            if i == j {
                1.0 + 9.0 * i as f64 / n as f64
            } else {
                0.0
            }
        });
        let a = &d * (m.transpose() * &m + nalgebra::DMatrix::identity(n, n)) * &d;
        let x_star: Vec<f64> = (0..n)
            .map(|i| match active[i] {
                -1 => 0.0,
                1 => 1.0,
                _ => 0.2 + 0.6 * i as f64 / n as f64,
            })
            .collect();
        let g_star = nalgebra::DVector::from_iterator(
            n,
            (0..n).map(|i| -(active[i] as f64) * (1.0 + i as f64 % 3.0)),
        );
        let shift = a
            .clone()
            .cholesky()
            .expect("A is positive definite")
            .solve(&g_star);
        let c = (0..n).map(|i| x_star[i] - shift[i]).collect();
        PlantedBox {
            a,
            c,
            x_star,
            quartic,
            lb: vec![0.0; n],
            ub: vec![1.0; n],
        }
    }
}

impl TransientProblem for PlantedBox {
    fn n(&self) -> usize {
        self.c.len()
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (self.lb.clone(), self.ub.clone())
    }
    fn cost(&self, x: &[f64]) -> f64 {
        let n = self.n();
        let r = nalgebra::DVector::from_iterator(n, (0..n).map(|i| x[i] - self.c[i]));
        0.5 * r.dot(&(&self.a * &r))
            + self.quartic * (0..n).map(|i| (x[i] - self.x_star[i]).powi(4)).sum::<f64>()
    }
}

/// Separable, badly scaled: sum_i a_i ((x_i - c_i)^2 + (x_i - c_i)^4) with a_i from 1 to 1e3 and
/// bounds [-1, 1]; every other c_i lies outside the box, so the minimiser is clamp(c, -1, 1).
pub struct Separable {
    pub a: Vec<f64>,
    pub c: Vec<f64>,
}

impl Separable {
    pub fn new(n: usize) -> Self {
        let a = (0..n)
            .map(|i| 10f64.powf(3.0 * i as f64 / (n - 1).max(1) as f64))
            .collect();
        let c = (0..n)
            .map(|i| {
                if i % 2 == 0 {
                    0.9 * ((i as f64) * 0.7).sin()
                } else {
                    1.5 - 3.0 * (i % 4 == 1) as u8 as f64
                }
            })
            .collect();
        Separable { a, c }
    }
    pub fn solution(&self) -> Vec<f64> {
        self.c.iter().map(|c| c.clamp(-1.0, 1.0)).collect()
    }
}

impl TransientProblem for Separable {
    fn n(&self) -> usize {
        self.c.len()
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        (vec![-1.0; self.n()], vec![1.0; self.n()])
    }
    fn cost(&self, x: &[f64]) -> f64 {
        x.iter()
            .zip(&self.a)
            .zip(&self.c)
            .map(|((x, a), c)| a * ((x - c).powi(2) + (x - c).powi(4)))
            .sum()
    }
}

/// A toy load step standing in for the engine model in the benchmark: four inputs (VTG, EGR,
/// rail pressure [bar], SOI [deg CA aTDC]) piecewise constant on a window, a 4 s forward-Euler
/// simulation of first-order boost, EGR-rate and rail dynamics at a fixed step `dt` [s], and the
/// cost int (NOx + w PM) dt of smooth NOx/smoke correlations shaped like the ground truth's.
/// Not an engine model: only its cost per evaluation (about 2-5 ms at dt = 50 us) and its
/// structure (turbo lag, PM/NOx trade-off, bounds) resemble the real problem.
pub struct ToyLoadStep {
    pub par: super::problem::Parametrisation,
    pub dt: f64,
}

impl ToyLoadStep {
    pub const HORIZON: f64 = 4.0;
    /// Bounds per channel: u_vtg, u_egr in [0, 1], p_f in [200, 1600] bar, u_soi in [-10, 10].
    pub const BOUNDS: [(f64, f64); 4] = [(0.0, 1.0), (0.0, 1.0), (200.0, 1600.0), (-10.0, 10.0)];

    /// The reference (baseline ECU) inputs: a step at 0.5 s.
    pub fn reference(channel: usize, t: f64) -> f64 {
        let after = t >= 0.5;
        match (channel, after) {
            (0, false) => 0.6,
            (0, true) => 0.35,
            (1, false) => 0.5,
            (1, true) => 0.25,
            (2, false) => 800.0,
            (2, true) => 1100.0,
            (_, false) => -2.0,
            (_, true) => -4.0,
        }
    }
}

impl TransientProblem for ToyLoadStep {
    fn n(&self) -> usize {
        self.par.n()
    }
    fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
        self.par.bounds(&Self::BOUNDS)
    }
    fn cost(&self, q: &[f64]) -> f64 {
        let steps = (Self::HORIZON / self.dt).round() as usize;
        let (mut p2, mut x, mut pf) = (1.2, 0.2, 800.0);
        let mut cost = 0.0;
        for i in 0..steps {
            let t = i as f64 * self.dt;
            let u = |c: usize| self.par.input(q, c, t, Self::reference(c, t));
            let (vtg, egr, pf_des, soi) = (u(0), u(1), u(2), u(3));
            let m_f = if t < 0.5 { 1.0e-3 } else { 3.0e-3 };
            let p2_target = 1.0 + 0.45 * (m_f / 1e-3) * (1.25 - vtg) * (1.0 - 0.25 * egr);
            p2 += self.dt * (p2_target - p2) / 0.6;
            x += self.dt * (0.4 * egr * (1.2 - 0.25 * (p2 - 1.0)) - x) / 0.1;
            pf += self.dt * (pf_des - pf) / 0.05;
            let air = 0.04 * p2 * (1.0 - x);
            let lambda = air / (14.5 * m_f);
            let ei_nox = 12.0 * (-3.0 * x).exp() * (-0.06 * soi).exp() * (pf / 1200.0).powf(0.3);
            let fsn =
                1.5 * (-2.5 * (lambda - 1.5)).exp() * (1200.0 / pf).powf(1.2) * (1.0 + 0.02 * soi);
            let pm = 4.95 / 0.405 * fsn * (0.38 * fsn.min(8.0)).exp() * 1e-6 * (air + m_f) / 1.29;
            cost += (ei_nox * 1e-3 * m_f + 10.0 * pm) * 1e3 * self.dt;
        }
        cost
    }
}
