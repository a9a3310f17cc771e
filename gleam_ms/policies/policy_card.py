"""Loading SB3 policies without running code from the file: a policy card beside the checkpoint.

``PPO.load`` unpickles (cloudpickle) parts of a checkpoint's ``data`` entry: the policy class, its keyword arguments,
the spaces, the schedules. A crafted ``.zip`` runs code that way before anything is checked. A **policy card**
(``NAME.card.json`` beside ``NAME.zip``) states in plain JSON what the policy is:

* the policy class and every class in its keyword arguments, as import paths, from packages on an allowlist
  (``gleam_ms``, ``stable_baselines3``, ``torch``); everything else in the arguments is JSON (numbers, strings,
  lists, dicts);
* the observation and action spaces (``Box`` / ``Discrete`` / ``Dict`` of them);
* the SHA-256 of the zip it describes, and the package's own records on the model (``gleam_*`` attributes, JSON).

:func:`load_with_card` builds the policy from the card and reads its weights from the zip's ``policy.pth`` with
``torch.load(weights_only=True)``: no code from the file runs. The result offers what the evaluation uses of an SB3
model (``policy``, ``observation_space``, ``action_space``, ``predict``) and acts exactly as ``PPO.load``'s (a test
compares their actions). The shipped GLEAM checkpoints have cards; ``python -m gleam_ms.policies.policy_card
MODEL.zip`` writes one for a checkpoint you trust (it loads it once with ``PPO.load``).
"""

from __future__ import annotations

import importlib
import io
import json
import logging
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import torch

from gleam_ms.core.atomic import atomic_path
from gleam_ms.core.file_digest import file_sha256

log = logging.getLogger(__name__)

__all__ = ["CARD_FORMAT", "card_path", "write_card", "load_with_card", "load_ppo", "CardPolicy", "main"]

CARD_FORMAT = 1
ALLOWED_PACKAGES = ("gleam_ms", "stable_baselines3", "torch")
"""Top-level packages whose classes a card may name."""


def card_path(zip_path: Union[str, Path]) -> Path:
    """``NAME.card.json`` beside ``NAME.zip``."""
    zip_path = Path(zip_path)
    return zip_path.with_name(zip_path.stem + ".card.json")


# ------------------------------------------------------------------------------------------------ JSON forms
def _class_ref(cls: type) -> dict:
    return {"class": f"{cls.__module__}:{cls.__qualname__}"}


def _resolve_class(ref: str) -> type:
    module, _, name = ref.partition(":")
    if module.split(".")[0] not in ALLOWED_PACKAGES:
        raise ValueError(f"policy card names {ref!r}, outside the allowed packages {ALLOWED_PACKAGES}")
    target: Any = importlib.import_module(module)
    for part in name.split("."):
        target = getattr(target, part)
    if not isinstance(target, type):
        raise ValueError(f"policy card names {ref!r}, which is not a class")
    return target


def _encode(value: Any) -> Any:
    if isinstance(value, type):
        return _class_ref(value)
    if isinstance(value, dict):
        return {"dict": {str(k): _encode(v) for k, v in value.items()}}
    if isinstance(value, (list, tuple)):
        return {"list" if isinstance(value, list) else "tuple": [_encode(v) for v in value]}
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise ValueError(f"a policy card cannot hold {type(value).__name__} values ({value!r})")


def _decode(value: Any) -> Any:
    if isinstance(value, dict):
        if "class" in value:
            return _resolve_class(value["class"])
        if "dict" in value:
            return {k: _decode(v) for k, v in value["dict"].items()}
        if "list" in value:
            return [_decode(v) for v in value["list"]]
        if "tuple" in value:
            return tuple(_decode(v) for v in value["tuple"])
        raise ValueError(f"unknown entry {sorted(value)} in a policy card")
    return value


def _space_to_json(space: gym.Space) -> dict:
    if isinstance(space, gym.spaces.Dict):
        return {"type": "Dict", "spaces": {k: _space_to_json(v) for k, v in space.spaces.items()}}
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, gym.spaces.Box):
        return {"type": "Box", "shape": list(space.shape), "low": _bound(space.low), "high": _bound(space.high),
                "dtype": str(space.dtype)}
    raise ValueError(f"a policy card cannot describe a {type(space).__name__} space")


def _bound(values: np.ndarray) -> Any:
    """A Box bound as one number when it is uniform (the usual case), else the full nested list."""
    flat = np.asarray(values, np.float64).reshape(-1)
    return float(flat[0]) if flat.size and (flat == flat[0]).all() else np.asarray(values, np.float64).tolist()


def _space_from_json(data: dict) -> gym.Space:
    kind = data.get("type")
    if kind == "Dict":
        return gym.spaces.Dict({k: _space_from_json(v) for k, v in data["spaces"].items()})
    if kind == "Discrete":
        return gym.spaces.Discrete(int(data["n"]), start=int(data.get("start", 0)))
    if kind == "Box":
        dtype, shape = np.dtype(data["dtype"]), tuple(data["shape"])
        low = np.broadcast_to(np.asarray(data["low"], np.float64), shape).astype(dtype)
        high = np.broadcast_to(np.asarray(data["high"], np.float64), shape).astype(dtype)
        return gym.spaces.Box(low, high, shape=shape, dtype=dtype)
    raise ValueError(f"unknown space type {kind!r} in a policy card")


# ------------------------------------------------------------------------------------------------ write / load
def write_card(zip_path: Union[str, Path], out: Optional[Union[str, Path]] = None) -> Path:
    """Write the card of a checkpoint you trust (it is loaded once with ``PPO.load``); returns the card's path."""
    from stable_baselines3 import PPO

    zip_path = Path(zip_path)
    model = PPO.load(zip_path, device="cpu")
    kwargs = dict(model.policy_kwargs)
    # The package's own records on the model (e.g. ``gleam_global_map``: which map ANS / OccAnt was trained on).
    records = {name: value for name, value in vars(model).items() if name.startswith("gleam_")}
    card = {"format": CARD_FORMAT, "algorithm": "PPO", "zip_sha256": file_sha256(zip_path),
            "policy_class": _class_ref(type(model.policy))["class"], "policy_kwargs": _encode(kwargs),
            "observation_space": _space_to_json(model.observation_space),
            "action_space": _space_to_json(model.action_space), "records": _encode(records)}
    out = Path(out) if out is not None else card_path(zip_path)
    with atomic_path(out) as tmp:
        Path(tmp).write_text(json.dumps(card, indent=1) + "\n")
    return out


@dataclass
class CardPolicy:
    """What the evaluation uses of an SB3 model, built from a card: the policy and its spaces."""

    policy: Any
    observation_space: gym.Space
    action_space: gym.Space

    def predict(self, observation: Any, deterministic: bool = True):
        return self.policy.predict(observation, deterministic=deterministic)

    def set_random_seed(self, seed: Optional[int]) -> None:
        """As SB3's ``BaseAlgorithm.set_random_seed``: Python, NumPy and torch, and the action space."""
        from stable_baselines3.common.utils import set_random_seed

        if seed is None:
            return
        set_random_seed(seed, using_cuda=self.policy.device.type == "cuda")
        self.action_space.seed(seed)


def load_with_card(zip_path: Union[str, Path], device: str = "cpu") -> CardPolicy:
    """Build the policy its card describes and load its weights with ``weights_only=True`` (module doc).

    Raises ValueError (one line) when the card does not describe this zip or names what it may not.
    """
    zip_path = Path(zip_path)
    path = card_path(zip_path)
    try:
        card = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"cannot read the policy card {path} ({err})") from None
    if card.get("format") != CARD_FORMAT:
        raise ValueError(f"{path}: policy card format {card.get('format')}, this version reads {CARD_FORMAT}")
    if card.get("zip_sha256") != file_sha256(zip_path):
        raise ValueError(f"{path} describes another file than {zip_path} (SHA-256 differs): write a new card for it")
    policy_class = _resolve_class(card["policy_class"])
    observation_space = _space_from_json(card["observation_space"])
    action_space = _space_from_json(card["action_space"])
    kwargs = _decode(card["policy_kwargs"])
    policy = policy_class(observation_space, action_space, lambda _: 0.0, **kwargs)
    with zipfile.ZipFile(zip_path) as archive:
        weights = torch.load(io.BytesIO(archive.read("policy.pth")), map_location=device, weights_only=True)
    policy.load_state_dict(weights)
    policy.to(device)
    policy.set_training_mode(False)
    loaded = CardPolicy(policy, observation_space, action_space)
    for name, value in _decode(card.get("records", {"dict": {}})).items():
        if not name.startswith("gleam_"):
            raise ValueError(f"{path}: record {name!r} is not one of the package's (gleam_*)")
        setattr(loaded, name, value)
    return loaded


UNTRUSTED_WARNING = ("warning: {path} has no policy card, so stable-baselines3 loads it with cloudpickle, which runs "
                     "any code stored in the file; load only checkpoints you trust. --trust-checkpoint says you do "
                     "(and silences this); python -m gleam_ms.policies.policy_card {path} writes a card for it "
                     "(docs/security.md)")


def load_ppo(path: Union[str, Path], what: str, device: str = "cpu", trust_checkpoint: bool = False) -> Any:
    """A PPO checkpoint's model: from its card when it has one (:func:`load_with_card`), else by SB3's ``PPO.load``,
    which can run code stored in the file (a logged warning says so unless ``trust_checkpoint``). ``what`` names
    the expected checkpoint in the one-line error for a file ``PPO.load`` cannot read."""
    if card_path(path).exists():
        return load_with_card(path, device=device)
    from stable_baselines3 import PPO

    if not trust_checkpoint:
        log.warning(UNTRUSTED_WARNING.format(path=path))
    try:
        return PPO.load(path, device=device)
    except Exception as error:  # noqa: BLE001 - corrupt file, other algorithm, missing custom classes: one line
        raise ValueError(f"could not load {str(path)!r} as {what}: {type(error).__name__}: {error}") from error


def main(argv: Optional[Sequence[str]] = None) -> int:
    import argparse

    from gleam_ms.cli_errors import add_debug_flag

    parser = argparse.ArgumentParser(prog="python -m gleam_ms.policies.policy_card",
                                     description="Write the policy card of SB3 checkpoints you trust.")
    parser.add_argument("checkpoints", nargs="+", help="SB3 .zip files (each is loaded once with PPO.load)")
    args = add_debug_flag(parser).parse_args(argv)
    for path in args.checkpoints:
        print(write_card(path))
    return 0


if __name__ == "__main__":
    from gleam_ms.cli_errors import run_cli

    sys.exit(run_cli(main))
