//! What other connections changed in the store, as soon as this process can tell: a job was
//! queued, or a job has new events. The runner claims at once instead of at its next poll, and
//! the event feeds read at once instead of at theirs; both polls stay as the fallback (a lease
//! that expires is no commit, and a lost notification must not lose a job).
//!
//! - SQLite: `PRAGMA data_version` on a connection of its own, read every [`SQLITE_WATCH`].
//!   Its value changes whenever any other connection (of this process or another on the same
//!   file) committed; then one indexed read tells whether a job is queued, and one read of the
//!   event rows past the last one seen (by rowid) names the jobs with new events. All are
//!   reads (the WAL index in shared memory, a few pages): no lock, no write.
//! - PostgreSQL: `LISTEN` on [`JOBS_CHANNEL`] and [`EVENTS_CHANNEL`], on a connection of its
//!   own (outside the store's pool). The store's writes `NOTIFY` inside their transaction, so
//!   a notification arrives only once the row it announces is committed.

use std::collections::VecDeque;
use std::time::Duration;

use sqlx::ConnectOptions as _;
use sqlx::postgres::{PgListener, PgPoolOptions};
use sqlx::sqlite::SqliteConnection;

use super::{Db, Store};

/// How often a SQLite store looks at `PRAGMA data_version` (a job queued by another process
/// waits half of this on average before its claim starts).
pub const SQLITE_WATCH: Duration = Duration::from_millis(5);

/// The PostgreSQL channel a newly queued (or requeued) job is announced on; the payload is its kind.
pub const JOBS_CHANNEL: &str = "calib_jobs";
/// The PostgreSQL channel a job's new event is announced on; the payload is the job's id.
pub const EVENTS_CHANNEL: &str = "calib_events";

/// One change another connection committed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Change {
    /// A job may be waiting to be claimed.
    Queued,
    /// The job with this id has new events; `None`: any job may have (notifications were lost).
    Events(Option<String>),
}

/// The changes of one store, in the order they were seen.
pub struct Changes {
    inner: Inner,
    pending: VecDeque<Change>,
}

enum Inner {
    Sqlite {
        conn: SqliteConnection,
        version: i64,
        /// The rowid of the last event row seen.
        event: i64,
    },
    Postgres(PgListener),
}

impl Store {
    /// Starts watching the store for commits of other connections (see the module doc); of
    /// queued jobs only, unless `events` (a process without watchers needs no event news).
    pub async fn changes(&self, events: bool) -> anyhow::Result<Changes> {
        let inner = match &self.db {
            Db::Sqlite(pool) => {
                let mut conn = pool.connect_options().connect().await?;
                let version = sqlx::query_scalar("PRAGMA data_version")
                    .fetch_one(&mut conn)
                    .await?;
                // Without `events`, past every row there will ever be: none is read.
                let event = match events {
                    true => {
                        sqlx::query_scalar("SELECT COALESCE(MAX(rowid), 0) FROM job_events")
                            .fetch_one(&mut conn)
                            .await?
                    }
                    false => i64::MAX,
                };
                Inner::Sqlite {
                    conn,
                    version,
                    event,
                }
            }
            Db::Postgres(pool) => {
                // A pool of its own, so the listening connection never takes one of the store's.
                let own = PgPoolOptions::new()
                    .max_connections(1)
                    .acquire_timeout(Duration::from_secs(10))
                    .connect_with(pool.connect_options().as_ref().clone())
                    .await?;
                let mut listener = PgListener::connect_with(&own).await?;
                listener.listen(JOBS_CHANNEL).await?;
                if events {
                    listener.listen(EVENTS_CHANNEL).await?;
                }
                Inner::Postgres(listener)
            }
        };
        Ok(Changes {
            inner,
            pending: VecDeque::new(),
        })
    }
}

impl Changes {
    /// The next change. On PostgreSQL a lost connection (reconnected at once) reports both a
    /// queued job and events of any job, as notifications sent meanwhile are gone.
    pub async fn next(&mut self) -> anyhow::Result<Change> {
        loop {
            if let Some(c) = self.pending.pop_front() {
                return Ok(c);
            }
            match &mut self.inner {
                Inner::Sqlite {
                    conn,
                    version,
                    event,
                } => {
                    tokio::time::sleep(SQLITE_WATCH).await;
                    let now: i64 = sqlx::query_scalar("PRAGMA data_version")
                        .fetch_one(&mut *conn)
                        .await?;
                    if now == *version {
                        continue;
                    }
                    *version = now;
                    let queued: bool = sqlx::query_scalar(
                        "SELECT EXISTS (SELECT 1 FROM jobs WHERE state = 'queued')",
                    )
                    .fetch_one(&mut *conn)
                    .await?;
                    if queued {
                        self.pending.push_back(Change::Queued);
                    }
                    let rows: Vec<(i64, String)> = if *event == i64::MAX {
                        Vec::new()
                    } else {
                        sqlx::query_as(
                            "SELECT rowid, job_id FROM job_events WHERE rowid > ? ORDER BY rowid",
                        )
                        .bind(*event)
                        .fetch_all(&mut *conn)
                        .await?
                    };
                    for (rowid, job) in rows {
                        *event = rowid;
                        let c = Change::Events(Some(job));
                        if !self.pending.contains(&c) {
                            self.pending.push_back(c);
                        }
                    }
                }
                Inner::Postgres(listener) => match listener.try_recv().await? {
                    Some(n) if n.channel() == JOBS_CHANNEL => return Ok(Change::Queued),
                    Some(n) => return Ok(Change::Events(Some(n.payload().to_string()))),
                    None => {
                        self.pending.push_back(Change::Queued);
                        self.pending.push_back(Change::Events(None));
                    }
                },
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::Change;
    use crate::store::Store;
    use crate::store::jobs::Finish;

    on_both_backends!(commits_of_another_store_are_announced);
    on_both_backends!(a_sweep_of_another_store_is_announced);

    /// The next change, failing after 5 s (the watch has no poll to fall back on, so a
    /// change it misses never arrives).
    async fn next(c: &mut super::Changes) -> Change {
        tokio::time::timeout(Duration::from_secs(5), c.next())
            .await
            .expect("a change within 5 s")
            .unwrap()
    }

    /// Another store on the same database (as another process) queues a job, claims it,
    /// records progress and requeues it: this one hears of the queued job, of the job's
    /// events by its id, and of the requeued job, in that order.
    async fn commits_of_another_store_are_announced(s: &Store, db: &std::path::Path) {
        let mut changes = s.changes(true).await.unwrap();
        let mut jobs_only = s.changes(false).await.unwrap();
        let other = Store::open(db).await.unwrap();
        let id = other
            .insert_job("spin", "{}", &[], 3)
            .await
            .unwrap()
            .unwrap()
            .id;
        assert_eq!(next(&mut changes).await, Change::Queued);
        let c = other
            .claim("w1", 60_000, &["spin"], true)
            .await
            .unwrap()
            .unwrap();
        other
            .record_progress(&id, &c.token, r#"{"fraction":0.5}"#)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(next(&mut changes).await, Change::Events(Some(id.clone())));
        assert!(other.finish(&id, &c.token, Finish::Requeue).await.unwrap());
        assert_eq!(next(&mut changes).await, Change::Queued);
        // A watch of queued jobs alone hears of them (the first, or at least the requeued
        // one), never of events.
        assert_eq!(next(&mut jobs_only).await, Change::Queued);
        while let Ok(c) = tokio::time::timeout(Duration::from_millis(200), jobs_only.next()).await {
            assert_eq!(c.unwrap(), Change::Queued);
        }
    }

    /// Another store queues a sweep: this one hears of its queued children (they are inserted
    /// beside the parent, not through `insert_job`).
    async fn a_sweep_of_another_store_is_announced(s: &Store, db: &std::path::Path) {
        let mut jobs_only = s.changes(false).await.unwrap();
        let other = Store::open(db).await.unwrap();
        let child = || crate::store::sweeps::NewChild {
            kind: "spin".into(),
            spec_json: "{}".into(),
            datasets: vec![],
        };
        other
            .insert_sweep("{}", &[], &[child(), child()], 3)
            .await
            .unwrap()
            .unwrap();
        assert_eq!(next(&mut jobs_only).await, Change::Queued);
    }
}
