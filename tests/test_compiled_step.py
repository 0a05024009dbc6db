"""The compiled kernels of the control step against the numpy implementations they replaced.

Each kernel (the linearisation along the horizon, the condensed assembly and its tracking
targets, the merit of the globalised iteration) must equal its numpy oracle to 1e-12
(relative to the size of the numbers) on random stages and on stages recorded from the
closed loop of scenario 2; the step they make up must then solve the same QP.
"""

from __future__ import annotations

import numpy as np
import pytest

from vompc_edu.models import make_model
from vompc_edu.qp import CondensedAssembler, QPStructure, SparseAssembler, StageData
from vompc_edu.scenario import load_scenario
from vompc_edu.settings import CostWeights
from vompc_edu.sim import Simulation

TOL = 1e-12


def _close(a, b, name=""):
    finite = np.abs(np.asarray(b, dtype=float))[np.isfinite(b)]
    scale = max(1.0, float(np.max(finite))) if finite.size else 1.0
    np.testing.assert_allclose(a, b, rtol=0, atol=TOL * scale, err_msg=name)


@pytest.mark.parametrize("name", ["asr", "double_integrator"])
def test_linearise_kernel_matches_the_model_calls(name):
    model = make_model(name)
    rng = np.random.default_rng(7)
    N, dt = 9, 0.5
    X = model.make_state(rng.normal(0, 2, (N, 2)), rng.normal(0, 0.4, (N, 2)))
    X = np.ascontiguousarray(np.asarray(X, dtype=float) + 0.01 * rng.normal(size=(N, model.nx)))
    U = rng.uniform(-1, 1, (N, model.nu)) * model.input_bound
    out = (
        np.empty((N, model.nx)),
        np.empty((N, model.nx, model.nx)),
        np.empty((N, model.nx, model.nu)),
        np.empty((N, model.nx)),
        np.full((N, 4, model.nx), 9.0),
        np.full((N, 4), 9.0),
    )
    assert model.linearise_into(X, U, dt, model.substeps, out)
    x_next, A, B = model.step_with_jacobians(X, U, dt)
    _, _, c = model.linearize(X, U, dt)
    Jw = model.world_velocity_jacobian(x_next)
    w = model.world_velocity(x_next)
    C = np.zeros((N, 4, model.nx))
    C[:, 0, 0] = C[:, 1, 1] = 1.0
    C[:, 2:] = Jw
    e = np.zeros((N, 4))
    e[:, 2:] = w - np.einsum("kij,kj->ki", Jw, x_next)
    for got, want, label in zip(
        out, (x_next, A, B, c, C, e), ["x", "A", "B", "c", "C", "e"], strict=True
    ):
        _close(got, want, label)


def test_rollout_into_matches_rollout_and_world_velocity():
    model = make_model("asr")
    rng = np.random.default_rng(2)
    U = rng.uniform(-3, 3, (12, 3))
    x0 = np.asarray(model.make_state([1.0, 2.0], [0.3, -0.1], 0.4), dtype=float)
    X, w = np.empty((13, 6)), np.empty((12, 2))
    assert model.rollout_into(x0, U, 0.5, 4, X, w)
    _close(X, model.rollout(x0, U, 0.5, 4))
    _close(w, model.world_velocity(X[1:]))


def _random_structure_and_stage(rng, N=8, nx=6, nu=3, M=3, nb=2, reg=(0, 0, 0, 0, 0, 1.0)):
    st = QPStructure(
        horizon=N,
        nx=nx,
        nu=nu,
        slots=M,
        neighbours=nb,
        weights=CostWeights(),
        input_bound=np.full(nu, 4.2),
        regularisation=np.asarray(reg, dtype=float),
        slack_per_row=True,
    )
    C = np.zeros((N, 4, nx))
    C[:, 0, 0] = C[:, 1, 1] = 1.0
    C[:, 2:] = rng.normal(size=(N, 2, nx))
    stage = StageData(
        x0=rng.normal(size=nx),
        A=np.eye(nx) + 0.1 * rng.normal(size=(N, nx, nx)),
        B=rng.normal(size=(N, nx, nu)),
        c=rng.normal(size=(N, nx)),
        C=C,
        e=rng.normal(size=(N, 4)),
        reference=rng.normal(size=(N, 4)),
        neighbour_targets=rng.normal(size=(N, nb, 2)),
        G=rng.normal(size=(N, M, nx)),
        h=rng.normal(size=(N, M)),
    )
    return st, stage


def _same_qp(a, b):
    for name in ("P", "q", "G", "h", "A", "b", "lb", "ub"):
        x, y = getattr(a, name), getattr(b, name)
        if y is None:
            assert x is None, name
            continue
        if hasattr(y, "toarray"):  # sparse: same pattern, same values
            assert x.nnz == y.nnz, name
            x, y = x.toarray(), y.toarray()
        _close(x, y, name)
    assert a.constant == pytest.approx(b.constant, rel=TOL, abs=TOL)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("nb", [0, 2])
def test_condensed_kernel_matches_the_numpy_assembly_on_random_stages(seed, nb):
    st, stage = _random_structure_and_stage(np.random.default_rng(seed), nb=nb)
    asm = CondensedAssembler(st)
    fast = asm.assemble(stage).copy()
    T_fast = asm._T.copy()
    slow = asm.assemble_numpy(stage)
    _same_qp(fast, slow)
    _close(T_fast, asm._T, "T")
    _, t, const = asm._targets(stage)
    _, t2, const2 = asm._targets.numpy(stage)
    _close(t, t2, "targets")
    assert const == pytest.approx(const2, rel=TOL, abs=TOL)


@pytest.mark.parametrize(("nx", "nu"), [(6, 3), (4, 2), (5, 2)])
def test_the_size_fixed_condensed_kernels_are_the_generic_one(nx, nu):
    """The entry points with `nx`, `nu` fixed (ASR, double integrator) give the generic
    kernel's numbers bit for bit; other sizes use the generic one; all match numpy."""
    from vompc_edu.qp.kernels import CONDENSED_KERNELS, condensed_kernel

    reg = np.zeros(nx)
    reg[-1] = 1.0
    st, stage = _random_structure_and_stage(np.random.default_rng(nx), nx=nx, nu=nu, reg=reg)
    fixed = CondensedAssembler(st)
    assert fixed._kernel is CONDENSED_KERNELS.get((nx, nu), condensed_kernel)
    generic = CondensedAssembler(st)
    generic._kernel = condensed_kernel
    for rows in (True, False):
        a = fixed.assemble(stage, rows=rows)
        b = generic.assemble(stage, rows=rows)
        fixed.fill_rows()
        generic.fill_rows()
        for name in ("P", "q", "G", "h"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        assert a.constant == b.constant
        np.testing.assert_array_equal(fixed._T, generic._T)
    _same_qp(fixed.assemble(stage).copy(), fixed.assemble_numpy(stage))


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("nb", [0, 2])
def test_sparse_kernel_matches_the_numpy_assembly_on_random_stages(seed, nb):
    st, stage = _random_structure_and_stage(np.random.default_rng(50 + seed), nb=nb)
    asm = SparseAssembler(st)
    for _ in range(2):  # the second call rewrites the buffers of the first
        fast = asm.assemble(stage).copy()
        _same_qp(fast, asm.assemble_numpy(stage))
        stage.A *= 1.1


def test_condensed_kernel_reports_a_non_finite_stage():
    st, stage = _random_structure_and_stage(np.random.default_rng(0))
    stage.A[3, 1, 2] = np.nan
    assert not CondensedAssembler(st).assemble(stage).is_finite()


@pytest.fixture(scope="module")
def recorded():
    """Controllers of scenario 2 with the stage and QP of every robot at a few instants."""
    sim = Simulation(load_scenario("paper_obstacles"))
    out = []
    for k in range(50):
        if k in (5, 30, 44, 49):
            team = sim.team_plan()
            for c, x in zip(sim.controllers, sim.states, strict=True):
                out.append((c, x.copy(), sim.t, sim.obstacles, team, c.plan))
        sim.make_step()
    return out


def test_kernels_match_their_oracles_on_recorded_stages(recorded):
    for c, x0, t, obstacles, team, _ in recorded:
        stage = c.build_stage(x0, t, obstacles, team)
        for asm in (CondensedAssembler(c.structure), SparseAssembler(c.structure)):
            _same_qp(asm.assemble(stage).copy(), asm.assemble_numpy(stage))
        rows = c.oca_rows_along(c._initial_guess(x0, t)[0], obstacles, team)
        discs = c.separation_discs(obstacles, team)
        rng = np.random.default_rng(len(rows["sources"]))
        for scale in (0.0, 1.0, 4.0):  # inputs near the plan and far from it (rows violated)
            U = scale * rng.uniform(-1, 1, (c.settings.horizon, c.model.nu))
            fast, X1 = c._merit(x0, U, stage, rows, discs)
            slow, X2 = c._merit_numpy(x0, U, stage, rows, discs)
            assert fast == pytest.approx(slow, rel=TOL)
            _close(X1, X2)


def test_slack_per_source_matches_numpy_max_and_first_row():
    """The step's per-source slack: numpy's max over the horizon (NaN propagating) and
    the first row."""
    from vompc_edu.step_kernels import slack_per_source_kernel

    rng = np.random.default_rng(9)
    for horizon, M in [(20, 4), (1, 3), (7, 1)]:
        slack = np.maximum(rng.normal(size=horizon * M), 0.0)
        if horizon > 1:
            slack[rng.integers(1, horizon) * M] = np.nan
        per_row = slack.reshape(horizon, M)
        first = np.empty(M)
        largest = slack_per_source_kernel(slack, horizon, np.empty(M), first)
        np.testing.assert_array_equal(largest, per_row.max(axis=0))
        np.testing.assert_array_equal(first, per_row[0])


def test_row_violation_matches_numpy_on_recorded_rows(recorded):
    """The rows' violation on a plan's world velocities, kernel against einsum."""
    from vompc_edu.rows import row_violation, row_violation_numpy

    rng = np.random.default_rng(5)
    for c, x0, t, obstacles, team, _ in recorded:
        rows = c.oca_rows_along(c._initial_guess(x0, t)[0], obstacles, team)
        for scale in (0.0, 0.5, 3.0):
            w = scale * rng.normal(size=(c.settings.horizon, 2))
            want = row_violation_numpy(rows["normals"], rows["offsets"], w)
            _close(row_violation(rows["normals"], rows["offsets"], w), want)


@pytest.mark.parametrize("per_row", [True, False])
def test_condensed_check_matches_the_dense_objective_and_residuals(per_row):
    from dataclasses import replace

    st, stage = _random_structure_and_stage(np.random.default_rng(11))
    st = replace(st, slack_per_row=per_row)
    asm = CondensedAssembler(st)
    qp = asm.assemble(stage)
    rng = np.random.default_rng(12)
    for scale in (0.0, 1.0, 10.0):  # inside the box and rows, and far outside both
        z = scale * rng.normal(size=qp.n)
        value, worst, h_scale, finite = asm.check(qp, z)
        assert finite
        assert value == pytest.approx(qp.objective(z), rel=TOL, abs=TOL)
        assert worst == pytest.approx(max(qp.residuals(z).values()), rel=TOL, abs=TOL)
        assert h_scale == pytest.approx(float(np.max(np.abs(qp.h))), rel=TOL)
        # the step's one call: the same numbers and the states of `unpack_numpy`
        both = asm.check_unpack(qp, z, stage)
        assert both[:4] == (value, worst, h_scale, finite)
        X, U, s = asm.unpack_numpy(z, stage)
        _close(both[4], X, "X")
        np.testing.assert_array_equal(both[5], U)
        np.testing.assert_array_equal(both[6], s)
    z[0] = np.nan
    assert not asm.check(qp, z)[3]
    assert not asm.check_unpack(qp, z, stage)[3]


@pytest.mark.parametrize("seed", range(3))
def test_rows_left_for_later_match_the_numpy_rows(seed):
    """`assemble(rows=False)`: residuals from the predicted states, some rows, then all
    (and the Hessian, written into `soft` at once, into `P` by `fill_rows`)."""
    st, stage = _random_structure_and_stage(np.random.default_rng(70 + seed))
    slow = CondensedAssembler(st).assemble_numpy(stage)
    nU = st.n_inputs
    asm = CondensedAssembler(st)
    lazy = asm.assemble(stage, rows=False)
    assert asm.rows_pending
    assert lazy.is_finite()
    _close(asm.soft[0], slow.P[:nU, :nU], "soft Hessian")  # P's block waits for fill_rows
    _close(lazy.q, slow.q, "q")
    rng = np.random.default_rng(seed)
    G_u = slow.G[:, :nU]
    for scale in (0.0, 1.0, 5.0):
        U = scale * rng.normal(size=nU)
        out = np.empty(slow.h.size)
        asm.row_residuals(U, out)
        _close(out, G_u @ U - slow.h, "residuals")
    idx = np.sort(rng.choice(slow.h.size, size=slow.h.size // 2, replace=False))
    A_out, b_out = np.full((idx.size, nU), 7.0), np.empty(idx.size)
    asm.rows_of(idx, A_out, b_out)
    _close(A_out, G_u[idx], "rows_of")
    _close(b_out, slow.h[idx], "rows_of h")
    asm.fill_rows()
    assert not asm.rows_pending
    _same_qp(lazy.copy(), slow)
    _close(asm.soft[2], G_u, "soft rows")


def _full_soft_solve(st, asm):
    """DAQP on every soft row at once, cold: the oracle of the working-set solve."""
    import daqp

    asm.fill_rows()
    H, f, A, bu, bl = asm.soft
    nU = st.n_inputs
    sense = np.zeros(bu.size, dtype=np.int32)
    sense[nU:] = 8
    model = daqp.Model()
    model.setup(H, f, A, bu, bl, sense)
    rho = np.zeros(bu.size)
    rho[nU:] = 1.0 / st.weights.slack_quadratic
    w = np.zeros(bu.size)
    w[nU:] = st.weights.slack
    model.soft_weights(rho_l=rho, rho_u=rho, w_l=w, w_u=w)
    x, _, flag, _ = model.solve()
    assert flag in (1, 2)
    return x, np.maximum(A @ x - bu[nU:], 0.0)


@pytest.mark.parametrize("margin", [np.inf, 0.5, -np.inf])
def test_daqp_working_set_solve_is_the_full_soft_solve(recorded, margin):
    """Every row from the start, the default screening, and none at first (rows join
    only when violated): the same optimum as DAQP given every row."""
    from vompc_edu.backends import make_solver

    rounds = []
    kept_factor = 0
    for c, x0, t, obstacles, team, _ in recorded:
        stage = c.build_stage(x0, t, obstacles, team)
        unit = make_solver("direct", "daqp", c.structure)
        unit.screen_margin = margin
        for _ in range(2):  # cold, then warm-started from the first solve
            sol = unit.solve(stage)
            assert sol.found
            rounds.append(unit.last_rounds)
            assert min(unit.last_rounds, 1) <= unit.last_factorisations <= unit.last_rounds
            kept_factor += unit.last_rounds - unit.last_factorisations
            x, s = _full_soft_solve(c.structure, unit.assembler)
            np.testing.assert_allclose(sol.U.reshape(-1), x, atol=1e-9)
            np.testing.assert_allclose(sol.s, s, atol=1e-9)
            assert sol.objective == pytest.approx(
                unit.last_qp.objective(np.concatenate([x, s])), rel=1e-9, abs=1e-9
            )
    if margin == -np.inf:  # the empty first working set: some rows had to join,
        assert max(rounds) > 1  # some within the model's slots (H factorised once)
        assert kept_factor > 0
    if margin == np.inf:
        assert max(rounds) == 1


def test_the_unconstrained_shortcut_is_the_full_soft_solve_where_it_fires(recorded):
    """Where the unit returns the unconstrained optimum (no DAQP call) it equals DAQP
    given every row; it fires on some recorded stages and not on others."""
    from vompc_edu.backends import make_solver

    fired = skipped = 0
    for c, x0, t, obstacles, team, _ in recorded:
        stage = c.build_stage(x0, t, obstacles, team)
        unit = make_solver("direct", "daqp", c.structure)
        sol = unit.solve(stage)
        assert sol.found
        x, s = _full_soft_solve(c.structure, unit.assembler)
        np.testing.assert_allclose(sol.U.reshape(-1), x, atol=1e-9)
        np.testing.assert_allclose(sol.s, s, atol=1e-9)
        if unit.last_rounds == 0:
            fired += 1
            assert sol.iterations == 0
            assert np.all(sol.s == 0.0)
        else:
            skipped += 1
    assert fired > 0
    assert skipped > 0


def test_daqp_starts_a_step_cold_and_continues_an_iteration_warm(recorded):
    """A new step's solve repeats the cold solve's iterations exactly; the same stage
    continued (`continued=True`) starts from the last active set and needs fewer, with
    the same optimum."""
    from vompc_edu.backends import make_solver

    saved = 0
    for c, x0, t, obstacles, team, _ in recorded:
        stage = c.build_stage(x0, t, obstacles, team)
        unit = make_solver("direct", "daqp", c.structure)
        cold = unit.solve(stage)
        again = unit.solve(stage)
        warm = unit.solve(stage, continued=True)
        assert cold.found
        assert again.found
        assert warm.found
        assert again.iterations == cold.iterations
        assert warm.iterations <= cold.iterations
        saved += cold.iterations - warm.iterations
        np.testing.assert_allclose(warm.U, cold.U, atol=1e-9)
    assert saved > 0  # the warm start is used somewhere


def test_store_sense_matches_the_numpy_warm_start():
    from vompc_edu.backends.daqp import daqp_sense
    from vompc_edu.backends.kernels import store_sense

    rng = np.random.default_rng(5)
    nU, m = 6, 11
    idx = np.sort(rng.choice(m, size=7, replace=False))
    lam = rng.choice([-1.0, 0.0, 2.0], size=nU + idx.size)
    got = np.full(nU + m, 5, dtype=np.int32)
    store_sense(got, idx, lam, nU)
    full = np.zeros(nU + m)
    full[:nU] = lam[:nU]
    full[nU + idx] = lam[nU:]
    np.testing.assert_array_equal(got, daqp_sense(full, np.zeros(nU + m, dtype=np.int32)))


@pytest.mark.parametrize("seed", range(3))
def test_condensed_unpack_matches_the_numpy_states(seed):
    """The compiled states of a solution equal `T_k [1; U]` in numpy, on random stages."""
    st, stage = _random_structure_and_stage(np.random.default_rng(90 + seed))
    asm = CondensedAssembler(st)
    qp = asm.assemble(stage)
    rng = np.random.default_rng(seed)
    for scale in (0.0, 1.0, 10.0):
        z = scale * rng.normal(size=qp.n)
        fast, slow = asm.unpack(z, stage), asm.unpack_numpy(z, stage)
        for a, b, name in zip(fast, slow, ("X", "U", "s"), strict=True):
            _close(a, b, name)
        _close(fast[0][0], stage.x0, "X[0]")


def test_condensed_unpack_matches_the_numpy_states_on_recorded_stages(recorded):
    for c, x0, t, obstacles, team, _ in recorded:
        stage = c.build_stage(x0, t, obstacles, team)
        asm = CondensedAssembler(c.structure)
        qp = asm.assemble(stage)
        z = np.random.default_rng(len(obstacles.radii)).normal(size=qp.n)
        for a, b in zip(asm.unpack(z, stage), asm.unpack_numpy(z, stage), strict=True):
            _close(a, b)


@pytest.mark.parametrize("margin", [np.inf, 0.3, 0.0, -np.inf])
def test_working_set_screen_matches_the_numpy_masks(margin):
    from vompc_edu.backends.daqp import join_violated_numpy, screen_rows_numpy
    from vompc_edu.backends.kernels import join_violated, screen_rows

    rng = np.random.default_rng(7)
    nU, m = 5, 40
    # residuals on both sides of every threshold, exactly on some, and one NaN
    res = rng.choice([-1.0, -0.3, -0.1, -1e-6, -1e-9, 0.0, 1e-9, 0.2], size=m)
    res[3] = np.nan
    base = rng.choice(np.array([0, 1, 3, 8], dtype=np.int32), size=nU + m)
    got_sense, want_sense = base.copy(), base.copy()
    got = np.empty(m, dtype=np.bool_)
    screen_rows(res, got_sense, nU, margin, got)
    want = screen_rows_numpy(res, want_sense, nU, margin)
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(got_sense, want_sense)
    after = rng.normal(size=m)
    n_got = join_violated(after, got)
    n_want = join_violated_numpy(after, want)
    assert n_got == n_want
    np.testing.assert_array_equal(got, want)
    assert join_violated(after, got) == 0  # every violated row is in now
