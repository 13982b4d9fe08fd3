"""The GPU benchmark (python -m voxevo.tools.bench_gpu) runs end to end under Numba's CUDA simulator
on tiny sizes and writes its figures to $OUT/gpu.json. The figures themselves mean nothing here (the
simulator runs threads in Python); a GPU gives them."""

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_bench_gpu_runs_on_the_simulator_and_writes_gpu_json(tmp_path):
    env = dict(os.environ, NUMBA_ENABLE_CUDASIM="1", OUT=str(tmp_path), PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "voxevo.tools.bench_gpu", "--box", "2", "--pool", "3", "--sizes", "2,3",
           "--steps", "3", "--threads", "4", "--full-size", "2", "--full-time", "0.0003", "--cpu-sizes", "2",
           "--cpu-steps", "3"]
    proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-4000:]
    report = json.loads((tmp_path / "gpu.json").read_text())
    assert report["simulator"] is True
    assert [r["robots"] for r in report["gpu_rows"]] == [2, 3]
    for row in report["gpu_rows"]:
        assert row["ok"] == row["robots"] and row["steps"] == 3 and row["launches"] == 1
        assert row["voxel_steps"] == 3 * sum(report["pool_voxels"][i % 3] for i in range(row["robots"]))
        assert row["voxel_steps_per_s"] > 0 and row["evals_per_h"] > 0
    full = report["gpu_full"]  # by simulated time: each robot its own step count
    assert full["robots"] == full["ok"] == 2 and full["time"] == 0.0003 and full["voxel_steps"] > 0
    assert report["cpu_rows"][0]["robots"] == 2 and "floor_met" in report
    assert "voxel-steps/s" in proc.stdout and "gpu.json" in proc.stdout
