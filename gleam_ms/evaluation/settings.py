"""Settings of one evaluation run, their validation, and the protocol keys ``--resume`` compares.

The fields are the flags of ``python -m gleam_ms.evaluate`` too (:mod:`gleam_ms.evaluation.cli` derives its parser
from them with tyro): a field's docstring is its ``--help`` text (tyro keeps the docstring's line breaks, so they
fall between clauses), its annotation's tyro markers the flag's name and form. The fields the command line sets
another way (``--policy``, ``--control-mode``, ``--set`` and the noise flags, ``--fail-fast``) are ``Suppress``-ed.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Annotated, Optional

import torch
import tyro
from tyro.conf import Suppress

from gleam_ms.cli_common import Device
from gleam_ms.core.presets import DEFAULT_PROTOCOL, ProtocolName

PROTOCOL_KEYS = ("policy", "scenes", "budget", "seed", "control_mode", "config", "stochastic", "protocol_preset",
                 "goal_mask")
"""Settings that define the results; ``resume`` refuses a folder written with different ones (the number of
scenes and episodes per scene may grow: the extra episodes are simply added). ``config`` is compared as
:meth:`EvalSettings.protocol` normalises it: the overrides that differ from the preset."""
PROTOCOL_ADDED_LATER = {"stochastic": False, "protocol_preset": "gleam-ms", "goal_mask": False}
"""Keys that older result folders lack, with the value they were evaluated with."""

NOISE_FLAG_FIELDS = {"pose_noise": "pose_noise_std_m", "depth_noise": "depth_noise_std_m",
                     "pose_noise_mode": "pose_noise_mode", "pose_noise_model": "pose_noise_model"}
"""The evaluation's noise flags (fields of :class:`gleam_ms.evaluation.cli.EvalCommand`), with the ExploreConfig
field each one sets. Result folders written before the flags became ``config`` entries hold the values under these
names (and stagnation as ``stagnation`` on/off and ``stagnation_keyframes``)."""


def recorded_config(settings: dict) -> dict:
    """The ExploreConfig overrides of a recorded run (``summary["settings"]``, or config.json's "settings" or
    "protocol"), with the noise and stagnation values of older records moved in under their field names."""
    config = dict(settings.get("config") or {})
    if "pose_noise" not in settings and "stagnation" not in settings:
        return config
    for old, field_name in NOISE_FLAG_FIELDS.items():
        if settings.get(old) is not None:
            config.setdefault(field_name, settings[old])
    if "pose_noise" in settings and not settings.get("pose_noise_model"):
        config.setdefault("pose_noise_model", "belief-drift")  # runs from before the model was recorded
    if "stagnation" in settings:
        keyframes = settings.get("stagnation_keyframes") or 10
        config.setdefault("stagnation_keyframes", int(keyframes) if settings["stagnation"] else None)
    return config


def effective_config(settings: dict) -> dict:
    """Every ExploreConfig field of a recorded run as its settings give it: the defaults, under them the preset's
    values, under those the overrides (:func:`recorded_config`)."""
    from gleam_ms.core.config import ExploreConfig
    from gleam_ms.core.presets import protocol_env_values

    preset = settings.get("protocol_preset") or PROTOCOL_ADDED_LATER["protocol_preset"]
    return {**dataclasses.asdict(ExploreConfig()), **protocol_env_values(preset), **recorded_config(settings)}


def normalised_config(settings: dict) -> dict:
    """The overrides of a recorded run that differ from its preset's values, sorted by field (how ``resume``
    compares two runs' ``config``, whichever flags or ``--set`` items gave the values)."""
    preset = effective_config({"protocol_preset": settings.get("protocol_preset")})
    return {k: v for k, v in sorted(recorded_config(settings).items()) if preset.get(k) != v}


@dataclass
class EvalSettings:
    """Everything one evaluation run needs (the command line maps onto these fields, see the module docstring)."""

    policy: Suppress[str] = "fbe"
    """"random", "vacuum", "fbe" or the path of an SB3 ``.zip``."""
    scenes: str = "procthor:test"
    """Scene spec (gleam_ms.scene_builders.catalog)."""
    episodes_per_scene: int = 10
    """Episodes per scene, each from its own start pose (shared by every method)."""
    budget: Annotated[int, tyro.conf.arg(metavar="N")] = 50
    """Keyframes per episode, counted as the protocol counts them: moves after a free start (gleam-ms),
    or including the start keyframe (paper, reference: then max_episode_steps = budget - 1)."""
    max_scenes: Annotated[Optional[int], tyro.conf.arg(metavar="N")] = None
    """Keep only the first N scenes of the spec."""
    seed: int = 0
    """Seed of the start poses, the policies' draws and the sensor noise."""
    out: str = "results/eval"
    """Result folder."""
    num_envs: int = 1
    """Parallel envs; the CPU backend supports only 1."""
    starts: Optional[str] = None
    """Reuse the start poses of this starts.json (e.g. another method's) instead of drawing them from the seed."""
    resume: bool = False
    """Skip the episodes already in the result folder's episodes.csv."""
    protocol_preset: Annotated[ProtocolName, tyro.conf.arg(name="protocol")] = DEFAULT_PROTOCOL
    """Preset of every protocol choice (coverage target, counting, termination, noise model; docs/evaluation.md):
    the task values under the config overrides, which the noise and stagnation flags and --set write."""
    control_mode: Suppress[str] = "goal_se2"
    """The task's action space, "goal_se2" or "goal_cell" (the one an SB3 policy was trained for)."""
    device: Device = "auto"
    """Simulation and rendering: auto (gpu when CUDA is available), cpu or gpu."""
    config: Suppress[dict] = field(default_factory=dict)
    """ExploreConfig overrides on top of the preset (e.g. {"camera_height": 32}; the command line's noise and
    stagnation flags write ``pose_noise_std_m``, ``pose_noise_mode``, ``pose_noise_model``, ``depth_noise_std_m``
    and ``stagnation_keyframes`` here)."""
    progress: bool = True
    """A progress bar (--no-progress: none)."""
    stochastic: bool = False
    """Trained (SB3) policies sample their actions instead of acting with the mean (no effect on baselines)."""
    goal_mask: bool = False
    """A GLEAM (SB3 goal_cell) policy chooses only among reachable, safe goals (gleam_ms.explorer.goal_mask)."""
    skip_failed_episodes: Suppress[bool] = True
    """An episode whose env step raises is reported (stderr, ``summary.json["failed_episodes"]``) and left
    out instead of ending the run; ``--resume`` retries it. False: the exception propagates."""
    workers: int = 1
    """Worker processes, each with its own env, taking whole scenes (Ray, the 'ray' extra, when > 1 or with a Ray
    address).
    Not part of the protocol: per-episode results are the same for every value."""
    trust_checkpoint: bool = False
    """An SB3 --policy zip without a policy card is yours:
    load it with SB3's loader (cloudpickle, which can run code stored in the file) without the warning that says so
    (docs/security.md). Not part of the protocol."""
    force: bool = False
    """Write into a result folder that another tool (or another configuration) wrote:
    its files in the way are renamed *.bak first (gleam_ms.core.output_folder), never deleted."""
    ray_address: Annotated[Optional[str], tyro.conf.arg(metavar="ADDR")] = None
    """An existing Ray cluster to run the workers on (ray.init(address=...), e.g. auto or HOST:PORT);
    None: a local, loopback-only Ray instance when workers > 1."""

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
        from gleam_ms.core.config import ExploreConfig

        ExploreConfig.from_kwargs(self.env_config(), {})  # every override checked as the env will check it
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
        return {**{k: d[k] for k in PROTOCOL_KEYS}, "config": normalised_config(d)}

    def describe(self) -> dict:
        """The protocol plus the size of the evaluated set (for result files)."""
        return dict(self.protocol(), episodes_per_scene=self.episodes_per_scene, max_scenes=self.max_scenes)

    def env_config(self) -> dict:
        """ExploreConfig values for this evaluation: where the protocol departs from the defaults, then ``config``
        (so gleam-ms gives only the overrides, as a caller's env is checked against these)."""
        from gleam_ms.core.config import ExploreConfig
        from gleam_ms.core.presets import protocol_env_values

        default = ExploreConfig()
        cfg = {k: v for k, v in protocol_env_values(self.protocol_preset).items() if getattr(default, k) != v}
        cfg.update(self.config)
        cfg.update(scene_update_prob=0.0)  # the evaluator picks the scenes itself
        return cfg

    def resolved_config(self) -> dict:
        """Every ExploreConfig field as this evaluation's env gets it (written to config.json and the summary)."""
        from gleam_ms.core.config import ExploreConfig

        return dataclasses.asdict(ExploreConfig.from_kwargs(self.env_config(), {}))

    def episode_steps(self) -> int:
        """``max_episode_steps`` of the budget (one fewer than ``budget`` when the start keyframe counts)."""
        from gleam_ms.core.presets import episode_steps

        return episode_steps(self.budget, bool(self.env_config().get("count_start_keyframe", False)))
