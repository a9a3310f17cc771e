"""Settings of one evaluation run, their validation, and the protocol keys ``--resume`` compares."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional

import torch

from gleam_ms.core.presets import DEFAULT_PROTOCOL

PROTOCOL_KEYS = ("policy", "scenes", "budget", "seed", "pose_noise", "pose_noise_mode", "depth_noise", "stagnation",
                 "stagnation_keyframes", "control_mode", "config", "stochastic", "protocol_preset", "pose_noise_model",
                 "goal_mask")
"""Settings that define the results; ``resume`` refuses a folder written with different ones (the number of
scenes and episodes per scene may grow: the extra episodes are simply added)."""
PROTOCOL_ADDED_LATER = {"stochastic": False, "protocol_preset": "gleam-ms", "pose_noise_model": "belief-drift",
                        "goal_mask": False}
"""Keys that older result folders lack, with the value they were evaluated with."""

FLAG_FIELDS = {"pose_noise_std_m": "--pose-noise", "depth_noise_std_m": "--depth-noise",
               "pose_noise_mode": "--pose-noise-mode", "pose_noise_model": "--pose-noise-model",
               "stagnation_keyframes": "--stagnation / --stagnation-keyframes"}
"""ExploreConfig fields that settings of their own set (``env_config`` writes them over ``config``), with the
command-line flag: a ``config`` (``--set``) value for one of them would be silently overwritten, so it is refused."""


@dataclass
class EvalSettings:
    """Everything one evaluation run needs (the command line maps onto these fields one to one)."""

    policy: str = "fbe"
    """"random", "vacuum", "fbe" or the path of an SB3 ``.zip``."""
    scenes: str = "procthor:test"
    """Scene spec (see ``gleam_ms.scene_builders.catalog``)."""
    episodes_per_scene: int = 10
    budget: int = 50
    """Keyframe budget per episode, counted as the protocol counts keyframes: moves after a free start
    (gleam-ms), or including the start keyframe (paper, reference: then ``max_episode_steps = budget - 1``)."""
    max_scenes: Optional[int] = None
    """Keep only the first N scenes of the spec."""
    seed: int = 0
    """Seed of the start poses, the policies' draws and the sensor noise."""
    out: str = "results/eval"
    num_envs: int = 1
    """Parallel envs; the CPU backend supports only 1."""
    starts: Optional[str] = None
    """A ``starts.json`` to reuse (e.g. another method's), instead of drawing from ``seed``."""
    resume: bool = False
    pose_noise: float = 0.0
    """Standard deviation (m) of the Gaussian pose noise (ExploreConfig.pose_noise_std_m)."""
    pose_noise_mode: str = "cumulative"
    pose_noise_model: Optional[str] = None
    """"observation", "belief-drift" or "actuation" (ExploreConfig.pose_noise_model); None: the protocol's."""
    depth_noise: float = 0.0
    """Standard deviation (m) of the depth noise (ExploreConfig.depth_noise_std_m; its shape:
    ``config={"depth_noise_model": ...}``)."""
    stagnation: Optional[bool] = None
    """End episodes that stagnate; None: as the protocol does (on for "paper")."""
    stagnation_keyframes: Optional[int] = None
    """Keyframes of the stagnation window; None: the protocol's, else 10."""
    protocol_preset: str = DEFAULT_PROTOCOL
    """"gleam-ms", "paper" or "reference" (:mod:`gleam_ms.protocol`): the task values underneath ``config``
    and the flags above."""
    control_mode: str = "goal_se2"
    device: str = "auto"
    """"cpu", "gpu" or "auto" (gpu when CUDA is available)."""
    config: dict = field(default_factory=dict)
    """Extra ExploreConfig overrides (e.g. {"camera_height": 32})."""
    progress: bool = True
    stochastic: bool = False
    """Trained (SB3) policies sample their actions instead of acting with the mean (no effect on baselines)."""
    goal_mask: bool = False
    """A GLEAM (SB3 goal_cell) policy chooses only among reachable, safe goals (gleam_ms.policies.goal_mask)."""
    skip_failed_episodes: bool = True
    """An episode whose env step raises is reported (stderr, ``summary.json["failed_episodes"]``) and left
    out instead of ending the run; ``--resume`` retries it. False: the exception propagates."""
    workers: int = 1
    """Worker processes, each with its own env, taking whole scenes (Ray, the ``ray`` extra, when > 1 or with
    ``ray_address``). Not part of the protocol: per-episode results are the same for every value."""
    ray_address: Optional[str] = None
    """An existing Ray cluster to run the workers on (``ray.init(address=...)``); None: a local, loopback-only
    Ray instance when ``workers > 1``."""

    def __post_init__(self) -> None:
        # Unset choices take the protocol's values, so the settings (and the result files) hold what was run.
        from gleam_ms.core.presets import protocol_env_values

        preset = protocol_env_values(self.protocol_preset)
        if self.stagnation is None:
            self.stagnation = preset["stagnation_keyframes"] is not None
        if self.stagnation_keyframes is None:
            self.stagnation_keyframes = preset["stagnation_keyframes"] or 10
        if self.pose_noise_model is None:
            self.pose_noise_model = preset["pose_noise_model"]

    def validate(self) -> None:
        if self.episodes_per_scene < 1:
            raise ValueError(f"episodes_per_scene must be >= 1, got {self.episodes_per_scene}")
        if self.budget < 1:
            raise ValueError(f"budget must be >= 1, got {self.budget}")
        if self.max_scenes is not None and self.max_scenes < 1:
            raise ValueError(f"max_scenes must be >= 1, got {self.max_scenes}")
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {self.num_envs}")
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.pose_noise < 0 or self.depth_noise < 0:
            raise ValueError("noise standard deviations must be >= 0")
        from gleam_ms.core.config import CHOICES

        for name, value in (("pose_noise_mode", self.pose_noise_mode), ("pose_noise_model", self.pose_noise_model)):
            if value not in CHOICES[name]:
                raise ValueError(f"{name} must be one of {list(CHOICES[name])}, got {value!r}")
        owned = sorted(set(self.config) & set(FLAG_FIELDS))
        if owned:
            raise ValueError(f"--set {owned[0]}: this evaluation sets it with {FLAG_FIELDS[owned[0]]}; use that flag")
        if self.device not in ("auto", "cpu", "gpu"):
            raise ValueError(f"device must be 'auto', 'cpu' or 'gpu', got {self.device!r}")

    def uses_ray(self) -> bool:
        """Whether the episodes run in Ray workers (else in this process, with no Ray involved)."""
        return self.workers > 1 or self.ray_address is not None

    def resolved_device(self) -> str:
        if self.device == "auto":
            return "gpu" if torch.cuda.is_available() else "cpu"
        return self.device

    def protocol(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: d[k] for k in PROTOCOL_KEYS}

    def describe(self) -> dict:
        """The protocol plus the size of the evaluated set (for result files)."""
        return dict(self.protocol(), episodes_per_scene=self.episodes_per_scene, max_scenes=self.max_scenes)

    def env_config(self) -> dict:
        """ExploreConfig values for this evaluation: where the protocol departs from the defaults, then ``config``,
        then the flags (so gleam-ms gives only the overrides, as a caller's env is checked against these)."""
        from gleam_ms.core.config import ExploreConfig
        from gleam_ms.core.presets import protocol_env_values

        default = ExploreConfig()
        cfg = {k: v for k, v in protocol_env_values(self.protocol_preset).items() if getattr(default, k) != v}
        cfg.update(self.config)
        cfg.update(pose_noise_std_m=float(self.pose_noise), pose_noise_mode=self.pose_noise_mode,
                   pose_noise_model=self.pose_noise_model, depth_noise_std_m=float(self.depth_noise),
                   stagnation_keyframes=int(self.stagnation_keyframes) if self.stagnation else None,
                   scene_update_prob=0.0)  # the evaluator picks the scenes itself
        return cfg

    def resolved_config(self) -> dict:
        """Every ExploreConfig field as this evaluation's env gets it (written to config.json and the summary)."""
        from gleam_ms.core.config import ExploreConfig

        return dataclasses.asdict(ExploreConfig.from_kwargs(self.env_config(), {}))

    def episode_steps(self) -> int:
        """``max_episode_steps`` of the budget (one fewer than ``budget`` when the start keyframe counts)."""
        from gleam_ms.core.presets import episode_steps

        return episode_steps(self.budget, bool(self.env_config().get("count_start_keyframe", False)))
