-- Named queries in procrastinate's format: a "-- name --" line, a description, the statement.
-- server/store.py is the only code that runs them.

-- insert_run --
-- Create a run row; generation 0 is filled in by the same transaction.
INSERT INTO run (name, config_json, seed, generations, next_local_id, created_at, updated_at)
VALUES (:name, :config_json, :seed, :generations, :next_local_id, :now, :now)
RETURNING id;

-- get_run --
-- One run by id.
SELECT * FROM run WHERE id = :run_id;

-- list_runs --
-- Runs, newest first.
SELECT * FROM run ORDER BY id DESC LIMIT :limit OFFSET :offset;

-- count_runs --
-- How many runs exist.
SELECT count(*) FROM run;

-- unfinished_runs --
-- Runs the orchestrator must look after at start-up.
SELECT id FROM run WHERE status = 'running' ORDER BY id;

-- set_run_status --
-- Move a run between statuses; no row when it was not in one of the allowed statuses.
UPDATE run SET status = :status, updated_at = :now,
       finished_at = CASE WHEN :status IN ('done', 'cancelled', 'failed') THEN :now ELSE finished_at END,
       error = coalesce(:error, error)
 WHERE id = :run_id AND status IN (SELECT value FROM json_each(:allowed))
RETURNING id;

-- advance_run --
-- Move a run to its next generation after breeding, or mark its last generation bred.
UPDATE run SET generation = :generation, next_local_id = :next_local_id, bred_final = :bred_final,
       updated_at = :now
 WHERE id = :run_id;

-- update_best --
-- Record a new best-so-far individual when it beats the stored one.
UPDATE run SET best_fitness = :fitness, best_individual_id = :individual_id, updated_at = :now
 WHERE id = :run_id AND (best_fitness IS NULL OR :fitness > best_fitness);

-- insert_individual --
-- A new individual, pending unless its evaluation is copied in afterwards.
INSERT INTO individual (run_id, local_id, born, age, genome_json, parent_ids_json, variation, phenotype_key,
                        created_at)
VALUES (:run_id, :local_id, :born, :age, :genome_json, :parent_ids_json, :variation, :phenotype_key, :now)
RETURNING id;

-- insert_parent --
-- One lineage edge, parents resolved from run-local ids.
INSERT INTO parent (child_id, position, parent_id)
SELECT :child_id, :position, id FROM individual WHERE run_id = :run_id AND local_id = :parent_local_id;

-- find_phenotype --
-- The earliest individual of the run with this phenotype that is evaluated or being evaluated itself.
SELECT * FROM individual
 WHERE run_id = :run_id AND phenotype_key = :phenotype_key AND id != :individual_id
   AND (status IN ('ok', 'diverged', 'invalid') OR (status = 'pending' AND reused_from IS NULL))
 ORDER BY id LIMIT 1;

-- copy_evaluation --
-- Give an individual the evaluation of another with the same phenotype.
UPDATE individual
   SET status = src.status, fitness = src.fitness, objectives_json = src.objectives_json,
       metrics_json = src.metrics_json, error = src.error, evaluated_at = src.evaluated_at, reused_from = src.id
  FROM (SELECT * FROM individual WHERE id = :source_id) AS src
 WHERE individual.id = :individual_id;

-- wait_for --
-- Mark a pending individual as waiting on another one's evaluation.
UPDATE individual SET reused_from = :source_id WHERE id = :individual_id;

-- copy_to_waiters --
-- Hand a finished evaluation to the individuals waiting on it.
UPDATE individual
   SET status = src.status, fitness = src.fitness, objectives_json = src.objectives_json,
       metrics_json = src.metrics_json, error = src.error, evaluated_at = src.evaluated_at
  FROM (SELECT * FROM individual WHERE id = :source_id) AS src
 WHERE individual.reused_from = :source_id AND individual.status = 'pending';

-- insert_candidate --
-- An individual competing in a generation, with its age there.
INSERT INTO candidate (run_id, generation, individual_id, age)
SELECT :run_id, :generation, id, :age FROM individual WHERE run_id = :run_id AND local_id = :local_id;

-- select_candidate --
-- Mark a candidate as part of the generation's selected population.
UPDATE candidate SET selected = 1
 WHERE run_id = :run_id AND generation = :generation
   AND individual_id = (SELECT id FROM individual WHERE run_id = :run_id AND local_id = :local_id);

-- candidates --
-- A generation's candidates in run-local id order, with their age in that generation.
SELECT i.*, c.age AS candidate_age, c.selected AS selected, c.generation AS generation
  FROM candidate c JOIN individual i ON i.id = c.individual_id
 WHERE c.run_id = :run_id AND c.generation = :generation
 ORDER BY i.local_id;

-- all_candidates --
-- Every generation's candidates, for statistics.
SELECT i.status, i.fitness, c.generation, c.selected
  FROM candidate c JOIN individual i ON i.id = c.individual_id
 WHERE c.run_id = :run_id
 ORDER BY c.generation, i.local_id;

-- pending_candidates --
-- How many of a generation's candidates still wait for an evaluation.
SELECT count(*) FROM candidate c JOIN individual i ON i.id = c.individual_id
 WHERE c.run_id = :run_id AND c.generation = :generation AND i.status = 'pending';

-- simulations --
-- How many evaluations of a run were simulated (not copied from an identical phenotype).
SELECT count(*) FROM individual WHERE run_id = :run_id AND reused_from IS NULL AND status != 'pending';

-- prior_best --
-- The best fitness among individuals born before a generation.
SELECT max(fitness) FROM individual WHERE run_id = :run_id AND born < :generation AND status = 'ok';

-- insert_job --
-- Queue one evaluation.
INSERT INTO job (run_id, individual_id, kind, dt_scale, priority, max_attempts, created_at, updated_at)
SELECT :run_id, id, :kind, :dt_scale, :priority, :max_attempts, :now, :now
  FROM individual WHERE run_id = :run_id AND local_id = :local_id;

-- next_claimable --
-- The oldest, highest-priority queued job of a running run (or a render job of any run): it decides
-- the batch's run and kind, and whether it is a suspect (its lease ran out on a worker not heard from
-- since), which is claimed alone so that it cannot take innocent jobs down with it. :only_run (or
-- NULL for any run) keeps an in-process evolve (voxevo evolve) to its own run.
SELECT j.run_id, j.kind, j.dt_scale,
       EXISTS (SELECT 1 FROM lease_expiry e WHERE e.job_id = j.id) AS suspect
  FROM job j JOIN run r ON r.id = j.run_id
 WHERE j.status = 'queued' AND (r.status = 'running' OR j.kind = 'render')
   AND (:only_run IS NULL OR j.run_id = :only_run)
 ORDER BY j.priority DESC, j.id LIMIT 1;

-- claim_jobs --
-- Lease up to :limit queued jobs of one run, kind, time-step scale and suspicion to a worker.
UPDATE job SET status = 'leased', worker_id = :worker_id, lease_token = :lease_token,
       lease_until = :lease_until, attempts = attempts + 1, updated_at = :now
 WHERE id IN (SELECT q.id FROM job q
               WHERE q.status = 'queued' AND q.run_id = :run_id AND q.kind = :kind AND q.dt_scale = :dt_scale
                 AND EXISTS (SELECT 1 FROM lease_expiry e WHERE e.job_id = q.id) = :suspect
               ORDER BY q.priority DESC, q.id LIMIT :limit)
RETURNING id;

-- worker_alive --
-- A worker that claims is alive: the leases that ran out on it were no sign of a deadly genome.
DELETE FROM lease_expiry WHERE worker_id = :worker_id;

-- claimed_payloads --
-- What a worker needs to evaluate its leased jobs.
SELECT j.*, i.genome_json, i.local_id, r.config_json, i.fitness AS stored_fitness, v.id AS video_id,
       v.width AS video_width, v.height AS video_height, v.fps AS video_fps, v.duration AS video_duration,
       t.id AS trajectory_id, t.fps AS trajectory_fps, t.duration AS trajectory_duration
  FROM job j JOIN individual i ON i.id = j.individual_id JOIN run r ON r.id = j.run_id
  LEFT JOIN video v ON v.job_id = j.id
  LEFT JOIN trajectory t ON t.job_id = j.id
 WHERE j.lease_token = :lease_token
 ORDER BY j.id;

-- held_job --
-- A job, only while this worker still holds this lease on it.
SELECT * FROM job WHERE id = :job_id AND status = 'leased' AND worker_id = :worker_id AND lease_token = :lease_token;

-- finished_lease --
-- A job this worker finished under this lease (its result or failure is stored): a repeated report.
SELECT * FROM job
 WHERE id = :job_id AND status IN ('done', 'failed') AND worker_id = :worker_id AND lease_token = :lease_token;

-- get_job --
-- One job by id.
SELECT * FROM job WHERE id = :job_id;

-- extend_lease --
-- Heartbeat: push a held lease's expiry forward.
UPDATE job SET lease_until = :lease_until, updated_at = :now
 WHERE id = :job_id AND status = 'leased' AND worker_id = :worker_id AND lease_token = :lease_token
RETURNING id;

-- release_job --
-- Give a held job back to the queue without counting the attempt.
UPDATE job SET status = 'queued', worker_id = NULL, lease_token = NULL, lease_until = NULL,
       attempts = max(attempts - 1, 0), updated_at = :now
 WHERE id = :job_id AND status = 'leased' AND worker_id = :worker_id AND lease_token = :lease_token
RETURNING id;

-- finish_job --
-- Close a job as done or failed.
UPDATE job SET status = :status, error = :error, lease_until = NULL, updated_at = :now WHERE id = :job_id;

-- requeue_job --
-- Put a job back in the queue after a failed attempt that its evaluation reported, keeping the reason.
UPDATE job SET status = 'queued', worker_id = NULL, lease_token = NULL, lease_until = NULL, error = :error,
       failures = failures + 1, updated_at = :now
 WHERE id = :job_id;

-- count_failure --
-- Count the failed attempt that ends a job (it is then closed with finish_job).
UPDATE job SET failures = failures + 1 WHERE id = :job_id;

-- expired_jobs --
-- Leased jobs whose lease ran out.
SELECT * FROM job WHERE status = 'leased' AND lease_until < :now ORDER BY id;

-- requeue_expired_job --
-- Put a job whose lease ran out back in the queue; an expiry is not a failure of the evaluation.
UPDATE job SET status = 'queued', worker_id = NULL, lease_token = NULL, lease_until = NULL, error = :error,
       expiries = expiries + 1, updated_at = :now
 WHERE id = :job_id;

-- record_expiry --
-- Remember on which worker a job's lease ran out, until that worker is heard from again.
INSERT INTO lease_expiry (job_id, worker_id, expired_at) VALUES (:job_id, :worker_id, :now)
ON CONFLICT (job_id, worker_id) DO UPDATE SET expired_at = excluded.expired_at;

-- silent_workers --
-- The different workers a job's lease ran out on that have not claimed since, oldest first.
SELECT worker_id FROM lease_expiry WHERE job_id = :job_id ORDER BY expired_at, worker_id;

-- grace_leases --
-- After a restart: give every lease one more lease period (from now) before it may expire, so that
-- workers which kept working while the server was down can still heartbeat and report.
UPDATE job SET lease_until = max(coalesce(lease_until, 0), :until), updated_at = :now
 WHERE status = 'leased'
RETURNING id;

-- cancel_queued_jobs --
-- Close every queued evaluation of a cancelled run (its videos may still be rendered).
UPDATE job SET status = 'failed', error = 'run cancelled', updated_at = :now
 WHERE run_id = :run_id AND status = 'queued' AND kind != 'render';

-- open_jobs --
-- How many evaluations of a run are still queued or leased (render jobs do not hold a run open).
SELECT count(*) FROM job WHERE run_id = :run_id AND status IN ('queued', 'leased') AND kind != 'render';

-- job_counts --
-- Evaluation jobs of a run by status.
SELECT status, count(*) AS n FROM job WHERE run_id = :run_id AND kind != 'render' GROUP BY status;

-- individual_counts --
-- Individuals of a run by status.
SELECT status, count(*) AS n FROM individual WHERE run_id = :run_id GROUP BY status;

-- fragile_count --
-- How many re-evaluated individuals of a run proved fragile.
SELECT count(*) FROM individual WHERE run_id = :run_id AND fragile = 1;

-- children_of_generation --
-- How many individuals were born in a generation.
SELECT count(*) FROM individual WHERE run_id = :run_id AND born = :generation;

-- store_evaluation --
-- Record an individual's evaluation.
UPDATE individual SET status = :status, fitness = :fitness, objectives_json = :objectives_json,
       metrics_json = :metrics_json, error = :error, worker_id = :worker_id, eval_wall_s = :wall_s,
       evaluated_at = :now
 WHERE id = :individual_id;

-- store_robustness --
-- Record the half-time-step re-evaluation of an individual.
UPDATE individual SET fitness_half = :fitness_half, fragile = :fragile WHERE id = :individual_id;

-- fail_individual --
-- An individual whose evaluation failed for good, with the reason.
UPDATE individual SET status = 'failed', fitness = NULL, error = :error, evaluated_at = :now
 WHERE id = :individual_id;

-- fail_waiters --
-- Individuals waiting on a failed evaluation fail with it.
UPDATE individual SET status = 'failed', fitness = NULL, error = :error, evaluated_at = :now
 WHERE reused_from = :source_id AND status = 'pending';

-- get_individual --
-- One individual by id.
SELECT * FROM individual WHERE id = :individual_id;

-- best_individuals --
-- The k fittest evaluated individuals of a run.
SELECT * FROM individual WHERE run_id = :run_id AND status = 'ok' ORDER BY fitness DESC, id LIMIT :k;

-- lineage --
-- An individual and all its ancestors back to generation 0, nearest first.
WITH RECURSIVE ancestry (id, depth) AS (
    SELECT :individual_id, 0
    UNION
    SELECT p.parent_id, a.depth + 1 FROM parent p JOIN ancestry a ON p.child_id = a.id
)
SELECT i.*, min(a.depth) AS depth FROM ancestry a JOIN individual i ON i.id = a.id
 GROUP BY i.id ORDER BY depth, i.local_id;

-- parent_ids --
-- The stored ids of an individual's parents, in order.
SELECT parent_id FROM parent WHERE child_id = :child_id ORDER BY position;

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

-- children --
-- The individuals an individual is a parent of, oldest first.
SELECT i.* FROM parent p JOIN individual i ON i.id = p.child_id
 WHERE p.parent_id = :parent_id
 GROUP BY i.id ORDER BY i.id LIMIT :limit;
