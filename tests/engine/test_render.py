"""Tests of the headless renderer, the video writer and the replay glue."""

from __future__ import annotations

import sys
import types
from dataclasses import dataclass

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import pytest

from engine.materials import Material
from engine.render import (
    CORNER_SIGNS,
    CUBE_FACES,
    FACE_NORMALS,
    Camera,
    Renderer,
    Style,
    build_mesh,
    cube_corners,
    floor_color,
    hex_corners,
    light_direction,
)
from engine.replay import (
    bench,
    frame_samples,
    infer_lattice,
    render_trajectory,
    replay_scene,
    synthetic_trajectory,
)
from engine.scene import Scene
from engine.video import write_video

S = 0.01  # voxel size, m
RED = (0.9, 0.1, 0.1, 1.0)
PLAIN = Style(fog=None, shadow=0.0, edge_shade=None)  # nothing but faces and floor


def yaw_quat(angle: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by `angle` about +z."""
    return np.array([np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)])


def read_mp4(path) -> tuple[dict, list[np.ndarray]]:
    """Decodes an MP4 into its metadata and RGB frames."""
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    frames = [np.frombuffer(b, np.uint8).reshape(height, width, 3) for b in reader]
    return meta, frames


def small_trajectory(frames: int = 12, moving: bool = True) -> dict:
    """A 3 x 2 x 2 block, crawling and yawing unless `moving` is False."""
    traj = synthetic_trajectory(shape=(3, 2, 2), frames=frames, fps=10, voxel_size=S)
    if not moving:
        traj["positions"][:] = traj["positions"][0]
        traj["orientations"][:] = traj["orientations"][0]
    return traj


def render_small(traj: dict, width: int = 160, height: int = 120, **kw) -> list[np.ndarray]:
    """Renders a trajectory from small_trajectory."""
    return list(render_trajectory(traj["positions"], traj["orientations"], traj["times"], traj["voxel_size"],
                                  traj["colors"], width=width, height=height, voxel_index=traj["voxel_index"],
                                  **kw))


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain: the hull of (m, 2) points, counter-clockwise in (u, v)."""
    pts = sorted(map(tuple, points))

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and cross(out[-2], out[-1], p) <= 0:
                out.pop()
            out.append(p)
        return out[:-1]

    return np.array(half(pts) + half(pts[::-1]))


def hull_distance(hull: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance of (p, 2) points inside a convex hull's edges: > m inside by m, < -m outside by m."""
    a, b = hull, np.roll(hull, -1, axis=0)
    edge = b - a
    normal = np.stack([-edge[:, 1], edge[:, 0]], axis=1) / np.linalg.norm(edge, axis=1)[:, None]
    return np.min(np.einsum("pek,ek->pe", points[:, None, :] - a[None], normal), axis=1)


def test_faces_are_wound_outwards():
    for quad, normal in zip(CUBE_FACES, FACE_NORMALS, strict=True):
        p = CORNER_SIGNS[quad]
        assert np.all(p @ normal == 1)  # the four corners lie on that side
        n = np.cross(p[2] - p[0], p[3] - p[1])
        assert np.allclose(n / np.linalg.norm(n), normal)


def test_mesh_hides_shared_faces_and_hex_matches_rigid_cubes():
    ijk = np.argwhere(np.ones((3, 2, 2), bool))
    mesh = build_mesh(len(ijk), ijk)
    assert len(mesh.faces) == 2 * (3 * 2 + 3 * 2 + 2 * 2)
    q = yaw_quat(0.4)
    centres = ijk * S
    c, s = np.cos(0.4), np.sin(0.4)
    r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    pos = centres @ r.T + [0.1, -0.2, 0.0]
    cubes = cube_corners(pos, np.tile(q, (len(ijk), 1)), S)
    assert np.allclose(hex_corners(cubes, mesh), cubes, atol=1e-12)
    bent = cubes + np.random.default_rng(0).normal(scale=1e-4, size=cubes.shape)
    hexes = hex_corners(bent, mesh)
    shared = mesh.node_ids == mesh.node_ids[0, 7]  # the node voxel 0 shares at its +x+y+z corner
    assert shared.sum() > 1 and np.allclose(np.ptp(hexes[shared], axis=0), 0.0)


def test_infer_lattice():
    ijk = np.argwhere(np.ones((2, 2, 1), bool))
    assert np.array_equal(infer_lattice(ijk * S, S), ijk)
    assert infer_lattice(ijk * S + 0.3 * S, S) is None


def test_frame_samples_picks_nearest_sample_per_frame():
    t = np.concatenate([np.arange(0, 151) * (1 / 30 + 1e-7), [5.0]])
    pick = frame_samples(t, 30)
    assert len(pick) == 151
    assert np.allclose(t[pick], np.arange(151) / 30, atol=1e-4)


class TestKnownScene:
    """One red voxel at the origin seen from a fixed camera: where is it, and what is around it."""

    camera = Camera(azimuth=30.0, elevation=35.0, distance=0.06, fov=40.0, target=(0.0, 0.0, 0.0))
    width, height = 200, 150

    def render(self):
        renderer = Renderer(S, np.array([RED]), np.zeros((1, 3), int), width=self.width, height=self.height,
                            camera=self.camera, style=PLAIN)
        view = renderer.view_for(np.zeros(3))
        frame = renderer.render(np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), view)
        return renderer, view, frame

    def pixel_centres(self):
        v, u = np.mgrid[0:self.height, 0:self.width]
        return np.stack([u.ravel() + 0.5, v.ravel() + 0.5], axis=1)

    def test_frame_shape_and_determinism(self):
        _, _, a = self.render()
        _, _, b = self.render()
        assert a.shape == (self.height, self.width, 3) and a.dtype == np.uint8
        assert np.array_equal(a, b)

    def test_top_face_has_the_shaded_material_colour(self):
        renderer, view, frame = self.render()
        (u, v), _ = view.project(np.array([0.0, 0.0, S / 2]))
        lambert = light_direction(self.camera, PLAIN)[2]  # the top face's normal is +z
        expected = np.asarray(RED[:3]) * (PLAIN.ambient + PLAIN.diffuse * lambert)
        assert np.abs(frame[int(v), int(u)].astype(float) - 255 * expected).max() <= 2

    def test_robot_pixels_inside_silhouette_floor_outside(self):
        _, view, frame = self.render()
        uv, _ = view.project(cube_corners(np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), S)[0])
        hull = convex_hull(uv)
        pix = self.pixel_centres()
        d = hull_distance(hull, pix)
        colours = frame.reshape(-1, 3).astype(int)
        inside, outside = colours[d > 1.5], colours[d < -1.5]
        assert len(inside) > 100 and len(outside) > 0.8 * len(pix)
        redness = lambda c: c[:, 0] - np.maximum(c[:, 1], c[:, 2])  # noqa: E731
        assert redness(inside).min() > 50  # red voxel everywhere inside
        assert np.abs(redness(outside)).max() <= 4  # grey floor (or sky) everywhere outside

    def test_floor_tiles_where_the_projection_says(self):
        _, view, frame = self.render()
        tile = PLAIN.tile * S
        cube = cube_corners(np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), S)[0]
        hull = convex_hull(view.project(cube)[0])
        checked = set()
        for i in range(-6, 6):
            for j in range(-6, 6):
                x, y = (i + 0.5) * tile, (j + 0.5) * tile
                (u, v), depth = view.project(np.array([x, y, -S / 2]))
                if depth <= 0 or not (2 <= u < self.width - 2 and 2 <= v < self.height - 2):
                    continue
                if hull_distance(hull, np.array([[u, v]]))[0] > -4:
                    continue
                got = frame[int(v), int(u)].astype(float)
                assert np.abs(got - 255 * floor_color(x, y, tile, PLAIN)).max() <= 2, (i, j, got)
                checked.add((i + j) % 2)
        assert checked == {0, 1}  # both light and dark tiles were seen


def test_frames_change_when_the_robot_moves():
    moving = render_small(small_trajectory(moving=True))
    still = render_small(small_trajectory(moving=False))
    below_text = slice(40, None)  # the time overlay changes in every frame
    assert np.array_equal(still[0][below_text], still[-1][below_text])
    assert np.abs(moving[0].astype(int) - moving[-1].astype(int))[below_text].mean() > 2.0
    assert not np.array_equal(still[0], still[-1])  # but the clock ticks


def test_mp4_decodes_with_frame_count_and_size(tmp_path):
    frames = render_small(small_trajectory(frames=12), labels="fitness 0.5")
    path = tmp_path / "replay.mp4"
    assert write_video(iter(frames), path, fps=10) == 12
    meta, decoded = read_mp4(path)
    assert meta["size"] == (160, 120) and len(decoded) == 12
    assert np.abs(decoded[5].astype(int) - frames[5].astype(int)).mean() < 6


def test_mp4_needs_even_size(tmp_path):
    with pytest.raises(ValueError, match="even"):
        write_video([np.zeros((31, 40, 3), np.uint8)], tmp_path / "odd.mp4", fps=10)
    with pytest.raises(ValueError, match="no frames"):
        write_video([], tmp_path / "empty.mp4", fps=10)


def test_gif_writes_and_decodes(tmp_path):
    frames = render_small(small_trajectory(frames=5), width=80, height=61)
    path = tmp_path / "replay.gif"
    assert write_video(frames, path, fps=10) == 5
    decoded = [f[..., :3] for f in iio.imiter(path)]  # later frames decode as RGBA (they have transparency)
    assert len(decoded) == 5 and all(f.shape == (61, 80, 3) for f in decoded)
    assert np.abs(decoded[2].astype(int) - frames[2].astype(int)).mean() < 12


@dataclass
class FakeTrace:
    t: np.ndarray
    com: np.ndarray
    kinetic_energy: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray


class FakeSimulation:
    """Stands in for engine.simulation.Simulation: two voxels sliding along +x at 1 cm/s."""

    def __init__(self, scene):
        self.voxel_index = np.argwhere(np.asarray(scene.grid) > 0)
        self.voxel_material = np.asarray(scene.grid)[tuple(self.voxel_index.T)]
        self.scene = scene

    def run(self, time, record_every, record_state):
        assert record_state
        t = np.append(np.arange(0.0, time, record_every), time)
        rest = self.voxel_index * self.scene.voxel_size
        pos = rest[None] + np.array([0.01, 0, 0])[None, None] * t[:, None, None]
        q = np.tile([1.0, 0, 0, 0], (len(t), len(rest), 1))
        trace = FakeTrace(t, pos.mean(axis=1), np.zeros_like(t), pos, q)
        return types.SimpleNamespace(status="ok", trace=trace)


def test_replay_scene_uses_the_simulator_contract(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "engine.simulation", types.SimpleNamespace(Simulation=FakeSimulation))
    palette = [Material(color=RED), Material(color=(0.1, 0.2, 0.9, 1))]
    scene = Scene(grid=np.array([[[1]], [[2]]]), materials=palette, voxel_size=S, stop_time=1.0)
    info = replay_scene(scene, tmp_path / "r.mp4", fps=10, width=96, height=64, label="fitness 1.0")
    assert info["frames"] == 11 and info["status"] == "ok" and info["sim_time"] == pytest.approx(1.0)
    meta, decoded = read_mp4(info["path"])
    assert meta["size"] == (96, 64) and len(decoded) == 11


@pytest.mark.slow
def test_replay_scene_with_the_real_simulator(tmp_path):
    pytest.importorskip("engine.simulation")
    scene = Scene(grid=np.ones((3, 2, 2), int), materials=[Material(color=RED)], voxel_size=S, gravity=9.81,
                  floor=True)
    info = replay_scene(scene, tmp_path / "real.mp4", duration=0.2, fps=20, width=96, height=64)
    assert info["frames"] == 5 and len(read_mp4(info["path"])[1]) == 5


@pytest.mark.slow
def test_benchmark_renders_its_150_frames(tmp_path):
    # its speed is the benchmark's to print, not a test's to time
    info = bench(tmp_path / "bench.mp4")
    assert info["frames"] == 150 and info["seconds"] > 0


def test_no_floor_is_drawn_where_the_scene_has_none():
    traj = small_trajectory(frames=2)
    sky = np.round(np.asarray(Style().sky) * 255).astype(np.uint8)
    bare = render_small(traj, floor=False)[0]
    floored = render_small(traj)[0]
    bottom = slice(-20, None)  # below the robot: floor (and shadow) with one, sky without
    assert (bare[bottom] == sky).all()
    assert np.abs(floored[bottom].astype(int) - sky.astype(int)).max() > 30


def test_fixed_camera_keeps_the_floor_still_and_follow_slides_it():
    traj = synthetic_trajectory(shape=(3, 2, 2), frames=12, fps=10, voxel_size=S)
    traj["positions"] += np.linspace(0, 3 * S, 12)[:, None, None] * np.array([1.0, 0, 0])  # crawl 3 voxels
    corner = (slice(-15, None), slice(0, 15))  # a floor patch the robot never covers
    fixed = render_small(traj, camera=Camera(follow=False), style=PLAIN)
    follow = render_small(traj, camera=Camera(follow=True), style=PLAIN)
    assert np.array_equal(fixed[0][corner], fixed[-1][corner])
    assert not np.array_equal(follow[0][corner], follow[-1][corner])


def test_default_camera_is_fixed_exactly_for_scenes_with_fixed_voxels():
    from engine.replay import has_fixed_voxels, scene_camera
    from engine.scene import DOF_ALL, BoundaryCondition, Box

    grid = np.ones((3, 1, 1), dtype=int)
    free = Scene(grid, [Material(youngs_modulus=1e6)], voxel_size=S)
    clamped = Scene(grid, [Material(youngs_modulus=1e6)], voxel_size=S,
                    boundary_conditions=[BoundaryCondition(Box((0, 0, 0), (1, 1, 1)), fixed=DOF_ALL)])
    loaded = Scene(grid, [Material(youngs_modulus=1e6)], voxel_size=S,
                   boundary_conditions=[BoundaryCondition(Box((0, 0, 0), (1, 1, 1)), force=(0, 0, -1e-3))])
    assert has_fixed_voxels(clamped) and not has_fixed_voxels(free) and not has_fixed_voxels(loaded)
    assert scene_camera(clamped, Camera()).follow is False
    assert scene_camera(free, Camera()).follow is True and scene_camera(loaded, Camera()).follow is True
    assert scene_camera(clamped, Camera(), "follow").follow is True
    assert scene_camera(free, Camera(), "fixed").follow is False
    with pytest.raises(ValueError, match="camera mode"):
        scene_camera(free, Camera(), "orbit")


def _few_colour_frames(count: int, width: int, height: int) -> list[np.ndarray]:
    """A still, noisy background of 16 colours and a square that moves across it."""
    rng = np.random.default_rng(3)
    palette = rng.integers(0, 256, size=(16, 3), dtype=np.uint8)
    background = palette[rng.integers(0, 16, size=(height, width))]
    frames = []
    for k in range(count):
        frame = background.copy()
        frame[10:20, 5 + 3 * k:15 + 3 * k] = (255, 255, 255)
        frames.append(frame)
    return frames


def test_gif_round_trips_and_stores_only_what_changed(tmp_path):
    from engine.video import write_gif

    frames = _few_colour_frames(12, 80, 60)
    moving, still = tmp_path / "moving.gif", tmp_path / "one.gif"
    assert write_gif(frames, moving, fps=10) == 12
    decoded = [f[..., :3] for f in iio.imiter(moving)]
    assert len(decoded) == 12 and all(np.array_equal(d, f) for d, f in zip(decoded, frames, strict=True))
    write_gif(frames[:1], still, fps=10)
    # 11 more frames of a noisy 80x60 background cost less than a second copy of it: only the square moves
    assert moving.stat().st_size < 2 * still.stat().st_size


def test_gif_caps_frame_rate_and_width(tmp_path):
    from engine.video import GIF_MAX_WIDTH

    frames = _few_colour_frames(10, 640, 60)
    path = tmp_path / "wide.gif"
    assert write_video(frames, path, fps=30) == 5  # every second frame: 15 fps
    decoded = list(iio.imiter(path))
    assert len(decoded) == 5 and decoded[0].shape[:2] == (round(60 * GIF_MAX_WIDTH / 640), GIF_MAX_WIDTH)
    from PIL import Image

    with Image.open(path) as im:
        assert abs(im.info["duration"] - 1000 / 15) <= 10  # GIF delays are in 10 ms steps
