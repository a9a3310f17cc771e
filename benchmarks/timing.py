"""Timing helpers the benchmark scripts share (run them from the repository root: ``python benchmarks/<name>.py``)."""

from __future__ import annotations

import statistics
import time
from typing import Callable


class Timer:
    """Collects wall and process-CPU durations of repeated blocks (``with timer: ...``)."""

    def __init__(self) -> None:
        self.wall: list[float] = []
        self.cpu: list[float] = []

    def __enter__(self) -> "Timer":
        self._w, self._c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall.append(time.perf_counter() - self._w)
        self.cpu.append(time.process_time() - self._c)

    def median_ms(self, which: str) -> float:
        """Median of ``"wall"`` or ``"cpu"``, milliseconds."""
        return 1000.0 * statistics.median(getattr(self, which))


def mean_call_seconds(fn: Callable[[], object], repeats: int) -> float:
    """Mean wall time of one call of ``fn`` over ``repeats`` calls, after one warm-up call, in seconds."""
    fn()
    start = time.perf_counter()
    for _ in range(repeats):
        fn()
    return (time.perf_counter() - start) / repeats
