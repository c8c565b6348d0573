//! The SQLite store: datasets (metadata rows + columnar payloads), jobs, events and results.
//!
//! SQLite runs in WAL mode with a busy timeout. Write transactions are short, start with
//! `BEGIN IMMEDIATE` when they read before writing, and are never held across compute.

pub mod columnar;
pub mod datasets;
pub mod jobs;
pub mod models;

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Duration;

use sqlx::sqlite::{
    SqliteConnectOptions, SqliteJournalMode, SqlitePool, SqlitePoolOptions, SqliteSynchronous,
};

/// Payloads above this size go to content-addressed files instead of SQLite blobs
/// (SQLite's own measurements put the break-even near 100 KB; a 300 x 45 static set is
/// ~110 KB of f64, a 100 Hz transient many MB).
pub const FILE_THRESHOLD: usize = 1 << 20;

#[derive(Clone)]
pub struct Store {
    pub pool: SqlitePool,
    blob_dir: PathBuf,
}

static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("../migrations");

impl Store {
    /// Opens (creating if needed) the database at `path` and applies the migrations.
    pub async fn open(path: &Path) -> anyhow::Result<Store> {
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
            .max_connections(8)
            .connect_with(opts)
            .await?;
        MIGRATOR.run(&pool).await?;
        drop(lock);
        let blob_dir = path.parent().unwrap_or(Path::new(".")).join("blobs");
        Ok(Store { pool, blob_dir })
    }

    pub async fn journal_mode(&self) -> anyhow::Result<String> {
        Ok(sqlx::query_scalar::<_, String>("PRAGMA journal_mode")
            .fetch_one(&self.pool)
            .await?)
    }

    /// Commits a one-row write, so health reflects whether the store can take writes (a
    /// read-only file, a full disk or a stuck lock fail here like every real write would).
    pub async fn check_writable(&self) -> anyhow::Result<()> {
        sqlx::query(
            "INSERT INTO service_health (id, checked_at) VALUES (1, ?)
             ON CONFLICT (id) DO UPDATE SET checked_at = excluded.checked_at",
        )
        .bind(crate::util::now_rfc3339())
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    fn blob_path(&self, sha: &str) -> PathBuf {
        self.blob_dir.join(&sha[..2]).join(format!("{sha}.cols"))
    }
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

#[cfg(test)]
mod tests {
    #[tokio::test]
    async fn opens_in_wal_mode_and_migrates() {
        let dir = std::env::temp_dir().join(format!("calib-store-{}", std::process::id()));
        let store = super::Store::open(&dir.join("t.db")).await.unwrap();
        assert_eq!(store.journal_mode().await.unwrap(), "wal");
        assert!(store.datasets().await.unwrap().is_empty());
        assert!(store.models().await.unwrap().is_empty());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
