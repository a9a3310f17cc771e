"""What torch's bool paths cost on this CPU, against the same-dtype forms in ``gleam_ms.ops.masks``.

    python benchmarks/bench_masks.py [--map 602] [--repeats 100]

Prints one table: for each mask operation the step runs on whole maps, the plain torch op and the form the
package uses, in milliseconds (mean of ``--repeats`` calls, one torch thread) on a ``--map`` x ``--map`` map of
uint8 codes (the 60 m floor is 602 x 602 cells), with a check that both give the same result.
"""

from __future__ import annotations

import argparse
import platform

import torch

from gleam_ms.ops import masks
from timing import mean_call_seconds  # benchmarks/timing.py (the script's own folder is on sys.path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--map", type=int, default=602, help="map side in cells")
    parser.add_argument("--repeats", type=int, default=100)
    args = parser.parse_args()
    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    side = args.map
    codes = torch.randint(0, 3, (1, side, side), generator=g, dtype=torch.uint8)
    mask = torch.rand(1, side, side, generator=g) < 0.3
    log_odds = torch.randn(1, side, side, generator=g)
    per_env = torch.ones(1, dtype=torch.bool)
    rows = [
        ("codes == value", lambda: codes == 1, lambda: masks.code_equals(codes, 1)),
        ("torch.where(mask, value, codes)", lambda: torch.where(mask, 2, codes),
         lambda: masks.set_codes_where(mask, 2, codes)),
        ("mask & env_mask[:, None, None]", lambda: mask & per_env[:, None, None],
         lambda: masks.and_per_env(mask, per_env)),
        ("mask.to(float32)", lambda: mask.to(torch.float32), lambda: masks.as_float(mask)),
        ("bool(mask.any())", lambda: bool(mask.any()), lambda: masks.any_true(mask)),
        ("torch.nonzero(mask.view(-1))", lambda: torch.nonzero(mask.view(-1))[:, 0], lambda: masks.flat_nonzero(mask)),
        ("log_odds < t (to bool; to float32)", lambda: log_odds < 0.2,
         lambda: torch.lt(log_odds, 0.2, out=torch.empty_like(log_odds))),
    ]
    print(f"# bool masks on a {side} x {side} map, one torch thread; {platform.processor() or platform.machine()}, "
          f"torch {torch.__version__}")
    print("| op | plain torch, ms | gleam_ms.ops.masks form, ms | plain / form | same result |")
    print("|---|---|---|---|---|")
    for name, plain, form in rows:
        a, b = plain(), form()  # (the float comparison's form gives 0/1 floats: compared as bool)
        same = bool(torch.equal(torch.as_tensor(a), torch.as_tensor(b).to(torch.as_tensor(a).dtype)))
        t_plain, t_form = (1000.0 * mean_call_seconds(f, args.repeats) for f in (plain, form))
        print(f"| {name} | {t_plain:.3f} | {t_form:.3f} | {t_plain / t_form:.1f} | {'yes' if same else 'no'} |")


if __name__ == "__main__":
    main()
