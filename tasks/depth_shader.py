"""A depth-only shader pack for the task's depth cameras.

SAPIEN's ``minimal`` pack (what ManiSkill's ``shader_pack="minimal"`` selects) shades every fragment with
the full lighting model and environment lookups into a colour target, runs a shadow pass and a composite
pass that writes ``Color``, and stores the view-space position beside it. The task reads only depth.
``shaders/depth_only`` keeps that pack's gbuffer geometry (same vertex transform, same alpha discard, same
``ivec3(position * 1000)`` written to the same 16-bit ``PositionSegmentation`` target) and drops
everything else: no colour, no lighting, no shadow or composite pass. Depth is bit-identical to the
minimal pack's (``tests/test_depth_shader.py``); the segmentation channel is left at 0.
"""

from __future__ import annotations

from pathlib import Path

import sapien
import torch
from mani_skill.render.shaders import ShaderConfig

DEPTH_ONLY_SHADER_DIR = Path(__file__).resolve().parent / "shaders" / "depth_only"
"""The pack's folder (gbuffer.vert / gbuffer.frag); SAPIEN reads the passes from the file names."""

TEXTURE = "PositionSegmentation"
"""The one texture the pack writes (SAPIEN knows this name as an integer gbuffer target)."""

TEXTURE_FORMAT = "r16g16b16a16sint"
"""The minimal pack's format for it (millimetres in int16: the task's far plane stays below 32.7 m)."""


def _position_and_depth(data: torch.Tensor) -> dict[str, torch.Tensor]:
    # As ManiSkill's minimal transform: view-space x, y, z in mm; depth is -z (the camera looks along -z).
    return {"position": data[..., :3], "depth": -data[..., [2]]}


def depth_only_shader_config() -> ShaderConfig:
    """A ManiSkill ``ShaderConfig`` for ``CameraConfig(shader_config=...)`` that renders depth only.

    Sets SAPIEN's (process-global) picture format of the pack's texture as a side effect: ManiSkill sets
    formats only for its prebuilt packs, and a ``default``-shader camera made earlier in the process (a
    video camera) leaves this texture as float32. Call it where the camera configs are built, which
    ManiSkill does right before it creates the cameras.

    Returns:
        The config; its ``texture_names`` offer ``depth`` (int16 mm, (H, W, 1)) and ``position``.
    """
    sapien.render.set_picture_format(TEXTURE, TEXTURE_FORMAT)
    return ShaderConfig(shader_pack=str(DEPTH_ONLY_SHADER_DIR), texture_names={TEXTURE: ["position", "depth"]},
                        texture_transforms={TEXTURE: _position_and_depth})
