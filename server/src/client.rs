//! The terminal client: `calib upload`, `submit`, `watch` and `result` against a running
//! service over REST (docs/api.md), for people who live in a terminal.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, anyhow, bail};
use clap::Args;
use futures_util::StreamExt;
use serde_json::{Value, json};

/// Where the service is and how to authenticate.
#[derive(Debug, Clone, Args)]
pub struct ClientConfig {
    /// Base URL of the service.
    #[arg(long, env = "CALIB_SERVER", default_value = "http://127.0.0.1:8080")]
    pub server: String,
    /// Bearer token (needed when the service listens beyond loopback).
    #[arg(long, env = "CALIB_TOKEN", hide_env_values = true)]
    pub token: Option<String>,
}

#[derive(Debug, Clone, Args)]
pub struct UploadArgs {
    /// The CSV file. A `<stem>.meta.json` beside it (as `calib testbench --out` writes:
    /// `{"name", "kind", "meta"}`) gives the name, kind and engine metadata the flags leave out.
    pub file: PathBuf,
    /// Dataset kind: static, transient or table (default: the metadata file's).
    #[arg(long)]
    pub kind: Option<String>,
    /// Dataset name (default: the metadata file's, else the file name without `.csv`).
    #[arg(long)]
    pub name: Option<String>,
    /// A built-in engine whose metadata the dataset carries (see GET /api/v1/engines);
    /// replaces the metadata file's engine metadata.
    #[arg(long)]
    pub engine: Option<String>,
    /// The metadata file (default: `<stem>.meta.json` beside the CSV, when there is one).
    #[arg(long)]
    pub meta: Option<PathBuf>,
    #[command(flatten)]
    pub client: ClientConfig,
}

#[derive(Debug, Clone, Args)]
pub struct SubmitArgs {
    /// Job kind: qss, ivs, sr, simulate, optimize, vsensor, testbench.
    #[arg(long)]
    pub kind: String,
    /// Input dataset ids, in order (repeat the flag or list several).
    #[arg(long = "dataset", num_args = 1..)]
    pub datasets: Vec<String>,
    /// The kind's parameters as a JSON object.
    #[arg(long, default_value = "{}")]
    pub params: String,
    /// Seed of the job's random streams.
    #[arg(long)]
    pub seed: Option<u64>,
    #[command(flatten)]
    pub client: ClientConfig,
}

#[derive(Debug, Clone, Args)]
pub struct WatchArgs {
    /// The job id.
    pub job: String,
    #[command(flatten)]
    pub client: ClientConfig,
}

#[derive(Debug, Clone, Args)]
pub struct ResultArgs {
    /// The job id.
    pub job: String,
    /// Print this produced dataset (id or name) as CSV instead of the result JSON.
    #[arg(long = "csv", value_name = "DATASET")]
    pub csv: Option<String>,
    #[command(flatten)]
    pub client: ClientConfig,
}

struct Client {
    http: reqwest::Client,
    base: String,
    token: Option<String>,
}

impl Client {
    fn new(cfg: &ClientConfig) -> anyhow::Result<Client> {
        Ok(Client {
            http: reqwest::Client::builder()
                .connect_timeout(Duration::from_secs(10))
                .build()?,
            base: cfg.server.trim_end_matches('/').to_string(),
            token: cfg.token.clone().filter(|t| !t.is_empty()),
        })
    }

    fn request(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let r = self
            .http
            .request(method, format!("{}/api/v1{path}", self.base));
        match &self.token {
            Some(t) => r.bearer_auth(t),
            None => r,
        }
    }

    /// Sends; a non-2xx answer becomes an error carrying the API's message and details.
    async fn send(&self, req: reqwest::RequestBuilder) -> anyhow::Result<reqwest::Response> {
        let r = req
            .send()
            .await
            .with_context(|| format!("cannot reach the service at {}", self.base))?;
        if r.status().is_success() {
            return Ok(r);
        }
        let status = r.status();
        let body: Value = r.json().await.unwrap_or(Value::Null);
        Err(anyhow!(describe_refusal(status.as_u16(), &body)))
    }

    async fn json(&self, req: reqwest::RequestBuilder) -> anyhow::Result<Value> {
        Ok(self.send(req).await?.json().await?)
    }
}

/// `HTTP 422 bad_csv: line 3, column 2: ... [line 3, column 2 (m_f), rule not_a_number]`.
pub fn describe_refusal(status: u16, body: &Value) -> String {
    let e = &body["error"];
    let mut s = format!(
        "HTTP {status} {}: {}",
        e["code"].as_str().unwrap_or("error"),
        e["message"].as_str().unwrap_or("(no message)")
    );
    let d = &e["details"];
    let mut at = Vec::new();
    if let Some(f) = d["field"].as_str() {
        at.push(format!("field {f}"));
    }
    if let Some(l) = d["line"].as_u64() {
        let mut where_ = format!("line {l}");
        if let Some(c) = d["column"].as_u64() {
            where_.push_str(&format!(", column {c}"));
        }
        if let Some(n) = d["column_name"].as_str() {
            where_.push_str(&format!(" ({n})"));
        }
        at.push(where_);
    }
    if let Some(r) = d["rule"].as_str() {
        at.push(format!("rule {r}"));
    }
    if !at.is_empty() {
        s.push_str(&format!(" [{}]", at.join(", ")));
    }
    s
}

/// Percent-encodes a query value (everything but RFC 3986's unreserved characters).
fn percent_encode(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'.' | b'_' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

fn print_json(v: &Value) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    serde_json::to_writer_pretty(&mut out, v)?;
    writeln!(out)?;
    Ok(())
}

/// What a `*.meta.json` beside a CSV says (`calib testbench --out`): each part optional.
#[derive(Debug, Default, PartialEq)]
pub struct MetaFile {
    pub name: Option<String>,
    pub kind: Option<String>,
    /// Engine metadata as JSON (docs/data-format.md), sent as the upload's `meta`.
    pub meta: Option<Value>,
}

/// Reads a metadata file; an error names the file and the offending key.
pub fn read_meta_file(path: &std::path::Path) -> anyhow::Result<MetaFile> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse_meta_file(&text).with_context(|| format!("metadata file {}", path.display()))
}

/// Parses the JSON of a metadata file: an object with optional `name` and `kind` (strings)
/// and `meta` (an object, or null for none).
pub fn parse_meta_file(text: &str) -> anyhow::Result<MetaFile> {
    let v: Value = serde_json::from_str(text).context("not JSON")?;
    let Some(obj) = v.as_object() else {
        bail!("must be a JSON object with `name`, `kind` and `meta`");
    };
    let string = |key: &str| -> anyhow::Result<Option<String>> {
        match obj.get(key) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.clone())),
            Some(other) => bail!("`{key}` must be a string, got {other}"),
        }
    };
    let meta = match obj.get("meta") {
        None | Some(Value::Null) => None,
        Some(m @ Value::Object(_)) => Some(m.clone()),
        Some(other) => bail!("`meta` must be an object of engine metadata or null, got {other}"),
    };
    Ok(MetaFile {
        name: string("name")?,
        kind: string("kind")?,
        meta,
    })
}

/// `<dir>/<stem>.meta.json` for `<dir>/<stem>.csv`.
fn meta_path_of(csv: &std::path::Path) -> Option<PathBuf> {
    let stem = csv.file_stem()?.to_string_lossy().into_owned();
    Some(csv.with_file_name(format!("{stem}.meta.json")))
}

/// `calib upload FILE [--kind K] [--name N] [--engine E] [--meta M]`: prints the stored dataset.
pub async fn upload(a: UploadArgs) -> anyhow::Result<()> {
    let c = Client::new(&a.client)?;
    let bytes = std::fs::read(&a.file).with_context(|| format!("reading {}", a.file.display()))?;
    let file = match &a.meta {
        Some(path) => read_meta_file(path)?,
        None => match meta_path_of(&a.file).filter(|p| p.is_file()) {
            Some(path) => read_meta_file(&path)?,
            None => MetaFile::default(),
        },
    };
    let name = a.name.clone().or(file.name).unwrap_or_else(|| {
        a.file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    });
    let Some(kind) = a.kind.clone().or(file.kind) else {
        bail!(
            "no dataset kind: give --kind (static, transient or table) or a metadata file with `kind`"
        );
    };
    let mut query = vec![("name", name), ("kind", kind)];
    if let Some(e) = &a.engine {
        query.push(("engine", e.clone()));
    } else if let Some(m) = &file.meta {
        query.push(("meta", m.to_string()));
    }
    let query: Vec<String> = query
        .iter()
        .map(|(k, v)| format!("{k}={}", percent_encode(v)))
        .collect();
    let req = c
        .request(
            reqwest::Method::POST,
            &format!("/datasets?{}", query.join("&")),
        )
        .header(reqwest::header::CONTENT_TYPE, "text/csv")
        .body(bytes);
    let ds = c
        .json(req)
        .await
        .with_context(|| format!("uploading {}", a.file.display()))?;
    print_json(&ds)
}

/// `calib submit --kind K --dataset ID... --params JSON [--seed N]`: prints the queued job.
pub async fn submit(a: SubmitArgs) -> anyhow::Result<()> {
    let c = Client::new(&a.client)?;
    let params: Value = serde_json::from_str(&a.params).context("--params is not JSON")?;
    let mut spec = json!({"kind": a.kind, "datasets": a.datasets, "params": params});
    if let Some(seed) = a.seed {
        spec["seed"] = json!(seed);
    }
    let job = c
        .json(c.request(reqwest::Method::POST, "/jobs").json(&spec))
        .await?;
    print_json(&job)
}

/// One line of the terminal progress display.
pub fn progress_line(p: &Value, width: usize) -> String {
    let f = p["fraction"].as_f64().unwrap_or(0.0).clamp(0.0, 1.0);
    let filled = (f * width as f64).round() as usize;
    let mut metrics: Vec<String> = p["metrics"]
        .as_object()
        .map(|m| {
            m.iter()
                .filter_map(|(k, v)| Some(format!("{k}={}", short(v.as_f64()?))))
                .collect()
        })
        .unwrap_or_default();
    metrics.truncate(3);
    format!(
        "[{}{}] {:>3.0}% {} {} {}",
        "#".repeat(filled),
        "-".repeat(width - filled),
        100.0 * f,
        p["phase"].as_str().unwrap_or(""),
        p["message"].as_str().unwrap_or(""),
        metrics.join(" ")
    )
    .trim_end()
    .to_string()
}

/// The elapsed time and, once the job is past 1 %, the estimated time left (linear in the
/// fraction done): `12 s, ETA 30 s`.
pub fn timing(fraction: f64, elapsed_s: f64) -> String {
    let mut s = duration(elapsed_s);
    if fraction > 0.01 && fraction < 1.0 {
        s.push_str(&format!(
            ", ETA {}",
            duration(elapsed_s * (1.0 - fraction) / fraction)
        ));
    }
    s
}

/// `42 s`, `3 min 05 s`, `2 h 04 min`.
fn duration(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match s {
        0..60 => format!("{s} s"),
        60..3600 => format!("{} min {:02} s", s / 60, s % 60),
        _ => format!("{} h {:02} min", s / 3600, s / 60 % 60),
    }
}

/// Writes one progress line: on a terminal it replaces the current line (carriage return,
/// erase line) and is cut to `width` characters so that it never wraps; otherwise it is a
/// plain line of its own.
pub fn draw(out: &mut impl Write, line: &str, tty: bool, width: usize) -> std::io::Result<()> {
    if tty {
        let cut: String = line.chars().take(width.saturating_sub(1).max(1)).collect();
        write!(out, "\r\x1b[2K{cut}")?;
        out.flush()
    } else {
        writeln!(out, "{line}")
    }
}

/// The terminal's width in characters: `COLUMNS` if set, else 80.
fn terminal_width() -> usize {
    std::env::var("COLUMNS")
        .ok()
        .and_then(|c| c.parse().ok())
        .filter(|&w| w > 10)
        .unwrap_or(80)
}

fn short(x: f64) -> String {
    if x != 0.0 && (x.abs() >= 1e5 || x.abs() < 1e-3) {
        format!("{x:.3e}")
    } else {
        format!("{}", (x * 1e4).round() / 1e4)
    }
}

/// `calib watch JOB`: a progress bar from the SSE stream until the job ends. Exits with an
/// error unless the job succeeded.
pub async fn watch(a: WatchArgs) -> anyhow::Result<()> {
    let c = Client::new(&a.client)?;
    let tty = std::io::stderr().is_terminal();
    let mut last_id: Option<String> = None;
    let mut failures = 0;
    let end = loop {
        match follow(&c, &a.job, &mut last_id, tty).await {
            Ok(Some(end)) => break end,
            Ok(None) => {} // the stream ended early (server restart): resume
            Err(e) if failures < 5 && e.downcast_ref::<reqwest::Error>().is_some() => {
                failures += 1;
                eprintln!("\nevent stream interrupted ({e}); reconnecting");
            }
            Err(e) => return Err(e),
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    };
    if tty {
        eprintln!();
    }
    let state = end["state"].as_str().unwrap_or("?").to_string();
    println!("{state}");
    match state.as_str() {
        "succeeded" => Ok(()),
        _ => match end["error"].as_str() {
            Some(e) => bail!("job {} {state}: {e}", a.job),
            None => bail!("job {} {state}", a.job),
        },
    }
}

/// Reads events until the terminal `state` event (returned) or the end of the stream (None).
async fn follow(
    c: &Client,
    job: &str,
    last_id: &mut Option<String>,
    tty: bool,
) -> anyhow::Result<Option<Value>> {
    let mut req = c
        .request(reqwest::Method::GET, &format!("/jobs/{job}/events"))
        .header(reqwest::header::ACCEPT, "text/event-stream");
    if let Some(id) = last_id.as_deref() {
        req = req.header("last-event-id", id);
    }
    let mut stream = c.send(req).await?.bytes_stream();
    let mut buf = String::new();
    let mut err = std::io::stderr();
    let started = std::time::Instant::now();
    let width = terminal_width();
    while let Some(chunk) = stream.next().await {
        buf.push_str(&String::from_utf8_lossy(&chunk?).replace("\r\n", "\n"));
        while let Some(cut) = buf.find("\n\n") {
            let block: String = buf.drain(..cut + 2).collect();
            let Some((event, id, data)) = parse_event(&block) else {
                continue;
            };
            if id.is_some() {
                *last_id = id;
            }
            let data: Value = serde_json::from_str(&data).unwrap_or(Value::Null);
            match event.as_str() {
                "progress" => {
                    let f = data["fraction"].as_f64().unwrap_or(0.0);
                    let t = timing(f, started.elapsed().as_secs_f64());
                    let line = format!("{} ({t})", progress_line(&data, 30));
                    draw(&mut err, &line, tty, width)?;
                }
                "state" => {
                    let s = data["state"].as_str().unwrap_or("");
                    if matches!(s, "succeeded" | "failed" | "cancelled") {
                        return Ok(Some(data));
                    }
                }
                _ => {}
            }
        }
    }
    Ok(None)
}

/// One SSE block: (event, id, data); None for comments and keep-alives.
pub fn parse_event(block: &str) -> Option<(String, Option<String>, String)> {
    let (mut event, mut id, mut data) = ("message".to_string(), None, Vec::new());
    for line in block.lines() {
        if line.is_empty() || line.starts_with(':') {
            continue;
        }
        let (field, value) = line.split_once(':').unwrap_or((line, ""));
        let value = value.strip_prefix(' ').unwrap_or(value);
        match field {
            "event" => event = value.to_string(),
            "id" => id = Some(value.to_string()),
            "data" => data.push(value),
            _ => {}
        }
    }
    (!data.is_empty()).then(|| (event, id, data.join("\n")))
}

/// `calib result JOB [--csv DATASET]`: the result JSON, or a produced dataset as CSV.
pub async fn result(a: ResultArgs) -> anyhow::Result<()> {
    let c = Client::new(&a.client)?;
    let result = c
        .json(c.request(reqwest::Method::GET, &format!("/jobs/{}/result", a.job)))
        .await?;
    let Some(wanted) = &a.csv else {
        return print_json(&result);
    };
    let produced = result["produced_datasets"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    let Some(ds) = produced
        .iter()
        .find(|d| d["id"].as_str() == Some(wanted) || d["name"].as_str() == Some(wanted))
    else {
        let names: Vec<&str> = produced.iter().filter_map(|d| d["id"].as_str()).collect();
        bail!(
            "job {} produced no dataset `{wanted}` (it produced: {})",
            a.job,
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        );
    };
    let id = ds["id"].as_str().unwrap_or_default();
    let csv = c
        .send(c.request(reqwest::Method::GET, &format!("/datasets/{id}/csv")))
        .await?
        .bytes()
        .await?;
    std::io::stdout().lock().write_all(&csv)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sse_blocks_parse_and_keepalives_are_skipped() {
        let (ev, id, data) = parse_event("id: 7\nevent: progress\ndata: {\"a\":1}\n\n").unwrap();
        assert_eq!(
            (ev.as_str(), id.as_deref(), data.as_str()),
            ("progress", Some("7"), "{\"a\":1}")
        );
        assert!(parse_event(":\n\n").is_none());
    }

    #[test]
    fn query_values_are_percent_encoded() {
        assert_eq!(percent_encode("a b&c=d/é"), "a%20b%26c%3Dd%2F%C3%A9");
    }

    #[test]
    fn progress_line_fills_the_bar_by_fraction() {
        let p = json!({"fraction": 0.5, "phase": "search", "message": "gen 5", "metrics": {"best": 0.25}});
        assert_eq!(
            progress_line(&p, 10),
            "[#####-----]  50% search gen 5 best=0.25"
        );
    }

    #[test]
    fn a_terminal_line_is_redrawn_in_place_and_cut_to_the_width() {
        let mut out = Vec::new();
        draw(&mut out, "[###---]  50% evolving generation 5", true, 20).unwrap();
        draw(&mut out, "[######] 100% done", true, 20).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "\r\x1b[2K[###---]  50% evolv\r\x1b[2K[######] 100% done"
        );
        let mut out = Vec::new();
        draw(&mut out, "a line longer than the width", false, 10).unwrap();
        draw(&mut out, "b", false, 10).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "a line longer than the width\nb\n"
        );
    }

    #[test]
    fn timing_shows_elapsed_and_a_linear_eta() {
        assert_eq!(timing(0.25, 10.0), "10 s, ETA 30 s");
        assert_eq!(timing(0.0, 3.0), "3 s", "no estimate before any progress");
        assert_eq!(timing(1.0, 65.0), "1 min 05 s");
        assert_eq!(timing(0.5, 3700.0), "1 h 01 min, ETA 1 h 01 min");
    }

    #[test]
    fn meta_files_give_name_kind_and_engine_metadata() {
        let m = parse_meta_file(
            r#"{"name": "ld static", "kind": "static", "meta": {"name": "ld", "stroke": 0.1}}"#,
        )
        .unwrap();
        assert_eq!(m.name.as_deref(), Some("ld static"));
        assert_eq!(m.kind.as_deref(), Some("static"));
        assert_eq!(m.meta, Some(json!({"name": "ld", "stroke": 0.1})));
        assert_eq!(
            parse_meta_file(r#"{"kind": "table", "meta": null}"#).unwrap(),
            MetaFile {
                kind: Some("table".into()),
                ..MetaFile::default()
            }
        );
        let err = |t: &str| format!("{:#}", parse_meta_file(t).unwrap_err());
        assert!(err("{").starts_with("not JSON"), "{}", err("{"));
        assert!(err("[1]").contains("JSON object"));
        assert_eq!(err(r#"{"kind": 3}"#), "`kind` must be a string, got 3");
        assert_eq!(
            err(r#"{"meta": "light_duty"}"#),
            "`meta` must be an object of engine metadata or null, got \"light_duty\""
        );
        assert_eq!(
            meta_path_of(std::path::Path::new("/d/ld_static.csv")).unwrap(),
            std::path::Path::new("/d/ld_static.meta.json")
        );
    }

    #[test]
    fn refusals_name_line_column_and_rule() {
        let body = json!({"error": {"code": "bad_csv", "message": "line 3, column 2: not a number",
            "details": {"line": 3, "column": 2, "column_name": "m_f", "rule": "not_a_number"}}});
        assert_eq!(
            describe_refusal(422, &body),
            "HTTP 422 bad_csv: line 3, column 2: not a number [line 3, column 2 (m_f), rule not_a_number]"
        );
    }
}
