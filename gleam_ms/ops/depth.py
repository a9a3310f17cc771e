"""Depth images to world points, and the sensor noise models of the paper's robustness study.

Conventions: depth is metric z-depth along the optical axis (ManiSkill's ``depth`` observation divided
by 1000), 0 means "no return" (sky, or beyond the far plane). Intrinsics are OpenCV matrices
(``intrinsic_cv``), poses are SAPIEN's OpenGL camera-to-world matrices (``cam2world_gl``: the camera
looks along its -z, y up, x right). Pixel (u, v) is sampled at its centre (u + 0.5, v + 0.5).

Outputs keep a fixed size with a validity mask, so the whole batch stays one tensor.
Paper (Table "robustness"): Gaussian noise N(0, sigma^2), in metres, on depth and on pose, the pose
noise either cumulative (drift) or fresh at every keyframe. The pose error has two models here
(:class:`PoseNoise`): an error of the believed pose the mapper uses, or an error of where the drone arrives.
The depth error is the table's plain Gaussian or one that grows with range (:func:`add_depth_noise`).
"""

from __future__ import annotations

from typing import Optional, Union

import torch

from gleam_ms.core.config import CHOICES  # the allowed values are written once, in ExploreConfig

__all__ = ["depth_to_points", "pixel_ray_terms", "add_depth_noise", "PoseNoise", "RANGE_RELATIVE_REFERENCE_M"]

# OpenCV camera axes (x right, y down, z forward) to OpenGL camera axes (x right, y up, z backward).
_CV_TO_GL_SIGN = (1.0, -1.0, -1.0)


def pixel_ray_terms(
    depth_m: torch.Tensor, intrinsic: torch.Tensor, cam2world_gl: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Check the inputs of :func:`depth_to_points` and return the factors of its pixel rays.

    The OpenGL camera-frame point of pixel (u, v) is depth * (a_u, b_v, -1) with a_u = (u - cx) / fx and
    b_v = -(v - cy) / fy, so world = t + depth * (a_u R[:, 0] + b_v R[:, 1] - R[:, 2]): ray directions
    are sums of a per-column and a per-row term.

    Returns:
        a_u: (B, C, 1, W) float32; b_v: (B, C, H, 1) float32; rotation R: (B, C, 3, 3) and translation
        t: (B, C, 3) float32 of the camera-to-world poses, all on ``depth_m``'s device.
    """
    if depth_m.dim() != 4:
        raise ValueError(f"depth_m must be (B, C, H, W), got shape {tuple(depth_m.shape)}")
    if not depth_m.is_floating_point():
        raise ValueError(f"depth_m must be a float tensor in metres, got {depth_m.dtype}")
    batch, cameras, height, width = depth_m.shape
    if intrinsic.dim() == 3:
        intrinsic = intrinsic.unsqueeze(0).expand(batch, -1, -1, -1)
    if intrinsic.shape != (batch, cameras, 3, 3):
        raise ValueError(f"intrinsic must be (B, C, 3, 3) or (C, 3, 3), got {tuple(intrinsic.shape)}")
    if cam2world_gl.shape != (batch, cameras, 4, 4):
        raise ValueError(f"cam2world_gl must be (B, C, 4, 4), got {tuple(cam2world_gl.shape)}")
    device = depth_m.device
    K = intrinsic.to(device=device, dtype=torch.float32)
    pose = cam2world_gl.to(device=device, dtype=torch.float32)
    fx, fy = K[..., 0, 0, None, None], K[..., 1, 1, None, None]  # (B, C, 1, 1)
    cx, cy = K[..., 0, 2, None, None], K[..., 1, 2, None, None]
    u = torch.arange(width, device=device, dtype=torch.float32) + 0.5
    v = torch.arange(height, device=device, dtype=torch.float32) + 0.5
    a_u = (u.view(1, 1, 1, width) - cx) / fx
    b_v = -(v.view(1, 1, height, 1) - cy) / fy
    return a_u, b_v, pose[..., :3, :3], pose[..., :3, 3]


def depth_to_points(
    depth_m: torch.Tensor,
    intrinsic: torch.Tensor,
    cam2world_gl: torch.Tensor,
    far_m: Optional[float] = None,
    stride: int = 1,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Back-project every pixel (or every ``stride``-th row and column) of ``C`` depth cameras per env.

    Args:
        depth_m: (B, C, H, W) float depth in metres; 0 (or negative) = no return.
        intrinsic: (B, C, 3, 3) or (C, 3, 3) OpenCV camera matrices K.
        cam2world_gl: (B, C, 4, 4) OpenGL camera-to-world poses.
        far_m: optional maximum range in metres; pixels deeper than this are marked invalid.
        stride: keep pixels (u, v) with u and v multiples of ``stride`` (the same floats as slicing the
            full result).

    Returns:
        points: (B, C*H'*W', 3), H' = ceil(H / stride), W' = ceil(W / stride) float32 world xyz in metres, ordered camera, row v, column u. A view of
            planar storage (the xyz axis has the largest stride); call ``.contiguous()`` for xyz-packed.
            Invalid pixels hold the camera centre (harmless but meaningless).
        valid: (B, C*H'*W') bool, ``0 < depth <= far_m``.
    """
    a_u, b_v, rotation, translation = pixel_ray_terms(depth_m, intrinsic, cam2world_gl)
    if stride < 1:
        raise ValueError(f"stride must be >= 1, got {stride}")
    a_u, b_v = a_u[..., ::stride], b_v[..., ::stride, :]
    depth = depth_m.to(torch.float32)[..., ::stride, ::stride].contiguous()  # strided operands are ~2x slower
    batch, cameras, height, width = depth.shape
    device = depth_m.device
    # Planar storage (x plane, y plane, z plane): each write is contiguous, and consumers that take
    # ``points.unbind(-1)`` get contiguous planes (strided ones cost ~3x per op on CPU).
    world = torch.empty(3, batch, cameras, height, width, device=device)
    for axis in range(3):
        r = rotation[:, :, axis, :, None, None]  # (B, C, 3, 1, 1): row `axis` of R
        # The direction is written into its own output plane, which addcmul then reads in place (no fresh plane).
        direction = torch.add(a_u * r[:, :, 0], b_v * r[:, :, 1] - r[:, :, 2], out=world[axis])
        torch.addcmul(translation[:, :, axis, None, None], depth, direction, out=world[axis])

    # Comparisons written as 0/1 floats, then cast: on CPU a quarter of the cost of writing them to bool.
    valid = torch.gt(depth, 0.0, out=torch.empty_like(depth))
    if far_m is not None:
        valid.mul_(torch.le(depth, far_m, out=torch.empty_like(depth)))
    valid = valid.bool()
    n = cameras * height * width
    return world.view(3, batch, n).permute(1, 2, 0), valid.view(batch, n)


RANGE_RELATIVE_REFERENCE_M = 4.0
"""The range at which a ``"range-relative"`` depth noise has the standard deviation it is given (the
RealSense D455 datasheet states its error at 4 m)."""


def add_depth_noise(
    depth_m: torch.Tensor,
    std_m: Union[float, torch.Tensor],
    generator: Optional[torch.Generator] = None,
    min_depth_m: float = 1e-3,
    model: str = "gaussian",
) -> torch.Tensor:
    """Add zero-mean Gaussian noise to the valid (> 0) pixels of a depth image.

    Args:
        depth_m: (B, ...) float depth in metres; pixels <= 0 (no return) are left unchanged.
        std_m: noise standard deviation in metres, a float or a (B,) tensor (one per env).
        generator: optional torch.Generator on ``depth_m``'s device, for reproducible noise.
        min_depth_m: noisy valid pixels are clamped to at least this, so they stay valid returns.
        model: ``"gaussian"``: N(0, std_m^2) everywhere (the paper's table). ``"range-relative"``: the
            standard deviation grows with the square of the depth, as a stereo camera's does, and is
            ``std_m`` at :data:`RANGE_RELATIVE_REFERENCE_M`.

    Returns:
        Noisy depth, same shape and dtype as ``depth_m``.
    """
    if not depth_m.is_floating_point():
        raise ValueError(f"depth_m must be a float tensor in metres, got {depth_m.dtype}")
    std = torch.as_tensor(std_m, dtype=depth_m.dtype, device=depth_m.device)
    if std.dim() == 1:
        if std.shape[0] != depth_m.shape[0]:
            raise ValueError(f"std_m has {std.shape[0]} entries for a batch of {depth_m.shape[0]}")
        std = std.view(-1, *([1] * (depth_m.dim() - 1)))
    elif std.dim() != 0:
        raise ValueError("std_m must be a float or a (B,) tensor")
    if bool((std < 0).any()):
        raise ValueError("std_m must be non-negative")
    if model == "range-relative":
        std = std * (depth_m / RANGE_RELATIVE_REFERENCE_M) ** 2
    elif model != "gaussian":
        raise ValueError(f"depth noise model must be 'gaussian' or 'range-relative', got {model!r}")
    noise = torch.randn(depth_m.shape, generator=generator, device=depth_m.device, dtype=depth_m.dtype)
    noisy = (depth_m + noise * std).clamp_min(min_depth_m)
    return torch.where(depth_m > 0, noisy, depth_m)


class PoseNoise:
    """Batched planar pose error (xy in metres, optionally yaw in radians).

    ``mode="cumulative"``: every draw adds a fresh N(0, std^2) increment to a per-env error that
    persists until :meth:`reset` (a random walk, as odometry drift).
    ``mode="per-step"``: every draw is a fresh, independent error (non-cumulative).

    ``model="belief-drift"`` and ``model="observation"``: the error is in the pose the mapper believes (the
    two differ in what the task scores, not here). Per keyframe,
    ``noise.step(env_mask)`` draws it, then ``noise.apply_to_pose(xy, yaw)`` (the believed pose) or
    ``noise.apply_to_cam2world(c2w, xy)`` (the cameras as the mapper believes them, so depth points land
    where the noisy pose puts them); :meth:`arrive` leaves goals alone.
    ``model="actuation"``: the error is in where a flight ends, and the agent knows its pose.
    ``noise.arrive(goal_xy, env_mask)`` draws it and returns the arrival points; :meth:`step` draws nothing
    and ``apply_to_*`` return their inputs (the maps use the true pose).
    """

    MODES = CHOICES["pose_noise_mode"]
    MODELS = CHOICES["pose_noise_model"]

    def __init__(
        self,
        num_envs: int,
        std_xy_m: float,
        std_yaw_rad: float = 0.0,
        mode: str = "cumulative",
        device: Union[str, torch.device] = "cpu",
        generator: Optional[torch.Generator] = None,
        model: str = "belief-drift",
    ) -> None:
        if mode not in self.MODES:
            raise ValueError(f"mode must be one of {self.MODES}, got {mode!r}")
        if model not in self.MODELS:
            raise ValueError(f"model must be one of {self.MODELS}, got {model!r}")
        self.model = model
        if std_xy_m < 0 or std_yaw_rad < 0:
            raise ValueError("noise standard deviations must be non-negative")
        self.num_envs = num_envs
        self.std_xy_m = float(std_xy_m)
        self.std_yaw_rad = float(std_yaw_rad)
        self.mode = mode
        self.device = torch.device(device)
        self.generator = generator
        self.offset_xy = torch.zeros(num_envs, 2, device=self.device)
        """(B, 2) float32 current xy error, metres."""
        self.offset_yaw = torch.zeros(num_envs, device=self.device)
        """(B,) float32 current yaw error, radians."""

    def reset(self, env_idx: Optional[torch.Tensor] = None) -> None:
        """Zero the error of envs ``env_idx`` ((n,) long; all envs if None)."""
        if env_idx is None:
            self.offset_xy.zero_()
            self.offset_yaw.zero_()
        else:
            env_idx = env_idx.to(self.device)
            self.offset_xy[env_idx] = 0.0
            self.offset_yaw[env_idx] = 0.0

    def step(self, env_mask: Optional[torch.Tensor] = None) -> tuple[torch.Tensor, torch.Tensor]:
        """A keyframe is fused: draw the believed-pose error for the envs in ``env_mask`` ((B,) bool; all if None).

        Returns the current believed-pose error ``(offset_xy (B, 2), offset_yaw (B,))``: zeros under
        ``model="actuation"``, which draws nothing here (see :meth:`arrive`).
        """
        if self.model == "actuation":
            return torch.zeros_like(self.offset_xy), torch.zeros_like(self.offset_yaw)
        return self._draw(env_mask)

    def arrive(self, goal_xy: torch.Tensor, env_mask: torch.Tensor) -> torch.Tensor:
        """A flight to ``goal_xy`` (B, 2) ends for the envs in ``env_mask`` ((B,) bool): where does it end?

        ``model="actuation"`` draws the error of those envs and returns ``goal_xy + offset_xy`` for them
        (``goal_xy`` elsewhere); the believed-pose models return ``goal_xy`` (the drone flies true).
        """
        if self.model != "actuation":
            return goal_xy
        offset_xy, _ = self._draw(env_mask)
        return torch.where(env_mask[:, None].to(goal_xy.device), goal_xy + offset_xy.to(goal_xy), goal_xy)

    def _draw(self, env_mask: Optional[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        shape_xy, shape_yaw = (self.num_envs, 2), (self.num_envs,)
        draw_xy = torch.randn(shape_xy, generator=self.generator, device=self.device) * self.std_xy_m
        draw_yaw = torch.randn(shape_yaw, generator=self.generator, device=self.device) * self.std_yaw_rad
        if self.mode == "cumulative":
            draw_xy = self.offset_xy + draw_xy
            draw_yaw = self.offset_yaw + draw_yaw
        if env_mask is None:
            self.offset_xy, self.offset_yaw = draw_xy, draw_yaw
        else:
            if env_mask.shape != shape_yaw or env_mask.dtype != torch.bool:
                raise ValueError(f"env_mask must be a ({self.num_envs},) bool tensor")
            env_mask = env_mask.to(self.device)
            self.offset_xy = torch.where(env_mask[:, None], draw_xy, self.offset_xy)
            self.offset_yaw = torch.where(env_mask, draw_yaw, self.offset_yaw)
        return self.offset_xy, self.offset_yaw

    def apply_to_pose(self, xy: torch.Tensor, yaw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Believed pose: ``(xy (B, 2) + offset_xy, yaw (B,) + offset_yaw)`` (the inputs under actuation)."""
        if self.model == "actuation":
            return xy, yaw
        return xy + self.offset_xy.to(xy), yaw + self.offset_yaw.to(yaw)

    def apply_to_cam2world(self, cam2world: torch.Tensor, agent_xy: torch.Tensor) -> torch.Tensor:
        """Move camera poses (B, C, 4, 4) as the pose error moves the agent at ``agent_xy`` (B, 2).

        The rig is rotated by the yaw error about the vertical axis through the agent, then shifted
        by the xy error; points back-projected with the result carry the same error as the map would.
        """
        if cam2world.dim() != 4 or cam2world.shape[0] != self.num_envs or cam2world.shape[-2:] != (4, 4):
            raise ValueError(f"cam2world must be ({self.num_envs}, C, 4, 4), got {tuple(cam2world.shape)}")
        if self.model == "actuation":
            return cam2world
        yaw = self.offset_yaw.to(cam2world)
        cos, sin = torch.cos(yaw), torch.sin(yaw)
        correction = torch.eye(4, dtype=cam2world.dtype, device=cam2world.device).repeat(self.num_envs, 1, 1)
        correction[:, 0, 0], correction[:, 0, 1] = cos, -sin
        correction[:, 1, 0], correction[:, 1, 1] = sin, cos
        pivot = agent_xy.to(cam2world)
        # Translation of "rotate about the pivot, then shift": pivot - R @ pivot + offset.
        rotated_pivot = torch.stack((cos * pivot[:, 0] - sin * pivot[:, 1], sin * pivot[:, 0] + cos * pivot[:, 1]), -1)
        correction[:, :2, 3] = pivot - rotated_pivot + self.offset_xy.to(cam2world)
        return correction[:, None] @ cam2world
