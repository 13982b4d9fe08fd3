"""Bad VXA input: every problem is one SceneError naming it and where, never another exception.

Covers the sizes and depths that used to end in MemoryError, RecursionError or ZeroDivisionError,
the material and scene ranges that keep the engine's float32 tables finite, and a bounded Hypothesis
fuzzer over a small valid file.
"""

from __future__ import annotations

import base64
import itertools
import re
import tracemalloc
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from engine.builder import build_model, voxel_material_table
from engine.errors import SceneError
from engine.materials import MATERIAL_RANGES, Material
from engine.mathtree import MAX_DEPTH
from engine.scene import DT_FRAC_RANGE, MAX_GRAVITY, VOXEL_SIZE_RANGE, Actuation, Scene
from engine.vxa import MAX_XML_DEPTH, parse_vxa, read_vxa

PALETTE = ("<Material><Name>soft</Name><Mechanical><Elastic_Mod>1e6</Elastic_Mod><Density>1000</Density>"
           "<CTE>0.01</CTE></Mechanical></Material>")


def _vxa(structure=None, simulator="", environment="", palette=PALETTE, lattice="0.001") -> str:
    if structure is None:
        structure = _structure(2, 2, 1, "<Layer><![CDATA[1101]]></Layer>")
    return (f'<?xml version="1.0"?>\n<VXA Version="1.0">\n<Simulator>{simulator}</Simulator>\n'
            f"<Environment>{environment}</Environment>\n<VXC Version=\"0.94\">"
            f"<Lattice><Lattice_Dim>{lattice}</Lattice_Dim></Lattice><Palette>{palette}</Palette>\n"
            f"{structure}\n</VXC>\n</VXA>\n")


def _structure(x, y, z, layers, compression="ASCII_READABLE") -> str:
    return (f'<Structure Compression="{compression}"><X_Voxels>{x}</X_Voxels><Y_Voxels>{y}</Y_Voxels>'
            f"<Z_Voxels>{z}</Z_Voxels><Data>{layers}</Data></Structure>")


def _error(text, source="bad.vxa") -> str:
    with pytest.raises(SceneError) as info:
        parse_vxa(text, source=source)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(source)
    return msg


def deep_formula(depth: int) -> str:
    f = "<mtVAR>t</mtVAR>"
    for _ in range(depth):
        f = f"<mtABS>{f}</mtABS>"
    return f"<StopCondition><StopConditionFormula>{f}</StopConditionFormula></StopCondition>"


def zlib_bomb(mib: int) -> str:
    """A base64 ZLIB stream that inflates to `mib` MiB of material 1, compressed chunk by chunk."""
    c, chunk = zlib.compressobj(6), b"\x01" * (1 << 20)
    return base64.b64encode(b"".join([c.compress(chunk) for _ in range(mib)] + [c.flush()])).decode()


# ---------------------------------------------------------------------------------------------------
# The cases of issue 13


def test_density_that_underflows_float32_is_refused_naming_the_field():
    msg = _error(_vxa(palette=PALETTE.replace("<Density>1000", "<Density>1e-300")))
    assert "material 1 'soft': density = 1e-300 is outside the range [0.001, 1e+10] kg/m^3" in msg
    # what the range prevents: the float32 mass is 0, its inverse infinite, and the step 0
    with np.errstate(divide="ignore"):
        table = voxel_material_table([Material(density=1e-300)], 0.001, 0.0)
    assert table[0].min() == 0.0 and not np.isfinite(table).all()


def test_material_and_scene_ranges_keep_the_float32_tables_finite_at_every_corner():
    """Build the extreme corners: every derived constant finite and normal, the time step > 0."""
    e_lo, e_hi, _ = MATERIAL_RANGES["youngs_modulus"]
    rho_lo, rho_hi, _ = MATERIAL_RANGES["density"]
    tiny, huge = np.finfo(np.float32).tiny, np.finfo(np.float32).max
    corners = itertools.product((e_lo, e_hi), (rho_lo, rho_hi), VOXEL_SIZE_RANGE, (0.0, 100.0),
                                DT_FRAC_RANGE, (0.0, 0.49))
    for e, rho, size, zeta, frac, nu in corners:
        mat = Material(youngs_modulus=e, density=rho, poissons_ratio=nu, cte=1.0, zeta_internal=zeta,
                       zeta_global=zeta, zeta_collision=zeta, mu_static=100.0, mu_kinetic=100.0)
        scene = Scene(grid=np.ones((2, 1, 1), int), materials=[mat], voxel_size=size, gravity=MAX_GRAVITY,
                      floor=True, collisions=True, dt_frac=frac, actuation=Actuation(amplitude=0.5))
        model = build_model(scene)
        tables = np.concatenate([model.mat_voxel.ravel(), model.mat_link.ravel(), model.robot_param.ravel()])
        assert np.isfinite(tables).all() and np.abs(tables).max() < huge / 1e4, (e, rho, size, zeta, frac)
        positive = np.abs(np.concatenate([model.mat_voxel[0, :6], model.mat_link[0, :6]]))
        assert positive[positive > 0].min() > tiny * 1e3, (e, rho, size)
        assert 0 < model.dt < np.inf


@pytest.mark.parametrize(("xyz", "needle"), [
    ((100000, 100000, 1), ("Structure: 100000 x 100000 x 1 = 10,000,000,000 cells is over the limit of "
                           "10,000,000 (the grid alone would take 74.5 GiB)")),
    (("1e300", 1, 1), "Structure/X_Voxels: 1e+300 voxels is over the limit of 10,000,000 cells"),
    ((1, 1, "1e999"), "Structure/Z_Voxels: 1e999 is out of the range of a double"),
])
def test_grid_over_the_limit_is_refused_before_anything_is_allocated(xyz, needle):
    tracemalloc.start()
    try:
        msg = _error(_vxa(structure=_structure(*xyz, "<Layer>1</Layer>")))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert needle in msg
    assert peak < 5 * 2**20  # 74.5 GiB before


def test_zlib_layer_is_inflated_no_further_than_the_layer_size():
    layer = zlib_bomb(256)  # 256 MiB from a 350 KB layer
    assert len(layer) < 400_000
    tracemalloc.start()
    try:
        msg = _error(_vxa(structure=_structure(2, 2, 1, f"<Layer>{layer}</Layer>", "ZLIB")))
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert "Layer[1]: the ZLIB layer inflates to more than the 4 bytes X_Voxels*Y_Voxels allow" in msg
    assert peak < 16 * 2**20


def test_zlib_layer_of_the_right_size_and_a_truncated_one():
    data = base64.b64encode(zlib.compress(bytes([1, 1, 0, 1]))).decode()
    scene = parse_vxa(_vxa(structure=_structure(2, 2, 1, f"<Layer>{data}</Layer>", "ZLIB")))
    assert scene.n_voxels == 3
    cut = base64.b64encode(zlib.compress(bytes([1, 1, 0, 1]))[:-3]).decode()
    assert "ZLIB layer (the compressed data is truncated)" in _error(
        _vxa(structure=_structure(2, 2, 1, f"<Layer>{cut}</Layer>", "ZLIB")))


def test_deep_stop_formula_and_deep_xml_are_refused_without_recursion():
    msg = _error(_vxa(simulator=deep_formula(3000)))
    assert (f"<mtABS> is nested {MAX_XML_DEPTH + 1} elements deep under VXA/Simulator/StopCondition/"
            f"StopConditionFormula/..., deeper than the limit of {MAX_XML_DEPTH}") in msg
    msg = _error(_vxa(simulator=deep_formula(MAX_DEPTH + 50)))  # within the XML limit, over the tree's
    assert f"StopConditionFormula/mtABS: operators nested more than {MAX_DEPTH} deep" in msg
    assert parse_vxa(_vxa(simulator=deep_formula(MAX_DEPTH - 1))).stop_formula(t=-2.0) == 2.0
    msg = _error(_vxa(environment="<a>" * 100_000 + "</a>" * 100_000))
    assert f"<a> is nested {MAX_XML_DEPTH + 1} elements deep under VXA/Environment/a/a/..." in msg


def test_non_utf8_malformed_and_undecodable_xml(tmp_path):
    latin1 = _vxa().replace("<Name>soft", "<Name>m\xe9").encode("latin-1")
    msg = _error(latin1)
    assert re.search(r"bad.vxa:\d+: malformed XML: the file is not UTF-8 \(byte 0xe9 at offset \d+\)", msg)
    declared = latin1.replace(b'<?xml version="1.0"?>', b'<?xml version="1.0" encoding="ISO-8859-1"?>')
    assert parse_vxa(declared).materials[0].name == "m\xe9"  # a declared encoding is honoured
    assert re.search(r"bad.vxa:\d+: malformed XML: unclosed token", _error(_vxa()[:200]))
    bogus = b'<?xml version="1.0" encoding="bogus"?><VXA/>'
    assert "cannot decode the XML (unknown encoding: bogus)" in _error(bogus)
    assert "malformed XML" in _error(bytes(range(256)))
    with pytest.raises(SceneError, match="is a directory, not a scene file"):
        read_vxa(tmp_path)


@pytest.mark.parametrize(("change", "needle"), [
    (("<Lattice_Dim>0.001", "<Lattice_Dim>1e-300"), "Lattice/Lattice_Dim: 1e-300 m is outside the range"),
    (("<Elastic_Mod>1e6", "<Elastic_Mod>1e300"),
     "youngs_modulus = 1e+300 is outside the range [0.01, 1e+13] Pa"),
    (("<CTE>0.01", "<CTE>5"), "cte = 5.0 is outside the range [-1, 1] 1/degC"),
    (("<Density>1000", "<Density>1e999"), "Density: 1e999 is out of the range of a double"),
])
def test_material_and_lattice_values_outside_the_ranges(change, needle):
    assert needle in _error(_vxa().replace(*change))


def test_actuation_that_would_shrink_a_voxel_to_nothing():
    thermal = ("<Thermal><TempEnabled>1</TempEnabled><VaryTempEnabled>1</VaryTempEnabled>"
               "<TempAmplitude>200</TempAmplitude><TempPeriod>0.1</TempPeriod></Thermal>")
    msg = _error(_vxa(environment=thermal))
    assert "material 1 'soft' (cte = 0.01) would shrink to a length factor 1 + cte T = -1 at T = -200" in msg


# ---------------------------------------------------------------------------------------------------
# Fuzzing: mutations of a small valid file fail only with SceneError

SEED = _vxa(
    simulator=("<Integration><DtFrac>0.9</DtFrac></Integration><Damping><BondDampingZ>1</BondDampingZ>"
               "<ColDampingZ>0.8</ColDampingZ><SlowDampingZ>0.01</SlowDampingZ></Damping>"
               "<StopCondition><StopConditionType>2</StopConditionType><StopConditionValue>0.5"
               "</StopConditionValue><StopConditionFormula><mtSUB><mtVAR>t</mtVAR><mtCONST>0.5</mtCONST>"
               "</mtSUB></StopConditionFormula></StopCondition>"),
    environment=("<Fixed_Regions><NumFixed>1</NumFixed><FRegion><PrimType>0</PrimType><X>0</X><Y>0</Y>"
                 "<Z>0</Z><dX>0.5</dX><dY>1</dY><dZ>1</dZ><DofFixed>63</DofFixed><ForceX>0.1</ForceX>"
                 "</FRegion>"
                 "</Fixed_Regions><Gravity><GravEnabled>1</GravEnabled><GravAcc>-9.81</GravAcc>"
                 "<FloorEnabled>1</FloorEnabled></Gravity><Thermal><TempEnabled>1</TempEnabled>"
                 "<VaryTempEnabled>1</VaryTempEnabled><TempAmplitude>10</TempAmplitude>"
                 "<TempPeriod>0.25</TempPeriod></Thermal>"),
    structure=(_structure(2, 2, 2, "<Layer><![CDATA[1101]]></Layer><Layer><![CDATA[1000]]></Layer>")
               .replace("</Structure>", "<PhaseOffset><Layer>0.1, 0.2, 0, 0.3</Layer><Layer>0.5, 0, 0, 0"
                                        "</Layer></PhaseOffset></Structure>")),
).encode()
NUMBERS = [m.span() for m in re.finditer(rb"(?<=>)[-+0-9.e]+(?=<)", SEED)]
ELEMENTS = [m.span() for m in re.finditer(rb"<(\w+)>[^<]*</\1>", SEED)]
ODD_NUMBERS = [b"1e308", b"-1e308", b"1e999", b"-1e999", b"nan", b"NaN", b"inf", b"-5", b"0", b"-0",
               b"1e-320", b"1e-300", b"4294967296", b"123456789012345678901234567890", b"", b"0x10", b"1,5",
               b"1e+300"]


def _mutate(data: bytes, kind: str, a: int, b: int, odd: bytes) -> bytes:
    if kind == "flip":
        i = a % len(data)
        return data[:i] + bytes([data[i] ^ (1 << (b % 8))]) + data[i + 1:]
    if kind == "truncate":
        return data[:a % len(data)]
    if kind == "duplicate":
        lo, hi = ELEMENTS[a % len(ELEMENTS)]
        return data[:hi] + data[lo:hi] + data[hi:] if hi <= len(data) else data
    lo, hi = NUMBERS[a % len(NUMBERS)]
    return data[:lo] + odd + data[hi:] if hi <= len(data) else data


# mostly edits that keep the XML well formed, so most examples reach the reader's checks
MUTATION = st.tuples(st.sampled_from(["flip", "truncate", "duplicate", "duplicate"] + ["number"] * 4),
                     st.integers(0, 10**6), st.integers(0, 7), st.sampled_from(ODD_NUMBERS))


def test_the_fuzzer_seed_is_valid():
    scene = parse_vxa(SEED)
    assert scene.n_voxels == 4 and scene.actuation is not None and scene.boundary_conditions


@settings(max_examples=200, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(MUTATION, min_size=1, max_size=3))
def test_mutated_files_fail_only_with_a_scene_error(mutations):
    data = SEED
    for kind, a, b, odd in mutations:
        # offsets are the seed's: after an earlier edit they land elsewhere, another mutation
        data = _mutate(data, kind, a, b, odd) if data else data
    try:
        scene = parse_vxa(data, source="fuzz.vxa")
    except SceneError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.vxa")
        return
    model = build_model(scene)  # what was accepted builds to finite tables and a positive step
    assert np.isfinite(model.mat_voxel).all() and np.isfinite(model.mat_link).all() and 0 < model.dt < np.inf
