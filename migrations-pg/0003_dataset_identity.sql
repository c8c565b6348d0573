-- PostgreSQL twin of migrations/0003_dataset_identity.sql: a dataset's identity is its bytes
-- and its name, kind and engine metadata; `identity` (the renamed, still UNIQUE, former
-- `sha256` column) is the dedup key, `sha256` again the hash of the bytes.
ALTER TABLE datasets RENAME COLUMN sha256 TO identity;
ALTER TABLE datasets ADD COLUMN sha256 TEXT NOT NULL DEFAULT '';
UPDATE datasets SET sha256 = identity;
CREATE INDEX datasets_sha256 ON datasets (sha256);
