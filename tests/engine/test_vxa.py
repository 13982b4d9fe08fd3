"""Tests the VXA/VXC/VXD reader and writer, the math trees and the YAML/JSON scene format."""

from __future__ import annotations

import dataclasses
import locale
import pickle
import re

import numpy as np
import pytest

from engine import load_scene, read_vxa, write_vxa
from engine.errors import SceneError
from engine.materials import Material
from engine.mathtree import MathTree, first_stop_time, parse_math_tree, stop_after
from engine.scene import Actuation, BoundaryCondition, Box, FractionBox, Scene
from engine.scenefile import parse_scene_text, scene_to_dict, write_scene_file
from engine.vxa import parse_number, parse_vxa, parse_vxa_info, read_vxa_info, scene_to_vxa
from tests.engine.conftest import SHARED

needs_shared = pytest.mark.shared  # deselected without ../shared/vxa (tests/conftest.py)


def _vxa(simulator="", environment="", palette=None, structure=None, version="1.0", vxc_extra="") -> str:
    """A small valid VXA file (2x2x1, two materials), with pieces replaceable."""
    if palette is None:
        palette = "".join(
            f"<Material><Name>m{k}</Name><Mechanical><Elastic_Mod>1e6</Elastic_Mod><Density>1000</Density>"
            f"<CTE>0.01</CTE></Mechanical></Material>" for k in (1, 2))
    if structure is None:
        structure = ('<Structure Compression="ASCII_READABLE"><X_Voxels>2</X_Voxels><Y_Voxels>2</Y_Voxels>'
                     "<Z_Voxels>1</Z_Voxels><Data><Layer><![CDATA[1201]]></Layer></Data></Structure>")
    return (f'<?xml version="1.0"?>\n<VXA Version="{version}">\n<Simulator>{simulator}</Simulator>\n'
            f"<Environment>{environment}</Environment>\n<VXC Version=\"0.94\">{vxc_extra}"
            f"<Palette>{palette}</Palette>\n{structure}\n</VXC>\n</VXA>\n")


# ---------------------------------------------------------------------------------------------------
# Real files


@needs_shared
@pytest.mark.parametrize(("name", "shape", "n_voxels", "n_materials"), [
    ("evosoro/Example_1.vxa", (10, 10, 10), 98, 4),
    ("evosoro/Example_2.vxa", (10, 10, 10), 743, 4),
    ("evosoro/Example_no_actuation.vxa", (10, 10, 10), 98, 4),
    ("evosoro/Example_withPhaseOffset.vxa", (5, 5, 5), 79, 5),
    ("evosoro/SampleSimulation.vxa", (10, 5, 5), 250, 1),
    ("voxcraft-sim/base.vxa", (1, 1, 2), 1, 1),
])
def test_every_shared_file_loads(name, shape, n_voxels, n_materials):
    scene = load_scene(SHARED / name)
    assert scene.grid.shape == shape
    assert scene.n_voxels == n_voxels
    assert len(scene.materials) == n_materials
    assert scene.dt_frac == 0.9
    assert scene.dt_rule == "reference"  # DtFrac is a fraction of VoxCAD's recommended step


@needs_shared
def test_all_shared_vxa_files_are_covered():
    assert len(list(SHARED.glob("*/*.vxa"))) == 6


@needs_shared
def test_example_2_maps_materials_environment_and_legacy_temp_amp():
    scene = read_vxa(SHARED / "evosoro" / "Example_2.vxa")
    assert [m.youngs_modulus for m in scene.materials] == [1e7, 1e7, 1e7, 5e8]
    assert [m.cte for m in scene.materials] == [0.01, 0.0, -0.01, 0.0]
    assert [m.name for m in scene.materials] == ["Active_+", "Passive_Soft", "Active_-", "Passive_Hard"]
    assert scene.materials[0].color == (1.0, 0.0, 0.0, 1.0)
    assert {(m.zeta_internal, m.zeta_collision, m.zeta_global) for m in scene.materials} == {(1, 0.8, 0.001)}
    first = scene.materials[0]
    assert (first.mu_static, first.mu_kinetic, first.density) == (1, 0.5, 1e6)
    # TempAmp 39 - TempBase 25; an evosoro file (Simulator/GA): the size capped at 1 + GrowthAmplitude (0)
    assert scene.actuation == Actuation(amplitude=14.0, period=0.025, clock="absolute", max_length_factor=1.0)
    assert scene.gravity == pytest.approx(27.468) and scene.floor and scene.collisions
    assert scene.stop_time == 0.25 and scene.stop_steps is None
    # layer 0 row y=3 reads "1110001111": index = x + X*y
    assert scene.grid[:, 3, 0].tolist() == [1, 1, 1, 0, 0, 0, 1, 1, 1, 1]
    assert scene.grid[:, 0, 0].tolist() == [1] * 10 and scene.grid[:, 4, 0].tolist() == [0] * 10
    assert any("GA/FitnessFileName" in w for w in scene.warnings)


@needs_shared
def test_example_with_phase_offset_reads_cells_and_init_cm_time():
    scene, info = read_vxa_info(SHARED / "evosoro" / "Example_withPhaseOffset.vxa")
    phase = scene.phase_offset
    assert phase.shape == (5, 5, 5)
    assert phase[0, 0, 0] == pytest.approx(-0.104244694559)
    assert phase[1, 0, 0] == pytest.approx(-0.266681997612)  # x fastest
    assert phase[0, 1, 0] == pytest.approx(-0.0813214404188)  # then y
    assert phase[0, 0, 1] == pytest.approx(-0.125775550687)  # layer 2 is z = 1
    assert phase[4, 4, 4] == pytest.approx(-0.457606936403)
    assert scene.actuation.start_time == 0.3
    assert scene.stop_time == pytest.approx(3.24009463502)
    assert info.temp_base == 25.0 and info.col_system == 3 and info.collision_horizon == 2.0


@needs_shared
def test_example_no_actuation_and_zlib_sample():
    assert read_vxa(SHARED / "evosoro" / "Example_no_actuation.vxa").actuation is None
    scene = read_vxa(SHARED / "evosoro" / "SampleSimulation.vxa")
    assert (scene.grid == 1).all()  # ZLIB layers of ones
    m = scene.materials[0]
    assert (m.model, m.plastic_modulus, m.yield_stress, m.fail_stress) == ("bilinear", 0.5, 0.001, 1.5)
    assert scene.gravity == 0.0 and not scene.floor and not scene.collisions  # GravEnabled 0
    first, second = scene.boundary_conditions
    assert first.fixed == 63 and first.split and second.displacement == (2e-5, 0.0, 0.0)
    assert second.where == FractionBox(0.99, 0.0, 0.0, 0.01, 1.0, 1.0)
    # the face slabs (a hundredth of the workspace) touch the end layers: 25 voxels each, no warning
    assert [int(bc.mask(scene.grid.shape).sum()) for bc in scene.boundary_conditions] == [25, 25]
    assert first.mask(scene.grid.shape)[0].all() and second.mask(scene.grid.shape)[9].all()
    assert not any("region" in w for w in scene.warnings)
    assert not any("MatModel" in w for w in scene.warnings)  # bilinear is simulated, not warned about


@needs_shared
def test_voxcraft_base_and_vxd_defaults():
    base = SHARED / "voxcraft-sim" / "base.vxa"
    scene, info = read_vxa_info(base, SHARED / "voxcraft-sim" / "robot.vxd")
    assert info.dialect == "1.1"
    assert scene.stop_time == 1.0 and scene.stop_steps == 1_000_000
    assert scene.stop_formula(1.5, 0, 0, 0) == 0.5 and scene.stop_formula(0.5, 0, 0, 0) < 0
    assert pickle.loads(pickle.dumps(scene.stop_formula))(2.0, 0, 0, 0) == 1.0
    assert scene.collisions and scene.floor and scene.gravity == 9.81
    assert scene.voxel_size == 0.01 and scene.grid[0, 0, 1] == 1 and scene.grid[0, 0, 0] == 0
    assert scene.materials[0].zeta_internal == 0.1  # no Damping element: the documented defaults
    thermal = ('<VXD><Thermal replace="VXA.Environment.Thermal"><TempEnabled>1</TempEnabled>'
               "<TempAmplitude>3</TempAmplitude><VaryTempEnabled>1</VaryTempEnabled>"
               "<TempPeriod>0.5</TempPeriod></Thermal></VXD>")
    act = parse_vxa(base.read_bytes(), [thermal]).actuation
    assert act == Actuation(amplitude=3.0, period=0.5, contraction_only=True, clock="absolute")
    expand = '<VXD><EnableExpansion replace="VXA.Simulator.EnableExpansion">1</EnableExpansion></VXD>'
    assert not parse_vxa(base.read_bytes(), [thermal, expand]).actuation.contraction_only


@needs_shared
def test_vxd_replaces_structure_and_ignores_children_without_replace():
    vxd = ('<VXD><Structure replace="VXA.VXC.Structure" Compression="ASCII_READABLE"><X_Voxels>2</X_Voxels>'
           "<Y_Voxels>1</Y_Voxels><Z_Voxels>1</Z_Voxels><Data><Layer>11</Layer></Data>"
           "<PhaseOffset><Layer>0.25, 0.5</Layer></PhaseOffset></Structure>"
           "<Lattice><Lattice_Dim>5</Lattice_Dim></Lattice></VXD>")
    base = (SHARED / "voxcraft-sim" / "base.vxa").read_bytes()
    scene = parse_vxa(base, [vxd])
    assert scene.grid.shape == (2, 1, 1) and scene.n_voxels == 2 and scene.voxel_size == 0.01
    assert scene.phase_offset[:, 0, 0].tolist() == [0.25, 0.5]
    one_voxel = vxd.replace("<Layer>11</Layer>", "<Layer>01</Layer>")
    phase = parse_vxa(base, [one_voxel.replace("0.25, 0.5", "0.75")]).phase_offset
    assert phase[:, 0, 0].tolist() == [0, 0.75]  # voxcraft style: one value per non-empty voxel
    with pytest.raises(SceneError, match=r"PhaseOffset: 3 values, expected 2 \(one per cell\) or 1 \(one"):
        parse_vxa(base, [one_voxel.replace("0.25, 0.5", "0.1, 0.2, 0.3")])


# ---------------------------------------------------------------------------------------------------
# Mapping details


def test_phase_offset_one_value_per_voxel_in_data_order():
    st = ('<Structure Compression="ASCII_READABLE"><X_Voxels>2</X_Voxels><Y_Voxels>2</Y_Voxels>'
          "<Z_Voxels>1</Z_Voxels><Data><Layer>1021</Layer></Data>"
          "<PhaseOffset><Layer>0.1, 0.2, 0.3, </Layer></PhaseOffset></Structure>")
    phase = parse_vxa(_vxa(structure=st)).phase_offset
    assert phase[0, 0, 0] == 0.1 and phase[0, 1, 0] == 0.2 and phase[1, 1, 0] == 0.3 and phase[1, 0, 0] == 0


def test_thermal_static_temperature_and_amplitude_precedence():
    static = "<Thermal><TempEnabled>1</TempEnabled><TempAmp>30</TempAmp><TempBase>25</TempBase></Thermal>"
    assert parse_vxa(_vxa(environment=static)).actuation == Actuation(amplitude=0.0, period=0.1, base=5.0,
                                                                      clock="absolute")
    both = ("<Thermal><TempEnabled>1</TempEnabled><TempAmplitude>2</TempAmplitude><TempAmp>30</TempAmp>"
            "<VaryTempEnabled>1</VaryTempEnabled><TempPeriod>0.2</TempPeriod></Thermal>")
    assert parse_vxa(_vxa(environment=both)).actuation == Actuation(amplitude=2.0, period=0.2, clock="absolute")


def test_gravity_dialects():
    grav = ("<Gravity><GravEnabled>0</GravEnabled><GravAcc>-3</GravAcc><FloorEnabled>1</FloorEnabled>"
            "</Gravity>")
    assert parse_vxa(_vxa(environment=grav)).gravity == 0.0  # VXA 1.0 honours GravEnabled
    assert parse_vxa(_vxa(environment=grav, version="1.1")).gravity == 3.0  # voxcraft: GravAcc wins
    bare = parse_vxa(_vxa())
    assert (bare.gravity, bare.floor, bare.collisions) == (0.0, False, False)
    vc = parse_vxa(_vxa(version="1.1"))
    assert (vc.gravity, vc.floor, vc.collisions) == (9.81, True, True)


@pytest.mark.parametrize(("stop", "expect_time", "expect_steps"), [
    ("<StopConditionType>1</StopConditionType><StopConditionValue>500</StopConditionValue>", None, 500),
    ("<StopConditionType>2</StopConditionType><StopConditionValue>1.5</StopConditionValue>", 1.5, None),
    ("<StopConditionType>3</StopConditionType><StopConditionValue>4</StopConditionValue>", 0.8, None),
    ("<StopConditionType>0</StopConditionType>", None, None),
])
def test_stop_condition_types(stop, expect_time, expect_steps):
    env = "<Thermal><TempPeriod>0.2</TempPeriod></Thermal>"
    scene = parse_vxa(_vxa(simulator=f"<StopCondition>{stop}</StopCondition>", environment=env))
    assert scene.stop_time == (pytest.approx(expect_time) if expect_time else None)
    assert scene.stop_steps == expect_steps


def test_energy_stop_condition_warns_and_uses_formula_time():
    sim = ("<StopCondition><StopConditionType>5</StopConditionType><StopConditionFormula><mtSUB>"
           "<mtVAR>t</mtVAR><mtCONST>2.5</mtCONST></mtSUB></StopConditionFormula></StopCondition>")
    scene = parse_vxa(_vxa(simulator=sim))
    assert scene.stop_time == 2.5
    assert any("StopConditionType: 5" in w for w in scene.warnings)


def test_damping_defaults_when_entries_missing_and_poisson_feature():
    sim = "<Damping><ColDampingZ>0.5</ColDampingZ></Damping>"
    palette = ("<Material><Mechanical><Elastic_Mod>1e6</Elastic_Mod><Density>1e3</Density>"
               "<Poissons_Ratio>0.3</Poissons_Ratio></Mechanical></Material>" * 2)
    m = parse_vxa(_vxa(simulator=sim, palette=palette)).materials[0]
    assert (m.zeta_internal, m.zeta_collision, m.zeta_global, m.poissons_ratio) == (0.1, 0.5, 1.0, 0.0)
    on = sim + "<Features><VolumeEffectsEnabled>1</VolumeEffectsEnabled></Features>"
    assert parse_vxa(_vxa(simulator=on, palette=palette)).materials[0].poissons_ratio == 0.3


def test_boundary_conditions_new_and_legacy_layouts_and_shapes():
    env = ("<Boundary_Conditions><NumBCs>3</NumBCs>"
           "<FRegion><PrimType>0</PrimType><X>0</X><dX>0.5</dX><dY>1</dY><dZ>1</dZ><DofFixed>7</DofFixed>"
           "<ForceZ>-2</ForceZ><TorqueX>1</TorqueX><AngDisplaceY>0.1</AngDisplaceY></FRegion>"
           "<FRegion><PrimType>2</PrimType><X>0.75</X><Y>0.75</Y><Z>0.5</Z><Radius>0.1</Radius></FRegion>"
           "<FRegion><PrimType>3</PrimType></FRegion></Boundary_Conditions>"
           "<Forced_Regions><NumForced>1</NumForced><FRegion><PrimType>1</PrimType><X>0</X><Y>0.25</Y>"
           "<Z>0.5</Z><dX>1</dX><Radius>0.1</Radius><Fixed>1</Fixed></FRegion></Forced_Regions>")
    scene = parse_vxa(_vxa(environment=env))
    box, sphere, cyl = scene.boundary_conditions
    assert (box.fixed, box.force, box.torque, box.rotation) == (7, (0, 0, -2), (1, 0, 0), (0, 0.1, 0))
    assert box.split
    assert box.mask(scene.grid.shape)[:, :, 0].tolist() == [[True, True], [False, False]]
    # VoxCAD's sphere touches a voxel whose centre is nearer than Radius * 2 (the largest workspace
    # dimension, in pitches) + sqrt(3)/2: 0.2 + 0.866 reaches the two edge neighbours (1 pitch), not the
    # diagonal one (1.414)
    assert np.argwhere(sphere.where).tolist() == [[0, 1, 0], [1, 0, 0], [1, 1, 0]]
    assert np.argwhere(cyl.where).tolist() == [[0, 0, 0], [1, 0, 0]] and cyl.fixed == 63
    assert any("PrimType: 3" in w for w in scene.warnings)


def test_unmodelled_settings_warn_once_each_with_their_path():
    sim = ("<Features><MaxVelLimitEnabled>1</MaxVelLimitEnabled><FluidDampEnabled>1</FluidDampEnabled>"
           "</Features><Integration><Integrator>0</Integrator></Integration>")
    env = "<Gravity><FloorSlope>0.2</FloorSlope></Gravity>"
    extra = "<Lattice><X_Dim_Adj>0.5</X_Dim_Adj><Y_Dim_Adj>1</Y_Dim_Adj></Lattice>"
    warnings = parse_vxa(_vxa(simulator=sim, environment=env, vxc_extra=extra)).warnings
    assert "VXA/Simulator/Features/MaxVelLimitEnabled = '1': not modelled by voxevo, ignored" in warnings
    assert any(w.startswith("VXA/Environment/Gravity/FloorSlope") for w in warnings)
    assert any(w.startswith("VXA/VXC/Lattice/X_Dim_Adj") for w in warnings)
    assert not any("FluidDamp" in w or "Y_Dim_Adj" in w or "Integrator" in w for w in warnings)


def test_bare_vxc_and_base64_and_legacy_092_data(tmp_path):
    body = _vxa().split("<VXC", 1)[1].rsplit("</VXA>", 1)[0]
    path = tmp_path / "robot.vxc"
    path.write_text("<VXC" + body)
    scene = load_scene(path)
    assert scene.grid[:, :, 0].T.tolist() == [[1, 2], [0, 1]] and scene.name == "robot"
    b64 = _vxa(structure='<Structure Compression="BASE64"><X_Voxels>2</X_Voxels><Y_Voxels>1</Y_Voxels>'
                         "<Data><Layer>AQI=</Layer></Data></Structure>")
    assert parse_vxa(b64).grid[:, 0, 0].tolist() == [1, 2]
    legacy = _vxa(structure='<Structure Compression="ASCII_READABLE"><X_Voxels>2</X_Voxels><Y_Voxels>1'
                            "</Y_Voxels><Z_Voxels>2</Z_Voxels><Data>\n12\n01\n</Data></Structure>")
    assert parse_vxa(legacy).grid[:, 0, :].tolist() == [[1, 0], [2, 1]]


# ---------------------------------------------------------------------------------------------------
# Errors


def _error(tmp_path, text: str) -> str:
    path = tmp_path / "bad.vxa"
    path.write_text(text)
    with pytest.raises(SceneError) as exc:
        read_vxa(path)
    message = str(exc.value)
    assert "\n" not in message and message.startswith(str(path))
    return message


def test_error_malformed_xml_names_file_and_line(tmp_path):
    assert ":3: malformed XML" in _error(tmp_path, '<?xml version="1.0"?>\n<VXA>\n<Simulator></Sim>\n</VXA>')


def test_error_unknown_root(tmp_path):
    assert "unknown root element <Robot>" in _error(tmp_path, "<Robot/>")


def test_error_palette_lacks_material(tmp_path):
    st = ('<Structure Compression="ASCII_READABLE"><X_Voxels>2</X_Voxels><Y_Voxels>2</Y_Voxels>'
          "<Z_Voxels>1</Z_Voxels><Data><Layer>1105</Layer></Data></Structure>")
    msg = _error(tmp_path, _vxa(structure=st))
    assert "Structure/Data/Layer[1] (z=0): voxel (x=1, y=1) uses material 5 but the palette has 2" in msg


def test_error_empty_structure(tmp_path):
    zeros = _vxa().replace("1201", "0000")
    assert "structure is empty" in _error(tmp_path, zeros)
    no_x = _vxa().replace(">2</X_Voxels", ">0</X_Voxels")
    assert "VXA/VXC/Structure: the structure is empty" in _error(tmp_path, no_x)


def test_error_layer_of_wrong_length(tmp_path):
    msg = _error(tmp_path, _vxa().replace("1201", "120"))
    assert "Data/Layer[1]: expected 4 entries (X_Voxels*Y_Voxels = 2*2), got 3" in msg
    extra = _vxa().replace("</Layer>", "</Layer><Layer>1111</Layer>")
    assert "2 Layer elements, Z_Voxels says 1" in _error(tmp_path, extra)


@pytest.mark.parametrize(("field", "value"), [("Elastic_Mod", "0"), ("Density", "-5")])
def test_error_nonpositive_modulus_or_density(tmp_path, field, value):
    palette = ("<Material><Name>soft</Name><Mechanical><Elastic_Mod>1e6</Elastic_Mod><Density>1e3</Density>"
               "</Mechanical></Material>" * 2)
    palette = re.sub(f"<{field}>[^<]*</{field}>", f"<{field}>{value}</{field}>", palette)
    msg = _error(tmp_path, _vxa(palette=palette))
    assert f"VXA/VXC/Palette/Material[1] 'soft': {field} = {float(value)!r} must be > 0" in msg


def test_error_number_that_does_not_parse(tmp_path):
    msg = _error(tmp_path, _vxa(simulator="<Integration><DtFrac>0,9</DtFrac></Integration>"))
    assert "VXA/Simulator/Integration/DtFrac: '0,9' is not a number" in msg


def test_error_vxd_and_region_and_formula(tmp_path):
    with pytest.raises(SceneError, match="robot.vxd: unknown VXD root <VXA>"):
        parse_vxa_info(_vxa(), ["<VXA/>"], vxd_sources=["robot.vxd"])
    msg = _error(tmp_path, _vxa(environment="<Boundary_Conditions><NumBCs>1</NumBCs><FRegion><X>0</X>"
                                            "</FRegion></Boundary_Conditions>"))
    assert "VXA/Environment/Boundary_Conditions/FRegion[1]: missing PrimType" in msg
    sim = "<StopCondition><StopConditionFormula><mtVAR>hit</mtVAR></StopConditionFormula></StopCondition>"
    assert "StopConditionFormula: uses ['hit']" in _error(tmp_path, _vxa(simulator=sim))


# ---------------------------------------------------------------------------------------------------
# Numbers and locale


@pytest.mark.parametrize(("text", "value"), [
    ("1e+007", 1e7), ("500e+006", 5e8), (" 0.9 ", 0.9), ("1e+3", 1e3), ("-.5", -0.5), ("7.", 7.0),
    ("1.7378e-005", 1.7378e-5),
])
def test_parse_number_like_atof(text, value):
    assert parse_number(text, "X") == value


@pytest.mark.parametrize("text", ["0,9", "", "1_000", "nan", "inf", "1e", "abc"])
def test_parse_number_rejects(text):
    with pytest.raises(SceneError, match="A/B: .* is not a number"):
        parse_number(text, "A/B")


def test_reading_and_writing_never_consult_the_locale(monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("locale used")

    for name in ("atof", "localeconv", "setlocale", "format_string", "str"):
        monkeypatch.setattr(locale, name, boom)
    scene = parse_vxa(_vxa(simulator="<Integration><DtFrac>0.5</DtFrac></Integration>"))
    assert parse_vxa(scene_to_vxa(scene)).dt_frac == 0.5


def test_comma_locale_does_not_change_parsing():
    old = locale.setlocale(locale.LC_NUMERIC)
    for name in ("de_DE.UTF-8", "de_DE.utf8", "fr_FR.UTF-8"):
        try:
            locale.setlocale(locale.LC_NUMERIC, name)
            break
        except locale.Error:
            continue
    try:
        text = scene_to_vxa(parse_vxa(_vxa(simulator="<Integration><DtFrac>0.75</DtFrac></Integration>")))
        assert "<DtFrac>0.75</DtFrac>" in text and parse_vxa(text).dt_frac == 0.75
    finally:
        locale.setlocale(locale.LC_NUMERIC, old)


# ---------------------------------------------------------------------------------------------------
# Math trees


def _tree(xml: str) -> MathTree:
    import xml.etree.ElementTree as ET

    return parse_math_tree(ET.fromstring(f"<F>{xml}</F>"), "F", parse_number)


def test_math_tree_operators_and_operand_order():
    t = _tree("<mtDIV><mtSUB><mtVAR>x</mtVAR><mtCONST>1</mtCONST></mtSUB><mtCONST>4</mtCONST></mtDIV>")
    assert t(0, 9, 0, 0) == 2.0  # (x - 1) / 4, first child OP second
    assert _tree("<mtPOW><mtCONST>2</mtCONST><mtCONST>3</mtCONST></mtPOW>")() == 8.0
    assert _tree("<mtGREATERTHAN><mtVAR>z</mtVAR><mtCONST>0.1</mtCONST></mtGREATERTHAN>")(0, 0, 0, 0.2) == 1.0
    assert _tree("<mtSIN><mtMUL><mtPI/><mtVAR>t</mtVAR></mtMUL></mtSIN>")(0.5) == pytest.approx(1.0)
    assert _tree("<mtNOT><mtCONST>0</mtCONST></mtNOT>")() == 1.0
    assert _tree("<mtNORMALCDF><mtCONST>0</mtCONST></mtNORMALCDF>")() == pytest.approx(0.5)
    assert _tree("<mtAND><mtCONST>1</mtCONST><mtCONST>0</mtCONST></mtAND>")() == 0.0
    with pytest.raises(SceneError, match="F/mtSUB: mtSUB takes 2 operand"):
        _tree("<mtSUB><mtVAR>t</mtVAR></mtSUB>")
    with pytest.raises(SceneError, match="unknown math-tree operator 'mtFOO'"):
        _tree("<mtFOO/>")


def test_first_stop_time():
    assert first_stop_time(stop_after(1.0)) == 1.0
    assert first_stop_time(stop_after(37.25)) == pytest.approx(37.25, abs=1e-9)
    assert first_stop_time(_tree("<mtCONST>-1</mtCONST>")) is None
    assert first_stop_time(_tree("<mtSIN><mtVAR>t</mtVAR></mtSIN>")) == pytest.approx(0.0, abs=1e-9)


# ---------------------------------------------------------------------------------------------------
# Writing and round trips


def _rich_scene() -> Scene:
    rng = np.random.default_rng(3)
    grid = rng.integers(0, 4, size=(4, 3, 2))
    grid[0, 0, 0] = 1
    mats = [Material(name="soft", youngs_modulus=1e6, density=1e3, cte=0.01, temp_phase=0.25, mu_static=1.0,
                     mu_kinetic=0.5, zeta_internal=1.0, zeta_global=1e-3, zeta_collision=0.8,
                     poissons_ratio=0.3, color=(1.0, 0.0, 0.0, 0.5)),
            Material(name="hard & <x>", youngs_modulus=5e8, density=1.5e3, model="bilinear", yield_stress=1e5,
                     plastic_modulus=1e6, fail_stress=2e5, zeta_internal=1.0, zeta_global=1e-3,
                     zeta_collision=0.8, poissons_ratio=0.3),
            Material(name="curve", youngs_modulus=1e6, density=1e3, model="data", strain_data=(0.0, 0.1),
                     stress_data=(0.0, 1e5), fail_stress=1e5,  # VoxCAD fails a data curve at its end
                     zeta_internal=1.0, zeta_global=1e-3, zeta_collision=0.8)]
    mask = np.zeros(grid.shape, dtype=bool)
    mask[3, 2, 1] = mask[2, 2, 1] = True
    bcs = [BoundaryCondition(Box((0, 0, 0), (1, 3, 2)), fixed=63),
           BoundaryCondition(FractionBox(0.5, 0, 0, 0.5, 1, 0.5), force=(0.0, 0.0, -3.0), split=True),
           BoundaryCondition(mask, fixed=7, displacement=(1e-4, 0, 0), torque=(0.1, 0, 0)),
           BoundaryCondition([(1, 1, 1)], force=(1.0, 2.0, 3.0), rotation=(0.0, 0.2, 0.0), fixed=56)]
    return Scene(grid=grid, materials=mats, voxel_size=0.01, gravity=9.81, floor=True, collisions=True,
                 actuation=Actuation(amplitude=14.0, period=0.25, start_time=0.5, contraction_only=True),
                 phase_offset=rng.uniform(-0.5, 0.5, size=grid.shape), boundary_conditions=bcs, dt_frac=0.7,
                 stop_time=3.0, stop_steps=20_000, stop_formula=stop_after(3.0), volume_effects=True, name="rich")


def _per_voxel_loads(scene: Scene) -> dict:
    """Per voxel: fixed bits, prescribed motion and summed loads (BC regions may be split differently).

    Only cells with material count, as in the builder (and VoxCAD): a condition on an empty cell has no effect.
    """
    out: dict = {}
    for bc in scene.boundary_conditions:
        mask = bc.mask(scene.grid.shape) & (scene.grid > 0)
        share = 1.0 / max(mask.sum(), 1) if bc.split else 1.0
        for ijk in map(tuple, np.argwhere(mask).tolist()):
            empty = (0, (0, 0, 0), (0, 0, 0), np.zeros(3), np.zeros(3))
            fixed, disp, rot, force, torque = out.get(ijk, empty)
            if bc.fixed:
                disp, rot = bc.displacement, bc.rotation
            out[ijk] = (fixed | bc.fixed, disp, rot, force + np.multiply(bc.force, share),
                        torque + np.multiply(bc.torque, share))
    return {k: (f, tuple(d), tuple(r), tuple(np.round(fo, 12)), tuple(np.round(to, 12)))
            for k, (f, d, r, fo, to) in out.items()}


def test_round_trip_write_read(tmp_path):
    scene = _rich_scene()
    path = tmp_path / "rich.vxa"
    write_vxa(scene, path)
    back = read_vxa(path)
    assert np.array_equal(back.grid, scene.grid)
    assert back.materials == scene.materials
    assert (back.voxel_size, back.gravity, back.floor, back.collisions) == (0.01, 9.81, True, True)
    # VXA means VoxCAD's absolute clock; start 0.5 s is two whole periods, so no phase moves
    assert back.actuation == dataclasses.replace(scene.actuation, clock="absolute")
    assert np.array_equal(back.phase_offset, scene.phase_offset)
    assert _per_voxel_loads(back) == _per_voxel_loads(scene)
    assert (back.stop_time, back.stop_steps, back.dt_frac) == (3.0, 20_000, 0.7)
    assert back.stop_formula == stop_after(3.0)
    assert back.name == "rich"


def test_written_file_has_voxcad_sections_and_reads_without_unexpected_warnings():
    text = scene_to_vxa(_rich_scene())
    for piece in ('<VXA Version="1.0">', "<VoxevoDtRule>safe</VoxevoDtRule>", "<VoxevoDtFrac>0.7</VoxevoDtFrac>",
                  "<BondDampingZ>", "<SelfColEnabled>1",
                  "<StopConditionType>2</StopConditionType>", "<FloorEnabled>1</FloorEnabled>",
                  "<TempPeriod>0.25</TempPeriod>", '<VXC Version="0.94">', "<Lattice_Dim>0.01</Lattice_Dim>",
                  '<Structure Compression="ASCII_READABLE">', "<PhaseOffset>", "hard &amp; &lt;x&gt;"):
        assert piece in text
    warnings = parse_vxa(text).warnings
    assert all("MatModel" in w or "VolumeEffectsEnabled" in w for w in warnings), warnings


def test_write_falls_back_to_base64_beyond_nine_materials_and_static_actuation():
    mats = [Material(name=f"m{k}") for k in range(12)]
    grid = np.arange(13).reshape(13, 1, 1)
    scene = Scene(grid=grid, materials=mats, actuation=Actuation(amplitude=0.0, period=0.3, base=-2.0))
    text = scene_to_vxa(scene)
    assert 'Compression="BASE64"' in text
    back = parse_vxa(text)
    assert np.array_equal(back.grid, grid) and back.actuation == dataclasses.replace(scene.actuation, clock="absolute")
    assert back.materials == mats


def test_strict_writer_refuses_what_vxa_cannot_say():
    scene = Scene(grid=np.ones((1, 1, 1), dtype=int), materials=[Material()],
                  actuation=Actuation(amplitude=1.0, base=2.0), stop_formula=lambda t, x, y, z: t - 1)
    with pytest.raises(SceneError, match="cannot be written to VXA exactly") as exc:
        scene_to_vxa(scene, strict=True)
    assert "actuation base 2.0 with amplitude 1.0" in str(exc.value)
    assert "stop_formula is a Python" in str(exc.value)
    text = scene_to_vxa(scene)  # the default writes the nearest file and notes the losses
    assert "<!-- voxevo: actuation base" in text and parse_vxa(text).actuation.amplitude == 1.0


# ---------------------------------------------------------------------------------------------------
# YAML/JSON scene files

_YAML = """
name: walker
voxel_size: 0.01
materials:
  soft: {youngs_modulus: 1e6, density: 1000, cte: 0.01, color: [1, 0, 0]}
  hard: {youngs_modulus: 1.0e+8, density: "1e3"}
grid:
  legend: {".": empty, s: soft, h: hard}
  layers:
    - ["sss", "h.h"]
    - |
      sss
      ss.
environment: {gravity: 9.81, floor: true, collisions: true}
actuation: {amplitude: 14, period: 0.25, start_time: 0.5}
phase_offset: 0.25
boundary_conditions:
  - {box: {lo: [0, 0, 0], hi: [1, 2, 2]}, fixed: all}
  - {voxels: [[2, 1, 0]], force: [0, 0, -1], fixed: [x, y]}
  - {fraction_box: [0, 0, 0, 1, 1, 0.5], torque: [0, 0, 1], split: true}
simulation: {stop_time: 2.0, dt_frac: 0.9}
"""


def test_yaml_scene_file(tmp_path):
    path = tmp_path / "walker.yaml"
    path.write_text(_YAML)
    scene = load_scene(path)
    assert scene.grid.shape == (3, 2, 2)
    assert scene.grid[:, :, 0].T.tolist() == [[1, 1, 1], [2, 0, 2]]
    assert scene.grid[:, :, 1].T.tolist() == [[1, 1, 1], [1, 1, 0]]
    assert scene.materials[1].youngs_modulus == 1e8 and scene.materials[0].color == (1.0, 0.0, 0.0, 1.0)
    assert (scene.gravity, scene.floor, scene.collisions) == (9.81, True, True)
    assert (scene.stop_time, scene.dt_frac) == (2.0, 0.9)
    assert scene.actuation == Actuation(amplitude=14.0, period=0.25, start_time=0.5)
    assert (scene.phase_offset == 0.25).all()
    assert [bc.fixed for bc in scene.boundary_conditions] == [63, 3, 0]
    out = tmp_path / "again.json"
    write_scene_file(scene, out)
    back = load_scene(out)
    assert np.array_equal(back.grid, scene.grid) and back.materials == scene.materials
    assert _per_voxel_loads(back) == _per_voxel_loads(scene) and back.actuation == scene.actuation


@pytest.mark.parametrize(("change", "message"), [
    (("gravity: 9.81", "gravty: 9.81"),
     r"walker.yaml: environment.gravty: unknown key \(allowed: collisions, drag, floor, gravity\)"),
    (("cte: 0.01", "cte: 0.01, E: 5"), r"materials.soft.E: unknown key"),
    (("s: soft,", "s: sof,"), r"grid.legend.s: unknown material 'sof'"),
    (('"h.h"', '"h.x"'), r"grid.layers\[0\]\[1\]: character 'x' is not in the legend"),
    (('"h.h"', '"h."'), r"grid.layers\[0\] row 1: layers must all be 2 rows of 3"),
    (("dt_frac: 0.9", 'dt_frac: "0,9"'), r"simulation.dt_frac: '0,9' is not a number"),
    (("fixed: all", "fixed: most"), r"boundary_conditions\[0\].fixed: expected 'all'"),
    (("density: 1000", "density: 0"), r"materials.soft 'soft': density = 0.0 must be > 0"),
    (("name: walker", "name: [walker"), r"walker.yaml:\d+: malformed YAML"),
])
def test_scene_file_errors_name_the_key_path(tmp_path, change, message):
    path = tmp_path / "walker.yaml"
    path.write_text(_YAML.replace(*change))
    with pytest.raises(SceneError, match=message):
        load_scene(path)


def test_json_scene_and_nested_lists_and_dispatch_errors(tmp_path):
    text = ('{"materials": {"a": {}, "b": {"youngs_modulus": 2e6}}, '
            '"grid": {"layers": [[[1, "b"], [0, null]]]}, "phase_offset": [[[0.1, 0.2], [0, 0]]]}')
    scene = parse_scene_text(text, json_format=True)
    assert scene.grid[:, :, 0].T.tolist() == [[1, 2], [0, 0]] and scene.phase_offset[1, 0, 0] == 0.2
    assert scene_to_dict(scene)["grid"]["layers"] == [["12", "00"]]
    with pytest.raises(SceneError, match=r"x.json:1: malformed JSON"):
        parse_scene_text("{", source="x.json", json_format=True)
    with pytest.raises(SceneError, match="unknown scene file type '.txt'"):
        load_scene(tmp_path / "scene.txt")


def test_ascii_readable_indices_above_nine_use_characters_after_nine():
    palette = "".join(f"<Material><Name>m{k}</Name><Mechanical><Elastic_Mod>1e6</Elastic_Mod>"
                      "<Density>1e3</Density></Mechanical></Material>" for k in range(11))
    st = ('<Structure Compression="ASCII_READABLE"><X_Voxels>3</X_Voxels><Data><Layer>:;0</Layer>'
          "</Data></Structure>")
    assert parse_vxa(_vxa(palette=palette, structure=st)).grid[:, 0, 0].tolist() == [10, 11, 0]


def test_importing_the_vxa_modules_does_not_import_numba():
    import subprocess
    import sys

    code = "import sys, engine.vxa, engine.scenefile, engine.mathtree; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_the_scene_file_format_does_not_import_the_vxa_reader():
    """engine.vxa imports engine.scenefile (load_scene dispatches to it), never the other way round,
    not even inside a function."""
    import ast

    import engine.scenefile

    with open(engine.scenefile.__file__, encoding="utf-8") as f:
        tree = ast.parse(f.read())
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert "engine.scene" in imported  # the walk sees the module's imports
    assert not {m for m in imported if m == "engine.vxa" or m.startswith("engine.vxa.")}


def test_volume_effects_round_trip_as_the_scene_says():
    """VolumeEffectsEnabled is written from the scene, not from nu. Without volume effects nu still
    sets the beams' shear modulus: our export marks that (VoxevoPoissonInShear) so it reads back with
    nu, while a tool's file with VolumeEffectsEnabled = 0 reads with nu = 0, as VoxCAD reads it."""
    mat = Material(poissons_ratio=0.3)
    for volume in (False, True):
        scene = Scene(grid=np.ones((2, 1, 1), dtype=int), materials=[mat], volume_effects=volume)
        text = scene_to_vxa(scene)
        back = parse_vxa(text)
        assert back.volume_effects is volume and back.materials[0].poissons_ratio == 0.3
        assert not [w for w in back.warnings if "VoxevoPoissonInShear" in w]
        foreign = parse_vxa(text.replace("<VoxevoPoissonInShear>1</VoxevoPoissonInShear>", ""))
        assert foreign.materials[0].poissons_ratio == (0.3 if volume else 0.0)
