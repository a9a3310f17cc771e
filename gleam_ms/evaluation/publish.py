"""The published tables, generated from committed result folders: ``python -m gleam_ms.evaluation.publish``.

A Markdown page keeps its prose; every generated table sits between two markers that name its kind and its
result folders (paths from the repository root, each with an optional row label)::

    <!-- table:main results/random=Random results/fbe=FBE "results/ppo=PPO, sampled" -->
    | Exploration policy | Overall Cov. ↑ | ...
    <!-- /table -->

and one code-version block states the commit the rows come from::

    <!-- code-version -->
    Every row of the generated tables on this page comes from commit `0123abcd45` (2026-01-31) (...).
    <!-- /code-version -->

The command rewrites what lies between the markers from the folders (atomic write); ``--check`` only compares
and exits 1 when a page differs from its folders. Marker grammar, kinds and checks: docs/evaluation.md,
"Publishing tables".
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import math
import re
import shlex
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Callable, Optional, Sequence

from gleam_ms.evaluation.paper_tables import paired_table, paper_main_table, paper_noise_table
from gleam_ms.evaluation.machine import read_code_version
from gleam_ms.evaluation.result_files import write_json_atomic, write_text_atomic, read_episodes
from gleam_ms.evaluation.summary import layout_coverage_mean, summarize
from gleam_ms.evaluation.tables import details_table, main_table

PUBLISHED_FILES = ("summary.json", "episodes.csv", "config.json", "starts.json")
"""The files every published result folder holds (committed under ``results/``; ``curves.csv`` too when a plot
needs it)."""

DEFAULT_DOCS = ("README.md", "docs/results.md")
"""The pages with generated tables, relative to the repository root."""

COMMAND = "python -m gleam_ms.evaluation.publish"

# A marker is not in a fenced code block and not right after a backtick (docs that show a marker as code); a table
# marker starts a line.
_TABLE_BLOCK = re.compile(r"^(<!-- table:(?P<spec>[^\n]*?) -->)(?P<body>.*?)((?<!`)<!-- /table -->)",
                          re.DOTALL | re.MULTILINE)
_VERSION_BLOCK = re.compile(r"((?<!`)<!-- code-version(?P<options>[^>\n]*?) -->)(?P<body>.*?)"
                            r"((?<!`)<!-- /code-version -->)", re.DOTALL)
_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})[^\n]*\n.*?(?:^ {0,3}\1[`~]* *$|\Z)", re.DOTALL | re.MULTILINE)
_VERSION_OPTIONS = ("allow-mixed", "allow-dirty")
_SHA_DIGITS = 10


# ---------------------------------------------------------------------------------------------------------------
# result folders


@dataclasses.dataclass(frozen=True)
class ResultFolder:
    """One published result folder, read and checked: its summary and episode rows agree."""

    path: str
    """As the marker names it (relative to the repository root)."""
    summary: dict
    episodes: list[dict]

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
        failed = sorted(summary.get("failed_episodes", {}))
        why = f"episodes {', '.join(failed)} raised" if failed else "episodes still to run"
        raise ValueError(f"{name} is an incomplete run (summary.json complete=false: {why}); finish it with "
                         "gleam_ms.evaluate --resume before publishing it")
    episodes = sorted(read_episodes(folder / "episodes.csv"), key=lambda r: (r["scene_index"], r["episode"]))
    _check_summary_matches(name, summary, episodes)
    with open(folder / "starts.json") as f:
        starts = json.load(f).get("scenes", {})
    _check_starts_match(name, episodes, starts)
    return ResultFolder(name, summary, episodes)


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


def _check_shared_starts(folders: Sequence[ResultFolder], where: str) -> None:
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


# ---------------------------------------------------------------------------------------------------------------
# table kinds


def _fmt_pct(digits: int) -> Callable[[float], str]:
    return lambda v: "-" if not math.isfinite(v) else f"{100 * v:.{digits}f}%"


def _fmt_num(digits: int, unit: str = "") -> Callable[[float], str]:
    return lambda v: "-" if not math.isfinite(v) else f"{v:.{digits}f}{unit}"


@dataclasses.dataclass(frozen=True)
class _Column:
    header: str
    metric: str
    """A key of ``summary["overall"]``; ``episodes`` is the episode count."""
    fmt: Callable[[float], str]

    def cell(self, folder: ResultFolder) -> str:
        if self.metric == "episodes":
            return str(folder.summary["num_episodes"])
        if self.metric == "coverage_2d":
            return self.fmt(layout_coverage_mean(folder.summary))
        return self.fmt(folder.summary["overall"][self.metric]["mean"])



_SHORT_COLUMNS = (
    _Column("2D coverage", "coverage_2d", _fmt_pct(1)), _Column("3D coverage", "coverage_3d", _fmt_pct(1)),
    _Column("AUC (of the target)", "auc", _fmt_pct(1)), _Column("Chamfer (2D)", "chamfer", _fmt_num(2, " m")),
    _Column("keyframes", "keyframes", _fmt_num(1)), _Column("collisions / ep.", "collisions", _fmt_num(2)),
    _Column("success", "success", _fmt_pct(1)))
_NOISE_COLUMNS = (
    _Column("episodes", "episodes", str), _Column("Cov. 2D", "coverage_2d", _fmt_pct(1)),
    _Column("AUC", "auc", _fmt_pct(1)), _Column("CD", "chamfer", _fmt_num(2, "m")),
    _Column("Cov. 3D", "coverage_3d", _fmt_pct(1)), _Column("collisions / ep.", "collisions", _fmt_num(2)),
    _Column("success", "success", _fmt_pct(0)))
_END_REASONS = ("budget", "stalled", "collision", "success", "stagnation")


_Rows = Sequence[tuple[str, ResultFolder]]
"""(row label, folder) of a table, in order."""


def _column_table(columns: Sequence[_Column], default_head: str) -> Callable[[_Rows, str], str]:
    def table(rows: _Rows, head: str = "") -> str:
        lines = [_row([head or default_head] + [c.header for c in columns]), "|" + "---|" * (len(columns) + 1)]
        lines += [_row([label] + [c.cell(folder) for c in columns]) for label, folder in rows]
        return "\n".join(lines) + "\n"
    return table


def _endings_table(rows: _Rows, head: str = "") -> str:
    """How the episodes ended (counts per ``end_reason``), rejected goals and episodes without a move."""
    lines = [_row([head or "policy", "episodes", *_END_REASONS, "rejected goals / ep.", "no move"]),
             "|" + "---|" * (len(_END_REASONS) + 4)]
    for label, folder in rows:
        reasons = Counter(r["end_reason"] for r in folder.episodes)
        lines.append(_row([label, str(len(folder.episodes)), *(str(reasons[k]) for k in _END_REASONS),
                           f"{folder.summary['overall']['rejected_goals']['mean']:.1f}",
                           str(sum(r["keyframes"] == 0 for r in folder.episodes))]))
    return "\n".join(lines) + "\n"


def _summary_table(render: Callable[[Sequence[tuple[str, dict]]], str]) -> Callable[..., str]:
    def table(rows: _Rows, head: str = "") -> str:
        text = render([(label, folder.summary) for label, folder in rows])
        return text.replace("Exploration policy", head, 1) if head else text
    return table


TABLE_KINDS: dict[str, Callable[..., str]] = {
    "main": _summary_table(main_table),
    "details": _summary_table(details_table),
    "short": _column_table(_SHORT_COLUMNS, "policy"),
    "noise": _column_table(_NOISE_COLUMNS, "noise"),
    "endings": _endings_table,
    "paper": paper_main_table,
    "paper_noise": paper_noise_table,
    "paired": paired_table,
}
"""Marker kind -> table: ``main`` (the paper's main table, per scene group), ``details`` (episodes, 3D metrics,
keyframes, trajectory, collisions, success, wall time), ``short`` (the README's one-line-per-method table),
``noise`` (the noise-robustness table), ``endings`` (end reasons, rejected goals, episodes without a move),
``paper`` / ``paper_noise`` (ours beside the paper's main / noise table), ``paired`` (every row against the
first), all with paired standard errors (
:mod:`gleam_ms.evaluation.paper_tables`)."""


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


# ---------------------------------------------------------------------------------------------------------------
# markers


@dataclasses.dataclass(frozen=True)
class TableSpec:
    """What one ``<!-- table:... -->`` marker asks for."""

    kind: str
    folders: tuple[str, ...]
    labels: tuple[Optional[str], ...]
    head: str = ""
    """The first column's header ("" for the kind's own)."""


def parse_table_spec(spec: str, where: str) -> TableSpec:
    """``KIND [head=TEXT] FOLDER[=LABEL] ...`` (shell quoting for spaces) -> :class:`TableSpec`.

    Folder tokens are paths with a ``/`` (``results/fbe``); ``head=...`` names the first column.
    """
    try:
        tokens = shlex.split(spec)
    except ValueError as exc:
        raise ValueError(f"{where}: cannot read the marker <!-- table:{spec} --> ({exc}); quote labels with "
                         "spaces as \"results/x=My label\"") from None
    if not tokens or tokens[0] not in TABLE_KINDS:
        raise ValueError(f"{where}: <!-- table:{spec} --> has kind {tokens[0] if tokens else ''!r}; kinds: "
                         f"{', '.join(TABLE_KINDS)}")
    head, folders, labels = "", [], []
    for token in tokens[1:]:
        path, _, label = token.partition("=")
        if path == "head":
            head = label
        elif "/" in path:
            folders.append(path.rstrip("/"))
            labels.append(label or None)
        else:
            raise ValueError(f"{where}: {token!r} in <!-- table:{spec} --> is neither head=TEXT nor a result "
                             "folder path such as results/fbe or results/fbe=FBE")
    if not folders:
        raise ValueError(f"{where}: <!-- table:{spec} --> names no result folder")
    return TableSpec(tokens[0], tuple(folders), tuple(labels), head)


def _blocks_of(pattern: re.Pattern, text: str) -> list[re.Match]:
    """The marker blocks of ``pattern`` in ``text``, outside fenced code blocks (matched on a copy with the fences
    blanked out, which is ``text`` itself wherever a block lies)."""
    masked = _FENCE.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), text)
    return list(pattern.finditer(masked))


def _substitute(pattern: re.Pattern, text: str, replace: Callable[[re.Match], str]) -> str:
    """``text`` with each block of :func:`_blocks_of` replaced by ``replace(match)``."""
    out, end = [], 0
    for match in _blocks_of(pattern, text):
        out += [text[end:match.start()], replace(match)]
        end = match.end()
    return "".join(out) + text[end:]


def _line_of(text: str, offset: int) -> int:
    return text.count("\n", 0, offset) + 1


def table_specs(text: str, doc: str) -> list[tuple[int, TableSpec]]:
    """The (line, spec) of every table block of a page."""
    return [(_line_of(text, m.start()), parse_table_spec(m.group("spec"), f"{doc}:{_line_of(text, m.start())}"))
            for m in _blocks_of(_TABLE_BLOCK, text)]


def _version_line(folders: Sequence[ResultFolder], options: set[str], where: str) -> str:
    """The sentence stating the code version of every row on a page; raises when rows are not from one clean
    commit unless the marker allows it."""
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
                f"(`{COMMAND}` rebuilds them from the result folders).")
    listing = "; ".join(f"{_describe(v, folders)}: {', '.join(f'`{p}`' for p in paths)}"
                        for v, paths in by_version.items())
    return (f"The rows of the generated tables on this page come from {len(by_version)} code versions: {listing} "
            f"(`{COMMAND}` rebuilds them from the result folders).")


def _describe(version: tuple[Optional[str], tuple[str, ...]], folders: Sequence[ResultFolder]) -> str:
    commit, dirty = version
    if commit is None:
        return "an unrecorded code version"
    date = next(f.summary.get("git_commit_date") for f in folders if f.version == version)
    text = f"commit `{commit[:_SHA_DIGITS]}`" + (f" ({date})" if date else "")
    if dirty:
        text += " with uncommitted changes to " + ", ".join(f"`{p}`" for p in dirty)
    return text


# ---------------------------------------------------------------------------------------------------------------
# pages


def render_page(text: str, doc: str, root: Path, options: frozenset[str] = frozenset()) -> str:
    """``text`` with every generated block rebuilt from its result folders.

    Args:
        text: the page.
        doc: its name, for messages.
        root: the directory the marker paths are relative to (the repository root).
        options: ``allow-mixed`` / ``allow-dirty`` to add to the page's code-version marker.

    Raises:
        ValueError: a bad marker, a bad folder, rows from several code versions (unless allowed), table
            blocks without a code-version block.
    """
    cache: dict[str, ResultFolder] = {}

    def folder(name: str) -> ResultFolder:
        if name not in cache:
            cache[name] = load_folder(root, name)
        return cache[name]

    def table(match: re.Match) -> str:
        where = f"{doc}:{_line_of(text, match.start())}"
        spec = parse_table_spec(match.group("spec"), where)
        folders = [folder(name) for name in spec.folders]
        _check_shared_starts(folders, where)
        rows = [(label or f.summary.get("policy_label") or Path(f.path).name, f)
                for label, f in zip(spec.labels, folders)]
        return match.group(1) + "\n" + TABLE_KINDS[spec.kind](rows, spec.head) + match.group(4)

    tables, versions = len(_blocks_of(_TABLE_BLOCK, text)), len(_blocks_of(_VERSION_BLOCK, text))
    if not tables:
        if versions:
            raise ValueError(f"{doc}: a <!-- code-version --> block but no <!-- table:... --> block to state it for")
        return text
    if versions != 1:
        raise ValueError(f"{doc}: has {versions} <!-- code-version --> blocks; a page with generated tables "
                         "needs exactly one, e.g. a line <!-- code-version --><!-- /code-version --> below its title")
    page = _substitute(_TABLE_BLOCK, text, table)

    def version(match: re.Match) -> str:
        marked = set(match.group("options").split())
        unknown = marked - set(_VERSION_OPTIONS)
        if unknown:
            raise ValueError(f"{doc}: unknown code-version option(s) {sorted(unknown)}; options: "
                             f"{', '.join(_VERSION_OPTIONS)}")
        marked |= set(options)
        opening = "<!-- code-version" + "".join(f" {o}" for o in _VERSION_OPTIONS if o in marked) + " -->"
        line = _version_line(list(cache.values()), marked, f"{doc}:{_line_of(page, match.start())}")
        if match.start() == 0 or page[match.start() - 1] == "\n":
            # a comment that starts a line is an HTML block to its end: the sentence gets its own line (paragraph)
            line = "\n" + line + "\n"
        return opening + line + match.group(4)

    return _substitute(_VERSION_BLOCK, page, version)


def page_differences(doc: Path, root: Path) -> list[str]:
    """Where ``doc`` differs from what its result folders give: one message (with a diff) per block, empty when
    it matches."""
    text = doc.read_text()
    name = _relative(doc, root)
    wanted = render_page(text, name, root)
    if wanted == text:
        return []
    out = []
    for old, new in zip(_blocks(text), _blocks(wanted)):
        if old[1] != new[1]:
            diff = "\n".join(difflib.unified_diff(old[1].splitlines(), new[1].splitlines(), "in the page",
                                                  "from the result folders", lineterm="", n=0))
            out.append(f"{name}:{old[0]}: this block differs from its result folders:\n{diff}")
    return out or [f"{name} differs from its result folders"]


def _blocks(text: str) -> list[tuple[int, str]]:
    blocks = [(m.start(), m.group(0)) for m in _blocks_of(_TABLE_BLOCK, text)]
    blocks += [(m.start(), m.group(0)) for m in _blocks_of(_VERSION_BLOCK, text)]
    return [(_line_of(text, start), body) for start, body in sorted(blocks)]


def _relative(doc: Path, root: Path) -> str:
    try:
        return str(doc.resolve().relative_to(root.resolve()))
    except ValueError:
        return str(doc)


def referenced_folders(doc: Path) -> set[str]:
    """The result folders a page's table markers name."""
    text = doc.read_text()
    return {f for _, spec in table_specs(text, str(doc)) for f in spec.folders}


def stamp_code_version(folder: Path, tree: Path) -> dict:
    """Record in ``folder/summary.json`` the code version of the work tree ``tree`` it was evaluated from, for a
    run of an evaluator that predates ``git_commit`` in summaries; the tree must still be at that version.

    Returns the fields written (those of :func:`~gleam_ms.evaluation.machine.read_code_version` and
    ``code_version_stamped: true``).

    Raises:
        ValueError: the summary already records a commit, or ``tree`` is not the root of a git work tree.
    """
    path = folder / "summary.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist: --stamp takes result folders")
    with open(path) as f:
        summary = json.load(f)
    if summary.get("git_commit"):
        raise ValueError(f"{path} already records git_commit {summary['git_commit']}; nothing to stamp")
    version = read_code_version(tree)
    if version["git_commit"] is None:
        raise ValueError(f"{tree} is not the root of a git work tree: name the checkout the run was started from")
    _check_run_came_from(folder, tree, version["git_commit"])
    version["code_version_stamped"] = True
    write_json_atomic(path, {**summary, **version})
    return version


def _check_run_came_from(folder: Path, tree: Path, commit: str) -> None:
    """The run of ``folder`` was started from ``tree`` (its recorded command line), and ``tree`` was already at
    ``commit`` when the run started."""
    with open(folder / "config.json") as f:
        config = json.load(f)
    program = Path((config.get("command") or " ").split()[0])
    if program.is_absolute() and not program.resolve().is_relative_to(tree.resolve()):
        raise ValueError(f"{folder} was run by {program}, which is not in {tree}: name the checkout it was started "
                         "from")
    committed = subprocess.run(["git", "-C", str(tree), "show", "-s", "--format=%ct", commit], capture_output=True,
                               text=True).stdout.strip()
    started = config.get("started")
    if committed and started and int(committed) > time.mktime(time.strptime(started, "%Y-%m-%d %H:%M:%S")):
        raise ValueError(f"{tree} is at commit {commit[:_SHA_DIGITS]}, made after the run of {folder} started "
                         f"({started}): the checkout has moved on since, its version is not the run's")


# ---------------------------------------------------------------------------------------------------------------
# command line


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=COMMAND, description="Rebuild (or --check) the generated tables of Markdown "
                                "pages from the result folders their <!-- table:... --> markers name.")
    p.add_argument("docs", nargs="*", default=list(DEFAULT_DOCS),
                   help="pages to rebuild, relative to the current directory")
    p.add_argument("--root", default=".", help="directory the markers' folder paths are relative to")
    p.add_argument("--check", action="store_true",
                   help="change nothing; exit 1 and show the differences when a page is not what its folders give")
    p.add_argument("--allow-mixed", action="store_true",
                   help="accept rows from several commits (recorded in the page's code-version marker)")
    p.add_argument("--allow-dirty", action="store_true",
                   help="accept rows run with uncommitted code changes (recorded in the marker)")
    p.add_argument("--stamp", nargs="+", metavar="DIR", default=None,
                   help="instead: record the code version of --tree in these result folders (runs of an evaluator "
                        "that did not record git_commit yet), then exit")
    p.add_argument("--tree", default=None, help="with --stamp: the checkout the runs were started from, unchanged")
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    from gleam_ms.cli_errors import add_debug_flag

    args = add_debug_flag(build_parser()).parse_args(argv)
    if args.stamp:
        if not args.tree:
            raise ValueError("--stamp needs --tree PATH, the checkout the runs were started from")
        for folder in args.stamp:
            version = stamp_code_version(Path(folder), Path(args.tree))
            state = "with uncommitted changes to " + ", ".join(version["git_dirty_files"]) if version["git_dirty"] \
                else "clean"
            print(f"{folder}: git_commit {version['git_commit']} ({state}) recorded")
        return 0
    root = Path(args.root)
    options = frozenset(o for o, on in (("allow-mixed", args.allow_mixed), ("allow-dirty", args.allow_dirty)) if on)
    if args.check and options:
        raise ValueError("--check compares the pages as they are: their code-version markers already say what is "
                         "allowed; drop --allow-mixed / --allow-dirty")
    problems = []
    for name in args.docs:
        doc = Path(name)
        if not doc.is_file():
            raise FileNotFoundError(f"{doc} does not exist; name Markdown pages with generated tables")
        if args.check:
            problems += page_differences(doc, root)
            continue
        text = doc.read_text()
        page = render_page(text, name, root, options)
        if page != text:
            write_text_atomic(doc, page)
            print(f"{name}: tables rebuilt")
        else:
            print(f"{name}: up to date")
    if problems:
        print("\n\n".join(problems), file=sys.stderr)
        rerun = " ".join([COMMAND, *args.docs] + ([] if args.root == "." else ["--root", args.root]))
        print(f"\n{len(problems)} block(s) differ from the result folders: run `{rerun}` (and commit the pages), "
              "or fix the folders", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    from gleam_ms.cli_errors import run_cli

    sys.exit(run_cli(main))
