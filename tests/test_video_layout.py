"""Videos of many envs: which envs are recorded and how large the tiled frame gets."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from mani_skill.utils.visualization.misc import tile_images

from gleam_ms.presentation import drawing as vis
from gleam_ms.tools.video_layout import (SIZE_MULTIPLE, frame_shape, parse_frame_bound, video_envs, video_frame_size,
                                   video_grid)

REPO = Path(__file__).resolve().parents[1]


def test_video_envs_default_and_explicit():
    assert video_envs(None, 64) == (0, 1, 2, 3)
    assert video_envs(None, 2) == (0, 1)
    assert video_envs("5, 2,63", 64) == (5, 2, 63)
    assert video_envs([7], 8) == (7,)


@pytest.mark.parametrize("spec", ["0,64", "1,1", "a,b", "", "-1"])
def test_bad_video_envs_say_what_is_wrong(spec):
    with pytest.raises(ValueError, match="video envs must be"):
        video_envs(spec, 64)


def test_frame_bound_parsing():
    assert parse_frame_bound("1920x1080") == (1920, 1080)
    for bad in ("1920", "0x10", "wide"):
        with pytest.raises(ValueError, match="frame bound must"):
            parse_frame_bound(bad)


@pytest.mark.parametrize("size", [64, 200, 384, 512])
def test_frame_shape_is_what_compose_frame_builds(size):
    b = 1
    header_h = frame_shape(size)[0] - size
    frame = vis.compose_frame(torch.zeros(b, size, size, 3, dtype=torch.uint8),
                              torch.zeros(b, size, size, 3, dtype=torch.uint8),
                              torch.zeros(b, size // 2, size // 2, 3, dtype=torch.uint8),
                              [torch.zeros(b, size // 4, size // 4, 3, dtype=torch.uint8)] * 4,
                              torch.zeros(b, header_h, 2 * size + size // 2, 3, dtype=torch.uint8))
    assert tuple(frame.shape[1:3]) == frame_shape(size)


@pytest.mark.parametrize("count, bound", [(1, (1920, 1080)), (4, (1920, 1080)), (9, (1920, 1080)),
                                          (64, (3840, 2160)), (3, (700, 500))])
def test_tiled_video_frame_fits_the_bound_and_is_as_large_as_it_can(count, bound):
    size = video_frame_size(count, 512, bound)
    h, w = frame_shape(size)
    tiled = tile_images([np.zeros((h, w, 3), np.uint8)] * count, nrows=video_grid(count)[0])  # what RecordEpisode does
    assert tiled.shape[1] <= bound[0] and tiled.shape[0] <= bound[1]
    assert tiled.shape[0] % 2 == 0 and tiled.shape[1] % 2 == 0
    if size < 512:
        assert size % SIZE_MULTIPLE == 0
        bigger = size + SIZE_MULTIPLE
        bh, bw = frame_shape(bigger)
        rows, cols = video_grid(count)
        assert rows * bh > bound[1] or cols * bw > bound[0], "a larger frame would have fitted"


@pytest.mark.render
def test_record_video_writes_a_bounded_video_of_the_chosen_env(tmp_path):
    import imageio.v3 as iio

    argv = ["--policy", "random", "--scenes", "procthor-4-room:test:1", "--budget", "2", "--out", str(tmp_path),
            "--size", "512", "--max-frame", "640x400", "--video-envs", "0", "--camera-size", "64", "--no-trajectory"]
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "record_video.py"), *argv], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    frames = iio.imread(tmp_path / "0.mp4")
    size = video_frame_size(1, 512, (640, 400))
    assert size < 512 and frames.shape[1:] == (*frame_shape(size), 3) and len(frames) >= 2
