-- Each claim is one attempt with its own fencing token: a worker whose lease lapsed and who
-- claimed the same job again cannot be mistaken for its earlier attempt (lease_owner stays the
-- worker's identity, for operators).
ALTER TABLE jobs ADD COLUMN lease_token TEXT;
-- Whether the current attempt runs alone in its process (nothing else ran beside it since the
-- claim): if that process dies, the job is what took it down.
ALTER TABLE jobs ADD COLUMN lease_solo INTEGER NOT NULL DEFAULT 0;
-- Attempts lost with a process that also ran other jobs: the culprit is unknown, so they do
-- not count toward max_attempts, and the job runs alone from then on (isolate = 1).
ALTER TABLE jobs ADD COLUMN shared_crashes INTEGER NOT NULL DEFAULT 0;
ALTER TABLE jobs ADD COLUMN isolate INTEGER NOT NULL DEFAULT 0;
