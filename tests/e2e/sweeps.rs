//! Sweeps on a real port: sr over seeds and input subsets (given, or an ivs job's front) and
//! ivs over seeds on the demo data, the best checked against the children's own results;
//! cancel of the parent; a child cancelled on its own, reported in the parent's result.

use std::time::Duration;

use serde_json::{Value, json};

use crate::kinds::demo_datasets;
use crate::util::*;

crate::on_both_backends!(
    sweeps_of_sr_and_ivs_on_the_demo_data_report_the_best_child,
    cancel_of_a_sweep_cancels_its_children,
);

async fn submit(p: &Proc, spec: Value) -> String {
    let (st, j) = post_json(p, "/api/v1/jobs", &spec).await;
    assert_eq!(st, 202, "{j}");
    j["id"].as_str().unwrap().to_string()
}

async fn children(p: &Proc, parent: &str) -> Vec<Value> {
    let (st, list) = get_json(p, &format!("/api/v1/jobs?parent={parent}")).await;
    assert_eq!(st, 200, "{list}");
    list["jobs"].as_array().unwrap().clone()
}

/// Checks a finished sweep's result against its children's own records and results: every
/// child listed with its state, seed and inputs; an sr child's validation error and formula
/// those of its own result; the best the succeeded child of least validation error.
async fn check_against_children(p: &Proc, parent: &str) -> Value {
    let (st, r) = get_json(p, &format!("/api/v1/jobs/{parent}/result")).await;
    assert_eq!(st, 200, "{r}");
    let listed = children(p, parent).await;
    let reported = r["children"].as_array().unwrap();
    assert_eq!(reported.len(), listed.len());
    let mut best: Option<(f64, String)> = None;
    for (c, j) in reported.iter().zip(&listed) {
        assert_eq!(c["id"], j["id"]);
        assert_eq!(c["state"], j["state"]);
        assert_eq!(j["parent"], parent);
        if j["state"] != "succeeded" {
            assert!(r["failed"].as_array().unwrap().contains(&j["id"]), "{r}");
            continue;
        }
        let id = j["id"].as_str().unwrap();
        let (_, own) = get_json(p, &format!("/api/v1/jobs/{id}/result")).await;
        let v = match r["kind"].as_str().unwrap() {
            "sr" => {
                assert_eq!(c["formula"], own["formula"]["text"]);
                assert_eq!(c["inputs"], own["settings"]["inputs"]);
                own["validation_fitness"].as_f64().unwrap()
            }
            _ => {
                assert_eq!(c["inputs"], with_always_in(&own, &own["best"]["inputs"]));
                own["best"]["mse_sum"].as_f64().unwrap()
            }
        };
        assert_eq!(c["validation_error"].as_f64(), Some(v), "{c}");
        if best.as_ref().is_none_or(|(b, _)| v < *b) {
            best = Some((v, id.to_string()));
        }
    }
    let best = best.expect("a child succeeded").1;
    assert_eq!(r["best"], best.as_str(), "{r}");
    let marked: Vec<&Value> = reported.iter().filter(|c| c["best"] == true).collect();
    assert_eq!(marked.len(), 1);
    assert_eq!(marked[0]["id"], best.as_str());
    r
}

/// An ivs result's always-in columns, then `selected`.
fn with_always_in(ivs: &Value, selected: &Value) -> Value {
    let mut all = ivs["always_in"].as_array().unwrap().clone();
    all.extend(selected.as_array().unwrap().iter().cloned());
    Value::Array(all)
}

async fn sweeps_of_sr_and_ivs_on_the_demo_data_report_the_best_child(backend: Backend) {
    let dir = TempDir::new("sweeps");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let p = Proc::serve_with_demo(&db);
    let light = demo_datasets(&p).await["light_duty static"].clone();
    let qss = submit(&p, json!({"kind": "qss", "datasets": [light]})).await;
    wait_state(&p, &qss, &["succeeded"], Duration::from_secs(120)).await;
    let (_, q) = get_json(&p, &format!("/api/v1/jobs/{qss}/result")).await;
    let derived = q["produced_datasets"][0]["id"]
        .as_str()
        .unwrap()
        .to_string();

    // A subset naming a column the dataset lacks is refused at submission, at its field.
    let sr = |sweep: Value| {
        json!({"kind": "sr", "datasets": [derived], "sweep": sweep,
               "params": {"target": "gamma_nox", "population": 30, "generations": 3}})
    };
    let (st, e) = post_json(
        &p,
        "/api/v1/jobs",
        &sr(json!({"seeds": [1, 2], "inputs": [["gamma_x_o2"], ["gamma_phi_b50", "no_such"]]})),
    )
    .await;
    assert_eq!(st, 422, "{e}");
    assert_eq!(e["error"]["details"]["field"], "sweep.inputs[1][1]", "{e}");
    let (st, e) = post_json(&p, "/api/v1/jobs", &sr(json!({"seeds": [1, 1]}))).await;
    assert_eq!(
        (st, e["error"]["details"]["field"].as_str()),
        (422, Some("sweep.seeds[1]")),
        "{e}"
    );
    let (_, none) = get_json(&p, "/api/v1/jobs?kind=sweep").await;
    assert!(
        none["jobs"].as_array().unwrap().is_empty(),
        "refused sweeps queue nothing"
    );

    // sr over 2 seeds x 2 subsets.
    let parent = submit(
        &p,
        sr(json!({"seeds": [1, 2], "inputs": [["gamma_x_o2"], ["gamma_x_o2", "gamma_phi_b50"]]})),
    )
    .await;
    let (_, pj) = get_json(&p, &format!("/api/v1/jobs/{parent}")).await;
    assert_eq!(
        (pj["kind"].as_str(), pj["parent"].as_str()),
        (Some("sweep"), None)
    );
    let kids = children(&p, &parent).await;
    let plan: Vec<(Value, Value)> = kids
        .iter()
        .map(|k| (k["kind"].clone(), k["parent"].clone()))
        .collect();
    assert_eq!(plan, vec![(json!("sr"), json!(parent)); 4]);
    let j = wait_state(
        &p,
        &parent,
        &["succeeded", "failed", "cancelled"],
        Duration::from_secs(300),
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{j}");
    assert_eq!(j["progress"]["fraction"], 1.0);
    let r = check_against_children(&p, &parent).await;
    let seeds_inputs: Vec<(u64, Value)> = r["children"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| (c["seed"].as_u64().unwrap(), c["inputs"].clone()))
        .collect();
    assert_eq!(
        seeds_inputs,
        [
            (1, json!(["gamma_x_o2"])),
            (2, json!(["gamma_x_o2"])),
            (1, json!(["gamma_x_o2", "gamma_phi_b50"])),
            (2, json!(["gamma_x_o2", "gamma_phi_b50"])),
        ]
    );
    assert_eq!(
        (
            r["succeeded"].as_u64(),
            r["failed"].as_array().map(Vec::len)
        ),
        (Some(4), Some(0))
    );

    // ivs over 2 seeds, then sr over each size-1 and size-2 subset of the best ivs child's front.
    let ivs = submit(
        &p,
        json!({"kind": "ivs", "datasets": [derived], "sweep": {"seeds": [3, 4]},
               "params": {"target": "gamma_nox", "candidates": ["gamma_x_o2", "gamma_phi_b50", "gamma_p_f"],
                          "population": 8, "generations": 2, "n_desired": 2, "restarts": 1}}),
    )
    .await;
    let j = wait_state(
        &p,
        &ivs,
        &["succeeded", "failed", "cancelled"],
        Duration::from_secs(300),
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let r = check_against_children(&p, &ivs).await;
    let best_ivs = r["best"].as_str().unwrap().to_string();
    let (_, front) = get_json(&p, &format!("/api/v1/jobs/{best_ivs}/result")).await;
    let mut expected: Vec<Value> = vec![];
    for size in front["front"].as_array().unwrap() {
        if [1, 2].contains(&size["size"].as_u64().unwrap()) {
            expected.push(with_always_in(&front, &size["entries"][0]["inputs"]));
        }
    }
    let from_front = submit(
        &p,
        sr(json!({"seeds": [1], "ivs_front": {"job": best_ivs, "sizes": [1, 2]}})),
    )
    .await;
    assert_eq!(children(&p, &from_front).await.len(), expected.len());
    let j = wait_state(
        &p,
        &from_front,
        &["succeeded", "failed", "cancelled"],
        Duration::from_secs(300),
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let r = check_against_children(&p, &from_front).await;
    let got: Vec<Value> = r["children"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["inputs"].clone())
        .collect();
    assert_eq!(
        got, expected,
        "one sr child per front subset, always-in columns first"
    );
    for (sweep, status, field) in [
        (
            json!({"seeds": [1, 2], "ivs_front": {"job": best_ivs, "sizes": [99]}}),
            422,
            "sweep.ivs_front",
        ),
        (
            json!({"seeds": [1, 2], "ivs_front": {"job": "job_nope"}}),
            404,
            "sweep.ivs_front.job",
        ),
        (json!({"seeds": [1, 2], "nope": 1}), 422, "sweep.nope"),
        (json!(5), 422, "sweep"),
        (
            json!({"seeds": [1, 2], "inputs": [["gamma_x_o2"], []]}),
            422,
            "sweep.inputs[1]",
        ),
    ] {
        let (st, e) = post_json(&p, "/api/v1/jobs", &sr(sweep.clone())).await;
        assert_eq!(
            (st, e["error"]["details"]["field"].as_str()),
            (status, Some(field)),
            "{sweep}: {e}"
        );
    }
    let mut on_qss = sr(json!({"seeds": [1, 2]}));
    on_qss["kind"] = json!("qss");
    on_qss["params"] = json!({});
    let (st, e) = post_json(&p, "/api/v1/jobs", &on_qss).await;
    assert_eq!(
        (st, e["error"]["details"]["field"].as_str()),
        (422, Some("sweep")),
        "{e}"
    );
    let mut ivs_subsets = sr(json!({"seeds": [1, 2], "inputs": [["gamma_x_o2"]]}));
    ivs_subsets["kind"] = json!("ivs");
    let (st, e) = post_json(&p, "/api/v1/jobs", &ivs_subsets).await;
    assert_eq!(
        (st, e["error"]["details"]["field"].as_str()),
        (422, Some("sweep.inputs")),
        "{e}"
    );
    let (st, e) = post_json(
        &p,
        "/api/v1/jobs",
        &sr(json!({"seeds": [1, 2], "ivs_front": {"job": qss}})),
    )
    .await;
    assert_eq!(
        (st, e["error"]["details"]["field"].as_str()),
        (422, Some("sweep.ivs_front.job")),
        "{e}"
    );

    // gRPC: the children name their parent and the list filters by it.
    let mut c = grpc_client(&p).await;
    let listed = c
        .list_jobs(calib_proto::ListJobsRequest {
            state: None,
            kind: None,
            parent: Some(parent.clone()),
        })
        .await
        .unwrap()
        .into_inner()
        .jobs;
    assert_eq!(listed.len(), 4);
    assert!(
        listed
            .iter()
            .all(|j| j.parent.as_deref() == Some(parent.as_str()))
    );
    let res = c
        .get_result(calib_proto::JobRef { id: parent.clone() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(res.kind, "sweep");
    let v: Value = serde_json::from_str(&res.result_json).unwrap();
    assert_eq!(v["children"].as_array().unwrap().len(), 4);
    let (st, _) = get_json(&p, "/api/v1/jobs?parent=job_nope").await;
    assert_eq!(st, 404);

    // The OpenAPI document says what the routes send and take.
    let (_, doc) = get_json(&p, "/api/v1/openapi.json").await;
    let (_, parent_view) = get_json(&p, &format!("/api/v1/jobs/{parent}")).await;
    let (_, sweep_result) = get_json(&p, &format!("/api/v1/jobs/{parent}/result")).await;
    let mut bad_sweep = sr(json!({"seeds": [1, 2]}));
    bad_sweep["params"]["inputs"] = json!(["gamma_x_o2"]);
    bad_sweep["sweep"]["nope"] = json!(1);
    // (The schema wants `params.inputs` as a single sr job does; a sweep's subsets replace it.)
    let with_inputs = |sweep: Value| {
        let mut v = sr(sweep);
        v["params"]["inputs"] = json!(["gamma_x_o2"]);
        v
    };
    let cases = vec![
        json!({"schema": "JobSpec", "value": with_inputs(json!({"seeds": [1, 2], "inputs": [["a"], ["b"]]}))}),
        json!({"schema": "JobSpec", "value": with_inputs(json!({"seeds": [1], "ivs_front": {"job": "j", "top": 2}}))}),
        json!({"schema": "JobSpec", "value": bad_sweep, "invalid": true}),
        json!({"schema": "Job", "value": parent_view}),
        json!({"schema": "Job", "value": children(&p, &parent).await[0]}),
        json!({"schema": "SweepResult", "value": sweep_result}),
    ];
    assert_match_openapi(&doc, &dir, cases);
}

/// A synthetic table for sr: y = 2 x1 + x2^2 on 40 rows.
pub fn xy_csv() -> Vec<u8> {
    let mut csv = String::from("x1,x2,y\n");
    for i in 0..40 {
        let (x1, x2) = (i as f64 / 10.0, ((i * 7) % 13) as f64 / 5.0);
        csv.push_str(&format!("{x1},{x2},{}\n", 2.0 * x1 + x2 * x2));
    }
    csv.into_bytes()
}

async fn cancel_of_a_sweep_cancels_its_children(backend: Backend) {
    let dir = TempDir::new("sweep-cancel");
    let Some(db) = dir.db_on(backend).await else {
        return;
    };
    let p = Proc::serve(&db, &["--max-jobs", "1"]);
    let (st, ds) = upload(&p, "name=xy&kind=table", &xy_csv()).await;
    assert_eq!(st, 201, "{ds}");
    let ds = ds["id"].as_str().unwrap();
    let long = |seeds: Value| {
        json!({"kind": "sr", "datasets": [ds], "sweep": {"seeds": seeds},
               "params": {"target": "y", "inputs": ["x1", "x2"], "population": 400, "generations": 100000}})
    };
    // Cancel of the parent: the running child stops, the queued ones never start.
    let parent = submit(&p, long(json!([1, 2, 3]))).await;
    let kids = children(&p, &parent).await;
    let first = kids[0]["id"].as_str().unwrap();
    wait_state(&p, first, &["running"], Duration::from_secs(30)).await;
    let (st, j) = post_json(&p, &format!("/api/v1/jobs/{parent}/cancel"), &json!({})).await;
    assert_eq!(st, 202, "{j}");
    let t = std::time::Instant::now();
    let j = wait_state(
        &p,
        &parent,
        &["cancelled", "succeeded", "failed"],
        Duration::from_secs(10),
    )
    .await;
    assert_eq!(j["state"], "cancelled", "{j}");
    eprintln!(
        "{backend:?}: sweep cancelled in {:.2} s",
        t.elapsed().as_secs_f64()
    );
    for k in children(&p, &parent).await {
        assert_eq!(k["state"], "cancelled", "{k}");
    }
    assert_eq!(
        children(&p, &parent).await[1]["attempts"],
        0,
        "a queued child never started"
    );
    let (st, r) = get_json(&p, &format!("/api/v1/jobs/{parent}/result")).await;
    assert_eq!(st, 200);
    assert_eq!(
        (
            r["succeeded"].as_u64(),
            r["failed"].as_array().map(Vec::len),
            &r["best"]
        ),
        (Some(0), Some(3), &Value::Null)
    );
    let (st, _) = post_json(&p, &format!("/api/v1/jobs/{parent}/cancel"), &json!({})).await;
    assert_eq!(st, 409, "an ended sweep");

    // Over gRPC: a typed Sweep, cancelled by CancelJob; a front of an unknown job is NOT_FOUND.
    use calib_proto as pb;
    let mut c = grpc_client(&p).await;
    let spec = |sweep: pb::Sweep| pb::JobSpec {
        datasets: vec![ds.to_string()],
        seed: None,
        params: Some(pb::job_spec::Params::Sr(pb::SrParams {
            target: "y".into(),
            inputs: vec!["x1".into()],
            population: Some(400),
            generations: Some(100_000),
            ..Default::default()
        })),
        sweep: Some(sweep),
    };
    let job = c
        .submit_job(spec(pb::Sweep {
            seeds: vec![1, 2],
            inputs: vec![
                pb::StringList {
                    values: vec!["x1".into()],
                },
                pb::StringList {
                    values: vec!["x1".into(), "x2".into()],
                },
            ],
            ivs_front: None,
        }))
        .await
        .unwrap()
        .into_inner();
    assert_eq!((job.kind.as_str(), job.parent.as_deref()), ("sweep", None));
    let kids = children(&p, &job.id).await;
    let plan: Vec<(u64, Value)> = kids.iter().map(|k| (0, k["kind"].clone())).collect();
    assert_eq!(plan.len(), 4, "2 subsets x 2 seeds");
    c.cancel_job(pb::JobRef { id: job.id.clone() })
        .await
        .unwrap();
    let j = wait_state(
        &p,
        &job.id,
        &["cancelled", "succeeded", "failed"],
        Duration::from_secs(10),
    )
    .await;
    assert_eq!(j["state"], "cancelled", "{j}");
    let e = c
        .submit_job(spec(pb::Sweep {
            seeds: vec![1, 2],
            inputs: vec![],
            ivs_front: Some(pb::IvsFrontSubsets {
                job: "job_nope".into(),
                top: Some(2),
                sizes: vec![1],
            }),
        }))
        .await
        .unwrap_err();
    assert_eq!(e.code(), tonic::Code::NotFound, "{e:?}");
    assert!(e.message().contains("sweep.ivs_front.job"), "{e:?}");

    // A child cancelled on its own is reported, not hidden: the parent succeeds with the other
    // child and lists it among the failed ones.
    // Each child runs 1.5 s (sr's own time limit: it then succeeds with its best), so with one
    // job at a time the second is still queued when it is cancelled.
    let short = json!({"kind": "sr", "datasets": [ds], "sweep": {"seeds": [5, 6]},
                       "params": {"target": "y", "inputs": ["x1", "x2"], "population": 30,
                                  "generations": 1000000, "time_limit_s": 1.5}});
    let parent = submit(&p, short).await;
    let kids = children(&p, &parent).await;
    let second = kids[1]["id"].as_str().unwrap().to_string();
    let (st, j) = post_json(&p, &format!("/api/v1/jobs/{second}/cancel"), &json!({})).await;
    assert_eq!(st, 202, "{j}");
    assert_eq!(j["state"], "cancelled", "cancelled while queued: {j}");
    let j = wait_state(
        &p,
        &parent,
        &["cancelled", "succeeded", "failed"],
        Duration::from_secs(60),
    )
    .await;
    assert_eq!(j["state"], "succeeded", "{j}");
    let r = check_against_children(&p, &parent).await;
    assert_eq!(r["failed"], json!([second]));
    assert_eq!(r["children"][1]["state"], "cancelled");
    assert_eq!(r["best"], kids[0]["id"]);
    assert!(
        j["progress"]["message"]
            .as_str()
            .unwrap()
            .contains("1 succeeded, 0 failed, 1 cancelled"),
        "{j}"
    );
}
