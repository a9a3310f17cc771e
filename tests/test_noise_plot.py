"""The noise plot's data: each noisy run lands in its family's panel at its noise level, the same policy's
noiseless run is every line's point at zero, and a folder that is not a result folder is one clear error."""

from __future__ import annotations

import json

from gleam_ms.tools.noise_plot import main, noise_points, plot_noise


def _run(root, name, policy, pose=0.0, depth=0.0, mode="cumulative", model="observation", mean=0.5):
    folder = root / name
    folder.mkdir()
    summary = dict(policy_label=policy, settings=dict(policy=policy, pose_noise=pose, depth_noise=depth,
                                                      pose_noise_mode=mode, pose_noise_model=model),
                   overall=dict(coverage_3d=dict(mean=mean, std=0.2, n=4)))
    (folder / "summary.json").write_text(json.dumps(summary))
    return folder


def test_runs_fall_into_their_families_with_the_noiseless_point(tmp_path):
    folders = [_run(tmp_path, "clean", "fbe", mean=0.8), _run(tmp_path, "p1", "fbe", pose=0.1, mean=0.6),
               _run(tmp_path, "p1s", "fbe", pose=0.1, mode="per-step", mean=0.7),
               _run(tmp_path, "d1", "fbe", depth=0.05, mean=0.75),
               _run(tmp_path, "pd", "fbe", pose=0.3, depth=0.1, mean=0.4),
               _run(tmp_path, "drift", "fbe", pose=0.5, model="belief-drift", mean=0.2)]
    points = noise_points(folders)
    assert points["pose (cumulative)"]["FBE, observation"] == [(0.0, 0.8, 0.1), (0.1, 0.6, 0.1)]
    assert points["pose (cumulative)"]["FBE, belief-drift"] == [(0.0, 0.8, 0.1), (0.5, 0.2, 0.1)]
    assert points["pose (per-step)"]["FBE, observation"][1] == (0.1, 0.7, 0.1)
    assert points["depth"]["FBE, observation"][1] == (0.05, 0.75, 0.1)
    assert points["pose + depth"]["FBE, observation"][1] == (0.3, 0.4, 0.1)  # x: the pose sigma
    assert plot_noise(folders, tmp_path / "img" / "noise.png").stat().st_size > 0


def test_a_folder_without_a_summary_is_one_error(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith("error: ")
