"""The benchmark evaluation: fixed shared start poses, per-episode metrics, result files, the paper's tables.

Protocol (paper Sec. 5 and the reference evaluation, ``docs/evaluation.md`` has the details):

* Scenes: a scene spec (``gleam_ms.scene_builders.catalog``), default ``procthor:test``; ``max_scenes`` keeps
  the first N.
* Starts: ``episodes_per_scene`` start poses per scene, drawn once from ``seed`` and the scene's start area
  (navigable cells eroded by the start margin) and shared by every method (``starts.json``).
* Budget: ``budget`` keyframes (= ``max_episode_steps``), collisions terminate, stagnation off by default
  (the reference evaluation has none; ``stagnation=True`` ends an episode after 10 keyframes with < 1 point
  of coverage gain).
* Metrics per episode: final 2D coverage (the reward's), 3D surface coverage, AUC (mean coverage over the
  budget, held after termination), Chamfer distance GT -> observed in 2D and 3D (metres), keyframes,
  trajectory length, collisions, rejected goals, wall time.

Outputs in ``out``: ``episodes.csv`` (one row per episode, appended and flushed as it goes), ``curves.csv``
(coverage after every keyframe), ``summary.json`` (means and std overall and per scene group),
``table.md`` (the paper's layout), ``starts.json``, ``config.json``. ``resume=True`` skips episodes already in
``episodes.csv``.

Command line: ``python -m gleam_ms.evaluate --policy fbe --scenes procthor:test --out results/fbe``;
``python -m gleam_ms.evaluate --compare results/random results/vacuum results/fbe`` prints the combined table.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import platform
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Optional, Sequence

import numpy as np
import torch

from gleam_ms.atomic import atomic_path
from gleam_ms.metrics import auc as metrics_auc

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

EPISODE_FIELDS = (
    "policy", "scene", "group", "scene_index", "episode", "episode_seed", "start_x", "start_y", "start_yaw",
    "coverage", "coverage_3d", "auc", "chamfer", "chamfer_3d", "keyframes", "trajectory_length", "collisions",
    "rejected_goals", "success", "end_reason", "wall_time_s",
)
"""Columns of ``episodes.csv``, in order (documented in docs/evaluation.md; append new ones at the end)."""

SUMMARY_METRICS = ("coverage", "coverage_3d", "auc", "chamfer", "chamfer_3d", "keyframes", "trajectory_length",
                   "collisions", "rejected_goals", "success", "wall_time_s")
"""Per-episode numbers averaged in ``summary.json``."""

PROTOCOL_KEYS = ("policy", "scenes", "budget", "seed", "pose_noise", "pose_noise_mode", "depth_noise", "stagnation",
                 "stagnation_keyframes", "control_mode", "config", "stochastic")
_PROTOCOL_ADDED_LATER = {"stochastic": False}
"""Keys that older result folders lack, with the value they were evaluated with."""
"""Settings that define the results; ``resume`` refuses a folder written with different ones (the number of
scenes and episodes per scene may grow: the extra episodes are simply added)."""

STARTS_VERSION = 1


# ---------------------------------------------------------------------------------------------------------------
# settings
# ---------------------------------------------------------------------------------------------------------------


@dataclass
class EvalSettings:
    """Everything one evaluation run needs (the command line maps onto these fields one to one)."""

    policy: str = "fbe"
    """"random", "vacuum", "fbe" or the path of an SB3 ``.zip``."""
    scenes: str = "procthor:test"
    """Scene spec (see ``gleam_ms.scene_builders.catalog``)."""
    episodes_per_scene: int = 10
    budget: int = 50
    """Keyframe budget per episode (``max_episode_steps``)."""
    max_scenes: Optional[int] = None
    """Keep only the first N scenes of the spec."""
    seed: int = 0
    """Seed of the start poses, the policies' draws and the sensor noise."""
    out: str = "results/eval"
    num_envs: int = 1
    """Parallel envs; the CPU backend supports only 1."""
    starts: Optional[str] = None
    """A ``starts.json`` to reuse (e.g. another method's), instead of drawing from ``seed``."""
    resume: bool = False
    pose_noise: float = 0.0
    """Standard deviation (m) of the Gaussian pose noise (ExploreConfig.pose_noise_std_m)."""
    pose_noise_mode: str = "cumulative"
    depth_noise: float = 0.0
    """Standard deviation (m) of the Gaussian depth noise (ExploreConfig.depth_noise_std_m)."""
    stagnation: bool = False
    stagnation_keyframes: int = 10
    control_mode: str = "goal_se2"
    device: str = "auto"
    """"cpu", "gpu" or "auto" (gpu when CUDA is available)."""
    config: dict = field(default_factory=dict)
    """Extra ExploreConfig overrides (e.g. {"camera_height": 32})."""
    progress: bool = True
    stochastic: bool = False
    """Trained (SB3) policies sample their actions instead of acting with the mean (no effect on baselines)."""
    skip_failed_episodes: bool = True
    """An episode whose env step raises is reported (stderr, ``summary.json["failed_episodes"]``) and left
    out instead of ending the run; ``--resume`` retries it. False: the exception propagates."""

    def validate(self) -> None:
        if self.episodes_per_scene < 1:
            raise ValueError(f"episodes_per_scene must be >= 1, got {self.episodes_per_scene}")
        if self.budget < 1:
            raise ValueError(f"budget must be >= 1, got {self.budget}")
        if self.max_scenes is not None and self.max_scenes < 1:
            raise ValueError(f"max_scenes must be >= 1, got {self.max_scenes}")
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {self.num_envs}")
        if self.pose_noise < 0 or self.depth_noise < 0:
            raise ValueError("noise standard deviations must be >= 0")
        if self.pose_noise_mode not in ("cumulative", "per-step"):
            raise ValueError(f"pose_noise_mode must be 'cumulative' or 'per-step', got {self.pose_noise_mode!r}")
        if self.device not in ("auto", "cpu", "gpu"):
            raise ValueError(f"device must be 'auto', 'cpu' or 'gpu', got {self.device!r}")

    def resolved_device(self) -> str:
        if self.device == "auto":
            return "gpu" if torch.cuda.is_available() else "cpu"
        return self.device

    def protocol(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: d[k] for k in PROTOCOL_KEYS}

    def describe(self) -> dict:
        """The protocol plus the size of the evaluated set (for result files)."""
        return dict(self.protocol(), episodes_per_scene=self.episodes_per_scene, max_scenes=self.max_scenes)

    def env_config(self) -> dict:
        """ExploreConfig overrides for this evaluation."""
        cfg = dict(self.config)
        cfg.update(pose_noise_std_m=float(self.pose_noise), pose_noise_mode=self.pose_noise_mode,
                   depth_noise_std_m=float(self.depth_noise),
                   stagnation_keyframes=int(self.stagnation_keyframes) if self.stagnation else None,
                   scene_update_prob=0.0)  # the evaluator picks the scenes itself
        return cfg


# ---------------------------------------------------------------------------------------------------------------
# metrics of one episode
# ---------------------------------------------------------------------------------------------------------------


def area_under_curve(curve: Sequence[float], budget: int) -> float:
    """AUC: mean coverage over the ``budget`` keyframes after the start, the curve held after it ends.

    ``curve[k]`` is the coverage after k steps (``curve[0]`` after the start keyframe). The mean runs over
    ``curve[1 .. budget]``; a curve shorter than that (an episode that ended early) is extended with its last
    value. This is the reference's ``(1/50) sum_k (50 - k) delta_k`` up to the index shift of its start
    keyframe (ours is an extra, free observation: the budget counts steps). Uses ``gleam_ms.metrics.auc``
    so the benchmark and the training monitor agree.
    """
    values = np.asarray(curve, np.float64)
    if values.size == 0:
        raise ValueError("empty coverage curve")
    held = np.full(budget + 1, values[-1])
    held[: min(len(values), budget + 1)] = values[: budget + 1]
    return float(metrics_auc(torch.as_tensor(held[1:], dtype=torch.float64)[None], budget=budget)[0])


def _chamfer(reference: torch.Tensor, observed: torch.Tensor, kd_tree_above_pairs: int = 50_000_000) -> float:
    """Mono-directional Chamfer distance reference -> observed (mean nearest-neighbour distance, metres).

    :func:`gleam_ms.metrics.chamfer_distance` (brute force, chunked) for small sets; for large ones (3D:
    100k GT points x tens of thousands of voxels) the same exact quantity from a KD-tree, which is
    seconds faster per episode on a CPU. NaN when nothing was observed (the reference code crashes there).
    """
    if reference.shape[0] == 0 or observed.shape[0] == 0:
        return float("nan")
    if reference.shape[0] * observed.shape[0] <= kd_tree_above_pairs:
        from gleam_ms.metrics import chamfer_distance

        return float(chamfer_distance(reference.float(), observed.float().to(reference.device)))
    from scipy.spatial import cKDTree

    tree = cKDTree(observed.detach().cpu().double().numpy())
    distances, _ = tree.query(reference.detach().cpu().double().numpy(), k=1)
    return float(distances.mean())


def episode_chamfer(env: Any, b: int) -> tuple[float, float]:
    """(2D, 3D) Chamfer distances of env ``b``'s current maps (metres).

    2D: GT layout cell centres -> centres of the cells the agent's map holds as occupied.
    3D: GT surface points -> centres of the voxels the agent has observed.
    """
    from gleam_ms.constants import OCCUPIED

    cell = env.cfg.map_cell_size_m
    origin = env.gt.origin_xy[b]
    layout = torch.nonzero(env.gt.layout[b]).float()
    occupied = torch.nonzero(env.map_state()[b] == OCCUPIED).float()
    cd_2d = _chamfer(origin + (layout + 0.5) * cell, origin + (occupied + 0.5) * cell)
    coverage3d = env.surface_coverage
    try:
        gt_points = coverage3d.surface_points(b)
        seen = coverage3d.observed_voxel_centres(b)
    except AttributeError:  # pragma: no cover - depends on the metrics module's API
        return cd_2d, float("nan")
    cd_3d = _chamfer(gt_points, seen)
    return cd_2d, cd_3d


# ---------------------------------------------------------------------------------------------------------------
# start poses
# ---------------------------------------------------------------------------------------------------------------


class StartPoses:
    """Start poses per scene name: ``{scene: [[x, y, yaw], ...]}``, drawn once and shared by all methods."""

    def __init__(self, seed: int, poses: Optional[dict[str, list[list[float]]]] = None,
                 source: Optional[str] = None) -> None:
        self.seed = int(seed)
        self.poses: dict[str, list[list[float]]] = dict(poses or {})
        self.source = source

    @classmethod
    def load(cls, path: str | os.PathLike) -> "StartPoses":
        with open(path) as f:
            data = json.load(f)
        if data.get("version") != STARTS_VERSION or "scenes" not in data:
            raise ValueError(f"{path}: not a gleam_ms starts file (version {STARTS_VERSION} with a 'scenes' key)")
        return cls(int(data.get("seed", 0)), {k: [list(map(float, p)) for p in v] for k, v in data["scenes"].items()},
                   source=str(path))

    def save(self, path: str | os.PathLike) -> None:
        _write_json_atomic(path, {"version": STARTS_VERSION, "seed": self.seed,
                                  "format": "scene name -> list of [x_m, y_m, yaw_rad] in the scene's world frame",
                                  "scenes": self.poses})

    def get(self, scene: str, count: int) -> Optional[np.ndarray]:
        """(count, 3) poses of ``scene``, or None when it has fewer (or none) yet."""
        poses = self.poses.get(scene)
        if poses is None or len(poses) < count:
            return None
        return np.asarray(poses[:count], np.float64).reshape(-1, 3)

    def draw(self, scene: str, count: int, start_cells: np.ndarray, origin_xy: np.ndarray,
             cell_size_m: float) -> np.ndarray:
        """Poses for episodes ``0 .. count-1`` of ``scene`` from its start cells (N, 2); keeps those it has.

        Episode ``e``'s pose depends only on (seed, scene, e): a later run with more episodes per scene
        extends the list without changing the first poses.
        """
        if len(start_cells) == 0:
            raise ValueError(f"scene {scene!r} has no start area")
        poses = list(self.poses.get(scene, []))[:count]
        for e in range(len(poses), count):
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, zlib.crc32(scene.encode()), e]))
            cell = start_cells[rng.integers(0, len(start_cells))].astype(np.float64)
            xy = origin_xy + (cell + 0.25 + 0.5 * rng.random(2)) * cell_size_m
            yaw = rng.uniform(-math.pi, math.pi)
            poses.append([round(float(xy[0]), 6), round(float(xy[1]), 6), round(float(yaw), 6)])
        self.poses[scene] = poses + self.poses.get(scene, [])[count:]
        return np.asarray(poses, np.float64)


def episode_seed(seed: int, scene: str, episode: int) -> int:
    """Seed of one episode's random draws (policy, noise): independent of the order episodes run in."""
    return int(np.random.SeedSequence([int(seed), zlib.crc32(scene.encode()), int(episode)]).generate_state(1)[0])


# ---------------------------------------------------------------------------------------------------------------
# result files
# ---------------------------------------------------------------------------------------------------------------


def _write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=_json_default) + "\n")


def _write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def _json_default(value: Any) -> Any:
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _parse_row(row: dict) -> Optional[dict]:
    """A CSV row with numeric fields converted, or None when it is incomplete (a crash mid-write)."""
    if row is None or any(row.get(k) in (None, "") and k not in ("end_reason",) for k in EPISODE_FIELDS):
        return None
    out: dict[str, Any] = dict(row)
    try:
        for key in ("scene_index", "episode", "episode_seed", "keyframes", "collisions", "rejected_goals"):
            out[key] = int(float(row[key]))
        for key in ("start_x", "start_y", "start_yaw", "coverage", "coverage_3d", "auc", "chamfer", "chamfer_3d",
                    "trajectory_length", "wall_time_s"):
            out[key] = float(row[key])
        out["success"] = str(row["success"]).strip().lower() in ("1", "true")
    except (TypeError, ValueError):
        return None
    return out


def read_episodes(path: str | os.PathLike) -> list[dict]:
    """Rows of an ``episodes.csv`` (numbers parsed); incomplete rows (an interrupted write) are dropped."""
    path = Path(path)
    if not path.exists():
        return []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        rows = [_parse_row(r) for r in reader]
    return [r for r in rows if r is not None]


def read_curves(path: str | os.PathLike) -> dict[tuple[str, int], np.ndarray]:
    """``curves.csv`` as {(scene, episode): coverage after each keyframe}; incomplete rows dropped."""
    path = Path(path)
    out: dict[tuple[str, int], np.ndarray] = {}
    if not path.exists():
        return out
    with open(path, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            return out
        width = len(header)
        for row in reader:
            if len(row) != width:
                continue
            try:
                out[(row[1], int(row[2]))] = np.asarray([float(v) for v in row[3:]], np.float64)
            except ValueError:
                continue
    return out


class _AppendCsv:
    """A CSV file that gets one row at a time, flushed and synced, header written once."""

    def __init__(self, path: Path, header: Sequence[str]) -> None:
        self.path, self.header = path, list(header)
        new = not path.exists() or path.stat().st_size == 0
        self.file = open(path, "a", newline="")
        self.writer = csv.writer(self.file)
        if new:
            self.writer.writerow(self.header)
            self._sync()

    def write(self, values: Sequence[Any]) -> None:
        self.writer.writerow(values)
        self._sync()

    def _sync(self) -> None:
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        self.file.close()


def _rewrite_clean(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """Rewrite a CSV without its broken rows (atomic), so appends start on a clean line."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        for row in rows:
            writer.writerow(row)


def _format_number(value: Any) -> Any:
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else "nan"
    return value


# ---------------------------------------------------------------------------------------------------------------
# summaries and tables
# ---------------------------------------------------------------------------------------------------------------


def _stats(values: Sequence[float]) -> dict:
    arr = np.asarray([v for v in values], np.float64)
    finite = arr[np.isfinite(arr)]
    return {"mean": float(finite.mean()) if len(finite) else float("nan"),
            "std": float(finite.std()) if len(finite) else float("nan"),
            "n": int(len(finite))}


def summarize(rows: Sequence[dict]) -> dict:
    """Means and standard deviations over episodes, overall and per scene group.

    Returns ``{"overall": {metric: {"mean", "std", "n"}}, "groups": {group: {...}}, "num_episodes",
    "num_scenes", "scenes_per_group"}``. NaNs (e.g. a Chamfer distance with nothing observed) are left out
    of the mean and ``n`` says how many values counted.
    """
    def block(subset: Sequence[dict]) -> dict:
        return {m: _stats([float(r[m]) for r in subset]) for m in SUMMARY_METRICS}

    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(r["group"], []).append(r)
    return {
        "num_episodes": len(rows),
        "num_scenes": len({r["scene"] for r in rows}),
        "overall": block(rows),
        "groups": {g: block(v) for g, v in groups.items()},
        "scenes_per_group": {g: len({r["scene"] for r in v}) for g, v in groups.items()},
    }


def _pct(stat: dict) -> str:
    return "-" if not math.isfinite(stat["mean"]) else f"{100 * stat['mean']:.2f}%"


def _metres(stat: dict) -> str:
    return "-" if not math.isfinite(stat["mean"]) else f"{stat['mean']:.2f}m"


def _plain(stat: dict, digits: int = 2) -> str:
    return "-" if not math.isfinite(stat["mean"]) else f"{stat['mean']:.{digits}f}"


def format_table(summaries: Sequence[tuple[str, dict]]) -> str:
    """Markdown tables laid out like the paper's main table (and its keyframes table) for named summaries.

    Columns: Overall, then each scene group (in the order the scene spec lists them), each with Cov. / AUC / CD (2D Chamfer, metres). A
    second table adds 3D coverage, 3D Chamfer, keyframes, trajectory length, collisions and wall time.
    """
    groups = list(dict.fromkeys(g for _, s in summaries for g in s.get("groups", {})))  # order of first appearance
    blocks = [("Overall", None)] + [(g, g) for g in groups]
    head = ["Exploration policy"]
    for label, _ in blocks:
        head += [f"{label} Cov. ↑", f"{label} AUC ↑", f"{label} CD ↓"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, s in summaries:
        cells = [name]
        for _, g in blocks:
            part = s["overall"] if g is None else s.get("groups", {}).get(g)
            if part is None:
                cells += ["-", "-", "-"]
            else:
                cells += [_pct(part["coverage"]), _pct(part["auc"]), _metres(part["chamfer"])]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    head2 = ["Exploration policy", "Episodes", "Cov. ↑", "Cov. 3D ↑", "CD 3D ↓", "#Keyframes", "Traj. length",
             "Collisions / ep.", "Success", "Wall time / ep."]
    lines += ["| " + " | ".join(head2) + " |", "|" + "---|" * len(head2)]
    for name, s in summaries:
        o = s["overall"]
        lines.append("| " + " | ".join([
            name, str(s.get("num_episodes", "-")), _pct(o["coverage"]), _pct(o["coverage_3d"]),
            _metres(o["chamfer_3d"]),
            _plain(o["keyframes"]), _metres(o["trajectory_length"]), _plain(o["collisions"]), _pct(o["success"]),
            f"{_plain(o['wall_time_s'], 1)} s"]) + " |")
    return "\n".join(lines) + "\n"


def _settings_line(settings: dict) -> str:
    noise = []
    if settings.get("pose_noise"):
        noise.append(f"pose noise std {settings['pose_noise']} m ({settings.get('pose_noise_mode')})")
    if settings.get("depth_noise"):
        noise.append(f"depth noise std {settings['depth_noise']} m")
    return (f"scenes `{settings.get('scenes')}`"
            + (f" (first {settings['max_scenes']})" if settings.get("max_scenes") else "")
            + f", {settings.get('episodes_per_scene')} episodes/scene, budget {settings.get('budget')} keyframes, "
            f"seed {settings.get('seed')}, stagnation {'on' if settings.get('stagnation') else 'off'}"
            + (", " + ", ".join(noise) if noise else ", no sensor noise"))


def compare_table(dirs: Sequence[str | os.PathLike], names: Optional[Sequence[str]] = None) -> str:
    """The combined table of several result folders (each with a ``summary.json``)."""
    summaries = []
    for i, d in enumerate(dirs):
        path = Path(d) / "summary.json"
        if not path.exists():
            raise FileNotFoundError(f"{path} does not exist: run gleam_ms.evaluate with --out {d} first")
        with open(path) as f:
            s = json.load(f)
        label = names[i] if names else s.get("policy_label") or s.get("settings", {}).get("policy") or Path(d).name
        summaries.append((label, s))
    settings = {json.dumps({k: v for k, v in s.get("settings", {}).items() if k not in ("policy", "config")},
                           sort_keys=True) for _, s in summaries}
    header = ""
    if len(settings) == 1:
        header = "Settings: " + _settings_line(summaries[0][1].get("settings", {})) + ".\n\n"
    else:
        header = "Note: the folders were evaluated with different settings.\n\n"
    return header + format_table(summaries)


def machine_description() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "no GPU"
    return (f"{cpu}, {os.cpu_count()} logical cores, {gpu}, torch {torch.__version__}, "
            f"python {platform.python_version()}")


# ---------------------------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------------------------


def make_eval_env(settings: EvalSettings, scenes: Any = None):
    """The env for an evaluation (obs_mode state_dict, no random scene switches, noise and budget set).

    ``scenes`` (a spec or a list of SceneSource) overrides ``settings.scenes`` as the env's scene pool.
    """
    import gymnasium as gym

    import gleam_ms

    device = settings.resolved_device()
    if device == "cpu" and settings.num_envs != 1:
        raise ValueError(f"the CPU backend runs one env only; got num_envs={settings.num_envs} "
                         "(use --device gpu for parallel envs)")
    backend = dict(sim_backend="cpu", render_backend="cpu") if device == "cpu" else \
        dict(sim_backend="gpu", render_backend="gpu")
    return gym.make(gleam_ms.ENV_ID, num_envs=settings.num_envs, obs_mode="state_dict",
                    control_mode=settings.control_mode, scenes=settings.scenes if scenes is None else scenes,
                    max_episode_steps=settings.budget,
                    config=settings.env_config(), **backend)


@dataclass
class _Episode:
    scene_index: int
    """Index in the scene spec (reported)."""
    pool_index: int
    """Index in the env's scene pool (``build_config_idxs``)."""
    scene: str
    group: str
    episode: int


def _check_resume(out: Path, settings: EvalSettings) -> None:
    config_path = out / "config.json"
    existing = read_episodes(out / "episodes.csv")
    if not settings.resume:
        if existing:
            raise FileExistsError(f"{out} already holds {len(existing)} evaluated episodes; pass --resume to continue "
                                  "them or choose another --out")
        return
    if config_path.exists():
        with open(config_path) as f:
            previous = json.load(f).get("protocol", {})
        now = json.loads(json.dumps(settings.protocol()))
        before = {k: previous.get(k, _PROTOCOL_ADDED_LATER.get(k)) for k in now}
        diff = {k: (before[k], now[k]) for k in now if before[k] != now[k]}
        if diff:
            raise ValueError(f"{out} was written with other settings {diff} (before, now); resume with the same "
                             "settings or choose another --out")


def evaluate(settings: EvalSettings, policy: Any = None, env: Any = None) -> dict:
    """Run the evaluation ``settings`` describe and return the summary (also written to ``out``).

    Args:
        settings: what to run.
        policy: an :class:`~gleam_ms.policies.ExplorationPolicy` to evaluate instead of loading
            ``settings.policy`` (whose name is still written to the results).
        env: an existing ``GLEAM-Explore-v0`` env to reuse (tests, notebooks); it must have been made with
            ``scene_update_prob=0`` and the noise / stagnation settings of ``settings``, its scene pool is
            the one evaluated (``settings.scenes`` only labels the results), and it is left open.
    """
    from gleam_ms.policies import load_policy
    from gleam_ms.scene_builders.catalog import resolve_scenes

    settings.validate()
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    _check_resume(out, settings)

    own_env = env is None
    if env is not None:
        _check_env_matches(env.unwrapped, settings)
        sources = list(env.unwrapped.scene_sources)
    else:
        sources = resolve_scenes(settings.scenes)
    if settings.max_scenes is not None:
        sources = sources[: settings.max_scenes]
    if not sources:
        raise ValueError(f"scene spec {settings.scenes!r} selects no scenes")

    # Start poses: --starts, else those of a previous run in this folder, else drawn now from the seed.
    starts_path = out / "starts.json"
    if settings.starts:
        starts = StartPoses.load(settings.starts)
    elif starts_path.exists() and settings.resume:
        starts = StartPoses.load(starts_path)
    else:
        starts = StartPoses(settings.seed)

    episodes_csv, curves_csv = out / "episodes.csv", out / "curves.csv"
    rows = read_episodes(episodes_csv) if settings.resume else []
    done = {(r["scene"], r["episode"]) for r in rows}
    curves = {k: v for k, v in read_curves(curves_csv).items() if k in done} if settings.resume else {}
    curve_header = ["policy", "scene", "episode"] + [f"k{k}" for k in range(settings.budget + 1)]
    if settings.resume:  # drop a half-written last line before appending
        _rewrite_clean(episodes_csv, EPISODE_FIELDS, ([_format_number(r[k]) for k in EPISODE_FIELDS] for r in rows))
        _rewrite_clean(curves_csv, curve_header,
                       ([settings.policy, s, e] + [f"{v:.6g}" for v in c] for (s, e), c in curves.items()))
    else:
        for p in (episodes_csv, curves_csv):
            if p.exists():
                p.unlink()
    failed: dict[str, str] = {}
    failed_episodes: dict[str, str] = {}
    config_record = {"protocol": settings.protocol(), "settings": dataclasses.asdict(settings),
                     "machine": machine_description(), "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                     "command": " ".join(sys.argv)}
    _write_json_atomic(out / "config.json", config_record)

    todo = [_Episode(i, i, s.name, s.group, e) for i, s in enumerate(sources)
            for e in range(settings.episodes_per_scene) if (s.name, e) not in done]
    episode_writer = _AppendCsv(episodes_csv, EPISODE_FIELDS)
    curve_writer = _AppendCsv(curves_csv, curve_header)

    def write_outputs() -> dict:
        summary = summarize(rows) if rows else {"num_episodes": 0, "num_scenes": 0, "overall": {}, "groups": {}}
        summary.update(policy=settings.policy, policy_label=_policy_label(settings.policy, settings.stochastic),
                       settings=settings.describe(), failed_scenes=failed, failed_episodes=failed_episodes,
                       machine=config_record["machine"], scenes_requested=len(sources),
                       complete=not todo_left() and not failed_episodes)
        _write_json_atomic(out / "summary.json", summary)
        if rows:
            _write_text_atomic(out / "table.md", "Settings: " + _settings_line(settings.describe()) + ".\n\n"
                               + format_table([(_policy_label(settings.policy, settings.stochastic), summary)]))
        return summary

    remaining = {"count": len(todo)}

    def todo_left() -> bool:
        return remaining["count"] > 0

    progress = None
    if settings.progress:
        from tqdm.auto import tqdm

        progress = tqdm(total=len(todo), desc=f"eval {_policy_label(settings.policy)}", unit="ep", dynamic_ncols=True)

    policy_obj = policy
    pool = list(sources)
    try:
        queue = list(todo)
        if queue and env is None:
            env, pool = _make_env_skipping_broken(settings, sources, failed)
            names = {src.name: k for k, src in enumerate(pool)}
            dropped = [ep for ep in queue if ep.scene not in names]
            queue = [dataclasses.replace(ep, pool_index=names[ep.scene]) for ep in queue if ep.scene in names]
            remaining["count"] -= len(dropped)
            if progress is not None and dropped:
                progress.update(len(dropped))
        if queue:
            base = env.unwrapped
            if policy_obj is None:
                policy_obj = load_policy(settings.policy, base, seed=settings.seed,
                                         deterministic=not settings.stochastic)
        current_scenes: Optional[list[int]] = None
        while queue:
            n_envs = base.num_envs
            batch = queue[:n_envs]
            queue = queue[n_envs:]
            real = len(batch)
            padded = batch + [batch[-1]] * (n_envs - real)
            scene_idxs = [ep.pool_index for ep in padded]
            if scene_idxs != current_scenes:
                try:
                    env.reset(seed=settings.seed, options={"reconfigure": True, "build_config_idxs": scene_idxs})
                    current_scenes = scene_idxs
                except Exception as error:  # a scene that fails to build: report it, skip its episodes
                    current_scenes = None  # the next batch rebuilds whatever is left
                    bad = _find_failing_scenes(base.gt_config, {ep.pool_index for ep in batch}, pool, failed, error)
                    if not bad:  # every scene loads on its own: not a scene problem
                        raise
                    skipped = [ep for ep in batch + queue if ep.pool_index in bad]
                    queue = [ep for ep in batch + queue if ep.pool_index not in bad]
                    remaining["count"] -= len(skipped)
                    if progress is not None:
                        progress.update(len(skipped))
                    write_outputs()
                    continue
            poses = []
            for b, ep in enumerate(padded):
                pose = starts.get(ep.scene, settings.episodes_per_scene)
                if pose is None:
                    if settings.starts and ep.scene in starts.poses:
                        raise ValueError(f"{settings.starts} has {len(starts.poses[ep.scene])} start poses for "
                                         f"{ep.scene!r}, {settings.episodes_per_scene} episodes were asked for")
                    if settings.starts:
                        print(f"[gleam_ms.evaluate] {settings.starts} has no start poses for {ep.scene}; drawing "
                              f"them from seed {starts.seed}", file=sys.stderr)
                    counts = int(base.gt.start_counts[b])
                    pose = starts.draw(ep.scene, settings.episodes_per_scene,
                                       base.gt.start_cells[b, :counts].cpu().numpy(),
                                       base.gt.origin_xy[b].cpu().numpy().astype(np.float64),
                                       base.cfg.map_cell_size_m)
                    starts.save(starts_path)
                poses.append(pose[ep.episode])
            if settings.starts:
                starts.save(starts_path)  # the folder always records the poses it used
            seeds = [episode_seed(settings.seed, ep.scene, ep.episode) for ep in padded]
            t0 = time.perf_counter()  # per episode: reset + steps (building a scene is a per-scene cost)
            try:
                results = _run_batch(env, policy_obj, np.asarray(poses, np.float32), seeds, settings.budget)
            except Exception as error:  # noqa: BLE001 - one broken episode must not end a long benchmark
                if not settings.skip_failed_episodes:
                    raise
                current_scenes = None  # rebuild before the next batch: the env may be in a bad state
                for ep in batch:
                    key = f"{ep.scene}#{ep.episode}"
                    failed_episodes[key] = f"{type(error).__name__}: {error}"
                    print(f"[gleam_ms.evaluate] episode {key} raised {type(error).__name__}: {error}; it is left "
                          "out (not written, so --resume retries it)", file=sys.stderr)
                remaining["count"] -= real
                if progress is not None:
                    progress.update(real)
                write_outputs()
                continue
            wall = (time.perf_counter() - t0) / real
            for b, ep in enumerate(batch):
                r = results[b]
                row = dict(policy=settings.policy, scene=ep.scene, group=ep.group, scene_index=ep.scene_index,
                           episode=ep.episode, episode_seed=seeds[b], start_x=float(poses[b][0]),
                           start_y=float(poses[b][1]), start_yaw=float(poses[b][2]),
                           auc=area_under_curve(r["curve"], settings.budget), wall_time_s=wall,
                           **{k: r[k] for k in ("coverage", "coverage_3d", "chamfer", "chamfer_3d", "keyframes",
                                                "trajectory_length", "collisions", "rejected_goals", "success",
                                                "end_reason")})
                held = np.full(settings.budget + 1, r["curve"][-1])
                held[: len(r["curve"])] = r["curve"][: settings.budget + 1]
                curve_writer.write([settings.policy, ep.scene, ep.episode] + [f"{v:.6g}" for v in held])
                episode_writer.write([_format_number(row[k]) for k in EPISODE_FIELDS])
                rows.append(row)
                remaining["count"] -= 1
            summary = write_outputs()
            if progress is not None:
                progress.update(real)
                o = summary["overall"]
                progress.set_postfix(cov=f"{100 * o['coverage']['mean']:.1f}%", auc=f"{100 * o['auc']['mean']:.1f}%",
                                     kf=f"{o['keyframes']['mean']:.1f}")
    finally:
        episode_writer.close()
        curve_writer.close()
        if progress is not None:
            progress.close()
        if own_env and env is not None:
            env.close()
    if not rows:
        raise RuntimeError(f"no episode could be evaluated (failed scenes: {failed}; failed episodes: "
                           f"{failed_episodes})")
    return write_outputs()


def _check_env_matches(base: Any, settings: EvalSettings) -> None:
    """Refuse a caller's env whose configuration would silently change the protocol."""
    cfg, want = base.cfg, settings.env_config()
    wrong = {k: (getattr(cfg, k), v) for k, v in want.items() if getattr(cfg, k) != v}
    if base.control_mode != settings.control_mode:
        wrong["control_mode"] = (base.control_mode, settings.control_mode)
    if wrong:
        raise ValueError(f"the env passed to evaluate() differs from the settings: {wrong} (env, settings); make it "
                         "with gleam_ms.evaluate.make_eval_env(settings) or matching config values")


def _policy_label(policy: str, stochastic: bool = False) -> str:
    names = {"random": "Random", "vacuum": "Vacuum", "fbe": "FBE"}
    if str(policy).lower() in names:
        return names[str(policy).lower()]
    return Path(str(policy)).stem + (" (stochastic)" if stochastic else "")


def _find_failing_scenes(gt_config: Any, candidates: Iterable[int], sources: Sequence[Any], failed: dict,
                         error: Optional[BaseException] = None) -> set[int]:
    """Which of ``candidates`` fail to load on their own (so one bad scene doesn't take a batch down).

    Records them in ``failed`` ({name: error}) and reports them on stderr.
    """
    bad = set()
    for i in sorted(set(candidates)):
        try:
            sources[i].load(gt_config=gt_config)
        except Exception as own_error:  # noqa: BLE001 - any failure to load skips the scene
            bad.add(i)
            failed[sources[i].name] = f"{type(own_error).__name__}: {own_error}"
            print(f"[gleam_ms.evaluate] scene {sources[i].name} failed to load and is skipped: "
                  f"{type(own_error).__name__}: {own_error}", file=sys.stderr)
    return bad


def _make_env_skipping_broken(settings: EvalSettings, sources: Sequence[Any], failed: dict) -> tuple[Any, list]:
    """The eval env over ``sources``; if building it fails (it builds one scene right away), drop the scenes
    that fail to load on their own and try once more. Returns the env and its scene pool."""
    pool = list(sources)
    try:
        return make_eval_env(settings, scenes=pool), pool
    except Exception as error:
        from gleam_ms.scene_builders.ground_truth import GroundTruthConfig

        from gleam_ms.config import ExploreConfig

        cfg = ExploreConfig.from_kwargs(settings.env_config(), {})
        probe = GroundTruthConfig(cell_size_m=cfg.map_cell_size_m, flight_height_m=cfg.flight_height_m,
                                  drone_radius_m=cfg.drone_radius_m, start_margin_m=cfg.start_margin_m)  # the env's
        bad = _find_failing_scenes(probe, range(len(pool)), pool, failed, error)
        if not bad:
            raise
        pool = [src for k, src in enumerate(pool) if k not in bad]
        if not pool:
            raise RuntimeError(f"every scene failed to load: {failed}") from error
        return make_eval_env(settings, scenes=pool), pool


def _run_batch(env: Any, policy: Any, poses: np.ndarray, seeds: Sequence[int], budget: int) -> list[dict]:
    """Run one episode in each sub-env from ``poses`` (B, 3) until all end; per-env metrics at their end."""
    base = env.unwrapped
    b = base.num_envs
    torch.manual_seed(int(seeds[0]))
    np.random.seed(int(seeds[0]) % (2 ** 32))
    obs, info = env.reset(seed=int(seeds[0]), options={"start_pose": poses})
    policy.reset(base, None, seed=int(seeds[0]))
    curves = [[float(info["coverage"][i])] for i in range(b)]
    results: list[Optional[dict]] = [None] * b
    collisions = np.zeros(b, np.int64)
    rejected = np.zeros(b, np.int64)
    for step in range(budget):
        action = policy.act(obs, base)
        obs, _, terminated, truncated, info = env.step(action)
        ended = (torch.as_tensor(terminated) | torch.as_tensor(truncated)).cpu().numpy().reshape(-1)
        coverage = info["coverage"].cpu().numpy()
        collisions += info["collision"].cpu().numpy().astype(np.int64)
        rejected += info["rejected_goal"].cpu().numpy().astype(np.int64)
        for i in range(b):
            if results[i] is not None:
                continue
            curves[i].append(float(coverage[i]))
            if ended[i] or step == budget - 1:
                results[i] = _final_metrics(base, info, i, curves[i], collisions[i], rejected[i], bool(ended[i]))
        if all(r is not None for r in results):
            break
    return results  # type: ignore[return-value]


def _final_metrics(env: Any, info: dict, i: int, curve: list[float], collisions: int, rejected: int,
                   ended: bool) -> dict:
    cd_2d, cd_3d = episode_chamfer(env, i)
    success = bool(info["success"][i])
    if bool(info["collision"][i]) and bool(info["fail"][i]):
        reason = "collision"
    elif bool(info.get("stagnated", torch.zeros(env.num_envs, dtype=torch.bool))[i]):
        reason = "stagnation"
    elif success:
        reason = "success"
    else:
        reason = "budget"
    return dict(coverage=float(info["coverage"][i]), coverage_3d=float(info["coverage_3d"][i]), chamfer=cd_2d,
                chamfer_3d=cd_3d, keyframes=int(info["keyframes"][i]),
                trajectory_length=float(info["trajectory_length"][i]), collisions=int(collisions),
                rejected_goals=int(rejected), success=success, end_reason=reason, curve=np.asarray(curve))


# ---------------------------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m gleam_ms.evaluate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    d = EvalSettings()
    p.add_argument("--policy", default=None, help="random, vacuum, fbe, or the path of an SB3 .zip (required)")
    p.add_argument("--scenes", default=d.scenes, help="scene spec (gleam_ms.scene_builders.catalog)")
    p.add_argument("--episodes-per-scene", type=int, default=d.episodes_per_scene)
    p.add_argument("--budget", type=int, default=d.budget, help="keyframes per episode (max_episode_steps)")
    p.add_argument("--max-scenes", type=int, default=None, help="keep only the first N scenes of the spec")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", default=d.out, help="result folder")
    p.add_argument("--num-envs", type=int, default=d.num_envs, help="parallel envs (CPU: 1)")
    p.add_argument("--device", choices=("auto", "cpu", "gpu"), default=d.device)
    p.add_argument("--starts", default=None, help="reuse the start poses of this starts.json")
    p.add_argument("--resume", action="store_true", help="skip the episodes already in OUT/episodes.csv")
    p.add_argument("--pose-noise", type=float, default=0.0,
                   help="pose noise standard deviation, metres (the paper's table labels its values sigma^2 yet gives "
                        "metres: see docs/evaluation.md)")
    p.add_argument("--pose-noise-mode", choices=("cumulative", "per-step"), default=d.pose_noise_mode)
    p.add_argument("--depth-noise", type=float, default=0.0, help="depth noise standard deviation, metres")
    p.add_argument("--stagnation", action="store_true",
                   help="end episodes after 10 keyframes with < 1 point of coverage gain (off in the reference eval)")
    p.add_argument("--control-mode", choices=("goal_se2", "goal_cell"), default=d.control_mode)
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="extra ExploreConfig override (JSON value), repeatable, e.g. --set camera_height=32")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--stochastic", action="store_true",
                   help="trained policies sample actions from their distribution (default: the mean action)")
    p.add_argument("--fail-fast", action="store_true",
                   help="stop at the first episode that raises (default: report it, leave it out, go on)")
    p.add_argument("--compare", nargs="+", metavar="DIR", default=None,
                   help="print the combined table of these result folders and exit")
    p.add_argument("--table-out", default=None, help="with --compare: also write the table to this file")
    return p


def _parse_overrides(items: Sequence[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise SystemExit(f"--set expects FIELD=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    args = build_parser().parse_args(argv)
    if args.compare:
        table = compare_table(args.compare)
        print(table)
        if args.table_out:
            Path(args.table_out).parent.mkdir(parents=True, exist_ok=True)
            _write_text_atomic(args.table_out, table)
        return 0
    if args.policy is None:
        build_parser().error("--policy is required (random, vacuum, fbe or an SB3 .zip), unless --compare is given")
    settings = EvalSettings(policy=args.policy, scenes=args.scenes, episodes_per_scene=args.episodes_per_scene,
                            budget=args.budget, max_scenes=args.max_scenes, seed=args.seed, out=args.out,
                            num_envs=args.num_envs, starts=args.starts, resume=args.resume,
                            pose_noise=args.pose_noise, pose_noise_mode=args.pose_noise_mode,
                            depth_noise=args.depth_noise, stagnation=args.stagnation,
                            control_mode=args.control_mode, device=args.device,
                            config=_parse_overrides(args.set), progress=not args.no_progress,
                            skip_failed_episodes=not args.fail_fast, stochastic=args.stochastic)
    summary = evaluate(settings)
    print((Path(settings.out) / "table.md").read_text())
    if summary.get("failed_scenes"):
        print(f"failed scenes: {summary['failed_scenes']}", file=sys.stderr)
    if summary.get("failed_episodes"):
        print(f"{len(summary['failed_episodes'])} episodes raised and are missing: {summary['failed_episodes']}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
