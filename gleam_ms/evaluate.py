"""The benchmark evaluation: fixed shared start poses, per-episode metrics, result files, the paper's tables.

Protocol (paper Sec. 5 and the reference evaluation, ``docs/evaluation.md`` has the details):

* Scenes: a scene spec (``gleam_ms.scene_builders.catalog``), default ``procthor:test``; ``max_scenes`` keeps
  the first N.
* Starts: ``episodes_per_scene`` start poses per scene, drawn once from ``seed`` and the scene's start area
  (navigable cells eroded by the start margin) and shared by every method (``starts.json``).
* Budget: ``budget`` keyframes (= ``max_episode_steps``), collisions terminate, stagnation as the protocol says
  (off for gleam-ms and reference; ``config={"stagnation_keyframes": 10}`` ends an episode after 10 keyframes
  with < 1 point of coverage gain). Sensor noise and every other task value are ``config`` entries too.
* Metrics per episode: final 2D coverage (the reward's), 3D surface coverage, AUC (mean coverage over the
  budget, held after termination), Chamfer distance GT -> observed in 2D and 3D (metres), keyframes,
  trajectory length, collisions, rejected goals, wall time.

Outputs in ``out``: ``episodes.csv`` (one row per episode, appended and flushed as it goes), ``curves.csv``
(coverage after every keyframe), ``summary.json`` (means and std overall and per scene group),
``table.md`` (the paper's layout), ``starts.json``, ``config.json``. ``resume=True`` skips episodes already in
``episodes.csv``.

Command line: ``python -m gleam_ms.evaluate --policy fbe --scenes procthor:test --out results/fbe``;
``python -m gleam_ms.evaluate --compare results/random results/vacuum results/fbe`` prints the combined table.

The code lives in :mod:`gleam_ms.evaluation`, one module per job; this module is the stable import path and
the ``python -m`` entry point, re-exporting the names below.
"""

from __future__ import annotations

import sys

from gleam_ms.cli_errors import run_cli

# The public names outside __all__ (marked noqa: F401) stay importable from here for existing callers.
from gleam_ms.evaluation.cli import EvalCommand, main, parse_command  # noqa: F401
from gleam_ms.evaluation.environment import make_env_skipping_broken, make_eval_env  # noqa: F401
from gleam_ms.evaluation.episode_metrics import area_under_curve, episode_chamfer  # noqa: F401
from gleam_ms.evaluation.machine import machine_description  # noqa: F401
from gleam_ms.evaluation.result_files import EPISODE_FIELDS, read_curves, read_episodes  # noqa: F401
from gleam_ms.evaluation.runner import evaluate
from gleam_ms.evaluation.settings import PROTOCOL_KEYS, EvalSettings  # noqa: F401
from gleam_ms.evaluation.starts import STARTS_VERSION, StartPoses, episode_seed  # noqa: F401
from gleam_ms.evaluation.summary import SUMMARY_METRICS, summarize
from gleam_ms.evaluation.tables import compare_table, format_table, policy_label  # noqa: F401

__all__ = [
    "EPISODE_FIELDS",
    "SUMMARY_METRICS",
    "EvalSettings",
    "StartPoses",
    "area_under_curve",
    "compare_table",
    "evaluate",
    "format_table",
    "main",
    "read_episodes",
    "summarize",
]

if __name__ == "__main__":
    sys.exit(run_cli(main))
