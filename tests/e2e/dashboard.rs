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

#[tokio::test]
async fn each_kind_serves_its_params_schema() {
    let dir = TempDir::new("kinds-schema");
    let p = Proc::serve(&dir.db(), &["--no-worker"]);
    let (_, list) = get_json(&p, "/api/v1/kinds").await;
    for k in list["kinds"].as_array().unwrap() {
        let kind = k["kind"].as_str().unwrap();
        let (st, one) = get_json(&p, &format!("/api/v1/kinds/{kind}")).await;
        assert_eq!(st, 200, "{one}");
        assert_eq!(&one, k, "GET /api/v1/kinds/{kind} is its entry of the list");
        let params = &one["params"];
        assert_eq!(params["type"], "object", "{kind}: {params}");
        assert_eq!(
            params["additionalProperties"], false,
            "{kind}: unknown fields are refused"
        );
        assert!(params["$schema"].as_str().unwrap().contains("2020-12"));
    }
    // Defaults, ranges and doc strings come from the worker's types.
    let (_, ivs) = get_json(&p, "/api/v1/kinds/ivs").await;
    let population = &ivs["params"]["properties"]["population"];
    assert_eq!(
        (
            population["default"].as_u64(),
            population["minimum"].as_u64(),
            population["maximum"].as_u64()
        ),
        (Some(500), Some(4), Some(100_000))
    );
    assert!(
        ivs["params"]["properties"]["generations"]["description"]
            .as_str()
            .unwrap()
            .contains("initial population")
    );
    assert_eq!(ivs["params"]["required"], serde_json::json!(["target"]));
    let (_, qss) = get_json(&p, "/api/v1/kinds/qss").await;
    assert_eq!(
        qss["datasets"],
        serde_json::json!({"min": 1, "max": 1, "kinds": ["static"]})
    );
    let (st, e) = get_json(&p, "/api/v1/kinds/nope").await;
    assert_eq!(
        (st, e["error"]["code"].as_str()),
        (404, Some("not_found")),
        "{e}"
    );
}
