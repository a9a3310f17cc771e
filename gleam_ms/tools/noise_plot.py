"""3D coverage against noise level, per policy and noise family, from evaluation folders.

``python -m gleam_ms.tools.noise_plot results/protocols/paper/fbe results/noise_paper/fbe/* ... --out docs/img/noise_coverage.png``

Each folder's ``summary.json`` says its noise (pose sigma, cumulative or per-step, depth sigma, model) and its
policy. The folders without noise are each policy's point at zero in every panel. Panels: cumulative pose
noise, per-step pose noise, depth noise, pose and depth together (x: the pose sigma); one line per policy and
model, with one standard error of the mean; the paper's GLEAM rows dashed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path
from typing import Optional, Sequence

from gleam_ms.core.figures import save_figure
from gleam_ms.evaluation.paper_numbers import PAPER_NOISE
from gleam_ms.evaluation.paper_tables import noise_setting

__all__ = ["noise_points", "plot_noise", "main"]

PANELS = ("pose (cumulative)", "pose (per-step)", "depth", "pose + depth")
_DISPLAY_NAMES = {"fbe": "FBE", "gleam": "GLEAM", "random": "Random", "vacuum": "Vacuum"}


def _family(pose: float, per_step: bool, depth: float) -> Optional[str]:
    if pose > 0 and depth > 0:
        return "pose + depth"
    if pose > 0:
        return "pose (per-step)" if per_step else "pose (cumulative)"
    if depth > 0:
        return "depth"
    return None


def noise_points(folders: Sequence[str | Path]) -> dict[str, dict[str, list[tuple[float, float, float]]]]:
    """panel -> line label -> sorted [(noise level, mean 3D coverage, standard error)], noiseless points included."""
    clean: dict[str, tuple[float, float]] = {}
    noisy: dict[tuple[str, str], list[tuple[float, float, float]]] = defaultdict(list)
    for folder in folders:
        with open(Path(folder) / "summary.json") as f:
            summary = json.load(f)
        s = summary["settings"]
        stat = summary["overall"]["coverage_3d"]
        se = stat["std"] / math.sqrt(max(stat["n"], 1))
        policy = summary.get("policy_label") or s["policy"]
        policy = _DISPLAY_NAMES.get(policy, policy) + (", masked" if s.get("goal_mask") else "")
        pose, per_step, depth, model = noise_setting(s)
        family = _family(pose, per_step, depth)
        if family is None:
            clean[policy] = (stat["mean"], se)
            continue
        line = f"{policy}, {model}"
        noisy[(family, line)].append((pose if pose > 0 else depth, stat["mean"], se))
    out: dict[str, dict[str, list[tuple[float, float, float]]]] = defaultdict(dict)
    for (family, line), points in noisy.items():
        policy = line.rsplit(", ", 1)[0]
        if policy in clean:
            points = points + [(0.0, *clean[policy])]
        out[family][line] = sorted(points)
    return out


def _paper_points(family: str) -> list[tuple[float, float]]:
    points = []
    for (pose, per_step, depth), row in PAPER_NOISE.items():
        fam = _family(pose, per_step, depth)
        if fam == family or fam is None:
            points.append((pose if pose > 0 else depth, row.coverage))
    return sorted(points)


def plot_noise(folders: Sequence[str | Path], out: str | Path) -> Path:
    """Draw the panels of :func:`noise_points` into ``out`` (PNG); returns its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = noise_points(folders)
    # One colour per line in every panel (the legend sits in the first panel only).
    colours = {line: f"C{k % 10}" for k, line in enumerate(sorted({line for lines in data.values() for line in lines}))}
    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 3.6), sharey=True)
    for ax, panel in zip(axes, PANELS):
        for line, points in sorted(data.get(panel, {}).items()):
            xs, ys, ses = zip(*points)
            ax.errorbar(xs, [100 * y for y in ys], yerr=[100 * e for e in ses], marker="o", capsize=3, label=line,
                        color=colours[line])
        paper = _paper_points(panel)
        if len(paper) > 1:
            ax.plot(*zip(*[(x, 100 * y) for x, y in paper]), "k--", marker="x", label="GLEAM (paper)")
        ax.set_title(panel)
        ax.set_xlabel("pose sigma (m)" if panel != "depth" else "depth sigma (m)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("3D coverage (%)")
    axes[0].legend(fontsize=7, loc="lower left")  # the first panel holds every line
    fig.tight_layout()
    return save_figure(fig, out, dpi=110)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gleam_ms.tools.noise_plot", description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", help="evaluation result folders (with and without noise)")
    parser.add_argument("--out", default="docs/img/noise_coverage.png")
    args = parser.parse_args(argv)
    missing = [f for f in args.folders if not (Path(f) / "summary.json").is_file()]
    if missing:
        print(f"error: {missing[0]} holds no summary.json: pass gleam_ms.evaluate result folders", file=sys.stderr)
        return 2
    print(plot_noise(args.folders, args.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
