"""An output folder belongs to one tool and one configuration; no writer deletes a file it did not create; rows
that are not results are set aside, never dropped; a run with a missing scene is not complete."""

from __future__ import annotations

import json

import pytest

from gleam_ms.core.output_folder import MANIFEST, FolderClaimError, claim_folder, config_digest, read_manifest
from gleam_ms.evaluate import evaluate, read_episodes
from gleam_ms.evaluation.result_files import split_episode_rows
from gleam_ms.evaluation.result_folder import load_folder
from test_evaluate import env, settings_for  # noqa: F401  (env: the two-room env fixture, one per module)

TRAINING_LOG = "episode,reward,length,coverage\n0,12.5,50,0.61\n1,20.1,50,0.72\n"
"""A training run's episodes.csv (examples/train_ppo.py): not an evaluation's."""


def test_a_foreign_folder_is_refused_and_force_sets_its_files_aside(tmp_path):
    (tmp_path / "episodes.csv").write_text(TRAINING_LOG)
    (tmp_path / "final.zip").write_bytes(b"PK")
    with pytest.raises(FolderClaimError, match="did not write.*--force"):
        claim_folder(tmp_path, "gleam_ms.evaluate", "d1", writes=("episodes.csv",))
    assert (tmp_path / "episodes.csv").read_text() == TRAINING_LOG and not (tmp_path / MANIFEST).exists()
    moved = claim_folder(tmp_path, "gleam_ms.evaluate", "d1", force=True, writes=("episodes.csv", "curves.csv"))
    assert moved == [tmp_path / "episodes.csv.bak"] and (tmp_path / "episodes.csv.bak").read_text() == TRAINING_LOG
    assert (tmp_path / "final.zip").exists() and read_manifest(tmp_path)["tool"] == "gleam_ms.evaluate"


def test_a_folder_of_another_tool_or_configuration_is_refused(tmp_path):
    claim_folder(tmp_path / "a", "record_video", config_digest({"size": 256}))
    with pytest.raises(FolderClaimError, match="belongs to record_video"):
        claim_folder(tmp_path / "a", "gleam_ms.evaluate", "x")
    with pytest.raises(FolderClaimError, match="another configuration"):
        claim_folder(tmp_path / "a", "record_video", config_digest({"size": 128}))
    claim_folder(tmp_path / "a", "record_video", config_digest({"size": 256}))  # its own: fine
    assert config_digest({"a": 1, "b": 2}) == config_digest({"b": 2, "a": 1})


@pytest.mark.render
def test_evaluate_into_a_training_folder_leaves_it_alone(env, tmp_path):
    (tmp_path / "episodes.csv").write_text(TRAINING_LOG)
    for resume in (False, True):
        with pytest.raises(FolderClaimError, match="did not write"):
            evaluate(settings_for(tmp_path, episodes_per_scene=1, resume=resume), env=env)
        assert (tmp_path / "episodes.csv").read_text() == TRAINING_LOG
    summary = evaluate(settings_for(tmp_path, episodes_per_scene=1, force=True), env=env)
    assert summary["num_episodes"] == 1 and (tmp_path / "episodes.csv.bak").read_text() == TRAINING_LOG


@pytest.mark.render
def test_resume_sets_aside_malformed_repeated_and_out_of_range_rows(env, tmp_path, caplog):
    evaluate(settings_for(tmp_path, episodes_per_scene=2), env=env)
    lines = (tmp_path / "episodes.csv").read_text().splitlines()
    header, first = lines[0].split(","), lines[1]
    bad_value = first.split(",")
    bad_value[header.index("episode")] = "5"
    bad_value[header.index("coverage")] = "5"
    with open(tmp_path / "episodes.csv", "a") as f:
        f.write(first + "\n")  # a repeat of episode 0
        f.write(",".join(bad_value) + "\n")  # coverage 5
        f.write("garbage,,\n")
    rows, rejected = split_episode_rows(tmp_path / "episodes.csv")
    assert len(rows) == 2 and [r for _, r in rejected] == ["repeats episode test-two-room-v2#0",
                                                            "coverage 5.0 is outside [0, 1]", "does not parse"]
    with pytest.raises(ValueError, match="not results"):  # the publisher refuses such a folder
        load_folder(tmp_path.parent, tmp_path.name)
    summary = evaluate(settings_for(tmp_path, episodes_per_scene=2, resume=True), env=env)
    assert summary["num_episodes"] == 2 and "moved to" in caplog.text
    assert (tmp_path / "episodes.csv.rejected").read_text().splitlines()[1:] == [first, ",".join(bad_value),
                                                                                 "garbage,,"]
    assert len(read_episodes(tmp_path / "episodes.csv")) == 2


@pytest.mark.render
def test_a_fresh_run_sets_earlier_rows_aside_when_forced(env, tmp_path):
    evaluate(settings_for(tmp_path, episodes_per_scene=1), env=env)
    before = (tmp_path / "episodes.csv").read_text()
    with pytest.raises(FileExistsError, match="--resume"):  # another policy into the same folder
        evaluate(settings_for(tmp_path, episodes_per_scene=1, policy="fbe"), env=env)
    with pytest.raises(ValueError, match="other settings"):  # and it never resumes into another's rows
        evaluate(settings_for(tmp_path, episodes_per_scene=1, policy="fbe", resume=True, force=True), env=env)
    evaluate(settings_for(tmp_path, episodes_per_scene=1, policy="fbe", force=True), env=env)
    assert (tmp_path / "episodes.csv.bak").read_text() == before
    assert json.loads((tmp_path / "summary.json").read_text())["policy"] == "fbe"


def _record_video(*argv):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "examples" / "record_video.py"
    return subprocess.run([sys.executable, str(script), *argv], capture_output=True, text=True, timeout=300)


def test_record_video_refuses_an_out_with_earlier_recordings_and_a_size_it_cannot_draw(tmp_path):
    (tmp_path / "0.mp4").write_bytes(b"an earlier video")
    proc = _record_video("--out", str(tmp_path), "--budget", "2")
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "did not write" in lines[0] and "--force" in lines[0]
    assert (tmp_path / "0.mp4").read_bytes() == b"an earlier video"
    proc = _record_video("--out", str(tmp_path / "new"), "--size", "0")
    assert proc.returncode == 2 and "--size must be at least 64" in proc.stderr
    assert not (tmp_path / "new").exists()


def test_a_tool_without_resume_refuses_its_own_earlier_output(tmp_path):
    digest = config_digest({"policy": "fbe"})
    claim_folder(tmp_path, "examples/record_video.py", digest, exclusive=True)
    (tmp_path / "0.mp4").write_bytes(b"video")
    with pytest.raises(FolderClaimError, match="would overwrite"):
        claim_folder(tmp_path, "examples/record_video.py", digest, exclusive=True)
    assert claim_folder(tmp_path, "examples/record_video.py", digest, exclusive=True, force=True) == \
        [tmp_path / "0.mp4.bak"]


def test_a_new_training_run_never_overwrites_an_earlier_one(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    (tmp_path / "args.json").write_text("{}")  # an earlier run's files
    (tmp_path / "episodes.csv").write_text(TRAINING_LOG)
    script = Path(__file__).resolve().parents[1] / "examples" / "train_ppo.py"
    proc = subprocess.run([sys.executable, str(script), "--scenes", "default", "--out", str(tmp_path),
                           "--total-timesteps", "16"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "would overwrite" in proc.stderr and "--force" in proc.stderr, proc.stderr
    assert (tmp_path / "episodes.csv").read_text() == TRAINING_LOG
