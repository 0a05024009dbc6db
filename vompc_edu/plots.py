"""Figures of a closed-loop run, one function per figure, analogues of the paper's Figs. 4-10.

Every function draws on a given matplotlib `Axes` (or makes a new `Figure`) and returns the
figure; nothing here opens a window, so the functions run in tests, notebooks and the CLI
alike. Input is a `SimLog` (and its `Metrics` where a time series is needed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrowPatch

from vompc_edu.metrics import Metrics, compute_metrics, encounter_mask
from vompc_edu.palette import ROBOT_RGB, hex_color, obstacle_hex

__all__ = [
    "ANIMATION_SUFFIXES",
    "animate_run",
    "animation_frames",
    "animation_writer",
    "draw_arrow",
    "draw_halfplane",
    "draw_velocity_obstacle",
    "plot_distances",
    "plot_inputs",
    "plot_snapshots",
    "plot_tracking_errors",
    "plot_trajectories",
    "save_figures",
    "snapshot_times",
    "velocity_axes",
]

ROBOT_COLOURS = tuple(hex_color(c) for c in ROBOT_RGB)
"""Robot colours as `#rrggbb`, those of the viewer (`vompc_edu.palette`)."""


def draw_velocity_obstacle(
    ax,
    vo,
    shift=(0.0, 0.0),
    extent: float = 10.0,
    color: str = "tab:red",
    label=None,
    alpha: float = 0.18,
) -> None:
    """Fill a `TruncatedVO` (eq. 11) translated by `shift` [m/s] on a velocity-space `Axes`.

    The shift by the other disc's velocity `v_b` turns the VO of relative velocities into
    the set of the robot's own velocities that collide within `tau`. `extent` [m/s] is how
    far the legs are drawn.
    """
    pts = vo.boundary(n_points=120, extent=extent) + np.asarray(shift, dtype=float)
    if pts.size == 0:
        return
    ax.fill(pts[:, 0], pts[:, 1], color=color, alpha=alpha, lw=0, label=label)
    ax.plot(pts[:, 0], pts[:, 1], color=color, lw=1.2)


def draw_halfplane(
    ax,
    halfplane,
    size: float = 10.0,
    color: str = "tab:green",
    label=None,
    shade: bool = True,
    ls: str = "-",
) -> None:
    """Draw a `HalfPlane`'s boundary line and hatch its forbidden side (`normal @ v > offset`).

    `size` [m/s] is the half-length of the drawn line and the depth of the hatching.
    """
    p0, d, n = halfplane.boundary_point(), halfplane.boundary_direction(), halfplane.normal
    a, b = p0 - size * d, p0 + size * d
    ax.plot([a[0], b[0]], [a[1], b[1]], color=color, lw=1.5, ls=ls, label=label)
    if shade:
        poly = np.array([a, b, b + size * n, a + size * n])
        ax.fill(poly[:, 0], poly[:, 1], color=color, alpha=0.10, hatch="//", lw=0)


def draw_arrow(ax, start, end, color: str = "k", label=None, lw: float = 1.5) -> None:
    """A straight arrow from `start` to `end` (a velocity, an escape vector `u`)."""
    ax.add_patch(
        FancyArrowPatch(
            tuple(start),
            tuple(end),
            arrowstyle="-|>",
            mutation_scale=12,
            color=color,
            lw=lw,
            label=label,
        )
    )


def velocity_axes(ax, xlim, ylim, title: str = "") -> None:
    """Equal-aspect velocity-space axes [m/s] with the origin marked."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.8", lw=0.6)
    ax.axvline(0, color="0.8", lw=0.6)
    ax.set_xlabel("$v_x$ [m/s]")
    ax.set_ylabel("$v_y$ [m/s]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.2)


def _colour(i: int) -> str:
    return ROBOT_COLOURS[i % len(ROBOT_COLOURS)]


def _axes(ax, figsize=(6.4, 4.8)):
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=figsize, layout="constrained")
    return fig, fig.add_subplot()


def _names(log) -> list[str]:
    n = log.arrays()["states"].shape[1]
    return list(log.meta.get("robots", [f"robot {i + 1}" for i in range(n)]))


def _draw_scene(ax, log, upto: int | None = None, discs_at: int | None = None, arrays=None) -> None:
    """Paths up to state `upto`, robots and obstacles drawn as discs at state `discs_at`.

    `arrays` is `log.arrays()` when the caller has it already (an animation draws many).
    """
    a = log.arrays() if arrays is None else arrays
    states = a["states"] if upto is None else a["states"][: upto + 1]
    k = states.shape[0] - 1 if discs_at is None else discs_at
    leader = a["leader"] if upto is None else a["leader"][: upto + 1]
    ax.plot(leader[:, 0], leader[:, 1], "k--", lw=1, label="virtual leader")
    radii = log.meta.get("radii", [0.15] * states.shape[1])
    safety = log.meta.get("safety_radii", radii)
    for i, name in enumerate(_names(log)):
        c = _colour(i)
        ax.plot(states[:, i, 0], states[:, i, 1], color=c, lw=1.5, label=name)
        ax.plot(*a["slots"][: states.shape[0], i].T, color=c, lw=0.8, ls=":", alpha=0.7)
        ax.add_patch(Circle(states[k, i, :2], radii[i], color=c, alpha=0.8))
        ax.add_patch(Circle(states[k, i, :2], safety[i], color=c, fill=False, ls="--", lw=0.8))
    obs = a["obstacle_positions"]
    if obs.ndim == 3 and obs.shape[1]:
        upto_obs = obs if upto is None else obs[: upto + 1]
        for j in range(obs.shape[1]):
            c = obstacle_hex(j)
            ax.plot(upto_obs[:, j, 0], upto_obs[:, j, 1], color=c, lw=1, ls="-.")
            if np.all(np.isfinite(obs[k, j])):
                r = a["obstacle_radii"][k, j]
                ax.add_patch(Circle(obs[k, j], r, color=c, alpha=0.6))
                ax.annotate(
                    f"obstacle {j + 1}",
                    obs[k, j],
                    xytext=(4, 4),
                    textcoords="offset points",
                    fontsize=8,
                )
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)


def plot_trajectories(log, ax=None, title: str | None = None) -> Figure:
    """Robot paths, formation slots, the leader's path and the obstacles (Figs. 4 and 7)."""
    fig, ax = _axes(ax)
    _draw_scene(ax, log)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or f"{log.meta.get('scenario', '')}: trajectories")
    return fig


def snapshot_times(log, count: int = 4, near: float = 1.5) -> np.ndarray:
    """Instants [s] for `plot_snapshots`: spread over the encounters, then the end.

    The encounter window is where some robot is within `near` [m] of an obstacle's edge
    (its centre distance minus both body radii); without one, the quantiles of the run.
    """
    m = compute_metrics(log)
    t = m.times
    d = m.obstacle_distance
    if d.shape[2]:
        contact = m.min_obstacle_distance - m.min_obstacle_clearance
        close = np.flatnonzero(encounter_mask(d, contact, near))
        if close.size:
            t0, t1 = m.sample_times[close[0]], m.sample_times[close[-1]]
            inner = np.linspace(t0, t1, count - 1)
            return np.append(inner, t[-1])
    return np.quantile(t, np.linspace(1.0 / count, 1.0, count))


def plot_snapshots(log, times=None, fig: Figure | None = None) -> Figure:
    """The scene at four instants, like Fig. 7(a)-(d); `times` [s] default to `snapshot_times`."""
    a = log.arrays()
    t = a["times"]
    if times is None:
        times = snapshot_times(log)
    fig = fig or Figure(figsize=(10, 8), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    for ax, ti, label in zip(axes, times, "abcd", strict=False):
        k = int(np.argmin(np.abs(t - ti)))
        _draw_scene(ax, log, upto=k, discs_at=k)
        ax.set_title(f"({label}) t = {t[k]:.1f} s")
    axes[0].legend(loc="best", fontsize=7)
    return fig


def plot_tracking_errors(log_or_metrics, ax=None, shape: bool = True) -> Figure:
    """Tracking error `|p_i - (p_r + d_i)|` of every robot against time (Figs. 5 and 9).

    With `shape`, the team's shape error (`vompc_edu.metrics.shape_error`, never above the
    RMS of the robots' tracking errors) is drawn as a black dashed line after the robots'
    lines, and the encounters (`vompc_edu.metrics.encounter_mask`) are shaded.
    """
    m = _metrics(log_or_metrics)
    fig, ax = _axes(ax)
    for i in range(m.tracking_error.shape[1]):
        ax.plot(m.times, m.tracking_error[:, i], color=_colour(i), label=f"robot {i + 1}")
    if shape:
        ax.plot(m.sample_times, m.shape_error, color="k", ls="--", lw=1.2, label="shape error")
        flags = np.concatenate([[False], m.in_encounter, [False]]).astype(int)
        starts = np.flatnonzero(np.diff(flags) == 1)
        ends = np.flatnonzero(np.diff(flags) == -1) - 1
        for k, (a, b) in enumerate(zip(starts, ends, strict=True)):
            ax.axvspan(
                m.sample_times[a],
                m.sample_times[b],
                color="0.85",
                zorder=0,
                label="encounter" if k == 0 else None,
            )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("tracking error [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{m.scenario}: formation tracking errors ({m.controller})")
    return fig


def plot_inputs(log, fig: Figure | None = None) -> Figure:
    """Every input component of every robot with the bounds (Figs. 6 and 10)."""
    a = log.arrays()
    inputs = a["inputs"]
    t = a["times"][: inputs.shape[0]]
    bound = np.asarray(log.meta.get("input_bound", [np.nan] * inputs.shape[2]), dtype=float)
    names = (
        ("tau_u [N]", "tau_v [N]", "tau_r [N m]")
        if inputs.shape[2] == 3
        else (tuple(f"u{c + 1} [N]" for c in range(inputs.shape[2])))
    )
    fig = fig or Figure(figsize=(7, 2.2 * inputs.shape[2]), layout="constrained")
    axes = fig.subplots(inputs.shape[2], 1, sharex=True, squeeze=False)[:, 0]
    for c, ax in enumerate(axes):
        for i in range(inputs.shape[1]):
            ax.step(
                t, inputs[:, i, c], where="post", color=_colour(i), lw=1, label=f"robot {i + 1}"
            )
        ax.axhline(bound[c], color="r", ls="--", lw=0.8)
        ax.axhline(-bound[c], color="r", ls="--", lw=0.8)
        ax.set_ylabel(names[c])
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=inputs.shape[1])
    axes[-1].set_xlabel("t [s]")
    axes[0].set_title(f"{log.meta.get('scenario', '')}: control inputs and bounds")
    return fig


def plot_distances(log_or_metrics, ax=None, log=None) -> Figure:
    """Distance of every robot to every obstacle against time (Fig. 8).

    The dashed line of each obstacle is the smallest sum of body radii: below it is a
    collision.
    """
    m = _metrics(log_or_metrics)
    fig, ax = _axes(ax)
    d = m.obstacle_distance
    styles = ("-", "--", "-.", ":")
    for j in range(d.shape[2]):
        for i in range(d.shape[1]):
            ax.plot(
                m.sample_times,
                d[:, i, j],
                color=_colour(i),
                ls=styles[j % 4],
                lw=1,
                label=f"robot {i + 1} - obstacle {j + 1}",
            )
        contact = m.min_obstacle_distance[:, j] - m.min_obstacle_clearance[:, j]
        ax.axhline(float(np.min(contact)), color="k", lw=0.6, ls=styles[j % 4])
    ax.set_xlabel("t [s]")
    ax.set_ylabel("centre distance [m]")
    ax.grid(True, alpha=0.3)
    if d.shape[2]:
        ax.legend(fontsize=7, ncol=2)
    ax.set_title(f"{m.scenario}: distances to obstacles ({m.controller})")
    return fig


ANIMATION_SUFFIXES = (".gif", ".mp4")
"""File types `animate_run` writes: GIF with Pillow, MP4 with ffmpeg (when installed)."""


def animation_writer(path: str | Path, fps: float):
    """The matplotlib writer for `path`'s suffix, or `ValueError` naming what is missing."""
    from matplotlib import animation

    # matplotlib's stubs declare `fps: int`, but its writers take any positive rate (the
    # frame interval is 1000 / fps ms), and `fps` here may be fractional: the stubs are wrong
    suffix = Path(path).suffix.lower()
    if suffix == ".gif":
        return animation.PillowWriter(fps=fps)  # type: ignore[arg-type]
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise ValueError(f"{path}: an .mp4 needs ffmpeg, which is not installed; use .gif")
        return animation.FFMpegWriter(fps=fps)  # type: ignore[arg-type]
    raise ValueError(f"{path}: animation must be {' or '.join(ANIMATION_SUFFIXES)}")


def animation_frames(log, max_frames: int | None = None) -> np.ndarray:
    """Indices of the logged states an animation shows.

    All of them, or evenly thinned to `max_frames` (the first and the last always kept).
    """
    n = int(log.arrays()["states"].shape[0])
    if max_frames is None or n <= max_frames:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, max(int(max_frames), 2))).astype(int))


def animate_run(
    log,
    path: str | Path,
    *,
    fps: float = 8.0,
    max_frames: int | None = None,
    dpi: int = 80,
    figsize=(6.4, 4.8),
) -> int:
    """Write the run as an animation (one frame per logged state); the number of frames.

    Each frame is the scene of `plot_snapshots` at that instant: paths so far, the formation
    slots, the leader's path, robots with their safety circles and obstacles as discs, in the
    palette of the viewer. `.gif` uses matplotlib's Pillow writer, `.mp4` its ffmpeg writer.
    """
    writer = animation_writer(path, fps)
    a = log.arrays()
    frames = animation_frames(log, max_frames)
    fig = Figure(figsize=figsize)  # a fixed layout: constrained layout per frame is slow
    ax = fig.add_subplot()
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.1, top=0.93)
    # one fixed window for the whole run, so the picture does not jump
    pts = [a["states"][:, :, :2].reshape(-1, 2), a["leader"].reshape(-1, 2)]
    obs = a["obstacle_positions"]
    if obs.ndim == 3 and obs.shape[1]:
        pts.append(obs.reshape(-1, 2))
    allp = np.concatenate(pts)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    lo, hi = allp.min(axis=0) - 1.0, allp.max(axis=0) + 1.0
    t = a["times"]
    name = log.meta.get("scenario", "")
    with writer.saving(fig, str(path), dpi):
        for k in frames:
            ax.clear()
            _draw_scene(ax, log, upto=int(k), discs_at=int(k), arrays=a)
            ax.set_aspect("equal", adjustable="box")
            ax.set_xlim(lo[0], hi[0])
            ax.set_ylim(lo[1], hi[1])
            ax.set_title(f"{name}  t = {t[k]:.1f} s")
            ax.legend(loc="upper left", fontsize=7)
            writer.grab_frame()
    return int(frames.size)


def _metrics(log_or_metrics) -> Metrics:
    return (
        log_or_metrics if isinstance(log_or_metrics, Metrics) else compute_metrics(log_or_metrics)
    )


def save_figures(log, out_dir: str | Path, prefix: str = "", dpi: int = 120) -> list[Path]:
    """Write every figure of a run as PNG into `out_dir`; returns the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    m = compute_metrics(log)
    figures = {
        "trajectories": plot_trajectories(log),
        "snapshots": plot_snapshots(log),
        "tracking_errors": plot_tracking_errors(m),
        "inputs": plot_inputs(log),
    }
    if m.obstacle_distance.shape[2]:
        figures["distances"] = plot_distances(m)
    paths = []
    for name, fig in figures.items():
        path = out / f"{prefix}{name}.png"
        fig.savefig(path, dpi=dpi)
        paths.append(path)
    return paths
