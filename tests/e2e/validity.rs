//! Validity ranges: a model records where it was fitted (the base-map region of its qss job,
//! each formula input's training range) and its quality figures, shows them over REST and
//! gRPC, and predictions and `vsensor` flag the samples outside with their share.

use serde_json::{Value, json};

use crate::kinds::{bench_static, run_id};
use crate::util::*;

/// CSV of `columns` with one row per entry of `rows` (values by column name).
fn csv_of(columns: &[&str], rows: &[Vec<f64>]) -> Vec<u8> {
    let mut s = columns.join(",");
    s.push('\n');
    for r in rows {
        let cells: Vec<String> = r.iter().map(|v| v.to_string()).collect();
        s.push_str(&cells.join(","));
        s.push('\n');
    }
    s.into_bytes()
}

fn min_max(values: impl Iterator<Item = f64>) -> [f64; 2] {
    values.fold([f64::INFINITY, f64::NEG_INFINITY], |[lo, hi], v| {
        [lo.min(v), hi.max(v)]
    })
}

#[tokio::test]
async fn a_model_shows_its_validity_and_quality_and_predictions_and_vsensor_flag_samples_outside() {
    let dir = TempDir::new("validity");
    let p = Proc::serve(&dir.db(), &[]);
    let ds = bench_static(&p).await;
    let (qss, q) = run_id(&p, json!({"kind": "qss", "datasets": [ds["id"]]})).await;
    let derived = &q["produced_datasets"][0]["id"];
    let (sr, s) = run_id(
        &p,
        json!({"kind": "sr", "datasets": [derived], "seed": 1,
               "params": {"target": "gamma_nox", "inputs": ["gamma_p_2", "gamma_u_soi"],
                          "formula": "k1 * gamma_u_soi", "test_fraction": 0.2}}),
    )
    .await;
    let (st, m) = post_json(
        &p,
        "/api/v1/models",
        &json!({"name": "ld", "qss_job": qss, "nox": {"sr_job": sr}}),
    )
    .await;
    assert_eq!(st, 201, "{m}");
    let mid = m["id"].as_str().unwrap().to_string();

    // The model JSON: the base-map region of the qss job's points ...
    let (_, got) = get_json(&p, &format!("/api/v1/models/{mid}")).await;
    let v = &got["validity"];
    let points = q["points"].as_array().unwrap();
    let region = &v["region"];
    assert_eq!(region["points"], points.len(), "{v}");
    let c_m = min_max(points.iter().map(|p| p[0].as_f64().unwrap()));
    let p_mf = min_max(points.iter().map(|p| p[1].as_f64().unwrap()));
    assert_eq!(region["c_m"], json!(c_m), "{v}");
    assert_eq!(region["p_mf"], json!(p_mf), "{v}");
    let boundary = region["boundary"].as_array().unwrap();
    assert!(boundary.len() >= 3 && boundary.len() <= points.len(), "{v}");
    assert!(
        boundary.iter().all(|b| points.contains(b)),
        "hull vertices are base-map points"
    );
    // ... the formula input's training range and the quality figures, as the sr job has them.
    let fit = &s["datasets"][0];
    let nox = &v["outputs"]["nox"];
    assert_eq!(
        nox["inputs"],
        json!({"gamma_u_soi": fit["validity_box"]["gamma_u_soi"]}),
        "{v}"
    );
    let quality = &nox["quality"];
    assert_eq!(quality["target"], "gamma_nox");
    assert_eq!(quality["dataset_id"], *derived);
    assert_eq!(
        quality["engine"], "light-duty 3.0 l V6 (VTG, EGR)",
        "{quality}"
    );
    assert_eq!(quality["train"], fit["train"]);
    assert_eq!(quality["test"], fit["test"]);
    assert!(quality["test"]["rows"].as_u64().unwrap() > 0, "{quality}");
    // The list shows it too.
    let (_, list) = get_json(&p, "/api/v1/models").await;
    assert_eq!(list["models"][0]["validity"], *v);

    // Predictions: a base-map row (inside), the same with u_soi past its range, the same at
    // twenty times the fuel (outside the base-map region).
    let [_, soi_hi] = [0, 1].map(|k| nox["inputs"]["gamma_u_soi"][k].as_f64().unwrap());
    // B1 of qss_static_csv: 1000 rpm, 0.5 g/s, u_soi -2 deg (a corner of the base map).
    let (n_e, m_f, u_soi): (f64, f64, f64) = (1000.0, 0.5e-3, -2.0);
    // gamma_u_soi = (u_soi + 20) / (u_soi_0 + 20) with u_soi_0 = u_soi at a base-map row: at
    // u_soi + 20 = 2 |hi| |u_soi + 20| + 30 it is beyond 2 |hi| >= hi.
    let far_soi = 2.0 * soi_hi.abs() * (u_soi + 20.0).abs() + 10.0;
    let rows = vec![
        vec![n_e, m_f, u_soi],
        vec![n_e, m_f, far_soi],
        vec![n_e, 20.0 * m_f, u_soi],
    ];
    let (st, probe) = upload(
        &p,
        "name=probe&kind=static&engine=light_duty",
        &csv_of(&["n_e", "m_f", "u_soi"], &rows),
    )
    .await;
    assert_eq!(st, 201, "{probe}");
    let (st, pred) = post_json(
        &p,
        &format!("/api/v1/models/{mid}/predict"),
        &json!({"dataset": probe["id"]}),
    )
    .await;
    assert_eq!(st, 200, "{pred}");
    let flags = &pred["nox"]["validity"];
    assert_eq!(flags["rows_by_reason"]["region"], json!([2]), "{flags}");
    let soi_rows = flags["rows_by_reason"]["gamma_u_soi"].as_array().unwrap();
    assert!(
        soi_rows.contains(&json!(1)) && !soi_rows.contains(&json!(0)),
        "{flags}"
    );
    assert_eq!(flags["outside"], json!([false, true, true]), "{flags}");
    assert_eq!(flags["rows_outside"], 2);
    assert!((flags["share_outside"].as_f64().unwrap() - 2.0 / 3.0).abs() < 1e-12);

    // gRPC: the same validity and the share per output.
    use calib_proto as pb;
    let mut c = grpc_client(&p).await;
    let gm = c
        .get_model(pb::ModelRef { id: mid.clone() })
        .await
        .unwrap()
        .into_inner();
    let gv: Value = serde_json::from_str(&gm.validity_json).unwrap();
    assert_eq!(gv, *v);
    let gp = c
        .predict(pb::PredictRequest {
            model: mid.clone(),
            dataset: probe["id"].as_str().unwrap().into(),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert!(
        (gp.share_outside["nox"] - 2.0 / 3.0).abs() < 1e-12,
        "{gp:?}"
    );
    let gpred: Value = serde_json::from_str(&gp.prediction_json).unwrap();
    assert_eq!(gpred["nox"]["validity"], *flags);

    // vsensor on a transient whose injection is far past the range at every sample: all
    // samples flagged, by gamma_u_soi; the same flags as a prediction on the dataset.
    let columns = [
        "t", "n_e", "m_f", "m_ia", "p_2", "p_3", "temp_2", "temp_3", "lambda", "u_soi",
    ];
    let rows: Vec<Vec<f64>> = (0..50)
        .map(|i| {
            vec![
                f64::from(i) * 0.01,
                n_e,
                m_f,
                0.05,
                1.5e5,
                1.8e5,
                320.0,
                800.0,
                1.5,
                far_soi,
            ]
        })
        .collect();
    let (st, tr) = upload(
        &p,
        "name=step&kind=transient&engine=light_duty",
        &csv_of(&columns, &rows),
    )
    .await;
    assert_eq!(st, 201, "{tr}");
    let (_, r) = run_id(
        &p,
        json!({"kind": "vsensor", "datasets": [tr["id"]],
               "params": {"model": mid, "engine": "light_duty", "output_rate_hz": 100}}),
    )
    .await;
    let sv = &r["validity"][0];
    assert_eq!(sv["name"], "nox", "{sv}");
    assert_eq!(sv["rows_outside"], 50, "{sv}");
    assert_eq!(sv["share_outside"], 1.0);
    assert_eq!(sv["rows_outside_by"]["gamma_u_soi"], 50, "{sv}");
    assert_eq!(
        sv["outside"].as_array().unwrap().len(),
        r["t"].as_array().unwrap().len()
    );
    let (_, tp) = post_json(
        &p,
        &format!("/api/v1/models/{mid}/predict"),
        &json!({"dataset": tr["id"]}),
    )
    .await;
    assert_eq!(
        tp["nox"]["validity"]["rows_by_reason"]["region"]
            .as_array()
            .unwrap()
            .len(),
        sv["rows_outside_by"]["region"].as_u64().unwrap() as usize
    );
}
