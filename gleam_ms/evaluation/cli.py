"""The command line of ``python -m gleam_ms.evaluate``: flags -> :class:`EvalSettings`, then a run or ``--compare``.

``python -m gleam_ms.evaluate`` is the one evaluation entry point; ``examples/evaluate.py`` and
``python -m gleam_ms.evaluation.cli`` are aliases that call this :func:`main`.

The parser is derived with tyro from :class:`EvalCommand`: the :class:`EvalSettings` fields (their docstrings are
the help) and the options that exist only here, which :meth:`EvalCommand.to_settings` turns into settings."""

from __future__ import annotations

import dataclasses
import logging
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Callable, Literal, Optional, Sequence, get_type_hints

import tyro
from tyro.conf import OmitArgPrefixes

from gleam_ms.cli_common import DebugFlag, Overrides, configure_logging, overrides, shared_flag
from gleam_ms.core.config import ExploreConfig
from gleam_ms.core.presets import PROTOCOLS, protocol_env_values
from gleam_ms.evaluation.result_files import write_text_atomic
from gleam_ms.evaluation.runner import evaluate
from gleam_ms.evaluation.settings import NOISE_FLAG_FIELDS, EvalSettings
from gleam_ms.evaluation.tables import compare_table
from gleam_ms.ray_cluster import INSTALL_HINT, ray_installed

log = logging.getLogger(__name__)

PROG = "python -m gleam_ms.evaluate"
DESCRIPTION = ("The benchmark evaluation: fixed shared start poses, "
               "per-episode metrics, result files, the paper's tables.")
"""The ``--help`` summary (the first line of ``gleam_ms.evaluate``'s docstring)."""

_TASK_FIELDS = get_type_hints(ExploreConfig)
PoseNoiseMode = _TASK_FIELDS["pose_noise_mode"]
PoseNoiseModel = _TASK_FIELDS["pose_noise_model"]
"""The choices of the noise flags: ExploreConfig's ``Literal`` annotations (the one place they are written)."""


def _task_default(name: str) -> str:
    """The ``--help`` hint of a flag left to the task's own value of ExploreConfig field ``name``."""
    return f"(default: the task's, {getattr(ExploreConfig(), name)})"


def _protocol_default(name: str, show: Callable[[Any], str] = str) -> str:
    """The ``--help`` hint of a flag left to the protocol: each preset's value of ExploreConfig field ``name``."""
    return "(default: the protocol's: " + ", ".join(f"{preset} {show(protocol_env_values(preset)[name])}"
                                                   for preset in PROTOCOLS) + ")"


def _hint(text: str) -> Any:
    """A tyro marker: ``text`` in place of the ``(default: ...)`` that ``--help`` shows after a flag's help."""
    return tyro.conf.arg(help_behavior_hint=text)


@dataclass
class EvalCommand:
    """The flags of ``python -m gleam_ms.evaluate``: the :class:`EvalSettings` fields under their own names, and the
    options that exist only on the command line (a field's docstring is its ``--help``)."""

    policy: Annotated[Optional[str], _hint("(required unless --compare is given)")] = None
    """random, vacuum, fbe; ans, occant, upen, anm (shipped weights) or NAME:PATH;
    gleam (the shipped GLEAM checkpoint, gleam_ms.checkpoints), gleam_bc (learned from the oracle), gleam_2d,
    gleam_cell; oracle (privileged); or the path of an SB3 .zip."""
    settings: OmitArgPrefixes[EvalSettings] = field(default_factory=EvalSettings)
    """The run's settings (EvalSettings), one flag a field."""
    pose_noise: Annotated[Optional[float], tyro.conf.arg(metavar="STD"),
                          _hint(_task_default("pose_noise_std_m"))] = None
    """Pose noise standard deviation, metres (pose_noise_std_m;
    the paper's table labels its values sigma^2 yet gives metres: see docs/evaluation.md)."""
    pose_noise_mode: Annotated[Optional[PoseNoiseMode], _hint(_task_default("pose_noise_mode"))] = None
    """How the pose noise accumulates (pose_noise_mode)."""
    pose_noise_model: Annotated[Optional[PoseNoiseModel], _hint(_protocol_default("pose_noise_model"))] = None
    """observation: the policy's map is fused from noisy depth at a drifting believed pose,
    and coverage scores what the true cameras saw; belief-drift: the same map, and coverage scored from it;
    actuation: the drone arrives off its goal and knows where it is."""
    depth_noise: Annotated[Optional[float], tyro.conf.arg(metavar="STD"),
                           _hint(_task_default("depth_noise_std_m"))] = None
    """Depth noise standard deviation, metres (depth_noise_std_m)."""
    stagnation: Annotated[Optional[bool], _hint(_protocol_default("stagnation_keyframes",
                                                                  lambda window: "on" if window else "off"))] = None
    """End episodes after 10 keyframes with < 1 point of coverage gain."""
    stagnation_keyframes: Annotated[Optional[int], tyro.conf.arg(metavar="N"),
                                    _hint(_protocol_default("stagnation_keyframes"))] = None
    """Keyframes of the stagnation window (stagnation_keyframes; turns the rule on)."""
    control_mode: Annotated[Optional[Literal["goal_se2", "goal_cell"]], _hint(
        f"(default: the one an SB3 .zip was trained for, else {EvalSettings.control_mode})")] = None
    """The task's action space."""
    set: Overrides = ()
    """Extra ExploreConfig override (JSON value), e.g. --set camera_height=32."""
    fail_fast: Annotated[bool, _hint("(default: report it, leave it out, go on)")] = False
    """Stop at the first episode that raises."""
    torch_threads: Annotated[Optional[int], shared_flag("torch_threads", metavar="N"),
                             _hint("(default: torch's own; Ray workers keep one each)")] = None
    """Torch threads of this process; not a protocol setting: episodes are the same for every value."""
    compare: Annotated[Optional[tuple[str, ...]], tyro.conf.arg(metavar="DIR")] = None
    """Print the combined table of these result folders and exit."""
    table_out: Optional[str] = None
    """With --compare: also write the table to this file."""
    debug: DebugFlag = False

    def config(self) -> dict:
        """The ExploreConfig overrides of ``--set`` and of the noise and stagnation flags (a field given both ways,
        or ``--no-stagnation`` with ``--stagnation-keyframes``, raises)."""
        config = overrides(self.set)
        given = {field_name: getattr(self, flag) for flag, field_name in NOISE_FLAG_FIELDS.items()
                 if getattr(self, flag) is not None}
        if self.stagnation_keyframes is not None and self.stagnation_keyframes < 1:
            raise ValueError(f"--stagnation-keyframes must be >= 1, got {self.stagnation_keyframes}; --no-stagnation "
                             "turns the rule off")
        if self.stagnation is False and self.stagnation_keyframes is not None:
            raise ValueError("--no-stagnation and --stagnation-keyframes contradict each other; give one")
        if self.stagnation is False:
            given["stagnation_keyframes"] = None
        elif self.stagnation or self.stagnation_keyframes is not None:
            given["stagnation_keyframes"] = (self.stagnation_keyframes or
                                             protocol_env_values(self.settings.protocol_preset)["stagnation_keyframes"]
                                             or 10)
        twice = sorted(set(config) & set(given))
        if twice:
            raise ValueError(f"--set {twice[0]} is also given by its own flag; give it once")
        return {**config, **given}

    def to_settings(self) -> EvalSettings:
        """The :class:`EvalSettings` of a run: the settings flags, ``--policy`` (a ValueError without it), the control
        mode (the policy's where not given), :meth:`config` and ``--fail-fast``."""
        if self.policy is None:
            raise ValueError("--policy is required (random, vacuum, fbe or an SB3 .zip), unless --compare is given")
        return dataclasses.replace(self.settings, policy=self.policy,
                                   control_mode=self.control_mode or control_mode_for(self.policy),
                                   config=self.config(), skip_failed_episodes=not self.fail_fast)


def parse_command(argv: Optional[Sequence[str]] = None) -> EvalCommand:
    """The :class:`EvalCommand` of ``argv`` (``sys.argv[1:]`` by default); bad flags print tyro's error and exit 2.

    ``DisallowNone``: an optional flag takes a value or is left out, as before (no ``--max-scenes None``), and the
    tri-state ``--stagnation`` stays the flag pair ``--stagnation/--no-stagnation``."""
    return tyro.cli(EvalCommand, prog=PROG, description=DESCRIPTION, args=argv, config=(tyro.conf.DisallowNone,))


def control_mode_for(policy: str, default: str = EvalSettings.control_mode) -> str:
    """The control mode an SB3 checkpoint acts in (Discrete -> goal_cell, Box -> goal_se2); ``default``
    for the built-in baselines (they act in either) and for paths that are not readable SB3 zips (the
    runner reports those with its own clear error)."""
    from gleam_ms.policies import sb3_path

    policy = sb3_path(policy)
    if not policy.endswith(".zip") or not Path(policy).is_file():
        return default
    import gymnasium as gym
    from stable_baselines3.common.save_util import load_from_zip_file

    try:
        data, _, _ = load_from_zip_file(policy, device="cpu", load_data=True)
    except Exception:  # noqa: BLE001 - reported by the runner when it loads the policy
        return default
    space = (data or {}).get("action_space")
    return "goal_cell" if isinstance(space, gym.spaces.Discrete) else default


def main(argv: Optional[Sequence[str]] = None) -> int:
    configure_logging()
    command = parse_command(argv)
    if command.compare:
        table = compare_table(command.compare)
        print(table)
        if command.table_out:
            Path(command.table_out).parent.mkdir(parents=True, exist_ok=True)
            write_text_atomic(command.table_out, table)
        return 0
    settings = command.to_settings()
    if settings.uses_ray() and not ray_installed():
        print(INSTALL_HINT, file=sys.stderr)
        return 2
    if command.torch_threads is not None:
        if command.torch_threads < 1:
            raise ValueError(f"--torch-threads must be an integer >= 1, got {command.torch_threads}")
        import torch

        torch.set_num_threads(command.torch_threads)
    try:
        summary = evaluate(settings)
    except KeyboardInterrupt:
        from gleam_ms.evaluation.result_files import read_episodes

        saved = len(read_episodes(Path(settings.out) / "episodes.csv"))
        log.warning("interrupted: %d episodes are saved in %s; run the same command with --resume to go on from "
                    "there", saved, settings.out)
        return 130
    print((Path(settings.out) / "table.md").read_text())
    if summary.get("failed_scenes"):
        log.warning("incomplete: %d scenes failed to load and their episodes are missing: %s",
                    len(summary["failed_scenes"]), summary["failed_scenes"])
    if summary.get("failed_episodes"):
        log.warning("incomplete: %d episodes raised and are missing: %s; --resume retries them",
                    len(summary["failed_episodes"]), summary["failed_episodes"])
    return 0 if summary.get("complete") else 1


if __name__ == "__main__":  # an alias of ``python -m gleam_ms.evaluate``
    from gleam_ms.cli_errors import run_cli

    sys.exit(run_cli(main))
