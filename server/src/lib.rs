//! calib's service: REST (axum) and gRPC (tonic) on one port over the SQLite store and the
//! durable queue, with compute delegated to `calib-worker` on a rayon pool.

pub mod auth;
pub mod client;
pub mod config;
pub mod dashboard;
pub mod error;
pub mod events;
pub mod export;
pub mod exports;
pub mod grpc;
pub mod health;
pub mod http;
pub mod logging;
pub mod memory;
pub mod models;
pub mod net;
pub mod predict;
pub mod results;
pub mod runner;
pub mod schema;
pub mod service;
pub mod spec;
pub mod store;
pub mod sweep;
pub mod upload;
pub mod util;

use std::net::SocketAddr;
use std::sync::Arc;

use calib_worker::pool::ComputePool;
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use crate::config::{ServeConfig, WorkerConfig};
use crate::events::EventHub;
use crate::runner::{Runner, RunnerConfig};
use crate::service::Service;
use crate::store::Store;

/// A running server: where it listens and how to stop it.
pub struct Running {
    pub addr: SocketAddr,
    pub shutdown: CancellationToken,
    pub done: tokio::task::JoinHandle<anyhow::Result<()>>,
}

fn runner_config(w: &WorkerConfig) -> RunnerConfig {
    RunnerConfig {
        max_jobs: w.max_jobs,
        lease: w.lease(),
        poll: std::time::Duration::from_millis(w.poll_ms),
        time_limit: w.job_time_limit(),
    }
}

/// Opens the store, binds, and serves until `shutdown` is cancelled.
pub async fn serve(cfg: ServeConfig, shutdown: CancellationToken) -> anyhow::Result<Running> {
    let tokens = cfg.tokens()?;
    let listener = TcpListener::bind(&cfg.addr).await?;
    let addr = listener.local_addr()?;
    if !addr.ip().is_loopback() && tokens.is_empty() {
        anyhow::bail!(
            "listening on {addr} (not loopback) needs bearer tokens: pass --tokens-file or CALIB_TOKENS"
        );
    }
    let store = Store::open_with(&cfg.worker.db, cfg.worker.db_connections).await?;
    let hub = EventHub::new(store.clone(), shutdown.clone());
    let runner = if cfg.no_worker {
        None
    } else {
        let pool = Arc::new(ComputePool::new(cfg.worker.threads)?);
        Some(Runner::new(
            store.clone(),
            Some(hub.clone()),
            pool,
            runner_config(&cfg.worker),
        ))
    };
    let relay = (!cfg.worker.poll_only).then(|| (store.clone(), hub.clone()));
    let service = Service {
        store,
        hub,
        runner: runner.clone(),
        uploads: cfg.uploads(),
        max_attempts: cfg.worker.max_attempts,
        limits: service::JobLimits {
            seconds: cfg.worker.job_time_limit().map(|d| d.as_secs_f64()),
            memory: cfg.worker.max_job_memory,
            threads: match cfg.worker.threads {
                0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
                n => n,
            },
        },
        keep_alive: cfg.net().keep_alive(),
        health: Default::default(),
    };
    if !cfg.no_demo {
        seed_demo_data(&service).await?;
    }
    let app = app(
        service,
        &cfg,
        if addr.ip().is_loopback() && tokens.is_empty() {
            None
        } else {
            Some(tokens)
        },
    )
    .await?;
    let app = http::guard::wrap(app, http::guard::Guard::new(addr, &cfg.allowed_hosts));
    let net = cfg.net();
    tracing::info!(%addr, db = %store::display_db(&cfg.worker.db), "calib listening (REST and gRPC)");
    let sd = shutdown.clone();
    let relay = relay.map(|(store, hub)| {
        tokio::spawn(runner::relay_changes(
            store,
            runner.clone(),
            Some(hub),
            sd.clone(),
        ))
    });
    let done = tokio::spawn(async move {
        let worker = runner.map(|r| tokio::spawn(r.run(sd.clone())));
        net::serve(listener, app, net, sd.clone()).await;
        if let Some(w) = worker {
            w.await?;
        }
        if let Some(r) = relay {
            r.await?;
        }
        anyhow::Ok(())
    });
    Ok(Running {
        addr,
        shutdown,
        done,
    })
}

/// On an empty database, queues a `testbench` job: the virtual test bench measures both
/// built-in engines (static sets and 100 Hz transients), so a newcomer has realistic data for
/// every job kind. The datasets appear when the job succeeds (watch it like any other job).
async fn seed_demo_data(service: &Service) -> anyhow::Result<()> {
    let empty = service.store.datasets().await?.is_empty()
        && service
            .store
            .jobs(None, Some("testbench"))
            .await?
            .is_empty();
    if empty {
        let job = service
            .submit(serde_json::json!({"kind": "testbench", "params": {}, "seed": 1}))
            .await
            .map_err(|e| anyhow::anyhow!("queueing the demo data: {e}"))?;
        tracing::info!(job = %job.id, "empty database: the virtual test bench is generating the demo datasets");
    }
    Ok(())
}

/// The whole HTTP/1 + HTTP/2 application: REST routes, the dashboard, and the gRPC services.
async fn app(
    service: Service,
    cfg: &ServeConfig,
    tokens: Option<Vec<String>>,
) -> anyhow::Result<axum::Router> {
    use calib_proto::calibration_server::CalibrationServer;
    let rest = http::router(service.clone());
    let rest = match &cfg.web_dir {
        Some(dir) => rest.fallback_service(tower_http::services::ServeDir::new(dir)),
        None => rest.fallback(dashboard::serve),
    }
    .layer(tower_http::trace::TraceLayer::new_for_http());
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health::report_store_health(health_reporter, &service).await;
    let reflection = || {
        tonic_reflection::server::Builder::configure()
            .register_encoded_file_descriptor_set(calib_proto::FILE_DESCRIPTOR_SET)
            .register_encoded_file_descriptor_set(tonic_health::pb::FILE_DESCRIPTOR_SET)
    };
    let calib = CalibrationServer::new(grpc::Grpc { service }).max_decoding_message_size(16 << 20);
    let routes = tonic::service::Routes::from(rest)
        .add_service(calib)
        .add_service(health)
        .add_service(reflection().build_v1()?)
        .add_service(reflection().build_v1alpha()?);
    let mut router = routes.into_axum_router();
    if let Some(tokens) = tokens {
        let tokens = auth::Tokens(Arc::new(tokens));
        router = router.layer(axum::middleware::from_fn_with_state(
            tokens,
            auth::require_token,
        ));
    }
    Ok(router)
}

/// `calib worker`: a compute-only process on the same database.
pub async fn work(cfg: WorkerConfig, shutdown: CancellationToken) -> anyhow::Result<()> {
    let store = Store::open_with(&cfg.db, cfg.db_connections).await?;
    let pool = Arc::new(ComputePool::new(cfg.threads)?);
    let runner = Runner::new(store.clone(), None, pool, runner_config(&cfg));
    let relay = (!cfg.poll_only).then(|| {
        tokio::spawn(runner::relay_changes(
            store,
            Some(runner.clone()),
            None,
            shutdown.clone(),
        ))
    });
    runner.run(shutdown).await;
    if let Some(r) = relay {
        r.await?;
    }
    Ok(())
}

/// Cancels `token` on SIGINT or SIGTERM.
pub fn cancel_on_signal(token: CancellationToken) {
    tokio::spawn(async move {
        let term = async {
            #[cfg(unix)]
            if let Ok(mut s) =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            {
                s.recv().await;
                return;
            }
            std::future::pending::<()>().await
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term => {}
        }
        tracing::info!(
            "shutting down: no new jobs are claimed, running ones stop and are requeued"
        );
        token.cancel();
    });
}
