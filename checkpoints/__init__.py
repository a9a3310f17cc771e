"""The shipped weights (installed as ``gleam_ms.checkpoints``, package data), by name.

>>> from stable_baselines3 import PPO
>>> from gleam_ms import checkpoints
>>> model = PPO.load(checkpoints.path("gleam"), device="cpu")

:data:`SHIPPED` is the one place that says which file each name means; ``--policy NAME`` of the evaluator
and :func:`path` read it. ``gleam`` is the recommended GLEAM policy (it will move to newer files).
MODEL_CARD.md in this folder describes every file.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["DIR", "SHIPPED", "path", "resolve_recorded"]

DIR = Path(__file__).resolve().parent
"""The folder holding the files (inside the installed package, or ``checkpoints/`` of a checkout)."""

SHIPPED = {
    "gleam": "gleam_ppo_cell_paper3d_cpu.zip",
    "gleam_2d": "gleam_ppo_cell_diverse_cpu.zip",
    "gleam_cell": "gleam_ppo_cell_cpu.zip",
    "gleam_bc": "gleam_ppo_cell_bc_cpu.zip",
    "ans": "ans_cpu.pt",
    "occant": "occant_cpu.pt",
    "occant_anticipation": "occant_anticipation_cpu.pt",
    "upen": "upen_ensemble_cpu.pt",
    "anm": "anm_cpu.json",
}
"""Name -> file name in :data:`DIR`."""


def path(name: str) -> str:
    """The path of the shipped file called ``name`` (a key of :data:`SHIPPED`), for ``PPO.load`` and friends."""
    if name not in SHIPPED:
        raise ValueError(f"no shipped checkpoint {name!r}; choose one of {sorted(SHIPPED)}")
    return str(DIR / SHIPPED[name])


def resolve_recorded(recorded: str) -> Path:
    """A weights path a checkpoint recorded: absolute as is; ``checkpoints/FILE`` (as the repository names the
    shipped files) is the shipped ``FILE``; any other relative path is relative to the working folder."""
    recorded_path = Path(recorded).expanduser()
    if recorded_path.is_absolute():
        return recorded_path
    if len(recorded_path.parts) == 2 and recorded_path.parts[0] == "checkpoints" and (DIR / recorded_path.name).is_file():
        return DIR / recorded_path.name
    return Path.cwd() / recorded_path
