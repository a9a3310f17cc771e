"""Every number of the ``GLEAM-Explore-v0`` task in one dataclass, with the paper's defaults.

Any field can be overridden through ``gym.make("GLEAM-Explore-v0", field=value, ...)``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from typing import Any, Optional


@dataclass
class ExploreConfig:
    """Configuration of the exploration task (sensor rig, action, maps, reward, termination)."""

    # --- sensor rig -------------------------------------------------------------------------
    camera_width: int = 256
    """Pixels per depth camera, horizontally (the paper: 256; the reference code: 256)."""
    camera_height: int = 256
    """Pixels per depth camera, vertically (the paper: 256; the reference code: 32)."""
    camera_hfov_deg: float = 90.0
    """Horizontal field of view of each of the four cameras; the vertical one follows from the
    aspect ratio with square pixels (256 x 32 at 90 deg gives 14.25 deg vertically)."""
    camera_near_m: float = 0.05
    camera_far_m: float = 20.0
    """Maximum depth range. ManiSkill's int16-millimetre depth cannot hold more than 32.767 m."""
    flight_height_m: float = 1.5
    """Height of the rig (and of the 2D maps) above the floor."""
    drone_radius_m: float = 0.1
    """Collision radius of the Crazyflie (GLEAM/GenNBV use a 0.1 m cylinder)."""
    height_band_m: float = 0.1
    """Half height of the drone's band around the flight height: geometry in it is an obstacle for the
    ground-truth occupancy, the coverage layout and the collision check."""

    # --- action ----------------------------------------------------------------------------
    translation_range_m: float = 6.4
    """``goal_se2``: an action of +-1 moves up to this far along each agent axis."""
    rotation_range_rad: float = math.pi
    """``goal_se2``: an action of +-1 turns by up to this much."""
    max_path_length_m: float = 20.0
    """A goal whose planned path is longer than this is rejected (stay, penalty)."""
    planning_margin_m: float = 0.1
    """Extra clearance the planner keeps from known obstacles on top of the drone radius: cells at
    the edge of what the map has seen (wall ends, grazing rays) are often wrongly free."""
    path_connectivity: int = 8
    """4 or 8: grid connectivity of the planner."""
    narrow_passage_fallback: bool = True
    """A goal the planner cannot reach while keeping ``planning_margin_m`` is planned again with the drone radius
    alone: the margin is kept wherever a route keeps it, and a doorway that leaves the drone room but not the
    margin stays passable."""
    fence_to_interior: bool = True
    """Navigation stays inside the building (the ground truth's ``fence``): map cells outside it that the cameras
    have seen count as out of bounds (shown and planned as obstacles), so no goal, path or frontier lies there.
    False allows flight outside, e.g. through the open side of a ceiling-less scan into its yard."""

    # --- maps --------------------------------------------------------------------------------
    map_cell_size_m: float = 0.1
    """Cell size of the global probabilistic map."""
    map_height_band_m: float = 0.1
    """Depth points within +-band of the flight height are obstacle hits (see gleam_ms.ops.mapping); the drone's
    own band (``height_band_m``), so a ray that passes over an obstacle the drone would hit cannot clear it."""
    ego_map_size: int = 128
    ego_cell_size_m: float = 0.1
    frontier_variant: str = "yamauchi"
    """"yamauchi" (free cells next to unknown) or "gleam_reference" (the reference code's rule)."""
    coverage_3d_pixel_stride: int = 2
    """3D coverage marks voxels from every n-th pixel row and column: at 256^2 and 90 deg, two pixels
    are 0.7 deg apart (6 cm at 5 m), finer than the ~8 cm ground-truth voxels, at a quarter of the cost."""
    pose_history_length: int = 30
    """K: number of previous keyframe poses in the observation."""

    # --- reward and termination --------------------------------------------------------------
    coverage_reward_scale: float = 100.0
    """Reward per unit of coverage gain (coverage is a fraction, so 100 = one point per percent)."""
    collision_penalty: float = -1.0
    """Added on a collision and on a rejected goal (known obstacle, unreachable, too long)."""
    termination_bonus: float = 1.0
    termination_bonus_coverage: float = 0.75
    """The bonus is paid when an episode ends (terminated or at the budget) above this coverage."""
    success_coverage: float = 0.90
    """Coverage at which an episode ends as a success."""
    terminate_on_collision: bool = True
    stagnation_keyframes: Optional[int] = None
    """If set (the paper uses 10): end the episode when coverage gained over that many keyframes
    is below ``stagnation_min_gain``. Off by default, as in the reference evaluation."""
    stagnation_min_gain: float = 0.01
    stagnation_min_keyframes: Optional[int] = None
    """Moves before the stagnation rule applies (None: ``stagnation_keyframes``). The reference code's
    training rule compares 9 keyframes and starts at move 11."""
    success_strictly_above: bool = False
    """Success needs coverage > ``success_coverage`` instead of >= (the reference code: CR > 0.98)."""
    goal_viability: str = "stay"
    """What a rejected goal does. "stay": the agent stays, gets ``collision_penalty``, the episode goes on;
    "terminate": the same, and the episode ends (the paper's goal-viability termination); "reference": a goal
    on a known obstacle is a free stay, any other rejected goal ends the episode with the penalty (the
    reference code: stay silently, or an unreachable target counts as a collision)."""
    coverage_protocol: str = "layout"
    """"layout": observable obstacle outline at flight height (default); "reference": the GLEAM
    code's hollow layout map, for comparison with published numbers."""
    coverage_tolerance_m: float = 0.1
    """A layout cell counts as covered when a cell observed as occupied lies within this distance
    (Chebyshev, in whole cells: 0.1 m = the 8-neighbourhood at 0.1 m cells). 0 is the reference
    code's exact matching. Wall faces off the cell grid are often mapped into the neighbouring cell."""
    coverage_3d_voxels: str = "observable"
    """What ``info["coverage_3d"]`` counts: "observable", the surface voxels the rig can see from the navigable space
    (range, vertical field of view, occlusion; :mod:`gleam_ms.scene_builders.observable_surface`), or "all", every
    surface voxel (floors under furniture, tops of wardrobes, outer faces of walls: no camera reaches them)."""
    coverage_target: str = "layout"
    """The coverage of ``info["coverage"]``, the reward, success and stagnation: "layout" (2D layout cells,
    ``coverage_protocol``) or "surface" (ground-truth surface voxels, ``info["coverage_3d"]``: the paper's
    3D points)."""

    # --- counting (what the metrics count) ------------------------------------------------------
    count_start_keyframe: bool = False
    """The start observation is keyframe 1: ``info["keyframes"]`` counts it, a budget of B keyframes is
    B - 1 moves (``gleam_ms.protocol.episode_steps``) and AUC averages coverage from the start (paper,
    reference). False: keyframes are moves, the start observation is free."""
    auc_definition: str = "budget"
    """"budget": mean coverage over the budget's keyframes, held after the episode ends; "reference": the
    same with a colliding step's coverage gain dropped (the reference code's AUC)."""
    trajectory_length_mode: str = "path"
    """``info["trajectory_length"]``: "path" = length of the flown (planned) paths; "straight" = sum of the
    straight-line distances between keyframe poses (the reference code)."""

    # --- scenes and starts ---------------------------------------------------------------------
    scene_update_prob: float = 1.0
    """Paper's p: probability that a reset (on CPU) loads another scene from the pool."""
    start_margin_m: float = 0.3
    """Random starts keep this distance from obstacles (on top of the drone radius)."""
    interior_point_xy: Optional[tuple] = None
    """For odd scenes: (x, y) in the scene's frame; the navigable space is the component holding it
    (default: the largest). Applies to every scene of the pool."""
    interior_region_xy: Optional[tuple] = None
    """For odd scenes: (x0, y0, x1, y1) in the scene's frame; only this rectangle is navigable."""

    # --- sensor noise (evaluation of robustness) ---------------------------------------------
    depth_noise_std_m: float = 0.0
    """Depth noise standard deviation in metres (not a variance; docs/evaluation.md, "Noise")."""
    depth_noise_model: str = "gaussian"
    """"gaussian": N(0, std^2) on every valid pixel, the paper's table. "range-relative": a stereo sensor's
    error, growing with the square of the range; ``depth_noise_std_m`` is its std at 4 m (a RealSense D455,
    "< 2 % at 4 m", is about 0.08)."""
    pose_noise_std_m: float = 0.0
    """Pose noise standard deviation in metres per draw (not a variance)."""
    pose_noise_mode: str = "cumulative"
    """"cumulative" (the error is a random walk over the episode) or "per-step" (fresh each keyframe)."""
    pose_noise_model: str = "belief-drift"
    """Where the noise goes and what is scored. "observation" (the paper's): the mapper fuses noisy depth at
    a believed pose that is off by the error, and everything the policy sees comes from that map, while
    coverage scores what the true cameras saw from the true pose. "belief-drift": the same corrupted map,
    and coverage is scored from it too. "actuation": the drone arrives off its goal by the error and knows
    where it is (maps use the true pose; the extra flight is collision-checked)."""

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the field and the fix for values that cannot work."""
        positive = ["camera_width", "camera_height", "camera_hfov_deg", "camera_near_m", "camera_far_m",
                    "flight_height_m", "translation_range_m", "max_path_length_m", "map_cell_size_m",
                    "ego_map_size", "ego_cell_size_m", "pose_history_length", "coverage_3d_pixel_stride"]
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"ExploreConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if self.camera_far_m > 32.0:
            raise ValueError(f"camera_far_m={self.camera_far_m} exceeds 32 m, the range ManiSkill's int16 "
                             "millimetre depth can represent; use a value <= 32")
        if self.camera_near_m >= self.camera_far_m:
            raise ValueError("camera_near_m must be smaller than camera_far_m")
        if not 0 < self.camera_hfov_deg < 180:
            raise ValueError(f"camera_hfov_deg must be in (0, 180), got {self.camera_hfov_deg}")
        if self.path_connectivity not in (4, 8):
            raise ValueError(f"path_connectivity must be 4 or 8, got {self.path_connectivity}")
        if self.frontier_variant not in ("yamauchi", "gleam_reference"):
            raise ValueError(f"frontier_variant must be 'yamauchi' or 'gleam_reference', got {self.frontier_variant!r}")
        if self.coverage_protocol not in ("layout", "reference"):
            raise ValueError(f"coverage_protocol must be 'layout' or 'reference', got {self.coverage_protocol!r}")
        if self.coverage_tolerance_m < 0:
            raise ValueError(f"coverage_tolerance_m must be >= 0 (0 = exact matching), got {self.coverage_tolerance_m}")
        if self.pose_noise_mode not in ("cumulative", "per-step"):
            raise ValueError(f"pose_noise_mode must be 'cumulative' or 'per-step', got {self.pose_noise_mode!r}")
        choices = dict(pose_noise_model=("observation", "belief-drift", "actuation"),
                       depth_noise_model=("gaussian", "range-relative"), coverage_target=("layout", "surface"),
                       coverage_3d_voxels=("observable", "all"),
                       auc_definition=("budget", "reference"), trajectory_length_mode=("path", "straight"),
                       goal_viability=("stay", "terminate", "reference"))
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {list(allowed)}, got {getattr(self, name)!r}")
        if self.stagnation_min_keyframes is not None and self.stagnation_min_keyframes < 1:
            raise ValueError("stagnation_min_keyframes must be None or >= 1")
        if not 0.0 <= self.scene_update_prob <= 1.0:
            raise ValueError(f"scene_update_prob must be in [0, 1], got {self.scene_update_prob}")
        if self.depth_noise_std_m < 0 or self.pose_noise_std_m < 0:
            raise ValueError("noise standard deviations must be >= 0")
        if self.stagnation_keyframes is not None and self.stagnation_keyframes < 1:
            raise ValueError("stagnation_keyframes must be None or >= 1")

    @property
    def coverage_tolerance_cells(self) -> int:
        """``coverage_tolerance_m`` in whole map cells."""
        return int(round(self.coverage_tolerance_m / self.map_cell_size_m + 1e-9))

    @property
    def camera_vfov_rad(self) -> float:
        """Vertical field of view with square pixels."""
        half_h = math.tan(math.radians(self.camera_hfov_deg) / 2) * self.camera_height / self.camera_width
        return 2 * math.atan(half_h)

    @classmethod
    def field_names(cls) -> set[str]:
        return {f.name for f in fields(cls)}

    @classmethod
    def from_kwargs(cls, config: "ExploreConfig | dict | None", kwargs: dict[str, Any]) -> "ExploreConfig":
        """Build a config from an optional base plus the keyword arguments that name config fields.

        Matching keys are removed from ``kwargs`` (the rest goes to ManiSkill's BaseEnv), and so is
        ``protocol``: the name of a preset (:mod:`gleam_ms.protocol`) whose values come first; a ``config``
        dict and single fields override them.
        """
        from gleam_ms.core.presets import protocol_env_values

        protocol = kwargs.pop("protocol", None)
        if protocol is not None and isinstance(config, ExploreConfig):
            raise ValueError("pass either protocol=... or a complete ExploreConfig (which sets every field), not "
                             "both; a config dict of overrides goes with a protocol")
        if config is None:
            base: dict[str, Any] = {}
        elif isinstance(config, ExploreConfig):
            base = dataclasses.asdict(config)
        elif isinstance(config, dict):
            unknown = set(config) - cls.field_names()
            if unknown:
                raise ValueError(f"unknown ExploreConfig fields {sorted(unknown)}; valid: {sorted(cls.field_names())}")
            base = dict(config)
        else:
            raise TypeError(f"config must be an ExploreConfig, a dict or None, got {type(config).__name__}")
        for name in list(kwargs):
            if name in cls.field_names():
                base[name] = kwargs.pop(name)
        if protocol is not None:
            base = {**protocol_env_values(protocol), **base}
        return cls(**base)


def parse_overrides(items) -> dict:
    """``--set FIELD=VALUE`` strings -> {field: value}; values are JSON where they parse (numbers, lists,
    true/false/null), else plain strings. Raises ValueError for an item without ``=``."""
    import json

    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set expects FIELD=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out
