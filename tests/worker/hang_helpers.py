"""Evaluator factories for the hung-evaluation tests: top-level, so the evaluator process can unpickle them."""

from __future__ import annotations

import ctypes
import json
import os
from pathlib import Path

from worker.runner import Evaluator, fake_evaluator


def hanging_on(marker: str) -> Evaluator:
    """The fake evaluator, except that a batch holding a genome listed in the JSON file `marker` never
    returns (it sleeps holding the GIL, as a stuck Numba kernel would), and one holding a genome listed
    under "crash" ends the process with exit code 3."""
    listed = json.loads(Path(marker).read_text())
    fake = fake_evaluator()
    libc = ctypes.PyDLL(None)

    def evaluate(config: dict, genomes: list[dict], dt_scale: float) -> list:
        if any(g in listed.get("crash", []) for g in genomes):
            os._exit(3)
        while any(g in listed.get("hang", []) for g in genomes):
            libc.usleep(ctypes.c_uint(1_000_000))
        return fake(config, genomes, dt_scale)

    return evaluate
