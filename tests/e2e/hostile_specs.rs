//! A bounded abuse suite for job submission: seeded random specs of every kind with hostile
//! values (huge and negative numbers, wrong types, deep and long formulas, unknown fields,
//! long strings) over REST and gRPC. Zero 5xx, zero panics in the log, the process alive, and
//! every job that was accepted ends (a short `--max-job-seconds` keeps the suite bounded).

use std::time::{Duration, Instant};

use calib_worker::rng::Rng;
use serde_json::{Value, json};

use crate::util::*;

const KINDS: [&str; 9] = [
    "qss",
    "ivs",
    "sr",
    "simulate",
    "testbench",
    "vsensor",
    "optimize",
    "spin",
    "warp",
];

/// Parameter names each kind takes, and a few it does not.
const KEYS: [&str; 28] = [
    "target",
    "inputs",
    "formula",
    "population",
    "generations",
    "max_nodes",
    "max_params",
    "initial_max_depth",
    "local_search_iterations",
    "train_fraction",
    "time_limit_s",
    "lags",
    "n_desired",
    "hidden_neurons",
    "restarts",
    "max_epochs",
    "outputs",
    "engine",
    "speed",
    "duration",
    "output_rate",
    "grid",
    "max_iterations",
    "window",
    "case",
    "seconds",
    "model",
    "no_such_field",
];

fn pick<'a, T>(rng: &mut Rng, xs: &'a [T]) -> &'a T {
    &xs[rng.below(xs.len())]
}

fn hostile_value(rng: &mut Rng, depth: usize) -> Value {
    match rng.below(if depth > 2 { 12 } else { 15 }) {
        0 => json!(0),
        1 => json!(-1),
        2 => json!(1_000_000_000_000_000_000u64),
        3 => json!(1e308),
        4 => json!(-0.0),
        5 => json!(u64::MAX),
        6 => json!(rng.range(-10.0, 10.0)),
        7 => json!("n_e"),
        8 => json!("x".repeat(100_000)),
        9 => json!(format!("{}n_e{}", "(".repeat(5000), ")".repeat(5000))),
        10 => json!(format!("{}n_e", "k1*".repeat(5000))),
        11 => json!("\u{202e}\0\u{feff}"),
        12 => Value::Array(
            (0..rng.below(5))
                .map(|_| hostile_value(rng, depth + 1))
                .collect(),
        ),
        13 => {
            let mut o = serde_json::Map::new();
            for _ in 0..rng.below(4) {
                o.insert(pick(rng, &KEYS).to_string(), hostile_value(rng, depth + 1));
            }
            Value::Object(o)
        }
        _ => json!(null),
    }
}

fn hostile_spec(rng: &mut Rng, ds: &str) -> Value {
    let mut params = serde_json::Map::new();
    for _ in 0..rng.below(6) {
        params.insert(pick(rng, &KEYS).to_string(), hostile_value(rng, 0));
    }
    if rng.below(2) == 0 {
        params.insert("target".into(), json!("nox"));
        params.insert("inputs".into(), json!(["n_e"]));
    }
    let datasets = match rng.below(4) {
        0 => json!([]),
        1 => json!(["ds_nope"]),
        2 => json!([ds, ds, ds, ds, ds, ds, ds, ds, ds]),
        _ => json!([ds]),
    };
    let mut spec = json!({"kind": pick(rng, &KINDS), "datasets": datasets, "params": params});
    if rng.below(3) == 0 {
        spec["seed"] = hostile_value(rng, 2);
    }
    spec
}

#[tokio::test]
async fn hostile_specs_get_clean_refusals_and_accepted_jobs_end() {
    let dir = TempDir::new("hostile-specs");
    let p = Proc::serve(&dir.db(), &["--max-job-seconds", "2"]);
    let (_, ds) = upload(
        &p,
        "name=s&kind=static&engine=light_duty",
        &qss_static_csv(),
    )
    .await;
    let ds = ds["id"].as_str().unwrap().to_string();
    let mut grpc = grpc_client(&p).await;
    let mut rng = Rng::new(12);
    let (mut accepted, mut refused) = (vec![], 0);
    for i in 0..300 {
        let spec = hostile_spec(&mut rng, &ds);
        if i % 3 == 0 {
            // gRPC's typed door: an sr or ivs spec whose other parameters come as REST JSON.
            let extra = spec["params"].to_string();
            let params = if rng.below(2) == 0 {
                calib_proto::job_spec::Params::Sr(calib_proto::SrParams {
                    target: "nox".into(),
                    inputs: vec!["n_e".into()],
                    extra_json: extra,
                    ..Default::default()
                })
            } else {
                calib_proto::job_spec::Params::Ivs(calib_proto::IvsParams {
                    target: "nox".into(),
                    extra_json: extra,
                    ..Default::default()
                })
            };
            let r = grpc
                .submit_job(calib_proto::JobSpec {
                    datasets: vec![ds.clone()],
                    seed: Some(1),
                    params: Some(params),
                    sweep: None,
                })
                .await;
            match r {
                Ok(j) => accepted.push(j.into_inner().id),
                Err(s) => {
                    assert!(
                        !matches!(s.code(), tonic::Code::Internal | tonic::Code::Unknown),
                        "{spec}: {s:?}"
                    );
                    assert!(
                        s.message().len() < 4096,
                        "a bounded message: {}",
                        s.message().len()
                    );
                    refused += 1;
                }
            }
            continue;
        }
        let (st, body) = post_json(&p, "/api/v1/jobs", &spec).await;
        assert!(st < 500, "{st} for {spec}: {body}");
        if st == 202 {
            accepted.push(body["id"].as_str().unwrap().to_string());
        } else {
            assert!(body["error"]["code"].is_string(), "{st} {body}");
            let text = body.to_string();
            assert!(
                text.len() < 4096,
                "a refusal quotes a bounded prefix: {st} {}",
                &text[..600]
            );
            refused += 1;
        }
    }
    eprintln!(
        "hostile specs: {} accepted, {refused} refused",
        accepted.len()
    );
    assert!(
        refused > 150,
        "the generator should mostly produce refusals"
    );
    let deadline = Instant::now() + Duration::from_secs(240);
    for id in &accepted {
        let left = deadline.saturating_duration_since(Instant::now());
        let j = wait_state(&p, id, &["succeeded", "failed", "cancelled"], left).await;
        assert!(
            j["error"].as_str().is_none_or(|e| !e.contains("panicked")),
            "{j}"
        );
    }
    let (st, _) = get_json(&p, "/healthz").await;
    assert_eq!(st, 200);
    let log = p.log.lock().unwrap().clone();
    assert!(!log.contains("panicked"), "a panic in the log:\n{log}");
}
