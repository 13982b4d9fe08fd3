"""The Numba cache of an engine kernel follows every kernel source, not only the kernel's own file."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from engine.jit import ENGINE_DIR, KERNEL_SOURCES, sources_stamp

# _com_ke is defined in drivers.py and reads MV_MASS and MV_INV_MASS, constants of layout.py
PROBE = """
import json
import numpy as np
from engine.drivers import _com_ke
pos = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 2.0]])
mom = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
ang = np.zeros((2, 3))
mat_voxel = np.zeros((2, 20))
mat_voxel[0, :3] = (1.0, 4.0, 5.0)  # columns 0, 1, 2 = MV_MASS, MV_INV_MASS, MV_INERTIA
mat_voxel[1, :3] = (3.0, 2.0, 7.0)
out = _com_ke(0, 2, pos, mom, ang, np.array([0, 1], np.int32), mat_voxel)
print(json.dumps({"out": list(out), "hits": sum(_com_ke.stats.cache_hits.values()),
                  "misses": sum(_com_ke.stats.cache_misses.values())}))
"""


def test_the_stamp_changes_with_each_kernel_source(tmp_path):
    for name in KERNEL_SOURCES:
        shutil.copy(Path(ENGINE_DIR) / name, tmp_path / name)
    base = sources_stamp(str(tmp_path))
    assert base == sources_stamp(ENGINE_DIR)
    seen = {base}
    for name in KERNEL_SOURCES:
        path = tmp_path / name
        text = path.read_text()
        path.write_text(text + "\n")
        stamp = sources_stamp(str(tmp_path))
        assert stamp not in seen, name
        seen.add(stamp)
        path.write_text(text)
    assert sources_stamp(str(tmp_path)) == base


def _probe(root: Path, cache: Path) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(root), "NUMBA_NUM_THREADS": "1"}
    env.pop("NUMBA_DISABLE_JIT", None)
    done = subprocess.run([sys.executable, "-c", PROBE], cwd=root, env=env, capture_output=True, text=True,
                          timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="needs the compiler's cache")
def test_a_layout_change_recompiles_a_kernel_of_another_file(tmp_path):
    """A temp copy of engine/: a second run loads drivers.py's cached _com_ke; after layout.py changes
    (MV_INV_MASS read from the mass column) it is recompiled and gives the new numbers."""
    root = tmp_path / "src"
    shutil.copytree(ENGINE_DIR, root / "engine", ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    first = _probe(root, cache)
    # the voxels' COM and KE with MV_INV_MASS = 1: 0.5 (4 * 1 + 2 * 4) = 6
    assert first["misses"] == 1 and first["hits"] == 0
    assert first["out"] == pytest.approx([0.75, 0.0, 1.5, 6.0], rel=0, abs=1e-15)
    again = _probe(root, cache)
    assert again == {**first, "hits": 1, "misses": 0}
    layout = root / "engine" / "layout.py"
    layout.write_text(layout.read_text() + "\nMV_INV_MASS = MV_MASS\n")
    changed = _probe(root, cache)
    # inverse mass now read from the mass column: 0.5 (1 * 1 + 3 * 4) = 6.5
    assert changed["misses"] == 1 and changed["hits"] == 0
    assert changed["out"] == pytest.approx([0.75, 0.0, 1.5, 6.5], rel=0, abs=1e-15)
