"""The imitation stage of ``examples/train_ppo.py``: rounds of oracle demonstrations and behaviour cloning.

Round 0 clones the privileged oracle's own episodes; round ``r > 0`` is a DAgger round in which the student flies
with probability ``1 - max(0.5 ** r, floor)`` and the oracle labels every state. All rounds' labels are kept
(``demos.npz``) and the student is cloned on all of them after each round. Everything a round produces is written
atomically to the stage's folder:

- ``demos.npz``: the aggregated demonstrations;
- ``round_NNN.zip``: the model after the round (a resumable checkpoint; ``--resume <out>/imitation`` continues from
  the last one and the rounds still to do);
- ``state.json``: the rounds done, each epoch's loss, the demonstrations and BC samples per second;
- ``bc_loss.png``: the loss curve;
- TensorBoard scalars under ``<out>/tb/imitation`` (``imitation/bc_loss``, ``imitation/demonstrations``).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any, Sequence

import gymnasium as gym

from gleam_ms.core.atomic import atomic_path
from gleam_ms.rl.checkpoints import save_checkpoint
from gleam_ms.rl.imitation import Demonstrations, behaviour_clone, collect_demonstrations

__all__ = ["imitate", "dagger_beta"]

log = logging.getLogger(__name__)


def dagger_beta(round_index: int, floor: float = 0.0) -> float:
    """Probability that round ``round_index``'s steps fly the oracle's goal (1 in round 0, then halving, never
    below ``floor``)."""
    return max(0.5 ** round_index, float(floor))


def imitate(model: Any, args: dict, scenes: Sequence[str], env_kwargs: dict, folder: Path) -> dict:
    """Run the imitation rounds ``args`` asks for (``imitation_rounds``, ``imitation_episodes``,
    ``imitation_epochs``, ``imitation_learning_rate``, ``imitation_beta_floor``, ``batch_size``, ``seed``) on
    ``model`` (an SB3 PPO with the cell head); rounds already in ``folder`` are skipped. Returns the stage's
    state."""
    import gleam_ms  # noqa: F401 - registers the task
    from gleam_ms.policies.oracle import OraclePolicy
    from gleam_ms.policies.sb3_policy import SB3Policy

    folder = Path(folder)
    state = _read_state(folder)
    demos_path = folder / "demos.npz"
    demos = Demonstrations.load(demos_path) if demos_path.exists() and state["rounds_done"] else Demonstrations()
    if state["rounds_done"] >= args["imitation_rounds"]:
        return state
    kwargs = dict(obs_mode="state_dict", render_backend="cpu", sim_backend="physx_cpu")
    env = gym.make("GLEAM-Explore-v0", scenes=list(scenes), **{**kwargs, **env_kwargs, "num_envs": 1})
    writer = _tensorboard(folder.parent / "tb" / "imitation")
    teacher = OraclePolicy(teaches_goal_cell=True, seed=args["seed"])
    student = SB3Policy(model, deterministic=False, name="student", seed=args["seed"])
    try:
        for r in range(state["rounds_done"], args["imitation_rounds"]):
            start = time.time()
            beta = dagger_beta(r, args["imitation_beta_floor"])
            round_demos = collect_demonstrations(env, teacher, student if beta < 1 else None,
                                                 episodes=args["imitation_episodes"], beta=beta,
                                                 seed=args["seed"] + 1000 * r)
            collected = time.time()
            demos.extend(round_demos)
            demos.save(demos_path)
            losses = behaviour_clone(model, demos, epochs=args["imitation_epochs"], batch_size=args["batch_size"],
                                     seed=args["seed"] + r, learning_rate=args["imitation_learning_rate"])
            cloned = time.time()
            state["rounds_done"] = r + 1
            state["rounds"].append(dict(beta=beta, new_states=len(round_demos), demonstrations=len(demos),
                                        losses=losses, collect_s=round(collected - start, 1),
                                        bc_samples_per_s=round(len(demos) * len(losses) / max(cloned - collected,
                                                                                               1e-9), 1)))
            save_checkpoint(model, folder, args, name=f"round_{r:03d}", extra=dict(imitation_round=r))
            _write_state(folder, state)
            for epoch, loss in enumerate(losses):
                writer.add_scalar("imitation/bc_loss", loss, sum(len(x["losses"]) for x in state["rounds"][:-1]) + epoch)
            writer.add_scalar("imitation/demonstrations", len(demos), r)
            writer.flush()
            _plot_losses(state, folder / "bc_loss.png")
            log.info("imitation round %d: beta %.2f, %d states (%d new), loss %.3f -> %.3f", r, beta, len(demos),
                     len(round_demos), losses[0], losses[-1])
    finally:
        writer.close()
        env.close()
    return state


def _read_state(folder: Path) -> dict:
    path = folder / "state.json"
    if not path.exists():
        return dict(rounds_done=0, rounds=[])
    return json.loads(path.read_text())


def _write_state(folder: Path, state: dict) -> None:
    with atomic_path(folder / "state.json") as tmp:
        tmp.write_text(json.dumps(state, indent=2))


def _tensorboard(path: Path):
    from torch.utils.tensorboard import SummaryWriter

    return SummaryWriter(str(path))


def _plot_losses(state: dict, path: Path) -> None:
    """The BC loss of every epoch, rounds marked, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    epoch = 0
    for r, entry in enumerate(state["rounds"]):
        xs = list(range(epoch, epoch + len(entry["losses"])))
        ax.plot(xs, entry["losses"], "-o", ms=3, label=f"round {r} (beta {entry['beta']:.2f}, "
                                                     f"{entry['demonstrations']} states)")
        epoch += len(entry["losses"])
    ax.set_xlabel("epoch")
    ax.set_ylabel("BC loss (NLL of the oracle's cell)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
