"""The baselines: pure ORCA (the paper's traditional VO) and the MPC without OCA rows.

Oracles: brute force over a dense grid of velocities for ORCA's velocity selection, with
the projection inequality of convex sets to turn a grid answer into a distance bound; the
exact one-period response of the double integrator for the velocity tracker; the scalar
OCA construction of `vompc_edu.geometry` for the rows.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from vompc_edu.baselines import ORCAController, mpc_without_vo_settings
from vompc_edu.formation import make_leader
from vompc_edu.geometry import oca_halfplane
from vompc_edu.models import DoubleIntegrator, make_model
from vompc_edu.mpc import Obstacles, TeamPlan
from vompc_edu.settings import MPCSettings

LEADER = make_leader("line", start=[0.0, 0.0], velocity=[0.3, 0.0])
H = 0.004
"""Grid spacing of the brute-force oracle [m/s]."""


@pytest.fixture(scope="module")
def grid():
    axis = np.arange(-1.0, 1.0 + H / 2, H)
    gx, gy = np.meshgrid(axis, axis)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


@pytest.fixture
def orca():
    model = DoubleIntegrator(mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    return ORCAController(model, MPCSettings(), LEADER)


def speed_polygon_ok(orca, v, tol=0.0):
    return np.all(v @ orca._speed_G.T <= orca._speed_h + tol, axis=-1)


def random_halfplanes(rng, m, through):
    """`m` unit normals and offsets whose boundaries pass near `through` [m/s]."""
    angles = rng.uniform(0, 2 * np.pi, m)
    normals = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    points = through + rng.normal(scale=0.2, size=(m, 2))
    return normals, np.einsum("mi,mi->m", normals, points)


def test_speed_polygon_contains_the_speed_disc(orca):
    G, h = orca._speed_G, orca._speed_h
    angles = np.linspace(0, 2 * np.pi, 721)
    disc = orca.max_speed * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    assert np.all(disc @ G.T <= h + 1e-12)
    # Adjacent sides meet at the stated corner radius vmax / cos(pi / sides).
    corner = np.linalg.solve(G[[0, 1]], h[[0, 1]])
    assert np.linalg.norm(corner) == pytest.approx(orca.max_speed / np.cos(np.pi / G.shape[0]))


@pytest.mark.parametrize("seed", range(8))
def test_select_velocity_is_the_closest_feasible_velocity(orca, grid, seed):
    rng = np.random.default_rng(seed)
    m = 1 + seed % 4
    v_pref = rng.uniform(-0.8, 0.8, 2)
    normals, offsets = random_halfplanes(rng, m, through=v_pref * rng.uniform(0.2, 0.9))
    feasible = np.all(grid @ normals.T <= offsets, axis=1) & speed_polygon_ok(orca, grid)
    if not feasible.any():
        pytest.skip("this draw has no common velocity (covered by the infeasible test)")
    v, status = orca.select_velocity(v_pref, normals, offsets)
    assert status == "solved"
    # Feasible: inside every half-plane and the speed polygon.
    assert np.all(normals @ v <= offsets + 1e-7)
    assert speed_polygon_ok(orca, v, tol=1e-7)
    d_sel = np.linalg.norm(v - v_pref)
    d_grid = np.linalg.norm(grid[feasible] - v_pref, axis=1)
    best = grid[feasible][np.argmin(d_grid)]
    # No feasible grid velocity is closer to v_pref...
    assert d_sel <= d_grid.min() + 1e-7
    # ... and the grid's best is close to the selection: for the projection v* onto a
    # convex set, |w - v*|^2 <= |w - v_pref|^2 - |v* - v_pref|^2 for every feasible w.
    gap = d_grid.min() ** 2 - d_sel**2
    assert np.linalg.norm(best - v) <= np.sqrt(max(gap, 0.0)) + 1e-6
    assert d_grid.min() - d_sel <= 4 * H


def test_select_velocity_keeps_a_feasible_preference(orca):
    normals = np.array([[1.0, 0.0], [0.0, 1.0]])
    offsets = np.array([0.5, 0.5])
    v, _ = orca.select_velocity(np.array([0.1, -0.2]), normals, offsets)
    assert np.allclose(v, [0.1, -0.2], atol=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_with_infeasible_half_planes_the_violation_is_minimised(orca, grid, seed):
    rng = np.random.default_rng(100 + seed)
    angle = rng.uniform(0, 2 * np.pi)
    n = np.array([np.cos(angle), np.sin(angle)])
    # Two opposite half-planes with a gap of `width` between them, plus a random one.
    width = rng.uniform(0.1, 0.6)
    normals = np.array([n, -n, random_halfplanes(rng, 1, np.zeros(2))[0][0]])
    offsets = np.array([-width / 2, -width / 2, 0.3])
    assert not np.any(np.all(grid @ normals.T <= offsets, axis=1))
    v_pref = rng.uniform(-0.6, 0.6, 2)
    v, status = orca.select_velocity(v_pref, normals, offsets)
    assert status == "solved"
    assert speed_polygon_ok(orca, v, tol=1e-7)

    def violation(w):
        return np.sum(np.maximum(0.0, w @ normals.T - offsets), axis=-1)

    inside = grid[speed_polygon_ok(orca, grid)]
    V_grid = violation(inside)
    # The opposite pair alone forces a total violation of `width`.
    assert violation(v) >= width - 1e-7
    # With an exact L1 penalty rho, no velocity has a smaller total violation than the
    # selection by more than |w - v_pref|^2 / rho (<= 4 / 1e4); the grid resolves V* to
    # within (rows) * H * sqrt(2).
    assert violation(v) <= V_grid.min() + 4.0 / orca.slack_weight + 1e-7
    assert violation(v) >= V_grid.min() - 3 * H * np.sqrt(2)


def test_preferred_velocity_pulls_towards_the_slot_and_is_capped():
    model = DoubleIntegrator(mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    orca = ORCAController(model, MPCSettings(), LEADER, offset=(0.0, 1.0), position_gain=0.4)
    x = model.make_state([0.5, 0.2], [0.0, 0.0])
    t = 2.0
    slot = np.array([0.3 * t, 1.0])
    assert np.allclose(orca.preferred_velocity(x, t), [0.3, 0.0] + 0.4 * (slot - [0.5, 0.2]))
    far = model.make_state([-20.0, 0.0])
    v = orca.preferred_velocity(far, t)
    assert np.linalg.norm(v) == pytest.approx(0.95 * model.max_speed())


def test_orca_tracker_reaches_the_chosen_velocity_in_one_period():
    """Double integrator: the input `m (v_des - v) / dt` reaches `v_des` exactly."""
    model = DoubleIntegrator(mass=2.0, input_bound=(1.0, 1.0), max_speed=1.0)
    orca = ORCAController(model, MPCSettings(), LEADER)
    x = model.make_state([0.0, 0.0], [0.1, 0.0])
    v_des = np.array([0.3, 0.2])
    u = orca.track_velocity(x, v_des)
    dt = orca.settings.dt
    assert np.allclose(u, 2.0 * (v_des - x[2:]) / dt, atol=1e-4)
    assert np.allclose(model.step(x, u, dt)[2:], v_des, atol=1e-4)
    # Out of reach: the input saturates at the bound in the right direction.
    u = orca.track_velocity(x, np.array([-1.0, 1.0]))
    assert np.allclose(u, [-1.0, 1.0], atol=1e-6)


def test_orca_tracker_respects_the_bounds_on_the_asr():
    model = make_model("asr")
    orca = ORCAController(model, MPCSettings(), LEADER)
    x = model.make_state([0.0, 0.0], [0.1, 0.0], 0.3)
    v_des = np.array([0.0, 0.3])
    u = orca.track_velocity(x, v_des)
    assert np.all(np.abs(u) <= model.input_bound + 1e-12)
    dt = orca.settings.dt
    reached = model.world_velocity(model.step(x, u, dt))
    coasting = model.world_velocity(model.step(x, np.zeros(model.nu), dt))
    assert np.linalg.norm(reached - v_des) < np.linalg.norm(coasting - v_des)


def test_orca_rows_are_the_current_state_half_planes():
    model = DoubleIntegrator(mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    settings = MPCSettings()
    orca = ORCAController(model, settings, LEADER, index=0, safety_radius=0.3)
    x = model.make_state([0.0, 0.0], [0.3, 0.0])
    obstacles = Obstacles([[2.5, 0.5]], [[-0.2, 0.0]], [0.3])
    team = TeamPlan(
        np.array([np.tile([0.0, 0.0], (21, 1)), np.tile([1.0, -1.0], (21, 1))]),
        np.array([np.tile([0.3, 0.0], (21, 1)), np.tile([0.0, 0.2], (21, 1))]),
        np.array([0.15, 0.15]),
    )
    res = orca.make_step(x, 0.0, obstacles, team)
    hp = res.halfplanes
    assert hp.sources == (("obstacle", 0), ("robot", 1))
    expected = [
        oca_halfplane(
            [0.0, 0.0], [0.3, 0.0], [2.5, 0.5], [-0.2, 0.0], 0.6, settings.tau, settings.dt, 1.0
        ),
        oca_halfplane(
            [0.0, 0.0], [0.3, 0.0], [1.0, -1.0], [0.0, 0.2], 0.45, settings.tau, settings.dt, 0.5
        ),
    ]
    for m, e in enumerate(expected):
        assert np.allclose(hp.normals[0, m], e.normal, atol=1e-12)
        assert hp.offsets[0, m] == pytest.approx(e.offset, abs=1e-12)
    assert np.all(res.slack <= 1e-7)  # a common velocity exists here
    assert np.all(np.abs(res.input) <= model.input_bound + 1e-12)
    assert res.states.shape == (settings.horizon + 1, model.nx)
    assert (res.solver, res.backend, res.fallback) == ("orca", "baseline", "none")


def test_mpc_without_vo_turns_off_both_row_kinds_only():
    settings = MPCSettings(horizon=12, tau=4.0, solver="piqp")
    plain = mpc_without_vo_settings(settings)
    assert not plain.avoid_obstacles
    assert not plain.avoid_robots
    others = {
        f.name
        for f in dataclasses.fields(MPCSettings)
        if f.name not in ("avoid_obstacles", "avoid_robots")
    }
    for name in others:
        assert getattr(plain, name) == getattr(settings, name), name
