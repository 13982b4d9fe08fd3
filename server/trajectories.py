"""Checks and caches the replay trajectories workers upload for the dashboard's 3D viewer.

The wire format (docs/dashboard.md), little-endian throughout:

    bytes 0..3      b"VXTR"
    bytes 4..7      uint32 H, the length of the JSON header that follows (8 + H is a multiple of 4)
    bytes 8..8+H    UTF-8 JSON header (padded with spaces): version, frames T, voxels n, voxel_size, fps,
                    duration, floor, gravity, materials [{name, color}], voxel_material (n, 1-based),
                    voxel_index (n x 3), fitness, stored_fitness, matches, status
    then float32    t (T), positions (T x n x 3, m), orientations (T x n x 4, quaternions w, x, y, z)

The server never builds one (that takes the engine); it checks what a worker sends before caching it.
"""

from __future__ import annotations

import json
import struct
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from server import cache
from server.cache import BadUpload
from server.store import Trajectory

MAGIC = b"VXTR"
VERSION = 1
MAX_HEADER_BYTES = 8 * 1024 * 1024  # 32,768 voxels' indices and materials take well under 1 MB
FLOATS_PER_VOXEL = 7  # position (3) and orientation (4) per frame


class BadTrajectory(BadUpload):
    """An upload that is not a trajectory in the wire format; the message says what is wrong."""


def payload_bytes(frames: int, voxels: int) -> int:
    """The size of the float32 arrays of a trajectory of `frames` frames of `voxels` voxels."""
    return 4 * frames * (1 + FLOATS_PER_VOXEL * voxels)


def estimated_bytes(frames: int, voxels: int) -> int:
    """About how large a trajectory file is: its arrays plus a generous header."""
    return payload_bytes(frames, voxels) + 1024 + 40 * voxels


def read_header(data: bytes) -> dict[str, Any]:
    """Check an uploaded trajectory and return its JSON header.

    Raises:
        BadTrajectory: the magic, the header, a count or the length is wrong, or a number is not finite.
    """
    if len(data) < 8 or data[:4] != MAGIC:
        raise BadTrajectory("body: not a voxevo trajectory (it must start with b'VXTR')")
    (size,) = struct.unpack_from("<I", data, 4)
    if size > MAX_HEADER_BYTES or 8 + size > len(data) or (8 + size) % 4:
        raise BadTrajectory(f"body: header length {size} is out of range or misaligned")
    try:
        header = json.loads(data[8 : 8 + size].decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise BadTrajectory(f"body: the header is not JSON ({exc})") from None
    if not isinstance(header, dict) or header.get("version") != VERSION:
        raise BadTrajectory(f"body: the header must be an object with version {VERSION}")
    frames, voxels = header.get("frames"), header.get("voxels")
    for name, value in (("frames", frames), ("voxels", voxels)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise BadTrajectory(f"body.header.{name}: {value!r} is not a positive integer")
    materials = header.get("materials")
    if not isinstance(materials, list) or not materials:
        raise BadTrajectory("body.header.materials: must be a non-empty list")
    index, material = header.get("voxel_index"), header.get("voxel_material")
    if not isinstance(index, list) or len(index) != voxels:
        raise BadTrajectory(f"body.header.voxel_index: must list {voxels} lattice indices")
    if not isinstance(material, list) or len(material) != voxels:
        raise BadTrajectory(f"body.header.voxel_material: must list {voxels} material numbers")
    if not all(isinstance(m, int) and 1 <= m <= len(materials) for m in material):
        raise BadTrajectory(f"body.header.voxel_material: each must be 1..{len(materials)}")
    want = 8 + size + payload_bytes(frames, voxels)
    if len(data) != want:
        raise BadTrajectory(f"body: {len(data)} bytes, but {frames} frames of {voxels} voxels take {want}")
    floats = np.frombuffer(data, dtype="<f4", offset=8 + size)
    if not np.isfinite(floats).all():
        raise BadTrajectory("body: the trajectory holds a non-finite number")
    return header


def trajectory_file(folder: Path, trajectory: Trajectory) -> Path:
    """Where a trajectory is cached."""
    return folder / f"individual-{trajectory.individual_id}-trajectory-{trajectory.id}.vxtr"


def placer(folder: Path, data: bytes):
    """Returns the store's `place` for an uploaded trajectory: checks `data` (read_header), writes it as
    the trajectory's cached file atomically (server.cache.placer) and gives its frame count.

    Raises (from the function):
        BadTrajectory: `data` is not a trajectory in the wire format.
    """

    def check(data: bytes) -> dict[str, Any]:
        return {"frames": int(read_header(data)["frames"])}

    return cache.placer(data, check, partial(trajectory_file, folder))
