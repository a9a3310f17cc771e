"""Checkpoints load without running code from the file: the shipped GLEAM weights through their policy cards (and
act exactly as SB3's loader does), a user's zip only with a warning, resumes with ``weights_only=True``."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from gleam_ms.policies.policy_card import card_path, load_with_card, write_card

REPO = Path(__file__).resolve().parents[1]
SHIPPED = sorted((REPO / "checkpoints").glob("gleam_ppo_*.zip"))


def _observations(space, n: int = 4, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    return {"ego_map": rng.integers(0, 4, (n, *space["ego_map"].shape)).astype(np.uint8),
            "pose_history": rng.normal(0, 2, (n, *space["pose_history"].shape)).astype(np.float32)}


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_every_shipped_checkpoint_has_a_card_and_acts_as_ppo_load(path):
    from stable_baselines3 import PPO

    assert card_path(path).exists(), f"{path.name} ships without its policy card"
    safe, reference = load_with_card(path), PPO.load(path, device="cpu")
    obs = _observations(reference.observation_space)
    for deterministic in (True, False):
        torch.manual_seed(0)
        ours = safe.predict(obs, deterministic=deterministic)[0]
        torch.manual_seed(0)
        theirs = reference.predict(obs, deterministic=deterministic)[0]
        np.testing.assert_array_equal(ours, theirs)
    tensor, _ = safe.policy.obs_to_tensor(obs)
    with torch.no_grad():
        a = safe.policy.get_distribution(tensor).distribution.logits
        b = reference.policy.get_distribution(reference.policy.obs_to_tensor(obs)[0]).distribution.logits
    assert torch.equal(a, b)


class _Payload:
    def __reduce__(self):
        return (Path.touch, (Path(_Payload.marker),))


def _crafted_zip(source: Path, out: Path, marker: Path) -> None:
    """``source`` with a cloudpickled object in its data entry that creates ``marker`` when unpickled."""
    import base64

    import cloudpickle

    _Payload.marker = str(marker)
    with zipfile.ZipFile(source) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    data["ep_info_buffer"] = {":type:": "<class 'object'>",
                              ":serialized:": base64.b64encode(cloudpickle.dumps(_Payload())).decode()}
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(out, "w") as archive:
        for name, blob in entries.items():
            archive.writestr(name, blob)


def test_a_card_never_unpickles_the_zip_and_must_match_it(tmp_path):
    marker = tmp_path / "ran"
    crafted = tmp_path / "crafted.zip"
    _crafted_zip(SHIPPED[0], crafted, marker)
    card = json.loads(card_path(SHIPPED[0]).read_text())
    card_path(crafted).write_text(json.dumps(card))
    with pytest.raises(ValueError, match="describes another file"):  # the card names the shipped zip's digest
        load_with_card(crafted)
    from gleam_ms.core.file_digest import file_sha256

    card["zip_sha256"] = file_sha256(crafted)
    card_path(crafted).write_text(json.dumps(card))
    load_with_card(crafted)  # the weights only: the payload in data never runs
    assert not marker.exists()
    from stable_baselines3 import PPO

    PPO.load(crafted, device="cpu")  # SB3's own loader runs it: the threat the card removes
    assert marker.exists()
    card["policy_class"] = "os:system"
    card_path(crafted).write_text(json.dumps(card))
    with pytest.raises(ValueError, match="outside the allowed packages"):
        load_with_card(crafted)


@pytest.mark.render
def test_a_zip_without_a_card_loads_with_a_warning_unless_trusted(tmp_path, caplog):
    import shutil

    from test_policies import make_test_env
    from gleam_ms.policies import load_policy

    plain = tmp_path / "mine.zip"
    shutil.copy(SHIPPED[0], plain)
    env = make_test_env(control_mode="goal_cell")
    try:
        with caplog.at_level("WARNING"):
            load_policy(str(plain), env.unwrapped)
            assert "runs any code stored in the file" in caplog.text
            caplog.clear()
            load_policy(str(plain), env.unwrapped, trust_checkpoint=True)
            assert "runs any code" not in caplog.text
            write_card(plain)
            load_policy(str(plain), env.unwrapped)
            assert "runs any code" not in caplog.text
    finally:
        env.close()


def test_rng_states_resume_with_weights_only(tmp_path):
    import random

    from gleam_ms.rl.checkpoints import CheckpointError, load_rng_state, restore_rng_state, rng_state

    np.random.seed(1)
    random.seed(2)
    torch.manual_seed(3)
    torch.save(rng_state(), tmp_path / "rng.pt")
    draws = (np.random.rand(2).tolist(), random.random(), torch.rand(2).tolist())
    restore_rng_state(load_rng_state(tmp_path / "rng.pt"))
    assert draws == (np.random.rand(2).tolist(), random.random(), torch.rand(2).tolist())
    torch.save({"numpy": np.random.get_state()}, tmp_path / "old.pt")  # a pickled numpy object: not read
    with pytest.raises(CheckpointError, match="without unpickling code"):
        load_rng_state(tmp_path / "old.pt")


@pytest.mark.parametrize("name", ["ans_cpu.pt", "occant_cpu.pt"])
def test_the_learned_baselines_global_policies_load_by_card_and_act_as_ppo_load(name):
    from stable_baselines3 import PPO

    path = REPO / "checkpoints" / name
    assert card_path(path).exists()
    safe, reference = load_with_card(path), PPO.load(path, device="cpu")
    assert safe.gleam_global_map == reference.gleam_global_map  # which map it was trained on, read by OccAnt
    obs = np.random.default_rng(0).random((3, *reference.observation_space.shape)).astype(np.float32)
    for deterministic in (True, False):
        safe.set_random_seed(5)
        ours = safe.predict(obs, deterministic=deterministic)[0]
        reference.set_random_seed(5)
        np.testing.assert_array_equal(ours, reference.predict(obs, deterministic=deterministic)[0])
