"""The loop thread that ticks a viewer session, or every session of a `SessionHub`."""

from __future__ import annotations

import threading
import time

__all__ = ["FRAME_PERIOD", "IDLE_PERIOD", "HubLoop", "ViewerLoop"]

FRAME_PERIOD = 1.0 / 60.0
"""Target period of the loop while playing or dragging [s]."""
IDLE_PERIOD = 0.25
"""Longest sleep of the loop when nothing plays [s]; any GUI event wakes it at once."""


class ViewerLoop(threading.Thread):
    """Calls `target.tick()` at up to 60 Hz while it plays, and at once after any GUI event.

    `target` is a `ViewerApp` or a `SessionHub`: anything with `tick()`, `playing` and the
    `wake` event its callbacks set.
    """

    def __init__(self, target) -> None:
        super().__init__(name="vompc-viewer-loop", daemon=True)
        self.target = target
        self._stop_event = threading.Event()

    def run(self) -> None:  # noqa: D102
        target = self.target
        while not self._stop_event.is_set():
            start = time.perf_counter()
            target.wake.clear()
            target.tick()
            if target.playing:
                target.wake.wait(max(0.0, FRAME_PERIOD - (time.perf_counter() - start)))
            else:
                target.wake.wait(IDLE_PERIOD)

    def stop(self, timeout: float = 2.0) -> None:
        """Ask the loop to end and wait for it."""
        self._stop_event.set()
        self.target.wake.set()
        if self.is_alive():
            self.join(timeout)


HubLoop = ViewerLoop
"""The same loop, ticking every session of a `SessionHub`."""
