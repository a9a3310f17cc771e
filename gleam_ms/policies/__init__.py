"""Exploration policies: the paper's heuristic baselines and wrappers for trained models.

``load_policy(name_or_path, env, seed)`` returns an :class:`ExplorationPolicy` for ``"random"``,
``"vacuum"``, ``"fbe"``, the privileged ``"oracle"`` (reads ground truth: an upper bound, never a method), one of the paper's learned baselines (``"ans"``, ``"occant"``, ``"upen"``, ``"anm"``,
with their shipped weights from :mod:`gleam_ms.checkpoints`, or ``"NAME:PATH"`` for other weights), ``"gleam"``
(the recommended shipped GLEAM checkpoint) or the path of a stable-baselines3 checkpoint (``.zip``).
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

from gleam_ms import checkpoints
from gleam_ms.explorer.view import PolicyHost, as_view
from gleam_ms.policies.base import ExplorationPolicy, world_goal_to_action
from gleam_ms.policies.fbe import FrontierPolicy
from gleam_ms.policies.random_policy import RandomPolicy
from gleam_ms.policies.vacuum import VacuumPolicy

__all__ = ["BASELINES", "PRIVILEGED", "PRIVILEGED_MODULES", "is_privileged", "policy_class", "LEARNED_BASELINES", "LearnedBaseline", "ExplorationPolicy", "split_policy_name", "policy_names", "sb3_path", "TRAINED_GLEAM", "FrontierPolicy", "RandomPolicy", "VacuumPolicy", "load_policy",
           "world_goal_to_action"]

BASELINES = {"random": RandomPolicy, "vacuum": VacuumPolicy, "fbe": FrontierPolicy}

PRIVILEGED = {"oracle": {"lookahead": 1}, "oracle_lookahead": {"lookahead": 2}}
"""Policies that read ground truth (``gleam_ms.policies.oracle``), with their options: upper bounds and teachers,
labelled privileged in every table and never ranked as methods. ``oracle`` is greedy (one goal deep),
``oracle_lookahead`` looks two goals deep: the ablation that chose the default (docs/results.md), a tie, so the
cheaper one."""

PRIVILEGED_MODULES = ("gleam_ms.policies.oracle", "gleam_ms.policies.oracle_views")
"""The only policy code that may ask a view for ground truth (``tests/test_policy_privilege.py`` checks every other
module of ``policies/`` and ``predictors/``)."""



@dataclass(frozen=True)
class LearnedBaseline:
    """Where one of the paper's learned baselines lives.

    The class named ``cls`` in ``module`` must offer ``from_checkpoint(path, view, seed=, deterministic=)``;
    its module is imported only when asked for, so its dependencies load only for its users.
    """

    module: str
    """Module holding the policy class."""
    cls: str
    """Name of the :class:`ExplorationPolicy` subclass."""
    weights: str
    """Name of its shipped weights in :mod:`gleam_ms.checkpoints`."""

    def load(self, path: Optional[str], env: PolicyHost, seed: Optional[int], deterministic: bool) -> ExplorationPolicy:
        weights = Path(os.path.expanduser(path)) if path else Path(checkpoints.path(self.weights))
        if not weights.exists():
            raise FileNotFoundError(f"weights {str(weights)!r} not found; pass NAME:PATH with a trained file "
                                    f"(docs/baselines.md says how to train one)")
        policy_cls = getattr(importlib.import_module(self.module), self.cls)
        return policy_cls.from_checkpoint(str(weights), as_view(env, privileged=False), seed=seed,
                                         deterministic=deterministic)


LEARNED_BASELINES = {
    "ans": LearnedBaseline("gleam_ms.policies.ans", "ANSPolicy", "ans"),
    "occant": LearnedBaseline("gleam_ms.policies.ans", "OccAntPolicy", "occant"),
    "upen": LearnedBaseline("gleam_ms.policies.upen", "UPENPolicy", "upen"),
    "anm": LearnedBaseline("gleam_ms.policies.anm", "ANMPolicy", "anm"),
}
"""The paper's learned active-mapping baselines (docs/baselines.md), by the name ``--policy`` takes."""


TRAINED_GLEAM = ("gleam", "gleam_2d", "gleam_cell", "gleam_bc")
"""Names of shipped GLEAM (SB3) checkpoints ``--policy`` takes (the files: :data:`gleam_ms.checkpoints.SHIPPED`)."""


def policy_names() -> list[str]:
    """Every name ``--policy`` takes without a path."""
    return sorted(BASELINES) + sorted(LEARNED_BASELINES) + list(TRAINED_GLEAM) + sorted(PRIVILEGED)


def policy_class(name_or_path: str) -> type[ExplorationPolicy]:
    """The :class:`ExplorationPolicy` subclass ``--policy name_or_path`` loads (imported only when asked for)."""
    key = str(name_or_path).lower()
    learned, _ = split_policy_name(name_or_path)
    if key in BASELINES:
        return BASELINES[key]
    if key in PRIVILEGED:
        from gleam_ms.policies.oracle import OraclePolicy

        return OraclePolicy
    if learned in LEARNED_BASELINES:
        baseline = LEARNED_BASELINES[learned]
        return getattr(importlib.import_module(baseline.module), baseline.cls)
    from gleam_ms.policies.sb3_policy import SB3Policy

    return SB3Policy


def is_privileged(name_or_path: str) -> bool:
    """Whether ``--policy name_or_path`` reads ground truth, as its class declares (``privileged``): its rows are
    marked privileged, never ranked."""
    return policy_class(name_or_path).privileged


def sb3_path(name_or_path: str) -> str:
    """The file of an SB3 policy: a :data:`TRAINED_GLEAM` name's shipped checkpoint, else the path itself."""
    key = str(name_or_path).lower()
    return checkpoints.path(key) if key in TRAINED_GLEAM else os.path.expanduser(str(name_or_path))


def split_policy_name(name_or_path: str) -> tuple[str, Optional[str]]:
    """``"ans"`` -> ``("ans", None)``; ``"ans:runs/ans.pt"`` -> ``("ans", "runs/ans.pt")``; anything else is
    returned whole with no path."""
    head, sep, tail = str(name_or_path).partition(":")
    if head.lower() in LEARNED_BASELINES:
        return head.lower(), (tail or None) if sep else None
    return str(name_or_path), None


def load_policy(name_or_path: str, env: PolicyHost, seed: Optional[int] = None, deterministic: bool = True,
                goal_mask: bool = False, trust_checkpoint: bool = False, **kwargs: Any) -> ExplorationPolicy:
    """A policy by baseline name, or an SB3 checkpoint by path.

    Args:
        name_or_path: ``"random"``, ``"vacuum"``, ``"fbe"``; ``"ans"``, ``"occant"``, ``"upen"``, ``"anm"``
            (shipped weights) or ``"NAME:PATH"``; ``"gleam"`` (shipped); or a ``.zip`` saved by SB3's ``model.save``.
        env: the GleamExploreEnv (or a wrapper of it, or a policy view) the policy will drive; checkpoints are
            checked against its observation and action spaces.
        seed: seed of the policy's random draws.
        deterministic: trained models act greedily (the reference evaluation's ``deterministic=True``).
        goal_mask: an SB3 ``goal_cell`` model chooses only among reachable, safe goals
            (:mod:`gleam_ms.explorer.goal_mask`); other policies refuse it.
        trust_checkpoint: an SB3 zip without a policy card is loaded by SB3 (cloudpickle, which can run code in
            the file) without the warning that says so (docs/security.md).
        kwargs: baseline constructor options (e.g. ``std`` for random).
    """
    key = str(name_or_path).lower()
    learned, weights = split_policy_name(name_or_path)
    if goal_mask and (key in BASELINES or key in PRIVILEGED or learned in LEARNED_BASELINES):
        raise ValueError(f"--goal-mask is for GLEAM (SB3 goal_cell) checkpoints, not {name_or_path!r}")
    if key in BASELINES:
        return BASELINES[key](seed=seed, **kwargs)
    if key in PRIVILEGED:
        from gleam_ms.policies.oracle import OraclePolicy, require_ground_truth

        require_ground_truth(as_view(env, privileged=True))
        return OraclePolicy(seed=seed, **{**PRIVILEGED[key], **kwargs})
    if learned in LEARNED_BASELINES:
        return LEARNED_BASELINES[learned].load(weights, env, seed, deterministic)
    path = sb3_path(name_or_path)
    if path.endswith(".zip") or os.path.exists(path):
        from gleam_ms.policies.sb3_policy import load_sb3_policy

        return load_sb3_policy(path, env, deterministic=deterministic, seed=seed, goal_mask=goal_mask,
                               trust_checkpoint=trust_checkpoint)
    raise ValueError(f"unknown policy {name_or_path!r}: use one of {policy_names()}, "
                     f"NAME:PATH for a learned baseline's weights, or the path of an SB3 .zip")
