"""Provides write_video and write_gif: replay frames to MP4 (H.264) or a small animated GIF."""

from __future__ import annotations

import numpy as np

# GIF: at most this frame rate (every k-th frame is kept) and width (frames are scaled down), one
# palette of this many colours for the whole clip (no dithering, so still pixels stay still), and
# each frame stores only the pixels that changed (the rest transparent over the previous frame).
GIF_MAX_FPS = 15.0
GIF_MAX_WIDTH = 480
GIF_COLORS = 128


def write_video(frames, path, fps: float, *, crf: int = 20, preset: str = "medium") -> int:
    """Writes frames to an MP4 (H.264, yuv420p) or, for a .gif path, an animated GIF.

    Args:
        frames: Iterable of (H, W, 3) uint8 frames, all of one size (even width and height for MP4).
        path: Output file; the suffix picks the format (.gif for GIF, anything else MP4).
        fps: Frames per second. A GIF keeps every k-th frame to stay at or below GIF_MAX_FPS, scales
            frames down to GIF_MAX_WIDTH and stores delays in 10 ms steps (see write_gif).
        crf: x264 constant rate factor (lower is better quality, larger files).
        preset: x264 speed preset.

    Returns:
        The number of frames written (for a GIF, the frames it kept).

    Raises:
        ValueError: No frames, frames of mixed sizes, or an odd size for MP4.
    """
    path = str(path)
    if not fps > 0:
        raise ValueError(f"fps = {fps!r} must be > 0")
    if path.lower().endswith(".gif"):
        return _write_gif(frames, path, fps)
    return _write_mp4(frames, path, fps, crf, preset)


def _checked_frames(frames, even: bool):
    """Yields frames as contiguous uint8 RGB, checking that they share one (even, if asked) size."""
    shape = None
    for frame in frames:
        frame = np.ascontiguousarray(frame, dtype=np.uint8)
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"a frame must be (H, W, 3) uint8, got shape {frame.shape}")
        if shape is None:
            shape = frame.shape
            if even and (shape[0] % 2 or shape[1] % 2):
                raise ValueError(f"MP4 (yuv420p) needs an even width and height, got {shape[1]}x{shape[0]}")
        elif frame.shape != shape:
            raise ValueError(f"frame of shape {frame.shape} after frames of shape {shape}")
        yield frame


def _write_mp4(frames, path: str, fps: float, crf: int, preset: str) -> int:
    """Streams frames to ffmpeg's libx264; see write_video."""
    import imageio_ffmpeg

    it = _checked_frames(frames, even=True)
    first = next(it, None)
    if first is None:
        raise ValueError("no frames to write")
    height, width = first.shape[:2]
    writer = imageio_ffmpeg.write_frames(
        path, (width, height), fps=float(fps), codec="libx264", pix_fmt_in="rgb24", pix_fmt_out="yuv420p",
        quality=None, macro_block_size=2, ffmpeg_log_level="error",
        output_params=["-crf", str(int(crf)), "-preset", preset, "-movflags", "+faststart"],
    )
    writer.send(None)
    count = 0
    try:
        for frame in _chain(first, it):
            writer.send(frame)
            count += 1
    finally:
        writer.close()
    return count


def _chain(first, rest):
    """Yields `first` then everything in `rest`."""
    yield first
    yield from rest


def gif_step(fps: float, max_fps: float = GIF_MAX_FPS) -> int:
    """How many frames per GIF frame: the smallest k with fps / k <= max_fps."""
    return max(1, int(np.ceil(fps / max_fps - 1e-9)))


def _write_gif(frames, path: str, fps: float) -> int:
    """write_video's GIF branch: every gif_step-th frame, through write_gif."""
    step = gif_step(fps)
    kept = [frame for k, frame in enumerate(_checked_frames(frames, even=False)) if k % step == 0]
    return write_gif(kept, path, fps / step)


def write_gif(frames, path, fps: float, *, max_width: int = GIF_MAX_WIDTH, colors: int = GIF_COLORS) -> int:
    """Writes frames as an endlessly looping GIF that stays small.

    A replay's frames share most pixels (a fixed camera sees the same floor) and few colours, so:
    frames wider than `max_width` are scaled down; one palette of `colors` - 1 colours, taken from a
    sample of the frames, serves every frame, without dithering (a still pixel keeps its index); and
    each frame after the first marks the pixels equal to the previous frame's as transparent (the
    last palette entry), which LZW stores in a few bits per run.

    Args:
        frames: Sequence of (H, W, 3) uint8 frames of one size.
        path: Output .gif file.
        fps: Frames per second (GIF stores delays in 10 ms steps).
        max_width: Widest frame written, in pixels.
        colors: Palette size including the transparent entry (at most 256).

    Returns:
        The number of frames written.
    """
    from PIL import Image

    if not 2 <= colors <= 256:
        raise ValueError(f"colors = {colors} must be 2 to 256")
    images = [Image.fromarray(f) for f in _checked_frames(frames, even=False)]
    if not images:
        raise ValueError("no frames to write")
    if images[0].width > max_width:
        size = (int(max_width), max(1, round(images[0].height * max_width / images[0].width)))
        images = [im.resize(size, Image.Resampling.BILINEAR) for im in images]
    sample = [images[k] for k in np.unique(np.linspace(0, len(images) - 1, 8).astype(int))]
    strip = Image.new("RGB", (sample[0].width, sample[0].height * len(sample)))
    for k, im in enumerate(sample):
        strip.paste(im, (0, k * im.height))
    palette = strip.quantize(colors=colors - 1, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    rgb = (palette.getpalette() or [])[: 3 * (colors - 1)]
    rgb += [0] * (3 * (colors - 1) - len(rgb)) + [255, 0, 255]  # the transparent entry, never shown
    clear = colors - 1
    out, previous = [], None
    for im in images:
        index = np.asarray(im.quantize(palette=palette, dither=Image.Dither.NONE))
        delta = index if previous is None else np.where(index == previous, clear, index)
        frame = Image.fromarray(delta.astype(np.uint8), mode="P")
        frame.putpalette(rgb)
        out.append(frame)
        previous = index
    # palette=: one global colour table (without it Pillow repeats the table in every later frame)
    out[0].save(path, format="GIF", save_all=True, append_images=out[1:], duration=1000.0 / fps, loop=0,
                disposal=1, transparency=clear, optimize=False, palette=bytes(rgb))
    return len(out)
