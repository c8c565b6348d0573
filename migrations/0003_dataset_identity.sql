-- A dataset's identity is its bytes and its name, kind and engine metadata:
-- the same bytes uploaded with other metadata make a new dataset that shares the stored
-- payload. `identity` (the renamed, still UNIQUE, former `sha256` column) holds the key the
-- upload is deduplicated by; `sha256` is again the hash of the bytes, shared between such
-- datasets. For the rows already stored, both are the hash of the bytes.
ALTER TABLE datasets RENAME COLUMN sha256 TO identity;
ALTER TABLE datasets ADD COLUMN sha256 TEXT NOT NULL DEFAULT '';
UPDATE datasets SET sha256 = identity;
CREATE INDEX datasets_sha256 ON datasets (sha256);
