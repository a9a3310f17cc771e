"""``python -m gleam_ms.replay``: ManiSkill's own ``replay_trajectory`` for ``GLEAM-Explore-v0`` recordings.

    python -m gleam_ms.replay --traj-path runs/rec/TRAJ.h5 -o depth --save-traj --save-video

takes every flag of ``python -m mani_skill.trajectory.replay_trajectory`` (``--help`` lists them) and hands
over to it after three things the tool cannot do for this task:

- it registers ``GLEAM-Explore-v0`` (the tool imports no package of ours);
- it replays into ``--replay-dir`` (default: ``replay/`` beside the recording), where it links the recording,
  so the replay's video and converted trajectory never overwrite the recorded ``0.mp4`` (the tool writes
  beside the file it reads);
- it keeps episodes that did not reach the task's success (``--allow-failure``): the tool's check is the
  task's success flag, coverage >= 90 %, which most exploration episodes that end at the time limit never
  reach although their replay is exact. Pass ``--no-allow-failure`` for the tool's own rule.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Optional, Sequence

__all__ = ["check_recording", "main", "replay_folder"]


def check_recording(traj_path: Path, meta: Path) -> None:
    """ValueError (one line) unless ``traj_path`` is an HDF5 file of trajectories (``traj_0``, ...) and ``meta``
    its JSON: ManiSkill's tool would fail with a traceback deep inside h5py or json."""
    import json

    import h5py

    try:
        with h5py.File(traj_path, "r") as f:
            names = list(f.keys())
    except OSError as err:
        raise ValueError(f"{traj_path} is not an HDF5 trajectory file ({str(err).splitlines()[0]}); replay a "
                         "traj.h5 written by RecordEpisode(save_trajectory=True)") from None
    if not any(name.startswith("traj_") for name in names):
        raise ValueError(f"{traj_path} holds no trajectories (traj_0, traj_1, ...): it is not a RecordEpisode file")
    try:
        json.loads(meta.read_text())
    except ValueError as err:
        raise ValueError(f"{meta} is not JSON ({err}): the recording's metadata is damaged") from None


def replay_folder(traj_path: Path, replay_dir: Optional[Path]) -> Path:
    """Link the recording ``traj_path`` (.h5 and its .json) into ``replay_dir`` and return the link to the .h5."""
    traj_path = Path(traj_path).resolve()
    meta = traj_path.with_suffix(".json")
    if not traj_path.is_file() or not meta.is_file():
        raise FileNotFoundError(f"no recording {traj_path} with its {meta.name}; record one with "
                                "RecordEpisode(save_trajectory=True)")
    check_recording(traj_path, meta)
    folder = Path(replay_dir) if replay_dir is not None else traj_path.parent / "replay"
    if folder.resolve() == traj_path.parent:
        raise ValueError(f"--replay-dir {folder} is the recording's own folder: the replay would overwrite its video")
    folder.mkdir(parents=True, exist_ok=True)
    for source in (traj_path, meta):
        link = folder / source.name
        if link.exists() and not link.is_symlink():  # a file of the user's, not a link this tool made
            raise FileExistsError(f"{link} is a file, not the link to the recording this tool makes there: move it "
                                  "or pass another --replay-dir")
        if link.is_symlink():
            link.unlink()
        link.symlink_to(source)
    return folder / traj_path.name


def main(argv: Optional[Sequence[str]] = None) -> int:
    from mani_skill.trajectory import replay_trajectory

    import gleam_ms  # noqa: F401  (registers GLEAM-Explore-v0)

    ours = argparse.ArgumentParser(add_help=False)
    ours.add_argument("--replay-dir", type=Path, default=None)
    ours.add_argument("--no-allow-failure", action="store_true")
    own, rest = ours.parse_known_args(list(sys.argv[1:] if argv is None else argv))
    if "-h" in rest or "--help" in rest:
        print(__doc__.strip() + "\n\n--replay-dir DIR    where the replay writes (default: replay/ beside the "
              "recording)\n--no-allow-failure  keep only episodes that reach the task's success\n")
    args = replay_trajectory.parse_args(rest)
    args.traj_path = str(replay_folder(Path(os.path.expanduser(args.traj_path)), own.replay_dir))
    args.allow_failure = args.allow_failure or not own.no_allow_failure
    replay_trajectory.main(args)
    return 0


if __name__ == "__main__":
    from gleam_ms.cli_errors import run_cli

    sys.exit(run_cli(main))
