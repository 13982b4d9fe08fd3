"""Provides the six CPPN mutation operators, neutral-mutation rejection and random initial genomes.

Every operator is a pure function `(genome, rng, settings) -> (child, detail) | None`; None means the
operator does not apply to this genome (e.g. remove_node without hidden nodes). Rejection and the
random draw serve both encodings: a direct genome (cfg.encoding "direct") is drawn and mutated by
evolution.direct's cell operators inside the same loops.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from evolution import direct
from evolution.config import MutationConfig, RunConfig
from evolution.decode import Genome, Phenotype, decode, output_names
from evolution.direct import DirectGenome
from evolution.genome import N_INPUTS, CppnGenome, Edge, Node

Mutation = tuple[CppnGenome, str]


@dataclass(frozen=True)
class OperatorSettings:
    """What the operators need from the config."""

    hidden_activations: tuple[str, ...]
    weight_sigma: float = 0.5
    add_link_weight: float = 0.1
    output_functions: bool = True

    @staticmethod
    def from_config(cfg: RunConfig) -> OperatorSettings:
        """Takes the settings from a run config."""
        m = cfg.mutation
        return OperatorSettings(tuple(cfg.cppn.hidden_activations), m.weight_sigma, m.add_link_weight,
                                m.output_functions)


def _edges_dict(genome: CppnGenome) -> dict[tuple[int, int], float]:
    return {(e.src, e.dst): e.weight for e in genome.edges}


def _rebuild(genome: CppnGenome, nodes: list[Node], edges: dict[tuple[int, int], float],
             next_id: int) -> CppnGenome:
    return CppnGenome.make(nodes, [Edge(s, d, w) for (s, d), w in edges.items()], next_id)


def _fmt(w: float) -> str:
    return f"{w:.3g}"


def add_node(genome: CppnGenome, rng: np.random.Generator, s: OperatorSettings) -> Mutation | None:
    """Splits a random edge u->v with a new hidden node h: u->h keeps the weight, h->v gets 1.0."""
    if not genome.edges:
        return None
    e = genome.edges[rng.integers(len(genome.edges))]
    h = genome.next_id
    act = str(s.hidden_activations[rng.integers(len(s.hidden_activations))])
    edges = _edges_dict(genome)
    del edges[(e.src, e.dst)]
    edges[(e.src, h)] = e.weight
    edges[(h, e.dst)] = 1.0
    child = _rebuild(genome, [*genome.nodes, Node(h, "hidden", act)], edges, h + 1)
    return child, f"add_node({e.src}->{h}->{e.dst}, {act})"


def remove_node(genome: CppnGenome, rng: np.random.Generator, s: OperatorSettings) -> Mutation | None:
    """Deletes a random hidden node, bridging each in->out pair with weight w_in * w_out (added to any
    existing edge, clipped to [-1, 1])."""
    hidden = genome.hidden
    if not hidden:
        return None
    h = hidden[rng.integers(len(hidden))].id
    edges = _edges_dict(genome)
    ins = [(u, w) for (u, v), w in edges.items() if v == h]
    outs = [(v, w) for (u, v), w in edges.items() if u == h]
    edges = {k: w for k, w in edges.items() if h not in k}
    for u, w_in in ins:
        for v, w_out in outs:
            edges[(u, v)] = float(np.clip(edges.get((u, v), 0.0) + w_in * w_out, -1.0, 1.0))
    nodes = [n for n in genome.nodes if n.id != h]
    return _rebuild(genome, nodes, edges, genome.next_id), f"remove_node({h})"


def _reachable(edges: dict[tuple[int, int], float], start: int) -> set[int]:
    out: dict[int, list[int]] = {}
    for u, v in edges:
        out.setdefault(u, []).append(v)
    seen, stack = {start}, [start]
    while stack:
        for w in out.get(stack.pop(), ()):
            if w not in seen:
                seen.add(w)
                stack.append(w)
    return seen


def link_candidates(genome: CppnGenome) -> list[tuple[int, int]]:
    """Returns every (src, dst) a new edge may join: not a self-loop, src not an output, dst not an
    input, no edge either way, and no cycle created (dst must not reach src)."""
    edges = _edges_dict(genome)
    kinds = {n.id: n.kind for n in genome.nodes}
    sources = [*range(N_INPUTS), *(i for i, k in kinds.items() if k != "output")]
    reach = {v: _reachable(edges, v) for v in kinds}
    return [
        (u, v)
        for u in sources
        for v in kinds
        if u != v and (u, v) not in edges and (v, u) not in edges and u not in reach[v]
    ]


def add_link(genome: CppnGenome, rng: np.random.Generator, s: OperatorSettings) -> Mutation | None:
    """Adds an edge between a random valid pair with weight +-add_link_weight (sign 50/50)."""
    pairs = link_candidates(genome)
    if not pairs:
        return None
    u, v = pairs[rng.integers(len(pairs))]
    w = s.add_link_weight if rng.random() < 0.5 else -s.add_link_weight
    edges = _edges_dict(genome)
    edges[(u, v)] = w
    return _rebuild(genome, list(genome.nodes), edges, genome.next_id), f"add_link({u}->{v}, {_fmt(w)})"


def remove_link(genome: CppnGenome, rng: np.random.Generator, s: OperatorSettings) -> Mutation | None:
    """Deletes a random edge."""
    if not genome.edges:
        return None
    e = genome.edges[rng.integers(len(genome.edges))]
    edges = _edges_dict(genome)
    del edges[(e.src, e.dst)]
    return _rebuild(genome, list(genome.nodes), edges, genome.next_id), f"remove_link({e.src}->{e.dst})"


def mutate_function(genome: CppnGenome, rng: np.random.Generator, s: OperatorSettings) -> Mutation | None:
    """Gives a random non-input node (outputs included, as evosoro, unless `s.output_functions` is off) a
    different hidden-set activation."""
    nodes = genome.nodes if s.output_functions else genome.hidden
    if not nodes:
        return None
    n = nodes[rng.integers(len(nodes))]
    choices = [a for a in s.hidden_activations if a != n.activation]
    if not choices:
        return None
    act = str(choices[rng.integers(len(choices))])
    nodes = [Node(m.id, m.kind, act, m.name) if m.id == n.id else m for m in genome.nodes]
    detail = f"mutate_function({n.id}: {n.activation}->{act})"
    return CppnGenome.make(nodes, genome.edges, genome.next_id), detail


def mutate_weight(genome: CppnGenome, rng: np.random.Generator, s: OperatorSettings) -> Mutation | None:
    """Sets a random edge's weight to clip(N(w, sigma), -1, 1), redrawn until it changes."""
    if not genome.edges:
        return None
    e = genome.edges[rng.integers(len(genome.edges))]
    for _ in range(100):
        w = float(np.clip(rng.normal(e.weight, s.weight_sigma), -1.0, 1.0))
        if w != e.weight:
            break
    else:
        return None
    edges = _edges_dict(genome)
    edges[(e.src, e.dst)] = w
    detail = f"mutate_weight({e.src}->{e.dst}, {_fmt(w)})"
    return _rebuild(genome, list(genome.nodes), edges, genome.next_id), detail


OPERATORS: tuple[Callable[..., Mutation | None], ...] = (
    add_node, remove_node, add_link, remove_link, mutate_function, mutate_weight,
)


def prune(genome: CppnGenome) -> CppnGenome:
    """Repeatedly deletes hidden nodes with no incoming or no outgoing edge (and their edges)."""
    while True:
        srcs = {e.src for e in genome.edges}
        dsts = {e.dst for e in genome.edges}
        dead = {n.id for n in genome.hidden if n.id not in srcs or n.id not in dsts}
        if not dead:
            return genome
        nodes = [n for n in genome.nodes if n.id not in dead]
        edges = [e for e in genome.edges if e.src not in dead and e.dst not in dead]
        genome = CppnGenome.make(nodes, edges, genome.next_id)


def mutate_once(genome: CppnGenome, rng: np.random.Generator, s: OperatorSettings) -> Mutation | None:
    """Applies one operator drawn uniformly from the six, then prunes; None if it did not apply."""
    op = OPERATORS[rng.integers(len(OPERATORS))]
    result = op(genome, rng, s)
    if result is None:
        return None
    return prune(result[0]), result[1]


def mutate_direct_once(cfg: RunConfig, genome: DirectGenome, rng: np.random.Generator) -> tuple[DirectGenome, str]:
    """One direct-encoding mutation: each cell redrawn with cfg.direct's rate (one at least)."""
    rate = direct.cell_rate(cfg.direct.mutation_rate, genome.n_cells)
    return direct.mutate_cells(genome, rng, rate, cfg.direct.empty_probability)


def mutate(cfg: RunConfig, genome: Genome, rng: np.random.Generator,
           parent: Phenotype | None = None) -> tuple[Genome, str, Phenotype]:
    """Mutates with neutral-mutation rejection (evolution-reference.md section 5.3).

    Each attempt starts again from the parent and draws a fresh mutation (a CPPN: one operator of the
    six; a direct genome: mutate_direct_once); the first child whose body differs from the parent's
    and is valid is returned. After `cfg.mutation.max_attempts` attempts the parent's genome comes
    back unchanged, with variation "unchanged(...)".

    Args:
        cfg: run config (operator settings, grid and decoder).
        genome: the parent genome, of cfg.encoding.
        rng: the generator every draw comes from.
        parent: the parent's phenotype if already decoded.

    Returns:
        (child genome, variation detail, child phenotype).
    """
    parent = parent or decode(cfg, genome)
    child, variation, pheno = _mutate(cfg, genome, rng, parent.key())
    return child, variation, parent if pheno is None else pheno


def mutate_known(cfg: RunConfig, genome: Genome, rng: np.random.Generator,
                 parent_key: str) -> tuple[Genome, str, Phenotype | None]:
    """`mutate` for a parent whose phenotype key is known (the same draws; the parent is not decoded).

    Returns:
        (child genome, variation detail, child phenotype); the phenotype is None when the parent's
        genome came back unchanged (its phenotype is the parent's, not decoded here).
    """
    return _mutate(cfg, genome, rng, parent_key)


def _mutate(cfg: RunConfig, genome: Genome, rng: np.random.Generator,
            parent_key: str) -> tuple[Genome, str, Phenotype | None]:
    """The attempts of `mutate`; the phenotype is None when the parent comes back unchanged."""
    s = OperatorSettings.from_config(cfg)
    for _ in range(cfg.mutation.max_attempts):
        result: tuple[Genome, str] | None
        if isinstance(genome, DirectGenome):
            result = mutate_direct_once(cfg, genome, rng)
        else:
            result = mutate_once(genome, rng, s)
        if result is None:
            continue
        pheno = decode(cfg, result[0])
        if pheno.valid and pheno.key() != parent_key:
            return result[0], result[1], pheno
    return genome, f"unchanged({cfg.mutation.max_attempts} neutral or invalid attempts)", None


def base_genome(cfg: RunConfig) -> CppnGenome:
    """Returns the starting network: every input joined to every output with weight 0."""
    names = output_names(cfg.decoder)
    outs = [Node(N_INPUTS + k, "output", cfg.cppn.output_activation, name) for k, name in enumerate(names)]
    edges = [Edge(i, o.id, 0.0) for i in range(N_INPUTS) for o in outs]
    return CppnGenome.make(outs, edges, N_INPUTS + len(outs))


def _apply_n(genome: CppnGenome, op: Callable[..., Mutation | None], n: int,
             rng: np.random.Generator, s: OperatorSettings) -> CppnGenome:
    for _ in range(n):
        result = op(genome, rng, s)
        if result is not None:
            genome = result[0]
    return genome


def _big_mutation(cfg: RunConfig, rng: np.random.Generator, s: OperatorSettings) -> CppnGenome:
    m: MutationConfig = cfg.mutation
    genome = base_genome(cfg)
    plan = ((add_node, m.init_add_node), (remove_node, m.init_remove_node), (add_link, m.init_add_link),
            (remove_link, m.init_remove_link), (mutate_function, m.init_mutate_function),
            (mutate_weight, m.init_mutate_weight))
    for op, n in plan:
        genome = _apply_n(genome, op, n, rng, s)
    return prune(genome)


def random_genome(cfg: RunConfig, rng: np.random.Generator) -> tuple[Genome, Phenotype]:
    """Draws a random genome of cfg.encoding, redrawn until its body is valid: a CPPN is evosoro's one
    big mutation of the base network; a direct genome draws every cell (evolution.direct.random_cells).

    Raises:
        RuntimeError: no valid body within `cfg.mutation.max_init_attempts` draws (the validity rules
            or grid cannot be met).
    """
    s = OperatorSettings.from_config(cfg)
    last = None
    for _ in range(cfg.mutation.max_init_attempts):
        genome: Genome
        if cfg.encoding == "direct":
            genome = direct.random_cells(cfg.grid.shape, rng, cfg.direct.empty_probability)
        else:
            genome = _big_mutation(cfg, rng, s)
        pheno = decode(cfg, genome)
        if pheno.valid:
            return genome, pheno
        last = pheno.reason
    raise RuntimeError(f"no valid random body in {cfg.mutation.max_init_attempts} draws (last: {last})")
