"""The 3D viewer's deformed skin in a real browser: headless Chromium (Debian's `chromium`) by pixels.

The page is the viewer module (server/static/js/viewer.js with the dashboard's import map) on a bare
page; Playwright's route answers every request from server/static, so no server runs. Each test packs a
trajectory with the worker's own packer (worker.render.pack_trajectory, the wire format the server
checks), draws it side on with no floor (the background is then the plain sky) and compares the pixels
with the surface the MP4 renderer builds (engine.render: corners from the voxels' positions and
orientations, shared corners averaged, exposed faces only), projected with the page's own camera:

- a bent beam and a sheared block are drawn as one closed surface: no sky inside its outline, nothing
  outside it, and only the exposed faces;
- the same bodies drawn from a voxel_index that is no lattice (as a payload may hold: the server checks
  only its length) fall back to loose oriented cubes, which still draw and open the gaps the skin closes;
- a bar stretched to 1.5 times its length between two frames spans exactly its stretched length at
  each frame and halfway between, with no gap, in its materials' colours, in the buffers made once.

Skips only when chromium is absent and this is not CI (in CI, CI=true, it must run).
"""

from __future__ import annotations

import base64
import io
import re
from pathlib import Path
from types import SimpleNamespace
from urllib.parse import urlsplit

import numpy as np
import pytest
from browser import chromium  # skips this module where chromium is absent
from PIL import Image, ImageDraw, ImageFilter
from playwright import sync_api

from engine.render import CUBE_FACES, build_mesh, cube_corners, hex_corners
from server.trajectories import read_header
from worker.render import pack_trajectory

CHROMIUM = chromium()

STATIC = Path(__file__).resolve().parents[2] / "server" / "static"
ORIGIN = "http://127.0.0.1:8799"  # nothing listens here: the route answers every request
WIDTH, HEIGHT = 640, 480
VOXEL = 0.01  # m
BLUE, RED = (0.16, 0.47, 0.85, 1.0), (0.90, 0.33, 0.18, 1.0)
SKY = np.array([223, 230, 239])  # the viewer's background, #dfe6ef
TOLERANCE_PX = 2  # the expected outline is eroded and dilated by this much (antialiasing, rasterising)


def import_map() -> str:
    """The dashboard pages' import map (server/static/layout.html), so the module loads as it does there."""
    layout = (STATIC / "layout.html").read_text()
    return re.search(r'<script type="importmap">.*?</script>', layout, re.S).group(0)


PAGE = f"""<!doctype html><html><head><meta charset="utf-8"><link rel="icon" href="data:,">{import_map()}
</head><body style="margin:0"><div style="width:{WIDTH}px;height:{HEIGHT}px">
<canvas id="replay" style="width:100%;height:100%;display:block"></canvas></div></body></html>"""

# Builds the viewer on the payload, turns the camera to (azimuth, elevation) at its fitted distance, the
# MP4's convention, stops following, and draws `frame`; returns the camera and the skin's counts.
SHOW = """async ({ data, azimuth, elevation, frame }) => {
  const { parseTrajectory, Replay } = await import("/static/js/viewer.js");
  const bytes = Uint8Array.from(atob(data), (c) => c.charCodeAt(0));
  const replay = new Replay(document.getElementById("replay"), parseTrajectory(bytes.buffer));
  window.replay = replay;
  replay.pause();
  replay.setFollow(false);
  const t = replay.controls.target;
  const d = replay.camera.position.distanceTo(t);
  const az = (azimuth * Math.PI) / 180, el = (elevation * Math.PI) / 180;
  replay.camera.position.set(t.x + d * Math.cos(el) * Math.cos(az), t.y + d * Math.cos(el) * Math.sin(az),
                             t.z + d * Math.sin(el));
  replay.controls.update();
  replay.seek(frame);
  return window.cameraNow();
}"""
CAMERA = """() => { window.cameraNow = () => ({
  projection: Array.from(window.replay.camera.projectionMatrix.elements),
  view: Array.from(window.replay.camera.matrixWorldInverse.elements),
  faces: window.replay.skin.faces,
  shared: window.replay.skin.shared,
}); }"""


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        # WebGL without a GPU: ANGLE on SwiftShader, Chromium's software rasterizer
        args = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=args)
        yield browser
        browser.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": WIDTH, "height": HEIGHT})
    strays: list[str] = []
    problems: list[str] = []

    def serve(route):
        url = urlsplit(route.request.url)
        file = (STATIC / url.path.removeprefix("/static/")).resolve()
        if url.netloc != urlsplit(ORIGIN).netloc:
            strays.append(route.request.url)
            route.abort()
        elif url.path == "/viewer":
            route.fulfill(body=PAGE, content_type="text/html")
        elif url.path.startswith("/static/") and file.is_relative_to(STATIC) and file.is_file():
            kind = "text/javascript" if file.suffix == ".js" else "application/octet-stream"
            route.fulfill(body=file.read_bytes(), content_type=kind)
        else:
            strays.append(route.request.url)
            route.fulfill(status=404, body="")

    context.route("**/*", serve)
    page = context.new_page()
    page.on("console", lambda m: m.type == "error" and problems.append(f"console error: {m.text}"))
    page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
    page.goto(ORIGIN + "/viewer")
    page.evaluate(CAMERA)
    yield page
    context.close()
    assert strays == [], f"requests the page should not make: {strays}"
    assert problems == []


def payload(positions: np.ndarray, orientations: np.ndarray, voxel_index, voxel_material) -> bytes:
    """A trajectory in the wire format, packed by the worker's packer; the server's check accepts it."""
    scene = SimpleNamespace(voxel_size=VOXEL, floor=False, gravity=0.0, materials=[
        SimpleNamespace(name="blue", color=BLUE), SimpleNamespace(name="red", color=RED)])
    recorded = {"times": np.arange(len(positions)) / 30.0, "positions": positions, "orientations": orientations,
                "voxel_index": voxel_index, "voxel_material": voxel_material, "status": "ok"}
    data = pack_trajectory(scene, recorded, 30.0, len(positions) / 30.0)
    read_header(data)
    return data


def show(page, data: bytes, frame: float = 0, azimuth: float = -90.0, elevation: float = 0.0) -> dict:
    """Draws `data` at `frame`; returns the camera ({projection, view} column-major 4x4) and skin counts."""
    encoded = base64.b64encode(data).decode()
    return page.evaluate(SHOW, {"data": encoded, "azimuth": azimuth, "elevation": elevation, "frame": frame})


def seek(page, frame: float) -> dict:
    return page.evaluate(f"window.replay.seek({frame}); window.cameraNow()")


def screenshot(page) -> np.ndarray:
    shot = page.locator("#replay").screenshot()
    return np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"), dtype=np.int16)


def sky_mask(pixels: np.ndarray) -> np.ndarray:
    """Where the plain background shows (within 8 of the sky per channel)."""
    return np.abs(pixels - SKY).max(axis=2) <= 8


def project(camera: dict, points: np.ndarray) -> np.ndarray:
    """Pixel coordinates (..., 2) of world points (..., 3) through the page's camera."""
    matrix = np.array(camera["projection"]).reshape(4, 4).T @ np.array(camera["view"]).reshape(4, 4).T
    clip = np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1) @ matrix.T
    ndc = clip[..., :2] / clip[..., 3:4]
    return np.stack([(ndc[..., 0] + 1) / 2 * WIDTH, (1 - ndc[..., 1]) / 2 * HEIGHT], axis=-1)


def outline(camera: dict, quads: np.ndarray) -> np.ndarray:
    """The (H, W) bool mask that projected quads (F, 4, 3) cover: a closed surface's outline."""
    image = Image.new("L", (WIDTH, HEIGHT), 0)
    draw = ImageDraw.Draw(image)
    for quad in project(camera, quads):
        draw.polygon([tuple(p) for p in quad], fill=255)
    return np.asarray(image) > 0


def grown(mask: np.ndarray, px: int) -> np.ndarray:
    """`mask` dilated (px > 0) or eroded (px < 0) by |px| pixels."""
    image = Image.fromarray(mask.astype(np.uint8) * 255)
    size = 2 * abs(px) + 1
    image = image.filter(ImageFilter.MaxFilter(size) if px > 0 else ImageFilter.MinFilter(size))
    return np.asarray(image) > 0


def render_skin(positions: np.ndarray, orientations: np.ndarray, ijk: np.ndarray) -> np.ndarray:
    """The MP4 renderer's surface of one frame: (F, 4, 3) exposed-face quads of shared, averaged corners."""
    mesh = build_mesh(len(ijk), ijk)
    corners = hex_corners(cube_corners(positions, orientations, VOXEL), mesh)
    return corners[mesh.faces[:, 0][:, None], CUBE_FACES[mesh.faces[:, 1]]]


def about_y(angle: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions (w, x, y, z) turning by `angle` (n,) radians about +y."""
    return np.stack([np.cos(angle / 2), 0 * angle, np.sin(angle / 2), 0 * angle], axis=-1)


def bent_beam() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An 8 x 1 x 2 beam bent up into an arc of 1.6 rad, each voxel turned with the arc: rigid cubes
    open wedges along its stretched bottom and overlap along its top."""
    ijk = np.array([(i, 0, k) for i in range(8) for k in range(2)])
    radius = 8 * VOXEL / 1.6  # of the neutral line, between the layers; the centre above the beam
    alpha = (ijk[:, 0] - 3.5) / 8 * 1.6
    inward = np.stack([-np.sin(alpha), 0 * alpha, np.cos(alpha)], axis=-1)
    neutral = np.stack([radius * np.sin(alpha), 0 * alpha, radius * (1 - np.cos(alpha))], axis=-1)
    positions = neutral + (ijk[:, 2:3] - 0.5) * VOXEL * inward
    return positions, about_y(-alpha), ijk  # turning by -alpha about y takes local x along the arc


def sheared_block() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 6 x 1 x 3 block in simple shear (x += 0.6 z), each voxel turned by the shear's rotation (0.3 rad
    about y): rigid cubes open a gap between the layers."""
    ijk = np.array([(i, 0, k) for i in range(6) for k in range(3)])
    positions = ijk * VOXEL + np.stack([0.6 * ijk[:, 2] * VOXEL, 0 * ijk[:, 0], 0 * ijk[:, 0]], axis=-1)
    return positions.astype(float), about_y(np.full(len(ijk), 0.3)), ijk


BODIES = {"bent beam": bent_beam, "sheared block": sheared_block}


def body_payload(body, voxel_index=None) -> tuple[bytes, np.ndarray]:
    """One frame of a body, voxels alternating in material along x; returns (payload, the MP4's quads)."""
    positions, orientations, ijk = body()
    material = 1 + ijk[:, 0] % 2
    index = ijk if voxel_index is None else voxel_index
    return payload(positions[None], orientations[None], index, material), render_skin(positions, orientations, ijk)


@pytest.mark.parametrize("name", BODIES)
def test_a_deformed_body_is_one_closed_skin_as_the_mp4_draws_it(page, name):
    data, quads = body_payload(BODIES[name])
    camera = show(page, data)
    ijk = BODIES[name]()[2]
    assert camera["shared"] is True
    assert camera["faces"] == len(build_mesh(len(ijk), ijk).faces)  # the exposed faces only
    sky = sky_mask(screenshot(page))
    expected = outline(camera, quads)
    assert expected.sum() > 20_000, "the body should fill much of the view"
    holes = int((sky & grown(expected, -TOLERANCE_PX)).sum())
    assert holes == 0, f"{holes} sky pixels inside the {name}'s outline: the skin has gaps"
    stray = int((~sky & ~grown(expected, TOLERANCE_PX)).sum())
    assert stray == 0, f"{stray} body pixels outside the {name}'s outline: the corners are misplaced"


@pytest.mark.parametrize("name", BODIES)
def test_a_payload_off_the_lattice_still_draws_as_loose_cubes(page, name):
    positions = BODIES[name]()[0]
    one_cell = [[0, 0, 0]] * len(positions)  # a voxel_index the server accepts (its length is right)
    data, quads = body_payload(BODIES[name], voxel_index=one_cell)
    camera = show(page, data)
    assert camera["shared"] is False and camera["faces"] == 6 * len(positions)
    sky = sky_mask(screenshot(page))
    inside = grown(outline(camera, quads), -TOLERANCE_PX)
    assert (~sky & inside).sum() > 0.8 * inside.sum(), "the cubes should cover most of the body"
    gaps = int((sky & inside).sum())
    assert gaps > 100, f"rigid cubes should open gaps where the skin closes them; {gaps} sky pixels"


def stretched_bar() -> tuple[bytes, list[float]]:
    """A 6 x 1 x 1 bar (2 blue voxels, then 4 red) at rest in frame 0 and stretched 1.5 times about its middle
    in frame 1; returns the payload and the centre spacing (in voxels) of frames 0, 0.5 and 1."""
    ijk = np.array([(i, 0, 0) for i in range(6)])
    spacings = [1.0, 1.25, 1.5]
    positions = np.zeros((2, 6, 3))
    for f, spacing in enumerate(spacings[::2]):
        positions[f, :, 0] = (ijk[:, 0] - 2.5) * spacing * VOXEL
    orientations = np.broadcast_to(np.array([1.0, 0, 0, 0]), (2, 6, 4))
    return payload(positions, orientations, ijk, np.array([1, 1, 2, 2, 2, 2])), spacings


def test_a_stretched_bar_spans_its_stretched_length_frame_by_frame(page):
    data, spacings = stretched_bar()
    camera = show(page, data)
    buffers = "() => [window.replay.skin.mesh.geometry.attributes.position, window.replay.skin.position.array]"
    page.evaluate(f"window.firstBuffers = ({buffers})()")
    h = VOXEL / 2
    for frame, spacing in zip([0, 0.5, 1], spacings, strict=True):
        camera = seek(page, frame)
        pixels = screenshot(page)
        body = ~sky_mask(pixels)
        end = 2.5 * spacing * VOXEL + h  # the skin's ends: the end voxels' outer faces
        box = np.array([(x, y, z) for x in (-end, end) for y in (-h, h) for z in (-h, h)])
        corners = project(camera, box)
        rows, cols = np.nonzero(body)
        drawn = np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1])
        want = np.concatenate([corners.min(axis=0), corners.max(axis=0)])
        assert np.abs(drawn - want).max() <= 1.5, f"frame {frame}: drawn box {drawn}, expected {want.round(1)}"
        inside = np.zeros_like(body)
        lo, hi = np.ceil(want[:2]).astype(int) + TOLERANCE_PX, np.floor(want[2:]).astype(int) - TOLERANCE_PX
        inside[lo[1]:hi[1], lo[0]:hi[0]] = True
        assert body[inside].all(), f"frame {frame}: {int((~body & inside).sum())} sky pixels inside the bar"
        row = pixels[int((lo[1] + hi[1]) / 2)].astype(int)
        blue = np.flatnonzero(row[:, 2] > row[:, 0] + 60)
        red = np.flatnonzero(row[:, 0] > row[:, 2] + 60)
        assert len(blue) > 20 and len(red) > 20, f"frame {frame}: the bar should be blue, then red"
        # The materials meet at the corner that voxels 1 and 2 share, midway between their centres.
        meet = project(camera, np.array([-1.0 * spacing * VOXEL, -h, 0.0]))[0]
        assert blue.max() < red.min() and abs((blue.max() + 1 + red.min()) / 2 - meet) <= 1.5, (
            f"frame {frame}: blue ends at {blue.max()}, red starts at {red.min()}, they should meet at {meet:.1f}")
    same = page.evaluate(f"(() => {{ const [a, b] = ({buffers})(); "
                         "return a === window.firstBuffers[0] && b === window.firstBuffers[1]; })()")
    assert same, "the skin's buffers should be made once and updated in place"
