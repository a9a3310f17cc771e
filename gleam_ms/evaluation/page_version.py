"""The sentence a page's ``<!-- code-version -->`` block states: the git commit every generated row comes from, read
from the rows' ``summary.json`` (``git_commit``, ``git_commit_date``, ``git_dirty_files``), and the checks that the
rows come from one clean commit unless the marker allows otherwise."""

from __future__ import annotations

from typing import Optional, Sequence

from gleam_ms.evaluation.result_folder import ResultFolder

__all__ = ["version_sentence"]

_SHA_DIGITS = 10


def version_sentence(folders: Sequence[ResultFolder], options: set[str], where: str, rebuild_command: str) -> str:
    """The sentence stating the code version of every row on a page (and that ``rebuild_command`` rebuilds the
    tables); raises when rows are not from one clean commit unless the marker's ``options`` allow it."""
    by_version: dict[tuple[Optional[str], tuple[str, ...]], list[str]] = {}
    for folder in folders:
        by_version.setdefault(folder.version, []).append(folder.path)
    unknown = [p for (commit, _), paths in by_version.items() if commit is None for p in paths]
    if unknown and "allow-mixed" not in options:
        raise ValueError(f"{where}: {', '.join(unknown)} record no git_commit in summary.json (evaluated before "
                         "result folders recorded their code version); rerun them, or mark the page "
                         "<!-- code-version allow-mixed -->")
    if len(by_version) > 1 and "allow-mixed" not in options:
        listing = "; ".join(f"{_describe(v, folders)}: {', '.join(paths)}" for v, paths in by_version.items())
        raise ValueError(f"{where}: the rows come from {len(by_version)} code versions ({listing}); rerun them on "
                         "one commit, or mark the page <!-- code-version allow-mixed --> (--allow-mixed)")
    dirty = [p for (_, d), paths in by_version.items() if d for p in paths]
    if dirty and "allow-dirty" not in options:
        raise ValueError(f"{where}: {', '.join(dirty)} ran with uncommitted code changes (summary.json "
                         "git_dirty_files); commit them and rerun, or mark the page "
                         "<!-- code-version allow-dirty --> (--allow-dirty)")
    if len(by_version) == 1:
        (version,) = by_version
        return (f"Every row of the generated tables on this page comes from {_describe(version, folders)} "
                f"(`{rebuild_command}` rebuilds them from the result folders).")
    listing = "; ".join(f"{_describe(v, folders)}: {', '.join(f'`{p}`' for p in paths)}"
                        for v, paths in by_version.items())
    return (f"The rows of the generated tables on this page come from {len(by_version)} code versions: {listing} "
            f"(`{rebuild_command}` rebuilds them from the result folders).")


def _describe(version: tuple[Optional[str], tuple[str, ...]], folders: Sequence[ResultFolder]) -> str:
    commit, dirty = version
    if commit is None:
        return "an unrecorded code version"
    date = next(f.summary.get("git_commit_date") for f in folders if f.version == version)
    text = f"commit `{commit[:_SHA_DIGITS]}`" + (f" ({date})" if date else "")
    if dirty:
        text += " with uncommitted changes to " + ", ".join(f"`{p}`" for p in dirty)
    return text
