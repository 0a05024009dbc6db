"""The library work of the viewer: building a session's first step, and re-solving.

A `Job` is one call of the library (apply pending settings and solve every robot's step,
or build and solve the first step of another scenario). `JobRunner` runs it inline, or,
with a time limit, on one worker thread of a standard `ThreadPoolExecutor` so that the
viewer's tick waits at most the limit. A job carries the app's edit serial of the moment
it was made; the app drops a result whose serial is no longer current.
"""

from __future__ import annotations

import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

from vompc_edu.sim import Simulation
from vompc_edu.viewer.limits import Refused, check_scenario

__all__ = ["FirstStep", "Job", "JobRunner", "first_step", "short"]


def short(exc: BaseException, source: str | None = None) -> str:
    """One line of an exception's message, without a leading `source: `."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if source and text.startswith(f"{source}: "):
        text = text[len(source) + 2 :]
    return text


@dataclass(frozen=True)
class FirstStep:
    """A `Simulation` of a scenario with its first step solved, and that solve's wall time [s]."""

    sim: Simulation
    results: list
    elapsed: float


def first_step(scenario, controller: str, simulation: Simulation | None = None) -> FirstStep:
    """Build (unless given) and solve the first step of `scenario` with `controller`.

    Raises `Refused` (one line) for a scenario beyond the viewer's limits or one whose
    simulation cannot be built or solved.
    """
    check_scenario(scenario)
    try:
        sim = simulation if simulation is not None else Simulation(scenario, controller)
        t0 = time.perf_counter()
        results = sim.solve()
        elapsed = time.perf_counter() - t0
    except Exception as exc:  # whatever the library raises, the session goes on
        raise Refused(f"{scenario.name} with {controller}: {short(exc)}") from exc
    return FirstStep(sim, results, elapsed)


@dataclass(eq=False)
class Job:
    """One piece of library work (`fn()`).

    `kind` is `"solve"` or `"load"`; `serial` is the app's edit counter when the job was
    made; `settings` are the MPC settings the job applies before solving (`None`: the
    simulation's own).
    """

    kind: str
    fn: Any
    serial: int
    sim: Any
    label: str = ""
    on_done: Any = None
    settings: Any = None
    future: Future = field(default_factory=Future)
    elapsed: float = 0.0
    """Wall time the job took [s] (set when done)."""

    @property
    def done(self) -> bool:
        """Whether the job has finished (with a value or an exception)."""
        return self.future.done()

    @property
    def error(self) -> BaseException | None:
        """The exception the job raised, once done (`None` if it returned)."""
        return self.future.exception() if self.future.done() else None

    @property
    def value(self):
        """What `fn()` returned (once done without error)."""
        return self.future.result()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until done, at most `timeout` [s]; whether it is done."""
        return bool(wait([self.future], timeout).done)

    def run(self) -> None:
        """Call `fn` here and keep its value or exception in `future`."""
        started = time.perf_counter()
        try:
            value = self.fn()
        except BaseException as exc:  # handed to the tick that collects the job
            self.elapsed = time.perf_counter() - started
            self.future.set_exception(exc)
        else:
            self.elapsed = time.perf_counter() - started
            self.future.set_result(value)


class JobRunner:
    """Runs `Job`s inline or on one worker thread (made on first use); `wake` is set after each."""

    def __init__(self, wake: threading.Event) -> None:
        self._wake = wake
        self._executor: ThreadPoolExecutor | None = None
        self._lock = threading.Lock()

    def run_inline(self, job: Job) -> None:
        """Run `job` in this thread."""
        job.run()

    def submit(self, job: Job) -> None:
        """Run `job` on the worker thread, after the jobs submitted before it."""
        with self._lock:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(
                    max_workers=1, thread_name_prefix="vompc-viewer-solve"
                )
            self._executor.submit(job.run)
        job.future.add_done_callback(lambda _f: self._wake.set())

    def shutdown(self) -> None:
        """Let the worker thread end once its job is done (a later `submit` starts another)."""
        with self._lock:
            executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)
