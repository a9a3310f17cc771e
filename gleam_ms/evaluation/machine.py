"""What a result was computed on: a one-line description of the machine and software versions, and the code
version (git commit, uncommitted changes) recorded with the results."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path
from typing import Optional

import torch

PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""The folder of the imported ``gleam_ms`` package (in a checkout or in site-packages)."""

CODE_PATHS = ("gleam_ms", "tasks", "scene_builders", "configs", "pyproject.toml")
"""The tracked paths whose uncommitted edits change results; docs, tests and other files don't count as dirty."""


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


def _git(root: Path, *args: str) -> Optional[str]:
    """Output of ``git args`` in ``root``, or None without git or outside a work tree."""
    try:
        done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def package_work_tree() -> Optional[Path]:
    """The git work tree this package was imported from, or None (an installed copy, or no git): the tree git
    names for the package's folder, if its ``gleam_ms`` is that folder."""
    top = _git(PACKAGE_DIR, "rev-parse", "--show-toplevel")
    if top and (Path(top) / "gleam_ms").resolve() == PACKAGE_DIR:
        return Path(top)
    return None


def read_code_version(root: Optional[Path] = None) -> dict:
    """The code version of the checkout ``root`` now (default: :func:`package_work_tree`).

    Returns ``{"git_commit": sha or None, "git_commit_date": "YYYY-MM-DD" or None, "git_dirty": bool or None,
    "git_dirty_files": [path, ...]}``: ``git_dirty`` is true when tracked files under :data:`CODE_PATHS` differ
    from the commit (outside a git work tree, e.g. an installed package, the values are None).
    """
    if root is None:
        root = package_work_tree()
        if root is None:
            return {"git_commit": None, "git_commit_date": None, "git_dirty": None, "git_dirty_files": []}
    top = _git(root, "rev-parse", "--show-toplevel")
    # an installed copy inside some other repository (a venv in a checkout) is not that repository's code
    commit = _git(root, "rev-parse", "HEAD") if top and Path(top).resolve() == Path(root).resolve() else None
    if commit is None:
        return {"git_commit": None, "git_commit_date": None, "git_dirty": None, "git_dirty_files": []}
    changed = _git(root, "diff", "--name-only", "HEAD", "--", *CODE_PATHS) or ""  # staged or not
    dirty_files = sorted(changed.splitlines())
    return {"git_commit": commit, "git_commit_date": _git(root, "show", "-s", "--format=%cs", commit),
            "git_dirty": bool(dirty_files), "git_dirty_files": dirty_files}


_AT_IMPORT = read_code_version()
# Read once when the evaluator is imported: the modules in memory are those of this moment, and the work tree may
# move on (commits, edits) during an hour-long run.


def code_version() -> dict:
    """The code version this process runs (read when this module was first imported): see
    :func:`read_code_version`."""
    return dict(_AT_IMPORT, git_dirty_files=list(_AT_IMPORT["git_dirty_files"]))
