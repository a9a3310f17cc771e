"""Bad input on the command line: one ``error:`` line on stderr, exit status 2, no traceback (unless asked).

The entry points run as real subprocesses with input that is wrong the way a user gets it wrong (an
unknown scene spec, a result folder that was never written); the errors come from the project's own
checks, nothing is mocked.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from gleam_ms.cli_errors import USAGE_ERROR, error_line, run_cli

REPO = Path(__file__).resolve().parents[1]


def _run(args: list[str], tmp_path: Path, debug_env: bool = False) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "GLEAM_DEBUG"}
    if debug_env:
        env["GLEAM_DEBUG"] = "1"
    return subprocess.run([sys.executable, *args], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)


def _assert_one_error_line(proc: subprocess.CompletedProcess, starts_with: str) -> None:
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == USAGE_ERROR, proc.stderr
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert lines[0].startswith(starts_with), lines[0]
    assert lines[0].endswith("(--debug or GLEAM_DEBUG=1 shows the traceback)")


@pytest.mark.parametrize("entry", [["-m", "gleam_ms.scene_builders.stats", "nosuch:test"],
                                   [str(REPO / "examples" / "explore.py"), "--scenes", "nosuch:test"]],
                         ids=["stats", "explore.py"])
def test_unknown_scene_spec_is_one_line(tmp_path, entry):
    _assert_one_error_line(_run(entry, tmp_path), "error: unknown scene spec 'nosuch:test'; valid scene specs:")


def test_missing_result_folder_is_one_line(tmp_path):
    proc = _run(["-m", "gleam_ms.evaluate", "--compare", str(tmp_path / "never-run")], tmp_path)
    _assert_one_error_line(proc, f"error: {tmp_path / 'never-run' / 'summary.json'} does not exist")


def test_result_folder_in_use_is_one_line(tmp_path):
    out = tmp_path / "done"
    out.mkdir()
    (out / "episodes.csv").write_text((REPO / "results" / "random" / "episodes.csv").read_text())
    proc = _run(["-m", "gleam_ms.evaluate", "--policy", "random", "--scenes", "procthor-4-room:test:1",
                 "--out", str(out)], tmp_path)
    _assert_one_error_line(proc, f"error: {out} already holds ")
    assert "pass --resume" in proc.stderr
    assert (out / "episodes.csv").read_text() == (REPO / "results" / "random" / "episodes.csv").read_text()


@pytest.mark.parametrize("how", ["--debug", "GLEAM_DEBUG=1"])
def test_debug_keeps_the_traceback(tmp_path, how):
    args = ["-m", "gleam_ms.scene_builders.stats", "nosuch:test"] + (["--debug"] if how == "--debug" else [])
    proc = _run(args, tmp_path, debug_env=how != "--debug")
    assert proc.returncode == 1
    assert "Traceback (most recent call last)" in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("ValueError: unknown scene spec 'nosuch:test'")


def test_missing_checkpoint_is_one_line(tmp_path, capsys):
    from gleam_ms.policies.sb3_policy import load_sb3_policy

    missing = str(tmp_path / "final.zip")
    assert run_cli(lambda argv: load_sb3_policy(argv[0], env=None), [missing]) == USAGE_ERROR
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: no checkpoint at {missing!r}")


def test_run_cli_statuses_and_bugs():
    assert run_cli(lambda argv: None, []) == 0
    assert run_cli(lambda argv: 3, []) == 3
    with pytest.raises(RuntimeError):  # not bad input: a bug keeps its traceback
        run_cli(lambda argv: (_ for _ in ()).throw(RuntimeError("bug")), [])


def test_error_line_is_one_line_and_drops_keyerror_quotes():
    assert error_line(KeyError("scene 'x' has no field 'rooms'")) == "error: scene 'x' has no field 'rooms'"
    assert error_line(ValueError("first\n  second")) == "error: first second"
