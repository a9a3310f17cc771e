"""Evaluate an exploration policy on GLEAM-Explore-v0 (thin wrapper around ``python -m gleam_ms.evaluate``).

Examples::

    python examples/evaluate.py --policy fbe --scenes procthor:test --episodes-per-scene 10 --out results/fbe
    python examples/evaluate.py --policy runs/ppo/final.zip --starts results/fbe/starts.json --out results/ppo
    python examples/evaluate.py --compare results/random results/vacuum results/fbe

See docs/evaluation.md for the protocol and the result files.
"""

import sys

from gleam_ms.cli_errors import run_cli
from gleam_ms.evaluate import main

if __name__ == "__main__":
    sys.exit(run_cli(main))
