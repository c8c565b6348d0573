-- PostgreSQL twin of migrations/0005_attempt_fencing.sql: a fencing token per attempt, whether
-- the attempt runs alone in its process, attempts lost with a shared process, and isolation.
ALTER TABLE jobs ADD COLUMN lease_token TEXT;
ALTER TABLE jobs ADD COLUMN lease_solo BOOLEAN NOT NULL DEFAULT FALSE;
ALTER TABLE jobs ADD COLUMN shared_crashes BIGINT NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN isolate BOOLEAN NOT NULL DEFAULT FALSE;
