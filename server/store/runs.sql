-- Named queries of the runs part (server/store/runs.py): runs, individuals, lineage, candidates, breeding.
-- Procrastinate's format: a "-- name --" line, a description, the statement.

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
-- Mark a candidate as part of the generation's selected population, with its MAP-Elites archive cell
-- (NULL for the other algorithms).
UPDATE candidate SET selected = 1, cell = :cell
 WHERE run_id = :run_id AND generation = :generation
   AND individual_id = (SELECT id FROM individual WHERE run_id = :run_id AND local_id = :local_id);

-- set_body --
-- What MAP-Elites' breeding measured of an individual's body, written when it first enters an archive.
UPDATE individual SET body_json = :body_json
 WHERE run_id = :run_id AND local_id = :local_id AND body_json IS NULL;

-- archive_generation --
-- The latest generation of a run whose archive is stored (NULL when none is).
SELECT max(generation) FROM candidate WHERE run_id = :run_id AND cell IS NOT NULL;

-- archive_elites --
-- A generation's archive: its elites with their cells, by cell.
SELECT i.*, c.cell AS cell
  FROM candidate c JOIN individual i ON i.id = c.individual_id
 WHERE c.run_id = :run_id AND c.generation = :generation AND c.cell IS NOT NULL
 ORDER BY c.cell;

-- candidates --
-- A generation's candidates in run-local id order, with their age in that generation.
SELECT i.*, c.age AS candidate_age, c.selected AS selected, c.generation AS generation
  FROM candidate c JOIN individual i ON i.id = c.individual_id
 WHERE c.run_id = :run_id AND c.generation = :generation
 ORDER BY i.local_id;

-- all_candidates --
-- Every generation's candidates, for statistics (born: whether each is new in its generation).
SELECT i.status, i.fitness, c.generation, c.selected, i.born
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
-- Record the half-time-step re-evaluation of an individual; the orchestrator judges it after the commit.
UPDATE individual SET fitness_half = :fitness_half WHERE id = :individual_id;

-- unjudged_of_jobs --
-- The re-evaluations among these jobs (:job_ids, a JSON list) that are stored but not judged yet: a done
-- robustness job of an individual with a fitness and no fragile flag.
SELECT i.id AS individual_id, i.fitness, i.fitness_half, r.config_json
  FROM job j JOIN individual i ON i.id = j.individual_id JOIN run r ON r.id = j.run_id
 WHERE j.id IN (SELECT value FROM json_each(:job_ids)) AND j.kind = 'robustness' AND j.status = 'done'
   AND i.fitness IS NOT NULL AND i.fragile IS NULL
 ORDER BY i.id;

-- unjudged_of_run --
-- Every re-evaluation of a run that is stored but not judged yet (the server stopped in between).
SELECT i.id AS individual_id, i.fitness, i.fitness_half, r.config_json
  FROM job j JOIN individual i ON i.id = j.individual_id JOIN run r ON r.id = j.run_id
 WHERE j.run_id = :run_id AND j.status = 'done' AND j.kind = 'robustness'
   AND i.fitness IS NOT NULL AND i.fragile IS NULL
 ORDER BY i.id;

-- set_fragile --
-- The orchestrator's judgement of a re-evaluation (NULL: nothing to compare); the first one stays.
UPDATE individual SET fragile = :fragile WHERE id = :individual_id AND fragile IS NULL;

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

-- children --
-- The individuals an individual is a parent of, oldest first.
SELECT i.* FROM parent p JOIN individual i ON i.id = p.child_id
 WHERE p.parent_id = :parent_id
 GROUP BY i.id ORDER BY i.id LIMIT :limit;
