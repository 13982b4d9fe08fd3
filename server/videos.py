"""Caches uploaded videos on disk beside the database and checks what a worker uploads."""

from __future__ import annotations

from functools import partial
from pathlib import Path

from server import cache
from server.cache import BadUpload
from server.store import Video

MP4_BRAND_AT = slice(4, 8)  # an MP4 file opens with a box whose type is "ftyp"


def looks_like_mp4(data: bytes) -> bool:
    """Whether `data` starts like an ISO base-media (MP4) file."""
    return len(data) >= 8 and data[MP4_BRAND_AT] == b"ftyp"


def video_file(folder: Path, video: Video) -> Path:
    """Where a video is cached."""
    return folder / f"individual-{video.individual_id}-video-{video.id}.mp4"


def check_mp4(data: bytes) -> dict:
    """No extra columns; raises BadUpload when `data` does not start like an MP4 file."""
    if not looks_like_mp4(data):
        raise BadUpload("body: not an MP4 file")
    return {}


def placer(folder: Path, data: bytes):
    """Returns the store's `place` for an uploaded video: checks it is an MP4, writes it as the video's
    cached file atomically (server.cache.placer)."""
    return cache.placer(data, check_mp4, partial(video_file, folder))
