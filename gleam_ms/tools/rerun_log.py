"""A 3D episode log for the Rerun viewer (``.rrd``): scrub through an episode keyframe by keyframe.

Needs the optional extra ``pip install 'gleam-ms[rerun]'`` (``rerun-sdk``). Entities, on the ``keyframe``
timeline (one row per keyframe, 0 = the start):

- ``world/trajectory`` (line strip) and ``world/agent`` (point and heading arrow), world metres;
- ``world/cameras/depth_cam_<i>``: each camera's pose, pinhole and ``depth`` image (metres) as fused;
- ``world/surface/target`` (static): the scene's ground-truth surface voxel centres;
  ``world/surface/observed``: the target voxels seen so far;
- ``maps/global`` (global map codes, +y up) and ``maps/ego`` (the observation's ego map, forward up), coloured
  as in the videos (:data:`gleam_ms.presentation.drawing.MAP_PALETTE`);
- ``coverage/2d``, ``coverage/3d``, ``reward`` as time series.

Open it with ``rerun out.rrd``. Only env 0 of a batch is logged.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional, Union

import numpy as np
import torch

from gleam_ms.presentation.drawing import ego_map_image, grid_to_image, map_codes_to_rgb

if TYPE_CHECKING:
    from gleam_ms.tasks.explore import GleamExploreEnv

__all__ = ["EpisodeRerunLog", "TIMELINE"]

TIMELINE = "keyframe"
"""The Rerun timeline every entity is logged on."""

_TARGET_RGB = (150, 150, 150)
_OBSERVED_RGB = (255, 140, 0)
_TRAJECTORY_RGB = (30, 144, 255)


def _rerun():
    try:
        import rerun as rr
    except ModuleNotFoundError as err:
        raise ModuleNotFoundError("the 3D episode log needs rerun-sdk: pip install 'gleam-ms[rerun]'",
                                  name="rerun") from err
    return rr


def _numpy(x: Any) -> np.ndarray:
    return x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


class EpisodeRerunLog:
    """Writes one ``.rrd`` file; call :meth:`log_keyframe` after the reset and after every step."""

    def __init__(self, path: Union[str, Path], application_id: str = "gleam_ms") -> None:
        rr = _rerun()
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rr = rr
        self._rec = rr.RecordingStream(application_id)
        self._rec.save(str(self.path))
        self._trajectory: list[np.ndarray] = []
        self._targets_logged = False

    def new_episode(self) -> None:
        """Forget the trajectory (the next keyframe starts a new one) and log the next scene's targets."""
        self._trajectory = []
        self._targets_logged = False

    def log_keyframe(self, keyframe: int, env: "GleamExploreEnv", info: Optional[dict] = None, reward: Optional[float] = None) -> None:
        """Log the state of ``env`` (the unwrapped task) after keyframe ``keyframe``; ``info``/``reward`` of the step."""
        rr, rec = self._rr, self._rec
        rec.set_time(TIMELINE, sequence=int(keyframe))
        if not self._targets_logged:
            self._log_targets(env)
        height = float(env.cfg.flight_height_m)
        xy, yaw = _numpy(env.agent_xy[0]), float(env.agent_yaw[0])
        position = np.array([xy[0], xy[1], height], np.float32)
        self._trajectory.append(position)
        rec.log("world/trajectory", rr.LineStrips3D([np.stack(self._trajectory)], colors=[_TRAJECTORY_RGB]))
        rec.log("world/agent", rr.Points3D([position], radii=[0.08], colors=[_TRAJECTORY_RGB]))
        rec.log("world/agent/heading", rr.Arrows3D(origins=[position],
                                                   vectors=[[0.5 * np.cos(yaw), 0.5 * np.sin(yaw), 0.0]]))
        self._log_cameras(env)
        rec.log("world/surface/observed", rr.Points3D(self._observed_voxels(env), radii=[0.03],
                                                      colors=[_OBSERVED_RGB]))
        rec.log("maps/global", rr.Image(_numpy(map_codes_to_rgb(grid_to_image(env.map_state()[:1]).contiguous())[0]).copy()))
        rec.log("maps/ego", rr.Image(_numpy(map_codes_to_rgb(ego_map_image(env.ego_map()[:1]).contiguous())[0]).copy()))
        coverage = env.coverage if info is None else info["coverage"]
        coverage_3d = env.coverage_3d if info is None else info["coverage_3d"]
        rec.log("coverage/2d", rr.Scalars(float(_numpy(coverage).reshape(-1)[0])))
        rec.log("coverage/3d", rr.Scalars(float(_numpy(coverage_3d).reshape(-1)[0])))
        if reward is not None:
            rec.log("reward", rr.Scalars(float(np.asarray(reward, np.float64).reshape(-1)[0])))

    def close(self) -> None:
        """Flush and close the file."""
        self._rec.flush()
        self._rec.disconnect()

    # ------------------------------------------------------------------ pieces
    def _log_targets(self, env: "GleamExploreEnv") -> None:
        surface = env.surface_coverage
        ijk = torch.nonzero(surface.surface[0]).to(torch.float32)
        centres = surface.voxel_origin[0] + (ijk + 0.5) * surface.voxel_size_m[0]
        self._rec.log("world/surface/target", self._rr.Points3D(_numpy(centres), radii=[0.02],
                                                                colors=[_TARGET_RGB]), static=True)
        self._targets_logged = True

    @staticmethod
    def _observed_voxels(env: "GleamExploreEnv") -> np.ndarray:
        surface = env.surface_coverage
        ijk = torch.nonzero(surface.surface[0] & surface.hit[0]).to(torch.float32)
        return _numpy(surface.voxel_origin[0] + (ijk + 0.5) * surface.voxel_size_m[0])

    def _log_cameras(self, env: "GleamExploreEnv") -> None:
        rr, rec = self._rr, self._rec
        depth_m, intrinsic, cam2world = (_numpy(t[0]) for t in env.keyframe_rays())
        for i, name in enumerate(env.CAMERA_NAMES):
            pose = cam2world[i]
            entity = f"world/cameras/{name}"
            rec.log(entity, rr.Transform3D(translation=pose[:3, 3], mat3x3=pose[:3, :3]))
            h, w = depth_m.shape[1:]
            # cam2world_gl is OpenGL's camera frame: x right, y up, looking along -z (RUB).
            rec.log(entity, rr.Pinhole(image_from_camera=intrinsic[i], resolution=[w, h],
                                       camera_xyz=rr.ViewCoordinates.RUB))
            rec.log(f"{entity}/depth", rr.DepthImage(depth_m[i].astype(np.float32), meter=1.0))
