"""Replays robots to video: simulate with recording, render each sample, encode MP4 or GIF."""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time as _time
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from engine.render import Camera, Renderer, Style
from engine.video import gif_step, write_gif, write_video

DEFAULT_DURATION = 5.0  # s, when the scene has no stop_time
CAMERA_MODES = ("auto", "fixed", "follow")


def has_fixed_voxels(scene) -> bool:
    """Whether any boundary condition of the scene fixes (or prescribes) a degree of freedom."""
    return any(int(bc.fixed) for bc in getattr(scene, "boundary_conditions", ()))


def scene_camera(scene, camera: Camera, mode: str = "auto") -> Camera:
    """The camera for a scene: `fixed` looks at the first frame's centre throughout, `follow` tracks
    the robot; `auto` is fixed when the scene holds voxels fixed (a clamped beam would seem to drift
    under a following camera) and otherwise keeps `camera.follow`."""
    if mode not in CAMERA_MODES:
        raise ValueError(f"camera mode {mode!r}: give one of {', '.join(CAMERA_MODES)}")
    if mode == "auto":
        return dataclasses.replace(camera, follow=False) if has_fixed_voxels(scene) else camera
    return dataclasses.replace(camera, follow=mode == "follow")


def camera_targets(positions: np.ndarray, camera: Camera, com: np.ndarray | None = None) -> np.ndarray:
    """Returns the (T, 3) look-at point of every frame.

    Args:
        positions: (T, n, 3) voxel centres (m).
        camera: Follow settings (`follow`, `follow_z`, `target`).
        com: Optional (T, 3) centre of mass; the voxels' mean position otherwise.
    """
    centres = positions.mean(axis=1) if com is None else np.asarray(com, dtype=float)
    if camera.target is not None:
        return np.broadcast_to(np.asarray(camera.target, dtype=float), centres.shape).copy()
    if not camera.follow:
        return np.broadcast_to(centres[0], centres.shape).copy()
    targets = centres.copy()
    if not camera.follow_z:
        targets[:, 2] = centres[0, 2]
    return targets


def _frame_labels(labels: str | Sequence[str] | None, count: int) -> list[str | None]:
    """Expands one label, a label per frame, or None to a list of `count` labels."""
    if labels is None or isinstance(labels, str):
        return [labels] * count
    labels = list(labels)
    if len(labels) != count:
        raise ValueError(f"{len(labels)} labels for {count} frames")
    return labels


def render_trajectory(positions: np.ndarray, orientations: np.ndarray, times: np.ndarray, voxel_size: float,
                      colors: np.ndarray, *, width: int = 640, height: int = 480, camera: Camera = Camera(),
                      labels: str | Sequence[str] | None = None, voxel_index: np.ndarray | None = None,
                      com: np.ndarray | None = None, style: Style = Style(),
                      deform: str = "hex", floor: bool = True) -> Iterator[np.ndarray]:
    """Renders a recorded trajectory frame by frame.

    Args:
        positions: (T, n, 3) voxel centres (m).
        orientations: (T, n, 4) quaternions (w, x, y, z), local to global.
        times: (T,) simulated time of each sample (s), shown in the overlay.
        voxel_size: Voxel edge (m).
        colors: (n, 3) or (n, 4) RGB(A) in [0, 1] per voxel.
        width: Frame width in pixels.
        height: Frame height in pixels.
        camera: Camera placement and follow mode.
        labels: Text shown top right: one string for all frames, one per frame, or None.
        voxel_index: (n, 3) lattice indices (hidden faces, deformed hexahedra); inferred from the
            first sample when it sits on the lattice, otherwise voxels are drawn as loose cubes.
        com: Optional (T, 3) centre of mass for the camera to follow.
        style: Colours, light and overlay.
        deform: "hex" (neighbour-averaged hexahedra) or "cube" (oriented cubes).
        floor: Whether to draw the floor (and the shadow on it); False for a scene without one.

    Yields:
        (height, width, 3) uint8 frames.
    """
    positions = np.asarray(positions, dtype=float)
    orientations = np.asarray(orientations, dtype=float)
    times = np.asarray(times, dtype=float)
    if positions.ndim != 3 or orientations.shape[:2] != positions.shape[:2] or len(times) != len(positions):
        raise ValueError(f"positions {positions.shape}, orientations {orientations.shape} and times "
                         f"{times.shape} do not describe one trajectory")
    if voxel_index is None:
        voxel_index = infer_lattice(positions[0], voxel_size)
    renderer = Renderer(voxel_size, colors, voxel_index, width=width, height=height, camera=camera,
                        style=style, deform=deform, floor=floor)
    targets = camera_targets(positions, camera, com)
    for k, label in enumerate(_frame_labels(labels, len(times))):
        view = renderer.view_for(targets[k], positions[0])
        yield renderer.render(positions[k], orientations[k], view, time=float(times[k]), label=label)


def infer_lattice(positions: np.ndarray, voxel_size: float, tol: float = 0.05) -> np.ndarray | None:
    """Returns (n, 3) int lattice indices when `positions` (n, 3) sit on the voxel lattice, else None."""
    ijk = np.rint(positions / voxel_size)
    if np.max(np.abs(positions / voxel_size - ijk), initial=0.0) > tol:
        return None
    ijk = ijk.astype(np.int64)
    if len(np.unique(ijk, axis=0)) != len(ijk):
        return None
    return ijk


def frame_samples(t: np.ndarray, fps: float) -> np.ndarray:
    """Picks the trace sample nearest to each frame time k / fps, from 0 to the trace's end.

    Args:
        t: (T,) increasing sample times (s).
        fps: Frames per second.

    Returns:
        (F,) int sample indices, F = floor(t_end * fps) + 1.
    """
    t = np.asarray(t, dtype=float)
    wanted = np.arange(int(np.floor((t[-1] - t[0]) * fps + 1e-6)) + 1) / fps + t[0]
    right = np.clip(np.searchsorted(t, wanted), 1, len(t) - 1) if len(t) > 1 else np.zeros(len(wanted), int)
    if len(t) == 1:
        return right
    left = right - 1
    return np.where(np.abs(t[left] - wanted) <= np.abs(t[right] - wanted), left, right)


def scene_colors(scene, voxel_material: np.ndarray) -> np.ndarray:
    """Returns (n, 4) RGBA of each voxel from the scene's palette (1-based material indices)."""
    palette = np.array([m.color for m in scene.materials], dtype=float).reshape(-1, 4)
    return palette[np.asarray(voxel_material, dtype=np.int64) - 1]


def replay_scene(scene, out_path, *, duration: float | None = None, fps: float = 30, width: int = 640,
                 height: int = 480, camera: Camera = Camera(), label: str | None = None,
                 style: Style = Style(), deform: str = "hex", camera_mode: str = "auto",
                 gif_path=None) -> dict:
    """Simulates a scene with recording and writes its replay video.

    Args:
        scene: An engine Scene.
        out_path: Output file (.mp4, or .gif).
        duration: Simulated seconds; default the scene's stop_time, or 5 s.
        fps: Frames per second, of both the recording and the video.
        width: Frame width in pixels (even for MP4).
        height: Frame height in pixels (even for MP4).
        camera: Camera placement and follow mode.
        label: Text shown top right, for example the fitness.
        style: Colours, light and overlay.
        deform: "hex" or "cube"; see Renderer.
        camera_mode: "fixed", "follow", or "auto" (fixed for a scene with fixed voxels); see scene_camera.
        gif_path: Also write a GIF of the same frames here (engine.video.write_gif's size caps).

    Returns:
        {"path", "frames", "seconds" (wall, total), "sim_seconds", "render_seconds", "status",
        "sim_time" (simulated s), "width", "height", "fps", "camera" ("fixed" or "follow"), and with
        gif_path "gif" {"path", "frames", "fps", "bytes"}}.
    """
    from engine.simulation import Simulation  # the simulator (and Numba) load only when replaying

    if duration is None:
        duration = scene.stop_time if scene.stop_time is not None else DEFAULT_DURATION
    start = _time.perf_counter()
    sim = Simulation(scene)
    result = sim.run(time=float(duration), record_every=1.0 / fps, record_state=True)
    sim_done = _time.perf_counter()
    trace = result.trace
    pick = frame_samples(trace.t, fps)
    camera = scene_camera(scene, camera, camera_mode)
    frames = render_trajectory(
        trace.positions[pick], trace.orientations[pick], trace.t[pick], scene.voxel_size,
        scene_colors(scene, sim.voxel_material), width=width, height=height, camera=camera, labels=label,
        voxel_index=sim.voxel_index, com=trace.com[pick], style=style, deform=deform,
        floor=bool(getattr(scene, "floor", True)),
    )
    step = gif_step(fps)
    kept: list[np.ndarray] = []
    if gif_path is not None:
        frames = _keeping(frames, kept, step)
    count = write_video(frames, out_path, fps)
    info = {"camera": "follow" if camera.follow and camera.target is None else "fixed"}
    if gif_path is not None:
        gif_frames = write_gif(kept, gif_path, fps / step)
        info["gif"] = {"path": str(gif_path), "frames": gif_frames, "fps": fps / step,
                       "bytes": Path(gif_path).stat().st_size}
    end = _time.perf_counter()
    return {
        "path": str(out_path), "frames": count, "seconds": end - start, "sim_seconds": sim_done - start,
        "render_seconds": end - sim_done, "status": result.status, "sim_time": float(trace.t[pick[-1]]),
        "width": width, "height": height, "fps": fps, **info,
    }


def _keeping(frames: Iterator[np.ndarray], kept: list, step: int) -> Iterator[np.ndarray]:
    """Yields every frame, keeping every `step`-th one in `kept` (for a GIF beside the MP4)."""
    for k, frame in enumerate(frames):
        if k % step == 0:
            kept.append(frame)
        yield frame


def synthetic_trajectory(shape: tuple[int, int, int] = (10, 5, 5), frames: int = 150, fps: float = 30,
                         voxel_size: float = 0.01) -> dict:
    """A block of voxels that crawls along +x, yaws and ripples, for tests and the benchmark.

    Args:
        shape: Block size in voxels (10 x 5 x 5 = 250).
        frames: Number of samples.
        fps: Samples per second.
        voxel_size: Voxel edge (m).

    Returns:
        {"positions" (T, n, 3), "orientations" (T, n, 4), "times" (T,), "voxel_index" (n, 3),
        "colors" (n, 4), "voxel_size"}.
    """
    ijk = np.argwhere(np.ones(shape, dtype=bool)).astype(np.int64)
    rest = ijk * voxel_size
    times = np.arange(frames) / fps
    yaw = 0.3 * np.sin(2 * np.pi * 0.2 * times)
    centre = rest.mean(axis=0)
    cos, sin = np.cos(yaw), np.sin(yaw)
    rel = rest - centre
    wave = 0.15 * voxel_size * np.sin(2 * np.pi * (2.0 * times[:, None] - ijk[None, :, 0] / shape[0]))
    x = cos[:, None] * rel[:, 0] - sin[:, None] * rel[:, 1]
    y = sin[:, None] * rel[:, 0] + cos[:, None] * rel[:, 1]
    z = rel[None, :, 2] + wave * (ijk[None, :, 2] + 1) / shape[2]
    shift = np.stack([0.02 * times, 0.004 * np.sin(times), np.zeros_like(times)], axis=1)
    positions = np.stack([x, y, z], axis=-1) + centre + shift[:, None, :]
    half = 0.5 * yaw
    quat = np.stack([np.cos(half), np.zeros_like(half), np.zeros_like(half), np.sin(half)], axis=1)
    orientations = np.broadcast_to(quat[:, None, :], (frames, len(ijk), 4)).copy()
    palette = np.array([[0.16, 0.47, 0.85, 1.0], [0.90, 0.33, 0.18, 1.0]])
    colors = palette[(ijk[:, 0] // 2 + ijk[:, 2]) % 2]
    return {"positions": positions, "orientations": orientations, "times": times, "voxel_index": ijk,
            "colors": colors, "voxel_size": voxel_size}


def bench(out_path: str | Path, frames: int = 150, width: int = 640,
          height: int = 480, fps: float = 30) -> dict:
    """Renders and encodes the synthetic 250-voxel robot; returns timings.

    Returns:
        {"frames", "seconds" (render + encode wall), "path"}.
    """
    traj = synthetic_trajectory(frames=frames, fps=fps)
    start = _time.perf_counter()
    stream = render_trajectory(traj["positions"], traj["orientations"], traj["times"], traj["voxel_size"],
                               traj["colors"], width=width, height=height, voxel_index=traj["voxel_index"],
                               labels="fitness 0.1234")
    count = write_video(stream, out_path, fps)
    return {"frames": count, "seconds": _time.perf_counter() - start, "path": str(out_path)}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: `python -m engine.replay --bench [--out FILE]`."""
    parser = argparse.ArgumentParser(prog="python -m engine.replay", description=__doc__)
    parser.add_argument("--bench", action="store_true", help="render 150 frames of a 250-voxel robot")
    parser.add_argument("--out", default=str(Path(tempfile.gettempdir()) / "voxevo_replay_bench.mp4"),
                        help="benchmark output file (default in the temp folder)")
    parser.add_argument("--frames", type=int, default=150)
    args = parser.parse_args(argv)
    if not args.bench:
        parser.print_help()
        return 2
    info = bench(args.out, frames=args.frames)
    print(f"rendered and encoded {info['frames']} frames (250 voxels, 640x480) to {info['path']} "
          f"in {info['seconds']:.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
