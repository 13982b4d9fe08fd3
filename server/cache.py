"""The on-disk cache of render artefacts (videos, replay trajectories) beside the database: how an upload
is checked and written there once the store has checked the worker's lease."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


class BadUpload(ValueError):
    """An upload that is not an artefact of the kind it was sent as; the message says what is wrong."""


def placer(
    data: bytes, check: Callable[[bytes], dict[str, Any]], file: Callable[[Any], Path]
) -> Callable[[Any], tuple[Path, dict[str, Any]]]:
    """Returns the `place` a store's finish_render calls: it checks `data`, writes it as the artefact's
    cached file `file(artefact)`, atomically, and returns its path and the columns `check` read from
    the bytes.

    The store calls it after the lease check, so a stranger's upload is refused for its lease (409)
    before its bytes are looked at, and a refused upload leaves nothing behind.

    Raises (from the function):
        BadUpload: whatever `check` raises, before anything is written.
    """

    def place(artefact: Any) -> tuple[Path, dict[str, Any]]:
        extra = check(data)
        target = file(artefact)
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".upload-", suffix=target.suffix)
        try:
            with os.fdopen(fd, "wb") as out:
                out.write(data)
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return target, extra

    return place
