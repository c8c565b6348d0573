-- PostgreSQL twin of migrations/0006_claimed_by.sql: who ran the latest attempt.
ALTER TABLE jobs ADD COLUMN claimed_by TEXT;
