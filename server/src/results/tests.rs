use std::collections::BTreeMap;

use calib_worker::ivs::{DatasetScore, Score};
use calib_worker::simulate::{SimulateResult, Totals};
use calib_worker::sr::run::FitStats;
use calib_worker::vsensor::ErrorFigures;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::*;

/// Serialises `v` with serde_json (non-finite numbers become `null`) and reads it back.
fn round_trip<T: Serialize + DeserializeOwned>(v: &T) -> T {
    let json = serde_json::to_string(v).unwrap();
    let value: Value = serde_json::from_str(&json).unwrap();
    T::deserialize(NanTolerant::new(&value)).unwrap()
}

#[test]
fn plain_serde_json_refuses_what_it_wrote_for_nan() {
    let s = FitStats {
        rows: 3,
        mse: 0.0,
        rmse: 0.0,
        mae: 0.0,
        r2: f64::NAN,
    };
    let json = serde_json::to_string(&s).unwrap();
    assert!(json.contains("\"r2\":null"), "{json}");
    assert!(serde_json::from_str::<FitStats>(&json).is_err());
    let back = round_trip(&s);
    assert!(back.r2.is_nan());
    assert_eq!((back.rows, back.mse), (3, 0.0));
}

#[test]
fn nan_in_a_flattened_struct_reads_back() {
    let s = DatasetScore {
        dataset: "ds_1".into(),
        score: Score {
            validation_mse: 0.5,
            validation_mse_units: f64::INFINITY,
            r2: f64::NAN,
        },
    };
    let back = round_trip(&s);
    assert_eq!(back.dataset, "ds_1");
    assert_eq!(back.score.validation_mse, 0.5);
    assert!(
        back.score.validation_mse_units.is_nan(),
        "inf comes back as NaN"
    );
    assert!(back.score.r2.is_nan());
}

#[test]
fn nan_in_options_vectors_and_maps_reads_back() {
    #[derive(Serialize, Deserialize)]
    struct Mixed {
        absent: Option<f64>,
        present: Option<ErrorFigures>,
        values: Vec<f64>,
        boxes: BTreeMap<String, [f64; 2]>,
        by_name: BTreeMap<String, f64>,
        name: Option<String>,
    }
    let m = Mixed {
        absent: None,
        present: Some(ErrorFigures {
            rmse: 1.0,
            r2: f64::NAN,
            integral_measured: 0.0,
            integral_estimated: 2.0,
            integral_relative_error: f64::NAN,
        }),
        values: vec![1.0, f64::NAN, 3.0],
        boxes: BTreeMap::from([("x".into(), [f64::NEG_INFINITY, 2.0])]),
        by_name: BTreeMap::from([("k1".into(), f64::NAN)]),
        name: None,
    };
    let back = round_trip(&m);
    assert_eq!(back.absent, None);
    assert_eq!(back.name, None);
    let e = back.present.unwrap();
    assert_eq!(e.rmse, 1.0);
    assert!(e.r2.is_nan() && e.integral_relative_error.is_nan());
    assert_eq!(back.values[0], 1.0);
    assert!(back.values[1].is_nan());
    assert!(back.boxes["x"][0].is_nan());
    assert_eq!(back.boxes["x"][1], 2.0);
    assert!(back.by_name["k1"].is_nan());
}

#[test]
fn a_stored_result_with_nan_reads_back_typed_with_its_produced_datasets() {
    let r = SimulateResult {
        engine: "light_duty".into(),
        output_rate: 10.0,
        t: vec![0.0, 0.1],
        series: BTreeMap::from([("n_e".into(), vec![f64::NAN, 1500.0])]),
        totals: Totals {
            m_f: f64::NAN,
            m_nox: 1.0,
            m_pm: 2.0,
            e_mech: 3.0,
        },
    };
    let mut v = serde_json::to_value(&r).unwrap();
    v["produced_datasets"] = serde_json::json!([{"id": "ds_9", "name": "x", "kind": "static"}]);
    let stored = typed_result("simulate", &v.to_string()).unwrap();
    let JobResult::Simulate(back) = stored.result else {
        panic!("not a simulate result")
    };
    assert!(back.totals.m_f.is_nan());
    assert_eq!(back.totals.m_nox, 1.0);
    assert!(back.series["n_e"][0].is_nan());
    assert_eq!(
        stored.produced,
        vec![ProducedDataset {
            id: "ds_9".into(),
            name: "x".into()
        }]
    );
    // Without NaN the typed result is what was stored.
    let mut finite = r.clone();
    finite.totals.m_f = 4.0;
    finite.series.insert("n_e".into(), vec![1.0, 2.0]);
    let stored = typed_result("simulate", &serde_json::to_string(&finite).unwrap()).unwrap();
    assert_eq!(stored.result, JobResult::Simulate(finite));
    assert!(stored.produced.is_empty());
}

#[test]
fn an_unknown_kind_or_a_wrong_shape_is_an_error() {
    assert!(
        typed_result("nope", "{}")
            .unwrap_err()
            .contains("no job kind")
    );
    assert!(
        typed_result("simulate", "{\"engine\": 1}")
            .unwrap_err()
            .contains("simulate")
    );
}
