CREATE UNIQUE INDEX candidate_cell ON candidate (run_id, generation, cell) WHERE cell IS NOT NULL;

CREATE INDEX individual_phenotype ON individual (run_id, phenotype_key);

CREATE INDEX individual_reused ON individual (reused_from);

CREATE INDEX job_individual ON job (individual_id);

CREATE INDEX job_lease ON job (status, lease_until);

CREATE INDEX job_queue ON job (status, priority DESC, id);

CREATE INDEX job_run ON job (run_id, status);

CREATE INDEX lease_expiry_worker ON lease_expiry (worker_id);

CREATE INDEX parent_parent ON parent (parent_id);

CREATE INDEX trajectory_job ON trajectory (job_id);

CREATE TABLE candidate (
    run_id        INTEGER NOT NULL REFERENCES run (id) ON DELETE CASCADE,
    generation    INTEGER NOT NULL,
    individual_id INTEGER NOT NULL REFERENCES individual (id) ON DELETE CASCADE,
    age           INTEGER NOT NULL,
    selected      INTEGER NOT NULL DEFAULT 0, cell INTEGER,
    PRIMARY KEY (run_id, generation, individual_id)
);

CREATE TABLE individual (
    id              INTEGER PRIMARY KEY,
    run_id          INTEGER NOT NULL REFERENCES run (id) ON DELETE CASCADE,
    local_id        INTEGER NOT NULL,
    born            INTEGER NOT NULL,
    age             INTEGER NOT NULL DEFAULT 0,
    genome_json     TEXT    NOT NULL,
    parent_ids_json TEXT    NOT NULL DEFAULT '[]',
    variation       TEXT    NOT NULL DEFAULT '',
    phenotype_key   TEXT,
    status          TEXT    NOT NULL DEFAULT 'pending'
                    CHECK (status IN ('pending', 'ok', 'diverged', 'invalid', 'failed')),
    fitness         REAL,
    objectives_json TEXT,
    metrics_json    TEXT,
    error           TEXT,
    reused_from     INTEGER REFERENCES individual (id),
    fitness_half    REAL,
    fragile         INTEGER,
    worker_id       TEXT,
    eval_wall_s     REAL,
    evaluated_at    REAL,
    created_at      REAL    NOT NULL, body_json TEXT,
    UNIQUE (run_id, local_id)
);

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
, failures INTEGER NOT NULL DEFAULT 0, expiries INTEGER NOT NULL DEFAULT 0, cost REAL);

CREATE TABLE lease_expiry (
    job_id     INTEGER NOT NULL REFERENCES job (id) ON DELETE CASCADE,
    worker_id  TEXT    NOT NULL,
    expired_at REAL    NOT NULL,
    PRIMARY KEY (job_id, worker_id)
);

CREATE TABLE parent (
    child_id  INTEGER NOT NULL REFERENCES individual (id) ON DELETE CASCADE,
    position  INTEGER NOT NULL,
    parent_id INTEGER NOT NULL REFERENCES individual (id) ON DELETE CASCADE,
    PRIMARY KEY (child_id, position)
);

CREATE TABLE run (
    id                 INTEGER PRIMARY KEY,
    name               TEXT    NOT NULL DEFAULT '',
    config_json        TEXT    NOT NULL,
    seed               INTEGER NOT NULL,
    status             TEXT    NOT NULL DEFAULT 'running'
                       CHECK (status IN ('running', 'paused', 'cancelled', 'done', 'failed')),
    generation         INTEGER NOT NULL DEFAULT 0,
    generations        INTEGER NOT NULL,
    next_local_id      INTEGER NOT NULL DEFAULT 0,
    bred_final         INTEGER NOT NULL DEFAULT 0,
    best_individual_id INTEGER,
    best_fitness       REAL,
    error              TEXT,
    created_at         REAL    NOT NULL,
    updated_at         REAL    NOT NULL,
    finished_at        REAL
);

CREATE TABLE trajectory (
    id            INTEGER PRIMARY KEY,
    individual_id INTEGER NOT NULL REFERENCES individual (id) ON DELETE CASCADE,
    fps           REAL    NOT NULL,
    duration      REAL    NOT NULL,
    job_id        INTEGER REFERENCES job (id),
    status        TEXT    NOT NULL DEFAULT 'pending' CHECK (status IN ('pending', 'ready', 'failed')),
    path          TEXT,
    bytes         INTEGER,
    frames        INTEGER,
    fitness       REAL,
    error         TEXT,
    created_at    REAL    NOT NULL,
    updated_at    REAL    NOT NULL,
    UNIQUE (individual_id, fps, duration)
);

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

