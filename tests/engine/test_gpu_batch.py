"""The CUDA batch (engine.gpu) under Numba's CUDA simulator equals the CPU batch.

The simulator runs the kernel's threads as Python threads and the engine's element functions as their
compiled CPU versions, so these tests check the GPU path's orchestration (the block per robot, the
barriers between passes, per-robot step counts, chunked launches and early stop, divergence checks,
sampling, the rebuild of collision candidates) and not the device's arithmetic: on a GPU the same
source is compiled by the CUDA target, whose rounding may differ in the last bits.

The simulator must be chosen before Numba's CUDA target is imported, so the batches run in a child
process with NUMBA_ENABLE_CUDASIM=1 (this file run as a script), which writes both results to an .npz.
"""

import fcntl
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
POSITION_TOL = 1e-9  # m, the bound on final positions (the simulator gives them bit for bit)


def _scenes(collide_loose: bool = True):
    """A mixed batch: a linked U of two materials on the floor, actuated and self-colliding; loose
    voxels (no links) that expand into contact; a 1 MPa / 1 GPa pair at 3x the reference step, which
    diverges; a short free-floating pair; and a block sinking through a fluid (drag on its surface
    mesh, the corner pass). Small bodies and few steps: the simulator is slow."""
    from engine import Material, Scene
    from engine.scene import STANDARD_GRAVITY, Actuation

    soft = Material(name="soft", youngs_modulus=1e6, density=1e3, mu_static=1.0, mu_kinetic=0.5, cte=0.01,
                    zeta_collision=0.5)
    stiff = Material(name="stiff", youngs_modulus=5e6, density=1e3, mu_static=1.0, mu_kinetic=0.5, zeta_collision=0.5)
    hard = Material(name="hard", youngs_modulus=1e9, density=1e3, mu_static=1.0, mu_kinetic=0.5)
    u = np.zeros((3, 1, 3), np.int64)
    u[:, 0, 0] = 1
    u[0, 0, :] = 2
    u[2, 0, :] = 1
    loose = (np.indices((2, 2, 2)).sum(axis=0) % 2 == 0).astype(np.int64)  # 4 voxels sharing no face
    pair = np.array([[[1, 2]], [[2, 1]]])
    env = {"voxel_size": 0.01, "gravity": STANDARD_GRAVITY, "floor": True}
    return [
        Scene(grid=u, materials=[soft, stiff], collisions=True, actuation=Actuation(amplitude=20.0, period=0.02),
              stop_steps=60, **env),
        # base 15 degC: length factor 1.15 from the first step, so diagonal neighbours overlap at once
        Scene(grid=loose, materials=[soft], collisions=collide_loose,
              actuation=Actuation(amplitude=5.0, period=0.02, base=15.0), stop_steps=50, **env),
        Scene(grid=pair, materials=[soft, hard], dt_rule="reference", dt_frac=3.0, stop_steps=80, **env),
        Scene(grid=pair, materials=[soft, stiff], voxel_size=0.01, stop_steps=45),
        Scene(grid=pair, materials=[soft, stiff], voxel_size=0.01, gravity=STANDARD_GRAVITY, drag=1000.0,
              stop_steps=40),
    ]


def _child(out: str) -> None:
    """Runs the batch on the CPU and on the simulated GPU, in one launch and in launches of 7 steps
    (several launches, robots finishing and diverging between them, the early stop)."""
    import engine.gpu.batch
    from engine.batch import simulate_batch

    scenes = _scenes()
    data = {}
    for label, backend, chunk in (("cpu", "cpu", 0), ("cuda", "cuda", 2000), ("cuda7", "cuda", 7)):
        engine.gpu.batch.CHUNK_STEPS = chunk or engine.gpu.batch.CHUNK_STEPS
        for r, res in enumerate(simulate_batch(scenes, record_every=0.002, backend=backend)):
            data[f"{label}_{r}_pos"] = res.final_positions
            data[f"{label}_{r}_q"] = res.final_orientations
            data[f"{label}_{r}_com"] = res.trace.com
            data[f"{label}_{r}_t"] = res.trace.t
            data[f"{label}_{r}_meta"] = np.array([res.status, str(res.steps), str(res.reason)])
    no_contact = simulate_batch(_scenes(collide_loose=False))[1]  # the same features: no new compile
    data["loose_without_contact"] = no_contact.final_positions
    np.savez(out, **data)


def _run_child(out: Path) -> None:
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1", PYTHONPATH=str(ROOT))
    part = out.with_suffix(".part.npz")
    proc = subprocess.run([sys.executable, __file__, str(part)], env=env, cwd=ROOT,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    part.rename(out)


@pytest.fixture(scope="module")
def runs(tmp_path_factory, worker_id):
    """The child's results, made once per test session: under pytest-xdist the first worker to need
    them runs the child (minutes on a cold Numba cache) while the others wait on a lock in the
    session's shared temporary folder, then read the same file."""
    if worker_id == "master":  # one process: the module fixture runs once anyway
        out = tmp_path_factory.mktemp("gpu") / "runs.npz"
        _run_child(out)
    else:
        shared = tmp_path_factory.getbasetemp().parent  # this session's folder, above each worker's
        out = shared / "gpu_runs.npz"
        with open(shared / "gpu_runs.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not out.exists():
                _run_child(out)
    with np.load(out) as f:
        return {k: f[k] for k in f.files}


GPU_RUNS = ["cuda", "cuda7"]  # one launch; launches of 7 steps


@pytest.mark.parametrize("gpu", GPU_RUNS)
def test_simulated_gpu_positions_equal_the_cpu_batch(runs, gpu):
    for r in range(5):
        assert np.abs(runs[f"{gpu}_{r}_pos"] - runs[f"cpu_{r}_pos"]).max() <= POSITION_TOL, r
        assert np.abs(runs[f"{gpu}_{r}_q"] - runs[f"cpu_{r}_q"]).max() <= 1e-9, r
        np.testing.assert_array_equal(runs[f"{gpu}_{r}_t"], runs[f"cpu_{r}_t"])
        assert np.abs(runs[f"{gpu}_{r}_com"] - runs[f"cpu_{r}_com"]).max() <= POSITION_TOL, r


@pytest.mark.parametrize("gpu", GPU_RUNS)
def test_statuses_steps_and_divergence_equal_the_cpu_batch(runs, gpu):
    metas = [(list(runs[f"cpu_{r}_meta"]), list(runs[f"{gpu}_{r}_meta"])) for r in range(5)]
    for cpu, sim in metas:
        assert sim == cpu
    statuses = [cpu[0] for cpu, _ in metas]
    assert statuses == ["ok", "ok", "diverged", "ok", "ok"], metas  # the batch does hold a diverging robot
    steps = [int(cpu[1]) for cpu, _ in metas]
    assert steps[0] == 60 and steps[1] == 50 and steps[2] < 80 and steps[3] == 45 and steps[4] == 40  # own counts


def test_the_loose_voxels_do_collide(runs):
    """Self-contact is exercised: without it the expanding loose voxels end elsewhere."""
    assert np.abs(runs["cpu_1_pos"] - runs["loose_without_contact"]).max() > 1e-4


def test_unknown_backend_and_missing_device_are_clear_errors(monkeypatch):
    from engine.batch import simulate_batch
    from engine.errors import SceneError

    with pytest.raises(SceneError, match="backend 'tpu'"):
        simulate_batch(_scenes()[3:4], backend="tpu")
    import engine.gpu.batch

    monkeypatch.setattr(engine.gpu.batch, "cuda_available", lambda: False)
    with pytest.raises(RuntimeError, match="no CUDA device"):
        simulate_batch(_scenes()[3:4], steps=2, backend="cuda")


if __name__ == "__main__":
    _child(sys.argv[1])
