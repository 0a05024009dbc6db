"""The compiled row kernels of `vompc_edu.rows` against their numpy oracles.

`oca_rows_along` (eq. 13 for every source and step in one call) must equal
`oca_rows_along_numpy` (built on `vompc_edu.geometry.oca_rows`), and `separation_rows`
must equal `separation_rows_numpy`, to 1e-12 on random stages, on stages recorded from the
closed loop of scenario 2, and on every degenerate case of the velocity obstacle.
"""

from __future__ import annotations

import numpy as np
import pytest

from vompc_edu.geometry import CASE_CUTOFF, CASE_LEFT_LEG, CASE_OVERLAP, CASE_RIGHT_LEG, oca_rows
from vompc_edu.mpc import Obstacles, TeamPlan
from vompc_edu.rows import (
    oca_rows_along,
    oca_rows_along_numpy,
    row_sources,
    separation_rows,
    separation_rows_numpy,
)
from vompc_edu.scenario import load_scenario
from vompc_edu.sim import Simulation

TOL = 1e-12


def _same_rows(a: dict, b: dict) -> None:
    for key in ("normals", "offsets", "escape", "v_rel", "p_rel", "radius"):
        np.testing.assert_allclose(a[key], b[key], rtol=0, atol=TOL, err_msg=key)
    np.testing.assert_array_equal(a["inside"], b["inside"])
    assert a["sources"] == b["sources"]


def _random_stage(rng, N=12, n_obs=3, n_robots=4, index=1, scale=3.0):
    obstacles = Obstacles(
        rng.normal(0, scale, (n_obs, 2)), rng.normal(0, 1, (n_obs, 2)), rng.uniform(0.1, 1, n_obs)
    )
    team = TeamPlan(
        rng.normal(0, scale, (n_robots, N + 1, 2)),
        rng.normal(0, 1, (n_robots, N + 1, 2)),
        rng.uniform(0.1, 0.6, n_robots),
    )
    pos = rng.normal(0, scale, (N, 2))
    vel = rng.normal(0, 1, (N, 2))
    src = row_sources(obstacles, team, index=index, safety_radius=0.3, robot_responsibility=0.5)
    return pos, vel, obstacles, team, src


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("angle", [0.0, 0.1])
def test_oca_kernel_matches_the_numpy_rows_on_random_stages(seed, angle):
    rng = np.random.default_rng(seed)
    pos, vel, obstacles, team, src = _random_stage(rng)
    kw = {"tau": rng.uniform(0.5, 5), "dt": rng.uniform(0.1, 1), "passing_angle": angle}
    fast = oca_rows_along(pos, vel, obstacles, team, src, **kw)
    slow = oca_rows_along_numpy(pos, vel, obstacles, team, src, **kw)
    _same_rows(fast, slow)


def _one_pair(p_rel, v_rel, radius, tie_robot=False):
    """A robot at the origin and one disc at `p_rel` (an obstacle, or robot 1 of a pair)."""
    p_rel, v_rel = np.asarray(p_rel, float), np.asarray(v_rel, float)
    if tie_robot:
        obstacles = Obstacles.none()
        team = TeamPlan(
            np.stack([np.zeros((2, 2)), np.tile(p_rel, (2, 1))]),
            np.stack([np.tile(v_rel, (2, 1)), np.zeros((2, 2))]),
            np.array([radius / 2, radius / 2]),
        )
        src = row_sources(obstacles, team, index=0, safety_radius=radius / 2)
    else:
        obstacles = Obstacles(p_rel[None], -v_rel[None], np.array([radius - 0.3]))
        team = None
        src = row_sources(obstacles, None, index=0, safety_radius=0.3)
    return np.zeros((1, 2)), v_rel[None] if tie_robot else np.zeros((1, 2)), obstacles, team, src


DEGENERATE = {
    # (p_rel [m], v_rel [m/s], combined radius [m]) and the case it must reach
    "overlap": (([0.2, 0.1], [0.3, -0.2], 1.0), CASE_OVERLAP),
    "overlap, centres coincide": (([0.0, 0.0], [0.5, 0.0], 1.0), CASE_OVERLAP),
    "coincident and at rest": (([0.0, 0.0], [0.0, 0.0], 1.0), CASE_OVERLAP),
    "zero relative velocity": (([3.0, 1.0], [0.0, 0.0], 1.0), None),
    "at the cut-off centre": (([3.0, 1.0], [1.5, 0.5], 1.0), None),  # w = 0: a leg by the test
    "on the cut-off circle": (([4.0, 0.0], [2.0 - 0.5, 0.0], 1.0), CASE_CUTOFF),
    "head on, det = 0": (([4.0, 0.0], [3.0, 0.0], 1.0), CASE_RIGHT_LEG),
    "left leg": (([4.0, 0.0], [3.0, 2.9], 1.0), CASE_LEFT_LEG),
    "right leg": (([4.0, 0.0], [3.0, -2.9], 1.0), CASE_RIGHT_LEG),
    "tangent to a leg": (([2.0, 0.0], [np.sqrt(3.0), 1.0], 1.0), None),
    "touching discs": (([1.0, 0.0], [0.3, 0.1], 1.0), None),
}


@pytest.mark.parametrize("name", sorted(DEGENERATE))
@pytest.mark.parametrize("robot", [False, True])
@pytest.mark.parametrize("angle", [0.0, 0.1])
def test_oca_kernel_matches_the_numpy_rows_in_every_degenerate_case(name, robot, angle):
    (p_rel, v_rel, radius), case = DEGENERATE[name]
    pos, vel, obstacles, team, src = _one_pair(p_rel, v_rel, radius, tie_robot=robot)
    kw = {"tau": 2.0, "dt": 0.5, "passing_angle": angle}
    fast = oca_rows_along(pos, vel, obstacles, team, src, **kw)
    _same_rows(fast, oca_rows_along_numpy(pos, vel, obstacles, team, src, **kw))
    if case is not None:  # the stage really is the degenerate case it is named after
        rows = oca_rows(
            np.zeros(2), np.asarray(v_rel), np.asarray(p_rel), np.zeros(2), radius, 2.0, 0.5
        )
        assert int(rows.cases) == case
    assert np.all(np.isfinite(fast["normals"]))
    assert np.all(np.isfinite(fast["offsets"]))


def test_coincident_robots_of_a_pair_get_opposite_rows():
    obstacles = Obstacles.none()
    team = TeamPlan(np.zeros((2, 1, 2)), np.zeros((2, 1, 2)), np.array([0.3, 0.3]))
    rows = []
    for i in (0, 1):
        src = row_sources(obstacles, team, index=i, safety_radius=0.3)
        rows.append(
            oca_rows_along(np.zeros((1, 2)), np.zeros((1, 2)), obstacles, team, src, tau=2, dt=0.5)
        )
    np.testing.assert_allclose(rows[0]["normals"], -rows[1]["normals"], atol=TOL)


def _separation_case(rng, N=10, M_obs=2, n_robots=3, nx=6, near=False):
    pos, _vel, obstacles, team, src = _random_stage(rng, N=N, n_obs=M_obs, n_robots=n_robots)
    nxt = rng.normal(0, 3, (N, 2))
    if near:  # guesses on the centre, head-on closings, chords across the disc
        nxt[0] = obstacles.positions[0] + 0.5 * obstacles.velocities[0]
        nxt[1] = team.positions[0, 2]
        pos[2] = nxt[2] + np.array([0.0, 1.0])
    return pos, nxt, obstacles, team, src, nx


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("first", [0, 1, 5])
@pytest.mark.parametrize("angle", [0.0, 0.1])
def test_separation_kernel_matches_the_numpy_rows(seed, first, angle):
    rng = np.random.default_rng(100 + seed)
    pos, nxt, obstacles, team, src, nx = _separation_case(rng, near=seed % 2 == 1)
    N, M = nxt.shape[0], src.count + 2  # two inert slots beyond the sources
    out = []
    for fn in (separation_rows, separation_rows_numpy):
        G = np.full((N, M, nx), 7.0)
        h = np.full((N, M), 7.0)
        fn(first, pos, nxt, obstacles, team, src, G, h, dt=0.5, passing_angle=angle)
        out.append((G, h))
    np.testing.assert_allclose(out[0][0], out[1][0], rtol=0, atol=TOL)
    np.testing.assert_allclose(out[0][1], out[1][1], rtol=0, atol=TOL)
    assert np.all(out[0][0][:first] == 7.0)
    assert np.all(out[0][0][:, src.count :] == 7.0)


def test_separation_kernel_matches_on_a_head_on_closing_disc():
    """A disc closing along the line of sight is the case the passing angle turns."""
    N = 4
    obstacles = Obstacles(np.array([[5.0, 0.0]]), np.array([[-1.0, 0.0]]), np.array([0.5]))
    src = row_sources(obstacles, None, index=0, safety_radius=0.3)
    guess = np.column_stack([0.5 * np.arange(N), np.zeros(N)])
    nxt = np.column_stack([0.5 * np.arange(1, N + 1), np.zeros(N)])
    out = []
    for fn in (separation_rows, separation_rows_numpy):
        G, h = np.zeros((N, 1, 6)), np.zeros((N, 1))
        fn(1, guess, nxt, obstacles, None, src, G, h, dt=0.5, passing_angle=0.1)
        out.append((G, h))
    np.testing.assert_allclose(out[0][0], out[1][0], atol=TOL)
    np.testing.assert_allclose(out[0][1], out[1][1], atol=TOL)
    assert abs(out[0][0][1, 0, 1]) > 0.05  # turned: the normal has a sideways component


@pytest.fixture(scope="module")
def recorded():
    """Stages of scenario 2's closed loop: every robot's guess, obstacles and team."""
    sim = Simulation(load_scenario("paper_obstacles"))
    out = []
    for k in range(46):
        if k % 9 == 0:
            team = sim.team_plan()
            for c, x in zip(sim.controllers, sim.states, strict=True):
                stage_guess = c._initial_guess(x, sim.t)[0]
                out.append((c, stage_guess, sim.obstacles, team))
        sim.make_step()
    return out


def test_kernels_match_the_numpy_rows_on_recorded_stages(recorded):
    for c, Xg, obstacles, team in recorded:
        s = c.settings
        src = c._row_sources(obstacles, team)
        v = c.model.world_velocity(Xg)
        kw = {"tau": s.tau, "dt": s.dt, "passing_angle": s.passing_angle}
        _same_rows(
            oca_rows_along(Xg[:, :2], v, obstacles, team, src, **kw),
            oca_rows_along_numpy(Xg[:, :2], v, obstacles, team, src, **kw),
        )
        nxt = c.model.step(Xg, np.zeros((Xg.shape[0], c.model.nu)), s.dt)
        out = []
        for fn in (separation_rows, separation_rows_numpy):
            G, h = np.zeros((s.horizon, src.count, c.model.nx)), np.zeros((s.horizon, src.count))
            fn(1, Xg, nxt, obstacles, team, src, G, h, dt=s.dt, passing_angle=s.passing_angle)
            out.append((G, h))
        np.testing.assert_allclose(out[0][0], out[1][0], rtol=0, atol=TOL)
        np.testing.assert_allclose(out[0][1], out[1][1], rtol=0, atol=TOL)
