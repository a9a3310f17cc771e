"""Load a script of examples/ as a module (the tests read its dataclasses and parsers without running it)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

REPO = Path(__file__).resolve().parents[1]


def load_example(name: str, as_name: str) -> ModuleType:
    """examples/<name>.py, imported under the module name ``as_name``."""
    spec = importlib.util.spec_from_file_location(as_name, REPO / "examples" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up while the class is built
    try:
        spec.loader.exec_module(module)
    finally:
        del sys.modules[spec.name]
    return module
