"""Registers the replay commands: replay (to MP4/GIF), report (plots of a run) and export (VXA/JSON)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from voxevo.commands.common import CliError, server_args
from voxevo.commands.common import client as service_client

MISMATCH_EXIT = 3  # the replayed fitness differs from the stored one


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add `replay`, `report` and `export` to the `voxevo` parser."""
    _add_replay(subparsers)
    _add_report(subparsers)
    _add_export(subparsers)




def _service_call(what: str, call: Any, *params: Any) -> Any:
    """Runs one client call, turning a refusal into a one-line CLI error naming `what`."""
    from worker.client import ServiceError

    try:
        return call(*params)
    except ServiceError as exc:
        raise CliError(f"{what}: {exc}") from None


# -- replay ---------------------------------------------------------------------------------------------


def _add_replay(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="replay a scene file or a run's individual to MP4 (and GIF)",
        description="Re-simulate a scene file, or an individual of a run from its stored genome and the "
        "run's config, and render it to video. For an individual the replayed fitness must equal the "
        f"stored one to 1e-9 relative; otherwise it warns and exits {MISMATCH_EXIT}. --run RUN alone "
        "replays the run's champion.",
    )
    p.add_argument("scene", nargs="?", type=Path, help="scene file (.vxa, .vxc, .yaml, .json)")
    server_args(p)
    p.add_argument("--run", type=int, help="run id: its champion, or its --rank K-th best")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--rank", type=int, help="the run's K-th best individual (default 1, the champion)")
    who.add_argument("--id", type=int, help="an individual's id")
    p.add_argument("--out", type=Path, required=True, help="output file (.mp4, or .gif)")
    p.add_argument("--gif", action="store_true", help="also write a GIF of the same frames beside the MP4")
    p.add_argument("--camera", choices=("fixed", "follow"), default=None,
                   help="fixed: one view throughout; follow: track the robot (default: fixed for a scene "
                   "with fixed voxels, else follow)")
    p.add_argument("--width", type=int, default=640, help="frame width in pixels (default 640, even)")
    p.add_argument("--height", type=int, default=480, help="frame height in pixels (default 480, even)")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    p.add_argument("--duration", type=float, help="simulated seconds (default the task's or scene's)")
    p.add_argument("--azimuth", type=float, default=-60.0, help="camera azimuth in degrees (default -60)")
    p.add_argument("--elevation", type=float, default=25.0, help="camera elevation in degrees (default 25)")
    p.add_argument("--distance", type=float, help="camera distance in m (default: fit the robot)")
    p.add_argument("--allow-mismatch", action="store_true", help="exit 0 even when the fitness differs")
    p.set_defaults(func=_replay)


def _video_spec(args: argparse.Namespace) -> Any:
    from worker.render import VideoSpec

    if args.width < 16 or args.height < 16 or args.fps <= 0:
        raise CliError(f"--width {args.width} --height {args.height} --fps {args.fps:g}: too small")
    if args.out.suffix.lower() != ".gif" and (args.width % 2 or args.height % 2):
        raise CliError(f"MP4 needs an even width and height, not {args.width}x{args.height}")
    return VideoSpec(
        args.width, args.height, args.fps, args.duration, args.azimuth, args.elevation, args.distance
    )


def _replay(args: argparse.Namespace) -> int:
    from_service = args.id is not None or args.rank is not None or args.run is not None
    if (args.scene is None) == (not from_service):
        raise CliError("give a scene file, or --id ID, or --run RUN --rank K (not both)")
    if args.rank is not None and args.run is None:
        raise CliError("--rank needs --run")
    if from_service and args.id is None and args.rank is None:
        args.rank = 1  # --run RUN alone: the champion
    spec = _video_spec(args)
    if args.scene is not None:
        return _replay_scene_file(args, spec)
    return _replay_individual(args, spec)


def _replay_scene_file(args: argparse.Namespace, spec: Any) -> int:
    from engine.errors import SceneError
    from engine.replay import replay_scene
    from engine.vxa import load_scene

    try:
        scene = load_scene(args.scene)
    except (SceneError, OSError) as exc:
        msg = str(exc)  # the reader's messages already start with the file name
        raise CliError(msg if msg.startswith(str(args.scene)) else f"{args.scene}: {msg}") from None
    info = replay_scene(
        scene,
        args.out,
        duration=spec.duration,
        fps=spec.fps,
        width=spec.width,
        height=spec.height,
        camera=spec.camera(),
        label=scene.name or args.scene.name,
        camera_mode=args.camera or "auto",
        gif_path=_gif_path(args),
    )
    _report_video(info, args)
    return 0


def _gif_path(args: argparse.Namespace) -> Path | None:
    """The GIF written beside the MP4 with --gif (none when --out is itself a GIF)."""
    return args.out.with_suffix(".gif") if args.gif and args.out.suffix.lower() != ".gif" else None


def _pick_individual(client: Any, args: argparse.Namespace) -> int:
    """The individual's id: --id, or the run's --rank-th best."""
    if args.id is not None:
        return args.id
    best = _service_call(f"run {args.run}", client.best, args.run, args.rank)
    if args.rank < 1 or len(best) < args.rank:
        raise CliError(f"run {args.run} has {len(best)} evaluated individuals; no rank {args.rank}")
    return int(best[args.rank - 1]["id"])


def _fetch(args: argparse.Namespace) -> tuple[dict, dict]:
    """The individual (with genome) and its run (with the effective config), from the REST API."""
    client = service_client(args)
    try:
        ind_id = _pick_individual(client, args)
        ind = _service_call(f"individual {ind_id}", client.individual, ind_id)
        run = _service_call(f"run {ind['run_id']}", client.run, ind["run_id"])
    finally:
        client.close()
    if args.run is not None and run["id"] != args.run:
        raise CliError(f"individual {ind['id']} belongs to run {run['id']}, not run {args.run}")
    return ind, run


def _replay_individual(args: argparse.Namespace, spec: Any) -> int:
    from engine.replay import replay_scene
    from evolution.config import load_run_config
    from evolution.units import fitness_text, fitness_unit
    from worker.render import individual_scene, rescore

    ind, run = _fetch(args)
    cfg = load_run_config(run["config"])
    unit = fitness_unit(cfg.task.kind)
    score = rescore(cfg, ind["genome"])
    ok = _check_fitness(ind, score, unit)
    if not score.identical:
        _warn("the engine's batch path and a lone Simulation differ: " + "; ".join(score.details))
        ok = False
    try:
        # as worker.render.render_individual, with the camera mode and the GIF of the same frames
        info = replay_scene(
            individual_scene(cfg, ind["genome"]), args.out,
            duration=spec.duration if spec.duration is not None else cfg.task.sim_time, fps=spec.fps,
            width=spec.width, height=spec.height, camera=spec.camera(),
            label=f"fitness {fitness_text(score.fitness, unit)}", camera_mode=args.camera or "auto",
            gif_path=_gif_path(args),
        )
    except ValueError as exc:
        raise CliError(f"individual {ind['id']}: {exc}") from None
    _report_video(info, args)
    return 0 if ok or args.allow_mismatch else MISMATCH_EXIT


def _check_fitness(ind: dict, score: Any, unit: str) -> bool:
    """Compares the replay with the stored evaluation; prints the verdict (a loud warning when off)."""
    from worker.render import FITNESS_RTOL, fitness_matches

    stored, replayed = ind["fitness"], score.fitness
    same = ind["status"] == score.status and fitness_matches(stored, replayed)
    line = (
        f"individual {ind['id']} (run {ind['run_id']}): replayed {score.status} fitness {replayed!r}, "
        f"stored {ind['status']} fitness {stored!r} ({unit})"
    )
    if same:
        print(f"{line}: equal to {FITNESS_RTOL:g} relative")
        return True
    rel = "" if stored is None or replayed is None else f" (relative difference {_rel(stored, replayed):.3g})"
    _warn(f"{line}: THE REPLAY DOES NOT REPRODUCE THE STORED FITNESS{rel}")
    return False


def _rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


def _warn(message: str) -> None:
    print(f"voxevo replay: WARNING: {message}", file=sys.stderr)


def _report_video(info: dict, args: argparse.Namespace) -> None:
    size = os.path.getsize(info["path"])
    print(
        f"wrote {info['path']}: {info['frames']} frames, {info['width']}x{info['height']} at "
        f"{info['fps']:g} fps, {info['sim_time']:.2f} s simulated ({info['status']}), "
        f"{info['camera']} camera, "
        f"{size / 1e3:,.0f} kB, in {info['seconds']:.1f} s (simulation {info['sim_seconds']:.1f} s, "
        f"rendering {info['render_seconds']:.1f} s)"
    )
    gif = info.get("gif")
    if gif:
        print(f"wrote {gif['path']}: {gif['frames']} frames at {gif['fps']:g} fps, "
              f"{gif['bytes'] / 1e3:,.0f} kB")


# -- report ---------------------------------------------------------------------------------------------


def _add_report(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "report", help="plots and a page of a run; or the engine's speed-error and scenes reports",
        description="RUN: plots of a run (fitness per generation, the champion's ancestry) and a page. "
        "speed-error: the engine's speed-against-error report (docs/). scenes: runs the demo scenes and "
        "rewrites the figures of scenes/README.md.",
    )
    p.add_argument("run", type=_report_target, help="a run id, speed-error or scenes")
    server_args(p)
    p.add_argument("--out", type=Path, help="output folder (default report-run<RUN>; docs for speed-error); "
                   "for scenes, the README to rewrite (default scenes/README.md)")
    p.add_argument("--quick", action="store_true", help="speed-error, scenes: a short smoke run")
    p.set_defaults(func=_report)


def _report_target(text: str) -> int | str:
    """A run id, or the name of the speed-against-error report."""
    return text if text in ("speed-error", "scenes") else int(text)


def _report_speed_error(args: argparse.Namespace) -> int:
    from voxevo.tools.speed_error import write_report

    command = "voxevo report speed-error" + (" --quick" if args.quick else "")
    if args.out is not None:
        command += f" --out {args.out}"
    md, png = write_report(args.out or Path("docs"), quick=args.quick, command=command,
                           log=lambda msg: print(msg, file=sys.stderr))
    print(f"wrote {md} and {png}")
    return 0


def _report_scenes(args: argparse.Namespace) -> int:
    from voxevo.tools.scene_report import run

    readme = run(args.out, quick=args.quick, log=lambda msg: print(msg, file=sys.stderr))
    print(f"wrote {readme}")
    return 0


def _report(args: argparse.Namespace) -> int:
    if args.run == "speed-error":
        return _report_speed_error(args)
    if args.run == "scenes":
        return _report_scenes(args)
    from server.plots import ancestry_png, fitness_png

    out = args.out or Path(f"report-run{args.run}")
    client = service_client(args)
    try:
        run = _service_call(f"run {args.run}", client.run, args.run)
        gens = _service_call(f"run {args.run}", client.generations, args.run)
        champion = run["progress"]["best_individual_id"]
        lineage = (
            [] if champion is None else _service_call(f"individual {champion}", client.lineage, champion)
        )
    finally:
        client.close()
    out.mkdir(parents=True, exist_ok=True)
    unit = run.get("fitness_unit", "")
    (out / "fitness.png").write_bytes(fitness_png(gens, f"run {args.run}: fitness per generation", unit))
    (out / "ancestry.png").write_bytes(
        ancestry_png(lineage, f"individual {champion}: fitness along its lineage", unit)
    )
    server = args.server.rstrip("/")
    (out / "report.md").write_text(report_markdown(run, gens, lineage, server), encoding="utf-8")
    print(f"wrote {out / 'report.md'}, {out / 'fitness.png'} and {out / 'ancestry.png'}")
    return 0


def _num(value: float | None) -> str:
    return "-" if value is None else f"{value:.6g}"


def report_markdown(run: dict, gens: list[dict], lineage: list[dict], server: str) -> str:
    """The report page: run summary, the two plots, per-generation table and the champion's lineage."""
    p = run["progress"]
    champion = p["best_individual_id"]
    lines = [
        f"# Run {run['id']} {run['name']}".rstrip(),
        "",
        (
            f"Status **{run['status']}**, generation {p['generation']}/{p['generations']}, "
            f"{p['evaluations_done']} evaluations, seed {run['seed']}, fragile designs {p['fragile']}."
        ),
        "",
        f"Champion: individual {'-' if champion is None else champion}, fitness {_num(p['best_fitness'])}"
        + (f" {run['fitness_unit']}." if run.get("fitness_unit") else "."),
    ]
    if champion is not None:
        lines += [
            "",
            f"- video: {server}/individuals/{champion}/video (POST to have a worker render it, then GET)",
            f"- scene: {server}/individuals/{champion}/scene.vxa",
        ]
    lines += [
        "",
        "## Fitness per generation",
        "",
        "![fitness per generation](fitness.png)",
        "",
        "| generation | best | median | evaluated | invalid | diverged | failed |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    lines += [
        f"| {g['generation']} | {_num(g['best'])} | {_num(g['median'])} | {g['evaluated']} | "
        f"{g['invalid']} | {g['diverged']} | {g['failed']} |"
        for g in gens
    ]
    lines += [
        "",
        "## The champion's ancestry",
        "",
        "![fitness along the lineage](ancestry.png)",
        "",
        "| depth | id | local id | born | variation | fitness |",
        "| ---: | ---: | ---: | ---: | --- | ---: |",
    ]
    lines += [
        f"| {n['depth']} | {n['id']} | {n['local_id']} | {n['born']} | {n['variation']} | "
        f"{_num(n['fitness'])} |"
        for n in lineage
    ]
    return "\n".join(lines) + "\n"


# -- export ---------------------------------------------------------------------------------------------


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export an individual as VXA (VoxCAD) or JSON (grid, palette, genome)")
    server_args(p)
    p.add_argument("--id", type=int, required=True, help="the individual's id")
    p.add_argument("--format", choices=("vxa", "json"), help="default from --out's suffix")
    p.add_argument("--out", type=Path, required=True, help="output file")
    p.set_defaults(func=_export)


def _export(args: argparse.Namespace) -> int:
    from evolution.config import load_run_config

    fmt = args.format or args.out.suffix.lower().lstrip(".")
    if fmt not in ("vxa", "json"):
        raise CliError(f"--format: give vxa or json (the suffix of {args.out} says neither)")
    args.run, args.rank = None, None
    ind, run = _fetch(args)
    cfg = load_run_config(run["config"])
    text = export_vxa(cfg, ind) if fmt == "vxa" else json.dumps(export_json(cfg, ind, run), indent=1)
    args.out.write_text(text, encoding="utf-8")
    print(f"wrote {args.out} ({fmt}, individual {ind['id']} of run {run['id']})")
    return 0


def export_vxa(cfg: Any, ind: dict) -> str:
    """The individual's task scene as VXA 1.0 text (VoxCAD opens it)."""
    from engine.vxa import scene_to_vxa
    from worker.render import individual_scene

    try:
        return scene_to_vxa(individual_scene(cfg, ind["genome"]))
    except ValueError as exc:
        raise CliError(f"individual {ind['id']}: {exc}") from None


def export_json(cfg: Any, ind: dict, run: dict) -> dict:
    """The individual as JSON: decoded grid (X, Y, Z; 0 empty), palette by grid value, genome, config."""
    from evolution.decode import decode

    pheno = decode(cfg, ind["genome"])
    palette = [
        {"index": k, **m.model_dump(mode="json")} for k, m in enumerate(cfg.palette.materials(), start=1)
    ]
    return {
        "individual_id": ind["id"],
        "run_id": ind["run_id"],
        "status": ind["status"],
        "fitness": ind["fitness"],
        "grid_shape": list(pheno.grid.shape),
        "grid": pheno.grid.tolist(),
        "phase": None if pheno.phase is None else pheno.phase.tolist(),
        "palette": palette,
        "voxel_size": cfg.task.voxel_size,
        "genome": ind["genome"],
        "config": run["config"],
    }
