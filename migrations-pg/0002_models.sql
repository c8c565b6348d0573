-- PostgreSQL twin of migrations/0002_models.sql: raw emission models (thesis 5.8, 5.13).
CREATE TABLE models (
    id           TEXT PRIMARY KEY,
    name         TEXT NOT NULL,
    spec_json    TEXT NOT NULL,
    sources_json TEXT NOT NULL,
    created_at   TEXT NOT NULL
);
