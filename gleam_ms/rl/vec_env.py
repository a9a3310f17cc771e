"""SB3 vector envs for ``GLEAM-Explore-v0``.

- GPU (``sim_backend="physx_cuda"``, one process, N sub-scenes): :class:`ManiSkillSB3VecEnv`, an SB3
  ``VecEnv`` over ``ManiSkillVectorEnv(auto_reset=True, record_metrics=True)``. (ManiSkill 3.0.1's own
  ``ManiSkillSB3VectorEnv`` cannot be used: dict observations fail and its episode info is aliased.)
- CPU (one env per process): SB3 ``SubprocVecEnv`` over processes started with ``forkserver``, each
  running ``CPUGymWrapper(EpisodeCoverageAUC(FlattenGleamObservation(gym.make(..., num_envs=1))))``,
  under a ``VecMonitor`` that copies the episode metrics into ``info["episode"]``.

Both give SB3 the same thing: flat Dict observations (``ego_map``, ``pose_history``),
``info["terminal_observation"]`` and ``info["TimeLimit.truncated"]`` at done, and at episode ends
``info["episode"] = {"r", "l", "t", "coverage", "auc", "success", "collision", "trajectory_length"}``
(plain Python numbers, copied when the episode ends).

:func:`make_vec_env` picks one. Scripts that use the CPU path need an ``if __name__ == "__main__":``
guard (forkserver re-imports the main module).
"""

from __future__ import annotations

import os
import time
from typing import Any, Callable, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import torch

from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor

from gleam_ms.rl.wrappers import EpisodeCoverageAUC, FixedStartWrapper, FlattenGleamObservation

__all__ = ["EPISODE_METRICS", "ManiSkillSB3VecEnv", "make_single_env", "make_env_fn", "make_vec_env"]

ENV_ID = "GLEAM-Explore-v0"

EPISODE_METRICS = ("coverage", "auc", "success", "collision", "trajectory_length")
"""Per-episode metrics (the info values at the last step) added to ``info["episode"]``."""


def _to_numpy(x: Any) -> Any:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().numpy().copy()  # copy: on CPU .numpy() aliases a tensor that may be zeroed
    if isinstance(x, dict):
        return {k: _to_numpy(v) for k, v in x.items()}
    return x


def _item(x: Any, i: int) -> Union[float, int, bool]:
    value = np.asarray(_to_numpy(x))
    value = value.reshape(-1)[i] if value.ndim else value
    return value.item()


def make_single_env(scenes: Union[str, Sequence[str]] = "procthor:train", seed: Optional[int] = None,
                    env_kwargs: Optional[dict] = None, cpu_wrapper: bool = True, random_starts: bool = True) -> gym.Env:
    """One CPU env (num_envs=1), flattened and (if ``cpu_wrapper``) unbatched to numpy by ``CPUGymWrapper``."""
    import multiprocessing
    import signal

    import gleam_ms  # noqa: F401  (registers the env inside worker processes)
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    if multiprocessing.parent_process() is not None:
        # Worker process: Ctrl-C and SIGTERM sent to the whole process group (a terminal, `timeout`)
        # are for the trainer, which stops, saves and then closes the workers. A worker whose trainer
        # died exits on its own (end of file on the pipe).
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        torch.set_num_threads(1)
    kwargs = dict(obs_mode="state_dict", render_backend="cpu", sim_backend="physx_cpu")
    kwargs.update(env_kwargs or {})
    kwargs["num_envs"] = 1
    env = gym.make(ENV_ID, scenes=_scene_arg(scenes), **kwargs)
    if not random_starts:
        env = FixedStartWrapper(env)
    env = EpisodeCoverageAUC(FlattenGleamObservation(env))
    if cpu_wrapper:
        env = CPUGymWrapper(env)  # last: ManiSkill wrappers expect batched torch data
    return env


def make_env_fn(scenes, seed: Optional[int], env_kwargs: Optional[dict],
                random_starts: bool = True) -> Callable[[], gym.Env]:
    """A picklable thunk for ``SubprocVecEnv``."""
    def _thunk() -> gym.Env:
        return make_single_env(scenes, seed, env_kwargs, random_starts=random_starts)
    return _thunk


def _scene_arg(scenes):
    # register_env / gym.make kwargs must stay JSON-friendly: pass lists, not tuples.
    return list(scenes) if isinstance(scenes, (list, tuple)) else scenes


class ManiSkillSB3VecEnv(VecEnv):
    """SB3 ``VecEnv`` over one batched ManiSkill env (GPU simulation, or num_envs=1 on CPU).

    ``env`` is ``gym.make(..., num_envs=N)`` wrapped in batched-torch wrappers (e.g.
    :class:`FlattenGleamObservation`). Observations come back as numpy dicts. At done, each done env's
    info holds ``terminal_observation``, ``TimeLimit.truncated`` and ``episode`` (``r``, ``l``, ``t`` and
    :data:`EPISODE_METRICS`, copied as Python numbers); ``is_success`` mirrors ``episode["success"]``.
    """

    def __init__(self, env: gym.Env):
        from mani_skill.vector.wrappers.gymnasium import ManiSkillVectorEnv

        self.venv = ManiSkillVectorEnv(env, auto_reset=True, ignore_terminations=False, record_metrics=True)
        base = self.venv.base_env
        super().__init__(self.venv.num_envs, base.single_observation_space, base.single_action_space)
        self._next_seed: Optional[list[int]] = None
        self._actions: Optional[torch.Tensor] = None
        self._t0 = time.time()

    @property
    def base_env(self):
        return self.venv.base_env

    def seed(self, seed: Optional[int] = None) -> Sequence[Union[None, int]]:
        """Seed the next reset: env i gets ``seed + i`` (later resets continue the env's own RNG)."""
        if seed is None:
            seed = int(np.random.randint(0, 2**31 - 1))
        self._next_seed = [seed + i for i in range(self.num_envs)]
        return self._next_seed

    def reset(self):
        obs, _ = self.venv.reset(seed=self._next_seed)
        self._next_seed = None
        return _to_numpy(obs)

    def reconfigure(self, seed: Optional[int] = None) -> dict:
        """Rebuild every sub-scene with a freshly drawn scene per env and reset all envs.

        On GPU the task cannot swap one sub-scene's geometry on an episode reset (the paper's scene
        update with probability p), so training rotates the scene pool by rebuilding all sub-scenes
        between rollouts (:class:`gleam_ms.rl.callbacks.SceneRotationCallback`). Episodes in progress
        are cut without a done signal. Returns the new observations (numpy dict).
        """
        seeds = None if seed is None else [seed + i for i in range(self.num_envs)]
        obs, _ = self.venv.reset(seed=seeds, options={"reconfigure": True})
        return _to_numpy(obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = torch.as_tensor(actions, device=self.venv.device)

    def step_wait(self):
        obs, reward, terminated, truncated, info = self.venv.step(self._actions)
        terminated, truncated = _to_numpy(terminated).astype(bool), _to_numpy(truncated).astype(bool)
        dones = terminated | truncated
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_obs = _to_numpy(info["final_observation"])
            final_info = info["final_info"]
            episode = final_info["episode"]
            for i in np.flatnonzero(dones):
                ep = {"r": _item(episode["return"], i), "l": int(_item(episode["episode_len"], i)),
                      "t": round(time.time() - self._t0, 6)}
                for key in EPISODE_METRICS:
                    if key in final_info:
                        ep[key] = _item(final_info[key], i)
                infos[i] = {
                    "terminal_observation": {k: v[i] for k, v in final_obs.items()},
                    "TimeLimit.truncated": bool(truncated[i] and not terminated[i]),
                    "episode": ep,
                    "is_success": bool(ep.get("success", False)),
                }
        return _to_numpy(obs), _to_numpy(reward).astype(np.float32).reshape(-1), dones, infos

    def close(self) -> None:
        self.venv.close()

    # SB3 forwarding: the batched env holds all sub-envs, so every index gets the same answer.
    def _indices_list(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = getattr(self.base_env, attr_name)
        return [value for _ in self._indices_list(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.base_env, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        result = getattr(self.base_env, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices_list(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        env, wrapped = self.venv._env, False
        while isinstance(env, gym.Wrapper):
            wrapped = wrapped or isinstance(env, wrapper_class)
            env = env.env
        return [wrapped for _ in self._indices_list(indices)]

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        frames = _to_numpy(self.base_env.render())
        return list(frames) if frames is not None else [None] * self.num_envs


def make_vec_env(num_envs: int = 2, scenes: Union[str, Sequence[str]] = "procthor:train",
                 device: str = "cpu", seed: int = 0, env_kwargs: Optional[dict] = None,
                 start_method: str = "forkserver", subprocess: Optional[bool] = None,
                 random_starts: bool = True) -> VecEnv:
    """The right SB3 VecEnv for ``device``.

    Args:
        num_envs: parallel environments (CPU: processes; GPU: sub-scenes of one batched env).
        scenes: scene spec(s) for ``gym.make(..., scenes=...)`` (e.g. ``"procthor:train"`` or a list).
        device: ``"cpu"`` (physx_cpu + lavapipe, one process per env) or ``"cuda"`` (physx_cuda, batched).
        seed: seed of the first reset; env i gets ``seed + i``.
        env_kwargs: other ``gym.make`` keywords (ExploreConfig fields such as ``camera_width``,
            ``max_episode_steps``, ``control_mode`` ...).
        start_method: multiprocessing start method for the CPU workers (forkserver: safe with torch).
        subprocess: CPU only; False runs the envs in this process (``DummyVecEnv``, handy for tests
            with one env). Default: processes when ``num_envs > 1``.
        random_starts: False: one fixed start per scene (:class:`FixedStartWrapper`, ablation).
    """
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    env_kwargs = dict(env_kwargs or {})
    if device.startswith("cuda") or device == "gpu":
        import gleam_ms  # noqa: F401

        kwargs = dict(obs_mode="state_dict", sim_backend="physx_cuda")
        kwargs.update(env_kwargs)
        env = gym.make(ENV_ID, num_envs=num_envs, scenes=_scene_arg(scenes), **kwargs)
        if not random_starts:
            env = FixedStartWrapper(env)
        venv: VecEnv = ManiSkillSB3VecEnv(EpisodeCoverageAUC(FlattenGleamObservation(env)))
        venv.seed(seed)
        return venv
    if device != "cpu":
        raise ValueError(f"device must be 'cpu' or 'cuda', got {device!r}")
    fns = [make_env_fn(scenes, seed + i, env_kwargs, random_starts) for i in range(num_envs)]
    if subprocess is None:
        subprocess = num_envs > 1
    if subprocess:
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        venv = SubprocVecEnv(fns, start_method=start_method)
    else:
        venv = DummyVecEnv(fns)
    venv.seed(seed)
    return VecMonitor(venv, info_keywords=EPISODE_METRICS)
