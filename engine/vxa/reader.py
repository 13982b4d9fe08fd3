"""Provides read_vxa and parse_vxa (a VXA/VXC file plus VXD overlays to a Scene) and load_scene."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from engine.errors import SceneError
from engine.scene import VOXEL_SIZE_RANGE, Scene
from engine.scenefile import read_scene_file
from engine.vxa.dialects import (
    evosoro_engine,
    read_collisions,
    read_cvxs_rules,
    read_fluid,
    read_gravity,
    read_stop,
    read_thermal,
)
from engine.vxa.document import Node, ReadContext, VxaInfo, apply_vxd, parse_xml, read_bytes
from engine.vxa.palette import read_palette
from engine.vxa.regions import read_bcs
from engine.vxa.structure import read_structure
from engine.vxa.unmodelled import warn_unmodelled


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
    texts = [read_bytes(Path(p)) for p in vxds]
    return parse_vxa_info(read_bytes(path), texts, source=str(path), vxd_sources=[str(p) for p in vxds])


def parse_vxa(text, vxd_texts=(), source: str = "<string>") -> Scene:
    """Parses VXA/VXC text (str or bytes); see read_vxa."""
    return parse_vxa_info(text, vxd_texts, source)[0]


def parse_vxa_info(text, vxd_texts=(), source: str = "<string>", vxd_sources=None) -> tuple[Scene, VxaInfo]:
    """Parses VXA/VXC text plus VXD overlay texts; returns (Scene, VxaInfo). See read_vxa."""
    vxd_texts = list(vxd_texts)
    names = list(vxd_sources or [f"{source} (vxd {i + 1})" for i in range(len(vxd_texts))])
    root = parse_xml(text, source)
    for vxd_text, name in zip(vxd_texts, names, strict=True):
        overlay = parse_xml(vxd_text, name)
        try:
            apply_vxd(root, overlay)
        except SceneError as exc:
            raise SceneError(f"{name}: {exc}") from None
    try:
        return _build_scene(root, Path(source).stem or "scene")
    except SceneError as exc:
        raise SceneError(f"{source}: {exc}") from None


def _build_scene(root: ET.Element, name: str) -> tuple[Scene, VxaInfo]:
    if root.tag in ("VXC", "DMF"):
        sim, env, vxc, info = None, None, Node(root, root.tag), VxaInfo(version="", dialect="1.0")
    elif root.tag == "VXA":
        info = _version_info(root)
        top = Node(root, "VXA")
        sim, env = top.child("Simulator"), top.child("Environment")
        found = top.child("VXC") or top.child("DMF")
        if found is None:
            raise SceneError("VXA/VXC: missing (the file has no structure)")
        vxc = found
    else:
        raise SceneError(f"unknown root element <{root.tag}> (expected VXA, VXC or DMF)")
    ctx = ReadContext(info.dialect, [], info)
    if info.version and info.version not in ("1.0", "1.1") and info.dialect == "1.1":
        ctx.warn(f"VXA: Version {info.version} is newer than 1.1; read as voxcraft-sim 1.1")
    sim_n = sim or Node(ET.Element("Simulator"), "VXA/Simulator")
    info.evosoro_engine = evosoro_engine(ctx, env, sim_n)
    materials = read_palette(ctx, vxc, sim_n, sim is not None)
    grid, phase, stiffness = read_structure(ctx, vxc, len(materials))
    actuation, period = read_thermal(ctx, env, sim_n)
    drag, gravity, floor = read_fluid(ctx, env, *read_gravity(ctx, env))
    stop_time, stop_steps, formula = read_stop(ctx, sim_n, period)
    scene = Scene(
        grid=grid, materials=materials, voxel_size=_read_lattice(vxc), gravity=gravity, floor=floor, drag=drag,
        collisions=read_collisions(ctx, sim_n), actuation=actuation, phase_offset=phase, voxel_stiffness=stiffness,
        boundary_conditions=read_bcs(ctx, env, grid), dt_frac=_read_dt_frac(sim_n),
        dt_rule=_read_dt_rule(sim_n),
        stop_time=stop_time, stop_steps=stop_steps, stop_formula=formula, name=name, warnings=ctx.warnings,
        volume_effects=sim_n.sub("Features").flag("VolumeEffectsEnabled", False), **read_cvxs_rules(ctx, sim_n),
    )
    warn_unmodelled(ctx, root)
    return scene.validate(), info


def _version_info(root: ET.Element) -> VxaInfo:
    version = (root.get("Version") or "1.0").strip()
    try:
        newer = tuple(int(p) for p in version.split(".")) >= (1, 1)
    except ValueError:
        raise SceneError(f"VXA: Version attribute {version!r} is not a version number") from None
    return VxaInfo(version=version, dialect="1.1" if newer else "1.0")


def _read_lattice(vxc: Node) -> float:
    size = vxc.sub("Lattice").num("Lattice_Dim", 0.001)
    if not size > 0:
        raise SceneError(f"{vxc.path}/Lattice/Lattice_Dim: {size!r} must be > 0")
    lo, hi = VOXEL_SIZE_RANGE
    if not lo <= size <= hi:
        raise SceneError(f"{vxc.path}/Lattice/Lattice_Dim: {size!r} m is outside the range "
                         f"[{lo:g}, {hi:g}] m the engine accepts")
    return size


def _read_dt_frac(sim: Node) -> float:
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


def _read_dt_rule(sim: Node) -> str:
    """The rule DtFrac applies to: "reference" (VoxCAD's recommended step), unless voxevo wrote the
    file for a scene on its safe rule (VoxevoDtRule)."""
    integ = sim.sub("Integration")
    rule = integ.text("VoxevoDtRule", "reference")
    if rule not in ("safe", "reference"):
        raise SceneError(f"{integ.path}/VoxevoDtRule: {rule!r} must be 'safe' or 'reference'")
    return rule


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
        return read_scene_file(path)
    raise SceneError(f"{path}: unknown scene file type '{ext}' (expected .vxa, .vxc, .yaml, .yml or .json)")
