-- Each evaluation job carries the estimated simulation work of its body in voxel-steps
-- (evolution.decode.evaluation_cost, from breeding): claims take the costliest queued jobs first,
-- so that a generation's last jobs are its shortest and no worker idles long at its end. NULL where
-- breeding gave no estimate (older rows, a stand-in evolution): those go after the estimated ones,
-- oldest first, as every job did before.

ALTER TABLE job ADD COLUMN cost REAL;
