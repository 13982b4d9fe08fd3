-- Named queries of the renders part (server/store/renders.py): videos, trajectories and their render jobs.
-- Procrastinate's format: a "-- name --" line, a description, the statement.

-- find_video --
-- The video of an individual at one size, frame rate and duration, if it was ever requested.
SELECT * FROM video
 WHERE individual_id = :individual_id AND width = :width AND height = :height AND fps = :fps
   AND duration = :duration;

-- insert_video --
-- Record a requested video, pending until a worker uploads it.
INSERT INTO video (individual_id, width, height, fps, duration, created_at, updated_at)
VALUES (:individual_id, :width, :height, :fps, :duration, :now, :now)
RETURNING id;

-- insert_render_job --
-- Queue the render job of a video, ahead of evaluations: someone is waiting for it.
INSERT INTO job (run_id, individual_id, kind, priority, max_attempts, created_at, updated_at)
SELECT run_id, id, 'render', :priority, :max_attempts, :now, :now FROM individual WHERE id = :individual_id
RETURNING id;

-- requeue_video --
-- Point a video at a new render job and mark it pending again.
UPDATE video SET job_id = :job_id, status = 'pending', error = NULL, updated_at = :now WHERE id = :video_id;

-- get_video --
-- One video by id.
SELECT * FROM video WHERE id = :video_id;

-- video_of_job --
-- The video a render job produces.
SELECT * FROM video WHERE job_id = :job_id;

-- video_ready --
-- A worker uploaded the video: where it is cached, its size and the fitness its replay gave.
UPDATE video SET status = 'ready', path = :path, bytes = :bytes, fitness = :fitness, error = NULL,
       updated_at = :now
 WHERE id = :video_id;

-- video_failed --
-- The render job failed for good.
UPDATE video SET status = 'failed', error = :error, updated_at = :now WHERE job_id = :job_id;

-- find_trajectory --
-- The replay trajectory of an individual at one frame rate and duration, if it was ever requested.
SELECT * FROM trajectory WHERE individual_id = :individual_id AND fps = :fps AND duration = :duration;

-- insert_trajectory --
-- Record a requested trajectory, pending until a worker uploads it.
INSERT INTO trajectory (individual_id, fps, duration, created_at, updated_at)
VALUES (:individual_id, :fps, :duration, :now, :now)
RETURNING id;

-- requeue_trajectory --
-- Point a trajectory at a new render job and mark it pending again.
UPDATE trajectory SET job_id = :job_id, status = 'pending', error = NULL, updated_at = :now
 WHERE id = :trajectory_id;

-- get_trajectory --
-- One trajectory by id.
SELECT * FROM trajectory WHERE id = :trajectory_id;

-- trajectory_of_job --
-- The trajectory a render job computes.
SELECT * FROM trajectory WHERE job_id = :job_id;

-- trajectory_ready --
-- A worker uploaded the trajectory: where it is cached, its size, frames and the replayed fitness.
UPDATE trajectory SET status = 'ready', path = :path, bytes = :bytes, frames = :frames, fitness = :fitness,
       error = NULL, updated_at = :now
 WHERE id = :trajectory_id;

-- trajectory_failed --
-- The render job of a trajectory failed for good.
UPDATE trajectory SET status = 'failed', error = :error, updated_at = :now WHERE job_id = :job_id;
