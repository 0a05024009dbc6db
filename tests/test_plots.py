"""Figures of a short run: one function per figure, returning a matplotlib `Figure`.

Oracle: the drawn artists carry the logged data (line data equal to the log's arrays,
one line per robot and obstacle as each docstring states).
"""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from vompc_edu.metrics import compute_metrics
from vompc_edu.plots import (
    plot_distances,
    plot_inputs,
    plot_snapshots,
    plot_tracking_errors,
    plot_trajectories,
    save_figures,
)
from vompc_edu.scenario import load_scenario
from vompc_edu.sim import Simulation

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def obstacles_log():
    return Simulation(load_scenario("paper_obstacles")).run(3.0)


@pytest.fixture(scope="module")
def swap_log():
    """Double integrators (two inputs), no obstacles."""
    return Simulation(load_scenario("antipodal_swap")).run(2.0)


def sizes(log):
    a = log.arrays()
    return a["states"].shape[1], a["obstacle_positions"].shape[1], a["inputs"].shape[2]


def scene_lines(log):
    n, n_obs, _ = sizes(log)
    return 1 + 2 * n + n_obs  # leader, every robot's path and slot path, obstacle paths


def test_trajectories_figure_draws_every_path(obstacles_log):
    fig = plot_trajectories(obstacles_log)
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    n, n_obs, _ = sizes(obstacles_log)
    assert len(ax.lines) == scene_lines(obstacles_log)
    assert len(ax.patches) == 2 * n + n_obs  # body and safety discs, obstacle discs
    states = obstacles_log.arrays()["states"]
    paths = [line for line in ax.lines if line.get_label() in obstacles_log.meta["robots"]]
    assert len(paths) == n
    for i, line in enumerate(paths):
        assert np.allclose(line.get_xdata(), states[:, i, 0])
        assert np.allclose(line.get_ydata(), states[:, i, 1])
    assert ax.get_legend() is not None
    assert "paper_obstacles" in ax.get_title()


def test_trajectories_draw_on_a_given_axes(obstacles_log):
    fig = Figure()
    ax = fig.add_subplot()
    assert plot_trajectories(obstacles_log, ax=ax, title="given") is fig
    assert ax.get_title() == "given"
    assert len(ax.lines) == scene_lines(obstacles_log)


def test_snapshots_figure_has_four_scenes(obstacles_log):
    fig = plot_snapshots(obstacles_log)
    assert isinstance(fig, Figure)
    assert len(fig.axes) == 4
    for ax in fig.axes:
        assert len(ax.lines) == scene_lines(obstacles_log)
        assert ax.get_title().startswith("(")


def test_tracking_error_figure_has_one_line_per_robot_and_the_shape_error(obstacles_log):
    m = compute_metrics(obstacles_log)
    n = m.tracking_error.shape[1]
    for source in (obstacles_log, m):
        fig = plot_tracking_errors(source)
        (ax,) = fig.axes
        assert len(ax.lines) == n + 1
        for i, line in enumerate(ax.lines[:n]):
            assert np.allclose(line.get_ydata(), m.tracking_error[:, i])
        assert np.allclose(ax.lines[n].get_xdata(), m.sample_times)
        assert np.allclose(ax.lines[n].get_ydata(), m.shape_error)
        assert len(ax.patches) == 0  # the first 3 s meet no obstacle
    (ax,) = plot_tracking_errors(m, shape=False).axes
    assert len(ax.lines) == n
    # A margin at the median edge distance puts part of the run in an encounter: one shaded
    # span per run of encounter samples, from its first to its last sample.
    contact = m.min_obstacle_distance - m.min_obstacle_clearance
    gap = (m.obstacle_distance - contact[None]).min(axis=(1, 2))
    wide = compute_metrics(obstacles_log, encounter_margin=float(np.median(gap)))
    assert 0 < wide.encounter_samples < wide.sample_times.size
    (ax,) = plot_tracking_errors(wide).axes
    flags = np.diff(np.concatenate([[0], wide.in_encounter.astype(int), [0]]))
    first = wide.sample_times[flags[:-1] == 1]
    last = wide.sample_times[np.flatnonzero(flags == -1) - 1]
    assert np.allclose([p.get_x() for p in ax.patches], first)
    assert np.allclose([p.get_x() + p.get_width() for p in ax.patches], last)


@pytest.mark.parametrize("which", ["asr", "double_integrator"])
def test_input_figure_has_one_axes_per_input_with_bounds(obstacles_log, swap_log, which):
    log = obstacles_log if which == "asr" else swap_log
    n, _, nu = sizes(log)
    fig = plot_inputs(log)
    assert len(fig.axes) == nu
    inputs = log.arrays()["inputs"]
    bound = log.meta["input_bound"]
    for c, ax in enumerate(fig.axes):
        assert len(ax.lines) == n + 2  # every robot, and the two bound lines
        for i in range(n):
            assert np.allclose(ax.lines[i].get_ydata(), inputs[:, i, c])
        levels = sorted(float(line.get_ydata()[0]) for line in ax.lines[n:])
        assert levels == pytest.approx([-bound[c], bound[c]])


def test_distance_figure_has_one_line_per_robot_and_obstacle(obstacles_log):
    m = compute_metrics(obstacles_log)
    n, n_obs, _ = sizes(obstacles_log)
    fig = plot_distances(m)
    (ax,) = fig.axes
    assert len(ax.lines) == n * n_obs + n_obs
    for j in range(n_obs):
        for i in range(n):
            line = ax.lines[j * (n + 1) + i]
            assert np.allclose(line.get_ydata(), m.obstacle_distance[:, i, j])
        contact = ax.lines[j * (n + 1) + n]
        radii = np.asarray(obstacles_log.meta["radii"])
        r_obs = obstacles_log.arrays()["obstacle_radii"][0, j]
        assert float(contact.get_ydata()[0]) == pytest.approx(float(np.min(radii + r_obs)))


def test_save_figures_writes_every_png(obstacles_log, swap_log, tmp_path):
    paths = save_figures(obstacles_log, tmp_path / "obstacles", prefix="run_", dpi=40)
    names = sorted(p.name for p in paths)
    expected = ["distances", "inputs", "snapshots", "tracking_errors", "trajectories"]
    assert names == sorted(f"run_{e}.png" for e in expected)
    for p in paths:
        assert p.read_bytes()[:8] == PNG_SIGNATURE
    # Without obstacles there is no distance figure.
    paths = save_figures(swap_log, tmp_path / "swap", dpi=40)
    assert sorted(p.name for p in paths) == sorted(f"{e}.png" for e in expected if e != "distances")
