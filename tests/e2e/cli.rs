//! The terminal client (`calib upload|submit|watch|result`) against the real service.

use std::process::{Command, Output};

use serde_json::Value;

use crate::util::*;

/// Runs `calib <args> --server <url>` with extra environment.
fn calib(p: &Proc, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(BIN);
    cmd.args(args)
        .args(["--server", &p.url("")])
        .env_remove("CALIB_TOKEN");
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("run calib")
}

fn stdout_json(o: &Output) -> Value {
    assert!(
        o.status.success(),
        "calib failed: {}\n{}",
        String::from_utf8_lossy(&o.stderr),
        String::from_utf8_lossy(&o.stdout)
    );
    serde_json::from_slice(&o.stdout).expect("stdout is JSON")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[tokio::test]
async fn upload_prints_the_dataset_and_a_refusal_names_line_and_column() {
    let dir = TempDir::new("cli-upload");
    let p = Proc::serve(&dir.db(), &["--no-worker"]);
    let good = dir.0.join("bench.csv");
    std::fs::write(&good, qss_static_csv()).unwrap();
    let o = calib(
        &p,
        &[
            "upload",
            good.to_str().unwrap(),
            "--kind",
            "static",
            "--engine",
            "light_duty",
        ],
        &[],
    );
    let ds = stdout_json(&o);
    assert_eq!(ds["name"], "bench", "the name defaults to the file stem");
    assert_eq!(ds["rows"], 18);
    let (_, listed) = get_json(
        &p,
        &format!("/api/v1/datasets/{}", ds["id"].as_str().unwrap()),
    )
    .await;
    assert_eq!(listed["kind"], "static");
    assert_eq!(listed["rows"], 18);

    let bad = dir.0.join("bad.csv");
    std::fs::write(
        &bad,
        "point_id,n_e,m_f,nox\nP1,1000,0.001,1e-5\nP2,2000,fast,2e-5\n",
    )
    .unwrap();
    let o = calib(
        &p,
        &[
            "upload",
            bad.to_str().unwrap(),
            "--kind",
            "static",
            "--name",
            "bad",
        ],
        &[],
    );
    assert!(!o.status.success());
    let err = stderr(&o);
    assert!(err.contains("HTTP 422 bad_csv"), "{err}");
    assert!(err.contains("line 3, column 3 (m_f)"), "{err}");
    assert!(err.contains("rule not_a_number"), "{err}");
    let (_, all) = get_json(&p, "/api/v1/datasets").await;
    assert_eq!(
        all["datasets"].as_array().unwrap().len(),
        1,
        "the refused file is not stored"
    );
}

#[tokio::test]
async fn submit_watch_and_result_follow_a_qss_job_to_its_csv() {
    let dir = TempDir::new("cli-qss");
    let p = Proc::serve(&dir.db(), &[]);
    let (_, ds) = upload(
        &p,
        "name=s&kind=static&engine=light_duty",
        &qss_static_csv(),
    )
    .await;
    let ds = ds["id"].as_str().unwrap();
    let job = stdout_json(&calib(
        &p,
        &[
            "submit",
            "--kind",
            "qss",
            "--dataset",
            ds,
            "--params",
            r#"{"outputs": ["nox"], "grid": 5}"#,
            "--seed",
            "7",
        ],
        &[],
    ));
    let id = job["id"].as_str().unwrap();
    assert_eq!(job["kind"], "qss");
    let o = calib(&p, &["watch", id], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "succeeded");

    let result = stdout_json(&calib(&p, &["result", id], &[]));
    let (_, served) = get_json(&p, &format!("/api/v1/jobs/{id}/result")).await;
    assert_eq!(result, served);
    assert_eq!(result["grid"]["c_m"].as_array().unwrap().len(), 5);

    let produced = result["produced_datasets"][0]["id"].as_str().unwrap();
    let o = calib(&p, &["result", id, "--csv", produced], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = String::from_utf8(o.stdout).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.contains("gamma_nox"), "{header}");
    assert_eq!(csv.lines().count(), 1 + 18);
    let r = client()
        .get(p.url(&format!("/api/v1/datasets/{produced}/csv")))
        .send()
        .await
        .unwrap();
    assert_eq!(
        r.text().await.unwrap(),
        csv,
        "the CSV is the stored dataset, byte for byte"
    );

    let o = calib(&p, &["result", id, "--csv", "ds_nope"], &[]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains(produced),
        "names what was produced: {}",
        stderr(&o)
    );

    // A refused spec names the field.
    let o = calib(
        &p,
        &[
            "submit",
            "--kind",
            "qss",
            "--dataset",
            ds,
            "--params",
            r#"{"grid": 1}"#,
        ],
        &[],
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains("field params.grid"), "{}", stderr(&o));
}

#[tokio::test]
async fn watch_draws_a_growing_bar_and_fails_for_a_cancelled_job() {
    let dir = TempDir::new("cli-watch");
    let p = Proc::serve(&dir.db(), &[]);
    let job = stdout_json(&calib(
        &p,
        &[
            "submit",
            "--kind",
            "spin",
            "--params",
            r#"{"seconds": 1.5}"#,
        ],
        &[],
    ));
    let o = calib(&p, &["watch", job["id"].as_str().unwrap()], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    // Not a terminal: one bar per progress event, the filled part growing.
    let fills: Vec<usize> = stderr(&o)
        .lines()
        .filter(|l| l.starts_with('['))
        .map(|l| {
            l.chars()
                .take_while(|&c| c != ']')
                .filter(|&c| c == '#')
                .count()
        })
        .collect();
    assert!(fills.len() >= 3, "{}", stderr(&o));
    assert!(fills.windows(2).all(|w| w[0] <= w[1]), "{fills:?}");
    assert!(fills.last() > fills.first(), "{fills:?}");
    assert!(stderr(&o).contains("spinning"));
    // Plain lines: no carriage return or escape code, each with the elapsed time.
    assert!(!stderr(&o).contains(['\r', '\x1b']), "{:?}", stderr(&o));
    assert!(
        stderr(&o)
            .lines()
            .filter(|l| l.starts_with('['))
            .all(|l| l.ends_with(" s)") && l.contains(" (")),
        "{}",
        stderr(&o)
    );

    let job = stdout_json(&calib(
        &p,
        &["submit", "--kind", "spin", "--params", r#"{"seconds": 30}"#],
        &[],
    ));
    let id = job["id"].as_str().unwrap().to_string();
    wait_state(&p, &id, &["running"], std::time::Duration::from_secs(20)).await;
    let (st, _) = post_json(&p, &format!("/api/v1/jobs/{id}/cancel"), &Value::Null).await;
    assert_eq!(st, 202);
    let o = calib(&p, &["watch", &id], &[]);
    assert!(!o.status.success());
    assert_eq!(String::from_utf8_lossy(&o.stdout).trim(), "cancelled");
}

#[tokio::test]
async fn the_token_comes_from_the_flag_or_calib_token() {
    let dir = TempDir::new("cli-token");
    let p = Proc::serve_at(
        "0.0.0.0:0",
        &dir.db(),
        &["--tokens", "s3cret", "--no-worker"],
    );
    let file = dir.0.join("t.csv");
    std::fs::write(&file, small_static_csv()).unwrap();
    let f = file.to_str().unwrap();
    let o = calib(&p, &["upload", f, "--kind", "static"], &[]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("HTTP 401"), "{}", stderr(&o));
    let o = calib(
        &p,
        &["upload", f, "--kind", "static", "--token", "wrong"],
        &[],
    );
    assert!(stderr(&o).contains("HTTP 401"), "{}", stderr(&o));
    let ds = stdout_json(&calib(
        &p,
        &["upload", f, "--kind", "static", "--token", "s3cret"],
        &[],
    ));
    let again = stdout_json(&calib(
        &p,
        &["upload", f, "--kind", "static"],
        &[("CALIB_TOKEN", "s3cret")],
    ));
    assert_eq!(ds["id"], again["id"], "the same bytes: the same dataset");
}

/// `calib upload` takes name, kind and engine metadata from the `*.meta.json` that
/// `calib testbench --out` writes beside each CSV; flags override it; a broken metadata file is
/// refused naming the file and the key, before anything is sent.
#[tokio::test]
async fn upload_reads_the_meta_json_that_testbench_out_writes() {
    let dir = TempDir::new("cli-meta");
    let out = dir.0.join("sets");
    let st = Command::new(BIN)
        .args(["testbench", "--out", out.to_str().unwrap()])
        .args(["--engine", "light_duty", "--no-transients"])
        .stderr(std::process::Stdio::null())
        .status()
        .unwrap();
    assert!(st.success());
    let csv = out.join("light_duty_static.csv");
    let written: Value =
        serde_json::from_slice(&std::fs::read(out.join("light_duty_static.meta.json")).unwrap())
            .unwrap();
    let p = Proc::serve(&dir.db(), &["--no-worker"]);
    let ds = stdout_json(&calib(&p, &["upload", csv.to_str().unwrap()], &[]));
    assert_eq!(ds["name"], written["name"]);
    assert_eq!(ds["kind"], "static");
    let (_, stored) = get_json(
        &p,
        &format!("/api/v1/datasets/{}", ds["id"].as_str().unwrap()),
    )
    .await;
    assert_eq!(
        stored["meta"], written["meta"],
        "the engine metadata of the file"
    );

    let ds = stdout_json(&calib(
        &p,
        &["upload", csv.to_str().unwrap(), "--name", "renamed"],
        &[],
    ));
    assert_eq!(ds["name"], "renamed", "a flag overrides the file");
    assert_eq!(ds["kind"], "static");

    let bad = dir.0.join("bad.csv");
    std::fs::write(&bad, qss_static_csv()).unwrap();
    std::fs::write(
        dir.0.join("bad.meta.json"),
        r#"{"kind": "static", "meta": "light_duty"}"#,
    )
    .unwrap();
    let o = calib(&p, &["upload", bad.to_str().unwrap()], &[]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("bad.meta.json") && e.contains("`meta` must be an object"),
        "{e}"
    );

    let plain = dir.0.join("plain.csv");
    std::fs::write(&plain, qss_static_csv()).unwrap();
    let o = calib(&p, &["upload", plain.to_str().unwrap()], &[]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("give --kind"), "{}", stderr(&o));
    let (_, list) = get_json(&p, "/api/v1/datasets").await;
    assert_eq!(
        list["datasets"].as_array().unwrap().len(),
        2,
        "nothing of a refused upload is sent"
    );
}
