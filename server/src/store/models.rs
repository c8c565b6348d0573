//! Raw emission models: a frozen spec (JSON) and the jobs it was built from.

use super::{Db, Store, pg};
use crate::util;
use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct ModelRecord {
    pub id: String,
    pub name: String,
    pub sources: serde_json::Value,
    pub created_at: String,
    #[serde(skip)]
    pub spec_json: String,
}

/// A `models` row as both backends return it.
#[derive(sqlx::FromRow)]
pub(super) struct ModelRow {
    id: String,
    name: String,
    spec_json: String,
    sources_json: String,
    created_at: String,
}

impl ModelRow {
    pub(super) fn into_record(self) -> anyhow::Result<ModelRecord> {
        Ok(ModelRecord {
            id: self.id,
            name: self.name,
            sources: serde_json::from_str(&self.sources_json)?,
            created_at: self.created_at,
            spec_json: self.spec_json,
        })
    }
}

impl Store {
    pub async fn insert_model(
        &self,
        name: &str,
        spec_json: &str,
        sources: &serde_json::Value,
    ) -> anyhow::Result<ModelRecord> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::insert_model(pg, name, spec_json, sources).await,
        };
        let id = util::new_id("mdl");
        sqlx::query("INSERT INTO models (id, name, spec_json, sources_json, created_at) VALUES (?, ?, ?, ?, ?)")
            .bind(&id)
            .bind(name)
            .bind(spec_json)
            .bind(sources.to_string())
            .bind(util::now_rfc3339())
            .execute(pool)
            .await?;
        self.model(&id)
            .await?
            .ok_or_else(|| anyhow::anyhow!("model {id} vanished"))
    }

    pub async fn model(&self, id: &str) -> anyhow::Result<Option<ModelRecord>> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::model(pg, id).await,
        };
        let row = sqlx::query_as::<_, ModelRow>(
            "SELECT id, name, spec_json, sources_json, created_at FROM models WHERE id = ?",
        )
        .bind(id)
        .fetch_optional(pool)
        .await?;
        row.map(ModelRow::into_record).transpose()
    }

    pub async fn models(&self) -> anyhow::Result<Vec<ModelRecord>> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::models(pg).await,
        };
        let rows = sqlx::query_as::<_, ModelRow>("SELECT id, name, spec_json, sources_json, created_at FROM models ORDER BY created_at, id")
            .fetch_all(pool)
            .await?;
        rows.into_iter().map(ModelRow::into_record).collect()
    }

    /// `false` when there was no such model.
    pub async fn delete_model(&self, id: &str) -> anyhow::Result<bool> {
        let pool = match &self.db {
            Db::Sqlite(pool) => pool,
            Db::Postgres(pg) => return pg::delete_model(pg, id).await,
        };
        Ok(sqlx::query("DELETE FROM models WHERE id = ?")
            .bind(id)
            .execute(pool)
            .await?
            .rows_affected()
            > 0)
    }
}
