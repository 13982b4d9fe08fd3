"""Caches uploaded videos on disk beside the database and checks what a worker uploads."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from server.store import Video

MP4_BRAND_AT = slice(4, 8)  # an MP4 file opens with a box whose type is "ftyp"


def looks_like_mp4(data: bytes) -> bool:
    """Whether `data` starts like an ISO base-media (MP4) file."""
    return len(data) >= 8 and data[MP4_BRAND_AT] == b"ftyp"


def video_file(folder: Path, video: Video) -> Path:
    """Where a video is cached."""
    return folder / f"individual-{video.individual_id}-video-{video.id}.mp4"


def placer(folder: Path, data: bytes):
    """Returns a function that writes `data` as a video's cached file, atomically, and returns its path.

    The store calls it after the lease check, so a refused upload leaves nothing behind.
    """

    def place(video: Video) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        target = video_file(folder, video)
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".upload-", suffix=".mp4")
        try:
            with os.fdopen(fd, "wb") as out:
                out.write(data)
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return target

    return place
