"""Protocol presets: every evaluation and training choice that the paper, the authors' code and gleam-ms make
differently, switched together by one name. (Public name: :mod:`gleam_ms.protocol`; the table sits in core
because ``ExploreConfig.from_kwargs`` resolves ``protocol=`` and core imports nothing above it.)

``gym.make("GLEAM-Explore-v0", protocol="reference")``, ``python -m gleam_ms.evaluate --protocol paper`` and
``examples/train_ppo.py --protocol reference`` start from a preset; fields given explicitly still override it.
The tables of docs/evaluation.md list each preset with the source of every value (a test compares them).

- ``gleam-ms``: this project's defaults (the values of ``ExploreConfig()``).
- ``paper``: what the GLEAM paper (ICCV 2025) states, read literally.
- ``reference``: what the authors' code (zjwzcx/GLEAM) does (see shared/reference/gleam_reference_impl.md).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal, Mapping, get_args

# presets -> config only: config reads this module lazily (in ExploreConfig.from_kwargs), so no import cycle
# runs at import time.
from gleam_ms.core.config import ExploreConfig

ProtocolName = Literal["gleam-ms", "paper", "reference"]
"""A preset's name: the type of every ``--protocol`` (command lines take their choices from it)."""
PROTOCOLS: tuple[str, ...] = get_args(ProtocolName)
DEFAULT_PROTOCOL = "gleam-ms"


@dataclass(frozen=True)
class ProtocolPreset:
    """One protocol: its task values (ExploreConfig fields, evaluation) and its training values."""

    name: str
    env: Mapping[str, Any]
    """ExploreConfig fields of the task as evaluated (``gym.make(..., protocol=name)``)."""
    training: Mapping[str, Any]
    """Defaults of ``examples/train_ppo.py`` (its ``Args`` fields): episode length in keyframes as the preset
    counts them, PPO values, and the stagnation rule used in training (None or 0 = off)."""


PROTOCOL_FIELDS = ("coverage_target", "coverage_protocol", "coverage_tolerance_m", "success_coverage",
                   "success_strictly_above", "count_start_keyframe", "auc_definition", "trajectory_length_mode",
                   "goal_viability", "stagnation_keyframes", "stagnation_min_keyframes", "stagnation_min_gain",
                   "coverage_reward_scale", "collision_penalty", "termination_bonus", "termination_bonus_coverage",
                   "terminate_on_collision", "pose_noise_model")
"""The ExploreConfig fields a preset sets: every evaluation choice the paper, the authors' code and gleam-ms make
differently. The rest of the config (sensor rig, maps, noise levels) is the same under every preset."""

# gleam-ms is ExploreConfig()'s defaults themselves: the values live in the dataclass alone.
_DEFAULTS = dataclasses.asdict(ExploreConfig())
_GLEAM_MS_ENV = {name: _DEFAULTS[name] for name in PROTOCOL_FIELDS}
_PAPER_ENV = dict(coverage_target="surface", count_start_keyframe=True, goal_viability="terminate",
                  stagnation_keyframes=10, pose_noise_model="observation")
"""Where the paper departs from gleam-ms."""
_REFERENCE_ENV = dict(coverage_protocol="reference", coverage_tolerance_m=0.0, success_coverage=0.98,
                      success_strictly_above=True, count_start_keyframe=True, auc_definition="reference",
                      trajectory_length_mode="straight", goal_viability="reference", stagnation_min_keyframes=11,
                      coverage_reward_scale=20.0, collision_penalty=-2.0)
"""Where the authors' code departs from gleam-ms."""
assert set(_PAPER_ENV) <= set(PROTOCOL_FIELDS) and set(_REFERENCE_ENV) <= set(PROTOCOL_FIELDS)
# The paper's hyper-parameter table (appendix "Key Hyperparameters"), which is also gleam-ms' training default.
_PAPER_TRAINING = dict(max_episode_steps=50, gae_lambda=0.99, n_epochs=4, stagnation_keyframes=10,
                       target_kl=None, clip_range_vf=None)

PRESETS: dict[str, ProtocolPreset] = {
    "gleam-ms": ProtocolPreset("gleam-ms", dict(_GLEAM_MS_ENV), dict(_PAPER_TRAINING)),
    "paper": ProtocolPreset("paper", {**_GLEAM_MS_ENV, **_PAPER_ENV}, dict(_PAPER_TRAINING)),
    "reference": ProtocolPreset("reference", {**_GLEAM_MS_ENV, **_REFERENCE_ENV},
                                dict(max_episode_steps=500, gae_lambda=0.95, n_epochs=5, stagnation_keyframes=9,
                                     target_kl=0.05, clip_range_vf=0.2)),
}
"""The presets: ``gleam-ms`` is ``ExploreConfig()``, the others its values plus their differences."""


def get_preset(name: str) -> ProtocolPreset:
    """The preset called ``name``; a ValueError naming the valid ones otherwise."""
    if name not in PRESETS:
        raise ValueError(f"unknown protocol {name!r}; choose one of {list(PROTOCOLS)}")
    return PRESETS[name]


def protocol_env_values(name: str) -> dict[str, Any]:
    """The ExploreConfig values preset ``name`` sets (a fresh dict)."""
    return dict(get_preset(name).env)


def protocol_training_values(name: str) -> dict[str, Any]:
    """The ``examples/train_ppo.py`` defaults preset ``name`` sets (a fresh dict)."""
    return dict(get_preset(name).training)


def episode_steps(keyframes: int, count_start_keyframe: bool) -> int:
    """Env steps (``max_episode_steps``) of a budget of ``keyframes`` keyframes.

    With ``count_start_keyframe`` the start observation is the budget's first keyframe, so one step fewer.
    """
    steps = keyframes - 1 if count_start_keyframe else keyframes
    if steps < 1:
        raise ValueError(f"a budget of {keyframes} keyframes leaves no move (the start keyframe counts); use >= 2")
    return steps
