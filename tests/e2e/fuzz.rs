//! A bounded abuse suite: random CSVs as raw and multipart uploads, and
//! random gRPC frames, against one server for a few seconds. No answer may be a 5xx (or a
//! gRPC INTERNAL / UNKNOWN), the process must stay up with no panic in its log, and every
//! accepted upload must read back.

use std::time::{Duration, Instant};

use serde_json::json;

use crate::util::*;

/// A small seeded generator (xorshift64*), so a failure reproduces from its seed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
    fn pick<'a, T>(&mut self, v: &'a [T]) -> &'a T {
        &v[self.below(v.len())]
    }
}

const PIECES: &[&str] = &[
    ",",
    "\n",
    "\r\n",
    "\"",
    "\"\"",
    " ",
    "\0",
    "\u{202e}",
    "\u{feff}",
    "NaN",
    "inf",
    "-0",
    "1e309",
    "1e-400",
    "0x10",
    "1,5",
    "[Pa]",
    "[g/s]",
    "point_id",
    "t",
    "n_e",
    "m_f",
    "base_map",
    "nox",
    "p_2",
    "x_o2",
    "é",
    "\u{1F600}",
    "\\",
    "'",
    ";",
    "\t",
    "9999999999999999999999",
];

/// A valid table, then a few random edits of it.
fn random_csv(rng: &mut Rng) -> Vec<u8> {
    let cols = 1 + rng.below(6);
    let rows = rng.below(6);
    let names = [
        "t", "n_e", "m_f", "p_2", "x_o2", "point_id", "a", "b", "base_map", "nox",
    ];
    let mut header: Vec<String> = Vec::new();
    while header.len() < cols {
        let n = rng.pick(&names).to_string();
        if !header.contains(&n) {
            header.push(n);
        }
    }
    let mut s = header.join(",") + "\n";
    for r in 0..rows {
        let cells: Vec<String> = (0..cols)
            .map(|c| format!("{}", (r * 7 + c) as f64 * 0.25 + 0.001))
            .collect();
        s.push_str(&cells.join(","));
        s.push('\n');
    }
    let mut bytes = s.into_bytes();
    // Half the files stay valid (so accepted uploads are exercised too), half get edits.
    let edits = if rng.below(2) == 0 {
        0
    } else {
        1 + rng.below(3)
    };
    for _ in 0..edits {
        let at = rng.below(bytes.len() + 1);
        match rng.below(4) {
            0 => {
                let piece = rng.pick(PIECES).as_bytes().to_vec();
                bytes.splice(at..at, piece);
            }
            1 if !bytes.is_empty() => {
                let i = at.min(bytes.len() - 1);
                bytes[i] = rng.next() as u8;
            }
            2 if at < bytes.len() => {
                let end = (at + rng.below(8)).min(bytes.len());
                bytes.drain(at..end);
            }
            _ => {
                let long = "7".repeat(rng.below(100_000));
                bytes.splice(at..at, long.into_bytes());
            }
        }
    }
    bytes
}

fn is_clean_refusal(status: u16) -> bool {
    matches!(status, 200 | 201 | 400 | 404 | 413 | 415 | 422)
}

#[tokio::test]
async fn random_uploads_and_grpc_frames_get_clean_answers() {
    let dir = TempDir::new("fuzz");
    let p = Proc::serve(&dir.db(), &["--upload-limit", "2MiB"]);
    let seed = std::env::var("CALIB_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x5eed_1234_u64);
    let mut rng = Rng(seed);
    let budget = Instant::now() + Duration::from_secs(20);
    let kinds = [
        "table",
        "table",
        "table",
        "static",
        "transient",
        "derived",
        "",
        "STATIC",
    ];
    let engines = ["", "&engine=light_duty", "&engine=nope", "&meta=%7B%7D"];
    let mut accepted: Vec<String> = Vec::new();
    let mut tried = 0;
    while Instant::now() < budget && tried < 400 {
        tried += 1;
        let csv = random_csv(&mut rng);
        let kind = *rng.pick(&kinds);
        let (status, body) = if rng.below(3) == 0 {
            let meta = json!({"name": format!("f{tried}"), "kind": kind});
            upload_multipart(&p, &meta, csv.clone()).await
        } else {
            let q = format!("name=f{tried}&kind={kind}{}", rng.pick(&engines));
            upload(&p, &q, &csv).await
        };
        assert!(
            is_clean_refusal(status) && (status < 300 || body["error"]["code"].is_string()),
            "seed {seed}, upload {tried}: {status} {body} for {:?}",
            String::from_utf8_lossy(&csv)
        );
        if status < 300 {
            accepted.push(body["id"].as_str().unwrap().to_string());
        }
    }
    for id in &accepted {
        let r = client()
            .get(p.url(&format!("/api/v1/datasets/{id}/csv")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), 200, "accepted {id} does not read back");
        let text = r.bytes().await.unwrap();
        assert!(
            calib_worker::csv::parse(&text, calib_worker::meta::DatasetKind::Table).is_ok(),
            "{id} reads back as a CSV that does not parse"
        );
    }

    // Random gRPC frames at every method.
    let methods = [
        "ListDatasets",
        "GetDataset",
        "DeleteDataset",
        "SubmitJob",
        "GetJob",
        "ListJobs",
        "CancelJob",
        "GetResult",
        "WatchJob",
    ];
    let budget = Instant::now() + Duration::from_secs(10);
    let mut frames = 0;
    while Instant::now() < budget && frames < 300 {
        frames += 1;
        let len = rng.below(64);
        let msg: Vec<u8> = (0..len).map(|_| rng.next() as u8).collect();
        let method = *rng.pick(&methods);
        let code = match crate::refusals::raw_grpc_call(&p, method, msg.clone()).await {
            Ok(_) => tonic::Code::Ok,
            Err(e) => e.code(),
        };
        assert!(
            !matches!(code, tonic::Code::Internal | tonic::Code::Unknown),
            "seed {seed}, {method} with {msg:?}: {code:?}"
        );
    }
    let (st, _) = get_json(&p, "/healthz").await;
    assert_eq!(st, 200);
    let log = p.log.lock().unwrap().clone();
    assert!(!log.contains("panicked"), "a panic in the log:\n{log}");
    eprintln!(
        "fuzz: {tried} uploads ({} accepted), {frames} gRPC frames, seed {seed}",
        accepted.len()
    );
}
