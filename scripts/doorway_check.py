"""Does a policy leave its start room? The doorway homes of the tests, evaluated under the paper's protocol.

    python scripts/doorway_check.py --policy runs/bc/imitation/round_003.zip [--policy fbe] [--episodes 3]

The meshes are those of ``tests/doorway_meshes.py``: a corridor and four rooms behind doorways of 0.5 to 0.9 m clear
width with door frames and open leaves, straight and turned 27 degrees off the map grid, and a ceiling-less house
with window openings and an open side to a yard. They stand in for the real homes whose tight doorways kept a greedy
GLEAM in its start room. Each policy runs ``gleam_ms.evaluate`` on the same starts (drawn by the first policy) into
``<out>/<policy name>``, and the combined table is printed (``--compare``).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from doorway_meshes import doorway_row, open_house, write  # noqa: E402


def build_meshes(folder: Path) -> list[str]:
    """Write the three doorway homes into ``folder``; return their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = [write(doorway_row(angle)[0], folder, f"doorways_{int(angle)}") for angle in (0.0, 27.0)]
    return paths + [write(open_house(), folder, "open_house")]


def folder_name(policy: str) -> str:
    """A result folder's name for ``policy`` (a baseline name or a checkpoint path)."""
    path = Path(policy)
    return "_".join(path.with_suffix("").parts[-3:]).replace(".", "_") if path.suffix else policy


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", action="append", required=True,
                        help="a policy for gleam_ms.evaluate --policy (repeatable; the first draws the starts)")
    parser.add_argument("--episodes", type=int, default=3, help="episodes per home")
    parser.add_argument("--out", type=Path, default=Path("results/doorways"))
    parser.add_argument("--workers", type=int, default=1)
    args = parser.parse_args()
    scenes = ",".join(build_meshes(args.out / "meshes"))
    folders = []
    for k, policy in enumerate(args.policy):
        out = args.out / folder_name(policy)
        command = [sys.executable, "-m", "gleam_ms.evaluate", "--policy", policy, "--scenes", scenes,
                   "--episodes-per-scene", str(args.episodes), "--protocol", "paper", "--workers", str(args.workers),
                   "--no-progress", "--out", str(out)]
        if policy.endswith(".zip"):
            command += ["--trust-checkpoint", "--control-mode", "goal_cell"]
        if k:
            command += ["--starts", str(folders[0] / "starts.json")]
        rc = subprocess.run(command).returncode
        if rc:  # the evaluator has said what was wrong, in one line
            return rc
        folders.append(out)
    return subprocess.run([sys.executable, "-m", "gleam_ms.evaluate", "--compare", *map(str, folders)]).returncode


if __name__ == "__main__":
    sys.exit(main())
