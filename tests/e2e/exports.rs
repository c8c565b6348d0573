//! Exports over REST and gRPC: a qss job's base maps as CSV and ASAM DCM (parsed back and
//! compared with the service's own interpolation), a model as C (compiled by the system `cc`
//! and matched with the service's predictions to 1e-9), a model's predictions as CSV, and the
//! transient datasets `simulate` produces.

use std::process::Command;

use calib_worker::export::dcm;
use calib_worker::job::JobResult;
use calib_worker::meta::{DatasetKind, EngineMeta};
use calib_worker::qss::operating_point;
use serde_json::{Value, json};

use crate::kinds::{bench_static, run_id};
use crate::util::*;

async fn get_bytes(p: &Proc, path: &str) -> (u16, String, Vec<u8>) {
    let r = client().get(p.url(path)).send().await.unwrap();
    let st = r.status().as_u16();
    let ct = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    (st, ct, r.bytes().await.unwrap().to_vec())
}

fn field_of(body: &[u8]) -> String {
    let v: Value = serde_json::from_slice(body).unwrap();
    v["error"]["details"]["field"]
        .as_str()
        .unwrap_or("")
        .to_string()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * b.abs().max(1.0)
}

/// A bench set, its qss job and a model with a fixed NOx formula (fast sr).
async fn model_setup(p: &Proc) -> (Value, String, Value, String) {
    let ds = bench_static(p).await;
    let (qss, q) = run_id(p, json!({"kind": "qss", "datasets": [ds["id"]]})).await;
    let derived = q["produced_datasets"][0]["id"].clone();
    let (sr, _) = run_id(
        p,
        json!({"kind": "sr", "datasets": [derived], "seed": 1,
               "params": {"target": "gamma_nox", "inputs": ["gamma_p_2", "gamma_u_soi"],
                          "formula": "k1 * gamma_p_2 ^ 2 / gamma_u_soi"}}),
    )
    .await;
    let (st, m) = post_json(
        p,
        "/api/v1/models",
        &json!({"name": "m", "qss_job": qss, "nox": {"sr_job": sr}}),
    )
    .await;
    assert_eq!(st, 201, "{m}");
    let id = m["id"].as_str().unwrap().to_string();
    (ds, qss, q, id)
}

#[tokio::test(flavor = "multi_thread")]
async fn base_maps_export_as_dcm_and_csv_that_read_back_to_the_services_interpolation() {
    let dir = TempDir::new("exports-maps");
    let p = Proc::serve(&dir.db(), &[]);
    let ds = bench_static(&p).await;
    let (qss, q) = run_id(&p, json!({"kind": "qss", "datasets": [ds["id"]]})).await;
    let JobResult::Qss(result) = calib_server::results::typed_result("qss", &q.to_string())
        .unwrap()
        .result
    else {
        panic!("a qss result")
    };
    let meta = EngineMeta::light_duty();
    let path = format!("/api/v1/jobs/{qss}/base_maps");
    let (st, ct, body) = get_bytes(
        &p,
        &format!("{path}?format=dcm&n_e=900,2500,4200&q_inj=2,10,20"),
    )
    .await;
    assert_eq!(st, 200, "{}", String::from_utf8_lossy(&body));
    assert!(ct.starts_with("application/x-dcm"), "{ct}");
    let maps = dcm::read(std::str::from_utf8(&body).unwrap()).unwrap();
    assert_eq!(maps.len(), result.maps.len());
    for (k, m) in maps.iter().zip(&result.maps) {
        assert_eq!(k.x, [900.0, 2500.0, 4200.0]);
        assert_eq!(k.y, [2.0, 10.0, 20.0]);
        assert_eq!(k.units[0].as_deref(), Some("rpm"));
        assert_eq!(k.units[1].as_deref(), Some("mg/stroke"));
        let base = result.base_map(&m.column).unwrap().unwrap();
        for (j, &qj) in k.y.iter().enumerate() {
            for (i, &n) in k.x.iter().enumerate() {
                let m_f = qj * 1e-6 * f64::from(meta.cylinders) * n / 120.0;
                let [c, pmf] = operating_point(n, m_f, &meta);
                assert!(
                    close(k.values[j][i], base.eval(c, pmf) - m.shift),
                    "{}",
                    m.column
                );
            }
        }
    }
    // CSV, the default grid, read back by the service's own parser
    let (st, ct, body) = get_bytes(&p, &path).await;
    assert_eq!(st, 200);
    assert!(ct.starts_with("text/csv"), "{ct}");
    let t = calib_worker::csv::parse(&body, DatasetKind::Table).unwrap();
    assert_eq!(&t.names()[..5], ["n_e", "q_inj", "c_m", "p_mf", "inside"]);
    assert!(t.has("p_2_0") && t.has("mu_nox0"));
    // the scaled grid
    let (st, _, body) = get_bytes(&p, &format!("{path}?axes=scaled&format=dcm")).await;
    assert_eq!(st, 200);
    let maps = dcm::read(std::str::from_utf8(&body).unwrap()).unwrap();
    assert_eq!(maps[0].x, result.grid.c_m);
    // refusals name the parameter
    for (query, field, status) in [
        ("format=xls", "format", 422),
        ("axes=polar", "axes", 422),
        ("n_e=1000,abc", "n_e", 422),
        ("n_e=2000,1000", "n_e", 422),
        ("c_m=5,6", "c_m", 422),
        ("axes=scaled&q_inj=1,2", "q_inj", 422),
    ] {
        let (st, _, body) = get_bytes(&p, &format!("{path}?{query}")).await;
        assert_eq!(st, status, "{query}: {}", String::from_utf8_lossy(&body));
        assert_eq!(field_of(&body), field, "{query}");
    }
    let (st, _, _) = get_bytes(&p, &format!("{path}?colour=red")).await;
    assert_eq!(st, 400);
    let (st, _, _) = get_bytes(&p, "/api/v1/jobs/job_nope/base_maps").await;
    assert_eq!(st, 404);
    // the derived dataset's job is not a qss job's: an sr job is refused at `job`
    let derived = q["produced_datasets"][0]["id"].clone();
    let (sr, _) = run_id(
        &p,
        json!({"kind": "sr", "datasets": [derived], "seed": 1,
               "params": {"target": "gamma_nox", "inputs": ["gamma_p_2"], "formula": "k1 * gamma_p_2"}}),
    )
    .await;
    let (st, _, body) = get_bytes(&p, &format!("/api/v1/jobs/{sr}/base_maps")).await;
    assert_eq!((st, field_of(&body).as_str()), (422, "job"));

    // gRPC: the same file
    let mut c = grpc_client(&p).await;
    let f = c
        .export_base_maps(calib_proto::ExportBaseMapsRequest {
            job: qss.clone(),
            format: "dcm".into(),
            n_e: vec![900.0, 2500.0, 4200.0],
            q_inj: vec![2.0, 10.0, 20.0],
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert!(f.content_type.starts_with("application/x-dcm") && f.filename.ends_with(".dcm"));
    let (_, _, rest) = get_bytes(
        &p,
        &format!("{path}?format=dcm&n_e=900,2500,4200&q_inj=2,10,20"),
    )
    .await;
    assert_eq!(f.content, rest);
    let e = c
        .export_base_maps(calib_proto::ExportBaseMapsRequest {
            job: qss,
            format: "xls".into(),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert!(e.message().starts_with("format"), "{}", e.message());
}

#[tokio::test(flavor = "multi_thread")]
async fn a_model_exports_as_c_that_cc_compiles_to_the_services_predictions_and_predicts_as_csv() {
    let dir = TempDir::new("exports-model");
    let p = Proc::serve(&dir.db(), &[]);
    let (ds, _, _, model) = model_setup(&p).await;
    let (st, ct, source) = get_bytes(&p, &format!("/api/v1/models/{model}/code")).await;
    assert_eq!(st, 200, "{}", String::from_utf8_lossy(&source));
    assert!(ct.starts_with("text/x-csrc"), "{ct}");
    let source = String::from_utf8(source).unwrap();
    let (st, pred) = post_json(
        &p,
        &format!("/api/v1/models/{model}/predict"),
        &json!({"dataset": ds["id"]}),
    )
    .await;
    assert_eq!(st, 200, "{pred}");
    let want: Vec<f64> = pred["nox"]["estimate"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    // the bench set's columns in the C function's input order
    let table = calib_worker::csv::parse(&qss_static_csv(), DatasetKind::Static).unwrap();
    if Command::new("cc")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        let inputs: Vec<String> = source
            .lines()
            .filter_map(|l| l.trim().strip_prefix("*   in["))
            .map(|l| l.split_once("]  ").unwrap().1.trim().to_string())
            .collect();
        assert_eq!(inputs[..2], ["n_e", "m_f"]);
        let mut main = format!(
            "#include <stdio.h>\n{source}\nstatic const double rows[{}][CALIB_MODEL_N_IN] = {{\n",
            table.rows()
        );
        for r in 0..table.rows() {
            let row: Vec<String> = inputs
                .iter()
                .map(|c| format!("{:e}", table.column(c).unwrap()[r]))
                .collect();
            main.push_str(&format!("  {{{}}},\n", row.join(", ")));
        }
        main.push_str(&format!(
            "}};\nint main(void) {{\n  int r;\n  double out[CALIB_MODEL_N_OUT];\n  for (r = 0; r < {}; r++) {{ calib_model(rows[r], out); printf(\"%.17g\\n\", out[0]); }}\n  return 0;\n}}\n",
            table.rows()
        ));
        let src = dir.0.join("model.c");
        let bin = dir.0.join("model");
        std::fs::write(&src, main).unwrap();
        let cc = Command::new("cc")
            .args(["-std=c99", "-O2", "-o"])
            .arg(&bin)
            .arg(&src)
            .arg("-lm")
            .output()
            .unwrap();
        assert!(
            cc.status.success(),
            "{}",
            String::from_utf8_lossy(&cc.stderr)
        );
        let out = String::from_utf8(Command::new(&bin).output().unwrap().stdout).unwrap();
        let got: Vec<f64> = out.lines().map(|l| l.parse().unwrap()).collect();
        assert_eq!(got.len(), want.len());
        for (r, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!(close(*g, *w), "row {r}: C {g} vs service {w}");
        }
    } else {
        println!("SKIP: no system `cc` to compile the generated C");
    }
    // predictions as CSV: by `format` or by Accept, read back by the service's parser
    let path = format!("/api/v1/models/{model}/predict");
    let r = client()
        .post(p.url(&path))
        .json(&json!({"dataset": ds["id"], "format": "csv"}))
        .send()
        .await
        .unwrap();
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    let csv = r.bytes().await.unwrap();
    let t = calib_worker::csv::parse(&csv, DatasetKind::Table).unwrap();
    assert_eq!(t.column("nox_est").unwrap(), &want[..]);
    assert_eq!(t.point_id(0).as_deref(), Some("B1"));
    let r = client()
        .post(p.url(&path))
        .header("accept", "text/csv")
        .json(&json!({"dataset": ds["id"]}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.bytes().await.unwrap(), csv);
    let (st, e) = post_json(&p, &path, &json!({"dataset": ds["id"], "format": "xml"})).await;
    assert_eq!(
        (st, e["error"]["details"]["field"].as_str()),
        (422, Some("format")),
        "{e}"
    );
    let (st, _, _) = get_bytes(&p, "/api/v1/models/model_nope/code").await;
    assert_eq!(st, 404);

    // gRPC: the code and the CSV predictions
    let mut c = grpc_client(&p).await;
    let f = c
        .export_model_code(calib_proto::ModelRef { id: model.clone() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(String::from_utf8(f.content).unwrap(), source);
    assert!(f.filename.ends_with(".c"));
    let pr = c
        .predict(calib_proto::PredictRequest {
            model: model.clone(),
            dataset: ds["id"].as_str().unwrap().into(),
            format: "csv".into(),
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(pr.csv, csv);
    let e = c
        .predict(calib_proto::PredictRequest {
            model,
            dataset: ds["id"].as_str().unwrap().into(),
            format: "xml".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
}

#[tokio::test(flavor = "multi_thread")]
async fn a_simulate_job_produces_a_transient_dataset_downloadable_as_csv() {
    let dir = TempDir::new("exports-simulate");
    let p = Proc::serve(&dir.db(), &[]);
    let (_, r) = run_id(
        &p,
        json!({"kind": "simulate", "params": {"engine": "light_duty", "speed": 2000, "duration": 0.5,
               "ecu": {"load_torque": {"t": [0, 0.2], "v": [80, 200], "interp": "hold"}}}}),
    )
    .await;
    let produced = r["produced_datasets"].as_array().unwrap();
    assert_eq!(produced.len(), 1, "{r}");
    assert_eq!(produced[0]["kind"], "transient");
    let id = produced[0]["id"].as_str().unwrap();
    let (st, ct, body) = get_bytes(&p, &format!("/api/v1/datasets/{id}/csv")).await;
    assert_eq!(st, 200);
    assert!(ct.starts_with("text/csv"));
    let t = calib_worker::csv::parse(&body, DatasetKind::Transient).unwrap();
    let times: Vec<f64> = r["t"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(t.column("t").unwrap(), &times[..]);
    let (_, d) = get_json(&p, &format!("/api/v1/datasets/{id}")).await;
    assert_eq!(d["kind"], "transient", "{d}");
}
