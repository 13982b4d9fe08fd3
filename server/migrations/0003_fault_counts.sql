-- Infrastructure faults apart from evaluation failures. A job used to fail for good after
-- max_attempts leases, whatever ended them, so a worker killed three times (or a server down longer
-- than the lease three times) cost an evaluation. Now:
--   failures      attempts that the evaluation itself reported as failed (these count to max_attempts),
--   expiries      leases that ran out (an infrastructure fault until shown otherwise, they never count
--                 to max_attempts),
--   lease_expiry  which workers' leases on a job ran out and have not been heard from since (a worker
--                 that claims again is alive, and its rows go). A job with such a row is a suspect:
--                 it is claimed alone, and it fails when enough different workers died holding it
--                 (server/store.py: SILENT_WORKERS_TO_FAIL).
-- Rows from before this migration start at zero: their old attempts cannot be told apart.

ALTER TABLE job ADD COLUMN failures INTEGER NOT NULL DEFAULT 0;

ALTER TABLE job ADD COLUMN expiries INTEGER NOT NULL DEFAULT 0;

CREATE TABLE lease_expiry (
    job_id     INTEGER NOT NULL REFERENCES job (id) ON DELETE CASCADE,
    worker_id  TEXT    NOT NULL,
    expired_at REAL    NOT NULL,
    PRIMARY KEY (job_id, worker_id)
);

CREATE INDEX lease_expiry_worker ON lease_expiry (worker_id);
