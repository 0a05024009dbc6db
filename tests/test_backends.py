"""The solver registry: every installed (backend, solver) solves the same recorded QPs alike.

The recorded QPs are the `StageData` of closed-loop runs of `paper_formation` and
`paper_obstacles` (`tests/golden/stages.npz`, written by `scripts/make_golden.py`), among
them steps with active OCA rows, rows inside the velocity obstacle and slack. The reference
is Clarabel at 1e-11 on the sparse form, called through qpsolvers (not through a unit).
"""

from __future__ import annotations

import itertools
import json
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
import qpsolvers

from vompc_edu.backends import (
    AUTO_DENSE_INPUTS,
    FEASIBILITY_TOL,
    QPSolution,
    QPSolver,
    UnknownSolverError,
    available_solvers,
    make_solver,
    resolve_solver,
    solver_table,
)
from vompc_edu.qp import QPStructure, SparseAssembler, StageData
from vompc_edu.settings import CostWeights

GOLDEN = Path(__file__).parent / "golden"
STAGE_FIELDS = ("x0", "A", "B", "c", "C", "e", "reference", "neighbour_targets", "G", "h")


def load_recorded() -> list[tuple[dict, QPStructure, StageData]]:
    with np.load(GOLDEN / "stages.npz") as data:
        index = json.loads(str(data["index_json"]))
        out = []
        for k, meta in enumerate(index):
            fields = dict(meta["structure"])
            fields["weights"] = CostWeights(**fields["weights"])
            stage = StageData(**{f: np.array(data[f"s{k}_{f}"]) for f in STAGE_FIELDS})
            out.append((meta, QPStructure(**fields), stage))
    return out


RECORDED = load_recorded()

SOLVERS: dict[tuple[str, str], tuple[float, int, str]] = {
    # (backend, solver): (atol of the first input [N], reported failures allowed, why)
    ("direct", "daqp"): (1e-7, 0, "dual active set: exact up to rounding (measured 4e-9)"),
    ("direct", "piqp"): (1e-5, 0, "interior point at eps_abs 1e-8, eps_rel 1e-9 (1.3e-6)"),
    ("direct", "osqp"): (
        5e-3,
        4,
        "ADMM at eps 1e-6, 20000 iterations: max_iter on the three hardest QPs, and it "
        "accepts 'solved inaccurate' (measured up to 2.5e-3 off when warm-started)",
    ),
    ("qpsolvers", "clarabel"): (1e-5, 0, "interior point at its default 1e-8 (1.9e-6)"),
    ("qpsolvers", "daqp"): (1e-7, 0, "dual active set on the condensed form (4e-9)"),
    ("qpsolvers", "highs"): (
        1e-5,
        3,
        "HiGHS' QP solver: it reports failure on a few of the recorded QPs (DESIGN.md saw it "
        "fail on a third in closed loop); what it solves is within 1.4e-6",
    ),
    ("qpsolvers", "osqp"): (
        5e-3,
        6,
        "ADMM at eps 1e-6 without warm start: no solution within 20000 iterations on 5 of 14",
    ),
    ("qpsolvers", "piqp"): (1e-5, 0, "interior point at eps_abs 1e-8, eps_rel 1e-9 (1.3e-6)"),
    ("qpsolvers", "proxqp"): (1e-6, 0, "proximal ALM at eps_abs 1e-9, condensed form (4e-8)"),
    ("qpsolvers", "quadprog"): (1e-7, 0, "Goldfarb-Idnani dual active set (4e-9)"),
    ("qpsolvers", "scs"): (1e-5, 0, "conic ADMM at eps 1e-7 (7e-7)"),
    ("cvxpy", "clarabel"): (1e-4, 0, "default 1e-8 on cvxpy's own scaling of the problem (3e-5)"),
    ("cvxpy", "daqp"): (1e-7, 0, "dual active set (4e-9)"),
    ("cvxpy", "highs"): (1e-5, 3, "as on qpsolvers: a few failures, 1.4e-6 otherwise"),
    ("cvxpy", "osqp"): (
        5e-3,
        7,
        "ADMM at eps 1e-6, 20000 iterations: user_limit on 6 of 14; an answer it calls "
        "solved must still be as close as on the other backends",
    ),
    ("cvxpy", "piqp"): (1e-5, 0, "interior point at eps_abs 1e-8 (1.6e-6)"),
    ("cvxpy", "scs"): (1e-4, 0, "conic ADMM at eps 1e-7 on cvxpy's scaling (3.4e-5)"),
}
"""Each installed solver's stated tolerance on the first input (the bound is 4.2 N).

A reported failure (`found = False`) is allowed up to the stated count: the controller's
fallback chain handles it. An answer reported as solved must be within the tolerance."""

SKIP: dict[tuple[str, str], str] = {
    ("cvxpy", "proxqp"): (
        "cvxpy runs ProxQP at its default tolerances with warm start off; it reports 4 of "
        "the 14 recorded QPs infeasible although every one is feasible by construction "
        "(slack on every OCA row): DESIGN.md known traps, ProxQP defaults"
    ),
    ("direct", "qpalm"): "QPALM at default tolerances is off by 1e-2 (DESIGN.md known traps)",
    ("qpsolvers", "qpalm"): "QPALM at default tolerances is off by 1e-2 (DESIGN.md known traps)",
}

SUBSET: dict[tuple[str, str], str] = {
    ("cvxpy", "daqp"): "cvxpy's DAQP interface takes ~0.5 s per solve here",
    ("cvxpy", "osqp"): "ADMM through cvxpy at eps 1e-6 takes ~0.5 s per solve",
    ("cvxpy", "scs"): "SCS through cvxpy at eps 1e-7 takes ~1 s per solve",
}
"""Solvers run on `SUBSET_STAGES` only, to keep the suite fast (the reason is the cost)."""

SUBSET_STAGES = ("first step", "most slack", "active obstacle rows", "inside the velocity")


def reference_first_inputs() -> list[np.ndarray]:
    out = []
    for _, st, stage in RECORDED:
        asm = SparseAssembler(st)
        qp = asm.assemble(stage)
        sol = qpsolvers.solve_problem(
            qp.to_qpsolvers(),
            solver="clarabel",
            tol_gap_abs=1e-11,
            tol_gap_rel=1e-11,
            tol_feas=1e-11,
            tol_ktratio=1e-10,
        )
        assert sol.found
        out.append(asm.unpack(np.asarray(sol.x), stage)[1][0].copy())
    return out


@pytest.fixture(scope="module")
def reference():
    return reference_first_inputs()


def installed_rows() -> list[tuple[str, str]]:
    return [(r["backend"], r["solver"]) for r in solver_table()]


def solver_params():
    for key in installed_rows():
        marks = []
        if key in SKIP:
            marks.append(pytest.mark.skip(reason=SKIP[key]))
        if key in SUBSET:
            marks.append(pytest.mark.slow)
        yield pytest.param(key, id=f"{key[0]}-{key[1]}", marks=marks)


# ------------------------------------------------------------------------- registry


def test_solver_table_lists_exactly_the_installed_solvers():
    rows = solver_table()
    listed = {(r["backend"], r["solver"]) for r in rows}
    expected = {(b, s) for b in ("direct", "qpsolvers", "cvxpy") for s in available_solvers(b)}
    assert listed == expected
    assert len(rows) == len(listed)
    for r in rows:
        assert r["solver"] == r["solver"].lower()
        assert r["form"] in ("sparse", "condensed", "cvxpy")
        assert r["description"]
    # The packaged dependencies (pyproject) are all reported on the direct backend.
    assert {"daqp", "osqp", "piqp"} <= set(available_solvers("direct"))


def test_every_installed_solver_has_a_stated_tolerance():
    missing = [k for k in installed_rows() if k not in SOLVERS and k not in SKIP]
    assert not missing, f"state a tolerance for {missing} in SOLVERS"


def test_unit_forms_match_the_table():
    st = RECORDED[0][1]
    for r in solver_table():
        unit = make_solver(r["backend"], r["solver"], st)
        assert unit.form == r["form"]
        assert unit.name == r["solver"]
        assert unit.backend == r["backend"]


def test_unknown_solver_error_lists_the_available_ones():
    st = RECORDED[0][1]
    with pytest.raises(UnknownSolverError) as info:
        make_solver("direct", "nonexistent", st)
    message = str(info.value)
    assert "nonexistent" in message
    for name in available_solvers("direct"):
        assert name in message
    with pytest.raises(UnknownSolverError, match="backend"):
        available_solvers("fortran")
    assert issubclass(UnknownSolverError, ValueError)


def test_auto_resolves_by_horizon_and_backend():
    small = QPStructure(
        horizon=5,
        nx=4,
        nu=2,
        slots=1,
        neighbours=0,
        weights=CostWeights(),
        input_bound=np.ones(2),
        regularisation=np.zeros(4),
    )
    large = QPStructure(**{**small.__dict__, "horizon": AUTO_DENSE_INPUTS})
    assert small.n_inputs <= AUTO_DENSE_INPUTS < large.n_inputs
    assert resolve_solver("direct", "auto", small) == "daqp"
    assert resolve_solver("direct", "auto", large) == "piqp"
    assert make_solver("direct", "auto", small).form == "condensed"
    assert make_solver("direct", "auto", large).form == "sparse"
    assert resolve_solver("qpsolvers", "auto", small) == "piqp"
    assert resolve_solver("cvxpy", "auto", small) == "clarabel"
    assert resolve_solver("direct", "osqp", small) == "osqp"


def _soft_stage(st: QPStructure, rng, infeasible_rows: bool) -> StageData:
    N, nx, nu, M = st.horizon, st.nx, st.nu, st.slots
    A = np.tile(np.eye(nx), (N, 1, 1))
    A[:, :2, 2:] = 0.5 * np.eye(2)
    B = np.zeros((N, nx, nu))
    B[:, 2:, :] = 0.5 * np.eye(2)
    C = np.zeros((N, 4, nx))
    C[:, :, :] = np.eye(4)[None]
    G = np.zeros((N, M, nx))
    G[:, :, 2:] = rng.normal(size=(N, M, 2))
    # rows far from binding, or rows no bounded velocity can meet (|v| <= N * 0.5 * bound)
    h = np.full((N, M), -50.0) if infeasible_rows else np.full((N, M), 50.0)
    return StageData(
        rng.normal(size=nx),
        A,
        B,
        np.zeros((N, nx)),
        C,
        np.zeros((N, 4)),
        rng.normal(size=(N, 4)),
        np.zeros((N, 0, 2)),
        G,
        h,
    )


@pytest.mark.parametrize("infeasible_rows", [False, True])
def test_daqp_soft_rows_give_the_explicit_slack_optimum(infeasible_rows):
    """DAQP's weighted soft rows are the QP's L1 + quadratic slack, row by row."""
    st = QPStructure(
        horizon=10,
        nx=4,
        nu=2,
        slots=3,
        neighbours=0,
        weights=CostWeights(),
        input_bound=np.ones(2),
        regularisation=np.zeros(4),
        slack_per_row=True,
    )
    stage = _soft_stage(st, np.random.default_rng(3), infeasible_rows)
    sol = make_solver("direct", "daqp", st).solve(stage)
    ref = qpsolvers.solve_problem(
        SparseAssembler(st).assemble(stage).to_qpsolvers(),
        solver="clarabel",
        tol_gap_abs=1e-10,
        tol_gap_rel=1e-10,
        tol_feas=1e-10,
    )
    nX, nU = st.n_states, st.n_inputs
    assert sol.found
    np.testing.assert_allclose(sol.U.reshape(-1), ref.x[nX : nX + nU], atol=1e-6)
    np.testing.assert_allclose(sol.s, ref.x[nX + nU :], atol=1e-6)
    if infeasible_rows:
        assert np.all(sol.s > 1.0)  # every row needs slack
    else:
        assert np.all(sol.s == 0.0)


# ------------------------------------------------------------- same first input


@pytest.mark.parametrize("key", list(solver_params()))
def test_solver_gives_the_reference_first_input_on_recorded_qps(key, reference):
    atol, failures_allowed, _why = SOLVERS[key]
    units: dict[QPStructure, QPSolver] = {}
    failures, errors = [], {}
    for k, (meta, st, stage) in enumerate(RECORDED):
        if key in SUBSET and not any(tag in meta["reason"] for tag in SUBSET_STAGES):
            continue
        if st not in units:
            units[st] = make_solver(*key, st)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # cvxpy warns on inaccurate answers
            sol = units[st].solve(stage.copy())
        if not sol.found:
            failures.append((k, sol.status))
            assert sol.U is None
            continue
        assert sol.status == "solved"
        assert sol.U.shape == (st.horizon, st.nu)
        assert sol.X.shape == (st.horizon + 1, st.nx)
        assert np.all(np.abs(sol.U) <= st.input_bound + 1e-6)
        errors[k] = float(np.max(np.abs(sol.U[0] - reference[k])))
    assert len(failures) <= failures_allowed, failures
    worst = max(errors.values())
    assert worst <= atol, {k: f"{e:.1e}" for k, e in errors.items() if e > atol}


def _direct_stages(name: str):
    """The recorded stages, the hardest (most slack) first, and the failures `name` may report."""
    hardest = [r for r in RECORDED if "most slack" in r[0]["reason"]]
    rest = [r for r in RECORDED if "most slack" not in r[0]["reason"]]
    return hardest + rest, SOLVERS[("direct", name)][1]


@pytest.mark.parametrize("name", available_solvers("direct"))
def test_direct_solution_satisfies_dynamics_and_reports_its_objective(name):
    """On the hardest recorded stage, or, for a solver allowed to fail there (`SOLVERS`),
    on the first stages it solves: a failure beyond the allowed count fails the test."""
    stages, allowed = _direct_stages(name)
    failures = []
    for _meta, st, stage in stages[: allowed + 1]:
        unit = make_solver("direct", name, st)
        sol = unit.solve(stage)
        if not sol.found:
            failures.append(sol.status)
            continue
        X, U = sol.X, sol.U
        assert np.array_equal(X[0], stage.x0)
        pred = np.einsum("kij,kj->ki", stage.A, X[:-1]) + np.einsum("kij,kj->ki", stage.B, U)
        assert np.allclose(X[1:], pred + stage.c, atol=1e-5)
        qp = unit.last_qp
        z = (
            np.concatenate([X[1:].reshape(-1), U.reshape(-1), sol.s])
            if qp.form == "sparse"
            else np.concatenate([U.reshape(-1), sol.s])
        )
        assert sol.objective == pytest.approx(qp.objective(z), rel=1e-9)
        assert np.all(sol.s >= -1e-9)
        assert sol.solve_time >= 0
        assert sol.assemble_time >= 0
        break
    assert len(failures) <= allowed, failures
    assert len(failures) < len(stages[: allowed + 1]), f"{name} solved none: {failures}"


@pytest.mark.parametrize("name", available_solvers("direct"))
def test_workspace_update_matches_a_fresh_set_up(name):
    """Units keep their workspace between steps; the second QP must not see the first.

    Every consecutive pair of recorded paper_obstacles stages is solved warm (after the
    first) and cold; pairs where either reports failure count against the solver's allowed
    failures (`SOLVERS`), and at least one pair must be compared."""
    same = [r for r in RECORDED if r[0]["scenario"] == "paper_obstacles"]
    atol, allowed, _why = SOLVERS[("direct", name)]
    compared, failures = 0, []
    for (_, st, first), (_, _, second) in [(same[3], same[1]), *itertools.pairwise(same)]:
        warm = make_solver("direct", name, st)
        cold = make_solver("direct", name, st)
        warm.solve(first)
        a = warm.solve(second)
        b = cold.solve(second)
        if not (a.found and b.found):
            failures.append((a.status, b.status))
            continue
        assert np.allclose(a.U[0], b.U[0], atol=atol)
        compared += 1
    assert compared >= 1, failures
    assert len(failures) <= allowed, failures


# ------------------------------------------------------------ failures reported


class _Scripted(QPSolver):
    """A unit whose solver call is scripted by the test."""

    backend, name, form, module = "direct", "scripted", "condensed", "numpy"

    def __init__(self, structure, behaviour, time_limit=None):
        super().__init__(structure, time_limit)
        self.behaviour = behaviour

    def _solve_qp(self, qp):
        return self.behaviour(qp)


def _raise(qp):
    raise RuntimeError("binding exploded\nsecond line")


def _nan(qp):
    return np.full(qp.n, np.nan), "solved", 3


def _infeasible(qp):
    z = np.zeros(qp.n)
    z[qp.layout["u"]] = 10.0 * np.max(qp.ub[qp.layout["u"]])
    return z, "solved", 3


def _none(qp):
    return None, "solved", 1


def _max_iter(qp):
    return None, "max_iter", 100


def _wrong_shape(qp):
    return np.zeros(qp.n + 1), "solved", 1


@pytest.mark.parametrize(
    ("behaviour", "status"),
    [
        (_raise, "error: RuntimeError: binding exploded"),
        (_nan, "non_finite_output"),
        (_infeasible, "infeasible_point"),
        (_none, "no_solution"),
        (_max_iter, "max_iter"),
        (_wrong_shape, "non_finite_output"),
    ],
    ids=["raises", "nan", "infeasible", "none", "max_iter", "wrong_shape"],
)
def test_a_failing_solver_is_reported_not_raised(behaviour, status):
    _, st, stage = RECORDED[0]
    sol = _Scripted(st, behaviour).solve(stage)
    assert isinstance(sol, QPSolution)
    assert not sol.found
    assert sol.status == status
    assert "\n" not in sol.status
    assert sol.U is None
    assert sol.X is None
    assert math.isnan(sol.objective)


def _saturating_recorded_stage():
    """A recorded QP whose optimum saturates an input, with that optimum and the index."""
    for _, st, stage in RECORDED:
        exact = make_solver("direct", "daqp", st).solve(stage)
        u = exact.U.reshape(-1)
        bound = np.tile(st.input_bound, st.horizon)
        i = int(np.argmax(np.abs(u) / bound))
        if abs(u[i]) == pytest.approx(bound[i]):
            return st, stage, np.concatenate([u, exact.s]), i
    pytest.fail("no recorded QP saturates an input (the first step of a run does)")


def test_a_point_is_accepted_within_the_feasibility_tolerance_only():
    st, stage, z_exact, i = _saturating_recorded_stage()

    def outside(factor):
        def behaviour(qp):
            z = z_exact.copy()
            z[i] += np.sign(z[i]) * factor * FEASIBILITY_TOL  # just beyond its bound
            return z, "solved", 1

        return behaviour

    assert _Scripted(st, outside(0.1)).solve(stage).found
    assert _Scripted(st, outside(10.0)).solve(stage).status == "infeasible_point"


@pytest.mark.parametrize("key", [("direct", "daqp"), ("direct", "piqp"), ("cvxpy", "clarabel")])
def test_non_finite_stage_data_is_refused_before_the_solve(key):
    _, st, stage = RECORDED[1]
    bad = stage.copy()
    bad.G[0, 0, 0] = np.nan
    unit = make_solver(*key, st)
    sol = unit.solve(bad)
    assert not sol.found
    assert sol.status == "non_finite_input"
    # The unit is still usable afterwards.
    assert unit.solve(stage).found


@pytest.mark.parametrize("name", ["piqp", "daqp"])
def test_time_limit_exceeded_is_a_failure(name):
    _, st, stage = RECORDED[9]
    sol = make_solver("direct", name, st, time_limit=1e-9).solve(stage)
    assert not sol.found
    assert sol.status == "time_limit"
