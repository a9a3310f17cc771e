"""Which envs a batched video shows and how large their frames may be.

``RecordEpisode`` tiles every env's frame into one picture: with 64 envs and the 544 x 1280 default frame
that is a 4352 x 10240 video. A video records a chosen subset of envs instead, tiled the way ManiSkill
tiles them (``tile_images`` with ``nrows`` rows), with the bird's-eye edge S lowered until the tiled picture
fits a bound. Frame layout: :func:`gleam_ms.presentation.drawing.compose_frame`.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence, Union

DEFAULT_VIDEO_ENVS = 4
DEFAULT_MAX_FRAME = (1920, 1080)
"""(width, height) bound of a video frame (all tiles together)."""
SIZE_MULTIPLE = 16
"""S is kept a multiple of 16 so that every frame dimension is even (what H.264 needs)."""


def video_envs(spec: Union[str, Sequence[int], None], num_envs: int) -> tuple[int, ...]:
    """The envs a video shows: ``"0,1,2,3"`` or a sequence of ids; None gives the first four.

    Raises:
        ValueError: an id that is not an integer, out of range or repeated.
    """
    if spec is None:
        return tuple(range(min(DEFAULT_VIDEO_ENVS, num_envs)))
    if isinstance(spec, str):
        try:
            ids = [int(s) for s in spec.split(",") if s.strip()]
        except ValueError:
            raise ValueError(f"video envs must be comma-separated env indices like '0,1,2,3', got {spec!r}") from None
    else:
        ids = [int(i) for i in spec]
    bad = [i for i in ids if not 0 <= i < num_envs]
    if not ids or bad or len(set(ids)) != len(ids):
        raise ValueError(f"video envs must be distinct indices in [0, {num_envs}), got {spec!r}")
    return tuple(ids)


def parse_frame_bound(text: str) -> tuple[int, int]:
    """``"1920x1080"`` -> (1920, 1080)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"frame bound must look like 1920x1080 (width x height in pixels), got {text!r}") from None
    if w <= 0 or h <= 0:
        raise ValueError(f"frame bound must be positive, got {text!r}")
    return w, h


def frame_shape(size: int) -> tuple[int, int]:
    """(height, width) of one composed frame with bird's-eye edge ``size`` (as compose_frame builds it)."""
    header = size // 16 + (size // 16) % 2
    return header + size, 2 * size + 2 * (size // 4)


def video_grid(num_frames: int) -> tuple[int, int]:
    """(rows, columns) of ManiSkill's tiling: ``nrows = int(sqrt(n))`` images per column."""
    rows = max(1, int(math.sqrt(num_frames)))
    return rows, math.ceil(num_frames / rows)


def video_frame_size(num_frames: int, requested: int, max_frame: Optional[tuple[int, int]] = DEFAULT_MAX_FRAME) -> int:
    """The largest bird's-eye edge S <= ``requested`` whose tiled picture fits ``max_frame`` (width, height).

    S is a multiple of :data:`SIZE_MULTIPLE` (at least that much) whenever it has to shrink.
    """
    if max_frame is None:
        return requested
    rows, cols = video_grid(num_frames)
    size = requested
    while size > SIZE_MULTIPLE:
        h, w = frame_shape(size)
        if rows * h <= max_frame[1] and cols * w <= max_frame[0]:
            return size
        size = (size - 1) // SIZE_MULTIPLE * SIZE_MULTIPLE
    return SIZE_MULTIPLE
