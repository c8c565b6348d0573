//! Traps that make wrong models easy: a model refuses an sr job on
//! another target than the output's correction factor and one whose chosen dataset another
//! job produced, over REST and gRPC; a `vsensor` job refuses a model of another engine than
//! its dataset's unless told otherwise.

use serde_json::{Value, json};

use crate::kinds::{bench_static, run_id};
use crate::util::*;

/// An sr job with a fixed structure (fast): `k1 * gamma_u_soi` on `target`.
fn sr(dataset: &Value, target: &str) -> Value {
    json!({"kind": "sr", "datasets": [dataset], "seed": 1,
           "params": {"target": target, "inputs": ["gamma_p_2", "gamma_u_soi"],
                      "formula": "k1 * gamma_u_soi"}})
}

fn assert_refused(st: u16, e: &Value, field: &str, parts: &[&str]) {
    assert_eq!(st, 422, "{e}");
    assert_eq!(e["error"]["code"], "invalid_spec", "{e}");
    assert_eq!(e["error"]["details"]["field"], field, "{e}");
    let msg = e["error"]["message"].as_str().unwrap();
    assert!(msg.starts_with(&format!("{field}: ")), "{msg}");
    for part in parts {
        assert!(msg.contains(part), "`{part}` missing from: {msg}");
    }
}

#[tokio::test]
async fn a_model_refuses_sr_jobs_on_another_target_or_on_another_jobs_datasets() {
    let dir = TempDir::new("model-traps");
    let p = Proc::serve(&dir.db(), &[]);
    let ds = bench_static(&p).await;
    let (qss_a, qa) = run_id(&p, json!({"kind": "qss", "datasets": [ds["id"]]})).await;
    let derived_a = qa["produced_datasets"][0]["id"].clone();
    let (qss_b, qb) = run_id(&p, json!({"kind": "qss", "datasets": [ds["id"]]})).await;
    let derived_b = qb["produced_datasets"][0]["id"].clone();
    assert_ne!(
        derived_a, derived_b,
        "each qss job has its own derived table"
    );
    let (sr_nox, _) = run_id(&p, sr(&derived_a, "gamma_nox")).await;
    let (sr_pm, _) = run_id(&p, sr(&derived_a, "gamma_pm")).await;
    // The same correction factors uploaded by hand: produced by no job.
    let csv = client()
        .get(p.url(&format!(
            "/api/v1/datasets/{}/csv",
            derived_a.as_str().unwrap()
        )))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    let (st, copy) = upload(&p, "name=copy&kind=table&engine=light_duty", &csv).await;
    assert_eq!(st, 201, "{copy}");
    let (sr_copy, _) = run_id(&p, sr(&copy["id"], "gamma_nox")).await;

    let model =
        |qss: &str, out: &str, sr: &str| json!({"name": "m", "qss_job": qss, out: {"sr_job": sr}});
    // An sr job on PM as the NOx formula, and on NOx as a burn position.
    let (st, e) = post_json(&p, "/api/v1/models", &model(&qss_a, "nox", &sr_pm)).await;
    assert_refused(st, &e, "nox.sr_job", &[&sr_pm, "`gamma_pm`", "`gamma_nox`"]);
    let (st, e) = post_json(&p, "/api/v1/models", &model(&qss_a, "pm", &sr_nox)).await;
    assert_refused(st, &e, "pm.sr_job", &[&sr_nox, "`gamma_nox`", "`gamma_pm`"]);
    let (st, e) = post_json(&p, "/api/v1/models", &model(&qss_a, "phi_b50", &sr_nox)).await;
    assert_refused(
        st,
        &e,
        "phi_b50.sr_job",
        &["`gamma_nox`", "`gamma_dphi_soi_b50`"],
    );
    // Fitted on another qss job's table, or on an upload.
    let (st, e) = post_json(&p, "/api/v1/models", &model(&qss_b, "nox", &sr_nox)).await;
    assert_refused(
        st,
        &e,
        "nox.sr_job",
        &[
            derived_a.as_str().unwrap(),
            &format!("produced by job {qss_a}"),
            &format!("not by the qss job {qss_b}"),
        ],
    );
    let (st, e) = post_json(&p, "/api/v1/models", &model(&qss_a, "nox", &sr_copy)).await;
    assert_refused(
        st,
        &e,
        "nox.sr_job",
        &[
            copy["id"].as_str().unwrap(),
            "not produced by a job",
            &qss_a,
        ],
    );

    // One structure over two qss jobs' tables (thesis Sec. 5.5, parameters per table): a model
    // takes the parameters of the table its qss job produced, and is refused the other's.
    let two = json!({"kind": "sr", "datasets": [derived_a, derived_b], "seed": 1,
                     "params": {"target": "gamma_nox", "inputs": ["gamma_p_2", "gamma_u_soi"],
                                "formula": "k1 * gamma_u_soi"}});
    let (sr_two, _) = run_id(&p, two).await;
    let pick = |qss: &str, i: usize| json!({"name": "m", "qss_job": qss, "nox": {"sr_job": sr_two, "dataset": i}});
    for (qss, i) in [(&qss_a, 0), (&qss_b, 1)] {
        let (st, m) = post_json(&p, "/api/v1/models", &pick(qss, i)).await;
        assert_eq!(st, 201, "{qss} with datasets[{i}]: {m}");
    }
    let (st, e) = post_json(&p, "/api/v1/models", &pick(&qss_a, 1)).await;
    assert_refused(
        st,
        &e,
        "nox.sr_job",
        &[
            derived_b.as_str().unwrap(),
            "(datasets[1])",
            &format!("not by the qss job {qss_a}"),
        ],
    );

    // The right combination is accepted, and records the engine it was made for.
    let (st, m) = post_json(
        &p,
        "/api/v1/models",
        &json!({"name": "ld", "qss_job": qss_a, "nox": {"sr_job": sr_nox}, "pm": {"sr_job": sr_pm}}),
    )
    .await;
    assert_eq!(st, 201, "{m}");
    assert_eq!(
        m["sources"]["engines"],
        json!(["light-duty 3.0 l V6 (VTG, EGR)"]),
        "{m}"
    );

    // The same refusals over gRPC.
    use calib_proto as pb;
    let mut c = grpc_client(&p).await;
    let src = |sr: &str| {
        Some(pb::FormulaSource {
            sr_job: sr.to_string(),
            dataset: 0,
        })
    };
    let mut refused = async |qss: &str, sr: &str| {
        let e = c
            .create_model(pb::NewModel {
                name: "m".into(),
                qss_job: qss.to_string(),
                nox: src(sr),
                ..Default::default()
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
        assert!(e.message().starts_with("nox.sr_job: "), "{}", e.message());
        assert!(
            e.message().ends_with("[field nox.sr_job]"),
            "{}",
            e.message()
        );
        e.message().to_string()
    };
    let msg = refused(&qss_a, &sr_pm).await;
    assert!(
        msg.contains("`gamma_pm`") && msg.contains("`gamma_nox`"),
        "{msg}"
    );
    let msg = refused(&qss_b, &sr_nox).await;
    assert!(
        msg.contains(derived_a.as_str().unwrap())
            && msg.contains(&format!("not by the qss job {qss_b}")),
        "{msg}"
    );
    let ok = c
        .create_model(pb::NewModel {
            name: "grpc".into(),
            qss_job: qss_a.clone(),
            nox: src(&sr_nox),
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert!(ok.id.starts_with("mdl_"), "{ok:?}");
}

/// A transient with every column `columns` names (constant values, a 100 Hz time).
fn transient_csv(columns: &[String]) -> Vec<u8> {
    let mut s = columns.join(",");
    s.push('\n');
    for i in 0..50 {
        let row: Vec<String> = columns
            .iter()
            .map(|c| match c.as_str() {
                "t" => format!("{}", f64::from(i) * 0.01),
                "n_e" => "2000".into(),
                "m_f" => "0.0015".into(),
                "lambda" => "1.5".into(),
                _ => "1".into(),
            })
            .collect();
        s.push_str(&row.join(","));
        s.push('\n');
    }
    s.into_bytes()
}

#[tokio::test]
async fn vsensor_refuses_a_model_of_another_engine_unless_allowed() {
    let dir = TempDir::new("vsensor-engine");
    let p = Proc::serve(&dir.db(), &[]);
    let ds = bench_static(&p).await;
    let (qss, q) = run_id(&p, json!({"kind": "qss", "datasets": [ds["id"]]})).await;
    let (sr_nox, _) = run_id(&p, sr(&q["produced_datasets"][0]["id"], "gamma_nox")).await;
    let (st, m) = post_json(
        &p,
        "/api/v1/models",
        &json!({"name": "ld", "qss_job": qss, "nox": {"sr_job": sr_nox}}),
    )
    .await;
    assert_eq!(st, 201, "{m}");
    let mid = m["id"].as_str().unwrap().to_string();
    let mut columns: Vec<String> = [
        "t", "n_e", "m_f", "m_ia", "p_2", "p_3", "temp_2", "temp_3", "lambda",
    ]
    .iter()
    .map(|c| c.to_string())
    .collect();
    for c in m["sources"]["required_columns"].as_array().unwrap() {
        let c = c.as_str().unwrap().to_string();
        if !columns.contains(&c) {
            columns.push(c);
        }
    }
    let csv = transient_csv(&columns);
    let (st, heavy) = upload(&p, "name=hd step&kind=transient&engine=heavy_duty", &csv).await;
    assert_eq!(st, 201, "{heavy}");
    let (st, light) = upload(&p, "name=ld step&kind=transient&engine=light_duty", &csv).await;
    assert_eq!(st, 201, "{light}");
    let job = |ds: &Value, extra: Value| {
        let mut params = json!({"model": mid, "engine": "light_duty"});
        if let Value::Object(o) = extra {
            params.as_object_mut().unwrap().extend(o);
        }
        json!({"kind": "vsensor", "datasets": [ds["id"]], "params": params})
    };

    let (st, e) = post_json(&p, "/api/v1/jobs", &job(&heavy, json!({}))).await;
    assert_refused(
        st,
        &e,
        "params.model",
        &[
            &mid,
            "`light-duty 3.0 l V6 (VTG, EGR)`",
            "`heavy-duty 6.5 l six-cylinder (EGR, twin-scroll turbine)`",
            heavy["id"].as_str().unwrap(),
            "allow_engine_mismatch",
        ],
    );
    let (st, e) = post_json(
        &p,
        "/api/v1/jobs",
        &job(&heavy, json!({"allow_engine_mismatch": false})),
    )
    .await;
    assert_refused(
        st,
        &e,
        "params.model",
        &["`heavy-duty 6.5 l six-cylinder (EGR, twin-scroll turbine)`"],
    );
    // With the override, or on the model's own engine, the job is queued.
    for spec in [
        job(&heavy, json!({"allow_engine_mismatch": true})),
        job(&light, json!({})),
    ] {
        let (st, j) = post_json(&p, "/api/v1/jobs", &spec).await;
        assert_eq!(st, 202, "{spec}: {j}");
    }

    // gRPC: the same refusal, and the override as a typed field.
    use calib_proto as pb;
    let mut c = grpc_client(&p).await;
    let spec = |ds: &Value, allow: Option<bool>| pb::JobSpec {
        datasets: vec![ds["id"].as_str().unwrap().to_string()],
        seed: None,
        params: Some(pb::job_spec::Params::Vsensor(pb::VsensorParams {
            model: mid.clone(),
            engine: Some("light_duty".into()),
            allow_engine_mismatch: allow,
            ..Default::default()
        })),
        sweep: None,
    };
    let e = c.submit_job(spec(&heavy, None)).await.unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    assert!(
        e.message()
            .contains("`heavy-duty 6.5 l six-cylinder (EGR, twin-scroll turbine)`")
            && e.message().ends_with("[field params.model]"),
        "{}",
        e.message()
    );
    let j = c
        .submit_job(spec(&heavy, Some(true)))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(j.kind, "vsensor");
}
