-- PostgreSQL twin of migrations/0004_service_health.sql: the row the health check rewrites.
CREATE TABLE service_health (
    id         BIGINT PRIMARY KEY CHECK (id = 1),
    checked_at TEXT NOT NULL
);
