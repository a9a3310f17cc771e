"""The occupancy predictor: a small UNet from a partial map crop to P(occupied) for every cell of the crop.

UPEN uses an ensemble of these (its epistemic uncertainty is the ensemble's variance), OccAnt one (its map is
the observed map with the unknown cells anticipated). Weight files hold a list of models, one config for all:
``save_predictors(path, models, meta)`` / ``load_predictors(path)``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Optional, Sequence, Union

import torch
import torch.nn as nn
import torch.nn.functional as F

from gleam_ms.core.atomic import atomic_path
from gleam_ms.core.constants import FREE, OCCUPIED, UNKNOWN
from gleam_ms.predictors.egocentric_input import crop_window, local_map_input, paste_grid
from gleam_ms.explorer.view import ExplorerView

__all__ = ["NetConfig", "OccupancyNet", "save_predictors", "load_predictors", "predict_probabilities",
           "anticipate_global_map", "FILE_FORMAT"]

FILE_FORMAT = "gleam_ms-occupancy-predictors"
"""``format`` key of a weight file (anything else is refused with one clear error)."""
FILE_VERSION = 1


@dataclass(frozen=True)
class NetConfig:
    """Shape of an :class:`OccupancyNet` (stored in weight files)."""

    in_channels: int = 2
    base_channels: int = 16
    levels: int = 3
    """Resolutions of the UNet (2 or 3): the input, then halved ``levels - 1`` times."""


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1), nn.GroupNorm(4, cout), nn.ReLU(inplace=True),
                         nn.Conv2d(cout, cout, 3, padding=1), nn.GroupNorm(4, cout), nn.ReLU(inplace=True))


class OccupancyNet(nn.Module):
    """A UNet mapping (B, 2, S, S) known-occupied / known-free crops to (B, 1, S, S) occupancy logits.

    Any ``S`` works: the input is zero-padded (= unknown) to a multiple of ``2 ** (levels - 1)`` and the output
    cropped back.
    """

    def __init__(self, config: Optional[NetConfig] = None) -> None:
        super().__init__()
        self.config = config or NetConfig()
        c, levels = self.config.base_channels, self.config.levels
        if levels not in (2, 3):
            raise ValueError(f"OccupancyNet levels must be 2 or 3, got {levels}")
        widths = [c * 2 ** k for k in range(levels)]
        self.down = nn.ModuleList([_block(self.config.in_channels, widths[0])] +
                                  [_block(widths[k - 1], widths[k]) for k in range(1, levels)])
        self.up = nn.ModuleList([_block(widths[k + 1] + widths[k], widths[k]) for k in reversed(range(levels - 1))])
        self.head = nn.Conv2d(widths[0], 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        multiple = 2 ** (self.config.levels - 1)
        pad_h, pad_w = (-size[0]) % multiple, (-size[1]) % multiple
        x = F.pad(x, (0, pad_w, 0, pad_h))
        skips = []
        for k, block in enumerate(self.down):
            x = block(x if k == 0 else F.max_pool2d(x, 2))
            skips.append(x)
        for block, skip in zip(self.up, reversed(skips[:-1])):
            x = block(torch.cat([F.interpolate(x, size=skip.shape[-2:], mode="nearest"), skip], 1))
        return self.head(x)[..., : size[0], : size[1]]


def save_predictors(path: Union[str, Path], models: Sequence[OccupancyNet], meta: Optional[dict] = None) -> None:
    """Write ``models`` (sharing one config) and ``meta`` to ``path`` atomically (``torch.save``)."""
    if not models:
        raise ValueError("save_predictors needs at least one model")
    config = models[0].config
    if any(m.config != config for m in models):
        raise ValueError("all models of one predictor file must share one NetConfig")
    payload = {"format": FILE_FORMAT, "version": FILE_VERSION, "config": asdict(config),
               "state_dicts": [{k: v.detach().cpu() for k, v in m.state_dict().items()} for m in models],
               "meta": dict(meta or {})}
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def read_predictor_file(path: Union[str, Path]) -> dict:
    """The payload of a predictor file, checked; one clear error when it is missing or not one."""
    path = Path(path)
    hint = "train one with examples/train_predictor.py (docs/baselines.md)"
    if not path.is_file():
        raise FileNotFoundError(f"predictor weights {str(path)!r} not found; {hint}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many kinds on a truncated or foreign file
        raise ValueError(f"{str(path)!r} is not a readable predictor file ({type(error).__name__}); {hint}") from None
    if not isinstance(payload, dict) or payload.get("format") != FILE_FORMAT or not payload.get("state_dicts"):
        raise ValueError(f"{str(path)!r} is not a {FILE_FORMAT} file; {hint}")
    return payload


def load_predictors(path: Union[str, Path]) -> list[OccupancyNet]:
    """The models of a file written by :func:`save_predictors`, in eval mode on the CPU."""
    payload = read_predictor_file(path)
    config = NetConfig(**payload["config"])
    models = []
    for state in payload["state_dicts"]:
        model = OccupancyNet(config)
        try:
            model.load_state_dict(state)
        except RuntimeError as error:
            raise ValueError(f"{str(path)!r}: weights do not fit {config} ({str(error).splitlines()[0]})") from None
        models.append(model.eval())
    return models


def predict_probabilities(models: Union[OccupancyNet, Sequence[OccupancyNet]], inputs: torch.Tensor) -> torch.Tensor:
    """(M, B, S, S) P(occupied) of each model for the (B, 2, S, S) ``inputs``."""
    models = [models] if isinstance(models, OccupancyNet) else list(models)
    with torch.no_grad():
        return torch.stack([torch.sigmoid(m(inputs.to(next(m.parameters()).device)))[:, 0].to(inputs.device)
                            for m in models])


def anticipate_global_map(view: ExplorerView, model: Union[OccupancyNet, Sequence[OccupancyNet]], size: int = 64,
                          threshold: float = 0.5) -> torch.Tensor:
    """(B, H, W) uint8 map codes: the observed map with its unknown cells in the crop anticipated.

    Args:
        view: a policy view.
        model: one predictor, or several (their mean probability is used).
        size: crop edge in cells around the agent (the network is fully convolutional: any size works).
        threshold: unknown cells with P(occupied) > threshold become OCCUPIED, the others FREE.

    Returns:
        Known cells as observed; unknown cells inside the crop (and inside the map) OCCUPIED or FREE; unknown
        cells outside the crop stay UNKNOWN.
    """
    if not 0.0 < float(threshold) < 1.0:
        raise ValueError(f"threshold must be in (0, 1), got {threshold}")
    state = view.map_state()
    inputs = local_map_input(view, size)
    probability = predict_probabilities(model, inputs).mean(0)
    codes = torch.where(probability > threshold, torch.full_like(probability, OCCUPIED),
                        torch.full_like(probability, FREE)).to(state.dtype)
    unknown = inputs.sum(1) == 0  # neither known-occupied nor known-free
    anticipated = paste_grid(state, codes, crop_window(view, size), unknown)
    return torch.where(state == UNKNOWN, anticipated, state)
