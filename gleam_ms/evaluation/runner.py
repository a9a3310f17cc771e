"""The evaluation loop: episodes to run, resume, start poses, batches, failures, result files written as it goes."""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

from gleam_ms.evaluation.environment import _check_env_matches, _make_env_skipping_broken
from gleam_ms.evaluation.episode_runner import BatchOutcome, EpisodeRunner, EvalEpisode
from gleam_ms.evaluation.machine import code_version, machine_description
from gleam_ms.evaluation.result_files import (EPISODE_FIELDS, _AppendCsv, _format_number, _rewrite_clean,
                                              _write_json_atomic, _write_text_atomic, read_curves, read_episodes)
from gleam_ms.evaluation.settings import _PROTOCOL_ADDED_LATER, EvalSettings
from gleam_ms.evaluation.starts import StartPoses
from gleam_ms.evaluation.summary import summarize
from gleam_ms.evaluation.tables import _policy_label, _settings_line, format_table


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

    With ``settings.workers > 1`` (or a ``ray_address``) the episodes run in Ray workers, each with its own env
    taking whole scenes (:mod:`gleam_ms.evaluation.workers`); ``policy`` and ``env`` must then be None.
    """
    from gleam_ms.ray_cluster import RayNotInstalled, ray_installed
    from gleam_ms.scene_builders.catalog import resolve_scenes

    settings.validate()
    if settings.uses_ray():
        if not ray_installed():
            raise RayNotInstalled()
        if policy is not None or env is not None:
            raise ValueError("with workers > 1 or a Ray address every worker makes its own env and loads "
                             "settings.policy; pass neither policy nor env to evaluate()")
    out = Path(settings.out)
    out.mkdir(parents=True, exist_ok=True)
    _check_resume(out, settings)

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
    config_record = {"protocol": settings.protocol(), "settings": dataclasses.asdict(settings),
                     "resolved_config": settings.resolved_config(),
                     "machine": machine_description(), "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                     "command": " ".join(sys.argv)}
    _write_json_atomic(out / "config.json", config_record)

    todo = [EvalEpisode(i, i, s.name, s.group, e) for i, s in enumerate(sources)
            for e in range(settings.episodes_per_scene) if (s.name, e) not in done]
    sink = _ResultSink(settings, out, rows, curve_header, len(todo), len(sources), config_record["machine"])
    try:
        if settings.uses_ray():
            from gleam_ms.evaluation.workers import run_on_ray

            if todo:
                run_on_ray(settings, sources, starts, starts_path, todo, sink)
        else:
            _run_here(settings, sources, starts, starts_path, todo, sink, policy, env)
    finally:
        sink.close()
    if not rows:
        raise RuntimeError(f"no episode could be evaluated (failed scenes: {sink.failed_scenes}; failed episodes: "
                           f"{sink.failed_episodes})")
    return sink.write_outputs()


def _run_here(settings: EvalSettings, sources: list, starts: StartPoses, starts_path: Path, todo: list[EvalEpisode],
              sink: "_ResultSink", policy: Any, env: Any) -> None:
    """Run ``todo`` in this process, on ``env`` or on an env made here (closed at the end)."""
    from gleam_ms.policies import load_policy

    own_env = env is None
    queue = list(todo)
    try:
        if queue and env is None:
            env, pool = _make_env_skipping_broken(settings, sources, sink.failed_scenes)
            names = {src.name: k for k, src in enumerate(pool)}
            dropped = [ep for ep in queue if ep.scene not in names]
            queue = [dataclasses.replace(ep, pool_index=names[ep.scene]) for ep in queue if ep.scene in names]
            sink.skip(len(dropped))
        else:
            pool = list(sources)
        if not queue:
            return
        if policy is None:
            policy = load_policy(settings.policy, env.unwrapped, seed=settings.seed,
                                 deterministic=not settings.stochastic)
        runner = EpisodeRunner(settings, env, policy, pool, starts, starts_path)
        n_envs = env.unwrapped.num_envs
        while queue:
            batch, queue = queue[:n_envs], queue[n_envs:]
            outcome = runner.run_batch(batch)
            if outcome.not_run:  # its scenes could not be built: skip the failed ones' episodes, retry the rest
                pending = outcome.not_run + queue
                queue = [ep for ep in pending if ep.scene not in outcome.failed_scenes]
                outcome.not_run = [ep for ep in pending if ep.scene in outcome.failed_scenes]
            sink.record(outcome)
    finally:
        if own_env and env is not None:
            env.close()


class _ResultSink:
    """The one writer of a result folder: episode rows and curves appended as they come, ``summary.json`` and
    ``table.md`` rewritten after each batch, failures reported, the progress bar."""

    def __init__(self, settings: EvalSettings, out: Path, rows: list[dict], curve_header: list[str], todo: int,
                 scenes_requested: int, machine: str) -> None:
        self.settings, self.out, self.rows = settings, out, rows
        self.remaining, self.scenes_requested, self.machine = todo, scenes_requested, machine
        self.failed_scenes: dict[str, str] = {}
        self.failed_episodes: dict[str, str] = {}
        self.episode_writer = _AppendCsv(out / "episodes.csv", EPISODE_FIELDS)
        self.curve_writer = _AppendCsv(out / "curves.csv", curve_header)
        self.progress = None
        if settings.progress:
            from tqdm.auto import tqdm

            self.progress = tqdm(total=todo, desc=f"eval {_policy_label(settings.policy, settings.stochastic)}",
                                 unit="ep", dynamic_ncols=True)

    def skip(self, count: int) -> None:
        """``count`` episodes will not run (their scenes failed to load)."""
        self.remaining -= count
        if self.progress is not None and count:
            self.progress.update(count)

    def record(self, outcome: BatchOutcome) -> None:
        """Write what one batch gave; its ``not_run`` episodes are those of ``failed_scenes``, skipped."""
        settings = self.settings
        self.failed_scenes.update(outcome.failed_scenes)
        if outcome.not_run:
            self.skip(len(outcome.not_run))
            self.write_outputs()
            return
        for key, error in outcome.failed_episodes.items():
            self.failed_episodes[key] = error
            print(f"[gleam_ms.evaluate] episode {key} raised {error}; it is left out (not written, so --resume "
                  "retries it)", file=sys.stderr)
        if outcome.failed_episodes:
            self.skip(len(outcome.failed_episodes))
            self.write_outputs()
            return
        for result in outcome.results:
            row = result.row
            self.curve_writer.write([settings.policy, row["scene"], row["episode"]]
                                    + [f"{v:.6g}" for v in result.curve])
            self.episode_writer.write([_format_number(row[k]) for k in EPISODE_FIELDS])
            self.rows.append(row)
            self.remaining -= 1
        summary = self.write_outputs()
        if self.progress is not None:
            self.progress.update(len(outcome.results))
            o = summary["overall"]
            self.progress.set_postfix(cov=f"{100 * o['coverage']['mean']:.1f}%",
                                      auc=f"{100 * o['auc']['mean']:.1f}%", kf=f"{o['keyframes']['mean']:.1f}")

    def write_outputs(self) -> dict:
        settings, rows = self.settings, self.rows
        # in spec order: workers finish episodes in any order, the summary must not depend on it
        ordered = sorted(rows, key=lambda r: (r["scene_index"], r["episode"]))
        summary = summarize(ordered) if rows else {"num_episodes": 0, "num_scenes": 0, "overall": {}, "groups": {}}
        summary.update(policy=settings.policy, policy_label=_policy_label(settings.policy, settings.stochastic),
                       settings=settings.describe(), resolved_config=settings.resolved_config(),
                       failed_scenes=self.failed_scenes,
                       failed_episodes=self.failed_episodes, machine=self.machine,
                       scenes_requested=self.scenes_requested,
                       complete=self.remaining <= 0 and not self.failed_episodes, **code_version())
        _write_json_atomic(self.out / "summary.json", summary)
        if rows:
            label = _policy_label(settings.policy, settings.stochastic)
            _write_text_atomic(self.out / "table.md", "Settings: " + _settings_line(settings.describe()) + ".\n\n"
                               + format_table([(label, summary)]))
        return summary

    def close(self) -> None:
        self.episode_writer.close()
        self.curve_writer.close()
        if self.progress is not None:
            self.progress.close()
