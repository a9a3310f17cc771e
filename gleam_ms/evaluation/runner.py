"""The evaluation loop: episodes to run, resume, start poses, batches, failures, result files written as it goes."""

from __future__ import annotations

import dataclasses
import json
import logging
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Optional

from gleam_ms.core.output_folder import claim_folder, config_digest, set_aside
from gleam_ms.evaluation.environment import check_env_matches, make_env_skipping_broken
from gleam_ms.evaluation.episode_runner import BatchOutcome, EpisodeRunner, EvalEpisode
from gleam_ms.evaluation.machine import code_version, machine_description
from gleam_ms.evaluation.portable_paths import portable_command, portable_record
from gleam_ms.evaluation.result_files import (EPISODE_FIELDS, AppendCsv, append_rejected, format_number,
                                              read_curves, read_episodes, reject_curves, rewrite_clean,
                                              split_episode_rows, write_json_atomic, write_text_atomic)
from gleam_ms.evaluation.settings import PROTOCOL_ADDED_LATER, EvalSettings, normalised_config
from gleam_ms.evaluation.starts import StartPoses
from gleam_ms.evaluation.summary import summarize
from gleam_ms.evaluation.tables import policy_label, settings_line, format_table

if TYPE_CHECKING:
    from gleam_ms.tasks.explore import GleamExploreEnv

log = logging.getLogger(__name__)


TOOL = "gleam_ms.evaluate"
RESULT_FILES = ("episodes.csv", "curves.csv", "summary.json", "config.json", "table.md", "starts.json")
"""The files an evaluation writes in its folder."""


def _is_evaluation_folder(folder: Path) -> bool:
    """A result folder written before folders had a manifest: its config.json records an evaluation."""
    try:
        record = json.loads((folder / "config.json").read_text())
    except (OSError, ValueError):
        return False
    return isinstance(record, dict) and "protocol" in record and "settings" in record


def check_resume(out: Path, settings: EvalSettings) -> None:
    """Refuse to overwrite a folder's episodes without ``resume``, and to resume it with other settings."""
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
        before = {k: previous.get(k, PROTOCOL_ADDED_LATER.get(k)) for k in now}
        before["config"] = json.loads(json.dumps(normalised_config(previous)))
        diff = {k: (before[k], now[k]) for k in now if before[k] != now[k]}
        if diff:
            raise ValueError(f"{out} was written with other settings {diff} (before, now); resume with the same "
                             "settings or choose another --out")


def evaluate(settings: EvalSettings, policy: Any = None, env: Optional["GleamExploreEnv"] = None) -> dict:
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
    return EvaluationRun(settings, policy, env).run()


class EvaluationRun:
    """One evaluation, in the order :meth:`run` lists its steps."""

    def __init__(self, settings: EvalSettings, policy: Any = None, env: Optional["GleamExploreEnv"] = None) -> None:
        self.settings, self.policy, self.env = settings, policy, env
        self.out = Path(settings.out)

    def run(self) -> dict:
        """Check, choose scenes and starts, prepare the folder, run what is left, return the summary."""
        self.check_backend()
        self.out.mkdir(parents=True, exist_ok=True)
        if self.settings.resume or not self.settings.force:  # --force starts over; it never mixes settings
            check_resume(self.out, self.settings)
        claim_folder(self.out, TOOL, config_digest(self.settings.protocol()), force=self.settings.force,
                     adopt=_is_evaluation_folder, writes=RESULT_FILES)
        sources = self.scene_sources()
        starts = self.start_poses()
        rows, curve_header = self.previous_results()
        machine = self.write_config()
        done = {(r["scene"], r["episode"]) for r in rows}
        todo = [EvalEpisode(i, i, s.name, s.group, e) for i, s in enumerate(sources)
                for e in range(self.settings.episodes_per_scene) if (s.name, e) not in done]
        sink = ResultSink(self.settings, self.out, rows, curve_header, len(todo), len(sources), machine)
        try:
            self.run_episodes(sources, starts, todo, sink)
        finally:
            sink.close()
        if not rows:
            raise ValueError(f"no episode could be evaluated: {_failures(sink)}")
        return sink.write_outputs()

    def check_backend(self) -> None:
        """Ray runs need the extra, and make their own envs and policies."""
        from gleam_ms.ray_cluster import RayNotInstalled, ray_installed

        self.settings.validate()
        if not self.settings.uses_ray():
            return
        if not ray_installed():
            raise RayNotInstalled()
        if self.policy is not None or self.env is not None:
            raise ValueError("with workers > 1 or a Ray address every worker makes its own env and loads "
                             "settings.policy; pass neither policy nor env to evaluate()")

    def scene_sources(self) -> list:
        """The scenes evaluated: the given env's pool, else the spec's; the first ``max_scenes``."""
        from gleam_ms.scene_builders.catalog import resolve_scenes

        settings = self.settings
        if self.env is not None:
            check_env_matches(self.env.unwrapped, settings)
            sources = list(self.env.unwrapped.scene_sources)
        else:
            sources = resolve_scenes(settings.scenes)
        if settings.max_scenes is not None:
            sources = sources[: settings.max_scenes]
        if not sources:
            raise ValueError(f"scene spec {settings.scenes!r} selects no scenes")
        return sources

    def start_poses(self) -> StartPoses:
        """``--starts``, else those of a previous run in this folder (resume), else drawn now from the seed."""
        if self.settings.starts:
            return StartPoses.load(self.settings.starts)
        if (self.out / "starts.json").exists() and self.settings.resume:
            return StartPoses.load(self.out / "starts.json")
        return StartPoses(self.settings.seed)

    def previous_results(self) -> tuple[list[dict], list[str]]:
        """The rows kept from a resumed run (its files rewritten without a half-written last line; a fresh run
        removes old files) and the curve file's header."""
        settings, out = self.settings, self.out
        episodes_csv, curves_csv = out / "episodes.csv", out / "curves.csv"
        curve_header = ["policy", "scene", "episode"] + [f"k{k}" for k in range(settings.budget + 1)]
        if not settings.resume:
            # A fresh run keeps nothing of an earlier one, and deletes nothing: earlier rows (--force, or a run cut
            # short before its first episode) are set aside as *.bak.
            for path in (episodes_csv, curves_csv):
                if path.exists() and len(path.read_text().splitlines()) > 1:
                    log.info("[gleam_ms.evaluate] %s set aside as %s", path, set_aside(path))
                elif path.exists():
                    path.unlink()  # a header alone: nothing to keep
            return [], curve_header
        rows, rejected = split_episode_rows(episodes_csv)
        done = {(r["scene"], r["episode"]) for r in rows}
        curves = {k: v for k, v in read_curves(curves_csv).items() if k in done}
        if rejected:
            # Never dropped: rows that cannot be used go to episodes.csv.rejected (their curves to curves.csv.rejected).
            kept = append_rejected(episodes_csv, EPISODE_FIELDS, [line for line, _ in rejected])
            reasons = sorted({reason for _, reason in rejected})
            log.warning("[gleam_ms.evaluate] %d rows of %s cannot be used (%s): moved to %s; their episodes run "
                        "again", len(rejected), episodes_csv, "; ".join(reasons[:3]), kept)
            reject_curves(curves_csv, curve_header, keep=done)
        rewrite_clean(episodes_csv, EPISODE_FIELDS, ([format_number(r[k]) for k in EPISODE_FIELDS] for r in rows))
        rewrite_clean(curves_csv, curve_header,
                      ([settings.policy, s, e] + [f"{v:.6g}" for v in c] for (s, e), c in curves.items()))
        return rows, curve_header

    def write_config(self) -> str:
        """Write ``config.json`` (protocol, settings, machine, command); returns the machine's description."""
        settings = self.settings
        record = {"protocol": settings.protocol(), "settings": dataclasses.asdict(settings),
                  "resolved_config": settings.resolved_config(),
                  "machine": machine_description(), "started": time.strftime("%Y-%m-%d %H:%M:%S"),
                  "command": portable_command(sys.argv, Path.cwd())}
        write_json_atomic(self.out / "config.json", portable_record(record, Path.cwd()))
        return record["machine"]

    def run_episodes(self, sources: list, starts: StartPoses, todo: list[EvalEpisode], sink: "ResultSink") -> None:
        """Run ``todo`` on Ray workers or here."""
        starts_path = self.out / "starts.json"
        if self.settings.uses_ray():
            from gleam_ms.evaluation.workers import run_on_ray

            if todo:
                run_on_ray(self.settings, sources, starts, starts_path, todo, sink)
        else:
            _run_here(self.settings, sources, starts, starts_path, todo, sink, self.policy, self.env)


def _run_here(settings: EvalSettings, sources: list, starts: StartPoses, starts_path: Path, todo: list[EvalEpisode],
              sink: "ResultSink", policy: Any, env: "GleamExploreEnv") -> None:
    """Run ``todo`` in this process, on ``env`` or on an env made here (closed at the end)."""
    from gleam_ms.policies import load_policy

    own_env = env is None
    queue = list(todo)
    try:
        if queue and env is None:
            env, pool = make_env_skipping_broken(settings, sources, sink.failed_scenes)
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
                                 deterministic=not settings.stochastic,
                                 goal_mask=settings.goal_mask, trust_checkpoint=settings.trust_checkpoint)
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


def _failures(sink: "ResultSink") -> str:
    """One line on what failed: how many scenes and episodes, and the first error of each kind."""
    parts = []
    if sink.failed_scenes:
        name, error = next(iter(sink.failed_scenes.items()))
        parts.append(f"{len(sink.failed_scenes)} scenes failed to load (first, {name}: {error})")
    if sink.failed_episodes:
        key, error = next(iter(sink.failed_episodes.items()))
        parts.append(f"{len(sink.failed_episodes)} episodes raised (first, {key}: {error})")
    return "; ".join(parts) or "nothing was run"


class ResultSink:
    """The one writer of a result folder: episode rows and curves appended as they come, ``summary.json`` and
    ``table.md`` rewritten after each batch, failures reported, the progress bar."""

    def __init__(self, settings: EvalSettings, out: Path, rows: list[dict], curve_header: list[str], todo: int,
                 scenes_requested: int, machine: str) -> None:
        self.settings, self.out, self.rows = settings, out, rows
        self.remaining, self.scenes_requested, self.machine = todo, scenes_requested, machine
        self.failed_scenes: dict[str, str] = {}
        self.failed_episodes: dict[str, str] = {}
        self.episode_writer = AppendCsv(out / "episodes.csv", EPISODE_FIELDS)
        self.curve_writer = AppendCsv(out / "curves.csv", curve_header)
        self.progress = None
        if settings.progress:
            from tqdm.auto import tqdm

            self.progress = tqdm(total=todo, desc=f"eval {policy_label(settings.policy, settings.stochastic)}",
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
            log.warning("[gleam_ms.evaluate] episode %s raised %s; it is left out (not written, so --resume "
                        "retries it)", key, error)
        if outcome.failed_episodes:
            self.skip(len(outcome.failed_episodes))
            self.write_outputs()
            return
        for result in outcome.results:
            row = result.row
            self.curve_writer.write([settings.policy, row["scene"], row["episode"]]
                                    + [f"{v:.6g}" for v in result.curve])
            self.episode_writer.write([format_number(row[k]) for k in EPISODE_FIELDS])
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
        summary.update(policy=settings.policy, policy_label=policy_label(settings.policy, settings.stochastic),
                       settings=settings.describe(), resolved_config=settings.resolved_config(),
                       failed_scenes=self.failed_scenes,
                       failed_episodes=self.failed_episodes, machine=self.machine,
                       scenes_requested=self.scenes_requested,
                       complete=self.remaining <= 0 and not self.failed_episodes and not self.failed_scenes,
                       **code_version())
        write_json_atomic(self.out / "summary.json", portable_record(summary, Path.cwd()))
        if rows:
            label = policy_label(settings.policy, settings.stochastic)
            write_text_atomic(self.out / "table.md", "Settings: " + settings_line(settings.describe()) + ".\n\n"
                               + format_table([(label, summary)]))
        return summary

    def close(self) -> None:
        self.episode_writer.close()
        self.curve_writer.close()
        if self.progress is not None:
            self.progress.close()
