"""Shared builders for engine tests."""

from pathlib import Path

import numpy as np
import pytest

from engine import DOF_ALL, BoundaryCondition, Material, Scene

# The field's own VXA files (../shared/vxa beside the checkout; tests/conftest.py deselects the tests marked
# `shared` where it is absent): an extra conformance run where present;
# everything the default suite needs ships in tests/fixtures/vxa.
SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "vxa"


def pytest_addoption(parser):
    parser.addoption("--update-golden", action="store_true", help="regenerate tests/golden trajectories")


@pytest.fixture
def update_golden(request):
    return request.config.getoption("--update-golden")


def bar(n, *, s=1e-3, axis=0, material=None, **scene_kw):
    """A 1-voxel-thick bar of n voxels along `axis`."""
    shape = [1, 1, 1]
    shape[axis] = n
    return Scene(np.ones(shape, int), [material or Material()], voxel_size=s, **scene_kw)


def clamp(ijk, dofs=DOF_ALL, **kw):
    return BoundaryCondition(where=[ijk], fixed=dofs, **kw)


def load(ijk, force=(0, 0, 0), torque=(0, 0, 0)):
    return BoundaryCondition(where=[ijk], force=force, torque=torque)
