"""Tests the morphology descriptors against hand-computed bodies, and their declared ranges."""

from __future__ import annotations

import typing

import numpy as np
import pytest

from evolution.config import DescriptorName
from evolution.decode import EMPTY, MUSCLE_NEG, MUSCLE_POS, SOFT, STIFF
from evolution.descriptors import DESCRIPTORS, describe, descriptor_range, material_counts


def _lattice(x=4, y=4, z=4) -> np.ndarray:
    return np.zeros((x, y, z), dtype=np.int8)


def test_a_full_cube_fills_the_lattice_and_is_not_elongated():
    grid = np.full((4, 4, 4), SOFT, dtype=np.int8)
    assert describe(grid) == {"fill": 1.0, "muscle_fraction": 0.0, "stiff_fraction": 0.0,
                              "elongation": 0.0, "height": 1.0}


def test_a_rod_along_x_is_elongated_and_low():
    grid = _lattice(6, 4, 4)
    grid[:, 1, 0] = MUSCLE_POS  # 6 voxels in a 6 x 4 x 4 lattice, on the floor
    d = describe(grid)
    assert d["fill"] == pytest.approx(6 / 96)
    assert d["muscle_fraction"] == 1.0 and d["stiff_fraction"] == 0.0
    assert d["elongation"] == pytest.approx(1 - 1 / 6)
    assert d["height"] == pytest.approx(1 / 4)


def test_a_standing_column_is_as_high_as_the_lattice():
    grid = _lattice(4, 4, 5)
    grid[2, 2, :] = STIFF
    d = describe(grid)
    assert d["height"] == 1.0 and d["stiff_fraction"] == 1.0
    assert d["elongation"] == pytest.approx(1 - 1 / 5)


def test_a_slab_has_the_bounding_box_of_its_plane_wherever_it_floats():
    grid = _lattice()
    grid[:, :, 2] = SOFT  # a 4 x 4 x 1 slab at z = 2: its extent, not its position, counts
    d = describe(grid)
    assert d["fill"] == pytest.approx(16 / 64)
    assert d["elongation"] == pytest.approx(0.75)
    assert d["height"] == pytest.approx(0.25)


def test_mixed_materials_are_fractions_of_the_body_not_the_lattice():
    grid = _lattice()
    cells = [(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0), (0, 1, 0), (0, 2, 0), (0, 3, 0), (0, 0, 1),
             (0, 0, 2), (0, 0, 3)]
    materials = [SOFT] * 4 + [STIFF] * 2 + [MUSCLE_POS] * 3 + [MUSCLE_NEG]
    for cell, material in zip(cells, materials, strict=True):
        grid[cell] = material
    d = describe(grid)
    assert d["fill"] == pytest.approx(10 / 64)
    assert d["muscle_fraction"] == pytest.approx(4 / 10)
    assert d["stiff_fraction"] == pytest.approx(2 / 10)
    assert d["elongation"] == 0.0  # three arms of 4: a 4 x 4 x 4 bounding box
    assert d["height"] == 1.0
    assert material_counts(grid) == {"n_voxels": 10, "n_soft": 4, "n_stiff": 2, "n_muscle_pos": 3,
                                     "n_muscle_neg": 1}


def test_an_l_shape_uses_its_bounding_box():
    grid = _lattice(6, 6, 6)
    grid[1:4, 2, 1] = SOFT  # 3 along x
    grid[1, 2, 1:6] = SOFT  # 5 along z: the box is 3 x 1 x 5
    d = describe(grid)
    assert d["elongation"] == pytest.approx(1 - 1 / 5)
    assert d["height"] == pytest.approx(5 / 6)


def test_a_single_voxel_and_an_empty_body():
    one = _lattice()
    one[1, 2, 3] = MUSCLE_NEG
    assert describe(one) == {"fill": 1 / 64, "muscle_fraction": 1.0, "stiff_fraction": 0.0,
                             "elongation": 0.0, "height": 0.25}
    assert describe(_lattice()) == dict.fromkeys(DESCRIPTORS, 0.0)
    assert material_counts(_lattice())["n_voxels"] == 0


def test_every_descriptor_stays_in_its_declared_range():
    rng = np.random.default_rng(7)
    for _ in range(200):
        shape = tuple(int(s) for s in rng.integers(1, 7, size=3))
        grid = rng.choice([EMPTY, SOFT, STIFF, MUSCLE_POS, MUSCLE_NEG], size=shape,
                          p=rng.dirichlet(np.ones(5))).astype(np.int8)
        for name, value in describe(grid).items():
            low, high = descriptor_range(name)
            assert low <= value <= high, (name, value, grid.shape)
        counts = material_counts(grid)
        assert counts["n_voxels"] == sum(v for k, v in counts.items() if k != "n_voxels")


def test_the_table_holds_exactly_the_names_a_config_may_give():
    assert tuple(DESCRIPTORS) == typing.get_args(DescriptorName)
    with pytest.raises(KeyError):
        descriptor_range("volume")
