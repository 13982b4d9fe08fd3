"""Provides EvalStatus, the one definition of an evaluation's outcome."""

from __future__ import annotations

from enum import StrEnum
from typing import Literal, get_args


class EvalStatus(StrEnum):
    """How an individual's evaluation ended; only OK carries a fitness.

    A StrEnum, so a member equals its string ("ok" == EvalStatus.OK) and is stored and sent as it.
    """

    OK = "ok"                 # simulated, with a fitness
    DIVERGED = "diverged"     # simulated, but the rollout (or its half-dt check) diverged
    INVALID = "invalid"       # never simulated: the decoded body is empty or disconnected
    FAILED = "failed"         # the scene was refused (e.g. the engine rejected its parameters)


STATUSES: tuple[str, ...] = tuple(s.value for s in EvalStatus)

# The same values as static types, for schemas (pydantic's messages then quote plain strings); the
# assertion keeps them equal to EvalStatus.
StatusName = Literal["ok", "diverged", "invalid", "failed"]
ResultStatusName = Literal["ok", "diverged", "invalid"]  # what a result may report; FAILED is a failed attempt
assert get_args(StatusName) == STATUSES and set(get_args(ResultStatusName)) == set(STATUSES) - {"failed"}
