//! Cylinder charge estimation from standard ECU signals (thesis 6.1, eqs. 6.1-6.4).

use serde::{Deserialize, Serialize};

use super::filter::SlopeFilter;
use crate::meta::EngineMeta;
use crate::mvem::EngineParams;
use crate::mvem::cylinder::{self, CylinderParams};

/// The gas-path constants the estimate needs besides the engine metadata.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ChargeParams {
    /// Volumetric efficiency coefficients k_lambda,0..2 [-, s/m, s^2/m^2] and polytropic
    /// exponent of the volumetric pump (7.19).
    pub k_lambda: [f64; 3],
    pub kappa_vol: f64,
    /// Gas volume at the intake manifold pressure p_2 [m^3] (V_2 of 6.3). With the throttle open
    /// the charge-air pipes between compressor and throttle are at about p_2 too, and the mass
    /// flow sensor measures the compressor's flow, so the physically sensible V_2 is the boost
    /// receiver plus the intake manifold ([`ChargeParams::of_engine`] does so).
    pub intake_volume: f64,
    /// Gas constants of the intake mixture and of the exhaust [J/kg/K].
    pub r_air: f64,
    pub r_exh: f64,
    /// Cylinder delays [deg CA]: exhaust to induction (the residual gas), induction to intake
    /// valve closing / combustion (7.1.2; 213 and 255 in the thesis).
    pub delays_deg: [f64; 2],
}

impl ChargeParams {
    /// The constants of a built-in MVEM engine.
    pub fn of_engine(p: &EngineParams) -> Self {
        ChargeParams {
            k_lambda: p.cylinder.k_lambda,
            kappa_vol: p.cylinder.kappa_vol,
            intake_volume: p.receivers.boost.volume + p.receivers.intake.volume,
            r_air: p.gas.r_air,
            r_exh: p.gas.r_exh,
            delays_deg: [p.cylinder.delays_deg[0], p.cylinder.delays_deg[1]],
        }
    }

    fn cylinder(&self, meta: &EngineMeta) -> CylinderParams {
        CylinderParams {
            displacement: meta.displacement,
            cylinders: meta.cylinders,
            stroke: meta.stroke,
            compression_ratio: meta.compression_ratio,
            k_lambda: self.k_lambda,
            kappa_vol: self.kappa_vol,
            delays_deg: [self.delays_deg[0], self.delays_deg[1], 0.0],
        }
    }
}

/// The ECU signals of one transient, every `dt` seconds.
pub struct Signals<'a> {
    /// Engine speed [rpm].
    pub n_e: &'a [f64],
    /// Intake (fresh) air mass flow sensor [kg/s].
    pub m_hfm: &'a [f64],
    /// Intake and exhaust manifold pressures [Pa] and temperatures [K].
    pub p_2: &'a [f64],
    pub temp_2: &'a [f64],
    pub p_3: &'a [f64],
    pub temp_3: &'a [f64],
    /// Air/fuel ratio [-].
    pub lambda: &'a [f64],
}

/// The estimated charge per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Charge {
    /// Engine (cylinder) mass flow by the volumetric pump (7.18, 7.19) [kg/s].
    pub m_ei: Vec<f64>,
    /// d m_2 / dt (6.3) [kg/s].
    pub dm2_dt: Vec<f64>,
    /// EGR mass flow (6.1) [kg/s].
    pub m_egr: Vec<f64>,
    /// Burnt-gas fraction of the exhaust (of the EGR and the residual gas) (6.2) [-].
    pub x_exh: Vec<f64>,
    /// Burnt-gas fraction in the intake manifold [-].
    pub x_2: Vec<f64>,
    /// Residual gas mass (6.4) [kg per cylinder and cycle].
    pub m_rg: Vec<f64>,
    /// Cylinder mass and burnt-gas fraction at intake valve closing [kg per cylinder and cycle], [-].
    pub m_e: Vec<f64>,
    pub x_bg: Vec<f64>,
}

/// Burnt-gas fraction of the exhaust from the air/fuel ratio: (sigma_0 + 1) / (lambda sigma_0 + 1)
/// (6.2). For lambda < 1 the printed formula exceeds 1; a fraction cannot, so it is capped at 1.
pub fn burnt_gas_fraction(lambda: f64, sigma0: f64) -> f64 {
    ((sigma0 + 1.0) / (lambda * sigma0 + 1.0)).min(1.0)
}

/// The value of `x` at `delay` seconds before sample `k` (linear interpolation; before the
/// first sample, the first sample).
fn delayed(x: &[f64], k: usize, delay: f64, dt: f64) -> f64 {
    let back = (delay / dt).max(0.0);
    let at = k as f64 - back;
    if at <= 0.0 {
        return x[0];
    }
    let i = at.floor() as usize;
    let w = at - i as f64;
    if i + 1 > k {
        return x[k];
    }
    x[i] * (1.0 - w) + x[i + 1] * w
}

/// Estimates the cylinder charge (6.1)-(6.4).
///
/// - d m_2/dt = dp_2/dt V_2 / (R theta_2) (6.3) with the slope filter on p_2;
/// - m_egr = d m_2/dt + m_ei - m_hfm (6.1), m_ei by the volumetric pump (7.18, 7.19);
/// - the manifold's burnt-gas fraction from its balance m_2 dx_2/dt = m_egr x_exh - (m_egr +
///   m_hfm) x_2 (the burnt gas of (6.1); implicit Euler per sample, negative EGR counted as 0),
///   x_exh by (6.2) from lambda;
/// - residual gas m_rg = p_3 V_c / (R_exh theta_3) (6.4) of composition x_exh, the exhaust's
///   temperature taken for the engine-out one;
/// - at intake valve closing: the inducted charge m_ei h_cyl (7.24) of fraction x_2 plus the
///   residual gas of the exhaust event `delays_deg[0]` earlier (7.22, 7.23), all taken
///   `delays_deg[1]` earlier.
pub fn estimate(
    s: &Signals,
    p: &ChargeParams,
    meta: &EngineMeta,
    filter: SlopeFilter,
    dt: f64,
) -> Charge {
    let rows = s.n_e.len();
    let cyl = p.cylinder(meta);
    let v_c = cyl.clearance_volume();
    let dp2 = filter.derivative(s.p_2, dt);
    let mut c = Charge {
        m_ei: Vec::with_capacity(rows),
        dm2_dt: Vec::with_capacity(rows),
        m_egr: Vec::with_capacity(rows),
        x_exh: Vec::with_capacity(rows),
        x_2: Vec::with_capacity(rows),
        m_rg: Vec::with_capacity(rows),
        m_e: Vec::with_capacity(rows),
        x_bg: Vec::with_capacity(rows),
    };
    let mut induced_air = Vec::with_capacity(rows);
    let mut induced_bg = Vec::with_capacity(rows);
    for (k, &dp2_k) in dp2.iter().enumerate() {
        let (n, p_2, t_2) = (s.n_e[k], s.p_2[k], s.temp_2[k]);
        let lambda_l = cyl.volumetric_efficiency(n, p_2, s.p_3[k]);
        let m_ei = cyl.intake_flow(lambda_l, n, p_2 / (p.r_air * t_2));
        let dm2 = dp2_k * p.intake_volume / (p.r_air * t_2);
        let m_egr = dm2 + m_ei - s.m_hfm[k];
        let x_exh = burnt_gas_fraction(s.lambda[k], meta.stoich_afr);
        let inflow_bg = m_egr.max(0.0) * x_exh;
        let inflow = m_egr.max(0.0) + s.m_hfm[k].max(0.0);
        let x_2 = match c.x_2.last() {
            None => inflow_bg / inflow.max(1e-12),
            Some(&prev) => {
                let m_2 = p_2 * p.intake_volume / (p.r_air * t_2);
                let h = dt / m_2;
                (prev + h * inflow_bg) / (1.0 + h * inflow)
            }
        };
        c.m_ei.push(m_ei);
        c.dm2_dt.push(dm2);
        c.m_egr.push(m_egr);
        c.x_exh.push(x_exh);
        c.x_2.push(x_2);
        c.m_rg
            .push(cylinder::residual_mass(s.p_3[k], v_c, p.r_exh, s.temp_3[k]));
        let d_ex_in = CylinderParams::delay_time(p.delays_deg[0], n);
        let (air, bg) = cylinder::induction(
            m_ei * cyl.h_cyl(n),
            x_2,
            delayed(&c.m_rg, k, d_ex_in, dt),
            delayed(&c.x_exh, k, d_ex_in, dt),
        );
        induced_air.push(air);
        induced_bg.push(bg);
        let d_in_ivc = CylinderParams::delay_time(p.delays_deg[1], n);
        let (air, bg) = (
            delayed(&induced_air, k, d_in_ivc, dt),
            delayed(&induced_bg, k, d_in_ivc, dt),
        );
        c.m_e.push(air + bg);
        c.x_bg.push(bg / (air + bg).max(1e-12));
    }
    c
}
