"""Provides CPPN compilation to topological layers and vectorised evaluation over the design grid."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from evolution.genome import N_INPUTS, CppnGenome


def _sigmoid(x: np.ndarray) -> np.ndarray:
    # evosoro's sigmoid, 2 / (1 + e^-x) - 1, in (-1, 1)
    return 2.0 / (1.0 + np.exp(-x)) - 1.0


def _gaussian(x: np.ndarray) -> np.ndarray:
    # rescaled to (-1, 1] like the sigmoid, so the decoders' "> 0" thresholds stay meaningful
    return 2.0 * np.exp(-np.square(x)) - 1.0


ACTIVATIONS = {
    "sin": np.sin,
    "abs": np.abs,
    "neg_abs": lambda x: -np.abs(x),
    "square": np.square,
    "neg_square": lambda x: -np.square(x),
    "sqrt_abs": lambda x: np.sqrt(np.abs(x)),
    "neg_sqrt_abs": lambda x: -np.sqrt(np.abs(x)),
    "sigmoid": _sigmoid,
    "gaussian": _gaussian,
}


def _normalise(v: np.ndarray) -> np.ndarray:
    """Min-max scales to [-1, 1]; a constant array (a dimension of size 1) becomes 0, evosoro's NaN -> 0."""
    lo, hi = float(v.min()), float(v.max())
    if hi == lo:
        return np.zeros_like(v, dtype=float)
    return 2.0 * (v - lo) / (hi - lo) - 1.0


@lru_cache(maxsize=16)
def _grid_inputs_cached(shape: tuple[int, int, int]) -> np.ndarray:
    idx = np.indices(shape, dtype=float).reshape(3, -1)
    x, y, z = (_normalise(a) for a in idx)
    d = _normalise(np.sqrt(x * x + y * y + z * z))
    out = np.stack([x, y, z, d, np.ones_like(x)])
    out.setflags(write=False)
    return out


def grid_inputs(shape: tuple[int, int, int]) -> np.ndarray:
    """Returns the CPPN inputs at every cell of a grid.

    Args:
        shape: (X, Y, Z) cells.

    Returns:
        (5, X*Y*Z) read-only array of x, y, z, d, b in C order of the cells (index i*Y*Z + j*Z + k).
        x, y, z are normalised independently to [-1, 1]; d is the normalised distance from the centre,
        normalised again to [-1, 1]; b = 1 (evolution-reference.md section 5.1).
    """
    return _grid_inputs_cached(tuple(int(s) for s in shape))


@dataclass(frozen=True)
class CompiledCppn:
    """A genome turned into layers: each layer's nodes depend only on earlier layers or inputs.

    `layers[i]` is (rows, weights, activations): `rows` are the state rows the layer writes, `weights`
    a (len(rows), n_rows) matrix over all state rows, `activations` one name per row.
    """

    n_rows: int
    layers: tuple[tuple[np.ndarray, np.ndarray, tuple[str, ...]], ...]
    output_rows: tuple[int, ...]
    output_names: tuple[str, ...]

    def evaluate(self, inputs: np.ndarray) -> np.ndarray:
        """Evaluates the network at many points at once.

        Args:
            inputs: (5, n_cells) x, y, z, d, b.

        Returns:
            (n_outputs, n_cells) output values, in the genome's output order.
        """
        state = np.zeros((self.n_rows, inputs.shape[1]))
        state[:N_INPUTS] = inputs
        with np.errstate(all="ignore"):
            for rows, weights, acts in self.layers:
                pre = weights @ state
                for r, act, p in zip(rows, acts, pre, strict=True):
                    state[r] = ACTIVATIONS[act](p)
        return state[list(self.output_rows)]


def _topological_layers(genome: CppnGenome) -> list[list[int]]:
    """Groups non-input node ids by longest path from the inputs (Kahn's algorithm, layer by layer)."""
    ids = [n.id for n in genome.nodes]
    indeg = dict.fromkeys(ids, 0)
    children: dict[int, list[int]] = {}
    for e in genome.edges:
        children.setdefault(e.src, []).append(e.dst)
        if e.src >= N_INPUTS:
            indeg[e.dst] += 1
    layers = []
    ready = sorted(i for i in ids if indeg[i] == 0)
    while ready:
        layers.append(ready)
        nxt = []
        for v in ready:
            for w in children.get(v, ()):
                indeg[w] -= 1
                if indeg[w] == 0:
                    nxt.append(w)
        ready = sorted(nxt)
    if sum(len(layer) for layer in layers) != len(ids):
        raise ValueError("CPPN graph has a cycle")
    return layers


def compile_cppn(genome: CppnGenome) -> CompiledCppn:
    """Compiles a genome once into layered weight matrices for vectorised evaluation.

    Raises:
        ValueError: the graph has a cycle.
    """
    row = {i: i for i in range(N_INPUTS)}
    for k, n in enumerate(genome.nodes):
        row[n.id] = N_INPUTS + k
    n_rows = N_INPUTS + len(genome.nodes)
    incoming: dict[int, list[tuple[int, float]]] = {}
    for e in genome.edges:
        incoming.setdefault(e.dst, []).append((row[e.src], e.weight))
    layers = []
    for layer in _topological_layers(genome):
        weights = np.zeros((len(layer), n_rows))
        for k, node_id in enumerate(layer):
            for src_row, w in incoming.get(node_id, ()):
                weights[k, src_row] += w
        acts = tuple(genome.node(i).activation for i in layer)
        layers.append((np.array([row[i] for i in layer]), weights, acts))
    outputs = genome.outputs
    out_rows = tuple(row[n.id] for n in outputs)
    return CompiledCppn(n_rows, tuple(layers), out_rows, tuple(n.name for n in outputs))


# The name the style guide uses.
compile = compile_cppn  # noqa: A001
