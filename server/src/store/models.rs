//! Raw emission models: a frozen spec (JSON) and the jobs it was built from.

use serde::Serialize;
use sqlx::Row as _;

use super::Store;
use crate::util;

#[derive(Debug, Clone, Serialize)]
pub struct ModelRecord {
    pub id: String,
    pub name: String,
    pub sources: serde_json::Value,
    pub created_at: String,
    #[serde(skip)]
    pub spec_json: String,
}

fn record(r: &sqlx::sqlite::SqliteRow) -> anyhow::Result<ModelRecord> {
    Ok(ModelRecord {
        id: r.get("id"),
        name: r.get("name"),
        sources: serde_json::from_str(r.get::<&str, _>("sources_json"))?,
        created_at: r.get("created_at"),
        spec_json: r.get("spec_json"),
    })
}

impl Store {
    pub async fn insert_model(
        &self,
        name: &str,
        spec_json: &str,
        sources: &serde_json::Value,
    ) -> anyhow::Result<ModelRecord> {
        let id = util::new_id("mdl");
        sqlx::query("INSERT INTO models (id, name, spec_json, sources_json, created_at) VALUES (?, ?, ?, ?, ?)")
            .bind(&id)
            .bind(name)
            .bind(spec_json)
            .bind(sources.to_string())
            .bind(util::now_rfc3339())
            .execute(&self.pool)
            .await?;
        self.model(&id)
            .await?
            .ok_or_else(|| anyhow::anyhow!("model {id} vanished"))
    }

    pub async fn model(&self, id: &str) -> anyhow::Result<Option<ModelRecord>> {
        let row = sqlx::query(
            "SELECT id, name, spec_json, sources_json, created_at FROM models WHERE id = ?",
        )
        .bind(id)
        .fetch_optional(&self.pool)
        .await?;
        row.as_ref().map(record).transpose()
    }

    pub async fn models(&self) -> anyhow::Result<Vec<ModelRecord>> {
        let rows = sqlx::query("SELECT id, name, spec_json, sources_json, created_at FROM models ORDER BY created_at, id")
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(record).collect()
    }

    /// `false` when there was no such model.
    pub async fn delete_model(&self, id: &str) -> anyhow::Result<bool> {
        Ok(sqlx::query("DELETE FROM models WHERE id = ?")
            .bind(id)
            .execute(&self.pool)
            .await?
            .rows_affected()
            > 0)
    }
}
