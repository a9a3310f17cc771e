"""Train the ANS global policy (or OccAnt's, with ``--anticipation``) on ``GLEAM-Explore-v0`` with PPO (SB3).

Readable top to bottom: arguments, environments, model, callbacks, training, saving.

    # ANS: about 90 minutes on a 2-core CPU (docs/baselines.md)
    python examples/train_ans.py --out runs/ans --total-timesteps 12000
    # OccAnt: the same policy on the anticipated map; the reward counts correctly anticipated area
    python examples/train_ans.py --anticipation checkpoints/occant_anticipation_cpu.pt --out runs/occant
    # continue an interrupted run where its last checkpoint stopped
    python examples/train_ans.py --resume runs/ans/checkpoints --out runs/ans
    # write the shipped inference copy (no Adam state) of a finished run
    python examples/train_ans.py --export runs/ans/final.zip checkpoints/ans_cpu.pt

Every setting is a flag (``--help``): the command line is derived from :class:`Args` with tyro, as
``examples/train_ppo.py``'s is, a field's docstring its help. Environments:
:class:`gleam_ms.rl.global_goal_env.GlobalGoalEnv` (observation (4, G, G) map, action ``Discrete(G * G)`` long-term
goal) over CPU envs as ``examples/train_ppo.py`` builds them (forkserver processes, scene pool, random starts,
stagnation termination). Outputs under ``--out`` as there: ``tb/``, ``episodes.csv``, ``checkpoints/`` (atomic,
resumable), ``final.zip`` + ``final.json``.
"""

import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Optional

import tyro
from tyro.conf import OmitArgPrefixes

from gleam_ms.cli_common import DebugFlag, Overrides, check_json_object, overrides, shared_flag

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Args:
    """Every argument of a training run (saved as args.json and in each checkpoint; a field's docstring is its
    ``--help``)."""

    out: str = "runs/ans"
    """Output directory (TensorBoard, CSV, checkpoints)."""
    seed: int = 1
    """Seed of the policy init, the trainer RNG and the env resets."""
    total_timesteps: int = 12_000
    """Env steps (keyframes) in total, counting a resumed run's."""
    num_envs: int = 2
    """Parallel CPU envs (one process each)."""
    scenes: str = "procthor:train:10"
    """Scene spec(s), comma separated (training split only)."""
    camera_size: int = 256
    """Width = height of each depth camera."""
    max_episode_steps: Annotated[int, shared_flag("max_episode_steps", metavar="N")] = 50
    """Keyframes per training episode."""
    stagnation_keyframes: int = 10
    """End training episodes that gain < 1 point of coverage over this many keyframes; 0 = off."""
    grid_size: int = 64
    """G: the global map is pooled to G x G (a positive multiple of 8)."""
    anticipation: Optional[str] = None
    """OccAnt: anticipation weights (gleam_ms.predictors); the policy reads the anticipated map."""
    reward: Optional[str] = None
    """'area' (ANS default: explored-area gain), 'correct_area' (OccAnt default) or 'task'."""
    resume: Optional[str] = None
    """Continue from a checkpoint (zip, json or checkpoint dir); the run's saved arguments are the defaults."""
    checkpoint_freq: int = 1024
    """Save a checkpoint every this many env steps."""
    progress_bar: bool = True
    """Show a tqdm progress bar."""
    torch_threads: Annotated[int, shared_flag("torch_threads", metavar="N")] = 1
    """Torch threads of the trainer process."""
    # The 4096-way goal categorical barely moved at lr 2.5e-4 / gamma 0.99 (approx. KL ~1e-4 per update,
    # entropy pinned at ln 4096) and 5e-4 / 0.9 (~1e-3); these are the shipped runs' settings.
    learning_rate: Annotated[float, shared_flag("learning_rate")] = 1.5e-3
    """Adam learning rate."""
    n_steps: int = 128
    """Steps per env per rollout."""
    batch_size: int = 128
    """Minibatch size."""
    n_epochs: int = 4
    """Epochs per rollout."""
    gamma: float = 0.9
    """Discount (short: a goal's credit is its own gain)."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    ent_coef: float = 0.01
    """Entropy coefficient."""
    features_dim: int = 256
    """Pooled features of the critic / map context."""
    env_kwargs: Optional[str] = None
    """Extra gym.make keywords as JSON (any ExploreConfig field), e.g. '{"pose_history_length": 10}'."""


@dataclass
class TrainCommand:
    """The command line: :class:`Args` under their own flags, and the options that are no training argument."""

    args: OmitArgPrefixes[Args] = field(default_factory=Args)
    """The training arguments (saved as args.json)."""
    set: Overrides = ()
    """ExploreConfig override (JSON value), e.g. --set pose_history_length=10;
    merged into --env-kwargs (and wins over it)."""
    export: Annotated[Optional[tuple[str, str]], tyro.conf.arg(metavar="CHECKPOINT OUT")] = None
    """Write an inference copy of CHECKPOINT (no Adam state) to OUT and exit."""
    debug: DebugFlag = False


DESCRIPTION = (__doc__.split("\n\n")[0] + "\n--resume sets the defaults (the run's own arguments, e.g. --resume "
               "runs/ans/checkpoints --help); flags given explicitly win.")
"""The ``--help`` text above the flags."""


def _parse(argv: list[str], defaults: Args) -> TrainCommand:
    """tyro's parse of ``argv`` over ``defaults``; bad flags print tyro's error and exit 2 (``DisallowNone``: an
    optional flag takes a value or is left out: no ``--resume None``)."""
    return tyro.cli(TrainCommand, args=argv, default=TrainCommand(args=defaults), description=DESCRIPTION,
                    config=(tyro.conf.DisallowNone,))


def layered_defaults(argv: list[str]) -> Args:
    """The defaults the flags given override: a resumed run's own arguments, else the dataclass's.

    tyro cannot tell a flag given from its default, so ``--resume`` is read first, by parsing ``argv`` (less
    ``--help``) over the dataclass's defaults."""
    peek = [arg for arg in argv if arg not in ("-h", "--help")]
    first = _parse(peek, Args()).args
    return Args(**_saved_args(first.resume)) if first.resume else Args()


def parse_args(argv: Optional[list[str]] = None) -> tuple[Args, Optional[tuple[str, str]]]:
    """The run's :class:`Args` (the flags given over :func:`layered_defaults`, ``--set`` joined to the env keywords;
    checked: :func:`validate`) and ``--export CHECKPOINT OUT`` if given."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = _parse(argv, layered_defaults(argv))
    args = command.args
    if command.set:  # --set FIELD=VALUE joins the env keywords, saved in args.json as --env-kwargs
        try:
            extra = {**json.loads(args.env_kwargs or "{}"), **overrides(command.set)}
        except (ValueError, TypeError) as err:
            raise ValueError(f"--set / --env-kwargs: {err}") from None
        args = dataclasses.replace(args, env_kwargs=json.dumps(extra))
    validate(args)
    return args, command.export


def _saved_args(path: str) -> dict:
    """The arguments a checkpoint's run was started with (less --resume)."""
    from gleam_ms.rl.checkpoints import CheckpointError, resolve_checkpoint

    try:
        _, meta = resolve_checkpoint(path)
    except CheckpointError as err:
        raise ValueError(f"--resume: {err}") from None
    names = {f.name for f in dataclasses.fields(Args)} - {"resume"}
    return {k: v for k, v in meta.get("args", {}).items() if k in names}


def validate(args: Args) -> None:
    """ValueError (one line: ``run_cli`` prints it) for arguments that cannot work together; tyro has checked each
    flag's type."""
    if args.grid_size < 8 or args.grid_size % 8:
        raise ValueError(f"--grid-size must be a positive multiple of 8, got {args.grid_size}")
    if args.num_envs * args.n_steps % args.batch_size:
        raise ValueError(f"num_envs * n_steps ({args.num_envs * args.n_steps}) must be a multiple of --batch-size "
                         f"({args.batch_size})")
    for name in ("anticipation", "resume"):
        if getattr(args, name) and not Path(getattr(args, name)).exists():
            raise ValueError(f"--{name} {getattr(args, name)!r} does not exist")
    if args.env_kwargs:
        check_json_object(args.env_kwargs, "--env-kwargs")


def env_kwargs(args: Args) -> dict:
    """gym.make keywords of the training envs (``max_episode_steps`` counted as train_ppo.py counts it)."""
    from gleam_ms.core.config import ExploreConfig
    from gleam_ms.protocol import episode_steps

    kwargs = dict(camera_width=args.camera_size, camera_height=args.camera_size,
                  stagnation_keyframes=args.stagnation_keyframes or None, control_mode="goal_se2")
    kwargs.update(json.loads(args.env_kwargs) if args.env_kwargs else {})
    counts_start = ExploreConfig.from_kwargs(None, dict(kwargs)).count_start_keyframe
    return dict(kwargs, max_episode_steps=episode_steps(args.max_episode_steps, counts_start))


def map_record(args: Args) -> dict:
    """What the checkpoint records about the map its policy reads (OccAntPolicy loads the weights named here)."""
    if not args.anticipation:
        return {"source": "observed"}
    from gleam_ms.core.file_digest import file_sha256

    path = Path(args.anticipation).resolve()
    shown = path.relative_to(REPO) if path.is_relative_to(REPO) else path
    return {"source": "anticipated", "anticipation": str(shown), "anticipation_sha256": file_sha256(str(path))}


def export(src: str, dst: str) -> int:
    """Inference copy with the map record kept (``export_policy`` keeps every saved attribute)."""
    from gleam_ms.rl.checkpoints import export_policy

    print(f"[train_ans] exported {export_policy(src, dst)}", flush=True)
    return 0


def main(argv: Optional[list[str]] = None) -> int:
    args, export_paths = parse_args(argv)
    if export_paths:
        return export(*export_paths)
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.utils import set_random_seed

    from gleam_ms.policies.ans import GlobalGoalPolicy, global_policy_kwargs
    from gleam_ms.rl import callbacks as cb
    from gleam_ms.rl.checkpoints import CheckpointError, load_checkpoint, save_checkpoint
    from gleam_ms.rl.global_goal_env import make_global_goal_vec_env
    from gleam_ms.scene_builders.catalog import resolve_scenes

    torch.set_num_threads(args.torch_threads)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scenes = [s.strip() for s in args.scenes.split(",") if s.strip()]
    try:
        n_scenes = len(resolve_scenes(scenes))
    except (ValueError, KeyError) as err:
        print(f"error: bad --scenes {scenes}: {err}", file=sys.stderr)
        return 2
    kind = "OccAnt" if args.anticipation else "ANS"
    print(f"[train_ans] {kind}: {n_scenes} scenes from {scenes}; {args.num_envs} envs; out={out}", flush=True)
    (out / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=2))

    # --- environments ------------------------------------------------------------------------------
    set_random_seed(args.seed)
    vec_env = make_global_goal_vec_env(args.num_envs, scenes, seed=args.seed, env_kwargs=env_kwargs(args),
                                       size=args.grid_size, anticipation=args.anticipation, reward=args.reward)

    # --- model ---------------------------------------------------------------------------------------
    try:
        if args.resume:
            model, _ = load_checkpoint(args.resume, env=vec_env, device="cpu")
            model.tensorboard_log = str(out / "tb")
            vec_env.seed(args.seed + model.num_timesteps)  # resumed episodes start elsewhere
            print(f"[train_ans] resumed {args.resume} at step {model.num_timesteps}", flush=True)
        else:
            model = PPO(GlobalGoalPolicy, vec_env, seed=args.seed, device="cpu", tensorboard_log=str(out / "tb"),
                        policy_kwargs=global_policy_kwargs(args.features_dim), learning_rate=args.learning_rate,
                        n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=args.n_epochs, gamma=args.gamma,
                        gae_lambda=args.gae_lambda, ent_coef=args.ent_coef, vf_coef=0.5, max_grad_norm=0.5)
    except CheckpointError as err:
        vec_env.close()
        print(f"error: {err}", file=sys.stderr)
        return 2
    model.gleam_global_map = map_record(args)  # saved in the zip with the other attributes
    print(f"[train_ans] policy: {sum(p.numel() for p in model.policy.parameters()) / 1e6:.3f} M parameters, "
          f"map {model.gleam_global_map}", flush=True)

    # --- callbacks, training -------------------------------------------------------------------------
    interrupt = cb.GracefulInterrupt()
    checkpoints = cb.CheckpointCallback(out / "checkpoints", args.checkpoint_freq, dataclasses.asdict(args))
    callbacks = [interrupt, cb.EpisodeMetricsCallback(out / "episodes.csv"), checkpoints]
    if args.progress_bar:
        callbacks.append(cb.TqdmProgressCallback(args.total_timesteps))
    start, steps_before = time.time(), model.num_timesteps
    remaining = args.total_timesteps - model.num_timesteps
    if remaining > 0:
        try:
            model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=not args.resume,
                        tb_log_name="PPO", progress_bar=False)
        except (EOFError, ConnectionError) as err:  # an env process died: the model is intact, save it
            print(f"[train_ans] an environment process stopped ({type(err).__name__}); saving", file=sys.stderr)
            interrupt.requested = True
    elapsed = time.time() - start
    steps = model.num_timesteps - steps_before
    status = "interrupted" if interrupt.requested else "finished"
    print(f"[train_ans] {status}: {model.num_timesteps} steps ({steps / max(elapsed, 1e-9):.2f} env-steps/s)", flush=True)

    # --- save ----------------------------------------------------------------------------------------
    checkpoints.save()
    extra = dict(status=status, wall_s=round(elapsed, 1), global_map=model.gleam_global_map)
    print(f"[train_ans] saved {save_checkpoint(model, out, dataclasses.asdict(args), name='final', extra=extra)}",
          flush=True)
    try:
        vec_env.close()
    except (EOFError, ConnectionError, BrokenPipeError):
        pass
    return 0


if __name__ == "__main__":  # the guard is required: CPU envs are started with forkserver
    from gleam_ms.cli_errors import run_cli

    sys.exit(run_cli(main))
