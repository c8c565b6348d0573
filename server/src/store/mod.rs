//! The store: datasets (metadata rows + columnar payloads), jobs, events and results, on SQLite
//! (one file plus a `blobs/` folder beside it) or PostgreSQL (everything in the database, so a
//! worker on another host needs only the URL).
//!
//! `Store::open` picks the backend from what `--db` names: a `postgres://` (or
//! `postgresql://`) URL, else a SQLite file path. The methods are the same on both; each runs
//! its own SQL per backend (SQLite here in `datasets`, `jobs`, `models`; PostgreSQL in `pg`).
//!
//! SQLite runs in WAL mode with a busy timeout. Write transactions are short, start with
//! `BEGIN IMMEDIATE` when they read before writing, and are never held across compute.
//! PostgreSQL transactions are as short; they lock the rows they read before writing
//! (`FOR UPDATE`, and `FOR UPDATE SKIP LOCKED` for a claim, so claimers never wait on
//! each other).

/// Runs each named test body (`async fn(&Store, db: &Path)`) on SQLite and on PostgreSQL
/// (`<name>::sqlite`, `<name>::postgres`; the latter skips with a notice when
/// `CALIB_TEST_PG` is unset, and fails then with `CALIB_REQUIRE_PG=1`).
#[cfg(test)]
macro_rules! on_both_backends {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn sqlite() {
                let dir = std::env::temp_dir().join(format!(
                    "calib-store-{}-{}-{}",
                    stringify!($name),
                    std::process::id(),
                    crate::util::now_ms()
                ));
                let s = crate::store::Store::open(&dir.join("t.db")).await.unwrap();
                super::$name(&s, &dir.join("t.db")).await;
                drop(s);
                let _ = std::fs::remove_dir_all(dir);
            }
            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn postgres() {
                let Some(url) = crate::store::testing::fresh_postgres(stringify!($name)).await else {
                    return;
                };
                let db = std::path::PathBuf::from(url);
                let s = crate::store::Store::open(&db).await.unwrap();
                assert_eq!(s.backend(), "postgres");
                super::$name(&s, &db).await;
            }
        }
    )*};
}

pub mod changes;
pub mod columnar;
pub mod datasets;
pub mod jobs;
pub mod models;
mod pg;
pub mod sweeps;

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use sqlx::postgres::{PgConnectOptions, PgPool, PgPoolOptions};
use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};

/// Payloads above this size go to content-addressed files instead of SQLite blobs
/// (SQLite's own measurements put the break-even near 100 KB; a 300 x 45 static set is
/// ~110 KB of f64, a 100 Hz transient many MB). PostgreSQL keeps every payload in the
/// database (`bytea`).
pub const FILE_THRESHOLD: usize = 1 << 20;

#[derive(Clone)]
pub struct Store {
    db: Db,
    /// SQLite only: where payloads above [`FILE_THRESHOLD`] live.
    blob_dir: PathBuf,
}

/// The backend behind a [`Store`].
#[derive(Clone)]
enum Db {
    Sqlite(SqlitePool),
    Postgres(PgPool),
}

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");
static PG_MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations-pg");

/// The PostgreSQL URL `db` names, if it names one (`postgres://…` or `postgresql://…`).
pub fn postgres_url(db: &Path) -> Option<&str> {
    db.to_str()
        .filter(|s| s.starts_with("postgres://") || s.starts_with("postgresql://"))
}

/// `db` as it may be logged: a PostgreSQL URL without its password.
pub fn display_db(db: &Path) -> String {
    let Some(url) = postgres_url(db) else {
        return db.display().to_string();
    };
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let (authority, tail) = rest.split_at(rest.find(['/', '?']).unwrap_or(rest.len()));
    match authority
        .rsplit_once('@')
        .and_then(|(userinfo, host)| Some((userinfo.split_once(':')?.0, host)))
    {
        Some((user, host)) => format!("{scheme}://{user}:***@{host}{tail}"),
        None => url.to_string(),
    }
}

/// Connections a store keeps at most unless told (`--db-connections`).
pub const DEFAULT_CONNECTIONS: u32 = 8;

impl Store {
    /// Opens the store `db` names and applies the migrations: a `postgres://` URL, or a
    /// SQLite file (created if needed); at most [`DEFAULT_CONNECTIONS`] connections.
    pub async fn open(path: &Path) -> anyhow::Result<Store> {
        Self::open_with(path, DEFAULT_CONNECTIONS).await
    }

    /// [`Store::open`] keeping at most `connections` connections (at least 1).
    pub async fn open_with(path: &Path, connections: u32) -> anyhow::Result<Store> {
        let connections = connections.max(1);
        if let Some(url) = postgres_url(path) {
            return Self::open_postgres(url, connections).await;
        }
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let opts = SqliteConnectOptions::from_str(&format!("sqlite://{}", path.display()))?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Normal)
            .busy_timeout(Duration::from_secs(10))
            .foreign_keys(true);
        // Two processes starting at once on a fresh file would race to create the tables
        // (and to switch the journal mode): one migrates while the other waits for the lock.
        let lock = migration_lock(path).await?;
        let pool = SqlitePoolOptions::new()
            .max_connections(connections)
            .connect_with(opts)
            .await?;
        MIGRATOR.run(&pool).await?;
        drop(lock);
        let blob_dir = path.parent().unwrap_or(Path::new(".")).join("blobs");
        Ok(Store {
            db: Db::Sqlite(pool),
            blob_dir,
        })
    }

    /// Connects to PostgreSQL and migrates (sqlx holds an advisory lock while it migrates,
    /// so processes starting at once on a new database do not race).
    async fn open_postgres(url: &str, connections: u32) -> anyhow::Result<Store> {
        let opts = PgConnectOptions::from_str(url)
            .map_err(|e| anyhow::anyhow!("bad PostgreSQL URL: {e}"))?
            .application_name("calib");
        let pool = PgPoolOptions::new()
            .max_connections(connections)
            .acquire_timeout(Duration::from_secs(10))
            .connect_with(opts)
            .await
            .map_err(|e| anyhow::anyhow!("connecting to PostgreSQL: {e}"))?;
        PG_MIGRATOR.run(&pool).await?;
        Ok(Store {
            db: Db::Postgres(pool),
            blob_dir: PathBuf::new(),
        })
    }

    /// The most connections the store keeps open.
    pub fn max_connections(&self) -> u32 {
        match &self.db {
            Db::Sqlite(pool) => pool.options().get_max_connections(),
            Db::Postgres(pool) => pool.options().get_max_connections(),
        }
    }

    /// Which backend runs: `sqlite` or `postgres`.
    pub fn backend(&self) -> &'static str {
        match self.db {
            Db::Sqlite(_) => "sqlite",
            Db::Postgres(_) => "postgres",
        }
    }

    /// SQLite's journal mode (`wal`); PostgreSQL has none and answers `postgres`.
    pub async fn journal_mode(&self) -> anyhow::Result<String> {
        match &self.db {
            Db::Sqlite(pool) => Ok(sqlx::query_scalar::<_, String>("PRAGMA journal_mode")
                .fetch_one(pool)
                .await?),
            Db::Postgres(_) => Ok("postgres".into()),
        }
    }

    /// Commits a one-row write, so health reflects whether the store can take writes (a
    /// read-only file, a full disk or a stuck lock fail here like every real write would).
    pub async fn check_writable(&self) -> anyhow::Result<()> {
        let now = crate::util::now_rfc3339();
        match &self.db {
            Db::Sqlite(pool) => {
                sqlx::query(
                    "INSERT INTO service_health (id, checked_at) VALUES (1, ?)
                     ON CONFLICT (id) DO UPDATE SET checked_at = excluded.checked_at",
                )
                .bind(now)
                .execute(pool)
                .await?;
            }
            Db::Postgres(pool) => pg::check_writable(pool, &now).await?,
        }
        Ok(())
    }

    fn blob_path(&self, sha: &str) -> PathBuf {
        self.blob_dir.join(&sha[..2]).join(format!("{sha}.cols"))
    }
}

/// Who runs jobs, as the job rows record it: `<id> host=<name> pid=<pid> threads=<n>`.
pub fn worker_identity(id: &str, threads: usize) -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .or_else(|_| std::fs::read_to_string("/etc/hostname"))
        .ok()
        .or_else(|| std::env::var("HOSTNAME").ok())
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "unknown".into());
    format!(
        "{id} host={host} pid={} threads={threads}",
        std::process::id()
    )
}

/// An exclusive lock on `<db>.lock`, held while the database is opened and migrated.
async fn migration_lock(db: &Path) -> anyhow::Result<std::fs::File> {
    let mut name = db.as_os_str().to_owned();
    name.push(".lock");
    let path = PathBuf::from(name);
    tokio::task::spawn_blocking(move || {
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|e| anyhow::anyhow!("opening the lock file {}: {e}", path.display()))?;
        file.lock()
            .map_err(|e| anyhow::anyhow!("locking {}: {e}", path.display()))?;
        Ok(file)
    })
    .await?
}

/// PostgreSQL for tests: each call makes a fresh database on the server `CALIB_TEST_PG`
/// names, so tests running at once never see each other's jobs.
#[doc(hidden)]
pub mod testing {
    use sqlx::Connection as _;

    /// A URL of a new, empty database on `CALIB_TEST_PG`; `None` (with a notice on stderr) when
    /// that is unset, unless `CALIB_REQUIRE_PG=1`, which makes a missing server a failure.
    pub async fn fresh_postgres(tag: &str) -> Option<String> {
        let Some(admin) = std::env::var("CALIB_TEST_PG")
            .ok()
            .filter(|s| !s.is_empty())
        else {
            assert!(
                std::env::var("CALIB_REQUIRE_PG").as_deref() != Ok("1"),
                "CALIB_REQUIRE_PG=1 but CALIB_TEST_PG names no PostgreSQL server (postgres://user@host:port/db)"
            );
            // Straight to stderr, past the test harness's capture, so the skip is seen.
            use std::io::Write as _;
            let _ = writeln!(
                std::io::stderr(),
                "skipping the PostgreSQL variant of `{tag}`: CALIB_TEST_PG is not set"
            );
            return None;
        };
        let name = format!(
            "calib_test_{}_{}",
            tag.chars()
                .map(|c| if c.is_ascii_alphanumeric() {
                    c.to_ascii_lowercase()
                } else {
                    '_'
                })
                .take(30)
                .collect::<String>(),
            crate::util::new_id("db")
                .replace(|c: char| !c.is_ascii_alphanumeric(), "_")
                .to_ascii_lowercase()
        );
        let mut conn = sqlx::PgConnection::connect(&admin)
            .await
            .unwrap_or_else(|e| panic!("connecting to CALIB_TEST_PG ({admin}): {e}"));
        sqlx::raw_sql(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
            .execute(&mut conn)
            .await
            .unwrap_or_else(|e| panic!("creating the test database {name}: {e}"));
        Some(with_database(&admin, &name))
    }

    /// `url` with its database replaced by `name`.
    pub fn with_database(url: &str, name: &str) -> String {
        let (base, query) = match url.find('?') {
            Some(q) => url.split_at(q),
            None => (url, ""),
        };
        let authority = base.find("://").map_or(0, |i| i + 3);
        let host_end = base[authority..]
            .find('/')
            .map_or(base.len(), |i| authority + i);
        format!("{}/{name}{query}", &base[..host_end])
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn logged_urls_hide_the_password() {
        use super::display_db;
        use std::path::Path;
        assert_eq!(
            display_db(Path::new(
                "postgres://calib:s3cr@t@db.lan:5432/calib?sslmode=require"
            )),
            "postgres://calib:***@db.lan:5432/calib?sslmode=require"
        );
        assert_eq!(
            display_db(Path::new("postgresql://calib@db.lan/calib")),
            "postgresql://calib@db.lan/calib"
        );
        assert_eq!(display_db(Path::new("data/calib.db")), "data/calib.db");
    }

    #[test]
    fn test_urls_name_the_database() {
        use super::testing::with_database;
        assert_eq!(
            with_database("postgres://u@h:5/postgres?sslmode=disable", "x"),
            "postgres://u@h:5/x?sslmode=disable"
        );
        assert_eq!(with_database("postgres://u@h", "x"), "postgres://u@h/x");
    }

    #[tokio::test]
    async fn opens_postgres_and_migrates() {
        let Some(url) = super::testing::fresh_postgres("open").await else {
            return;
        };
        let store = super::Store::open(std::path::Path::new(&url))
            .await
            .unwrap();
        assert_eq!(store.backend(), "postgres");
        store.check_writable().await.unwrap();
        assert!(store.datasets().await.unwrap().is_empty());
        assert!(store.models().await.unwrap().is_empty());
        assert_eq!(store.max_connections(), super::DEFAULT_CONNECTIONS);
        // A second process on the same database finds it migrated, with its own pool size.
        let again = super::Store::open_with(std::path::Path::new(&url), 3)
            .await
            .unwrap();
        assert!(again.jobs(None, None).await.unwrap().is_empty());
        assert_eq!(again.max_connections(), 3);
    }

    #[tokio::test]
    async fn opens_in_wal_mode_and_migrates() {
        let dir = std::env::temp_dir().join(format!("calib-store-{}", std::process::id()));
        let store = super::Store::open(&dir.join("t.db")).await.unwrap();
        assert_eq!(store.journal_mode().await.unwrap(), "wal");
        assert_eq!(store.max_connections(), super::DEFAULT_CONNECTIONS);
        let small = super::Store::open_with(&dir.join("t.db"), 2).await.unwrap();
        assert_eq!(small.max_connections(), 2);
        assert!(store.datasets().await.unwrap().is_empty());
        assert!(store.models().await.unwrap().is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
