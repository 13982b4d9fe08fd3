-- Each evaluation job carries the estimated simulation work of its body in voxel-steps (../0005_job_cost.sql).

ALTER TABLE job ADD COLUMN cost DOUBLE PRECISION;
