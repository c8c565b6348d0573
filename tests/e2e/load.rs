//! 200 concurrent uploads and submissions from another process (this test) on loopback.

use std::collections::HashSet;

use serde_json::json;

use crate::util::*;

#[tokio::test]
async fn two_hundred_concurrent_uploads_and_submissions_all_answered_no_5xx() {
    let dir = TempDir::new("load");
    let p = Proc::serve(&dir.db(), &["--no-worker"]);
    let base = p.url("");
    let c = client();
    let mut tasks = Vec::new();
    for i in 0..200 {
        let (c, base) = (c.clone(), base.clone());
        tasks.push(tokio::spawn(async move {
            let mut csv = String::from_utf8(qss_static_csv()).unwrap();
            csv.push_str(&format!(
                "L{i},2000,1.5e-3,0,{},-2,1e-5,{}\n",
                1.2e5 + i as f64,
                0.5 + i as f64 / 100.0
            ));
            let r = c
                .post(format!(
                    "{base}/api/v1/datasets?name=l{i}&kind=static&engine=light_duty"
                ))
                .header("content-type", "text/csv")
                .body(csv)
                .send()
                .await
                .unwrap();
            assert!(r.status().as_u16() < 500, "upload {i}: {}", r.status());
            let ds: serde_json::Value = r.json().await.unwrap();
            let id = ds["id"].as_str().unwrap().to_string();
            let r = c
                .post(format!("{base}/api/v1/jobs"))
                .json(&json!({"kind": "qss", "datasets": [id], "params": {"outputs": ["nox"]}}))
                .send()
                .await
                .unwrap();
            let status = r.status().as_u16();
            assert!(status < 500, "submit {i}: {status}");
            let job: serde_json::Value = r.json().await.unwrap();
            (id, job["id"].as_str().map(String::from), status)
        }));
    }
    let mut datasets = HashSet::new();
    let mut jobs = HashSet::new();
    for t in tasks {
        let (ds, job, status) = t.await.unwrap();
        datasets.insert(ds);
        if status == 202 {
            jobs.insert(job.unwrap());
        }
    }
    assert_eq!(datasets.len(), 200);
    assert_eq!(jobs.len(), 200, "every submission was accepted");
    assert_eq!(jobs.len(), 200, "every submission was accepted");
    let (_, l) = get_json(&p, "/api/v1/datasets").await;
    let stored: HashSet<String> = l["datasets"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["id"].as_str().unwrap().into())
        .collect();
    assert!(datasets.is_subset(&stored));
    let (_, l) = get_json(&p, "/api/v1/jobs").await;
    let queued: HashSet<String> = l["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["id"].as_str().unwrap().into())
        .collect();
    assert_eq!(queued, jobs);
}
