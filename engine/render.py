"""Headless renderer for voxel robots: deformed voxels, shaded and depth-sorted, over a checker floor
(where the scene has one); engine.video writes the frames to MP4 or GIF."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import PathPatch
from matplotlib.path import Path

# Corner c of a voxel has lattice bits (c & 1, c >> 1 & 1, c >> 2 & 1) along (x, y, z).
CORNER_BITS = np.array([[c & 1, (c >> 1) & 1, (c >> 2) & 1] for c in range(8)], dtype=np.int64)
CORNER_SIGNS = 2.0 * CORNER_BITS - 1.0  # (8, 3), the unit cube's corners in half-edges


def _face_table() -> tuple[np.ndarray, np.ndarray]:
    """Builds the six faces of a cube as corner quads wound counter-clockwise seen from outside.

    Returns:
        (faces (6, 4) int corner indices, normals (6, 3) int outward lattice directions), in the order
        -x, +x, -y, +y, -z, +z.
    """
    faces, normals = [], []
    for axis in range(3):
        for bit in (0, 1):
            normal = np.zeros(3)
            normal[axis] = 2 * bit - 1
            corners = [c for c in range(8) if CORNER_BITS[c, axis] == bit]
            u, v = [a for a in range(3) if a != axis]
            angles = [np.arctan2(CORNER_SIGNS[c, v], CORNER_SIGNS[c, u]) for c in corners]
            quad = [corners[i] for i in np.argsort(angles)]
            p = CORNER_SIGNS[quad]
            if np.dot(np.cross(p[2] - p[0], p[3] - p[1]), normal) < 0:
                quad = quad[::-1]
            faces.append(quad)
            normals.append(normal.astype(np.int64))
    return np.array(faces, dtype=np.int64), np.array(normals, dtype=np.int64)


CUBE_FACES, FACE_NORMALS = _face_table()


@dataclass(frozen=True)
class Camera:
    """Where the camera sits relative to what it looks at.

    Attributes:
        azimuth: Degrees around +z from +x of the camera's position as seen from the target.
        elevation: Degrees above the horizontal of the camera's position.
        distance: Metres from the target; None fits the robot's first frame in view.
        fov: Vertical field of view in degrees.
        follow: Whether the target tracks the robot's centre of mass frame by frame.
        follow_z: Whether the target also tracks the centre's height (else it keeps the first frame's).
        target: A fixed look-at point (m); when given it overrides `follow`.
    """

    azimuth: float = -60.0
    elevation: float = 25.0
    distance: float | None = None
    fov: float = 40.0
    follow: bool = True
    follow_z: bool = False
    target: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class Style:
    """Colours, light and overlay settings of a rendering.

    Attributes:
        sky: RGB of the background above the horizon.
        floor_light: RGB of the light checker tiles.
        floor_dark: RGB of the dark checker tiles.
        tile: Checker tile edge in voxel sizes.
        fog: Distance (in camera distances) over which the floor fades to the sky; None for no fog.
        ambient: Ambient light fraction.
        diffuse: Lambertian light fraction.
        light_azimuth: Degrees of the light's direction around +z, relative to the camera's azimuth.
        light_elevation: Degrees of the light above the horizontal.
        shadow: Opacity of the robot's shadow on the floor; 0 for none.
        edge_shade: Factor applied to a face's colour for its outline; None draws no outlines.
        edge_width: Outline width in points.
        font_size: Overlay text size in points.
    """

    sky: tuple[float, float, float] = (0.86, 0.90, 0.95)
    floor_light: tuple[float, float, float] = (0.84, 0.84, 0.82)
    floor_dark: tuple[float, float, float] = (0.66, 0.66, 0.64)
    tile: float = 2.0
    fog: float | None = 4.0
    ambient: float = 0.35
    diffuse: float = 0.65
    light_azimuth: float = 35.0
    light_elevation: float = 55.0
    shadow: float = 0.28
    edge_shade: float | None = 0.55
    edge_width: float = 0.6
    font_size: float = 11.0


@dataclass(frozen=True)
class View:
    """A pinhole camera placed in the world, in pixels.

    Attributes:
        eye: (3,) camera position (m).
        basis: (3, 3) rows right, up, forward (unit vectors, world frame).
        focal: Focal length in pixels.
        width: Image width in pixels.
        height: Image height in pixels.
    """

    eye: np.ndarray
    basis: np.ndarray
    focal: float
    width: int
    height: int

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """Maps world points (..., 3) to camera coordinates (x right, y up, z depth)."""
        return (np.asarray(points, dtype=float) - self.eye) @ self.basis.T

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Projects world points to pixel coordinates.

        Args:
            points: (..., 3) world positions (m).

        Returns:
            (uv (..., 2) with u to the right and v downwards, pixel (r, c) covering [c, c+1) x [r, r+1);
            depth (...) along the view axis, m).
        """
        pc = self.to_camera(points)
        z = pc[..., 2]
        safe = np.where(np.abs(z) < 1e-12, 1e-12, z)
        u = 0.5 * self.width + self.focal * pc[..., 0] / safe
        v = 0.5 * self.height - self.focal * pc[..., 1] / safe
        return np.stack([u, v], axis=-1), z

    def pixel_rays(self) -> np.ndarray:
        """Returns (H, W, 3) world-frame directions through the pixel centres (not normalised)."""
        u = np.arange(self.width) + 0.5 - 0.5 * self.width
        v = np.arange(self.height) + 0.5 - 0.5 * self.height
        right, up, fwd = self.basis
        return (fwd * self.focal)[None, None, :] + u[None, :, None] * right - v[:, None, None] * up


def camera_basis(azimuth: float, elevation: float) -> tuple[np.ndarray, np.ndarray]:
    """Returns (offset, basis): the unit vector from target to eye and the rows right, up, forward."""
    az, el = np.radians(azimuth), np.radians(elevation)
    offset = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    forward = -offset
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    up = np.cross(right, forward)
    return offset, np.stack([right, up, forward])


def make_view(camera: Camera, target: np.ndarray, distance: float, width: int, height: int) -> View:
    """Places `camera` at `distance` from `target` and returns its View."""
    offset, basis = camera_basis(camera.azimuth, camera.elevation)
    focal = 0.5 * height / np.tan(0.5 * np.radians(camera.fov))
    eye = np.asarray(target, dtype=float) + distance * offset
    return View(eye=eye, basis=basis, focal=float(focal), width=int(width), height=int(height))


def fit_distance(positions: np.ndarray, voxel_size: float, fov: float, margin: float = 1.6) -> float:
    """Returns a camera distance that keeps a robot's bounding sphere in view.

    Args:
        positions: (n, 3) voxel centres (m).
        voxel_size: Voxel edge (m).
        fov: Vertical field of view in degrees.
        margin: How much wider than the sphere the view is.
    """
    centre = positions.mean(axis=0)
    radius = float(np.max(np.linalg.norm(positions - centre, axis=1))) + voxel_size
    return max(margin * radius / np.sin(0.5 * np.radians(fov)), 4.0 * voxel_size)


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Converts (..., 4) quaternions (w, x, y, z), local to global, to (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def cube_corners(positions: np.ndarray, orientations: np.ndarray, size: float | np.ndarray) -> np.ndarray:
    """Returns (n, 8, 3) corners of oriented cubes.

    Args:
        positions: (n, 3) centres (m).
        orientations: (n, 4) quaternions (w, x, y, z), local to global.
        size: Edge length (m), a scalar or (n,) per voxel.
    """
    half = 0.5 * np.broadcast_to(np.asarray(size, dtype=float), (len(positions),))
    rot = quat_to_matrix(orientations)
    local = CORNER_SIGNS[None, :, :] * half[:, None, None]
    return positions[:, None, :] + np.einsum("nij,ncj->nci", rot, local)


@dataclass(frozen=True)
class Mesh:
    """The static topology of a robot's surface.

    Attributes:
        faces: (F, 2) int (voxel, face) pairs of the faces not covered by a neighbour.
        node_ids: (n, 8) int shared lattice node of each voxel corner, or None without a lattice.
        node_count: Number of lattice nodes.
    """

    faces: np.ndarray
    node_ids: np.ndarray | None
    node_count: int


def build_mesh(n: int, voxel_index: np.ndarray | None) -> Mesh:
    """Finds the exposed faces and the shared corner nodes of a set of voxels.

    Args:
        n: Number of voxels.
        voxel_index: (n, 3) int lattice index of each voxel, or None (then every face is kept and
            corners are not shared).
    """
    all_faces = np.stack(np.meshgrid(np.arange(n), np.arange(6), indexing="ij"), axis=-1).reshape(-1, 2)
    if voxel_index is None:
        return Mesh(faces=all_faces, node_ids=None, node_count=0)
    ijk = np.asarray(voxel_index, dtype=np.int64)
    ijk = ijk - ijk.min(axis=0)
    dims = ijk.max(axis=0) + 3  # room for a neighbour on either side and the far corner nodes
    flat = lambda a: np.ravel_multi_index(tuple(np.moveaxis(a + 1, -1, 0)), dims)  # noqa: E731
    occupied = np.zeros(int(np.prod(dims)), dtype=bool)
    occupied[flat(ijk)] = True
    neighbour = ijk[all_faces[:, 0]] + FACE_NORMALS[all_faces[:, 1]]
    exposed = all_faces[~occupied[flat(neighbour)]]
    nodes = flat(ijk[:, None, :] + CORNER_BITS[None, :, :])
    return Mesh(faces=exposed, node_ids=nodes, node_count=int(np.prod(dims)))


def hex_corners(corners: np.ndarray, mesh: Mesh) -> np.ndarray:
    """Averages each lattice node over the voxels that share it, giving a watertight deformed mesh.

    Args:
        corners: (n, 8, 3) per-voxel cube corners.
        mesh: The robot's Mesh; without shared nodes the corners are returned unchanged.
    """
    if mesh.node_ids is None:
        return corners
    ids = mesh.node_ids.ravel()
    counts = np.bincount(ids, minlength=mesh.node_count)
    flat = corners.reshape(-1, 3)
    sums = np.stack([np.bincount(ids, weights=flat[:, a], minlength=mesh.node_count) for a in range(3)],
                    axis=1)
    mean = sums / np.maximum(counts, 1)[:, None]
    return mean[ids].reshape(corners.shape)


def shade_faces(normals: np.ndarray, rgb: np.ndarray, light: np.ndarray, style: Style) -> np.ndarray:
    """Lambert + ambient shading: returns (F, 3) colours for faces with unit `normals` (F, 3)."""
    lambert = np.clip(normals @ light, 0.0, None)
    return np.clip(rgb * (style.ambient + style.diffuse * lambert)[:, None], 0.0, 1.0)


def light_direction(camera: Camera, style: Style) -> np.ndarray:
    """Returns the unit vector towards the light in the world frame."""
    az = np.radians(camera.azimuth + style.light_azimuth)
    el = np.radians(style.light_elevation)
    return np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])


def _mean_square_wave(p: np.ndarray, half: np.ndarray, inv: np.ndarray) -> np.ndarray:
    """The +-1 square wave of period 2 (+1 on even unit tiles) averaged over [p - half, p + half].

    `inv` is 1 / (2 half). Works in place on temporaries of p's dtype.
    """
    a = p - half
    b = p + half
    for q in (a, b):  # the wave's antiderivative, up to scale: |frac(q / 2) - 1 / 2|
        q *= 0.5
        q -= np.floor(q)
        q -= 0.5
        np.abs(q, out=q)
    a -= b
    a *= inv
    return a


def filtered_checker(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Box-filtered checkerboard of unit tiles: 0 on even tiles, 1 on odd, blended over width `w`."""
    half = 0.5 * w
    inv = 2.0 / w
    wave = _mean_square_wave(x, half, inv)
    wave *= _mean_square_wave(y, half, inv)
    wave *= -0.5
    wave += 0.5
    return wave


class FloorCaster:
    """Ray-casts the checker floor plane for one camera orientation, caching what only the height sets.

    With a fixed camera orientation the rays are fixed; while the eye's height stays the same, the
    hit distances, filter widths and fog are fixed too, and a frame only shifts the checker.

    Args:
        view: A view with the camera's orientation and image size (its position is not used).
        floor_z: Height of the floor plane (m).
        tile: Checker tile edge (m).
        style: Colours.
    """

    def __init__(self, view: View, floor_z: float, tile: float, style: Style):
        self.rays = view.pixel_rays()
        self.focal, self.floor_z, self.tile, self.style = view.focal, float(floor_z), float(tile), style
        self._key: tuple | None = None
        self._geometry: tuple = ()

    def _prepare(self, eye_z: float, fog_distance: float | None) -> tuple:
        """Returns (x and y offsets in tiles, filter width, base RGB, odd-tile RGB change) for a height."""
        if self._key == (eye_z, fog_distance):
            return self._geometry
        dz = self.rays[..., 2]
        hit = dz < -1e-12
        t = np.where(hit, (self.floor_z - eye_z) / np.where(hit, dz, -1.0), -1.0)
        hit &= t > 0
        t = np.where(hit, t, 0.0)
        ray_len = np.linalg.norm(self.rays, axis=-1)
        dist = t * ray_len
        cos_inc = np.maximum(-dz / ray_len, 0.05)
        width = np.maximum(dist / (self.focal * self.tile * cos_inc), 1e-4)
        fade = np.ones_like(dist) if fog_distance is None else np.exp(-dist / fog_distance)
        fade = np.where(hit, fade, 0.0)[..., None]
        st = self.style
        light, dark, sky = (np.asarray(c, dtype=float) for c in (st.floor_light, st.floor_dark, st.sky))
        f32 = lambda a: np.ascontiguousarray(a, dtype=np.float32)  # noqa: E731
        self._geometry = (f32(t * self.rays[..., 0] / self.tile), f32(t * self.rays[..., 1] / self.tile),
                          f32(width), f32(sky + fade * (light - sky)), f32(fade * (dark - light)))
        self._key = (eye_z, fog_distance)
        return self._geometry

    def image(self, eye: np.ndarray, fog_distance: float | None) -> np.ndarray:
        """Returns the (H, W, 3) float32 RGB in [0, 1] of floor and sky seen from `eye`.

        Args:
            eye: (3,) camera position (m).
            fog_distance: Distance (m) over which the floor fades to the sky, or None.
        """
        dx, dy, width, base, change = self._prepare(float(eye[2]), fog_distance)
        # The checker repeats every two tiles: shift by the eye's offset modulo that, keeping float32 exact.
        ox, oy = (np.float32(np.mod(e / self.tile, 2.0)) for e in eye[:2])
        odd = filtered_checker(dx + ox, dy + oy, width)
        img = change * odd[..., None]
        img += base
        return img


def floor_color(x: float, y: float, tile: float, style: Style) -> np.ndarray:
    """Returns the unfiltered, unfogged floor RGB at world (x, y): light on even tiles, dark on odd."""
    odd = (int(np.floor(x / tile)) + int(np.floor(y / tile))) % 2
    return np.asarray(style.floor_dark if odd else style.floor_light, dtype=float)


@dataclass(frozen=True)
class FaceSet:
    """Faces ready to draw, far to near.

    Attributes:
        polygons: (F, 4, 2) pixel coordinates.
        colors: (F, 3) shaded RGB.
    """

    polygons: np.ndarray
    colors: np.ndarray


def visible_faces(corners: np.ndarray, mesh: Mesh, rgb: np.ndarray, view: View, light: np.ndarray,
                  style: Style, near: float = 1e-4) -> FaceSet:
    """Culls back faces and faces behind the camera, shades the rest and sorts them far to near.

    Args:
        corners: (n, 8, 3) voxel corners (m).
        mesh: Exposed faces of the robot.
        rgb: (n, 3) voxel colours.
        view: The camera.
        light: Unit vector towards the light.
        style: Shading settings.
        near: Nearest depth drawn (m).
    """
    quads = corners[mesh.faces[:, 0][:, None], CUBE_FACES[mesh.faces[:, 1]]]  # (F, 4, 3)
    normals = np.cross(quads[:, 2] - quads[:, 0], quads[:, 3] - quads[:, 1])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    centres = quads.mean(axis=1)
    uv, depth = view.project(quads)
    keep = (np.einsum("fi,fi->f", normals, centres - view.eye) < 0) & (depth.min(axis=1) > near)
    order = np.argsort(-view.to_camera(centres[keep])[:, 2], kind="stable")
    idx = np.flatnonzero(keep)[order]
    colors = shade_faces(normals[idx], rgb[mesh.faces[idx, 0]], light, style)
    return FaceSet(polygons=uv[idx], colors=colors)


class Renderer:
    """Draws frames of one robot; reuse it across the frames of a replay.

    Args:
        voxel_size: Voxel edge (m); the floor lies at z = -voxel_size / 2.
        colors: (n, 3) or (n, 4) RGB(A) in [0, 1] per voxel (alpha is ignored).
        voxel_index: (n, 3) int lattice indices; enables hidden-face removal and deformed hexahedra.
        width: Frame width in pixels.
        height: Frame height in pixels.
        camera: Camera placement.
        style: Colours, light and overlay.
        deform: "hex" draws hexahedra from neighbour-averaged corners, "cube" oriented cubes.
        floor: Whether the scene has a floor: without one, neither the checker floor nor the robot's
            shadow is drawn, only the sky.
    """

    def __init__(self, voxel_size: float, colors: np.ndarray, voxel_index: np.ndarray | None = None, *,
                 width: int = 640, height: int = 480, camera: Camera = Camera(), style: Style = Style(),
                 deform: str = "hex", floor: bool = True):
        if deform not in ("hex", "cube"):
            raise ValueError(f"deform must be 'hex' or 'cube', not {deform!r}")
        if width < 2 or height < 2:
            raise ValueError(f"frame size {width}x{height} is too small")
        self.voxel_size = float(voxel_size)
        self.rgb = np.asarray(colors, dtype=float)[:, :3]
        self.mesh = build_mesh(len(self.rgb), voxel_index)
        self.width, self.height = int(width), int(height)
        self.camera, self.style, self.deform = camera, style, deform
        self.floor = bool(floor)
        self.light = light_direction(camera, style)
        self._distance: float | None = camera.distance
        self._floor: FloorCaster | None = None
        self._figure()

    def _figure(self) -> None:
        """Sets up the reusable Agg figure: shadow, polygon layer and text overlays (drawn over the floor)."""
        dpi = 100.0
        self.fig = Figure(figsize=(self.width / dpi, self.height / dpi), dpi=dpi)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_axes((0.0, 0.0, 1.0, 1.0), zorder=1)
        ax.set_xlim(0, self.width)
        ax.set_ylim(self.height, 0)
        ax.set_axis_off()
        ax.patch.set_visible(False)
        self.shadow = PathPatch(Path(np.zeros((1, 2))), facecolor=(0.0, 0.0, 0.0, self.style.shadow),
                                edgecolor="none", antialiased=True, zorder=1)
        ax.add_patch(self.shadow)
        self.faces = PolyCollection([], closed=True, linewidths=self.style.edge_width,
                                    antialiased=True, joinstyle="miter", zorder=2)
        ax.add_collection(self.faces)
        box = dict(boxstyle="round,pad=0.3", facecolor="white", alpha=0.65, edgecolor="none")
        kw = dict(fontsize=self.style.font_size, family="DejaVu Sans", bbox=box, va="top", zorder=3)
        self.time_text = self.fig.text(0.015, 0.985, "", ha="left", **kw)
        self.label_text = self.fig.text(0.985, 0.985, "", ha="right", **kw)

    @property
    def floor_z(self) -> float:
        """Height of the floor plane (m): the bottom of the voxels of layer k = 0."""
        return -0.5 * self.voxel_size

    def view_for(self, target: np.ndarray, positions: np.ndarray | None = None) -> View:
        """Returns the View looking at `target`, fixing the auto distance from `positions` on first use."""
        if self._distance is None:
            if positions is None:
                raise ValueError("an automatic camera distance needs the robot's positions")
            self._distance = fit_distance(positions, self.voxel_size, self.camera.fov)
        return make_view(self.camera, target, self._distance, self.width, self.height)

    def corners(self, positions: np.ndarray, orientations: np.ndarray,
                sizes: np.ndarray | None = None) -> np.ndarray:
        """Returns (n, 8, 3) drawn corners of every voxel at one instant."""
        size = self.voxel_size if sizes is None else sizes
        cubes = cube_corners(np.asarray(positions, dtype=float), orientations, size)
        return hex_corners(cubes, self.mesh) if self.deform == "hex" else cubes

    def background(self, view: View) -> np.ndarray:
        """Returns the (H, W, 3) float32 floor-and-sky image for `view` (the sky alone without a floor)."""
        if not self.floor:
            return np.broadcast_to(np.asarray(self.style.sky, dtype=np.float32), (self.height, self.width, 3))
        if self._floor is None:  # the camera's orientation is fixed, so its rays are too
            self._floor = FloorCaster(view, self.floor_z, self.style.tile * self.voxel_size, self.style)
        fog = None if self.style.fog is None else self.style.fog * float(self._distance or 1.0)
        return self._floor.image(view.eye, fog)

    def render(self, positions: np.ndarray, orientations: np.ndarray, view: View, *,
               time: float | None = None, label: str | None = None,
               sizes: np.ndarray | None = None) -> np.ndarray:
        """Draws one frame.

        Args:
            positions: (n, 3) voxel centres (m).
            orientations: (n, 4) quaternions (w, x, y, z), local to global.
            view: The camera for this frame (see `view_for`).
            time: Simulated time shown top left (s), or None.
            label: Text shown top right (for example the fitness), or None.
            sizes: Optional (n,) drawn edge per voxel (m), for example the rest sizes.

        Returns:
            (H, W, 3) uint8 RGB frame.
        """
        corners = self.corners(positions, orientations, sizes)
        self._set_faces(visible_faces(corners, self.mesh, self.rgb, view, self.light, self.style))
        shadow = self.floor and self.style.shadow > 0  # a shadow needs a floor to fall on
        if shadow:
            self.shadow.set_path(shadow_path(corners, self.mesh, view, self.light, self.floor_z))
        self.shadow.set_visible(shadow)
        self.time_text.set_text("" if time is None else f"t = {time:6.2f} s")
        self.label_text.set_text(label or "")
        return self._draw(self.background(view), [self.shadow, self.faces, self.time_text, self.label_text],
                          [shadow, True, time is not None, bool(label)])

    def _draw(self, background: np.ndarray, artists: list, shown: list[bool]) -> np.ndarray:
        """Fills the Agg buffer with `background`, draws the shown artists over it, returns the RGB."""
        renderer = self.canvas.get_renderer()
        renderer.clear()
        buf = np.asarray(renderer.buffer_rgba())
        buf[..., :3] = to_uint8(background)
        buf[..., 3] = 255
        for artist, show in zip(artists, shown, strict=True):
            if show:
                artist.draw(renderer)
        return buf[..., :3].copy()

    def _set_faces(self, faces: FaceSet) -> None:
        """Loads the polygon layer with `faces`."""
        self.faces.set_verts(faces.polygons)
        self.faces.set_facecolor(faces.colors)
        if self.style.edge_shade is None:
            self.faces.set_edgecolor("none")
        else:
            self.faces.set_edgecolor(faces.colors * self.style.edge_shade)


def to_uint8(rgb: np.ndarray) -> np.ndarray:
    """Converts float RGB in [0, 1] to uint8, rounding to nearest."""
    return (np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def shadow_path(corners: np.ndarray, mesh: Mesh, view: View, light: np.ndarray, floor_z: float,
                near: float = 1e-4) -> Path:
    """Projects the robot's lit faces along the light onto the floor; returns their screen-space union.

    Each quad is wound the same way on screen, so the compound path's non-zero fill covers the shadow
    once however the quads overlap.

    Args:
        corners: (n, 8, 3) voxel corners (m).
        mesh: Exposed faces of the robot.
        view: The camera.
        light: Unit vector towards the light (must point upwards).
        floor_z: Height of the floor plane (m).
        near: Nearest depth drawn (m).
    """
    quads = corners[mesh.faces[:, 0][:, None], CUBE_FACES[mesh.faces[:, 1]]]
    normals = np.cross(quads[:, 2] - quads[:, 0], quads[:, 3] - quads[:, 1])
    quads = quads[normals @ light > 0]
    if light[2] <= 1e-6 or len(quads) == 0:
        return Path(np.zeros((1, 2)))
    height = np.maximum(quads[..., 2] - floor_z, 0.0)
    ground = quads - height[..., None] * (light / light[2])
    uv, depth = view.project(ground)
    uv = uv[depth.min(axis=1) > near]
    if len(uv) == 0:
        return Path(np.zeros((1, 2)))
    x, y = uv[..., 0], uv[..., 1]
    area = np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
    uv = np.where((area < 0)[:, None, None], uv[:, ::-1], uv)
    verts = np.concatenate([uv, uv[:, :1]], axis=1).reshape(-1, 2)
    codes = np.tile([Path.MOVETO, Path.LINETO, Path.LINETO, Path.LINETO, Path.CLOSEPOLY], len(uv))
    return Path(verts, codes)
