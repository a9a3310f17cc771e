"""The depth cameras' depth-only shader pack gives the same int16 depth as ManiSkill's "minimal" pack.

Both packs render in one process from the same seeded start poses (random headings, so walls are seen at
every angle), on a procedural apartment and on a furnished mesh house; the images must be equal bit for bit.
The "minimal" env is today's setting, selected through ``sensor_configs=dict(shader_pack="minimal")``.
"""

from __future__ import annotations

import gymnasium as gym
import pytest
import torch

import gleam_ms
from awkward_meshes import write_mesh
from gleam_ms.scene_builders.catalog import resolve_scenes

pytestmark = pytest.mark.render
SEEDS = (0, 1, 2, 3)


def _depth_at_seeds(scenes, **kwargs) -> list[torch.Tensor]:
    """(4, H, W) int16 depth of the four cameras after ``reset(seed=s)`` for each seed (its start pose)."""
    env = gym.make(gleam_ms.ENV_ID, scenes=scenes, render_backend="cpu", camera_width=128, camera_height=128,
                   obs_mode="depth", **kwargs)
    try:
        images = []
        for seed in SEEDS:
            obs, _ = env.reset(seed=seed)
            images.append(torch.stack([obs["sensor_data"][n]["depth"][0, ..., 0] for n in env.unwrapped.CAMERA_NAMES]))
        return images
    finally:
        env.close()


@pytest.fixture(scope="module")
def house_mesh(tmp_path_factory):
    return resolve_scenes(write_mesh("furnished_house", tmp_path_factory.mktemp("mesh")))


@pytest.mark.parametrize("scene", ["procthor-4-room:test:1", "mesh"])
def test_depth_only_pack_matches_minimal_pack(scene, house_mesh):
    scenes = house_mesh if scene == "mesh" else scene
    minimal = _depth_at_seeds(scenes, sensor_configs=dict(shader_pack="minimal"))
    depth_only = _depth_at_seeds(scenes)
    for seed, a, b in zip(SEEDS, minimal, depth_only):
        assert a.dtype == b.dtype == torch.int16
        assert (a > 0).float().mean() > 0.9, "the scene should fill most of the view (closed rooms)"
        assert torch.equal(a, b), f"seed {seed}: {int((a != b).sum())} of {a.numel()} depth pixels differ"


def test_depth_cameras_render_no_colour():
    env = gym.make(gleam_ms.ENV_ID, scenes="procthor-4-room:test:1", render_backend="cpu", camera_width=64,
                   camera_height=64)
    try:
        env.reset(seed=0)
        base = env.unwrapped
        for name in base.CAMERA_NAMES:
            names = base._sensors[name].camera._render_cameras[0].get_picture_names()
            assert "Color" not in names and "ColorRaw" not in names, names
            assert "PositionSegmentation" in names
    finally:
        env.close()


def test_depth_stays_int16_beside_a_default_shader_video_camera():
    """SAPIEN's picture formats are process-global and the lit "default" pack sets this texture to float32:
    a video camera made after the depth cameras (and before those of the next scene) must not change depth."""
    plain = _depth_at_seeds("procthor-4-room:test:1")
    env = gym.make(gleam_ms.ENV_ID, scenes="procthor-4-room:test:1", render_backend="cpu", camera_width=128,
                   camera_height=128, obs_mode="depth", render_mode="rgb_array",
                   human_render_camera_configs=dict(width=64, height=64, shader_pack="default"))
    try:
        base = env.unwrapped
        for reconfigure in (False, True):  # the second reset rebuilds the cameras after the video camera's
            obs, _ = env.reset(seed=SEEDS[0], options=dict(reconfigure=reconfigure))
            depth = torch.stack([obs["sensor_data"][n]["depth"][0, ..., 0] for n in base.CAMERA_NAMES])
            assert depth.dtype == torch.int16
            assert torch.equal(depth, plain[0])
            assert env.render().shape[-1] == 3
    finally:
        env.close()
