"""Provides decoding of a genome (CPPN or direct) into a material grid, the validity rules and phenotype keys."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from evolution.config import DecoderConfig, RunConfig, reference_steps
from evolution.cppn import compile_cppn, grid_inputs
from evolution.direct import DirectGenome, is_direct
from evolution.genome import CppnGenome, as_genome

Genome = CppnGenome | DirectGenome

# Grid values (evosoro's numbering): 0 empty, 1 soft, 2 stiff, 3 muscle+ (CTE > 0), 4 muscle- (counter-phase).
EMPTY, SOFT, STIFF, MUSCLE_POS, MUSCLE_NEG = 0, 1, 2, 3, 4

EVOSORO_OUTPUTS = ("shape", "muscle_or_tissue", "muscle_type", "tissue_type")
ARGMAX_OUTPUTS = ("presence", "soft", "stiff", "muscle_pos", "muscle_neg")


def output_names(decoder: DecoderConfig) -> tuple[str, ...]:
    """Returns the CPPN output names the configured decoder reads, in order."""
    names = EVOSORO_OUTPUTS if decoder.kind == "evosoro" else ARGMAX_OUTPUTS
    return (*names, "phase") if decoder.phase_offset else names


@dataclass(frozen=True)
class Phenotype:
    """A decoded body.

    Attributes:
        grid: (X, Y, Z) int8 material indices, 0 empty.
        phase: (X, Y, Z) float phase offsets (fraction of a period, 0 off the muscles), or None.
        valid: whether the body may be simulated.
        reason: why it is invalid, or None.
    """

    grid: np.ndarray
    phase: np.ndarray | None
    valid: bool
    reason: str | None

    @property
    def n_voxels(self) -> int:
        """Number of filled voxels."""
        return int(np.count_nonzero(self.grid))

    @property
    def n_muscle(self) -> int:
        """Number of muscle voxels (materials 3 and 4)."""
        return int(np.count_nonzero(self.grid >= MUSCLE_POS))

    def key(self) -> str:
        """Returns a hash of grid and phase: equal keys mean the simulator sees the same robot."""
        h = hashlib.sha256()
        h.update(repr(self.grid.shape).encode())
        h.update(np.ascontiguousarray(self.grid, dtype=np.int8).tobytes())
        if self.phase is not None:
            h.update(np.ascontiguousarray(self.phase, dtype=np.float64).tobytes())
        return h.hexdigest()[:32]


def decision_tree(out: dict[str, np.ndarray]) -> np.ndarray:
    """Evosoro's material tree on output arrays (each thresholded at > 0); returns material indices."""
    muscle = np.where(out["muscle_type"] > 0, MUSCLE_POS, MUSCLE_NEG)
    tissue = np.where(out["tissue_type"] > 0, SOFT, STIFF)
    body = np.where(out["muscle_or_tissue"] > 0, muscle, tissue)
    return np.where(out["shape"] > 0, body, EMPTY)


def argmax_materials(out: dict[str, np.ndarray]) -> np.ndarray:
    """Cheney et al. 2013: presence > 0 places a voxel, the largest material output picks its material."""
    scores = np.stack([out["soft"], out["stiff"], out["muscle_pos"], out["muscle_neg"]])
    material = np.argmax(scores, axis=0) + SOFT  # first maximum wins ties
    return np.where(out["presence"] > 0, material, EMPTY)


def largest_component(filled: np.ndarray) -> np.ndarray:
    """Returns the mask of the largest 6-connected component of `filled` (ties: first in C order).

    A flood fill from each unvisited filled cell in C order over the grid's face-neighbour table;
    a later component replaces the kept one only when strictly larger.
    """
    flat = filled.ravel().tolist()
    neighbours = _face_neighbours(tuple(int(s) for s in filled.shape))
    seen = [False] * len(flat)
    best: list[int] = []
    for start, full in enumerate(flat):
        if not full or seen[start]:
            continue
        seen[start] = True
        component = [start]
        for cell in component:  # the list grows while it is walked: a breadth-first fill
            for other in neighbours[cell]:
                if flat[other] and not seen[other]:
                    seen[other] = True
                    component.append(other)
        if len(component) > len(best):
            best = component
    mask = np.zeros(len(flat), dtype=bool)
    mask[best] = True
    return mask.reshape(filled.shape)


@lru_cache(maxsize=16)
def _face_neighbours(shape: tuple[int, int, int]) -> tuple[tuple[int, ...], ...]:
    """Each cell's face neighbours inside the grid, as flat C-order indices."""
    nx, ny, nz = shape
    table = []
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                cells = []
                for di, dj, dk in ((-1, 0, 0), (1, 0, 0), (0, -1, 0), (0, 1, 0), (0, 0, -1), (0, 0, 1)):
                    a, b, c = i + di, j + dj, k + dk
                    if 0 <= a < nx and 0 <= b < ny and 0 <= c < nz:
                        cells.append((a * ny + b) * nz + c)
                table.append(tuple(cells))
    return tuple(table)


def check_validity(grid: np.ndarray, decoder: DecoderConfig) -> str | None:
    """Returns why a body is invalid (empty, too little fill or muscle), or None if it is valid."""
    n = grid.size
    filled = np.count_nonzero(grid) / n
    muscle = np.count_nonzero(grid >= MUSCLE_POS) / n
    if filled == 0:
        return "empty body"
    if filled < decoder.min_fill:
        return f"fill {filled:.3f} < min_fill {decoder.min_fill}"
    if muscle < decoder.min_muscle:
        return f"muscle {muscle:.3f} < min_muscle {decoder.min_muscle}"
    return None


def genome_encoding(genome: Genome | dict[str, Any]) -> str:
    """The encoding a genome (object or dict form) is written in: "direct" or "cppn"."""
    return "direct" if is_direct(genome) else "cppn"


def load_genome(genome: Genome | dict[str, Any]) -> Genome:
    """Accepts a genome of either encoding, or its dict form, and returns the genome.

    Raises:
        ValueError: the dict is not a genome of its format (the message says what is wrong).
    """
    if isinstance(genome, CppnGenome | DirectGenome):
        return genome
    return DirectGenome.from_dict(genome) if is_direct(genome) else as_genome(genome)


def decode(cfg: RunConfig, genome: Genome | dict[str, Any]) -> Phenotype:
    """Decodes a genome to a body and checks it.

    A CPPN is evaluated on the lattice and its outputs become materials (cfg.decoder.kind); a direct
    genome is the grid itself. Either way the largest component is kept (cfg.decoder) and the same
    validity rules and phenotype key apply.

    Args:
        cfg: the run config (grid size, encoding and decoder).
        genome: a CppnGenome or DirectGenome, or its dict form, of the run's encoding.

    Returns:
        The Phenotype; invalid ones carry the reason and are never simulated.

    Raises:
        ValueError: the genome is malformed, of the other encoding than cfg.encoding, or does not fit
            the config (a CPPN's outputs, a direct genome's shape).
    """
    encoding = genome_encoding(genome)
    if encoding != cfg.encoding:
        raise ValueError(f"a {encoding} genome, but the run's encoding is {cfg.encoding}")
    genome = load_genome(genome)
    shape = cfg.grid.shape
    phase_out = None  # the CPPN's phase output, when the decoder reads one
    if isinstance(genome, DirectGenome):
        if genome.shape != shape:
            raise ValueError(f"direct genome of shape {list(genome.shape)}, but the grid is {list(shape)}")
        grid = genome.grid.copy()
    else:
        decoded = _cppn_grid(cfg, genome)
        if decoded is None:
            return Phenotype(np.zeros(shape, np.int8), None, False, "CPPN output is not finite")
        grid, phase_out = decoded
    if cfg.decoder.keep_largest_component:
        grid = np.where(largest_component(grid > 0), grid, EMPTY).astype(np.int8)
    phase = None
    if phase_out is not None:
        # a sigmoid output in (-1, 1) maps to (-0.5, 0.5) of a period; other output activations can
        # exceed that range, and the phase is periodic, so wrap into [-0.5, 0.5). Muscles only.
        wrapped = np.mod(0.5 * phase_out + 0.5, 1.0) - 0.5
        phase = np.where(grid >= MUSCLE_POS, wrapped, 0.0)
    reason = check_validity(grid, cfg.decoder)
    return Phenotype(grid, phase, reason is None, reason)


def _cppn_grid(cfg: RunConfig, genome: CppnGenome) -> tuple[np.ndarray, np.ndarray | None] | None:
    """The CPPN's material grid and its raw phase output (None when the decoder reads no phase); None
    when an output is not finite."""
    shape = cfg.grid.shape
    names = output_names(cfg.decoder)
    if genome.output_names != names:
        raise ValueError(f"genome outputs {genome.output_names} do not match the decoder's {names}")
    values = compile_cppn(genome).evaluate(grid_inputs(shape))
    if not np.isfinite(values).all():
        return None
    out = {name: v.reshape(shape) for name, v in zip(names, values, strict=True)}
    tree = decision_tree if cfg.decoder.kind == "evosoro" else argmax_materials
    return tree(out).astype(np.int8), out.get("phase")


def decode_genome(cfg: RunConfig, genome: Genome | dict[str, Any]) -> np.ndarray:
    """Returns the decoded (X, Y, Z) int8 material grid (largest component only), valid or not."""
    return decode(cfg, genome).grid


def evaluation_cost(cfg: RunConfig, pheno: Phenotype) -> float:
    """The simulation work of evaluating a body, in voxel-steps: its voxels times the task's time
    steps at the reference step of the stiffest, lightest material it holds (the rule of
    evolution.config.estimated_steps, over the body's own materials). Stiff voxels make the step
    ten times shorter in evosoro's palette, so costs within a run differ a hundredfold.

    An estimate to order a queue by (the hardest first), not a measurement: the safe step rule,
    collisions and divergence change the real work. An empty body costs 0.
    """
    values = [int(v) for v in np.unique(pheno.grid) if v != EMPTY]
    if not values:
        return 0.0
    mats = cfg.palette.materials()
    e_max = max(mats[v - 1].youngs_modulus for v in values)
    rho_min = min(mats[v - 1].density for v in values)
    steps = reference_steps(cfg.task.sim_time, cfg.task.voxel_size, cfg.sim.dt_frac, e_max, rho_min)
    return float(pheno.n_voxels * steps)


def phenotype_key(cfg: RunConfig, genome: Genome | dict[str, Any]) -> str:
    """Returns a hash of the decoded grid and phase; equal keys may share one evaluation when the
    task is deterministic (every task here is)."""
    return decode(cfg, genome).key()
