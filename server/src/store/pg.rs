//! The PostgreSQL side of every [`Store`](super::Store) method: the same rows and the same
//! meaning as the SQLite code beside it (`datasets`, `jobs`, `models`), for many processes on
//! many hosts at once.
//!
//! Concurrency, where SQLite has its single writer: a claim locks its row with
//! `FOR UPDATE SKIP LOCKED`, so claimers never wait on each other and no row is handed to two;
//! every other write that reads first locks the job's row (`FOR UPDATE`, or the `UPDATE`
//! itself) before it appends an event, so a job's events get their sequence numbers one
//! transaction after the other. Lease times are the database's clock (`NOW_MS`), so hosts
//! whose clocks disagree still agree on when a lease expired. Payloads are `bytea` rows:
//! nothing lives outside the database.

use calib_worker::table::Table;
use sqlx::postgres::{PgConnection, PgPool};
use sqlx::{FromRow as _, Row as _};

use super::columnar;
use super::datasets::{COLUMNS, DatasetRecord, DatasetRow, DeleteError, NewDataset};
use super::jobs::{
    CancelError, Claimed, EventRow, Finish, JOB_COLUMNS, JobRecord, JobRow, JobState, Lease,
    state_event,
};
use super::models::{ModelRecord, ModelRow};
use crate::util;

/// Milliseconds since the Unix epoch by the database's clock (the lease clock of all hosts).
const NOW_MS: &str = "(EXTRACT(EPOCH FROM clock_timestamp()) * 1000)::BIGINT";

pub(super) async fn check_writable(pool: &PgPool, now: &str) -> anyhow::Result<()> {
    sqlx::query(
        "INSERT INTO service_health (id, checked_at) VALUES (1, $1)
         ON CONFLICT (id) DO UPDATE SET checked_at = excluded.checked_at",
    )
    .bind(now)
    .execute(pool)
    .await?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Jobs

async fn job_datasets(conn: &mut PgConnection, id: &str) -> anyhow::Result<Vec<String>> {
    Ok(sqlx::query_scalar(
        "SELECT dataset_id FROM job_datasets WHERE job_id = $1 ORDER BY position",
    )
    .bind(id)
    .fetch_all(&mut *conn)
    .await?)
}

/// Announces a queued job of `kind` to listening workers when the caller's transaction commits.
pub(super) async fn notify_queued(conn: &mut PgConnection, kind: &str) -> anyhow::Result<()> {
    sqlx::query("SELECT pg_notify('calib_jobs', $1)")
        .bind(kind)
        .execute(&mut *conn)
        .await?;
    Ok(())
}

/// Appends an event in the caller's transaction, which must hold the job's row lock (so two
/// appends to one job never race for a sequence number); returns its sequence number.
pub(super) async fn append_event(
    conn: &mut PgConnection,
    id: &str,
    event: &str,
    data: &str,
) -> anyhow::Result<u64> {
    // The NOTIFY is delivered when the transaction commits (see `changes`).
    let seq: i64 = sqlx::query_scalar(
        "WITH e AS (
           INSERT INTO job_events (job_id, seq, event, data, at)
           VALUES ($1, (SELECT COALESCE(MAX(seq), 0) + 1 FROM job_events WHERE job_id = $1), $2, $3, $4)
           RETURNING seq
         ), n AS (SELECT pg_notify('calib_events', $1))
         SELECT seq FROM e, n",
    )
    .bind(id)
    .bind(event)
    .bind(data)
    .bind(util::now_rfc3339())
    .fetch_one(&mut *conn)
    .await?;
    Ok(seq as u64)
}

pub(super) async fn insert_job(
    pool: &PgPool,
    kind: &str,
    spec_json: &str,
    datasets: &[String],
    max_attempts: u32,
) -> anyhow::Result<Result<JobRecord, String>> {
    let id = util::new_id("job");
    let mut tx = pool.begin().await?;
    for ds in datasets {
        // FOR KEY SHARE: a concurrent delete of the dataset waits for this job to commit (and
        // then sees it), or has deleted it already (and the job is refused).
        let found = sqlx::query("SELECT 1 FROM datasets WHERE id = $1 FOR KEY SHARE")
            .bind(ds)
            .fetch_optional(&mut *tx)
            .await?;
        if found.is_none() {
            return Ok(Err(ds.clone()));
        }
    }
    sqlx::query(
        "INSERT INTO jobs (id, kind, spec_json, state, max_attempts, created_at)
         VALUES ($1, $2, $3, 'queued', $4, $5)",
    )
    .bind(&id)
    .bind(kind)
    .bind(spec_json)
    .bind(i64::from(max_attempts))
    .bind(util::now_rfc3339())
    .execute(&mut *tx)
    .await?;
    for (pos, ds) in datasets.iter().enumerate() {
        sqlx::query("INSERT INTO job_datasets (job_id, position, dataset_id) VALUES ($1, $2, $3)")
            .bind(&id)
            .bind(pos as i64)
            .bind(ds)
            .execute(&mut *tx)
            .await?;
    }
    notify_queued(&mut tx, kind).await?;
    // The record as inserted (queued), read before the commit: a worker may claim the job the
    // moment it is committed.
    let rec = job_in(&mut tx, &id)
        .await?
        .ok_or_else(|| anyhow::anyhow!("job vanished"))?;
    tx.commit().await?;
    Ok(Ok(rec))
}

pub(super) async fn job(pool: &PgPool, id: &str) -> anyhow::Result<Option<JobRecord>> {
    job_in(&mut *pool.acquire().await?, id).await
}

/// The job `id` as `conn` sees it (in a transaction: as that transaction left it).
async fn job_in(conn: &mut PgConnection, id: &str) -> anyhow::Result<Option<JobRecord>> {
    let q = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1");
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

pub(super) async fn jobs(
    pool: &PgPool,
    state: Option<&str>,
    kind: Option<&str>,
    parent: Option<&str>,
) -> anyhow::Result<Vec<JobRecord>> {
    // One round trip: each job's datasets come as an array beside it.
    let q = format!(
        "SELECT {JOB_COLUMNS},
                ARRAY(SELECT d.dataset_id FROM job_datasets d WHERE d.job_id = jobs.id ORDER BY d.position) AS dataset_ids
         FROM jobs
         WHERE ($1::TEXT IS NULL OR state = $1) AND ($2::TEXT IS NULL OR kind = $2)
           AND ($3::TEXT IS NULL OR parent = $3)
         ORDER BY num"
    );
    let rows = sqlx::query(sqlx::AssertSqlSafe(q))
        .bind(state)
        .bind(kind)
        .bind(parent)
        .fetch_all(pool)
        .await?;
    rows.iter()
        .map(|row| {
            let ds: Vec<String> = row.try_get("dataset_ids")?;
            JobRow::from_row(row)?.into_record(ds)
        })
        .collect()
}

pub(super) async fn request_cancel(pool: &PgPool, id: &str) -> Result<JobState, CancelError> {
    let run = async {
        let mut tx = pool.begin().await?;
        let state: Option<String> =
            sqlx::query_scalar("SELECT state FROM jobs WHERE id = $1 FOR UPDATE")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
        let Some(state) = state.and_then(|s| JobState::parse(&s)) else {
            return Ok(Err(CancelError::NotFound(id.to_string())));
        };
        match state {
            JobState::Queued => {
                sqlx::query(
                    "UPDATE jobs SET state = 'cancelled', finished_at = $1, lease_owner = NULL WHERE id = $2",
                )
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
                super::sweeps::child_ended_pg(&mut tx, id).await?;
            }
            JobState::Running => {
                sqlx::query("UPDATE jobs SET cancel_requested = TRUE WHERE id = $1")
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

#[derive(sqlx::FromRow)]
struct ClaimRow {
    id: String,
    kind: String,
    spec_json: String,
    state: String,
    attempts: i64,
    max_attempts: i64,
    lease_solo: bool,
    shared_crashes: i64,
    isolate: bool,
}

/// As the SQLite claim (see `Store::claim`), with the candidate row locked
/// `FOR UPDATE SKIP LOCKED`: a row another claimer holds is passed over, not waited for, and
/// the lease condition is checked again on the locked row, so no job is handed out twice.
pub(super) async fn claim(
    pool: &PgPool,
    owner: &str,
    lease_ms: i64,
    kinds: &[&str],
    idle: bool,
) -> anyhow::Result<Option<Claimed>> {
    let kinds: Vec<String> = kinds.iter().map(|k| k.to_string()).collect();
    loop {
        let mut tx = pool.begin().await?;
        let q = format!(
            "SELECT id, kind, spec_json, state, attempts, max_attempts, lease_solo, shared_crashes, isolate
             FROM jobs
             WHERE (state = 'queued' OR (state = 'running' AND lease_until < {NOW_MS}))
               AND kind = ANY($1)
               AND ($2 OR NOT (isolate OR (state = 'running' AND NOT lease_solo)))
             ORDER BY num LIMIT 1
             FOR UPDATE SKIP LOCKED"
        );
        let row = sqlx::query_as::<_, ClaimRow>(sqlx::AssertSqlSafe(q))
            .bind(&kinds)
            .bind(idle)
            .fetch_optional(&mut *tx)
            .await?;
        let Some(row) = row else { return Ok(None) };
        let abandoned = row.state == "running";
        let lost_shared = abandoned && !row.lease_solo;
        let shared_crashes = row.shared_crashes + i64::from(lost_shared);
        let exclusive = lost_shared || row.isolate;
        let lost_alone = row.attempts - shared_crashes;
        if lost_alone >= row.max_attempts {
            let error = format!(
                "gave up after {lost_alone} attempts: it crashed the worker {lost_alone} times in a row (each time the process running it alone stopped)"
            );
            sqlx::query(
                "UPDATE jobs SET state = 'failed', error = $1, finished_at = $2, lease_owner = NULL, lease_token = NULL WHERE id = $3",
            )
            .bind(&error)
            .bind(util::now_rfc3339())
            .bind(&row.id)
            .execute(&mut *tx)
            .await?;
            append_event(
                &mut tx,
                &row.id,
                "state",
                &state_event(JobState::Failed, Some(&error)),
            )
            .await?;
            super::sweeps::child_ended_pg(&mut tx, &row.id).await?;
            tx.commit().await?;
            continue;
        }
        if !idle {
            // Only attempts whose lease holds: a lapsed one may be another claimer's candidate,
            // locked by it, and that claimer may in turn wait here (a deadlock PostgreSQL
            // would break by failing one claim). A lapsed attempt is lost anyway.
            let q = format!(
                "UPDATE jobs SET lease_solo = FALSE
                 WHERE lease_owner = $1 AND state = 'running' AND lease_until >= {NOW_MS}"
            );
            sqlx::query(sqlx::AssertSqlSafe(q))
                .bind(owner)
                .execute(&mut *tx)
                .await?;
        }
        let token = util::new_id("lease");
        let q = format!(
            "UPDATE jobs SET state = 'running', lease_owner = $1, claimed_by = $1, lease_token = $2,
             lease_until = {NOW_MS} + $3, attempts = attempts + 1, lease_solo = $4,
             shared_crashes = $5, isolate = $6, started_at = COALESCE(started_at, $7)
             WHERE id = $8"
        );
        sqlx::query(sqlx::AssertSqlSafe(q))
            .bind(owner)
            .bind(&token)
            .bind(lease_ms)
            .bind(idle)
            .bind(shared_crashes)
            .bind(exclusive)
            .bind(util::now_rfc3339())
            .bind(&row.id)
            .execute(&mut *tx)
            .await?;
        let datasets = job_datasets(&mut tx, &row.id).await?;
        tx.commit().await?;
        return Ok(Some(Claimed {
            kind: row.kind,
            spec_json: row.spec_json,
            attempts: row.attempts as u32 + 1,
            id: row.id,
            datasets,
            token,
            exclusive,
        }));
    }
}

pub(super) async fn heartbeat(
    pool: &PgPool,
    id: &str,
    token: &str,
    lease_ms: i64,
) -> anyhow::Result<Lease> {
    let q = format!(
        "UPDATE jobs SET lease_until = {NOW_MS} + $1
         WHERE id = $2 AND lease_token = $3 AND state = 'running' RETURNING cancel_requested"
    );
    let row: Option<bool> = sqlx::query_scalar(sqlx::AssertSqlSafe(q))
        .bind(lease_ms)
        .bind(id)
        .bind(token)
        .fetch_optional(pool)
        .await?;
    Ok(match row {
        Some(cancel_requested) => Lease::Held { cancel_requested },
        None => Lease::Lost,
    })
}

pub(super) async fn cancel_requested(pool: &PgPool, id: &str) -> anyhow::Result<bool> {
    let c: Option<bool> = sqlx::query_scalar("SELECT cancel_requested FROM jobs WHERE id = $1")
        .bind(id)
        .fetch_optional(pool)
        .await?;
    Ok(c.unwrap_or(false))
}

pub(super) async fn record_progress(
    pool: &PgPool,
    id: &str,
    token: &str,
    reports: &[&str],
) -> anyhow::Result<Option<u64>> {
    let last = reports.last().copied().unwrap_or("{}");
    let mut tx = pool.begin().await?;
    // The UPDATE locks the row for the appends below.
    let held = sqlx::query(
        "UPDATE jobs SET progress_json = $1 WHERE id = $2 AND lease_token = $3 AND state = 'running'",
    )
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

async fn put_result(conn: &mut PgConnection, id: &str, result_json: &str) -> anyhow::Result<()> {
    sqlx::query(
        "INSERT INTO job_results (job_id, result_json) VALUES ($1, $2)
         ON CONFLICT (job_id) DO UPDATE SET result_json = excluded.result_json",
    )
    .bind(id)
    .bind(result_json)
    .execute(&mut *conn)
    .await?;
    Ok(())
}

pub(super) async fn finish(
    pool: &PgPool,
    id: &str,
    token: &str,
    finish: Finish,
) -> anyhow::Result<bool> {
    let mut tx = pool.begin().await?;
    let held: Option<Option<String>> = sqlx::query_scalar(
        "SELECT progress_json FROM jobs WHERE id = $1 AND lease_token = $2 AND state = 'running' FOR UPDATE",
    )
    .bind(id)
    .bind(token)
    .fetch_optional(&mut *tx)
    .await?;
    let Some(progress) = held else {
        return Ok(false);
    };
    let (state, error) = match &finish {
        Finish::Succeeded { result_json } => {
            put_result(&mut tx, id, result_json).await?;
            (JobState::Succeeded, None)
        }
        Finish::Failed { error, result_json } => {
            if let Some(r) = result_json {
                put_result(&mut tx, id, r).await?;
            }
            (JobState::Failed, Some(error.as_str()))
        }
        Finish::Cancelled => (JobState::Cancelled, None),
        Finish::Requeue => {
            let kind: String = sqlx::query_scalar(
                "UPDATE jobs SET state = 'queued', lease_owner = NULL, lease_token = NULL,
                 lease_until = NULL, lease_solo = FALSE, attempts = GREATEST(attempts - 1, 0) WHERE id = $1
                 RETURNING kind",
            )
            .bind(id)
            .fetch_one(&mut *tx)
            .await?;
            notify_queued(&mut tx, &kind).await?;
            tx.commit().await?;
            return Ok(true);
        }
    };
    if state == JobState::Succeeded {
        // As SQLite's json_set: the last progress with its fraction at 1, or a `done` one.
        let done = match progress.and_then(|p| serde_json::from_str::<serde_json::Value>(&p).ok()) {
            Some(mut p) if p.is_object() => {
                p["fraction"] = serde_json::json!(1.0);
                p
            }
            _ => {
                serde_json::json!({"fraction": 1.0, "phase": "done", "message": "", "metrics": {}})
            }
        };
        sqlx::query("UPDATE jobs SET progress_json = $1 WHERE id = $2")
            .bind(done.to_string())
            .bind(id)
            .execute(&mut *tx)
            .await?;
    }
    sqlx::query(
        "UPDATE jobs SET state = $1, error = $2, finished_at = $3, lease_owner = NULL, lease_token = NULL, lease_until = NULL WHERE id = $4",
    )
    .bind(state.as_str())
    .bind(error)
    .bind(util::now_rfc3339())
    .bind(id)
    .execute(&mut *tx)
    .await?;
    append_event(&mut tx, id, "state", &state_event(state, error)).await?;
    super::sweeps::child_ended_pg(&mut tx, id).await?;
    tx.commit().await?;
    Ok(true)
}

pub(super) async fn events_after(
    pool: &PgPool,
    id: &str,
    after: u64,
) -> anyhow::Result<Vec<EventRow>> {
    let rows = sqlx::query(
        "SELECT seq, event, data FROM job_events WHERE job_id = $1 AND seq > $2 ORDER BY seq",
    )
    .bind(id)
    .bind(after as i64)
    .fetch_all(pool)
    .await?;
    rows.iter()
        .map(|r| {
            Ok(EventRow {
                seq: r.try_get::<i64, _>("seq")? as u64,
                event: r.try_get("event")?,
                data: r.try_get("data")?,
            })
        })
        .collect()
}

pub(super) async fn result(pool: &PgPool, id: &str) -> anyhow::Result<Option<String>> {
    Ok(
        sqlx::query_scalar("SELECT result_json FROM job_results WHERE job_id = $1")
            .bind(id)
            .fetch_optional(pool)
            .await?,
    )
}

// ---------------------------------------------------------------------------------------------
// Datasets

/// Stores a dataset with its payload in `dataset_blobs`, or returns the one with the same
/// identity. Two uploads of the same identity at once: the unique `identity` makes one
/// insert win; the other returns the winner's row.
pub(super) async fn insert_dataset(
    pool: &PgPool,
    new: NewDataset<'_>,
) -> anyhow::Result<(DatasetRecord, bool)> {
    let meta_json = new.meta.map(serde_json::to_string).transpose()?;
    let identity = super::datasets::identity(&new, meta_json.as_deref());
    if let Some(existing) = dataset_where(pool, "identity", &identity).await? {
        return Ok((existing, true));
    }
    let id = util::new_id("ds");
    let stats = super::datasets::stats_of(new.table);
    let bytes = columnar::encoded_len(new.table);
    let data = columnar::encode(new.table);
    let mut tx = pool.begin().await?;
    let inserted = sqlx::query(
        "INSERT INTO datasets (id, name, kind, identity, sha256, rows, columns_json, stats_json, meta_json, bytes, storage, source_job, created_at)
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, 'blob', $11, $12)
         ON CONFLICT (identity) DO NOTHING",
    )
    .bind(&id)
    .bind(new.name)
    .bind(new.kind.as_str())
    .bind(&identity)
    .bind(&new.sha256)
    .bind(new.table.rows() as i64)
    .bind(serde_json::to_string(&new.table.all_names())?)
    .bind(serde_json::to_string(&stats)?)
    .bind(meta_json.as_deref())
    .bind(bytes as i64)
    .bind(new.source_job)
    .bind(util::now_rfc3339())
    .execute(&mut *tx)
    .await?
    .rows_affected();
    if inserted == 0 {
        drop(tx);
        let rec = dataset_where(pool, "identity", &identity)
            .await?
            .ok_or_else(|| anyhow::anyhow!("vanished"))?;
        return Ok((rec, true));
    }
    sqlx::query("INSERT INTO dataset_blobs (dataset_id, data) VALUES ($1, $2)")
        .bind(&id)
        .bind(data)
        .execute(&mut *tx)
        .await?;
    tx.commit().await?;
    let rec = dataset_where(pool, "id", &id)
        .await?
        .ok_or_else(|| anyhow::anyhow!("dataset {id} vanished"))?;
    Ok((rec, false))
}

pub(super) async fn dataset_where(
    pool: &PgPool,
    column: &'static str,
    value: &str,
) -> anyhow::Result<Option<DatasetRecord>> {
    let q = format!(
        "SELECT {COLUMNS} FROM datasets WHERE {column} = $1 ORDER BY created_at, id LIMIT 1"
    );
    let row = sqlx::query_as::<_, DatasetRow>(sqlx::AssertSqlSafe(q))
        .bind(value)
        .fetch_optional(pool)
        .await?;
    row.map(DatasetRow::into_record).transpose()
}

pub(super) async fn datasets(pool: &PgPool) -> anyhow::Result<Vec<DatasetRecord>> {
    let q = format!("SELECT {COLUMNS} FROM datasets ORDER BY created_at, id");
    let rows = sqlx::query_as::<_, DatasetRow>(sqlx::AssertSqlSafe(q))
        .fetch_all(pool)
        .await?;
    rows.into_iter().map(DatasetRow::into_record).collect()
}

pub(super) async fn load_table(pool: &PgPool, rec: &DatasetRecord) -> anyhow::Result<Table> {
    let bytes: Vec<u8> = sqlx::query_scalar("SELECT data FROM dataset_blobs WHERE dataset_id = $1")
        .bind(&rec.id)
        .fetch_optional(pool)
        .await?
        .ok_or_else(|| {
            anyhow::anyhow!(
                "dataset {} has no payload in the database (storage `{}`)",
                rec.id,
                rec.storage
            )
        })?;
    tokio::task::spawn_blocking(move || columnar::decode(&bytes)).await?
}

pub(super) async fn delete_dataset(pool: &PgPool, id: &str) -> Result<(), DeleteError> {
    let run = async {
        let mut tx = pool.begin().await?;
        // The row lock waits for a job being queued on the dataset (FOR KEY SHARE there), so
        // the check below sees that job.
        let found = sqlx::query("SELECT 1 FROM datasets WHERE id = $1 FOR UPDATE")
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?;
        if found.is_none() {
            return Ok(Err(DeleteError::NotFound(id.to_string())));
        }
        let jobs: Vec<String> = sqlx::query_scalar(
            "SELECT DISTINCT j.id FROM job_datasets d JOIN jobs j ON j.id = d.job_id
             WHERE d.dataset_id = $1 AND j.state IN ('queued', 'running') ORDER BY j.id",
        )
        .bind(id)
        .fetch_all(&mut *tx)
        .await?;
        if !jobs.is_empty() {
            return Ok(Err(DeleteError::InUse {
                id: id.to_string(),
                jobs,
            }));
        }
        sqlx::query("DELETE FROM datasets WHERE id = $1")
            .bind(id)
            .execute(&mut *tx)
            .await?;
        tx.commit().await?;
        anyhow::Ok(Ok(()))
    };
    run.await.map_err(DeleteError::Db)?
}

// ---------------------------------------------------------------------------------------------
// Models

pub(super) async fn insert_model(
    pool: &PgPool,
    name: &str,
    spec_json: &str,
    sources: &serde_json::Value,
) -> anyhow::Result<ModelRecord> {
    let id = util::new_id("mdl");
    sqlx::query(
        "INSERT INTO models (id, name, spec_json, sources_json, created_at) VALUES ($1, $2, $3, $4, $5)",
    )
    .bind(&id)
    .bind(name)
    .bind(spec_json)
    .bind(sources.to_string())
    .bind(util::now_rfc3339())
    .execute(pool)
    .await?;
    model(pool, &id)
        .await?
        .ok_or_else(|| anyhow::anyhow!("model {id} vanished"))
}

pub(super) async fn model(pool: &PgPool, id: &str) -> anyhow::Result<Option<ModelRecord>> {
    let row = sqlx::query_as::<_, ModelRow>(
        "SELECT id, name, spec_json, sources_json, created_at FROM models WHERE id = $1",
    )
    .bind(id)
    .fetch_optional(pool)
    .await?;
    row.map(ModelRow::into_record).transpose()
}

pub(super) async fn models(pool: &PgPool) -> anyhow::Result<Vec<ModelRecord>> {
    let rows = sqlx::query_as::<_, ModelRow>(
        "SELECT id, name, spec_json, sources_json, created_at FROM models ORDER BY created_at, id",
    )
    .fetch_all(pool)
    .await?;
    rows.into_iter().map(ModelRow::into_record).collect()
}

pub(super) async fn delete_model(pool: &PgPool, id: &str) -> anyhow::Result<bool> {
    Ok(sqlx::query("DELETE FROM models WHERE id = $1")
        .bind(id)
        .execute(pool)
        .await?
        .rows_affected()
        > 0)
}
