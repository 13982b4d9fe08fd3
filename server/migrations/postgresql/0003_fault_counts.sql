-- Infrastructure faults apart from evaluation failures (../0003_fault_counts.sql says why).

ALTER TABLE job ADD COLUMN failures BIGINT NOT NULL DEFAULT 0;

ALTER TABLE job ADD COLUMN expiries BIGINT NOT NULL DEFAULT 0;

CREATE TABLE lease_expiry (
    job_id     BIGINT NOT NULL REFERENCES job (id) ON DELETE CASCADE,
    worker_id  TEXT   NOT NULL,
    expired_at DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (job_id, worker_id)
);

CREATE INDEX lease_expiry_worker ON lease_expiry (worker_id);
