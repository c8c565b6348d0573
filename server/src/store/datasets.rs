//! Datasets: stored atomically, deduplicated by their bytes, name, kind and metadata; the same
//! bytes under other metadata share one payload file.

use std::io::Write as _;

use calib_worker::meta::{DatasetKind, EngineMeta};
use calib_worker::table::{ColumnStats, Table};
use serde::Serialize;
use sqlx::Row as _;

use super::{Db, FILE_THRESHOLD, Store, columnar, pg};
use crate::util;

/// A dataset's metadata as stored.
#[derive(Debug, Clone, Serialize)]
pub struct DatasetRecord {
    pub id: String,
    pub name: String,
    pub kind: DatasetKind,
    pub rows: u64,
    pub columns: Vec<String>,
    pub sha256: String,
    pub created_at: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub meta: Option<EngineMeta>,
    pub bytes: u64,
    pub storage: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub source_job: Option<String>,
    #[serde(skip)]
    pub stats: Vec<(String, Option<ColumnStats>)>,
}

/// What to store: a parsed table with its provenance.
pub struct NewDataset<'a> {
    pub name: &'a str,
    pub kind: DatasetKind,
    pub meta: Option<&'a EngineMeta>,
    /// SHA-256 of the bytes the table came from (the upload, or the CSV a job produced).
    pub sha256: String,
    pub table: &'a Table,
    pub source_job: Option<&'a str>,
}

#[derive(Debug, thiserror::Error)]
pub enum DeleteError {
    #[error("no dataset {0}")]
    NotFound(String),
    #[error("dataset {id} is used by queued or running jobs: {jobs:?}")]
    InUse { id: String, jobs: Vec<String> },
    #[error(transparent)]
    Db(#[from] anyhow::Error),
}

pub(super) const COLUMNS: &str = "id, name, kind, rows, columns_json, sha256, created_at, meta_json, bytes, storage, source_job, stats_json";

/// A `datasets` row as both backends return it (`COLUMNS`).
#[derive(sqlx::FromRow)]
pub(super) struct DatasetRow {
    id: String,
    name: String,
    kind: String,
    rows: i64,
    columns_json: String,
    sha256: String,
    created_at: String,
    meta_json: Option<String>,
    bytes: i64,
    storage: String,
    source_job: Option<String>,
    stats_json: String,
}

impl DatasetRow {
    pub(super) fn into_record(self) -> anyhow::Result<DatasetRecord> {
        let kind = self.kind;
        let stats: Vec<(String, Option<StatsRow>)> = serde_json::from_str(&self.stats_json)?;
        Ok(DatasetRecord {
            id: self.id,
            name: self.name,
            kind: DatasetKind::parse(&kind).ok_or_else(|| anyhow::anyhow!("bad kind {kind}"))?,
            rows: self.rows as u64,
            columns: serde_json::from_str(&self.columns_json)?,
            sha256: self.sha256,
            created_at: self.created_at,
            meta: self
                .meta_json
                .map(|m| serde_json::from_str(&m))
                .transpose()?,
            bytes: self.bytes as u64,
            storage: self.storage,
            source_job: self.source_job,
            stats: stats
                .into_iter()
                .map(|(n, s)| {
                    (
                        n,
                        s.map(|s| ColumnStats {
                            min: s.0,
                            max: s.1,
                            mean: s.2,
                        }),
                    )
                })
                .collect(),
        })
    }
}

/// Stats as stored: (min, max, mean).
pub(super) type StatsRow = (f64, f64, f64);

/// A table's column stats as stored.
pub(super) fn stats_of(table: &Table) -> Vec<(String, Option<StatsRow>)> {
    table
        .stats()
        .into_iter()
        .map(|(n, s)| (n, s.map(|s| (s.min, s.max, s.mean))))
        .collect()
}

/// The key a dataset is deduplicated by: the hash of its bytes with its name, kind and
/// engine metadata. The same bytes with other metadata are another dataset.
pub(super) fn identity(new: &NewDataset<'_>, meta_json: Option<&str>) -> String {
    let mut key = String::new();
    for part in [
        new.sha256.as_str(),
        new.kind.as_str(),
        new.name,
        meta_json.unwrap_or(""),
        new.source_job.unwrap_or(""),
    ] {
        key.push_str(&part.len().to_string());
        key.push(':');
        key.push_str(part);
    }
    util::sha256_hex(key.as_bytes())
}

impl Store {
    /// Stores a dataset, or returns the existing one with the same bytes, name, kind and
    /// metadata (`true` = existed). Datasets with the same bytes share one payload file.
    /// The payload file (if any) is written and synced before the metadata row commits, so a
    /// crash leaves at worst an orphan file, never a row without data.
    pub async fn insert_dataset(
        &self,
        new: NewDataset<'_>,
    ) -> anyhow::Result<(DatasetRecord, bool)> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::insert_dataset(pg, new).await,
        };
        let meta_json = new.meta.map(serde_json::to_string).transpose()?;
        let identity = identity(&new, meta_json.as_deref());
        if let Some(existing) = self.dataset_where("identity", &identity).await? {
            return Ok((existing, true));
        }
        let id = util::new_id("ds");
        let created_at = util::now_rfc3339();
        let stats = stats_of(new.table);
        let bytes = columnar::encoded_len(new.table);
        let in_file = bytes > FILE_THRESHOLD;
        let path = self.blob_path(&new.sha256);
        // A file that vanishes between writing it and committing (a concurrent delete of the
        // last dataset sharing it) is written again.
        for _ in 0..3 {
            if in_file && !tokio::fs::try_exists(&path).await? {
                // Encoded straight into the file: a large payload is never copied in memory.
                tokio::task::block_in_place(|| write_file_atomically(&path, new.table))?;
            }
            let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
            let existing = sqlx::query("SELECT id FROM datasets WHERE identity = ?")
                .bind(&identity)
                .fetch_optional(&mut *tx)
                .await?;
            if existing.is_some() {
                drop(tx);
                let rec = self
                    .dataset_where("identity", &identity)
                    .await?
                    .ok_or_else(|| anyhow::anyhow!("vanished"))?;
                return Ok((rec, true));
            }
            if in_file && !tokio::fs::try_exists(&path).await? {
                continue;
            }
            sqlx::query(
                "INSERT INTO datasets (id, name, kind, identity, sha256, rows, columns_json, stats_json, meta_json, bytes, storage, source_job, created_at)
                 VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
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
            .bind(if in_file { "file" } else { "blob" })
            .bind(new.source_job)
            .bind(&created_at)
            .execute(&mut *tx)
            .await?;
            if !in_file {
                sqlx::query("INSERT INTO dataset_blobs (dataset_id, data) VALUES (?, ?)")
                    .bind(&id)
                    .bind(columnar::encode(new.table))
                    .execute(&mut *tx)
                    .await?;
            }
            tx.commit().await?;
            let rec = self
                .dataset(&id)
                .await?
                .ok_or_else(|| anyhow::anyhow!("dataset {id} vanished"))?;
            return Ok((rec, false));
        }
        anyhow::bail!("the payload file {} keeps vanishing", path.display())
    }

    async fn dataset_where(
        &self,
        column: &'static str,
        value: &str,
    ) -> anyhow::Result<Option<DatasetRecord>> {
        let q = format!(
            "SELECT {COLUMNS} FROM datasets WHERE {column} = ? ORDER BY created_at, id LIMIT 1"
        );
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::dataset_where(pg, column, value).await,
        };
        let row = sqlx::query_as::<_, DatasetRow>(sqlx::AssertSqlSafe(q))
            .bind(value)
            .fetch_optional(pool)
            .await?;
        row.map(DatasetRow::into_record).transpose()
    }

    pub async fn dataset(&self, id: &str) -> anyhow::Result<Option<DatasetRecord>> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::dataset_where(pg, "id", id).await,
        };
        let q = format!("SELECT {COLUMNS} FROM datasets WHERE id = ?");
        let row = sqlx::query_as::<_, DatasetRow>(sqlx::AssertSqlSafe(q))
            .bind(id)
            .fetch_optional(pool)
            .await?;
        row.map(DatasetRow::into_record).transpose()
    }

    pub async fn datasets(&self) -> anyhow::Result<Vec<DatasetRecord>> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::datasets(pg).await,
        };
        let q = format!("SELECT {COLUMNS} FROM datasets ORDER BY created_at, id");
        let rows = sqlx::query_as::<_, DatasetRow>(sqlx::AssertSqlSafe(q))
            .fetch_all(pool)
            .await?;
        rows.into_iter().map(DatasetRow::into_record).collect()
    }

    /// The dataset's rows, read from its blob or file.
    pub async fn load_table(&self, rec: &DatasetRecord) -> anyhow::Result<Table> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::load_table(pg, rec).await,
        };
        let bytes = if rec.storage == "file" {
            tokio::fs::read(self.blob_path(&rec.sha256)).await?
        } else {
            sqlx::query_scalar::<_, Vec<u8>>("SELECT data FROM dataset_blobs WHERE dataset_id = ?")
                .bind(&rec.id)
                .fetch_one(pool)
                .await?
        };
        tokio::task::spawn_blocking(move || columnar::decode(&bytes)).await?
    }

    /// Deletes a dataset unless a queued or running job uses it.
    pub async fn delete_dataset(&self, id: &str) -> Result<(), DeleteError> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::delete_dataset(pg, id).await,
        };
        let run = async {
            let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
            let rec = sqlx::query("SELECT storage, sha256 FROM datasets WHERE id = ?")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?;
            let Some(rec) = rec else {
                return Ok(Err(DeleteError::NotFound(id.to_string())));
            };
            let jobs: Vec<String> = sqlx::query_scalar(
                "SELECT DISTINCT j.id FROM job_datasets d JOIN jobs j ON j.id = d.job_id
                 WHERE d.dataset_id = ? AND j.state IN ('queued', 'running') ORDER BY j.id",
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
            sqlx::query("DELETE FROM datasets WHERE id = ?")
                .bind(id)
                .execute(&mut *tx)
                .await?;
            tx.commit().await?;
            let (storage, sha): (String, String) = (rec.get("storage"), rec.get("sha256"));
            if storage == "file" {
                self.remove_unshared_file(&sha).await?;
            }
            anyhow::Ok(Ok(()))
        };
        run.await.map_err(DeleteError::Db)?
    }
}

impl Store {
    /// Removes the payload file of `sha` unless another dataset still uses it. The check and
    /// the removal hold the write lock, so an insert that found the file commits before (and
    /// is seen here) or after (and writes the file again).
    async fn remove_unshared_file(&self, sha: &str) -> anyhow::Result<()> {
        let Db::Sqlite(pool) = &self.db else {
            return Ok(()); // PostgreSQL keeps every payload in the database
        };
        let mut tx = pool.begin_with("BEGIN IMMEDIATE").await?;
        let users: i64 = sqlx::query_scalar(
            "SELECT COUNT(*) FROM datasets WHERE sha256 = ? AND storage = 'file'",
        )
        .bind(sha)
        .fetch_one(&mut *tx)
        .await?;
        if users == 0 {
            let _ = tokio::fs::remove_file(self.blob_path(sha)).await;
        }
        tx.commit().await?;
        Ok(())
    }
}

fn write_file_atomically(path: &std::path::Path, table: &Table) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .ok_or_else(|| anyhow::anyhow!("bad blob path"))?;
    std::fs::create_dir_all(dir)?;
    let tmp = dir.join(format!(".{}.tmp", util::new_id("w")));
    let written = (|| {
        let mut f = std::io::BufWriter::with_capacity(1 << 20, std::fs::File::create(&tmp)?);
        columnar::write_to(table, &mut f)?;
        f.flush()?;
        f.get_ref().sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    Ok(written?)
}

#[cfg(test)]
mod tests {
    use super::*;

    on_both_backends!(
        datasets_round_trip_dedup_and_delete,
        uploads_of_one_identity_at_once_store_one_dataset,
    );

    fn table(rows: usize, cols: usize) -> Table {
        let names: Vec<String> = (0..cols).map(|c| format!("c{c}")).collect();
        let mut csv = names.join(",");
        csv.push('\n');
        for r in 0..rows {
            let line: Vec<String> = (0..cols).map(|c| format!("{}", r * cols + c)).collect();
            csv.push_str(&line.join(","));
            csv.push('\n');
        }
        calib_worker::csv::parse(csv.as_bytes(), DatasetKind::Table).unwrap()
    }

    fn new<'a>(name: &'a str, t: &'a Table, sha: &str) -> NewDataset<'a> {
        NewDataset {
            name,
            kind: DatasetKind::Table,
            meta: None,
            sha256: sha.into(),
            table: t,
            source_job: None,
        }
    }

    /// Small and large payloads (on SQLite a blob and a file, on PostgreSQL both rows) come
    /// back bit for bit; the same identity is found again; other metadata make a new dataset;
    /// a dataset a queued job uses is not deleted.
    async fn datasets_round_trip_dedup_and_delete(s: &Store, _: &std::path::Path) {
        let small = table(10, 3);
        let large = table(20_000, 8); // 1.28 MB of f64: above FILE_THRESHOLD
        let (a, existed) = s.insert_dataset(new("a", &small, "sha-a")).await.unwrap();
        assert!(!existed);
        let (a2, existed) = s.insert_dataset(new("a", &small, "sha-a")).await.unwrap();
        assert!(existed);
        assert_eq!(a.id, a2.id);
        let (b, existed) = s.insert_dataset(new("b", &small, "sha-a")).await.unwrap();
        assert!(!existed);
        assert_ne!(a.id, b.id);
        let (l, _) = s.insert_dataset(new("l", &large, "sha-l")).await.unwrap();
        let expected = if s.backend() == "sqlite" {
            "file"
        } else {
            "blob"
        };
        assert_eq!(l.storage, expected);
        for (rec, t) in [(&a, &small), (&b, &small), (&l, &large)] {
            let back = s.load_table(rec).await.unwrap();
            assert_eq!(columnar::encode(&back), columnar::encode(t));
        }
        assert_eq!(s.datasets().await.unwrap().len(), 3);
        let job = s
            .insert_job("spin", "{}", std::slice::from_ref(&a.id), 3)
            .await
            .unwrap()
            .unwrap();
        assert!(matches!(
            s.delete_dataset(&a.id).await,
            Err(DeleteError::InUse { .. })
        ));
        s.request_cancel(&job.id).await.unwrap();
        s.delete_dataset(&a.id).await.unwrap();
        s.delete_dataset(&l.id).await.unwrap();
        assert!(matches!(
            s.delete_dataset(&a.id).await,
            Err(DeleteError::NotFound(_))
        ));
        assert!(s.dataset(&a.id).await.unwrap().is_none());
        assert_eq!(s.load_table(&b).await.unwrap().rows(), 10);
        let missing = s
            .insert_job("spin", "{}", std::slice::from_ref(&a.id), 3)
            .await
            .unwrap();
        assert_eq!(missing.unwrap_err(), a.id);
    }

    /// Eight uploads of the same bytes and metadata at once: one dataset, the others get it.
    async fn uploads_of_one_identity_at_once_store_one_dataset(s: &Store, _: &std::path::Path) {
        let t = std::sync::Arc::new(table(50, 4));
        let mut tasks = tokio::task::JoinSet::new();
        for _ in 0..8 {
            let (s, t) = (s.clone(), t.clone());
            tasks
                .spawn(async move { s.insert_dataset(new("same", &t, "sha-same")).await.unwrap() });
        }
        let mut ids = std::collections::BTreeSet::new();
        let mut fresh = 0;
        while let Some(r) = tasks.join_next().await {
            let (rec, existed) = r.unwrap();
            ids.insert(rec.id);
            fresh += usize::from(!existed);
        }
        assert_eq!((ids.len(), fresh), (1, 1));
    }
}
