-- MAP-Elites archives (../0006_map_elites.sql).

ALTER TABLE candidate ADD COLUMN cell BIGINT;

ALTER TABLE individual ADD COLUMN body_json TEXT;

CREATE UNIQUE INDEX candidate_cell ON candidate (run_id, generation, cell) WHERE cell IS NOT NULL;
