"""Committed result files hold no machine paths, and the evaluator records commands as a user types them."""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

from gleam_ms.evaluation.portable_paths import portable_command, portable_record

REPO = Path(__file__).resolve().parents[1]
ABSOLUTE_PATH = re.compile(r'(?:^|[\s",=:\[])(/(?:work|tmp|home|root|Users|mnt|opt|var|private)/[^\s",]*)')


def _committed_result_files() -> list[Path]:
    listed = subprocess.run(["git", "-C", str(REPO), "ls-files", "results"], capture_output=True, text=True,
                            check=True).stdout.split()
    return [REPO / f for f in listed]


def test_no_committed_result_file_holds_an_absolute_path():
    files = _committed_result_files()
    assert any(f.name == "config.json" for f in files)
    found = {str(f.relative_to(REPO)): m.group(1) for f in files for m in [ABSOLUTE_PATH.search(f.read_text())] if m}
    assert not found, f"absolute machine paths in committed results: {found}"


def test_the_recorded_command_is_relative_to_the_working_folder(tmp_path):
    argv = [str(tmp_path / "venv/lib/site-packages/gleam_ms/evaluate.py"), "--policy",
            str(tmp_path / "checkpoints/x.zip"), "--out", str(tmp_path / "results/x"), "--starts", "/elsewhere/s.json"]
    assert portable_command(argv, tmp_path) == ("python -m gleam_ms.evaluate --policy checkpoints/x.zip "
                                                "--out results/x --starts /elsewhere/s.json")
    assert portable_command(["examples/evaluate.py", "--policy", "fbe"], tmp_path) == \
        "python examples/evaluate.py --policy fbe"
    record = {"settings": {"out": str(tmp_path / "r"), "budget": 50, "scenes": ["a", str(tmp_path / "m.glb")]}}
    assert portable_record(record, tmp_path) == {"settings": {"out": "r", "budget": 50, "scenes": ["a", "m.glb"]}}
