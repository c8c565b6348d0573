-- PostgreSQL twin of migrations/0007_sweeps.sql: child jobs name their sweep.
ALTER TABLE jobs ADD COLUMN parent TEXT;
CREATE INDEX jobs_parent ON jobs (parent);
