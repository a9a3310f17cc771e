"""The tables beside the paper's numbers: paired differences against a scalar oracle, the loss split that adds
up, the paper's rows found by label and by noise setting, and the 2D coverage of runs from before the
``coverage_2d`` column."""

from __future__ import annotations

import math
import random
from types import SimpleNamespace

import pytest

from gleam_ms.evaluation.paper_numbers import PAPER_MAIN, paper_method, paper_noise_row
from gleam_ms.evaluation.paper_tables import paired_difference, paired_table, paper_main_table, paper_noise_table
from gleam_ms.evaluation.summary import layout_coverage_mean, summarize


def _folder(values, policy="fbe", pose=0.0, depth=0.0, ends=None, stochastic=False):
    episodes = [dict(scene=f"s{i // 2}", group="g", episode=i % 2, coverage=v, coverage_3d=v, coverage_2d=v / 2,
                     auc=v, chamfer=0.1, chamfer_3d=0.2, keyframes=10, trajectory_length=5.0, collisions=0,
                     rejected_goals=0, success=False, wall_time_s=1.0,
                     end_reason=(ends[i] if ends else "budget")) for i, v in enumerate(values)]
    summary = summarize(episodes)
    summary["settings"] = dict(policy=policy, pose_noise=pose, depth_noise=depth, pose_noise_mode="cumulative",
                               pose_noise_model="observation", stochastic=stochastic)
    return SimpleNamespace(summary=summary, episodes=episodes)


def test_paired_difference_matches_a_scalar_loop():
    rng = random.Random(0)
    a = [rng.random() for _ in range(9)]
    b = [rng.random() for _ in range(9)]
    mean, se, n = paired_difference(_folder(a), _folder(b), "coverage_3d")
    diffs = [x - y for x, y in zip(a, b)]
    m = sum(diffs) / len(diffs)
    sd = math.sqrt(sum((d - m) ** 2 for d in diffs) / (len(diffs) - 1))
    assert n == 9 and mean == pytest.approx(m) and se == pytest.approx(sd / 3.0)
    # only the episodes both ran are paired
    mean, _, n = paired_difference(_folder(a[:4]), _folder(b), "coverage_3d")
    assert n == 4 and mean == pytest.approx(sum(diffs[:4]) / 4)


def test_noise_loss_split_adds_up_and_the_paper_row_is_found():
    clean = _folder([0.8, 0.9, 0.7, 0.85], policy="gleam", stochastic=True)
    noisy = _folder([0.5, 0.88, 0.6, 0.3], policy="gleam", pose=0.5, stochastic=True,
                    ends=["collision", "budget", "stagnation", "collision"])
    table = paper_noise_table([("GLEAM", clean), ("GLEAM, pose 0.5", noisy)])
    row = table.splitlines()[3].split(" | ")
    loss, by_collision, rest = row[11], row[12], row[13]
    whole, collisions = (0.3 + 0.02 + 0.1 + 0.55) / 4, (0.3 + 0.55) / 4
    assert loss.startswith(f"{100 * whole:+.1f} ± ")
    assert by_collision.startswith(f"{100 * collisions:+.1f}") and rest == f"{100 * (whole - collisions):+.1f}"
    assert row[14] == f"{100 * paper_noise_row(0.5, False, 0.0).coverage:.1f}%"
    assert paper_noise_row(0.3, True, 0.0) is None  # not in the paper's table


def test_main_table_compares_each_gap_with_the_papers():
    low = _folder([0.3, 0.4, 0.35, 0.32])
    high = _folder([0.8, 0.9, 0.85, 0.82])
    text = paper_main_table([("Random", low), ("FBE", high)])
    row = text.splitlines()[3]
    assert "agrees" in row and f"{100 * PAPER_MAIN['FBE'].coverage:.1f}%" in row
    assert paper_method("GLEAM, sampled") == "GLEAM" and paper_method("PPO") is None
    same = paper_main_table([("Random", low), ("Vacuum", low)])
    assert "within noise" in same.splitlines()[3] or "+0.0" in same.splitlines()[3]


def test_layout_coverage_of_runs_from_before_the_column():
    old = {"overall": {"coverage": {"mean": 0.7}}, "resolved_config": {"coverage_target": "layout"}}
    assert layout_coverage_mean(old) == 0.7
    old_3d = {"overall": {"coverage": {"mean": 0.7}}, "resolved_config": {"coverage_target": "surface"}}
    assert math.isnan(layout_coverage_mean(old_3d))
    new = {"overall": {"coverage": {"mean": 0.7}, "coverage_2d": {"mean": 0.9}}}
    assert layout_coverage_mean(new) == 0.9


def test_paired_table_gaps_are_against_the_first_row():
    fbe = _folder([0.8, 0.9, 0.7, 0.85])
    other = _folder([0.9, 0.95, 0.75, 0.85], ends=["success", "collision", "stagnation", "unviable_goal"])
    row = paired_table([("FBE", fbe), ("GLEAM", other)]).splitlines()[3].split(" | ")
    mean, se, _ = paired_difference(other, fbe, "coverage_3d")
    assert row[4] == f"{100 * mean:+.1f} ± {100 * se:.1f}" and row[7].rstrip(" |") == "1 / 1 / 1 / 1"
