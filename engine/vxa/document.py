"""Provides the XML side of VXA reading: file and nesting limits, VXD overlays, and Node's typed look-ups."""

from __future__ import annotations

import copy
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.errors import SceneError
from engine.mathtree import MathTree
from engine.numtext import parse_number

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
    # which of evosoro's bundled engines the file is for: "voxcad", "land_water", or None (not evosoro's)
    evosoro_engine: str | None = None
    voxel_fields: dict[str, np.ndarray] = field(default_factory=dict)  # other per-voxel layers


class Node:
    """An XML element plus its element path, with typed look-ups of child values."""

    def __init__(self, el: ET.Element, path: str):
        self.el, self.path = el, path

    def child(self, tag: str) -> Node | None:
        el = self.el.find(tag)
        return None if el is None else Node(el, f"{self.path}/{tag}")

    def sub(self, tag: str) -> Node:
        """Returns the child, or an empty stand-in so that every look-up takes its default."""
        return self.child(tag) or Node(ET.Element(tag), f"{self.path}/{tag}")

    def children(self, tag: str) -> list[Node]:
        return [Node(el, f"{self.path}/{tag}[{i}]") for i, el in enumerate(self.el.findall(tag), 1)]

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
class ReadContext:
    """What one read carries along: the file's dialect, the warnings so far and the VxaInfo."""

    dialect: str
    warnings: list[str]
    info: VxaInfo

    def warn(self, line: str) -> None:
        self.warnings.append(line)


def read_bytes(path: Path) -> bytes:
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


def parse_xml(text, source: str) -> ET.Element:
    """Parses XML text (str or bytes), refusing elements nested deeper than MAX_XML_DEPTH before the
    reader's recursive walks see them."""
    parser: ET.XMLPullParser = ET.XMLPullParser(events=("start", "end"))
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
        line, col = getattr(exc, "position", None) or ("?", "?")
        raise SceneError(f"{source}:{line}: malformed XML: {_not_utf8(text, line, col) or exc}") from None
    except SceneError:
        raise
    except (LookupError, ValueError) as exc:  # an encoding declaration Python cannot decode
        raise SceneError(f"{source}: cannot decode the XML ({exc})") from None
    return roots[0]


def _track_depth(parser: ET.XMLPullParser, stack: list[str], roots: list[ET.Element], source: str) -> None:
    for item in parser.read_events():
        event, el = item[0], item[-1]
        if not isinstance(el, ET.Element):  # namespace and other events, which are not asked for
            continue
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


def apply_vxd(root: ET.Element, vxd: ET.Element) -> None:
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
