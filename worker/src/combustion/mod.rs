//! Combustion and emissions of the virtual engines (issue 3, "Combustion and emissions").
//!
//! Pure functions, no state, no I/O. From the cylinder charge at intake valve closing and the
//! injection of one operating point (or one sample of a transient) they give the combustion and
//! spray variables of thesis Table 5.1 ([`combustion`]) and the ground-truth engine-out NOx and
//! smoke ([`emissions()`]); [`NoiseModel`] adds the measurement noise and analyser dynamics of a test
//! bench. Correlations and their constants are from `mvem-anchors.md` section 6; each function cites
//! its source. Crank angles are deg CA after TDC (negative = before TDC) as in data-format.md.
//!
//! Figures (light duty, 2000 rpm, 30 mg, 1.6 bar, 320 K, 10 % EGR, 1200 bar, SOI -2 deg CA aTDC):
//! tau_id 200 us, phi_B10/B50/B90 3.3/11.2/26.1 deg CA aTDC, p_max 116 bar at 12.0 deg CA,
//! q_max 82 J/deg CA, l_liq 16 mm, l_lo 20 mm, lambda_co 0.29, EI_NOx 6.9 g/kg, FSN 1.1.
//! Load step 20 -> 80 % at 2250 rpm: quasi-static (2.1 bar) EI 12.5 g/kg, FSN 0.86; in the turbo
//! lag (1.3 bar, lambda 1.1) EI 5.2 g/kg (0.42x), FSN 4.75 (5.5x, thesis 6.3: "approximately five
//! times"). 0 -> 10 % EGR at held boost: NOx x0.46 (Fig. 6.9). About 10 us per evaluation.
//!
//! Module map: [`geometry`] (engine data, slider-crank volume), [`charge`] (composition of the
//! charge), [`ignition`] (delay), [`wiebe`] (burn law), [`cylinder`] (single-zone pressure trace),
//! [`spray`] (liquid and lift-off length), [`mod@emissions`], [`smoke`] (FSN to soot mass), [`noise`].

pub mod charge;
pub mod cylinder;
pub mod emissions;
pub mod geometry;
pub mod ignition;
pub mod noise;
pub mod smoke;
pub mod spray;
pub mod wiebe;

#[cfg(test)]
pub(crate) mod testkit;
#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};

pub use charge::Charge;
pub use emissions::{Emissions, emissions};
pub use geometry::EngineGeometry;
pub use noise::{AnalyserLag, NoiseModel};
pub use smoke::{exhaust_volume_flow_std, pm_mass_flow, soot_concentration};

/// The combustion and spray variables of one cycle (thesis Table 5.1, column names of
/// data-format.md). Angles in deg CA aTDC, durations in deg CA.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Combustion {
    /// Ignition delay [us] (Hardenberg-Hase, [`ignition`]).
    pub tau_id: f64,
    /// Start of combustion phi_SOC = u_soi + 6 n tau_id [deg CA aTDC].
    pub phi_soc: f64,
    /// Location of 1 % fuel mass burnt ("start of combustion" in Table 5.1) [deg CA aTDC].
    pub phi_b01: f64,
    pub phi_b05: f64,
    pub phi_b10: f64,
    /// Combustion centre [deg CA aTDC].
    pub phi_b50: f64,
    pub phi_b90: f64,
    /// Location of 95 % fuel mass burnt ("end of combustion") [deg CA aTDC].
    pub phi_b95: f64,
    /// phi_B50 - phi_B10 [deg CA].
    pub dphi_b10_b50: f64,
    /// phi_B90 - phi_B50 [deg CA].
    pub dphi_b50_b90: f64,
    /// Combustion duration phi_B95 - phi_B01 (Table 5.1) [deg CA].
    pub dphi_co: f64,
    /// Peak cylinder pressure [Pa].
    pub p_max: f64,
    /// Location of the peak pressure [deg CA aTDC].
    pub phi_pmax: f64,
    /// Maximum (gross) heat release rate [J/deg CA].
    pub q_max: f64,
    /// Location of the maximum heat release rate [deg CA aTDC].
    pub phi_qmax: f64,
    /// Liquid length of the spray (Siebers 1999) [m].
    pub l_liq: f64,
    /// Lift-off length of the flame (Siebers-Higgins 2001) [m].
    pub l_lo: f64,
    /// Air/fuel ratio of initial combustion: the relative air/fuel ratio of the spray at the
    /// lift-off length, 1/phi_H ([`spray::lambda_at_lift_off`]) [-].
    pub lambda_co: f64,
    /// Injection duration from the nozzle flow (Table 5.1's `t_inj`) [us].
    pub t_inj: f64,
    /// Duration parameter of the main (diffusion) Wiebe, Delta phi_c ([`wiebe::burn_duration`]) [deg CA].
    pub dphi_c: f64,
    /// Premixed fraction of the double Wiebe [-].
    pub premixed_fraction: f64,
    /// Oxygen-based excess-air ratio of the charge, lambda_O2 = m_O2 / (m_f sigma_0 Y_O2,air) [-].
    pub lambda_o2: f64,
    /// O2 mole fraction of the charge [%].
    pub x_o2_mole_pct: f64,
    /// Air, O2, CO2 mass fractions of the charge [-] (Table 5.1 `x_air`, `x_o2`, `x_co2`).
    pub x_air: f64,
    pub x_o2: f64,
    pub x_co2: f64,
    /// Air, O2, CO2 and burnt-gas masses of the charge [kg per cylinder and cycle].
    pub m_air: f64,
    pub m_o2: f64,
    pub m_co2: f64,
    pub m_bg: f64,
    /// Cylinder gas temperature and density at start of injection [K], [kg/m^3].
    pub temp_soi: f64,
    pub rho_soi: f64,
}

impl Combustion {
    /// Names of the data-format.md columns this struct fills (Table 5.1 combustion, spray and
    /// charge-composition variables, and the injection duration), in the order of [`Self::values`].
    pub const COLUMNS: [&'static str; 25] = [
        "tau_id",
        "phi_b01",
        "phi_b05",
        "phi_b10",
        "phi_b50",
        "phi_b90",
        "phi_b95",
        "dphi_b10_b50",
        "dphi_b50_b90",
        "dphi_co",
        "p_max",
        "phi_pmax",
        "q_max",
        "phi_qmax",
        "l_liq",
        "l_lo",
        "lambda_co",
        "t_inj",
        "x_air",
        "x_o2",
        "x_co2",
        "m_air",
        "m_o2",
        "m_co2",
        "m_bg",
    ];

    /// The values of [`Self::COLUMNS`], in the units of data-format.md.
    pub fn values(&self) -> [f64; 25] {
        [
            self.tau_id,
            self.phi_b01,
            self.phi_b05,
            self.phi_b10,
            self.phi_b50,
            self.phi_b90,
            self.phi_b95,
            self.dphi_b10_b50,
            self.dphi_b50_b90,
            self.dphi_co,
            self.p_max,
            self.phi_pmax,
            self.q_max,
            self.phi_qmax,
            self.l_liq,
            self.l_lo,
            self.lambda_co,
            self.t_inj,
            self.x_air,
            self.x_o2,
            self.x_co2,
            self.m_air,
            self.m_o2,
            self.m_co2,
            self.m_bg,
        ]
    }
}

/// What [`combustion`] and the ground-truth emissions share, for a bounded charge.
struct Core {
    comp: charge::Composition,
    temp_soi: f64,
    p_soi: f64,
    rho_soi: f64,
    tau_deg: f64,
    phi_soc: f64,
    dphi_c: f64,
    beta: f64,
    burn: wiebe::DoubleWiebe,
    phi_b50: f64,
}

fn core(charge: &Charge, geo: &EngineGeometry) -> Core {
    let comp = charge.composition(geo);
    let soi = charge.u_soi;
    let (temp_soi, p_soi) = cylinder::compressed_state(geo, charge.temp_ivc, charge.p_ivc, soi);
    let rho_soi = charge.m_e / geo.volume(soi);

    let tau_deg = ignition::hardenberg_hase_deg(
        geo.mean_piston_speed(charge.n_e),
        temp_soi,
        p_soi,
        geo.cetane_number,
    );
    let phi_soc = soi + tau_deg;

    let dphi_c = wiebe::burn_duration(geo, charge, comp.x_o2_mole_pct, comp.lambda_o2);
    let beta = wiebe::premixed_fraction(tau_deg);
    let burn = wiebe::DoubleWiebe::new(phi_soc, dphi_c, beta);
    Core {
        comp,
        temp_soi,
        p_soi,
        rho_soi,
        tau_deg,
        phi_soc,
        dphi_c,
        beta,
        burn,
        phi_b50: burn.angle_at(0.5),
    }
}

/// The combustion centre phi_B50 [deg CA aTDC] of [`combustion`] alone (the same bits, without
/// the pressure trace, the other burn points and the sprays: a tenth of the cost).
pub fn phi_b50(charge: &Charge, geo: &EngineGeometry) -> f64 {
    core(&charge.bounded(), geo).phi_b50
}

/// [`emissions()`] of [`combustion`] for the charge and lambda, computing only what the
/// emissions read (the same bits, a fraction of the cost).
pub fn ground_truth(charge: &Charge, geo: &EngineGeometry, lambda: f64) -> Emissions {
    let bounded = charge.bounded();
    let c = core(&bounded, geo);
    let spray = spray::Spray::lift_off_at(
        geo,
        c.temp_soi,
        c.rho_soi,
        bounded.p_f - c.p_soi,
        c.comp.y_o2(),
    );
    emissions::emissions_of(
        charge,
        c.comp.x_o2_mole_pct,
        c.phi_b50,
        c.comp.lambda_o2,
        c.dphi_c,
        spray.1,
        lambda,
    )
}

/// The combustion of one cycle for the charge at intake valve closing (inputs first limited by
/// [`Charge::bounded`]):
/// - ignition delay by Hardenberg-Hase (mvem-anchors 6.1), evaluated at the polytropically
///   compressed state at SOI rather than at TDC, so that injection after TDC (expansion already
///   started) lengthens the delay; at u_soi = 0 it is 6.1's TDC state. phi_SOC = u_soi + 6 n tau_id;
/// - double Wiebe burn law with the ground-truth duration (6.2, [`wiebe::burn_duration`]) and
///   the burn points phi_Bxx by inverting it ([`wiebe::DoubleWiebe::angle_at`]);
/// - peak pressure and heat release rate from a single-zone trace ([`cylinder::PressureTrace`]);
/// - liquid length, lift-off length and lambda_co at the cylinder state at SOI (6.3, [`spray`]).
///
/// Cost: about 10 us per call on one core (bench `combustion`). No peak-pressure limit is
/// applied: extreme corners (very early SOI at high boost and fuel) exceed 250 bar, and it is the
/// ECU's or the test plan's job not to go there.
///
/// Thesis eqs. (6.5)-(6.10) model phi_B50 and phi_B90 as u_soi plus a duration; here the
/// durations come from the physics-flavoured recipe of mvem-anchors 6.2 instead, so that the
/// correction-factor models of the thesis have a non-trivial truth to learn.
pub fn combustion(charge: &Charge, geo: &EngineGeometry) -> Combustion {
    let charge = &charge.bounded();
    let c = core(charge, geo);
    let (comp, temp_soi, p_soi, rho_soi) = (c.comp, c.temp_soi, c.p_soi, c.rho_soi);
    let (tau_deg, phi_soc, dphi_c, beta, burn, b50) =
        (c.tau_deg, c.phi_soc, c.dphi_c, c.beta, c.burn, c.phi_b50);
    let tau_s = tau_deg / (6.0 * charge.n_e);
    let [b01, b05, b10, b90, b95] = [0.01, 0.05, 0.10, 0.90, 0.95].map(|x| burn.angle_at(x));

    let q_total = charge.m_f_cyc * geo.lower_heating_value;
    let trace =
        cylinder::PressureTrace::run_with_points(geo, charge.p_ivc, &burn, q_total, b50, b95);

    let p_rail = charge.p_f;
    let spray = spray::Spray::at(geo, temp_soi, rho_soi, p_rail - p_soi, comp.y_o2());

    Combustion {
        tau_id: tau_s * 1e6,
        phi_soc,
        phi_b01: b01,
        phi_b05: b05,
        phi_b10: b10,
        phi_b50: b50,
        phi_b90: b90,
        phi_b95: b95,
        dphi_b10_b50: b50 - b10,
        dphi_b50_b90: b90 - b50,
        dphi_co: b95 - b01,
        p_max: trace.p_max,
        phi_pmax: trace.phi_pmax,
        q_max: trace.q_max,
        phi_qmax: trace.phi_qmax,
        l_liq: spray.liquid_length,
        l_lo: spray.lift_off_length,
        lambda_co: spray.lambda_lift_off,
        t_inj: spray::injection_duration(geo, charge.m_f_cyc, p_rail - p_soi) * 1e6,
        dphi_c,
        premixed_fraction: beta,
        lambda_o2: comp.lambda_o2,
        x_o2_mole_pct: comp.x_o2_mole_pct,
        x_air: comp.x_air,
        x_o2: comp.x_o2,
        x_co2: comp.x_co2,
        m_air: comp.x_air * charge.m_e,
        m_o2: comp.x_o2 * charge.m_e,
        m_co2: comp.x_co2 * charge.m_e,
        m_bg: charge.x_bg * charge.m_e,
        temp_soi,
        rho_soi,
    }
}
