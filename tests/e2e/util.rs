//! The harness: the real `calib` binary on a free loopback port with a fresh database.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::Value;

pub const BIN: &str = env!("CARGO_BIN_EXE_calib");

/// A fresh directory under the system temp dir, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(tag: &str) -> TempDir {
        static N: AtomicU64 = AtomicU64::new(0);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos();
        let p = std::env::temp_dir().join(format!(
            "calib-e2e-{tag}-{}-{nanos}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
    pub fn db(&self) -> PathBuf {
        self.0.join("calib.db")
    }
}

impl TempDir {
    /// The `--db` of a test on `backend`: this directory's SQLite file, or a fresh PostgreSQL
    /// database on `CALIB_TEST_PG` (`None`: the test is skipped, with a notice; a failure when
    /// `CALIB_REQUIRE_PG=1`).
    pub async fn db_on(&self, backend: Backend) -> Option<PathBuf> {
        match backend {
            Backend::Sqlite => Some(self.db()),
            Backend::Postgres => {
                let tag = self.0.file_name().unwrap().to_string_lossy();
                let tag = tag.trim_start_matches("calib-e2e-");
                let tag: String = tag.chars().take_while(|c| !c.is_ascii_digit()).collect();
                let tag = tag.trim_end_matches('-');
                calib_server::store::testing::fresh_postgres(tag)
                    .await
                    .map(PathBuf::from)
            }
        }
    }
}

/// Which store a test's processes share.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Backend {
    Sqlite,
    Postgres,
}

/// Runs each named test (`async fn(Backend)`) on SQLite and on PostgreSQL:
/// `<name>::sqlite` and `<name>::postgres`.
#[macro_export]
macro_rules! on_both_backends {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            #[tokio::test]
            async fn sqlite() {
                super::$name($crate::util::Backend::Sqlite).await
            }
            #[tokio::test]
            async fn postgres() {
                super::$name($crate::util::Backend::Postgres).await
            }
        }
    )*};
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A running `calib serve` (or `calib worker`) process.
pub struct Proc {
    pub child: Child,
    pub addr: Option<String>,
    pub log: Arc<Mutex<String>>,
}

impl Proc {
    /// Starts `calib serve --addr 127.0.0.1:0 --db <db> --no-demo <args>` and waits until it listens.
    pub fn serve(db: &Path, args: &[&str]) -> Proc {
        Self::serve_at("127.0.0.1:0", db, args)
    }

    pub fn serve_at(addr: &str, db: &Path, args: &[&str]) -> Proc {
        let mut all = vec![
            "serve",
            "--addr",
            addr,
            "--db",
            db.to_str().unwrap(),
            "--no-demo",
        ];
        all.extend_from_slice(args);
        Self::serve_with(all)
    }

    /// Starts `calib serve` on a free port with the demo data (the virtual test bench).
    pub fn serve_with_demo(db: &Path) -> Proc {
        Self::serve_with(vec![
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--db",
            db.to_str().unwrap(),
        ])
    }

    /// Starts `calib serve --no-demo` on a free port with `cwd` as its working directory.
    pub fn serve_in(cwd: &Path, db: &Path) -> Proc {
        let args = [
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--db",
            db.to_str().unwrap(),
            "--no-demo",
        ];
        Self::serve_with_in(args.to_vec(), Some(cwd))
    }

    /// Starts `calib serve --no-demo <args>` on a free port with `cwd` as its working directory.
    pub fn serve_in_with(cwd: &Path, db: &Path, args: &[&str]) -> Proc {
        let mut all = vec![
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--db",
            db.to_str().unwrap(),
            "--no-demo",
        ];
        all.extend_from_slice(args);
        Self::serve_with_in(all, Some(cwd))
    }

    fn serve_with(all: Vec<&str>) -> Proc {
        Self::serve_with_in(all, None)
    }

    fn serve_with_in(all: Vec<&str>, cwd: Option<&Path>) -> Proc {
        let mut p = Self::spawn_in(&all, &[], cwd);
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(a) = p.log.lock().unwrap().split("addr=").nth(1) {
                let a: String = a.chars().take_while(|c| !c.is_whitespace()).collect();
                p.addr = Some(a.replace("0.0.0.0", "127.0.0.1"));
                break;
            }
            if let Ok(Some(st)) = p.child.try_wait() {
                panic!(
                    "calib exited with {st} before listening:\n{}",
                    p.log.lock().unwrap()
                );
            }
            assert!(
                Instant::now() < deadline,
                "calib did not start:\n{}",
                p.log.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        p
    }

    /// Starts `calib <args>` with extra environment, collecting its stderr log.
    pub fn spawn(args: &[&str], env: &[(&str, &str)]) -> Proc {
        Self::spawn_in(args, env, None)
    }

    /// As [`Proc::spawn`], in the working directory `cwd`.
    pub fn spawn_in(args: &[&str], env: &[(&str, &str)], cwd: Option<&Path>) -> Proc {
        let mut cmd = Command::new(BIN);
        if let Some(dir) = cwd {
            cmd.current_dir(dir);
        }
        cmd.args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .env("RUST_LOG", "info");
        for (k, v) in env {
            cmd.env(k, v);
        }
        let mut child = cmd.spawn().expect("start calib");
        let log = Arc::new(Mutex::new(String::new()));
        let stderr = child.stderr.take().unwrap();
        let sink = log.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let mut l = sink.lock().unwrap();
                l.push_str(&line);
                l.push('\n');
            }
        });
        Proc {
            child,
            addr: None,
            log,
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr.as_ref().expect("serving"))
    }

    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Sends SIGINT and waits for the exit; returns how long it took.
    pub fn interrupt(&mut self) -> Duration {
        let t = Instant::now();
        let _ = Command::new("kill")
            .args(["-INT", &self.child.id().to_string()])
            .status();
        let deadline = t + Duration::from_secs(20);
        while self.child.try_wait().unwrap().is_none() {
            assert!(
                Instant::now() < deadline,
                "calib did not exit after SIGINT:\n{}",
                self.log.lock().unwrap()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        t.elapsed()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        self.kill();
    }
}

pub fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .unwrap()
}

/// POSTs a raw CSV; returns (status, body JSON).
pub async fn upload(p: &Proc, query: &str, csv: &[u8]) -> (u16, Value) {
    let r = client()
        .post(p.url(&format!("/api/v1/datasets?{query}")))
        .header("content-type", "text/csv")
        .body(csv.to_vec())
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

/// Sends a request; returns (status, body JSON or null).
pub async fn send(req: reqwest::RequestBuilder) -> (u16, Value) {
    let r = req.send().await.unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

/// A multipart upload with parts `meta` (JSON) and `csv`; returns (status, body JSON).
pub async fn upload_multipart(p: &Proc, meta: &Value, csv: Vec<u8>) -> (u16, Value) {
    let form = reqwest::multipart::Form::new()
        .text("meta", meta.to_string())
        .part(
            "csv",
            reqwest::multipart::Part::bytes(csv).file_name("d.csv"),
        );
    send(client().post(p.url("/api/v1/datasets")).multipart(form)).await
}

pub async fn post_json(p: &Proc, path: &str, body: &Value) -> (u16, Value) {
    let r = client().post(p.url(path)).json(body).send().await.unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

pub async fn get_json(p: &Proc, path: &str) -> (u16, Value) {
    let r = client().get(p.url(path)).send().await.unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap_or(Value::Null))
}

/// Polls a job until it is in one of `states`.
pub async fn wait_state(p: &Proc, id: &str, states: &[&str], within: Duration) -> Value {
    let deadline = Instant::now() + within;
    loop {
        let (_, j) = get_json(p, &format!("/api/v1/jobs/{id}")).await;
        if states.contains(&j["state"].as_str().unwrap_or("")) {
            return j;
        }
        assert!(
            Instant::now() < deadline,
            "job {id} did not reach {states:?}: {j}"
        );
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

/// A gRPC client of the service.
pub async fn grpc_client(
    p: &Proc,
) -> calib_proto::calibration_client::CalibrationClient<tonic::transport::Channel> {
    let ch = tonic::transport::Channel::from_shared(p.url(""))
        .unwrap()
        .connect()
        .await
        .unwrap();
    calib_proto::calibration_client::CalibrationClient::new(ch)
}

/// Submits a job over gRPC, waits for it to succeed and returns its result.
pub async fn grpc_run(
    p: &Proc,
    c: &mut calib_proto::calibration_client::CalibrationClient<tonic::transport::Channel>,
    spec: calib_proto::JobSpec,
) -> calib_proto::JobResult {
    let job = c.submit_job(spec).await.unwrap().into_inner();
    wait_state(p, &job.id, &["succeeded"], Duration::from_secs(120)).await;
    c.get_result(calib_proto::JobRef { id: job.id })
        .await
        .unwrap()
        .into_inner()
}

/// A small static table in the data format (n_e, m_f, one output).
pub fn small_static_csv() -> Vec<u8> {
    b"point_id,n_e,m_f,nox,pm\nP1,1000,0.0010,1.0e-5,0.5\nP2,2000,0.0020,3.0e-5,0.7\nP3,3000,0.0030,6.0e-5,1.1\n".to_vec()
}

/// A static engine table with a 4 x 4 base map over speed and fuel plus actuator variations:
/// `p_2` and `nox` follow known functions so derived values can be checked.
pub fn qss_static_csv() -> Vec<u8> {
    let mut s = String::from("point_id,n_e,m_f,base_map,p_2,u_soi,nox,pm\n");
    let mut k = 0;
    for n in [1000.0, 2000.0, 3000.0, 4000.0] {
        for mf in [0.5e-3, 1.5e-3, 2.5e-3, 3.5e-3] {
            k += 1;
            let p2 = 1.0e5 + 2.0e7 * mf + 10.0 * n;
            s.push_str(&format!(
                "B{k},{n},{mf},1,{p2},-2,{},{}\n",
                0.01 * mf,
                0.5 + 100.0 * mf
            ));
        }
    }
    // Variations at 2000 rpm / 1.5 g/s: boost +20 %, and SOI retarded by 4 deg.
    let p2 = 1.0e5 + 2.0e7 * 1.5e-3 + 20000.0;
    s.push_str(&format!(
        "V1,2000,1.5e-3,0,{},-2,{},0.9\n",
        p2 * 1.2,
        0.01 * 1.5e-3 * 0.8
    ));
    s.push_str(&format!(
        "V2,2000,1.5e-3,0,{p2},2,{},0.9\n",
        0.01 * 1.5e-3 * 0.5
    ));
    s.into_bytes()
}

/// Asserts that each case `{"schema": <component name>, "value": ..., "invalid": bool}` is
/// valid (or, with `invalid`, refused) against the OpenAPI document `doc`'s component schemas
/// (python's jsonschema, which openapi-spec-validator brings along; skipped without it).
pub fn assert_match_openapi(doc: &Value, dir: &TempDir, cases: Vec<Value>) {
    let file = dir.0.join("cases.json");
    std::fs::write(
        &file,
        serde_json::json!({"doc": doc, "cases": cases}).to_string(),
    )
    .unwrap();
    let check = r##"
import json, sys
try:
    import jsonschema
except ImportError:
    sys.exit(3)
data = json.load(open(sys.argv[1]))
bad = []
for c in data["cases"]:
    schema = {"$ref": "#/components/schemas/" + c["schema"], "components": data["doc"]["components"]}
    errors = list(jsonschema.Draft202012Validator(schema).iter_errors(c["value"]))
    if c.get("invalid"):
        if not errors:
            bad.append(c["schema"] + ": accepted " + json.dumps(c["value"]))
    elif errors:
        bad.append(c["schema"] + ": " + "; ".join(f"{list(e.path)}: {e.message[:200]}" for e in errors[:3]))
print("\n".join(bad), file=sys.stderr)
sys.exit(1 if bad else 0)
"##;
    python_check(check, &file, "values that do not match their schemas");
}

/// Runs a python `check` on `file`; exit code 3 means a module is missing (skipped, as .ci/run
/// installs it: pip install openapi-spec-validator).
pub fn python_check(check: &str, file: &std::path::Path, failure: &str) {
    match std::process::Command::new("python3")
        .args(["-c", check, file.to_str().unwrap()])
        .output()
    {
        Ok(out) if out.status.code() == Some(3) => {
            eprintln!(
                "SKIP: openapi-spec-validator is not installed (pip install openapi-spec-validator)"
            )
        }
        Ok(out) => assert!(
            out.status.success(),
            "{failure}:\n{}",
            String::from_utf8_lossy(&out.stderr)
        ),
        Err(e) => eprintln!("SKIP: no python3 ({e})"),
    }
}
