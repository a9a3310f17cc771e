"""Supervised training of the occupancy predictors: masked BCE, bootstrapped ensemble members, resumable.

Each member gets its own seed (initialisation, batch order, augmentation) and its own bootstrap sample of the
training set (drawn with replacement, as many samples as the set holds), so the members disagree where the data
do not pin the answer down: their variance is the epistemic uncertainty UPEN explores with. Batches are turned by
a random one of the 8 flips / quarter turns of the square (the crops are world-aligned, so every one is a
plausible map). Progress is saved after every epoch to ``<out>.progress.pt``; a rerun resumes from it.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from gleam_ms.core.atomic import atomic_path
from gleam_ms.predictors.occupancy_net import NetConfig, OccupancyNet, save_predictors

__all__ = ["TrainConfig", "masked_bce", "dihedral", "bootstrap_indices", "train_predictors", "unseen_iou"]


@dataclass(frozen=True)
class TrainConfig:
    """Settings of :func:`train_predictors`."""

    members: int = 4
    epochs: int = 10
    batch_size: int = 32
    lr: float = 2e-3
    seed: int = 0
    base_channels: int = 8
    levels: int = 3


def masked_bce(logits: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Mean binary cross-entropy over the valid cells (B, S, S); 0 when none is valid."""
    loss = F.binary_cross_entropy_with_logits(logits, target.float(), reduction="none")
    weight = valid.float()
    return (loss * weight).sum() / weight.sum().clamp(min=1.0)


def dihedral(x: torch.Tensor, k: int) -> torch.Tensor:
    """One of the 8 symmetries of the square on the last two dims: ``k % 4`` quarter turns, transposed if k >= 4."""
    x = torch.rot90(x, k % 4, dims=(-2, -1))
    return x.transpose(-2, -1) if k >= 4 else x


def bootstrap_indices(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` sample indices drawn with replacement."""
    return rng.integers(0, n, size=n)


def unseen_iou(probability: torch.Tensor, inputs: torch.Tensor, target: torch.Tensor, valid: torch.Tensor,
               threshold: float = 0.5) -> float:
    """IoU of predicted (p > threshold) vs true occupancy over the valid cells the input has not seen."""
    cells = valid.bool() & (inputs.sum(1) == 0)
    predicted, truth = (probability > threshold) & cells, target.bool() & cells
    union = (predicted | truth).sum()
    return float((predicted & truth).sum() / union.clamp(min=1))


def _progress_path(out: Path) -> Path:
    return out.with_name(out.name + ".progress.pt")


def _start(out: Path, cfg: TrainConfig, n: int) -> tuple[list, list, list, int]:
    """Models, optimisers, bootstrap samples and the next epoch (resumed from the progress file if any)."""
    net = NetConfig(base_channels=cfg.base_channels, levels=cfg.levels)
    models, optimisers, samples = [], [], []
    for member in range(cfg.members):
        torch.manual_seed(cfg.seed * 1000 + member)
        models.append(OccupancyNet(net))
        optimisers.append(torch.optim.Adam(models[-1].parameters(), lr=cfg.lr))
        samples.append(bootstrap_indices(n, np.random.default_rng([cfg.seed, member])) if cfg.members > 1
                       else np.arange(n))
    progress = _progress_path(out)
    if not progress.exists():
        return models, optimisers, samples, 0
    try:  # tensors, numbers and plain containers only: a resume unpickles no code
        saved = torch.load(progress, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - an unreadable or unsafe file: one line
        raise ValueError(f"{str(progress)!r} cannot be read without unpickling code ({type(err).__name__}); delete it "
                         "to start over") from None
    def same(config: dict) -> dict:  # more epochs may be asked for, nothing else may change
        return {k: v for k, v in config.items() if k != "epochs"}

    if same(saved["config"]) != same(asdict(cfg)) or saved["samples"] != n:
        raise ValueError(f"{str(progress)!r} belongs to other settings or data; delete it to start over")
    for model, optimiser, state in zip(models, optimisers, saved["members"]):
        model.load_state_dict(state["model"])
        optimiser.load_state_dict(state["optimiser"])
    return models, optimisers, samples, int(saved["epoch"])


def _epoch(model: OccupancyNet, optimiser: torch.optim.Optimizer, data: dict, order: np.ndarray,
           cfg: TrainConfig, rng: np.random.Generator, bar: tqdm) -> float:
    """One pass over ``order`` (sample indices); returns the mean loss."""
    model.train()
    losses = []
    for start in range(0, len(order), cfg.batch_size):
        ix = order[start : start + cfg.batch_size]
        k = int(rng.integers(8))
        inputs = dihedral(torch.as_tensor(data["inputs"][ix]).float(), k)
        target = dihedral(torch.as_tensor(data["target"][ix]), k)
        valid = dihedral(torch.as_tensor(data["valid"][ix]), k)
        loss = masked_bce(model(inputs)[:, 0], target, valid)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
        bar.update(1)
    return float(np.mean(losses))


def train_predictors(data: dict, out: str, cfg: TrainConfig, meta: Optional[dict] = None,
                     progress: bool = True) -> list[OccupancyNet]:
    """Train ``cfg.members`` predictors on ``data`` (see :func:`~gleam_ms.predictor_data.rollouts.load_shards`).

    Writes ``out`` (:func:`~gleam_ms.predictors.occupancy_net.save_predictors`) at the end and the resumable
    progress file after every epoch.
    """
    out_path = Path(out)
    n = len(data["inputs"])
    models, optimisers, samples, first = _start(out_path, cfg, n)
    batches = cfg.members * -(-n // cfg.batch_size)
    bar = tqdm(total=cfg.epochs * batches, initial=first * batches, disable=not progress, desc="training")
    started, losses = time.time(), []
    for epoch in range(first, cfg.epochs):
        losses = []
        for member, (model, optimiser) in enumerate(zip(models, optimisers)):
            rng = np.random.default_rng([cfg.seed, member, epoch])
            losses.append(_epoch(model, optimiser, data, rng.permutation(samples[member]), cfg, rng, bar))
        bar.set_postfix(loss=f"{np.mean(losses):.4f}")
        state = {"config": asdict(cfg), "samples": n, "epoch": epoch + 1,
                 "members": [{"model": m.state_dict(), "optimiser": o.state_dict()} for m, o in zip(models, optimisers)]}
        with atomic_path(_progress_path(out_path)) as tmp:
            torch.save(state, tmp)
    bar.close()
    info = dict(meta or {}, train=asdict(cfg), samples=n, final_loss=float(np.mean(losses)) if losses else None,
                seconds_this_run=round(time.time() - started, 1))
    save_predictors(out_path, [m.eval() for m in models], info)
    return models
