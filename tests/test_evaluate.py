"""The evaluation protocol: metric values, result files and their schema, resume, shared start poses."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
import torch

from gleam_ms.evaluate import (EPISODE_FIELDS, SUMMARY_METRICS, EvalSettings, StartPoses, area_under_curve,
                               compare_table, episode_seed, evaluate, format_table, read_curves, read_episodes,
                               summarize)
from gleam_ms.policies import RandomPolicy
from test_policies import TWO_ROOMS, TwoRoomSource, make_test_env

# ---------------------------------------------------------------------------------------------------------------
# metric values on hand-made episodes
# ---------------------------------------------------------------------------------------------------------------


def test_auc_is_the_mean_coverage_over_the_budget_held_after_the_end():
    assert area_under_curve([0.0] + [0.5] * 4, budget=4) == pytest.approx(0.5)
    # ended after 2 of 4 steps: the last coverage holds for the remaining keyframes
    assert area_under_curve([0.1, 0.2, 0.4], budget=4) == pytest.approx((0.2 + 0.4 + 0.4 + 0.4) / 4)
    # the start keyframe is free (the budget counts moves); a longer curve is cut at the budget
    assert area_under_curve([0.3, 0.3, 0.6, 0.9], budget=2) == pytest.approx(0.45)


def test_chamfer_distance_is_mono_directional_gt_to_observed():
    from gleam_ms.evaluation.episode_metrics import _chamfer

    gt = torch.tensor([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    seen = torch.tensor([[0.0, 0.0], [10.0, 0.0]])
    assert _chamfer(gt, seen) == pytest.approx((0 + 1 + 3) / 3)  # far observed points don't count
    assert math.isnan(_chamfer(gt, torch.zeros(0, 2)))  # nothing observed


def _row(scene, group, episode, coverage, **kw):
    row = dict(policy="fbe", scene=scene, group=group, scene_index=0, episode=episode, episode_seed=1, start_x=0.0,
               start_y=0.0, start_yaw=0.0, coverage=coverage, coverage_3d=coverage / 2, auc=coverage * 0.8,
               chamfer=1.0, chamfer_3d=float("nan"), keyframes=50, trajectory_length=20.0, collisions=0,
               rejected_goals=1, success=False, end_reason="budget", wall_time_s=10.0, frontiers_left=0, coverage_2d=coverage)
    row.update(kw)
    return row


def test_summary_means_per_group_and_table_layout():
    rows = [_row("a-1", "a", 0, 0.2), _row("a-1", "a", 1, 0.4), _row("b-1", "b", 0, 0.9, chamfer_3d=0.5)]
    summary = summarize(rows)
    assert summary["num_episodes"] == 3 and summary["num_scenes"] == 2
    assert set(summary["overall"]) == set(SUMMARY_METRICS)
    assert summary["overall"]["coverage"]["mean"] == pytest.approx(0.5)
    assert summary["groups"]["a"]["coverage"]["mean"] == pytest.approx(0.3)
    assert summary["groups"]["a"]["coverage"]["std"] == pytest.approx(0.1)
    chamfer = summary["overall"]["chamfer_3d"]  # NaN left out; one value has no standard error
    assert (chamfer["mean"], chamfer["std"], chamfer["n"]) == (0.5, 0.0, 1) and math.isnan(chamfer["se"])
    # The standard error is the sample standard deviation over sqrt(n): 0.2 and 0.4 give 0.1.
    assert summary["groups"]["a"]["coverage"]["se"] == pytest.approx(np.std([0.2, 0.4], ddof=1) / math.sqrt(2))
    table = format_table([("FBE", summary)])
    header = table.splitlines()[0]
    assert header.startswith("| Exploration policy | Overall Cov. ↑ | Overall AUC ↑ | Overall CD ↓ | a Cov. ↑")
    assert "| FBE | 50.00% | 40.00% | 1.00m | 30.00% |" in table


def test_read_episodes_drops_a_half_written_row(tmp_path):
    path = tmp_path / "episodes.csv"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(EPISODE_FIELDS)
        writer.writerow([_row("a-1", "a", 0, 0.2)[k] for k in EPISODE_FIELDS])
        f.write("fbe,a-1,a,0,1,1,0.0,0.0")  # the crash
    rows = read_episodes(path)
    assert len(rows) == 1 and rows[0]["coverage"] == 0.2 and rows[0]["episode"] == 0


def test_start_poses_are_deterministic_in_seed_and_scene(tmp_path):
    cells = np.array([[10, 10], [11, 10], [30, 40]])
    a = StartPoses(seed=0).draw("s", 5, cells, np.array([-1.0, -2.0]), 0.1)
    b = StartPoses(seed=0).draw("s", 5, cells, np.array([-1.0, -2.0]), 0.1)
    c = StartPoses(seed=1).draw("s", 5, cells, np.array([-1.0, -2.0]), 0.1)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    ij = np.floor((a[:, :2] - np.array([-1.0, -2.0])) / 0.1).astype(int)
    assert all(any((row == cell).all() for cell in cells) for row in ij)  # inside the start cells
    starts = StartPoses(seed=0)
    starts.draw("s", 5, cells, np.zeros(2), 0.1)
    starts.save(tmp_path / "starts.json")
    loaded = StartPoses.load(tmp_path / "starts.json")
    assert np.allclose(loaded.get("s", 3), starts.get("s", 3)) and loaded.get("s", 6) is None
    more = StartPoses(seed=0).draw("s", 8, cells, np.zeros(2), 0.1)
    assert np.allclose(more[:5], starts.get("s", 5))  # more episodes per scene keep the first poses
    assert episode_seed(0, "s", 1) == episode_seed(0, "s", 1) != episode_seed(0, "s", 2)


# ---------------------------------------------------------------------------------------------------------------
# whole runs on the two-room scene (one env for the module)
# ---------------------------------------------------------------------------------------------------------------


class BrokenSource(TwoRoomSource):
    def geometry(self, cache_dir=None):
        raise OSError("mesh file is corrupt")


BROKEN = BrokenSource(name="test-broken", group="test-broken", kind="boxes")


@pytest.fixture(scope="module")
def env():
    env = make_test_env(scenes=[TWO_ROOMS])
    yield env
    env.close()


def settings_for(tmp_path, **kw):
    defaults = dict(policy="random", scenes="two-room", episodes_per_scene=2, budget=3, max_scenes=1, seed=0,
                    out=str(tmp_path), progress=False, config={"camera_width": 64, "camera_height": 64})
    defaults.update(kw)
    return EvalSettings(**defaults)


class CountingRandom(RandomPolicy):
    def __init__(self, **kw):
        super().__init__(**kw)
        self.episodes = 0

    def _reset(self, view, env_idx=None, seed=None):
        super()._reset(view, env_idx, seed)
        self.episodes += 1


@pytest.mark.render
def test_result_files_and_their_schema(env, tmp_path):
    summary = evaluate(settings_for(tmp_path), env=env)
    with open(tmp_path / "episodes.csv", newline="") as f:
        reader = csv.reader(f)
        assert tuple(next(reader)) == EPISODE_FIELDS
    rows = read_episodes(tmp_path / "episodes.csv")
    assert [(r["scene"], r["episode"]) for r in rows] == [("test-two-room-v2", 0), ("test-two-room-v2", 1)]
    for r in rows:
        assert 0 < r["coverage"] <= 1 and 0 < r["coverage_3d"] <= 1 and 0 < r["auc"] <= 1
        assert 1 <= r["keyframes"] <= 3 and r["chamfer"] > 0 and r["wall_time_s"] > 0
        assert r["end_reason"] in ("budget", "collision", "success", "stagnation")
    curves = read_curves(tmp_path / "curves.csv")
    assert set(curves) == {("test-two-room-v2", 0), ("test-two-room-v2", 1)}
    assert all(len(c) == 4 for c in curves.values())  # keyframes 0..budget
    assert rows[0]["auc"] == pytest.approx(area_under_curve(curves[("test-two-room-v2", 0)], 3))
    with open(tmp_path / "summary.json") as f:
        on_disk = json.load(f)
    assert on_disk["num_episodes"] == 2 and on_disk["complete"] is True
    for key in ("coverage", "coverage_3d", "auc", "chamfer", "keyframes", "trajectory_length"):
        assert set(on_disk["overall"][key]) == {"mean", "std", "se", "n"}
    assert set(on_disk["groups"]) == {"test-two-room"}
    assert summary["overall"]["coverage"]["mean"] == pytest.approx(np.mean([r["coverage"] for r in rows]))
    assert (tmp_path / "table.md").read_text().count("| Random |") == 2
    assert len(json.loads((tmp_path / "starts.json").read_text())["scenes"]["test-two-room-v2"]) == 2
    with pytest.raises(FileExistsError, match="--resume"):  # never overwrite results silently
        evaluate(settings_for(tmp_path), env=env)


@pytest.mark.render
def test_resume_runs_only_the_missing_episodes(env, tmp_path):
    first = CountingRandom(seed=0)
    evaluate(settings_for(tmp_path, episodes_per_scene=1), policy=first, env=env)
    before = read_episodes(tmp_path / "episodes.csv")
    with open(tmp_path / "episodes.csv", "a") as f:
        f.write("random,test-two-room-v2,test-two-room,0,1")  # a crash in the middle of a row
    second = CountingRandom(seed=0)
    summary = evaluate(settings_for(tmp_path, episodes_per_scene=3, resume=True), policy=second, env=env)
    rows = read_episodes(tmp_path / "episodes.csv")
    assert first.episodes == 1 and second.episodes == 2
    assert [r["episode"] for r in rows] == [0, 1, 2] and rows[0] == before[0]
    assert summary["num_episodes"] == 3 and len(read_curves(tmp_path / "curves.csv")) == 3
    # The cut row is not lost: it waits in episodes.csv.rejected.
    assert (tmp_path / "episodes.csv.rejected").read_text().splitlines()[1] == "random,test-two-room-v2,test-two-room,0,1"
    with pytest.raises(ValueError, match="other settings"):
        evaluate(settings_for(tmp_path, episodes_per_scene=3, resume=True, budget=5), env=env)


@pytest.mark.render
def test_start_poses_are_shared_across_policies(env, tmp_path):
    evaluate(settings_for(tmp_path / "random"), env=env)
    evaluate(settings_for(tmp_path / "fbe", policy="fbe"), env=env)
    reuse = str(tmp_path / "random" / "starts.json")
    evaluate(settings_for(tmp_path / "reused", policy="vacuum", seed=7, starts=reuse), env=env)
    starts = [json.loads((tmp_path / d / "starts.json").read_text())["scenes"] for d in ("random", "fbe", "reused")]
    assert starts[0] == starts[1] == starts[2]
    xs = [[(r["start_x"], r["start_y"], r["start_yaw"]) for r in read_episodes(tmp_path / d / "episodes.csv")]
          for d in ("random", "fbe", "reused")]
    assert xs[0] == xs[1] == xs[2] and xs[0][0] != xs[0][1]
    table = compare_table([tmp_path / "random", tmp_path / "fbe"])
    assert "| Random |" in table and "| FBE |" in table and "stagnation off" in table
    paired = table.split("Against the first folder, paired over the episodes both ran:")[1]
    assert "3D gap (paired ± SE)" in paired and "| FBE | 2 |" in paired


@pytest.mark.render
def test_a_scene_that_fails_to_load_is_reported_and_skipped(tmp_path, caplog):
    # The evaluator builds its own env over [broken, two rooms]; whichever scene the env builds first,
    # the broken one is reported and skipped and the other one evaluated.
    from gleam_ms.evaluate import make_env_skipping_broken

    settings = settings_for(tmp_path, episodes_per_scene=1, max_scenes=None)
    failed = {}
    env, pool = make_env_skipping_broken(settings, [BROKEN, TWO_ROOMS], failed)
    try:
        summary = evaluate(settings, env=env)
    finally:
        env.close()
    assert "test-broken" in summary["failed_scenes"] and "corrupt" in summary["failed_scenes"]["test-broken"]
    assert summary["num_episodes"] == 1 and "failed to load" in caplog.text
    assert summary["complete"] is False  # a missing scene is a missing result


class FlakyRandom(CountingRandom):
    """Raises in the first step of its first episode (stands in for an env error mid-episode)."""

    def _act(self, obs, view):
        if self.episodes == 1 and not getattr(self, "raised", False):
            self.raised = True
            raise FloatingPointError("simulated failure")
        return super()._act(obs, view)


@pytest.mark.render
def test_an_episode_that_raises_is_reported_left_out_and_retried_on_resume(env, tmp_path, caplog):
    summary = evaluate(settings_for(tmp_path), policy=FlakyRandom(seed=0), env=env)
    assert summary["num_episodes"] == 1 and summary["complete"] is False
    assert list(summary["failed_episodes"]) == ["test-two-room-v2#0"] and "raised" in caplog.text
    summary = evaluate(settings_for(tmp_path, resume=True), env=env)
    assert summary["num_episodes"] == 2 and summary["complete"] is True and not summary["failed_episodes"]
    assert sorted(r["episode"] for r in read_episodes(tmp_path / "episodes.csv")) == [0, 1]


def test_an_empty_scene_set_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="empty|no scenes"):
        evaluate(settings_for(tmp_path, scenes="procthor-5-room:test", max_scenes=None))


def test_chamfer_kd_tree_path_equals_brute_force():
    from gleam_ms.evaluation.episode_metrics import _chamfer

    g = torch.Generator().manual_seed(0)
    gt, seen = torch.rand(500, 3, generator=g) * 5, torch.rand(300, 3, generator=g) * 5
    assert _chamfer(gt, seen, kd_tree_above_pairs=0) == pytest.approx(_chamfer(gt, seen), rel=1e-5)


def test_comparison_plot_of_result_folders(tmp_path):
    from gleam_ms.tools.plots import load_curves, plot_coverage_curves

    for name, level in (("random", 0.3), ("fbe", 0.6)):
        folder = tmp_path / name
        folder.mkdir()
        with open(folder / "curves.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(["policy", "scene", "episode"] + [f"k{k}" for k in range(4)])
            for e in range(3):
                writer.writerow([name, "s", e] + [level * k / 3 + 0.01 * e for k in range(4)])
        (folder / "summary.json").write_text(json.dumps({"policy": name}))
    label, curves = load_curves(tmp_path / "fbe")
    assert label == "FBE" and curves.shape == (3, 4)
    out = plot_coverage_curves([tmp_path / "random", tmp_path / "fbe"], tmp_path / "img" / "curves.png")
    assert out.exists() and out.stat().st_size > 10_000


def test_curves_of_a_subset_with_standard_error_bands_and_the_oracle_labelled_privileged(tmp_path):
    from gleam_ms.tools.plots import load_curves, plot_coverage_curves

    folder = tmp_path / "oracle"
    folder.mkdir()
    with open(folder / "curves.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["policy", "scene", "episode"] + [f"k{k}" for k in range(3)])
        writer.writerow(["oracle", "procthor-4-room-1000000", 0, 0.2, 0.5, 0.9])
        writer.writerow(["oracle", "awkward-l-loft", 0, 0.1, 0.3, 0.6])
    (folder / "summary.json").write_text(json.dumps({"policy": "oracle", "settings": {"policy": "oracle"}}))
    label, procedural = load_curves(folder, "procedural")
    assert label.endswith("(privileged)") and procedural.tolist() == [[0.2, 0.5, 0.9]]
    assert load_curves(folder, "awkward")[1].tolist() == [[0.1, 0.3, 0.6]]
    assert load_curves(folder)[1].shape == (2, 3)
    out = plot_coverage_curves([folder], tmp_path / "se.png", band="se", subset="all")
    assert out.exists()
    with pytest.raises(ValueError, match="band"):
        plot_coverage_curves([folder], tmp_path / "x.png", band="iqr")


@pytest.mark.render
def test_stochastic_is_part_of_the_protocol_and_old_folders_still_resume(env, tmp_path):
    evaluate(settings_for(tmp_path, episodes_per_scene=1), env=env)
    config = json.loads((tmp_path / "config.json").read_text())
    assert config["protocol"]["stochastic"] is False
    del config["protocol"]["stochastic"]  # a folder written before the flag existed
    (tmp_path / "config.json").write_text(json.dumps(config))
    summary = evaluate(settings_for(tmp_path, episodes_per_scene=2, resume=True), env=env)
    assert summary["num_episodes"] == 2
    with pytest.raises(ValueError, match="other settings"):
        evaluate(settings_for(tmp_path, episodes_per_scene=3, resume=True, stochastic=True), env=env)
