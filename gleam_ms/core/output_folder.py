"""An output folder belongs to one tool: a small manifest names the tool, the package version and a digest of its
configuration, so that no tool writes over another's files, or over its own written with another configuration.

:func:`claim_folder` is called by every writer before it writes anything:

* an absent or empty folder is claimed (the manifest ``.gleam_ms_folder.json`` is written);
* a folder claimed by the same tool with the same configuration digest is the tool's to continue;
* a folder claimed by another tool, or by this tool with another digest, is refused in one line, unless ``force``;
* a folder with files but no manifest is refused unless ``adopt`` recognises it as the tool's own, written before
  manifests existed (then it is claimed), or ``force``;
* a tool that cannot continue a folder (``exclusive``: no resume, e.g. the video recorder) refuses any file there.

With ``force`` the files that the tool is about to write and that are in the way are renamed to ``NAME.bak``
(``NAME.bak1``, ...) first: a forced run never deletes a file.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from gleam_ms.core.atomic import atomic_path

__all__ = ["MANIFEST", "FolderClaimError", "claim_folder", "config_digest", "read_manifest", "set_aside"]

MANIFEST = ".gleam_ms_folder.json"


class FolderClaimError(ValueError):
    """The folder belongs to another tool or configuration (a one-line message with the fix)."""


def config_digest(config: Any) -> str:
    """A short digest of a JSON-able configuration (key order does not matter)."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]


def read_manifest(folder: Path) -> Optional[dict]:
    """The folder's manifest, or None when it has none (or an unreadable one)."""
    path = Path(folder) / MANIFEST
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def package_version() -> str:
    """gleam-ms's installed version (the core layer does not import the package's top, which registers the task)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gleam-ms")
    except PackageNotFoundError:
        return "unknown"


def set_aside(path: Path) -> Path:
    """Rename ``path`` to the first free ``NAME.bak``, ``NAME.bak1``, ... and return the new path."""
    k = 0
    while True:
        target = path.with_name(path.name + (".bak" if k == 0 else f".bak{k}"))
        if not target.exists():
            os.replace(path, target)
            return target
        k += 1


def claim_folder(folder: Path, tool: str, digest: str, *, force: bool = False,
                 adopt: Optional[Callable[[Path], bool]] = None, writes: Sequence[str] = (),
                 flag: str = "--out", exclusive: bool = False) -> list[Path]:
    """Make ``folder`` the output folder of ``tool`` with configuration ``digest`` (module doc).

    Args:
        folder: the output folder (created when absent).
        tool: the writer's name, e.g. ``"gleam_ms.evaluate"``.
        digest: :func:`config_digest` of what must stay the same for the tool to continue the folder.
        force: write into a foreign folder anyway; its files in the way are set aside, never deleted.
        adopt: recognises a folder of this tool from before manifests (its own files, no manifest).
        writes: the file names the tool writes (set aside under ``force`` when they exist and are not its own).
        flag: the option that chose the folder, for the message.
        exclusive: the tool cannot continue a folder (it has no resume): any file already there, even its own, is
            refused without ``force``, and set aside with it.

    Returns:
        The files set aside (``force`` only).

    Raises:
        FolderClaimError: the folder is another tool's or another configuration's, and not ``force``.
    """
    __version__ = package_version()
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".{MANIFEST}.probe"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise FolderClaimError(f"cannot write into {folder} ({err.strerror or err}): choose another {flag}") from None
    manifest = read_manifest(folder)
    ours = manifest is not None and manifest.get("tool") == tool and manifest.get("config_digest") == digest
    problem = None
    if manifest is not None and manifest.get("tool") != tool:
        problem = f"{folder} belongs to {manifest.get('tool')}, not {tool}"
    elif manifest is not None and not ours:
        problem = (f"{folder} was written by {tool} with another configuration (digest "
                   f"{manifest.get('config_digest')}, now {digest})")
    elif manifest is None and any(p.name != MANIFEST for p in folder.iterdir()):
        if adopt is not None and adopt(folder):
            ours = True
        else:
            found = sorted(p.name for p in folder.iterdir())[:4]
            problem = f"{folder} holds files {tool} did not write ({', '.join(found)})"
    existing = sorted(p.name for p in folder.iterdir() if p.name != MANIFEST)
    if problem is None and exclusive and existing:
        problem = f"{folder} already holds this tool's output ({', '.join(existing[:4])}), which a new run would overwrite"
        writes = existing
    moved: list[Path] = []
    if problem is not None:
        if not force:
            raise FolderClaimError(f"{problem}: choose another {flag}, or pass --force to write there anyway "
                                   "(files in the way are renamed *.bak, never deleted)")
        moved = [set_aside(folder / name) for name in writes if (folder / name).exists()]
    if not ours or manifest is None or manifest.get("version") != __version__:
        with atomic_path(folder / MANIFEST) as tmp:
            Path(tmp).write_text(json.dumps({"tool": tool, "version": __version__, "config_digest": digest},
                                            indent=2) + "\n")
    return moved
