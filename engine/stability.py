"""Provides the measurement behind engine.timestep's LATTICE_GAIN and LATTICE_ZETA (`python -m engine.stability`).

The onset of energy growth of a free block with random initial velocities, bisected in multiples of
the reference step, against the onset the fitted rule predicts. A script over Simulation, kept out
of engine.timestep, which the builder imports (timestep -> simulation -> builder -> timestep).
"""

from __future__ import annotations

import numpy as np

from engine.materials import Material
from engine.scene import Scene
from engine.simulation import SimStatus, Simulation
from engine.timestep import SAFETY, predicted_onset


def measure_onset(zeta: float, shape=(5, 5, 5), steps: int = 3000, lo: float = 0.2, hi: float = 8.0) -> float:
    """Bisects the smallest multiple of the reference step at which a free block gains energy."""
    scene = Scene(np.ones(shape, int), [Material(zeta_internal=zeta)], voxel_size=1e-3, dt_rule="reference")
    dt_ref = Simulation(scene).model.dt_reference

    def grows(frac: float) -> bool:
        sim = Simulation(scene, dt=dt_ref * frac)
        sim.set_motion(velocity=np.random.default_rng(0).normal(0, 1e-3, (sim.model.n_voxels, 3)))
        ke0 = sim.kinetic_energy()
        sim.step(steps)
        return sim.status != SimStatus.OK or not sim.kinetic_energy() <= ke0

    for _ in range(8):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if grows(mid) else (mid, hi)
    return hi


if __name__ == "__main__":
    for z in (0.0, 0.1, 0.3, 0.5, 1.0):
        print(f"bond zeta {z:4.2f}: onset {measure_onset(z):5.3f} x reference step, "  # noqa: T201
              f"model {predicted_onset(z):5.3f}, safe rule {SAFETY * predicted_onset(z):5.3f}")
