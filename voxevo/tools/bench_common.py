"""Provides what the benchmarks share: their scenes, Numba's thread count, calibration, the machine."""

from __future__ import annotations

import os
import platform
import subprocess
import time
from pathlib import Path

VOXEL_SIZE = 0.01  # m
BATCH_BOX = 8  # robots grow in an 8x8x8 box
BATCH_VOXELS = (100, 250)
QUICKSTART = Path(__file__).resolve().parents[2] / "configs" / "quickstart.yaml"


# --- scenes --------------------------------------------------------------------------------------
def block_material():
    """The reference block's material: E = 1 MPa, density 1000, floor friction and contact damping."""
    from engine.materials import Material

    return Material(name="block", youngs_modulus=1e6, density=1e3, mu_static=1.0, mu_kinetic=0.5,
                    zeta_collision=0.8)


def block_scene(kind: str, shape: tuple[int, int, int], dt_rule: str = "safe"):
    """A solid block: 'fixed' (x = 0 face clamped, no gravity), 'floor' or 'collide' (dropped on a floor)."""
    import numpy as np

    from engine.scene import DOF_ALL, STANDARD_GRAVITY, BoundaryCondition, Box, Scene

    on_floor = kind != "fixed"
    face = Box((0, 0, 0), (1, shape[1], shape[2]))
    bcs = [] if on_floor else [BoundaryCondition(where=face, fixed=DOF_ALL)]
    return Scene(grid=np.ones(shape, np.int64), materials=[block_material()], voxel_size=VOXEL_SIZE,
                 gravity=STANDARD_GRAVITY if on_floor else 0.0, floor=on_floor, collisions=kind == "collide",
                 boundary_conditions=bcs, dt_rule=dt_rule, name=f"{kind}-{'x'.join(map(str, shape))}")


def _smooth(field, passes: int = 2):
    """Box-blurs a 3-D field with its 3x3x3 neighbourhood, `passes` times (edges clamped)."""
    import numpy as np

    for _ in range(passes):
        p = np.pad(field, 1, mode="edge")
        n = field.shape
        shifts = [(i, j, k) for i in range(3) for j in range(3) for k in range(3)]
        field = sum(p[i:i + n[0], j:j + n[1], k:k + n[2]] for i, j, k in shifts) / 27
    return field


def blob_grid(rng, box: int = BATCH_BOX, voxels: tuple[int, int] = BATCH_VOXELS):
    """A CPPN-like body: thresholded smooth noise, largest component, 4 materials by a second noise field."""
    import numpy as np

    from evolution.decode import largest_component

    while True:
        target = int(rng.integers(voxels[0], voxels[1] + 1))
        shape_field = _smooth(rng.random((box,) * 3))
        cut = np.sort(shape_field.ravel())[-min(target, box**3)]
        body = largest_component(shape_field >= cut)
        if voxels[0] <= body.sum() <= voxels[1]:
            break
    mat_field = _smooth(rng.random((box,) * 3))
    edges = np.quantile(mat_field[body], [0.25, 0.5, 0.75])
    return np.where(body, 1 + np.searchsorted(edges, mat_field), 0).astype(np.int64)


def batch_config(collide: bool, dt_rule: str):
    """The evolution task of configs/quickstart.yaml (palette, 4 Hz, 14 degC), actuated from t = 0."""
    import yaml

    from evolution.config import load_run_config

    data = yaml.safe_load(QUICKSTART.read_text()) if QUICKSTART.exists() else {}
    data.setdefault("task", {}).update(settle_time=0.0, collisions=collide)
    if dt_rule == "reference":
        data["sim"] = {"dt_rule": "reference", "dt_frac": 1.0}
    return load_run_config(data)


def batch_scenes(n: int, collide: bool, dt_rule: str = "safe", seed: int = 0) -> list:
    """n seeded robots of 100-250 voxels in the quickstart task's environment."""
    import numpy as np

    from evolution.tasks import build_scene

    cfg = batch_config(collide, dt_rule)
    rng = np.random.default_rng(seed)
    return [build_scene(cfg, blob_grid(rng)) for _ in range(n)]


# --- measurement ---------------------------------------------------------------------------------
def set_threads(n: int) -> None:
    """Sets Numba's thread count; ValueError beyond what the machine's Numba allows."""
    import numba

    if not 1 <= n <= numba.config.NUMBA_NUM_THREADS:
        raise ValueError(f"threads = {n}: this machine allows 1..{numba.config.NUMBA_NUM_THREADS}")
    numba.set_num_threads(n)


def calibrate(run, steps: int | None, seconds: float, overhead: float = 0.0) -> tuple[int, float]:
    """Compiles with one step, then warm-up chunks until one takes a tenth of `seconds` (less the
    per-call `overhead`); returns (steps per measurement, warm-up rate in steps/s)."""
    run(1)
    n, wall = 4, 0.0
    while True:
        t0 = time.perf_counter()
        done = run(n)
        wall = time.perf_counter() - t0 - overhead
        if steps is not None or wall > 0.1 * seconds or done < n or n >= 1 << 20:
            break
        n *= 4
    rate = max(done, 1) / max(wall, 1e-9)
    return (steps if steps is not None else max(4, int(rate * seconds))), rate


def machine_info() -> dict:
    """CPU model, cores, Numba threads and the load average at the time of the run."""
    import numba

    model = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": model, "cores": os.cpu_count(), "numba_threads": numba.config.NUMBA_NUM_THREADS,
            "numba": numba.__version__, "python": platform.python_version(),
            "load_avg": list(os.getloadavg()), "engine_commit": _engine_commit()}


def _engine_commit() -> str | None:
    """HEAD of the checkout, with '+dirty' when engine/ has uncommitted changes; None outside git."""
    root = Path(__file__).resolve().parents[2]
    try:
        def git(*cmd):
            return subprocess.run(["git", *cmd], cwd=root, capture_output=True, text=True, check=True).stdout

        head = git("rev-parse", "--short", "HEAD").strip()
        dirty = git("status", "--porcelain", "--", "engine").strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+dirty" if dirty else "")
