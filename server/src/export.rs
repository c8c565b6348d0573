//! `calib testbench --out DIR`: the virtual test bench's datasets as CSV files with their
//! engine metadata beside them (`<name>.csv`, `<name>.meta.json`), without a running service.

use std::path::PathBuf;

use calib_worker::job::{self, JobKind, JobOutput, JobParams, JobSpec};
use calib_worker::pool::ComputePool;
use calib_worker::progress::{CancelFlag, Ctx, Observer, Progress};
use calib_worker::testbench::TestbenchParams;
use clap::Args;

#[derive(Debug, Clone, Args)]
pub struct TestbenchArgs {
    /// Folder to write into (created if missing).
    #[arg(long)]
    pub out: PathBuf,
    /// Built-in engines to measure (repeatable); default both.
    #[arg(long = "engine")]
    pub engines: Vec<String>,
    /// Seed of the measurement noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Skip the static sets.
    #[arg(long)]
    pub no_static: bool,
    /// Skip the 100 Hz transients.
    #[arg(long)]
    pub no_transients: bool,
}

struct Stderr;
impl Observer for Stderr {
    fn observe(&self, p: &Progress) {
        eprintln!("{:5.1} %  {}  {}", p.fraction * 100.0, p.phase, p.message);
    }
}

/// A file name from a dataset name: `light_duty load step 20-80 %` -> `light_duty_load_step_20-80`.
fn slug(name: &str) -> String {
    let s: String = name
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c
            } else {
                '_'
            }
        })
        .collect();
    s.split('_')
        .filter(|p| !p.is_empty())
        .collect::<Vec<_>>()
        .join("_")
}

pub async fn testbench(args: TestbenchArgs) -> anyhow::Result<()> {
    let mut params = TestbenchParams::default();
    if !args.engines.is_empty() {
        params.engines = args.engines.clone();
    }
    params.static_set = !args.no_static;
    params.transients = !args.no_transients;
    let spec = JobSpec {
        kind: JobKind::Testbench,
        datasets: vec![],
        params: JobParams::Testbench(params),
        seed: args.seed,
    };
    spec.validate().map_err(|e| anyhow::anyhow!("{e}"))?;
    let output: JobOutput = tokio::task::spawn_blocking(move || {
        let pool = ComputePool::new(0)?;
        pool.install(|| job::run(&spec, &[], &Ctx::new(&Stderr, CancelFlag::new())))
            .map_err(|e| anyhow::anyhow!("{e}"))
    })
    .await??;
    std::fs::create_dir_all(&args.out)?;
    for ds in &output.datasets {
        let base = args.out.join(slug(&ds.name));
        std::fs::write(
            base.with_extension("csv"),
            calib_worker::csv::write(&ds.table),
        )?;
        let meta = serde_json::json!({"name": ds.name, "kind": ds.kind, "meta": ds.meta});
        std::fs::write(
            base.with_extension("meta.json"),
            serde_json::to_string_pretty(&meta)?,
        )?;
        println!("{}", base.with_extension("csv").display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn slugs_are_file_names() {
        assert_eq!(
            super::slug("light_duty load step 20-80 % at 2250 rpm"),
            "light_duty_load_step_20-80_at_2250_rpm"
        );
    }
}
