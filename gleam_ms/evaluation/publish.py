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
"Publishing tables". The jobs: :mod:`~gleam_ms.evaluation.result_folder` (reading and checking a folder),
:mod:`~gleam_ms.evaluation.table_kinds` (the tables), :mod:`~gleam_ms.evaluation.page_markers` (finding and
replacing the blocks), :mod:`~gleam_ms.evaluation.page_version` (the code-version sentence); this module
rebuilds or checks pages with them.
"""

from __future__ import annotations

import argparse
import difflib
import re
import sys
from pathlib import Path
from typing import Optional, Sequence

from gleam_ms.evaluation.page_markers import (TABLE_BLOCK, VERSION_BLOCK, VERSION_OPTIONS, blocks_of, line_of,
                                              marker_blocks, parse_table_spec, substitute, table_specs)
from gleam_ms.evaluation.page_version import version_sentence
from gleam_ms.evaluation.result_files import write_text_atomic
from gleam_ms.evaluation.result_folder import ResultFolder, check_shared_starts, load_folder
from gleam_ms.evaluation.scale_tables import privileged_label
from gleam_ms.evaluation.table_kinds import TABLE_KINDS

DEFAULT_DOCS = ("README.md", "docs/results.md")
"""The pages with generated tables, relative to the repository root."""

COMMAND = "python -m gleam_ms.evaluation.publish"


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
        where = f"{doc}:{line_of(text, match.start())}"
        spec = parse_table_spec(match.group("spec"), where)
        folders = [folder(name) for name in spec.folders]
        check_shared_starts(folders, where)
        # A privileged row (the oracle reads ground truth) says so in every table, whatever its marker calls it.
        rows = [(privileged_label(label or f.summary.get("policy_label") or Path(f.path).name, f), f)
                for label, f in zip(spec.labels, folders)]
        return match.group(1) + "\n" + TABLE_KINDS[spec.kind](rows, spec.head) + match.group(4)

    tables, versions = len(blocks_of(TABLE_BLOCK, text)), len(blocks_of(VERSION_BLOCK, text))
    if not tables:
        if versions:
            raise ValueError(f"{doc}: a <!-- code-version --> block but no <!-- table:... --> block to state it for")
        return text
    if versions != 1:
        raise ValueError(f"{doc}: has {versions} <!-- code-version --> blocks; a page with generated tables "
                         "needs exactly one, e.g. a line <!-- code-version --><!-- /code-version --> below its title")
    page = substitute(TABLE_BLOCK, text, table)

    def version(match: re.Match) -> str:
        marked = set(match.group("options").split())
        unknown = marked - set(VERSION_OPTIONS)
        if unknown:
            raise ValueError(f"{doc}: unknown code-version option(s) {sorted(unknown)}; options: "
                             f"{', '.join(VERSION_OPTIONS)}")
        marked |= set(options)
        opening = "<!-- code-version" + "".join(f" {o}" for o in VERSION_OPTIONS if o in marked) + " -->"
        line = version_sentence(list(cache.values()), marked, f"{doc}:{line_of(page, match.start())}", COMMAND)
        if match.start() == 0 or page[match.start() - 1] == "\n":
            # a comment that starts a line is an HTML block to its end: the sentence gets its own line (paragraph)
            line = "\n" + line + "\n"
        return opening + line + match.group(4)

    return substitute(VERSION_BLOCK, page, version)


def page_differences(doc: Path, root: Path) -> list[str]:
    """Where ``doc`` differs from what its result folders give: one message (with a diff) per block, empty when
    it matches."""
    text = doc.read_text()
    name = _relative(doc, root)
    wanted = render_page(text, name, root)
    if wanted == text:
        return []
    out = []
    for old, new in zip(marker_blocks(text), marker_blocks(wanted)):
        if old[1] != new[1]:
            diff = "\n".join(difflib.unified_diff(old[1].splitlines(), new[1].splitlines(), "in the page",
                                                  "from the result folders", lineterm="", n=0))
            out.append(f"{name}:{old[0]}: this block differs from its result folders:\n{diff}")
    return out or [f"{name} differs from its result folders"]


def _relative(doc: Path, root: Path) -> str:
    try:
        return str(doc.resolve().relative_to(root.resolve()))
    except ValueError:
        return str(doc)


def referenced_folders(doc: Path) -> set[str]:
    """The result folders a page's table markers name."""
    text = doc.read_text()
    return {f for _, spec in table_specs(text, str(doc)) for f in spec.folders}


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
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    from gleam_ms.cli_errors import add_debug_flag

    args = add_debug_flag(build_parser()).parse_args(argv)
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
