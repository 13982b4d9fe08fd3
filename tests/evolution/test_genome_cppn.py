"""Tests the genome's JSON form, CPPN compilation/evaluation and the hand-worked decoding."""

from __future__ import annotations

import json

import numpy as np
from evo_helpers import small_config
from hypothesis import given, settings
from hypothesis import strategies as st

from evolution.cppn import compile_cppn, grid_inputs
from evolution.decode import decode, decode_genome
from evolution.genome import CppnGenome, Edge, Node, validate_genome
from evolution.operators import OperatorSettings, _big_mutation

EVOSORO = ("shape", "muscle_or_tissue", "muscle_type", "tissue_type")


def hand_genome() -> CppnGenome:
    """shape = sig(0.7 b - d), muscle_or_tissue = sig(z), muscle_type = sig(x), tissue_type = sig(y)."""
    outs = [Node(5 + k, "output", "sigmoid", name) for k, name in enumerate(EVOSORO)]
    edges = [Edge(3, 5, -1.0), Edge(4, 5, 0.7), Edge(2, 6, 1.0), Edge(0, 7, 1.0), Edge(1, 8, 1.0)]
    return CppnGenome.make(outs, edges, 9)


def test_grid_inputs_follow_the_reference_normalisation():
    inp = grid_inputs((3, 1, 2))
    x, y, z, d, b = inp
    assert np.array_equal(x, [-1, -1, 0, 0, 1, 1])
    assert np.array_equal(y, np.zeros(6))  # a dimension of size 1 gives 0 (evosoro's NaN -> 0)
    assert np.array_equal(z, [-1, 1, -1, 1, -1, 1])
    assert np.array_equal(b, np.ones(6))
    assert d.min() == -1.0 and d.max() == 1.0
    assert d[2] == -1.0  # (x, z) = (0, +-1) is nearest the centre


def test_hand_built_genome_decodes_to_the_hand_worked_grid():
    # 3x3x3: x, y, z in {-1, 0, 1}. d = 2 r / sqrt(3) - 1, so shape > 0 (d < 0.7) everywhere except the
    # 8 corners (r = sqrt 3). Top layer (z > 0) is muscle: + where x > 0, else -. Below, tissue:
    # soft where y > 0, else stiff.
    cfg = small_config(grid={"x": 3, "y": 3, "z": 3})
    expected = np.zeros((3, 3, 3), dtype=np.int8)
    expected[:, :, 0] = [[0, 2, 0], [2, 2, 1], [0, 2, 0]]
    expected[:, :, 1] = [[2, 2, 1], [2, 2, 1], [2, 2, 1]]
    expected[:, :, 2] = [[0, 4, 0], [4, 4, 4], [0, 3, 0]]
    pheno = decode(cfg, hand_genome().to_dict())
    assert np.array_equal(pheno.grid, expected)
    assert pheno.valid and pheno.reason is None
    assert (pheno.n_voxels, pheno.n_muscle) == (19, 5)
    assert np.array_equal(decode_genome(cfg, hand_genome()), expected)


def test_compiled_layers_respect_dependencies():
    g = hand_genome()
    # split 3->5 with hidden node 9, then hang hidden node 10 after 9
    edges = [e for e in g.edges if (e.src, e.dst) != (3, 5)]
    edges += [Edge(3, 9, -1.0), Edge(9, 10, 1.0), Edge(10, 5, 1.0)]
    nodes = [*g.nodes, Node(9, "hidden", "abs"), Node(10, "hidden", "square")]
    g2 = CppnGenome.make(nodes, edges, 11)
    assert validate_genome(g2) == []
    c = compile_cppn(g2)
    order = [int(r) for rows, _, _ in c.layers for r in rows]
    row_of = {9: 5 + 4, 10: 5 + 5, 5: 5}
    assert order.index(row_of[9]) < order.index(row_of[10]) < order.index(row_of[5])
    inp = grid_inputs((3, 3, 3))
    expected_shape = 2.0 / (1.0 + np.exp(-(np.square(np.abs(-inp[3])) + 0.7))) - 1.0
    assert np.allclose(c.evaluate(inp)[0], expected_shape)


def _random_genomes(seed: int) -> CppnGenome:
    cfg = small_config()
    return _big_mutation(cfg, np.random.default_rng(seed), OperatorSettings.from_config(cfg))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_json_round_trip_is_lossless(seed):
    g = _random_genomes(seed)
    text = json.dumps(g.to_dict())
    back = CppnGenome.from_dict(json.loads(text))
    assert back == g
    assert back.to_json() == g.to_json()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=20, max_size=20))
def test_json_round_trip_keeps_every_float_bit(weights):
    outs = [Node(5 + k, "output", "sigmoid", name) for k, name in enumerate(EVOSORO)]
    edges = [Edge(i, 5 + k, w) for (i, k), w in zip([(i, k) for i in range(5) for k in range(4)], weights, strict=True)]
    g = CppnGenome.make(outs, edges, 9)
    back = CppnGenome.from_json(g.to_json())
    assert [e.weight for e in back.edges] == [e.weight for e in g.edges]


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_compile_and_evaluate_are_deterministic(seed):
    g = _random_genomes(seed)
    inp = grid_inputs((4, 4, 4))
    a = compile_cppn(g).evaluate(inp)
    b = compile_cppn(CppnGenome.from_json(g.to_json())).evaluate(inp)
    assert a.shape == (4, 64)
    assert np.array_equal(a, b, equal_nan=True)
