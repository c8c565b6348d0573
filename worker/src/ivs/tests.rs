//! Refusals of `ivs` params (validate and check_inputs), each with its field path.

use std::collections::BTreeMap;
use std::sync::Arc;

use super::*;
use crate::meta::DatasetKind;
use crate::method::DatasetInfo;
use crate::progress::{CancelFlag, Silent};
use crate::table::Table;

fn refused(p: IvsParams) -> String {
    p.validate().expect_err("should be refused").field
}

fn names(v: &[&str]) -> Option<Vec<String>> {
    Some(v.iter().map(|s| s.to_string()).collect())
}

#[test]
fn defaults_are_valid_and_follow_table_4_1() {
    let p = IvsParams::new("gamma_nox");
    p.validate().unwrap();
    assert_eq!(
        (p.population, p.generations, p.n_desired, p.hidden_neurons),
        (500, 100, 3, 5)
    );
    assert_eq!(
        (p.elite_fraction, p.crossover_fraction, p.train_fraction),
        (0.1, 0.25, 0.7)
    );
    assert_eq!(p.mutation, Mutation::Point);
}

#[test]
fn validate_refuses_each_bad_field_with_its_path() {
    let base = || IvsParams::new("y");
    let cases: Vec<(IvsParams, &str)> = vec![
        (
            IvsParams {
                target: " ".into(),
                ..base()
            },
            "params.target",
        ),
        (
            IvsParams {
                candidates: Some(vec![]),
                ..base()
            },
            "params.candidates",
        ),
        (
            IvsParams {
                candidates: names(&["a", ""]),
                ..base()
            },
            "params.candidates[1]",
        ),
        (
            IvsParams {
                candidates: names(&["a", "a"]),
                ..base()
            },
            "params.candidates[1]",
        ),
        (
            IvsParams {
                candidates: names(&["y"]),
                ..base()
            },
            "params.candidates[0]",
        ),
        (
            IvsParams {
                always_in: names(&["c_m"]),
                candidates: names(&["x", "c_m"]),
                ..base()
            },
            "params.candidates[1]",
        ),
        (
            IvsParams {
                always_in: names(&["y"]),
                ..base()
            },
            "params.always_in[0]",
        ),
        (
            IvsParams {
                split_column: Some("y".into()),
                ..base()
            },
            "params.split_column",
        ),
        (IvsParams { folds: 0, ..base() }, "params.folds"),
        (
            IvsParams {
                folds: 21,
                ..base()
            },
            "params.folds",
        ),
        (
            IvsParams {
                folds: 5,
                split_column: Some("year".into()),
                ..base()
            },
            "params.folds",
        ),
        (
            IvsParams {
                split_column: Some("".into()),
                ..base()
            },
            "params.split_column",
        ),
        (
            IvsParams {
                n_desired: 0,
                ..base()
            },
            "params.n_desired",
        ),
        (
            IvsParams {
                population: 3,
                ..base()
            },
            "params.population",
        ),
        (
            IvsParams {
                generations: 0,
                ..base()
            },
            "params.generations",
        ),
        (
            IvsParams {
                hidden_neurons: 0,
                ..base()
            },
            "params.hidden_neurons",
        ),
        (
            IvsParams {
                restarts: 0,
                ..base()
            },
            "params.restarts",
        ),
        (
            IvsParams {
                train_fraction: 1.0,
                ..base()
            },
            "params.train_fraction",
        ),
        (
            IvsParams {
                train_fraction: f64::NAN,
                ..base()
            },
            "params.train_fraction",
        ),
        (
            IvsParams {
                elite_fraction: 0.95,
                ..base()
            },
            "params.elite_fraction",
        ),
        (
            IvsParams {
                crossover_fraction: -0.1,
                ..base()
            },
            "params.crossover_fraction",
        ),
        (
            IvsParams {
                elite_fraction: 0.5,
                crossover_fraction: 0.6,
                ..base()
            },
            "params.crossover_fraction",
        ),
        (IvsParams { top_k: 0, ..base() }, "params.top_k"),
        (
            IvsParams {
                max_epochs: 0,
                ..base()
            },
            "params.max_epochs",
        ),
        (
            IvsParams {
                max_fail: 0,
                ..base()
            },
            "params.max_fail",
        ),
        (
            IvsParams {
                costs: Some(BTreeMap::from([("x1".to_string(), -1.0)])),
                ..base()
            },
            "params.costs.x1",
        ),
        (
            IvsParams {
                costs: Some(BTreeMap::from([("x2".to_string(), f64::INFINITY)])),
                ..base()
            },
            "params.costs.x2",
        ),
    ];
    for (p, field) in cases {
        assert_eq!(refused(p), field);
    }
}

/// A `table` dataset `d` holding `t`.
fn table_input(t: Table) -> DatasetInput {
    DatasetInput {
        id: "d".into(),
        name: "d".into(),
        kind: DatasetKind::Table,
        meta: None,
        table: Arc::new(t),
    }
}

fn info(id: &str, cols: &[&str]) -> DatasetInfo {
    DatasetInfo {
        id: id.into(),
        kind: DatasetKind::Table,
        columns: cols.iter().map(|s| s.to_string()).collect(),
        meta: None,
    }
}

#[test]
fn check_inputs_names_the_missing_column_and_the_dataset() {
    let d = [
        info("e1", &["c_m", "p_mf", "y", "x1", "x2", "point_id"]),
        info("e2", &["c_m", "p_mf", "y", "x1"]),
    ];
    let err = |p: IvsParams| p.check_inputs(&d).expect_err("should be refused");
    let e = err(IvsParams::new("nox"));
    assert_eq!(
        (e.field.as_str(), e.column.as_deref()),
        ("params.target", Some("nox"))
    );
    assert!(e.message.contains("e1"));
    let e = err(IvsParams {
        candidates: names(&["x1", "x2"]),
        n_desired: 1,
        ..IvsParams::new("y")
    });
    assert_eq!(
        (e.field.as_str(), e.column.as_deref()),
        ("params.candidates[1]", Some("x2"))
    );
    assert!(e.message.contains("e2"));
    let e = err(IvsParams {
        always_in: names(&["n_e"]),
        ..IvsParams::new("y")
    });
    assert_eq!(e.field, "params.always_in[0]");
    let e = err(IvsParams {
        split_column: Some("year".into()),
        ..IvsParams::new("y")
    });
    assert_eq!(e.field, "params.split_column");
    // Only x1 is in both datasets: one candidate, not more than the one desired.
    assert_eq!(
        err(IvsParams {
            n_desired: 1,
            ..IvsParams::new("y")
        })
        .field,
        "params.n_desired"
    );
    let two = [info("e1", &["c_m", "p_mf", "y", "x1", "x2"])];
    let costs = Some(BTreeMap::from([("x3".to_string(), 1.0)]));
    let e = IvsParams {
        n_desired: 1,
        costs,
        ..IvsParams::new("y")
    }
    .check_inputs(&two)
    .unwrap_err();
    assert_eq!(e.field, "params.costs.x3");
    let only = [info("e1", &["c_m", "p_mf", "y", "point_id"])];
    assert_eq!(
        IvsParams::new("y").check_inputs(&only).unwrap_err().field,
        "params.candidates"
    );
    IvsParams {
        n_desired: 1,
        ..IvsParams::new("y")
    }
    .check_inputs(&two)
    .unwrap();
}

#[test]
fn default_candidates_leave_out_bookkeeping_outputs_and_base_map_values() {
    let d = [info(
        "e",
        &[
            "point_id",
            "base_map",
            "c_m",
            "p_mf",
            "u0_p_2",
            "gamma_p_2",
            "gamma_x_o2",
            "mu_nox",
            "gamma_nox",
            "gamma_pm",
        ],
    )];
    let cols: Vec<(&str, &[String])> = d
        .iter()
        .map(|d| (d.id.as_str(), d.columns.as_slice()))
        .collect();
    let r = IvsParams {
        n_desired: 1,
        ..IvsParams::new("gamma_nox")
    }
    .resolve(&cols)
    .unwrap();
    assert_eq!(r.always_in, ["c_m", "p_mf"]);
    assert_eq!(r.candidates, ["gamma_p_2", "gamma_x_o2"]);
    // A combustion-model target leaves out its own unscaled duration, not the other one.
    let d = [info(
        "e",
        &[
            "c_m",
            "p_mf",
            "dphi_soi_b50",
            "dphi_soi_b90",
            "gamma_dphi_soi_b50",
            "gamma_m_e",
        ],
    )];
    let cols: Vec<(&str, &[String])> = d
        .iter()
        .map(|d| (d.id.as_str(), d.columns.as_slice()))
        .collect();
    let r = IvsParams {
        n_desired: 1,
        ..IvsParams::new("gamma_dphi_soi_b50")
    }
    .resolve(&cols)
    .unwrap();
    assert_eq!(r.candidates, ["dphi_soi_b90", "gamma_m_e"]);
}

#[test]
fn too_few_rows_for_a_split_are_refused_at_run_time() {
    let column = |name: &str, v: &[f64]| (name.to_string(), v.to_vec());
    let t = Table::from_columns(vec![
        column("y", &[1.0, 2.0, 3.0]),
        column("x1", &[1.0, 0.0, 1.0]),
        column("x2", &[0.0, 5.0, 1.0]),
        column("s", &[1.0, 1.0, 0.0]),
    ]);
    let input = table_input(t);
    let ctx = Ctx::new(&Silent, CancelFlag::new());
    let error = |p: &IvsParams, input: &DatasetInput| match Ivs::run(
        p,
        std::slice::from_ref(input),
        1,
        &ctx,
    ) {
        Err(JobError::Invalid(e)) => e,
        other => panic!("{:?}", other.map(|_| ())),
    };
    let field = |p: &IvsParams, input: &DatasetInput| error(p, input).field;
    let p = IvsParams {
        n_desired: 1,
        candidates: names(&["x1", "x2"]),
        ..IvsParams::new("y")
    };
    // The split column leaves one training row.
    assert_eq!(
        field(
            &IvsParams {
                split_column: Some("s".into()),
                ..p.clone()
            },
            &input
        ),
        "params.split_column"
    );
    assert_eq!(
        field(
            &IvsParams {
                candidates: names(&["x1", "x9"]),
                ..p.clone()
            },
            &input
        ),
        "params.candidates[1]"
    );
    // A random split of two rows cannot have two training rows and a validation row.
    let two = DatasetInput {
        table: Arc::new(input.table.filter_rows(&[true, true, false])),
        ..input.clone()
    };
    assert_eq!(field(&p, &two), "datasets");
    // Three rows in five folds leave folds without a validation row; the error names the fold.
    let five = IvsParams {
        folds: 5,
        ..p.clone()
    };
    let err = error(&five, &input);
    assert_eq!(err.field, "params.folds");
    assert!(err.message.contains("fold 4 of 5"), "{}", err.message);
}

#[test]
fn k_folds_validate_every_row_exactly_once_in_folds_of_equal_size() {
    let rows = 23;
    let t = Table::from_columns(vec![("y".to_string(), (0..rows).map(f64::from).collect())]);
    let input = table_input(t);
    let p = IvsParams {
        folds: 5,
        ..IvsParams::new("y")
    };
    let folds = validation_rows(&p, 7, 0, &input).unwrap();
    assert_eq!(folds.len(), 5);
    let mut sizes: Vec<usize> = folds
        .iter()
        .map(|f| f.iter().filter(|v| **v).count())
        .collect();
    sizes.sort();
    assert_eq!(sizes, [4, 4, 5, 5, 5]);
    for row in 0..rows as usize {
        assert_eq!(folds.iter().filter(|f| f[row]).count(), 1, "row {row}");
    }
    // Seeded: the same seed deals the same folds, another seed others.
    assert_eq!(validation_rows(&p, 7, 0, &input).unwrap(), folds);
    assert_ne!(validation_rows(&p, 8, 0, &input).unwrap(), folds);
    // One fold is the thesis's split by train_fraction: 0.7 of 23 rows train.
    let one = validation_rows(&IvsParams::new("y"), 7, 0, &input).unwrap();
    assert_eq!(one.len(), 1);
    assert_eq!(one[0].iter().filter(|v| !**v).count(), 16);
}

/// Cancels its flag on the first progress report (as a cancel request arriving mid-run would).
struct CancelOnReport(CancelFlag);
impl crate::progress::Observer for CancelOnReport {
    fn observe(&self, _: &crate::progress::Progress) {
        self.0.cancel();
    }
}

#[test]
fn a_cancel_during_the_search_stops_it_before_the_next_generation() {
    let t = Table::from_columns(
        (0..6)
            .map(|c| {
                (
                    format!("x{c}"),
                    (0..60).map(|k| ((k * (c + 3)) % 17) as f64).collect(),
                )
            })
            .collect(),
    );
    let input = table_input(t);
    let flag = CancelFlag::new();
    let observer = CancelOnReport(flag.clone());
    let p = IvsParams {
        n_desired: 2,
        population: 10,
        generations: 1000,
        ..IvsParams::new("x0")
    };
    let err = Ivs::run(&p, &[input], 1, &Ctx::new(&observer, flag)).unwrap_err();
    assert_eq!(err, JobError::Cancelled);
}

#[test]
fn the_emission_outputs_and_their_scaled_forms_are_no_default_candidates() {
    let outputs = [
        "nox",
        "pm",
        "mu_nox",
        "mu_nox0",
        "gamma_nox",
        "mu_pm",
        "mu_pm0",
        "gamma_pm",
    ];
    assert!(outputs.iter().all(|c| is_emission_output(c)));
    assert!(
        !["phi_b50", "gamma_phi_b50", "m_f", "x_bg"]
            .iter()
            .any(|c| is_emission_output(c))
    );
}
