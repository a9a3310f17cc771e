"""A published result folder, read and checked: its files are complete, its summary matches its episodes, its
episodes started where ``starts.json`` says, and the rows of one table started alike."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Optional, Sequence

from gleam_ms.evaluation.result_files import read_curves, split_episode_rows
from gleam_ms.evaluation.summary import summarize

__all__ = ["PUBLISHED_FILES", "ResultFolder", "load_folder", "check_shared_starts"]

PUBLISHED_FILES = ("summary.json", "episodes.csv", "config.json", "starts.json")
"""The files every published result folder holds (committed under ``results/``; ``curves.csv`` too when a plot
needs it)."""


@dataclasses.dataclass(frozen=True)
class ResultFolder:
    """One published result folder, read and checked: its summary and episode rows agree."""

    path: str
    """As the marker names it (relative to the repository root)."""
    summary: dict
    episodes: list[dict]
    curves: dict = dataclasses.field(default_factory=dict)
    """{(scene, episode): coverage after keyframes 0 .. budget} from ``curves.csv`` (empty when not published)."""

    @property
    def version(self) -> tuple[Optional[str], tuple[str, ...]]:
        """(git commit or None, code files with uncommitted changes) of the run."""
        return self.summary.get("git_commit"), tuple(self.summary.get("git_dirty_files") or ())


def load_folder(root: Path, name: str) -> ResultFolder:
    """Read ``root / name`` and check it is a complete, self-consistent result folder.

    Raises:
        FileNotFoundError: a file of :data:`PUBLISHED_FILES` is missing.
        ValueError: the run is incomplete, or ``summary.json`` does not match ``episodes.csv`` / ``starts.json``.
    """
    folder = root / name
    missing = [f for f in PUBLISHED_FILES if not (folder / f).is_file()]
    if missing:
        raise FileNotFoundError(f"result folder {name} lacks {', '.join(missing)} (a published folder holds "
                                f"{', '.join(PUBLISHED_FILES)}): run gleam_ms.evaluate with --out {name} and "
                                "commit those files")
    with open(folder / "summary.json") as f:
        summary = json.load(f)
    if not summary.get("complete", False):
        failed, scenes = sorted(summary.get("failed_episodes", {})), sorted(summary.get("failed_scenes", {}))
        why = (f"episodes {', '.join(failed)} raised" if failed else
               f"scenes {', '.join(scenes)} failed to load" if scenes else "episodes still to run")
        raise ValueError(f"{name} is an incomplete run (summary.json complete=false: {why}); finish it with "
                         "gleam_ms.evaluate --resume before publishing it")
    rows, rejected = split_episode_rows(folder / "episodes.csv")
    if rejected:
        line, reason = rejected[0]
        raise ValueError(f"{name}/episodes.csv has {len(rejected)} rows that are not results (first: {reason}); "
                         "resume the run (it moves them to episodes.csv.rejected and runs those episodes again)")
    episodes = sorted(rows, key=lambda r: (r["scene_index"], r["episode"]))
    _check_summary_matches(name, summary, episodes)
    with open(folder / "starts.json") as f:
        starts = json.load(f).get("scenes", {})
    _check_starts_match(name, episodes, starts)
    return ResultFolder(name, summary, episodes, read_curves(folder / "curves.csv"))


def _check_summary_matches(name: str, summary: dict, episodes: list[dict]) -> None:
    """``summary.json`` holds the means of ``episodes.csv`` (to the 6 digits the CSV keeps)."""
    if len(episodes) != summary.get("num_episodes"):
        raise ValueError(f"{name}: episodes.csv holds {len(episodes)} episodes, summary.json says "
                         f"{summary.get('num_episodes')}; the folder's files are from different runs")
    again = summarize(episodes)
    for part, recomputed in [("overall", again["overall"])] + [(f"groups.{g}", v) for g, v in again["groups"].items()]:
        stored = summary["overall"] if part == "overall" else summary.get("groups", {}).get(part[len("groups."):])
        for metric, stat in recomputed.items():
            want = (stored or {}).get(metric, {}).get("mean", float("nan"))
            if not _close(stat["mean"], want):
                raise ValueError(f"{name}: summary.json {part}.{metric} mean is {want}, episodes.csv gives "
                                 f"{stat['mean']}; the folder's files are from different runs")


def _check_starts_match(name: str, episodes: list[dict], starts: dict) -> None:
    """Every episode started from its pose in ``starts.json``."""
    for r in episodes:
        poses = starts.get(r["scene"], [])
        pose = poses[r["episode"]] if r["episode"] < len(poses) else None
        if pose is None or not all(_close(a, b) for a, b in zip((r["start_x"], r["start_y"], r["start_yaw"]), pose)):
            raise ValueError(f"{name}: episode {r['scene']}#{r['episode']} started at "
                             f"{(r['start_x'], r['start_y'], r['start_yaw'])}, starts.json holds {pose}")


def check_shared_starts(folders: Sequence[ResultFolder], where: str) -> None:
    """Rows of one table ran their common episodes from the same start poses (like is compared with like)."""
    seen: dict[tuple[str, int], tuple[str, tuple[float, float, float]]] = {}
    for folder in folders:
        for r in folder.episodes:
            key, pose = (r["scene"], r["episode"]), (r["start_x"], r["start_y"], r["start_yaw"])
            if key in seen and not all(_close(a, b) for a, b in zip(pose, seen[key][1])):
                raise ValueError(f"{where}: {folder.path} and {seen[key][0]} start episode {key[0]}#{key[1]} from "
                                 f"different poses ({pose} vs {seen[key][1]}); evaluate them with the same --starts")
            seen.setdefault(key, (folder.path, pose))


def _close(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=1e-5, abs_tol=1e-5)
