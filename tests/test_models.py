"""Tests of vompc_edu.models against analytic answers, finite differences and scipy."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vompc_edu.models import (
    MODELS,
    WATER_DENSITY,
    ASRModel,
    ASRParams,
    DoubleIntegrator,
    make_model,
)

# A non-spherical variant: unequal added masses switch on the Munk moment (m22 - m11) u v
# and the asymmetric Coriolis terms, so sign errors there cannot hide behind symmetry.
LOPSIDED = dataclasses.replace(
    ASRParams(),
    added_mass_sway=12.0,
    added_inertia_yaw=0.02,
    linear_damping_sway=2.5,
    quadratic_damping_sway=30.0,
    quadratic_damping_yaw=0.3,
)

MODEL_CASES = {
    "asr": lambda: ASRModel(),
    "asr_lopsided": lambda: ASRModel(LOPSIDED),
    "double_integrator": lambda: DoubleIntegrator(mass=2.0, input_bound=(1.5, 0.5)),
    "double_integrator_damped": lambda: DoubleIntegrator(mass=2.0, linear_damping=0.7),
}


@pytest.fixture(params=sorted(MODEL_CASES))
def model(request):
    return MODEL_CASES[request.param]()


def random_states(model, rng, n, speed=0.5):
    """States with every velocity component at least 0.05 away from zero.

    ``|u| u`` has a second-derivative jump at zero; keeping away from it keeps central
    differences second-order accurate.
    """
    x = np.zeros((n, model.nx))
    x[:, :2] = rng.uniform(-3.0, 3.0, (n, 2))
    if isinstance(model, ASRModel):
        x[:, 2] = rng.uniform(-np.pi, np.pi, n)
        vel = slice(3, 6)
        nvel = 3
    else:
        vel = slice(2, 4)
        nvel = 2
    mag = rng.uniform(0.05, speed, (n, nvel))
    x[:, vel] = mag * rng.choice([-1.0, 1.0], (n, nvel))
    return x


def random_inputs(model, rng, n):
    return rng.uniform(-1.0, 1.0, (n, model.nu)) * model.input_bound


def central_jacobian(fun, z, eps):
    """d fun / d z by central differences, batched: z (N, n) -> (N, m, n)."""
    n = z.shape[-1]
    e = np.eye(n) * eps
    fp = fun(z[:, None, :] + e)
    fm = fun(z[:, None, :] - e)
    return np.swapaxes((fp - fm) / (2.0 * eps), -1, -2)


# ----------------------------------------------------------------------------- Jacobians
def test_continuous_jacobians_match_central_differences(model):
    rng = np.random.default_rng(1)
    x = random_states(model, rng, 40)
    u = random_inputs(model, rng, 40)
    a, b = model.jacobians(x, u)
    a_fd = central_jacobian(lambda xx: model.f(xx, u[:, None, :]), x, 1e-6)
    b_fd = central_jacobian(lambda uu: model.f(x[:, None, :], uu), u, 1e-6)
    np.testing.assert_allclose(a, a_fd, rtol=0, atol=1e-8)
    np.testing.assert_allclose(b, b_fd, rtol=0, atol=1e-8)


@pytest.mark.parametrize(("dt", "substeps"), [(0.5, None), (0.3, 3)])
def test_discrete_jacobians_match_central_differences(model, dt, substeps):
    rng = np.random.default_rng(2)
    x = random_states(model, rng, 30)
    u = random_inputs(model, rng, 30)
    x_next, a, b = model.step_with_jacobians(x, u, dt, substeps)
    np.testing.assert_allclose(x_next, model.step(x, u, dt, substeps), rtol=0, atol=1e-14)
    a_fd = central_jacobian(lambda xx: model.step(xx, u[:, None, :], dt, substeps), x, 1e-6)
    b_fd = central_jacobian(lambda uu: model.step(x[:, None, :], uu, dt, substeps), u, 1e-6)
    np.testing.assert_allclose(a, a_fd, rtol=0, atol=1e-7)
    np.testing.assert_allclose(b, b_fd, rtol=0, atol=1e-7)


def test_step_matches_scipy_integration_of_f(model):
    """The compiled RK4 kernel converges to the exact flow of ``f``.

    Many sub-steps: velocity components that change sign cross the kink of ``|u| u``,
    where RK4 drops to third order.
    """
    rng = np.random.default_rng(3)
    x = random_states(model, rng, 5)
    u = random_inputs(model, rng, 5)
    dt = 0.5
    fine = model.step(x, u, dt, substeps=1024)
    for xi, ui, got in zip(x, u, fine, strict=True):
        ref = solve_ivp(
            lambda _t, y, ui=ui: model.f(y, ui),
            (0.0, dt),
            xi,
            method="DOP853",
            rtol=1e-12,
            atol=1e-13,
        ).y[:, -1]
        np.testing.assert_allclose(got, ref, rtol=0, atol=5e-9)


# ----------------------------------------------------------------------------- RK4
def test_rk4_error_shrinks_at_fourth_order():
    model = ASRModel(LOPSIDED)
    x0 = np.array([0.3, -0.2, 0.4, 0.35, 0.25, 0.1])
    tau = np.array([2.0, 3.0, 0.5])
    dt = 1.0
    # precondition: no velocity component changes sign, so f is smooth along the path
    path = model.rollout(x0, np.tile(tau, (200, 1)), dt / 200)
    assert np.all(path[:, 3:] > 0.05)
    reference = model.step(x0, tau, dt, substeps=2048)
    counts = np.array([8, 16, 32, 64])
    errors = [np.abs(model.step(x0, tau, dt, substeps=int(n)) - reference).max() for n in counts]
    slope = np.polyfit(np.log(dt / counts), np.log(errors), 1)[0]
    assert abs(slope - 4.0) < 0.3, (slope, errors)
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 12.0) & (ratios < 20.0)), ratios


def test_double_integrator_discretisation_is_exact():
    model = DoubleIntegrator(mass=2.5)
    rng = np.random.default_rng(4)
    x = rng.normal(size=(50, 4))
    u = rng.normal(size=(50, 2))
    dt = rng.uniform(0.1, 3.0, (50, 1))
    got = np.stack([model.step(xi, ui, float(d[0])) for xi, ui, d in zip(x, u, dt, strict=True)])
    p, v = x[:, :2], x[:, 2:]
    expected = np.concatenate((p + v * dt + u * dt**2 / (2 * 2.5), v + u * dt / 2.5), axis=1)
    np.testing.assert_allclose(got, expected, rtol=1e-13, atol=1e-13)
    _, a, b = model.step_with_jacobians(x[0], u[0], 1.5)
    eye = np.eye(2)
    np.testing.assert_allclose(a, np.block([[eye, 1.5 * eye], [0 * eye, eye]]), atol=1e-15)
    np.testing.assert_allclose(b, np.vstack((1.5**2 / 5.0 * eye, 1.5 / 2.5 * eye)), atol=1e-15)


# ----------------------------------------------------------------------------- energy
def test_kinetic_energy_decays_monotonically_without_input(model):
    rng = np.random.default_rng(5)
    x0 = random_states(model, rng, 64, speed=0.6)
    us = np.zeros((40, 64, model.nu))
    xs = model.rollout(x0, us, 0.5)
    energy = model.kinetic_energy(xs)
    if isinstance(model, DoubleIntegrator) and model.linear_damping == 0.0:
        np.testing.assert_allclose(energy, np.broadcast_to(energy[0], energy.shape), rtol=1e-12)
    else:
        assert np.all(np.diff(energy, axis=0) < 0.0)


def test_coriolis_matrix_is_skew_symmetric_so_it_does_no_work():
    model = ASRModel(LOPSIDED)
    nu = np.random.default_rng(6).normal(size=(20, 3))
    c = model.coriolis_matrix(nu)
    np.testing.assert_allclose(c, -np.swapaxes(c, -1, -2), atol=0)
    # hence dT/dt = nu^T (tau - D nu): check against f
    x = np.concatenate((np.zeros((20, 3)), nu), axis=1)
    tau = np.random.default_rng(7).normal(size=(20, 3))
    rate = np.sum(nu * (model.mass_matrix() @ model.f(x, tau)[:, 3:, None])[..., 0], axis=-1)
    dnu = (model.damping_matrix(nu) @ nu[..., None])[..., 0]
    np.testing.assert_allclose(rate, np.sum(nu * (tau - dnu), axis=-1), rtol=1e-12, atol=1e-12)


def test_asr_f_equals_the_matrix_form_of_eq3():
    """The compiled ``f`` against ``J(psi) nu`` and ``M^-1 (tau - C nu - D nu)`` in numpy."""
    for model in (ASRModel(), ASRModel(LOPSIDED)):
        rng = np.random.default_rng(16)
        x = random_states(model, rng, 30)
        x[:3, 3:5] = 0.0  # at rest horizontally: |nu_h| = 0
        tau = random_inputs(model, rng, 30)
        psi, nu = x[:, 2], x[:, 3:]
        c, s = np.cos(psi), np.sin(psi)
        rot = np.zeros((30, 3, 3))
        rot[:, 0, 0], rot[:, 0, 1], rot[:, 1, 0], rot[:, 1, 1] = c, -s, s, c
        rot[:, 2, 2] = 1.0
        forces = (
            tau - ((model.coriolis_matrix(nu) + model.damping_matrix(nu)) @ nu[..., None])[..., 0]
        )
        expected = np.concatenate(
            ((rot @ nu[..., None])[..., 0], np.linalg.solve(model.mass_matrix(), forces.T).T),
            axis=1,
        )
        np.testing.assert_allclose(model.f(x, tau), expected, rtol=1e-13, atol=1e-14)


def test_asr_jacobians_at_rest_are_the_finite_limits():
    """``u^2 / |nu_h|`` and ``u v / |nu_h|`` vanish at rest and stay bounded near it."""
    model = ASRModel(LOPSIDED)
    tau = np.array([1.0, -2.0, 0.5])
    for speed in (0.0, 1e-310, 1e-160):  # rest, subnormal, squares underflow
        x = np.array([0.0, 0.0, 0.3, speed, -speed, 0.0])
        a, _ = model.jacobians(x, tau)
        assert np.all(np.isfinite(a))
        m11, m22 = model.m11, model.m22
        p = model.params
        np.testing.assert_allclose(a[3, 3], -p.linear_damping_surge / m11, rtol=1e-12)
        np.testing.assert_allclose(a[4, 4], -p.linear_damping_sway / m22, rtol=1e-12)
        np.testing.assert_allclose(a[3, 4], 0.0, atol=1e-150)
        np.testing.assert_allclose(a[4, 3], 0.0, atol=1e-150)
        _, a_d, b_d = model.step_with_jacobians(x, tau, 0.5)
        assert np.all(np.isfinite(a_d))
        assert np.all(np.isfinite(b_d))


def test_world_velocity_is_the_position_rate_whatever_the_input(model):
    rng = np.random.default_rng(17)
    x = random_states(model, rng, 12)
    u = random_inputs(model, rng, 12)
    np.testing.assert_array_equal(model.world_velocity(x), model.f(x, u)[:, :2])
    a, _ = model.jacobians(x, u)
    np.testing.assert_array_equal(model.world_velocity_jacobian(x), a[:, :2, :])


# ----------------------------------------------------------------------------- linearize
def test_linearize_is_exact_at_the_point_and_first_order_nearby(model):
    rng = np.random.default_rng(8)
    x = random_states(model, rng, 100)
    u = random_inputs(model, rng, 100)
    dt = 0.5
    a, b, c = model.linearize(x, u, dt)
    affine = (a @ x[..., None])[..., 0] + (b @ u[..., None])[..., 0] + c
    np.testing.assert_allclose(affine, model.step(x, u, dt), rtol=0, atol=1e-12)
    a2, b2, c2 = model.linearize_trajectory(x, u, dt)
    np.testing.assert_array_equal(a2, a)
    np.testing.assert_array_equal(b2, b)
    np.testing.assert_array_equal(c2, c)
    if isinstance(model, DoubleIntegrator):
        return  # linear: the affine model is exact everywhere (covered above)
    # |u| u is not twice differentiable at 0: keep the samples whose velocities stay
    # clear of zero over the step, where the remainder is second order
    path = model.rollout(x, np.broadcast_to(u, (50, *u.shape)), dt / 50)
    smooth = np.all(np.abs(path[..., 3:]) > 0.03, axis=(0, 2))
    assert smooth.sum() >= 10
    x, u, a, b, c = x[smooth], u[smooth], a[smooth], b[smooth], c[smooth]
    dx = rng.normal(size=x.shape) * 0.01
    # input perturbations that change each velocity by about the same amount [m/s]
    du = rng.normal(size=u.shape) * 0.02 * np.diag(model.mass_matrix())
    errors = []
    for scale in (1.0, 0.5, 0.25):
        xp, up = x + scale * dx, u + scale * du
        pred = (a @ xp[..., None])[..., 0] + (b @ up[..., None])[..., 0] + c
        errors.append(np.abs(pred - model.step(xp, up, dt)).max(axis=-1))
    errors = np.array(errors)
    ratios = errors[:-1] / errors[1:]
    assert np.all((ratios > 3.5) & (ratios < 4.5)), ratios


def test_sphere_world_acceleration_does_not_depend_on_yaw_rate():
    """For m11 = m22 the Coriolis terms cancel the turning of the body frame."""
    model = ASRModel()
    rng = np.random.default_rng(15)
    x = random_states(model, rng, 10)
    tau = random_inputs(model, rng, 10)
    spun = x.copy()
    spun[:, 5] = rng.uniform(-6.0, 6.0, 10)

    def world_acceleration(xx):
        return (model.world_velocity_jacobian(xx) @ model.f(xx, tau)[..., None])[..., 0]

    np.testing.assert_allclose(world_acceleration(spun), world_acceleration(x), atol=1e-14)
    lopsided = ASRModel(LOPSIDED)
    wa = lopsided.world_velocity_jacobian(spun) @ lopsided.f(spun, tau)[..., None]
    wb = lopsided.world_velocity_jacobian(x) @ lopsided.f(x, tau)[..., None]
    assert np.abs(wa - wb).max() > 1e-3  # not so for unequal added masses


def test_kinematics_reduce_to_paper_eq1_at_zero_heading():
    """Eq. (1) of the paper, eta_dot = v, is the psi = 0 case of eta_dot = J(psi) nu."""
    model = ASRModel()
    x = np.array([1.0, 2.0, 0.0, 0.3, -0.2, 0.1])
    np.testing.assert_allclose(model.f(x, np.zeros(3))[:3], x[3:], atol=0)


# ----------------------------------------------------------------------------- batching
def test_batched_calls_equal_per_sample_calls(model):
    rng = np.random.default_rng(9)
    x = random_states(model, rng, 6).reshape(2, 3, model.nx)
    u = random_inputs(model, rng, 6).reshape(2, 3, model.nu)
    dt = 0.4
    batched = {
        "step": model.step(x, u, dt),
        "swj": model.step_with_jacobians(x, u, dt),
        "lin": model.linearize(x, u, dt),
        "f": model.f(x, u),
        "jac": model.jacobians(x, u),
        "wv": model.world_velocity(x),
        "wvj": model.world_velocity_jacobian(x),
        "brake": model.brake_input(x),
        "energy": model.kinetic_energy(x),
    }
    for i in range(2):
        for j in range(3):
            xi, ui = x[i, j], u[i, j]
            single = {
                "step": model.step(xi, ui, dt),
                "swj": model.step_with_jacobians(xi, ui, dt),
                "lin": model.linearize(xi, ui, dt),
                "f": model.f(xi, ui),
                "jac": model.jacobians(xi, ui),
                "wv": model.world_velocity(xi),
                "wvj": model.world_velocity_jacobian(xi),
                "brake": model.brake_input(xi),
                "energy": model.kinetic_energy(xi),
            }
            for key, value in single.items():
                got = batched[key]
                if isinstance(value, tuple):
                    for g, s in zip(got, value, strict=True):
                        np.testing.assert_allclose(g[i, j], s, rtol=1e-13, atol=1e-14)
                else:
                    np.testing.assert_allclose(got[i, j], value, rtol=1e-13, atol=1e-14)
    # one state against many inputs broadcasts like explicit copies
    xs = np.broadcast_to(x[0, 0], (3, model.nx))
    np.testing.assert_allclose(model.step(x[0, 0], u[0], dt), model.step(xs, u[0], dt))
    # batched rollout of several robots equals separate rollouts
    us = np.stack([u[0], u[1]])  # (2 periods, 3 robots, nu)
    traj = model.rollout(x[0], us, dt)
    for j in range(3):
        np.testing.assert_allclose(traj[:, j], model.rollout(x[0, j], us[:, j], dt), atol=1e-14)


def _all_outputs(model, x, u, dt=0.4):
    """Every batched public function of ``(x, u)``, by name."""
    return {
        "step": model.step(x, u, dt),
        "swj": model.step_with_jacobians(x, u, dt),
        "lin": model.linearize(x, u, dt),
        "f": model.f(x, u),
        "jac": model.jacobians(x, u),
        "wv": model.world_velocity(x),
        "wvj": model.world_velocity_jacobian(x),
    }


def _assert_outputs_equal(got, expected):
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        values = value if isinstance(value, tuple) else (value,)
        gots = got[key] if isinstance(got[key], tuple) else (got[key],)
        for g, e in zip(gots, values, strict=True):
            assert g.shape == e.shape, key
            np.testing.assert_array_equal(g, e, err_msg=key)


def test_batch_of_one_equals_the_single_state(model):
    rng = np.random.default_rng(18)
    x = random_states(model, rng, 1)
    u = random_inputs(model, rng, 1)
    batched = _all_outputs(model, x, u)
    single = _all_outputs(model, x[0], u[0])
    for key, value in single.items():
        values = value if isinstance(value, tuple) else (value,)
        gots = batched[key] if isinstance(batched[key], tuple) else (batched[key],)
        for g, s in zip(gots, values, strict=True):
            assert g.shape == (1, *s.shape), key
            np.testing.assert_array_equal(g[0], s, err_msg=key)
    traj = model.rollout(x, u[None], 0.4)
    assert traj.shape == (2, 1, model.nx)
    np.testing.assert_array_equal(traj[:, 0], model.rollout(x[0], u, 0.4))


def test_empty_batch_gives_empty_results_of_the_right_shapes(model):
    nx, nu = model.nx, model.nu
    for batch in ((0,), (2, 0)):
        x, u = np.zeros((*batch, nx)), np.zeros((*batch, nu))
        out = _all_outputs(model, x, u)
        assert out["step"].shape == (*batch, nx)
        assert [a.shape for a in out["swj"]] == [(*batch, nx), (*batch, nx, nx), (*batch, nx, nu)]
        assert [a.shape for a in out["lin"]] == [(*batch, nx, nx), (*batch, nx, nu), (*batch, nx)]
        assert out["f"].shape == (*batch, nx)
        assert [a.shape for a in out["jac"]] == [(*batch, nx, nx), (*batch, nx, nu)]
        assert out["wv"].shape == (*batch, 2)
        assert out["wvj"].shape == (*batch, 2, nx)
        assert model.rollout(x, np.zeros((5, *batch, nu)), 0.4).shape == (6, *batch, nx)
    # and an empty horizon
    assert model.rollout(np.zeros(nx), np.zeros((0, nu)), 0.4).shape == (1, nx)


def test_non_contiguous_integer_and_read_only_inputs_give_the_same_results(model):
    rng = np.random.default_rng(19)
    x = random_states(model, rng, 6)
    u = random_inputs(model, rng, 6)
    expected = _all_outputs(model, x, u)
    # strided views into larger arrays, and Fortran order
    x_wide = np.zeros((12, 2 * model.nx))
    x_wide[::2, ::2] = x
    u_wide = np.zeros((12, 2 * model.nu))
    u_wide[::2, ::2] = u
    _assert_outputs_equal(_all_outputs(model, x_wide[::2, ::2], u_wide[::2, ::2]), expected)
    _assert_outputs_equal(_all_outputs(model, np.asfortranarray(x), np.asfortranarray(u)), expected)
    frozen_x, frozen_u = x.copy(), u.copy()
    frozen_x.setflags(write=False)
    frozen_u.setflags(write=False)
    _assert_outputs_equal(_all_outputs(model, frozen_x, frozen_u), expected)
    # integers (and lists of them) are converted, as floats would be
    xi = np.round(x * 4).astype(np.int64)
    ui = np.round(u).astype(np.int32)
    _assert_outputs_equal(_all_outputs(model, xi, ui), _all_outputs(model, xi * 1.0, ui * 1.0))
    _assert_outputs_equal(
        _all_outputs(model, xi.tolist(), ui.tolist()), _all_outputs(model, xi * 1.0, ui * 1.0)
    )
    us = np.stack((u, u[::-1]))
    np.testing.assert_array_equal(
        model.rollout(xi, np.round(us).astype(int), 0.4), model.rollout(xi * 1.0, np.round(us), 0.4)
    )
    np.testing.assert_array_equal(
        model.rollout(x_wide[::2, ::2], us[:, ::-1][:, ::-1], 0.4), model.rollout(x, us, 0.4)
    )


def test_broadcasting_equals_explicit_copies(model):
    rng = np.random.default_rng(20)
    x = random_states(model, rng, 5).reshape(5, 1, model.nx)
    u = random_inputs(model, rng, 4).reshape(1, 4, model.nu)
    got = _all_outputs(model, x, u)
    xb = np.ascontiguousarray(np.broadcast_to(x, (5, 4, model.nx)))
    ub = np.ascontiguousarray(np.broadcast_to(u, (5, 4, model.nu)))
    expected = _all_outputs(model, xb, ub)
    # the read-outs depend on x only and keep its batch shape
    for key in ("wv", "wvj"):
        np.testing.assert_array_equal(got[key], expected[key][:, :1])
        got.pop(key), expected.pop(key)
    _assert_outputs_equal(got, expected)
    # one state against a batch of inputs, and a rollout of one robot under many inputs
    _assert_outputs_equal(
        {"step": model.step(x[0, 0], u[0], 0.4)}, {"step": model.step(xb[0], ub[0], 0.4)}
    )
    us = np.stack((u[0], u[0][::-1]))  # (2 periods, 4, nu)
    np.testing.assert_array_equal(
        model.rollout(x[0, 0], us, 0.4), model.rollout(np.tile(x[0, 0], (4, 1)), us, 0.4)
    )
    with pytest.raises(ValueError, match="broadcast"):
        model.step(np.zeros((3, model.nx)), np.zeros((2, model.nu)), 0.4)


def test_step_with_jacobians_steps_exactly_like_step(model):
    """The sensitivity kernel does the plain step's state arithmetic, bit for bit."""
    rng = np.random.default_rng(21)
    x = random_states(model, rng, 25)
    u = random_inputs(model, rng, 25)
    for substeps in (1, 2, 5):
        x_next, _, _ = model.step_with_jacobians(x, u, 0.3, substeps)
        np.testing.assert_array_equal(x_next, model.step(x, u, 0.3, substeps))


def test_each_compiled_entry_point_has_a_single_specialisation(model):
    """Whatever the layout or dtype of the arguments, the kernels see one array type."""
    rng = np.random.default_rng(22)
    x = random_states(model, rng, 4)
    u = random_inputs(model, rng, 4)
    frozen = x.copy()
    frozen.setflags(write=False)
    for xx, uu in ((x, u), (x.T.copy().T, u[::-1]), (x.astype(np.float32), u.astype(int)),
                   (frozen, u.tolist()), (x[0], u[0])):  # fmt: skip
        _all_outputs(model, xx, uu)
        model.rollout(xx, np.stack((uu, uu)), 0.4)
        model.step(xx, uu, 0.4, check=False)
        model.step_with_jacobians(xx, uu, 0.4, 2, check=False)
    # the unchecked horizon kernel takes what the controller gives it: C-contiguous float64
    n, nx, nu = 3, model.nx, model.nu
    out = (np.empty((n, nx)), np.empty((n, nx, nx)), np.empty((n, nx, nu)), np.empty((n, nx)),
           np.empty((n, 4, nx)), np.empty((n, 4)))  # fmt: skip
    assert model.linearise_into(x[:n].copy(), u[:n].copy(), 0.4, 2, out)
    for kernel in dataclasses.astuple(model._kernels):
        assert len(kernel.signatures) == 1, kernel


def test_unchecked_fast_path_gives_the_same_results(model):
    rng = np.random.default_rng(10)
    x = random_states(model, rng, 20)
    u = random_inputs(model, rng, 20)
    np.testing.assert_array_equal(model.step(x, u, 0.5, check=False), model.step(x, u, 0.5))
    for fast, slow in zip(
        model.linearize(x, u, 0.5, check=False), model.linearize(x, u, 0.5), strict=True
    ):
        np.testing.assert_array_equal(fast, slow)
    np.testing.assert_array_equal(
        model.rollout(x[0], u, 0.5, check=False), model.rollout(x[0], u, 0.5)
    )


# ----------------------------------------------------------------------------- world frame
def test_world_velocity_rotates_with_heading():
    model = ASRModel()
    rng = np.random.default_rng(11)
    x = random_states(model, rng, 10)
    turned = x.copy()
    turned[:, 2] += np.pi / 2
    w, wt = model.world_velocity(x), model.world_velocity(turned)
    np.testing.assert_allclose(wt, np.stack((-w[:, 1], w[:, 0]), axis=1), atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), np.linalg.norm(x[:, 3:5], axis=1))


def test_world_velocity_jacobian_matches_central_differences(model):
    rng = np.random.default_rng(12)
    x = random_states(model, rng, 15)
    fd = central_jacobian(model.world_velocity, x, 1e-6)
    np.testing.assert_allclose(model.world_velocity_jacobian(x), fd, rtol=0, atol=1e-9)


def test_make_state_reproduces_world_quantities(model):
    rng = np.random.default_rng(13)
    pos = rng.normal(size=(7, 2))
    vel = rng.normal(size=(7, 2))
    psi = rng.uniform(-3, 3, 7)
    x = model.make_state(pos, vel, psi)
    assert x.shape == (7, model.nx)
    np.testing.assert_allclose(model.position(x), pos, atol=0)
    np.testing.assert_allclose(model.world_velocity(x), vel, atol=1e-15)
    expected_heading = psi if isinstance(model, ASRModel) else np.zeros(7)
    np.testing.assert_allclose(model.heading(x), expected_heading, atol=0)
    single = model.make_state((1.0, 2.0))
    np.testing.assert_allclose(model.position(single), [1.0, 2.0])
    np.testing.assert_allclose(model.world_velocity(single), [0.0, 0.0])


# ----------------------------------------------------------------------------- max speed
@pytest.mark.parametrize("axis", [0, 1])
def test_asr_max_speed_is_a_steady_state_and_is_reached(axis):
    model = ASRModel()
    speed = model.max_speed()
    tau = np.zeros(3)
    tau[axis] = model.input_bound[axis]
    x_ss = np.zeros(6)
    x_ss[2] = 0.7  # any heading
    x_ss[3 + axis] = speed
    xdot = model.f(x_ss, tau)
    np.testing.assert_allclose(xdot[3:], 0.0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(xdot[:2]), speed, rtol=1e-14)
    xs = model.rollout(np.zeros(6), np.tile(tau, (120, 1)), 0.5)
    speeds = np.linalg.norm(model.world_velocity(xs), axis=1)
    assert abs(speeds[-1] - speed) < 1e-9
    assert np.all(speeds <= speed * (1 + 1e-12))


@pytest.mark.parametrize("dt", [0.5, 1.0, 2.0])
def test_min_substeps_keeps_the_stiff_yaw_spin_up_right(dt):
    model = ASRModel()
    top = model.max_yaw_rate()
    spin = np.tile([0.0, 0.0, model.input_bound[2]], (int(20 / dt), 1))
    n = model.min_substeps(dt)
    xs = model.rollout(np.zeros(6), spin, dt, substeps=n)
    assert abs(xs[-1, 5] - top) < 1e-9
    # the rate estimate is not loose: beyond RK4's limit h * rate = 2.78 the spin-up fails
    too_few = max(1, math.floor(dt * model.fastest_rate() / 3.0))
    try:
        bad = model.rollout(np.zeros(6), spin, dt, substeps=too_few)[-1, 5]
    except ValueError:  # diverged
        bad = math.nan
    assert not abs(bad - top) < 1e-3


def test_default_substeps_are_the_minimum_for_the_mpc_period():
    model = ASRModel()
    assert model.min_substeps(0.5) == model.substeps == 4
    p = ASRParams()
    top = model.max_yaw_rate()
    assert p.linear_damping_yaw * top + p.quadratic_damping_yaw * top**2 == pytest.approx(4.2)
    assert DoubleIntegrator().min_substeps(10.0) == 1


def test_asr_max_speed_under_paper_bound_is_plausible_for_a_small_sphere():
    speed = ASRModel().max_speed()
    assert 0.4 < speed < 0.6
    # the damping balance it solves
    p = ASRParams()
    assert math.isclose(
        p.linear_damping_surge * speed + p.quadratic_damping_surge * speed**2, 4.2, rel_tol=1e-12
    )


def test_double_integrator_max_speed_is_the_cap_or_the_terminal_speed():
    assert DoubleIntegrator(max_speed=0.8).max_speed() == 0.8
    damped = DoubleIntegrator(mass=2.0, input_bound=(1.0, 1.0), max_speed=None, linear_damping=4.0)
    speed = damped.max_speed()
    assert speed == pytest.approx(0.25)
    xdot = damped.f(np.array([0.0, 0.0, speed, 0.0]), np.array([1.0, 0.0]))
    np.testing.assert_allclose(xdot[2:], 0.0, atol=1e-15)
    xs = damped.rollout(np.zeros(4), np.tile([1.0, 0.0], (60, 1)), 0.5, substeps=4)
    assert abs(xs[-1, 2] - speed) < 1e-9
    assert DoubleIntegrator(max_speed=10.0, linear_damping=4.0).max_speed() == pytest.approx(0.25)


# ----------------------------------------------------------------------------- brake
def test_brake_input_drains_kinetic_energy_faster_than_zero_input(model):
    rng = np.random.default_rng(14)
    x = random_states(model, rng, 200, speed=0.6)
    brake = model.brake_input(x)
    assert np.all(np.abs(brake) <= model.input_bound)
    # instantaneous: dT/dt with the brake is lower (nu^T tau < 0)
    energy = model.kinetic_energy

    def energy_rate(uu):
        eps = 1e-6
        return (energy(x + eps * model.f(x, uu)) - energy(x - eps * model.f(x, uu))) / (2 * eps)

    assert np.all(energy_rate(brake) < energy_rate(np.zeros_like(brake)))
    # over one control period of the default length
    after_brake = energy(model.step(x, brake, 0.5))
    after_coast = energy(model.step(x, np.zeros_like(brake), 0.5))
    assert np.all(after_brake < after_coast)
    np.testing.assert_array_equal(model.brake_input(np.zeros(model.nx)), np.zeros(model.nu))


def test_clip_input_respects_bounds(model):
    u = np.array([10.0, -10.0, 0.1][: model.nu]) if model.nu == 3 else np.array([10.0, -0.1])
    clipped = model.clip_input(u)
    inside = np.abs(u) <= model.input_bound
    np.testing.assert_array_equal(clipped[inside], u[inside])
    np.testing.assert_array_equal(
        clipped[~inside], np.sign(u[~inside]) * model.input_bound[~inside]
    )


# ----------------------------------------------------------------------------- regularisation
def test_stage_regularisation_damps_only_the_yaw_rate():
    asr = ASRModel()
    weights = asr.stage_regularisation()
    assert weights.shape == (6,)
    assert asr.state_names[int(np.argmax(weights))] == "r"
    assert weights.sum() == 1.0
    np.testing.assert_array_equal(DoubleIntegrator().stage_regularisation(), np.zeros(4))


# ----------------------------------------------------------------------------- parameters
def test_default_asr_params_follow_the_sphere_derivation():
    p = ASRParams()
    assert p == ASRParams.from_sphere(0.3)
    volume = 4.0 / 3.0 * math.pi * 0.15**3
    assert p.mass == pytest.approx(WATER_DENSITY * volume)
    assert p.added_mass_surge == pytest.approx(0.5 * WATER_DENSITY * volume)
    assert p.quadratic_damping_surge == pytest.approx(
        0.5 * WATER_DENSITY * 0.47 * math.pi * 0.15**2
    )
    assert p.input_bound == (4.2, 4.2, 4.2)
    # the yaw drag gives one turn per second under the full yaw torque
    top = 2 * math.pi
    assert p.linear_damping_yaw * top + p.quadratic_damping_yaw * top**2 == pytest.approx(4.2)
    bigger = ASRParams.from_sphere(0.6)
    assert bigger.mass == pytest.approx(8 * p.mass)


def test_params_are_replaceable_and_revalidated():
    p = dataclasses.replace(ASRParams(), mass=20.0, input_bound=[3.0, 3.0, 1.0])
    model = ASRModel(p)
    np.testing.assert_array_equal(model.input_bound, [3.0, 3.0, 1.0])
    assert model.m11 == pytest.approx(20.0 + p.added_mass_surge)
    with pytest.raises(ValueError, match="quadratic_damping_surge: must be non-negative"):
        dataclasses.replace(ASRParams(), quadratic_damping_surge=-1.0)
    with pytest.raises(ValueError, match="linear_damping_yaw and quadratic_damping_yaw"):
        dataclasses.replace(ASRParams(), linear_damping_yaw=0.0, quadratic_damping_yaw=0.0)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_make_model_round_trips_params_dict(name):
    model = make_model(name)
    assert model.name == name
    rebuilt = make_model(name, **model.params_dict())
    x = model.make_state((0.5, -0.5), (0.2, 0.1), 0.3)
    u = 0.5 * model.input_bound
    np.testing.assert_array_equal(rebuilt.step(x, u, 0.5), model.step(x, u, 0.5))
    custom = make_model(name, input_bound=2.0, substeps=3)
    np.testing.assert_array_equal(custom.input_bound, np.full(model.nu, 2.0))
    assert custom.substeps == 3


# ----------------------------------------------------------------------------- validation
def test_nan_state_is_rejected_with_its_name(model):
    x = np.zeros(model.nx)
    x[1] = np.nan
    u = np.zeros(model.nu)
    with pytest.raises(ValueError, match="x: must be finite"):
        model.step(x, u, 0.5)
    with pytest.raises(ValueError, match="x: must be finite"):
        model.linearize(x, u, 0.5)
    with pytest.raises(ValueError, match="x0: must be finite"):
        model.rollout(x, u[None], 0.5)
    with pytest.raises(ValueError, match="u: must be finite"):
        model.step(np.zeros(model.nx), np.full(model.nu, np.inf), 0.5)


def test_wrong_shapes_and_bad_arguments_are_rejected(model):
    x, u = np.zeros(model.nx), np.zeros(model.nu)
    with pytest.raises(ValueError, match=r"x: must have shape \(\.\.\., "):
        model.step(np.zeros(model.nx + 1), u, 0.5)
    with pytest.raises(ValueError, match=r"u: must have shape"):
        model.step(x, np.zeros(model.nu + 1), 0.5)
    with pytest.raises(ValueError, match="dt: must be positive"):
        model.step(x, u, -0.1)
    with pytest.raises(ValueError, match="substeps: must be at least 1, got 0"):
        model.step(x, u, 0.5, substeps=0)
    with pytest.raises(ValueError, match="xs and us must have shapes"):
        model.linearize_trajectory(np.zeros((3, model.nx)), np.zeros((4, model.nu)), 0.5)
    with pytest.raises(ValueError, match="us: must have shape"):
        model.rollout(x, u, 0.5)
    with pytest.raises(ValueError, match="x: must be an array of numbers"):
        model.validate_state("fast")
    with pytest.raises(ValueError, match="time_constant: must be positive"):
        model.brake_input(x, time_constant=0.0)
    with pytest.raises(ValueError, match="velocity: must have shape"):
        model.make_state((0.0, 0.0), (1.0, 2.0, 3.0))


def test_divergent_integration_raises_instead_of_returning_inf():
    model = ASRModel()
    x = np.array([0.0, 0.0, 0.0, 0.5, 0.5, 6.0])
    tau = np.array([4.2, 4.2, 4.2])
    with pytest.raises(ValueError, match="diverged"):
        model.step(x, tau, 100.0, substeps=16)  # single state
    with pytest.raises(ValueError, match="diverged"):
        model.step(np.stack((x, x)), tau, 100.0, substeps=16)  # batch
    with pytest.raises(ValueError, match="diverged"):
        model.step_with_jacobians(np.stack((x, x)), tau, 100.0, substeps=16)
    with pytest.raises(ValueError, match="diverged"):
        model.linearize(x, tau, 100.0, substeps=16)
    with pytest.raises(ValueError, match="diverged"):
        model.rollout(x, tau[None], 100.0, substeps=16)


def test_negative_mass_is_rejected_everywhere():
    with pytest.raises(ValueError, match="mass: must be positive"):
        ASRParams(mass=-1.0)
    with pytest.raises(ValueError, match="mass: must be positive"):
        make_model("asr", mass=-1.0)
    with pytest.raises(ValueError, match="mass: must be positive"):
        DoubleIntegrator(mass=-1.0)
    with pytest.raises(ValueError, match="yaw_inertia: must be positive"):
        make_model("asr", yaw_inertia=0.0)
    with pytest.raises(ValueError, match="mass: must be a number"):
        make_model("double_integrator", mass="heavy")
    with pytest.raises(ValueError, match="mass: must be finite"):
        make_model("asr", mass=float("nan"))


def test_unknown_model_or_parameter_is_rejected_with_the_known_names():
    with pytest.raises(
        ValueError, match="model: must be one of asr, double_integrator, got string 'auv'"
    ):
        make_model("auv")
    with pytest.raises(ValueError, match="got string 'ASR'"):
        make_model("ASR")
    with pytest.raises(
        ValueError, match=r"masss: unknown parameter of model 'asr'.*did you mean 'mass'"
    ):
        make_model("asr", masss=1.0)
    with pytest.raises(
        ValueError, match="yaw_inertia: unknown parameter of model 'double_integrator'"
    ):
        make_model("double_integrator", yaw_inertia=1.0)
    with pytest.raises(
        ValueError, match=r"input_bound: must be an array of 3 numbers, got 2 items"
    ):
        make_model("asr", input_bound=[1.0, 2.0])
    with pytest.raises(ValueError, match=r"input_bound\[1\]: must be positive"):
        make_model("double_integrator", input_bound=[1.0, -2.0])
    with pytest.raises(ValueError, match="max_speed: must be given"):
        make_model("double_integrator", max_speed=None)
