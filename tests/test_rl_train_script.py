"""examples/train_ppo.py end to end on the real env (tiny settings): train, save, resume, load, drive; the command
lines of train_ppo.py and train_ans.py, derived from their dataclasses."""

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")
import gleam_ms  # noqa: F401

try:
    gym.spec("GLEAM-Explore-v0")
    HAVE_ENV = True
except Exception:  # pragma: no cover
    HAVE_ENV = False

pytestmark = [pytest.mark.render, pytest.mark.slow, pytest.mark.skipif(not HAVE_ENV, reason="GLEAM-Explore-v0 not registered")]

REPO = Path(__file__).resolve().parents[1]
TINY = ["--scenes", "default", "--num-envs", "1", "--camera-size", "64", "--max-episode-steps", "4",
        "--n-steps", "8", "--batch-size", "8", "--n-epochs", "1", "--checkpoint-freq", "8", "--no-progress-bar",
        "--seed", "5", "--torch-threads", "1"]


def _train(out, *extra):
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "train_ppo.py"), *TINY, "--out", str(out), *extra],
                          capture_output=True, text=True, timeout=240, cwd=REPO)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    return proc


def _weights(path):
    from stable_baselines3 import PPO
    return PPO.load(path, device="cpu").policy.state_dict()


def test_train_resume_and_drive(tmp_path):
    _train(tmp_path / "a", "--total-timesteps", "16")
    meta = json.loads((tmp_path / "a" / "final.json").read_text())
    assert meta["num_timesteps"] == 16 and meta["args"]["seed"] == 5
    assert (tmp_path / "a" / "episodes.csv").read_text().count("\n") >= 1 + 16 // 4 - 1
    _train(tmp_path / "a", "--total-timesteps", "24", "--resume", str(tmp_path / "a" / "checkpoints"))
    assert json.loads((tmp_path / "a" / "final.json").read_text())["num_timesteps"] == 24

    # Same seed, same settings -> the same weights (CPU; the env is seeded at creation).
    _train(tmp_path / "b", "--total-timesteps", "16")
    wa = _weights(tmp_path / "a" / "checkpoints" / "step_0000000016.zip")
    wb = _weights(tmp_path / "b" / "final.zip")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)

    # The saved model loads with PPO.load and drives the env through flatten_observation.
    from stable_baselines3 import PPO
    from gleam_ms.policies.flat_observation import flatten_observation
    model = PPO.load(tmp_path / "a" / "final.zip", device="cpu")
    env = gym.make("GLEAM-Explore-v0", render_backend="cpu", scenes="default", camera_width=64, camera_height=64)
    try:
        obs, _ = env.reset(seed=0)
        for _ in range(2):
            flat = {k: v.cpu().numpy() for k, v in flatten_observation(obs).items()}
            action, _ = model.predict(flat, deterministic=True)
            assert action.shape == (1, 3) and np.all(np.abs(action) <= 1)
            obs, *_ = env.step(action)
    finally:
        env.close()


def test_resume_with_a_different_observation_space_is_a_clear_error(tmp_path):
    _train(tmp_path / "a", "--total-timesteps", "8")
    proc = subprocess.run([sys.executable, str(REPO / "examples" / "train_ppo.py"), *TINY, "--out",
                           str(tmp_path / "a"), "--total-timesteps", "16", "--resume", str(tmp_path / "a" / "final.zip"),
                           "--env-kwargs", '{"pose_history_length": 10}'],
                          capture_output=True, text=True, timeout=240, cwd=REPO)
    assert proc.returncode == 2 and "does not fit this environment" in proc.stderr, proc.stderr[-3000:]


def test_cell_action_space_trains_and_drives(tmp_path):
    """--action-space cell: goal_cell env + spatial head, through the script; the model drives the env."""
    _train(tmp_path / "c", "--total-timesteps", "8", "--action-space", "cell")
    from stable_baselines3 import PPO
    from gleam_ms.rl.spatial_policy import SpatialGoalPolicy
    from gleam_ms.policies.flat_observation import flatten_observation
    model = PPO.load(tmp_path / "c" / "final.zip", device="cpu")
    assert isinstance(model.policy, SpatialGoalPolicy) and model.action_space.n == 128 * 128
    env = gym.make("GLEAM-Explore-v0", render_backend="cpu", scenes="default", camera_width=64, camera_height=64,
                   control_mode="goal_cell")
    try:
        obs, _ = env.reset(seed=0)
        flat = {k: v.cpu().numpy() for k, v in flatten_observation(obs).items()}
        action, _ = model.predict(flat, deterministic=True)
        assert action.shape == (1,) and 0 <= int(action[0]) < 128 * 128
        env.step(action)
    finally:
        env.close()


def test_imitation_rounds_then_ppo_resume_and_masked_head(tmp_path):
    """--imitation-rounds: oracle behaviour cloning, then a DAgger round, then PPO, with the goal mask in the head;
    a resumed run skips the rounds already done."""
    out = tmp_path / "bc"
    _train(out, "--total-timesteps", "8", "--action-space", "cell", "--goal-mask", "--imitation-rounds", "2",
           "--imitation-episodes", "1", "--imitation-epochs", "2")
    state = json.loads((out / "imitation" / "state.json").read_text())
    assert state["rounds_done"] == 2 and [r["beta"] for r in state["rounds"]] == [1.0, 0.5]
    assert state["rounds"][1]["demonstrations"] > state["rounds"][0]["demonstrations"]
    assert all(len(r["losses"]) == 2 and all(math.isfinite(x) for x in r["losses"]) for r in state["rounds"])
    assert (out / "imitation" / "bc_loss.png").stat().st_size > 1000 and (out / "imitation" / "round_001.zip").exists()
    from stable_baselines3 import PPO
    model = PPO.load(out / "final.zip", device="cpu")
    assert "goal_mask" in model.observation_space.spaces  # the head masks with it
    # A resumed run finds the rounds done: the stage returns its state without collecting or cloning again.
    from gleam_ms.rl.imitation_stage import imitate
    args = json.loads((out / "args.json").read_text())
    weights = {k: v.clone() for k, v in model.policy.state_dict().items()}
    assert imitate(model, args, ["default"], {}, out / "imitation") == state
    assert all(torch.equal(v, model.policy.state_dict()[k]) for k, v in weights.items())


def _field_docstrings(script: str, cls: str) -> dict:
    """{field: its docstring} of dataclass ``cls`` in examples/<script>.py, read from the source as tyro reads it."""
    import ast
    import inspect

    tree = ast.parse((REPO / "examples" / f"{script}.py").read_text())
    body = next(node for node in tree.body if isinstance(node, ast.ClassDef) and node.name == cls).body
    return {node.target.id: inspect.cleandoc(after.value.value) for node, after in zip(body, body[1:])
            if isinstance(node, ast.AnnAssign) and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)}


@pytest.mark.parametrize("script", ["train_ans", "train_ppo"])
def test_command_line_is_derived_from_the_dataclass(script, capsys):
    """The trainers' flags come from their dataclasses with tyro: ``--help`` shows every field's docstring as its help,
    an unknown flag exits 2 naming it, and a value the script's own checks refuse is one ``error:`` line and exit 2."""
    from example_scripts import load_example
    from gleam_ms.cli_errors import run_cli

    module = load_example(script, f"{script}_for_command_line_tests")
    with pytest.raises(SystemExit) as stop:
        module.main(["--help"])
    assert stop.value.code == 0
    text = " ".join(word for word in capsys.readouterr().out.split() if word != "\u2502")  # less the boxes' borders
    docs = {**_field_docstrings(script, "Args"), **_field_docstrings(script, "TrainCommand")}
    fields = {f.name for cls in (module.Args, module.TrainCommand) for f in dataclasses.fields(cls)}
    assert set(docs) == fields - {"debug"}  # every field has its help (--debug's is the shared DEBUG_HELP)
    for name, doc in docs.items():
        assert " ".join(doc.split()) in text, name

    with pytest.raises(SystemExit) as stop:  # tyro's own error
        run_cli(module.main, ["--no-such-flag"])
    assert stop.value.code == 2 and "Unrecognized options: --no-such-flag" in capsys.readouterr().err
    assert run_cli(module.main, ["--num-envs", "3", "--n-steps", "10", "--batch-size", "128"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "multiple of --batch-size" in err, err


@pytest.mark.parametrize("flags, says", [(["--goal-mask"], "--goal-mask masks the cell head"),
                                         (["--imitation-rounds", "2"], "--imitation-rounds teaches the cell head")])
def test_cell_head_options_without_the_cell_head_are_one_clear_error(flags, says, capsys):
    from example_scripts import load_example
    from gleam_ms.cli_errors import run_cli

    module = load_example("train_ppo", "train_ppo_for_cell_option_tests")
    assert run_cli(module.main, ["--action-space", "long", *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and says in err, err


@pytest.mark.parametrize("flags, says", [(["--coarse-map", "--encoder", "cnn"], "--coarse-map adds tokens"),
                                         (["--imitation-beta-floor", "1.5"], "--imitation-beta-floor is a probability")])
def test_imitation_and_coarse_map_options_that_cannot_work_are_one_clear_error(flags, says, capsys):
    from example_scripts import load_example
    from gleam_ms.cli_errors import run_cli

    module = load_example("train_ppo", "train_ppo_for_option_tests")
    assert run_cli(module.main, flags) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and says in err, err
