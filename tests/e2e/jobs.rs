use std::time::{Duration, Instant};

use futures_util::StreamExt;
use serde_json::{Value, json};

use crate::util::*;

crate::on_both_backends!(
    queued_job_cancels_at_once_and_guards_its_dataset,
    running_job_streams_progress_resumes_and_cancels_within_a_second,
    a_job_that_fails_for_its_own_reason_fails_once,
    qss_job_produces_a_derived_dataset_and_base_maps,
    a_panicking_job_fails_alone_with_its_message,
);

async fn dataset(p: &Proc) -> String {
    let (_, ds) = upload(p, "name=s&kind=static&engine=light_duty", &qss_static_csv()).await;
    ds["id"].as_str().unwrap().to_string()
}

#[tokio::test]
async fn spec_refusals_carry_the_field_path() {
    let dir = TempDir::new("spec");
    let p = Proc::serve(&dir.db(), &["--no-worker"]);
    let ds = dataset(&p).await;
    let cases = vec![
        (
            json!({"kind": "qss", "datasets": [ds], "params": {"bogus": 1}}),
            422,
            "params.bogus",
        ),
        (
            json!({"kind": "qss", "datasets": [ds], "params": {"outputs": "nox"}}),
            422,
            "params.outputs",
        ),
        (json!({"kind": "warp", "datasets": [ds]}), 422, "kind"),
        (
            json!({"kind": "qss", "datasets": [ds], "colour": "red"}),
            422,
            "colour",
        ),
        (json!({"kind": "qss", "datasets": []}), 422, "datasets"),
        (
            json!({"kind": "qss", "datasets": [ds], "seed": -1}),
            422,
            "seed",
        ),
        (
            json!({"kind": "spin", "params": {"seconds": 1e6}}),
            422,
            "params.seconds",
        ),
        (json!({"kind": "spin", "params": {}}), 422, "params"),
        (
            json!({"kind": "qss", "datasets": ["ds_nope"]}),
            404,
            "datasets[0]",
        ),
        (json!([1, 2]), 422, "."),
    ];
    for (body, status, field) in cases {
        let (st, e) = post_json(&p, "/api/v1/jobs", &body).await;
        assert_eq!(st, status, "{body}: {e}");
        assert_eq!(e["error"]["details"]["field"], field, "{body}: {e}");
    }
    let (_, e) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "qss", "datasets": ["ds_nope"]}),
    )
    .await;
    assert_eq!(e["error"]["details"]["id"], "ds_nope");
    let r = client()
        .post(p.url("/api/v1/jobs"))
        .header("content-type", "application/json")
        .body("{not json")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 400);
    // A spec must say it is JSON (a cross-site form cannot).
    let r = client()
        .post(p.url("/api/v1/jobs"))
        .body(r#"{"kind":"spin","params":{"seconds":0.1}}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 415);
    let (_, jobs) = get_json(&p, "/api/v1/jobs").await;
    assert_eq!(
        jobs["jobs"].as_array().unwrap().len(),
        0,
        "refused specs queue nothing"
    );
}

async fn queued_job_cancels_at_once_and_guards_its_dataset(backend: Backend) {
    let dir = TempDir::new("queued");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let p = Proc::serve(&db, &["--no-worker"]);
    let ds = dataset(&p).await;
    let (st, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "qss", "datasets": [ds]}),
    )
    .await;
    assert_eq!((st, job["state"].as_str()), (202, Some("queued")));
    let id = job["id"].as_str().unwrap();
    let r = client()
        .delete(p.url(&format!("/api/v1/datasets/{ds}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 409);
    let e: Value = r.json().await.unwrap();
    assert_eq!(e["error"]["details"]["jobs"], json!([id]));
    let (st, _) = get_json(&p, &format!("/api/v1/jobs/{id}/result")).await;
    assert_eq!(st, 409);
    let (st, j) = post_json(&p, &format!("/api/v1/jobs/{id}/cancel"), &json!({})).await;
    assert_eq!((st, j["state"].as_str()), (202, Some("cancelled")));
    let (st, _) = post_json(&p, &format!("/api/v1/jobs/{id}/cancel"), &json!({})).await;
    assert_eq!(st, 409, "an ended job cannot be cancelled");
    let (st, _) = post_json(&p, "/api/v1/jobs/job_nope/cancel", &json!({})).await;
    assert_eq!(st, 404);
    let r = client()
        .delete(p.url(&format!("/api/v1/datasets/{ds}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 204);
    // Filters.
    let (_, l) = get_json(&p, "/api/v1/jobs?state=cancelled&kind=qss").await;
    assert_eq!(l["jobs"].as_array().unwrap().len(), 1);
    let (_, l) = get_json(&p, "/api/v1/jobs?state=queued").await;
    assert_eq!(l["jobs"].as_array().unwrap().len(), 0);
}

/// Reads an SSE stream to its end: (id, event, data) triples.
pub async fn read_sse(url: &str, last_event_id: Option<u64>) -> Vec<(u64, String, Value)> {
    let mut req = client().get(url);
    if let Some(l) = last_event_id {
        req = req.header("Last-Event-ID", l.to_string());
    }
    let resp = req.send().await.unwrap();
    assert_eq!(resp.status().as_u16(), 200);
    let mut body = resp.bytes_stream();
    let mut buf = String::new();
    while let Some(chunk) = body.next().await {
        buf.push_str(std::str::from_utf8(&chunk.unwrap()).unwrap());
    }
    buf.split("\n\n")
        .filter_map(|block| {
            let (mut id, mut ev, mut data) = (None, None, None);
            for line in block.lines() {
                if let Some(v) = line.strip_prefix("id: ") {
                    id = v.parse().ok();
                } else if let Some(v) = line.strip_prefix("event: ") {
                    ev = Some(v.to_string());
                } else if let Some(v) = line.strip_prefix("data: ") {
                    data = serde_json::from_str(v).ok();
                }
            }
            Some((id?, ev?, data?))
        })
        .collect()
}

async fn running_job_streams_progress_resumes_and_cancels_within_a_second(backend: Backend) {
    let dir = TempDir::new("sse");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let p = Proc::serve(&db, &[]);
    let (_, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 1.2}}),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    let events = read_sse(&p.url(&format!("/api/v1/jobs/{id}/events")), None).await;
    let (last, rest) = events.split_last().unwrap();
    assert_eq!(
        (last.1.as_str(), last.2["state"].as_str()),
        ("state", Some("succeeded"))
    );
    assert!(
        rest.len() >= 3,
        "progress events a few times a second: {events:?}"
    );
    assert!(
        rest.iter()
            .all(|e| e.1 == "progress" && e.2["phase"] == "spinning")
    );
    assert!(
        events.windows(2).all(|w| w[1].0 == w[0].0 + 1),
        "ids are consecutive"
    );
    assert!(
        rest.len() <= 12,
        "at most a few reports per second: {}",
        rest.len()
    );
    // Resume after the second event: the rest of the stream, exactly.
    let resumed = read_sse(
        &p.url(&format!("/api/v1/jobs/{id}/events")),
        Some(events[1].0),
    )
    .await;
    assert_eq!(
        resumed.iter().map(|e| e.0).collect::<Vec<_>>(),
        events[2..].iter().map(|e| e.0).collect::<Vec<_>>()
    );
    let (st, r) = get_json(&p, &format!("/api/v1/jobs/{id}/result")).await;
    assert_eq!((st, r["spun_seconds"].as_f64()), (200, Some(1.2)));

    // Cancel a long one while it runs.
    let (_, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 60}}),
    )
    .await;
    let id = job["id"].as_str().unwrap().to_string();
    wait_state(&p, &id, &["running"], Duration::from_secs(10)).await;
    let t = Instant::now();
    let (st, _) = post_json(&p, &format!("/api/v1/jobs/{id}/cancel"), &json!({})).await;
    assert_eq!(st, 202);
    let j = wait_state(&p, &id, &["cancelled"], Duration::from_secs(5)).await;
    assert!(
        t.elapsed() < Duration::from_secs(1),
        "cancel took {:?}",
        t.elapsed()
    );
    assert!(j["finished_at"].is_string());
}

async fn a_job_that_fails_for_its_own_reason_fails_once(backend: Backend) {
    let dir = TempDir::new("fail");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let p = Proc::serve(&db, &[]);
    let (_, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 0.1, "fail": "diverged"}}),
    )
    .await;
    let id = job["id"].as_str().unwrap();
    let j = wait_state(&p, id, &["failed"], Duration::from_secs(10)).await;
    assert_eq!(
        (j["error"].as_str(), j["attempts"].as_u64()),
        (Some("diverged"), Some(1))
    );
    tokio::time::sleep(Duration::from_millis(600)).await;
    let (_, j) = get_json(&p, &format!("/api/v1/jobs/{id}")).await;
    assert_eq!(
        (j["state"].as_str(), j["attempts"].as_u64()),
        (Some("failed"), Some(1)),
        "not retried"
    );
    let (st, e) = get_json(&p, &format!("/api/v1/jobs/{id}/result")).await;
    assert_eq!(
        (st, e["error"]["details"]["state"].as_str()),
        (409, Some("failed"))
    );
}

#[tokio::test]
async fn openapi_lists_every_route() {
    let dir = TempDir::new("openapi");
    let p = Proc::serve(&dir.db(), &["--no-worker"]);
    let (_, doc) = get_json(&p, "/api/v1/openapi.json").await;
    let paths = doc["paths"].as_object().unwrap();
    let expect = [
        ("/healthz", "get"),
        ("/api/v1/openapi.json", "get"),
        ("/api/v1/datasets", "post"),
        ("/api/v1/datasets", "get"),
        ("/api/v1/datasets/{id}", "get"),
        ("/api/v1/datasets/{id}", "delete"),
        ("/api/v1/datasets/{id}/csv", "get"),
        ("/api/v1/jobs", "post"),
        ("/api/v1/jobs", "get"),
        ("/api/v1/jobs/{id}", "get"),
        ("/api/v1/jobs/{id}/events", "get"),
        ("/api/v1/jobs/{id}/result", "get"),
        ("/api/v1/jobs/{id}/cancel", "post"),
        ("/api/v1/jobs/{id}/predict", "post"),
        ("/api/v1/jobs/{id}/base_maps", "get"),
        ("/api/v1/models/{id}/code", "get"),
    ];
    for (path, method) in expect {
        assert!(
            paths.get(path).and_then(|p| p.get(method)).is_some(),
            "{method} {path} missing from the OpenAPI document"
        );
    }
    // Every operation has its own id (generators name client methods by them).
    let mut ids: Vec<&str> = paths
        .values()
        .flat_map(|ops| ops.as_object().unwrap().values())
        .map(|op| op["operationId"].as_str().expect("an operationId"))
        .collect();
    let n = ids.len();
    ids.sort_unstable();
    ids.dedup();
    assert_eq!(ids.len(), n, "duplicate operation ids: {ids:?}");
    // Every POST says what it takes; every job kind's params schema (derived from the worker's
    // types) is in the components, and the job spec is a union discriminated by `kind`.
    for (path, ops) in paths {
        if let Some(post) = ops.get("post") {
            let content = post["requestBody"]["content"].as_object();
            assert!(
                content
                    .is_some_and(|c| !c.is_empty() && c.values().all(|m| m["schema"].is_object())),
                "POST {path} has no requestBody schema: {post}"
            );
        }
    }
    let (_, kinds) = get_json(&p, "/api/v1/kinds").await;
    let schemas = doc["components"]["schemas"]
        .as_object()
        .expect("components.schemas");
    let mapping = &doc["components"]["schemas"]["JobSpec"]["discriminator"]["mapping"];
    for k in kinds["kinds"].as_array().unwrap() {
        let kind = k["kind"].as_str().unwrap();
        let name = format!("{}{}Params", kind[..1].to_ascii_uppercase(), &kind[1..]);
        let component = schemas
            .get(&name)
            .unwrap_or_else(|| panic!("{name} not in the components"));
        assert_eq!(
            component["properties"]
                .as_object()
                .map(|o| o.keys().collect::<Vec<_>>()),
            k["params"]["properties"]
                .as_object()
                .map(|o| o.keys().collect::<Vec<_>>()),
            "{name}: the component and GET /api/v1/kinds differ"
        );
        let variant = mapping[kind]
            .as_str()
            .unwrap_or_else(|| panic!("JobSpec has no `{kind}` variant"));
        let variant = &schemas[variant.trim_start_matches("#/components/schemas/")];
        assert_eq!(
            variant["properties"]["params"]["$ref"],
            format!("#/components/schemas/{name}")
        );
    }
    assert_eq!(
        doc["paths"]["/api/v1/jobs"]["post"]["requestBody"]["content"]["application/json"]["schema"]
            ["$ref"],
        "#/components/schemas/JobSpec"
    );
    // Every response but a 204 says what it carries.
    for (path, ops) in paths {
        for (method, op) in ops.as_object().unwrap() {
            for (status, r) in op["responses"].as_object().unwrap() {
                if status != "204" {
                    assert!(
                        r["content"].is_object(),
                        "{method} {path} {status} has no content schema"
                    );
                }
            }
        }
    }
    // A result's schema is its kind's result type.
    let results = doc["paths"]["/api/v1/jobs/{id}/result"]["get"]["responses"]["200"]["content"]["application/json"]["schema"]["anyOf"]
        .as_array()
        .expect("the result schemas");
    assert_eq!(
        results.len(),
        kinds["kinds"].as_array().unwrap().len() + 1,
        "one result schema per kind, and a sweep's"
    );
    assert!(schemas.contains_key("QssResult") && schemas.contains_key("OptimizeResult"));
    // No reference points at a schema the document lacks.
    fn refs<'a>(v: &'a Value, out: &mut Vec<&'a str>) {
        match v {
            Value::Object(o) => o.iter().for_each(|(k, x)| match x {
                Value::String(s) if k == "$ref" => out.push(s),
                _ => refs(x, out),
            }),
            Value::Array(a) => a.iter().for_each(|x| refs(x, out)),
            _ => {}
        }
    }
    let mut all = vec![];
    refs(&doc, &mut all);
    for r in all {
        let name = r
            .strip_prefix("#/components/schemas/")
            .unwrap_or_else(|| panic!("ref {r}"));
        assert!(schemas.contains_key(name), "{r} points at no schema");
    }
    // The document is valid OpenAPI (openapi-spec-validator, which .ci/run installs).
    let file = dir.0.join("openapi.json");
    std::fs::write(&file, doc.to_string()).unwrap();
    let check = "import json, sys\ntry:\n    from openapi_spec_validator import validate\nexcept ImportError:\n    sys.exit(3)\nvalidate(json.load(open(sys.argv[1])))";
    python_check(check, &file, "the OpenAPI document is invalid");
    let (st, h) = get_json(&p, "/healthz").await;
    assert_eq!((st, h["status"].as_str()), (200, Some("ok")));
    let page = client()
        .get(p.url("/"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(page.contains("<title>calib"));
}

async fn qss_job_produces_a_derived_dataset_and_base_maps(backend: Backend) {
    let dir = TempDir::new("qss");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let p = Proc::serve(&db, &[]);
    let (_, ds) = upload(
        &p,
        "name=static&kind=static&engine=light_duty",
        &qss_static_csv(),
    )
    .await;
    let id = ds["id"].as_str().unwrap();
    // A candidate the dataset lacks: 422 naming the column.
    let (st, e) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "qss", "datasets": [id], "params": {"candidates": ["p_3"]}}),
    )
    .await;
    assert_eq!(
        (st, e["error"]["details"]["column"].as_str()),
        (422, Some("p_3")),
        "{e}"
    );
    assert_eq!(e["error"]["details"]["field"], "params.candidates[0]");

    let (st, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "qss", "datasets": [id], "params": {"candidates": ["p_2", "u_soi"]}}),
    )
    .await;
    assert_eq!(st, 202, "{job}");
    let jid = job["id"].as_str().unwrap();
    let j = wait_state(&p, jid, &["succeeded", "failed"], Duration::from_secs(30)).await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let (_, r) = get_json(&p, &format!("/api/v1/jobs/{jid}/result")).await;
    assert_eq!(r["base_rows"], 16);
    let derived = r["produced_datasets"][0]["id"].as_str().unwrap();
    let csv = client()
        .get(p.url(&format!("/api/v1/datasets/{derived}/csv")))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no {name} in {header:?}"))
    };
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let v1 = rows.iter().find(|r| r[col("point_id")] == "V1").unwrap();
    let v2 = rows.iter().find(|r| r[col("point_id")] == "V2").unwrap();
    let num = |r: &Vec<&str>, c: &str| r[col(c)].parse::<f64>().unwrap();
    // V1 sits on a base-map point: u0 is that point's value, so gamma_p2 = 1.2 and gamma_nox = 0.8.
    assert!((num(v1, "gamma_p_2") - 1.2).abs() < 1e-12);
    assert!((num(v1, "gamma_nox") - 0.8).abs() < 1e-12);
    // SOI shifted by +20 deg before the ratio: (2 + 20) / (-2 + 20).
    assert!((num(v2, "gamma_u_soi") - 22.0 / 18.0).abs() < 1e-12);
    assert!((num(v2, "gamma_nox") - 0.5).abs() < 1e-12);
    // (5.9): gamma_pm = (0.9 + 1) / (pm_0 + 1), pm_0 = 0.5 + 100 * 1.5e-3.
    assert!((num(v2, "gamma_pm") - 1.9 / 1.65).abs() < 1e-12);
}

/// A formula nested 6,000 deep (once a stack overflow in validation) or 12,001 nodes long
/// (once an abort of the compute thread, crash-looping the queue) is refused at
/// `params.formula` with the limit it breaks, and the service keeps serving.
#[tokio::test]
async fn deep_or_long_formulas_are_refused_and_the_service_lives() {
    let dir = TempDir::new("formula-bounds");
    let p = Proc::serve(&dir.db(), &[]);
    let ds = dataset(&p).await;
    let deep = format!("{}n_e{}", "(".repeat(6000), ")".repeat(6000));
    let long = format!("{}n_e", "k1*".repeat(6000));
    for (formula, says) in [
        (deep, "nests deeper than 256 levels"),
        (long, "more than 255 nodes"),
        (
            "n_e + n_e + n_e + n_e".to_string(),
            "more than params.max_nodes = 3",
        ),
    ] {
        let spec = json!({"kind": "sr", "datasets": [ds], "seed": 1, "params": {
            "target": "nox", "inputs": ["n_e"], "formula": formula, "max_nodes": if says.contains("max_nodes") { 3 } else { 25 }}});
        let (st, e) = post_json(&p, "/api/v1/jobs", &spec).await;
        assert_eq!(st, 422, "{e}");
        assert_eq!(e["error"]["details"]["field"], "params.formula", "{e}");
        let msg = e["error"]["message"].as_str().unwrap();
        assert!(msg.contains(says), "{msg}");
        assert!(msg.len() < 400, "the refusal quotes no formula: {msg}");
    }
    let (st, _) = get_json(&p, "/healthz").await;
    assert_eq!(st, 200);
    let (_, jobs) = get_json(&p, "/api/v1/jobs").await;
    assert_eq!(jobs["jobs"], json!([]), "refused specs queue nothing");
}

/// A job that panics fails alone with the panic's message; the job beside it succeeds.
async fn a_panicking_job_fails_alone_with_its_message(backend: Backend) {
    let dir = TempDir::new("panic");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let p = Proc::serve(&db, &["--max-jobs", "2"]);
    let (_, good) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 1.0}}),
    )
    .await;
    let (_, bad) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 0.2, "panic": "index out of bounds in a method"}}),
    )
    .await;
    let bad = wait_state(
        &p,
        bad["id"].as_str().unwrap(),
        &["failed", "succeeded"],
        Duration::from_secs(20),
    )
    .await;
    assert_eq!(bad["state"], "failed");
    let err = bad["error"].as_str().unwrap();
    assert!(
        err.contains("the job panicked: index out of bounds in a method"),
        "{err}"
    );
    let good = wait_state(
        &p,
        good["id"].as_str().unwrap(),
        &["failed", "succeeded"],
        Duration::from_secs(20),
    )
    .await;
    assert_eq!(good["state"], "succeeded", "{good}");
}

/// Jobs whose estimated memory or time exceed the server's limits are refused at submission
/// with the parameter that drives the size (the hostile sizes of the hardening issue).
#[tokio::test]
async fn oversized_jobs_are_refused_with_the_parameter_and_the_limit() {
    let dir = TempDir::new("limits");
    let p = Proc::serve(&dir.db(), &["--no-worker"]);
    let ds = dataset(&p).await;
    let sr = |extra: Value| {
        let mut params = json!({"target": "nox", "inputs": ["n_e"]});
        params
            .as_object_mut()
            .unwrap()
            .extend(extra.as_object().unwrap().clone());
        json!({"kind": "sr", "datasets": [ds], "seed": 1, "params": params})
    };
    for (spec, field, says) in [
        (
            sr(json!({"population": 1_000_000, "max_nodes": 255, "initial_max_depth": 16})),
            "params.population",
            "--max-job-memory",
        ),
        (
            sr(json!({"generations": 1_000_000, "population": 5000})),
            "params.generations",
            "--max-job-seconds",
        ),
        (
            json!({"kind": "simulate", "params": {"engine": "light_duty", "speed": 2250,
                   "duration": 3600, "output_rate": 500,
                   "ecu": {"load_torque": {"t": [0], "v": [100]}}}}),
            "params.output_rate",
            "--max-job-memory",
        ),
    ] {
        let (st, e) = post_json(&p, "/api/v1/jobs", &spec).await;
        assert_eq!(st, 422, "{e}");
        assert_eq!(e["error"]["details"]["field"], field, "{e}");
        let msg = e["error"]["message"].as_str().unwrap();
        assert!(msg.contains(says), "{msg}");
    }
    // The thesis-scale search is admitted.
    let (st, e) = post_json(
        &p,
        "/api/v1/jobs",
        &sr(json!({"population": 1000, "generations": 100})),
    )
    .await;
    assert_eq!(st, 202, "{e}");
}

/// Past `--max-job-seconds` a job fails with "exceeded N s": a method without a result so far
/// is cancelled (spin), sr stops at its next generation and keeps its best formula.
#[tokio::test]
async fn the_wall_clock_limit_fails_a_job_and_keeps_its_best_result() {
    let dir = TempDir::new("time-limit");
    let p = Proc::serve(&dir.db(), &["--max-job-seconds", "1"]);
    let (_, spin) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "spin", "params": {"seconds": 60}}),
    )
    .await;
    let start = Instant::now();
    let j = wait_state(
        &p,
        spin["id"].as_str().unwrap(),
        &["failed", "succeeded"],
        Duration::from_secs(20),
    )
    .await;
    assert_eq!(j["state"], "failed", "{j}");
    assert!(j["error"].as_str().unwrap().contains("exceeded 1 s"), "{j}");
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "{:?}",
        start.elapsed()
    );

    // 400 noisy rows: the search's cost is in its node evaluations, which the estimate counts
    // optimistically (2e9 per second and core; the search reaches about 4e8). Estimated at
    // 0.95 s on 2 threads, just inside the limit; it runs for about 2 s (16 generations took
    // 1.0 s on a quiet 2-core machine), so the limit stops it in mid-search.
    let mut rng = calib_worker::rng::Rng::new(5);
    let mut csv = String::from("x1,x2,y\n");
    for _ in 0..400 {
        let (a, b) = (rng.range(0.5, 2.0), rng.range(0.5, 2.0));
        let y = a * b.exp() / (1.0 + a) + 0.05 * rng.normal();
        csv.push_str(&format!("{a},{b},{y}\n"));
    }
    let (st, ds) = upload(&p, "name=noisy&kind=table", csv.as_bytes()).await;
    assert_eq!(st, 201, "{ds}");
    let (st, job) = post_json(
        &p,
        "/api/v1/jobs",
        &json!({"kind": "sr", "datasets": [ds["id"]], "seed": 1, "params": {
            "target": "y", "inputs": ["x1", "x2"], "population": 1000, "generations": 35}}),
    )
    .await;
    assert_eq!(st, 202, "{job}");
    let id = job["id"].as_str().unwrap();
    let j = wait_state(&p, id, &["failed", "succeeded"], Duration::from_secs(60)).await;
    assert_eq!(j["state"], "failed", "{j}");
    let err = j["error"].as_str().unwrap();
    assert!(
        err.contains("exceeded 1 s") && err.contains("best found in time"),
        "{err}"
    );
    let (st, r) = get_json(&p, &format!("/api/v1/jobs/{id}/result")).await;
    assert_eq!(st, 200, "{r}");
    assert_eq!(r["stop"], "time_limit", "{r}");
    assert!(
        r["formula"]["text"].as_str().is_some_and(|t| !t.is_empty()),
        "{r}"
    );
}

/// Real results (and the specs that made them) validate against the OpenAPI document's schemas
/// (python's jsonschema, which openapi-spec-validator brings along; skipped without it).
#[tokio::test]
async fn results_and_specs_validate_against_the_openapi_schemas() {
    let dir = TempDir::new("openapi-results");
    let p = Proc::serve(&dir.db(), &[]);
    let (_, doc) = get_json(&p, "/api/v1/openapi.json").await;
    let (_, uploaded) = upload(
        &p,
        "name=s&kind=static&engine=light_duty",
        &qss_static_csv(),
    )
    .await;
    let ds = uploaded["id"].as_str().unwrap().to_string();
    // The dataset views (upload answer, single and list views) as the routes send them; the
    // view schemas refuse properties they do not declare, so a field a route adds without its
    // view type fails here.
    let (_, one) = get_json(&p, &format!("/api/v1/datasets/{ds}")).await;
    let (_, all) = get_json(&p, "/api/v1/datasets").await;
    let mut cases = vec![
        json!({"schema": "Dataset", "value": uploaded}),
        json!({"schema": "Dataset", "value": one}),
        json!({"schema": "Dataset", "value": all["datasets"][0]}),
    ];
    let mut extra = one.clone();
    extra["undeclared"] = json!(1);
    cases.push(json!({"schema": "Dataset", "value": extra, "invalid": true}));
    let specs = [
        (
            "QssResult",
            json!({"kind": "qss", "datasets": [ds], "params": {"grid": 10}}),
        ),
        (
            "SimulateResult",
            json!({"kind": "simulate", "params": {"speed": 2000, "duration": 0.5, "output_rate": 20,
            "ecu": {"load_torque": {"t": [0, 0.2], "v": [100, 200], "interp": "hold"}}}}),
        ),
        (
            "SpinResult",
            json!({"kind": "spin", "params": {"seconds": 0.1}}),
        ),
    ];
    for (name, spec) in specs {
        let (st, job) = post_json(&p, "/api/v1/jobs", &spec).await;
        assert_eq!(st, 202, "{job}");
        let id = job["id"].as_str().unwrap();
        let done = wait_state(&p, id, &["succeeded", "failed"], Duration::from_secs(60)).await;
        assert_eq!(done["state"], "succeeded", "{done}");
        let (_, result) = get_json(&p, &format!("/api/v1/jobs/{id}/result")).await;
        cases.push(json!({"schema": name, "value": result}));
        cases.push(json!({"schema": "JobSpec", "value": spec}));
        cases.push(json!({"schema": "Job", "value": done}));
        // The serving process ran it, and the job says so.
        let by = done["claimed_by"].as_str().unwrap_or_default();
        assert!(
            by.contains(&format!(" pid={} ", p.child.id())) && by.contains(" host="),
            "{done}"
        );
        let mut extra = done.clone();
        extra["undeclared"] = json!(1);
        cases.push(json!({"schema": "Job", "value": extra, "invalid": true}));
    }
    // And a spec the server refuses is refused by the schema too.
    cases.push(json!({"schema": "JobSpec", "value": {"kind": "qss", "params": {"grid": 1}}, "invalid": true}));
    cases.push(json!({"schema": "JobSpec", "value": {"kind": "ivs", "params": {"target": "y", "nope": 1}}, "invalid": true}));
    assert_match_openapi(&doc, &dir, cases);
}
