use super::*;
use crate::combustion::NoiseModel;
use crate::emission_model::{CorrectionFormula, RawEmissionModelSpec};
use crate::meta::{DatasetKind, EngineMeta};
use crate::method::{DatasetInput, Method};
use crate::mvem::EngineParams;
use crate::optimize::emissions::EmissionModelChoice;
use crate::optimize::run::optimize;
use crate::optimize::{OptimizeParams, SolverOptions};
use crate::progress::{CancelFlag, Ctx, Silent};
use crate::qss::Qss;
use crate::table::Table;

fn silent() -> Ctx<'static> {
    Ctx::new(&Silent, CancelFlag::new())
}

/// The light-duty static set's qss run, the set and its derived table (row by row).
pub(crate) fn qss() -> (crate::qss::QssResult, Table, Table) {
    let p = EngineParams::light_duty();
    let table = crate::testbench::static_set(&p, &NoiseModel::default(), 7, &silent()).unwrap();
    let input = DatasetInput {
        id: "s".into(),
        name: "s".into(),
        kind: DatasetKind::Static,
        meta: Some(EngineMeta::light_duty()),
        table: std::sync::Arc::new(table.clone()),
    };
    let out = Qss::run(&crate::qss::QssParams::default(), &[input], 0, &silent()).unwrap();
    (out.result, table, out.datasets[0].table.clone())
}

fn range(t: &Table, c: &str) -> [f64; 2] {
    let v = t.column(c).unwrap();
    [
        v.iter().copied().fold(f64::INFINITY, f64::min),
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    ]
}

/// A model on the bench's base maps whose formulas carry the training ranges of their inputs
/// in the static set (as an sr job records them): NOx ~ gamma_x_bg^-0.5, PM ~ gamma_lambda^-2.
/// Also the set and its derived table.
pub(crate) fn ranged_model() -> (RawEmissionModelSpec, Table, Table) {
    let (qss, set, derived) = qss();
    let f = |input: &str, k: f64| CorrectionFormula {
        formula: format!("{input} ^ k1"),
        inputs: vec![input.into()],
        parameters: [("k1".to_string(), k)].into(),
        validity_box: [(input.to_string(), range(&derived, input))].into(),
        quality: None,
    };
    let spec = RawEmissionModelSpec::from_qss(
        &qss,
        Some(f("gamma_x_bg", -0.5)),
        Some(f("gamma_lambda", -2.0)),
    )
    .unwrap();
    (spec, set, derived)
}

#[test]
fn the_penalty_is_small_on_the_training_rows_and_the_hand_computed_distance_outside() {
    let (spec, set, derived) = ranged_model();
    let model = RawEmissionModel::new(spec).unwrap();
    let columns = model.required_columns();
    let mut values: Vec<Vec<f64>> = columns
        .iter()
        .map(|c| set.column(c).unwrap().to_vec())
        .collect();
    let penalty = ValidityPenalty::new(model, EngineMeta::light_duty(), 0.0);
    let before = penalty.squared_distances(&values).unwrap();
    // The training rows are inside the ranges; the penalty's box is each range backed off by
    // MARGIN of its width, so only rows within that of a bound add, at most MARGIN^2 per input.
    let bound = 2.0 * MARGIN * MARGIN + 1e-12;
    assert!(before.iter().all(|&d| d <= bound), "{before:?}");
    assert!(before.iter().any(|&d| d > 0.0), "some rows lie at a bound");
    // lambda x factor at row 0: gamma_lambda = factor g (its base map is unchanged), outside
    // the backed-off box by (factor g - (hi - MARGIN (hi - lo))) / (hi - lo); gamma_x_bg's
    // term is unchanged.
    let [lo, hi] = range(&derived, "gamma_lambda");
    let g = derived.column("gamma_lambda").unwrap()[0];
    let l = columns.iter().position(|c| c == "lambda").unwrap();
    let factor = 1.5 * hi / g;
    values[l][0] *= factor;
    let expected = ((factor * g - (hi - MARGIN * (hi - lo))) / (hi - lo)).powi(2);
    let d2 = penalty.squared_distances(&values).unwrap();
    let lambda_term_before = {
        let x = g;
        let inner = [lo + MARGIN * (hi - lo), hi - MARGIN * (hi - lo)];
        ((inner[0] - x).max(x - inner[1]).max(0.0) / (hi - lo)).powi(2)
    };
    let got = d2[0] - (before[0] - lambda_term_before);
    assert!(
        (got - expected).abs() < 1e-9 * expected,
        "{got} vs {expected}"
    );
    assert_eq!(d2[1..], before[1..]);
    // P = rho int d^2 dt over t = 0, 1, 2 s (trapezoid), rho = RELATIVE_WEIGHT J_ref / T.
    let three: Vec<Vec<f64>> = values.iter().map(|c| c[..3].to_vec()).collect();
    let mut p = penalty;
    p.scale_to(2.0, 4.0);
    assert_eq!(p.weight(), RELATIVE_WEIGHT * 0.5);
    let got = p.penalty(&[0.0, 1.0, 2.0], &three);
    let want = p.weight() * (d2[0] / 2.0 + d2[1] + d2[2] / 2.0);
    assert!((got - want).abs() < 1e-9 * got, "{got} vs {want}");
    // Samples before `from` are not penalised: from 1.5 s only the last sample, no interval.
    let later = ValidityPenalty { from: 1.5, ..p };
    assert_eq!(later.penalty(&[0.0, 1.0, 2.0], &three), 0.0);
    // A cost that is not positive leaves the weight.
    let mut q = later;
    q.scale_to(0.0, 1.0);
    assert_eq!(q.weight(), RELATIVE_WEIGHT * 0.5);
}

#[test]
fn row_leaves_carry_the_partial_derivatives_of_each_row() {
    use crate::mvem::ad::Tape;
    Tape::clear();
    let x: Vec<Var> = [1.0, 2.0].iter().map(|&v| Var::input(v)).collect();
    let y: Vec<Var> = [3.0, 5.0].iter().map(|&v| Var::input(v)).collect();
    // f = x^2 y per row: df/dx = 2 x y, df/dy = x^2.
    let out = row_leaves(&[x.clone(), y.clone()], |v| {
        Some(vec![(0..2).map(|i| v[0][i] * v[0][i] * v[1][i]).collect()])
    })
    .unwrap();
    let total = out[0][0] + out[0][1];
    assert_eq!(total.val(), 3.0 + 20.0);
    let g = crate::ad::gradient(total, &[x[0], x[1], y[0], y[1]]);
    for (got, want) in g.iter().zip([6.0, 20.0, 1.0, 4.0]) {
        assert!((got - want).abs() < 1e-6 * want, "{g:?}");
    }
    // A refusal is passed on.
    assert!(row_leaves(&[x], |_| None).is_none());
}

#[test]
fn a_fitted_model_starts_near_its_emissions_and_the_optimum_comes_back_inside() {
    let (spec, _, _) = ranged_model();
    let params = OptimizeParams {
        inputs: Some(vec!["u_vtg".into(), "u_egr".into()]),
        grid: 0.5,
        grids: Some(vec![0.5]),
        max_iterations: 10,
        emission_model: EmissionModelChoice::Fitted(Box::new(spec)),
        ..OptimizeParams::default()
    };
    let r = optimize(
        &params.resolve().unwrap(),
        &SolverOptions::default(),
        &silent(),
    )
    .unwrap();
    let v = r
        .validity
        .as_ref()
        .expect("a fitted model reports its validity");
    // The reference leaves gamma_x_bg's range during the load step ...
    assert!(v.reference.share_outside > 0.1, "{v:?}");
    assert!(v.reference.penalty > 0.0);
    // ... and its cost is the saturated model's emissions plus a penalty of their order, not
    // an extrapolated formula's: at most (1 + RELATIVE_WEIGHT) times the emissions.
    let emissions = r.reference_cost - v.reference.penalty;
    assert!(
        emissions > 0.0 && r.reference_cost < (1.0 + RELATIVE_WEIGHT) * emissions,
        "{r:?}"
    );
    // The optimum comes back inside up to the small violations a quadratic penalty leaves
    // (10 iterations on a 0.5 s grid: 3-4 % of the samples, slightly outside): under a quarter
    // of the reference's share outside, and a penalty under 1 % of its cost.
    assert!(
        v.optimized.share_outside < 0.25 * v.reference.share_outside,
        "{v:?}"
    );
    assert!(v.optimized.penalty <= 1e-2 * r.optimized_cost, "{v:?}");
    assert!(r.optimized_cost < r.reference_cost);
    eprintln!(
        "reference cost {:.4} (penalty {:.4}, {:.1} % outside), optimum {:.4} (penalty {:.2e}, {:.1} % outside)",
        r.reference_cost,
        v.reference.penalty,
        100.0 * v.reference.share_outside,
        r.optimized_cost,
        v.optimized.penalty,
        100.0 * v.optimized.share_outside
    );
}
