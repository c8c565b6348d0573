//! The method chain on the embedded demo data: first start seeds the virtual test bench's
//! datasets; qss, ivs and sr then run on them, and simulate drives the engine model.

use std::time::Duration;

use serde_json::{Value, json};

use crate::util::*;

async fn run(p: &Proc, spec: Value) -> Value {
    run_id(p, spec).await.1
}

/// Uploads the small light-duty static set of `qss_static_csv` as "bench" and returns it.
pub(crate) async fn bench_static(p: &Proc) -> Value {
    let (st, ds) = upload(
        p,
        "name=bench&kind=static&engine=light_duty",
        &qss_static_csv(),
    )
    .await;
    assert_eq!(st, 201, "{ds}");
    ds
}

/// Submits `spec`, waits until the job succeeds and returns its id and typed-checked result.
pub(crate) async fn run_id(p: &Proc, spec: Value) -> (String, Value) {
    let (st, job) = post_json(p, "/api/v1/jobs", &spec).await;
    assert_eq!(st, 202, "{spec}: {job}");
    let id = job["id"].as_str().unwrap().to_string();
    let j = wait_state(
        p,
        &id,
        &["succeeded", "failed", "cancelled"],
        Duration::from_secs(240),
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{spec}: {j}");
    let r = get_json(p, &format!("/api/v1/jobs/{id}/result")).await.1;
    assert_reads_typed(spec["kind"].as_str().unwrap(), &r);
    (id, r)
}

/// The result JSON of a job reads back as the kind's typed result, also with every
/// non-integral number replaced by `null` (what serde_json writes for NaN and infinities).
fn assert_reads_typed(kind: &str, result: &Value) {
    use calib_server::results::typed_result;
    if let Err(e) = typed_result(kind, &result.to_string()) {
        panic!("the {kind} result does not read back typed: {e}");
    }
    fn null_floats(v: &mut Value) -> usize {
        match v {
            Value::Number(n) if n.is_f64() && n.as_f64().is_some_and(|x| x.fract() != 0.0) => {
                *v = Value::Null;
                1
            }
            Value::Array(a) => a.iter_mut().map(null_floats).sum(),
            Value::Object(o) => o.values_mut().map(null_floats).sum(),
            _ => 0,
        }
    }
    let mut nulls = result.clone();
    let n = null_floats(&mut nulls);
    if let Err(e) = typed_result(kind, &nulls.to_string()) {
        panic!("the {kind} result with {n} numbers as null does not read back typed: {e}");
    }
}

/// Waits for the first start's testbench job (queued on an empty database) and returns the
/// demo datasets by name -> id.
pub(crate) async fn demo_datasets(p: &Proc) -> std::collections::BTreeMap<String, String> {
    let (_, jobs) = get_json(p, "/api/v1/jobs?kind=testbench").await;
    let bench = jobs["jobs"][0]["id"].as_str().expect("a testbench job");
    let j = wait_state(p, bench, &["succeeded", "failed"], Duration::from_secs(300)).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let (_, list) = get_json(p, "/api/v1/datasets").await;
    list["datasets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| {
            let s = |k: &str| d[k].as_str().unwrap().to_string();
            (s("name"), s("id"))
        })
        .collect()
}

#[tokio::test]
async fn first_start_seeds_the_test_bench_data_and_every_method_runs_on_it() {
    let dir = TempDir::new("demo");
    let p = Proc::serve_with_demo(&dir.db());
    let (_, jobs) = get_json(&p, "/api/v1/jobs?kind=testbench").await;
    let seed = jobs["jobs"][0]["id"]
        .as_str()
        .expect("a testbench job is queued on an empty database")
        .to_string();
    let j = wait_state(
        &p,
        &seed,
        &["succeeded", "failed"],
        Duration::from_secs(240),
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let (_, bench) = get_json(&p, &format!("/api/v1/jobs/{seed}/result")).await;
    assert_reads_typed("testbench", &bench);
    let (_, list) = get_json(&p, "/api/v1/datasets").await;
    let datasets = list["datasets"].as_array().unwrap();
    assert_eq!(
        datasets.len(),
        16,
        "a static set and seven transients per engine"
    );
    let light = datasets
        .iter()
        .find(|d| d["name"] == "light_duty static")
        .expect("light-duty static set");
    let cols: Vec<&str> = light["columns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap())
        .collect();
    for c in [
        "n_e", "m_f", "base_map", "p_2", "x_o2", "phi_b50", "tau_id", "l_lo", "nox", "pm",
    ] {
        assert!(cols.contains(&c), "{c} missing from {cols:?}");
    }
    assert!(
        datasets
            .iter()
            .filter(|d| d["kind"] == "transient")
            .all(|d| d["rows"].as_u64().unwrap() >= 500)
    );

    // A restart on the same database does not seed again.
    drop(p);
    let p = Proc::serve_with_demo(&dir.db());
    let (_, jobs) = get_json(&p, "/api/v1/jobs?kind=testbench").await;
    assert_eq!(jobs["jobs"].as_array().unwrap().len(), 1);

    let light_rows = light["rows"].as_u64().unwrap();
    let light = light["id"].as_str().unwrap();
    let (qss_job, qss) = run_id(&p, json!({"kind": "qss", "datasets": [light]})).await;
    let derived = qss["produced_datasets"][0]["id"]
        .as_str()
        .unwrap()
        .to_string();

    let ivs = run(
        &p,
        json!({"kind": "ivs", "datasets": [derived], "seed": 5,
               "params": {"target": "gamma_nox", "candidates": ["gamma_x_o2", "gamma_phi_b50", "gamma_p_f", "gamma_temp_2", "gamma_w_tc"],
                          "population": 16, "generations": 3, "n_desired": 2, "restarts": 1}}),
    )
    .await;
    assert!(ivs["networks_trained"].as_u64().unwrap() > 0);
    assert!(!ivs["front"].as_array().unwrap().is_empty());

    let (sr_job, sr) = run_id(
        &p,
        json!({"kind": "sr", "datasets": [derived], "seed": 5,
               "params": {"target": "gamma_nox", "inputs": ["gamma_x_o2", "gamma_phi_b50"], "population": 60, "generations": 4}}),
    )
    .await;
    assert!(
        sr["formula"]["text"]
            .as_str()
            .is_some_and(|f| !f.is_empty())
    );
    assert!(
        sr["datasets"][0]["validation"]["r2"].as_f64().unwrap() > 0.0,
        "{}",
        sr["datasets"][0]["validation"]
    );

    // A raw emission model from the qss base maps and the sr formula, used on the static set.
    let (st, m) = post_json(
        &p,
        "/api/v1/models",
        &json!({"name": "ld nox", "qss_job": qss_job, "nox": {"sr_job": sr_job}}),
    )
    .await;
    assert_eq!(st, 201, "{m}");
    let mid = m["id"].as_str().unwrap();
    let (st, pred) = post_json(
        &p,
        &format!("/api/v1/models/{mid}/predict"),
        &json!({"dataset": light}),
    )
    .await;
    assert_eq!(st, 200, "{pred}");
    let est = pred["nox"]["estimate"].as_array().unwrap();
    assert_eq!(est.len() as u64, light_rows);
    assert_eq!(
        pred["nox"]["quasi_static"].as_array().unwrap().len(),
        est.len()
    );
    let (_, list) = get_json(&p, "/api/v1/models").await;
    assert_eq!(list["models"].as_array().unwrap().len(), 1);
    // The model views as the routes send them match the OpenAPI document's `Model` (which
    // refuses undeclared properties).
    let (_, doc) = get_json(&p, "/api/v1/openapi.json").await;
    let (_, one) = get_json(&p, &format!("/api/v1/models/{mid}")).await;
    assert!(
        one["spec"].is_object() && list["models"][0].get("spec").is_none(),
        "{one}"
    );
    assert_match_openapi(
        &doc,
        &dir,
        vec![
            json!({"schema": "Model", "value": m}),
            json!({"schema": "Model", "value": one}),
            json!({"schema": "Model", "value": list["models"][0]}),
        ],
    );
    // The same over gRPC.
    {
        use calib_proto as pb;
        let mut c = grpc_client(&p).await;
        let m = c
            .create_model(pb::NewModel {
                name: "grpc".into(),
                qss_job: qss_job.clone(),
                nox: Some(pb::FormulaSource {
                    sr_job: sr_job.clone(),
                    dataset: 0,
                }),
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        let pr = c
            .predict(pb::PredictRequest {
                model: m.id.clone(),
                dataset: light.into(),
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        let v: Value = serde_json::from_str(&pr.prediction_json).unwrap();
        assert_eq!(
            v["nox"]["estimate"], pred["nox"]["estimate"],
            "both doors predict alike"
        );
        let e = c
            .get_model(pb::ModelRef {
                id: "mdl_nope".into(),
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::NotFound);
        c.delete_model(pb::ModelRef { id: m.id }).await.unwrap();
    }
    for (body, status, field) in [
        (
            json!({"name": "x", "qss_job": "job_nope", "nox": {"sr_job": sr_job}}),
            404,
            "qss_job",
        ),
        (
            json!({"name": "x", "qss_job": sr_job, "nox": {"sr_job": sr_job}}),
            422,
            "qss_job",
        ),
        (json!({"name": "x", "qss_job": qss_job}), 422, "nox"),
        (
            json!({"name": "x", "qss_job": qss_job, "nox": {"sr_job": sr_job, "dataset": 3}}),
            422,
            "nox.dataset",
        ),
        (
            json!({"name": "x", "qss_job": qss_job, "colour": 1}),
            422,
            "colour",
        ),
    ] {
        let (st, e) = post_json(&p, "/api/v1/models", &body).await;
        assert_eq!(
            (st, e["error"]["details"]["field"].as_str()),
            (status, Some(field)),
            "{body}: {e}"
        );
    }
    let (_, tiny) = upload(
        &p,
        "name=tiny&kind=static&engine=light_duty",
        b"n_e,m_f\n2000,0.001\n",
    )
    .await;
    let (st, e) = post_json(
        &p,
        &format!("/api/v1/models/{mid}/predict"),
        &json!({"dataset": tiny["id"]}),
    )
    .await;
    assert_eq!(st, 422, "a dataset without the model's columns: {e}");
    let (st, _) = post_json(
        &p,
        "/api/v1/models/mdl_nope/predict",
        &json!({"dataset": light}),
    )
    .await;
    assert_eq!(st, 404);

    // The model as a virtual sensor on the load step's transient (the id is resolved at submission).
    let step = datasets
        .iter()
        .find(|d| d["name"] == "light_duty load step 20-80 % at 2250 rpm")
        .unwrap()["id"]
        .clone();
    let vs = run(&p, json!({"kind": "vsensor", "datasets": [step], "params": {"model": mid, "engine": "light_duty"}})).await;
    let nox = vs["signals"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "nox")
        .expect("a nox signal");
    assert!(nox["estimated"].as_array().is_some_and(|a| a.len() > 10));
    assert!(nox["quasi_static"].is_array() && nox["measured"].is_array());
    // The fitted correction follows the transient better than the base map alone.
    let (model, qs) = (
        nox["error"]["integral_relative_error"].as_f64().unwrap(),
        nox["quasi_static_error"]["integral_relative_error"]
            .as_f64()
            .unwrap(),
    );
    assert!(
        model.abs() < qs.abs(),
        "integrated NOx error {model} vs quasi-static {qs}"
    );
    eprintln!("vsensor load step: integrated NOx error {model} vs quasi-static {qs}");
    let (st, e) = post_json(&p, "/api/v1/jobs", &json!({"kind": "vsensor", "datasets": [step], "params": {"model": "mdl_nope", "engine": "light_duty"}})).await;
    assert_eq!(
        (st, e["error"]["details"]["field"].as_str()),
        (404, Some("params.model")),
        "{e}"
    );

    // The optimizer on a fitted model (NOx from the sr job above, PM from a small sr run of the
    // thesis's power-law shape in gamma_lambda, which stays finite where lambda leaves the static
    // range, unlike what a tiny unrestricted search may find): the id is resolved at submission, the result reports the ground truth too.
    let pm_sr = run_id(
        &p,
        json!({"kind": "sr", "datasets": [derived], "seed": 5,
               "params": {"target": "gamma_pm", "inputs": ["gamma_lambda"], "functions": ["mul", "pow"],
                          "max_nodes": 5, "population": 40, "generations": 3}}),
    )
    .await
    .0;
    let (st, both) = post_json(
        &p,
        "/api/v1/models",
        &json!({"name": "ld nox+pm", "qss_job": qss_job, "nox": {"sr_job": sr_job}, "pm": {"sr_job": pm_sr}}),
    )
    .await;
    assert_eq!(st, 201, "{both}");
    let tiny_opt = |model: &str| {
        json!({"kind": "optimize", "params": {"inputs": ["u_vtg"], "grid": 0.5, "grids": [0.5],
               "max_iterations": 2, "emission_model": model}})
    };
    let opt = run(&p, tiny_opt(both["id"].as_str().unwrap())).await;
    // The solver never ends above its start, the reference sampled piecewise constant on the
    // grid; the reference run itself can cost less than that start on so coarse a grid.
    let cost = |v: &Value| v.as_f64().unwrap();
    eprintln!(
        "optimize on a fitted model: reference {}, start {}, optimum {}",
        opt["reference_cost"], opt["stages"][0]["result"]["start_cost"], opt["optimized_cost"]
    );
    assert!(cost(&opt["optimized_cost"]) <= cost(&opt["stages"][0]["result"]["start_cost"]));
    let truth = &opt["totals_ground_truth"];
    assert!(truth[1]["percent"]["m_pm"].is_number(), "{truth}");
    assert!(
        opt["optimized"]["pm_model"]
            .as_array()
            .is_some_and(|a| !a.is_empty())
    );
    for (model, status, field) in [
        ("mdl_nope", 404, "params.emission_model"),
        (mid, 422, "params.emission_model.pm"),
    ] {
        let (st, e) = post_json(&p, "/api/v1/jobs", &tiny_opt(model)).await;
        assert_eq!(
            (st, e["error"]["details"]["field"].as_str()),
            (status, Some(field)),
            "{model}: {e}"
        );
    }
    let gt = run(&p, tiny_opt("ground_truth")).await;
    assert!(
        gt["totals_ground_truth"].is_null(),
        "{}",
        gt["totals_ground_truth"]
    );
    // The combustion model (thesis 6.2): qss maps the burn durations from SOI, sr fits their
    // correction factors over the inputs of (6.7), (6.10), and a model with phi_b50 / phi_b90
    // outputs feeds the virtual sensor's emission model.
    let (cqss_job, cqss) = run_id(
        &p,
        json!({"kind": "qss", "datasets": [light], "params": {"outputs": ["nox", "phi_b50", "phi_b90"]}}),
    )
    .await;
    let cderived = cqss["produced_datasets"][0]["id"]
        .as_str()
        .unwrap()
        .to_string();
    let mut burn = vec![];
    for (target, extra) in [
        ("gamma_dphi_soi_b50", None),
        ("gamma_dphi_soi_b90", Some("gamma_u_soi")),
    ] {
        let mut inputs = vec!["gamma_m_e", "gamma_x_air", "gamma_p_f", "c_m", "p_mf"];
        inputs.extend(extra);
        let (id, _) = run_id(
            &p,
            json!({"kind": "sr", "datasets": [cderived], "seed": 3,
                   "params": {"target": target, "inputs": inputs, "population": 200, "generations": 15,
                              "max_nodes": 15, "train_fraction": 1.0}}),
        )
        .await;
        burn.push(id);
    }
    let (st, cm) = post_json(
        &p,
        "/api/v1/models",
        &json!({"name": "ld combustion", "qss_job": cqss_job,
                "phi_b50": {"sr_job": burn[0]}, "phi_b90": {"sr_job": burn[1]}}),
    )
    .await;
    assert_eq!(st, 201, "{cm}");
    assert_eq!(cm["sources"]["outputs"], json!(["phi_b50", "phi_b90"]));
    let cmid = cm["id"].as_str().unwrap();
    let vs = run(
        &p,
        json!({"kind": "vsensor", "datasets": [step],
               "params": {"model": mid, "combustion_model": cmid, "engine": "light_duty"}}),
    )
    .await;
    let signal = |n: &str| {
        vs["signals"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == n)
            .unwrap_or_else(|| panic!("no {n} signal"))
            .clone()
    };
    for n in ["phi_b50", "phi_b90"] {
        let s = signal(n);
        assert!(
            s["measured"].is_array() && s["quasi_static"].is_array(),
            "{s}"
        );
        let (e, q) = (
            s["error"]["rmse"].as_f64().unwrap(),
            s["quasi_static_error"]["rmse"].as_f64().unwrap(),
        );
        assert!(e < q, "{n}: combustion model rmse {e} vs quasi-static {q}");
    }
    let nox = signal("nox");
    eprintln!(
        "vsensor load step with the combustion model: integrated NOx error {} vs quasi-static {}",
        nox["error"]["integral_relative_error"],
        nox["quasi_static_error"]["integral_relative_error"]
    );
    assert!(nox["error"]["rmse"].is_number());
    // refused: an unknown combustion model id, and a model without burn positions
    for (cm, status) in [(json!("mdl_nope"), 404), (json!(mid), 422)] {
        let (st, e) = post_json(
            &p,
            "/api/v1/jobs",
            &json!({"kind": "vsensor", "datasets": [step],
                    "params": {"model": mid, "combustion_model": cm, "engine": "light_duty"}}),
        )
        .await;
        assert_eq!(
            (st, e["error"]["details"]["field"].as_str()),
            (status, Some("params.combustion_model")),
            "{e}"
        );
    }
    // the typed gRPC field
    {
        use calib_proto as pb;
        let mut c = grpc_client(&p).await;
        let r = grpc_run(
            &p,
            &mut c,
            pb::JobSpec {
                datasets: vec![step.as_str().unwrap().to_string()],
                seed: None,
                params: Some(pb::job_spec::Params::Vsensor(pb::VsensorParams {
                    model: mid.to_string(),
                    combustion_model: Some(cmid.to_string()),
                    engine: Some("light_duty".into()),
                    ..Default::default()
                })),
                sweep: None,
            },
        )
        .await;
        let Some(pb::job_result::Summary::Vsensor(v)) = r.summary else {
            panic!("no vsensor summary")
        };
        assert!(v.integral_relative_error.contains_key("phi_b50"), "{v:?}");
        let m = c
            .create_model(pb::NewModel {
                name: "grpc combustion".into(),
                qss_job: cqss_job.clone(),
                phi_b50: Some(pb::FormulaSource {
                    sr_job: burn[0].clone(),
                    dataset: 0,
                }),
                phi_b90: Some(pb::FormulaSource {
                    sr_job: burn[1].clone(),
                    dataset: 0,
                }),
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        let spec: Value = serde_json::from_str(&m.spec_json).unwrap();
        assert!(
            spec["phi_b50"].is_object() && spec["phi_b90"].is_object() && spec["nox"].is_null(),
            "{spec}"
        );
        let e = c
            .submit_job(pb::JobSpec {
                datasets: vec![step.as_str().unwrap().to_string()],
                seed: None,
                params: Some(pb::job_spec::Params::Vsensor(pb::VsensorParams {
                    model: mid.to_string(),
                    combustion_model: Some("mdl_nope".into()),
                    engine: Some("light_duty".into()),
                    ..Default::default()
                })),
                sweep: None,
            })
            .await
            .unwrap_err();
        assert_eq!(e.code(), tonic::Code::NotFound);
        assert!(
            e.message().contains("params.combustion_model"),
            "{}",
            e.message()
        );
    }

    let sim = run(
        &p,
        json!({"kind": "simulate", "params": {"engine": "light_duty", "speed": 2250, "duration": 2, "output_rate": 20,
               "ecu": {"load_torque": {"t": [0, 0.5], "v": [90, 350], "interp": "hold"}}}}),
    )
    .await;
    let totals = &sim["totals"];
    assert!(
        totals["m_f"].as_f64().unwrap() > 1.0 && totals["m_nox"].as_f64().unwrap() > 0.0,
        "{totals}"
    );
    assert_eq!(
        sim["t"].as_array().unwrap().len(),
        sim["series"]["p_2"].as_array().unwrap().len()
    );

    // Optimal control over gRPC with typed params (a coarse grid and few iterations).
    {
        use calib_proto as pb;
        let mut c = grpc_client(&p).await;
        let r = grpc_run(
            &p,
            &mut c,
            pb::JobSpec {
                datasets: vec![],
                seed: Some(1),
                params: Some(pb::job_spec::Params::Optimize(pb::OptimizeParams {
                    case: Some("load_step".into()),
                    inputs: vec!["u_vtg".into(), "u_egr".into()],
                    grid: Some(0.5),
                    max_iterations: Some(2),
                    emission_model: Some("ground_truth".into()),
                    extra_json: r#"{"grids": [0.5]}"#.into(),
                    ..Default::default()
                })),
                sweep: None,
            },
        )
        .await;
        let Some(pb::job_result::Summary::Optimize(o)) = r.summary else {
            panic!("no optimize summary")
        };
        assert!(o.optimized_cost <= o.reference_cost, "{o:?}");
        assert!(o.percent_of_reference.contains_key("m_pm"), "{o:?}");
    }

    // A bad trajectory is refused with its field path.
    let (st, e) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "simulate", "params": {"speed": 2000, "duration": 1, "inputs": {"u_egr": {"t": [0, 1], "v": [0.2, 1.5]}, "torque": 100}}}),
    )
    .await;
    assert_eq!(st, 422, "{e}");
    assert_eq!(e["error"]["details"]["field"], "params.inputs.u_egr.v[1]");
}

#[tokio::test]
async fn the_testbench_cli_writes_csv_and_metadata_that_upload_as_is() {
    let dir = TempDir::new("tbcli");
    let out = dir.0.join("sets");
    let st = std::process::Command::new(BIN)
        .args([
            "testbench",
            "--out",
            out.to_str().unwrap(),
            "--engine",
            "light_duty",
            "--no-transients",
        ])
        .stderr(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let csv = std::fs::read(out.join("light_duty_static.csv")).unwrap();
    let meta: Value =
        serde_json::from_slice(&std::fs::read(out.join("light_duty_static.meta.json")).unwrap())
            .unwrap();
    assert_eq!(meta["kind"], "static");
    let p = Proc::serve(&dir.db(), &["--no-worker"]);
    let q = format!(
        "name=cli&kind=static&meta={}",
        urlencode(&meta["meta"].to_string())
    );
    let (st, ds) = upload(&p, &q, &csv).await;
    assert_eq!(st, 201, "{ds}");
    assert!(ds["rows"].as_u64().unwrap() > 250);
}

fn urlencode(s: &str) -> String {
    s.bytes()
        .map(|b| {
            if b.is_ascii_alphanumeric() || b"-_.~".contains(&b) {
                (b as char).to_string()
            } else {
                format!("%{b:02X}")
            }
        })
        .collect()
}

/// A model is built by the worker's rules: the base maps kept are those of the variables the
/// formulas use, and a used variable without a base map in the qss job is refused at the
/// output's field (over REST and gRPC alike).
#[tokio::test]
async fn a_model_keeps_the_maps_its_formulas_use_and_refuses_a_missing_one() {
    let dir = TempDir::new("model-maps");
    let p = Proc::serve(&dir.db(), &[]);
    let ds = bench_static(&p).await;
    let (qss_all, qss) = run_id(&p, json!({"kind": "qss", "datasets": [ds["id"]]})).await;
    let derived = qss["produced_datasets"][0]["id"].clone();
    let (qss_p2, _) = run_id(
        &p,
        json!({"kind": "qss", "datasets": [ds["id"]], "params": {"candidates": ["p_2"]}}),
    )
    .await;
    let (sr_job, _) = run_id(
        &p,
        json!({"kind": "sr", "datasets": [derived], "seed": 1,
               "params": {"target": "gamma_nox", "inputs": ["gamma_p_2", "gamma_u_soi"],
                          "formula": "k1 * gamma_u_soi"}}),
    )
    .await;

    let (st, m) = post_json(
        &p,
        "/api/v1/models",
        &json!({"name": "soi", "qss_job": qss_all, "nox": {"sr_job": sr_job}}),
    )
    .await;
    assert_eq!(st, 201, "{m}");
    let maps: Vec<&str> = m["spec"]["maps"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["column"].as_str().unwrap())
        .collect();
    assert_eq!(maps, ["u_soi"], "only the used input's map: {m}");

    let body = json!({"name": "soi", "qss_job": qss_p2, "nox": {"sr_job": sr_job}});
    let (st, e) = post_json(&p, "/api/v1/models", &body).await;
    assert_eq!(st, 422, "{e}");
    assert_eq!(e["error"]["code"], "invalid_spec", "{e}");
    assert_eq!(e["error"]["details"]["field"], "nox", "{e}");
    assert_eq!(
        e["error"]["message"], "nox: the qss result has no base map of `u_soi`",
        "{e}"
    );

    use calib_proto as pb;
    let mut c = grpc_client(&p).await;
    let e = c
        .create_model(pb::NewModel {
            name: "soi".into(),
            qss_job: qss_p2,
            nox: Some(pb::FormulaSource { sr_job, dataset: 0 }),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::InvalidArgument);
    assert_eq!(
        e.message(),
        "nox: the qss result has no base map of `u_soi` [field nox]"
    );
}

/// The thesis's PM chain through the service (5.8), (5.12), 6.3: qss on both engines' static
/// sets, sr for gamma_PM over c_m, p_mf, gamma_m_air, gamma_p_f and gamma_phi_B90 at the
/// default budget on both derived tables (one structure, parameters per engine, Sec. 5.5), the
/// light-duty model from its qss job and its parameters, and the model as a virtual sensor on
/// the light-duty load step at 2250 rpm: its integrated PM error is at most half the
/// quasi-static one (base maps alone).
#[tokio::test]
async fn the_pm_virtual_sensor_with_the_thesis_inputs_halves_the_quasi_static_error() {
    let dir = TempDir::new("pm-chain");
    let p = Proc::serve_with_demo(&dir.db());
    let demo = demo_datasets(&p).await;
    let id_of = |name: &str| demo[name].clone();
    let light = id_of("light_duty static");
    let heavy = id_of("heavy_duty static");
    let step = id_of("light_duty load step 20-80 % at 2250 rpm");
    // One qss job per engine; the sr structure is shared, its parameters per engine (5.5).
    let mut qss_jobs = vec![];
    let mut derived = vec![];
    for ds in [&light, &heavy] {
        let (job, qss) = run_id(
            &p,
            json!({"kind": "qss", "datasets": [ds], "params": {"outputs": ["nox", "pm", "phi_b90"]}}),
        )
        .await;
        qss_jobs.push(job);
        derived.push(qss["produced_datasets"][0]["id"].clone());
    }
    let qss_job = &qss_jobs[0];
    let (sr_job, sr) = run_id(
        &p,
        json!({"kind": "sr", "datasets": derived, "seed": 1,
               "params": {"target": "gamma_pm",
                          "inputs": ["c_m", "p_mf", "gamma_m_air", "gamma_p_f", "gamma_phi_b90"]}}),
    )
    .await;
    let (st, m) = post_json(
        &p,
        "/api/v1/models",
        &json!({"name": "ld pm", "qss_job": qss_job, "pm": {"sr_job": sr_job}}),
    )
    .await;
    assert_eq!(st, 201, "{m}");
    let vs = run(
        &p,
        json!({"kind": "vsensor", "datasets": [step], "params": {"model": m["id"], "engine": "light_duty"}}),
    )
    .await;
    let pm = vs["signals"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == "pm")
        .expect("a pm signal")
        .clone();
    let (model, qs) = (
        pm["error"]["integral_relative_error"].as_f64().unwrap(),
        pm["quasi_static_error"]["integral_relative_error"]
            .as_f64()
            .unwrap(),
    );
    eprintln!(
        "PM chain: {} (validation R2 {}); integrated PM error {model} vs quasi-static {qs}, ratio {}",
        sr["formula"]["text"],
        sr["datasets"][0]["validation"]["r2"],
        model.abs() / qs.abs()
    );
    assert!(
        model.abs() <= 0.5 * qs.abs(),
        "integrated PM error {model} vs quasi-static {qs}"
    );
}
