"""The researcher's command line (issue 14): help, version, runs and run control, units, worker
progress, error lines, closed pipes, --retry, the generated config reference and scenes report,
and docs that stay inside the repo."""

from __future__ import annotations

import importlib.metadata
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from server.local import LocalServer
from voxevo.cli import HELP_ORDER, _no_repeated_path, main

ROOT = Path(__file__).resolve().parents[1]
CANTILEVER = ROOT / "tests" / "fixtures" / "vxa" / "voxcad_cantilever.vxa"


def _command_lines(text: str) -> list[str]:
    """The lines of `voxevo --help` that list the commands."""
    lines = text.splitlines()
    start = lines.index("  COMMAND") + 1
    return [line for line in lines[start:] if line.startswith("    ")]


def test_help_lists_up_first_and_every_command_on_one_line(capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "80")  # a narrow terminal still gets one line per command
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    lines = _command_lines(capsys.readouterr().out)
    names = [line.split()[0] for line in lines]
    assert names[0] == "up"
    assert names == [n for n in HELP_ORDER if n in names] and set(HELP_ORDER) <= set(names)
    for line in lines:  # a name, then its description on the same line
        assert re.match(r"^    \S+ {2,}\S", line), line


def test_version_comes_from_the_package_metadata(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"voxevo {importlib.metadata.version('voxevo')}"


def test_an_error_does_not_repeat_the_path(tmp_path, capsys):
    assert _no_repeated_path("a.vxa: a.vxa:2: malformed XML") == "a.vxa:2: malformed XML"
    assert _no_repeated_path("a.vxa: cannot read") == "a.vxa: cannot read"
    bad = tmp_path / "bad.vxa"
    bad.write_text("<VXA><x>")
    assert main(["replay", str(bad), "--out", str(tmp_path / "x.mp4")]) == 2
    err = capsys.readouterr().err
    assert err.count(str(bad)) == 1 and err.startswith(f"voxevo replay: error: {bad}:1: malformed XML"), err


def test_replay_with_run_alone_replays_the_champion(monkeypatch, tmp_path):
    import voxevo.commands.replay as replay_cli

    seen = {}
    monkeypatch.setattr(replay_cli, "_replay_individual", lambda args, spec: seen.setdefault("rank", args.rank))
    assert main(["replay", "--run", "3", "--out", str(tmp_path / "x.mp4")]) == 1  # the stub returns rank 1
    assert seen["rank"] == 1


def test_fitness_is_printed_with_its_task_unit():
    from evolution.tasks import FITNESS
    from evolution.units import FITNESS_UNIT, fitness_text, run_unit

    assert set(FITNESS_UNIT) == set(FITNESS)  # every task says what its fitness is measured in
    assert fitness_text(3.14159, "voxel lengths") == "3.142 voxel lengths"
    assert fitness_text(None, "voxel lengths") == "-"
    assert run_unit({"task": {"kind": "jumping"}}) == FITNESS_UNIT["jumping"]
    assert run_unit({}) == FITNESS_UNIT["locomotion"]  # the default task


@pytest.fixture
def server(tmp_path):
    s = LocalServer(tmp_path / "c.sqlite", evolution="server.noop_evolution", token="secret")
    s.start()
    yield s
    s.stop()


def _submit(server, tmp_path, capsys, population=3) -> None:
    config = tmp_path / "run.yaml"
    config.write_text(f"name: walker\npopulation: {population}\ngenerations: 0\n")
    assert main(["submit", str(config), "--server", server.url, "--token", "secret"]) == 0
    out = capsys.readouterr().out
    assert f"{server.url}/runs/1" in out  # the printed URL carries the real id


def test_runs_lists_and_pause_resume_cancel_move_a_run(server, tmp_path, capsys):
    url = ["--server", server.url]
    assert main(["runs", *url]) == 0
    assert "no runs" in capsys.readouterr().out
    _submit(server, tmp_path, capsys)
    assert main(["runs", *url]) == 0
    header, row = capsys.readouterr().out.splitlines()
    assert header.split()[:3] == ["id", "name", "status"]
    assert row.split()[:3] == ["1", "walker", "running"] and "generation 0/0, 0/3 evaluations (0%)" in row
    assert row.endswith("-")  # no best fitness yet
    assert main(["pause", "1", *url]) == 2  # the server has a token
    assert "HTTP 401" in capsys.readouterr().err
    for verb, status in (("pause", "paused"), ("resume", "running"), ("cancel", "cancelled")):
        assert main([verb, "1", *url, "--token", "secret"]) == 0
        assert capsys.readouterr().out.startswith(f"run 1 'walker': {status} (generation 0/0")
    assert main(["resume", "1", *url, "--token", "secret"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "run 1 is cancelled; cannot resume it" in err


def test_runs_table_shows_best_fitness_with_unit():
    from voxevo.commands.runs import runs_table

    run = {"id": 7, "name": "w", "status": "done", "config": {"task": {"kind": "locomotion"}},
           "progress": {"generation": 2, "generations": 2, "evaluations_done": 9, "evaluations_total": 9,
                        "best_fitness": 1.23456}}
    row = runs_table([run]).splitlines()[1]
    assert row.split()[:3] == ["7", "w", "done"] and row.endswith("1.235 voxel lengths")


def test_a_closed_pipe_ends_quietly():
    proc = subprocess.Popen([sys.executable, "-m", "voxevo", "docs", "config"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # as `voxevo docs config | head -0` would, before anything is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141
    assert "Traceback" not in err and "BrokenPipe" not in err and err == ""


def test_worker_prints_its_progress(server, tmp_path, capsys):
    _submit(server, tmp_path, capsys, population=12)
    cmd = [sys.executable, "-m", "voxevo", "worker", "--server", server.url, "--token", "secret",
           "--processes", "1", "--batch", "2", "--fake-eval", "0.05", "--exit-when-idle", "1",
           "--progress-every", "0.2"]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stderr.startswith(f"voxevo worker: 1 process pulling batches of 2 from {server.url}")
    counts = [int(m) for m in re.findall(r"(\d+) evaluations done \([\d.]+/s over the last", done.stderr)]
    # all 12 of generation 0 (and any re-evaluation of the best at half the time step)
    assert len(counts) >= 2 and counts == sorted(counts) and counts[-1] >= 12, done.stderr


def test_simulate_says_when_retry_rescued_the_run(tmp_path, capsys):
    # 3 x the reference step diverges (3.8 x the safe limit); half of it runs to the end
    out = tmp_path / "r.json"
    assert main(["simulate", str(CANTILEVER), "--time", "0.05", "--dt-frac", "3", "--retry", "--out",
                 str(out)]) == 0
    err = capsys.readouterr().err
    assert "ok:" in err and "rescued by --retry at 1/2 of the step (diverged at 1)" in err


def test_the_config_reference_is_the_generated_one():
    from evolution.config import RunConfig
    from voxevo.commands.docs import config_reference

    committed = (ROOT / "docs" / "config-reference.md").read_text(encoding="utf-8")
    assert committed == config_reference(), "run `voxevo docs config > docs/config-reference.md`"
    for name, field in RunConfig.model_fields.items():
        assert field.description, name
        assert f"| `{name}` |" in committed
    assert "| `task.sim_time` | simulated time of one evaluation, settling included | s | number | `5` | " \
           "0 < x <= 3600 |" in committed


def test_config_reference_reads_units_and_limits():
    from evolution.config import MaterialConfig, RunConfig
    from voxevo.commands.docs import limits_text, split_unit

    assert split_unit("Young's modulus [Pa]") == ("Young's modulus", "Pa")
    assert split_unit("plain words") == ("plain words", "")
    assert limits_text(MaterialConfig.model_fields["youngs_modulus"]) == "0.01 <= x <= 1e13"  # ge beats gt=0
    assert limits_text(MaterialConfig.model_fields["poissons_ratio"]) == "0 <= x < 0.5"
    assert limits_text(RunConfig.model_fields["max_evaluations"]) == "0 < x <= 2^63 - 1"  # inside `| None`


def test_scenes_report_rewrites_its_block(tmp_path):
    from voxevo.tools.scene_report import BEGIN, COMMAND, END, run

    readme = ROOT / "scenes" / "README.md"
    text = readme.read_text(encoding="utf-8")
    assert f"`{COMMAND}`" in text and text.count(BEGIN) == 1 and text.count(END) == 1
    block = text[text.index(BEGIN):text.index(END)]
    assert all(f"| `{name}` |" in block for name in ("resonant_kick", "sheet_over_sphere", "quadruped"))
    copy = tmp_path / "README.md"
    copy.write_text(text.replace(block, BEGIN + "\nstale\n"), encoding="utf-8")
    run(copy, quick=True, log=lambda _msg: None)
    fresh = copy.read_text(encoding="utf-8")
    assert "stale" not in fresh and fresh.startswith(text[:text.index(BEGIN)])
    assert fresh.endswith(text[text.index(END):])
    assert re.search(r"\| `quadruped` \| .* \| 32 \| [\d.e-]+ s \| [\d,]+ \| [\d.]+ s \| COM travels", fresh)
    assert "rings in voxevo with a period of 0.0" in fresh
    copy.write_text("no block\n")
    with pytest.raises(ValueError, match="no generated block"):
        run(copy, quick=True, log=lambda _msg: None)


def test_docs_do_not_point_outside_the_repo():
    pages = [ROOT / "README.md", ROOT / "scenes" / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    outside = re.compile(r"\.\./shared|/work/|(?<![\w.])/tmp/|(?<![\w/.-])shared/|/home/|/Users/")
    found = [f"{p.relative_to(ROOT)}:{k}: {line.strip()}" for p in pages
             for k, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if outside.search(line)]
    assert not found, "\n".join(found)


def test_help_of_every_command_runs(capsys):
    for name in HELP_ORDER:
        with pytest.raises(SystemExit) as done:
            main([name, "--help"])
        assert done.value.code == 0, name
    assert capsys.readouterr().out.count("usage: voxevo") == len(HELP_ORDER)


def test_replay_writes_a_small_gif_beside_the_mp4(tmp_path, capsys):
    """A short replay of the shipped quadruped: the GIF of the same frames stays within a few times the MP4."""
    shutil.copy(ROOT / "scenes" / "quadruped.yaml", tmp_path / "q.yaml")
    start = time.perf_counter()
    assert main(["replay", str(tmp_path / "q.yaml"), "--out", str(tmp_path / "q.mp4"), "--gif", "--duration",
                 "0.5", "--width", "320", "--height", "240", "--camera", "fixed"]) == 0
    out = capsys.readouterr().out
    assert "fixed camera" in out and "frames at 15 fps" in out
    mp4, gif = (tmp_path / "q.mp4").stat().st_size, (tmp_path / "q.gif").stat().st_size
    assert gif < 3 * mp4, (gif, mp4)
    assert time.perf_counter() - start < 60


class _LateQueue:
    """A warm-up child's report queue whose one report arrives `after` seconds from now."""

    def __init__(self, report, after: float) -> None:
        self.report, self.at = report, time.monotonic() + after

    def empty(self) -> bool:
        return self.report is None or time.monotonic() < self.at

    def get(self):
        report, self.report = self.report, None
        return report


class _Alive:
    exitcode = None

    def is_alive(self) -> bool:
        return True


@pytest.mark.parametrize(("compiled", "said"), [(0, "loaded from the cache in 7 s"), (12, "compiled in 40 s")])
def test_up_says_whether_the_engine_compiled_or_only_loaded(capsys, compiled, said):
    from voxevo.commands.up import WarmUp

    warm = object.__new__(WarmUp)  # its state without the child process: the report comes from the fake queue
    seconds = 40.0 if compiled else 7.0
    warm._queue, warm._proc, warm.QUIET_S = _LateQueue(("batch", (seconds, compiled)), 0.2), _Alive(), 0.05
    warm.batch_s = warm.lone_s = warm.error = None
    warm.batch_compiled = warm.lone_compiled = 0
    warm.wait_batch()
    out = capsys.readouterr().out
    assert "loading the engine's evaluation kernels (a first run compiles them)" in out
    assert out.rstrip().endswith(said)
    assert "first run only" not in out  # the old message, printed on every run
