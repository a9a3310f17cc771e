"""Scene specs, benchmark splits and the ground-truth cache."""

from __future__ import annotations

import pickle
import time

import numpy as np
import pytest

from gleam_ms.core.scene import Scene
from gleam_ms.scene_builders.catalog import BENCH_COUNTS, TEST_SEED_OFFSET, resolve_scenes
from gleam_ms.scene_builders.ground_truth import GroundTruthConfig

SMALL = GroundTruthConfig(num_surface_points=2000, voxel_size_m=None, voxel_resolution=32)


def test_default_is_one_4_room():
    (s,) = resolve_scenes("default")
    assert s.name == "procthor-4-room-0" and s.group == "procthor-4-room" and s.kind == "procedural"


def test_paper_split_counts_and_disjoint():
    train, test = resolve_scenes("procthor:train"), resolve_scenes("procthor:test")
    assert len(train) == 896 and len(test) == 76
    for prog, (n_tr, n_te) in BENCH_COUNTS.items():
        assert sum(s.group == f"procthor-{prog}" for s in train) == n_tr
        assert sum(s.group == f"procthor-{prog}" for s in test) == n_te
    assert not {s.name for s in train} & {s.name for s in test}
    assert len({s.name for s in train}) == 896
    assert all(s.seed >= TEST_SEED_OFFSET for s in test) and all(s.seed < TEST_SEED_OFFSET for s in train)
    assert [s.name for s in resolve_scenes("procthor-7-room-3-bed:test")][:2] == [
        "procthor-7-room-3-bed-1000000", "procthor-7-room-3-bed-1000001"]


def test_counts_lists_and_single_names():
    assert len(resolve_scenes("procthor-4-room:train:3")) == 3
    assert len(resolve_scenes("procthor:test:2")) == 2 * len(BENCH_COUNTS)
    assert len(resolve_scenes("procthor-8-room-3-bed:test:5")) == 5  # beyond the paper's 0 test scenes
    both = resolve_scenes(["default", "procthor-12-room-3", "procthor-5-room:train:2"])
    assert [s.name for s in both] == ["procthor-4-room-0", "procthor-12-room-3", "procthor-5-room-0",
                                      "procthor-5-room-1"]
    assert len(resolve_scenes("default,procthor-4-room:test:2")) == 3
    s = resolve_scenes("procthor-12-room-3-bed-5")[0]
    assert (s.program, s.seed) == ("12-room-3-bed", 5)
    assert pickle.loads(pickle.dumps(s)) == s


@pytest.mark.parametrize("spec, match", [
    ("procthor-5-room:test", "0 test scenes"),
    ("procthor-9-room:train", "unknown ProcTHOR category"),
    ("procthor:val", "unknown split"),
    ("bogus", "valid scene specs"),
    ("/no/such/scene.obj", "does not exist"),
    ("", "empty"),
])
def test_bad_specs(spec, match):
    with pytest.raises(ValueError, match=match):
        resolve_scenes(spec)


def test_gt_cache_hit_miss(tmp_path):
    src = resolve_scenes("procthor-4-room:train:1")[0]
    t = time.perf_counter()
    a = src.load(gt_config=SMALL, cache_dir=tmp_path)
    t_miss = time.perf_counter() - t
    files = list((tmp_path / "gt").glob("*.npz"))
    assert isinstance(a, Scene) and len(files) == 1 and files[0].name.startswith(src.name)
    assert not list((tmp_path / "gt").glob("*.tmp"))
    mtime = files[0].stat().st_mtime_ns
    t = time.perf_counter()
    b = src.load(gt_config=SMALL, cache_dir=tmp_path)
    t_hit = time.perf_counter() - t
    assert files[0].stat().st_mtime_ns == mtime  # hit: not rewritten
    assert t_hit < 0.5 and t_hit < t_miss
    ga, gb = a.ground_truth, b.ground_truth
    for k in ("occupancy", "layout", "layout_reference", "navigable", "start_area", "surface_points",
              "surface_voxels", "origin_xy", "voxel_size_m"):
        assert np.array_equal(getattr(ga, k), getattr(gb, k)), k
    assert ga.voxel_shape == gb.voxel_shape and ga.cell_size_m == gb.cell_size_m
    # another config: a miss, a second file
    src.load(gt_config=GroundTruthConfig(num_surface_points=1000, voxel_size_m=None, voxel_resolution=32), cache_dir=tmp_path)
    assert len(list((tmp_path / "gt").glob("*.npz"))) == 2
    # a corrupt cache file is recomputed
    files[0].write_bytes(b"garbage")
    c = src.load(gt_config=SMALL, cache_dir=tmp_path)
    assert np.array_equal(c.ground_truth.navigable, ga.navigable)


def test_env_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("GLEAM_MS_CACHE", str(tmp_path / "c"))
    resolve_scenes("default")[0].load(gt_config=SMALL)
    assert list((tmp_path / "c" / "gt").glob("procthor-4-room-0-*.npz"))
