//! The chapter-5 pipeline on the virtual test bench (the proofs of qss, ivs and sr on bench
//! data): testbench static sets of both engines -> qss -> ivs on the correction factors of both
//! engines at once (5.10) -> sr with the chosen inputs (5.5), all through `job::run`.
//!
//! What the ground truth (`combustion/emissions.rs`) lets us expect. NOx depends on the charge
//! O2 mole fraction X_O2, the combustion centre phi_B50, the IVC temperature, the rail pressure
//! and (as a square root) the global lambda. FSN depends on lambda_O2, the rail pressure p_f,
//! the main burn duration and the lift-off equivalence ratio 1/lambda_co. Within one operating
//! point (same c_m, p_mf, so the same fuel per cycle) several Table 5.1 columns carry exactly
//! the same information as a true input, and their correction factors gamma = u/u_0 are then
//! functions of each other:
//! - charge composition: x_air = 1 - x_bg, x_o2 = 0.2315 x_air, x_co2 proportional to x_bg and
//!   the O2 mole fraction X_O2 are all functions of the burnt-gas fraction x_bg
//!   (`Charge::composition`), so gamma_x_o2 = gamma_x_air and gamma_x_co2 = gamma_x_bg;
//! - combustion position: phi_b01..phi_b95 are phi_B50 shifted by the (slowly varying) burn
//!   durations, so any of them stands for phi_B50;
//! - oxygen: lambda_O2 = m_o2 / (m_f sigma_0 Y_O2) with m_o2 = 0.2315 m_air (the burnt gas
//!   carries no O2 in `Charge::composition`), so at fixed fuel gamma_m_o2 = gamma_m_air =
//!   gamma_lambda_O2; the global lambda and the intake air flow m_ia (the same fresh air,
//!   counted at the intake) nearly so;
//! - rail pressure: t_inj = m_f / (C sqrt(p_f - p_soi)) (`spray::injection_duration`), so at
//!   fixed fuel gamma_t_inj ~ gamma_p_f^(-1/2): the injection duration is the rail pressure.

mod support {
    pub mod chapter5;
}

use std::sync::OnceLock;

use calib_worker::ivs::{IvsParams, IvsResult};
use calib_worker::method::DatasetInput;
use calib_worker::sr::SrParams;
use support::chapter5;

/// Charge-composition equivalents of X_O2 / EGR (functions of x_bg).
const COMPOSITION: &[&str] = &["gamma_x_o2", "gamma_x_bg", "gamma_x_air", "gamma_x_co2"];
/// Combustion-position equivalents of phi_B50.
const POSITION: &[&str] = &[
    "gamma_phi_b01",
    "gamma_phi_b05",
    "gamma_phi_b10",
    "gamma_phi_b50",
    "gamma_phi_b90",
    "gamma_phi_b95",
];
/// Combustion characteristics that follow the phasing at a fixed operating point: the peak
/// pressure and its location rise and move as phi_B50 advances (the thesis's "combustion
/// characteristic such as the start, the center, or the end of combustion"). At the thesis's
/// budget (500 x 100) the best triple for NOx is (dphi_b10_b50, p_max, m_co2).
const PHASING: &[&str] = &[
    "gamma_phi_b01",
    "gamma_phi_b05",
    "gamma_phi_b10",
    "gamma_phi_b50",
    "gamma_phi_b90",
    "gamma_phi_b95",
    "gamma_p_max",
    "gamma_phi_pmax",
    "gamma_phi_qmax",
];
/// Oxygen-amount equivalents of lambda_O2 at fixed fuel.
const OXYGEN: &[&str] = &["gamma_m_o2", "gamma_m_air", "gamma_lambda", "gamma_m_ia"];
/// Burn durations (Table 5.1's Delta phi between burn points).
const DURATION: &[&str] = &["gamma_dphi_b10_b50", "gamma_dphi_b50_b90", "gamma_dphi_co"];
/// Rail-pressure equivalents at fixed fuel.
const RAIL: &[&str] = &["gamma_p_f", "gamma_t_inj"];

fn derived() -> &'static [DatasetInput] {
    static SETS: OnceLock<Vec<DatasetInput>> = OnceLock::new();
    SETS.get_or_init(|| chapter5::derived_sets(1))
}

/// A budget far below the thesis's 500 x 100 (about 1,200 networks per target).
fn small_ivs(target: &str) -> IvsParams {
    IvsParams {
        population: 100,
        generations: 20,
        restarts: 2,
        ..IvsParams::new(target)
    }
}

fn ivs_of(target: &'static str) -> &'static IvsResult {
    static NOX: OnceLock<IvsResult> = OnceLock::new();
    static PM: OnceLock<IvsResult> = OnceLock::new();
    let cell = if target == "gamma_nox" { &NOX } else { &PM };
    cell.get_or_init(|| chapter5::ivs(target, derived(), small_ivs(target), 1))
}

fn one_of(subset: &[String], group: &[&str]) -> usize {
    subset
        .iter()
        .filter(|c| group.contains(&c.as_str()))
        .count()
}

#[test]
fn the_derived_tables_hold_the_table_5_1_correction_factors_of_both_engines() {
    let sets = derived();
    assert_eq!(sets.len(), 2);
    let candidates = chapter5::gamma_candidates(sets);
    for group in [COMPOSITION, POSITION, OXYGEN, RAIL] {
        for c in group {
            assert!(candidates.iter().any(|n| n == c), "{c} missing");
        }
    }
    assert!(candidates.len() >= 35, "{}", candidates.len());
}

/// NOx: the best pair names one charge-composition variable and one combustion position (the
/// thesis's Table 5.2 pairs phi_B50 with x_bg or x_air), and it explains both engines.
#[test]
fn nox_front_names_the_charge_oxygen_and_the_combustion_position() {
    let r = ivs_of("gamma_nox");
    let pair = chapter5::best_of_size(r, 2);
    assert_eq!(one_of(&pair, COMPOSITION), 1, "{pair:?}");
    assert_eq!(one_of(&pair, POSITION), 1, "{pair:?}");
    let best = &r.of_size(2).expect("evaluated")[0];
    for d in &best.datasets {
        assert!(d.score.r2 > 0.85, "{}: R2 {}", d.dataset, d.score.r2);
    }
    // The pair is far better than the operating point alone.
    assert!(best.fitness < 0.2 * r.of_size(0).expect("evaluated")[0].fitness);
    // Three inputs keep a charge-composition variable (x_*, or the burnt-gas masses m_bg, m_co2
    // = x_bg m_e, x_co2 m_e) and a phasing characteristic (the third refines, as in Table 5.2).
    let triple = chapter5::best_of_size(r, 3);
    let charge = [COMPOSITION, &["gamma_m_bg", "gamma_m_co2"]].concat();
    assert!(
        one_of(&triple, &charge) >= 1 && one_of(&triple, PHASING) >= 1,
        "{triple:?}"
    );
}

/// PM: the best pair names the charge's oxygen amount and a second true FSN input of the ground
/// truth, the rail pressure or the main burn duration. FSN depends on lambda_O2, p_f, the main
/// Wiebe duration Delta phi_c and 1/lambda_co (`combustion::emissions`); Delta phi_c carries the
/// rail pressure (p_f^-0.25) and the oxygen starvation of the low-boost points
/// (`wiebe::burn_duration`), and at fixed fuel the charge mass m_e is fresh air plus burnt gas.
/// Which of p_f (or its equivalent t_inj) and the duration pairs best with the oxygen depends on
/// how far the bench's variations move each: the thesis's Table 5.3 pairs Delta phi_B10-B90 (or
/// phi_B90, phi_B50) with m_air, m_e or lambda, and a pair outside the truth's inputs fails.
#[test]
fn pm_front_names_the_oxygen_and_the_rail_pressure_or_the_burn_duration() {
    let r = ivs_of("gamma_pm");
    let pair = chapter5::best_of_size(r, 2);
    let oxygen = [OXYGEN, &["gamma_m_e"]].concat();
    let second = [DURATION, RAIL].concat();
    assert_eq!(one_of(&pair, &oxygen), 1, "{pair:?}");
    assert_eq!(one_of(&pair, &second), 1, "{pair:?}");
    let best = &r.of_size(2).expect("evaluated")[0];
    for d in &best.datasets {
        assert!(d.score.r2 > 0.9, "{}: R2 {}", d.dataset, d.score.r2);
    }
    assert!(best.fitness < 0.1 * r.of_size(0).expect("evaluated")[0].fitness);
}

/// sr on both engines' derived tables with the operating point and the ivs-chosen pair: one
/// structure, its parameters calibrated per engine (5.5), and on each engine a validation R^2
/// within `margin` of what the front's network of the same pair reaches there (the smaller lean
/// formula of a 300 x 40 search is allowed a little less than the network).
fn sr_on_the_chosen_pair(target: &'static str, margin: f64) {
    let r = ivs_of(target);
    let mut inputs = r.always_in.clone();
    inputs.extend(r.of_size(2).expect("evaluated")[0].inputs.clone());
    let names: Vec<&str> = inputs.iter().map(String::as_str).collect();
    let mut p = SrParams::new(target, &names);
    p.population = 300;
    p.generations = 40;
    let s = chapter5::sr(p, derived(), 1);
    let f = &s.formula;
    assert!(f.variables.iter().all(|v| inputs.contains(v)), "{}", f.text);
    assert!(
        f.variables
            .iter()
            .any(|v| r.of_size(2).expect("evaluated")[0].inputs.contains(v)),
        "{}",
        f.text
    );
    assert_eq!(s.datasets.len(), 2);
    for d in &s.datasets {
        let keys: Vec<&String> = d.parameters.keys().collect();
        assert_eq!(
            keys,
            f.parameters.iter().collect::<Vec<_>>(),
            "one structure"
        );
        let r2 = d.validation.as_ref().expect("validation rows").r2;
        let network = r.of_size(2).expect("evaluated")[0]
            .datasets
            .iter()
            .find(|n| n.dataset == d.dataset_id)
            .expect("the network's score on this dataset")
            .score
            .r2;
        assert!(
            r2 > network - margin,
            "{target} {}: validation R2 {r2} against the network's {network} ({})",
            d.name,
            f.text
        );
    }
    assert!(!f.parameters.is_empty());
    assert_ne!(
        s.datasets[0].parameters, s.datasets[1].parameters,
        "parameters are calibrated per engine"
    );
}

/// Measured: validation R^2 0.93 (light duty) and 0.87 (heavy duty), against 0.95 and 0.93 for
/// the front's network of the pair. The static sets' boost variations down toward ambient at
/// loaded points move lambda and the charge temperature at nearly fixed composition; NOx follows
/// both (the post-flame O2 factor sqrt(o(lambda)) and T_ivc^2 of `combustion::emissions`) and the
/// pair carries neither: its best triple (adding an oxygen amount) reaches 0.95 on both engines.
#[test]
fn sr_for_nox_comes_within_0_06_of_the_network_with_one_structure_and_parameters_per_engine() {
    sr_on_the_chosen_pair("gamma_nox", 0.06);
}

/// Measured: validation R^2 0.91 (light duty) and 0.85 (heavy duty), against 0.98 and 0.96 for
/// the network.
#[test]
fn sr_for_pm_comes_within_0_14_of_the_network_with_one_structure_and_parameters_per_engine() {
    sr_on_the_chosen_pair("gamma_pm", 0.14);
}
