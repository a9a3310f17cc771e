"""Every number of the ``GLEAM-Explore-v0`` task in one dataclass, with gleam-ms' defaults (the ``gleam-ms``
preset; ``paper`` and ``reference`` differ in a few fields, :mod:`gleam_ms.core.presets`).

Any field can be overridden through ``gym.make("GLEAM-Explore-v0", field=value, ...)``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass, fields
from typing import Any, Literal, Optional, get_args, get_origin, get_type_hints

import numpy as np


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
    """Minimum depth range; closer geometry reads as no return."""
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
    path_connectivity: Literal[4, 8] = 8
    """4 or 8: grid connectivity of the planner."""
    narrow_passage_fallback: bool = True
    """A goal the planner cannot reach while keeping ``planning_margin_m`` is planned again with the drone radius
    alone: the margin is kept wherever a route keeps it, and a doorway that leaves the drone room but not the
    margin stays passable."""
    plan_clear_of_unknown: bool = True
    """The planner's first search also keeps the drone's disc (``drone_radius_m``, measured between cell squares as
    its narrow search does) off unknown cells on the way to the goal, so no path grazes space the map has not seen:
    an obstacle there (a lamp shade just behind a door frame) would be hit without ever being mapped. The goal itself
    may border unknown cells (a frontier goal). False: only known obstacles are avoided."""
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
    """Side of the egocentric map crop in the observation, in cells."""
    ego_cell_size_m: float = 0.1
    """Cell size of the egocentric map crop."""
    observe_goal_mask: bool = False
    """The observation also holds ``extra/goal_mask`` (S, S) uint8: 1 on the egocentric cells a ``goal_cell`` policy
    may choose, the safe goals the planner reaches (gleam_ms.explorer.goal_mask). A policy whose head masks its
    logits with it acts with the same mask in training rollouts and in evaluation."""
    observe_coarse_map: bool = False
    """The observation also holds ``extra/coarse_map`` (4, 32, 32) float32: the whole map around the agent at 1.6 m
    cells (51.2 m a side), each cell's fraction of unknown, free, occupied and frontier (gleam_ms.explorer.coarse_map),
    for policies that look beyond the 12.8 m egocentric crop."""
    frontier_variant: Literal["yamauchi", "gleam_reference"] = "yamauchi"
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
    """Reward added when an episode ends above ``termination_bonus_coverage``."""
    termination_bonus_coverage: float = 0.75
    """The bonus is paid when an episode ends (terminated or at the budget) above this coverage."""
    success_coverage: float = 0.90
    """Coverage at which an episode ends as a success."""
    terminate_on_collision: bool = True
    """A collision ends the episode (else the drone stays and the episode goes on)."""
    stagnation_keyframes: Optional[int] = None
    """If set (the paper uses 10): end the episode when coverage gained over that many keyframes
    is below ``stagnation_min_gain``. Off by default, as in the reference evaluation."""
    stagnation_min_gain: float = 0.01
    """Coverage gain (a fraction) below which a stagnation window ends the episode."""
    stagnation_min_keyframes: Optional[int] = None
    """Moves before the stagnation rule applies (None: ``stagnation_keyframes``). The reference code's
    training rule compares 9 keyframes and starts at move 11."""
    success_strictly_above: bool = False
    """Success needs coverage > ``success_coverage`` instead of >= (the reference code: CR > 0.98)."""
    goal_viability: Literal["stay", "terminate", "reference"] = "stay"
    """What a rejected goal does. "stay": the agent stays, gets ``collision_penalty``, the episode goes on;
    "terminate": the same, and the episode ends (the paper's goal-viability termination); "reference": a goal
    on a known obstacle is a free stay, any other rejected goal ends the episode with the penalty (the
    reference code: stay silently, or an unreachable target counts as a collision)."""
    coverage_protocol: Literal["layout", "reference"] = "layout"
    """"layout": observable obstacle outline at flight height (default); "reference": the GLEAM
    code's hollow layout map, for comparison with published numbers."""
    coverage_tolerance_m: float = 0.1
    """A layout cell counts as covered when a cell observed as occupied lies within this distance
    (Chebyshev, in whole cells: 0.1 m = the 8-neighbourhood at 0.1 m cells). 0 is the reference
    code's exact matching. Wall faces off the cell grid are often mapped into the neighbouring cell."""
    coverage_3d_voxels: Literal["observable", "all"] = "observable"
    """What ``info["coverage_3d"]`` counts: "observable", the surface voxels the rig can see from the navigable space
    (range, vertical field of view, occlusion; :mod:`gleam_ms.scene_builders.observable_surface`), or "all", every
    surface voxel (floors under furniture, tops of wardrobes, outer faces of walls: no camera reaches them)."""
    coverage_target: Literal["layout", "surface"] = "layout"
    """The coverage of ``info["coverage"]``, the reward, success and stagnation: "layout" (2D layout cells,
    ``coverage_protocol``) or "surface" (ground-truth surface voxels, ``info["coverage_3d"]``: the paper's
    3D points)."""

    # --- counting (what the metrics count) ------------------------------------------------------
    count_start_keyframe: bool = False
    """The start observation is keyframe 1: ``info["keyframes"]`` counts it, a budget of B keyframes is
    B - 1 moves (``gleam_ms.protocol.episode_steps``) and AUC averages coverage from the start (paper,
    reference). False: keyframes are moves, the start observation is free."""
    auc_definition: Literal["budget", "reference"] = "budget"
    """"budget": mean coverage over the budget's keyframes, held after the episode ends; "reference": the
    same with a colliding step's coverage gain dropped (the reference code's AUC)."""
    trajectory_length_mode: Literal["path", "straight"] = "path"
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
    depth_noise_model: Literal["gaussian", "range-relative"] = "gaussian"
    """"gaussian": N(0, std^2) on every valid pixel, the paper's table. "range-relative": a stereo sensor's
    error, growing with the square of the range; ``depth_noise_std_m`` is its std at 4 m (a RealSense D455,
    "< 2 % at 4 m", is about 0.08)."""
    pose_noise_std_m: float = 0.0
    """Pose noise standard deviation in metres per draw (not a variance)."""
    pose_noise_mode: Literal["cumulative", "per-step"] = "cumulative"
    """"cumulative" (the error is a random walk over the episode) or "per-step" (fresh each keyframe)."""
    pose_noise_model: Literal["observation", "belief-drift", "actuation"] = "belief-drift"
    """Where the noise goes and what is scored. "observation" (the paper's): the mapper fuses noisy depth at
    a believed pose that is off by the error, and everything the policy sees comes from that map, while
    coverage scores what the true cameras saw from the true pose. "belief-drift": the same corrupted map,
    and coverage is scored from it too. "actuation": the drone arrives off its goal by the error and knows
    where it is (maps use the true pose; the extra flight is collision-checked)."""

    def __post_init__(self) -> None:
        self.validate()
        object.__setattr__(self, "_validated", True)

    def __setattr__(self, name: str, value: Any) -> None:
        # Not frozen: the task and its wrappers change a field of the live config in place (e.g. the
        # scene-update probability around a reset), and components hold the same object. Instead every
        # assignment after construction is checked, and a refused value leaves the config unchanged.
        if not getattr(self, "_validated", False):
            object.__setattr__(self, name, value)
            return
        if name not in _FIELD_NAMES:
            raise AttributeError(f"ExploreConfig has no field {name!r}; valid: {sorted(_FIELD_NAMES)}")
        old = getattr(self, name)
        object.__setattr__(self, name, value)
        try:
            self.validate()
        except ValueError:
            object.__setattr__(self, name, old)
            raise

    def validate(self) -> None:
        """Raise ValueError naming the field and the fix for values that cannot work."""
        for f in fields(self):
            _check_field(f.name, getattr(self, f.name))
        if self.camera_near_m >= self.camera_far_m:
            raise ValueError(f"ExploreConfig.camera_near_m ({self.camera_near_m}) must be smaller than camera_far_m "
                             f"({self.camera_far_m})")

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



def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _numbers(v: Any, n: int) -> bool:
    return isinstance(v, (tuple, list)) and len(v) == n and all(_is_number(x) and math.isfinite(x) for x in v)


def _region_ok(v: Any) -> bool:
    return _numbers(v, 4) and v[0] < v[2] and v[1] < v[3]


def _range(low: float, high: float = math.inf, low_open: bool = False, high_open: bool = False):
    """A (predicate, requirement) pair for a number in a range (NaN fails every comparison)."""
    def ok(v: Any) -> bool:
        return _is_number(v) and (low < v if low_open else low <= v) and (v < high if high_open else v <= high)
    if high == math.inf:
        text = f"{'>' if low_open else '>='} {low:g}"
    else:
        text = f"in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    return ok, text


_POSITIVE = _range(0, low_open=True)
_NON_NEGATIVE = _range(0)
_FRACTION = _range(0, 1)
_FINITE_NON_NEGATIVE = (lambda v: _NON_NEGATIVE[0](v) and math.isfinite(v), "a finite number >= 0")
_POSITIVE_INT = (lambda v: isinstance(v, numbers.Integral) and not isinstance(v, bool) and v >= 1, "an integer >= 1")
_OPTIONAL_POSITIVE_INT = (lambda v: v is None or _POSITIVE_INT[0](v), "None or an integer >= 1")
_BOOL = (lambda v: isinstance(v, (bool, np.bool_)), "true or false")

_CHECKS: dict[str, tuple] = dict(
    camera_width=_POSITIVE_INT, camera_height=_POSITIVE_INT, ego_map_size=_POSITIVE_INT,
    pose_history_length=_POSITIVE_INT, coverage_3d_pixel_stride=_POSITIVE_INT,
    camera_hfov_deg=_range(0, 180, low_open=True, high_open=True),
    camera_near_m=_POSITIVE,
    # ManiSkill's int16 millimetre depth cannot hold more than 32.767 m.
    camera_far_m=(_range(0, 32, low_open=True)[0], "in (0, 32] (ManiSkill's int16 millimetre depth)"),
    flight_height_m=_POSITIVE, drone_radius_m=_POSITIVE, height_band_m=_POSITIVE,
    translation_range_m=_POSITIVE, rotation_range_rad=_POSITIVE, max_path_length_m=_POSITIVE,
    planning_margin_m=_NON_NEGATIVE, map_cell_size_m=_POSITIVE, map_height_band_m=_POSITIVE,
    ego_cell_size_m=_POSITIVE,
    coverage_reward_scale=_NON_NEGATIVE,
    collision_penalty=(_range(-math.inf, 0)[0], "<= 0 (it is added to the reward)"),
    termination_bonus=_NON_NEGATIVE, termination_bonus_coverage=_FRACTION,
    success_coverage=(_range(0, 1, low_open=True)[0], "in (0, 1] (a coverage fraction; 1.0 with "
                      "success_strictly_above=true never succeeds)"),
    stagnation_keyframes=_OPTIONAL_POSITIVE_INT, stagnation_min_keyframes=_OPTIONAL_POSITIVE_INT,
    stagnation_min_gain=_NON_NEGATIVE,
    coverage_tolerance_m=(_NON_NEGATIVE[0], ">= 0 (0 = exact matching)"),
    scene_update_prob=_FRACTION, start_margin_m=_NON_NEGATIVE,
    interior_point_xy=(lambda v: v is None or _numbers(v, 2), "None or two numbers (x, y)"),
    interior_region_xy=(lambda v: v is None or _region_ok(v), "None or four numbers (x0, y0, x1, y1) with x0 < x1 "
                        "and y0 < y1"),
    depth_noise_std_m=_FINITE_NON_NEGATIVE, pose_noise_std_m=_FINITE_NON_NEGATIVE,
)
"""Per-field requirements (a predicate and its text for the error); choice fields come from their Literal."""

_FIELD_NAMES = frozenset(f.name for f in fields(ExploreConfig))
CHOICES: dict[str, tuple] = {name: get_args(hint) for name, hint in get_type_hints(ExploreConfig).items()
                             if get_origin(hint) is Literal}
"""The allowed values of every choice field, read from its ``Literal`` annotation (the one place they are
written); other modules (command lines, evaluation settings) take them from here."""
for _name, _hint in get_type_hints(ExploreConfig).items():
    if _hint is bool:
        _CHECKS[_name] = _BOOL


def _check_field(name: str, value: Any) -> None:
    """ValueError (one line: the field, the value, what it must be) if ``value`` cannot work for ``name``."""
    if name in CHOICES:
        if value not in CHOICES[name]:
            raise ValueError(f"ExploreConfig.{name} must be one of {list(CHOICES[name])}, got {value!r}")
        return
    ok, requirement = _CHECKS.get(name, (None, ""))
    if ok is not None and not ok(value):
        raise ValueError(f"ExploreConfig.{name} must be {requirement}, got {value!r}")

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
