"""The shared command-line vocabulary: one flag name for one thing in every entry point.

``--budget`` (keyframes per episode), ``--device {auto,cpu,gpu}``, ``--set FIELD=VALUE`` (an ``ExploreConfig``
override, JSON value, repeatable), ``--torch-threads`` and ``--learning-rate``. Older spellings (``--steps``,
``--max-episode-steps``, ``--backend``, ``--threads``, ``--lr``, ``--device cuda``) stay accepted, as aliases
that write the same ``dest`` (hidden in the argparse parsers, listed after the shared name by tyro), so no published
command breaks. :func:`configure_logging` shows a
command's log messages: the library logs its progress and warnings rather than printing them.

Two flavours of the same vocabulary. The command lines that mirror a dataclass (``python -m gleam_ms.evaluate``,
``examples/train_ppo.py``, ``examples/train_ans.py``) are derived from it with tyro, its fields annotated with
:data:`Device`, :data:`Overrides`, :data:`DebugFlag` and :func:`shared_flag`; the other entry points build argparse
parsers with the ``add_*`` helpers.
"""

from __future__ import annotations

import argparse
import json
import logging
from typing import Any, Annotated, Callable, Optional, Sequence

import tyro

from gleam_ms.cli_errors import DEBUG_HELP
from gleam_ms.core.config import parse_overrides

DEVICES = ("auto", "cpu", "gpu")
_DEVICE_ALIASES = {"cuda": "gpu"}
"""Older spellings of a device value (train_ppo's ``--device cuda``)."""


def configure_logging(level: int = logging.INFO) -> None:
    """Show log messages of ``level`` and above on stderr, as bare lines, unless logging is configured already.

    Called first in a command's ``main``: library code logs (so a caller can silence or redirect it), and a command
    run from the shell should still say what it does. A program that set up its own handlers keeps them.
    """
    if not logging.getLogger().handlers:
        logging.basicConfig(level=level, format="%(message)s")


def add_alias(parser: argparse.ArgumentParser, flags: Sequence[str], dest: str, **options: Any) -> None:
    """Hidden, deprecated ``flags`` writing ``dest`` (the same value as the flag they were renamed to)."""
    if flags:
        parser.add_argument(*flags, dest=dest, help=argparse.SUPPRESS, **options)


def device_value(text: str) -> str:
    """A ``--device`` value: auto, cpu or gpu (``cuda`` is read as gpu)."""
    value = _DEVICE_ALIASES.get(text, text)
    if value not in DEVICES:
        raise argparse.ArgumentTypeError(f"choose one of {', '.join(DEVICES)}, got {text!r}")
    return value


def resolve_device(device: str) -> str:
    """``auto`` -> gpu where CUDA is available, else cpu; cpu and gpu as they are."""
    if device != "auto":
        return device
    import torch

    return "gpu" if torch.cuda.is_available() else "cpu"


def add_budget(parser: argparse.ArgumentParser, default: Optional[int], help: str, old: Sequence[str] = (),
               dest: str = "budget") -> None:
    """``--budget N``: keyframes per episode (``old``: hidden former names)."""
    parser.add_argument("--budget", dest=dest, type=int, default=default, metavar="N", help=help)
    add_alias(parser, old, dest, type=int)


def add_device(parser: argparse.ArgumentParser, default: Optional[str] = "auto", help: str = "",
               old: Sequence[str] = (), dest: str = "device") -> None:
    """``--device {auto,cpu,gpu}`` of the simulation (``old``: hidden former names)."""
    parser.add_argument("--device", dest=dest, type=device_value, default=default, metavar="{auto,cpu,gpu}",
                        help=help or "simulation and rendering: auto (gpu when CUDA is available), cpu or gpu")
    add_alias(parser, old, dest, type=device_value)


def add_overrides(parser: argparse.ArgumentParser, default: Optional[list] = None, help: str = "") -> None:
    """``--set FIELD=VALUE``, repeatable: ExploreConfig overrides (read them with :func:`overrides`)."""
    parser.add_argument("--set", action="append", default=[] if default is None else default, metavar="FIELD=VALUE",
                        help=help or "ExploreConfig override (JSON value), repeatable, e.g. --set camera_height=32")


def overrides(items: Optional[Sequence[str]]) -> dict:
    """``--set`` items -> {field: value} (values parsed as JSON where they parse)."""
    return parse_overrides(items or [])


def add_torch_threads(parser: argparse.ArgumentParser, default: Optional[int], help: str = "",
                      old: Sequence[str] = ("--threads",)) -> None:
    """``--torch-threads N`` (``old``: hidden former names)."""
    parser.add_argument("--torch-threads", dest="torch_threads", type=positive_int, default=default, metavar="N",
                        help=help or "torch threads of this process")
    add_alias(parser, old, "torch_threads", type=positive_int)


def check_json_object(text: str, flag: str) -> dict:
    """``text`` parsed as a JSON object, or a ValueError naming ``flag`` (e.g. ``--env-kwargs``)."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{flag} must be a JSON object: {err}") from None
    if not isinstance(value, dict):
        raise ValueError(f"{flag} must be a JSON object")
    return value


def positive_int(text: str) -> int:
    """An ``argparse`` type: an integer >= 1 (argparse turns the error into one usage line)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


SHARED_FLAGS = {"max_episode_steps": ("--budget", ("--max-episode-steps",)),
                "learning_rate": ("--learning-rate", ("--lr",)), "torch_threads": ("--torch-threads", ("--threads",))}
"""Dataclass fields whose flag is a shared name: field -> (flag, former flags), read by :func:`shared_flag`. The
field keeps its name, so saved arguments (``args.json``, checkpoints) still load."""


# --- tyro: the same vocabulary as annotations of a command's dataclass fields ---------------------------------------

def _from_strings(parse: Callable[[str], Any]) -> Callable[[list[str]], Any]:
    """tyro's ``instance_from_str`` of an argparse ``type=`` function (tyro reports a ValueError's message)."""
    def instance(args: list[str]) -> Any:
        try:
            return parse(args[0])
        except argparse.ArgumentTypeError as err:
            raise ValueError(str(err)) from None
    return instance


Device = Annotated[str, tyro.constructors.PrimitiveConstructorSpec(
    nargs=1, metavar="{auto,cpu,gpu}", instance_from_str=_from_strings(device_value),
    is_instance=lambda value: isinstance(value, str), str_from_instance=lambda value: [value])]
"""A ``--device`` field: auto, cpu or gpu (``cuda`` is read as gpu)."""

Overrides = Annotated[tuple[str, ...], tyro.conf.UseAppendAction, tyro.conf.arg(metavar="FIELD=VALUE")]
"""A ``--set FIELD=VALUE`` field, repeatable (read it with :func:`overrides`)."""

DebugFlag = Annotated[bool, tyro.conf.arg(help=DEBUG_HELP)]
"""A ``--debug`` field: declared so ``--help`` lists it and the parser accepts it (``run_cli`` reads it)."""


def shared_flag(field_name: str, metavar: Optional[str] = None) -> Any:
    """The tyro ``arg`` marker of a field whose flag is a shared name (:data:`SHARED_FLAGS`), its old names still
    parsed. tyro lists aliases before the flag itself, so the shared name is given as the alias and the first old
    name as the flag: help and errors read ``--budget N, --max-episode-steps N``."""
    flag, old = SHARED_FLAGS[field_name]
    return tyro.conf.arg(name=old[0].removeprefix("--"), aliases=(flag, *old[1:]), metavar=metavar)
