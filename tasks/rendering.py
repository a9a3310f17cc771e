"""Human-facing rendering of GLEAM-Explore-v0 (bird's-eye view and map panels) as a task mixin."""

from __future__ import annotations

import math

import numpy as np
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils


class ExploreRenderingMixin:
    """Adds the render camera and ``render_rgb_array`` to the exploration task."""

    @property
    def _default_human_render_camera_configs(self):
        extent = float(np.max(self._scene_extent_xy)) if hasattr(self, "_scene_extent_xy") else 20.0
        eye_height = max(extent * 1.2, 10.0)
        pose = sapien_utils.look_at([0, 0, eye_height], [0, 0, 0], up=[0, 1, 0])
        return CameraConfig("render_camera", pose, 512, 512, fov=2 * math.atan(0.55 * extent / eye_height),
                            near=0.1, far=eye_height + 5, shader_pack="default")
