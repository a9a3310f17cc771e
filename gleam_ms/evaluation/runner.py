"""The evaluation loop: episodes to run, resume, start poses, batches, failures, result files written as it goes."""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np

from gleam_ms.evaluation.environment import _check_env_matches, _find_failing_scenes, _make_env_skipping_broken
from gleam_ms.evaluation.episode_metrics import area_under_curve
from gleam_ms.evaluation.machine import machine_description
from gleam_ms.evaluation.result_files import (EPISODE_FIELDS, _AppendCsv, _format_number, _rewrite_clean,
                                              _write_json_atomic, _write_text_atomic, read_curves, read_episodes)
from gleam_ms.evaluation.rollout import _run_batch
from gleam_ms.evaluation.settings import _PROTOCOL_ADDED_LATER, EvalSettings
from gleam_ms.evaluation.starts import StartPoses, episode_seed
from gleam_ms.evaluation.summary import summarize
from gleam_ms.evaluation.tables import _policy_label, _settings_line, format_table


@dataclass
class _Episode:
    scene_index: int
    """Index in the scene spec (reported)."""
    pool_index: int
    """Index in the env's scene pool (``build_config_idxs``)."""
    scene: str
    group: str
    episode: int


def _check_resume(out: Path, settings: EvalSettings) -> None:
    config_path = out / "config.json"
    existing = read_episodes(out / "episodes.csv")
    if not settings.resume:
        if existing:
            raise FileExistsError(f"{out} already holds {len(existing)} evaluated episodes; pass --resume to continue "
                                  "them or choose another --out")
        return
    if config_path.exists():
        with open(config_path) as f:
            previous = json.load(f).get("protocol", {})
        now = json.loads(json.dumps(settings.protocol()))
        before = {k: previous.get(k, _PROTOCOL_ADDED_LATER.get(k)) for k in now}
        diff = {k: (before[k], now[k]) for k in now if before[k] != now[k]}
        if diff:
            raise ValueError(f"{out} was written with other settings {diff} (before, now); resume with the same "
                             "settings or choose another --out")


def evaluate(settings: EvalSettings, policy: Any = None, env: Any = None) -> dict:
    """Run the evaluation ``settings`` describe and return the summary (also written to ``out``).

    Args:
        settings: what to run.
        policy: an :class:`~gleam_ms.policies.ExplorationPolicy` to evaluate instead of loading
            ``settings.policy`` (whose name is still written to the results).
        env: an existing ``GLEAM-Explore-v0`` env to reuse (tests, notebooks); it must have been made with
            ``scene_update_prob=0`` and the noise / stagnation settings of ``settings``, its scene pool is
            the one evaluated (``settings.scenes`` only labels the results), and it is left open.
    """
    from gleam_ms.policies import load_policy
    from gleam_ms.scene_builders.catalog import resolve_scenes

    settings.validate()
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    _check_resume(out, settings)

    own_env = env is None
    if env is not None:
        _check_env_matches(env.unwrapped, settings)
        sources = list(env.unwrapped.scene_sources)
    else:
        sources = resolve_scenes(settings.scenes)
    if settings.max_scenes is not None:
        sources = sources[: settings.max_scenes]
    if not sources:
        raise ValueError(f"scene spec {settings.scenes!r} selects no scenes")

    # Start poses: --starts, else those of a previous run in this folder, else drawn now from the seed.
    starts_path = out / "starts.json"
    if settings.starts:
        starts = StartPoses.load(settings.starts)
    elif starts_path.exists() and settings.resume:
        starts = StartPoses.load(starts_path)
    else:
        starts = StartPoses(settings.seed)

    episodes_csv, curves_csv = out / "episodes.csv", out / "curves.csv"
    rows = read_episodes(episodes_csv) if settings.resume else []
    done = {(r["scene"], r["episode"]) for r in rows}
    curves = {k: v for k, v in read_curves(curves_csv).items() if k in done} if settings.resume else {}
    curve_header = ["policy", "scene", "episode"] + [f"k{k}" for k in range(settings.budget + 1)]
    if settings.resume:  # drop a half-written last line before appending
        _rewrite_clean(episodes_csv, EPISODE_FIELDS, ([_format_number(r[k]) for k in EPISODE_FIELDS] for r in rows))
        _rewrite_clean(curves_csv, curve_header,
                       ([settings.policy, s, e] + [f"{v:.6g}" for v in c] for (s, e), c in curves.items()))
    else:
        for p in (episodes_csv, curves_csv):
            if p.exists():
                p.unlink()
    failed: dict[str, str] = {}
    failed_episodes: dict[str, str] = {}
    config_record = {"protocol": settings.protocol(), "settings": dataclasses.asdict(settings),
                     "machine": machine_description(), "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                     "command": " ".join(sys.argv)}
    _write_json_atomic(out / "config.json", config_record)

    todo = [_Episode(i, i, s.name, s.group, e) for i, s in enumerate(sources)
            for e in range(settings.episodes_per_scene) if (s.name, e) not in done]
    episode_writer = _AppendCsv(episodes_csv, EPISODE_FIELDS)
    curve_writer = _AppendCsv(curves_csv, curve_header)

    def write_outputs() -> dict:
        summary = summarize(rows) if rows else {"num_episodes": 0, "num_scenes": 0, "overall": {}, "groups": {}}
        summary.update(policy=settings.policy, policy_label=_policy_label(settings.policy, settings.stochastic),
                       settings=settings.describe(), failed_scenes=failed, failed_episodes=failed_episodes,
                       machine=config_record["machine"], scenes_requested=len(sources),
                       complete=not todo_left() and not failed_episodes)
        _write_json_atomic(out / "summary.json", summary)
        if rows:
            _write_text_atomic(out / "table.md", "Settings: " + _settings_line(settings.describe()) + ".\n\n"
                               + format_table([(_policy_label(settings.policy, settings.stochastic), summary)]))
        return summary

    remaining = {"count": len(todo)}

    def todo_left() -> bool:
        return remaining["count"] > 0

    progress = None
    if settings.progress:
        from tqdm.auto import tqdm

        progress = tqdm(total=len(todo), desc=f"eval {_policy_label(settings.policy, settings.stochastic)}", unit="ep", dynamic_ncols=True)

    policy_obj = policy
    pool = list(sources)
    try:
        queue = list(todo)
        if queue and env is None:
            env, pool = _make_env_skipping_broken(settings, sources, failed)
            names = {src.name: k for k, src in enumerate(pool)}
            dropped = [ep for ep in queue if ep.scene not in names]
            queue = [dataclasses.replace(ep, pool_index=names[ep.scene]) for ep in queue if ep.scene in names]
            remaining["count"] -= len(dropped)
            if progress is not None and dropped:
                progress.update(len(dropped))
        if queue:
            base = env.unwrapped
            if policy_obj is None:
                policy_obj = load_policy(settings.policy, base, seed=settings.seed,
                                         deterministic=not settings.stochastic)
        current_scenes: Optional[list[int]] = None
        while queue:
            n_envs = base.num_envs
            batch = queue[:n_envs]
            queue = queue[n_envs:]
            real = len(batch)
            padded = batch + [batch[-1]] * (n_envs - real)
            scene_idxs = [ep.pool_index for ep in padded]
            if scene_idxs != current_scenes:
                try:
                    env.reset(seed=settings.seed, options={"reconfigure": True, "build_config_idxs": scene_idxs})
                    current_scenes = scene_idxs
                except Exception as error:  # a scene that fails to build: report it, skip its episodes
                    current_scenes = None  # the next batch rebuilds whatever is left
                    bad = _find_failing_scenes(base.gt_config, {ep.pool_index for ep in batch}, pool, failed, error)
                    if not bad:  # every scene loads on its own: not a scene problem
                        raise
                    skipped = [ep for ep in batch + queue if ep.pool_index in bad]
                    queue = [ep for ep in batch + queue if ep.pool_index not in bad]
                    remaining["count"] -= len(skipped)
                    if progress is not None:
                        progress.update(len(skipped))
                    write_outputs()
                    continue
            poses = []
            for b, ep in enumerate(padded):
                pose = starts.get(ep.scene, settings.episodes_per_scene)
                if pose is None:
                    if settings.starts and ep.scene in starts.poses:
                        raise ValueError(f"{settings.starts} has {len(starts.poses[ep.scene])} start poses for "
                                         f"{ep.scene!r}, {settings.episodes_per_scene} episodes were asked for")
                    if settings.starts:
                        print(f"[gleam_ms.evaluate] {settings.starts} has no start poses for {ep.scene}; drawing "
                              f"them from seed {starts.seed}", file=sys.stderr)
                    counts = int(base.gt.start_counts[b])
                    pose = starts.draw(ep.scene, settings.episodes_per_scene,
                                       base.gt.start_cells[b, :counts].cpu().numpy(),
                                       base.gt.origin_xy[b].cpu().numpy().astype(np.float64),
                                       base.cfg.map_cell_size_m)
                    starts.save(starts_path)
                poses.append(pose[ep.episode])
            if settings.starts:
                starts.save(starts_path)  # the folder always records the poses it used
            seeds = [episode_seed(settings.seed, ep.scene, ep.episode) for ep in padded]
            t0 = time.perf_counter()  # per episode: reset + steps (building a scene is a per-scene cost)
            try:
                results = _run_batch(env, policy_obj, np.asarray(poses, np.float32), seeds, settings.budget)
            except Exception as error:  # noqa: BLE001 - one broken episode must not end a long benchmark
                if not settings.skip_failed_episodes:
                    raise
                current_scenes = None  # rebuild before the next batch: the env may be in a bad state
                for ep in batch:
                    key = f"{ep.scene}#{ep.episode}"
                    failed_episodes[key] = f"{type(error).__name__}: {error}"
                    print(f"[gleam_ms.evaluate] episode {key} raised {type(error).__name__}: {error}; it is left "
                          "out (not written, so --resume retries it)", file=sys.stderr)
                remaining["count"] -= real
                if progress is not None:
                    progress.update(real)
                write_outputs()
                continue
            wall = (time.perf_counter() - t0) / real
            for b, ep in enumerate(batch):
                r = results[b]
                row = dict(policy=settings.policy, scene=ep.scene, group=ep.group, scene_index=ep.scene_index,
                           episode=ep.episode, episode_seed=seeds[b], start_x=float(poses[b][0]),
                           start_y=float(poses[b][1]), start_yaw=float(poses[b][2]),
                           auc=area_under_curve(r["curve"], settings.budget), wall_time_s=wall,
                           **{k: r[k] for k in ("coverage", "coverage_3d", "chamfer", "chamfer_3d", "keyframes",
                                                "trajectory_length", "collisions", "rejected_goals", "success",
                                                "end_reason")})
                held = np.full(settings.budget + 1, r["curve"][-1])
                held[: len(r["curve"])] = r["curve"][: settings.budget + 1]
                curve_writer.write([settings.policy, ep.scene, ep.episode] + [f"{v:.6g}" for v in held])
                episode_writer.write([_format_number(row[k]) for k in EPISODE_FIELDS])
                rows.append(row)
                remaining["count"] -= 1
            summary = write_outputs()
            if progress is not None:
                progress.update(real)
                o = summary["overall"]
                progress.set_postfix(cov=f"{100 * o['coverage']['mean']:.1f}%", auc=f"{100 * o['auc']['mean']:.1f}%",
                                     kf=f"{o['keyframes']['mean']:.1f}")
    finally:
        episode_writer.close()
        curve_writer.close()
        if progress is not None:
            progress.close()
        if own_env and env is not None:
            env.close()
    if not rows:
        raise RuntimeError(f"no episode could be evaluated (failed scenes: {failed}; failed episodes: "
                           f"{failed_episodes})")
    return write_outputs()
