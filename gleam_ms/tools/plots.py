"""Coverage-versus-keyframe curves of several evaluation folders in one figure.

``python -m gleam_ms.tools.plots results/random results/vacuum results/fbe --out docs/img/curves.png``

Each folder is the ``--out`` of :mod:`gleam_ms.evaluate`; its ``curves.csv`` holds the coverage after every
keyframe of every episode (held after the episode ended). The plot shows the mean over episodes and a band
of one standard deviation.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

__all__ = ["load_curves", "plot_coverage_curves", "main"]


def load_curves(folder: str | Path) -> tuple[str, np.ndarray]:
    """(label, (E, K + 1) coverage fractions) of one result folder."""
    from gleam_ms.evaluation.result_files import read_curves
    from gleam_ms.evaluation.tables import policy_label

    folder = Path(folder)
    path = folder / "curves.csv"
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist: {folder} is not a gleam_ms.evaluate result folder")
    curves = read_curves(path)
    if not curves:
        raise ValueError(f"{path} holds no complete episode")
    label = folder.name
    summary = folder / "summary.json"
    if summary.exists():
        with open(summary) as f:
            data = json.load(f)
        label = data.get("policy_label") or policy_label(data.get("policy", label))
    width = min(len(c) for c in curves.values())
    return label, np.stack([c[:width] for c in curves.values()])


def plot_coverage_curves(folders: Sequence[str | Path], out: str | Path, labels: Optional[Sequence[str]] = None,
                         title: Optional[str] = None, metric_label: str = "coverage (2D layout)") -> Path:
    """Write a PNG with one mean +- std curve per folder; returns the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not folders:
        raise ValueError("give at least one result folder")
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=150)
    for i, folder in enumerate(folders):
        label, curves = load_curves(folder)
        if labels:
            label = labels[i]
        k = np.arange(curves.shape[1])
        mean, std = 100 * curves.mean(0), 100 * curves.std(0)
        line, = ax.plot(k, mean, label=f"{label} (n={len(curves)})", linewidth=1.8)
        ax.fill_between(k, np.clip(mean - std, 0, 100), np.clip(mean + std, 0, 100), color=line.get_color(),
                        alpha=0.18, linewidth=0)
    ax.set_xlabel("keyframe")
    ax.set_ylabel(f"{metric_label} [%]")
    ax.set_ylim(0, 100)
    ax.set_xlim(0, None)
    ax.grid(alpha=0.3)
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
    args = p.parse_args(argv)
    if args.labels and len(args.labels) != len(args.folders):
        p.error("--labels needs one label per folder")
    print(plot_coverage_curves(args.folders, args.out, labels=args.labels, title=args.title))
    return 0


if __name__ == "__main__":
    sys.exit(main())
