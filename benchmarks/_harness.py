"""Benchmark helpers: median timing and the rows `make bench` prints.

A benchmark module ``benchmarks/bench_<area>.py`` defines ``run() -> list[Row]``. Every
figure is measured in the same run as its baseline, so a noisy machine shifts both.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass


@dataclass
class Row:
    area: str
    what: str
    value: float
    unit: str
    baseline: str = ""
    target: str = ""
    verdict: str = ""


def pin_one_core() -> None:
    """Run on one core, as the issues ask (best effort: Linux only)."""
    try:
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    except (AttributeError, OSError):
        pass


def per_call(fn: Callable[[], object], *, number: int = 2000, repeat: int = 7,
             clock: Callable[[], float] = time.perf_counter) -> float:
    """Median over ``repeat`` runs of the mean time of one call, in seconds.

    ``clock`` is wall time by default; ``time.thread_time`` gives the CPU time of this
    thread instead, which leaves out the time the thread waited for a core (on a shared,
    loaded machine that is most of the wall time of a microsecond call).
    """
    fn()  # warm up (compile, caches)
    times = []
    for _ in range(repeat):
        t0 = clock()
        for _ in range(number):
            fn()
        times.append((clock() - t0) / number)
    return statistics.median(times)


def once(fn: Callable[[], object], *, repeat: int = 3) -> float:
    """Median wall time of ``repeat`` whole runs of ``fn``, in seconds."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def verdict(value: float, limit: float, *, higher_is_better: bool = False) -> str:
    ok = value >= limit if higher_is_better else value <= limit
    return "meets" if ok else "MISSES"
