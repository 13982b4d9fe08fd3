-- MAP-Elites archives (algorithm: map_elites). A generation's archive is its selected population
-- (candidate.selected), one elite per cell, so the candidate rows that already record every
-- generation's population hold it. `cell` is the elite's archive cell (evolution.map_elites: the flat
-- C-order index over the two descriptor axes, as breeding placed it), NULL for every other row.
-- `body_json` is what breeding measured of an elite's decoded body (evolution.map_elites.BodyMeasure:
-- every descriptor and the voxel counts), NULL until it first enters an archive. Both are written by
-- the breeding plan's transaction, so a stored archive is whole or absent whatever stops the server,
-- and breeding is stateless (each archive is rebuilt from the generation's candidates), so a resumed
-- run writes the same archives. The unique index keeps one elite per cell and finds a run's latest one.

ALTER TABLE candidate ADD COLUMN cell INTEGER;

ALTER TABLE individual ADD COLUMN body_json TEXT;

CREATE UNIQUE INDEX candidate_cell ON candidate (run_id, generation, cell) WHERE cell IS NOT NULL;
