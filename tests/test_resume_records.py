"""Every committed result folder still resumes with the command it records: the settings' protocol keys, and the
older records' own names for the noise and stagnation values, read back as what the run was."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from gleam_ms.evaluation.cli import parse_command
from gleam_ms.evaluation.runner import check_resume
from gleam_ms.evaluation.settings import effective_config

REPO = Path(__file__).resolve().parents[1]
RECORDS = sorted(p for p in (REPO / "results").rglob("config.json")
                 if "gleam_ms.evaluate" in (json.loads(p.read_text()).get("command") or ""))


def settings_of(record: Path):
    argv = shlex.split(json.loads(record.read_text())["command"])[3:]  # after "python -m gleam_ms.evaluate"
    return parse_command(argv).to_settings()


def test_there_are_records():
    assert len(RECORDS) > 20


@pytest.mark.parametrize("record", RECORDS, ids=lambda p: str(p.parent.relative_to(REPO)))
def test_a_folder_resumes_with_its_own_command(record, monkeypatch):
    monkeypatch.chdir(REPO)
    settings = settings_of(record)
    settings.resume = True
    check_resume(record.parent, settings)
    saved = json.loads(record.read_text())["settings"]
    for name in ("pose_noise_std_m", "depth_noise_std_m", "pose_noise_mode", "pose_noise_model",
                 "stagnation_keyframes"):
        assert effective_config(saved)[name] == effective_config(dict(
            settings.describe(), config=settings.config))[name], name


def test_other_settings_are_refused(tmp_path):
    record = next(p for p in RECORDS if "noise_paper" in str(p) and "pose0.1" in str(p))
    settings = settings_of(record)
    settings.resume = True
    settings.config = {**settings.config, "pose_noise_std_m": 0.2}
    with pytest.raises(ValueError, match="other settings"):
        check_resume(record.parent, settings)
