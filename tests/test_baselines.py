"""The baselines: pure ORCA (the paper's traditional VO) and the MPC without OCA rows.

Oracles: RVO2 itself (through pyrvo) for whole multi-agent ORCA steps and for its linear
programs on its own lines; a double-precision SOCP (cvxpy with Clarabel) for the least
largest violation; brute force over a dense grid of velocities for both selection rules,
with the projection inequality of convex sets to turn a grid answer into a distance bound;
the exact one-period response of the double integrator for the velocity tracker; the
scalar OCA construction of `vompc_edu.geometry` for the rows.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from vompc_edu.baselines import ORCAController, mpc_without_vo_settings, orca_velocity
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


@pytest.fixture(params=["rvo2", "l1"])
def orca(request):
    model = DoubleIntegrator(mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    return ORCAController(model, MPCSettings(), LEADER, selection=request.param)


@pytest.fixture
def orca_l1():
    model = DoubleIntegrator(mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    return ORCAController(model, MPCSettings(), LEADER, selection="l1")


@pytest.fixture
def orca_rvo2():
    model = DoubleIntegrator(mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    return ORCAController(model, MPCSettings(), LEADER)


def speed_polygon_ok(orca, v, tol=0.0):
    return np.all(v @ orca._speed_G.T <= orca._speed_h + tol, axis=-1)


def speed_ok(orca, v, tol=0.0):
    """Inside the speed set of `orca`'s rule: the disc (rvo2) or the polygon (l1)."""
    if orca.selection == "l1":
        return speed_polygon_ok(orca, v, tol)
    return np.linalg.norm(v, axis=-1) <= orca.max_speed + tol


def random_halfplanes(rng, m, through):
    """`m` unit normals and offsets whose boundaries pass near `through` [m/s]."""
    angles = rng.uniform(0, 2 * np.pi, m)
    normals = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    points = through + rng.normal(scale=0.2, size=(m, 2))
    return normals, np.einsum("mi,mi->m", normals, points)


def test_speed_polygon_contains_the_speed_disc(orca_l1):
    orca = orca_l1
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
    feasible = np.all(grid @ normals.T <= offsets, axis=1) & speed_ok(orca, grid)
    if not feasible.any():
        pytest.skip("this draw has no common velocity (covered by the infeasible test)")
    v, status = orca.select_velocity(v_pref, normals, offsets)
    assert status == "solved"
    # Feasible: inside every half-plane and the speed set.
    assert np.all(normals @ v <= offsets + 1e-7)
    assert speed_ok(orca, v, tol=1e-7)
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


def infeasible_halfplanes(rng):
    """Two opposite half-planes `width` [m/s] apart plus a random one: no common velocity."""
    angle = rng.uniform(0, 2 * np.pi)
    n = np.array([np.cos(angle), np.sin(angle)])
    width = rng.uniform(0.1, 0.6)
    normals = np.array([n, -n, random_halfplanes(rng, 1, np.zeros(2))[0][0]])
    offsets = np.array([-width / 2, -width / 2, 0.3])
    return normals, offsets, width


@pytest.mark.parametrize("seed", range(4))
def test_l1_selection_minimises_the_total_violation(orca_l1, grid, seed):
    orca = orca_l1
    rng = np.random.default_rng(100 + seed)
    normals, offsets, width = infeasible_halfplanes(rng)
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


@pytest.mark.parametrize("seed", range(6))
def test_rvo2_selection_minimises_the_largest_violation(orca_rvo2, grid, seed):
    orca = orca_rvo2
    rng = np.random.default_rng(100 + seed)
    normals, offsets, width = infeasible_halfplanes(rng)
    if seed >= 3:  # a row the speed disc cannot reach at all
        offsets[2] = -(orca.max_speed + rng.uniform(0.05, 0.3))
    v = orca.select_velocity(rng.uniform(-0.6, 0.6, 2), normals, offsets)[0]
    assert np.linalg.norm(v) <= orca.max_speed + 1e-12

    def largest(w):
        return np.max(w @ normals.T - offsets, axis=-1)

    inside = grid[np.linalg.norm(grid, axis=1) <= orca.max_speed]
    # The opposite pair alone forces a largest violation of width / 2; the grid resolves
    # the optimum to within the grid's half-diagonal (each violation is 1-Lipschitz).
    assert largest(v) >= width / 2 - 1e-12
    assert largest(v) <= largest(inside).min() + 1e-12
    assert largest(v) >= largest(inside).min() - H / np.sqrt(2)


# ------------------------------------------------------------------------------------
# RVO2 (through pyrvo) as the oracle of the "rvo2" selection
# ------------------------------------------------------------------------------------

TAU_RVO, DT_RVO, VMAX_RVO = 2.0, 0.25, 1.2
"""Time horizon [s], time step [s] and top speed [m/s] of the RVO2 comparisons."""
SHIFTS = ((0.3, -0.7), (-1.1, 0.45), (2.9, 1.3))
"""Translations [m] of a scene that change only RVO2's float32 rounding (see below)."""


def f32(x):
    """Round to float32, so RVO2 and the toolkit start from the same numbers."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def rvo2_step(p, v, r, v_pref, polygons=()):
    """RVO2's new velocities [m/s] after one `doStep`, and its ORCA lines as `(G, h, n_hard)`.

    Every disc is an agent; `neighborDist` and `maxNeighbors` are large enough that each
    agent sees all others, as the toolkit's controller does. After `doStep` the agent's
    velocity is its new velocity, the ORCA selection (the time step enters only through
    the lines of overlapping discs, as `dt` does in `oca_rows`).
    """
    pyrvo = pytest.importorskip("pyrvo")
    sim = pyrvo.RVOSimulator(DT_RVO, 1e4, 20, TAU_RVO, TAU_RVO, 0.5, VMAX_RVO)
    for i in range(len(p)):
        sim.add_agent(tuple(p[i]))
        sim.set_agent_velocity(i, tuple(v[i]))
        sim.set_agent_radius(i, float(r[i]))
        sim.set_agent_pref_velocity(i, tuple(v_pref[i]))
    for polygon in polygons:
        sim.add_obstacle([tuple(c) for c in polygon])
    if polygons:
        sim.process_obstacles()
    sim.do_step()
    lines = []
    for i in range(len(p)):
        rows = []
        for k in range(sim.get_agent_num_orca_lines(i)):
            (dx, dy), point = sim.get_agent_orca_line(i, k)
            rows.append((dy, -dx, dy * point[0] - dx * point[1]))
        rows = np.array(rows).reshape(-1, 3)
        G = rows[:, :2] / np.linalg.norm(rows[:, :2], axis=1, keepdims=True)
        h = rows[:, 2] / np.linalg.norm(rows[:, :2], axis=1)
        # Obstacle lines come first; each agent neighbour adds exactly one line.
        lines.append((G, h, len(h) - sim.get_agent_num_agent_neighbors(i)))
    new = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(len(p))])
    return new, lines


def rvo2_rounding_spread(p, v, r, v_pref, polygons=()):
    """How far RVO2's answer [m/s] moves, per agent, when the scene is translated.

    ORCA depends on relative positions only, so a translation changes nothing but the
    float32 rounding inside RVO2. Where the selection is ill-conditioned (a bisector of
    two rows meeting the speed circle almost tangentially, where RVO2 takes the square
    root of a small float32 difference) this moves RVO2's answer by up to 1e-2 m/s: the
    precision RVO2 itself has there.
    """
    base = rvo2_step(p, v, r, v_pref, polygons)[0]
    spread = np.zeros(len(p))
    for shift in SHIFTS:
        moved = rvo2_step(
            f32(p + shift), v, r, v_pref, [f32(np.asarray(c) + shift) for c in polygons]
        )[0]
        spread = np.maximum(spread, np.abs(moved - base).max(axis=1))
    return spread


def random_scene(rng, crowded):
    """2-8 discs: positions [m], velocities [m/s], radii [m], preferred velocities inside
    the speed disc [m/s] (the controller caps its own), all float32-representable."""
    n = int(rng.integers(2, 9))
    box = rng.uniform(0.8, 2.0) if crowded else rng.uniform(3.0, 8.0)
    p = f32(rng.uniform(-box, box, (n, 2)))
    v = f32(rng.uniform(-1.5, 1.5, (n, 2)))
    r = f32(rng.uniform(0.2, 0.6, n))
    angle = rng.uniform(0, 2 * np.pi, n)
    speed = 0.99999 * VMAX_RVO * np.sqrt(rng.uniform(0, 1, n))
    v_pref = f32(speed[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1))
    return p, v, r, v_pref


@functools.cache
def _least_violation_problem(m):
    import cvxpy as cp

    G, h = cp.Parameter((m, 2)), cp.Parameter(m)
    v, t = cp.Variable(2), cp.Variable()
    problem = cp.Problem(cp.Minimize(t), [G @ v - h <= t, cp.norm(v) <= VMAX_RVO])
    return problem, G, h, t


def least_largest_violation(G, h):
    """`min_v max_m (G v - h)_m` s.t. `|v| <= VMAX_RVO`, by a double-precision SOCP."""
    problem, G_par, h_par, t = _least_violation_problem(G.shape[0])
    G_par.value, h_par.value = G, h
    problem.solve(solver="CLARABEL")
    assert problem.status == "optimal"
    return float(t.value)


@pytest.mark.slow
def test_orca_step_matches_rvo2_new_velocities():
    """Whole multi-agent steps: each robot's selected velocity is RVO2's new velocity.

    Scenes of 2-8 discs, half of them crowded (overlapping discs, half-planes with no
    common velocity). Up to three discs of a scene are the controller's moving obstacles
    (responsibility 0.5 like RVO2's agents), the rest its robots; every disc is an RVO2
    agent. The selection must agree with RVO2 to 1e-5 m/s plus twice RVO2's own float32
    spread (`rvo2_rounding_spread`), and where it violates a row (the rows leave no common
    velocity) reach the least largest violation of a double-precision SOCP.
    """
    pytest.importorskip("pyrvo")
    model = DoubleIntegrator(mass=1.0, input_bound=(1e3, 1e3), max_speed=VMAX_RVO)
    settings = MPCSettings(dt=DT_RVO, tau=TAU_RVO, obstacle_responsibility=0.5)
    still = make_leader("line", start=[0.0, 0.0], velocity=[0.0, 0.0])
    N = settings.horizon
    stats = {"agents": 0, "infeasible": 0, "overlapping": 0, "sharp": 0}
    worst_sharp = worst_blurred = 0.0
    for seed in range(300):
        rng = np.random.default_rng(seed)
        p, v, r, v_pref = random_scene(rng, crowded=seed % 2 == 0)
        n_obs = int(rng.integers(0, min(3, len(p) - 1) + 1))
        new = rvo2_step(p, v, r, v_pref)[0]
        spread = rvo2_rounding_spread(p, v, r, v_pref)
        obstacles = Obstacles(p[:n_obs], v[:n_obs], r[:n_obs])
        robots = np.arange(n_obs, len(p))
        team = TeamPlan(
            np.repeat(p[robots, None], N + 1, axis=1),
            np.repeat(v[robots, None], N + 1, axis=1),
            r[robots],
        )
        for k, i in enumerate(robots):
            # A still leader and gain 1 make the preferred velocity exactly v_pref[i].
            orca = ORCAController(
                model,
                settings,
                still,
                offset=p[i] + v_pref[i],
                index=k,
                safety_radius=float(r[i]),
                position_gain=1.0,
                speed_fraction=1.0,
                time_horizon=None,  # the settings' tau, the horizon given to RVO2
            )
            x0 = model.make_state(p[i], v[i])
            chosen = orca.choose_velocity(x0, 0.0, obstacles, team)
            step = orca.make_step(x0, 0.0, obstacles, team)
            G, h = step.halfplanes.normals[0], step.halfplanes.offsets[0]
            err = float(np.abs(chosen - new[i]).max())
            assert err <= 1e-5 + 2 * spread[i], (seed, int(i), err, spread[i])
            assert np.linalg.norm(chosen) <= VMAX_RVO + 1e-12
            np.testing.assert_allclose(step.slack, np.maximum(0.0, G @ chosen - h), atol=1e-12)
            largest = np.max(G @ chosen - h)
            if largest > 1e-9:  # no common velocity, unless the selection is wrong
                stats["infeasible"] += 1
                assert largest <= least_largest_violation(G, h) + 1e-7, (seed, int(i))
            stats["agents"] += 1
            gap = np.hypot(*(p[i] - np.delete(p, i, axis=0)).T) - r[i] - np.delete(r, i)
            stats["overlapping"] += bool(np.any(gap < 0))
            if spread[i] <= 1e-6:  # RVO2 sharp to float32 rounding
                stats["sharp"] += 1
                worst_sharp = max(worst_sharp, err)
            else:
                worst_blurred = max(worst_blurred, err)
    print(
        f"\nORCA selection vs RVO2: {stats}; largest difference {worst_sharp:.2e} m/s where "
        f"RVO2 is sharp, {worst_blurred:.2e} m/s elsewhere"
    )
    assert stats["infeasible"] >= 100
    assert stats["overlapping"] >= 100
    # Most agents are well-conditioned: there the agreement is 1e-5 m/s outright.
    assert stats["sharp"] >= 0.9 * stats["agents"]
    assert worst_sharp <= 1e-5


def random_square(rng):
    """A convex square obstacle [m], vertices counterclockwise (RVO2's convention)."""
    centre, half, angle = rng.uniform(-1.5, 1.5, 2), rng.uniform(0.2, 0.6), rng.uniform(0, 1.6)
    corners = [angle + k * np.pi / 2 for k in range(4)]
    return f32([centre + half * np.sqrt(2) * np.array([np.cos(a), np.sin(a)]) for a in corners])


def test_orca_velocity_solves_rvo2_linear_programs_on_rvo2_lines():
    """`orca_velocity` on RVO2's own lines, static-obstacle lines first and hard
    (`n_hard`), returns RVO2's new velocity (to 1e-5 m/s plus RVO2's own float32 spread).

    This checks the linear programs alone, including the hard rows the controller does
    not use, against RVO2 with polygon obstacles close to crowded agents.
    """
    pytest.importorskip("pyrvo")
    hard = relaxed = compared = 0
    for seed in range(80):
        rng = np.random.default_rng(1000 + seed)
        p, v, r, v_pref = random_scene(rng, crowded=True)
        keep = np.ones(len(p), bool)
        squares = [random_square(rng) for _ in range(int(rng.integers(1, 3)))]
        for sq in squares:  # RVO2 assumes no agent starts inside an obstacle
            c, half = sq.mean(axis=0), np.linalg.norm(sq[0] - sq.mean(axis=0))
            keep &= np.hypot(*(p - c).T) > half + r
        if keep.sum() < 1:
            continue
        p, v, r, v_pref = p[keep], v[keep], r[keep], v_pref[keep]
        new, lines = rvo2_step(p, v, r, v_pref, squares)
        spread = rvo2_rounding_spread(p, v, r, v_pref, squares)
        for i, (G, h, n_hard) in enumerate(lines):
            chosen = orca_velocity(v_pref[i], G, h, VMAX_RVO, n_hard=n_hard)
            err = np.abs(chosen - new[i]).max()
            assert err <= 1e-5 + 2 * spread[i], (seed, i, err, spread[i])
            compared += 1
            hard += n_hard > 0
            relaxed += bool(np.any(G[n_hard:] @ chosen - h[n_hard:] > 1e-9))
    print(f"\nRVO2 lines: {compared} agents, {hard} with obstacle lines, {relaxed} relaxed")
    assert compared >= 200
    assert hard >= 100
    assert relaxed >= 30


def test_orca_velocity_names_bad_input():
    G, h = np.array([[1.0, 0.0]]), np.array([0.5])
    with pytest.raises(ValueError, match="normals: must be unit"):
        orca_velocity([0.0, 0.0], 2 * G, h, 1.0)
    with pytest.raises(ValueError, match="offsets"):
        orca_velocity([0.0, 0.0], G, [0.5, 0.5], 1.0)
    with pytest.raises(ValueError, match="max_speed"):
        orca_velocity([0.0, 0.0], G, h, 0.0)
    with pytest.raises(ValueError, match="n_hard"):
        orca_velocity([0.0, 0.0], G, h, 1.0, n_hard=2)
    with pytest.raises(ValueError, match="v_pref"):
        orca_velocity([np.nan, 0.0], G, h, 1.0)
    model = DoubleIntegrator(mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    with pytest.raises(ValueError, match="selection: must be one of rvo2, l1, got string 'qp'"):
        ORCAController(model, MPCSettings(), LEADER, selection="qp")
    with pytest.raises(TypeError, match="safety_radus"):  # a typo is not swallowed
        ORCAController(model, MPCSettings(), LEADER, safety_radus=0.3)


def test_without_rows_orca_velocity_is_the_preference_within_the_disc():
    none_G, none_h = np.zeros((0, 2)), np.zeros(0)
    np.testing.assert_array_equal(orca_velocity([0.3, -0.4], none_G, none_h, 1.0), [0.3, -0.4])
    np.testing.assert_allclose(orca_velocity([3.0, -4.0], none_G, none_h, 1.0), [0.6, -0.8])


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


def test_formation_coupled_preference_minimises_the_mpc_position_and_formation_terms():
    model = DoubleIntegrator(mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    settings = MPCSettings()
    w = settings.weights
    offsets = np.array([[0.0, 1.0], [0.0, -1.0], [-1.0, 0.4]])
    orca = ORCAController(
        model,
        settings,
        LEADER,
        offset=offsets[0],
        index=0,
        neighbours=(1, 2),
        neighbour_offsets=offsets[1:],
        formation=True,
        position_gain=0.4,
    )
    positions = np.array([[0.5, 0.2], [0.3, -1.5], [-0.4, 0.1]])
    team = TeamPlan(np.repeat(positions[:, None], 3, axis=1), np.zeros((3, 3, 2)), np.full(3, 0.15))
    x = model.make_state(positions[0], [0.0, 0.0])
    t = 2.0
    slot = np.array([0.3 * t, 0.0]) + offsets[0]
    # the target point is the minimiser of w_p |p - slot|^2 + w_f sum_j |p - p_j - d_i + d_j|^2,
    # found here by least squares on the stacked residuals
    rows = [np.sqrt(w.position) * np.eye(2)] + [np.sqrt(w.formation) * np.eye(2)] * 2
    rhs = [np.sqrt(w.position) * slot] + [
        np.sqrt(w.formation) * (positions[j] + offsets[0] - offsets[j]) for j in (1, 2)
    ]
    target = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    want = np.array([0.3, 0.0]) + 0.4 * (target - positions[0])
    np.testing.assert_allclose(orca.preferred_velocity(x, t, team), want, atol=1e-12)
    # pure ORCA, or no team: the slot alone
    plain = ORCAController(model, settings, LEADER, offset=offsets[0], position_gain=0.4)
    np.testing.assert_allclose(
        plain.preferred_velocity(x, t, team), [0.3, 0.0] + 0.4 * (slot - positions[0])
    )
    np.testing.assert_allclose(
        orca.preferred_velocity(x, t), [0.3, 0.0] + 0.4 * (slot - positions[0])
    )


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
            [0.0, 0.0],
            [0.3, 0.0],
            [2.5, 0.5],
            [-0.2, 0.0],
            0.6,
            orca.time_horizon,
            settings.dt,
            1.0,
        ),
        oca_halfplane(
            [0.0, 0.0],
            [0.3, 0.0],
            [1.0, -1.0],
            [0.0, 0.2],
            0.45,
            orca.time_horizon,
            settings.dt,
            0.5,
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
