//! The worker side of the queue: claims jobs, runs them on the rayon pool, streams their
//! progress into the store, keeps their leases alive and stores their results.
//!
//! The same runner serves `calib serve` (in-process, beside the API) and `calib worker`
//! (a compute-only process on the same database file).

use std::collections::HashMap;
use std::panic::AssertUnwindSafe;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use calib_worker::job::{self, DatasetInput, JobError, JobKind, JobOutput};
use calib_worker::pool::ComputePool;
use calib_worker::progress::{CancelFlag, Ctx, Observer, Progress};
use tokio::sync::{Notify, Semaphore, mpsc, oneshot};
use tokio::task::JoinSet;
use tokio_util::sync::CancellationToken;

use crate::events::EventHub;
use crate::spec;
use crate::store::Store;
use crate::store::datasets::NewDataset;
use crate::store::jobs::{Claimed, Finish, Lease};
use crate::util;

#[derive(Debug, Clone)]
pub struct RunnerConfig {
    /// Jobs running at once.
    pub max_jobs: usize,
    /// How long a claim holds without a heartbeat.
    pub lease: Duration,
    /// How often to look for new jobs when idle (submissions in this process, and through
    /// [`relay_changes`] those of other processes, wake it at once).
    pub poll: Duration,
    /// Wall-clock limit of one job (`--max-job-seconds`).
    pub time_limit: Option<Duration>,
}

/// How long after its time limit a job that did not stop by itself is cancelled.
fn grace(limit: Duration) -> Duration {
    (limit / 10).clamp(Duration::from_secs(2), Duration::from_secs(30))
}

pub struct Runner {
    store: Store,
    hub: Option<EventHub>,
    pool: Arc<ComputePool>,
    cfg: RunnerConfig,
    owner: String,
    running: Mutex<HashMap<String, CancelFlag>>,
    wake: Notify,
}

/// Relays the commits of other connections (see [`crate::store::changes`]) to this process:
/// a queued job wakes the runner, a job's new events wake its feed. Runs until `shutdown`;
/// when the database cannot be watched it says so and leaves both to their polls, trying again
/// after a second.
pub async fn relay_changes(
    store: Store,
    runner: Option<Arc<Runner>>,
    hub: Option<EventHub>,
    shutdown: CancellationToken,
) {
    use crate::store::changes::Change;
    loop {
        let watched = async {
            let mut changes = store.changes(hub.is_some()).await?;
            loop {
                match changes.next().await? {
                    Change::Queued => {
                        if let Some(r) = &runner {
                            r.wake();
                        }
                    }
                    Change::Events(job) => {
                        if let Some(h) = &hub {
                            match job {
                                Some(id) => h.poke(&id),
                                None => h.poke_all(),
                            }
                        }
                    }
                }
            }
        };
        let failed: anyhow::Result<()> = tokio::select! {
            r = watched => r,
            _ = shutdown.cancelled() => return,
        };
        if let Err(e) = failed {
            tracing::warn!(error = %e, "watching the database for changes failed; polling until it works again");
        }
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_secs(1)) => {}
            _ = shutdown.cancelled() => return,
        }
    }
}

struct ChannelObserver(mpsc::UnboundedSender<Progress>);
impl Observer for ChannelObserver {
    fn observe(&self, progress: &Progress) {
        let _ = self.0.send(progress.clone());
    }
}

type RunOutcome = std::thread::Result<Result<JobOutput, JobError>>;

/// Where one attempt's time went, logged with its end (`load_ms` … `finish_ms`).
#[derive(Default)]
struct Timings {
    /// Parsing the spec and loading the input datasets.
    load: Duration,
    /// From handing the job to the pool until its result came back.
    compute: Duration,
    /// Progress writes (transactions, while the job computes) and the time they took.
    progress: (u32, Duration),
    /// Storing the produced datasets and serialising the result.
    store: Duration,
}

fn ms(d: Duration) -> f64 {
    (d.as_secs_f64() * 1e5).round() / 100.0
}

impl Runner {
    pub fn new(
        store: Store,
        hub: Option<EventHub>,
        pool: Arc<ComputePool>,
        cfg: RunnerConfig,
    ) -> Arc<Self> {
        let owner = crate::store::worker_identity(&util::new_id("worker"), pool.threads());
        Arc::new(Runner {
            store,
            hub,
            pool,
            cfg,
            owner,
            running: Mutex::default(),
            wake: Notify::new(),
        })
    }

    /// A job was submitted in this process: look now instead of at the next poll.
    pub fn wake(&self) {
        self.wake.notify_one();
    }

    /// Raises the cancel flag of a job running in this process (cross-process cancels arrive
    /// through the store within a poll interval).
    pub fn cancel_local(&self, id: &str) {
        if let Some(flag) = self
            .running
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .get(id)
        {
            flag.cancel();
        }
    }

    /// Claims and runs jobs until `shutdown`; then stops claiming, lets running jobs stop
    /// and puts them back in the queue.
    pub async fn run(self: Arc<Self>, shutdown: CancellationToken) {
        let kinds: Vec<&str> = JobKind::ALL.iter().map(|k| k.as_str()).collect();
        let slots = Arc::new(Semaphore::new(self.cfg.max_jobs.max(1)));
        let mut tasks = JoinSet::new();
        tracing::info!(owner = %self.owner, max_jobs = self.cfg.max_jobs, threads = self.pool.threads(), "runner started");
        loop {
            let permit = tokio::select! {
                p = slots.clone().acquire_owned() => p.expect("semaphore never closes"),
                _ = shutdown.cancelled() => break,
            };
            while tasks.try_join_next().is_some() {}
            // Every running job holds a slot until it has ended, so all other slots free means
            // nothing else runs in this process.
            let max_jobs = self.cfg.max_jobs.max(1);
            let idle = slots.available_permits() == max_jobs - 1;
            match self
                .store
                .claim(&self.owner, self.cfg.lease.as_millis() as i64, &kinds, idle)
                .await
            {
                Ok(Some(job)) => {
                    // A job that must run alone takes every slot (they are all free: idle).
                    let others = if job.exclusive && max_jobs > 1 {
                        tracing::warn!(job = %job.id, "an earlier attempt died with its process: running it alone");
                        Some(
                            slots
                                .clone()
                                .acquire_many_owned((max_jobs - 1) as u32)
                                .await
                                .expect("semaphore never closes"),
                        )
                    } else {
                        None
                    };
                    let me = self.clone();
                    let sd = shutdown.clone();
                    tasks.spawn(async move {
                        let permits = (permit, others);
                        me.execute(job, sd).await;
                        drop(permits);
                        // The job's memory is free now; give it back rather than keep its
                        // peak resident (its slot is free already: the next claim need not wait).
                        let _ =
                            tokio::task::spawn_blocking(crate::memory::release_free_memory).await;
                    });
                }
                Ok(None) => {
                    drop(permit);
                    tokio::select! {
                        _ = self.wake.notified() => {}
                        _ = tokio::time::sleep(self.cfg.poll) => {}
                        _ = shutdown.cancelled() => break,
                    }
                }
                Err(e) => {
                    drop(permit);
                    tracing::warn!(error = %e, "claiming a job failed");
                    tokio::time::sleep(self.cfg.poll).await;
                }
            }
        }
        while tasks.join_next().await.is_some() {}
        tracing::info!(owner = %self.owner, "runner stopped");
    }

    async fn load_inputs(&self, job: &Claimed) -> anyhow::Result<Vec<DatasetInput>> {
        let mut inputs = Vec::with_capacity(job.datasets.len());
        for id in &job.datasets {
            let rec = self
                .store
                .dataset(id)
                .await?
                .ok_or_else(|| anyhow::anyhow!("input dataset {id} no longer exists"))?;
            let table = self.store.load_table(&rec).await?;
            inputs.push(DatasetInput {
                id: rec.id,
                name: rec.name,
                kind: rec.kind,
                meta: rec.meta,
                table: Arc::new(table),
            });
        }
        Ok(inputs)
    }

    #[tracing::instrument(skip_all, fields(job = %job.id, kind = %job.kind, attempt = job.attempts))]
    async fn execute(self: Arc<Self>, job: Claimed, shutdown: CancellationToken) {
        tracing::info!("job started");
        let mut timings = Timings::default();
        let loading = std::time::Instant::now();
        let spec = match serde_json::from_str(&job.spec_json)
            .map_err(|e| e.to_string())
            .and_then(|v| {
                spec::from_value(v).map_err(|r| match r {
                    spec::SpecRefusal::Malformed(m) => m,
                    spec::SpecRefusal::Invalid(e) => e.to_string(),
                })
            }) {
            Ok(s) => s,
            Err(e) => {
                return self
                    .end(
                        &job,
                        Finish::Failed {
                            error: format!("stored spec is invalid: {e}"),
                            result_json: None,
                        },
                        &timings,
                    )
                    .await;
            }
        };
        let inputs = match self.load_inputs(&job).await {
            Ok(i) => i,
            Err(e) => {
                return self
                    .end(
                        &job,
                        Finish::Failed {
                            error: e.to_string(),
                            result_json: None,
                        },
                        &timings,
                    )
                    .await;
            }
        };
        timings.load = loading.elapsed();

        let cancel = CancelFlag::new();
        self.running
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .insert(job.id.clone(), cancel.clone());
        let (ptx, mut prx) = mpsc::unbounded_channel();
        let (rtx, mut rrx) = oneshot::channel::<RunOutcome>();
        let started = std::time::Instant::now();
        let deadline = self.cfg.time_limit.map(|l| started + l);
        {
            let cancel = cancel.clone();
            self.pool.spawn(move || {
                let observer = ChannelObserver(ptx);
                let mut ctx = Ctx::new(&observer, cancel);
                if let Some(d) = deadline {
                    ctx = ctx.with_deadline(d);
                }
                let out =
                    std::panic::catch_unwind(AssertUnwindSafe(|| job::run(&spec, &inputs, &ctx)));
                let _ = rtx.send(out);
            });
        }

        let lease_ms = self.cfg.lease.as_millis() as i64;
        // The claim has just set the lease (and a job cancelled while queued is never
        // claimed): the first heartbeat and the first look at the flag are a period away.
        let beat = self.cfg.lease / 3;
        let mut heartbeat = tokio::time::interval_at(tokio::time::Instant::now() + beat, beat);
        let look = Duration::from_millis(250);
        let mut cancel_poll = tokio::time::interval_at(tokio::time::Instant::now() + look, look);
        let mut lost = false;
        // Past the limit and its grace, a job that did not stop by itself is cancelled.
        let hard_stop = self
            .cfg
            .time_limit
            .map(|l| tokio::time::Instant::from_std(started + l + grace(l)));
        let past_hard_stop = async {
            match hard_stop {
                Some(t) => tokio::time::sleep_until(t).await,
                None => std::future::pending().await,
            }
        };
        tokio::pin!(past_hard_stop);
        let outcome = loop {
            tokio::select! {
                biased;
                out = &mut rrx => break out.unwrap_or_else(|_| Ok(Err(JobError::Failed("the job's thread ended without a result".into())))),
                Some(p) = prx.recv() => {
                    // Reports that arrived while the last write ran go in one transaction.
                    let mut batch = vec![p];
                    while let Ok(p) = prx.try_recv() {
                        batch.push(p);
                    }
                    self.progress(&job, &batch, &mut timings).await
                }
                _ = heartbeat.tick() => match self.store.heartbeat(&job.id, &job.token, lease_ms).await {
                    Ok(Lease::Held { cancel_requested }) => if cancel_requested { cancel.cancel() },
                    Ok(Lease::Lost) => { tracing::warn!("lease lost; stopping"); lost = true; cancel.cancel() }
                    Err(e) => tracing::warn!(error = %e, "heartbeat failed"),
                },
                _ = cancel_poll.tick() => if let Ok(true) = self.store.cancel_requested(&job.id).await { cancel.cancel() },
                _ = shutdown.cancelled(), if !cancel.is_cancelled() => cancel.cancel(),
                _ = &mut past_hard_stop, if !cancel.is_cancelled() => {
                    tracing::warn!("time limit passed and the job did not stop: cancelling it");
                    cancel.cancel()
                }
            }
        };
        timings.compute = started.elapsed();
        let mut rest = Vec::new();
        while let Ok(p) = prx.try_recv() {
            rest.push(p);
        }
        if !rest.is_empty() {
            self.progress(&job, &rest, &mut timings).await;
        }
        self.running
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .remove(&job.id);
        if lost {
            return;
        }
        let timed_out = deadline.is_some_and(|d| std::time::Instant::now() >= d);
        let exceeded = || {
            format!(
                "exceeded {} s (--max-job-seconds)",
                self.cfg.time_limit.map_or(0.0, |l| l.as_secs_f64())
            )
        };
        let storing = std::time::Instant::now();
        let finish = match outcome {
            Ok(Ok(output)) => match self.store_output(&job.id, output).await {
                Ok(result_json) if timed_out => Finish::Failed {
                    error: format!("{}: the result is the best found in time", exceeded()),
                    result_json: Some(result_json),
                },
                Ok(result_json) => Finish::Succeeded { result_json },
                Err(e) => Finish::Failed {
                    error: format!("storing the result failed: {e}"),
                    result_json: None,
                },
            },
            Ok(Err(JobError::Cancelled)) => {
                if self.store.cancel_requested(&job.id).await.unwrap_or(false) {
                    Finish::Cancelled
                } else if timed_out && !shutdown.is_cancelled() {
                    Finish::Failed {
                        error: exceeded(),
                        result_json: None,
                    }
                } else {
                    Finish::Requeue
                }
            }
            Ok(Err(e)) => Finish::Failed {
                error: e.to_string(),
                result_json: None,
            },
            Err(panic) => {
                let msg = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown panic".into());
                Finish::Failed {
                    error: format!("internal error: the job panicked: {msg}"),
                    result_json: None,
                }
            }
        };
        timings.store = storing.elapsed();
        self.end(&job, finish, &timings).await;
    }

    async fn progress(&self, job: &Claimed, batch: &[Progress], timings: &mut Timings) {
        let t = std::time::Instant::now();
        let json: Vec<String> = batch
            .iter()
            .map(|p| serde_json::to_string(p).unwrap_or_default())
            .collect();
        let json: Vec<&str> = json.iter().map(String::as_str).collect();
        match self
            .store
            .record_progress_batch(&job.id, &job.token, &json)
            .await
        {
            Ok(Some(_)) => self.poke(&job.id),
            Ok(None) => {}
            Err(e) => tracing::warn!(error = %e, "recording progress failed"),
        }
        timings.progress.0 += 1;
        timings.progress.1 += t.elapsed();
    }

    fn poke(&self, id: &str) {
        if let Some(hub) = &self.hub {
            hub.poke(id);
        }
    }

    async fn end(&self, job: &Claimed, finish: Finish, timings: &Timings) {
        let id = job.id.as_str();
        let what = match &finish {
            Finish::Succeeded { .. } => "succeeded".to_string(),
            Finish::Failed { error, .. } => format!("failed: {error}"),
            Finish::Cancelled => "cancelled".into(),
            Finish::Requeue => "requeued".into(),
        };
        let t = std::time::Instant::now();
        let ended = self.store.finish(id, &job.token, finish).await;
        let finish_ms = ms(t.elapsed());
        match ended {
            Ok(true) => tracing::info!(
                job = %id,
                load_ms = ms(timings.load),
                compute_ms = ms(timings.compute),
                progress_writes = timings.progress.0,
                progress_ms = ms(timings.progress.1),
                store_ms = ms(timings.store),
                finish_ms,
                "job {what}"
            ),
            Ok(false) => tracing::warn!(job = %id, "lease lost before the job could end ({what})"),
            Err(e) => tracing::error!(job = %id, error = %e, "ending the job failed"),
        }
        self.poke(id);
    }

    /// Stores the datasets a job produced and returns the result JSON naming them.
    async fn store_output(&self, job_id: &str, output: JobOutput) -> anyhow::Result<String> {
        let mut produced = Vec::new();
        for ds in output.datasets {
            let (csv, ds) =
                tokio::task::spawn_blocking(move || (calib_worker::csv::write(&ds.table), ds))
                    .await?;
            let (rec, _) = self
                .store
                .insert_dataset(NewDataset {
                    name: &ds.name,
                    kind: ds.kind,
                    meta: ds.meta.as_ref(),
                    sha256: util::sha256_hex(&csv),
                    table: &ds.table,
                    source_job: Some(job_id),
                })
                .await?;
            produced.push(serde_json::json!({"id": rec.id, "name": rec.name, "kind": rec.kind}));
        }
        let result = output.result;
        tokio::task::spawn_blocking(move || {
            let mut value = serde_json::to_value(&result)?;
            if let Some(obj) = value.as_object_mut() {
                obj.insert(
                    "produced_datasets".into(),
                    serde_json::Value::Array(produced),
                );
            }
            anyhow::Ok(serde_json::to_string(&value)?)
        })
        .await?
    }
}
