"""The evaluation env: backend choice, checking a caller's env against the settings, skipping scenes that fail
to load."""

from __future__ import annotations

import logging
from typing import Any, Iterable, Optional, Sequence

from gleam_ms.evaluation.settings import EvalSettings

log = logging.getLogger(__name__)


def make_eval_env(settings: EvalSettings, scenes: Any = None):
    """The env for an evaluation (obs_mode state_dict, no random scene switches, noise and budget set).

    ``scenes`` (a spec or a list of SceneSource) overrides ``settings.scenes`` as the env's scene pool.
    """
    import gymnasium as gym

    import gleam_ms

    device = settings.resolved_device()
    if device == "cpu" and settings.num_envs != 1:
        raise ValueError(f"the CPU backend runs one env only; got num_envs={settings.num_envs} "
                         "(use --device gpu for parallel envs)")
    backend = dict(sim_backend="cpu", render_backend="cpu") if device == "cpu" else \
        dict(sim_backend="gpu", render_backend="gpu")
    return gym.make(gleam_ms.ENV_ID, num_envs=settings.num_envs, obs_mode="state_dict",
                    control_mode=settings.control_mode, scenes=settings.scenes if scenes is None else scenes,
                    max_episode_steps=settings.episode_steps(),
                    config=settings.env_config(), **backend)


def check_env_matches(base: Any, settings: EvalSettings) -> None:
    """Refuse a caller's env whose configuration would silently change the protocol."""
    cfg, want = base.cfg, settings.env_config()
    wrong = {k: (getattr(cfg, k), v) for k, v in want.items() if getattr(cfg, k) != v}
    if base.control_mode != settings.control_mode:
        wrong["control_mode"] = (base.control_mode, settings.control_mode)
    if wrong:
        raise ValueError(f"the env passed to evaluate() differs from the settings: {wrong} (env, settings); make it "
                         "with gleam_ms.evaluate.make_eval_env(settings) or matching config values")


def find_failing_scenes(gt_config: Any, candidates: Iterable[int], sources: Sequence[Any], failed: dict,
                         error: Optional[BaseException] = None) -> set[int]:
    """Which of ``candidates`` fail to load on their own (so one bad scene doesn't take a batch down).

    Records them in ``failed`` ({name: error}) and logs a warning for each.
    """
    bad = set()
    for i in sorted(set(candidates)):
        try:
            sources[i].load(gt_config=gt_config)
        except Exception as own_error:  # noqa: BLE001 - any failure to load skips the scene
            bad.add(i)
            failed[sources[i].name] = f"{type(own_error).__name__}: {own_error}"
            log.warning("[gleam_ms.evaluate] scene %s failed to load and is skipped: %s: %s", sources[i].name,
                        type(own_error).__name__, own_error)
    return bad


def make_env_skipping_broken(settings: EvalSettings, sources: Sequence[Any], failed: dict) -> tuple[Any, list]:
    """The eval env over ``sources``; if building it fails (it builds one scene right away), drop the scenes
    that fail to load on their own and try once more. Returns the env and its scene pool."""
    pool = list(sources)
    try:
        return make_eval_env(settings, scenes=pool), pool
    except Exception as error:
        from gleam_ms.core.config import ExploreConfig
        from gleam_ms.scene_builders.ground_truth import env_ground_truth_config

        probe = env_ground_truth_config(ExploreConfig.from_kwargs(settings.env_config(), {}))  # the env's
        bad = find_failing_scenes(probe, range(len(pool)), pool, failed, error)
        if not bad:
            raise
        pool = [src for k, src in enumerate(pool) if k not in bad]
        if not pool:
            name, why = next(iter(failed.items()))
            raise ValueError(f"every scene failed to load ({len(failed)}; first, {name}: {why}); check them with "
                             "python -m gleam_ms.tools.scene_check") from error
        return make_eval_env(settings, scenes=pool), pool
