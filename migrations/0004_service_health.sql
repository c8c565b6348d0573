-- One row that the health check rewrites: health is whether the store can commit a write.
CREATE TABLE service_health (
    id         INTEGER PRIMARY KEY CHECK (id = 1),
    checked_at TEXT NOT NULL
);
