"""Learning from the privileged oracle: demonstrations, DAgger's mixture, and behaviour cloning of the cell head.

The oracle explorer (:class:`gleam_ms.policies.oracle.OraclePolicy`, privileged) knows where the unseen surface is;
the student (a ``goal_cell`` SB3 model, :mod:`gleam_ms.rl.spatial_policy`) only sees its own maps. Training it from
the oracle takes three pieces:

- :func:`collect_demonstrations` runs episodes in a ``goal_cell`` env. At every step the oracle labels the state
  with the cell of its goal; the env then flies the oracle's goal with probability ``beta``, else the student's
  (DAgger: with ``beta < 1`` the labels cover the states the student itself reaches). With the task's
  ``observe_goal_mask`` the label is moved to the nearest cell the mask allows, the goal the student could choose.
- :class:`Demonstrations` holds the flat observations (what the SB3 model reads) and the labels; it is saved and
  loaded atomically, so rounds aggregate on disk.
- :func:`behaviour_clone` minimises the negative log-likelihood of the labels under the SB3 policy's own
  distribution (``policy.evaluate_actions``), the masked one where the head masks.

The `imitation` library would do the last two, but its release (1.0.1) pins gymnasium 0.29 and stable-baselines3
2.2, and ManiSkill 3 needs gymnasium 1.x; the loss here is the one it computes for BC, in a few lines.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional, Union

import gymnasium as gym
import numpy as np
import torch

from gleam_ms.core.atomic import atomic_path
from gleam_ms.policies.base import ExplorationPolicy
from gleam_ms.policies.flat_observation import MASK_KEY, flatten_observation

__all__ = ["Demonstrations", "behaviour_clone", "bc_loss", "collect_demonstrations", "nearest_allowed_cell"]

log = logging.getLogger(__name__)


@dataclass
class Demonstrations:
    """Flat observations (N, ...) per key and the teacher's ``goal_cell`` labels (N,)."""

    obs: dict[str, np.ndarray] = field(default_factory=dict)
    actions: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def append(self, obs: dict[str, np.ndarray], actions: np.ndarray) -> None:
        """Add a batch of (B, ...) observations and (B,) labels."""
        for key, value in obs.items():
            self.obs[key] = np.concatenate([self.obs[key], value]) if key in self.obs else value.copy()
        self.actions = np.concatenate([self.actions, np.asarray(actions, np.int64).reshape(-1)])

    def extend(self, other: "Demonstrations") -> None:
        """Aggregate another round (DAgger keeps every round's labels)."""
        if len(other):
            self.append(other.obs, other.actions)

    def save(self, path: Union[str, Path]) -> None:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, actions=self.actions, **{f"obs/{k}": v for k, v in self.obs.items()})

    @classmethod
    def load(cls, path: Union[str, Path]) -> "Demonstrations":
        with np.load(path) as data:
            obs = {k[len("obs/"):]: data[k] for k in data.files if k.startswith("obs/")}
            return cls(obs=obs, actions=data["actions"].astype(np.int64))


def nearest_allowed_cell(cells: torch.Tensor, mask: torch.Tensor, size: int) -> torch.Tensor:
    """(B,) the ego cell of ``mask`` (B, S * S) bool nearest each of ``cells`` (B,) (itself when allowed)."""
    rows = torch.arange(size * size, device=mask.device) // size
    cols = torch.arange(size * size, device=mask.device) % size
    d2 = (rows[None] - (cells // size)[:, None]) ** 2 + (cols[None] - (cells % size)[:, None]) ** 2
    d2 = torch.where(mask, d2, torch.full_like(d2, torch.iinfo(d2.dtype).max))
    return d2.argmin(1)


def _numpy(value: Any) -> np.ndarray:
    return value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else np.asarray(value)


def collect_demonstrations(env: gym.Env, teacher: ExplorationPolicy, student: Optional[ExplorationPolicy] = None,
                           episodes: int = 1, beta: float = 1.0, seed: int = 0) -> Demonstrations:
    """Teacher-labelled states of ``episodes`` episodes of the ``goal_cell`` env ``env``.

    Args:
        env: a ``GLEAM-Explore-v0`` env (``control_mode="goal_cell"``), as made by ``gym.make``.
        teacher: the privileged oracle built to teach a ``goal_cell`` student (``teaches_goal_cell=True``).
        student: the policy that flies when the teacher does not (None: the teacher always flies).
        beta: probability that a step flies the teacher's goal (DAgger's mixture; 1: plain behaviour cloning).
        seed: episode ``k`` resets with ``seed + k``; the mixture draws from its own generator of ``seed``.
    """
    if student is None and beta < 1.0:
        raise ValueError("beta < 1 flies the student's goals: pass the student")
    base = env.unwrapped
    size = base.cfg.ego_map_size
    rng = np.random.default_rng(seed)
    demos = Demonstrations()
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        teacher.reset(base, seed=seed + k)
        if student is not None:
            student.reset(base, seed=seed + k)
        done = torch.zeros(base.num_envs, dtype=torch.bool)
        while not bool(done.all()):
            label = teacher.act(obs, base).reshape(-1)
            flat = flatten_observation(obs)
            if MASK_KEY in flat:  # the goal the student could choose nearest the teacher's
                label = nearest_allowed_cell(label, flat[MASK_KEY].reshape(base.num_envs, -1).bool(), size)
            demos.append({key: _numpy(value) for key, value in flat.items()}, _numpy(label))
            action = label
            if student is not None and rng.random() >= beta:
                action = student.act(obs, base).reshape(-1)
            obs, _, terminated, truncated, _ = env.step(action)
            done = done | torch.as_tensor(terminated).reshape(-1).cpu() | torch.as_tensor(truncated).reshape(-1).cpu()
    log.info("demonstrations: %d labelled states from %d episodes (beta %.2f)", len(demos), episodes, beta)
    return demos


def bc_loss(policy: Any, obs: dict[str, torch.Tensor], actions: torch.Tensor) -> torch.Tensor:
    """Mean negative log-likelihood of ``actions`` under the SB3 ``policy``'s distribution for ``obs``."""
    _, log_prob, _ = policy.evaluate_actions(obs, actions)
    return -log_prob.mean()


def behaviour_clone(model: Any, demos: Demonstrations, epochs: int = 1, batch_size: int = 32, seed: int = 0,
                    learning_rate: Optional[float] = None) -> list[float]:
    """Fit the SB3 ``model``'s policy to ``demos`` with its own optimiser (at ``learning_rate`` when given, PPO's
    own rate restored afterwards); the mean loss of each epoch."""
    if not len(demos):
        raise ValueError("no demonstrations to clone: collect some first")
    policy = model.policy
    ppo_rates = [group["lr"] for group in policy.optimizer.param_groups]
    if learning_rate is not None:
        for group in policy.optimizer.param_groups:
            group["lr"] = learning_rate
    policy.set_training_mode(True)
    rng = np.random.default_rng(seed)
    losses = []
    for _ in range(epochs):
        order = rng.permutation(len(demos))
        total = 0.0
        for start in range(0, len(order), batch_size):
            rows = order[start:start + batch_size]
            obs, _ = policy.obs_to_tensor({k: v[rows] for k, v in demos.obs.items()})
            actions = torch.as_tensor(demos.actions[rows], device=policy.device)
            loss = bc_loss(policy, obs, actions)
            policy.optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), model.max_grad_norm)
            policy.optimizer.step()
            total += float(loss.detach()) * len(rows)
        losses.append(total / len(order))
    policy.set_training_mode(False)
    for group, rate in zip(policy.optimizer.param_groups, ppo_rates):
        group["lr"] = rate
    return losses
