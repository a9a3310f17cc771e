"""The shared command-line vocabulary: the same names everywhere, old spellings still parsed (and hidden)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from example_scripts import load_example
from gleam_ms.cli_common import add_budget, add_device, add_overrides, add_torch_threads, overrides

REPO = Path(__file__).resolve().parents[1]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    add_budget(p, 50, "keyframes", old=("--steps", "--max-episode-steps"))
    add_device(p, "auto", old=("--backend",))
    add_overrides(p)
    add_torch_threads(p, 1)
    return p


def test_old_spellings_write_the_same_value_and_stay_out_of_help():
    p = _parser()
    assert vars(p.parse_args([])) == dict(budget=50, device="auto", set=[], torch_threads=1)
    old = p.parse_args(["--steps", "7", "--backend", "cuda", "--threads", "2"])
    new = p.parse_args(["--budget", "7", "--device", "gpu", "--torch-threads", "2"])
    assert vars(old) == vars(new) == dict(budget=7, device="gpu", set=[], torch_threads=2)
    assert p.parse_args(["--max-episode-steps", "9"]).budget == 9
    text = p.format_help()
    assert "--budget" in text and "--device" in text and "--torch-threads" in text
    assert all(flag not in text for flag in ("--steps", "--max-episode-steps", "--backend", "--threads"))


def test_bad_device_and_override_values_are_usage_errors():
    with pytest.raises(SystemExit):
        _parser().parse_args(["--device", "tpu"])
    assert overrides(["camera_height=32", "frontier_variant=yamauchi", "interior_point_xy=[1, 2]"]) == dict(
        camera_height=32, frontier_variant="yamauchi", interior_point_xy=[1, 2])
    with pytest.raises(ValueError, match="FIELD=VALUE"):
        overrides(["camera_height"])


def test_configure_logging_shows_the_librarys_messages_unless_the_caller_set_up_logging():
    code = ("import logging, sys\n"
            "from gleam_ms.cli_common import configure_logging\n"
            "if sys.argv[1] == 'own':\n"
            "    logging.basicConfig(level=logging.ERROR, stream=sys.stdout, format='own: %(message)s')\n"
            "configure_logging()\n"
            "log = logging.getLogger('gleam_ms.evaluation.runner')\n"
            "log.info('progress')\n"
            "log.warning('notice')\n")

    def run(mode: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", code, mode], cwd=REPO, capture_output=True, text=True,
                              timeout=300)

    bare = run("bare")  # a command: info and warnings on stderr, as bare lines
    assert bare.returncode == 0 and bare.stderr.splitlines()[-2:] == ["progress", "notice"], bare.stderr[-2000:]
    assert bare.stdout == ""
    own = run("own")  # a program with its own handler keeps it (and its level)
    assert own.returncode == 0 and own.stdout == "" and "progress" not in own.stderr and "notice" not in own.stderr


def _script(name: str):
    return load_example(name, f"{name}_for_cli_tests")


def _help_text(capsys) -> str:
    """The ``--help`` just printed, as one line of words (without the borders of tyro's boxes)."""
    return " ".join(word for word in capsys.readouterr().out.split() if word != "│")


def test_train_ppo_help_states_what_each_preset_sets(capsys):
    from gleam_ms.protocol import PROTOCOLS, protocol_training_values

    train_ppo = _script("train_ppo")
    with pytest.raises(SystemExit):
        train_ppo.parse_args(["--help"])
    text = _help_text(capsys)
    assert "(default: 50; set by --protocol: gleam-ms 50, paper 50, reference 500)" in text
    assert "set by --protocol: gleam-ms 0.99, paper 0.99, reference 0.95" in text
    for name in protocol_training_values(PROTOCOLS[0]):  # every value a preset sets says so
        values = ", ".join(f"{p} {protocol_training_values(p)[name]}" for p in PROTOCOLS)
        assert f"set by --protocol: {values})" in text, name
    with pytest.raises(SystemExit):  # the defaults shown are the chosen preset's
        train_ppo.parse_args(["--protocol", "reference", "--help"])
    text = _help_text(capsys)
    assert "(default: 500; set by" in text and "(default: 0.95; set by" in text
    assert "--budget N, --max-episode-steps N" in text  # the shared name first, the old one still listed
    assert train_ppo.parse_args(["--protocol", "reference"]).max_episode_steps == 500
    assert train_ppo.parse_args(["--max-episode-steps", "30"]).max_episode_steps == 30
    assert train_ppo.parse_args(["--device", "gpu"]).device == train_ppo.parse_args(["--device", "cuda"]).device == "cuda"


def test_train_ans_reads_the_shared_names():
    args, _ = _script("train_ans").parse_args(["--budget", "12", "--lr", "0.01", "--set", "pose_history_length=10"])
    assert (args.max_episode_steps, args.learning_rate, args.env_kwargs) == (12, 0.01, '{"pose_history_length": 10}')


def test_evaluation_and_trainers_take_torch_threads():
    from gleam_ms.evaluation.cli import parse_command

    assert parse_command(["--policy", "fbe", "--torch-threads", "1"]).torch_threads == 1
    assert parse_command(["--policy", "fbe", "--threads", "2"]).torch_threads == 2  # the old name still parses
    assert _script("train_ppo").parse_args(["--torch-threads", "2"]).torch_threads == 2
    assert _script("train_ans").parse_args(["--torch-threads", "2"])[0].torch_threads == 2
