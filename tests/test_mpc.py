"""The VO-MPC controller (eq. 14, Algorithm 1) against LQR, geometry and its own contract.

Oracles: the discrete-time LQR of the exact double-integrator discretisation
(`scipy.linalg.solve_discrete_are`), finite differences of the model's step map, the
scalar OCA construction of `vompc_edu.geometry`, and the fixed-point property of the
successive linearisation.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg as sla

from vompc_edu.backends import PiqpDirect, QPSolution, available_solvers
from vompc_edu.formation import make_leader
from vompc_edu.geometry import oca_halfplane
from vompc_edu.models import DoubleIntegrator, make_model
from vompc_edu.mpc import FALLBACK_KINDS, Obstacles, StepResult, TeamPlan, VOMPCController
from vompc_edu.settings import CostWeights, MPCSettings

STILL = make_leader("line", start=[0.0, 0.0], velocity=[0.0, 0.0])
CRUISE = make_leader("line", start=[0.0, 0.0], velocity=[0.2, 0.0])
NO_VO = {"avoid_obstacles": False, "avoid_robots": False}


def finite_difference_jacobians(model, x, u, dt, substeps, eps=1e-6):
    nx, nu = model.nx, model.nu
    A = np.empty((nx, nx))
    B = np.empty((nx, nu))
    for j in range(nx):
        d = np.zeros(nx)
        d[j] = eps
        A[:, j] = (model.step(x + d, u, dt, substeps) - model.step(x - d, u, dt, substeps)) / (
            2 * eps
        )
    for j in range(nu):
        d = np.zeros(nu)
        d[j] = eps
        B[:, j] = (model.step(x, u + d, dt, substeps) - model.step(x, u - d, dt, substeps)) / (
            2 * eps
        )
    return A, B


def assert_linearised_around(model, stage, Xg, Ug, dt, substeps):
    """`stage` holds the affine model of the step map around `(Xg[k], Ug[k])`."""
    x_next, A, B = model.step_with_jacobians(Xg, Ug, dt, substeps)
    assert np.allclose(stage.A, A, atol=1e-12)
    assert np.allclose(stage.B, B, atol=1e-12)
    pred = np.einsum("kij,kj->ki", stage.A, Xg) + np.einsum("kij,kj->ki", stage.B, Ug)
    assert np.allclose(pred + stage.c, x_next, atol=1e-10)
    # The analytic Jacobians against finite differences at two points of the guess.
    for k in (0, len(Xg) // 2):
        A_fd, B_fd = finite_difference_jacobians(model, Xg[k], Ug[k], dt, substeps)
        assert np.allclose(stage.A[k], A_fd, atol=1e-6)
        assert np.allclose(stage.B[k], B_fd, atol=1e-6)


# ------------------------------------------------------------------------------ LQR


def double_integrator_lqr(mass, dt, weights: CostWeights):
    """`(A, B, Q, R, P, K)` of the exact discretisation with the MPC's stage weights.

    With a still leader at the origin, zero offset and no neighbours, the stage cost of the
    QP, `w_p |p_{k+1}|^2 + w_v |v_{k+1}|^2 + w_u |u_k|^2`, is `x' Q x + u' R u` with
    `Q = diag(w_p, w_p, w_v, w_v)` and `R = w_u I` (shifted by one state, which changes the
    infinite sum only by the constant `x_0' Q x_0`).
    """
    eye, zero = np.eye(2), np.zeros((2, 2))
    A = np.block([[eye, dt * eye], [zero, eye]])
    B = np.vstack([dt**2 / (2 * mass) * eye, dt / mass * eye])
    Q = np.diag([weights.position] * 2 + [weights.velocity] * 2)
    R = weights.input * np.eye(2)
    P = sla.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return A, B, Q, R, P, K


def closed_loop_cost(horizon, weights, x0, mass=2.0, dt=0.5, steps=120, bound=100.0):
    model = DoubleIntegrator(mass=mass, input_bound=(bound, bound), max_speed=10.0)
    settings = MPCSettings(horizon=horizon, dt=dt, weights=weights, **NO_VO)
    controller = VOMPCController(model, settings, STILL)
    _, _, Q, R, _, _ = double_integrator_lqr(mass, dt, weights)
    x, cost, inputs = np.asarray(x0, dtype=float), 0.0, []
    for k in range(steps):
        u = controller.make_step(x, k * dt).input
        inputs.append(u)
        cost += x @ Q @ x + u @ R @ u
        x = model.step(x, u, dt)
    return cost, np.array(inputs), x


X0_LQR = np.array([1.0, -0.6, 0.3, 0.2])


def test_obstacle_free_mpc_attains_the_lqr_cost():
    weights = CostWeights()  # the defaults: w_p 10, w_v 2, w_u 0.05, terminal 5
    mass, dt = 2.0, 0.5
    A, B, _Q, _R, P, K = double_integrator_lqr(mass, dt, weights)
    # The model's RK4 step is the exact discretisation A, B (zero damping).
    model = DoubleIntegrator(mass=mass, input_bound=(100.0, 100.0), max_speed=10.0)
    x, u = np.array([0.3, -0.2, 0.5, 0.1]), np.array([0.7, -1.1])
    assert np.allclose(model.step(x, u, dt), A @ x + B @ u, atol=1e-14)

    cost, inputs, x_end = closed_loop_cost(30, weights, X0_LQR, mass, dt)
    optimum = float(X0_LQR @ P @ X0_LQR)
    # The bound never binds, so LQR is the unconstrained optimum the MPC must approach.
    assert np.max(np.abs(inputs)) < 0.5 * 100.0
    assert np.max(np.abs(x_end)) < 1e-12  # the infinite sum is converged
    # No policy beats the LQR; a 15 s horizon leaves a gap far below 1e-8.
    assert cost >= optimum * (1 - 1e-12)
    assert cost <= optimum * (1 + 1e-8)
    assert np.allclose(inputs[0], -K @ X0_LQR, atol=1e-7)


def test_short_horizon_mpc_is_measurably_worse_than_lqr():
    """The LQR comparison has teeth: two steps of horizon cost more than LQR."""
    weights = CostWeights(terminal=1.0)
    _, _, _, _, P, _ = double_integrator_lqr(2.0, 0.5, weights)
    optimum = float(X0_LQR @ P @ X0_LQR)
    short, _, _ = closed_loop_cost(2, weights, X0_LQR)
    long, _, _ = closed_loop_cost(30, weights, X0_LQR)
    assert short > optimum * (1 + 1e-4)
    assert long < short


# --------------------------------------------------------------- linearisation


@pytest.fixture
def asr():
    return make_model("asr")


def asr_controller(asr, **changes):
    """One QP per step (the real-time iteration) unless `changes` say otherwise."""
    settings = MPCSettings(**{**NO_VO, "max_iterations": 1, **changes})
    return VOMPCController(asr, settings, CRUISE, offset=(0.0, 0.5))


X0_ASR_ARGS = ([-0.5, 0.4], [0.15, 0.05], 0.6)


def test_first_step_linearises_around_the_zero_input_rollout(asr):
    c = asr_controller(asr)
    x0 = asr.make_state(*X0_ASR_ARGS)
    stage = c.build_stage(x0, 0.0)
    N, dt = c.settings.horizon, c.settings.dt
    U0 = np.zeros((N, asr.nu))
    X0 = asr.rollout(x0, U0, dt, c.substeps)[:N]
    assert_linearised_around(asr, stage, X0, U0, dt, c.substeps)
    assert np.array_equal(stage.x0, x0)


def test_after_a_period_the_guess_is_the_shifted_inputs_rolled_out(asr):
    c = asr_controller(asr)
    x0 = asr.make_state(*X0_ASR_ARGS)
    first = c.make_step(x0, 0.0)
    dt, N = c.settings.dt, c.settings.horizon
    x1 = asr.step(x0, first.input, dt) + 1e-3  # the true state, slightly off the plan
    stage = c.build_stage(x1, dt)
    Ug = np.vstack([first.inputs[1:], first.inputs[-1:]])
    # The nonlinear model driven by the shifted inputs from the measured state: the guess
    # is dynamically consistent, so every defect c_k of the affine model closes exactly.
    Xg = asr.rollout(x1, Ug, dt, c.substeps)[:N]
    assert_linearised_around(asr, stage, Xg, Ug, dt, c.substeps)
    assert np.allclose(
        stage.c[:-1]
        + np.einsum("kij,kj->ki", stage.A[:-1], Xg[:-1])
        + np.einsum("kij,kj->ki", stage.B[:-1], Ug[:-1]),
        Xg[1:],
        atol=1e-10,
    )
    # The plan's own predicted states are not: they came from the previous affine model.
    assert not np.allclose(Xg[1:], first.states[2:], atol=1e-6)


def test_after_a_period_the_shifted_guess_is_the_shifted_plan(asr):
    c = asr_controller(asr, guess="shifted")
    x0 = asr.make_state(*X0_ASR_ARGS)
    first = c.make_step(x0, 0.0)
    dt, N = c.settings.dt, c.settings.horizon
    x1 = asr.step(x0, first.input, dt) + 1e-3  # the true state, slightly off the plan
    stage = c.build_stage(x1, dt)
    Xg = np.vstack([x1, first.states[2:]])
    Ug = np.vstack([first.inputs[1:], first.inputs[-1:]])
    assert Xg.shape == (N, asr.nx)
    assert_linearised_around(asr, stage, Xg, Ug, dt, c.substeps)
    # Distinguishable from a restart: the zero-input rollout gives other Jacobians.
    Xr = asr.rollout(x1, np.zeros((N, asr.nu)), dt, c.substeps)[:N]
    _, A_restart, _ = asr.step_with_jacobians(Xr, np.zeros((N, asr.nu)), dt, c.substeps)
    assert not np.allclose(stage.A, A_restart, atol=1e-6)


@pytest.mark.parametrize("guess", ["shifted", "rollout"])
def test_the_compiled_shift_is_numpys_shifted_plan(asr, guess):
    """`_initial_guess` after one period: the inputs shifted (last one held), and for the
    shifted guess the states too, exactly as numpy stacks them."""
    c = asr_controller(asr, guess=guess)
    x0 = asr.make_state(*X0_ASR_ARGS)
    first = c.make_step(x0, 0.0)
    x1 = asr.step(x0, first.input, c.settings.dt) + 1e-3
    X, U = c._initial_guess(x1, c.settings.dt)
    np.testing.assert_array_equal(U, np.vstack([first.inputs[1:], first.inputs[-1:]]))
    if guess == "shifted":
        np.testing.assert_array_equal(X, np.vstack([x1, first.states[2:]]))
    else:
        rolled = asr.rollout(x1, U, c.settings.dt, c.substeps)[:-1]
        np.testing.assert_allclose(X, rolled, rtol=0, atol=1e-12)


def test_resolving_at_the_same_time_reuses_the_same_plan(asr):
    c = asr_controller(asr)
    x0 = asr.make_state(*X0_ASR_ARGS)
    first = c.make_step(x0, 1.5)
    stage = c.build_stage(x0, 1.5)
    N, dt = c.settings.horizon, c.settings.dt
    Xg = first.states[:N].copy()
    Xg[0] = x0
    assert_linearised_around(asr, stage, Xg, first.inputs, dt, c.substeps)


def test_a_time_jump_restarts_from_the_zero_input_rollout(asr):
    c = asr_controller(asr)
    x0 = asr.make_state(*X0_ASR_ARGS)
    c.make_step(x0, 0.0)
    stage = c.build_stage(x0, 7.0)  # neither t nor t + dt: the old plan does not apply
    N, dt = c.settings.horizon, c.settings.dt
    U0 = np.zeros((N, asr.nu))
    assert_linearised_around(
        asr, stage, asr.rollout(x0, U0, dt, c.substeps)[:N], U0, dt, c.substeps
    )
    c.reset()
    assert c.plan is None


def test_successive_linearisation_converges_to_a_fixed_point(asr):
    x0 = asr.make_state(*X0_ASR_ARGS)
    tol, most = 1e-3, 8
    c = asr_controller(asr, max_iterations=most, iteration_tol=tol)
    res = c.make_step(x0, 0.0)
    assert 2 <= res.iterations < most
    assert len(res.attempts) == res.iterations
    assert all(status == "solved" for _, _, status in res.attempts)
    # Linearising once more around the returned plan moves it by less than the tolerance.
    again = c.solver.solve(c.build_stage(x0, 0.0))
    assert again.found
    assert np.max(np.abs(again.U - res.inputs)) < tol
    # The real-time iteration's single QP is not at the fixed point on this case.
    rti = asr_controller(asr)
    one = rti.make_step(x0, 0.0)
    assert one.iterations == 1
    moved = rti.solver.solve(rti.build_stage(x0, 0.0))
    assert np.max(np.abs(moved.U - one.inputs)) > 10 * tol


def test_globalised_iteration_lowers_the_merit_and_plans_on_the_nonlinear_model(asr):
    leader = make_leader("line", start=[0.0, 0.0], velocity=[0.2, 0.0])
    settings = MPCSettings(max_iterations=12, iteration_tol=1e-5)
    c = VOMPCController(asr, settings, leader, safety_radius=0.3, n_obstacles=1)
    obstacles = Obstacles([[2.0, 0.1]], [[-0.25, 0.0]], [0.35])
    x0 = asr.make_state([0.0, 0.0], [0.2, 0.0])
    merits = []
    search = c._line_search

    def recording(*args):
        found, merit, step = search(*args)
        merits.append((args[3], merit, found is not None))
        return found, merit, step

    c._line_search = recording
    res = c.make_step(x0, 0.0, obstacles)
    assert res.iterations >= 2
    for before, after, accepted in merits:
        assert after < before if accepted else after == before
    # the plan is the nonlinear rollout of its inputs, not the affine model's prediction
    rolled = asr.rollout(x0, res.inputs, settings.dt, c.substeps)
    np.testing.assert_allclose(res.states, rolled, atol=1e-12)
    # and it is no worse than the first QP's plan under the same merit
    first = VOMPCController(
        asr, settings.with_changes(max_iterations=1), leader, safety_radius=0.3, n_obstacles=1
    )
    # the merit the line search used: rows frozen at the first guess (zero-input rollout)
    stage, rows = first._stage(x0, 0.0, *first._initial_guess(x0, 0.0), obstacles, None)
    stage = stage.copy()
    one = first.make_step(x0, 0.0, obstacles)
    discs = c.separation_discs(obstacles, None)
    assert (
        c._merit(x0, res.inputs, stage, rows, discs)[0]
        <= c._merit(x0, one.inputs, stage, rows, discs)[0]
    )


# ----------------------------------------------------------------- step result


def test_step_result_is_finite_and_shaped(asr):
    settings = MPCSettings(horizon=12, max_iterations=1)
    team_states = np.array(
        [asr.make_state([0.0, 0.0]), asr.make_state([1.5, 0.5]), asr.make_state([-1.0, 1.0])]
    )
    N = settings.horizon
    team = TeamPlan(
        np.repeat(team_states[:, None, :2], N + 1, axis=1),
        np.zeros((3, N + 1, 2)),
        np.full(3, 0.15),
    )
    obstacles = Obstacles([[2.0, 0.1]], [[-0.3, 0.0]], [0.35])
    c = VOMPCController(
        asr,
        settings,
        CRUISE,
        index=0,
        neighbours=(1, 2),
        neighbour_offsets=[[1.5, 0.5], [-1.0, 1.0]],
        n_obstacles=1,
        n_robots=3,
    )
    res = c.make_step(team_states[0], 0.0, obstacles, team)
    assert isinstance(res, StepResult)
    M = 3
    shapes = {
        "input": (asr.nu,),
        "states": (N + 1, asr.nx),
        "inputs": (N, asr.nu),
        "slack": (M,),
    }
    for name, shape in shapes.items():
        value = getattr(res, name)
        assert value.shape == shape, name
        assert np.all(np.isfinite(value)), name
    hp = res.halfplanes
    assert hp.used == M
    assert hp.sources == (("obstacle", 0), ("robot", 1), ("robot", 2))
    for name in ("normals", "escape", "relative_velocity", "relative_position"):
        assert getattr(hp, name).shape == (N, M, 2), name
        assert np.all(np.isfinite(getattr(hp, name))), name
    for name in ("offsets", "violation"):
        assert getattr(hp, name).shape == (N, M), name
        assert np.all(np.isfinite(getattr(hp, name))), name
    assert hp.inside.shape == (N, M)
    assert hp.radius.shape == (M,)
    assert np.allclose(np.linalg.norm(hp.normals, axis=2), 1.0)
    assert len(hp.at(0)) == M
    assert np.array_equal(res.input, res.inputs[0])
    assert np.array_equal(res.states[0], team_states[0])
    assert np.all(np.abs(res.inputs) <= asr.input_bound + 1e-9)
    assert np.all(res.slack >= 0)
    assert res.slack_total == pytest.approx(float(np.sum(res.slack)))
    assert np.array_equal(res.positions, res.states[:, :2])
    assert (res.status, res.fallback, res.iterations) == ("solved", "none", 1)
    assert res.solver in available_solvers("direct")
    assert res.backend == "direct"
    assert math.isfinite(res.objective)
    assert res.solve_time >= 0
    assert res.build_time >= 0
    assert res.time == 0.0
    assert res.attempts == [("direct", res.solver, "solved")]


@pytest.mark.parametrize(
    ("call", "word"),
    [
        (lambda c, x: c.make_step(np.full_like(x, np.nan), 0.0), "x0"),
        (lambda c, x: c.make_step(x[:-1], 0.0), "x0"),
        (lambda c, x: c.make_step(x, math.inf), "t"),
        (lambda c, x: c.build_qp(x, 0.0, form="dense"), "form"),
        (
            lambda c, x: c.make_step(
                x, 0.0, None, TeamPlan(np.zeros((1, 3, 2)), np.zeros((1, 3, 2)), np.ones(1))
            ),
            "team predictions",
        ),
    ],
    ids=["nan_state", "short_state", "inf_time", "bad_form", "short_team"],
)
def test_bad_arguments_raise_value_error_naming_them(asr, call, word):
    c = asr_controller(asr)
    with pytest.raises(ValueError, match=word):
        call(c, asr.make_state(*X0_ASR_ARGS))


def test_constructor_checks_its_arguments(asr):
    settings = MPCSettings()
    with pytest.raises(ValueError, match="safety_radius"):
        VOMPCController(asr, settings, CRUISE, safety_radius=-1.0)
    with pytest.raises(ValueError, match="neighbours"):
        VOMPCController(asr, settings, CRUISE, index=0, neighbours=(0,), n_robots=2)
    with pytest.raises(ValueError, match="index"):
        VOMPCController(asr, settings, CRUISE, index=3, n_robots=2)
    with pytest.raises(ValueError, match="settings"):
        VOMPCController(asr, {"horizon": 3}, CRUISE)
    with pytest.raises(ValueError, match="offset"):
        VOMPCController(asr, settings, CRUISE, offset=(np.nan, 0.0))


def test_build_qp_is_the_qp_make_step_solves(asr):
    import qpsolvers

    obstacles = Obstacles([[1.5, 0.45]], [[-0.2, 0.0]], [0.35])
    one_qp = MPCSettings(max_iterations=1)  # the QP build_qp prints is the one make_step solves
    c = VOMPCController(asr, one_qp, CRUISE, offset=(0.0, 0.5), n_obstacles=1)
    x0 = asr.make_state(*X0_ASR_ARGS)
    for form in ("sparse", "condensed"):
        qp = c.build_qp(x0, 0.0, obstacles, form=form)
        sol = qpsolvers.solve_problem(
            qp.to_qpsolvers(), solver="daqp" if form == "condensed" else "clarabel"
        )
        assert sol.found
        u0 = np.asarray(sol.x)[qp.layout["u"]][: asr.nu]
        assert c.plan is None  # building does not solve
        res = VOMPCController(asr, one_qp, CRUISE, offset=(0.0, 0.5), n_obstacles=1).make_step(
            x0, 0.0, obstacles
        )
        # make_step's solver may be PIQP (many slacks at this cold start): its stated 1e-5
        # on recorded QPs, with margin for this first, poorly conditioned step
        assert np.allclose(u0, res.input, atol=1e-4)


# ------------------------------------------------------------------ OCA rows


def di_with_obstacle(**changes):
    model = DoubleIntegrator(mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    settings = MPCSettings(obstacle_responsibility=1.0, **changes)
    leader = make_leader("line", start=[0.0, 0.0], velocity=[0.3, 0.0])
    c = VOMPCController(model, settings, leader, safety_radius=0.3, n_obstacles=1)
    obstacles = Obstacles([[3.0, 0.05]], [[-0.2, 0.0]], [0.3])
    return model, c, obstacles


def test_oca_rows_are_the_geometric_half_planes_at_the_guess():
    model, c, obstacles = di_with_obstacle(passing_angle=0.0)
    x0 = model.make_state([0.0, 0.0], [0.3, 0.0])
    res = c.make_step(x0, 0.0, obstacles)
    s = c.settings
    hp = res.halfplanes
    assert hp.sources == (("obstacle", 0),)
    # First step: the guess is the zero-input rollout (constant velocity for a point mass).
    for k in range(s.horizon):
        p_a = np.array([0.3 * k * s.dt, 0.0])
        p_b = obstacles.positions[0] + k * s.dt * obstacles.velocities[0]
        expected = oca_halfplane(
            p_a, [0.3, 0.0], p_b, obstacles.velocities[0], 0.3 + 0.3, s.tau, s.dt, 1.0
        )
        assert np.allclose(hp.normals[k, 0], expected.normal, atol=1e-12), k
        assert hp.offsets[k, 0] == pytest.approx(expected.offset, abs=1e-12), k
        assert np.allclose(hp.relative_position[k, 0], p_b - p_a)
        assert np.allclose(hp.relative_velocity[k, 0], [0.5, 0.0])
    assert np.all(hp.radius == pytest.approx(0.6))
    assert np.any(hp.inside)  # head-on: the rows must do something


def test_passing_angle_turns_each_row_about_its_boundary_point():
    angle = 0.1
    model, plain, obstacles = di_with_obstacle(passing_angle=0.0)
    _, turned, _ = di_with_obstacle(passing_angle=angle)
    x0 = model.make_state([0.0, 0.0], [0.3, 0.0])
    a = plain.make_step(x0, 0.0, obstacles).halfplanes
    b = turned.make_step(x0, 0.0, obstacles).halfplanes
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    np.testing.assert_allclose(b.normals, a.normals @ rot.T, atol=1e-12)
    # both lines pass through the boundary point v_a + r u of eq. (13) (r = 1 here)
    point = np.array([0.3, 0.0]) + a.escape
    np.testing.assert_allclose(np.einsum("kmi,kmi->km", a.normals, point), a.offsets, atol=1e-12)
    np.testing.assert_allclose(np.einsum("kmi,kmi->km", b.normals, point), b.offsets, atol=1e-12)
    # counterclockwise: a head-on row (normal along +x) now favours velocities to the right
    k = int(np.argmax(a.inside[:, 0]))
    assert b.normals[k, 0, 1] > 0 > b.normals[k, 0, 1] - 2 * np.sin(angle)


def test_planned_velocities_satisfy_every_row_up_to_the_slack():
    """Responsibility 1 against one obstacle: `n . v_{k+1} <= offset + s` on the plan."""
    model, c, obstacles = di_with_obstacle(vo_steps=20)  # the paper's rows on every step
    x = model.make_state([0.0, 0.0], [0.3, 0.0])
    dt = c.settings.dt
    min_distance, used_slack = np.inf, 0.0
    for k in range(40):
        res = c.make_step(x, k * dt, obstacles)
        hp = res.halfplanes
        v = res.states[1:, 2:]  # world velocity of the point mass, exact in the QP
        violation = np.einsum("ki,ki->k", hp.normals[:, 0], v) - hp.offsets[:, 0]
        assert np.allclose(violation, hp.violation[:, 0], atol=1e-12)
        assert np.all(violation <= res.slack[0] + 1e-7)
        # Exact L1 penalty: slack is used only as far as a row needs it.
        assert res.slack[0] == pytest.approx(max(0.0, violation.max()), abs=1e-7)
        used_slack = max(used_slack, res.slack[0])
        x = model.step(x, res.input, dt)
        obstacles = Obstacles(
            obstacles.positions + dt * obstacles.velocities, obstacles.velocities, obstacles.radii
        )
        min_distance = min(min_distance, float(np.linalg.norm(x[:2] - obstacles.positions[0])))
    # The robot (body radius well inside the 0.3 m safety radius) never touches the disc.
    assert min_distance > 0.3 + 0.1


def test_separation_rows_are_tangent_half_planes_of_the_inflated_disc_at_the_guess():
    model, c, obstacles = di_with_obstacle(passing_angle=0.0)
    s = c.settings
    N, dt, K = s.horizon, s.dt, s.vo_steps
    x0 = model.make_state([0.0, 0.0], [0.3, 0.0])
    stage = c.build_stage(x0, 0.0, obstacles)
    # First step: the guess is the zero-input rollout, constant velocity for a point mass.
    guess = x0[:2] + 0.3 * dt * np.arange(N + 1)[:, None] * np.array([1.0, 0.0])
    centres = obstacles.positions[0] + dt * np.arange(N + 1)[:, None] * obstacles.velocities[0]
    r = 0.3 + 0.3
    for k in range(K, N):
        gap = guess[k + 1] - centres[k + 1]
        n = gap / np.linalg.norm(gap)
        move = gap - (guess[k] - centres[k])
        across = move - (move @ n) * n  # the chord's length across the line of sight
        r_eff = np.sqrt(r**2 + 0.25 * across @ across)
        # row: -n . p_{k+1} <= -(n . o_{k+1} + r_eff) on the state's position entries
        np.testing.assert_allclose(stage.G[k, 0, :2], -n, atol=1e-12)
        np.testing.assert_allclose(stage.G[k, 0, 2:], 0.0, atol=0)
        assert stage.h[k, 0] == pytest.approx(-(n @ centres[k + 1] + r_eff), abs=1e-12)
        # at the guess, the row's margin is the distance to the inflated disc
        margin = stage.h[k, 0] - stage.G[k, 0, :2] @ guess[k + 1]
        assert margin == pytest.approx(np.linalg.norm(gap) - r_eff, abs=1e-12)
        # a chord of that length across the line of sight, ending on the inflated circle,
        # dips exactly to the true radius at its middle
        half = 0.5 * np.sqrt(across @ across)
        assert np.sqrt(r_eff**2 - half**2) == pytest.approx(r, abs=1e-12)


def test_rows_of_a_disc_closing_along_the_line_of_sight_turn_by_the_passing_angle():
    angle = 0.1
    model, plain, obstacles = di_with_obstacle(passing_angle=0.0)
    _, turned, _ = di_with_obstacle(passing_angle=angle)
    x0 = model.make_state([0.0, 0.0], [0.3, 0.0])
    a = plain.build_stage(x0, 0.0, obstacles)
    b = turned.build_stage(x0, 0.0, obstacles)
    rot = np.array([[np.cos(angle), np.sin(angle)], [-np.sin(angle), np.cos(angle)]])
    s = plain.settings
    dt = s.dt
    # the zero-input guess: constant velocity; the obstacle comes head on along the line
    guess = x0[:2] + 0.3 * dt * np.arange(s.horizon + 1)[:, None] * np.array([1.0, 0.0])
    centres = (
        obstacles.positions[0] + dt * np.arange(s.horizon + 1)[:, None] * (obstacles.velocities[0])
    )
    turned_rows = 0
    for k in range(s.vo_steps, s.horizon):
        n = -a.G[k, 0, :2]
        gap = guess[k + 1] - centres[k + 1]
        move = gap - (guess[k] - centres[k])
        along = move @ gap / np.linalg.norm(gap)
        closing = along < 0 and (move @ move - along**2) < 0.25 * along**2
        want = rot @ n if closing else n
        np.testing.assert_allclose(-b.G[k, 0, :2], want, atol=1e-12)
        turned_rows += bool(closing)
        # the plain row is n . p >= n . o + r'; its tangent point o + r' n is on the turned line
        o = plain.separation_discs(obstacles, None)[0][k, 0]
        r_eff = -a.h[k, 0] - n @ o
        tangent = o + r_eff * n
        assert -b.G[k, 0, :2] @ tangent == pytest.approx(-b.h[k, 0], abs=1e-9)
    assert 0 < turned_rows < s.horizon - s.vo_steps  # closing rows turn, the others do not


def test_planned_positions_keep_the_separation_up_to_the_slack():
    """Default rows: OCA on the first step, separation beyond; the plan keeps the disc."""
    model, c, obstacles = di_with_obstacle()
    s = c.settings
    x = model.make_state([0.0, 0.0], [0.3, 0.0])
    dt, N = s.dt, s.horizon
    closest = np.inf
    for k in range(40):
        res = c.make_step(x, k * dt, obstacles)
        centres, radius = c.separation_discs(obstacles, None)
        distance = np.linalg.norm(res.positions[1:] - centres[:, 0], axis=1)
        # every row beyond the first holds up to its slack (the plan is exact for a point
        # mass), and the largest slack of the source bounds each row's
        assert np.all(distance[s.vo_steps :] >= radius[0] - res.slack[0] - 1e-7)
        x = model.step(x, res.input, dt)
        obstacles = Obstacles(
            obstacles.positions + dt * obstacles.velocities, obstacles.velocities, obstacles.radii
        )
        closest = min(closest, float(np.linalg.norm(x[:2] - obstacles.positions[0])))
    assert N > s.vo_steps
    assert closest > 0.3 + 0.1


def test_without_obstacle_avoidance_there_are_no_obstacle_rows():
    model, c, obstacles = di_with_obstacle(avoid_obstacles=False)
    res = c.make_step(model.make_state([0.0, 0.0], [0.3, 0.0]), 0.0, obstacles)
    assert res.halfplanes.used == 0
    assert res.slack.shape == (0,)


def _pair(avoid_robots=True, passing_angle=0.0):
    model = DoubleIntegrator(mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    settings = MPCSettings(avoid_robots=avoid_robots, passing_angle=passing_angle)
    N = settings.horizon
    states = np.array(
        [model.make_state([0.0, 0.0], [0.2, 0.0]), model.make_state([2, 0], [-0.2, 0])]
    )
    team = TeamPlan(
        states[:, None, :2] + np.arange(N + 1)[None, :, None] * 0.5 * states[:, None, 2:],
        np.repeat(states[:, None, 2:], N + 1, axis=1),
        np.full(2, 0.2),
    )
    c = VOMPCController(model, settings, CRUISE, index=0, n_robots=2)
    return model, c, states, team


def test_reciprocal_robot_rows_are_on_by_default():
    _, c, states, team = _pair()
    assert c.settings.avoid_robots
    res = c.make_step(states[0], 0.0, None, team)
    assert res.halfplanes.sources == (("robot", 1),)
    p_b = team.positions[1, 0]
    expected = oca_halfplane(
        states[0, :2],
        states[0, 2:],
        p_b,
        team.velocities[1, 0],
        0.3 + 0.2,
        c.settings.tau,
        c.settings.dt,
        c.settings.robot_responsibility,
    )
    assert np.allclose(res.halfplanes.normals[0, 0], expected.normal, atol=1e-12)
    assert res.halfplanes.offsets[0, 0] == pytest.approx(expected.offset, abs=1e-12)


def test_robot_rows_can_be_switched_off():
    _, c, states, team = _pair(avoid_robots=False)
    res = c.make_step(states[0], 0.0, None, team)
    assert not any(kind == "robot" for kind, _ in res.halfplanes.sources)
    assert c.structure.slots == 0


# -------------------------------------------------------------------- slots


def test_slots_grow_when_more_obstacles_appear():
    model, c, obstacles = di_with_obstacle()
    x0 = model.make_state([0.0, 0.0], [0.3, 0.0])
    c.make_step(x0, 0.0, obstacles)
    assert c.structure.slots == 1
    old_solver = c.solver
    three = Obstacles(
        [[3.0, 0.05], [2.0, 2.0], [-2.0, -1.0]], [[-0.2, 0.0], [0.0, -0.2], [0.1, 0.1]], [0.3] * 3
    )
    res = c.make_step(x0, c.settings.dt, three)
    assert c.structure.slots == 3
    assert c.solver is not old_solver
    assert res.halfplanes.used == 3
    assert res.halfplanes.sources == tuple(("obstacle", j) for j in range(3))
    assert res.slack.shape == (3,)
    # Fewer obstacles again: the slots stay and the unused ones are inert.
    res = c.make_step(x0, 2 * c.settings.dt, obstacles)
    assert c.structure.slots == 3
    assert res.halfplanes.used == 1


def test_unused_slots_are_inert_zero_rows():
    model, _, obstacles = di_with_obstacle()
    x0 = model.make_state([0.0, 0.0], [0.3, 0.0])
    leader = make_leader("line", start=[0.0, 0.0], velocity=[0.3, 0.0])
    exact = VOMPCController(model, MPCSettings(), leader, n_obstacles=1)
    wide = VOMPCController(model, MPCSettings(halfplane_slots=4), leader, n_obstacles=1)
    assert wide.structure.slots == 4
    stage = wide.build_stage(x0, 0.0, obstacles)
    assert np.all(stage.G[:, 1:] == 0.0)
    assert np.all(stage.h[:, 1:] == 1.0)
    a = exact.make_step(x0, 0.0, obstacles)
    b = wide.make_step(x0, 0.0, obstacles)
    assert np.allclose(a.inputs, b.inputs, atol=1e-8)
    assert b.halfplanes.used == 1
    assert b.slack.shape == (1,)


# ---------------------------------------------------------------- fallbacks


def fail_with(result):
    """A `_solve_qp` replacement: return a status, raise, or return NaN."""

    def solve_qp(qp):
        if result == "raise":
            raise RuntimeError("solver crashed")
        if result == "nan":
            return np.full(qp.n, np.nan), "solved", 1
        return None, result, 1

    return solve_qp


FAILURES = {
    "max_iter": "max_iter",
    "raise": "error: RuntimeError: solver crashed",
    "nan": "non_finite_output",
}


@pytest.fixture
def fallback_case(asr):
    x0 = asr.make_state(*X0_ASR_ARGS)

    def make(**changes):
        return asr_controller(asr, solver="daqp", **changes)

    return asr, x0, make


@pytest.mark.parametrize("failure", sorted(FAILURES))
def test_failed_solver_falls_back_to_another_backend(fallback_case, failure):
    _asr, x0, make = fallback_case
    good = make().make_step(x0, 0.0)
    c = make(fallback_solvers=("piqp",))
    c.solver._solve_qp = fail_with(failure)
    res = c.make_step(x0, 0.0)
    assert res.fallback == "backend"
    assert res.status == FAILURES[failure]
    assert res.solver == "piqp"
    assert res.attempts == [("direct", "daqp", FAILURES[failure]), ("direct", "piqp", "solved")]
    assert np.allclose(res.input, good.input, atol=1e-5)


def test_without_a_working_solver_the_shifted_plan_is_used(fallback_case):
    asr, x0, make = fallback_case
    c = make(fallback_solvers=())
    first = c.make_step(x0, 0.0)
    c.solver._solve_qp = fail_with("max_iter")
    dt = c.settings.dt
    x1 = asr.step(x0, first.input, dt)
    res = c.make_step(x1, dt)
    assert res.fallback == "shifted_plan"
    assert res.status == "max_iter"
    assert res.solver == ""
    assert res.attempts == [("direct", "daqp", "max_iter")]
    U = np.vstack([first.inputs[1:], first.inputs[-1:]])
    assert np.allclose(res.inputs, U)
    assert np.allclose(res.input, first.inputs[1])
    assert np.allclose(res.states, asr.rollout(x1, U, dt, c.substeps))
    assert math.isnan(res.objective)


def test_failing_again_at_the_same_time_replays_the_plan_unshifted(fallback_case):
    _asr, x0, make = fallback_case
    c = make(fallback_solvers=())
    first = c.make_step(x0, 0.0)
    c.solver._solve_qp = fail_with("raise")
    res = c.make_step(x0, 0.0)
    assert res.fallback == "shifted_plan"
    assert np.allclose(res.inputs, first.inputs)


def test_without_a_plan_the_robot_brakes(fallback_case, monkeypatch):
    asr, x0, make = fallback_case
    c = make(fallback_solvers=("piqp",))
    c.solver._solve_qp = fail_with("nan")
    monkeypatch.setattr(PiqpDirect, "_solve_qp", lambda self, qp: fail_with("max_iter")(qp))
    res = c.make_step(x0, 0.0)
    assert res.fallback == "brake"
    assert res.attempts == [("direct", "daqp", "non_finite_output"), ("direct", "piqp", "max_iter")]
    assert np.allclose(res.input, asr.brake_input(x0))
    assert np.all(np.abs(res.inputs) <= asr.input_bound + 1e-12)
    assert np.allclose(res.states, asr.rollout(x0, res.inputs, c.settings.dt, c.substeps))
    assert res.fallback in FALLBACK_KINDS


def test_a_failed_later_iteration_keeps_the_earlier_plan(fallback_case):
    _asr, x0, make = fallback_case
    c = make(max_iterations=4, fallback_solvers=())
    solve = type(c.solver)._solve_qp.__get__(c.solver)
    calls = []

    def first_only(qp):
        calls.append(1)
        return solve(qp) if len(calls) == 1 else (None, "max_iter", 1)

    c.solver._solve_qp = first_only
    res = c.make_step(x0, 0.0)
    single = make().make_step(x0, 0.0)
    assert res.fallback == "none"
    assert res.iterations == 2
    assert [a[2] for a in res.attempts] == ["solved", "max_iter"]
    assert np.allclose(res.inputs, single.inputs, atol=1e-9)


def test_scripted_failure_really_is_a_failed_solution(asr):
    """The monkeypatching above goes through the unit's contract (a QPSolution)."""
    c = asr_controller(asr, solver="daqp")
    c.solver._solve_qp = fail_with("max_iter")
    sol = c.solver.solve(c.build_stage(asr.make_state(*X0_ASR_ARGS), 0.0))
    assert isinstance(sol, QPSolution)
    assert not sol.found
