"""Provides `voxevo simulate`: simulate a scene file and write the result as JSON."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from voxevo.commands.common import CliError

DEFAULT_TIME = 1.0  # s, for a scene file that has no stop condition


def add_commands(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate a scene file (.vxa, .vxc, .yaml, .json)",
                       description="Simulate a scene and write the result as JSON.")
    p.add_argument("scene", type=Path, help="a .vxa/.vxc (VoxCAD, evosoro, voxcraft) or our .yaml/.json scene")
    p.add_argument("--vxd", type=Path, action="append", default=None, help="voxcraft VXD overlay (repeatable)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--time", type=float, help="simulated seconds (default: the file's stop condition)")
    g.add_argument("--steps", type=int, help="number of time steps")
    p.add_argument("--record-every", type=float, default=None, metavar="S",
                   help="trace interval in simulated seconds (default: first and last sample)")
    p.add_argument("--dt-frac", type=float, default=None, help="override the scene's dt fraction")
    p.add_argument("--dt-rule", choices=("safe", "reference"), default=None,
                   help="time-step rule that the dt fraction applies to (default: the file's own: a VXA "
                        "file's DtFrac is a fraction of VoxCAD's recommended step, 'reference'; our "
                        "scene files default to 'safe'); 'safe' runs within voxevo's stability limit")
    p.add_argument("--retry", action="store_true", help="on divergence, retry at 1/2 and 1/4 of the step")
    p.add_argument("--out", type=Path, default=None, help="write the JSON here (default: stdout)")
    p.set_defaults(func=cmd_simulate)


def _load(args):
    from engine.errors import SceneError
    from engine.vxa import load_scene, read_vxa

    if not args.scene.exists():
        raise CliError(f"{args.scene}: no such file")
    if args.scene.is_dir():
        raise CliError(f"{args.scene}: is a directory, not a scene file")
    _check_options(args)
    try:
        scene = read_vxa(args.scene, vxd=args.vxd) if args.vxd else load_scene(args.scene)
        if args.dt_frac is not None:
            scene.dt_frac = args.dt_frac
        if args.dt_rule is not None:
            scene.dt_rule = args.dt_rule
        scene.validate()
    except SceneError as exc:
        msg = str(exc)  # the reader's messages already start with the file name
        raise CliError(msg if msg.startswith(str(args.scene)) else f"{args.scene}: {msg}") from None
    except UnicodeDecodeError as exc:  # a .yaml/.json scene read as text
        raise CliError(f"{args.scene}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset "
                       f"{exc.start})") from None
    except RecursionError:  # the YAML/JSON parsers recurse once per nesting level
        raise CliError(f"{args.scene}: nested too deeply to read") from None
    return scene


def _check_options(args) -> None:
    """Refuses option values the simulation cannot run with (argparse only checks their type)."""
    import math

    for flag, value, positive in (("--time", args.time, False), ("--record-every", args.record_every, True),
                                  ("--dt-frac", args.dt_frac, True)):
        if value is not None and not (math.isfinite(value) and (value > 0 if positive else value >= 0)):
            raise CliError(f"{flag} {value!r}: must be a finite number {'> 0' if positive else '>= 0'}")
    if args.steps is not None and args.steps < 0:
        raise CliError(f"--steps {args.steps}: must be >= 0")


def _rescued(res) -> str:
    """", rescued by --retry at 1/4 of the step (diverged at 1, 1/2)" for a run that only a retry saved."""
    if not res.retries or not res.ok:
        return ""
    tried = ["1"] + [f"1/{round(1 / f)}" if abs(1 / f - round(1 / f)) < 1e-9 else f"{f:g}" for f in res.retries]
    return f", rescued by --retry at {tried[-1]} of the step (diverged at {', '.join(tried[:-1])})"


def cmd_simulate(args) -> int:
    from engine.errors import SceneError
    from engine.simulation import Simulation, simulate

    scene = _load(args)
    if args.time is None and args.steps is None and scene.stop_time is None and scene.stop_steps is None \
            and scene.stop_formula is None:
        scene.warnings.append(f"no stop condition in the file: running {DEFAULT_TIME} s (give --time or --steps)")
        args.time = DEFAULT_TIME
    try:
        sim = Simulation(scene)  # built first: a step past the safe limit adds a warning
    except SceneError as exc:
        raise CliError(f"{args.scene}: {exc}") from None
    for w in scene.warnings:
        print(f"voxevo simulate: warning: {w}", file=sys.stderr)
    try:
        res = simulate(scene, time=args.time, steps=args.steps, record_every=args.record_every,
                       retry_fractions=(0.5, 0.25) if args.retry else (), sim=sim)
    except SceneError as exc:
        raise CliError(f"{args.scene}: {exc}") from None
    text = json.dumps(res.to_json())
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"{res.status}: {res.steps} steps, {res.time:.4g} s simulated in {res.wall_seconds:.2f} s"
              f"{_rescued(res)} -> {args.out}", file=sys.stderr)
    elif res.retries and res.ok:
        print(f"voxevo simulate: {_rescued(res).strip()}", file=sys.stderr)
    else:
        print(text)
    if res.failure:
        print(f"voxevo simulate: {res.failure}", file=sys.stderr)  # broken links are physics, not an error
    if res.status != "ok":
        tried = f" (also at {', '.join(f'{f:g}' for f in res.retries)} of the step)" if res.retries else ""
        print(f"voxevo simulate: diverged{tried}: {res.reason}", file=sys.stderr)
        return 3
    return 0
