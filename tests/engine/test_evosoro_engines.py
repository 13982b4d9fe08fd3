"""Tests evosoro's two bundled engines as dialects: _voxcad (the growth cap) and _voxcad_land_water (none)."""

from pathlib import Path

from engine.vxa import read_vxa_info
from engine.vxa.reader import parse_vxa_info

FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "vxa"


def test_a_voxcad_file_is_capped_and_a_land_water_file_is_not():
    """The same walker, written for each engine: only _voxcad's holds its voxels at nominal size."""
    voxcad, info = read_vxa_info(FIXTURES / "evosoro_walker.vxa")
    assert info.evosoro_engine == "voxcad" and voxcad.actuation.max_length_factor == 1.0
    land, info = read_vxa_info(FIXTURES / "evosoro_land_water.vxa")
    assert info.evosoro_engine == "land_water" and land.actuation.max_length_factor is None
    # the land_water elements are read, not reported as unmodelled
    assert not [w for w in land.warnings if "FluidEnvironment" in w or "AggregateDrag" in w]


def test_either_land_water_element_marks_the_file_and_growth_amplitude_wins():
    text = (FIXTURES / "evosoro_land_water.vxa").read_text()
    only_drag = text.replace("<FluidEnvironment>0</FluidEnvironment>\n", "")
    assert parse_vxa_info(only_drag)[1].evosoro_engine == "land_water"
    both = text.replace("<Environment>\n", "<Environment>\n<GrowthAmplitude>0.2</GrowthAmplitude>\n", 1)
    scene, info = parse_vxa_info(both)
    assert info.evosoro_engine == "voxcad" and scene.actuation.max_length_factor == 1.2
    assert any("read as a _voxcad file" in w for w in scene.warnings)


def test_files_of_other_tools_are_no_evosoro_engines():
    for name in ("voxcad_cantilever.vxa", "voxcad_tension.vxa"):
        assert read_vxa_info(FIXTURES / name)[1].evosoro_engine is None
