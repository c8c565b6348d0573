//! Sweeps in the store: a parent job of kind `sweep` and its child jobs (`jobs.parent`), on
//! both backends (SQLite and PostgreSQL SQL side by side, as the few statements are the same).
//!
//! The parent is inserted `running` with no lease, so no claim ever picks it (claims take
//! `queued` rows and `running` rows whose lease expired; a lease of `NULL` never expires) and it
//! holds no worker. Whichever transaction ends a child (finish, cancel of a queued child, a
//! claim that gives up on it) also settles the parent: it recounts the children, writes the
//! parent's progress, and when the last child ended, the parent's terminal state
//! (docs/api.md, "Sweeps"). On PostgreSQL that transaction locks the child's row before the
//! parent's; a cancel of the parent locks the children (in queue order) before the parent, so
//! no two transactions wait on each other in a cycle.

use sqlx::postgres::PgConnection;
use sqlx::sqlite::SqliteConnection;

use super::jobs::{CancelError, JobRecord, JobState, state_event};
use super::{Db, Store};
use crate::util;

/// The kind of a parent job.
pub const SWEEP_KIND: &str = "sweep";

/// A child job to queue with its sweep.
pub struct NewChild {
    pub kind: String,
    pub spec_json: String,
    pub datasets: Vec<String>,
}

/// The children of one sweep by state.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Tally {
    pub queued: u64,
    pub running: u64,
    pub succeeded: u64,
    pub failed: u64,
    pub cancelled: u64,
}

impl Tally {
    fn from_counts(counts: &[(String, i64)]) -> Tally {
        let mut t = Tally::default();
        for (state, n) in counts {
            let n = *n as u64;
            match JobState::parse(state) {
                Some(JobState::Queued) => t.queued += n,
                Some(JobState::Running) => t.running += n,
                Some(JobState::Succeeded) => t.succeeded += n,
                Some(JobState::Failed) => t.failed += n,
                Some(JobState::Cancelled) => t.cancelled += n,
                None => {}
            }
        }
        t
    }

    pub fn total(&self) -> u64 {
        self.queued + self.running + self.ended()
    }

    pub fn ended(&self) -> u64 {
        self.succeeded + self.failed + self.cancelled
    }

    /// The parent's progress: the share of children that ended, with the counts as metrics.
    pub fn progress_json(&self) -> String {
        let total = self.total().max(1);
        serde_json::json!({
            "fraction": self.ended() as f64 / total as f64,
            "phase": "children",
            "message": format!(
                "{} of {} children ended: {} succeeded, {} failed, {} cancelled",
                self.ended(), self.total(), self.succeeded, self.failed, self.cancelled
            ),
            "metrics": {
                "queued": self.queued, "running": self.running, "succeeded": self.succeeded,
                "failed": self.failed, "cancelled": self.cancelled,
            },
        })
        .to_string()
    }

    /// The parent's terminal state once every child ended (docs/api.md, "Sweeps"): cancelled
    /// when its cancel was requested, else succeeded when at least one child succeeded (the
    /// others are listed in its result), else failed.
    pub fn outcome(&self, cancel_requested: bool) -> Option<(JobState, Option<String>)> {
        if self.queued + self.running > 0 {
            return None;
        }
        Some(if cancel_requested {
            (JobState::Cancelled, None)
        } else if self.succeeded > 0 {
            (JobState::Succeeded, None)
        } else {
            (
                JobState::Failed,
                Some(format!(
                    "none of the {} children succeeded ({} failed, {} cancelled)",
                    self.total(),
                    self.failed,
                    self.cancelled
                )),
            )
        })
    }
}

macro_rules! settle_body {
    ($conn:expr, $parent:expr, $lock:literal, $counts:literal, $progress:literal, $end:literal, $append:path) => {{
        let conn = $conn;
        let parent: &str = $parent;
        let row: Option<(String, bool)> = sqlx::query_as($lock)
            .bind(parent)
            .fetch_optional(&mut *conn)
            .await?;
        let Some((state, cancel_requested)) = row else {
            return Ok(());
        };
        if JobState::parse(&state).is_none_or(|s| s.is_terminal()) {
            return Ok(());
        }
        let counts: Vec<(String, i64)> = sqlx::query_as($counts)
            .bind(parent)
            .fetch_all(&mut *conn)
            .await?;
        let tally = Tally::from_counts(&counts);
        let progress = tally.progress_json();
        sqlx::query($progress)
            .bind(&progress)
            .bind(parent)
            .execute(&mut *conn)
            .await?;
        $append(&mut *conn, parent, "progress", &progress).await?;
        if let Some((state, error)) = tally.outcome(cancel_requested) {
            sqlx::query($end)
                .bind(state.as_str())
                .bind(error.as_deref())
                .bind(util::now_rfc3339())
                .bind(parent)
                .execute(&mut *conn)
                .await?;
            $append(
                &mut *conn,
                parent,
                "state",
                &state_event(state, error.as_deref()),
            )
            .await?;
        }
        Ok(())
    }};
}

/// Settles sweep `parent` in the caller's SQLite transaction (`BEGIN IMMEDIATE`).
pub(super) async fn settle_sqlite(conn: &mut SqliteConnection, parent: &str) -> anyhow::Result<()> {
    settle_body!(
        conn,
        parent,
        "SELECT state, cancel_requested FROM jobs WHERE id = ?",
        "SELECT state, COUNT(*) FROM jobs WHERE parent = ? GROUP BY state",
        "UPDATE jobs SET progress_json = ? WHERE id = ?",
        "UPDATE jobs SET state = ?, error = ?, finished_at = ? WHERE id = ?",
        super::jobs::append_event
    )
}

/// Settles sweep `parent` in the caller's PostgreSQL transaction, locking the parent's row.
pub(super) async fn settle_pg(conn: &mut PgConnection, parent: &str) -> anyhow::Result<()> {
    settle_body!(
        conn,
        parent,
        "SELECT state, cancel_requested FROM jobs WHERE id = $1 FOR UPDATE",
        "SELECT state, COUNT(*) FROM jobs WHERE parent = $1 GROUP BY state",
        "UPDATE jobs SET progress_json = $1 WHERE id = $2",
        "UPDATE jobs SET state = $1, error = $2, finished_at = $3 WHERE id = $4",
        super::pg::append_event
    )
}

/// After child `child` reached a terminal state in the caller's transaction: settles its
/// sweep, if it has one.
pub(super) async fn child_ended_sqlite(
    conn: &mut SqliteConnection,
    child: &str,
) -> anyhow::Result<()> {
    let parent: Option<String> = sqlx::query_scalar("SELECT parent FROM jobs WHERE id = ?")
        .bind(child)
        .fetch_optional(&mut *conn)
        .await?
        .flatten();
    match parent {
        Some(p) => settle_sqlite(conn, &p).await,
        None => Ok(()),
    }
}

/// [`child_ended_sqlite`] on PostgreSQL (the child's row is locked by the caller).
pub(super) async fn child_ended_pg(conn: &mut PgConnection, child: &str) -> anyhow::Result<()> {
    let parent: Option<String> = sqlx::query_scalar("SELECT parent FROM jobs WHERE id = $1")
        .bind(child)
        .fetch_optional(&mut *conn)
        .await?
        .flatten();
    match parent {
        Some(p) => settle_pg(conn, &p).await,
        None => Ok(()),
    }
}

/// The SQL of [`Store::insert_sweep`] on one backend (placeholders differ).
struct InsertSql {
    dataset_exists: &'static str,
    job: &'static str,
    link: &'static str,
    progress: &'static str,
}

const SQLITE_INSERT: InsertSql = InsertSql {
    dataset_exists: "SELECT 1 FROM datasets WHERE id = ?",
    job: "INSERT INTO jobs (id, kind, spec_json, state, max_attempts, created_at, started_at, parent) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
    link: "INSERT INTO job_datasets (job_id, position, dataset_id) VALUES (?, ?, ?)",
    progress: "UPDATE jobs SET progress_json = ? WHERE id = ?",
};

const PG_INSERT: InsertSql = InsertSql {
    // FOR KEY SHARE: as `insert_job`, a concurrent delete of the dataset waits for the commit.
    dataset_exists: "SELECT 1 FROM datasets WHERE id = $1 FOR KEY SHARE",
    job: "INSERT INTO jobs (id, kind, spec_json, state, max_attempts, created_at, started_at, parent) VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
    link: "INSERT INTO job_datasets (job_id, position, dataset_id) VALUES ($1, $2, $3)",
    progress: "UPDATE jobs SET progress_json = $1 WHERE id = $2",
};

/// The rows of one job as [`Store::insert_sweep`] writes them.
struct Row<'a> {
    id: &'a str,
    kind: &'a str,
    spec_json: &'a str,
    state: &'a str,
    parent: Option<&'a str>,
    datasets: &'a [String],
}

/// The body of [`Store::insert_sweep`] in transaction `$tx` with SQL `$sql`: the datasets'
/// check, the parent and its progress, the children. Evaluates to `Err(missing dataset id)`
/// or `Ok(())`.
macro_rules! insert_sweep_body {
    ($tx:expr, $sql:expr, $all:expr, $rows:expr, $parent:expr, $progress:expr, $max:expr) => {{
        let mut missing = None;
        for ds in $all {
            let found = sqlx::query($sql.dataset_exists)
                .bind(ds)
                .fetch_optional(&mut *$tx)
                .await?;
            if found.is_none() {
                missing = Some(ds.clone());
                break;
            }
        }
        if let Some(m) = missing {
            Err(m)
        } else {
            let now = util::now_rfc3339();
            for r in $rows {
                let started: Option<&str> = (r.state == "running").then_some(now.as_str());
                sqlx::query($sql.job)
                    .bind(r.id)
                    .bind(r.kind)
                    .bind(r.spec_json)
                    .bind(r.state)
                    .bind(i64::from($max))
                    .bind(&now)
                    .bind(started)
                    .bind(r.parent)
                    .execute(&mut *$tx)
                    .await?;
                for (pos, ds) in r.datasets.iter().enumerate() {
                    sqlx::query($sql.link)
                        .bind(r.id)
                        .bind(pos as i64)
                        .bind(ds)
                        .execute(&mut *$tx)
                        .await?;
                }
            }
            sqlx::query($sql.progress)
                .bind($progress)
                .bind($parent)
                .execute(&mut *$tx)
                .await?;
            Ok(())
        }
    }};
}

impl Store {
    /// Queues sweep `spec_json` (parent of kind [`SWEEP_KIND`], `running` with no lease) and
    /// its children in one transaction. Fails with the id of the first input dataset that
    /// does not exist.
    pub async fn insert_sweep(
        &self,
        spec_json: &str,
        datasets: &[String],
        children: &[NewChild],
        max_attempts: u32,
    ) -> anyhow::Result<Result<JobRecord, String>> {
        let id = util::new_id("job");
        let mut all: Vec<&String> = datasets.iter().collect();
        all.extend(children.iter().flat_map(|c| &c.datasets));
        all.sort();
        all.dedup();
        let progress = Tally {
            queued: children.len() as u64,
            ..Tally::default()
        }
        .progress_json();
        let child_ids: Vec<String> = children.iter().map(|_| util::new_id("job")).collect();
        let mut rows = vec![Row {
            id: &id,
            kind: SWEEP_KIND,
            spec_json,
            state: "running",
            parent: None,
            datasets,
        }];
        rows.extend(children.iter().zip(&child_ids).map(|(c, cid)| Row {
            id: cid,
            kind: &c.kind,
            spec_json: &c.spec_json,
            state: "queued",
            parent: Some(id.as_str()),
            datasets: &c.datasets,
        }));
        let done: Result<(), String> = match &self.db {
            Db::Sqlite(pool) => {
                let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
                let r =
                    insert_sweep_body!(tx, SQLITE_INSERT, all, &rows, &id, &progress, max_attempts);
                if r.is_ok() {
                    tx.commit().await?;
                }
                r
            }
            Db::Postgres(pool) => {
                let mut tx = pool.begin().await?;
                let r = insert_sweep_body!(tx, PG_INSERT, all, &rows, &id, &progress, max_attempts);
                if r.is_ok() {
                    // Listening workers hear of the queued children at commit, as of any job.
                    let mut kinds: Vec<&str> = children.iter().map(|c| c.kind.as_str()).collect();
                    kinds.sort();
                    kinds.dedup();
                    for kind in kinds {
                        super::pg::notify_queued(&mut tx, kind).await?;
                    }
                    tx.commit().await?;
                }
                r
            }
        };
        if let Err(missing) = done {
            return Ok(Err(missing));
        }
        Ok(Ok(self
            .job(&id)
            .await?
            .ok_or_else(|| anyhow::anyhow!("job vanished"))?))
    }

    /// Cancels sweep `id` if it is one (`None` otherwise): its queued children end at once,
    /// its running children are flagged (their runners stop them within a second), and the
    /// sweep ends cancelled with its last child.
    pub(super) async fn cancel_sweep(&self, id: &str) -> Option<Result<JobState, CancelError>> {
        let run = async {
            match &self.db {
                Db::Sqlite(pool) => {
                    let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
                    let row: Option<(String, String)> =
                        sqlx::query_as("SELECT kind, state FROM jobs WHERE id = ?")
                            .bind(id)
                            .fetch_optional(&mut *tx)
                            .await?;
                    let Some((_, state)) = row.filter(|(k, _)| k == SWEEP_KIND) else {
                        return anyhow::Ok(None);
                    };
                    let state = JobState::parse(&state)
                        .ok_or_else(|| anyhow::anyhow!("bad state {state}"))?;
                    if state.is_terminal() {
                        return Ok(Some(Err(CancelError::Ended(id.into(), state.as_str()))));
                    }
                    sqlx::query("UPDATE jobs SET cancel_requested = 1 WHERE id = ? OR (parent = ? AND state = 'running')")
                        .bind(id)
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                    let queued: Vec<String> = sqlx::query_scalar(
                        "UPDATE jobs SET state = 'cancelled', finished_at = ? WHERE parent = ? AND state = 'queued' RETURNING id",
                    )
                    .bind(util::now_rfc3339())
                    .bind(id)
                    .fetch_all(&mut *tx)
                    .await?;
                    for child in &queued {
                        super::jobs::append_event(
                            &mut tx,
                            child,
                            "state",
                            &state_event(JobState::Cancelled, None),
                        )
                        .await?;
                    }
                    settle_sqlite(&mut tx, id).await?;
                    tx.commit().await?;
                    Ok(Some(Ok(state)))
                }
                Db::Postgres(pool) => {
                    let kind: Option<String> =
                        sqlx::query_scalar("SELECT kind FROM jobs WHERE id = $1")
                            .bind(id)
                            .fetch_optional(pool)
                            .await?;
                    if kind.as_deref() != Some(SWEEP_KIND) {
                        return Ok(None);
                    }
                    let mut tx = pool.begin().await?;
                    // The children first, then the parent (see the module's lock order).
                    let children: Vec<(String, String)> = sqlx::query_as(
                        "SELECT id, state FROM jobs WHERE parent = $1 ORDER BY num FOR UPDATE",
                    )
                    .bind(id)
                    .fetch_all(&mut *tx)
                    .await?;
                    let state: String =
                        sqlx::query_scalar("SELECT state FROM jobs WHERE id = $1 FOR UPDATE")
                            .bind(id)
                            .fetch_one(&mut *tx)
                            .await?;
                    let state = JobState::parse(&state)
                        .ok_or_else(|| anyhow::anyhow!("bad state {state}"))?;
                    if state.is_terminal() {
                        return Ok(Some(Err(CancelError::Ended(id.into(), state.as_str()))));
                    }
                    sqlx::query("UPDATE jobs SET cancel_requested = TRUE WHERE id = $1 OR (parent = $1 AND state = 'running')")
                        .bind(id)
                        .execute(&mut *tx)
                        .await?;
                    let now = util::now_rfc3339();
                    for (child, s) in &children {
                        if s != "queued" {
                            continue;
                        }
                        sqlx::query(
                            "UPDATE jobs SET state = 'cancelled', finished_at = $1 WHERE id = $2",
                        )
                        .bind(&now)
                        .bind(child)
                        .execute(&mut *tx)
                        .await?;
                        super::pg::append_event(
                            &mut tx,
                            child,
                            "state",
                            &state_event(JobState::Cancelled, None),
                        )
                        .await?;
                    }
                    settle_pg(&mut tx, id).await?;
                    tx.commit().await?;
                    Ok(Some(Ok(state)))
                }
            }
        };
        match run.await {
            Ok(None) => None,
            Ok(Some(r)) => Some(r),
            Err(e) => Some(Err(CancelError::Db(e))),
        }
    }
}

#[cfg(test)]
mod tests;
