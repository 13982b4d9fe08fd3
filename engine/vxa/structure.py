"""Provides the structure reader: Structure/Data layers (every Compression) and per-voxel fields to grids."""

from __future__ import annotations

import base64
import binascii
import xml.etree.ElementTree as ET
import zlib

import numpy as np

from engine.errors import SceneError
from engine.numtext import parse_number
from engine.scene import MAX_GRID_CELLS
from engine.vxa.document import Node, ReadContext


def read_structure(ctx: ReadContext, vxc: Node,
                   n_materials: int) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Decodes Structure/Data into an (X, Y, Z) grid, plus the PhaseOffset and Stiffness layers if any."""
    st = vxc.child("Structure")
    if st is None:
        raise SceneError(f"{vxc.path}/Structure: missing, the structure is empty")
    shape = st.int("X_Voxels", 1), st.int("Y_Voxels", 1), st.int("Z_Voxels", 1)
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
    return grid, *_read_voxel_fields(ctx, st, grid)


def _check_grid_size(st: Node, shape: tuple[int, int, int]) -> None:
    """Refuses a grid over MAX_GRID_CELLS before anything of its size is allocated."""
    cells = shape[0] * shape[1] * shape[2]  # Python ints: exact however large
    if cells <= MAX_GRID_CELLS:
        return
    for tag, n in zip(("X_Voxels", "Y_Voxels", "Z_Voxels"), shape, strict=True):
        if n > MAX_GRID_CELLS:
            raise SceneError(f"{st.path}/{tag}: {n:.4g} voxels is over the limit of {MAX_GRID_CELLS:,} cells")
    raise SceneError(f"{st.path}: {shape[0]} x {shape[1]} x {shape[2]} = {cells:,} cells is over the limit "
                     f"of {MAX_GRID_CELLS:,} (the grid alone would take {cells * 8 / 2**30:.3g} GiB)")


def _layer_texts(data: Node) -> list[tuple[str, str]]:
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


def _read_voxel_fields(ctx: ReadContext, st: Node, grid: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Reads per-voxel float layers (siblings of Data); returns the PhaseOffset and Stiffness grids (or None)."""
    phase = stiffness = None
    for el in st.el:
        if el.tag in ("X_Voxels", "Y_Voxels", "Z_Voxels", "Data"):
            continue
        path = f"{st.path}/{el.tag}"
        values = _cell_values(_float_list(el, path), grid, path)
        if el.tag == "PhaseOffset":
            phase = values
        elif el.tag == "Stiffness":
            stiffness = _check_stiffness(values, grid, path)
        else:
            ctx.info.voxel_fields[el.tag] = values
            ctx.warn(f"{path}: per-voxel field not modelled by voxevo, ignored")
    return phase, stiffness


def _check_stiffness(values: np.ndarray, grid: np.ndarray, path: str) -> np.ndarray:
    """evosoro's Stiffness layers: each voxel's Young's modulus (Pa), which replaces its material's
    (CVX_Sim::SetVoxData calls SetEMod; MinElasticMod/MaxElasticMod only colour VoxCAD's view).
    A voxel's value must be > 0 (values in empty cells are not read, as evosoro skips them)."""
    e = values[grid > 0]
    bad = ~(np.isfinite(e) & (e > 0))
    if bad.any():
        x, y, z = (int(v) for v in np.argwhere(grid > 0)[int(np.argmax(bad))])
        layer = values.shape[0] * y + x
        raise SceneError(f"{path}/Layer[{z + 1}]: entry {layer + 1} (voxel x={x}, y={y}, z={z}) is "
                         f"{float(values[x, y, z])!r}; a Young's modulus must be > 0 Pa")
    return values


def _float_list(el: ET.Element, path: str) -> list[float]:
    layers = el.findall("Layer")
    texts = [(f"{path}/Layer[{i}]", e.text or "") for i, e in enumerate(layers, 1)] or [(path, el.text or "")]
    out: list[float] = []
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
