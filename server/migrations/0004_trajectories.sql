-- Replay trajectories for the dashboard's 3D viewer: positions and orientations of every voxel per
-- frame, computed by a worker like a video (a job of kind 'render' whose trajectory row points at it)
-- and cached as a file beside the database. Keyed by (individual, fps, duration).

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

CREATE INDEX trajectory_job ON trajectory (job_id);

-- The dashboard walks lineage both ways: an individual's children are found by their parent.
CREATE INDEX parent_parent ON parent (parent_id);
