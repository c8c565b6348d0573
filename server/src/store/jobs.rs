//! Jobs: the durable queue (claim with a lease, heartbeat, fenced completion), events, results.

use serde::Serialize;
use sqlx::Row as _;
use sqlx::sqlite::SqliteConnection;

use super::{Db, Store, pg};
use crate::util;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobState {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobState {
    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Succeeded => "succeeded",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "queued" => JobState::Queued,
            "running" => JobState::Running,
            "succeeded" => JobState::Succeeded,
            "failed" => JobState::Failed,
            "cancelled" => JobState::Cancelled,
            _ => return None,
        })
    }
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobState::Succeeded | JobState::Failed | JobState::Cancelled
        )
    }
}

/// A job as the API shows it.
#[derive(Debug, Clone, Serialize)]
pub struct JobRecord {
    pub id: String,
    pub kind: String,
    pub state: JobState,
    pub progress: serde_json::Value,
    pub attempts: u32,
    pub max_attempts: u32,
    pub datasets: Vec<String>,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub error: Option<String>,
    pub cancel_requested: bool,
    #[serde(skip)]
    pub spec_json: String,
    /// The worker that claimed the latest attempt (`<id> host=... pid=... threads=...`).
    pub claimed_by: Option<String>,
    /// The sweep this job is a child of.
    pub parent: Option<String>,
}

/// One stored event.
#[derive(Debug, Clone)]
pub struct EventRow {
    pub seq: u64,
    pub event: String,
    pub data: String,
}

/// A job this worker now holds the lease of.
#[derive(Debug, Clone)]
pub struct Claimed {
    pub id: String,
    pub kind: String,
    pub spec_json: String,
    pub datasets: Vec<String>,
    pub attempts: u32,
    /// This attempt's fencing token: every later write of the attempt names it.
    pub token: String,
    /// The job must run alone in its process: an earlier attempt died with a process that also
    /// ran other jobs, so which one took it down is not known.
    pub exclusive: bool,
}

/// What the heartbeat learned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lease {
    Held { cancel_requested: bool },
    Lost,
}

/// How a job ended, as the runner reports it.
pub enum Finish {
    Succeeded {
        result_json: String,
    },
    Failed {
        error: String,
        /// The best result found before the job stopped (a time limit), kept beside the error.
        result_json: Option<String>,
    },
    Cancelled,
    /// Put back in the queue (graceful shutdown); the attempt does not count.
    Requeue,
}

#[derive(Debug, thiserror::Error)]
pub enum CancelError {
    #[error("no job {0}")]
    NotFound(String),
    #[error("job {0} already ended ({1})")]
    Ended(String, &'static str),
    #[error(transparent)]
    Db(#[from] anyhow::Error),
}

pub(super) const JOB_COLUMNS: &str = "id, kind, state, progress_json, attempts, max_attempts, created_at, started_at, finished_at, error, cancel_requested, spec_json, claimed_by, parent";

/// The job `id` as `conn` sees it (in a transaction: as that transaction left it).
async fn job_in(conn: &mut SqliteConnection, id: &str) -> anyhow::Result<Option<JobRecord>> {
    let q = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?");
    let Some(row) = sqlx::query_as::<_, JobRow>(sqlx::AssertSqlSafe(q))
        .bind(id)
        .fetch_optional(&mut *conn)
        .await?
    else {
        return Ok(None);
    };
    let ds = job_datasets(conn, id).await?;
    Ok(Some(row.into_record(ds)?))
}

async fn job_datasets(conn: &mut SqliteConnection, id: &str) -> anyhow::Result<Vec<String>> {
    Ok(
        sqlx::query_scalar(
            "SELECT dataset_id FROM job_datasets WHERE job_id = ? ORDER BY position",
        )
        .bind(id)
        .fetch_all(&mut *conn)
        .await?,
    )
}

/// A `jobs` row as both backends return it (`JOB_COLUMNS`).
#[derive(sqlx::FromRow)]
pub(super) struct JobRow {
    id: String,
    kind: String,
    state: String,
    progress_json: Option<String>,
    attempts: i64,
    max_attempts: i64,
    created_at: String,
    started_at: Option<String>,
    finished_at: Option<String>,
    error: Option<String>,
    cancel_requested: bool,
    spec_json: String,
    claimed_by: Option<String>,
    parent: Option<String>,
}

impl JobRow {
    pub(super) fn into_record(self, datasets: Vec<String>) -> anyhow::Result<JobRecord> {
        let state = self.state;
        Ok(JobRecord {
            id: self.id,
            kind: self.kind,
            state: JobState::parse(&state).ok_or_else(|| anyhow::anyhow!("bad state {state}"))?,
            progress: match self.progress_json {
                Some(p) => serde_json::from_str(&p)?,
                None => {
                    serde_json::json!({"fraction": 0.0, "phase": "queued", "message": "", "metrics": {}})
                }
            },
            attempts: self.attempts as u32,
            max_attempts: self.max_attempts as u32,
            datasets,
            created_at: self.created_at,
            started_at: self.started_at,
            finished_at: self.finished_at,
            error: self.error,
            cancel_requested: self.cancel_requested,
            spec_json: self.spec_json,
            claimed_by: self.claimed_by,
            parent: self.parent,
        })
    }
}

/// Appends an event in the caller's transaction; returns its sequence number.
pub(super) async fn append_event(
    conn: &mut SqliteConnection,
    id: &str,
    event: &str,
    data: &str,
) -> anyhow::Result<u64> {
    let seq: i64 = sqlx::query_scalar(
        "INSERT INTO job_events (job_id, seq, event, data, at)
         VALUES (?1, (SELECT COALESCE(MAX(seq), 0) + 1 FROM job_events WHERE job_id = ?1), ?2, ?3, ?4)
         RETURNING seq",
    )
    .bind(id)
    .bind(event)
    .bind(data)
    .bind(util::now_rfc3339())
    .fetch_one(&mut *conn)
    .await?;
    Ok(seq as u64)
}

pub(super) fn state_event(state: JobState, error: Option<&str>) -> String {
    serde_json::json!({"state": state.as_str(), "error": error}).to_string()
}

impl Store {
    /// Queues a job. Fails with the id of the first input dataset that does not exist.
    pub async fn insert_job(
        &self,
        kind: &str,
        spec_json: &str,
        datasets: &[String],
        max_attempts: u32,
    ) -> anyhow::Result<Result<JobRecord, String>> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => {
                return pg::insert_job(pg, kind, spec_json, datasets, max_attempts).await;
            }
        };
        let id = util::new_id("job");
        let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
        for ds in datasets {
            let found = sqlx::query("SELECT 1 FROM datasets WHERE id = ?")
                .bind(ds)
                .fetch_optional(&mut *tx)
                .await?;
            if found.is_none() {
                return Ok(Err(ds.clone()));
            }
        }
        sqlx::query(
            "INSERT INTO jobs (id, kind, spec_json, state, max_attempts, created_at) VALUES (?, ?, ?, 'queued', ?, ?)",
        )
        .bind(&id)
        .bind(kind)
        .bind(spec_json)
        .bind(i64::from(max_attempts))
        .bind(util::now_rfc3339())
        .execute(&mut *tx)
        .await?;
        for (pos, ds) in datasets.iter().enumerate() {
            sqlx::query("INSERT INTO job_datasets (job_id, position, dataset_id) VALUES (?, ?, ?)")
                .bind(&id)
                .bind(pos as i64)
                .bind(ds)
                .execute(&mut *tx)
                .await?;
        }
        // The record as inserted (queued), read before the commit: a worker may claim the job
        // the moment it is committed.
        let rec = job_in(&mut tx, &id)
            .await?
            .ok_or_else(|| anyhow::anyhow!("job vanished"))?;
        tx.commit().await?;
        Ok(Ok(rec))
    }

    pub async fn job(&self, id: &str) -> anyhow::Result<Option<JobRecord>> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::job(pg, id).await,
        };
        job_in(&mut *pool.acquire().await?, id).await
    }

    pub async fn jobs(
        &self,
        state: Option<&str>,
        kind: Option<&str>,
    ) -> anyhow::Result<Vec<JobRecord>> {
        self.jobs_where(state, kind, None).await
    }

    /// Jobs, optionally of one state, one kind and one sweep (`parent`), in queue order.
    pub async fn jobs_where(
        &self,
        state: Option<&str>,
        kind: Option<&str>,
        parent: Option<&str>,
    ) -> anyhow::Result<Vec<JobRecord>> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::jobs(pg, state, kind, parent).await,
        };
        let mut conn = pool.acquire().await?;
        let q = format!(
            "SELECT {JOB_COLUMNS} FROM jobs WHERE (?1 IS NULL OR state = ?1) AND (?2 IS NULL OR kind = ?2) AND (?3 IS NULL OR parent = ?3) ORDER BY num"
        );
        let rows = sqlx::query_as::<_, JobRow>(sqlx::AssertSqlSafe(q))
            .bind(state)
            .bind(kind)
            .bind(parent)
            .fetch_all(&mut *conn)
            .await?;
        let mut out = Vec::with_capacity(rows.len());
        for row in rows {
            let ds = job_datasets(&mut conn, &row.id).await?;
            out.push(row.into_record(ds)?);
        }
        Ok(out)
    }

    /// Cancels a queued job at once (it never starts) or flags a running one.
    pub async fn request_cancel(&self, id: &str) -> Result<JobState, CancelError> {
        if let Some(swept) = self.cancel_sweep(id).await {
            return swept;
        }
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::request_cancel(pg, id).await,
        };
        let run = async {
            let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
            let state: Option<String> = sqlx::query_scalar("SELECT state FROM jobs WHERE id = ?")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
            let Some(state) = state.and_then(|s| JobState::parse(&s)) else {
                return Ok(Err(CancelError::NotFound(id.to_string())));
            };
            match state {
                JobState::Queued => {
                    sqlx::query("UPDATE jobs SET state = 'cancelled', finished_at = ?, lease_owner = NULL WHERE id = ?")
                        .bind(util::now_rfc3339())
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                    append_event(
                        &mut tx,
                        id,
                        "state",
                        &state_event(JobState::Cancelled, None),
                    )
                    .await?;
                    super::sweeps::child_ended_sqlite(&mut tx, id).await?;
                }
                JobState::Running => {
                    sqlx::query("UPDATE jobs SET cancel_requested = 1 WHERE id = ?")
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                }
                s => return Ok(Err(CancelError::Ended(id.to_string(), s.as_str()))),
            }
            tx.commit().await?;
            anyhow::Ok(Ok(state))
        };
        run.await.map_err(CancelError::Db)?
    }

    /// Claims the oldest runnable job: queued, or running with an expired lease (its worker
    /// died). `idle` says that the claiming worker runs nothing else now; only an idle worker
    /// may claim a job that must run alone, and a claim by a busy worker marks its other
    /// running attempts as shared. A job whose attempts lost alone with their process reached
    /// the cap fails instead of running again; attempts lost with a process that ran other
    /// jobs too do not count (the job then runs alone, so the next loss is its own).
    pub async fn claim(
        &self,
        owner: &str,
        lease_ms: i64,
        kinds: &[&str],
        idle: bool,
    ) -> anyhow::Result<Option<Claimed>> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::claim(pg, owner, lease_ms, kinds, idle).await,
        };
        let kinds_json = serde_json::to_string(kinds)?;
        loop {
            let now = util::now_ms();
            let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
            let row = sqlx::query(
                "SELECT id, kind, spec_json, state, attempts, max_attempts, lease_solo, shared_crashes, isolate
                 FROM jobs
                 WHERE (state = 'queued' OR (state = 'running' AND lease_until < ?1))
                   AND kind IN (SELECT value FROM json_each(?2))
                   AND (?3 OR NOT (isolate = 1 OR (state = 'running' AND lease_solo = 0)))
                 ORDER BY num LIMIT 1",
            )
            .bind(now)
            .bind(&kinds_json)
            .bind(idle)
            .fetch_optional(&mut *tx)
            .await?;
            let Some(row) = row else { return Ok(None) };
            let id: String = row.get("id");
            let attempts = row.get::<i64, _>("attempts");
            let abandoned = row.get::<String, _>("state") == "running";
            let lost_shared = abandoned && row.get::<i64, _>("lease_solo") == 0;
            let shared_crashes = row.get::<i64, _>("shared_crashes") + i64::from(lost_shared);
            let exclusive = lost_shared || row.get::<i64, _>("isolate") != 0;
            // Every attempt that ended without finishing went with its process (a graceful
            // requeue gives its attempt back); those that ran alone are the job's own.
            let lost_alone = attempts - shared_crashes;
            if lost_alone >= row.get::<i64, _>("max_attempts") {
                let error = format!(
                    "gave up after {lost_alone} attempts: it crashed the worker {lost_alone} times in a row (each time the process running it alone stopped)"
                );
                sqlx::query("UPDATE jobs SET state = 'failed', error = ?, finished_at = ?, lease_owner = NULL, lease_token = NULL WHERE id = ?")
                    .bind(&error)
                    .bind(util::now_rfc3339())
                    .bind(&id)
                    .execute(&mut *tx)
                    .await?;
                append_event(
                    &mut tx,
                    &id,
                    "state",
                    &state_event(JobState::Failed, Some(&error)),
                )
                .await?;
                super::sweeps::child_ended_sqlite(&mut tx, &id).await?;
                tx.commit().await?;
                continue;
            }
            if !idle {
                sqlx::query(
                    "UPDATE jobs SET lease_solo = 0 WHERE lease_owner = ? AND state = 'running'",
                )
                .bind(owner)
                .execute(&mut *tx)
                .await?;
            }
            let token = util::new_id("lease");
            sqlx::query(
                "UPDATE jobs SET state = 'running', lease_owner = ?, claimed_by = ?, lease_token = ?,
                 lease_until = ?, attempts = attempts + 1, lease_solo = ?, shared_crashes = ?,
                 isolate = ?, started_at = COALESCE(started_at, ?) WHERE id = ?",
            )
            .bind(owner)
            .bind(owner)
            .bind(&token)
            .bind(now + lease_ms)
            .bind(idle)
            .bind(shared_crashes)
            .bind(exclusive)
            .bind(util::now_rfc3339())
            .bind(&id)
            .execute(&mut *tx)
            .await?;
            let datasets = job_datasets(&mut tx, &id).await?;
            tx.commit().await?;
            return Ok(Some(Claimed {
                kind: row.get("kind"),
                spec_json: row.get("spec_json"),
                attempts: attempts as u32 + 1,
                id,
                datasets,
                token,
                exclusive,
            }));
        }
    }

    /// Extends the lease; tells whether it is still held and whether cancel was requested.
    pub async fn heartbeat(&self, id: &str, token: &str, lease_ms: i64) -> anyhow::Result<Lease> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::heartbeat(pg, id, token, lease_ms).await,
        };
        let row: Option<i64> = sqlx::query_scalar(
            "UPDATE jobs SET lease_until = ? WHERE id = ? AND lease_token = ? AND state = 'running' RETURNING cancel_requested",
        )
        .bind(util::now_ms() + lease_ms)
        .bind(id)
        .bind(token)
        .fetch_optional(pool)
        .await?;
        Ok(match row {
            Some(c) => Lease::Held {
                cancel_requested: c != 0,
            },
            None => Lease::Lost,
        })
    }

    /// Whether cancel was requested (a cheap read between heartbeats).
    pub async fn cancel_requested(&self, id: &str) -> anyhow::Result<bool> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::cancel_requested(pg, id).await,
        };
        let c: Option<i64> = sqlx::query_scalar("SELECT cancel_requested FROM jobs WHERE id = ?")
            .bind(id)
            .fetch_optional(pool)
            .await?;
        Ok(c.unwrap_or(0) != 0)
    }

    /// Records progress of the attempt holding `token`. Returns the event's sequence number,
    /// or `None` when the lease was lost (the event is dropped).
    pub async fn record_progress(
        &self,
        id: &str,
        token: &str,
        progress_json: &str,
    ) -> anyhow::Result<Option<u64>> {
        self.record_progress_batch(id, token, &[progress_json])
            .await
    }

    /// Records progress reports of the attempt holding `token` in one transaction, as one
    /// event each in their order (the job's progress is then the last). Returns the last
    /// event's sequence number, or `None` when the lease was lost (the events are dropped).
    pub async fn record_progress_batch(
        &self,
        id: &str,
        token: &str,
        reports: &[&str],
    ) -> anyhow::Result<Option<u64>> {
        let Some(last) = reports.last() else {
            anyhow::bail!("no progress to record for job {id}");
        };
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::record_progress(pg, id, token, reports).await,
        };
        let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
        let held = sqlx::query("UPDATE jobs SET progress_json = ? WHERE id = ? AND lease_token = ? AND state = 'running'")
            .bind(last)
            .bind(id)
            .bind(token)
            .execute(&mut *tx)
            .await?
            .rows_affected();
        if held == 0 {
            return Ok(None);
        }
        let mut seq = 0;
        for r in reports {
            seq = append_event(&mut tx, id, "progress", r).await?;
        }
        tx.commit().await?;
        Ok(Some(seq))
    }

    /// Ends the attempt holding `token` (fenced by it). Produced datasets must have been
    /// stored before; their ids are in the result JSON. Returns false if the lease was lost.
    pub async fn finish(&self, id: &str, token: &str, finish: Finish) -> anyhow::Result<bool> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::finish(pg, id, token, finish).await,
        };
        let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
        let held: Option<i64> = sqlx::query_scalar(
            "SELECT 1 FROM jobs WHERE id = ? AND lease_token = ? AND state = 'running'",
        )
        .bind(id)
        .bind(token)
        .fetch_optional(&mut *tx)
        .await?;
        if held.is_none() {
            return Ok(false);
        }
        let now = util::now_rfc3339();
        let (state, error) = match &finish {
            Finish::Succeeded { result_json } => {
                sqlx::query(
                    "INSERT OR REPLACE INTO job_results (job_id, result_json) VALUES (?, ?)",
                )
                .bind(id)
                .bind(result_json)
                .execute(&mut *tx)
                .await?;
                (JobState::Succeeded, None)
            }
            Finish::Failed { error, result_json } => {
                if let Some(r) = result_json {
                    sqlx::query(
                        "INSERT OR REPLACE INTO job_results (job_id, result_json) VALUES (?, ?)",
                    )
                    .bind(id)
                    .bind(r)
                    .execute(&mut *tx)
                    .await?;
                }
                (JobState::Failed, Some(error.as_str()))
            }
            Finish::Cancelled => (JobState::Cancelled, None),
            Finish::Requeue => {
                sqlx::query(
                    "UPDATE jobs SET state = 'queued', lease_owner = NULL, lease_token = NULL,
                     lease_until = NULL, lease_solo = 0, attempts = MAX(attempts - 1, 0) WHERE id = ?",
                )
                .bind(id)
                .execute(&mut *tx)
                .await?;
                tx.commit().await?;
                return Ok(true);
            }
        };
        if state == JobState::Succeeded {
            let done =
                serde_json::json!({"fraction": 1.0, "phase": "done", "message": "", "metrics": {}});
            sqlx::query("UPDATE jobs SET progress_json = COALESCE(json_set(progress_json, '$.fraction', 1.0), ?) WHERE id = ?")
                .bind(done.to_string())
                .bind(id)
                .execute(&mut *tx)
                .await?;
        }
        sqlx::query("UPDATE jobs SET state = ?, error = ?, finished_at = ?, lease_owner = NULL, lease_token = NULL, lease_until = NULL WHERE id = ?")
            .bind(state.as_str())
            .bind(error)
            .bind(&now)
            .bind(id)
            .execute(&mut *tx)
            .await?;
        append_event(&mut tx, id, "state", &state_event(state, error)).await?;
        super::sweeps::child_ended_sqlite(&mut tx, id).await?;
        tx.commit().await?;
        Ok(true)
    }

    pub async fn events_after(&self, id: &str, after: u64) -> anyhow::Result<Vec<EventRow>> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::events_after(pg, id, after).await,
        };
        let rows = sqlx::query(
            "SELECT seq, event, data FROM job_events WHERE job_id = ? AND seq > ? ORDER BY seq",
        )
        .bind(id)
        .bind(after as i64)
        .fetch_all(pool)
        .await?;
        Ok(rows
            .iter()
            .map(|r| EventRow {
                seq: r.get::<i64, _>("seq") as u64,
                event: r.get("event"),
                data: r.get("data"),
            })
            .collect())
    }

    pub async fn result(&self, id: &str) -> anyhow::Result<Option<String>> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::result(pg, id).await,
        };
        Ok(
            sqlx::query_scalar("SELECT result_json FROM job_results WHERE job_id = ?")
                .bind(id)
                .fetch_optional(pool)
                .await?,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    on_both_backends!(
        fencing_tells_attempts_of_the_same_worker_apart,
        a_crash_counts_only_against_the_job_that_ran_alone,
        a_lone_crash_counts_at_once,
        many_claimers_take_each_job_once,
        cancel_and_requeue,
        progress_batches_are_one_event_each_and_fenced,
    );

    /// Reports written together get one event each, in order; the job's progress is the
    /// last; an attempt that lost its lease writes none; an empty batch is refused.
    async fn progress_batches_are_one_event_each_and_fenced(s: &Store, _: &std::path::Path) {
        let id = queue(s, 3).await;
        let c = s
            .claim("w1", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        let reports = [
            r#"{"fraction":0.1,"phase":"a"}"#,
            r#"{"fraction":0.2,"phase":"b"}"#,
            r#"{"fraction":0.3,"phase":"c"}"#,
        ];
        assert_eq!(
            s.record_progress_batch(&id, &c.token, &reports)
                .await
                .unwrap(),
            Some(3)
        );
        assert_eq!(
            s.record_progress(&id, &c.token, r#"{"fraction":0.4,"phase":"d"}"#)
                .await
                .unwrap(),
            Some(4)
        );
        let events = s.events_after(&id, 0).await.unwrap();
        let phases: Vec<String> = events
            .iter()
            .map(|e| {
                serde_json::from_str::<serde_json::Value>(&e.data).unwrap()["phase"].to_string()
            })
            .collect();
        assert_eq!(phases, [r#""a""#, r#""b""#, r#""c""#, r#""d""#]);
        assert_eq!(
            events.iter().map(|e| e.seq).collect::<Vec<_>>(),
            [1, 2, 3, 4]
        );
        assert_eq!(s.job(&id).await.unwrap().unwrap().progress["phase"], "d");
        let err = s
            .record_progress_batch(&id, &c.token, &[])
            .await
            .unwrap_err();
        assert!(err.to_string().contains("no progress to record"), "{err}");
        lapse(s).await;
        let again = s
            .claim("w2", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(
            s.record_progress_batch(&id, &c.token, &reports)
                .await
                .unwrap(),
            None,
            "the old attempt's reports are refused"
        );
        assert_eq!(s.events_after(&id, 0).await.unwrap().len(), 4);
        assert_eq!(
            s.record_progress_batch(&id, &again.token, &reports[..1])
                .await
                .unwrap(),
            Some(5)
        );
    }

    async fn queue(store: &Store, max_attempts: u32) -> String {
        store
            .insert_job("spin", "{}", &[], max_attempts)
            .await
            .unwrap()
            .unwrap()
            .id
    }

    /// Lets every lease lapse, as time does once a process died (set, not slept, so the test
    /// does not depend on the machine's speed).
    async fn lapse(s: &Store) {
        let sql = "UPDATE jobs SET lease_until = 0 WHERE state = 'running'";
        match &s.db {
            Db::Sqlite(pool) => sqlx::query(sql).execute(pool).await.map(drop),
            Db::Postgres(pool) => sqlx::query(sql).execute(pool).await.map(drop),
        }
        .unwrap();
    }

    /// Item 9 of the hardening issue: a worker that re-claims its own job after its lease
    /// lapsed holds a new attempt; the old attempt's writes are refused.
    async fn fencing_tells_attempts_of_the_same_worker_apart(s: &Store, _: &std::path::Path) {
        let id = queue(s, 5).await;
        let first = s
            .claim("w1", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        lapse(s).await;
        let second = s
            .claim("w1", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(
            (first.id.as_str(), second.id.as_str()),
            (id.as_str(), id.as_str())
        );
        assert_eq!((first.attempts, second.attempts), (1, 2));
        assert_ne!(first.token, second.token);
        assert_eq!(
            s.heartbeat(&id, &first.token, 60_000).await.unwrap(),
            Lease::Lost
        );
        assert_eq!(
            s.record_progress(&id, &first.token, "{}").await.unwrap(),
            None
        );
        assert!(
            !s.finish(&id, &first.token, Finish::Cancelled)
                .await
                .unwrap()
        );
        assert_eq!(
            s.heartbeat(&id, &second.token, 60_000).await.unwrap(),
            Lease::Held {
                cancel_requested: false
            }
        );
        assert!(
            s.record_progress(&id, &second.token, "{}")
                .await
                .unwrap()
                .is_some()
        );
        let done = Finish::Succeeded {
            result_json: "{}".into(),
        };
        assert!(s.finish(&id, &second.token, done).await.unwrap());
        assert_eq!(
            s.job(&id).await.unwrap().unwrap().state,
            JobState::Succeeded
        );
    }

    /// Item 2: two jobs lost with one process are both suspects: neither counts the lost
    /// attempt, each then runs alone (only an idle worker may claim it), and only a job that
    /// takes its process down while alone reaches the cap, with the reason in its error.
    async fn a_crash_counts_only_against_the_job_that_ran_alone(s: &Store, _: &std::path::Path) {
        let good = queue(s, 1).await;
        let bad = queue(s, 1).await;
        let a = s
            .claim("w1", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        let b = s
            .claim("w1", 60_000, &["spin"], false)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(
            (a.id.as_str(), b.id.as_str()),
            (good.as_str(), bad.as_str())
        );
        assert!(!a.exclusive && !b.exclusive);
        lapse(s).await; // the process died with both
        assert!(
            s.claim("w2", 60_000, &["spin"], false)
                .await
                .unwrap()
                .is_none(),
            "a busy worker may not take a suspect"
        );
        let g = s
            .claim("w2", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(
            (g.id.as_str(), g.exclusive, g.attempts),
            (good.as_str(), true, 2)
        );
        let done = Finish::Succeeded {
            result_json: "{}".into(),
        };
        assert!(s.finish(&good, &g.token, done).await.unwrap());
        let b2 = s
            .claim("w2", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((b2.id.as_str(), b2.exclusive), (bad.as_str(), true));
        lapse(s).await; // it took the process down while alone
        assert!(
            s.claim("w3", 60_000, &["spin"], true)
                .await
                .unwrap()
                .is_none()
        );
        let failed = s.job(&bad).await.unwrap().unwrap();
        assert_eq!(failed.state, JobState::Failed);
        let error = failed.error.unwrap();
        assert!(error.contains("crashed the worker 1 times"), "{error}");
        assert_eq!(
            s.job(&good).await.unwrap().unwrap().state,
            JobState::Succeeded
        );
    }

    /// A busy worker's claim marks its running attempts as shared; an idle one's is alone.
    async fn a_lone_crash_counts_at_once(s: &Store, _: &std::path::Path) {
        let id = queue(s, 1).await;
        s.claim("w1", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        lapse(s).await;
        assert!(
            s.claim("w2", 60_000, &["spin"], true)
                .await
                .unwrap()
                .is_none()
        );
        let j = s.job(&id).await.unwrap().unwrap();
        assert_eq!(j.state, JobState::Failed);
        assert!(j.error.unwrap().contains("gave up after 1 attempts"));
    }

    /// Four stores on one database (as four processes) with four claimers each take 200 jobs:
    /// every job is claimed exactly once, and all of them are.
    async fn many_claimers_take_each_job_once(s: &Store, db: &std::path::Path) {
        let mut ids = Vec::new();
        for _ in 0..200 {
            ids.push(queue(s, 3).await);
        }
        let mut stores = vec![s.clone()];
        for _ in 0..3 {
            stores.push(Store::open(db).await.unwrap());
        }
        let started = std::time::Instant::now();
        let mut tasks = tokio::task::JoinSet::new();
        for (n, store) in stores.iter().enumerate() {
            for k in 0..4 {
                let store = store.clone();
                tasks.spawn(async move {
                    let owner = format!("w{n}-{k}");
                    let mut got = Vec::new();
                    while let Some(c) = store.claim(&owner, 60_000, &["spin"], true).await.unwrap()
                    {
                        let done = Finish::Succeeded {
                            result_json: "{}".into(),
                        };
                        assert!(store.finish(&c.id, &c.token, done).await.unwrap());
                        got.push(c.id);
                    }
                    got
                });
            }
        }
        let mut claimed = Vec::new();
        while let Some(got) = tasks.join_next().await {
            claimed.extend(got.unwrap());
        }
        let took = started.elapsed().as_secs_f64();
        eprintln!(
            "{}: 200 claims + finishes by 16 claimers on 4 stores in {took:.2} s ({:.0}/s)",
            s.backend(),
            200.0 / took
        );
        claimed.sort();
        let mut expected = ids.clone();
        expected.sort();
        assert_eq!(claimed, expected, "each job claimed exactly once");
        for j in s.jobs(None, None).await.unwrap() {
            assert_eq!((j.state, j.attempts), (JobState::Succeeded, 1), "{}", j.id);
            let states = s.events_after(&j.id, 0).await.unwrap();
            assert_eq!(states.iter().filter(|e| e.event == "state").count(), 1);
        }
    }

    /// Who ran the latest attempt of `id` (kept after the job ended).
    async fn claimed_by(s: &Store, id: &str) -> Option<String> {
        match &s.db {
            Db::Sqlite(pool) => sqlx::query_scalar("SELECT claimed_by FROM jobs WHERE id = ?")
                .bind(id)
                .fetch_one(pool)
                .await
                .unwrap(),
            Db::Postgres(pool) => sqlx::query_scalar("SELECT claimed_by FROM jobs WHERE id = $1")
                .bind(id)
                .fetch_one(pool)
                .await
                .unwrap(),
        }
    }

    /// Cancel: a queued job ends at once, a running one is flagged (the heartbeat says so);
    /// a graceful requeue gives the attempt back; progress events come in order.
    async fn cancel_and_requeue(s: &Store, _: &std::path::Path) {
        let queued = queue(s, 3).await;
        assert_eq!(s.request_cancel(&queued).await.unwrap(), JobState::Queued);
        assert_eq!(
            s.job(&queued).await.unwrap().unwrap().state,
            JobState::Cancelled
        );
        assert!(matches!(
            s.request_cancel(&queued).await,
            Err(CancelError::Ended(_, "cancelled"))
        ));
        let id = queue(s, 3).await;
        let c = s
            .claim("w1", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(c.id, id);
        for k in 0..3 {
            let seq = s
                .record_progress(&id, &c.token, &format!(r#"{{"fraction":0.{k}}}"#))
                .await
                .unwrap();
            assert_eq!(seq, Some(k + 1));
        }
        assert!(s.finish(&id, &c.token, Finish::Requeue).await.unwrap());
        let j = s.job(&id).await.unwrap().unwrap();
        assert_eq!((j.state, j.attempts), (JobState::Queued, 0));
        let c = s
            .claim("w2", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        assert_eq!((c.id.as_str(), c.attempts), (id.as_str(), 1));
        assert!(!s.cancel_requested(&id).await.unwrap());
        assert_eq!(s.request_cancel(&id).await.unwrap(), JobState::Running);
        assert!(s.cancel_requested(&id).await.unwrap());
        assert_eq!(
            s.heartbeat(&id, &c.token, 60_000).await.unwrap(),
            Lease::Held {
                cancel_requested: true
            }
        );
        assert!(s.finish(&id, &c.token, Finish::Cancelled).await.unwrap());
        assert_eq!(claimed_by(s, &id).await.as_deref(), Some("w2"));
        let events = s.events_after(&id, 0).await.unwrap();
        let seqs: Vec<u64> = events.iter().map(|e| e.seq).collect();
        assert_eq!(seqs, [1, 2, 3, 4]);
        assert_eq!(events[3].event, "state");
        assert!(events[3].data.contains("cancelled"));
        let ok = Finish::Succeeded {
            result_json: r#"{"a":1}"#.into(),
        };
        let id = queue(s, 3).await;
        let c = s
            .claim("w2", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        s.record_progress(&id, &c.token, r#"{"fraction":0.5,"phase":"x"}"#)
            .await
            .unwrap();
        assert!(s.finish(&id, &c.token, ok).await.unwrap());
        let j = s.job(&id).await.unwrap().unwrap();
        assert_eq!(
            (
                j.progress["fraction"].as_f64(),
                j.progress["phase"].as_str()
            ),
            (Some(1.0), Some("x"))
        );
        assert_eq!(s.result(&id).await.unwrap().as_deref(), Some(r#"{"a":1}"#));
    }
}
