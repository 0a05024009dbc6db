"""Running a study: the missing runs of a `SweepSpec`, on Dask or in this process.

`run_sweep` skips every run whose content hash already succeeded in the output directory,
checks the solvers where the runs execute, runs the rest (`execute_tasks`) and appends their
rows to the directory's `ResultStore` as they finish; an interrupt (Ctrl-C, SIGTERM) merges
what finished before it propagates.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import sys
import time
import uuid
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vompc_edu import checks
from vompc_edu.checks import one_line

from .spec import SweepSpec
from .store import ResultStore
from .task import failed_row, package_version, run_task, worker_info

__all__ = ["CONNECT_TIMEOUT", "SweepSummary", "execute_tasks", "run_sweep"]

CONNECT_TIMEOUT = 60.0
"""Seconds to reach an existing scheduler and for its workers to join."""


class _Writer:
    """Buffers finished rows and appends them to the store by count or by age."""

    def __init__(self, store: ResultStore, rows: int, seconds: float) -> None:
        self.store, self.rows, self.seconds = store, max(1, int(rows)), float(seconds)
        self.buffer: list[dict] = []
        self.last = time.monotonic()
        self.failed = 0
        self.written = 0

    def add(self, row: dict) -> None:
        self.buffer.append(row)
        self.failed += row.get("status") != "ok"
        if len(self.buffer) >= self.rows or time.monotonic() - self.last >= self.seconds:
            self.flush()

    def flush(self) -> None:
        if self.buffer:
            self.store.append(self.buffer)
            self.written += len(self.buffer)
            self.buffer = []
        self.last = time.monotonic()


def execute_tasks(
    tasks: Sequence[Mapping[str, Any]],
    store: ResultStore,
    client=None,
    *,
    progress: bool = True,
    description: str = "sweep",
    flush_rows: int = 50,
    flush_seconds: float = 5.0,
) -> tuple[int, int]:
    """Run `tasks` (on a `distributed.Client`, or one by one here when `client` is None).

    Rows are appended to `store` as they finish, at least every `flush_rows` rows or
    `flush_seconds` [s]; on an interrupt the finished rows are written before it propagates.
    A task whose future errors (a worker lost, say) is recorded as failed with that error.

    Returns
    -------
    tuple of int
        `(rows written, of which failed)`.
    """
    from tqdm import tqdm

    writer = _Writer(store, flush_rows, flush_seconds)
    bar = tqdm(
        total=len(tasks),
        desc=description,
        unit="run",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
    )
    futures: list = []
    try:
        if client is None:
            for task in tasks:
                writer.add(run_task(task))
                bar.update(1)
                bar.set_postfix(failed=writer.failed)
        elif tasks:
            from distributed import as_completed

            token = uuid.uuid4().hex[:8]
            keys = [f"vompc-run-{t['hash'][:16]}-{token}" for t in tasks]
            by_key = dict(zip(keys, tasks, strict=True))
            futures = client.map(run_task, list(tasks), key=keys, pure=False)
            for future in as_completed(futures):
                try:
                    row = future.result()
                except Exception as exc:  # the task never returned: still a row
                    row = failed_row(by_key[future.key], exc)
                writer.add(row)
                future.release()
                bar.update(1)
                bar.set_postfix(failed=writer.failed)
    finally:
        writer.flush()
        bar.close()
        if futures and client is not None:
            with contextlib.suppress(Exception):
                client.cancel([f for f in futures if not f.done()])
    return writer.written, writer.failed


@contextlib.contextmanager
def _dask_client(scheduler: str | None, workers: int | None, timeout: float) -> Iterator[Any]:
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{timeout}s")
        except (OSError, TimeoutError) as exc:
            raise ConnectionError(
                f"cannot reach the Dask scheduler at {scheduler}: {one_line(exc)}"
            ) from None
        try:
            try:
                client.wait_for_workers(max(1, workers or 1), timeout=timeout)
            except TimeoutError:
                raise ConnectionError(
                    f"fewer than {max(1, workers or 1)} workers joined the scheduler at "
                    f"{scheduler} within {timeout:g} s"
                ) from None
            yield client
        finally:
            client.close()
        return
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        host="127.0.0.1",
    )
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


@dataclass(frozen=True)
class SweepSummary:
    """What one invocation of `run_sweep` did."""

    directory: Path
    results: Path
    total: int
    """Runs in the study."""
    skipped: int
    """Runs already present (succeeded) and not repeated."""
    ran: int
    """Runs executed now."""
    failed: int
    """Of those, runs that failed."""
    remaining: int
    """Runs of the study without a succeeded row (failed ones, and any beyond a `limit`)."""
    wall_time: float
    """[s] from start to the consolidated table."""
    extra: int
    """Rows in the table that no run of this study describes (from an earlier version of
    it); they are kept."""
    workers: int
    scheduler: str


def _default_workers(n_tasks: int) -> int:
    return max(1, min(os.cpu_count() or 1, n_tasks))


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike[str],
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    limit: int | None = None,
    fmt: str | None = None,
    flush_rows: int = 50,
    flush_seconds: float = 5.0,
    connect_timeout: float | None = None,
) -> SweepSummary:
    """Run every missing run of `spec` and write the table into `out_dir`.

    Parameters
    ----------
    spec
        The study.
    out_dir
        Output directory (created): `results.parquet` or `.csv`, `spec.toml` (the study),
        `base_scenario.toml` (its base scenario with every setting), `sweep.json` (history).
    scheduler
        Address of a running Dask scheduler (`tcp://host:8786`); None starts a
        `LocalCluster` on this machine and stops it at the end.
    workers
        Local cluster: number of worker processes (default: CPUs, at most the runs).
        Existing cluster: wait until this many workers have joined. `0` runs everything
        one by one in this process, without Dask (for debugging).
    progress
        Show a progress bar on standard error.
    limit
        Run at most this many of the missing runs.
    fmt
        `"parquet"` or `"csv"`; the study's `format` by default.
    flush_rows, flush_seconds
        Append finished rows to disk at least this often.
    connect_timeout
        [s] to reach an existing scheduler and its workers (`CONNECT_TIMEOUT` if None).
    """
    t0 = time.perf_counter()
    if connect_timeout is None:
        connect_timeout = CONNECT_TIMEOUT
    if workers is not None:
        checks.integer(workers, "workers", minimum=0)
    if limit is not None:
        checks.integer(limit, "limit", minimum=0)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    store = ResultStore(out, fmt or spec.format)
    existing = store.consolidate()
    done = set(existing.loc[existing["status"] == "ok", "hash"].tolist())
    tasks = spec.tasks()
    pending = [t for t in tasks if t["hash"] not in done]
    skipped = len(tasks) - len(pending)
    if limit is not None:
        pending = pending[: int(limit)]
    (out / "spec.toml").write_text(spec.text or "", encoding="utf-8")
    (out / "base_scenario.toml").write_text(spec.base.to_toml(), encoding="utf-8")
    mode = "in-process" if workers == 0 else (scheduler or "local")
    n_workers = 0
    ran = failed = 0
    if pending:
        with _sigterm_as_interrupt(), _consolidate_on_interrupt(store):
            n_workers, ran, failed = _run_pending(
                spec,
                pending,
                store,
                scheduler,
                workers,
                progress,
                flush_rows,
                flush_seconds,
                connect_timeout,
            )
    table = store.consolidate()
    ok = set(table.loc[table["status"] == "ok", "hash"].tolist())
    remaining = sum(1 for t in tasks if t["hash"] not in ok)
    extra = len(set(table["hash"]) - {t["hash"] for t in tasks})
    wall = time.perf_counter() - t0
    summary = SweepSummary(
        out, store.path, len(tasks), skipped, ran, failed, remaining, wall, extra, n_workers, mode
    )
    _append_history(out / "sweep.json", spec, summary)
    return summary


def _run_pending(
    spec: SweepSpec,
    pending: list[dict],
    store: ResultStore,
    scheduler: str | None,
    workers: int | None,
    progress: bool,
    flush_rows: int,
    flush_seconds: float,
    connect_timeout: float,
) -> tuple[int, int, int]:
    """Check the solvers where the runs execute, then run; `(workers, ran, failed)`."""

    def execute(client) -> tuple[int, int]:
        return execute_tasks(
            pending,
            store,
            client,
            progress=progress,
            description=spec.name,
            flush_rows=flush_rows,
            flush_seconds=flush_seconds,
        )

    if workers == 0:
        spec.check_solvers(worker_info()["solvers"])
        return (0, *execute(None))
    n = workers if (workers or scheduler) else _default_workers(len(pending))
    with _dask_client(scheduler, n, connect_timeout) as client:
        info = client.submit(worker_info, pure=False).result()
        spec.check_solvers(info["solvers"])
        if info["version"] != package_version():
            print(
                f"vompc: warning: workers run vompc-edu {info['version']}, "
                f"this process {package_version()}",
                file=sys.stderr,
            )
        n_workers = len(client.scheduler_info().get("workers", {}))
        return (n_workers, *execute(client))


@contextlib.contextmanager
def _consolidate_on_interrupt(store: ResultStore) -> Iterator[None]:
    """After Ctrl-C, merge what finished into the results table before giving up."""
    try:
        yield
    except KeyboardInterrupt:
        with contextlib.suppress(Exception):
            store.consolidate()
        raise


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM like Ctrl-C, so finished rows are written before the process ends."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _append_history(path: Path, spec: SweepSpec, s: SweepSummary) -> None:
    try:
        data = json.loads(path.read_text("utf-8")) if path.exists() else {}
    except (OSError, ValueError):
        data = {}
    history = data.get("history", []) if isinstance(data, dict) else []
    history.append(
        {
            "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "total": s.total,
            "skipped": s.skipped,
            "ran": s.ran,
            "failed": s.failed,
            "wall_time": round(s.wall_time, 3),
            "workers": s.workers,
            "scheduler": s.scheduler,
            "host": socket.gethostname(),
            "version": package_version(),
        }
    )
    data = {
        "study": spec.name,
        "description": spec.description,
        "runs": spec.n_runs,
        "results": s.results.name,
        "history": history,
    }
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
