"""The layers the tree shows hold: imports go down the layer order of docs/design.md (import-linter, the contract
in pyproject.toml), and the simulator-free packages import, and work, with SAPIEN and ManiSkill absent."""

from __future__ import annotations

import shutil
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

SIMULATOR_FREE = ("gleam_ms.core.config", "gleam_ms.core.presets", "gleam_ms.core.constants", "gleam_ms.core.scene",
                  "gleam_ms.core.atomic", "gleam_ms.core.file_digest", "gleam_ms.ops.depth", "gleam_ms.ops.mapping",
                  "gleam_ms.ops.mapping_depth", "gleam_ms.ops.padded_grid", "gleam_ms.ops.frontier",
                  "gleam_ms.ops.egocentric", "gleam_ms.ops.planning", "gleam_ms.ops.navigation", "gleam_ms.ops.metrics",
                  "gleam_ms.presentation.drawing", "gleam_ms.explorer", "gleam_ms.scene_builders.catalog",
                  "gleam_ms.scene_builders.ground_truth", "gleam_ms.scene_builders.scene_tensors", "gleam_ms.cli_common")


def _run_blocked(code: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter in which importing sapien or mani_skill fails."""
    prelude = textwrap.dedent("""
        import importlib.abc, sys
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in ("sapien", "mani_skill"):
                    raise ModuleNotFoundError(f"blocked: {name}", name=name)
                return None
        sys.meta_path.insert(0, Block())
    """)
    return subprocess.run([sys.executable, "-c", prelude + textwrap.dedent(code)], cwd=REPO, capture_output=True,
                          text=True, timeout=300)


def test_simulator_free_layers_import_without_the_simulator():
    result = _run_blocked(f"""
        import importlib, sys
        for name in {SIMULATOR_FREE!r}:
            importlib.import_module(name)
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("sapien", "mani_skill"))
        assert not loaded, loaded
        print("ok")
    """)
    assert result.returncode == 0 and result.stdout.strip().endswith("ok"), result.stderr[-2000:]


def test_the_ops_work_without_the_simulator():
    """A map update and a plan, end to end, with the simulator blocked."""
    result = _run_blocked("""
        import torch
        from gleam_ms.core.constants import FREE
        from gleam_ms.ops.mapping import OccupancyGrid
        from gleam_ms.ops.planning import geodesic_distance
        grid = OccupancyGrid(1, (40, 40), cell_size_m=0.1)
        points = torch.tensor([[[3.0, 2.0, 1.5], [1.0, 3.5, 1.5]]])
        grid.integrate(points, torch.ones(1, 2, dtype=torch.bool), torch.tensor([[2.0, 2.0]]), 1.5)
        free = grid.state() == FREE
        assert free.any()
        dist = geodesic_distance(free, torch.tensor([[20, 20]]))
        assert torch.isfinite(dist).any()
        print("ok")
    """)
    assert result.returncode == 0 and result.stdout.strip().endswith("ok"), result.stderr[-2000:]


def test_the_task_layer_needs_the_simulator():
    """The guard in gleam_ms/__init__ lets only a missing simulator through, and the task then says so."""
    result = _run_blocked("""
        import gleam_ms
        try:
            gleam_ms.register_envs()
        except ModuleNotFoundError as err:
            print("needs", err.name.split(".")[0])
    """)
    assert result.returncode == 0 and "needs " in result.stdout, result.stderr[-2000:]


def _installed_layout(target: Path) -> Path:
    """The package's Python files as an install lays them out: [tool.setuptools.package-dir] puts tasks/,
    scene_builders/ and checkpoints/ under gleam_ms/. An editable install maps them only at import time, which
    import-linter's scan of the gleam_ms folder does not see."""
    def not_python(folder: str, names: list[str]) -> set[str]:
        return {n for n in names if n == "__pycache__" or (not n.endswith(".py") and not (Path(folder) / n).is_dir())}

    package_dir = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    for package, folder in sorted(package_dir.items()):  # gleam_ms first, then the packages mapped into it
        shutil.copytree(REPO / folder, target / package.replace(".", "/"), ignore=not_python, dirs_exist_ok=True)
    return target


def _lint_imports(layout: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` with the repository's contracts over ``layout`` (which it puts first on the path)."""
    try:
        import importlinter  # noqa: F401
    except ModuleNotFoundError:  # a dev dependency: a missing one must not pass as a skipped check
        pytest.fail("import-linter is missing: pip install -e '.[dev]' (or make setup)")
    code = ("import sys; from importlinter.cli import lint_imports; "
            "sys.exit(lint_imports(config_filename=sys.argv[1], no_cache=True, no_logo=True))")
    return subprocess.run([sys.executable, "-c", code, str(REPO / "pyproject.toml")], cwd=layout, capture_output=True,
                          text=True, timeout=300)


def test_imports_go_down_the_layers(tmp_path):
    result = _lint_imports(_installed_layout(tmp_path))
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    assert "0 broken" in result.stdout, result.stdout[-2000:]


@pytest.mark.parametrize("module, line, reported", [
    ("core/constants.py", "from gleam_ms.tasks import explore", "gleam_ms.core.constants -> gleam_ms.tasks"),
    # Policies get an ExplorerView: one that imports the task (to read the env) is reported.
    ("policies/fbe.py", "from gleam_ms.tasks.explore import GleamExploreEnv",
     "policies and their predictors never import the task BROKEN"),
    ("explorer/core.py", "import sapien", "gleam_ms.explorer.core -> sapien"),
])
def test_a_planted_import_breaks_its_contract(tmp_path, module, line, reported):
    """The checks are not vacuous: an upward import, a policy importing the task and the core importing the
    simulator are each reported."""
    layout = _installed_layout(tmp_path)
    path = layout / "gleam_ms" / module
    path.write_text(path.read_text() + f"\n{line}  # noqa\n")
    result = _lint_imports(layout)
    assert result.returncode != 0 and reported in result.stdout, result.stdout[-4000:]
