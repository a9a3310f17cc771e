"""Markdown tables in the paper's layout: one run's ``table.md`` and the ``--compare`` table of result folders."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Optional, Sequence

from gleam_ms.core.presets import DEFAULT_PROTOCOL
from gleam_ms.evaluation.settings import effective_config


def policy_label(policy: str, stochastic: bool = False) -> str:
    names = {"random": "Random", "vacuum": "Vacuum", "fbe": "FBE"}
    if str(policy).lower() in names:
        return names[str(policy).lower()]
    return Path(str(policy)).stem + (" (stochastic)" if stochastic else "")


def _pct(stat: dict) -> str:
    return "-" if not math.isfinite(stat["mean"]) else f"{100 * stat['mean']:.2f}%"


def _metres(stat: dict) -> str:
    return "-" if not math.isfinite(stat["mean"]) else f"{stat['mean']:.2f}m"


def _plain(stat: dict, digits: int = 2) -> str:
    return "-" if not math.isfinite(stat["mean"]) else f"{stat['mean']:.{digits}f}"


def main_table(summaries: Sequence[tuple[str, dict]]) -> str:
    """The paper's main table for named summaries: Overall, then each scene group (in the order the summaries
    first list them), each with Cov. / AUC / CD (2D Chamfer, metres)."""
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
    return "\n".join(lines) + "\n"


def details_table(summaries: Sequence[tuple[str, dict]]) -> str:
    """The second table (the paper's keyframes table and more): episodes, 2D and 3D coverage, 3D Chamfer,
    keyframes, trajectory length, collisions, success and wall time per episode."""
    head = ["Exploration policy", "Episodes", "Cov. ↑", "Cov. 3D ↑", "CD 3D ↓", "#Keyframes", "Traj. length",
            "Collisions / ep.", "Success", "Wall time / ep."]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, s in summaries:
        o = s["overall"]
        lines.append("| " + " | ".join([
            name, str(s.get("num_episodes", "-")), _pct(o["coverage"]), _pct(o["coverage_3d"]),
            _metres(o["chamfer_3d"]),
            _plain(o["keyframes"]), _metres(o["trajectory_length"]), _plain(o["collisions"]), _pct(o["success"]),
            f"{_plain(o['wall_time_s'], 1)} s"]) + " |")
    return "\n".join(lines) + "\n"


def format_table(summaries: Sequence[tuple[str, dict]]) -> str:
    """Markdown tables laid out like the paper's main table (:func:`main_table`) and its keyframes table
    (:func:`details_table`) for named summaries, one blank line apart."""
    return main_table(summaries) + "\n" + details_table(summaries)


def settings_line(settings: dict) -> str:
    """One line naming a run's protocol, scenes, budget, seed, stagnation rule and sensor noise."""
    cfg = effective_config(settings)
    noise = []
    if cfg["pose_noise_std_m"]:
        actuation = "actuation, " if cfg["pose_noise_model"] == "actuation" else ""
        noise.append(f"pose noise std {cfg['pose_noise_std_m']} m ({actuation}{cfg['pose_noise_mode']})")
    if cfg["depth_noise_std_m"]:
        noise.append(f"depth noise std {cfg['depth_noise_std_m']} m")
    preset = settings.get("protocol_preset", DEFAULT_PROTOCOL)
    return ((f"protocol `{preset}`, " if preset != DEFAULT_PROTOCOL else "") + f"scenes `{settings.get('scenes')}`"
            + (f" (first {settings['max_scenes']})" if settings.get("max_scenes") else "")
            + f", {settings.get('episodes_per_scene')} episodes/scene, budget {settings.get('budget')} keyframes, "
            f"seed {settings.get('seed')}, stagnation {'on' if cfg['stagnation_keyframes'] else 'off'}"
            + (", " + ", ".join(noise) if noise else ", no sensor noise"))


def compare_table(dirs: Sequence[str | os.PathLike], names: Optional[Sequence[str]] = None) -> str:
    """The combined table of several result folders (each with a ``summary.json``); a privileged row (the oracle)
    is labelled so."""
    from gleam_ms.evaluation.result_folder import ResultFolder
    from gleam_ms.evaluation.scale_tables import privileged_label

    summaries = []
    for i, d in enumerate(dirs):
        path = Path(d) / "summary.json"
        if not path.exists():
            raise FileNotFoundError(f"{path} does not exist: run gleam_ms.evaluate with --out {d} first")
        try:
            with open(path) as f:
                s = json.load(f)
        except ValueError as err:
            raise ValueError(f"{path} is not JSON ({err}): it is not a gleam_ms.evaluate summary") from None
        if not isinstance(s, dict) or not isinstance(s.get("overall"), dict) or "coverage" not in s["overall"]:
            raise ValueError(f"{path} is not a gleam_ms.evaluate summary (no overall coverage): compare the --out "
                             "folders of evaluations")
        label = names[i] if names else s.get("policy_label") or s.get("settings", {}).get("policy") or Path(d).name
        summaries.append((privileged_label(label, ResultFolder(str(d), s, [])), s))
    settings = {json.dumps({k: v for k, v in s.get("settings", {}).items() if k not in ("policy", "config")},
                           sort_keys=True) for _, s in summaries}
    paired = _paired_against_first(dirs, summaries)
    header = ""
    if len(settings) == 1:
        header = "Settings: " + settings_line(summaries[0][1].get("settings", {})) + ".\n\n"
    else:
        header = "Note: the folders were evaluated with different settings.\n\n"
    return header + format_table(summaries) + paired


def _paired_against_first(dirs: Sequence[str | os.PathLike], summaries: list) -> str:
    """Every folder against the first, paired over the episodes both ran: 3D and 2D coverage gaps ± SE
    (:func:`gleam_ms.evaluation.paper_tables.paired_table`); empty for one folder or folders without episodes."""
    from gleam_ms.evaluation.paper_tables import paired_table
    from gleam_ms.evaluation.result_folder import ResultFolder
    from gleam_ms.evaluation.result_files import read_episodes

    if len(dirs) < 2:
        return ""
    rows = [(label, ResultFolder(str(d), s, read_episodes(Path(d) / "episodes.csv")))
            for d, (label, s) in zip(dirs, summaries)]
    if any(not folder.episodes for _, folder in rows):
        return ""
    return "\nAgainst the first folder, paired over the episodes both ran:\n\n" + paired_table(rows)
