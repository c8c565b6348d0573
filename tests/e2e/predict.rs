//! Prediction with an sr job's formula on another dataset (`POST /api/v1/jobs/{id}/predict`,
//! gRPC `PredictFormula`): JSON and CSV, rows outside the validity box flagged, refusals with
//! the field.

use std::time::Duration;

use serde_json::{Value, json};

use crate::util::*;

/// Training data: y = 2 pi + p, with columns named as sympy's constants and k1.
fn training_csv() -> Vec<u8> {
    let mut s = String::from("pi,p (bar),k1,y\n");
    for i in 0..40 {
        let pi = 1.0 + 0.05 * i as f64; // 1 .. 2.95
        let p = 10.0 + ((i * 7) % 40) as f64 * 0.25; // 10 .. 19.75
        s.push_str(&format!("{pi},{p},{},{}\n", i % 3, 2.0 * pi + p));
    }
    s.into_bytes()
}

/// New rows: rows 1 and 3 leave the box (pi above, p below), the others are inside.
const NEW: &[u8] = b"point_id,p (bar),pi,other\nA,12,1.5,7\nB,11,3.5,7\nC,19,2.9,7\nD,9,1.2,7\n";

async fn setup(p: &Proc) -> (String, String, Value) {
    let (st, train) = upload(p, "name=train&kind=table", &training_csv()).await;
    assert_eq!(st, 201, "{train}");
    let (st, new) = upload(p, "name=new&kind=table", NEW).await;
    assert_eq!(st, 201, "{new}");
    let (st, job) = post_json(
        p,
        "/api/v1/jobs",
        &json!({"kind": "sr", "datasets": [train["id"]], "seed": 1,
                "params": {"target": "y", "inputs": ["pi", "p (bar)", "k1"],
                           "formula": "k1 * pi + `p (bar)`"}}),
    )
    .await;
    assert_eq!(st, 202, "{job}");
    let id = job["id"].as_str().unwrap().to_string();
    wait_state(p, &id, &["succeeded"], Duration::from_secs(120)).await;
    let (_, result) = get_json(p, &format!("/api/v1/jobs/{id}/result")).await;
    (id, new["id"].as_str().unwrap().to_string(), result)
}

#[tokio::test(flavor = "multi_thread")]
async fn sr_formulas_predict_on_any_dataset_as_json_csv_and_grpc() {
    let dir = TempDir::new("predict");
    let p = Proc::serve(&dir.db(), &[]);
    let (job, new, result) = setup(&p).await;
    let k1 = result["datasets"][0]["parameters"]["k1"].as_f64().unwrap();
    assert!((k1 - 2.0).abs() < 1e-9, "{k1}");
    let path = format!("/api/v1/jobs/{job}/predict");

    let (st, v) = post_json(&p, &path, &json!({"dataset": new})).await;
    assert_eq!(st, 200, "{v}");
    let rows = [(12.0, 1.5), (11.0, 3.5), (19.0, 2.9), (9.0, 1.2)];
    let predicted: Vec<f64> = v["predicted"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for (got, (pb, pi)) in predicted.iter().zip(rows) {
        assert!((got - (k1 * pi + pb)).abs() < 1e-12, "{v}");
    }
    assert_eq!(v["variables"], json!(["pi", "p (bar)"]), "{v}");
    assert_eq!(v["outside_validity_box"], json!([false, true, false, true]));
    assert_eq!(v["rows_outside"], 2);
    assert_eq!(v["outside_by_variable"], json!({"pi": 1, "p (bar)": 1}));
    let source = v["validity_box_source"].as_str().unwrap();
    assert!(["sr_result", "sr_dataset"].contains(&source), "{v}");
    assert_eq!(v["validity_box"]["pi"][1].as_f64().unwrap(), 2.95);
    assert_eq!(v["validity_box"]["p (bar)"], json!([10.0, 19.75]));
    assert_eq!(v["parameters_from"]["index"], 0);

    // CSV: the inputs read, the prediction and the flag per row, point ids kept.
    let r = client()
        .post(p.url(&path))
        .json(&json!({"dataset": new, "format": "csv"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    let csv = r.text().await.unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(
        lines[0], "point_id,pi,p (bar),predicted,outside_validity_box",
        "{csv}"
    );
    assert_eq!(lines.len(), 5, "{csv}");
    for (i, l) in lines[1..].iter().enumerate() {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f[3].parse::<f64>().unwrap(), predicted[i], "{csv}");
        assert_eq!(f[4], if i % 2 == 1 { "1" } else { "0" }, "{csv}");
    }
    assert!(lines[2].starts_with("B,"), "{csv}");

    // gRPC: the same values, and the CSV bytes on request.
    let mut c = grpc_client(&p).await;
    let g = c
        .predict_formula(calib_proto::PredictFormulaRequest {
            job: job.clone(),
            dataset: new.clone(),
            parameters_from: 0,
            format: "csv".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(g.predicted, predicted);
    assert_eq!(g.outside_validity_box, [false, true, false, true]);
    assert_eq!(g.rows_outside, 2);
    assert_eq!(g.variables, ["pi", "p (bar)"]);
    assert_eq!(g.parameters["k1"], k1);
    assert_eq!(String::from_utf8(g.csv).unwrap(), csv);
    let e = c
        .predict_formula(calib_proto::PredictFormulaRequest {
            job: job.clone(),
            dataset: new.clone(),
            parameters_from: 2,
            format: String::new(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().contains("[field parameters_from]"), "{e:?}");
    let e = c
        .predict_formula(calib_proto::PredictFormulaRequest {
            job: job.clone(),
            dataset: "ds_nope".into(),
            parameters_from: 0,
            format: String::new(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound, "{e:?}");
}

#[tokio::test(flavor = "multi_thread")]
async fn predict_refusals_name_the_field() {
    let dir = TempDir::new("predict-refusals");
    let p = Proc::serve(&dir.db(), &[]);
    let (job, new, _) = setup(&p).await;
    let path = format!("/api/v1/jobs/{job}/predict");
    // A dataset without a column the formula reads.
    let (st, other) = upload(&p, "name=other&kind=table", b"pi,q\n1,2\n").await;
    assert_eq!(st, 201, "{other}");
    let cases = [
        (json!({"dataset": other["id"]}), 422, "dataset", "p (bar)"),
        (json!({"dataset": "ds_nope"}), 404, "dataset", "ds_nope"),
        (
            json!({"dataset": new, "parameters_from": 1}),
            422,
            "parameters_from",
            "out of range",
        ),
        (
            json!({"dataset": new, "format": "xml"}),
            422,
            "format",
            "xml",
        ),
        (
            json!({"dataset": new, "bogus": 1}),
            422,
            "bogus",
            "unknown field",
        ),
        (json!({"dataset": 5}), 422, "dataset", "string"),
    ];
    for (body, status, field, needle) in cases {
        let (st, v) = post_json(&p, &path, &body).await;
        assert_eq!(st, status, "{body}: {v}");
        let e = &v["error"];
        assert_eq!(e["details"]["field"], field, "{body}: {v}");
        assert!(
            e["message"].as_str().unwrap().contains(needle),
            "{body}: {v}"
        );
    }
    assert_eq!(
        post_json(&p, &path, &json!({"dataset": other["id"]}))
            .await
            .1["error"]["details"]["column"],
        "p (bar)"
    );
    // Not JSON; an unknown job; a job that is not sr; one that has not succeeded.
    let r = client()
        .post(p.url(&path))
        .header("content-type", "application/json")
        .body("{")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    let r = client().post(p.url(&path)).body("{}").send().await.unwrap();
    assert_eq!(
        r.status().as_u16(),
        415,
        "JSON routes take only application/json"
    );
    let (st, v) = post_json(
        &p,
        "/api/v1/jobs/job_nope/predict",
        &json!({"dataset": new}),
    )
    .await;
    assert_eq!(st, 404, "{v}");
    let (st, spin) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 0.05}}),
    )
    .await;
    assert_eq!(st, 202, "{spin}");
    let spin = spin["id"].as_str().unwrap();
    wait_state(&p, spin, &["succeeded"], Duration::from_secs(60)).await;
    let (st, v) = post_json(
        &p,
        &format!("/api/v1/jobs/{spin}/predict"),
        &json!({"dataset": new}),
    )
    .await;
    assert_eq!(st, 422, "{v}");
    assert_eq!(v["error"]["details"]["field"], "job");
    assert!(v["error"]["message"].as_str().unwrap().contains("spin job"));
    let (_, long) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 60}}),
    )
    .await;
    let long = long["id"].as_str().unwrap();
    let (st, v) = post_json(
        &p,
        &format!("/api/v1/jobs/{long}/predict"),
        &json!({"dataset": new}),
    )
    .await;
    assert_eq!(st, 409, "{v}");
}
