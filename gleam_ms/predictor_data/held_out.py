"""How well the predictors anticipate unseen cells on houses they were not trained on, against trivial predictors.

Samples are collected as :mod:`~gleam_ms.predictor_data.rollouts` collects them (FBE and Random episodes, a few
keyframes each), from any scene spec, the test split included (this only measures). The score is the IoU of
predicted (P > 0.5) against true occupancy over the valid cells the input has not seen.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from scipy import ndimage

from gleam_ms.predictors.occupancy_net import OccupancyNet, predict_probabilities
from gleam_ms.predictor_data.rollouts import RolloutDataConfig, _episode, _make_env
from gleam_ms.predictors.training import unseen_iou

__all__ = ["held_out_samples", "iou_rows"]


def held_out_samples(scenes: str, episodes: int = 8, keyframes: tuple = (0, 2, 4), seed: int = 500) -> dict:
    """``inputs``, ``target``, ``valid`` arrays from ``episodes`` FBE / Random episodes in ``scenes``."""
    from gleam_ms.policies import FrontierPolicy, RandomPolicy

    cfg = RolloutDataConfig(scenes=scenes, keyframes=tuple(keyframes))
    env = _make_env(cfg)
    samples = []
    try:
        for episode in range(episodes):
            policy = FrontierPolicy(seed=episode) if episode % 2 == 0 else RandomPolicy(seed=episode)
            samples += _episode(env, policy, seed + episode, cfg)
    finally:
        env.close()
    inputs, target, valid = (np.stack(part) for part in zip(*samples))
    return {"inputs": inputs, "target": target, "valid": valid}


def iou_rows(predictors: dict[str, Sequence[OccupancyNet]], data: dict) -> list[tuple[str, float]]:
    """(name, IoU over unseen valid cells) for each predictor (ensembles: mean probability) and three trivial ones:
    all free, all occupied, and "walls go on" (unseen cells within 2 cells of an observed obstacle occupied)."""
    inputs = torch.as_tensor(data["inputs"]).float()
    target, valid = torch.as_tensor(data["target"]), torch.as_tensor(data["valid"])
    rows = [(name, unseen_iou(predict_probabilities(models, inputs).mean(0), inputs, target, valid))
            for name, models in predictors.items()]
    near = ndimage.binary_dilation(data["inputs"][:, 0] > 0, structure=np.ones((1, 5, 5), bool))
    for name, guess in (("all free", np.zeros_like(near)), ("all occupied", np.ones_like(near)),
                        ("walls go on (2 cells)", near)):
        rows.append((name, unseen_iou(torch.as_tensor(guess).float(), inputs, target, valid)))
    return rows
