"""Round-robin timing of several paths on the same instants, and plain-text tables.

The machine is shared: load that comes and goes must hit every path alike. So the paths
take turns on each instant (the first path rotates from instant to instant), garbage
collection is off inside the timed region and run between instants, every path does one
untimed pass first (warm-up: imports, compilation, caches, warm starts), and the summary
statistics are medians and 90th percentiles of many repetitions. Ratios are given both as
a ratio of medians and as the median of per-round ratios (each path against the fastest
on the same instant in the same round), the latter being insensitive to slow drifts of
the machine's load. Each step is also timed in process CPU time (`time.process_time`,
BLAS pinned to one thread): time spent waiting for a core while other jobs run is not
counted there, so CPU-time ratios are the load-robust cross-check of the wall-time ones.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["PathTiming", "fmt_time", "markdown_table", "round_robin"]


@dataclass
class PathTiming:
    """Samples of one path: `times[r, i]` [s] of repetition `r` on instant `i`."""

    name: str
    includes: str
    group: str
    times: np.ndarray
    cpu: np.ndarray
    """`cpu[r, i]` [s]: process CPU time of the same step (`time.process_time`)."""
    inputs: np.ndarray
    """`(reps, n_instants, nu)` first inputs returned (NaN where the step failed)."""
    errors: list[str] = field(default_factory=list)
    failures: int = 0
    """Timed steps that raised (no input)."""

    @property
    def samples(self) -> int:
        """Timed steps."""
        return int(np.count_nonzero(np.isfinite(self.times)))

    @property
    def median(self) -> float:
        """Median over all samples [s]."""
        t = self.times[np.isfinite(self.times)]
        return float(np.median(t)) if t.size else math.nan

    @property
    def cpu_median(self) -> float:
        """Median process CPU time over all samples [s]."""
        t = self.cpu[np.isfinite(self.cpu)]
        return float(np.median(t)) if t.size else math.nan

    @property
    def p90(self) -> float:
        """90th percentile over all samples [s]."""
        t = self.times[np.isfinite(self.times)]
        return float(np.percentile(t, 90)) if t.size else math.nan

    def agreement(self, references: np.ndarray) -> float:
        """Largest `|u0 - u0_ref|` [N] over the timed steps (inf if any of them failed)."""
        timed = np.isfinite(self.times)
        got = self.inputs[timed]
        if not np.all(np.isfinite(got)):
            return math.inf
        ref = np.broadcast_to(references[None], self.inputs.shape)[timed]
        return float(np.max(np.abs(got - ref))) if got.size else math.nan


def round_robin(
    paths: Sequence,
    instants: Sequence,
    reps: int,
    warmup: int = 1,
    time_budget: float | None = None,
) -> dict[str, PathTiming]:
    """Time `path.step(instant)` for every path and instant, `reps` times, interleaved.

    `path.prepare(instant)` runs untimed just before each timed step. A path with a
    `reps_limit` attribute is timed in its first `reps_limit` repetitions only, one with
    `every = k` on every k-th instant only (for slow peers). With `time_budget` [s],
    repetitions stop early (after at least one) once the budget is spent.
    """
    n = len(instants)
    nu = instants[0].structure.nu
    times = {p.name: np.full((reps, n), np.nan) for p in paths}
    cpu = {p.name: np.full((reps, n), np.nan) for p in paths}
    inputs = {p.name: np.full((reps, n, nu), np.nan) for p in paths}
    errors: dict[str, list[str]] = {p.name: [] for p in paths}
    failures = dict.fromkeys(times, 0)
    start = time.perf_counter()
    done = reps
    gc_was_enabled = gc.isenabled()
    # one collection before the warm-up pass, none during the run: a full collection walks
    # every object, flushes the CPU caches and returns freed memory, costs that the steps
    # after it pay for several instants and a control loop never does (collecting before
    # every instant made the library's one-QP step 2.1x dearer and the DAQP floor 1.4x; once
    # per repetition, 1.3x and 1.02x)
    gc.collect()
    gc.disable()
    try:
        for r in range(-warmup, reps):
            for i, inst in enumerate(instants):
                shift = ((r + warmup) * n + i) % len(paths)
                order = list(paths[shift:]) + list(paths[:shift])
                for p in order:
                    limit = getattr(p, "reps_limit", None)
                    if r >= 0 and limit is not None and r >= limit:
                        continue
                    if i % getattr(p, "every", 1):
                        continue
                    if hasattr(p, "recording"):
                        p.recording = r >= 0
                    p.prepare(inst)
                    c0 = time.process_time()
                    t0 = time.perf_counter()
                    try:
                        u = p.step(inst)
                    except Exception as exc:  # a failed step is a result, not a crash
                        elapsed = time.perf_counter() - t0
                        used = time.process_time() - c0
                        failures[p.name] += r >= 0
                        if len(errors[p.name]) < 5:
                            errors[p.name].append(f"{inst.label}: {type(exc).__name__}: {exc}")
                        u = None
                    else:
                        elapsed = time.perf_counter() - t0
                        used = time.process_time() - c0
                    if r >= 0:
                        # a failed step still cost its time; its input stays NaN
                        times[p.name][r, i] = elapsed
                        cpu[p.name][r, i] = used
                        if u is not None:
                            inputs[p.name][r, i] = u
            if r >= 0 and time_budget is not None and time.perf_counter() - start > time_budget:
                done = r + 1
                break
    finally:
        if gc_was_enabled:
            gc.enable()
        else:
            gc.disable()
    return {
        p.name: PathTiming(
            p.name,
            p.includes,
            p.group,
            times[p.name][:done],
            cpu[p.name][:done],
            inputs[p.name][:done],
            errors[p.name],
            failures[p.name],
        )
        for p in paths
    }


def paired_ratio(a: PathTiming, b: PathTiming, cpu: bool = False) -> float:
    """Median over rounds of `a / b` on the same instant and repetition."""
    ratio = a.cpu / b.cpu if cpu else a.times / b.times
    ratio = ratio[np.isfinite(ratio)]
    return float(np.median(ratio)) if ratio.size else math.nan


def fmt_time(seconds: float) -> str:
    """Seconds as a short string in us or ms."""
    if not math.isfinite(seconds):
        return "-"
    if seconds < 1e-3:
        return f"{seconds * 1e6:.0f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:.2f} ms"
    return f"{seconds:.2f} s"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A Markdown pipe table (also readable in a terminal)."""
    cells = [[str(c) for c in header]] + [[str(c) for c in row] for row in rows]
    width = [max(len(r[j]) for r in cells) for j in range(len(header))]
    lines = []
    for k, row in enumerate(cells):
        lines.append("| " + " | ".join(c.ljust(width[j]) for j, c in enumerate(row)) + " |")
        if k == 0:
            lines.append("|" + "|".join("-" * (w + 2) for w in width) + "|")
    return "\n".join(lines)
