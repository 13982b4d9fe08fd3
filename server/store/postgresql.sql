-- PostgreSQL's text of the named queries whose SQL differs from SQLite's (server/pg.py); every other
-- query of queue.sql, runs.sql and renders.sql runs as written. Procrastinate's format, the same names.
-- What differs: NULLs sort first in a descending order (NULLS LAST keeps unknown costs last), claims
-- take their rows FOR UPDATE SKIP LOCKED (claims run beside each other), greatest() is SQLite's
-- two-argument max(), json_array_elements_text() its json_each(), and a CTE's seed and a parameter
-- that may be NULL need their type (parameters are bound on the server).

-- next_claimable --
-- The head of the queue (queue.sql), locked for this claim; a row another claim holds is skipped.
SELECT j.run_id, j.kind, j.dt_scale,
       EXISTS (SELECT 1 FROM lease_expiry e WHERE e.job_id = j.id) AS suspect
  FROM job j JOIN run r ON r.id = j.run_id
 WHERE j.status = 'queued' AND (r.status = 'running' OR j.kind = 'render')
   AND (CAST(:only_run AS BIGINT) IS NULL OR j.run_id = :only_run)
 ORDER BY j.priority DESC, j.cost DESC NULLS LAST, j.id LIMIT 1
   FOR UPDATE OF j SKIP LOCKED;

-- claim_jobs --
-- Lease up to :limit queued jobs of one group (queue.sql); rows another claim holds are skipped.
UPDATE job SET status = 'leased', worker_id = :worker_id, lease_token = :lease_token,
       lease_until = :lease_until, attempts = attempts + 1, updated_at = :now
 WHERE id IN (SELECT q.id FROM job q
               WHERE q.status = 'queued' AND q.run_id = :run_id AND q.kind = :kind AND q.dt_scale = :dt_scale
                 AND EXISTS (SELECT 1 FROM lease_expiry e WHERE e.job_id = q.id) = :suspect
               ORDER BY q.priority DESC, q.cost DESC NULLS LAST, q.id LIMIT :limit
                 FOR UPDATE OF q SKIP LOCKED)
RETURNING id;

-- claim_share --
-- The queued jobs a claim would take, with the group's count and estimated work (queue.sql).
SELECT q.cost, count(*) OVER () AS queued, sum(q.cost) OVER () AS work, count(q.cost) OVER () AS known
  FROM job q
 WHERE q.status = 'queued' AND q.run_id = :run_id AND q.kind = :kind AND q.dt_scale = :dt_scale
   AND EXISTS (SELECT 1 FROM lease_expiry e WHERE e.job_id = q.id) = :suspect
 ORDER BY q.priority DESC, q.cost DESC NULLS LAST, q.id LIMIT :limit;

-- release_job --
-- Give a held job back to the queue without counting the attempt (queue.sql).
UPDATE job SET status = 'queued', worker_id = NULL, lease_token = NULL, lease_until = NULL,
       attempts = greatest(attempts - 1, 0), updated_at = :now
 WHERE id = :job_id AND status = 'leased' AND worker_id = :worker_id AND lease_token = :lease_token
RETURNING id;

-- grace_leases --
-- After a restart: one more lease period for every lease (queue.sql).
UPDATE job SET lease_until = greatest(coalesce(lease_until, 0), :until), updated_at = :now
 WHERE status = 'leased'
RETURNING id;

-- set_run_status --
-- Move a run between statuses (runs.sql).
UPDATE run SET status = :status, updated_at = :now,
       finished_at = CASE WHEN :status IN ('done', 'cancelled', 'failed') THEN :now ELSE finished_at END,
       error = coalesce(:error, error)
 WHERE id = :run_id AND status IN (SELECT json_array_elements_text(CAST(:allowed AS json)))
RETURNING id;

-- unjudged_of_jobs --
-- The stored, unjudged re-evaluations among these jobs (runs.sql).
SELECT i.id AS individual_id, i.fitness, i.fitness_half, r.config_json
  FROM job j JOIN individual i ON i.id = j.individual_id JOIN run r ON r.id = j.run_id
 WHERE j.id IN (SELECT CAST(json_array_elements_text(CAST(:job_ids AS json)) AS BIGINT))
   AND j.kind = 'robustness' AND j.status = 'done' AND i.fitness IS NOT NULL AND i.fragile IS NULL
 ORDER BY i.id;

-- lineage --
-- An individual and all its ancestors, nearest first (runs.sql).
WITH RECURSIVE ancestry (id, depth) AS (
    SELECT CAST(:individual_id AS BIGINT), 0
    UNION
    SELECT p.parent_id, a.depth + 1 FROM parent p JOIN ancestry a ON p.child_id = a.id
)
SELECT i.*, min(a.depth) AS depth FROM ancestry a JOIN individual i ON i.id = a.id
 GROUP BY i.id ORDER BY depth, i.local_id;
