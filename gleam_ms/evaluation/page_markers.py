"""The generated blocks of a Markdown page: ``<!-- table:... -->`` and ``<!-- code-version -->`` markers, found
outside fenced code blocks, parsed, and replaced (marker grammar: docs/evaluation.md, "Publishing tables")."""

from __future__ import annotations

import dataclasses
import re
import shlex
from typing import Callable, Optional

from gleam_ms.evaluation.table_kinds import TABLE_KINDS

__all__ = ["TABLE_BLOCK", "VERSION_BLOCK", "VERSION_OPTIONS", "TableSpec", "parse_table_spec", "blocks_of",
           "substitute", "line_of", "table_specs", "marker_blocks"]

# A marker is not in a fenced code block and not right after a backtick (docs that show a marker as code); a table
# marker starts a line.
TABLE_BLOCK = re.compile(r"^(<!-- table:(?P<spec>[^\n]*?) -->)(?P<body>.*?)((?<!`)<!-- /table -->)",
                         re.DOTALL | re.MULTILINE)
VERSION_BLOCK = re.compile(r"((?<!`)<!-- code-version(?P<options>[^>\n]*?) -->)(?P<body>.*?)"
                           r"((?<!`)<!-- /code-version -->)", re.DOTALL)
_FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})[^\n]*\n.*?(?:^ {0,3}\1[`~]* *$|\Z)", re.DOTALL | re.MULTILINE)
VERSION_OPTIONS = ("allow-mixed", "allow-dirty")
"""What a ``<!-- code-version ... -->`` marker may allow (:func:`gleam_ms.evaluation.page_version.version_sentence`)."""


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


def blocks_of(pattern: re.Pattern, text: str) -> list[re.Match]:
    """The marker blocks of ``pattern`` in ``text``, outside fenced code blocks (matched on a copy with the fences
    blanked out, which is ``text`` itself wherever a block lies)."""
    masked = _FENCE.sub(lambda m: re.sub(r"[^\n]", " ", m.group(0)), text)
    return list(pattern.finditer(masked))


def substitute(pattern: re.Pattern, text: str, replace: Callable[[re.Match], str]) -> str:
    """``text`` with each block of :func:`blocks_of` replaced by ``replace(match)``."""
    out, end = [], 0
    for match in blocks_of(pattern, text):
        out += [text[end:match.start()], replace(match)]
        end = match.end()
    return "".join(out) + text[end:]


def line_of(text: str, offset: int) -> int:
    """The 1-based line of ``text`` that character ``offset`` is on."""
    return text.count("\n", 0, offset) + 1


def table_specs(text: str, doc: str) -> list[tuple[int, TableSpec]]:
    """The (line, spec) of every table block of a page."""
    return [(line_of(text, m.start()), parse_table_spec(m.group("spec"), f"{doc}:{line_of(text, m.start())}"))
            for m in blocks_of(TABLE_BLOCK, text)]


def marker_blocks(text: str) -> list[tuple[int, str]]:
    """(line, whole block) of every table and code-version block of a page, in page order."""
    blocks = [(m.start(), m.group(0)) for m in blocks_of(TABLE_BLOCK, text)]
    blocks += [(m.start(), m.group(0)) for m in blocks_of(VERSION_BLOCK, text)]
    return [(line_of(text, start), body) for start, body in sorted(blocks)]
