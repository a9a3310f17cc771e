"""SB3 callbacks for GLEAM training: episode metrics, progress bar, checkpoints, graceful Ctrl-C."""

from __future__ import annotations

import csv
import logging
import signal
import time
from pathlib import Path
from typing import Optional, Union

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from gleam_ms.core.atomic import atomic_path
from gleam_ms.rl.checkpoints import save_checkpoint

log = logging.getLogger(__name__)

__all__ = ["EpisodeMetricsCallback", "TqdmProgressCallback", "CheckpointCallback", "GracefulInterrupt",
           "SceneRotationCallback",
           "plot_learning_curve"]

_CSV_FIELDS = ("timestep", "wall_s", "env", "r", "l", "coverage", "auc", "success", "collision", "trajectory_length")


def _open_episode_log(path: Path, mode: str) -> tuple:
    """Open an episode CSV for writing (``"w"``) or appending (``"a"``); the header goes into a new or emptied
    file. Returns the open file and its ``DictWriter``."""
    needs_header = mode == "w" or not path.exists() or path.stat().st_size == 0
    file = open(path, mode, newline="")
    writer = csv.DictWriter(file, fieldnames=_CSV_FIELDS, extrasaction="ignore")
    if needs_header:
        writer.writeheader()
    return file, writer


class EpisodeMetricsCallback(BaseCallback):
    """Collect ``info["episode"]`` at episode ends; log means per rollout; append every episode to a CSV.

    TensorBoard scalars (per rollout, over the episodes that ended in it): ``episode/coverage``,
    ``episode/auc``, ``episode/collision_rate``, ``episode/success_rate``, ``episode/return``,
    ``episode/length``, ``episode/count``; plus ``time/env_steps_per_s``.
    """

    def __init__(self, csv_path: Optional[Union[str, Path]] = None, verbose: int = 0):
        super().__init__(verbose)
        self.csv_path = Path(csv_path) if csv_path else None
        self._episodes: list[dict] = []
        self._t_start = time.time()
        self._steps_at_rollout_start = 0
        self._t_rollout = time.time()

    def _on_training_start(self) -> None:
        if self.csv_path is not None:
            self.csv_path.parent.mkdir(parents=True, exist_ok=True)
            self._set_aside_rows_after(self.num_timesteps)
            self._csv_file, self._csv = _open_episode_log(self.csv_path, "a")

    def _set_aside_rows_after(self, timestep: int) -> None:
        """Move the CSV's episodes that ended after ``timestep`` to ``<name>.superseded.csv``.

        A resumed run restarts from its checkpoint's step, so the episodes a crashed or stopped run logged
        after that checkpoint would otherwise appear twice; a fresh run (step 0) in an old folder sets the old
        run's episodes aside. Nothing is deleted, and the CSV is replaced atomically.
        """
        if not self.csv_path.exists():
            return
        with open(self.csv_path, newline="") as f:
            rows = list(csv.DictReader(f))
        kept = [r for r in rows if float(r["timestep"]) <= timestep]
        later = [r for r in rows if float(r["timestep"]) > timestep]
        if not later:
            return
        aside = self.csv_path.with_suffix(".superseded.csv")
        file, writer = _open_episode_log(aside, "a")
        with file:
            writer.writerows(later)
        with atomic_path(self.csv_path) as tmp:
            file, writer = _open_episode_log(tmp, "w")
            with file:
                writer.writerows(kept)
        log.warning("[train] %s: %d episodes logged after step %d (the resume point) moved to %s", self.csv_path,
                    len(later), timestep, aside)

    def _on_rollout_start(self) -> None:
        self._steps_at_rollout_start = self.num_timesteps
        self._t_rollout = time.time()

    def _on_step(self) -> bool:
        for env_idx, info in enumerate(self.locals.get("infos", ())):
            episode = info.get("episode")
            if not episode:
                continue
            row = {k: float(np.asarray(v)) for k, v in episode.items() if np.asarray(v).size == 1}
            row.update(timestep=self.num_timesteps, wall_s=round(time.time() - self._t_start, 2), env=env_idx)
            self._episodes.append(row)
            if self.csv_path is not None:
                self._csv.writerow(row)
        return True

    def _on_rollout_end(self) -> None:
        elapsed = max(time.time() - self._t_rollout, 1e-9)
        self.logger.record("time/env_steps_per_s", (self.num_timesteps - self._steps_at_rollout_start) / elapsed)
        if not self._episodes:
            return
        def mean(key):
            values = [e[key] for e in self._episodes if key in e]
            return float(np.mean(values)) if values else float("nan")
        self.logger.record("episode/coverage", mean("coverage"))
        self.logger.record("episode/auc", mean("auc"))
        self.logger.record("episode/collision_rate", mean("collision"))
        self.logger.record("episode/success_rate", mean("success"))
        self.logger.record("episode/return", mean("r"))
        self.logger.record("episode/length", mean("l"))
        self.logger.record("episode/count", len(self._episodes))
        self._episodes = []
        if self.csv_path is not None:
            self._csv_file.flush()

    def _on_training_end(self) -> None:
        if self.csv_path is not None:
            self._csv_file.close()


class TqdmProgressCallback(BaseCallback):
    """A tqdm bar over environment steps (SB3's own ``progress_bar=True`` needs ``rich``)."""

    def __init__(self, total_timesteps: int):
        super().__init__()
        self.total_timesteps = int(total_timesteps)

    def _on_training_start(self) -> None:
        import sys
        from tqdm.auto import tqdm
        interactive = sys.stderr.isatty()
        self.bar = tqdm(total=self.total_timesteps, initial=self.num_timesteps, unit="step", dynamic_ncols=True,
                        smoothing=0.05, mininterval=0.5 if interactive else 60.0)

    def _on_step(self) -> bool:
        self.bar.update(self.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self) -> None:
        self.bar.update(self.num_timesteps - self.bar.n)
        self.bar.close()


class CheckpointCallback(BaseCallback):
    """Save an atomic, resumable checkpoint every ``save_freq`` environment steps (at rollout ends)."""

    def __init__(self, directory: Union[str, Path], save_freq: int, args: Optional[dict] = None, keep_last: int = 3):
        super().__init__()
        self.directory, self.save_freq, self.args, self.keep_last = Path(directory), int(save_freq), args, keep_last
        self._last_saved = None

    def _on_training_start(self) -> None:
        self._last_saved = self.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _on_rollout_start(self) -> None:
        # Called after the previous rollout's update: weights, optimizer and RNGs are exactly where the
        # next rollout starts from, so a resume from here continues the same streams.
        if self.num_timesteps - self._last_saved >= self.save_freq:
            self.save()

    def save(self) -> Path:
        path = save_checkpoint(self.model, self.directory, self.args)
        self._last_saved = self.num_timesteps
        self._prune()
        return path

    def _prune(self) -> None:
        if not self.keep_last:
            return
        zips = sorted(self.directory.glob("step_*.zip"))
        for old in zips[:-self.keep_last]:
            for f in (old, old.with_suffix(".json"), old.with_suffix(".rng.pt")):
                f.unlink(missing_ok=True)


class SceneRotationCallback(BaseCallback):
    """Every ``every_rollouts`` rollouts, rebuild the batched env's sub-scenes with new scenes (GPU).

    Needs a VecEnv with ``reconfigure(seed)`` (:class:`gleam_ms.rl.vec_env.ManiSkillSB3VecEnv`). Runs at
    the start of a rollout, right after an update, and hands PPO the fresh observations; the episodes
    that were running are dropped (their partial returns never enter a rollout).
    """

    def __init__(self, every_rollouts: int, seed: int = 0):
        super().__init__()
        if every_rollouts < 1:
            raise ValueError(f"every_rollouts must be >= 1, got {every_rollouts}")
        self.every_rollouts, self.seed = int(every_rollouts), int(seed)
        self.rollouts = 0
        self.rotations = 0

    def _on_rollout_start(self) -> None:
        self.rollouts += 1
        if self.rollouts == 1 or (self.rollouts - 1) % self.every_rollouts:
            return
        env = self.model.get_env()
        while not hasattr(env, "reconfigure") and hasattr(env, "venv"):  # under SB3 VecEnv wrappers
            env = env.venv
        self.rotations += 1
        self.model._last_obs = env.reconfigure(self.seed + 1_000_003 * self.rotations)
        self.model._last_episode_starts = np.ones((env.num_envs,), dtype=bool)
        self.logger.record("time/scene_rotations", self.rotations)

    def _on_step(self) -> bool:
        return True


class GracefulInterrupt(BaseCallback):
    """First Ctrl-C (SIGINT) or SIGTERM stops training at the next step (the script then saves);
    a second Ctrl-C raises ``KeyboardInterrupt`` at once."""

    def __init__(self):
        super().__init__()
        self.requested = False
        self._previous = {}

    def _handler(self, signum, frame):
        if self.requested and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.requested = True
        log.warning("[train] got signal %d: stopping after this step and saving a checkpoint (Ctrl-C again to abort "
                    "without saving)", signum)

    def _on_training_start(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handler)

    def _on_step(self) -> bool:
        return not self.requested

    def _on_training_end(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def plot_learning_curve(csv_path: Union[str, Path], png_path: Union[str, Path], window: int = 50,
                        baseline: Optional[dict] = None, title: Optional[str] = None) -> Path:
    """Plot coverage / AUC / collision rate per finished training episode (moving average of ``window``)
    against environment steps, from the ``episodes.csv`` written by :class:`EpisodeMetricsCallback`.

    ``baseline``: optional ``{"label": coverage}`` horizontal reference lines (e.g. a Random policy).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{csv_path} has no episodes yet")
    steps = np.array([float(r["timestep"]) for r in rows])

    def smooth(key):
        values = np.array([float(r[key]) if r.get(key) not in (None, "") else np.nan for r in rows])
        kernel = np.ones(min(window, len(values))) / min(window, len(values))
        return np.convolve(np.nan_to_num(values), kernel, mode="valid"), steps[len(steps) - len(values) + len(kernel) - 1:]

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for key, label in (("coverage", "coverage"), ("auc", "AUC")):
        y, x = smooth(key)
        axes[0].plot(x, 100 * y, label=f"{label} (train episodes)")
    for label, value in (baseline or {}).items():
        axes[0].axhline(100 * value, ls="--", c="gray", lw=1)
        axes[0].text(0, 100 * value, f" {label}", va="bottom", fontsize=8, color="gray")
    axes[0].set_xlabel("environment steps")
    axes[0].set_ylabel("%")
    axes[0].legend(loc="lower right", fontsize=8)
    axes[0].grid(alpha=0.3)
    for key, label in (("collision", "collision rate"), ("success", "success rate")):
        y, x = smooth(key)
        axes[1].plot(x, 100 * y, label=label)
    axes[1].set_xlabel("environment steps")
    axes[1].set_ylabel("% of episodes")
    axes[1].legend(fontsize=8)
    axes[1].grid(alpha=0.3)
    fig.suptitle(title or f"PPO training ({len(rows)} episodes, moving average over {window})", fontsize=10)
    fig.tight_layout()
    from gleam_ms.core.figures import save_figure

    return save_figure(fig, png_path, dpi=120)


if __name__ == "__main__":  # python -m gleam_ms.rl.callbacks runs/x/episodes.csv docs/img/learning_curve.png
    import sys
    print(plot_learning_curve(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:4])))
