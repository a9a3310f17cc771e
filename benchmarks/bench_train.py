"""Training throughput of the shipped PPO recipe on this machine: env-steps/s of rollout collection, PPO update, end to end.

    python benchmarks/bench_train.py [--quick] [--envs 1 2] [--threads 1 2] [--rollout-steps 64] [--scenes SPEC]

The recipe is the shipped checkpoint's (docs/training.md, "Learning evidence"): ``--action-space cell`` (the
spatial head on the LocoTransformer), 4 x 128^2 cameras, batch 128, 4 epochs, n_steps 256 per env, gamma 0.9,
lr 2.5e-4, built by ``examples/train_ppo.py``'s own ``build_model``. For every (envs, trainer torch threads)
pair it builds the vector env as training does (``make_vec_env``: ``SubprocVecEnv`` for 2 envs, in-process for
1), then times

* rollout: ``collect_rollouts`` of ``--rollout-steps`` steps per env (env steps, SB3's observation copies, the
  policy's forward on the batch of envs); the policy's own share is shown beside it;
* update: ``PPO.train`` on that buffer (``--n-epochs`` epochs of minibatches of ``--batch-size``), as samples
  consumed per second of update;
* end to end at the recipe's n_steps: ``S / (S / rollout rate + S / update rate)`` with ``S = n_steps * envs``
  (both parts are linear in the samples: the rollout per step, the update per minibatch).

With ``--bc N`` it also times behaviour cloning (``gleam_ms.rl.imitation.behaviour_clone``, the imitation stage's
update) on N demonstrations of the recipe's observation with the goal mask, as samples per second per trainer
thread count: what one epoch over a round's demonstrations costs.

Env creation and the first reset are not timed. Numbers are wall time (what training waits for); the load
average is printed with the table. ``--quick`` (< 1 min): 2 envs, 1 thread, 16 steps per env, one epoch.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RECIPE = dict(action_space="cell", camera_size=128, n_steps=256, batch_size=128, n_epochs=4, gamma=0.9,
              learning_rate=2.5e-4, gae_lambda=0.95, stagnation_keyframes=0, progress_bar=False)
"""The shipped run's flags (docs/training.md), beside train_ppo's defaults."""


def _train_script():
    spec = importlib.util.spec_from_file_location("train_ppo", REPO / "examples" / "train_ppo.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


class PolicyClock:
    """Wall seconds spent inside the policy's forward during collection (wraps ``policy.forward``)."""

    def __init__(self, policy) -> None:
        self.seconds = 0.0
        self._forward = policy.forward

        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return self._forward(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - start

        policy.forward = timed


def measure(train, scenes: str, envs: int, threads: int, rollout_steps: int, batch_size: int, n_epochs: int,
            seed: int) -> dict:
    """One (envs, threads) row: rollout, update and end-to-end env-steps/s."""
    import torch
    from stable_baselines3.common.utils import set_random_seed

    from gleam_ms.rl.vec_env import make_vec_env

    torch.set_num_threads(threads)
    args = train.Args(**{**RECIPE, "scenes": scenes, "num_envs": envs, "torch_threads": threads, "seed": seed,
                         "n_steps": rollout_steps, "batch_size": batch_size, "n_epochs": n_epochs})
    set_random_seed(seed)
    vec_env = make_vec_env(envs, scenes, device="cpu", seed=seed, env_kwargs=train.env_kwargs(args))
    try:
        with tempfile.TemporaryDirectory() as out:
            model = train.build_model(args, vec_env, Path(out))
            model.tensorboard_log = None
            _, callback = model._setup_learn(rollout_steps * envs, callback=None, progress_bar=False)
            callback.on_training_start(locals(), globals())
            clock = PolicyClock(model.policy)
            start = time.perf_counter()
            model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=rollout_steps)
            rollout_s = time.perf_counter() - start
            start = time.perf_counter()
            model.train()
            update_s = time.perf_counter() - start
    finally:
        vec_env.close()
    samples = rollout_steps * envs
    rollout_rate = samples / rollout_s
    # The update's cost is per minibatch; scale it to the recipe's epochs.
    update_rate = samples / update_s * n_epochs / RECIPE["n_epochs"]
    recipe_samples = RECIPE["n_steps"] * envs
    end_to_end = recipe_samples / (recipe_samples / rollout_rate + recipe_samples / update_rate)
    return dict(envs=envs, threads=threads, rollout=rollout_rate, policy_share=clock.seconds / rollout_s,
                update=update_rate, end_to_end=end_to_end, rollout_s=rollout_s, update_s=update_s)


def measure_bc(train, samples: int, threads: int, batch_size: int, seed: int) -> dict:
    """Behaviour-cloning samples/s of the recipe's cell head on ``samples`` random masked demonstrations."""
    import gymnasium as gym
    import numpy as np
    import torch
    from stable_baselines3 import PPO

    from gleam_ms.core.config import ExploreConfig
    from gleam_ms.policies.flat_observation import flat_observation_space
    from gleam_ms.rl.imitation import Demonstrations, behaviour_clone

    torch.set_num_threads(threads)
    args = train.Args(**{**RECIPE, "goal_mask": True, "seed": seed, "batch_size": batch_size})
    space = flat_observation_space(ExploreConfig().ego_map_size, ExploreConfig().pose_history_length, goal_mask=True)

    class Spaces(gym.Env):
        observation_space = space
        action_space = gym.spaces.Discrete(128 * 128)

    model = PPO(train._policy_class(args), Spaces(), policy_kwargs=train._policy_kwargs(args), seed=seed,
                device="cpu", batch_size=batch_size, n_steps=batch_size)
    rng = np.random.default_rng(seed)
    demos = Demonstrations()
    demos.append({key: rng.integers(0, 2 if key == "goal_mask" else 4, (samples,) + box.shape).astype(box.dtype)
                  if key != "pose_history" else rng.normal(size=(samples,) + box.shape).astype(np.float32)
                  for key, box in space.spaces.items()}, rng.integers(0, space["ego_map"].shape[0] ** 2, samples))
    demos.obs["goal_mask"][np.arange(samples), demos.actions // 128, demos.actions % 128] = 1  # labels allowed
    start = time.perf_counter()
    behaviour_clone(model, demos, epochs=1, batch_size=batch_size, seed=seed)
    return dict(threads=threads, samples=samples, bc=samples / (time.perf_counter() - start))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="< 1 min: 2 envs, 1 thread, 16 steps, 1 epoch")
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="trainer torch threads")
    parser.add_argument("--rollout-steps", type=int, default=64, help="steps per env of the timed rollout")
    parser.add_argument("--batch-size", type=int, default=RECIPE["batch_size"])
    parser.add_argument("--n-epochs", type=int, default=2, help="epochs of the timed update (scaled to 4)")
    parser.add_argument("--scenes", default="procthor-4-room:train:2")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--bc", type=int, default=0, metavar="N", help="also time behaviour cloning on N samples")
    args = parser.parse_args()
    if args.quick:
        args.envs, args.threads, args.rollout_steps, args.n_epochs, args.batch_size = [2], [1], 16, 1, 32
    train = _train_script()
    rows = []
    for envs in args.envs:
        for threads in args.threads:
            steps = max(args.rollout_steps, -(-args.batch_size // envs))  # at least one full minibatch
            rows.append(measure(train, args.scenes, envs, threads, steps, args.batch_size, args.n_epochs,
                                args.seed))
            print(f"[bench_train] envs {envs}, threads {threads}: {rows[-1]['end_to_end']:.2f} env-steps/s end to end",
                  flush=True)
    load = os.getloadavg()
    print(f"\n{platform.machine()}, {os.cpu_count()} cores, {platform.processor() or 'cpu'}; load average "
          f"{load[0]:.1f} {load[1]:.1f} {load[2]:.1f}; OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', '(unset)')}; "
          f"scenes {args.scenes}; recipe {RECIPE}")
    print("\n| envs | trainer threads | rollout env-steps/s | policy share of rollout | update env-steps/s | "
          "end to end env-steps/s (n_steps 256) |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['envs']} | {r['threads']} | {r['rollout']:.1f} | {100 * r['policy_share']:.0f} % | "
              f"{r['update']:.1f} | **{r['end_to_end']:.2f}** |")
    if args.bc:
        bc_rows = [measure_bc(train, args.bc, threads, args.batch_size, args.seed) for threads in args.threads]
        print("\n| trainer threads | behaviour cloning samples/s (masked cell head, batch "
              f"{args.batch_size}) |\n|---|---|")
        for r in bc_rows:
            print(f"| {r['threads']} | **{r['bc']:.1f}** |")


if __name__ == "__main__":
    main()
