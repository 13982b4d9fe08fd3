"""Provides CppnGenome, the CPPN genome as frozen data, and its lossless JSON form."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

INPUT_NAMES = ("x", "y", "z", "d", "b")
N_INPUTS = len(INPUT_NAMES)
GENOME_FORMAT = 1


@dataclass(frozen=True, slots=True)
class Node:
    """A non-input CPPN node. Inputs are implicit: ids 0..4 are x, y, z, d, b."""

    id: int
    kind: str  # "hidden" or "output"
    activation: str
    name: str = ""  # outputs carry the name the decoder reads, e.g. "shape"


@dataclass(frozen=True, slots=True)
class Edge:
    """A weighted connection src -> dst."""

    src: int
    dst: int
    weight: float


@dataclass(frozen=True, slots=True)
class CppnGenome:
    """A CPPN: a DAG from the five inputs to named outputs, through hidden nodes.

    Nodes are kept in id order and edges in (src, dst) order, so two genomes that describe the same
    network compare equal and serialise identically. `next_id` is the id the next new hidden node gets.
    """

    nodes: tuple[Node, ...]
    edges: tuple[Edge, ...]
    next_id: int

    @staticmethod
    def make(nodes: list[Node] | tuple[Node, ...], edges: list[Edge] | tuple[Edge, ...],
             next_id: int) -> CppnGenome:
        """Builds a genome in canonical order."""
        return CppnGenome(
            nodes=tuple(sorted(nodes, key=lambda n: n.id)),
            edges=tuple(sorted(edges, key=lambda e: (e.src, e.dst))),
            next_id=next_id,
        )

    @property
    def outputs(self) -> tuple[Node, ...]:
        """Output nodes in id order (the decoder's output order)."""
        return tuple(n for n in self.nodes if n.kind == "output")

    @property
    def hidden(self) -> tuple[Node, ...]:
        """Hidden nodes in id order."""
        return tuple(n for n in self.nodes if n.kind == "hidden")

    @property
    def output_names(self) -> tuple[str, ...]:
        """Names of the outputs, in order."""
        return tuple(n.name for n in self.outputs)

    def node(self, node_id: int) -> Node:
        """Returns the non-input node with this id; raises KeyError if there is none."""
        for n in self.nodes:
            if n.id == node_id:
                return n
        raise KeyError(node_id)

    def to_dict(self) -> dict[str, Any]:
        """Returns the JSON-ready form; floats survive a JSON round trip exactly (repr is shortest-exact)."""
        return {
            "format": GENOME_FORMAT,
            "inputs": list(INPUT_NAMES),
            "nodes": [{"id": n.id, "kind": n.kind, "activation": n.activation, "name": n.name}
                      for n in self.nodes],
            "edges": [[e.src, e.dst, e.weight] for e in self.edges],
            "next_id": self.next_id,
        }

    @staticmethod
    def from_dict(data: dict[str, Any]) -> CppnGenome:
        """Rebuilds a genome from `to_dict` output.

        Raises:
            ValueError: the data is not a genome of a known format.
        """
        if data.get("format") != GENOME_FORMAT or tuple(data.get("inputs", ())) != INPUT_NAMES:
            raise ValueError(f"not a CPPN genome of format {GENOME_FORMAT}")
        nodes = [Node(int(n["id"]), str(n["kind"]), str(n["activation"]), str(n.get("name", "")))
                 for n in data["nodes"]]
        edges = [Edge(int(s), int(d), float(w)) for s, d, w in data["edges"]]
        return CppnGenome.make(nodes, edges, int(data["next_id"]))

    def to_json(self) -> str:
        """Returns compact JSON text of `to_dict()`."""
        return json.dumps(self.to_dict(), separators=(",", ":"))

    @staticmethod
    def from_json(text: str) -> CppnGenome:
        """Rebuilds a genome from `to_json` text."""
        return CppnGenome.from_dict(json.loads(text))


def as_genome(genome: CppnGenome | dict[str, Any]) -> CppnGenome:
    """Accepts a genome or its dict form and returns the genome."""
    return genome if isinstance(genome, CppnGenome) else CppnGenome.from_dict(genome)


def validate_genome(genome: CppnGenome) -> list[str]:
    """Checks structure: known node ids, no self-loops or duplicates, inputs never targets, outputs
    never sources, weights finite in [-1, 1], and no cycle. Returns the problems found (empty if valid)."""
    ids = {n.id for n in genome.nodes}
    problems = []
    if ids & set(range(N_INPUTS)):
        problems.append("a non-input node uses an input id")
    kinds = {n.id: n.kind for n in genome.nodes}
    seen = set()
    for e in genome.edges:
        if e.src not in ids and e.src >= N_INPUTS or e.dst not in ids:
            problems.append(f"edge {e.src}->{e.dst} names an unknown node")
        elif e.src == e.dst or kinds.get(e.src) == "output":
            problems.append(f"edge {e.src}->{e.dst} is a self-loop or leaves an output")
        if (e.src, e.dst) in seen or (e.dst, e.src) in seen:
            problems.append(f"edge {e.src}->{e.dst} is duplicated")
        seen.add((e.src, e.dst))
        if not -1.0 <= e.weight <= 1.0:
            problems.append(f"edge {e.src}->{e.dst} weight {e.weight} outside [-1, 1]")
    if any(n.id >= genome.next_id for n in genome.nodes):
        problems.append("next_id is not above every node id")
    if not problems and has_cycle(genome):
        problems.append("the graph has a cycle")
    return problems


def has_cycle(genome: CppnGenome) -> bool:
    """Returns True if the edges contain a directed cycle (Kahn's algorithm leaves nodes unsorted)."""
    indeg: dict[int, int] = {}
    out: dict[int, list[int]] = {}
    for e in genome.edges:
        indeg[e.dst] = indeg.get(e.dst, 0) + 1
        indeg.setdefault(e.src, 0)
        out.setdefault(e.src, []).append(e.dst)
    ready = [v for v, d in indeg.items() if d == 0]
    removed = 0
    while ready:
        v = ready.pop()
        removed += 1
        for w in out.get(v, ()):
            indeg[w] -= 1
            if indeg[w] == 0:
                ready.append(w)
    return removed != len(indeg)
