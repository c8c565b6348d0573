//! The dashboard is built into the binary: served from any working directory without
//! `--web-dir`, with the right content types, and only the job kinds this build runs offered.

use crate::util::*;

#[tokio::test]
async fn the_binary_serves_its_dashboard_from_any_folder() {
    let dir = TempDir::new("dashboard");
    let elsewhere = TempDir::new("dashboard-cwd");
    let p = Proc::serve_in(&elsewhere.0, &dir.db());
    for (path, mime, needle) in [
        ("/", "text/html", "<script"),
        ("/index.html", "text/html", "<script"),
        ("/js/app.js", "javascript", "import"),
        ("/style.css", "text/css", "{"),
        ("/vendor/uPlot.iife.min.js", "javascript", "uPlot"),
    ] {
        let r = client().get(p.url(path)).send().await.unwrap();
        assert_eq!(r.status().as_u16(), 200, "{path}");
        let ct = r.headers()["content-type"].to_str().unwrap().to_string();
        assert!(ct.contains(mime), "{path}: {ct}");
        let body = r.text().await.unwrap();
        assert!(body.contains(needle), "{path}");
    }
    let (st, e) = get_json(&p, "/js/no-such-file.js").await;
    assert_eq!(st, 404);
    assert_eq!(e["error"]["code"], "not_found", "{e}");
    // Files of the web folder that are not the dashboard are not served.
    let (st, _) = get_json(&p, "/package.json").await;
    assert_eq!(st, 404);
}

#[tokio::test]
async fn the_served_kinds_are_the_kinds_this_build_runs() {
    let dir = TempDir::new("kinds-list");
    let p = Proc::serve(&dir.db(), &["--no-worker"]);
    let (st, k) = get_json(&p, "/api/v1/kinds").await;
    assert_eq!(st, 200, "{k}");
    let names: Vec<&str> = k["kinds"]
        .as_array()
        .unwrap()
        .iter()
        .map(|k| k["kind"].as_str().unwrap())
        .collect();
    // This test binary is built with the test-jobs feature: spin is there (a release build
    // lists the same kinds without it).
    assert_eq!(
        names,
        [
            "qss",
            "ivs",
            "sr",
            "simulate",
            "testbench",
            "vsensor",
            "optimize",
            "spin"
        ]
    );
    let sr = &k["kinds"][2];
    assert_eq!(
        (
            sr["datasets"]["min"].as_u64(),
            sr["datasets"]["max"].as_u64().is_some()
        ),
        (Some(1), true)
    );
}
