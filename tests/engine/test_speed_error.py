"""Smoke test of `voxevo report speed-error --quick` and behavioural checks of its reference problems."""

from engine import Simulation
from voxevo.tools import speed_error as se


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


def test_walker_converges_at_first_order_over_a_short_run():
    """Over 0.1 s the walker's travel error halves with dt (semi-implicit Euler is first order); over
    a full second it does not converge, because round-off alone moves it (next test)."""
    errors = se.walker_errors((1.0, 0.5, 0.25), duration=0.1, converged=1 / 32)
    assert errors[0] > errors[1] > errors[2], errors
    for a, b in zip(errors, errors[1:], strict=False):
        assert 1.4 < a / b < 2.8, errors


def test_walker_travel_is_sensitive_to_round_off_over_a_second():
    """A 1e-9-voxel change of the initial positions moves the 1-s travel by far more than the dt error of
    a short run: why the long-run walker is no dt-convergence test."""
    travels = se.walker_sensitivity(1.0, eps=1e-9, seeds=3)
    short = se.walker_errors((1.0,), duration=0.1, converged=1 / 32)[0]
    assert max(travels) - min(travels) > 10 * short, (travels, short)


def test_safe_rule_never_exceeds_reference_step():
    for _name, safe, ref, ratio in se.dt_ratios():
        assert safe <= ref and ratio >= 1.0
    assert Simulation(se.beam_scene()).status == "ok"
