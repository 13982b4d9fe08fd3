"""Tests mutation operators (graph stays a valid DAG), neutral rejection, and decoding properties."""

from __future__ import annotations

import numpy as np
import pytest
from evo_helpers import components, n_components, small_config
from hypothesis import given, settings
from hypothesis import strategies as st

from evolution.decode import check_validity, decode, largest_component
from evolution.genome import CppnGenome, Edge, Node, has_cycle, validate_genome
from evolution.operators import (
    OPERATORS,
    OperatorSettings,
    _big_mutation,
    add_link,
    add_node,
    base_genome,
    link_candidates,
    mutate,
    mutate_once,
    random_genome,
    remove_node,
)

CFG = small_config()
SETTINGS = OperatorSettings.from_config(CFG)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 30))
def test_mutations_keep_the_graph_acyclic_and_valid(seed, n):
    rng = np.random.default_rng(seed)
    g = _big_mutation(CFG, rng, SETTINGS)
    for _ in range(n):
        result = mutate_once(g, rng, SETTINGS)
        if result is not None:
            g, detail = result
            assert detail.split("(")[0] in {op.__name__ for op in OPERATORS}
        assert validate_genome(g) == []
        assert g.output_names == base_genome(CFG).output_names
        assert all(n.activation in SETTINGS.hidden_activations for n in g.hidden)


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_each_operator_alone_keeps_the_graph_valid(seed):
    rng = np.random.default_rng(seed)
    g = _big_mutation(CFG, rng, SETTINGS)
    for op in OPERATORS:
        result = op(g, rng, SETTINGS)
        if result is not None:
            assert validate_genome(result[0]) == [], op.__name__


def test_add_node_splits_an_edge_and_remove_node_bridges_it():
    g = CppnGenome.make([Node(5, "output", "sigmoid", "o")], [Edge(0, 5, 0.4)], 6)
    split, detail = add_node(g, np.random.default_rng(0), SETTINGS)
    assert {(e.src, e.dst, e.weight) for e in split.edges} == {(0, 6, 0.4), (6, 5, 1.0)}
    assert detail.startswith("add_node(0->6->5")
    merged, _ = remove_node(split, np.random.default_rng(0), SETTINGS)
    assert [(e.src, e.dst, e.weight) for e in merged.edges] == [(0, 5, 0.4)]
    assert merged.next_id == 7  # ids are never reused


def test_add_link_never_closes_a_cycle():
    nodes = [Node(5, "output", "sigmoid", "o"), Node(6, "hidden", "sin"), Node(7, "hidden", "abs")]
    g = CppnGenome.make(nodes, [Edge(0, 6, 1.0), Edge(6, 7, 1.0), Edge(7, 5, 1.0)], 8)
    pairs = link_candidates(g)
    assert (7, 6) not in pairs and (5, 6) not in pairs and (6, 0) not in pairs
    assert (6, 5) in pairs and (1, 7) in pairs
    for seed in range(20):
        child, _ = add_link(g, np.random.default_rng(seed), SETTINGS)
        assert not has_cycle(child)


def test_neutral_rejection_returns_a_different_valid_body():
    rng = np.random.default_rng(5)
    parent, pheno = random_genome(CFG, rng)
    for _ in range(10):
        child, variation, child_pheno = mutate(CFG, parent, rng, pheno)
        assert child_pheno.valid
        assert child_pheno.key() != pheno.key()
        assert not variation.startswith("unchanged")


def test_neutral_rejection_gives_up_after_the_bound():
    # min_fill 1.0 on a body that cannot become full: every attempt is rejected
    cfg = small_config(decoder={"min_fill": 1.0}, mutation={"max_attempts": 5})
    g = base_genome(cfg)
    child, variation, _ = mutate(cfg, g, np.random.default_rng(0))
    assert child == g
    assert variation.startswith("unchanged(5")


def test_random_genome_is_valid_and_deterministic():
    a, pa = random_genome(CFG, np.random.default_rng(11))
    b, pb = random_genome(CFG, np.random.default_rng(11))
    assert a == b and pa.valid and np.array_equal(pa.grid, pb.grid)


def test_impossible_validity_rules_raise():
    cfg = small_config(decoder={"min_fill": 1.0}, mutation={"max_init_attempts": 3})
    with pytest.raises(RuntimeError, match="no valid random body"):
        random_genome(cfg, np.random.default_rng(0))


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["evosoro", "argmax"]), st.booleans())
def test_decoding_yields_one_connected_body_or_a_reason(seed, kind, phase):
    cfg = small_config(decoder={"kind": kind, "phase_offset": phase, "min_fill": 0.2})
    g = _big_mutation(cfg, np.random.default_rng(seed), OperatorSettings.from_config(cfg))
    p = decode(cfg, g.to_dict())
    assert p.grid.shape == (4, 4, 4) and set(np.unique(p.grid)) <= {0, 1, 2, 3, 4}
    if p.n_voxels:
        assert n_components(p.grid > 0) == 1
    if p.valid:
        assert p.reason is None
        assert p.n_voxels >= 0.2 * 64 and p.n_muscle >= 0.1 * 64
    else:
        assert isinstance(p.reason, str) and p.reason
    if phase:
        assert p.phase is not None and np.all(p.phase[p.grid < 3] == 0.0)
        assert np.all(np.abs(p.phase) <= 0.5)


def test_largest_component_keeps_the_bigger_piece_and_first_on_ties():
    m = np.zeros((5, 1, 1), dtype=bool)
    m[[0, 1, 3, 4], 0, 0] = True  # two pieces of two: the first in C order wins
    assert np.array_equal(largest_component(m)[:, 0, 0], [1, 1, 0, 0, 0])
    m[2, 0, 0] = True
    assert largest_component(m).sum() == 5
    snake = np.zeros((3, 3, 1), dtype=bool)
    snake[0, :, 0] = snake[:, 2, 0] = snake[2, :, 0] = True  # a U needing several propagation rounds
    snake[1, 0, 0] = True  # touches (0, 0) only: same component
    assert largest_component(snake).sum() == snake.sum()


@settings(max_examples=200, deadline=None)
@given(st.tuples(st.integers(1, 7), st.integers(1, 7), st.integers(1, 7)), st.floats(0.05, 0.95),
       st.integers(0, 2**32 - 1))
def test_largest_component_is_the_first_largest_of_an_independent_labelling(shape, fill, seed):
    mask = np.random.default_rng(seed).random(shape) < fill
    pieces = components(mask)
    expected = np.zeros(shape, dtype=bool)
    if pieces:
        first_largest = max(pieces, key=len)  # max keeps the first of equal lengths (C order of first cells)
        expected[tuple(np.array(first_largest).T)] = True
    assert np.array_equal(largest_component(mask), expected)


def test_validity_reasons_name_the_rule():
    cfg = small_config()
    g = np.zeros((4, 4, 4), dtype=np.int8)
    assert check_validity(g, cfg.decoder) == "empty body"
    g[:2] = 1
    assert "min_muscle" in check_validity(g, cfg.decoder)
    g[:1] = 3
    assert check_validity(g, cfg.decoder) is None
    g[1:] = 0
    g[0, :2] = 3
    assert "min_fill" in check_validity(g, cfg.decoder)


def test_argmax_decoder_picks_the_largest_material_output():
    cfg = small_config(grid={"x": 2, "y": 1, "z": 1}, decoder={"kind": "argmax", "min_fill": 0.0,
                                                                "min_muscle": 0.0})
    names = ("presence", "soft", "stiff", "muscle_pos", "muscle_neg")
    outs = [Node(5 + k, "output", "sigmoid", n) for k, n in enumerate(names)]
    # presence from bias; x favours muscle_pos at x = +1 and stiff at x = -1
    edges = [Edge(4, 5, 1.0), Edge(0, 8, 1.0), Edge(0, 7, -1.0)]
    p = decode(cfg, CppnGenome.make(outs, edges, 10))
    assert p.grid[:, 0, 0].tolist() == [2, 3]
