"""Tests that a VXA file runs as the tool that wrote it runs it: VoxCAD's absolute actuation clock
switched on at InitCmTime, and DtFrac as a fraction of VoxCAD's recommended step (issue 12)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from engine.errors import SceneError
from engine.scenefile import parse_scene_text, scene_to_dict
from engine.simulation import Simulation, simulate
from engine.vxa import parse_vxa, scene_to_vxa
from tests.engine.conftest import SHARED

E, RHO, L = 1e6, 1000.0, 0.001  # Pa, kg/m^3, m: the materials of the files below
AMP, PERIOD, INIT = 14.0, 0.01, 0.0037  # degC, s, s: InitCmTime is 0.37 of a period, mid-cycle
PHASES = (0.1, -0.25)  # per-voxel PhaseOffset of the two voxels, fractions of a period


def _vxa(dt_frac=None, init=INIT, phases=PHASES, extra_integration="", bond_damping=None, simulator="",
         environment="", stop="<StopConditionType>2</StopConditionType><StopConditionValue>0.02</StopConditionValue>",
         cte=0.01) -> str:
    """A 2x1x1 bar of one actuated material (evosoro layout: legacy TempAmp, InitCmTime, PhaseOffset);
    `simulator` and `environment` are extra elements of Simulator and Environment."""
    integration = "" if dt_frac is None else f"<DtFrac>{dt_frac}</DtFrac>"
    damping = "" if bond_damping is None else f"<Damping><BondDampingZ>{bond_damping}</BondDampingZ></Damping>"
    start = "" if init is None else f"<InitCmTime>{init}</InitCmTime>"
    return f"""<?xml version="1.0"?>
<VXA Version="1.0">
<Simulator><Integration>{integration}{extra_integration}</Integration>{damping}
 <StopCondition>{stop}{start}
 </StopCondition>{simulator}</Simulator>
<Environment><Thermal><TempEnabled>1</TempEnabled><TempAmp>{25 + AMP}</TempAmp><TempBase>25</TempBase>
 <VaryTempEnabled>1</VaryTempEnabled><TempPeriod>{PERIOD}</TempPeriod></Thermal>{environment}</Environment>
<VXC Version="0.94"><Lattice><Lattice_Dim>{L}</Lattice_Dim></Lattice>
 <Palette><Material><Name>muscle</Name><Mechanical><Elastic_Mod>{E}</Elastic_Mod><Density>{RHO}</Density>
  <CTE>{cte}</CTE></Mechanical></Material></Palette>
 <Structure Compression="ASCII_READABLE"><X_Voxels>2</X_Voxels><Y_Voxels>1</Y_Voxels><Z_Voxels>1</Z_Voxels>
  <Data><Layer><![CDATA[11]]></Layer></Data>
  <PhaseOffset><Layer><![CDATA[{phases[0]}, {phases[1]}, ]]></Layer></PhaseOffset></Structure>
</VXC></VXA>
"""


def _temperatures_after(sim: Simulation, n: int) -> tuple[float, np.ndarray]:
    """Steps to n and returns (t, T): the temperatures the last step used were set at t = (n - 1) dt."""
    sim.step(n - sim.steps)
    return (n - 1) * sim.dt, sim.state.voxel_temp.copy()


# ---------------------------------------------------------------------------------------------------
# The actuation clock


def test_vxa_switches_on_mid_cycle_on_the_absolute_clock():
    scene = parse_vxa(_vxa())
    assert scene.actuation.clock == "absolute" and scene.actuation.start_time == INIT
    sim = Simulation(scene)
    first_on = math.ceil(INIT / sim.dt - 1e-9)  # the first step whose time is >= InitCmTime
    t, temp = _temperatures_after(sim, first_on)  # the last step before switch-on
    assert t < INIT and np.array_equal(temp, [0.0, 0.0])  # held at TempBase: nominal size
    for n in (first_on + 1, first_on + 2, first_on + 57):
        t, temp = _temperatures_after(sim, n)
        assert t >= INIT
        # evosoro's CVXS_Voxel: TempAmplitude sin(2 pi (CurTime / TempPeriod + phaseOffset))
        expected = [AMP * math.sin(2 * math.pi * (t / PERIOD + p)) for p in PHASES]
        np.testing.assert_allclose(temp, expected, rtol=0, atol=1e-12)
        # not restarted at switch-on (what the from-start clock would give)
        restarted = [AMP * math.sin(2 * math.pi * ((t - INIT) / PERIOD + p)) for p in PHASES]
        assert np.abs(np.subtract(temp, restarted)).max() > 1.0


def test_the_first_temperature_after_switch_on_is_mid_cycle_not_zero():
    # one phase 0 voxel: on the absolute clock T jumps to A sin(2 pi t_on / P) at switch-on
    scene = parse_vxa(_vxa(phases=(0.0, 0.0)))
    sim = Simulation(scene)
    first_on = math.ceil(INIT / sim.dt - 1e-9)
    t, temp = _temperatures_after(sim, first_on + 1)
    assert t == pytest.approx(first_on * sim.dt) and t - INIT < sim.dt
    assert temp[0] == pytest.approx(AMP * math.sin(2 * math.pi * t / PERIOD), abs=1e-12)
    assert abs(temp[0]) > 0.5 * AMP  # 0.37 of a period in: near the trough of the sine, far from 0


def test_from_start_clock_restarts_the_sine_at_start_time():
    scene = parse_vxa(_vxa())
    scene.actuation = dataclasses.replace(scene.actuation, clock="from_start")
    sim = Simulation(scene)
    n = math.ceil(INIT / sim.dt - 1e-9) + 5
    t, temp = _temperatures_after(sim, n)
    expected = [AMP * math.sin(2 * math.pi * ((t - INIT) / PERIOD + p)) for p in PHASES]
    np.testing.assert_allclose(temp, expected, rtol=0, atol=1e-12)


def test_clocks_agree_when_actuation_starts_at_zero():
    a = simulate(parse_vxa(_vxa(init=None)), steps=300)
    scene = parse_vxa(_vxa(init=None))
    scene.actuation = dataclasses.replace(scene.actuation, clock="from_start")
    b = simulate(scene, steps=300)
    assert np.array_equal(a.final_positions, b.final_positions)


def test_batch_path_uses_the_same_clock():
    from engine.batch import simulate_batch

    scenes = [parse_vxa(_vxa()), parse_vxa(_vxa())]
    scenes[1].actuation = dataclasses.replace(scenes[1].actuation, clock="from_start")
    batch = simulate_batch(scenes, steps=2000)
    for scene, res in zip(scenes, batch, strict=True):
        alone = simulate(scene, steps=2000)
        assert np.array_equal(res.final_positions, alone.final_positions)
    assert not np.array_equal(batch[0].final_positions, batch[1].final_positions)


def test_scene_files_keep_the_from_start_default_and_say_their_clock():
    text = """
materials: {m: {youngs_modulus: 1e6, density: 1000, cte: 0.01}}
grid: {legend: {m: m}, layers: [["mm"]]}
actuation: {amplitude: 14, period: 0.25, start_time: 0.3}
"""
    scene = parse_scene_text(text)
    assert scene.actuation.clock == "from_start"
    assert scene_to_dict(scene)["actuation"]["clock"] == "from_start"
    absolute = parse_scene_text(text.replace("start_time: 0.3}", "start_time: 0.3, clock: absolute}"))
    assert absolute.actuation.clock == "absolute"
    with pytest.raises(SceneError, match=r"actuation\.clock: 'wall' is not one of absolute, from_start"):
        parse_scene_text(text.replace("start_time: 0.3}", "start_time: 0.3, clock: wall}"))


def test_scene_rejects_an_unknown_clock():
    scene = parse_vxa(_vxa())
    scene.actuation = dataclasses.replace(scene.actuation, clock="relative")
    with pytest.raises(SceneError, match="actuation clock must be 'absolute' or 'from_start'"):
        scene.validate()


def test_writing_a_from_start_scene_folds_its_start_into_the_phases():
    scene = parse_vxa(_vxa())
    scene.actuation = dataclasses.replace(scene.actuation, clock="from_start")
    back = parse_vxa(scene_to_vxa(scene))
    assert back.actuation == dataclasses.replace(scene.actuation, clock="absolute")
    shift = INIT / PERIOD - math.floor(INIT / PERIOD)
    np.testing.assert_allclose(back.phase_offset[:, 0, 0], np.subtract(PHASES, shift), rtol=0, atol=1e-15)
    a, b = simulate(scene, steps=2000), simulate(back, steps=2000)
    np.testing.assert_allclose(b.final_positions, a.final_positions, rtol=0, atol=1e-15)


# ---------------------------------------------------------------------------------------------------
# The time step


def _recommended_step() -> float:
    """VoxCAD's CalcMaxDt for the bar: 1 / (2 pi sqrt(k / m)), k = E L (its linear stiffness), m = rho L^3."""
    return 1.0 / (2 * math.pi * math.sqrt(E * L / (RHO * L**3)))


def test_dt_frac_is_a_fraction_of_the_recommended_step():
    # bond damping 1 (evosoro's value): the safe rule's step is then below the recommended one
    scene = parse_vxa(_vxa(dt_frac=0.5, bond_damping=1))
    assert (scene.dt_rule, scene.dt_frac) == ("reference", 0.5)
    sim = Simulation(scene)
    assert sim.model.dt_reference == pytest.approx(_recommended_step(), rel=1e-6)  # float32 as Voxelyze keeps it
    assert sim.dt == 0.5 * sim.model.dt_reference
    assert not any("safe limit" in w for w in scene.warnings)
    safe = parse_vxa(_vxa(dt_frac=0.5, bond_damping=1))
    safe.dt_rule = "safe"  # what `voxevo simulate --dt-rule safe` asks for
    assert Simulation(safe).dt < sim.dt


def test_a_step_past_the_safe_limit_is_run_and_reported():
    scene = parse_vxa(_vxa(dt_frac=0.9, bond_damping=1))  # evosoro's usual DtFrac and damping
    sim = Simulation(scene)
    assert sim.dt == 0.9 * sim.model.dt_reference
    [warning] = [w for w in scene.warnings if "safe limit" in w]
    assert "--dt-rule safe" in warning
    Simulation(scene)
    assert sum("safe limit" in w for w in scene.warnings) == 1  # reported once per scene


def test_voxevo_written_dt_rule_reads_back_exactly():
    scene = parse_vxa(_vxa())
    scene.dt_rule, scene.dt_frac = "safe", 0.8
    text = scene_to_vxa(scene)
    back = parse_vxa(text)
    assert (back.dt_rule, back.dt_frac) == ("safe", 0.8)
    sim = Simulation(scene)
    assert Simulation(back).dt == sim.dt
    # VoxCAD reads only DtFrac: the same step, as a fraction of its recommended one
    dt_frac = float(text.split("<DtFrac>")[1].split("<")[0])
    assert dt_frac * sim.model.dt_reference == pytest.approx(sim.dt, rel=1e-15)
    with pytest.raises(SceneError, match="Integration/VoxevoDtRule: 'fast' must be 'safe' or 'reference'"):
        parse_vxa(_vxa(extra_integration="<VoxevoDtRule>fast</VoxevoDtRule>"))


def test_simulate_cli_prints_the_step_warning(tmp_path, capsys):
    from voxevo.cli import main

    path = tmp_path / "bar.vxa"
    path.write_text(_vxa(dt_frac=0.9, bond_damping=1))
    assert main(["simulate", str(path), "--out", str(tmp_path / "out.json")]) == 0
    assert "safe limit" in capsys.readouterr().err
    assert main(["simulate", str(path), "--dt-rule", "safe", "--out", str(tmp_path / "out.json")]) == 0
    assert "safe limit" not in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------------
# evosoro's size cap (CVXS_Voxel::EulerStep, evosoro @b95ec957): currScale = (1 + CTE T) nominal, and
# `if (currScale > lastScale && currScale > maxScale) currScale = lastScale` with maxScale =
# (1 + GrowthAmplitude) nominal, GrowthAmplitude 0 when the file has none (CVX_Environment::ReadXML)

GA = "<GA><WriteFitnessFile>1</WriteFitnessFile><FitnessFileName>fitness.xml</FitnessFileName></GA>"


def _length_factors(scene, n: int) -> tuple[float, np.ndarray, np.ndarray]:
    """Steps n times; returns dt, (n, 2) arrays of the temperatures and length factors each step used,
    and the factor 1 + CTE T of those temperatures (the CTE as the engine holds it)."""
    from engine.layout import MV_CTE

    sim = Simulation(scene)
    temps, lens = [], []
    for _ in range(n):
        sim.step(1)
        temps.append(sim.state.voxel_temp.copy())
        lens.append(sim.state.voxel_len.copy())
    temps = np.array(temps)
    return sim.dt, temps, np.array(lens), np.float32(1.0 + sim.model.mat_voxel[0, MV_CTE] * temps)


def _steps(periods: float) -> int:
    return int(periods * PERIOD / Simulation(parse_vxa(_vxa())).dt)


def test_an_evosoro_file_caps_the_length_factor_at_nominal_holding_its_last_value():
    """With Simulator/GA and no GrowthAmplitude the cap is 1: a CTE > 0 voxel follows 1 + CTE T while
    T < 0, and while T > 0 keeps the factor it had (so it stops at its last value below 1, within one
    step's rise of the sine, CTE A 2 pi dt / P, not at 1 itself). Both voxels' phases and the
    mid-cycle switch-on (T > 0 there: held at nominal) are covered."""
    scene = parse_vxa(_vxa(simulator=GA))
    assert scene.actuation.max_length_factor == 1.0
    dt, temps, lens, free = _length_factors(scene, _steps(2.5))
    assert lens.max() <= 1.0
    below = temps < 0
    assert below.sum() > 0.4 * below.size
    np.testing.assert_array_equal(lens[below], free[below])
    assert lens.min() < 1.0 - 0.99 * 0.01 * AMP  # the full contraction
    above = temps[1:] > 0
    np.testing.assert_array_equal(lens[1:][above], lens[:-1][above])  # held
    first_on = math.ceil(INIT / dt - 1e-9)
    assert np.array_equal(lens[:first_on], np.ones((first_on, 2), np.float32))  # nominal before switch-on
    held = lens[1:][above]
    step_rise = 0.01 * AMP * 2 * math.pi * dt / PERIOD
    assert held.min() < 1.0 and 1.0 - held.min() < step_rise  # the last value below the cap


def test_without_ga_the_same_file_expands():
    scene = parse_vxa(_vxa())
    assert scene.actuation.max_length_factor is None
    _, _, lens, free = _length_factors(scene, _steps(1.5))
    np.testing.assert_array_equal(lens, free)
    assert lens.max() > 1.0 + 0.99 * 0.01 * AMP


def test_growth_amplitude_sets_the_cap_and_a_negative_cte_shrinks_on_the_other_half():
    dt, _, lens, _ = _length_factors(parse_vxa(_vxa(environment="<GrowthAmplitude>0.05</GrowthAmplitude>")),
                                     _steps(1.5))
    assert lens.max() <= 1.05 and lens.max() > 1.05 - 0.01 * AMP * 2 * math.pi * dt / PERIOD
    scene = parse_vxa(_vxa(simulator=GA, cte=-0.01))
    _, temps, lens, free = _length_factors(scene, _steps(1.5))
    assert lens.max() <= 1.0
    hot = temps > 0
    np.testing.assert_array_equal(lens[hot], free[hot])
    assert lens.min() < 1.0 - 0.99 * 0.01 * AMP
    with pytest.raises(SceneError, match="GrowthAmplitude: -1.0 caps the voxel size at 0 x nominal"):
        parse_vxa(_vxa(simulator=GA, environment="<GrowthAmplitude>-1</GrowthAmplitude>"))


def test_the_cap_survives_vxa_and_scene_files_and_runs_alike_in_a_batch():
    from engine.batch import simulate_batch

    capped = parse_vxa(_vxa(simulator=GA))
    text = scene_to_vxa(capped)
    assert "<GrowthAmplitude>0.0</GrowthAmplitude>" in text
    assert parse_vxa(text).actuation == capped.actuation
    wider = parse_vxa(_vxa(environment="<GrowthAmplitude>0.25</GrowthAmplitude>"))
    assert parse_vxa(scene_to_vxa(wider)).actuation.max_length_factor == 1.25
    free = parse_vxa(_vxa())
    assert "GrowthAmplitude" not in scene_to_vxa(free) and parse_vxa(scene_to_vxa(free)).actuation == free.actuation
    data = scene_to_dict(capped)["actuation"]
    assert data["max_length_factor"] == 1.0 and "max_length_factor" not in scene_to_dict(free)["actuation"]
    yaml_scene = """
materials: {m: {youngs_modulus: 1e6, density: 1000, cte: 0.01}}
grid: {legend: {m: m}, layers: [["mm"]]}
actuation: {amplitude: 14, period: 0.25, max_length_factor: CAP}
"""
    assert parse_scene_text(yaml_scene.replace("CAP", "1.1")).actuation.max_length_factor == 1.1
    assert parse_scene_text(yaml_scene.replace("CAP", "null")).actuation.max_length_factor is None
    with pytest.raises(SceneError, match="max_length_factor = 0.0 must be > 0"):
        parse_scene_text(yaml_scene.replace("CAP", "0"))
    with pytest.raises(SceneError, match="max_length_factor = nan is not a finite number"):
        parse_scene_text(yaml_scene.replace("CAP", ".nan"))
    batch = simulate_batch([capped, free], steps=2000)
    for scene, res in zip([capped, free], batch, strict=True):
        assert np.array_equal(res.final_positions, simulate(scene, steps=2000).final_positions)
    assert not np.array_equal(batch[0].final_positions, batch[1].final_positions)


def test_a_step_count_stop_runs_one_step_more_in_evosoro_files():
    """evosoro's voxelyzeMain tests StopConditionMet before each step, and that is
    CurStepCount > (int)(StopConditionValue + 0.5): N + 1 steps. VoxCAD files keep N."""
    stop = "<StopConditionType>1</StopConditionType><StopConditionValue>VALUE</StopConditionValue>"
    evosoro = parse_vxa(_vxa(simulator=GA, init=None, stop=stop.replace("VALUE", "200")))
    assert evosoro.stop_steps == 201 and not [w for w in evosoro.warnings if "InitCmTime" in w]
    assert parse_vxa(_vxa(simulator=GA, init=None, stop=stop.replace("VALUE", "199.6"))).stop_steps == 201
    assert parse_vxa(_vxa(init=None, stop=stop.replace("VALUE", "200"))).stop_steps == 200
    late = parse_vxa(_vxa(simulator=GA, stop=stop.replace("VALUE", "200")))
    assert any("keeps stepping until t > InitCmTime" in w for w in late.warnings)
    assert simulate(evosoro).steps == 201


# ---------------------------------------------------------------------------------------------------
# Real files (an extra: deselected without ../shared/vxa, tests/conftest.py)


@pytest.mark.shared
@pytest.mark.parametrize("name", ["Example_1.vxa", "Example_withPhaseOffset.vxa"])
def test_evosoro_files_run_at_their_own_step_on_the_absolute_clock(name):
    scene = parse_vxa((SHARED / "evosoro" / name).read_text())
    assert scene.actuation.clock == "absolute" and scene.dt_rule == "reference"
    res = simulate(scene, time=0.05)
    assert res.ok, res.reason
    assert res.dt == scene.dt_frac * res.dt_reference
