"""Provides the VXA/VXC/VXD reader and writer (VoxCAD, evosoro and voxcraft-sim dialects) and load_scene.

Reading: `reader` (the public entry points) walks the file with `document`'s typed look-ups and
hands each part to `palette`, `structure`, `dialects` (the settings whose meaning differs between
the tools) and `regions`; `unmodelled` warns about the rest. Writing: `writer`.
"""

from engine.numtext import parse_number
from engine.vxa.dialects import DEFAULT_DAMPING, STOP_VARIABLES, VOXCRAFT_STEP_CAP
from engine.vxa.document import MAX_FILE_BYTES, MAX_XML_DEPTH, VxaInfo
from engine.vxa.reader import load_scene, parse_vxa, parse_vxa_info, read_vxa, read_vxa_info
from engine.vxa.writer import scene_to_vxa, write_vxa

__all__ = [
    "DEFAULT_DAMPING",
    "MAX_FILE_BYTES",
    "MAX_XML_DEPTH",
    "STOP_VARIABLES",
    "VOXCRAFT_STEP_CAP",
    "VxaInfo",
    "load_scene",
    "parse_number",
    "parse_vxa",
    "parse_vxa_info",
    "read_vxa",
    "read_vxa_info",
    "scene_to_vxa",
    "write_vxa",
]
