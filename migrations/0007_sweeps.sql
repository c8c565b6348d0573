-- Sweeps: a parent job (kind `sweep`, never claimed) and its child jobs, which name it here.
-- The parent ends in the transaction that ends its last child (docs/api.md, "Sweeps").
ALTER TABLE jobs ADD COLUMN parent TEXT;
CREATE INDEX jobs_parent ON jobs (parent);
