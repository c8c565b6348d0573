//! The `calib` binary: a thin shell over the `calib-server` library.

use std::io::Write as _;
use std::process::ExitCode;

use calib_server::config::{Cli, Command};
use clap::Parser;
use tokio_util::sync::CancellationToken;

fn main() -> ExitCode {
    let cli = Cli::parse();
    // Logging never panics or blocks, whatever happens to stderr (see `logging`).
    let (log_writer, _flush_log) = calib_server::logging::lossy_stderr();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "info,tower_http=info".into()),
        )
        .with_writer(log_writer)
        .log_internal_errors(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let rt = match tokio::runtime::Runtime::new() {
        Ok(rt) => rt,
        Err(e) => {
            let _ = writeln!(std::io::stderr(), "error: starting the runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = rt.block_on(async {
        let shutdown = CancellationToken::new();
        calib_server::cancel_on_signal(shutdown.clone());
        match cli.command {
            Command::Serve(cfg) => {
                let running = calib_server::serve(cfg, shutdown).await?;
                running.done.await?
            }
            Command::Worker(cfg) => calib_server::work(cfg, shutdown).await,
            Command::Upload(a) => calib_server::client::upload(a).await,
            Command::Submit(a) => calib_server::client::submit(a).await,
            Command::Watch(a) => calib_server::client::watch(a).await,
            Command::Result(a) => calib_server::client::result(a).await,
            Command::Testbench(a) => calib_server::export::testbench(a).await,
        }
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            drop(_flush_log);
            let _ = writeln!(std::io::stderr(), "error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
