-- Named queries of the queue part (server/store/queue.py): jobs, leases, heartbeats, expiries.
-- Procrastinate's format: a "-- name --" line, a description, the statement.

-- insert_job --
-- Queue one evaluation.
INSERT INTO job (run_id, individual_id, kind, dt_scale, priority, cost, max_attempts, created_at, updated_at)
SELECT :run_id, id, :kind, :dt_scale, :priority, :cost, :max_attempts, :now, :now
  FROM individual WHERE run_id = :run_id AND local_id = :local_id;

-- next_claimable --
-- The highest-priority queued job of a running run, the costliest of those, then the oldest (or a render job of any run): it decides
-- the batch's run and kind, and whether it is a suspect (its lease ran out on a worker not heard from
-- since), which is claimed alone so that it cannot take innocent jobs down with it. :only_run (or
-- NULL for any run) keeps an in-process evolve (voxevo evolve) to its own run.
SELECT j.run_id, j.kind, j.dt_scale,
       EXISTS (SELECT 1 FROM lease_expiry e WHERE e.job_id = j.id) AS suspect
  FROM job j JOIN run r ON r.id = j.run_id
 WHERE j.status = 'queued' AND (r.status = 'running' OR j.kind = 'render')
   AND (:only_run IS NULL OR j.run_id = :only_run)
 ORDER BY j.priority DESC, j.cost DESC, j.id LIMIT 1;

-- claim_jobs --
-- Lease up to :limit queued jobs of one run, kind, time-step scale and suspicion to a worker, in
-- next_claimable's order (NULL costs sort last in SQLite's descending order).
UPDATE job SET status = 'leased', worker_id = :worker_id, lease_token = :lease_token,
       lease_until = :lease_until, attempts = attempts + 1, updated_at = :now
 WHERE id IN (SELECT q.id FROM job q
               WHERE q.status = 'queued' AND q.run_id = :run_id AND q.kind = :kind AND q.dt_scale = :dt_scale
                 AND EXISTS (SELECT 1 FROM lease_expiry e WHERE e.job_id = q.id) = :suspect
               ORDER BY q.priority DESC, q.cost DESC, q.id LIMIT :limit)
RETURNING id;

-- claim_share --
-- The queued jobs a claim would take, in claim order (up to :limit), with the whole group's count
-- and estimated work: a claim takes no more than its share when several workers are about.
SELECT q.cost, count(*) OVER () AS queued, sum(q.cost) OVER () AS work, count(q.cost) OVER () AS known
  FROM job q
 WHERE q.status = 'queued' AND q.run_id = :run_id AND q.kind = :kind AND q.dt_scale = :dt_scale
   AND EXISTS (SELECT 1 FROM lease_expiry e WHERE e.job_id = q.id) = :suspect
 ORDER BY q.priority DESC, q.cost DESC, q.id LIMIT :limit;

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

-- cancelled_run_job --
-- A job of a cancelled run that no result may complete any more (an evaluation or re-evaluation;
-- render jobs of a cancelled run still run).
SELECT j.* FROM job j JOIN run r ON r.id = j.run_id
 WHERE j.id = :job_id AND r.status = 'cancelled' AND j.kind != 'render';
