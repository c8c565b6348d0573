-- PostgreSQL twin of migrations/0001_init.sql (same tables, columns and meaning; the numbering
-- of the two folders is kept aligned). Datasets: metadata here, the columnar payload always in
-- dataset_blobs (bytea): PostgreSQL needs no shared folder beside the database.
CREATE TABLE datasets (
    id           TEXT PRIMARY KEY,
    name         TEXT NOT NULL,
    kind         TEXT NOT NULL CHECK (kind IN ('static', 'transient', 'table', 'derived')),
    sha256       TEXT NOT NULL UNIQUE,
    rows         BIGINT NOT NULL,
    columns_json TEXT NOT NULL,
    stats_json   TEXT NOT NULL,
    meta_json    TEXT,
    bytes        BIGINT NOT NULL,
    storage      TEXT NOT NULL CHECK (storage IN ('blob', 'file')),
    source_job   TEXT,
    created_at   TEXT NOT NULL
);

CREATE TABLE dataset_blobs (
    dataset_id TEXT PRIMARY KEY REFERENCES datasets (id) ON DELETE CASCADE,
    data       BYTEA NOT NULL
);

-- The durable queue: claimed with a lease that a heartbeat extends.
CREATE TABLE jobs (
    num              BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id               TEXT NOT NULL UNIQUE,
    kind             TEXT NOT NULL,
    spec_json        TEXT NOT NULL,
    state            TEXT NOT NULL CHECK (state IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    attempts         BIGINT NOT NULL DEFAULT 0,
    max_attempts     BIGINT NOT NULL,
    lease_owner      TEXT,
    lease_until      BIGINT,
    cancel_requested BOOLEAN NOT NULL DEFAULT FALSE,
    progress_json    TEXT,
    error            TEXT,
    created_at       TEXT NOT NULL,
    started_at       TEXT,
    finished_at      TEXT
);
CREATE INDEX jobs_claim ON jobs (state, lease_until);

CREATE TABLE job_datasets (
    job_id     TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    position   BIGINT NOT NULL,
    dataset_id TEXT NOT NULL,
    PRIMARY KEY (job_id, position)
);
CREATE INDEX job_datasets_dataset ON job_datasets (dataset_id);

-- Progress and terminal-state events, in order; SSE and WatchJob replay them.
CREATE TABLE job_events (
    job_id TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    seq    BIGINT NOT NULL,
    event  TEXT NOT NULL CHECK (event IN ('progress', 'state')),
    data   TEXT NOT NULL,
    at     TEXT NOT NULL,
    PRIMARY KEY (job_id, seq)
);

CREATE TABLE job_results (
    job_id      TEXT PRIMARY KEY REFERENCES jobs (id) ON DELETE CASCADE,
    result_json TEXT NOT NULL
);
