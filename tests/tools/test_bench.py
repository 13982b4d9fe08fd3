"""Smoke test of `voxevo bench --quick`: it runs and writes the documented fields; nothing is timed."""

import json
from pathlib import Path

from voxevo.cli import main

FIELDS = {"scene", "voxels", "links", "threads", "precision", "steps", "wall_s", "voxel_steps_per_s",
          "voxel_steps_per_s_min", "voxel_steps_per_s_max", "state_bytes_per_voxel", "peak_rss_mb", "status"}


def test_bench_quick_writes_rows(tmp_path):
    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--threads", "1", "--json", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["machine"]["cores"] >= 1
    scenes = {r["scene"] for r in doc["rows"]}
    assert scenes == {"fixed", "floor", "collide", "batch", "batch-collide"}
    for row in doc["rows"]:
        assert FIELDS <= row.keys()
        assert row["voxels"] > 0 and row["steps"] > 0 and row["status"] == "ok"
        assert row["voxel_steps_per_s"] > 0 and row["state_bytes_per_voxel"] > 0


def test_bench_quick_profile(tmp_path):
    out = tmp_path / "profile.json"
    args = ["bench", "--quick", "--profile", "--threads", "1", "--scenes", "collide", "--driver", "serial",
            "--json", str(out)]
    assert main(args) == 0
    prof = json.loads(out.read_text())["profile"]
    assert prof["step_s"] > 0
    phases = {"link forces", "voxel update (incl. floor, friction)", "collision forces"}
    assert phases <= prof["phase_s"].keys()
    assert prof["phase_s"]["link forces"] > 0 and prof["phase_s"]["collision forces"] >= 0


def test_bench_rejects_unknown_scene(capsys):
    assert main(["bench", "--quick", "--scenes", "nope"]) == 2
    assert "unknown scene" in capsys.readouterr().err


def test_bench_quick_features(tmp_path):
    out = tmp_path / "features.json"
    assert main(["bench", "--quick", "--features", "gravity,loads", "--threads", "1", "--json", str(out)]) == 0
    rows = {r["case"]: r for r in json.loads(out.read_text())["features"]}
    assert set(rows) == {"bare", "bare, second copy", "gravity unused", "gravity used", "loads unused",
                         "loads used"}
    assert rows["bare"]["features"] == "-" and rows["bare"]["cost_vs_bare"] == 0.0
    assert rows["gravity unused"]["features"] == "gravity" and rows["loads used"]["features"] == "loads"
    assert all(r["status"] == "ok" and r["voxel_steps_per_s"] > 0 for r in rows.values())


def test_bench_rejects_unknown_feature(capsys):
    assert main(["bench", "--quick", "--features", "wings", "--threads", "1"]) == 2
    assert "unknown feature" in capsys.readouterr().err


def test_bench_against_same_tree(tmp_path):
    """--against runs both engines in their own processes and reports a ratio per round."""
    out = tmp_path / "ab.json"
    root = str(Path(__file__).resolve().parents[2])
    args = ["bench", "--quick", "--against", root, "--threads", "1", "--scenes", "floor", "--repeats", "2",
            "--seconds", "0.02", "--json", str(out)]
    assert main(args) == 0
    res = json.loads(out.read_text())["against"]
    assert len(res["A"]["rates"]) == len(res["B"]["rates"]) == 2
    assert all(r > 0 for r in res["A"]["rates"] + res["B"]["rates"])
    q = res["ratio_this_over_other"]
    assert q["min"] <= q["median"] <= q["max"]


def test_bench_against_rejects_non_checkout(tmp_path, capsys):
    assert main(["bench", "--quick", "--against", str(tmp_path), "--threads", "1"]) == 2
    assert "not a voxevo checkout" in capsys.readouterr().err


def test_bench_modes_register_as_subcommands(monkeypatch, capsys):
    """A module in BENCH_MODULES adds `voxevo bench NAME`; plain `voxevo bench` keeps its options."""
    import types

    import voxevo.tools.bench as bench

    def add_bench_command(modes):
        p = modes.add_parser("probe", help="a test mode")
        p.add_argument("--n", type=int, default=1)
        p.set_defaults(func=lambda args: print(f"probe {args.n}") or 0)

    monkeypatch.setattr(bench, "BENCH_MODULES", (types.SimpleNamespace(add_bench_command=add_bench_command),))
    assert main(["bench", "probe", "--n", "3"]) == 0
    assert capsys.readouterr().out == "probe 3\n"
    from voxevo.cli import build_parser

    args = build_parser().parse_args(["bench", "--quick", "--threads", "1"])
    assert args.func is bench.cmd_bench and args.bench_mode is None
