"""Replays a stored individual: re-scores it as evaluation did, and renders its trajectory to video."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

FITNESS_RTOL = 1e-9  # how closely a replayed fitness must match the stored one


@dataclass(frozen=True)
class VideoSpec:
    """What a replay video looks like.

    Attributes:
        width: Frame width in pixels (even for MP4).
        height: Frame height in pixels (even for MP4).
        fps: Frames per second.
        duration: Simulated seconds; None for the task's simulated time.
        azimuth: Camera degrees around +z from +x.
        elevation: Camera degrees above the horizontal.
        distance: Camera distance (m); None fits the robot in view.
    """

    width: int = 640
    height: int = 480
    fps: float = 30.0
    duration: float | None = None
    azimuth: float = -60.0
    elevation: float = 25.0
    distance: float | None = None

    def camera(self) -> Any:
        """The engine camera for these settings."""
        from engine.render import Camera

        return Camera(azimuth=self.azimuth, elevation=self.elevation, distance=self.distance)


@dataclass(frozen=True)
class Rescore:
    """An individual evaluated again, through the batch path (as workers do) and a lone Simulation.

    Attributes:
        status: The batch evaluation's status.
        fitness: The batch evaluation's fitness (None unless ok).
        lone_fitness: The same genome scored through a lone `engine.Simulation` per scene.
        identical: Whether both paths agree bit for bit (status, fitness and every final state).
        reason: Why the evaluation is not ok, or None.
    """

    status: str
    fitness: float | None
    lone_fitness: float | None
    identical: bool
    reason: str | None = None
    details: list[str] = field(default_factory=list)


def lone_simulator(keep: list) -> Any:
    """A `simulate_batch` stand-in that runs each scene in its own `engine.Simulation`.

    Args:
        keep: receives every SimResult, in order, so callers can compare final states.
    """
    from engine.simulation import Simulation

    def simulate_each(
        scenes: Sequence[Any],
        time: float | None = None,
        steps: int | None = None,
        record_every: float | None = None,
    ) -> list[Any]:
        results = [Simulation(s).run(time=time, steps=steps, record_every=record_every) for s in scenes]
        keep.extend(results)
        return results

    return simulate_each


def _recording(simulate_batch: Any, keep: list) -> Any:
    """Wraps a batch simulator so that its results are also appended to `keep`."""

    def run(*args: Any, **kwargs: Any) -> list[Any]:
        results = simulate_batch(*args, **kwargs)
        keep.extend(results)
        return results

    return run


def rescore(cfg: Any, genome: dict[str, Any]) -> Rescore:
    """Scores a genome again with evaluation's own code (`evolution.evaluate.evaluate_batch`).

    It runs twice: through the engine's batch path, exactly as a worker did, and through a lone
    Simulation per scene; the two must agree bit for bit.

    Args:
        cfg: the run's config (RunConfig).
        genome: the stored genome.
    """
    from engine.batch import simulate_batch
    from evolution.evaluate import evaluate_batch

    batch_runs: list = []
    lone_runs: list = []
    batch = evaluate_batch(cfg, [genome], simulate_batch=_recording(simulate_batch, batch_runs))[0]
    lone = evaluate_batch(cfg, [genome], simulate_batch=lone_simulator(lone_runs))[0]
    details = _differences(batch, lone, batch_runs, lone_runs)
    return Rescore(batch.status, batch.fitness, lone.fitness, not details, batch.reason, details)


def _differences(batch: Any, lone: Any, batch_runs: list, lone_runs: list) -> list[str]:
    """What differs between the batch and the lone evaluation (empty when they agree bit for bit)."""
    import numpy as np

    found = []
    if batch.status != lone.status or batch.fitness != lone.fitness:
        found.append(f"batch {batch.status} {batch.fitness!r} vs lone {lone.status} {lone.fitness!r}")
    for k, (b, s) in enumerate(zip(batch_runs, lone_runs, strict=True)):
        if b.steps != s.steps or not np.array_equal(b.final_positions, s.final_positions):
            found.append(f"simulation {k}: final states differ (steps {b.steps} vs {s.steps})")
    return found


def fitness_matches(stored: float | None, replayed: float | None, rtol: float = FITNESS_RTOL) -> bool:
    """Whether a replayed fitness equals the stored one to `rtol` relative (both missing counts)."""
    if stored is None or replayed is None:
        return stored is None and replayed is None
    if stored == replayed:
        return True
    return math.isfinite(stored) and abs(replayed - stored) <= rtol * max(abs(stored), abs(replayed))


def individual_scene(cfg: Any, genome: dict[str, Any]) -> Any:
    """The task's scene around the genome's decoded body, as evaluation builds it.

    Raises:
        ValueError: the genome decodes to no valid body.
    """
    from evolution.decode import decode
    from evolution.tasks import build_scene

    pheno = decode(cfg, genome)
    if not pheno.valid:
        raise ValueError(f"the genome decodes to no valid body: {pheno.reason}")
    return build_scene(cfg, pheno.grid, pheno.phase)


def fitness_label(fitness: float | None, unit: str = "") -> str:
    """The overlay text for a fitness, with its unit ("fitness 12.34 voxel lengths")."""
    from evolution.units import fitness_text

    return f"fitness {fitness_text(fitness, unit)}".rstrip()


def render_individual(
    cfg: Any, genome: dict[str, Any], out_path: str | Path, spec: VideoSpec, label: str | None = None
) -> dict[str, Any]:
    """Simulates an individual in its task's scene and writes the replay video.

    Args:
        cfg: the run's config (RunConfig).
        genome: the stored genome.
        out_path: .mp4 (or .gif) file to write.
        spec: size, frame rate, duration and camera.
        label: overlay text top right (for example the fitness).

    Returns:
        engine.replay.replay_scene's summary (path, frames, seconds, ...).
    """
    from engine.replay import replay_scene

    duration = spec.duration if spec.duration is not None else cfg.task.sim_time
    return replay_scene(
        individual_scene(cfg, genome),
        out_path,
        duration=duration,
        fps=spec.fps,
        width=spec.width,
        height=spec.height,
        camera=spec.camera(),
        label=label,
    )


def render_job(
    config: dict[str, Any], genome: dict[str, Any], render: dict[str, Any], out_path: str | Path
) -> dict[str, Any]:
    """Runs one render job: re-scores the individual, then writes its video labelled with that fitness.

    Args:
        config: the run's effective config (JSON form).
        genome: the stored genome.
        render: the job's RenderSpec (width, height, fps, duration, stored_fitness).
        out_path: where to write the MP4.

    Returns:
        {"fitness" (replayed), "matches" (to the stored fitness), "identical" (batch vs lone), "video"
        (replay_scene's summary)}.
    """
    from evolution.config import stored_run_config

    cfg = stored_run_config(config)
    score = rescore(cfg, genome)
    spec = VideoSpec(
        width=int(render["width"]),
        height=int(render["height"]),
        fps=float(render["fps"]),
        duration=float(render["duration"]),
    )
    from evolution.units import fitness_unit

    label = fitness_label(score.fitness, fitness_unit(cfg.task.kind))
    video = render_individual(cfg, genome, out_path, spec, label)
    matches = fitness_matches(render.get("stored_fitness"), score.fitness)
    return {"fitness": score.fitness, "matches": matches, "identical": score.identical, "video": video}


TRAJECTORY_MAGIC = b"VXTR"  # the wire format of server/trajectories.py (docs/dashboard.md)
TRAJECTORY_VERSION = 1


def record_trajectory(scene: Any, fps: float, duration: float) -> dict[str, Any]:
    """Simulates a scene and samples every voxel's position and orientation `fps` times a second.

    Args:
        scene: an engine Scene.
        fps: frames per second.
        duration: simulated seconds.

    Returns:
        {"times" (T,), "positions" (T, n, 3) m, "orientations" (T, n, 4) (w, x, y, z), "voxel_index" (n, 3),
        "voxel_material" (n,) 1-based, "status" (the simulation's)}.
    """
    from engine.replay import frame_samples
    from engine.simulation import Simulation

    sim = Simulation(scene)
    result = sim.run(time=float(duration), record_every=1.0 / fps, record_state=True)
    trace = result.trace
    pick = frame_samples(trace.t, fps)
    return {
        "times": trace.t[pick],
        "positions": trace.positions[pick],
        "orientations": trace.orientations[pick],
        "voxel_index": sim.voxel_index,
        "voxel_material": sim.voxel_material,
        "status": result.status,
    }


def pack_trajectory(scene: Any, recorded: dict[str, Any], fps: float, duration: float, **extra: Any) -> bytes:
    """Encodes a recorded trajectory in the wire format the server checks and the viewer reads.

    Args:
        scene: the scene it was recorded in (voxel size, floor, gravity, the materials' names and colours).
        recorded: record_trajectory's answer.
        fps: frames per second.
        duration: simulated seconds asked for.
        **extra: more header fields (fitness, stored_fitness, matches).

    Returns:
        b"VXTR", the header length (uint32), the JSON header padded to a multiple of 4 bytes, then float32
        times (T), positions (T, n, 3) and orientations (T, n, 4), little-endian.
    """
    import json
    import struct

    import numpy as np

    times = np.asarray(recorded["times"], dtype="<f4")
    positions = np.asarray(recorded["positions"], dtype="<f4")
    orientations = np.asarray(recorded["orientations"], dtype="<f4")
    frames, voxels = positions.shape[:2]
    header = {
        "version": TRAJECTORY_VERSION,
        "frames": int(frames),
        "voxels": int(voxels),
        "voxel_size": float(scene.voxel_size),
        "fps": float(fps),
        "duration": float(duration),
        "floor": bool(scene.floor),
        "gravity": float(scene.gravity),
        "materials": [{"name": m.name, "color": [float(c) for c in m.color]} for m in scene.materials],
        "voxel_material": [int(m) for m in recorded["voxel_material"]],
        "voxel_index": np.asarray(recorded["voxel_index"], dtype=int).tolist(),
        "status": str(recorded["status"]),
        **extra,
    }
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-(8 + len(text)) % 4)
    return b"".join(
        [TRAJECTORY_MAGIC, struct.pack("<I", len(text)), text, times.tobytes(), positions.tobytes(),
         orientations.tobytes()]
    )


def trajectory_job(config: dict[str, Any], genome: dict[str, Any], spec: dict[str, Any]) -> dict[str, Any]:
    """Runs one trajectory job: re-scores the individual, then records its replay for the 3D viewer.

    Args:
        config: the run's effective config (JSON form).
        genome: the stored genome.
        spec: the job's TrajectorySpec (fps, duration, stored_fitness).

    Returns:
        {"fitness" (replayed), "matches" (to the stored fitness), "frames", "data" (the encoded bytes)}.
    """
    from evolution.config import stored_run_config

    cfg = stored_run_config(config)
    score = rescore(cfg, genome)
    fps, duration = float(spec["fps"]), float(spec["duration"])
    scene = individual_scene(cfg, genome)
    recorded = record_trajectory(scene, fps, duration)
    matches = fitness_matches(spec.get("stored_fitness"), score.fitness)
    data = pack_trajectory(
        scene, recorded, fps, duration, fitness=score.fitness, stored_fitness=spec.get("stored_fitness"),
        matches=matches,
    )
    return {"fitness": score.fitness, "matches": matches, "frames": len(recorded["times"]), "data": data}
