"""How much of a step's CPU time outside rendering is fixed per-step cost, and what torch's per-op cost is.

    python benchmarks/bench_step_overhead.py [--scene procthor-4-room:test:1] [--sizes 256,64] [--steps 60]

Four parts (one torch thread; step times are medians in CPU ms, op times means in microseconds):

1. **Step against image size.** The task's step on ``--scene`` with square depth cameras of each of ``--sizes``
   pixels a side: the whole step and the step's own render (``_render_rays``), each as process CPU time (all
   threads; lavapipe rasterises on worker threads) and as the main thread's time. The main thread's time outside
   the render that does not shrink with the image is the step's fixed cost: Python, ManiSkill and the torch calls
   on maps, rays and paths.
2. **torch calls per step**, by the file that makes them (counted with a ``TorchFunctionMode``).
3. **One op, torch against NumPy**, on 2,000 elements (the size of the step's ray and path arrays), microseconds,
   and whether ``torch.addcmul`` rounds once (a fused multiply-add) on this build. NumPy has no fused
   multiply-add, so where the step's floats come from ``addcmul`` a NumPy port cannot give the same bits.
4. **One stage, torch against NumPy (and numba).** The ray casting's cell keys (``OccupancyGrid._passed_cell_keys``,
   about 30 torch calls on a few hundred rays; integer-valued floats only, so a NumPy transcription gives the same
   keys) on the rays of the scene's own keyframes, checked equal: what porting a whole stage, Python lines included,
   gains. With numba installed (it is not a dependency of the package), also the same keys from one compiled loop.
"""

from __future__ import annotations

import argparse
import collections
import os
import platform
import statistics
import sys
import time
from typing import Callable

import numpy as np
import torch
from torch.overrides import TorchFunctionMode

from timing import mean_call_seconds  # benchmarks/timing.py (the script's own folder is on sys.path)


def _median_ms(values: list[float]) -> float:
    return 1000.0 * statistics.median(values)


def _make_env(scene: str, size: int):
    import gymnasium as gym

    import gleam_ms

    return gym.make(gleam_ms.ENV_ID, scenes=scene, render_backend="cpu", camera_width=size, camera_height=size,
                    max_episode_steps=10_000)


def _random_steps(env, steps: int, seed: int, each: Callable[[Callable[[], object]], None]) -> None:
    """``steps`` random goal_se2 steps after 10 warm-up steps; ``each(step)`` runs one of them."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)

    def step():
        out = env.step(rng.uniform(-0.5, 0.5, size=(3,)).astype(np.float32))
        if bool(out[2].any() or out[3].any()):
            env.reset()

    for _ in range(10):
        step()
    for _ in range(steps):
        each(step)


def step_against_image_size(scene: str, size: int, steps: int, seed: int) -> dict[str, float]:
    """Medians (ms) of the step and of its own render, process and main-thread CPU, at ``size``^2 images."""
    env = _make_env(scene, size)
    base = env.unwrapped
    times = {f"{part} {clock}": [] for part in ("step", "render") for clock in ("process", "thread")}
    measuring = False
    capture = base._render_rays

    def timed(part: str, fn: Callable[[], object]):
        p, t = time.process_time(), time.thread_time()
        out = fn()
        if measuring:
            times[f"{part} process"].append(time.process_time() - p)
            times[f"{part} thread"].append(time.thread_time() - t)
        return out

    base._render_rays = lambda: timed("render", capture)  # the step's own render, timed where the step calls it

    def each(step):
        nonlocal measuring
        measuring = True
        timed("step", step)
        measuring = False

    _random_steps(env, steps, seed, each)
    env.close()
    return {key: _median_ms(values) for key, values in times.items()}


def torch_calls_per_step(scene: str, steps: int, seed: int) -> collections.Counter:
    """Torch function and method calls per step (attribute reads aside), by the calling file (relative to the
    package or to site-packages)."""
    counts: collections.Counter = collections.Counter()

    class Count(TorchFunctionMode):
        def __torch_function__(self, func, types, args=(), kwargs=None):
            if getattr(func, "__name__", "") == "__get__":  # attribute reads (.shape, .device): not ops
                return func(*args, **(kwargs or {}))
            frame = sys._getframe(1)
            while frame is not None and f"{os.sep}torch{os.sep}" in frame.f_code.co_filename:
                frame = frame.f_back
            name = "?" if frame is None else frame.f_code.co_filename
            for marker, kept in (("site-packages" + os.sep, ""), ("gleam_ms" + os.sep, "gleam_ms/"),
                                 ("tasks" + os.sep, "tasks/")):
                if marker in name:
                    name = kept + name.rsplit(marker, 1)[1]
                    break
            counts[name] += 1
            return func(*args, **(kwargs or {}))

    env = _make_env(scene, 256)

    def each(step):
        with Count():
            step()

    _random_steps(env, steps, seed, each)
    env.close()
    return collections.Counter({k: v / steps for k, v in counts.items()})


def _mean_us(fn: Callable[[], object], repeats: int = 20_000) -> float:
    return 1e6 * mean_call_seconds(fn, repeats)


def per_op_table() -> list[tuple[str, float, float]]:
    """(op, torch us, NumPy us) on 2,000 float32 / int64 elements."""
    g = torch.Generator().manual_seed(0)
    a, b = torch.rand(2000, generator=g), torch.rand(2000, generator=g)
    index = torch.randint(0, 2000, (2000,), generator=g)
    an, bn, index_n = a.numpy(), b.numpy(), index.numpy()
    one = np.float32(1.0)
    return [
        ("a + b", _mean_us(lambda: a + b), _mean_us(lambda: an + bn)),
        ("a + 1.0", _mean_us(lambda: a + 1.0), _mean_us(lambda: an + one)),
        ("floor(a)", _mean_us(lambda: torch.floor(a)), _mean_us(lambda: np.floor(an))),
        ("a[index] (index_select / take)", _mean_us(lambda: a.index_select(0, index)),
         _mean_us(lambda: an.take(index_n))),
        ("a to int64", _mean_us(lambda: a.long()), _mean_us(lambda: an.astype(np.int64))),
        ("a[:100] (a view)", _mean_us(lambda: a[:100]), _mean_us(lambda: an[:100])),
    ]


def addcmul_rounding(n: int = 1_000_003) -> tuple[float, float]:
    """Fractions of random float32 triples where ``torch.addcmul(a, b, c)`` equals ``a + b * c`` rounded twice
    (NumPy) and where it equals the product and sum rounded once (float64 products are exact)."""
    g = torch.Generator().manual_seed(0)
    a, b, c = (torch.randn(n, generator=g) * 10 for _ in range(3))
    fused = torch.addcmul(a, b, c).numpy()
    an, bn, cn = a.numpy(), b.numpy(), c.numpy()
    twice = an + bn * cn
    once = (an.astype(np.float64) + bn.astype(np.float64) * cn.astype(np.float64)).astype(np.float32)
    return float((fused == twice).mean()), float((fused == once).mean())


def _passed_cell_keys_numpy(padded, end_keys: np.ndarray, passes_end: np.ndarray, sensor_cell: np.ndarray):
    """NumPy transcription of ``OccupancyGrid._passed_cell_keys`` (the same operations in the same order)."""
    row_stride = padded.W + 2
    env, rest = np.divmod(end_keys, (padded.H + 2) * row_stride)
    start = sensor_cell[env]
    delta = np.stack((rest // row_stride - 1, rest % row_stride - 1), axis=1) - start
    magnitude = np.abs(delta)
    minor_length, length = magnitude.min(1), magnitude.max(1)
    last = length - 1 + passes_end
    sign = np.sign(delta)
    row_step, col_step = sign[:, 0] * row_stride, sign[:, 1]
    row_major = magnitude[:, 0] >= magnitude[:, 1]
    major_step, minor_step = np.where(row_major, row_step, col_step), np.where(row_major, col_step, row_step)
    moves = last >= 0
    first = np.where(moves, padded.env_base.numpy()[env] + start[:, 0] * row_stride + start[:, 1], padded.size)
    dtype = np.float32 if padded.ray_dtype == torch.float32 else np.float64
    last = np.maximum(last, 0)
    k = np.minimum(np.arange(int(last.max()) + 1 if last.size else 1, dtype=dtype)[None], last.astype(dtype)[:, None])
    minor = length.astype(dtype)[:, None] + k * (2 * minor_length).astype(dtype)[:, None]
    minor = np.floor(minor / (2 * np.maximum(length, 1)).astype(dtype)[:, None])
    keys = first.astype(dtype)[:, None] + k * (major_step * moves).astype(dtype)[:, None]
    return (keys + minor * (minor_step * moves).astype(dtype)[:, None]).astype(np.int64)


def _compiled_passed_cell_keys():
    """``OccupancyGrid._passed_cell_keys`` as one numba loop over rays and steps (integer arithmetic: the float
    keys of the torch code are exact integers), or None without numba."""
    try:
        import numba
    except ImportError:
        return None

    @numba.njit(cache=False)
    def keys_of(end_keys, passes_end, sensor_cell, env_base, rows, row_stride, spare):
        n = end_keys.shape[0]
        last = np.empty(n, np.int64)
        for r in range(n):
            rest = end_keys[r] % (rows * row_stride)
            env = end_keys[r] // (rows * row_stride)
            di = rest // row_stride - 1 - sensor_cell[env, 0]
            dj = rest % row_stride - 1 - sensor_cell[env, 1]
            last[r] = max(abs(di), abs(dj)) - 1 + passes_end[r]
        steps = max(last.max(), 0) + 1 if n else 1
        out = np.empty((n, steps), np.int64)
        for r in range(n):
            env = end_keys[r] // (rows * row_stride)
            rest = end_keys[r] % (rows * row_stride)
            si, sj = sensor_cell[env, 0], sensor_cell[env, 1]
            di, dj = rest // row_stride - 1 - si, rest % row_stride - 1 - sj
            length, minor_length = max(abs(di), abs(dj)), min(abs(di), abs(dj))
            row_step, col_step = np.sign(di) * row_stride, np.sign(dj)
            major, minor_step = (row_step, col_step) if abs(di) >= abs(dj) else (col_step, row_step)
            moves = last[r] >= 0
            first = env_base[env] + si * row_stride + sj if moves else spare
            for step in range(steps):
                k = min(step, max(last[r], 0))
                minor = (length + k * 2 * minor_length) // (2 * max(length, 1))
                out[r, step] = first + (k * major + minor * minor_step if moves else 0)
        return out

    return keys_of


def stage_in_numpy(scene: str, seed: int, keyframes: int = 30, repeats: int = 10) -> dict[str, float]:
    """Median ms a keyframe of the ray casting's cell keys on the rays of ``scene``'s own keyframes: torch, the
    NumPy transcription and (with numba installed) a compiled loop, each checked to give torch's keys; and the
    number of keyframes."""
    from gleam_ms.ops.mapping import OccupancyGrid

    captured = []
    original = OccupancyGrid._passed_cell_keys

    def capture(grid, end_keys, passes_end, sensor_cell):
        captured.append((grid, end_keys.clone(), passes_end.clone(), sensor_cell.clone()))
        return original(grid, end_keys, passes_end, sensor_cell)

    OccupancyGrid._passed_cell_keys = capture
    try:
        env = _make_env(scene, 256)
        _random_steps(env, keyframes, seed, lambda step: step())
        env.close()
    finally:
        OccupancyGrid._passed_cell_keys = original
    ways = {"torch": lambda grid, *rays: original(grid, *rays).numpy(),
            "numpy": lambda grid, *rays: _passed_cell_keys_numpy(grid._padded, *(r.numpy() for r in rays))}
    compiled = _compiled_passed_cell_keys()
    if compiled is not None:
        def compiled_keys(grid, end_keys, passes_end, sensor_cell):
            padded = grid._padded
            return compiled(end_keys.numpy(), passes_end.numpy().astype(np.int64), sensor_cell.numpy(),
                            padded.env_base.numpy(), padded.H + 2, padded.W + 2, padded.size)

        ways["numba"] = compiled_keys
    for grid, *rays in captured:
        expected = ways["torch"](grid, *rays)
        for name, way in ways.items():
            if not np.array_equal(way(grid, *rays), expected):
                raise RuntimeError(f"the {name} cell keys differ from torch's")
    times: dict[str, list[float]] = {name: [] for name in ways}
    for _ in range(repeats):  # interleaved, so that a busy moment slows each alike
        for grid, *rays in captured:
            for name, way in ways.items():
                start = time.perf_counter()
                way(grid, *rays)
                times[name].append(time.perf_counter() - start)
    return {"keyframes": len(captured), **{name: _median_ms(t) for name, t in times.items()}}


def _camera_sides(text: str) -> list[int]:
    """``--sizes``: comma-separated positive camera sides in pixels."""
    try:
        sides = [int(part) for part in text.split(",")]
    except ValueError:
        sides = []
    if not sides or min(sides) < 1:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive integers such as 256,64, got {text!r}")
    return sides


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="procthor-4-room:test:1")
    parser.add_argument("--sizes", type=_camera_sides, default="256,64", help="comma-separated camera sides in pixels")
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.steps < 1:
        parser.error(f"--steps must be at least 1, got {args.steps}")
    torch.set_num_threads(1)
    load = os.getloadavg()[0]
    print(f"# {args.scene}: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, torch "
          f"{torch.__version__}, one torch thread, {args.steps} steps per row, load average {load:.1f} at the start")
    print()
    print("| images | step, process | render, process | full / render | step, main thread | render, main thread |"
          " outside render, main thread |")
    print("|---|---|---|---|---|---|---|")
    for size in args.sizes:
        r = step_against_image_size(args.scene, size, args.steps, args.seed)
        print(f"| 4 x {size}^2 | {r['step process']:.2f} | {r['render process']:.2f} | "
              f"{r['step process'] / r['render process']:.2f} | {r['step thread']:.2f} | {r['render thread']:.2f} | "
              f"{r['step thread'] - r['render thread']:.2f} |", flush=True)
    print()
    counts = torch_calls_per_step(args.scene, min(args.steps, 20), args.seed)
    print(f"torch calls per step: {sum(counts.values()):.0f}")
    print()
    print("| file | torch calls per step |")
    print("|---|---|")
    for name, per_step in counts.most_common(12):
        print(f"| {name} | {per_step:.0f} |")
    print()
    print("| op on 2,000 elements | torch, us | NumPy, us | torch / NumPy |")
    print("|---|---|---|---|")
    for name, t, n in per_op_table():
        print(f"| {name} | {t:.2f} | {n:.2f} | {t / n:.1f} |")
    twice, once = addcmul_rounding()
    print()
    print(f"torch.addcmul(a, b, c) on float32: equal to NumPy's a + b * c (two roundings) for {100 * twice:.1f} % of "
          f"random triples, to the fused multiply-add (one rounding) for {100 * once:.1f} %.")
    stage = stage_in_numpy(args.scene, args.seed)
    print()
    print(f"The ray casting's cell keys on {stage['keyframes']} keyframes' rays (equal keys), ms a keyframe (median): "
          f"torch {stage['torch']:.3f}, NumPy {stage['numpy']:.3f} (torch / NumPy {stage['torch'] / stage['numpy']:.2f})"
          + (f", numba {stage['numba']:.3f} (torch / numba {stage['torch'] / stage['numba']:.1f})." if "numba" in stage
             else "; `pip install numba` adds a compiled loop."))


if __name__ == "__main__":
    main()
