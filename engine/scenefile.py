"""Provides voxevo's own YAML/JSON scene format: strict reading into a Scene, and writing one back."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from engine.errors import SceneError
from engine.materials import Material
from engine.numtext import parse_number
from engine.scene import ACTUATION_CLOCKS, DOF_ALL, Actuation, BoundaryCondition, Box, FractionBox, Scene

FORMAT_VERSION = 1
_MATERIAL_FIELDS = {f.name: f for f in dataclasses.fields(Material)}
_DOF_NAMES = {"x": 1, "y": 2, "z": 4, "rx": 8, "ry": 16, "rz": 32}
_DEFAULT_LEGEND = {".": 0, " ": 0, **{str(i): i for i in range(10)}}


class _Obj:
    """A mapping being read at a key path; `done()` rejects the keys nobody asked for."""

    def __init__(self, value, path: str):
        if not isinstance(value, dict):
            raise SceneError(f"{path or 'top level'}: expected a mapping, got {type(value).__name__}")
        self.value, self.path = value, path
        self.used: set[str] = set()

    def key(self, k: str) -> str:
        return f"{self.path}.{k}" if self.path else k

    def get(self, k: str, default=None):
        self.used.add(k)
        return self.value.get(k, default)

    def has(self, k: str) -> bool:
        return k in self.value

    def done(self, allowed=None) -> None:
        allowed_keys = set(allowed or ()) | self.used
        unknown = [k for k in self.value if k not in allowed_keys]
        if unknown:
            allowed = ", ".join(sorted(allowed_keys))
            raise SceneError(f"{self.key(str(unknown[0]))}: unknown key (allowed: {allowed})")


def _number(value, path: str) -> float:
    """Accepts numbers and numeric strings (YAML 1.1 reads `1e6` as a string); never the locale."""
    if isinstance(value, bool):
        raise SceneError(f"{path}: expected a number, got {value!r}")
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, str):
        return parse_number(value, path)
    raise SceneError(f"{path}: expected a number, got {value!r}")


def _vec3(value, path: str) -> tuple[float, float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise SceneError(f"{path}: expected a list of 3 numbers, got {value!r}")
    x, y, z = (_number(v, f"{path}[{i}]") for i, v in enumerate(value))
    return x, y, z


def _ijk(v: tuple[float, float, float]) -> tuple[int, int, int]:
    return int(v[0]), int(v[1]), int(v[2])


def _flag(value, path: str) -> bool:
    if not isinstance(value, bool):
        raise SceneError(f"{path}: expected true or false, got {value!r}")
    return value


# ---------------------------------------------------------------------------------------------------
# Reading


def read_scene_file(path) -> Scene:
    """Reads a .yaml/.yml/.json scene file (format in docs/vxa-dialects.md).

    Raises:
        SceneError: malformed text (file:line), or a bad or unknown key (its key path).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SceneError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return parse_scene_text(text, source=str(path), json_format=path.suffix.lower() == ".json")


def parse_scene_text(text: str, source: str = "<string>", json_format: bool = False) -> Scene:
    """Parses scene text (YAML, or JSON with json_format=True); see read_scene_file."""
    try:
        data = json.loads(text) if json_format else yaml.safe_load(text)
    except json.JSONDecodeError as exc:
        raise SceneError(f"{source}:{exc.lineno}: malformed JSON: {exc.msg}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = mark.line + 1 if mark is not None else "?"
        raise SceneError(f"{source}:{line}: malformed YAML: {getattr(exc, 'problem', None) or exc}") from None
    try:
        return scene_from_dict(data, default_name=Path(source).stem or "scene")
    except SceneError as exc:
        raise SceneError(f"{source}: {exc}") from None


def scene_from_dict(data, default_name: str = "scene") -> Scene:
    """Builds a validated Scene from the parsed mapping of a scene file."""
    top = _Obj(data, "")
    version = top.get("version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise SceneError(f"version: {version!r} is not supported (expected {FORMAT_VERSION})")
    if not top.has("materials") or not top.has("grid"):
        raise SceneError("top level: 'materials' and 'grid' are required")
    materials = _read_materials(top.get("materials"), top.key("materials"))
    grid = _read_grid(top.get("grid"), top.key("grid"), [m.name for m in materials])
    env = _Obj(top.get("environment", {}) or {}, top.key("environment"))
    sim = _Obj(top.get("simulation", {}) or {}, top.key("simulation"))
    scene = Scene(
        grid=grid, materials=materials, name=str(top.get("name", default_name)),
        voxel_size=_number(top.get("voxel_size", 0.001), top.key("voxel_size")),
        gravity=_number(env.get("gravity", 0.0), env.key("gravity")),
        floor=_flag(env.get("floor", False), env.key("floor")),
        collisions=_flag(env.get("collisions", False), env.key("collisions")),
        drag=_number(env.get("drag", 0.0), env.key("drag")),
        actuation=_read_actuation(top.get("actuation"), top.key("actuation")),
        phase_offset=_read_phase(top.get("phase_offset"), top.key("phase_offset"), grid.shape),
        voxel_stiffness=_read_phase(top.get("voxel_stiffness"), top.key("voxel_stiffness"), grid.shape),
        boundary_conditions=_read_bcs(top.get("boundary_conditions") or [], top.key("boundary_conditions")),
    )
    _apply_simulation(scene, sim)
    for obj in (env, sim, top):
        obj.done()
    return scene.validate()


def _apply_simulation(scene: Scene, sim: _Obj) -> None:
    if sim.get("stop_time") is not None:
        scene.stop_time = _number(sim.get("stop_time"), sim.key("stop_time"))
    steps = sim.get("stop_steps")
    if steps is not None:
        if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
            raise SceneError(f"{sim.key('stop_steps')}: expected a positive integer, got {steps!r}")
        scene.stop_steps = steps
    scene.dt_frac = _number(sim.get("dt_frac", 1.0), sim.key("dt_frac"))
    scene.dt_rule = str(sim.get("dt_rule", "safe"))
    scene.volume_effects = _flag(sim.get("volume_effects", False), sim.key("volume_effects"))
    # the voxel model's rules (Scene.rotation_damping, friction, collision_model; VoxCAD-era "cvxs")
    scene.rotation_damping = _number(sim.get("rotation_damping", 1.0), sim.key("rotation_damping"))
    for key in ("friction", "collision_model", "bond_strain", "bond_mode"):
        value = sim.get(key, "voxelyze")
        if value not in ("voxelyze", "cvxs"):
            raise SceneError(f"{sim.key(key)}: expected 'voxelyze' or 'cvxs', got {value!r}")
        setattr(scene, key, value)


def _read_materials(value, path: str) -> list[Material]:
    if not isinstance(value, dict) or not value:
        raise SceneError(f"{path}: expected a non-empty mapping of material name -> fields")
    out = []
    for name, fields in value.items():
        obj = _Obj(fields or {}, f"{path}.{name}")
        kwargs: dict[str, Any] = {"name": str(name)}
        for key in list(obj.value):
            if key not in _MATERIAL_FIELDS or key == "name":
                continue
            kwargs[key] = _material_value(key, obj.get(key), obj.key(key))
        obj.done(set(_MATERIAL_FIELDS) - {"name"})
        out.append(Material(**kwargs).validate(where=f"{path}.{name}"))
    return out


def _material_value(key: str, value, path: str):
    if key == "model":
        return str(value)
    if key == "color":
        if not isinstance(value, (list, tuple)) or len(value) not in (3, 4):
            raise SceneError(f"{path}: expected [r, g, b] or [r, g, b, a] in 0..1, got {value!r}")
        rgba = [_number(v, f"{path}[{i}]") for i, v in enumerate(value)]
        return tuple(rgba + [1.0] * (4 - len(rgba)))
    if key in ("strain_data", "stress_data"):
        if not isinstance(value, (list, tuple)):
            raise SceneError(f"{path}: expected a list of numbers")
        return tuple(_number(v, f"{path}[{i}]") for i, v in enumerate(value))
    if value is None and key in ("fail_stress", "yield_stress", "plastic_modulus"):
        return None
    return _number(value, path)


def _read_grid(value, path: str, names: list[str]) -> np.ndarray:
    """Reads grid.layers (z = 0 first; rows are y, characters or entries are x)."""
    obj = _Obj(value, path)
    layers = obj.get("layers")
    legend = _read_legend(obj.get("legend"), obj.key("legend"), names)
    obj.done()
    if not isinstance(layers, list) or not layers:
        raise SceneError(f"{path}.layers: expected a non-empty list of layers")
    parsed = [_read_layer(layer, f"{path}.layers[{z}]", legend, names) for z, layer in enumerate(layers)]
    ys, xs = len(parsed[0]), len(parsed[0][0]) if parsed[0] else 0
    for z, rows in enumerate(parsed):
        for y, row in enumerate(rows):
            if len(rows) != ys or len(row) != xs:
                raise SceneError(f"{path}.layers[{z}] row {y}: layers must all be {ys} rows of {xs}, "
                                 f"got {len(rows)} rows, this one of {len(row)}")
    arr = np.array(parsed, dtype=np.int64)  # (Z, Y, X)
    return np.ascontiguousarray(arr.transpose(2, 1, 0))


def _read_legend(value, path: str, names: list[str]) -> dict[str, int]:
    if value is None:
        return dict(_DEFAULT_LEGEND)
    if not isinstance(value, dict):
        raise SceneError(f"{path}: expected a mapping of one character -> material name")
    out = {}
    for char, target in value.items():
        char = str(char)
        if len(char) != 1:
            raise SceneError(f"{path}.{char}: legend keys must be single characters")
        out[char] = _material_index(target, f"{path}.{char}", names)
    return out


def _material_index(target, path: str, names: list[str]) -> int:
    if target is None or target == 0 or target == "empty":
        return 0
    if isinstance(target, str):
        if target not in names:
            raise SceneError(f"{path}: unknown material {target!r} (materials: {', '.join(names)})")
        return names.index(target) + 1
    if isinstance(target, int) and not isinstance(target, bool) and 0 <= target <= len(names):
        return target
    raise SceneError(f"{path}: {target!r} is not a material name or an index 0..{len(names)}")


def _read_layer(layer, path: str, legend: dict[str, int], names: list[str]) -> list[list[int]]:
    if isinstance(layer, str):
        layer = [row for row in layer.splitlines() if row.strip()]
    if not isinstance(layer, list):
        raise SceneError(f"{path}: expected a list of rows or a multi-line string")
    rows = []
    for y, row in enumerate(layer):
        where = f"{path}[{y}]"
        if isinstance(row, str):
            bad = [c for c in row if c not in legend]
            if bad:
                raise SceneError(f"{where}: character {bad[0]!r} is not in the legend")
            rows.append([legend[c] for c in row])
        elif isinstance(row, list):
            rows.append([_material_index(v, f"{where}[{x}]", names) for x, v in enumerate(row)])
        else:
            raise SceneError(f"{where}: expected a string or a list, got {row!r}")
    return rows


def _read_actuation(value, path: str) -> Actuation | None:
    if value is None:
        return None
    obj = _Obj(value, path)
    kwargs: dict[str, Any] = {k: _number(obj.get(k), obj.key(k))
                              for k in ("amplitude", "period", "base", "start_time") if obj.has(k)}
    if obj.has("contraction_only"):
        kwargs["contraction_only"] = _flag(obj.get("contraction_only"), obj.key("contraction_only"))
    if obj.has("clock"):  # "from_start" (the default: the sine starts at start_time) or "absolute"
        clock = obj.get("clock")
        if clock not in ACTUATION_CLOCKS:
            raise SceneError(f"{obj.key('clock')}: {clock!r} is not one of {', '.join(ACTUATION_CLOCKS)}")
        kwargs["clock"] = clock
    if obj.has("max_length_factor") and obj.get("max_length_factor") is not None:
        # evosoro's cap on the length factor 1 + cte T (1 + GrowthAmplitude); absent or null: no cap
        kwargs["max_length_factor"] = _number(obj.get("max_length_factor"), obj.key("max_length_factor"))
    obj.done({"amplitude", "period", "base", "start_time", "contraction_only", "clock", "max_length_factor"})
    return Actuation(**kwargs)


def _read_phase(value, path: str, shape: tuple[int, int, int]) -> np.ndarray | None:
    """A number (every voxel) or nested lists [z][y][x] of numbers: phase_offset (fractions of a
    period), voxel_stiffness (Pa)."""
    if value is None:
        return None
    if not isinstance(value, list):
        return np.full(shape, _number(value, path))
    try:
        arr = np.array([[[_number(v, f"{path}[{z}][{y}][{x}]") for x, v in enumerate(row)]
                         for y, row in enumerate(layer)] for z, layer in enumerate(value)], dtype=float)
    except TypeError:
        raise SceneError(f"{path}: expected nested lists [z][y][x] of numbers") from None
    if arr.shape != shape[::-1]:
        raise SceneError(f"{path}: shape [z][y][x] = {list(arr.shape)}, the grid needs {list(shape[::-1])}")
    return np.ascontiguousarray(arr.transpose(2, 1, 0))


def _read_bcs(value, path: str) -> list[BoundaryCondition]:
    if not isinstance(value, list):
        raise SceneError(f"{path}: expected a list")
    return [_read_bc(item, f"{path}[{i}]") for i, item in enumerate(value)]


def _read_bc(value, path: str) -> BoundaryCondition:
    obj = _Obj(value, path)
    kinds = [k for k in ("box", "fraction_box", "voxels") if obj.has(k)]
    if len(kinds) != 1:
        raise SceneError(f"{path}: give exactly one of box, fraction_box, voxels")
    where = _read_where(kinds[0], obj.get(kinds[0]), obj.key(kinds[0]))
    kwargs = {k: _vec3(obj.get(k), obj.key(k)) for k in ("displacement", "rotation", "force", "torque")
              if obj.has(k)}
    bc = BoundaryCondition(where=where, fixed=_read_dofs(obj.get("fixed", 0), obj.key("fixed")),
                           split=_flag(obj.get("split", False), obj.key("split")), **kwargs)
    obj.done({"box", "fraction_box", "voxels", "displacement", "rotation", "force", "torque"})
    return bc


def _read_where(kind: str, value, path: str):
    if kind == "box":
        obj = _Obj(value, path)
        lo, hi = obj.get("lo"), obj.get("hi")
        obj.done()
        return Box(_ijk(_vec3(lo, f"{path}.lo")), _ijk(_vec3(hi, f"{path}.hi")))
    if kind == "fraction_box":
        if not isinstance(value, list) or len(value) != 6:
            raise SceneError(f"{path}: expected [x, y, z, dx, dy, dz] in workspace fractions")
        return FractionBox(*(_number(v, f"{path}[{i}]") for i, v in enumerate(value)))
    if not isinstance(value, list):
        raise SceneError(f"{path}: expected a list of [i, j, k]")
    return [tuple(int(v) for v in _vec3(ijk, f"{path}[{n}]")) for n, ijk in enumerate(value)]


def _read_dofs(value, path: str) -> int:
    """`all`, an int bitmask, or a list of x, y, z, rx, ry, rz."""
    if value == "all":
        return DOF_ALL
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= DOF_ALL:
        return value
    if isinstance(value, list) and all(v in _DOF_NAMES for v in value):
        return sum({_DOF_NAMES[v] for v in value})
    raise SceneError(f"{path}: expected 'all', a bitmask 0-63 or a list of x, y, z, rx, ry, rz; "
                     f"got {value!r}")


# ---------------------------------------------------------------------------------------------------
# Writing


def scene_to_dict(scene: Scene) -> dict:
    """Returns the scene as a scene-file mapping (stop_formula and warnings are not included)."""
    scene.validate()
    grid = np.asarray(scene.grid)
    data: dict = {"version": FORMAT_VERSION, "name": scene.name, "voxel_size": float(scene.voxel_size)}
    data["materials"] = {m.name: _material_dict(m) for m in scene.materials}
    if len(data["materials"]) != len(scene.materials):
        raise SceneError(f"scene '{scene.name}': material names must be unique to write a scene file")
    layers = grid.transpose(2, 1, 0)
    if grid.max() <= 9:
        rows = [["".join(str(v) for v in row) for row in layer] for layer in layers.tolist()]
        data["grid"] = {"layers": rows}
    else:
        data["grid"] = {"layers": layers.tolist()}
    data["environment"] = {"gravity": float(scene.gravity), "floor": bool(scene.floor),
                           "collisions": bool(scene.collisions)}
    if scene.drag != 0.0:
        data["environment"]["drag"] = float(scene.drag)
    if scene.actuation is not None:
        data["actuation"] = {k: v for k, v in dataclasses.asdict(scene.actuation).items()
                             if not (k == "max_length_factor" and v is None)}
    if scene.phase_offset is not None:
        data["phase_offset"] = np.asarray(scene.phase_offset, dtype=float).transpose(2, 1, 0).tolist()
    if scene.voxel_stiffness is not None:
        stiff = np.where(grid > 0, np.asarray(scene.voxel_stiffness, dtype=float), 0.0)
        data["voxel_stiffness"] = stiff.transpose(2, 1, 0).tolist()
    data["boundary_conditions"] = [_bc_dict(bc, grid.shape) for bc in scene.boundary_conditions]
    data["simulation"] = {"stop_time": scene.stop_time, "stop_steps": scene.stop_steps,
                          "dt_frac": float(scene.dt_frac), "dt_rule": scene.dt_rule,
                          "volume_effects": bool(scene.volume_effects)}
    if scene.rotation_damping != 1.0:
        data["simulation"]["rotation_damping"] = float(scene.rotation_damping)
    for key in ("friction", "collision_model", "bond_strain", "bond_mode"):
        if getattr(scene, key) != "voxelyze":
            data["simulation"][key] = getattr(scene, key)
    return data


def _material_dict(m: Material) -> dict:
    default = Material()
    out = {}
    for name in _MATERIAL_FIELDS:
        value = getattr(m, name)
        if name != "name" and value != getattr(default, name):
            out[name] = list(value) if isinstance(value, tuple) else value
    return out


def _bc_dict(bc: BoundaryCondition, shape) -> dict:
    w = bc.where
    if isinstance(w, Box):
        out: dict = {"box": {"lo": list(w.lo), "hi": list(w.hi)}}
    elif isinstance(w, FractionBox):
        out = {"fraction_box": [w.x, w.y, w.z, w.dx, w.dy, w.dz]}
    else:
        out = {"voxels": np.argwhere(bc.mask(shape)).tolist()}
    out.update({"fixed": int(bc.fixed), "displacement": list(bc.displacement), "rotation": list(bc.rotation),
                "force": list(bc.force), "torque": list(bc.torque), "split": bc.split})
    return out


def write_scene_file(scene: Scene, path) -> None:
    """Writes a scene as .json, or YAML for any other extension."""
    path = Path(path)
    data = scene_to_dict(scene)
    if path.suffix.lower() == ".json":
        path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    else:
        path.write_text(yaml.safe_dump(data, sort_keys=False, default_flow_style=None), encoding="utf-8")
