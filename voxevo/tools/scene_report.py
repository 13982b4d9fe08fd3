"""`voxevo report scenes`: runs the demo scenes of scenes/ and rewrites the figures of scenes/README.md.

Every figure of the README's table (time step, steps, wall time, the outcome of each demo) is measured
here, then written between the BEGIN and END markers of the README, so the page says what the
shipped scenes do. Wall times depend on the machine: the page names the cores it ran on.
"""

from __future__ import annotations

import os
import platform
import re
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

SCENES = Path(__file__).resolve().parents[2] / "scenes"
BEGIN = "<!-- BEGIN voxevo report scenes: generated, edit voxevo/tools/scene_report.py instead -->"
END = "<!-- END voxevo report scenes -->"
COMMAND = "voxevo report scenes"


def _mean(sim, material: int, axis: int) -> float:
    return float(sim.positions[sim.voxel_material == material, axis].mean())


def _run_to(sim, t: float) -> None:
    """Steps `sim` on to simulated time t (s); raises when it diverges."""
    left = t - sim.time
    if left > 0:
        res = sim.run(time=left)
        if not res.ok:
            raise RuntimeError(f"{sim.scene.name}: {res.reason}")


def _fmt(x: float, digits: int = 1) -> str:
    return f"{x:.{digits}f}"


def resonant_kick(sim, s: float, scale: float) -> str:
    """The beam's tip swing, then how far the ball and the pin have moved along y, and the pin's height."""
    beam = sim.voxel_material <= 2
    tip = beam & (sim.voxel_index[:, 0] == sim.voxel_index[beam, 0].max())
    tip_y0 = float(sim.positions[tip, 1].mean())
    ball0, pin0 = _mean(sim, 3, 1), _mean(sim, 4, 1)
    swing = 0.0
    for k in range(1, 21):  # the first 0.1 s (about two and a half cycles) in 5 ms samples
        _run_to(sim, 0.005 * k * scale)
        swing = max(swing, abs(float(sim.positions[tip, 1].mean()) - tip_y0))
    out = [f"tip swings up to {_fmt(swing / s)} voxels in the first {0.1 * scale:.2g} s"]
    for t in (0.3, 1.0):
        _run_to(sim, t * scale)
        z = sim.positions[sim.voxel_material == 4, 2]
        out.append(f"at {t * scale:.2g} s the ball has moved {_fmt((_mean(sim, 3, 1) - ball0) / s)} voxels "
                   f"toward the pin and the pin {_fmt((_mean(sim, 4, 1) - pin0) / s)} "
                   f"({_fmt((z.max() - z.min()) / s + 1)} voxels tall, of 6)")
    return "; ".join(out)


def sheet_over_sphere(sim, s: float, scale: float) -> str:
    """Where the sheet's centre and its edges are once it has fallen onto the sphere."""
    t = 0.25 * scale
    _run_to(sim, t)
    sheet = sim.voxel_material == 1
    z, idx = sim.positions[sheet, 2], sim.voxel_index[sheet]
    n = idx[:, 0].max()
    mid = n // 2
    centre = float(z[(idx[:, 0] == mid) & (idx[:, 1] == mid)][0])
    edge = z[(idx[:, 0] == 0) | (idx[:, 0] == n) | (idx[:, 1] == 0) | (idx[:, 1] == n)]
    return (f"at {t:.2g} s the centre lies at z = {_fmt(centre / s)} voxels (the sphere's top is 10) and the "
            f"highest edge voxel at z = {_fmt(float(edge.max()) / s)}, "
            f"{_fmt((centre - float(edge.max())) / s)} "
            "voxels lower")


def quadruped(sim, s: float, scale: float) -> str:
    """How far the centre of mass has travelled along +x every half second, and its drift in y."""
    com0 = sim.com()
    steps = []
    for t in (0.5, 1.0, 1.5, 2.0):
        _run_to(sim, t * scale)
        steps.append(_fmt((sim.com()[0] - com0[0]) / s))
    times = ", ".join(f"{t * scale:.2g}" for t in (0.5, 1.0, 1.5, 2.0))
    return (f"COM travels +x: {', '.join(steps)} voxels at {times} s; "
            f"{_fmt(abs(sim.com()[1] - com0[1]) / s)} voxels of drift in y")


OUTCOMES: dict[str, Callable] = {"resonant_kick": resonant_kick, "sheet_over_sphere": sheet_over_sphere,
                                 "quadruped": quadruped}
WHAT = {
    "resonant_kick": "a 12x2x1 bimorph beam (10 MPa, CTE +-0.002, +-10 degC), clamped at x = 0, driven at "
                     "its first bending mode, kicks a 1 MPa ball (5 voxels across) into a 100 kPa pin (2x2x6)",
    "sheet_over_sphere": "a 30x30x1 sheet (100 kPa) released one empty layer above a fixed 11-voxel sphere; "
                         "self-collision on, no floor",
    "quadruped": "a 6x4x1 torso on four 1x1x2 legs; diagonal pairs have CTE +0.02 and -0.02 (counter-phase), "
                 "the front legs lead by a quarter period; period 0.2 s, +-10 degC; mu 0.5/0.3",
}


def _make_demos():
    """scenes/make_demos.py as a module (the demos' builders and the beam's theory)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_demos", SCENES / "make_demos.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def pluck_period(duration: float = 0.3) -> tuple[float, float]:
    """(theory, measured) first-mode period (s) of the resonant kick's beam alone.

    The beam (E = 10 MPa, 12 voxels, clamped at x = 0) is turned so that its 2-voxel width, the
    direction the kick bends it in, is vertical, and released under gravity: it rings about its sag.
    The period is twice the mean spacing of the tip's crossings of its mean height.
    """
    from engine import DOF_ALL, STANDARD_GRAVITY, BoundaryCondition, Material, Scene, Simulation

    md = _make_demos()
    grid = np.ones((md.BEAM_LEN, 1, md.BEAM_WIDTH), dtype=int)
    clamp = BoundaryCondition(where=[(0, 0, k) for k in range(md.BEAM_WIDTH)], fixed=DOF_ALL)
    scene = Scene(grid, [Material("beam", youngs_modulus=md.BEAM_E, **md.FRICTION)], voxel_size=md.S,
                  gravity=STANDARD_GRAVITY, boundary_conditions=[clamp], stop_time=duration, name="pluck")
    sim = Simulation(scene)
    tip = sim.voxel_index[:, 0] == md.BEAM_LEN - 1
    t, z = [], []
    while sim.time < duration:
        _run_to(sim, sim.time + 2e-4)
        t.append(sim.time)
        z.append(float(sim.positions[tip, 2].mean()))
    t, z = np.array(t), np.array(z)
    z -= z[len(z) // 2:].mean()
    k = np.nonzero(np.diff(np.sign(z)) != 0)[0]
    crossings = t[k] - z[k] * (t[k + 1] - t[k]) / (z[k + 1] - z[k])
    return md.beam_period(), 2.0 * float(np.mean(np.diff(crossings)))


def beam_paragraph(theory: float, measured: float) -> str:
    """The README's paragraph on the beam's period."""
    return ("Beam period: Euler-Bernoulli `f1 = (1.8751^2 / 2 pi) sqrt(E w^2 / (12 rho L^4))` with E = 10 MPa, "
            "rho = 1000 kg/m^3, w = 2 cm (the bending direction) and L = 11.5 cm (the clamped voxel's centre "
            f"to the tip's end) gives {1 / theory:.2f} Hz, period {theory:.4f} s (`make_demos.beam_period()`), "
            "the kick's drive. The beam alone, turned so that it bends through its 2 cm and released under "
            f"gravity, rings in voxevo with a period of {measured:.4f} s, "
            f"{100 * (measured / theory - 1):.1f}% longer.")


def measure(name: str, scale: float = 1.0) -> dict:
    """Runs one demo to its stop time (times `scale`) and returns its figures.

    Returns:
        {"name", "voxels", "dt", "steps", "wall", "outcome"}.
    """
    from engine import Simulation, load_scene

    scene = load_scene(SCENES / f"{name}.yaml")
    sim = Simulation(scene)
    start = time.perf_counter()
    outcome = OUTCOMES[name](sim, scene.voxel_size, scale)
    _run_to(sim, scene.stop_time * scale)
    return {"name": name, "voxels": int(scene.n_voxels), "dt": float(sim.dt), "steps": int(sim.steps),
            "wall": time.perf_counter() - start, "outcome": outcome}


def _cpu() -> str:
    """The processor's model name where the system says it (Linux), else its architecture."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return " ".join(line.split(":", 1)[1].split())
    except OSError:
        pass
    return platform.processor() or platform.machine()


def table(rows: list[dict], beam: tuple[float, float]) -> str:
    """The README's generated block: the table, where it was measured, and the beam's period."""
    cores = os.cpu_count() or 1
    lines = [BEGIN,
             f"Measured by `{COMMAND}` on {_cpu()} ({cores} cores, "
             "shared with other work, so wall times are rough); every figure below comes from that run.",
             "",
             "| scene | what it shows | voxels | dt | steps | wall | outcome measured |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| `{r['name']}` | {WHAT[r['name']]} | {r['voxels']:,} | {r['dt']:.3g} s | "
                     f"{r['steps']:,} | {r['wall']:.1f} s | {r['outcome']} |")
    lines += ["", beam_paragraph(*beam), END]
    return "\n".join(lines)


def rewrite(readme: Path, block: str) -> None:
    """Replaces the generated block of `readme` (BEGIN..END) with `block`."""
    text = readme.read_text(encoding="utf-8")
    pattern = re.compile(re.escape(BEGIN) + r".*?" + re.escape(END), re.S)
    if not pattern.search(text):
        raise ValueError(f"{readme}: no generated block ({BEGIN!r} ... {END!r}) to replace")
    readme.write_text(pattern.sub(lambda _m: block, text), encoding="utf-8")


def run(out: Path | None = None, quick: bool = False, log: Callable[[str], None] = print) -> Path:
    """Measures every demo and rewrites the README's block (scenes/README.md, or `out`).

    Args:
        out: the README to rewrite (a copy of scenes/README.md, say); default scenes/README.md.
        quick: run each demo for a hundredth of its time (a smoke test; figures not for the page).
        log: where each scene's line goes as it finishes.
    """
    readme = out or SCENES / "README.md"
    rows = []
    for name in OUTCOMES:
        row = measure(name, 0.01 if quick else 1.0)
        log(f"{name}: {row['steps']:,} steps in {row['wall']:.1f} s: {row['outcome']}")
        rows.append(row)
    beam = pluck_period(0.3 * (0.2 if quick else 1.0))
    log(f"beam period: theory {beam[0]:.4f} s, measured {beam[1]:.4f} s")
    rewrite(readme, table(rows, beam))
    return readme
