"""What the viewer reads out: the per-robot table, the status line and the live plots.

The clearances are those of `vompc_edu.metrics.clearances` and the collision count is the
one of `History` (counted as `compute_metrics` counts), so the readouts agree with the
metrics of the same run.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from vompc_edu.metrics import clearances
from vompc_edu.palette import robot_rgb

if TYPE_CHECKING:
    import viser

__all__ = ["PLOT_PERIOD", "PLOT_POINTS", "LivePlots", "frame_clearances", "readout", "status"]

PLOT_PERIOD = 0.5
"""Wall time between live-plot updates while playing [s]."""
PLOT_POINTS = 600
"""Most points sent per plot series."""

PLOTS = (
    ("tracking", "tracking error |p - (p_r + d)| [m]"),
    ("clearance", "clearance to the nearest obstacle or robot [m]"),
    ("input", "largest input component |tau| [N]"),
)
"""`(key, title)` of each live plot."""


def frame_clearances(frame) -> np.ndarray:
    """Each robot's clearance [m] in `frame` (`vompc_edu.metrics.clearances`)."""
    return clearances(frame.positions, frame.radii, frame.obstacle_positions, frame.obstacle_radii)


def status(frame, n_steps: int, state: str, scale: float) -> str:
    """The status line under the Run controls (Markdown)."""
    mode = "live" if frame.live else "recorded, read-only"
    return (
        f"t = {frame.t:.1f} s · step {frame.step} of {n_steps} · {state} · {mode}  \n"
        f"VO horizon tau = {frame.tau:g} s · scale: 1 m/s drawn as {scale:g} m"
    )


def readout(
    frame,
    history,
    *,
    late: str | None,
    time_limit: float | None,
    solve_time: float,
    render_time: float,
) -> str:
    """The Readouts table (Markdown): per robot its solve, slack and clearance, then totals.

    `late` is the label of a job past the time limit (`None`: none is); `solve_time` and
    `render_time` are the last re-solve's and the last draw's wall times [s].
    """
    rows = []
    if late is not None:
        rows += [
            f"**{late}… (late)**: over the time limit of {time_limit:g} s; "
            "the last result is drawn until the new one arrives, and edits wait.",
            "",
        ]
    rows += [
        "| robot | status | solver | fallback | solve [ms] | slack now / horizon [m/s] "
        "| clearance [m] |",
        "|---|---|---|---|---|---|---|",
    ]
    clearance = frame_clearances(frame)
    for i, ov in enumerate(frame.overlays):
        if ov is None:
            continue
        fb = ov.fallback if ov.fallback == "none" else f"**{ov.fallback}**"
        state = ov.status if ov.status == "solved" else f"**{ov.status}**"
        rows.append(
            f"| {frame.names[i]} | {state} | {ov.solver or '-'} | {fb} | "
            f"{1e3 * ov.solve_time:.2f} | {ov.slack_first:.3g} / {ov.slack:.3g} | "
            f"{clearance[i]:.2f} |"
        )
    k = frame.step
    past = history.series.arrays(k)["clearance"]
    closest = float(np.min(np.append(past.reshape(-1), clearance))) if frame.n_robots else 0.0
    rows.append("")
    rows.append(
        f"collisions so far: **{history.collisions_at(k)}** pairs · smallest clearance so far "
        f"{closest:.2f} m  \n"
        f"re-solve {1e3 * solve_time:.1f} ms · draw {1e3 * render_time:.1f} ms"
    )
    return "\n".join(rows)


class LivePlots:
    """One uPlot per quantity of `PLOTS`, one series per robot, in the *Live plots* folder."""

    def __init__(self, gui) -> None:
        self._gui = gui
        self.folder = gui.add_folder("Live plots", expand_by_default=False)
        self.handles: dict[str, viser.GuiUplotHandle] = {}
        self._names: tuple[str, ...] | None = None
        self.dirty = True
        """Whether the plots lag behind the drawn frame."""
        self.last = -math.inf
        """When the plots were last updated [s]."""

    def make(self, names: tuple[str, ...]) -> None:
        """Plots for the robots `names` (re-made only when the team changes)."""
        import viser.uplot as uplot

        self.dirty = True
        if names == self._names:
            return
        self._names = names
        for handle in self.handles.values():
            handle.remove()
        self.handles = {}
        n = len(names)
        with self.folder:
            for key, title in PLOTS:
                series = [uplot.Series(label="t [s]")]
                for i, name in enumerate(names):
                    r, g, b = robot_rgb(i)
                    series.append(uplot.Series(label=name, stroke=f"rgb({r},{g},{b})", width=1.5))
                self.handles[key] = self._gui.add_uplot(
                    data=tuple([np.zeros(2)] + [np.zeros(2)] * n),
                    series=tuple(series),
                    title=title,
                    scales={"x": uplot.Scale(time=False)},
                    axes=(uplot.Axis(label="t [s]"), uplot.Axis()),
                    aspect=1.8,
                )

    def update(self, frame, series, live_input: np.ndarray) -> None:
        """Show the recorded `series` up to `frame` and `frame` itself, thinned to `PLOT_POINTS`.

        `live_input` `(n,)` is each robot's largest input component at `frame` [N].
        """
        if not self.handles or frame is None:
            return
        data = series.arrays(frame.step)
        times = np.append(data["t"], frame.t)
        values = {
            "tracking": np.vstack(
                [data["tracking"], np.linalg.norm(frame.positions - frame.slots, axis=1)]
            ),
            "clearance": np.vstack([data["clearance"], frame_clearances(frame)]),
            "input": np.vstack([data["input"], live_input]),
        }
        step = max(1, math.ceil(times.size / PLOT_POINTS))
        idx = np.unique(np.append(np.arange(0, times.size, step), times.size - 1))
        for key, y in values.items():
            if times.size < 2:
                x = np.array([times[0], times[0] + 1e-3])
                ys = [np.repeat(np.nan_to_num(y[-1, i], posinf=0.0), 2) for i in range(y.shape[1])]
            else:
                x = times[idx]
                ys = [np.nan_to_num(y[idx, i], nan=0.0, posinf=0.0) for i in range(y.shape[1])]
            self.handles[key].data = tuple([x, *ys])
        self.dirty = False
