"""No policy outside the privileged set touches ground truth, and the checks that say so can fail.

Two checks. Statically, no module of an honest policy (or of the predictors they use) names anything that leads to
ground truth: the view's privileged handle, the explorer behind it, the task or its ground-truth accessors. At run
time, every honest policy plays real steps through a view whose privileged handle raises. Each check is shown to fail
on a planted violation.
"""

from __future__ import annotations

import ast
from pathlib import Path

import gymnasium as gym
import pytest
import torch

import gleam_ms  # noqa: F401 - registers the task
from gleam_ms.explorer import ExplorerView, PrivilegedAccessError
from gleam_ms.policies import BASELINES, LEARNED_BASELINES, PRIVILEGED, PRIVILEGED_MODULES, is_privileged, load_policy
from gleam_ms.policies.base import ExplorationPolicy

REPO = Path(__file__).resolve().parents[1]

GROUND_TRUTH_NAMES = frozenset({
    "privileged_inputs", "_explorer", "explorer", "unwrapped", "gt", "scene_ground_truths", "ground_truth",
    "surface_coverage", "surface_reconstruction", "target_voxels_seen_from", "observe_from", "scene_sources",
    "_privileged_inputs", "coverage_3d", "covered", "layout", "collision_map"})
"""Attributes through which code could reach ground truth (or the task that holds it)."""


def ground_truth_reads(source: str) -> list[str]:
    """``line: name`` for every attribute access or keyword of ``source`` that names a :data:`GROUND_TRUTH_NAMES`."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr in GROUND_TRUTH_NAMES:
            found.append(f"{node.lineno}: .{node.attr}")
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "getattr"
              and node.args and isinstance(node.args[0], ast.Name) and node.args[0].id == "view"):
            found.append(f"{node.lineno}: getattr(view)")  # a name hidden in a string
    return found


def honest_modules() -> list[Path]:
    """The source files of honest policies and of what they build on (everything in policies/ and predictors/ but
    the privileged policies' own modules)."""
    privileged = {REPO / (name.replace("gleam_ms.", "gleam_ms/", 1).replace(".", "/") + ".py")
                  for name in PRIVILEGED_MODULES}
    files = sorted((REPO / "gleam_ms" / "policies").glob("*.py")) + sorted((REPO / "gleam_ms" / "predictors").glob("*.py"))
    assert privileged <= set(files), privileged - set(files)
    return [f for f in files if f not in privileged]


def test_no_honest_policy_module_names_ground_truth():
    problems = {str(f.relative_to(REPO)): ground_truth_reads(f.read_text()) for f in honest_modules()}
    assert {k: v for k, v in problems.items() if v} == {}


SNEAKY = '''
class Sneaky(ExplorationPolicy):
    def _act(self, obs, view):
        walls = view.privileged_inputs().ground_truth.collision
        return view._explorer.coverage, getattr(view, "_" + "explorer")
'''


def test_the_static_check_sees_a_planted_violation():
    reads = ground_truth_reads(SNEAKY)
    assert any(".privileged_inputs" in r for r in reads) and any("._explorer" in r for r in reads)
    assert any(".ground_truth" in r for r in reads) and any("getattr(view)" in r for r in reads)


def test_a_policy_cannot_take_the_env_by_overriding_act():
    with pytest.raises(TypeError, match="overrides act: override _act"):
        type("EnvReader", (ExplorationPolicy,), {"act": lambda self, obs, env: env.gt.collision})


class PeekingPolicy(ExplorationPolicy):
    """Stays put, after looking at the real collision map: legal only when it says it is privileged."""

    def _act(self, obs, view: ExplorerView) -> torch.Tensor:
        view.privileged_inputs().ground_truth.collision.any()
        return torch.zeros(view.num_envs, 3)


@pytest.fixture(scope="module")
def env():
    env = gym.make("GLEAM-Explore-v0", scenes="procthor-4-room:test:1", render_backend="cpu", camera_width=32,
                   camera_height=32)
    yield env
    env.close()


def test_a_policy_that_does_not_declare_privilege_cannot_reach_ground_truth(env):
    obs, _ = env.reset(seed=0)
    with pytest.raises(PrivilegedAccessError, match="does not declare privileged = True"):
        PeekingPolicy().act(obs, env)
    # A privileged view handed to it loses its handle too.
    with pytest.raises(PrivilegedAccessError):
        PeekingPolicy().act(obs, env.unwrapped.policy_view(privileged=True))
    declared = type("DeclaredPeeking", (PeekingPolicy,), {"privileged": True})
    assert declared().act(obs, env).shape == (1, 3)


@pytest.mark.parametrize("name", sorted(BASELINES) + sorted(LEARNED_BASELINES) + ["gleam_cell"])
def test_every_honest_policy_plays_without_ground_truth(env, name):
    if name == "gleam_cell":
        env = gym.make("GLEAM-Explore-v0", scenes="procthor-4-room:test:1", render_backend="cpu", camera_width=32,
                       camera_height=32, control_mode="goal_cell")
    base = env.unwrapped
    policy = load_policy(name, base, seed=0)
    assert not policy.privileged and not is_privileged(name)
    view = policy.view_of(base)
    assert not view.grants_privileged
    with pytest.raises(PrivilegedAccessError):
        view.privileged_inputs()
    obs, _ = env.reset(seed=1)
    policy.reset(base, seed=1)
    env.step(policy.act(obs, base))  # a real step: act, plan, fly, fuse
    if name == "gleam_cell":
        env.close()


@pytest.mark.parametrize("name", sorted(PRIVILEGED))
def test_tables_mark_exactly_the_policies_that_declare_privilege(env, name):
    env.reset(seed=0)
    policy = load_policy(name, env.unwrapped, seed=0)
    assert policy.privileged and is_privileged(name)
    assert type(policy).__module__ in PRIVILEGED_MODULES
