"""Train a GLEAM exploration policy on ``GLEAM-Explore-v0`` with PPO (stable-baselines3).

Readable top to bottom: arguments, environments, model, callbacks, training, saving.

    # smoke run, <= 10 minutes on a 2-core CPU
    python examples/train_ppo.py --quick --out runs/quick
    # the paper's recipe (GPU simulation, 32 envs), stage 1 then stage 2
    python examples/train_ppo.py --device gpu --num-envs 32 --curriculum stage1 --out runs/stage1
    python examples/train_ppo.py --device gpu --num-envs 32 --curriculum stage2 \
        --init-from runs/stage1/final.zip --out runs/stage2
    # continue an interrupted run exactly where its last checkpoint stopped
    python examples/train_ppo.py --resume runs/stage1/checkpoints --out runs/stage1

Every hyperparameter is a flag (``--help``): the command line is derived from :class:`Args` with tyro, a field's
docstring its help. The defaults follow the paper's hyper-parameter table (GAE 0.99, stagnation termination in
training) except the CPU recipe's ``--num-envs`` and ``--total-timesteps``; ``--protocol reference`` switches to the
authors' code (500-keyframe episodes, GAE 0.95, 5 epochs, ...) and ``--protocol`` also sets the task's values
(gleam_ms.protocol). Outputs under ``--out``: ``tb/`` (TensorBoard), ``episodes.csv`` (one row per finished
episode), ``checkpoints/`` (periodic, atomic, resumable), ``final.zip`` + ``final.json`` (also written on Ctrl-C).
"""

import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, Optional

import tyro
from tyro.conf import OmitArgPrefixes

from gleam_ms.cli_common import (DebugFlag, Device, Overrides, check_json_object, configure_logging, device_value,
                                 overrides, resolve_device, shared_flag)
from gleam_ms.protocol import PROTOCOLS, ProtocolName, protocol_training_values

REPO = Path(__file__).resolve().parents[1]
CURRICULUM_FILE = REPO / "configs" / "curriculum.json"


def set_by_protocol(field_name: str) -> Any:
    """The tyro marker of an :class:`Args` field the protocol presets set: ``--help`` lists each preset's value
    after the default (the chosen preset's: :func:`layered_defaults`)."""
    def hint(default: str) -> str:
        values = ", ".join(f"{name} {protocol_training_values(name)[field_name]}" for name in PROTOCOLS)
        return f"(default: {default}; set by --protocol: {values})"
    return tyro.conf.arg(help_behavior_hint=hint)


@dataclass
class Args:
    """Every argument of a training run (saved as args.json and in each checkpoint; a field's docstring is its
    ``--help``, and tyro keeps the docstring's line breaks, so they fall between clauses)."""

    # --- run -----------------------------------------------------------------------------------
    out: str = "runs/ppo"
    """Output directory (TensorBoard, CSV, checkpoints)."""
    seed: int = 1
    """Seed of the policy init, the trainer RNG and the env resets."""
    total_timesteps: int = 2_000_000
    """Environment steps to train for (in total, counting the steps of a resumed run);
    the paper's 2500 iterations x 32 envs x 512 steps are 40.96 M: the CPU recipe keeps 2 M on purpose."""
    num_envs: int = 2
    """Parallel envs (CPU: one process each; GPU: sub-scenes);
    the paper trains 32 (GPU), the CPU recipe keeps 2 on purpose (two cores)."""
    device: Device = "cpu"
    """Simulation: cpu (physx_cpu + lavapipe), gpu (CUDA) or auto (gpu when CUDA is available);
    saved as cpu or cuda, the older spelling it still accepts."""
    policy_device: str = "auto"
    """Torch device of the policy (auto, cpu, cuda)."""
    torch_threads: Annotated[int, shared_flag("torch_threads", metavar="N")] = 1
    """Torch threads of the trainer process (1: fastest measured on 2 shared cores, benchmarks/bench_train.py;
    2 spin-wait against the env workers)."""
    quick: bool = False
    """Smoke-test settings that finish in <= 10 min on 2 CPU cores
    (2 envs, 64x64 cameras, 16-step episodes, n_steps 64, 512 steps); flags given explicitly still win."""
    resume: Optional[str] = None
    """Continue from a checkpoint (zip, json or checkpoint dir): weights, Adam state, step counter and trainer RNGs;
    the run's saved arguments are the defaults."""
    force: bool = False
    """Start a new run in an --out that already holds one (or another tool's files):
    they are renamed *.bak, never deleted."""
    init_from: Optional[str] = None
    """Start from these weights and Adam state with a fresh step counter (curriculum stage 2)."""
    checkpoint_freq: int = 20_000
    """Save a checkpoint every this many env steps."""
    progress_bar: bool = True
    """Show a tqdm progress bar."""
    verbose: int = 0
    """1: print SB3's table of training statistics every rollout."""
    # --- scenes and task ----------------------------------------------------------------------
    protocol: ProtocolName = "gleam-ms"
    """The task's protocol preset (gleam_ms.protocol) and the defaults marked 'set by --protocol'."""
    scenes: str = "procthor:train"
    """Scene spec(s), comma separated (grammar of gleam_ms.scene_builders.catalog.resolve_scenes)."""
    curriculum: Optional[Literal["stage1", "stage2"]] = None
    """Use that stage's scene split from configs/curriculum.json (overrides --scenes)."""
    max_episode_steps: Annotated[int, shared_flag("max_episode_steps", metavar="N"),
                                 set_by_protocol("max_episode_steps")] = 50
    """Keyframes per training episode, counted as the protocol counts them."""
    camera_size: int = 256
    """Width = height of each depth camera (paper: 256)."""
    action_space: Literal["long", "short", "cell"] = "long"
    """long: goal_se2 with translation_range_m 6.4 (the paper's long-term goals);
    short: the same action scaled to --short-range-m (short-term goal ablation);
    cell: goal_cell (any cell of the 12.8 m ego map) with a spatial action head, one logit per cell
    (locotransformer only)."""
    short_range_m: float = 0.5
    """Translation range of --action-space short (m)."""
    goal_mask: bool = False
    """--action-space cell: the head masks its logits with the task's goal mask (the safe goals the planner
    reaches, observed as goal_mask), in rollouts and updates alike; evaluation then acts with the same mask."""
    coarse_map: bool = False
    """The LocoTransformer also reads the whole map at 1.6 m cells around the agent (the task's observe_coarse_map:
    64 more tokens), to see the frontiers beyond its 12.8 m egocentric crop."""
    random_starts: bool = True
    """Random initial poses (paper); --no-random-starts: a fixed start per scene (ablation)."""
    scene_update_prob: float = 1.0
    """Paper's p: probability that a reset loads another scene (CPU envs; ablation: 0.05)."""
    rotate_scenes_every: Optional[int] = None
    """GPU: rebuild all sub-scenes with newly drawn scenes every N rollouts
    (the GPU stand-in for p, which only works on CPU envs); 0 = never;
    default: 10 on cuda when the pool has more scenes than --num-envs, else 0."""
    env_kwargs: Optional[str] = None
    """Extra gym.make keywords as JSON (any ExploreConfig field), e.g. '{"pose_history_length": 10}'."""
    terminate_on_collision: bool = True
    """End episodes on collision (paper)."""
    stagnation_keyframes: Annotated[Optional[int], set_by_protocol("stagnation_keyframes")] = 10
    """End training episodes when coverage gains < 1 point over this many keyframes; 0 = off."""
    # --- policy -------------------------------------------------------------------------------
    encoder: Literal["locotransformer", "unet", "cnn"] = "locotransformer"
    """The observation encoder."""
    map_input: Literal["semantic", "probabilistic", "binary"] = "semantic"
    """semantic (4 states), probabilistic (occupancy prob. scalar) or binary (occupied)."""
    pooling: Literal["mean", "attention"] = "mean"
    """LocoTransformer pooling over all tokens."""
    features_dim: int = 256
    """Encoder output size."""
    log_std_init: float = 0.0
    """Initial log std of the Gaussian action head
    (SB3: 0, i.e. std 1 on the [-1, 1] action box; -0.7 starts near the Random baseline's std 0.5)."""
    # --- learning from the privileged oracle (before PPO; --action-space cell) ------------------
    imitation_rounds: int = 0
    """Rounds of learning from the oracle explorer before PPO: round 0 clones the oracle's own episodes, every
    later round is a DAgger round (the student flies with probability 1 - beta, beta halving each round down to
    --imitation-beta-floor) whose oracle-labelled states join the earlier ones (imitation/demos.npz); 0 = PPO
    only."""
    imitation_episodes: int = 8
    """Episodes collected per imitation round (one CPU env in this process)."""
    imitation_epochs: int = 20
    """Behaviour-cloning epochs over all demonstrations after each round."""
    imitation_learning_rate: float = 1e-3
    """Adam's learning rate while cloning (PPO's own is restored for PPO): a round's few hundred states need larger
    steps than PPO's clipped updates take."""
    imitation_beta_floor: float = 0.0
    """The lowest DAgger beta (the chance that a step flies the oracle's goal): max(0.5 ** round, floor). A floor
    keeps oracle flights in the later rounds, whose labels alone show paths that keep clear."""
    # --- PPO (paper / reference values) -----------------------------------------------------
    learning_rate: Annotated[float, shared_flag("learning_rate")] = 1e-4
    """Adam learning rate (constant)."""
    n_steps: int = 512
    """Steps per env per rollout."""
    batch_size: int = 128
    """Minibatch size."""
    n_epochs: Annotated[int, set_by_protocol("n_epochs")] = 4
    """Epochs per rollout."""
    gamma: float = 0.99
    """Discount."""
    gae_lambda: Annotated[float, set_by_protocol("gae_lambda")] = 0.99
    """GAE lambda (the paper's table: 'GAE tau 0.99')."""
    clip_range: float = 0.2
    """PPO clip range."""
    clip_range_vf: Annotated[Optional[float], set_by_protocol("clip_range_vf")] = None
    """Value clip (the reference code's 0.2 slows the critic with returns of ~10-20)."""
    vf_coef: float = 0.8
    """Value loss coefficient."""
    ent_coef: float = 0.01
    """Entropy coefficient."""
    max_grad_norm: float = 1.0
    """Gradient clipping."""
    target_kl: Annotated[Optional[float], set_by_protocol("target_kl")] = None
    """Stop an update's epochs above this KL."""


@dataclass
class TrainCommand:
    """The command line: :class:`Args` under their own flags, and the options that are no training argument."""

    args: OmitArgPrefixes[Args] = field(default_factory=Args)
    """The training arguments (saved as args.json)."""
    set: Overrides = ()
    """ExploreConfig override (JSON value), e.g. --set pose_history_length=10;
    merged into --env-kwargs (and wins over it)."""
    debug: DebugFlag = False


QUICK = dict(num_envs=2, camera_size=64, n_steps=64, batch_size=64, n_epochs=2, total_timesteps=512,
             checkpoint_freq=256, max_episode_steps=16)
DESCRIPTION = (__doc__.split("\n\n")[0] + "\n--protocol sets the defaults marked 'set by --protocol' (each preset's "
               "value listed; the defaults shown are the chosen preset's, e.g. --protocol reference --help); --quick "
               "and --resume (the run's own arguments) set defaults too; flags given explicitly win.")
"""The ``--help`` text above the flags."""


def _parse(argv: list[str], defaults: Args) -> TrainCommand:
    """tyro's parse of ``argv`` over ``defaults``; bad flags print tyro's error and exit 2 (``DisallowNone``: an
    optional flag takes a value or is left out, as before: no ``--resume None``)."""
    return tyro.cli(TrainCommand, args=argv, default=TrainCommand(args=defaults), description=DESCRIPTION,
                    config=(tyro.conf.DisallowNone,))


def layered_defaults(argv: list[str]) -> Args:
    """The defaults the flags given override: the protocol's < --quick's < a resumed run's own arguments.

    tyro cannot tell a flag given from its default, so each layer is read by parsing ``argv`` (less ``--help``) over
    the layers below it: --quick and --resume over the dataclass's defaults, then --protocol over the resumed run's
    arguments (a run resumed without --protocol keeps its own)."""
    peek = [arg for arg in argv if arg not in ("-h", "--help")]
    first = _parse(peek, Args()).args
    saved = _checkpoint_args(first.resume) if first.resume else {}
    protocol = _parse(peek, Args(**saved)).args.protocol if saved else first.protocol
    return Args(**{**protocol_training_values(protocol), **(QUICK if first.quick else {}), **saved})


def parse_args(argv: Optional[list[str]] = None) -> Args:
    """The run's :class:`Args`: the flags given over :func:`layered_defaults`, ``--device`` as the simulation
    backend saved in args.json (cpu or cuda), ``--set`` joined to the env keywords; checked (:func:`validate`)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = _parse(argv, layered_defaults(argv))
    args = dataclasses.replace(command.args,
                               device="cuda" if resolve_device(device_value(command.args.device)) == "gpu" else "cpu")
    if command.set:  # --set FIELD=VALUE joins the env keywords, saved in args.json as --env-kwargs
        try:
            extra = {**json.loads(args.env_kwargs or "{}"), **overrides(command.set)}
        except (ValueError, TypeError) as err:
            raise ValueError(f"--set / --env-kwargs: {err}") from None
        args = dataclasses.replace(args, env_kwargs=json.dumps(extra))
    validate(args)
    return args


def _checkpoint_args(path: str) -> dict:
    """The arguments a checkpoint's run was started with (less --resume, --init-from and --quick)."""
    from gleam_ms.rl.checkpoints import CheckpointError, resolve_checkpoint
    try:
        _, meta = resolve_checkpoint(path)
    except CheckpointError as err:
        raise ValueError(f"--resume: {err}") from None
    names = {f.name for f in dataclasses.fields(Args)} - {"resume", "init_from", "quick"}
    return {k: v for k, v in meta.get("args", {}).items() if k in names}


def validate(args: Args) -> None:
    """ValueError (one line: ``run_cli`` prints it) for arguments that cannot work together; tyro has checked each
    flag's type and choices."""
    if args.imitation_rounds and args.action_space != "cell":
        raise ValueError("--imitation-rounds teaches the cell head the oracle's goals: use --action-space cell")
    if args.goal_mask and args.action_space != "cell":
        raise ValueError("--goal-mask masks the cell head's logits: use it with --action-space cell")
    if not 0.0 <= args.imitation_beta_floor <= 1.0:
        raise ValueError(f"--imitation-beta-floor is a probability, got {args.imitation_beta_floor}; give a value "
                         "in [0, 1]")
    if args.coarse_map and args.encoder != "locotransformer":
        raise ValueError("--coarse-map adds tokens to the LocoTransformer; use --encoder locotransformer")
    if args.action_space == "cell" and args.encoder != "locotransformer":
        raise ValueError("--action-space cell builds its spatial head on the LocoTransformer; use --encoder "
                         "locotransformer")
    if args.resume and args.init_from:
        raise ValueError("--resume and --init-from exclude each other (resume continues a run; init-from starts one)")
    for name in ("resume", "init_from"):
        path = getattr(args, name)
        if path and not Path(path).exists():
            raise ValueError(f"--{name.replace('_', '-')} {path!r} does not exist")
    if args.num_envs * args.n_steps % args.batch_size:
        raise ValueError(f"num_envs * n_steps ({args.num_envs * args.n_steps}) must be a multiple of --batch-size "
                         f"({args.batch_size})")
    if not 0.0 <= args.scene_update_prob <= 1.0:
        raise ValueError("--scene-update-prob must be in [0, 1]")
    if args.rotate_scenes_every is not None and args.rotate_scenes_every < 0:
        raise ValueError("--rotate-scenes-every must be >= 0")
    if args.env_kwargs:
        check_json_object(args.env_kwargs, "--env-kwargs")


def scene_specs(args: Args) -> list[str]:
    if args.curriculum:
        stages = json.loads(CURRICULUM_FILE.read_text())
        return list(stages[args.curriculum]["scenes"])
    return [s.strip() for s in args.scenes.split(",") if s.strip()]


def env_kwargs(args: Args) -> dict:
    """gym.make keywords (ExploreConfig fields + ManiSkill options) for these arguments."""
    from gleam_ms.core.config import ExploreConfig
    from gleam_ms.protocol import episode_steps

    kwargs = dict(protocol=args.protocol, camera_width=args.camera_size,
                  camera_height=args.camera_size, scene_update_prob=args.scene_update_prob,
                  terminate_on_collision=args.terminate_on_collision,
                  stagnation_keyframes=args.stagnation_keyframes or None,
                  control_mode="goal_cell" if args.action_space == "cell" else "goal_se2")
    if args.action_space == "short":
        kwargs["translation_range_m"] = args.short_range_m
    if args.goal_mask:
        kwargs["observe_goal_mask"] = True
    if args.coarse_map:
        kwargs["observe_coarse_map"] = True
    kwargs.update(json.loads(args.env_kwargs) if args.env_kwargs else {})
    # max_episode_steps counts steps: one fewer than keyframes where the protocol counts the start keyframe.
    counts_start = ExploreConfig.from_kwargs(None, dict(kwargs)).count_start_keyframe
    kwargs["max_episode_steps"] = episode_steps(args.max_episode_steps, counts_start)
    return kwargs


def main(argv: Optional[list[str]] = None) -> int:
    """Parse, check the scenes, build the envs and the model, train, save (a signal saves too)."""
    args = parse_args(argv)
    configure_logging()  # the library's progress (imitation rounds, warnings) on stderr
    import torch
    from stable_baselines3.common.utils import set_random_seed

    from gleam_ms.rl.checkpoints import CheckpointError
    from gleam_ms.rl.vec_env import make_vec_env

    from gleam_ms.core.output_folder import claim_folder

    torch.set_num_threads(args.torch_threads)
    out = Path(args.out)
    # The folder is this trainer's: a new run never overwrites an earlier one (--resume continues it, --force sets
    # its files aside); a folder of another tool is refused.
    for moved in claim_folder(out, "examples/train_ppo.py", "training", force=args.force,
                              adopt=lambda folder: (folder / "args.json").is_file(), exclusive=not args.resume):
        print(f"[train] set aside {moved}", flush=True)
    scenes = scene_specs(args)
    try:  # fail here, not inside a worker process, on a bad scene spec
        from gleam_ms.scene_builders.catalog import resolve_scenes
        n_scenes = len(resolve_scenes(scenes))
    except (ValueError, KeyError) as err:
        print(f"error: bad --scenes/--curriculum {scenes}: {err}", file=sys.stderr)
        return 2
    print(f"[train] {n_scenes} scenes from {scenes}; {args.num_envs} envs on {args.device}; out={out}", flush=True)
    (out / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=2))

    set_random_seed(args.seed)
    vec_env = make_vec_env(args.num_envs, scenes, device=args.device, seed=args.seed, env_kwargs=env_kwargs(args),
                           random_starts=args.random_starts)
    try:
        model = build_model(args, vec_env, out)
    except CheckpointError as err:
        vec_env.close()
        print(f"error: {err}", file=sys.stderr)
        return 2
    n_params = sum(p.numel() for p in model.policy.parameters())
    print(f"[train] policy: {args.encoder}/{args.map_input}{' + spatial cell head' if args.action_space == 'cell' else ''}, {n_params / 1e6:.3f} M parameters", flush=True)
    if args.imitation_rounds:
        from gleam_ms.rl.imitation_stage import imitate

        imitate(model, dataclasses.asdict(args), scenes, env_kwargs(args), out / "imitation")
    interrupt, checkpoints, callbacks = build_callbacks(args, out, n_scenes)
    status, elapsed, steps = learn(model, args, interrupt, callbacks)
    extra = dict(status=status, wall_s=round(elapsed, 1), env_steps_per_s=round(steps / max(elapsed, 1e-9), 2))
    save_final(model, args, out, checkpoints, extra)
    try:
        vec_env.close()
    except (EOFError, ConnectionError, BrokenPipeError):
        pass
    return 0


def build_model(args: Args, vec_env, out: Path):
    """PPO resumed from ``--resume``, or new (from ``--init-from``'s weights and Adam state when given)."""
    from stable_baselines3 import PPO

    from gleam_ms.rl.checkpoints import load_checkpoint

    if args.resume:
        model, _ = load_checkpoint(args.resume, env=vec_env, device=args.policy_device)
        model.tensorboard_log = str(out / "tb")
        # The envs were seeded with --seed at creation; start the resumed episodes elsewhere.
        vec_env.seed(args.seed + model.num_timesteps)
        print(f"[train] resumed {args.resume} at step {model.num_timesteps}", flush=True)
        return model
    ppo_kwargs = dict(learning_rate=args.learning_rate, n_steps=args.n_steps, batch_size=args.batch_size,
                      n_epochs=args.n_epochs, gamma=args.gamma, gae_lambda=args.gae_lambda,
                      clip_range=args.clip_range, clip_range_vf=args.clip_range_vf, vf_coef=args.vf_coef,
                      ent_coef=args.ent_coef, max_grad_norm=args.max_grad_norm, target_kl=args.target_kl)
    model = PPO(_policy_class(args), vec_env, seed=args.seed, device=args.policy_device, verbose=args.verbose,
                tensorboard_log=str(out / "tb"), policy_kwargs=_policy_kwargs(args), **ppo_kwargs)
    if args.init_from:
        source, _ = load_checkpoint(args.init_from, env=vec_env, device=args.policy_device, restore_rng=False)
        model.set_parameters(source.get_parameters(), exact_match=True)
        del source
        print(f"[train] initialised weights and Adam state from {args.init_from}", flush=True)
    return model


def build_callbacks(args: Args, out: Path, n_scenes: int) -> tuple:
    """(the signal handler, the checkpoint writer, every callback): episodes.csv, checkpoints, the progress bar
    and, on the GPU, scene rotation."""
    from gleam_ms.rl import callbacks as cb

    interrupt = cb.GracefulInterrupt()
    checkpoints = cb.CheckpointCallback(out / "checkpoints", args.checkpoint_freq, dataclasses.asdict(args))
    callbacks = [interrupt, cb.EpisodeMetricsCallback(out / "episodes.csv"), checkpoints]
    if args.progress_bar:
        callbacks.append(cb.TqdmProgressCallback(args.total_timesteps))
    rotate = args.rotate_scenes_every
    if rotate is None:
        rotate = 10 if args.device == "cuda" and n_scenes > args.num_envs else 0
    if rotate and args.device == "cuda":
        callbacks.append(cb.SceneRotationCallback(rotate, seed=args.seed))
        print(f"[train] rebuilding the {args.num_envs} sub-scenes from the pool of {n_scenes} every {rotate} rollouts",
              flush=True)
    return interrupt, checkpoints, callbacks


def learn(model, args: Args, interrupt, callbacks: list) -> tuple[str, float, int]:
    """Train the remaining steps; returns (finished | interrupted, seconds, steps of this run)."""
    from stable_baselines3.common.callbacks import CallbackList

    remaining = args.total_timesteps - model.num_timesteps
    start, steps_before = time.time(), model.num_timesteps
    if remaining > 0:
        try:
            model.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=not args.resume,
                        tb_log_name="PPO", progress_bar=False)
        except (EOFError, ConnectionError) as err:
            # An env process died (e.g. killed by a signal sent to the whole process group); the model
            # itself is intact, so still save it below.
            print(f"[train] an environment process stopped ({type(err).__name__}); saving and exiting",
                  file=sys.stderr, flush=True)
            interrupt.requested = True
    elapsed = time.time() - start
    steps = model.num_timesteps - steps_before
    status = "interrupted" if interrupt.requested else "finished"
    print(f"[train] {status}: {model.num_timesteps} steps ({steps} this run, {steps / max(elapsed, 1e-9):.1f} "
          f"env-steps/s incl. updates)", flush=True)
    return status, elapsed, steps


def save_final(model, args: Args, out: Path, checkpoints, extra: dict) -> None:
    """A last resumable checkpoint and ``final.zip`` (with ``extra`` in its metadata)."""
    from gleam_ms.rl.checkpoints import save_checkpoint

    checkpoints.save()
    final = save_checkpoint(model, out, dataclasses.asdict(args), name="final", extra=extra)
    print(f"[train] saved {final}", flush=True)


def _policy_class(args: Args):
    if args.action_space == "cell":
        from gleam_ms.rl.spatial_policy import SpatialGoalPolicy
        return SpatialGoalPolicy
    return "MultiInputPolicy"


def _policy_kwargs(args: Args) -> dict:
    from gleam_ms.rl.encoders import make_policy_kwargs

    if args.action_space == "cell":  # categorical over cells: no Gaussian, so no log_std_init
        from gleam_ms.rl.spatial_policy import spatial_policy_kwargs
        return spatial_policy_kwargs(args.map_input, args.features_dim, extractor_kwargs=_extractor_kwargs(args))
    kwargs = make_policy_kwargs(args.encoder, args.map_input, args.features_dim, extractor_kwargs=_extractor_kwargs(args))
    return dict(kwargs, log_std_init=args.log_std_init)


def _extractor_kwargs(args: Args) -> dict:
    return dict(pooling=args.pooling) if args.encoder == "locotransformer" else {}


if __name__ == "__main__":  # the guard is required: CPU envs are started with forkserver
    from gleam_ms.cli_errors import run_cli

    sys.exit(run_cli(main))
