//! Datasets: stored atomically, deduplicated by the SHA-256 of the uploaded bytes.

use std::io::Write as _;

use calib_worker::meta::{DatasetKind, EngineMeta};
use calib_worker::table::{ColumnStats, Table};
use serde::Serialize;
use sqlx::Row as _;

use super::{FILE_THRESHOLD, Store, columnar};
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

const COLUMNS: &str = "id, name, kind, rows, columns_json, sha256, created_at, meta_json, bytes, storage, source_job, stats_json";

fn record(row: &sqlx::sqlite::SqliteRow) -> anyhow::Result<DatasetRecord> {
    let kind: String = row.get("kind");
    let meta: Option<String> = row.get("meta_json");
    let stats: Vec<(String, Option<StatsRow>)> =
        serde_json::from_str(row.get::<&str, _>("stats_json"))?;
    Ok(DatasetRecord {
        id: row.get("id"),
        name: row.get("name"),
        kind: DatasetKind::parse(&kind).ok_or_else(|| anyhow::anyhow!("bad kind {kind}"))?,
        rows: row.get::<i64, _>("rows") as u64,
        columns: serde_json::from_str(row.get::<&str, _>("columns_json"))?,
        sha256: row.get("sha256"),
        created_at: row.get("created_at"),
        meta: meta.map(|m| serde_json::from_str(&m)).transpose()?,
        bytes: row.get::<i64, _>("bytes") as u64,
        storage: row.get("storage"),
        source_job: row.get("source_job"),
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

/// Stats as stored: (min, max, mean).
type StatsRow = (f64, f64, f64);

impl Store {
    /// Stores a dataset, or returns the existing one with the same SHA-256 (`true` = existed).
    /// The payload file (if any) is written and synced before the metadata row commits, so a
    /// crash leaves at worst an orphan file, never a row without data.
    pub async fn insert_dataset(
        &self,
        new: NewDataset<'_>,
    ) -> anyhow::Result<(DatasetRecord, bool)> {
        if let Some(existing) = self.dataset_by_sha(&new.sha256).await? {
            return Ok((existing, true));
        }
        let payload = columnar::encode(new.table);
        let id = util::new_id("ds");
        let created_at = util::now_rfc3339();
        let stats: Vec<(String, Option<StatsRow>)> = new
            .table
            .stats()
            .into_iter()
            .map(|(n, s)| (n, s.map(|s| (s.min, s.max, s.mean))))
            .collect();
        let storage = if payload.len() > FILE_THRESHOLD {
            "file"
        } else {
            "blob"
        };
        if storage == "file" {
            let path = self.blob_path(&new.sha256);
            let payload = payload.clone();
            tokio::task::spawn_blocking(move || write_file_atomically(&path, &payload)).await??;
        }
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let existing = sqlx::query("SELECT id FROM datasets WHERE sha256 = ?")
            .bind(&new.sha256)
            .fetch_optional(&mut *tx)
            .await?;
        if existing.is_some() {
            drop(tx);
            let rec = self
                .dataset_by_sha(&new.sha256)
                .await?
                .ok_or_else(|| anyhow::anyhow!("vanished"))?;
            return Ok((rec, true));
        }
        sqlx::query(
            "INSERT INTO datasets (id, name, kind, sha256, rows, columns_json, stats_json, meta_json, bytes, storage, source_job, created_at)
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        )
        .bind(&id)
        .bind(new.name)
        .bind(new.kind.as_str())
        .bind(&new.sha256)
        .bind(new.table.rows() as i64)
        .bind(serde_json::to_string(&new.table.all_names())?)
        .bind(serde_json::to_string(&stats)?)
        .bind(new.meta.map(serde_json::to_string).transpose()?)
        .bind(payload.len() as i64)
        .bind(storage)
        .bind(new.source_job)
        .bind(&created_at)
        .execute(&mut *tx)
        .await?;
        if storage == "blob" {
            sqlx::query("INSERT INTO dataset_blobs (dataset_id, data) VALUES (?, ?)")
                .bind(&id)
                .bind(&payload)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        let rec = self
            .dataset(&id)
            .await?
            .ok_or_else(|| anyhow::anyhow!("dataset {id} vanished"))?;
        Ok((rec, false))
    }

    async fn dataset_by_sha(&self, sha: &str) -> anyhow::Result<Option<DatasetRecord>> {
        let q = format!("SELECT {COLUMNS} FROM datasets WHERE sha256 = ?");
        let row = sqlx::query(sqlx::AssertSqlSafe(q))
            .bind(sha)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(record).transpose()
    }

    pub async fn dataset(&self, id: &str) -> anyhow::Result<Option<DatasetRecord>> {
        let q = format!("SELECT {COLUMNS} FROM datasets WHERE id = ?");
        let row = sqlx::query(sqlx::AssertSqlSafe(q))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?;
        row.as_ref().map(record).transpose()
    }

    pub async fn datasets(&self) -> anyhow::Result<Vec<DatasetRecord>> {
        let q = format!("SELECT {COLUMNS} FROM datasets ORDER BY created_at, id");
        let rows = sqlx::query(sqlx::AssertSqlSafe(q))
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(record).collect()
    }

    /// The dataset's rows, read from its blob or file.
    pub async fn load_table(&self, rec: &DatasetRecord) -> anyhow::Result<Table> {
        let bytes = if rec.storage == "file" {
            tokio::fs::read(self.blob_path(&rec.sha256)).await?
        } else {
            sqlx::query_scalar::<_, Vec<u8>>("SELECT data FROM dataset_blobs WHERE dataset_id = ?")
                .bind(&rec.id)
                .fetch_one(&self.pool)
                .await?
        };
        tokio::task::spawn_blocking(move || columnar::decode(&bytes)).await?
    }

    /// Deletes a dataset unless a queued or running job uses it.
    pub async fn delete_dataset(&self, id: &str) -> Result<(), DeleteError> {
        let run = async {
            let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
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
                let _ = tokio::fs::remove_file(self.blob_path(&sha)).await;
            }
            anyhow::Ok(Ok(()))
        };
        run.await.map_err(DeleteError::Db)?
    }
}

fn write_file_atomically(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    let dir = path
        .parent()
        .ok_or_else(|| anyhow::anyhow!("bad blob path"))?;
    std::fs::create_dir_all(dir)?;
    let tmp = dir.join(format!(".{}.tmp", util::new_id("w")));
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(bytes)?;
    f.sync_all()?;
    std::fs::rename(&tmp, path)?;
    Ok(())
}
