//! Cost functions of the transient optimisation (7.59), (7.62), the totals of Tables 7.5-7.7,
//! and optional path-constraint penalties, all over a sampled transient [`Transient`].
//!
//! Units: time s, mass flows kg/s, NOx emission index g/kg (the combustion module's
//! [`Emissions::ei_nox`](crate::combustion::Emissions)), FSN [-], torque Nm, speed rad/s. Integrals
//! are trapezoidal over the samples given. The job passes the optimisation window [t0, t1]
//! ([`Transient::window`]): (7.55) integrates "during the time interval t0 to tf" over which the
//! inputs are optimised (7.3.1), and the totals of Table 7.5 are those of the window: its
//! reference burns 8.13 g of fuel, what the virtual engine burns in the 2 s window 0.3-2.3 s
//! (8.2 g), not over the 4 s load step (16.7 g); its 0.063 g NOx match the window's 0.068 g.
//!
//! PM from FSN: C_soot [mg/m^3] = (1/0.405) 4.95 FSN exp(0.38 FSN) (AVL 415 correlation,
//! [`soot_concentration`](crate::combustion::soot_concentration)) per m^3 of exhaust at standard
//! conditions (273.15 K, 101 325 Pa); the exhaust volume flow there is m_exh / 1.29 kg/m^3
//! ([`exhaust_volume_flow_std`]); m_PM [kg/s] = C_soot 1e-6 V_std ([`pm_mass_flow`]).

use serde::{Deserialize, Serialize};

use crate::combustion::{exhaust_volume_flow_std, pm_mass_flow};
pub use crate::mvem::Totals;
use crate::mvem::ad::Real;

/// A simulated (or measured) transient, one entry per sample. `lambda`, `p_exh`, `omega_tc` and
/// `surge_margin` are needed only by the path constraints that use them. Generic over the
/// scalar so that a recorded run ([`crate::mvem::ad`]) gives the cost's exact gradient.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Transient<T = f64> {
    /// Time [s], strictly increasing.
    pub t: Vec<f64>,
    /// Fuel mass flow m_f [kg/s].
    pub m_f: Vec<T>,
    /// NOx emission index mu_NOx [g/kg fuel] (the thesis's scaled NOx times 1000).
    pub mu_nox: Vec<T>,
    /// Filter smoke number [-].
    pub fsn: Vec<T>,
    /// Exhaust mass flow to the tailpipe (intake air plus fuel; the recirculated part excluded) [kg/s].
    pub m_exh: Vec<T>,
    /// Engine torque T_e [Nm].
    pub torque: Vec<T>,
    /// Engine speed omega_e [rad/s].
    pub omega: Vec<T>,
    /// Air/fuel ratio lambda [-].
    pub lambda: Vec<T>,
    /// Exhaust manifold pressure p_3 [Pa].
    pub p_exh: Vec<T>,
    /// Turbocharger speed [rad/s].
    pub omega_tc: Vec<T>,
    /// Surge margin of the compressor [-] (positive = away from the surge line).
    pub surge_margin: Vec<T>,
}

impl<T: Real> Transient<T> {
    /// NOx mass flow [kg/s]: mu_NOx [g/kg] 1e-3 m_f (thesis 5.2: the scaled NOx is the NOx mass
    /// flow divided by the fuel flow).
    pub fn nox_flow(&self, i: usize) -> T {
        self.mu_nox[i] * 1e-3 * self.m_f[i]
    }

    /// PM mass flow [kg/s] from the FSN and the exhaust volume flow at standard conditions
    /// (module documentation).
    pub fn pm_flow(&self, i: usize) -> T {
        pm_mass_flow(self.fsn[i], exhaust_volume_flow_std(self.m_exh[i]))
    }

    /// The samples with t in [t0, t1] (to within 1 us): the optimisation interval of (7.55),
    /// over which the costs (7.59), (7.62) and the totals of Tables 7.5-7.7 are integrated.
    pub fn window(&self, t0: f64, t1: f64) -> Transient<T> {
        let tol = 1e-6;
        let a = self.t.partition_point(|&t| t < t0 - tol);
        let b = self.t.partition_point(|&t| t <= t1 + tol);
        let cut = |v: &Vec<T>| {
            if v.len() == self.t.len() {
                v[a..b].to_vec()
            } else {
                v.clone()
            }
        };
        Transient {
            t: self.t[a..b].to_vec(),
            m_f: cut(&self.m_f),
            mu_nox: cut(&self.mu_nox),
            fsn: cut(&self.fsn),
            m_exh: cut(&self.m_exh),
            torque: cut(&self.torque),
            omega: cut(&self.omega),
            lambda: cut(&self.lambda),
            p_exh: cut(&self.p_exh),
            omega_tc: cut(&self.omega_tc),
            surge_margin: cut(&self.surge_margin),
        }
    }

    /// Trapezoidal integral of f(i) over the samples.
    pub fn integrate(&self, f: impl Fn(usize) -> T) -> T {
        crate::ad::trapezoid(&self.t, f)
    }

    /// The transient over another scalar (values as constants).
    pub fn lift<U: Real>(&self) -> Transient<U> {
        self.map(&mut |x| U::cst(x.val()))
    }

    /// The transient with every sampled value mapped by `f` (series by series, in the order of
    /// the fields).
    pub fn map<U: Real>(&self, f: &mut impl FnMut(T) -> U) -> Transient<U> {
        let mut c = |v: &Vec<T>| -> Vec<U> { v.iter().map(|&x| f(x)).collect() };
        Transient {
            t: self.t.clone(),
            m_f: c(&self.m_f),
            mu_nox: c(&self.mu_nox),
            fsn: c(&self.fsn),
            m_exh: c(&self.m_exh),
            torque: c(&self.torque),
            omega: c(&self.omega),
            lambda: c(&self.lambda),
            p_exh: c(&self.p_exh),
            omega_tc: c(&self.omega_tc),
            surge_margin: c(&self.surge_margin),
        }
    }
}

impl Transient {
    /// The totals of Tables 7.5-7.7.
    pub fn totals(&self) -> Totals {
        Totals {
            m_f: self.integrate(|i| self.m_f[i]) * 1e3,
            m_nox: self.integrate(|i| self.nox_flow(i)) * 1e3,
            m_pm: self.integrate(|i| self.pm_flow(i)) * 1e6,
            e_mech: self.integrate(|i| self.torque[i] * self.omega[i]) * 1e-3,
        }
    }
}

/// One row of a Table 7.5-7.7 style comparison: which inputs were optimised, their totals and
/// the totals as percentages of the reference row.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct TotalsRow {
    /// "reference", or the optimised inputs joined by ", " (e.g. "u_vtg, u_egr").
    pub label: String,
    pub totals: Totals,
    pub percent: Totals,
}

/// The comparison table: the reference first (100 %), then each optimised combination.
pub fn totals_table(reference: Totals, optimised: &[(String, Totals)]) -> Vec<TotalsRow> {
    std::iter::once(("reference".to_string(), reference))
        .chain(optimised.iter().cloned())
        .map(|(label, totals)| TotalsRow {
            label,
            totals,
            percent: totals.percent_of(&reference),
        })
        .collect()
}

/// European emission standards of Table 7.4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EmissionStandard {
    Euro2,
    Euro3,
    Euro4,
    Euro5,
    Euro6,
}

/// Vehicle classes of Table 7.4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum VehicleClass {
    Passenger,
    LightDuty,
    HeavyDuty,
}

/// The weight w of (7.59): the ratio of the allowed NOx to the allowed PM emissions (Table 7.4,
/// Benz 2010, from the European emission standards). `None` where the table has no entry
/// (passenger cars and light-duty vehicles under Euro II).
pub fn emission_weight(standard: EmissionStandard, vehicle: VehicleClass) -> Option<f64> {
    use EmissionStandard::*;
    use VehicleClass::*;
    let row: [Option<f64>; 5] = match vehicle {
        Passenger => [None, Some(10.0), Some(10.0), Some(36.0), Some(16.0)],
        LightDuty => [None, Some(7.8), Some(6.5), Some(56.0), Some(25.0)],
        HeavyDuty => [Some(22.2), Some(46.7), Some(38.5), Some(175.0), Some(100.0)],
    };
    let column = match standard {
        Euro2 => 0,
        Euro3 => 1,
        Euro4 => 2,
        Euro5 => 3,
        Euro6 => 4,
    };
    row[column]
}

/// Emission cost (7.59): J = int (m_NOx + w m_PM) dt [g], both flows in the same mass unit so
/// that w is the ratio of the legal limits.
pub fn emission_cost<T: Real>(tr: &Transient<T>, w: f64) -> T {
    tr.integrate(|i| tr.nox_flow(i) + tr.pm_flow(i) * w) * 1e3
}

/// Fuel flow below which (7.62)'s emissions per fuel are evaluated at this floor [kg/s]
/// (fuel cut-off; idle needs about 1e-4 kg/s).
pub const FUEL_FLOOR: f64 = 1e-5;
/// Brake power below which (7.62)'s power term is evaluated at this floor [W].
pub const POWER_FLOOR: f64 = 1e3;

/// Driveability cost (7.62): J = int ((m_NOx + w1 m_PM)/m_f + w2 H_l/(T_e omega_e)) dt, lower
/// heating value `h_l` [J/kg], torque [N m], speed [rad/s].
///
/// Reading: the power term as printed, H_l/(T_e omega_e), which penalises low crankshaft power
/// and so "maximizes the power provided by the engine"; it is evaluated with H_l in MJ/kg and
/// the power in kW, which puts it at about 1 per second at the thesis's operating points, of the
/// order of the emission term with w1 = 40 (in SI units it would outweigh the emissions 1000
/// times and w1 would not matter). This reading reproduces Table 7.7's pattern on the virtual
/// engine (E_mech up, NOx up, PM down); the alternative H_l m_f/(T_e omega_e) (inverse brake
/// efficiency) made the optimizer shed load (E_mech 44-89 % of the reference). Fuel flow and
/// power are floored at [`FUEL_FLOOR`] and [`POWER_FLOOR`] (motoring, fuel cut-off).
pub fn driveability_cost<T: Real>(tr: &Transient<T>, w1: f64, w2: f64, h_l: f64) -> T {
    tr.integrate(|i| {
        let m_f = tr.m_f[i].max(FUEL_FLOOR);
        let power = (tr.torque[i] * tr.omega[i]).max(POWER_FLOOR);
        (tr.nox_flow(i) + tr.pm_flow(i) * w1) / m_f + (power * 1e-3).rdiv(w2 * (h_l * 1e-6))
    })
}

/// Optional path constraints (off unless set), enforced by a quadratic penalty
/// rho int sum_k max(0, v_k)^2 dt of the relative violations v_k, e.g. (lambda_min - lambda) /
/// lambda_min. A quadratic penalty leaves a violation of order (dJ/du)/rho at the optimum;
/// the default rho = 1e4 keeps it below 0.1 % for costs of order one per second.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PathConstraints {
    /// Minimum air/fuel ratio lambda [-] (smoke limit).
    #[schemars(range(min = 1.0, max = 5.0))]
    pub lambda_min: Option<f64>,
    /// Maximum exhaust manifold pressure [Pa].
    #[schemars(range(min = 1.1e5, max = 10e5))]
    pub p_exh_max: Option<f64>,
    /// Maximum turbocharger speed [rad/s].
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub omega_tc_max: Option<f64>,
    /// Minimum compressor surge margin [-].
    #[schemars(range(min = -1.0, max = 1.0))]
    pub surge_margin_min: Option<f64>,
    /// Penalty weight rho (per second of violation of relative size 1).
    #[schemars(extend("exclusiveMinimum" = 0))]
    pub weight: f64,
}

impl Default for PathConstraints {
    fn default() -> Self {
        PathConstraints {
            lambda_min: None,
            p_exh_max: None,
            omega_tc_max: None,
            surge_margin_min: None,
            weight: 1e4,
        }
    }
}

impl PathConstraints {
    pub fn is_active(&self) -> bool {
        self.lambda_min.is_some()
            || self.p_exh_max.is_some()
            || self.omega_tc_max.is_some()
            || self.surge_margin_min.is_some()
    }

    /// Relative violation at sample i, summed in squares (0 where all constraints hold).
    fn violation_squared<T: Real>(&self, tr: &Transient<T>, i: usize) -> T {
        let sq = |v: T| v.max(0.0).powi(2);
        let mut total = T::cst(0.0);
        if let Some(l) = self.lambda_min {
            total += sq(tr.lambda[i].rsub(l) / l);
        }
        if let Some(p) = self.p_exh_max {
            total += sq((tr.p_exh[i] - p) / p);
        }
        if let Some(w) = self.omega_tc_max {
            total += sq((tr.omega_tc[i] - w) / w);
        }
        if let Some(m) = self.surge_margin_min {
            // Margins are of order 0.1: relative to 0.1 rather than to a possibly zero minimum.
            total += sq(tr.surge_margin[i].rsub(m) / 0.1);
        }
        total
    }

    /// The penalty rho int sum max(0, v)^2 dt (0 when no constraint is set).
    pub fn penalty<T: Real>(&self, tr: &Transient<T>) -> T {
        if !self.is_active() {
            return T::cst(0.0);
        }
        tr.integrate(|i| self.violation_squared(tr, i)) * self.weight
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::combustion::{Emissions, soot_concentration};
    use crate::optimize::problem::{Parametrisation, TimeGrid, TransientProblem};
    use crate::optimize::solver::{SolverOptions, minimize};
    use crate::progress::{CancelFlag, Ctx, Silent};

    fn constant(n: usize, dt: f64) -> Transient {
        let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
        let v = |x: f64| vec![x; n];
        Transient {
            t,
            m_f: v(2e-3),
            mu_nox: v(8.0),
            fsn: v(2.0),
            m_exh: v(0.05),
            torque: v(200.0),
            omega: v(235.6),
            lambda: v(1.6),
            p_exh: v(2e5),
            omega_tc: v(1e4),
            surge_margin: v(0.2),
        }
    }

    #[test]
    fn totals_of_a_constant_transient_by_hand() {
        // 2 s at 2 g/s fuel, 8 g/kg NOx, FSN 2 in 0.05 kg/s exhaust, 200 Nm at 2250 rpm.
        let tr = constant(201, 0.01);
        let tot = tr.totals();
        assert!((tot.m_f - 4.0).abs() < 1e-12);
        assert!((tot.m_nox - 0.032).abs() < 1e-12);
        // FSN 2: 52.3 mg/m^3 (anchor table); 0.05 kg/s / 1.2903 kg/m^3 = 0.03875 m^3/s; 2 s.
        let rho_std = 101_325.0 * 28.9e-3 / (8.3145 * 273.15);
        let want_pm = soot_concentration(2.0) * 0.05 / rho_std * 2.0;
        assert!(
            (tot.m_pm - want_pm).abs() < 1e-9 && (want_pm - 4.05).abs() < 0.01,
            "{}",
            tot.m_pm
        );
        assert!((tot.e_mech - 200.0 * 235.6 * 2.0 / 1e3).abs() < 1e-9);
        let pct = tot.percent_of(&tot);
        assert_eq!(pct.m_f, 100.0);
        // NOx flow agrees with the combustion module's definition.
        let e = Emissions {
            ei_nox: 8.0,
            fsn: 2.0,
        };
        assert_eq!(tr.nox_flow(3), e.nox_mass_flow(2e-3));
    }

    #[test]
    fn window_keeps_the_samples_of_the_optimisation_interval() {
        // 2 s sampled every 10 ms; [0.5, 1.5] holds samples 50..=150: exactly half the totals.
        let tr = constant(201, 0.01);
        let w = tr.window(0.5, 1.5);
        assert_eq!(w.t.len(), 101);
        assert_eq!((w.t[0], *w.t.last().unwrap()), (tr.t[50], tr.t[150]));
        let (all, half) = (tr.totals(), w.totals());
        assert!((half.m_f - all.m_f / 2.0).abs() < 1e-12, "{half:?}");
        assert!((half.m_pm - all.m_pm / 2.0).abs() < 1e-9);
        assert!((emission_cost(&w, 10.0) - emission_cost(&tr, 10.0) / 2.0).abs() < 1e-12);
        assert_eq!(tr.window(-1.0, 9.0), tr);
    }

    #[test]
    fn totals_table_reproduces_the_percentages_of_table_7_5() {
        let t = |m_f, m_nox, m_pm| Totals {
            m_f,
            m_nox,
            m_pm,
            e_mech: 1.0,
        };
        let rows = totals_table(
            t(8.13, 0.063, 7.63),
            &[("u_vtg, u_egr".into(), t(7.79, 0.076, 2.96))],
        );
        assert_eq!(rows[0].label, "reference");
        assert_eq!(rows[0].percent.m_pm, 100.0);
        let p = rows[1].percent;
        // Table 7.5: 7.79 (96 %), 0.076 (121 %), 2.960 (39 %).
        assert_eq!(
            (p.m_f.round(), p.m_nox.round(), p.m_pm.round()),
            (96.0, 121.0, 39.0)
        );
    }

    #[test]
    fn trapezoid_is_exact_for_a_ramp() {
        let mut tr = constant(11, 0.1);
        tr.m_f = (0..11).map(|i| i as f64 * 1e-3).collect();
        assert!((tr.totals().m_f - 0.5 * 1.0 * 10.0).abs() < 1e-12);
    }

    #[test]
    fn costs_by_hand() {
        let tr = constant(101, 0.01);
        let tot = tr.totals();
        // (7.59) in g: m_NOx + w m_PM.
        assert!((emission_cost(&tr, 10.0) - (tot.m_nox + 10.0 * tot.m_pm * 1e-3)).abs() < 1e-12);
        // (7.62): 1 s x ((NOx + 40 PM)/fuel + 0.9 H_l [MJ/kg] / P [kW]).
        let (nox, pm) = (tr.nox_flow(0), tr.pm_flow(0));
        let want = (nox + 40.0 * pm) / 2e-3 + 0.9 * 42.8 / (200.0 * 235.6e-3);
        assert!((driveability_cost(&tr, 40.0, 0.9, 42.8e6) - want).abs() < 1e-12);
        // More torque for the same fuel lowers the driveability cost.
        let mut strong = tr.clone();
        strong.torque = vec![240.0; 101];
        assert!(
            driveability_cost(&strong, 40.0, 0.9, 42.8e6)
                < driveability_cost(&tr, 40.0, 0.9, 42.8e6)
        );
    }

    #[test]
    fn table_7_4_weights() {
        use EmissionStandard::*;
        use VehicleClass::*;
        assert_eq!(emission_weight(Euro4, Passenger), Some(10.0));
        assert_eq!(emission_weight(Euro5, HeavyDuty), Some(175.0));
        assert_eq!(emission_weight(Euro3, LightDuty), Some(7.8));
        assert_eq!(emission_weight(Euro2, Passenger), None);
    }

    #[test]
    fn penalty_is_zero_when_satisfied_and_off_by_default() {
        let tr = constant(11, 0.1);
        assert_eq!(PathConstraints::default().penalty(&tr), 0.0);
        let c = PathConstraints {
            lambda_min: Some(1.2),
            p_exh_max: Some(3e5),
            omega_tc_max: Some(2e4),
            surge_margin_min: Some(0.1),
            ..Default::default()
        };
        assert_eq!(c.penalty(&tr), 0.0);
        let c = PathConstraints {
            lambda_min: Some(2.0),
            ..Default::default()
        };
        // (2 - 1.6)/2 = 0.2 for 1 s: rho 0.04.
        assert!((c.penalty(&tr) - 1e4 * 0.04).abs() < 1e-6);
    }

    /// A toy transient: the input u (EGR-like, in [0, 1.5]) on a 0.1 s grid over [0, 1] s wants
    /// to be 1.5 (cost int (u - 1.5)^2 dt), while lambda = 2 - u must stay >= 1.2: the
    /// constrained optimum is u = 0.8, lambda = 1.2 on the whole window.
    struct SmokeLimited {
        par: Parametrisation,
        constraints: PathConstraints,
    }
    impl TransientProblem for SmokeLimited {
        fn n(&self) -> usize {
            self.par.n()
        }
        fn bounds(&self) -> (Vec<f64>, Vec<f64>) {
            self.par.bounds(&[(0.0, 1.5)])
        }
        fn cost(&self, q: &[f64]) -> f64 {
            let mut tr = constant(201, 0.005);
            let u: Vec<f64> = tr.t.iter().map(|&t| self.par.input(q, 0, t, 0.0)).collect();
            tr.lambda = u.iter().map(|u| 2.0 - u).collect();
            tr.integrate(|i| (u[i] - 1.5).powi(2)) + self.constraints.penalty(&tr)
        }
    }

    #[test]
    fn an_active_lambda_constraint_is_respected_at_the_optimum() {
        let par = Parametrisation::new(TimeGrid::with_step([0.0, 1.0], 0.1), 1);
        let ctx = Ctx::new(&Silent, CancelFlag::new());
        let free = SmokeLimited {
            par,
            constraints: PathConstraints::default(),
        };
        let r = minimize(&free, &[0.0; 10], &SolverOptions::default(), &ctx).unwrap();
        assert!(
            r.x.iter().all(|u| (u - 1.5).abs() < 1e-6),
            "unconstrained optimum {:?}",
            r.x
        );
        let limited = SmokeLimited {
            par,
            constraints: PathConstraints {
                lambda_min: Some(1.2),
                ..Default::default()
            },
        };
        let r = minimize(&limited, &[0.0; 10], &SolverOptions::default(), &ctx).unwrap();
        for u in &r.x {
            let lambda = 2.0 - u;
            assert!(lambda >= 1.2 * (1.0 - 1e-3), "lambda {lambda}");
            assert!(
                lambda < 1.2 * (1.0 + 1e-6),
                "the constraint should be active: lambda {lambda}"
            );
        }
    }
}
