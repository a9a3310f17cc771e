"""Installed, not checked out: a wheel of this tree, installed into a folder of its own, runs every named policy.

The wheel is built from a copy of the work tree (the build writes ``build/`` and egg-info next to the sources)
and installed with ``pip install --target``; the evaluator then runs from a folder outside the repository, with
that folder first on the path, so nothing can come from the checkout.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]  # the tests' own checkout, which they build from (not package code)
SKIP = shutil.ignore_patterns(".git", ".venv", "venv", "build", "runs", "outputs", "*.egg-info", "__pycache__",
                              ".pytest_cache", "results", "docs", "benchmarks", "tests")

pytestmark = [pytest.mark.render, pytest.mark.slow]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """The folder a wheel of this tree was installed into."""
    work = tmp_path_factory.mktemp("wheel")
    source = work / "src"
    shutil.copytree(REPO, source, ignore=SKIP)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run(pip + ["wheel", "--no-deps", "--no-build-isolation", "-w", str(work / "dist"), str(source)],
                   check=True, capture_output=True, timeout=300)
    wheel = next((work / "dist").glob("gleam_ms-*.whl"))
    target = work / "site"
    subprocess.run(pip + ["install", "--no-deps", "--target", str(target), str(wheel)], check=True,
                   capture_output=True, timeout=300)
    return target


def test_every_named_policy_runs_from_the_installed_wheel(installed, tmp_path):
    from gleam_ms.policies import policy_names

    names = policy_names()
    assert "gleam" in names and {"ans", "occant", "upen", "anm"} <= set(names)
    script = tmp_path / "run_all.py"
    script.write_text(textwrap.dedent(f"""
        import sys
        import gleam_ms
        from gleam_ms import checkpoints
        from gleam_ms.evaluate import main
        assert gleam_ms.__file__.startswith({str(installed)!r}), gleam_ms.__file__
        assert checkpoints.path("gleam").startswith({str(installed)!r})
        for name in {names!r}:
            rc = main(["--policy", name, "--scenes", "procthor-4-room:test:1", "--episodes-per-scene", "1",
                       "--budget", "1", "--set", "camera_width=32", "--set", "camera_height=32", "--no-progress",
                       "--fail-fast", "--out", "out_" + name])
            assert rc in (0, None), (name, rc)
            print("ran", name, flush=True)
    """))
    env = dict(os.environ, PYTHONPATH=str(installed))
    result = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:]
    for name in names:
        assert f"ran {name}" in result.stdout
        assert (tmp_path / f"out_{name}" / "summary.json").is_file()
