"""Bad input on the command line ends in one line, ``error: ...`` on stderr, and exit status 2.

Every entry point (``python -m gleam_ms.evaluate``, ``python -m gleam_ms.scene_builders.stats``,
``examples/*.py``) runs its ``main`` through :func:`run_cli`. The errors the code raises for what a user
typed or pointed at (an unknown scene spec, a missing checkpoint, a bad ``--set`` value) are
:data:`USER_ERRORS`; their messages already say what is wrong and how to fix it, so the traceback only
hides that line. ``--debug`` (declare it with :func:`add_debug_flag`) or ``GLEAM_DEBUG=1`` keeps the
traceback. Any other exception is a bug and keeps its traceback always.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from typing import Callable, Optional, Sequence

USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, KeyError, FileNotFoundError, FileExistsError,
                                                NotADirectoryError, IsADirectoryError)
"""Exceptions that mean bad input (``KeyError``: a name missing from a user's spec or file;
``FileExistsError``: an output folder that already holds results the command would overwrite)."""

DEBUG_ENV = "GLEAM_DEBUG"
DEBUG_HELP = f"show the full Python traceback of an error (or set {DEBUG_ENV}=1)"
"""The help of ``--debug`` in every entry point."""
USAGE_ERROR = 2  # argparse's exit status for bad arguments, used for every bad input


def add_debug_flag(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Declare ``--debug`` on ``parser`` (so ``--help`` lists it and the parser accepts it)."""
    parser.add_argument("--debug", action="store_true", help=DEBUG_HELP)
    return parser


def debug_requested(argv: Sequence[str]) -> bool:
    """Whether ``argv`` has ``--debug`` or the environment has ``GLEAM_DEBUG=1``."""
    if os.environ.get(DEBUG_ENV, "") not in ("", "0"):
        return True
    flag = argparse.ArgumentParser(add_help=False)
    flag.add_argument("--debug", action="store_true")
    return flag.parse_known_args(list(argv))[0].debug


def error_line(exc: BaseException) -> str:
    """The exception's message as one line (a ``KeyError``'s without the quotes its ``str`` adds)."""
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    text = re.sub(r"\s*\n\s*", " ", text.strip()) or type(exc).__name__
    return f"error: {text}"


def run_cli(main: Callable[[list[str]], Optional[int]], argv: Optional[Sequence[str]] = None) -> int:
    """Run ``main(argv)`` and return its exit status; bad input becomes one ``error:`` line and status 2.

    Args:
        main: the entry point; takes the argument list (without the program name), returns an exit
            status or None for success.
        argv: the arguments; ``sys.argv[1:]`` by default.

    Returns:
        ``main``'s status (0 for None), or 2 after printing the error line for a :data:`USER_ERRORS`
        exception (re-raised instead with ``--debug`` or ``GLEAM_DEBUG=1``).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        status = main(args)
    except USER_ERRORS as exc:
        if debug_requested(args):
            raise
        print(f"{error_line(exc)}  (--debug or {DEBUG_ENV}=1 shows the traceback)", file=sys.stderr)
        return USAGE_ERROR
    return 0 if status is None else int(status)
