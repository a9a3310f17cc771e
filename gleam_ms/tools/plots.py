"""Coverage-versus-keyframe curves of several evaluation folders in one figure.

``python -m gleam_ms.tools.plots results/random results/vacuum results/fbe --out docs/img/curves.png``

Each folder is the ``--out`` of :mod:`gleam_ms.evaluate`; its ``curves.csv`` holds the coverage after every
keyframe of every episode (held after the episode ended). The plot shows the mean over episodes and a band
of one standard deviation, or with ``--band se`` of one standard error of the mean (the tables' ± SE).
``--subset procedural`` / ``awkward`` keeps the episodes of the procedural houses (scene groups ``procthor-*``) or
the others. A privileged policy (the oracle, which reads ground truth) is drawn dashed and labelled so.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

__all__ = ["load_curves", "plot_coverage_curves", "main"]


SUBSETS = ("all", "procedural", "awkward")


def _in_subset(scene: str, subset: str) -> bool:
    procedural = str(scene).startswith("procthor")
    return subset == "all" or procedural == (subset == "procedural")


def load_curves(folder: str | Path, subset: str = "all") -> tuple[str, np.ndarray]:
    """(label, (E, K + 1) coverage fractions) of one result folder, of the episodes of ``subset``
    (:data:`SUBSETS`)."""
    from gleam_ms.evaluation.result_files import read_curves
    from gleam_ms.evaluation.tables import policy_label
    from gleam_ms.policies import is_privileged

    folder = Path(folder)
    path = folder / "curves.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist: {folder} is not a gleam_ms.evaluate result folder")
    if subset not in SUBSETS:
        raise ValueError(f"subset must be one of {SUBSETS}, got {subset!r}")
    curves = {key: c for key, c in read_curves(path).items() if _in_subset(key[0], subset)}
    if not curves:
        raise ValueError(f"{path} holds no complete episode" + ("" if subset == "all" else f" of the {subset} scenes"))
    label = folder.name
    summary = folder / "summary.json"
    if summary.exists():
        with open(summary) as f:
            data = json.load(f)
        label = data.get("policy_label") or policy_label(data.get("policy", label))
        if is_privileged(data.get("settings", {}).get("policy", "")):
            label += " (privileged)"
    width = min(len(c) for c in curves.values())
    return label, np.stack([c[:width] for c in curves.values()])


def plot_coverage_curves(folders: Sequence[str | Path], out: str | Path, labels: Optional[Sequence[str]] = None,
                         title: Optional[str] = None, metric_label: str = "coverage (2D layout)",
                         band: str = "std", subset: str = "all") -> Path:
    """Write a PNG with one mean curve per folder and a band of one standard deviation (``band="std"``) or one
    standard error (``"se"``) around it, over the episodes of ``subset``; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not folders:
        raise ValueError("give at least one result folder")
    if band not in ("std", "se"):
        raise ValueError(f"band must be 'std' or 'se', got {band!r}")
    many = len(folders) > 6  # a legend that long goes beside the axes, not over the curves
    fig, ax = plt.subplots(figsize=(9.6 if many else 6.4, 4.2), dpi=150)
    for i, folder in enumerate(folders):
        label, curves = load_curves(folder, subset)
        privileged = label.endswith("(privileged)")
        if labels:
            label = labels[i]
        k = np.arange(curves.shape[1])
        mean = 100 * curves.mean(0)
        spread = 100 * (curves.std(0) if band == "std" else
                        curves.std(0, ddof=1) / np.sqrt(len(curves)) if len(curves) > 1 else np.zeros_like(mean))
        line, = ax.plot(k, mean, label=f"{label} (n={len(curves)})", linewidth=1.8,
                        linestyle="--" if privileged else "-")
        ax.fill_between(k, np.clip(mean - spread, 0, 100), np.clip(mean + spread, 0, 100), color=line.get_color(),
                        alpha=0.18, linewidth=0)
    ax.set_xlabel("keyframe")
    ax.set_ylabel(f"{metric_label} [%]")
    ax.set_ylim(0, 100)
    ax.set_xlim(0, None)
    ax.grid(alpha=0.3)
    if many:
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    else:
        ax.legend(loc="lower right")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out


def main(argv: Optional[Sequence[str]] = None) -> int:
    p = argparse.ArgumentParser(prog="python -m gleam_ms.tools.plots", description=__doc__.split("\n\n")[0])
    p.add_argument("folders", nargs="+", help="gleam_ms.evaluate result folders")
    p.add_argument("--out", default="curves.png", help="PNG to write")
    p.add_argument("--labels", nargs="+", default=None, help="legend labels, one per folder")
    p.add_argument("--title", default=None)
    p.add_argument("--metric-label", default="coverage (2D layout)", help="the y axis' quantity")
    p.add_argument("--band", choices=("std", "se"), default="std", help="band of one standard deviation or error")
    p.add_argument("--subset", choices=SUBSETS, default="all", help="procedural houses, the awkward set, or all")
    args = p.parse_args(argv)
    if args.labels and len(args.labels) != len(args.folders):
        p.error("--labels needs one label per folder")
    print(plot_coverage_curves(args.folders, args.out, labels=args.labels, title=args.title,
                               metric_label=args.metric_label, band=args.band, subset=args.subset))
    return 0


if __name__ == "__main__":
    sys.exit(main())
