-- Who ran the job's latest attempt (`<runner id> host=<name> pid=<pid> threads=<n>`), kept after
-- the job ended; `lease_owner` is the same while the lease is held and cleared at the end. On
-- a team's shared database this tells which host ran (or lost) a job.
ALTER TABLE jobs ADD COLUMN claimed_by TEXT;
