//! Command-line flags with environment fallbacks (flags override the environment, the
//! environment overrides the defaults).

use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};

#[derive(Debug, Parser)]
#[command(
    name = "calib",
    version,
    about = "Model-based emission calibration service (M. Benz, ETH 2010)"
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Serve REST and gRPC with an in-process worker pool.
    Serve(ServeConfig),
    /// Run jobs only (no API), on the same database (file or PostgreSQL URL) as a `calib serve`.
    Worker(WorkerConfig),
    /// Client: upload a CSV dataset to a running service; prints the stored dataset.
    Upload(crate::client::UploadArgs),
    /// Client: submit a job; prints the queued job (its `id` is what `watch` and `result` take).
    Submit(crate::client::SubmitArgs),
    /// Client: follow a job's progress until it ends; fails unless it succeeded.
    Watch(crate::client::WatchArgs),
    /// Client: print a job's result JSON, or with `--csv` a dataset it produced.
    Result(crate::client::ResultArgs),
    /// Offline: write the virtual test bench's datasets as CSV with their engine metadata.
    Testbench(crate::export::TestbenchArgs),
}

#[derive(Debug, Clone, Args)]
pub struct WorkerConfig {
    /// SQLite database file (created if missing), or a `postgres://user:password@host/db` URL
    /// (a database shared by processes on several hosts).
    #[arg(long, env = "CALIB_DB", default_value = "data/calib.db")]
    pub db: PathBuf,
    /// Connections this process keeps to the database at most (1-1000). On PostgreSQL the
    /// sum over every process must stay below the server's `max_connections` (100 by default).
    #[arg(long, env = "CALIB_DB_CONNECTIONS", default_value_t = 8,
          value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub db_connections: u32,
    /// Compute threads of the rayon pool; 0 = one per core.
    #[arg(long, env = "CALIB_THREADS", default_value_t = 0)]
    pub threads: usize,
    /// Jobs running at once.
    #[arg(long, env = "CALIB_MAX_JOBS", default_value_t = 2)]
    pub max_jobs: usize,
    /// Attempts before a job whose worker keeps dying is failed.
    #[arg(long, env = "CALIB_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: u32,
    /// Lease of a claimed job [s]; a heartbeat renews it every third of that.
    #[arg(long, env = "CALIB_LEASE_SECS", default_value_t = 15.0)]
    pub lease_secs: f64,
    /// Wall-clock limit of one job [s]: past it the job fails with "exceeded N s", keeping
    /// its best result so far where the method has one (sr, ivs, optimize); a job whose
    /// estimate exceeds it is refused at submission. 0 = no limit.
    #[arg(long, env = "CALIB_MAX_JOB_SECONDS", default_value_t = 3600.0)]
    pub max_job_seconds: f64,
    /// Largest estimated peak memory of one job, e.g. `4GiB`; larger jobs are refused at
    /// submission with the parameter that drives the size.
    #[arg(long, env = "CALIB_MAX_JOB_MEMORY", default_value = "4GiB", value_parser = parse_size)]
    pub max_job_memory: usize,
    /// Find jobs queued and events written by other processes by polling alone (jobs every
    /// 250 ms, events every 150 ms), not by watching the database for commits (SQLite:
    /// `PRAGMA data_version` every 5 ms; PostgreSQL: LISTEN/NOTIFY). Slower; for comparison.
    #[arg(long, env = "CALIB_POLL_ONLY")]
    pub poll_only: bool,
    /// How often an idle worker looks in the database for jobs besides the change watch [ms]:
    /// it finds jobs whose worker died (their lease expired) this way, and every job under
    /// `--poll-only`.
    #[arg(long, env = "CALIB_POLL_MS", default_value_t = 250,
          value_parser = clap::value_parser!(u64).range(1..=3_600_000))]
    pub poll_ms: u64,
}

impl WorkerConfig {
    pub fn lease(&self) -> Duration {
        Duration::from_secs_f64(self.lease_secs.clamp(0.3, 3600.0))
    }

    /// The wall-clock limit of one job, if any.
    pub fn job_time_limit(&self) -> Option<Duration> {
        (self.max_job_seconds > 0.0 && self.max_job_seconds.is_finite())
            .then(|| Duration::from_secs_f64(self.max_job_seconds))
    }
}

#[derive(Debug, Clone, Args)]
pub struct ServeConfig {
    /// Address to listen on (REST and gRPC). Beyond loopback, bearer tokens are required.
    #[arg(long, env = "CALIB_ADDR", default_value = "127.0.0.1:8080")]
    pub addr: String,
    #[command(flatten)]
    pub worker: WorkerConfig,
    /// Largest dataset upload, e.g. `64MiB` or a number of bytes.
    #[arg(long, env = "CALIB_UPLOAD_LIMIT", default_value = "64MiB", value_parser = parse_size)]
    pub upload_limit: usize,
    /// Most columns an uploaded CSV may have.
    #[arg(long, env = "CALIB_MAX_COLUMNS", default_value_t = calib_worker::csv::DEFAULT_MAX_COLUMNS)]
    pub max_columns: usize,
    /// Longest dataset or column name, in characters.
    #[arg(long, env = "CALIB_MAX_NAME_LENGTH", default_value_t = calib_worker::names::DEFAULT_MAX_NAME_CHARS)]
    pub max_name_length: usize,
    /// Uploads parsed at once; more wait for a slot (see --upload-queue-wait).
    #[arg(long, env = "CALIB_MAX_PARALLEL_UPLOADS", default_value_t = 4)]
    pub max_parallel_uploads: usize,
    /// Seconds an upload waits for a parse slot before it gets 503.
    #[arg(long, env = "CALIB_UPLOAD_QUEUE_WAIT", default_value_t = 30.0)]
    pub upload_queue_wait: f64,
    /// Seconds a client has to send a request's headers (and a new connection its first bytes).
    #[arg(long, env = "CALIB_HEADER_TIMEOUT", default_value_t = 20.0)]
    pub header_timeout: f64,
    /// Seconds a request body may take, plus 1 s per 64 KiB received.
    #[arg(long, env = "CALIB_BODY_TIMEOUT", default_value_t = 30.0)]
    pub body_timeout: f64,
    /// Seconds without traffic after which a connection is closed (open streams send keep-alives).
    #[arg(long, env = "CALIB_IDLE_TIMEOUT", default_value_t = 120.0)]
    pub idle_timeout: f64,
    /// Open connections at once; more are answered 503 and closed.
    #[arg(long, env = "CALIB_MAX_CONNECTIONS", default_value_t = 1000)]
    pub max_connections: usize,
    /// Host names (besides localhost and the bound address) that requests may name in
    /// `Host`, comma-separated; `*` accepts any. Guards a loopback service against DNS rebinding.
    #[arg(long, env = "CALIB_ALLOWED_HOSTS", value_delimiter = ',')]
    pub allowed_hosts: Vec<String>,
    /// File with one bearer token per line.
    #[arg(long, env = "CALIB_TOKENS_FILE")]
    pub tokens_file: Option<PathBuf>,
    /// Comma-separated bearer tokens.
    #[arg(long = "tokens", env = "CALIB_TOKENS", hide_env_values = true)]
    pub tokens: Option<String>,
    /// Do not load the demo data into an empty database.
    #[arg(long)]
    pub no_demo: bool,
    /// Do not run jobs in this process (leave them to `calib worker`).
    #[arg(long)]
    pub no_worker: bool,
    /// Serve the dashboard from this folder instead of the copy built into the binary
    /// (for working on `web/` without rebuilding).
    #[arg(long, env = "CALIB_WEB_DIR")]
    pub web_dir: Option<PathBuf>,
}

/// Seconds from a flag as a duration (negative and NaN as zero, at most a day).
fn seconds(s: f64) -> Duration {
    Duration::from_secs_f64(if s.is_finite() {
        s.clamp(0.0, 86_400.0)
    } else {
        0.0
    })
}

impl ServeConfig {
    /// The connection limits of the accept loop.
    pub fn net(&self) -> crate::net::NetConfig {
        crate::net::NetConfig {
            header_timeout: seconds(self.header_timeout).max(Duration::from_millis(100)),
            body_timeout: seconds(self.body_timeout).max(Duration::from_millis(100)),
            idle_timeout: seconds(self.idle_timeout).max(Duration::from_millis(300)),
            max_connections: self.max_connections.max(1),
        }
    }

    /// The upload limits.
    pub fn uploads(&self) -> crate::upload::UploadLimits {
        crate::upload::UploadLimits::new(
            self.upload_limit,
            calib_worker::csv::Limits {
                max_columns: self.max_columns.max(1),
                max_name_chars: self.max_name_length.max(1),
            },
            self.max_parallel_uploads.max(1),
            seconds(self.upload_queue_wait),
        )
    }

    /// All configured tokens (file and list), without blanks.
    pub fn tokens(&self) -> anyhow::Result<Vec<String>> {
        let mut out = Vec::new();
        if let Some(path) = &self.tokens_file {
            let text = std::fs::read_to_string(path)
                .map_err(|e| anyhow::anyhow!("reading the tokens file {}: {e}", path.display()))?;
            out.extend(
                text.lines()
                    .map(str::trim)
                    .filter(|l| !l.is_empty() && !l.starts_with('#'))
                    .map(String::from),
            );
        }
        if let Some(list) = &self.tokens {
            out.extend(
                list.split(',')
                    .map(str::trim)
                    .filter(|t| !t.is_empty())
                    .map(String::from),
            );
        }
        Ok(out)
    }
}

/// `64MiB`, `10M`, `512k`, `1048576`.
pub fn parse_size(s: &str) -> Result<usize, String> {
    let s = s.trim();
    let split = s.find(|c: char| !c.is_ascii_digit()).unwrap_or(s.len());
    let (num, unit) = s.split_at(split);
    let n: usize = num
        .parse()
        .map_err(|_| format!("`{s}` is not a size such as 64MiB"))?;
    let mult = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1,
        "k" | "kb" | "kib" => 1 << 10,
        "m" | "mb" | "mib" => 1 << 20,
        "g" | "gb" | "gib" => 1 << 30,
        u => return Err(format!("unknown size unit `{u}`")),
    };
    n.checked_mul(mult)
        .ok_or_else(|| "size too large".to_string())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::{Cli, Command};

    #[test]
    fn db_connections_default_to_eight_and_refuse_zero_naming_the_flag() {
        let Command::Worker(w) = Cli::try_parse_from(["calib", "worker"]).unwrap().command else {
            panic!("not a worker command")
        };
        assert_eq!(w.db_connections, crate::store::DEFAULT_CONNECTIONS);
        let Command::Worker(w) = Cli::try_parse_from(["calib", "worker", "--db-connections", "3"])
            .unwrap()
            .command
        else {
            panic!("not a worker command")
        };
        assert_eq!(w.db_connections, 3);
        let e = Cli::try_parse_from(["calib", "worker", "--db-connections", "0"]).unwrap_err();
        assert!(e.to_string().contains("--db-connections"), "{e}");
    }
}
