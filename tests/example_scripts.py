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
    # Registered for good: dataclasses look their module up while the class is built, and tyro (the parsers of
    # train_ppo.py) reads each field's help from the class's source, which inspect finds through sys.modules.
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module
