"""Provides the VXA/VXC/VXD reader and writer (VoxCAD, evosoro and voxcraft-sim dialects) and load_scene."""

from __future__ import annotations

import base64
import binascii
import copy
import dataclasses
import os
import re
import xml.etree.ElementTree as ET
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from engine.errors import SceneError
from engine.materials import Material
from engine.mathtree import MathTree, first_stop_time, parse_math_tree
from engine.scene import (
    DOF_ALL,
    MAX_GRID_CELLS,
    VOXEL_SIZE_RANGE,
    Actuation,
    BoundaryCondition,
    Box,
    FractionBox,
    Scene,
)

VOXCRAFT_STEP_CAP = 1_000_000  # voxcraft-sim stops every simulation after this many steps
DEFAULT_DAMPING = (0.1, 1.0, 1.0)  # BondDampingZ, ColDampingZ, SlowDampingZ when an entry is missing
STOP_VARIABLES = frozenset({"t", "x", "y", "z"})
_MODELS = {0: "linear", 1: "linear_failure", 2: "bilinear", 3: "data"}
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_INF = float("inf")
MAX_FILE_BYTES = 1 << 30  # a VXA of MAX_GRID_CELLS voxels with a PhaseOffset is about 200 MB
MAX_XML_DEPTH = 256  # elements nested deeper than this are refused (real files nest under 20)


@dataclass
class VxaInfo:
    """What a VXA file says that Scene has no field for (kept so that callers can inspect it)."""

    version: str = "1.0"
    dialect: str = "1.0"  # "1.0" VoxCAD/evosoro, "1.1" voxcraft-sim
    compression: str = "ASCII_READABLE"
    col_system: int | None = None
    collision_horizon: float | None = None
    temp_base: float | None = None
    poissons_ratio: tuple[float, ...] = ()  # as written in the palette, before VolumeEffectsEnabled
    fitness_function: MathTree | None = None
    record_step_size: float | None = None
    voxel_fields: dict[str, np.ndarray] = field(default_factory=dict)  # other per-voxel layers


def parse_number(text: str | None, path: str) -> float:
    """Parses a number like C `atof` does for well-formed input, never consulting the locale.

    Args:
        text: the element text, e.g. "1e+007", " 0.9 ", "500e+006".
        path: the element path, for the error message.

    Raises:
        SceneError: the text is not a decimal number with a '.' point.
    """
    s = (text or "").strip()
    if not _NUMBER.fullmatch(s):
        raise SceneError(f"{path}: {_clip(s)!r} is not a number")
    value = float(s)
    if value in (_INF, -_INF):
        raise SceneError(f"{path}: {_clip(s)} is out of the range of a double")
    return value


def _clip(s: str, n: int = 40) -> str:
    """A long text cut for a message."""
    return s if len(s) <= n else f"{s[:n]}... ({len(s):,} characters)"


class _Node:
    """An XML element plus its element path, with typed look-ups of child values."""

    def __init__(self, el: ET.Element, path: str):
        self.el, self.path = el, path

    def child(self, tag: str) -> _Node | None:
        el = self.el.find(tag)
        return None if el is None else _Node(el, f"{self.path}/{tag}")

    def sub(self, tag: str) -> _Node:
        """Returns the child, or an empty stand-in so that every look-up takes its default."""
        return self.child(tag) or _Node(ET.Element(tag), f"{self.path}/{tag}")

    def children(self, tag: str) -> list[_Node]:
        return [_Node(el, f"{self.path}/{tag}[{i}]") for i, el in enumerate(self.el.findall(tag), 1)]

    def has(self, tag: str) -> bool:
        return self.el.find(tag) is not None

    def text(self, tag: str, default: str) -> str:
        el = self.el.find(tag)
        return default if el is None or el.text is None else el.text.strip()

    def num(self, tag: str, default: float) -> float:
        el = self.el.find(tag)
        return default if el is None else parse_number(el.text, f"{self.path}/{tag}")

    def int(self, tag: str, default: int) -> int:
        v = self.num(tag, default)
        if v != int(v):
            raise SceneError(f"{self.path}/{tag}: {v!r} is not an integer")
        return int(v)

    def flag(self, tag: str, default: bool) -> bool:
        el = self.el.find(tag)
        if el is None:
            return default
        s = (el.text or "").strip().lower()
        if s in ("true", "false"):
            return s == "true"
        return parse_number(s, f"{self.path}/{tag}") != 0


@dataclass
class _Ctx:
    dialect: str
    warnings: list[str]
    info: VxaInfo

    def warn(self, line: str) -> None:
        self.warnings.append(line)


# ---------------------------------------------------------------------------------------------------
# Public reading API


def read_vxa(path, vxd=None) -> Scene:
    """Reads a VXA (1.0 or 1.1) or bare VXC file, optionally overlaid with voxcraft VXD files.

    Args:
        path: the .vxa or .vxc file.
        vxd: a .vxd path or a list of them, applied in order; each direct child with a
            `replace="VXA.path.to.Node"` attribute replaces that subtree of the base.

    Returns:
        The validated Scene; settings voxevo does not model are listed in `scene.warnings`.

    Raises:
        SceneError: one line naming the problem and where.
    """
    return read_vxa_info(path, vxd)[0]


def read_vxa_info(path, vxd=None) -> tuple[Scene, VxaInfo]:
    """Like read_vxa, but also returns the VxaInfo of settings Scene has no field for."""
    path = Path(path)
    vxds = [] if vxd is None else [vxd] if isinstance(vxd, (str, Path)) else list(vxd)
    texts = [_read_bytes(Path(p)) for p in vxds]
    return parse_vxa_info(_read_bytes(path), texts, source=str(path), vxd_sources=[str(p) for p in vxds])


def parse_vxa(text, vxd_texts=(), source: str = "<string>") -> Scene:
    """Parses VXA/VXC text (str or bytes); see read_vxa."""
    return parse_vxa_info(text, vxd_texts, source)[0]


def parse_vxa_info(text, vxd_texts=(), source: str = "<string>", vxd_sources=None) -> tuple[Scene, VxaInfo]:
    """Parses VXA/VXC text plus VXD overlay texts; returns (Scene, VxaInfo). See read_vxa."""
    vxd_texts = list(vxd_texts)
    names = list(vxd_sources or [f"{source} (vxd {i + 1})" for i in range(len(vxd_texts))])
    root = _parse_xml(text, source)
    for vxd_text, name in zip(vxd_texts, names, strict=True):
        overlay = _parse_xml(vxd_text, name)
        try:
            _apply_vxd(root, overlay)
        except SceneError as exc:
            raise SceneError(f"{name}: {exc}") from None
    try:
        return _build_scene(root, Path(source).stem or "scene")
    except SceneError as exc:
        raise SceneError(f"{source}: {exc}") from None


def _read_bytes(path: Path) -> bytes:
    try:
        with path.open("rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size > MAX_FILE_BYTES:
                raise SceneError(f"{path}: {size:,} bytes is over the limit of {MAX_FILE_BYTES:,} "
                                 "for a scene file")
            return f.read(MAX_FILE_BYTES + 1)
    except IsADirectoryError:
        raise SceneError(f"{path}: is a directory, not a scene file") from None
    except OSError as exc:
        raise SceneError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _parse_xml(text, source: str) -> ET.Element:
    """Parses XML text (str or bytes), refusing elements nested deeper than MAX_XML_DEPTH before the
    reader's recursive walks see them."""
    parser = ET.XMLPullParser(events=("start", "end"))
    stack: list[str] = []
    roots: list[ET.Element] = []
    chunk = 1 << 16
    try:
        for i in range(0, len(text), chunk):
            parser.feed(text[i:i + chunk])
            _track_depth(parser, stack, roots, source)
        parser.close()
        _track_depth(parser, stack, roots, source)
    except ET.ParseError as exc:
        line, col = getattr(exc, "position", ("?", "?"))
        raise SceneError(f"{source}:{line}: malformed XML: {_not_utf8(text, line, col) or exc}") from None
    except SceneError:
        raise
    except (LookupError, ValueError) as exc:  # an encoding declaration Python cannot decode
        raise SceneError(f"{source}: cannot decode the XML ({exc})") from None
    return roots[0]


def _track_depth(parser: ET.XMLPullParser, stack: list[str], roots: list[ET.Element], source: str) -> None:
    for event, el in parser.read_events():
        if event == "end":
            stack.pop()
            continue
        if not stack:
            roots.append(el)
        stack.append(el.tag)
        if len(stack) > MAX_XML_DEPTH:
            path = "/".join(stack[:4])
            raise SceneError(f"{source}: <{el.tag}> is nested {len(stack)} elements deep under {path}/..., "
                             f"deeper than the limit of {MAX_XML_DEPTH}")


def _not_utf8(text, line, col) -> str | None:
    """Names the byte when a parse error comes from a file that is not UTF-8 and declares no encoding."""
    if not isinstance(text, bytes) or re.match(rb"\s*<\?xml[^>]*encoding=", text[:200]):
        return None
    try:
        text.decode("utf-8")
    except UnicodeDecodeError as exc:
        return (f"the file is not UTF-8 (byte 0x{text[exc.start]:02x} at offset {exc.start}) and declares "
                "no other encoding in <?xml ... encoding=...?>")
    return None


def _apply_vxd(root: ET.Element, vxd: ET.Element) -> None:
    """Replaces the subtrees of `root` named by the `replace` attributes of the VXD's children."""
    if vxd.tag != "VXD":
        raise SceneError(f"unknown VXD root <{vxd.tag}> (expected VXD)")
    for child in vxd:
        target = child.get("replace")
        if target is None:
            continue
        parts = target.split(".")
        if len(parts) < 2 or parts[0] != root.tag:
            raise SceneError(f"<{child.tag} replace={target!r}>: the path must start with '{root.tag}.'")
        parent = root
        for tag in parts[1:-1]:
            found = parent.find(tag)
            parent = found if found is not None else ET.SubElement(parent, tag)
        new = copy.deepcopy(child)
        new.tag = parts[-1]
        new.attrib.pop("replace", None)
        old = parent.find(parts[-1])
        if old is None:
            parent.append(new)
        else:
            parent[list(parent).index(old)] = new


# ---------------------------------------------------------------------------------------------------
# Building the Scene


def _build_scene(root: ET.Element, name: str) -> tuple[Scene, VxaInfo]:
    if root.tag in ("VXC", "DMF"):
        sim, env, vxc, info = None, None, _Node(root, root.tag), VxaInfo(version="", dialect="1.0")
    elif root.tag == "VXA":
        info = _version_info(root)
        top = _Node(root, "VXA")
        sim, env, vxc = top.child("Simulator"), top.child("Environment"), top.child("VXC") or top.child("DMF")
        if vxc is None:
            raise SceneError("VXA/VXC: missing (the file has no structure)")
    else:
        raise SceneError(f"unknown root element <{root.tag}> (expected VXA, VXC or DMF)")
    ctx = _Ctx(info.dialect, [], info)
    if info.version and info.version not in ("1.0", "1.1") and info.dialect == "1.1":
        ctx.warn(f"VXA: Version {info.version} is newer than 1.1; read as voxcraft-sim 1.1")
    sim_n = sim or _Node(ET.Element("Simulator"), "VXA/Simulator")
    materials = _read_palette(ctx, vxc, sim_n, sim is not None)
    grid, phase = _read_structure(ctx, vxc, len(materials))
    actuation, period = _read_thermal(ctx, env, sim_n)
    gravity, floor = _read_gravity(ctx, env)
    stop_time, stop_steps, formula = _read_stop(ctx, sim_n, period)
    scene = Scene(
        grid=grid, materials=materials, voxel_size=_read_lattice(vxc), gravity=gravity, floor=floor,
        collisions=_read_collisions(ctx, sim_n), actuation=actuation, phase_offset=phase,
        boundary_conditions=_read_bcs(ctx, env, grid), dt_frac=_read_dt_frac(sim_n), dt_rule=_read_dt_rule(sim_n),
        stop_time=stop_time, stop_steps=stop_steps, stop_formula=formula, name=name, warnings=ctx.warnings,
        volume_effects=sim_n.sub("Features").flag("VolumeEffectsEnabled", False),
    )
    _warn_unmodelled(ctx, root)
    return scene.validate(), info


def _version_info(root: ET.Element) -> VxaInfo:
    version = (root.get("Version") or "1.0").strip()
    try:
        newer = tuple(int(p) for p in version.split(".")) >= (1, 1)
    except ValueError:
        raise SceneError(f"VXA: Version attribute {version!r} is not a version number") from None
    return VxaInfo(version=version, dialect="1.1" if newer else "1.0")


def _read_lattice(vxc: _Node) -> float:
    size = vxc.sub("Lattice").num("Lattice_Dim", 0.001)
    if not size > 0:
        raise SceneError(f"{vxc.path}/Lattice/Lattice_Dim: {size!r} must be > 0")
    lo, hi = VOXEL_SIZE_RANGE
    if not lo <= size <= hi:
        raise SceneError(f"{vxc.path}/Lattice/Lattice_Dim: {size!r} m is outside the range "
                         f"[{lo:g}, {hi:g}] m the engine accepts")
    return size


def _read_dt_frac(sim: _Node) -> float:
    """DtFrac: the fraction of VoxCAD's recommended step (the reference rule) the file runs at.

    A file voxevo wrote for a scene on its safe rule also holds VoxevoDtRule and VoxevoDtFrac (the
    safe rule's fraction; DtFrac then says the same step as a fraction of the recommended one, for
    VoxCAD): voxevo reads those, so the step is bit for bit the one the scene had.
    """
    integ = sim.sub("Integration")
    tag = "VoxevoDtFrac" if integ.has("VoxevoDtRule") and integ.has("VoxevoDtFrac") else "DtFrac"
    dt_frac = integ.num(tag, 0.9)
    if not dt_frac > 0:
        raise SceneError(f"{integ.path}/{tag}: {dt_frac!r} must be > 0")
    return dt_frac


def _read_dt_rule(sim: _Node) -> str:
    """The rule DtFrac applies to: "reference" (VoxCAD's recommended step), unless voxevo wrote the
    file for a scene on its safe rule (VoxevoDtRule)."""
    integ = sim.sub("Integration")
    rule = integ.text("VoxevoDtRule", "reference")
    if rule not in ("safe", "reference"):
        raise SceneError(f"{integ.path}/VoxevoDtRule: {rule!r} must be 'safe' or 'reference'")
    return rule


def _read_damping(ctx: _Ctx, sim: _Node, has_sim: bool) -> tuple[float, float, float]:
    damping = sim.child("Damping")
    if damping is None:
        if ctx.dialect == "1.1" and has_sim:
            ctx.warn(f"{sim.path}/Damping: absent; voxcraft-sim leaves damping uninitialised, "
                     f"voxevo uses BondDampingZ/ColDampingZ/SlowDampingZ = {DEFAULT_DAMPING}")
            return DEFAULT_DAMPING
        # no Damping element: evosoro's simulator keeps its CVX_Sim constructor's values, SlowDampingZ
        # 0.001 (its reader's 1.0 is for an entry missing inside the element); its voxelyzeMain runs a file
        # without the element bit for bit as with BondDampingZ 0.1, ColDampingZ 1, SlowDampingZ 0.001
        return DEFAULT_DAMPING[0], DEFAULT_DAMPING[1], 0.001
    values = []
    for tag, default in zip(("BondDampingZ", "ColDampingZ", "SlowDampingZ"), DEFAULT_DAMPING, strict=True):
        v = damping.num(tag, default)
        if v < 0:
            raise SceneError(f"{damping.path}/{tag}: {v!r} must be >= 0")
        values.append(v)
    return values[0], values[1], values[2]


# ---------------------------------------------------------------------------------------------------
# Palette


def _read_palette(ctx: _Ctx, vxc: _Node, sim: _Node, has_sim: bool) -> list[Material]:
    """Reads the palette in order (material index = position; the ID attribute is ignored)."""
    zeta_int, zeta_col, zeta_glob = _read_damping(ctx, sim, has_sim)
    volume = sim.sub("Features").flag("VolumeEffectsEnabled", False)
    # voxevo's own exports of a scene with nu but no volume effects: nu stays in the beams' shear
    # modulus, as in the scene (other tools read such a file with nu = 0)
    keep_nu = volume or sim.sub("Features").flag("VoxevoPoissonInShear", False)
    materials, nus = [], []
    for node in vxc.sub("Palette").children("Material"):
        fields = _read_material(ctx, node)
        nus.append(fields["poissons_ratio"])
        if not keep_nu:
            fields["poissons_ratio"] = 0.0
        materials.append(Material(zeta_internal=zeta_int, zeta_collision=zeta_col, zeta_global=zeta_glob,
                                  **fields))
    ctx.info.poissons_ratio = tuple(nus)
    if not keep_nu and any(nu != 0 for nu in nus):
        ctx.warn(f"{sim.path}/Features/VolumeEffectsEnabled: off, so Poissons_Ratio "
                 f"{sorted(set(nus))} is read as 0 (VoxCAD and voxcraft-sim ignore it without "
                 "volume effects)")
    elif volume:
        ctx.warn(f"{sim.path}/Features/VolumeEffectsEnabled: 1; voxevo simulates Poisson effects as "
                 "Voxelyze 0.9 does (physics.md 11.3), which VoxCAD/voxcraft-sim do not match exactly")
    return materials


def _read_material(ctx: _Ctx, node: _Node) -> dict:
    name = node.text("Name", "Default")
    where = f"{node.path} '{name}'"
    mech = node.sub("Mechanical")
    mat_type = node.int("MatType", 0)
    if mat_type != 0:
        ctx.warn(f"{node.path}/MatType ('{name}'): {mat_type} (internal, file or dither material) "
                 "is read as a single material")
    fields = {
        "name": name,
        "youngs_modulus": mech.num("Elastic_Mod", 0.0),
        "density": mech.num("Density", 0.0),
        "poissons_ratio": mech.num("Poissons_Ratio", 0.0),
        "cte": mech.num("CTE", 0.0),
        "temp_phase": mech.num("MaterialTempPhase", 0.0),
        "mu_static": mech.num("uStatic", 0.0),
        "mu_kinetic": mech.num("uDynamic", 0.0),
        "color": _read_color(node.sub("Display")),
    }
    for key, tag in (("youngs_modulus", "Elastic_Mod"), ("density", "Density")):
        if not fields[key] > 0:
            raise SceneError(f"{where}: {tag} = {fields[key]!r} must be > 0")
    fields.update(_read_model(ctx, mech, where, fields["youngs_modulus"]))
    return fields


def _read_color(display: _Node) -> tuple[float, float, float, float]:
    defaults = (("Red", 0.5), ("Green", 0.5), ("Blue", 0.5), ("Alpha", 1.0))
    return tuple(display.num(tag, d) for tag, d in defaults)


def _read_model(ctx: _Ctx, mech: _Node, where: str, modulus: float) -> dict:
    """Maps MatModel (0 linear, 1 + failure, 2 bilinear, 3 data curve) onto Material fields."""
    code = mech.int("MatModel", 0)
    if code not in _MODELS:
        raise SceneError(f"{mech.path}/MatModel: {code} is not one of 0, 1, 2, 3")
    out: dict = {"model": _MODELS[code]}
    if code == 0:
        return out
    if code == 2:
        out["plastic_modulus"] = mech.num("Plastic_Mod", 0.0)
        out["yield_stress"] = mech.num("Yield_Stress", 0.0)
    if code == 3:
        # VoxCAD (ValidateSSData) and Voxelyze (setModel): E is the curve's first slope and the
        # material fails at the curve's last point, whatever Elastic_Mod and Fail_* say
        out["strain_data"], out["stress_data"] = _read_ss_data(mech)
        pts = [(e, s) for e, s in zip(out["strain_data"], out["stress_data"], strict=True) if (e, s) != (0.0, 0.0)]
        if pts and pts[0][0] > 0:
            slope = pts[0][1] / pts[0][0]
            if abs(slope - modulus) > 1e-6 * abs(slope):
                ctx.warn(f"{mech.path}/Elastic_Mod ({where.split(' ', 1)[1]}): {modulus!r} differs from the "
                         f"data curve's first slope {slope:.9g}; the slope is used, as VoxCAD and Voxelyze do")
            out["youngs_modulus"] = slope
            out["fail_stress"] = pts[-1][1]
        return out
    by_strain = mech.int("FailModel", 0) == 1
    fail = mech.num("Fail_Strain", 0.0) if by_strain else mech.num("Fail_Stress", 0.0)
    if fail > 0:
        out["fail_stress"] = _stress_at(out, modulus, fail) if by_strain else fail
    elif code == 1:
        ctx.warn(f"{mech.path}/MatModel ({where.split(' ', 1)[1]}): 1 (linear with failure) without a positive "
                 "Fail_Stress or Fail_Strain; read as linear without failure (voxcraft-sim rejects the failure)")
        out["model"] = "linear"
    return out


def _stress_at(model: dict, modulus: float, strain: float) -> float:
    """Stress at a failure strain, for FailModel 1 (the thresholds are stored as stress)."""
    if model["model"] == "bilinear" and modulus > 0 and strain > model["yield_stress"] / modulus:
        eps_y = model["yield_stress"] / modulus
        return model["yield_stress"] + model["plastic_modulus"] * (strain - eps_y)
    if model["model"] == "data" and model["strain_data"]:
        return float(np.interp(strain, model["strain_data"], model["stress_data"]))
    return modulus * strain


def _read_ss_data(mech: _Node) -> tuple[tuple[float, ...], tuple[float, ...]]:
    ss = mech.sub("SSData")
    n = ss.int("NumDataPts", 0)
    series = []
    for group, prefix in (("StrainData", "Strain"), ("StressData", "Stress")):
        node = ss.sub(group)
        values = tuple(parse_number(el.text, f"{node.path}/{el.tag}")
                       for el in node.el if el.tag.startswith(prefix))
        if len(values) != n:
            raise SceneError(f"{node.path}: {len(values)} values, NumDataPts says {n}")
        series.append(values)
    return series[0], series[1]


# ---------------------------------------------------------------------------------------------------
# Structure


def _read_structure(ctx: _Ctx, vxc: _Node, n_materials: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Decodes Structure/Data into an (X, Y, Z) grid, plus the PhaseOffset layers if any."""
    st = vxc.child("Structure")
    if st is None:
        raise SceneError(f"{vxc.path}/Structure: missing, the structure is empty")
    shape = tuple(st.int(tag, 1) for tag in ("X_Voxels", "Y_Voxels", "Z_Voxels"))
    if min(shape) <= 0:
        raise SceneError(f"{st.path}: the structure is empty (X, Y, Z voxels = {shape})")
    _check_grid_size(st, shape)
    compression = (st.el.get("Compression") or "").strip()
    if compression not in ("ASCII_READABLE", "BASE64", "ZLIB", "QT_ZLIB", "RAW_DATA"):
        ctx.warn(f"{st.path}: Compression={compression!r} is not recognised; decoded as BASE64 like VoxCAD")
    ctx.info.compression = compression
    data = st.child("Data")
    if data is None:
        raise SceneError(f"{st.path}/Data: missing, the structure is empty")
    layers = _layer_texts(data)
    x, y, z = shape
    if len(layers) != z:
        raise SceneError(f"{data.path}: {len(layers)} Layer elements, Z_Voxels says {z}")
    grid = np.zeros(shape, dtype=np.int64)
    for k, (path, text) in enumerate(layers):
        values = _decode_layer(text, compression, path, x * y)
        if values.size != x * y:
            raise SceneError(f"{path}: expected {x * y} entries (X_Voxels*Y_Voxels = {x}*{y}), "
                             f"got {values.size}")
        _check_indices(values, n_materials, x, path, k)
        grid[:, :, k] = values.reshape(y, x).T
    return grid, _read_voxel_fields(ctx, st, grid)


def _check_grid_size(st: _Node, shape: tuple[int, int, int]) -> None:
    """Refuses a grid over MAX_GRID_CELLS before anything of its size is allocated."""
    cells = shape[0] * shape[1] * shape[2]  # Python ints: exact however large
    if cells <= MAX_GRID_CELLS:
        return
    for tag, n in zip(("X_Voxels", "Y_Voxels", "Z_Voxels"), shape, strict=True):
        if n > MAX_GRID_CELLS:
            raise SceneError(f"{st.path}/{tag}: {n:.4g} voxels is over the limit of {MAX_GRID_CELLS:,} cells")
    raise SceneError(f"{st.path}: {shape[0]} x {shape[1]} x {shape[2]} = {cells:,} cells is over the limit "
                     f"of {MAX_GRID_CELLS:,} (the grid alone would take {cells * 8 / 2**30:.3g} GiB)")


def _layer_texts(data: _Node) -> list[tuple[str, str]]:
    layers = data.children("Layer")
    if layers:
        return [(n.path, n.el.text or "") for n in layers]
    # Legacy VXC 0.92: one text blob, a line per layer.
    lines = [ln.strip() for ln in (data.el.text or "").splitlines() if ln.strip()]
    return [(f"{data.path} line {i}", ln) for i, ln in enumerate(lines, 1)]


def _decode_layer(text: str, compression: str, path: str, expected: int) -> np.ndarray:
    """Returns one layer's material indices; ASCII_READABLE stores index + ord('0') per char.

    A ZLIB layer is inflated to at most `expected` + 1 bytes (X_Voxels * Y_Voxels), so a small
    layer that inflates to gigabytes is refused after that many bytes.
    """
    s = text.strip()
    try:
        if compression == "ASCII_READABLE":
            raw = np.frombuffer(s.encode("latin-1"), dtype=np.uint8).astype(np.int64) - ord("0")
            if raw.size and raw.min() < 0:
                bad = s[int(np.argmax(raw < 0))]
                raise SceneError(f"{path}: character {bad!r} is not a material index (ASCII_READABLE)")
            return raw
        if compression == "RAW_DATA":
            return np.frombuffer(s.encode("latin-1"), dtype=np.uint8).astype(np.int64)
        blob = base64.b64decode(s)
        if compression == "ZLIB":
            blob = _inflate(blob, expected, path)
        elif compression == "QT_ZLIB":
            blob = _inflate(blob[4:], expected, path)  # Qt's qCompress puts the length in 4 bytes first
        return np.frombuffer(blob, dtype=np.uint8).astype(np.int64)
    except (binascii.Error, zlib.error, UnicodeEncodeError) as exc:
        raise SceneError(f"{path}: cannot decode {compression or 'BASE64'} layer ({exc})") from None


def _inflate(blob: bytes, expected: int, path: str) -> bytes:
    inflater = zlib.decompressobj()
    out = inflater.decompress(blob, expected + 1)
    if len(out) > expected:
        raise SceneError(f"{path}: the ZLIB layer inflates to more than the {expected:,} bytes "
                         "X_Voxels*Y_Voxels allow (stopped there)")
    if not inflater.eof:
        out += inflater.flush()
        if not inflater.eof:
            raise SceneError(f"{path}: cannot decode ZLIB layer (the compressed data is truncated)")
    return out


def _check_indices(values: np.ndarray, n_materials: int, x_voxels: int, path: str, z: int) -> None:
    bad = np.flatnonzero(values > n_materials)
    if bad.size:
        p = int(bad[0])
        raise SceneError(f"{path} (z={z}): voxel (x={p % x_voxels}, y={p // x_voxels}) uses material "
                         f"{int(values[p])} but the palette has {n_materials}")


def _read_voxel_fields(ctx: _Ctx, st: _Node, grid: np.ndarray) -> np.ndarray | None:
    """Reads per-voxel float layers (siblings of Data); returns the PhaseOffset grid or None."""
    phase = None
    for el in st.el:
        if el.tag in ("X_Voxels", "Y_Voxels", "Z_Voxels", "Data"):
            continue
        path = f"{st.path}/{el.tag}"
        values = _cell_values(_float_list(el, path), grid, path)
        if el.tag == "PhaseOffset":
            phase = values
        else:
            ctx.info.voxel_fields[el.tag] = values
            ctx.warn(f"{path}: per-voxel field not modelled by voxevo, ignored")
    return phase


def _float_list(el: ET.Element, path: str) -> list[float]:
    layers = el.findall("Layer")
    texts = [(f"{path}/Layer[{i}]", e.text or "") for i, e in enumerate(layers, 1)] or [(path, el.text or "")]
    out = []
    for where, text in texts:
        out.extend(parse_number(tok, where) for tok in text.split(",") if tok.strip())
    return out


def _cell_values(values: list[float], grid: np.ndarray, path: str) -> np.ndarray:
    """Places values given one per cell (x fastest) or one per non-empty voxel (data order)."""
    flat_grid = grid.ravel(order="F")  # index = x + X*y + X*Y*z
    filled = np.flatnonzero(flat_grid > 0)
    flat = np.zeros(flat_grid.size)
    if len(values) == flat_grid.size:
        flat[:] = values
    elif len(values) == filled.size:
        flat[filled] = values
    else:
        raise SceneError(f"{path}: {len(values)} values, expected {flat_grid.size} (one per cell) "
                         f"or {filled.size} (one per voxel)")
    return flat.reshape(grid.shape, order="F")


# ---------------------------------------------------------------------------------------------------
# Environment and simulator settings


def _read_gravity(ctx: _Ctx, env: _Node | None) -> tuple[float, bool]:
    """Returns (gravity m/s^2 along -z, floor). voxcraft ignores GravEnabled and defaults on."""
    grav = None if env is None else env.child("Gravity")
    if ctx.dialect == "1.1":
        if grav is None:
            return 9.81, True
        return -grav.num("GravAcc", -9.81), grav.flag("FloorEnabled", True)
    if grav is None:
        return 0.0, False
    g = -grav.num("GravAcc", -9.81) if grav.flag("GravEnabled", False) else 0.0
    return g + 0.0, grav.flag("FloorEnabled", False)


def _read_collisions(ctx: _Ctx, sim: _Node) -> bool:
    col = sim.sub("Collisions")
    ctx.info.col_system = col.int("ColSystem", 3) if col.has("ColSystem") else None
    ctx.info.collision_horizon = col.num("CollisionHorizon", 2.0) if col.has("CollisionHorizon") else None
    if ctx.info.col_system is not None and ctx.info.col_system not in (0, 1, 2, 3):
        ctx.warn(f"{col.path}/ColSystem: {ctx.info.col_system} is not a known collision system; "
                 "voxevo uses its surface-pair scheme")
    if ctx.dialect == "1.1":
        return sim.sub("AttachDetach").flag("EnableCollision", True)
    return col.flag("SelfColEnabled", False)


def _read_thermal(ctx: _Ctx, env: _Node | None, sim: _Node) -> tuple[Actuation | None, float]:
    """Maps Thermal onto Actuation; returns it with TempPeriod (for stop type 3)."""
    th = (env or _Node(ET.Element("Environment"), "VXA/Environment")).sub("Thermal")
    base = th.num("TempBase", 25.0)
    if th.has("TempAmplitude"):
        amplitude = th.num("TempAmplitude", 0.0)
    else:  # legacy TempAmp is absolute: the amplitude is measured from TempBase
        amplitude = th.num("TempAmp", base) - base
    period = th.num("TempPeriod", 0.1)
    ctx.info.temp_base = base
    if not th.flag("TempEnabled", False):
        return None, period
    if not period > 0:
        raise SceneError(f"{th.path}/TempPeriod: {period!r} must be > 0")
    if ctx.dialect == "1.1":
        contraction_only = not sim.flag("EnableExpansion", False)
    else:
        contraction_only = sim.has("EnableExpansion") and not sim.flag("EnableExpansion", True)
    # VoxCAD's clock: T = A sin(2 pi (t / TempPeriod + phase)) in absolute time t, switched on at
    # evosoro's InitCmTime (mid-cycle if it falls there) and 0 (nominal size) before it, as
    # evosoro's CVXS_Voxel scales a voxel only once CurTime >= InitCmTime
    start = sim.sub("StopCondition").num("InitCmTime", 0.0)
    cap = _evosoro_size_cap(ctx, env, sim)
    if th.flag("VaryTempEnabled", False):
        act = Actuation(amplitude=amplitude, period=period, start_time=start,
                        contraction_only=contraction_only, clock="absolute", max_length_factor=cap)
    else:  # a static temperature: the voxels take the amplitude as a constant relative temperature
        act = Actuation(amplitude=0.0, period=period, base=amplitude, start_time=start,
                        contraction_only=contraction_only, clock="absolute", max_length_factor=cap)
    return act, period


def _is_evosoro(sim: _Node) -> bool:
    """Simulator/GA (the fitness-file settings of evosoro's CVX_SimGA) marks a file evosoro wrote or
    reads; VoxCAD and voxcraft-sim neither write nor read it."""
    return sim.has("GA")


def _evosoro_size_cap(ctx: _Ctx, env: _Node | None, sim: _Node) -> float | None:
    """evosoro's cap on a voxel's size, 1 + Environment/GrowthAmplitude (CVXS_Voxel::EulerStep holds
    the scale at its last value once it would rise past (1 + GrowthAmplitude) x nominal; the element
    reads as 0 when absent, so an evosoro file's voxels only shrink). For evosoro files (Simulator/GA)
    and files that give GrowthAmplitude (only evosoro reads it; voxevo's writer puts it there for a
    capped scene); None (no cap, as in VoxCAD and voxcraft-sim) otherwise."""
    if ctx.dialect == "1.1":
        return None
    given = env is not None and env.has("GrowthAmplitude")
    if not (given or _is_evosoro(sim)):
        return None
    growth = env.num("GrowthAmplitude", 0.0) if given else 0.0
    if not 1.0 + growth > 0:
        raise SceneError(f"{env.path}/GrowthAmplitude: {growth!r} caps the voxel size at "
                         f"{1.0 + growth:g} x nominal; it must be > -1")
    return 1.0 + growth


def _read_stop(ctx: _Ctx, sim: _Node, period: float) -> tuple[float | None, int | None, MathTree | None]:
    """Returns (stop_time, stop_steps, stop_formula) from StopCondition (and legacy SimStop)."""
    sc = sim.sub("StopCondition")
    formula = _read_stop_formula(sc)
    formula_time = first_stop_time(formula) if formula and formula.variables() <= {"t"} else None
    if ctx.dialect == "1.1":
        if sc.has("StopConditionType"):
            ctx.warn(f"{sc.path}/StopConditionType: voxcraft-sim stops on StopConditionFormula only; ignored")
        return formula_time, VOXCRAFT_STEP_CAP, formula
    kind, value = sc.int("StopConditionType", 0), sc.num("StopConditionValue", 0.0)
    stop_time = stop_steps = None
    if kind == 1:
        stop_steps = int(value)
        if _is_evosoro(sim):
            # evosoro's loop tests CVX_Sim::StopConditionMet before each step and that stops once
            # CurStepCount > (int)(StopConditionValue + 0.5): N + 1 steps (and not before
            # CurTime > InitCmTime, so at least one step)
            stop_steps = max(int(value + 0.5) + 1, 1)
            start = sc.num("InitCmTime", 0.0)
            if start > 0:
                ctx.warn(f"{sc.path}/StopConditionType: 1 (steps) with InitCmTime {start:g} s: should "
                         f"{stop_steps} steps end before it, evosoro keeps stepping until t > InitCmTime; "
                         f"voxevo stops after {stop_steps}")
    elif kind == 2:
        stop_time = value
    elif kind == 3:
        stop_time = value * period
    elif kind in (4, 5, 6):
        ctx.warn(f"{sc.path}/StopConditionType: {kind} (energy/motion based) is not modelled; "
                 "using a time limit if the file gives one")
    elif kind != 0:
        raise SceneError(f"{sc.path}/StopConditionType: {kind} is not one of 0-6")
    legacy = sim.sub("SimStop")
    if stop_time is None:
        stop_time = formula_time if formula_time is not None else (
            legacy.num("SimStopTime", 0.0) if legacy.has("SimStopTime") else None)
    if stop_steps is None and legacy.has("SimStopStep"):
        stop_steps = legacy.int("SimStopStep", 0)
    return stop_time, stop_steps, formula


def _read_stop_formula(sc: _Node) -> MathTree | None:
    node = sc.child("StopConditionFormula")
    if node is None:
        return None
    tree = parse_math_tree(node.el, node.path, parse_number)
    extra = tree.variables() - STOP_VARIABLES
    if extra:
        raise SceneError(f"{node.path}: uses {sorted(extra)}; a stop formula may use only t, x, y, z")
    return tree


# ---------------------------------------------------------------------------------------------------
# Boundary conditions


def _read_bcs(ctx: _Ctx, env: _Node | None, grid) -> list[BoundaryCondition]:
    """Reads Boundary_Conditions (newer) and Fixed_Regions/Forced_Regions (legacy) FRegions.

    `grid` is the structure (material indices), or just its shape (every cell then counts as a voxel
    when checking that a region selects something).
    """
    if env is None:
        return []
    if isinstance(grid, np.ndarray):
        shape, occupied = grid.shape, grid > 0
    else:
        shape = tuple(int(n) for n in grid)
        occupied = np.ones(shape, dtype=bool)
    out = []
    for group, count_tag in (("Boundary_Conditions", "NumBCs"), ("Fixed_Regions", "NumFixed"),
                             ("Forced_Regions", "NumForced")):
        node = env.child(group)
        if node is None:
            continue
        regions = node.children("FRegion")
        declared = node.int(count_tag, len(regions))
        if declared != len(regions):
            ctx.warn(f"{node.path}/{count_tag}: says {declared} but {len(regions)} FRegion elements follow; "
                     f"reading {min(declared, len(regions))}")
        for region in regions[:declared]:
            bc = _read_fregion(ctx, region, shape)
            if bc is not None:
                _check_region_hits(ctx, region.path, bc, occupied)
                out.append(bc)
    return out


def _check_region_hits(ctx: _Ctx, path: str, bc: BoundaryCondition, occupied: np.ndarray) -> None:
    """Warns about a region that selects no voxel.

    VoxCAD, evosoro and voxcraft-sim run such a file and apply the region to nothing (its force is
    shared by no voxel), so this is a warning, not an error; the region is kept, and has no effect.
    """
    cells = bc.mask(occupied.shape)
    if (cells & occupied).any():
        return
    what = "touches only empty cells" if cells.any() else "touches no voxel of the workspace"
    ctx.warn(f"{path}: the region {what}, so it fixes and loads nothing (as in VoxCAD, which "
             "applies it to no voxel)")


def _read_fregion(ctx: _Ctx, r: _Node, shape: tuple[int, int, int]) -> BoundaryCondition | None:
    if not r.has("PrimType"):
        raise SceneError(f"{r.path}: missing PrimType")
    prim = r.int("PrimType", 0)
    pos = tuple(r.num(t, 0.0) for t in ("X", "Y", "Z"))
    size = tuple(r.num(t, 0.0) for t in ("dX", "dY", "dZ"))
    if prim == 0:
        where = FractionBox(*pos, *size)
    elif prim in (1, 2):
        where = _round_region_mask(prim, pos, size, r.num("Radius", 0.0), shape)
    elif prim == 3:
        ctx.warn(f"{r.path}/PrimType: 3 (mesh region) is not supported; region skipped")
        return None
    else:
        raise SceneError(f"{r.path}/PrimType: {prim} is not one of 0 box, 1 cylinder, 2 sphere, 3 mesh")
    if r.has("DofFixed"):
        fixed = r.int("DofFixed", 0)
        if not 0 <= fixed <= DOF_ALL:
            raise SceneError(f"{r.path}/DofFixed: {fixed} is not a bitmask in 0-63")
    else:
        fixed = DOF_ALL if r.flag("Fixed", False) else 0

    def vec(prefix: str) -> tuple[float, float, float]:
        return tuple(r.num(f"{prefix}{a}", 0.0) for a in "XYZ")

    return BoundaryCondition(where=where, fixed=fixed, displacement=vec("Displace"),
                             rotation=vec("AngDisplace"), force=vec("Force"), torque=vec("Torque"),
                             split=True)


def _round_region_mask(prim: int, pos, size, radius: float, shape) -> np.ndarray:
    """The cells a sphere (2) or cylinder (1) FRegion selects, by the reference tools' rules.

    Worked in lattice pitches (the workspace is n pitches along each axis); `Radius` is a fraction
    of the largest workspace dimension, as `CP_Sphere`/`CP_Cylinder` scale it.
    - sphere (`CP_Sphere::IsTouching`): the voxel centre is nearer than Radius + sqrt(3)/2 to the
      centre (X, Y, Z), i.e. the sphere grown by half the voxel's diagonal;
    - cylinder (`CP_Cylinder::IsTouching`, which is its `IsIn`): axis-aligned only, along the first
      of dX, dY, dZ that is not 0; the voxel centre lies strictly between X and X + dX along it and
      nearer than Radius to the axis line. None of dX, dY, dZ set: no voxel.
    All comparisons strict, to within 1e-9 of a pitch.
    """
    n = np.asarray(shape, dtype=float)
    centres = np.stack(np.meshgrid(*[np.arange(k) + 0.5 for k in shape], indexing="ij"), axis=-1)
    rel = centres - np.asarray(pos, dtype=float) * n
    rad = radius * float(n.max())
    tol = 1e-9
    if prim == 2:
        return np.linalg.norm(rel, axis=-1) < rad + np.sqrt(3.0) / 2.0 - tol
    along = next((a for a in range(3) if size[a] != 0), None)
    if along is None:
        return np.zeros(shape, dtype=bool)
    others = [a for a in range(3) if a != along]
    s = rel[..., along]
    end = size[along] * n[along]
    radial = np.linalg.norm(rel[..., others], axis=-1)
    return (s > tol) & (s < end - tol) & (radial < rad - tol)


# ---------------------------------------------------------------------------------------------------
# Settings read but not modelled

# Element paths (indices dropped) that voxevo reads or deliberately ignores without a warning.
_QUIET = {
    "Simulator/Integration/DtFrac", "Simulator/Integration/VoxevoDtRule", "Simulator/Integration/VoxevoDtFrac",
    "Simulator/Features/VoxevoPoissonInShear",
    "Simulator/Damping", "Simulator/Collisions/SelfColEnabled",
    "Simulator/Collisions/ColSystem", "Simulator/Collisions/CollisionHorizon",
    "Simulator/Features/VolumeEffectsEnabled", "Simulator/Features/FluidDampEnabled",
    "Simulator/Features/EnforceLatticeEnabled", "Simulator/Features/PoissonKickBackEnabled",
    "Simulator/Features/MaxVoxVelLimit", "Simulator/Features/XMixRadius", "Simulator/Features/YMixRadius",
    "Simulator/Features/ZMixRadius", "Simulator/Features/MixRadius", "Simulator/Features/BlendModel",
    "Simulator/Features/PolyExp", "Simulator/SurfMesh", "Simulator/SimStop", "Simulator/RecordHistory",
    "Simulator/StopCondition/StopConditionType", "Simulator/StopCondition/StopConditionValue",
    "Simulator/StopCondition/StopConditionFormula", "Simulator/StopCondition/InitCmTime",
    "Simulator/FitnessFunction", "Simulator/EnableExpansion", "Simulator/AttachDetach/EnableCollision",
    "Simulator/AttachDetach/watchDistance", "Simulator/AttachDetach/boundingRadius",
    "Simulator/AttachDetach/SafetyGuard", "Simulator/AttachDetach/AttachCondition",
    "Environment/Boundary_Conditions", "Environment/Fixed_Regions", "Environment/Forced_Regions",
    "Environment/Gravity/GravEnabled", "Environment/Gravity/GravAcc", "Environment/Gravity/FloorEnabled",
    "Environment/Thermal", "VXC/Lattice/Lattice_Dim", "VXC/Structure", "VXC/Palette/Material/Name",
    "VXC/Palette/Material/MatType", "VXC/Palette/Material/Display", "GPU", "RawPrint",
}
_MECHANICAL_READ = ("MatModel", "Elastic_Mod", "Plastic_Mod", "Yield_Stress", "FailModel", "Fail_Stress",
                    "Fail_Strain", "Density", "Poissons_Ratio", "CTE", "MaterialTempPhase", "uStatic",
                    "uDynamic", "SSData")
_QUIET.update(f"VXC/Palette/Material/Mechanical/{t}" for t in _MECHANICAL_READ)
_QUIET.add("Environment/GrowthAmplitude")  # evosoro's size cap (_evosoro_size_cap)
# Values that mean "nothing to model" for elements whose neutral value is not 0.
_NEUTRAL = {"VXC/Voxel/Vox_Name": "BOX", "VXC/Palette/Material/Mechanical/isMeasured": 1.0}
_NEUTRAL.update({f"VXC/Lattice/{a}_Dim_Adj": 1.0 for a in "XYZ"})
_NEUTRAL.update({f"VXC/Voxel/{a}_Squeeze": 1.0 for a in "XYZ"})


def _warn_unmodelled(ctx: _Ctx, root: ET.Element) -> None:
    """Adds one warning per element that asks for something voxevo does not model."""
    _walk(ctx, root, root.tag, "" if root.tag == "VXA" else "VXC")


def _walk(ctx: _Ctx, el: ET.Element, path: str, key: str) -> None:
    counts: dict[str, int] = {}
    for child in el:
        counts[child.tag] = counts.get(child.tag, 0) + 1
    seen: dict[str, int] = {}
    for child in el:
        seen[child.tag] = seen.get(child.tag, 0) + 1
        label = child.tag if counts[child.tag] == 1 else f"{child.tag}[{seen[child.tag]}]"
        child_path = f"{path}/{label}" if path else label
        child_key = f"{key}/{child.tag}" if key else child.tag
        if child_key == "DMF":
            child_key = "VXC"
        if child_key in _QUIET:
            continue
        if len(child):
            _walk(ctx, child, child_path, child_key)
        elif not _is_neutral(child.text, _NEUTRAL.get(child_key, 0.0)):
            ctx.warn(f"{child_path} = {(child.text or '').strip()!r}: not modelled by voxevo, ignored")


def _is_neutral(text: str | None, neutral) -> bool:
    s = (text or "").strip()
    if not s or s.lower() == "false":
        return True
    if isinstance(neutral, str):
        return s == neutral
    try:
        return parse_number(s, "") == neutral
    except SceneError:
        return False


# ---------------------------------------------------------------------------------------------------
# Writing VXA 1.0


class _XmlOut:
    """Collects indented XML lines."""

    def __init__(self):
        self.lines: list[str] = []
        self.depth = 0

    def open(self, tag: str, **attrs: str) -> None:
        attr = "".join(f" {k}={quoteattr(v)}" for k, v in attrs.items())
        self.lines.append(f"{'  ' * self.depth}<{tag}{attr}>")
        self.depth += 1

    def close(self, tag: str) -> None:
        self.depth -= 1
        self.lines.append(f"{'  ' * self.depth}</{tag}>")

    def leaf(self, tag: str, value) -> None:
        self.lines.append(f"{'  ' * self.depth}<{tag}>{_fmt(value)}</{tag}>")

    def cdata(self, tag: str, text: str) -> None:
        self.lines.append(f"{'  ' * self.depth}<{tag}><![CDATA[{text}]]></{tag}>")

    def leaves(self, tag: str, items: dict) -> None:
        self.open(tag)
        for k, v in items.items():
            self.leaf(k, v)
        self.close(tag)

    def comment(self, text: str) -> None:
        self.lines.append(f"{'  ' * self.depth}<!-- {text.replace('--', '- -')} -->")


def _fmt(value) -> str:
    """Formats a value locale-independently: floats as repr (always a '.'), bools as 0/1."""
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value) + 0.0)
    return escape(str(value))


def write_vxa(scene: Scene, path, strict: bool = False) -> None:
    """Writes a scene as a VXA 1.0 file that VoxCAD and evosoro open; see scene_to_vxa."""
    Path(path).write_text(scene_to_vxa(scene, strict=strict), encoding="utf-8")


def scene_to_vxa(scene: Scene, strict: bool = False) -> str:
    """Returns a scene as VXA 1.0 text (Simulator, Environment, VXC 0.94).

    Args:
        scene: the scene; it is validated first.
        strict: raise when the scene holds something VXA cannot say (materials with different
            damping, an actuation with both a base and an amplitude, a stop formula that is not a
            MathTree). By default those are approximated and listed in XML comments at the top.

    Raises:
        SceneError: the scene is invalid, or (strict) not representable.
    """
    scene = _on_absolute_clock(scene.validate())
    out = _XmlOut()
    out.lines.append('<?xml version="1.0" encoding="UTF-8"?>')
    out.comment("written by voxevo")
    out.open("VXA", Version="1.0")
    lost: list[str] = []
    _write_simulator(out, scene, lost)
    _write_environment(out, scene, lost)
    _write_vxc(out, scene)
    out.close("VXA")
    if lost and strict:
        raise SceneError(f"scene '{scene.name}': cannot be written to VXA exactly: {'; '.join(lost)}")
    for line in lost:
        out.lines.insert(2, f"<!-- voxevo: {line.replace('--', '- -')} -->")
    return "\n".join(out.lines) + "\n"


def _on_absolute_clock(scene: Scene) -> Scene:
    """The scene with its actuation on VoxCAD's absolute clock, which is what a VXA file means.

    A from-start clock (sine at phase 0 at switch-on) is the absolute one with every voxel's phase
    moved back by start_time / period: sin(2 pi ((t - S) / P + phase)) = sin(2 pi (t / P + phase - S / P)).
    Only the fractional part of S / P is subtracted (whole periods change nothing), into the
    per-voxel PhaseOffset that evosoro reads; T is 0 before InitCmTime on both clocks.
    """
    act = scene.actuation
    if act is None or act.clock == "absolute":
        return scene
    absolute = dataclasses.replace(act, clock="absolute")
    periods = act.start_time / act.period
    shift = periods - np.floor(periods)
    if act.amplitude == 0 or shift == 0:  # a static temperature, or whole periods: nothing to move
        return dataclasses.replace(scene, actuation=absolute)
    grid = np.asarray(scene.grid)
    phase = np.zeros(grid.shape) if scene.phase_offset is None else np.asarray(scene.phase_offset, float)
    return dataclasses.replace(scene, actuation=absolute, phase_offset=phase - shift)


def _time_step_fields(scene: Scene) -> dict:
    """Integration: DtFrac is a fraction of VoxCAD's recommended step (voxevo's reference rule).

    A scene on voxevo's safe rule gets the DtFrac that gives its own step in VoxCAD, plus
    VoxevoDtRule/VoxevoDtFrac, which voxevo reads back so that its step is exactly the scene's.
    """
    fields = {"Integrator": 0, "DtFrac": float(scene.dt_frac)}
    if scene.dt_rule == "reference":
        return fields
    # the step as build_model sets it, from the same NumPy helpers (no Numba: the service exports too)
    from engine.builder import _link_materials, _voxels_and_links, voxel_material_table
    from engine.timestep import reference_time_step, safe_time_step

    grid = np.asarray(scene.grid)
    index, _, voxel_links, link_ends = _voxels_and_links(grid)
    voxel_mat = grid[index[:, 0], index[:, 1], index[:, 2]].astype(np.int64) - 1
    link_mat, mat_link = _link_materials(scene, voxel_mat, link_ends)
    mat_voxel = voxel_material_table(scene.materials, scene.voxel_size, scene.gravity)
    dt_ref = reference_time_step(mat_voxel, mat_link, voxel_mat, link_ends, link_mat)
    dt = safe_time_step(mat_voxel, mat_link, voxel_mat, voxel_links, link_ends, link_mat, scene) * scene.dt_frac
    fields["DtFrac"] = float(dt / dt_ref)
    fields.update({"VoxevoDtRule": scene.dt_rule, "VoxevoDtFrac": float(scene.dt_frac)})
    return fields


def _write_simulator(out: _XmlOut, scene: Scene, lost: list[str]) -> None:
    out.open("Simulator")
    out.leaves("Integration", _time_step_fields(scene))
    first = scene.materials[0]
    damping = (first.zeta_internal, first.zeta_collision, first.zeta_global)
    if any((m.zeta_internal, m.zeta_collision, m.zeta_global) != damping for m in scene.materials):
        lost.append("materials differ in damping; VXA has one value, material 1's is written")
    out.leaves("Damping", dict(zip(("BondDampingZ", "ColDampingZ", "SlowDampingZ"),
                                   map(float, damping), strict=True)))
    out.leaves("Collisions", {"SelfColEnabled": scene.collisions, "ColSystem": 3, "CollisionHorizon": 2.0})
    volume = bool(scene.volume_effects)  # without it the tools (and our reader) keep nu out of the stress
    features = {"VolumeEffectsEnabled": volume, "MaxVelLimitEnabled": 0, "BlendingEnabled": 0}
    if not volume and any(m.poissons_ratio != 0 for m in scene.materials):
        features["VoxevoPoissonInShear"] = 1  # read back with nu (shear modulus) and no volume effects
    out.leaves("Features", features)
    _write_stop(out, scene, lost)
    if scene.actuation is not None:
        out.leaf("EnableExpansion", not scene.actuation.contraction_only)
    out.close("Simulator")


def _write_stop(out: _XmlOut, scene: Scene, lost: list[str]) -> None:
    out.open("StopCondition")
    if scene.stop_time is not None:
        out.leaf("StopConditionType", 2)
        out.leaf("StopConditionValue", float(scene.stop_time))
    elif scene.stop_steps is not None:
        out.leaf("StopConditionType", 1)
        out.leaf("StopConditionValue", int(scene.stop_steps))
    else:
        out.leaf("StopConditionType", 0)
    if scene.actuation is not None and scene.actuation.start_time:
        out.leaf("InitCmTime", float(scene.actuation.start_time))
    if isinstance(scene.stop_formula, MathTree):
        out.open("StopConditionFormula")
        out.lines.append(scene.stop_formula.to_xml("  " * out.depth))
        out.close("StopConditionFormula")
    elif scene.stop_formula is not None:
        lost.append("stop_formula is a Python callable, not a MathTree; not written")
    out.close("StopCondition")
    if scene.stop_time is not None and scene.stop_steps is not None:
        # VXA has one stop condition; the step limit goes into the legacy SimStop element.
        out.leaves("SimStop", {"SimStopTime": float(scene.stop_time), "SimStopStep": int(scene.stop_steps)})


def _write_environment(out: _XmlOut, scene: Scene, lost: list[str]) -> None:
    out.open("Environment")
    regions = [r for bc in scene.boundary_conditions for r in _bc_regions(bc, np.asarray(scene.grid))]
    out.open("Boundary_Conditions")
    out.leaf("NumBCs", len(regions))
    for region in regions:
        out.leaves("FRegion", region)
    out.close("Boundary_Conditions")
    g = float(scene.gravity)
    out.leaves("Gravity", {"GravEnabled": g != 0, "GravAcc": -g, "FloorEnabled": scene.floor})
    out.leaves("Thermal", _thermal_fields(scene.actuation, lost))
    if scene.actuation is not None and scene.actuation.max_length_factor is not None:
        # evosoro's size cap (1 + GrowthAmplitude); read back as the same cap
        out.leaf("GrowthAmplitude", float(scene.actuation.max_length_factor) - 1.0)
    out.close("Environment")


def _thermal_fields(act: Actuation | None, lost: list[str]) -> dict:
    """TempBase is written as 0, so the absolute legacy TempAmp equals TempAmplitude."""
    if act is None:
        return {"TempEnabled": 0, "TempAmplitude": 0.0, "TempAmp": 0.0, "TempBase": 0.0,
                "VaryTempEnabled": 0, "TempPeriod": 0.1}
    vary = act.amplitude != 0 or act.base == 0
    if vary and act.base != 0:
        lost.append(f"actuation base {act.base!r} with amplitude {act.amplitude!r} (VXA has no offset)")
    amplitude = float(act.amplitude if vary else act.base)
    return {"TempEnabled": 1, "TempAmplitude": amplitude, "TempAmp": amplitude, "TempBase": 0.0,
            "VaryTempEnabled": vary, "TempPeriod": float(act.period)}


def _bc_regions(bc: BoundaryCondition, grid) -> list[dict]:
    """The FRegions of one condition: one box per Box/FractionBox, else one per voxel.

    `grid` is the structure (or just its shape: then every cell counts as a voxel). Under the
    tools' touching rule (see FractionBox) a box drawn on voxel faces is ambiguous to rounding, so
    lattice boxes are written a quarter pitch inside their voxels' faces: they select the same
    voxels by touching and by centre. VXA splits a region's load among the voxels it selects, so
    loads are scaled so that each voxel gets what the scene says.
    """
    if isinstance(grid, np.ndarray):
        shape, occupied = grid.shape, grid > 0
    else:
        shape = tuple(int(n) for n in grid)
        occupied = np.ones(shape, dtype=bool)
    selected = bc.mask(shape) & occupied
    n_selected = int(selected.sum())

    def lattice_box(lo, hi) -> tuple:
        return (tuple((a + 0.25) / n for a, n in zip(lo, shape, strict=True))
                + tuple((b - a - 0.5) / n for a, b, n in zip(lo, hi, shape, strict=True)))

    if isinstance(bc.where, FractionBox):
        boxes = [tuple(getattr(bc.where, a) for a in ("x", "y", "z", "dx", "dy", "dz"))]
        scale = 1.0 if bc.split else float(n_selected)
    elif isinstance(bc.where, Box):
        lo = [min(max(v, 0), n) for v, n in zip(bc.where.lo, shape, strict=True)]
        hi = [min(max(v, 0), n) for v, n in zip(bc.where.hi, shape, strict=True)]
        boxes = [lattice_box(lo, hi)] if all(b > a for a, b in zip(lo, hi, strict=True)) else []
        scale = 1.0 if bc.split else float(n_selected)
    else:
        boxes = [lattice_box(ijk, [v + 1 for v in ijk]) for ijk in np.argwhere(selected).tolist()]
        scale = 1.0 / n_selected if bc.split and n_selected else 1.0
    out = []
    for x, y, z, dx, dy, dz in boxes:
        region = {"PrimType": 0, "X": x, "Y": y, "Z": z, "dX": dx, "dY": dy, "dZ": dz, "Radius": 0.0,
                  "DofFixed": int(bc.fixed)}
        for prefix, vec, k in (("Force", bc.force, scale), ("Torque", bc.torque, scale),
                               ("Displace", bc.displacement, 1.0), ("AngDisplace", bc.rotation, 1.0)):
            region.update({f"{prefix}{a}": float(v) * k for a, v in zip("XYZ", vec, strict=True)})
        out.append(region)
    return out


def _write_vxc(out: _XmlOut, scene: Scene) -> None:
    out.open("VXC", Version="0.94")
    lattice = {"Lattice_Dim": float(scene.voxel_size)}
    lattice.update({f"{a}_Dim_Adj": 1.0 for a in "XYZ"})
    lattice.update({k: 0.0 for k in ("X_Line_Offset", "Y_Line_Offset", "X_Layer_Offset", "Y_Layer_Offset")})
    out.leaves("Lattice", lattice)
    out.leaves("Voxel", {"Vox_Name": "BOX", "X_Squeeze": 1.0, "Y_Squeeze": 1.0, "Z_Squeeze": 1.0})
    out.open("Palette")
    for m in scene.materials:
        _write_material(out, m)
    out.close("Palette")
    _write_structure(out, scene)
    out.close("VXC")


def _write_material(out: _XmlOut, m: Material) -> None:
    out.open("Material")
    out.leaf("MatType", 0)
    out.leaf("Name", m.name)
    out.leaves("Display", dict(zip(("Red", "Green", "Blue", "Alpha"), map(float, m.color), strict=True)))
    out.open("Mechanical")
    code = {v: k for k, v in _MODELS.items()}[m.model]
    if code == 0 and m.fail_stress is not None:
        code = 1  # VoxCAD ignores Fail_Stress under MatModel 0
    mech = {"MatModel": code, "Elastic_Mod": float(m.youngs_modulus),
            "Plastic_Mod": float(m.plastic_modulus or 0.0), "Yield_Stress": float(m.yield_stress or 0.0),
            "FailModel": 0, "Fail_Stress": float(m.fail_stress or 0.0), "Density": float(m.density),
            "Poissons_Ratio": float(m.poissons_ratio), "CTE": float(m.cte),
            "MaterialTempPhase": float(m.temp_phase), "uStatic": float(m.mu_static),
            "uDynamic": float(m.mu_kinetic)}
    for k, v in mech.items():
        out.leaf(k, v)
    if m.model == "data":
        # VoxCAD wants the curve from (0, 0); it fails the material at the last point
        strains, stresses = tuple(m.strain_data), tuple(m.stress_data)
        if not (strains and strains[0] == 0 and stresses[0] == 0):
            strains, stresses = (0.0, *strains), (0.0, *stresses)
        out.open("SSData")
        out.leaf("NumDataPts", len(strains))
        curves = (("StrainData", "Strain", strains), ("StressData", "Stress", stresses))
        for group, prefix, values in curves:
            out.leaves(group, {f"{prefix}{i}": float(v) for i, v in enumerate(values, 1)})
        out.close("SSData")
    out.close("Mechanical")
    out.close("Material")


def _write_structure(out: _XmlOut, scene: Scene) -> None:
    grid = np.asarray(scene.grid)
    if int(grid.max()) > 255:
        raise SceneError(f"scene '{scene.name}': VXA stores material indices in a byte; "
                         f"{int(grid.max())} > 255")
    ascii_ok = int(grid.max()) <= 9
    out.open("Structure", Compression="ASCII_READABLE" if ascii_ok else "BASE64")
    x, y, z = grid.shape
    out.leaf("X_Voxels", x)
    out.leaf("Y_Voxels", y)
    out.leaf("Z_Voxels", z)
    out.open("Data")
    for k in range(z):
        layer = grid[:, :, k].T.ravel().astype(np.uint8)  # x fastest, then y
        if ascii_ok:
            text = (layer + ord("0")).tobytes().decode("ascii")
        else:
            text = base64.b64encode(layer.tobytes()).decode("ascii")
        out.cdata("Layer", text)
    out.close("Data")
    if scene.phase_offset is not None:
        phase = np.asarray(scene.phase_offset, dtype=float)
        out.open("PhaseOffset")
        for k in range(z):
            out.cdata("Layer", ", ".join(repr(float(v)) for v in phase[:, :, k].T.ravel()))
        out.close("PhaseOffset")
    out.close("Structure")


# ---------------------------------------------------------------------------------------------------
# Dispatch


def load_scene(path, vxd=None) -> Scene:
    """Loads a scene file, dispatching on its extension.

    Args:
        path: .vxa/.vxc (read_vxa) or .yaml/.yml/.json (voxevo's own scene format, engine.scenefile).
        vxd: VXD overlay path(s), for .vxa files only.

    Raises:
        SceneError: an unknown extension, or any problem in the file.
    """
    path = Path(path)
    ext = path.suffix.lower()
    if ext in (".vxa", ".vxc"):
        return read_vxa(path, vxd)
    if vxd is not None:
        raise SceneError(f"{path}: VXD overlays apply to .vxa files only")
    if ext in (".yaml", ".yml", ".json"):
        from engine.scenefile import read_scene_file

        return read_scene_file(path)
    raise SceneError(f"{path}: unknown scene file type '{ext}' (expected .vxa, .vxc, .yaml, .yml or .json)")
