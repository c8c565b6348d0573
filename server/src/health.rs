//! Health: the service is healthy when its store can write. `/healthz` and gRPC health
//! (`grpc.health.v1`, the overall status and `calib.v1.Calibration`) both say so; a
//! read-only, full or locked database makes them report "not serving" with the reason.

use std::sync::Arc;
use std::time::{Duration, Instant};

use calib_proto::calibration_server::CalibrationServer;
use tokio::sync::Mutex;
use tonic_health::ServingStatus;
use tonic_health::server::HealthReporter;

use crate::service::Service;
use crate::store::Store;

/// How long one check may take before the store counts as unavailable.
const CHECK_TIMEOUT: Duration = Duration::from_secs(3);
/// Checks are shared for this long, so a busy health probe costs one write a second.
const REUSE: Duration = Duration::from_secs(1);
/// How often gRPC health is refreshed.
const GRPC_REFRESH: Duration = Duration::from_secs(2);

/// One check: when, and `Ok` or the reason the store cannot write.
type Checked = (Instant, Result<(), String>);

/// The latest check of the store, shared by `/healthz` and gRPC health.
#[derive(Clone, Default)]
pub struct StoreHealth {
    last: Arc<Mutex<Option<Checked>>>,
}

impl StoreHealth {
    /// `Ok` when a write to the store commits, the reason otherwise.
    pub async fn check(&self, store: &Store) -> Result<(), String> {
        let mut last = self.last.lock().await;
        if let Some((_, result)) = last.as_ref().filter(|(at, _)| at.elapsed() < REUSE) {
            return result.clone();
        }
        let result = match tokio::time::timeout(CHECK_TIMEOUT, store.check_writable()).await {
            Ok(Ok(())) => Ok(()),
            Ok(Err(e)) => Err(format!("the database cannot be written: {e:#}")),
            Err(_) => Err(format!(
                "the database did not answer a write within {} s",
                CHECK_TIMEOUT.as_secs()
            )),
        };
        if let Err(reason) = &result {
            tracing::warn!(%reason, "health check failed");
        }
        *last = Some((Instant::now(), result.clone()));
        result
    }
}

async fn set_all(reporter: &HealthReporter, status: ServingStatus) {
    reporter.set_service_status("", status).await;
    reporter
        .set_service_status(
            <CalibrationServer<crate::grpc::Grpc> as tonic::server::NamedService>::NAME,
            status,
        )
        .await;
}

/// Sets gRPC health from a first check now, then refreshes it every few seconds until the
/// server shuts down.
pub async fn report_store_health(reporter: HealthReporter, service: &Service) {
    let status = |ok: bool| {
        if ok {
            ServingStatus::Serving
        } else {
            ServingStatus::NotServing
        }
    };
    let (store, health) = (service.store.clone(), service.health.clone());
    set_all(&reporter, status(health.check(&store).await.is_ok())).await;
    let shutdown = service.hub.shutdown().clone();
    tokio::spawn(async move {
        loop {
            tokio::select! {
                _ = tokio::time::sleep(GRPC_REFRESH) => {}
                _ = shutdown.cancelled() => return,
            }
            set_all(&reporter, status(health.check(&store).await.is_ok())).await;
        }
    });
}
