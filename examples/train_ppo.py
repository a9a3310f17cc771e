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

Every hyperparameter is a flag (``--help``). The defaults follow the paper's hyper-parameter table (GAE 0.99,
stagnation termination in training) except the CPU recipe's ``--num-envs`` and ``--total-timesteps``;
``--protocol reference`` switches to the authors' code (500-keyframe episodes, GAE 0.95, 5 epochs, ...) and
``--protocol`` also sets the task's values (gleam_ms.protocol). Outputs under ``--out``: ``tb/`` (TensorBoard),
``episodes.csv`` (one row per finished episode), ``checkpoints/`` (periodic, atomic, resumable),
``final.zip`` + ``final.json`` (also written on Ctrl-C).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

REPO = Path(__file__).resolve().parents[1]
CURRICULUM_FILE = REPO / "configs" / "curriculum.json"


@dataclass
class Args:
    # --- run -----------------------------------------------------------------------------------
    out: str = field(default="runs/ppo", metadata={"help": "output directory (TensorBoard, CSV, checkpoints)"})
    seed: int = field(default=1, metadata={"help": "seed of the policy init, the trainer RNG and the env resets"})
    total_timesteps: int = field(default=2_000_000, metadata={"help": "environment steps to train for (in total, "
                                                                       "counting the steps of a resumed run); the "
                                                                       "paper's 2500 iterations x 32 envs x 512 "
                                                                       "steps are 40.96 M: the CPU recipe keeps 2 M "
                                                                       "on purpose"})
    num_envs: int = field(default=2, metadata={"help": "parallel envs (CPU: one process each; GPU: sub-scenes); the "
                                                       "paper trains 32 (GPU), the CPU recipe keeps 2 on purpose "
                                                       "(two cores)"})
    device: str = field(default="cpu", metadata={"help": "simulation: 'cpu' (physx_cpu + lavapipe), 'gpu' (CUDA) or "
                                                         "'auto' (gpu when CUDA is available); saved as 'cpu' or "
                                                         "'cuda', the older spelling it still accepts"})
    policy_device: str = field(default="auto", metadata={"help": "torch device of the policy ('auto', 'cpu', 'cuda')"})
    torch_threads: int = field(default=1, metadata={"help": "torch threads of the trainer process (1: fastest "
                                                            "measured on 2 shared cores, benchmarks/bench_train.py; "
                                                            "2 spin-wait against the env workers)"})
    quick: bool = field(default=False, metadata={"help": "smoke-test settings that finish in <= 10 min on 2 CPU "
                                                         "cores (2 envs, 64x64 cameras, 16-step episodes, n_steps 64, 512 steps); "
                                                         "flags given explicitly still win"})
    resume: Optional[str] = field(default=None, metadata={"help": "continue from a checkpoint (zip, json or "
                                                                  "checkpoint dir): weights, Adam state, step "
                                                                  "counter and trainer RNGs; the run's saved "
                                                                  "arguments are the defaults"})
    force: bool = field(default=False, metadata={"help": "start a new run in an --out that already holds one (or "
                                                         "another tool's files): they are renamed *.bak, never deleted"})
    init_from: Optional[str] = field(default=None, metadata={"help": "start from these weights and Adam state with a "
                                                                     "fresh step counter (curriculum stage 2)"})
    checkpoint_freq: int = field(default=20_000, metadata={"help": "save a checkpoint every this many env steps"})
    progress_bar: bool = field(default=True, metadata={"help": "show a tqdm progress bar"})
    verbose: int = field(default=0, metadata={"help": "1: print SB3's table of training statistics every rollout"})
    # --- scenes and task ----------------------------------------------------------------------
    protocol: str = field(default="gleam-ms", metadata={"help": "'gleam-ms', 'paper' or 'reference': the task's "
                                                                "protocol preset (gleam_ms.protocol) and the "
                                                                "defaults marked 'protocol' below"})
    scenes: str = field(default="procthor:train", metadata={"help": "scene spec(s), comma separated (grammar of "
                                                                    "gleam_ms.scene_builders.catalog.resolve_scenes)"})
    curriculum: Optional[str] = field(default=None, metadata={"help": "'stage1' or 'stage2': use that stage's scene "
                                                                      "split from configs/curriculum.json "
                                                                      "(overrides --scenes)"})
    max_episode_steps: int = field(default=50, metadata={"help": "keyframes per training episode, counted as the "
                                                                 "protocol counts them (protocol: 50; reference "
                                                                 "code: 500)"})
    camera_size: int = field(default=256, metadata={"help": "width = height of each depth camera (paper: 256)"})
    action_space: str = field(default="long", metadata={"help": "'long': goal_se2 with translation_range_m 6.4 "
                                                                "(the paper's long-term goals); 'short': the same "
                                                                "action scaled to --short-range-m (short-term goal "
                                                                "ablation); 'cell': goal_cell (any cell of the "
                                                                "12.8 m ego map) with a spatial action head, one "
                                                                "logit per cell (locotransformer only)"})
    short_range_m: float = field(default=0.5, metadata={"help": "translation range of --action-space short (m)"})
    random_starts: bool = field(default=True, metadata={"help": "random initial poses (paper); --no-random-starts: "
                                                                "a fixed start per scene (ablation)"})
    scene_update_prob: float = field(default=1.0, metadata={"help": "paper's p: probability that a reset loads "
                                                                    "another scene (CPU envs; ablation: 0.05)"})
    rotate_scenes_every: Optional[int] = field(default=None, metadata={
        "help": "GPU: rebuild all sub-scenes with newly drawn scenes every N rollouts (the GPU stand-in for p, "
                "which only works on CPU envs); 0 = never; default: 10 on cuda when the pool has more scenes "
                "than --num-envs, else 0"})
    env_kwargs: Optional[str] = field(default=None, metadata={"help": "extra gym.make keywords as JSON (any "
                                                                      "ExploreConfig field), e.g. "
                                                                      "'{\"pose_history_length\": 10}'"})
    terminate_on_collision: bool = field(default=True, metadata={"help": "end episodes on collision (paper)"})
    stagnation_keyframes: Optional[int] = field(default=10, metadata={"help": "end training episodes when coverage "
                                                                             "gains < 1 point over this many "
                                                                             "keyframes; 0 = off (protocol: the "
                                                                             "paper's 10; reference code: 9)"})
    # --- policy -------------------------------------------------------------------------------
    encoder: str = field(default="locotransformer", metadata={"help": "'locotransformer', 'unet' or 'cnn'"})
    map_input: str = field(default="semantic", metadata={"help": "'semantic' (4 states), 'probabilistic' "
                                                                 "(occupancy prob. scalar) or 'binary' (occupied)"})
    pooling: str = field(default="mean", metadata={"help": "LocoTransformer pooling over all tokens: 'mean' or "
                                                           "'attention'"})
    features_dim: int = field(default=256, metadata={"help": "encoder output size"})
    log_std_init: float = field(default=0.0, metadata={"help": "initial log std of the Gaussian action head (SB3: 0, "
                                                              "i.e. std 1 on the [-1, 1] action box; -0.7 starts "
                                                              "near the Random baseline's std 0.5)"})
    # --- PPO (paper / reference values) -----------------------------------------------------
    learning_rate: float = field(default=1e-4, metadata={"help": "Adam learning rate (constant)"})
    n_steps: int = field(default=512, metadata={"help": "steps per env per rollout"})
    batch_size: int = field(default=128, metadata={"help": "minibatch size"})
    n_epochs: int = field(default=4, metadata={"help": "epochs per rollout (protocol: paper table 4; reference "
                                                       "code 5)"})
    gamma: float = field(default=0.99, metadata={"help": "discount"})
    gae_lambda: float = field(default=0.99, metadata={"help": "GAE lambda (protocol: the paper's table 'GAE tau "
                                                              "0.99'; reference code 0.95)"})
    clip_range: float = field(default=0.2, metadata={"help": "PPO clip range"})
    clip_range_vf: Optional[float] = field(default=None, metadata={"help": "value clip (protocol: off; reference "
                                                                          "code 0.2, which slows the critic with "
                                                                          "returns of ~10-20)"})
    vf_coef: float = field(default=0.8, metadata={"help": "value loss coefficient"})
    ent_coef: float = field(default=0.01, metadata={"help": "entropy coefficient"})
    max_grad_norm: float = field(default=1.0, metadata={"help": "gradient clipping"})
    target_kl: Optional[float] = field(default=None, metadata={"help": "stop an update's epochs above this KL "
                                                                      "(protocol: off; reference code 0.05)"})


QUICK = dict(num_envs=2, camera_size=64, n_steps=64, batch_size=64, n_epochs=2, total_timesteps=512,
             checkpoint_freq=256, max_episode_steps=16)


def _preset_help() -> dict:
    """Per field the protocol presets set: the value each preset gives it (shown in --help, where the default
    printed is the gleam-ms one)."""
    from gleam_ms.protocol import PROTOCOLS, protocol_training_values

    values = {name: protocol_training_values(name) for name in PROTOCOLS}
    return {field_name: "set by --protocol: " + ", ".join(f"{name} {values[name][field_name]}" for name in PROTOCOLS)
            for field_name in values[PROTOCOLS[0]]}


def _help_defaults(argv: Optional[list[str]]) -> dict:
    """The defaults ``--help`` shows: the chosen preset's (``--protocol`` on the same command line) and ``--quick``'s
    over the dataclass's, as :func:`parse_args` layers them."""
    from gleam_ms.protocol import PROTOCOLS, protocol_training_values

    early = argparse.ArgumentParser(add_help=False)
    early.add_argument("--protocol", default=Args.protocol)
    early.add_argument("--quick", action="store_true")
    known, _ = early.parse_known_args(argv)
    preset = protocol_training_values(known.protocol) if known.protocol in PROTOCOLS else {}
    return {**preset, **(QUICK if known.quick else {})}


def parse_args(argv: Optional[list[str]] = None) -> Args:
    """argparse built from the dataclass (gleam_ms.cli_common); --flag / --no-flag for booleans; unknown flags
    are errors."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.HelpFormatter,
                                     epilog="--protocol sets the defaults marked 'set by --protocol' (each preset's "
                                            "value listed; the defaults shown are the preset's given with --help, "
                                            "e.g. --protocol reference --help); flags given explicitly win. "
                                            "--max-episode-steps is an old name of --budget.")
    from gleam_ms.cli_common import add_dataclass_arguments, add_overrides, device_value, overrides
    from gleam_ms.cli_errors import add_debug_flag

    add_dataclass_arguments(parser, Args, globals(), extra_help=_preset_help(), types=dict(device=device_value),
                            defaults=_help_defaults(argv))
    add_overrides(parser, help="ExploreConfig override (JSON value), repeatable, e.g. --set pose_history_length=10; "
                               "merged into --env-kwargs (and wins over it)")
    add_debug_flag(parser)  # read by run_cli, not a training argument
    given = {k: v for k, v in vars(parser.parse_args(argv)).items() if v is not None and k != "debug"}
    if "device" in given:  # the shared vocabulary (auto, cpu, gpu) -> the simulation backend saved in args.json
        from gleam_ms.cli_common import resolve_device

        given["device"] = "cuda" if resolve_device(given["device"]) == "gpu" else "cpu"
    items = given.pop("set")
    if items:  # --set FIELD=VALUE joins the env keywords, saved in args.json as --env-kwargs
        try:
            extra = {**json.loads(given.get("env_kwargs") or "{}"), **overrides(items)}
        except (ValueError, TypeError) as err:
            parser.error(f"--set / --env-kwargs: {err}")
        given["env_kwargs"] = json.dumps(extra)
    # On --resume, the checkpoint's own arguments are the defaults (flags given now still win).
    saved = _checkpoint_args(given["resume"], parser) if given.get("resume") else {}
    protocol = given.get("protocol", saved.get("protocol", Args.protocol))
    from gleam_ms.protocol import PROTOCOLS, protocol_training_values

    if protocol not in PROTOCOLS:
        parser.error(f"--protocol must be one of {list(PROTOCOLS)}, got {protocol!r}")
    # Precedence: the protocol's defaults < --quick < a resumed run's own arguments < flags given now.
    values = {**protocol_training_values(protocol), **(QUICK if given.get("quick") else {}), **saved, **given}
    args = Args(**values)
    validate(args, parser)
    return args


def _checkpoint_args(path: str, parser: argparse.ArgumentParser) -> dict:
    from gleam_ms.rl.checkpoints import CheckpointError, resolve_checkpoint
    try:
        _, meta = resolve_checkpoint(path)
    except CheckpointError as err:
        parser.error(f"--resume: {err}")
    names = {f.name for f in dataclasses.fields(Args)} - {"resume", "init_from", "quick"}
    return {k: v for k, v in meta.get("args", {}).items() if k in names}


def validate(args: Args, parser: argparse.ArgumentParser) -> None:
    choices = dict(device=("cpu", "cuda"), action_space=("long", "short", "cell"), encoder=("locotransformer", "unet", "cnn"),
                   map_input=("semantic", "probabilistic", "binary"), pooling=("mean", "attention"))
    for name, allowed in choices.items():
        if getattr(args, name) not in allowed:
            parser.error(f"--{name.replace('_', '-')} must be one of {allowed}, got {getattr(args, name)!r}")
    if args.curriculum not in (None, "stage1", "stage2"):
        parser.error(f"--curriculum must be 'stage1' or 'stage2', got {args.curriculum!r}")
    if args.action_space == "cell" and args.encoder != "locotransformer":
        parser.error("--action-space cell builds its spatial head on the LocoTransformer; use --encoder locotransformer")
    if args.resume and args.init_from:
        parser.error("--resume and --init-from exclude each other (resume continues a run; init-from starts one)")
    for name in ("resume", "init_from"):
        path = getattr(args, name)
        if path and not Path(path).exists():
            parser.error(f"--{name.replace('_', '-')} {path!r} does not exist")
    if args.num_envs * args.n_steps % args.batch_size:
        parser.error(f"num_envs * n_steps ({args.num_envs * args.n_steps}) must be a multiple of --batch-size "
                     f"({args.batch_size})")
    if not 0.0 <= args.scene_update_prob <= 1.0:
        parser.error("--scene-update-prob must be in [0, 1]")
    if args.rotate_scenes_every is not None and args.rotate_scenes_every < 0:
        parser.error("--rotate-scenes-every must be >= 0")
    if args.env_kwargs:
        try:
            extra = json.loads(args.env_kwargs)
        except json.JSONDecodeError as err:
            parser.error(f"--env-kwargs must be a JSON object: {err}")
        if not isinstance(extra, dict):
            parser.error("--env-kwargs must be a JSON object")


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
    kwargs.update(json.loads(args.env_kwargs) if args.env_kwargs else {})
    # max_episode_steps counts steps: one fewer than keyframes where the protocol counts the start keyframe.
    counts_start = ExploreConfig.from_kwargs(None, dict(kwargs)).count_start_keyframe
    kwargs["max_episode_steps"] = episode_steps(args.max_episode_steps, counts_start)
    return kwargs


def main(argv: Optional[list[str]] = None) -> int:
    """Parse, check the scenes, build the envs and the model, train, save (a signal saves too)."""
    args = parse_args(argv)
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
