-- Render jobs: the job queue gains the kind 'render' (a worker replays an individual to video), and
-- the video table records each requested rendering and where its cached file lies.
-- SQLite cannot change a CHECK constraint in place, so the job table is rebuilt with its rows.

ALTER TABLE job RENAME TO job_0001;

CREATE TABLE job (
    id            INTEGER PRIMARY KEY,
    run_id        INTEGER NOT NULL REFERENCES run (id) ON DELETE CASCADE,
    individual_id INTEGER NOT NULL REFERENCES individual (id) ON DELETE CASCADE,
    kind          TEXT    NOT NULL CHECK (kind IN ('evaluate', 'robustness', 'render')),
    dt_scale      REAL    NOT NULL DEFAULT 1.0,
    priority      INTEGER NOT NULL DEFAULT 0,
    status        TEXT    NOT NULL DEFAULT 'queued'
                  CHECK (status IN ('queued', 'leased', 'done', 'failed')),
    attempts      INTEGER NOT NULL DEFAULT 0,
    max_attempts  INTEGER NOT NULL DEFAULT 3,
    worker_id     TEXT,
    lease_token   TEXT,
    lease_until   REAL,
    error         TEXT,
    created_at    REAL    NOT NULL,
    updated_at    REAL    NOT NULL
);

INSERT INTO job SELECT * FROM job_0001;

DROP TABLE job_0001;

CREATE INDEX job_queue ON job (status, priority DESC, id);
CREATE INDEX job_lease ON job (status, lease_until);
CREATE INDEX job_run ON job (run_id, status);
CREATE INDEX job_individual ON job (individual_id);

CREATE TABLE video (
    id            INTEGER PRIMARY KEY,
    individual_id INTEGER NOT NULL REFERENCES individual (id) ON DELETE CASCADE,
    width         INTEGER NOT NULL,
    height        INTEGER NOT NULL,
    fps           REAL    NOT NULL,
    duration      REAL    NOT NULL,
    job_id        INTEGER REFERENCES job (id),
    status        TEXT    NOT NULL DEFAULT 'pending' CHECK (status IN ('pending', 'ready', 'failed')),
    path          TEXT,
    bytes         INTEGER,
    fitness       REAL,
    error         TEXT,
    created_at    REAL    NOT NULL,
    updated_at    REAL    NOT NULL,
    UNIQUE (individual_id, width, height, fps, duration)
);
