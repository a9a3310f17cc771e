"""Every ``ExploreConfig`` field: documented, validated (on construction, replace and assignment) and reachable
from the evaluation command line (``--set``) and from the trainer (``--env-kwargs``)."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import math
from pathlib import Path

import pytest

from example_scripts import load_example
from gleam_ms.core import config as config_module
from gleam_ms.core.config import CHOICES, ExploreConfig

REPO = Path(__file__).resolve().parents[1]
FIELDS = [f.name for f in dataclasses.fields(ExploreConfig)]

# field: (a valid value other than the default, values that cannot work)
CASES = dict(
    camera_width=(64, [0, -1, 2.5, "a", None]),
    camera_height=(32, [0, -3, 1.5]),
    camera_hfov_deg=(60.0, [0, 180, -10, math.nan]),
    camera_near_m=(0.1, [0, -0.1, 25.0]),
    camera_far_m=(10.0, [0, 40.0, 0.01]),
    flight_height_m=(1.2, [0, -1]),
    drone_radius_m=(0.15, [0, -1]),
    height_band_m=(0.2, [0, -0.1]),
    translation_range_m=(3.2, [0, -1]),
    rotation_range_rad=(1.0, [0, -1]),
    max_path_length_m=(10.0, [0, -5]),
    planning_margin_m=(0.0, [-0.1]),
    path_connectivity=(4, [6, 0, "8"]),
    narrow_passage_fallback=(False, ["false", None]),
    plan_clear_of_unknown=(False, ["yes", None]),
    fence_to_interior=(False, ["no"]),
    observe_goal_mask=(True, ["yes", 1]),
    observe_coarse_map=(True, ["no", 0]),
    map_cell_size_m=(0.2, [0, -0.1]),
    map_height_band_m=(0.2, [0]),
    ego_map_size=(64, [0, 64.5]),
    ego_cell_size_m=(0.2, [0]),
    frontier_variant=("gleam_reference", ["nearest"]),
    coverage_3d_pixel_stride=(1, [0]),
    pose_history_length=(10, [0]),
    coverage_reward_scale=(20.0, [-1]),
    collision_penalty=(-2.0, [1.0]),
    termination_bonus=(0.5, [-1]),
    termination_bonus_coverage=(0.5, [1.5, -0.1]),
    success_coverage=(0.98, [5, 0, 1.01, -0.5]),
    terminate_on_collision=(False, ["true"]),
    stagnation_keyframes=(7, [0, -1, 2.5]),
    stagnation_min_gain=(0.02, [-0.01]),
    stagnation_min_keyframes=(11, [0]),
    success_strictly_above=(True, [1.5]),
    goal_viability=("terminate", ["crash"]),
    coverage_protocol=("reference", ["hollow"]),
    coverage_tolerance_m=(0.0, [-0.1]),
    coverage_3d_voxels=("all", ["some"]),
    coverage_target=("surface", ["volume"]),
    count_start_keyframe=(True, ["yes"]),
    auc_definition=("reference", ["mean"]),
    trajectory_length_mode=("straight", ["curved"]),
    scene_update_prob=(0.5, [1.5, -0.1]),
    start_margin_m=(0.5, [-0.3]),
    interior_point_xy=((1.0, 2.0), [(1,), (1, 2, 3), ("a", "b"), 3.0]),
    interior_region_xy=((0.0, 0.0, 2.0, 3.0), [(0, 0, 1), (1, 0, 0, 1), (0, 1, 1, 0)]),
    depth_noise_std_m=(0.05, [-0.05]),
    depth_noise_model=("range-relative", ["uniform"]),
    pose_noise_std_m=(0.1, [-0.1]),
    pose_noise_mode=("per-step", ["sometimes"]),
    pose_noise_model=("observation", ["drift"]),
)

# Fields the evaluation command line also sets with a flag of their own (``--set`` gives the same value).
EVAL_FLAGS = dict(pose_noise_std_m=["--pose-noise", "0.1"], depth_noise_std_m=["--depth-noise", "0.05"],
                  pose_noise_mode=["--pose-noise-mode", "per-step"],
                  pose_noise_model=["--pose-noise-model", "observation"],
                  stagnation_keyframes=["--stagnation", "--stagnation-keyframes", "7"])
EVAL_FIXED = {"scene_update_prob": 0.0}
"""The evaluator picks the scenes itself, so its env never draws another one."""


def test_every_field_has_a_case():
    assert sorted(CASES) == sorted(FIELDS)


def test_every_field_has_a_docstring():
    tree = ast.parse(inspect.getsource(ExploreConfig))
    body = tree.body[0].body
    documented = {node.target.id for node, after in zip(body, body[1:])
                  if isinstance(node, ast.AnnAssign) and isinstance(after, ast.Expr)
                  and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)}
    assert sorted(set(FIELDS) - documented) == []


def test_choices_come_from_the_literal_annotations():
    assert CHOICES["frontier_variant"] == ("yamauchi", "gleam_reference")
    assert CHOICES["path_connectivity"] == (4, 8)
    assert all(getattr(ExploreConfig(), name) in allowed for name, allowed in CHOICES.items())


@pytest.mark.parametrize("name", FIELDS)
def test_valid_value_is_accepted_everywhere(name):
    good, _ = CASES[name]
    assert good != getattr(ExploreConfig(), name)
    assert getattr(ExploreConfig(**{name: good}), name) == good
    assert getattr(dataclasses.replace(ExploreConfig(), **{name: good}), name) == good
    cfg = ExploreConfig()
    setattr(cfg, name, good)
    assert getattr(cfg, name) == good


@pytest.mark.parametrize("name, bad", [(n, b) for n in FIELDS for b in CASES[n][1]])
def test_invalid_value_is_refused_with_one_line_naming_the_field(name, bad):
    for build in (lambda: ExploreConfig(**{name: bad}), lambda: dataclasses.replace(ExploreConfig(), **{name: bad})):
        with pytest.raises(ValueError, match=name) as err:
            build()
        assert "\n" not in str(err.value)
    cfg = ExploreConfig()
    before = getattr(cfg, name)
    with pytest.raises(ValueError, match=name):
        setattr(cfg, name, bad)
    assert getattr(cfg, name) == before  # a refused assignment leaves the config as it was


def test_assigning_an_unknown_field_is_refused():
    with pytest.raises(AttributeError, match="no field 'succes_coverage'"):
        ExploreConfig().succes_coverage = 0.5


def test_cross_field_rule():
    with pytest.raises(ValueError, match="camera_near_m"):
        ExploreConfig(camera_near_m=25.0, camera_far_m=20.0)
    assert config_module._CHECKS.keys() | CHOICES.keys() == set(FIELDS)


def _value_as_json(value):
    return json.dumps(list(value) if isinstance(value, tuple) else value)


def _same(a, b):
    return list(a) == list(b) if isinstance(a, (tuple, list)) else a == b


@pytest.mark.parametrize("name", FIELDS)
def test_reachable_from_the_evaluation_command_line(name):
    from gleam_ms.evaluation.cli import parse_command

    good, _ = CASES[name]
    if name in EVAL_FIXED:
        argv = ["--policy", "fbe", "--set", f"{name}={_value_as_json(good)}"]
        assert parse_command(argv).to_settings().resolved_config()[name] == EVAL_FIXED[name]
        return
    argv = ["--policy", "fbe", *(EVAL_FLAGS.get(name) or ["--set", f"{name}={_value_as_json(good)}"])]
    settings = parse_command(argv).to_settings()
    settings.validate()
    assert _same(settings.resolved_config()[name], good)
    if name in EVAL_FLAGS:  # the flag is a spelling of the field: --set gives the same, both at once is refused
        by_set = ["--policy", "fbe", "--set", f"{name}={_value_as_json(good)}"]
        assert _same(parse_command(by_set).to_settings().resolved_config()[name], good)
        with pytest.raises(ValueError, match="give it once"):
            parse_command(by_set + EVAL_FLAGS[name]).to_settings()


@pytest.fixture(scope="module")
def train_ppo():
    return load_example("train_ppo", "train_ppo_for_config_tests")


@pytest.mark.parametrize("name", FIELDS)
def test_reachable_from_the_trainer(train_ppo, name):
    good, _ = CASES[name]
    for argv in (["--env-kwargs", json.dumps({name: good})], ["--set", f"{name}={_value_as_json(good)}"]):
        kwargs = train_ppo.env_kwargs(train_ppo.parse_args(argv))
        assert _same(getattr(ExploreConfig.from_kwargs(None, kwargs), name), good)


def test_the_ground_truth_config_is_built_from_the_task_config():
    """GroundTruthConfig's shared fields default to the task's values and follow a changed task config; removing a
    field the ground truth never reads keeps it out of the cache key."""
    from gleam_ms.scene_builders.ground_truth import GroundTruthConfig

    assert GroundTruthConfig.from_explore_config(ExploreConfig()) == GroundTruthConfig()
    changed = ExploreConfig(map_cell_size_m=0.2, flight_height_m=1.2, drone_radius_m=0.15, height_band_m=0.2,
                            start_margin_m=0.5, camera_near_m=0.1, camera_far_m=10.0, interior_point_xy=(1.0, 2.0))
    gt = GroundTruthConfig.from_explore_config(changed)
    assert (gt.cell_size_m, gt.flight_height_m, gt.drone_radius_m, gt.height_band_m, gt.start_margin_m,
            gt.camera_near_m, gt.camera_far_m, gt.interior_point_xy) == (0.2, 1.2, 0.15, 0.2, 0.5, 0.1, 10.0, (1.0, 2.0))
    assert "layout_protocol" not in {f.name for f in dataclasses.fields(GroundTruthConfig)}


def test_contradicting_stagnation_flags_are_refused():
    from gleam_ms.evaluation.cli import parse_command

    argv = ["--policy", "fbe", "--no-stagnation", "--stagnation-keyframes", "7"]
    with pytest.raises(ValueError, match="contradict"):
        parse_command(argv).to_settings()
    off = parse_command(["--policy", "fbe", "--protocol", "paper", "--no-stagnation"]).to_settings()
    assert off.resolved_config()["stagnation_keyframes"] is None
