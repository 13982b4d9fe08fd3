"""Smoke test of `voxevo report speed-error --quick` and behavioural checks of its reference problems."""

import pytest

from engine import Simulation
from engine import speed_error as se


def test_quick_report_writes_md_and_png(tmp_path):
    md, png = se.write_report(tmp_path, quick=True)
    assert md.exists() and png.exists() and png.stat().st_size > 0
    text = md.read_text()
    summary = text.split("## Summary", 1)[1].split("##", 1)[0]
    for name, _fn, _unit in se.PROBLEMS:
        assert f"| {name} |" in summary
    assert "all-pairs every step" in text and "surface-pairs with horizon" in text
    assert "float32" in text


def test_thin_cantilever_statics_within_one_percent_at_default_step():
    p = se.statics_point("dt", "safe x1", se.beam_scene(), 2.0)
    assert p.status == "ok" and p.error < 1.0


def test_clapper_arms_really_collide():
    r = se.clapper_rate("surface", 0.5, 0.15)
    assert r["status"] == "ok" and r["peak_force"] > 0


@pytest.mark.xfail(reason="measured not monotone: the walker's COM travel vs a 1/32 run is 1.28, 1.54, 0.60, "
                   "0.79 voxels at fractions 1, 1/2, 1/4, 1/8 over 1 s (friction stick-slip; no dt convergence)",
                   strict=False)
def test_walker_error_shrinks_with_dt_fraction():
    errors = se.walker_errors((1.0, 0.5, 0.25), duration=0.5, converged=1 / 16)
    assert errors[0] > errors[1] > errors[2], errors


def test_safe_rule_never_exceeds_reference_step():
    for _name, safe, ref, ratio in se.dt_ratios():
        assert safe <= ref and ratio >= 1.0
    assert Simulation(se.beam_scene()).status == "ok"
