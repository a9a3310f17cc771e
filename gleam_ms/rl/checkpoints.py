"""Atomic, resumable PPO checkpoints.

A checkpoint ``<dir>/step_<N>`` is three files, each written to a temporary name and moved into place
with ``os.replace`` (a crash never leaves a half-written file under the final name):

- ``step_<N>.zip``: ``model.save`` (policy weights, Adam state, ``num_timesteps``, ``_n_updates``,
  episode-info buffer; no VecNormalize, none is used);
- ``step_<N>.rng.pt``: the trainer's torch / numpy / Python RNG states;
- ``step_<N>.json``: the training arguments, ``num_timesteps``, file names, time; written last.

``<dir>/latest.json`` (also atomic) names the newest one. :func:`resolve_checkpoint` accepts the zip,
the json or the directory.

What a resume restores exactly: weights, optimizer moments, step counters, the RNG streams of the
training process (action sampling, minibatch shuffling). What it cannot: the environments' state in
the middle of an episode and their RNGs (they live in other processes / the simulator); the envs are
reset on resume, so episodes in progress at the checkpoint are dropped.
"""

from __future__ import annotations

import json
import random
import time
from pathlib import Path
from typing import Any, Optional, Union

import numpy as np
import torch

from gleam_ms.core.atomic import atomic_path

__all__ = ["save_checkpoint", "resolve_checkpoint", "load_checkpoint", "load_rng_state", "restore_rng_state", "rng_state",
           "CheckpointError", "export_policy"]


class CheckpointError(ValueError):
    """A checkpoint is missing, incomplete or does not fit the environment."""


def rng_state() -> dict[str, Any]:
    """The trainer's RNG states in types ``torch.load(weights_only=True)`` reads back (tensors, tuples, numbers):
    a resume unpickles no code."""
    name, keys, position, has_gauss, cached = np.random.get_state()
    return {"torch": torch.get_rng_state(),
            "numpy": (name, torch.from_numpy(np.asarray(keys, np.int64)), int(position), int(has_gauss),
                      float(cached)),
            "python": random.getstate(),
            "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None}


def restore_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    name, keys, position, has_gauss, cached = state["numpy"]
    np.random.set_state((name, np.asarray(keys, np.int64).astype(np.uint32), position, has_gauss, cached))
    random.setstate(state["python"])
    if state.get("cuda") is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def load_rng_state(path: Path) -> dict[str, Any]:
    """A saved :func:`rng_state`, read with ``weights_only=True`` (no code runs); one line for a file that is not."""
    try:
        return torch.load(path, weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unreadable or unsafe file gets the same one line
        raise CheckpointError(f"{str(path)!r} is not an RNG state this version reads without unpickling code "
                              f"({type(err).__name__}); delete it to resume without restoring the RNG streams") from None


def _atomic_write_json(path: Path, data: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, default=str))


def save_checkpoint(model, directory: Union[str, Path], args: Optional[dict] = None, name: Optional[str] = None,
                    extra: Optional[dict] = None) -> Path:
    """Save ``model`` (an SB3 algorithm) atomically; return the zip's path."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    name = name or f"step_{model.num_timesteps:010d}"
    zip_path = directory / f"{name}.zip"
    with atomic_path(zip_path) as tmp:  # the temporary name ends with .zip, so SB3 does not append one
        model.save(tmp)
    rng_path = directory / f"{name}.rng.pt"
    with atomic_path(rng_path) as tmp:
        torch.save(rng_state(), tmp)
    meta = {"num_timesteps": int(model.num_timesteps), "n_updates": int(getattr(model, "_n_updates", 0)),
            "model": zip_path.name, "rng": rng_path.name, "saved_at": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "args": args or {}, **(extra or {})}
    _atomic_write_json(directory / f"{name}.json", meta)
    _atomic_write_json(directory / "latest.json", {**meta, "json": f"{name}.json"})
    return zip_path


def resolve_checkpoint(path: Union[str, Path]) -> tuple[Path, dict]:
    """Find the model zip and its metadata from a zip, a json or a checkpoint directory."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"checkpoint {str(path)!r} does not exist")
    if path.is_dir():
        latest = path / "latest.json"
        if not latest.exists():
            zips = sorted(path.glob("step_*.zip"))
            if not zips:
                raise CheckpointError(f"{str(path)!r} holds no checkpoint (no latest.json, no step_*.zip)")
            path = zips[-1]
        else:
            path = latest
    if path.suffix == ".json":
        meta = json.loads(path.read_text())
        zip_path = path.parent / meta["model"]
    else:
        zip_path = path
        side = path.with_suffix(".json")
        meta = json.loads(side.read_text()) if side.exists() else {}
    if not zip_path.exists():
        raise CheckpointError(f"checkpoint model {str(zip_path)!r} is missing")
    meta.setdefault("rng", zip_path.with_suffix(".rng.pt").name)
    return zip_path, meta


def load_checkpoint(path: Union[str, Path], env=None, device: str = "auto", restore_rng: bool = True,
                    custom_objects: Optional[dict] = None):
    """``PPO.load`` with clear errors; optionally restore the trainer RNG states saved with it.

    Returns ``(model, meta)``. Raises :class:`CheckpointError` when the file is missing or its
    observation / action space differs from ``env``'s.
    """
    from stable_baselines3 import PPO

    zip_path, meta = resolve_checkpoint(path)
    try:
        model = PPO.load(zip_path, env=env, device=device, custom_objects=custom_objects)
    except ValueError as err:
        if "spaces do not match" in str(err) or "space" in str(err).lower():
            raise CheckpointError(f"checkpoint {str(zip_path)!r} does not fit this environment: {err}. It was "
                                  "trained with a different observation/action space (map size, pose-history "
                                  "length or action space); train a new model or use matching env options.") from err
        raise
    rng_path = zip_path.parent / meta["rng"]
    if restore_rng and rng_path.exists():
        restore_rng_state(load_rng_state(rng_path))
    return model, meta


def export_policy(path: Union[str, Path], out_path: Union[str, Path]) -> Path:
    """Write a small inference copy of a checkpoint: same SB3 zip format (``PPO.load`` works), with the
    Adam moments dropped (about a third of the size). Use the full checkpoint to continue training."""
    from stable_baselines3 import PPO

    zip_path, _ = resolve_checkpoint(path)
    model = PPO.load(zip_path, device="cpu")
    optimizer = model.policy.optimizer
    model.policy.optimizer = type(optimizer)(model.policy.parameters(), **optimizer.defaults)
    out_path = Path(out_path)
    with atomic_path(out_path) as tmp:
        model.save(tmp)
    return out_path
