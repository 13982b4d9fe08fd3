#!/usr/bin/env bash
# voxevo workers on a Slurm cluster: an array of tasks, each one `voxevo worker` on one node's core
# group (one node per task with --exclusive and --cpus-per-task set to a node's cores). docs/scale.md.
#
#   export VOXEVO_SERVER=http://head.cluster:8765            # the server, as the compute nodes reach it
#   export VOXEVO_TOKEN="$(cat ~/.voxevo-token)"             # the token it was started with
#   sbatch --array=0-15 --cpus-per-task=8 deploy/slurm/voxevo-worker.sbatch
#
# Read from the environment, which sbatch passes on (--export=ALL, its default):
#   VOXEVO_SERVER            required: the server URL
#   VOXEVO_TOKEN             required: the server's token; `voxevo worker` reads it from the environment
#                            itself, so it never appears on a command line (ps, sacct)
#   VOXEVO_WORKER_PROCESSES  worker processes per task (default: the task's cores, $SLURM_CPUS_PER_TASK)
#   VOXEVO_WORKER_BATCH      jobs per claim (default 4, the worker's own default)
#   VOXEVO_VENV              a virtual environment with voxevo installed, activated first (optional)
# The #SBATCH lines below are defaults; options on the sbatch command line override them.
#SBATCH --job-name=voxevo-worker
#SBATCH --array=0-3
#SBATCH --nodes=1
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=4
#SBATCH --time=24:00:00
#SBATCH --output=voxevo-worker-%A_%a.log
#SBATCH --signal=B:TERM@120
# (--signal: SIGTERM 120 s before the time limit; the worker finishes the batch in hand and releases
# the rest, and whatever it could not finish goes back to the queue when its lease runs out.)
set -euo pipefail

: "${VOXEVO_SERVER:?set VOXEVO_SERVER to the server URL the compute nodes reach, e.g. http://head:8765}"
: "${VOXEVO_TOKEN:?set VOXEVO_TOKEN to the token the server was started with (voxevo serve --token)}"
if [[ -n "${VOXEVO_VENV:-}" ]]; then
    # shellcheck disable=SC1091
    . "${VOXEVO_VENV}/bin/activate"
fi
processes="${VOXEVO_WORKER_PROCESSES:-${SLURM_CPUS_PER_TASK:-1}}"
batch="${VOXEVO_WORKER_BATCH:-4}"

echo "voxevo-worker: array task ${SLURM_ARRAY_TASK_ID:-(none)} of job ${SLURM_ARRAY_JOB_ID:-(none)} on $(hostname):" \
     "${processes} processes, batches of ${batch}, server ${VOXEVO_SERVER}" >&2
# exec: the worker gets Slurm's signals itself (the batch shell would not pass them on)
exec voxevo worker --server "${VOXEVO_SERVER}" --processes "${processes}" --batch "${batch}"
