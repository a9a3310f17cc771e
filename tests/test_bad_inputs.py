"""Bad input ends in one ``error:`` line with its fix, never a traceback or a silent no-op; an interrupted evaluation
says what it saved; nothing hangs on an unreachable cluster."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import gleam_ms
from gleam_ms.cli_errors import run_cli
from gleam_ms.core.config import ExploreConfig
from gleam_ms.core.output_folder import FolderClaimError, claim_folder
from gleam_ms.evaluate import evaluate
from gleam_ms.evaluation.cli import main as evaluate_main
from gleam_ms.evaluation.starts import StartPoses
from gleam_ms.ray_cluster import check_reachable
from test_evaluate import env, settings_for  # noqa: F401  (env: the two-room env fixture, one per module)
from test_policies import TWO_ROOMS

REPO = Path(__file__).resolve().parents[1]


def _one_error_line(capsys) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


def test_stagnation_keyframes_zero_is_refused_not_ignored(tmp_path, capsys):
    assert run_cli(evaluate_main, ["--policy", "fbe", "--stagnation-keyframes", "0", "--out", str(tmp_path)]) == 2
    assert "--stagnation-keyframes must be >= 1" in _one_error_line(capsys)


def test_infinite_noise_is_refused(tmp_path, capsys):
    assert run_cli(evaluate_main, ["--policy", "fbe", "--depth-noise", "inf", "--out", str(tmp_path)]) == 2
    assert "depth_noise_std_m must be a finite number" in _one_error_line(capsys)
    with pytest.raises(ValueError, match="finite"):
        ExploreConfig(pose_noise_std_m=math.inf)


def test_torch_threads_zero_is_a_usage_error(tmp_path, capsys):
    assert run_cli(evaluate_main, ["--policy", "fbe", "--torch-threads", "0", "--out", str(tmp_path)]) == 2
    assert "--torch-threads must be an integer >= 1, got 0" in _one_error_line(capsys)


def test_compare_of_a_malformed_summary_is_one_line(tmp_path, capsys):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "summary.json").write_text("{not json")
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "summary.json").write_text(json.dumps({"overall": {}}))
    for folder in ("a", "b"):
        assert run_cli(evaluate_main, ["--compare", str(tmp_path / folder)]) == 2
        assert "is not a gleam_ms.evaluate summary" in _one_error_line(capsys)


def test_an_unwritable_output_folder_is_one_line(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(FolderClaimError, match="cannot write into"):
        claim_folder(tmp_path / "file" / "out", "gleam_ms.evaluate", "d")


def test_an_unreachable_cluster_fails_fast():
    t0 = time.perf_counter()
    with pytest.raises(ValueError, match="cannot reach the Ray cluster at --ray-address 127.0.0.1:1"):
        check_reachable("127.0.0.1:1", timeout_s=5)
    assert time.perf_counter() - t0 < 6


@pytest.mark.render
def test_every_start_invalid_is_one_error_not_a_traceback(env, tmp_path):
    starts = StartPoses(seed=0, poses={TWO_ROOMS.name: [[5.0, 1.0, 0.0], [float("nan"), 1.0, 0.0]]})  # in a wall
    starts.save(tmp_path / "starts.json")
    with pytest.raises(ValueError, match="no episode could be evaluated: 2 episodes raised"):
        evaluate(settings_for(tmp_path / "out", starts=str(tmp_path / "starts.json")), env=env)


@pytest.mark.render
def test_max_episode_steps_must_be_positive_and_a_closed_env_says_so():
    with pytest.raises(ValueError, match="max_episode_steps must be an integer >= 1"):
        gym.make(gleam_ms.ENV_ID, scenes=[TWO_ROOMS], camera_width=32, camera_height=32, render_backend="cpu",
                 max_episode_steps=-1)
    env = gym.make(gleam_ms.ENV_ID, scenes=[TWO_ROOMS], camera_width=32, camera_height=32, render_backend="cpu")
    env.reset(seed=0)
    env.close()
    with pytest.raises(RuntimeError, match="env is closed: make a new one"):
        env.step(np.zeros(3, np.float32))


@pytest.mark.render
def test_ctrl_c_says_what_was_saved_and_how_to_resume(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "gleam_ms.evaluate", "--policy", "random", "--scenes",
                             "procthor-4-room:test:1", "--episodes-per-scene", "20", "--budget", "5", "--no-progress",
                             "--set", "camera_width=32", "--set", "camera_height=32", "--out", str(out)],
                            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, cwd=REPO,
                            # A shell's background job starts with SIGINT ignored, and Python then never raises
                            # KeyboardInterrupt: give the command the default disposition, as a terminal does.
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        episodes = out / "episodes.csv"
        if episodes.exists() and len(episodes.read_text().splitlines()) >= 2:
            break
        time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "interrupted:" in err and "episodes are saved in" in err and "--resume" in err
    assert "Traceback" not in err


def test_the_scene_check_keeps_to_its_viewpoint_budget():
    from gleam_ms.scene_builders.ground_truth import sweep_viewpoints
    from gleam_ms.tools.scene_check import sweep_spacing

    navigable = np.ones((1000, 750), bool)  # a 100 x 75 m floor
    spacing = sweep_spacing(navigable, 0.1, 1.0, max_viewpoints=1500)
    assert spacing > 1.0 and len(sweep_viewpoints(navigable, 0.1, spacing)) <= 1500
    assert sweep_spacing(np.ones((60, 60), bool), 0.1, 1.0) == pytest.approx(1.0)  # a small floor keeps its spacing


@pytest.mark.parametrize("spec", ["procthor:test:0", "procthor-4-room:test:0", "diverse:test:0",
                                  "diverse-offices:train:0"])
def test_an_empty_scene_spec_suggests_one_that_works(spec):
    import re

    from gleam_ms.scene_builders.catalog import resolve_scenes

    with pytest.raises(ValueError, match="is empty") as error:
        resolve_scenes(spec)
    suggestion = re.search(r"e\.g\. '([^']+)'", str(error.value)).group(1)
    assert resolve_scenes(suggestion)


def test_replay_of_a_file_that_is_no_recording_is_one_line(tmp_path, capsys):
    from gleam_ms.replay import main as replay_main

    (tmp_path / "traj.h5").write_bytes(b"not an hdf5 file")
    (tmp_path / "traj.json").write_text("{}")
    assert run_cli(replay_main, ["--traj-path", str(tmp_path / "traj.h5")]) == 2
    assert "is not an HDF5 trajectory file" in _one_error_line(capsys)
    import h5py

    with h5py.File(tmp_path / "empty.h5", "w"):
        pass
    (tmp_path / "empty.json").write_text("{}")
    assert run_cli(replay_main, ["--traj-path", str(tmp_path / "empty.h5")]) == 2
    assert "holds no trajectories" in _one_error_line(capsys)


@pytest.mark.render
def test_every_scene_failing_to_load_is_one_line(tmp_path, capsys):
    (tmp_path / "broken.obj").write_text("this is not a mesh\n")
    argv = ["--policy", "fbe", "--scenes", str(tmp_path / "broken.obj"), "--episodes-per-scene", "1", "--no-progress",
            "--out", str(tmp_path / "out")]
    assert run_cli(evaluate_main, argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("error: every scene failed to load (1; first,") and "has no triangles" in err[-1]


def test_a_scene_without_layout_cells_says_its_2d_coverage_cannot_move(tmp_path, caplog):
    from dataclasses import dataclass

    from gleam_ms.core.scene import SceneGeometry
    from gleam_ms.scene_builders.catalog import SceneSource

    @dataclass(frozen=True)
    class FloorAndCeiling(SceneSource):
        def geometry(self, cache_dir=None) -> SceneGeometry:
            boxes = np.array([[2, 2, -0.025, 2, 2, 0.025], [2, 2, 2.625, 2, 2, 0.025]], np.float32)
            return SceneGeometry(name="floor-and-ceiling", boxes=boxes, box_kinds=["floor", "ceiling"],
                                 bounds=np.array([[0, 0, -0.05], [4, 4, 2.65]], np.float32),
                                 metadata={"footprint_rects": [[0.0, 0.0, 4.0, 4.0]]})

    with caplog.at_level("WARNING"):
        FloorAndCeiling(name="floor-and-ceiling", group="test", kind="boxes").load(cache_dir=tmp_path)
    assert "has no layout cells" in caplog.text and "2D coverage is always 0" in caplog.text


@pytest.mark.render
def test_no_step_past_the_budget():
    env = gym.make(gleam_ms.ENV_ID, scenes=[TWO_ROOMS], camera_width=32, camera_height=32, render_backend="cpu",
                   max_episode_steps=2)
    try:
        env.reset(seed=0)
        stay = np.zeros(3, np.float32)
        env.step(stay)
        truncated = env.step(stay)[3]
        assert bool(truncated[0])
        with pytest.raises(RuntimeError, match="used their budget of 2 moves"):
            env.step(stay)
        env.reset(seed=0)
        env.step(stay)  # a new episode steps again
    finally:
        env.close()


def test_ray_address_auto_without_a_started_cluster_is_refused_without_contacting_anything(tmp_path, monkeypatch):
    import tempfile

    from gleam_ms.ray_cluster import resolve_cluster_address

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # no <tmp>/ray/ray_current_cluster here
    with pytest.raises(ValueError, match="--ray-address auto found no cluster"):
        resolve_cluster_address("auto")
    (tmp_path / "ray").mkdir()
    (tmp_path / "ray" / "ray_current_cluster").write_text("127.0.0.1:6379\n")
    assert resolve_cluster_address("auto") == "127.0.0.1:6379"
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:7000")
    assert resolve_cluster_address("auto") == "127.0.0.1:7000" and resolve_cluster_address("10.0.0.1:1") == "10.0.0.1:1"


def test_a_scene_too_big_for_memory_is_refused_before_its_ground_truth_is_built():
    from gleam_ms.core.scene import SceneGeometry
    from gleam_ms.scene_builders.ground_truth import check_ground_truth_fits, ground_truth_bytes

    site = SceneGeometry(name="site", boxes=np.zeros((0, 6), np.float32), box_kinds=[],
                         bounds=np.array([[0, 0, 0], [400, 300, 3]], np.float32), metadata={})
    needed, voxels = ground_truth_bytes(site)
    assert voxels == 4000 * 3000 * 30 and needed > 24e9  # what ran out of memory on a 24 GiB machine
    with pytest.raises(ValueError, match=r"needs about \d+\.\d GB .* 400\.0 x 300\.0 x 3\.0 m.*units="):
        check_ground_truth_fits(site, available=24e9)
    house = SceneGeometry(name="house", boxes=np.zeros((0, 6), np.float32), box_kinds=[],
                          bounds=np.array([[0, 0, 0], [15, 15, 2.7]], np.float32), metadata={})
    check_ground_truth_fits(house, available=24e9)


def test_replay_never_replaces_a_file_of_the_users_in_its_folder(tmp_path):
    import h5py

    from gleam_ms.replay import replay_folder

    with h5py.File(tmp_path / "traj.h5", "w") as f:
        f.create_group("traj_0")
    (tmp_path / "traj.json").write_text("{}")
    (tmp_path / "replay").mkdir()
    (tmp_path / "replay" / "traj.h5").write_text("the user's own file")
    with pytest.raises(FileExistsError, match="is a file, not the link"):
        replay_folder(tmp_path / "traj.h5", None)
    assert (tmp_path / "replay" / "traj.h5").read_text() == "the user's own file"
