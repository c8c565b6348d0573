//! Upload costs, before and after in the same run: the time to
//! upload a 100k-column header and the peak RSS per uploaded byte of a 64 MiB upload, each
//! measured on a `calib serve` process of the binary under test and, when `CALIB_BASELINE_BIN`
//! names one, of an earlier binary, printed with their ratio.
//!
//! Run: `CALIB_BASELINE_BIN=/path/to/old/calib cargo bench -p calib-server --bench upload_limits`
//! (`--profile dev` compares with a debug build of the baseline).

#[path = "../../tests/e2e/big.rs"]
mod big;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A `calib serve` process on a free port with a fresh database.
struct Server {
    child: Child,
    base: String,
    _dir: TempDir,
}

struct TempDir(std::path::PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(bin: &str, tag: &str) -> Server {
    let dir = std::env::temp_dir().join(format!("calib-bench-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let mut server = Server {
        child: Command::new(bin)
            .args(["serve", "--addr", "127.0.0.1:0", "--no-demo", "--db"])
            .arg(dir.join("calib.db"))
            // Read by the new binary, ignored by an old one.
            .env("CALIB_MAX_COLUMNS", "200000")
            .env("CALIB_UPLOAD_LIMIT", "80MiB")
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {bin}: {e}")),
        base: String::new(),
        _dir: TempDir(dir),
    };
    let log = Arc::new(Mutex::new(String::new()));
    let sink = log.clone();
    let stderr = server.child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            sink.lock().unwrap().push_str(&(line + "\n"));
        }
    });
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(a) = log.lock().unwrap().split("addr=").nth(1) {
            let addr: String = a.chars().take_while(|c| !c.is_whitespace()).collect();
            server.base = format!("http://{addr}");
            return server;
        }
        assert!(Instant::now() < deadline, "{bin} did not start");
        std::thread::sleep(Duration::from_millis(20));
    }
}

async fn upload(s: &Server, query: &str, body: Vec<u8>) -> u16 {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(600))
        .build()
        .unwrap()
        .post(format!("{}/api/v1/datasets?{query}", s.base))
        .header("content-type", "text/csv")
        .body(body)
        .send()
        .await
        .unwrap()
        .status()
        .as_u16()
}

struct Figures {
    header_seconds: f64,
    rss_per_byte_transient: f64,
    rss_per_byte_short: f64,
}

async fn measure(bin: &str, tag: &str) -> Figures {
    let header = big::wide_csv(100_000);
    let s = start(bin, &format!("{tag}-h"));
    let t = Instant::now();
    let st = upload(&s, "name=wide&kind=table", header).await;
    let header_seconds = t.elapsed().as_secs_f64();
    assert_eq!(st, 201, "{bin}: 100k columns");
    drop(s);

    let mut per_byte = Vec::new();
    for (name, csv) in [
        ("transient", big::transient_csv(64 << 20)),
        ("short", big::one_digit_csv(64 << 20)),
    ] {
        let s = start(bin, &format!("{tag}-{name}"));
        let before = big::peak_rss(s.child.id());
        let n = csv.len();
        let kind = if name == "transient" {
            "transient"
        } else {
            "table"
        };
        let st = upload(&s, &format!("name=big&kind={kind}"), csv).await;
        assert_eq!(st, 201, "{bin}: 64 MiB {name}");
        per_byte.push(big::peak_rss(s.child.id()).saturating_sub(before) as f64 / n as f64);
    }
    Figures {
        header_seconds,
        rss_per_byte_transient: per_byte[0],
        rss_per_byte_short: per_byte[1],
    }
}

#[tokio::main]
async fn main() {
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let after_bin =
        std::env::var("CALIB_BIN").unwrap_or_else(|_| env!("CARGO_BIN_EXE_calib").into());
    let after = measure(&after_bin, "after").await;
    let baseline = std::env::var("CALIB_BASELINE_BIN").ok();
    let before = match &baseline {
        Some(b) => Some(measure(b, "before").await),
        None => None,
    };
    let row = |what: &str, unit: &str, a: f64, b: Option<f64>| match b {
        Some(b) => println!(
            "{what}: before {b:.3} {unit}, after {a:.3} {unit}, after/before {:.4}",
            a / b
        ),
        None => println!("{what}: {a:.3} {unit} (set CALIB_BASELINE_BIN for before/after)"),
    };
    row(
        "100k-column header upload",
        "s",
        after.header_seconds,
        before.as_ref().map(|f| f.header_seconds),
    );
    row(
        "peak RSS per byte, 64 MiB transient upload",
        "B/B",
        after.rss_per_byte_transient,
        before.as_ref().map(|f| f.rss_per_byte_transient),
    );
    row(
        "peak RSS per byte, 64 MiB one-digit table upload",
        "B/B",
        after.rss_per_byte_short,
        before.as_ref().map(|f| f.rss_per_byte_short),
    );
}
