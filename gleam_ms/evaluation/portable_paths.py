"""Result files record paths as a user types them: relative to the working folder, never the machine's own.

A result folder is committed and read on other machines; an absolute path (``/home/me/checkout/...``) says
where one run happened to live, not what it ran. :func:`portable_command` writes the command line as
``python -m gleam_ms.evaluate ...`` and :func:`portable_record` turns every absolute path under the working
folder in a record into a relative one (paths outside it stay: the user chose them).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Sequence

__all__ = ["portable_command", "portable_path", "portable_record"]

EVALUATOR_MODULE = "gleam_ms.evaluate"


def portable_path(value: str, cwd: Path) -> str:
    """``value`` relative to ``cwd`` if it is an absolute path inside it, else unchanged."""
    if not os.path.isabs(value):
        return value
    path, root = Path(value), Path(cwd).resolve()
    try:
        return str(path.resolve().relative_to(root)) if path.resolve().is_relative_to(root) else value
    except OSError:
        return value


def portable_command(argv: Sequence[str], cwd: Path) -> str:
    """The command line ``argv`` (``sys.argv``) as typed in ``cwd``: ``python -m gleam_ms.evaluate`` for the
    evaluator module, ``python PROGRAM`` otherwise, and the arguments' paths made portable."""
    program, *args = list(argv) or [""]
    module_file = Path(*EVALUATOR_MODULE.split(".")).with_suffix(".py")
    if Path(program).parts[-len(module_file.parts):] == module_file.parts:
        head = f"python -m {EVALUATOR_MODULE}"
    else:
        head = f"python {portable_path(program, cwd)}"
    return " ".join([head] + [portable_path(a, cwd) for a in args])


def portable_record(record: Any, cwd: Path) -> Any:
    """A copy of a JSON-like ``record`` whose string values are :func:`portable_path`\\ s."""
    if isinstance(record, dict):
        return {k: portable_record(v, cwd) for k, v in record.items()}
    if isinstance(record, (list, tuple)):
        return [portable_record(v, cwd) for v in record]
    return portable_path(record, cwd) if isinstance(record, str) else record
