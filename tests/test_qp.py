"""The three forms of one step's QP (eq. 14) describe the same problem.

Oracles: the cvxpy statement (every cost term written out as in the paper) against the
assembled sparse and condensed matrices, at random points and at the optimum, on random
`StageData` and on `StageData` recorded in closed-loop runs of the paper scenarios
(`tests/golden/stages.npz`, written by `scripts/make_golden.py`).
"""

from __future__ import annotations

import json
from pathlib import Path

import cvxpy as cp
import numpy as np
import pytest
import qpsolvers

from vompc_edu.qp import (
    CondensedAssembler,
    CvxpyFormulation,
    QPStructure,
    QuadraticProgram,
    SparseAssembler,
    StageData,
)
from vompc_edu.settings import CostWeights

GOLDEN = Path(__file__).parent / "golden"
STAGE_FIELDS = ("x0", "A", "B", "c", "C", "e", "reference", "neighbour_targets", "G", "h")

CLARABEL_TIGHT = {
    "tol_gap_abs": 1e-11,
    "tol_gap_rel": 1e-11,
    "tol_feas": 1e-11,
    "tol_ktratio": 1e-10,
}
"""Clarabel at tolerances far below the comparison tolerances (interior point, sparse)."""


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


def random_structure(
    rng, *, horizon=6, nx=4, nu=2, slots=3, neighbours=2, slack_per_row=True, reg=True
) -> QPStructure:
    regularisation = np.zeros(nx)
    if reg:
        regularisation[rng.choice(nx, size=max(1, nx // 3), replace=False)] = rng.uniform(0.2, 2.0)
    return QPStructure(
        horizon=horizon,
        nx=nx,
        nu=nu,
        slots=slots,
        neighbours=neighbours,
        weights=CostWeights(
            position=rng.uniform(1, 10),
            velocity=rng.uniform(0.5, 3),
            formation=rng.uniform(0.5, 3),
            input=rng.uniform(0.05, 0.5),
            regularisation=rng.uniform(0.5, 5),
            terminal=rng.uniform(1, 5),
            slack=rng.uniform(10, 100),
            slack_quadratic=rng.uniform(0.5, 2),
        ),
        input_bound=rng.uniform(0.5, 2.0, nu),
        regularisation=regularisation,
        slack_per_row=slack_per_row,
    )


def random_stage(rng, st: QPStructure) -> StageData:
    N, nx, nu, M = st.horizon, st.nx, st.nu, st.slots
    G = rng.normal(size=(N, M, nx))
    return StageData(
        x0=rng.normal(size=nx),
        A=np.eye(nx) + 0.2 * rng.normal(size=(N, nx, nx)),
        B=0.5 * rng.normal(size=(N, nx, nu)),
        c=0.1 * rng.normal(size=(N, nx)),
        C=rng.normal(size=(N, 4, nx)),
        e=0.3 * rng.normal(size=(N, 4)),
        reference=rng.normal(size=(N, 4)),
        neighbour_targets=rng.normal(size=(N, st.neighbours, 2)),
        G=G,
        # Some rows cut the unconstrained optimum, some do not.
        h=rng.uniform(-0.5, 1.5, size=(N, M)),
    )


RANDOM_CASES = {
    "per_row_slack": {},
    "shared_slack": {"slack_per_row": False},
    "no_neighbours": {"neighbours": 0},
    "no_slots": {"slots": 0},
    "no_regularisation": {"reg": False},
    "asr_sized": {"nx": 6, "nu": 3, "horizon": 8, "slots": 4},
}


def random_case(name: str, seed: int = 0) -> tuple[QPStructure, StageData]:
    rng = np.random.default_rng([seed, *map(ord, name)])
    st = random_structure(rng, **RANDOM_CASES[name])
    return st, random_stage(rng, st)


def all_cases():
    for name in RANDOM_CASES:
        yield pytest.param(*random_case(name), id=f"random-{name}")
    for k, (meta, st, stage) in enumerate(RECORDED):
        yield pytest.param(st, stage, id=f"recorded-{k}-{meta['scenario']}-t{meta['time']:g}")


def rollout(stage: StageData, U: np.ndarray) -> np.ndarray:
    """`(N+1, nx)` states of the affine dynamics of eq. (7) under inputs `U`."""
    N = U.shape[0]
    X = np.empty((N + 1, stage.x0.size))
    X[0] = stage.x0
    for k in range(N):
        X[k + 1] = stage.A[k] @ X[k] + stage.B[k] @ U[k] + stage.c[k]
    return X


def random_point(rng, st: QPStructure, stage: StageData, *, consistent: bool):
    """`(X, U, s)`; with `consistent` the states follow the dynamics."""
    N = st.horizon
    U = rng.uniform(-1.5, 1.5, (N, st.nu)) * st.input_bound
    s = rng.uniform(0.0, 0.5, st.n_slack)
    X = rollout(stage, U) if consistent else rng.normal(size=(N + 1, st.nx))
    X[0] = stage.x0
    return X, U, s


def sparse_vector(X, U, s) -> np.ndarray:
    return np.concatenate([X[1:].reshape(-1), U.reshape(-1), s])


def set_cvxpy_point(form: CvxpyFormulation, X, U, s) -> None:
    form.X.value = X
    form.U.value = U
    if form.s is not None:
        form.s.value = s.reshape(form.s.shape)


_FORMULATIONS: dict[QPStructure, CvxpyFormulation] = {}


def formulation(st: QPStructure) -> CvxpyFormulation:
    """One compiled cvxpy problem per structure (compiling costs ~0.3 s)."""
    if st not in _FORMULATIONS:
        _FORMULATIONS[st] = CvxpyFormulation(st)
    return _FORMULATIONS[st]


def cvxpy_groups(form: CvxpyFormulation) -> dict[str, float]:
    """Largest residual of the cvxpy constraints, grouped like `QuadraticProgram.residuals`."""
    out = {"equality": 0.0, "inequality": 0.0, "bounds": 0.0}
    for con in form.problem.constraints:
        res = float(np.max(con.residual))
        if isinstance(con, cp.constraints.Zero | cp.constraints.Equality):
            out["equality"] = max(out["equality"], res)
        elif any(v is form.U for v in con.variables()):
            out["bounds"] = max(out["bounds"], res)
        else:
            out["inequality"] = max(out["inequality"], res)
    return out


def solve_sparse(qp: QuadraticProgram) -> np.ndarray:
    sol = qpsolvers.solve_problem(qp.to_qpsolvers(), solver="clarabel", **CLARABEL_TIGHT)
    assert sol.found
    return np.asarray(sol.x)


def solve_condensed(qp: QuadraticProgram) -> np.ndarray:
    # DAQP: a dual active-set method, exact up to rounding once the active set is found.
    sol = qpsolvers.solve_problem(qp.to_qpsolvers(), solver="daqp")
    assert sol.found
    return np.asarray(sol.x)


# --------------------------------------------------------------------------- structure


@pytest.mark.parametrize(
    "case", [*RANDOM_CASES, "recorded-formation", "recorded-obstacles"], ids=str
)
def test_cvxpy_problem_is_dpp(case):
    if case.startswith("recorded"):
        scenario = "paper_formation" if case.endswith("formation") else "paper_obstacles"
        st = next(s for meta, s, _ in RECORDED if meta["scenario"] == scenario)
    else:
        st = random_case(case)[0]
    problem = formulation(st).problem
    assert problem.is_dcp(dpp=True)
    assert problem.is_qp()


def test_structure_sizes_follow_slack_layout():
    st, _ = random_case("per_row_slack")
    shared, _ = random_case("shared_slack")
    assert st.n_slack == st.horizon * st.slots
    assert shared.n_slack == shared.slots
    assert np.array_equal(st.slack_columns(), np.arange(st.horizon * st.slots))
    assert np.array_equal(shared.slack_columns(), np.tile(np.arange(shared.slots), shared.horizon))
    w = st.stage_weights()
    assert np.allclose(w[:-1, :2], st.weights.position)
    assert np.allclose(w[:-1, 2:], st.weights.velocity)
    assert np.allclose(w[-1], w[0] * st.weights.terminal)


@pytest.mark.parametrize(
    ("change", "word"),
    [
        ({"horizon": 0}, "horizon"),
        ({"slots": -1}, "slots"),
        ({"input_bound": np.array([1.0, -1.0])}, "input_bound"),
        ({"input_bound": np.array([1.0, np.nan])}, "input_bound"),
        ({"regularisation": np.zeros(3)}, "regularisation"),
        ({"regularisation": np.array([0.0, -1.0, 0.0, 0.0])}, "regularisation"),
    ],
)
def test_structure_rejects_bad_fields_naming_them(change, word):
    fields = {
        "horizon": 3,
        "nx": 4,
        "nu": 2,
        "slots": 1,
        "neighbours": 0,
        "weights": CostWeights(),
        "input_bound": np.ones(2),
        "regularisation": np.zeros(4),
    }
    fields.update(change)
    with pytest.raises(ValueError, match=word):
        QPStructure(**fields)


@pytest.mark.parametrize("name", STAGE_FIELDS)
def test_stage_check_finite_names_the_array(name):
    _, stage = random_case("per_row_slack")
    getattr(stage, name).reshape(-1)[0] = np.nan
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        stage.check_finite()


def test_stage_copy_is_deep():
    _, stage = random_case("per_row_slack")
    copy = stage.copy()
    stage.A[:] = 0.0
    stage.h[:] = 0.0
    assert np.any(copy.A != 0.0)
    assert np.any(copy.h != 0.0)


# ------------------------------------------------------------------- same objective


@pytest.mark.parametrize(("st", "stage"), list(all_cases()))
def test_objectives_agree_at_random_points(st, stage):
    rng = np.random.default_rng(7)
    form = formulation(st)
    form.assign(stage)
    sparse = SparseAssembler(st).assemble(stage)
    condensed = CondensedAssembler(st).assemble(stage)
    for consistent in (False, True, True):
        X, U, s = random_point(rng, st, stage, consistent=consistent)
        set_cvxpy_point(form, X, U, s)
        reference = float(form.problem.objective.value)
        value = sparse.objective(sparse_vector(X, U, s))
        assert value == pytest.approx(reference, rel=1e-9, abs=1e-9)
        if consistent:
            # The condensed variables are (U, s); its states are the dynamics' rollout.
            w = np.concatenate([U.reshape(-1), s])
            assert condensed.objective(w) == pytest.approx(reference, rel=1e-9, abs=1e-9)


@pytest.mark.parametrize(("st", "stage"), list(all_cases()))
def test_constraint_residuals_agree_at_random_points(st, stage):
    rng = np.random.default_rng(11)
    form = formulation(st)
    form.assign(stage)
    sparse = SparseAssembler(st).assemble(stage)
    condensed = CondensedAssembler(st).assemble(stage)
    for consistent in (False, True):
        X, U, s = random_point(rng, st, stage, consistent=consistent)
        set_cvxpy_point(form, X, U, s)
        expected = cvxpy_groups(form)
        got = sparse.residuals(sparse_vector(X, U, s))
        for group in ("equality", "inequality", "bounds"):
            assert got[group] == pytest.approx(expected[group], rel=1e-9, abs=1e-9), group
        if consistent:
            assert expected["equality"] == pytest.approx(0.0, abs=1e-9)
            got_c = condensed.residuals(np.concatenate([U.reshape(-1), s]))
            for group in ("inequality", "bounds"):
                assert got_c[group] == pytest.approx(expected[group], rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("name", ["per_row_slack", "asr_sized"])
def test_condensed_prediction_matrices_reproduce_the_rollout(name):
    st, stage = random_case(name)
    rng = np.random.default_rng(3)
    assembler = CondensedAssembler(st)
    T = assembler.propagate(stage)
    for _ in range(3):
        U = rng.normal(size=(st.horizon, st.nu))
        X = rollout(stage, U)
        assert np.allclose(T[:, :, 1:] @ U.reshape(-1) + T[:, :, 0], X[1:], atol=1e-12)


def test_assembled_qp_copy_survives_the_next_assembly():
    st, stage = random_case("per_row_slack")
    _, other = random_case("per_row_slack", seed=1)
    for assembler in (SparseAssembler(st), CondensedAssembler(st)):
        qp = assembler.assemble(stage)
        kept = qp.copy()
        P0 = (kept.P.toarray() if hasattr(kept.P, "toarray") else kept.P).copy()
        q0 = kept.q.copy()
        assembler.assemble(other)
        P1 = kept.P.toarray() if hasattr(kept.P, "toarray") else kept.P
        assert np.array_equal(P1, P0)
        assert np.array_equal(kept.q, q0)
        fresh = type(assembler)(st).assemble(stage)
        z = np.random.default_rng(0).normal(size=kept.n)
        assert kept.objective(z) == pytest.approx(fresh.objective(z), rel=1e-12)


def test_qp_is_finite_and_bounds_match_structure():
    st, stage = random_case("asr_sized")
    for qp in (SparseAssembler(st).assemble(stage), CondensedAssembler(st).assemble(stage)):
        assert qp.is_finite()
        u = qp.layout["u"]
        s = qp.layout["s"]
        assert np.array_equal(qp.ub[u], np.tile(st.input_bound, st.horizon))
        assert np.array_equal(qp.lb[u], -np.tile(st.input_bound, st.horizon))
        assert np.all(qp.lb[s] == 0.0)
        assert np.all(np.isinf(qp.ub[s]))
    bad = SparseAssembler(st).assemble(stage).copy()
    bad.q[0] = np.nan
    assert not bad.is_finite()


# ------------------------------------------------------------------ same optimum


@pytest.mark.parametrize(("st", "stage"), list(all_cases()))
def test_optimal_solutions_of_the_three_forms_agree(st, stage):
    sp_asm, co_asm = SparseAssembler(st), CondensedAssembler(st)
    sparse = sp_asm.assemble(stage)
    condensed = co_asm.assemble(stage)
    z = solve_sparse(sparse)
    w = solve_condensed(condensed)
    Xs, Us, ss = sp_asm.unpack(z, stage)
    Xc, Uc, sc = co_asm.unpack(w, stage)
    form = formulation(st)
    form.assign(stage)
    form.problem.solve(solver=cp.CLARABEL, **CLARABEL_TIGHT)
    assert form.problem.status == cp.OPTIMAL
    Xv, Uv, sv = form.unpack()

    scale = float(np.max(st.input_bound))
    # Interior point at 1e-11 against an exact active set: the plans agree to ~1e-7 of the
    # input bound (the 1e4 slack weight of the recorded QPs costs a few digits).
    atol = 2e-6 * scale
    assert np.allclose(Us, Uc, atol=atol, rtol=0)
    assert np.allclose(Uv, Uc, atol=atol, rtol=0)
    assert np.allclose(ss, sc, atol=1e-6, rtol=0)
    assert np.allclose(sv, sc, atol=1e-6, rtol=0)
    # The first input, the one applied, is far better conditioned.
    assert np.allclose(Us[0], Uc[0], atol=1e-7 * scale, rtol=0)
    assert np.allclose(Uv[0], Uc[0], atol=1e-7 * scale, rtol=0)
    # Predicted states: the condensed form's equal the sparse form's (and the dynamics').
    assert np.allclose(Xc, rollout(stage, Uc), atol=1e-9)
    assert np.allclose(Xc, Xs, atol=1e-5)
    assert np.allclose(Xv, Xs, atol=1e-5)
    # The same optimal value from three independent statements of the cost.
    # The sparse constant can be 1e4 times the optimum (it holds |r|^2 of every target), so
    # an interior-point value is accurate to ~1e-12 of the constant, not of the optimum.
    ref = condensed.objective(w)
    tol = 1e-10 * (1.0 + abs(sparse.constant) + abs(ref))
    assert sparse.objective(z) == pytest.approx(ref, abs=tol)
    assert float(form.problem.value) == pytest.approx(ref, abs=tol)
    # The exact active-set optimum is no worse than the interior-point one in either form.
    assert ref <= condensed.objective(np.concatenate([Us.reshape(-1), ss])) + tol
    # Feasible in both matrix forms.
    assert max(sparse.residuals(z).values()) < 1e-7
    assert max(condensed.residuals(w).values()) < 1e-9


def test_inert_slots_do_not_change_the_optimum():
    st, stage = random_case("per_row_slack")
    wide = QPStructure(**{**st.__dict__, "slots": st.slots + 2})
    N, nx = st.horizon, st.nx
    G = np.zeros((N, wide.slots, nx))
    G[:, : st.slots] = stage.G
    h = np.ones((N, wide.slots))
    h[:, : st.slots] = stage.h
    padded = StageData(**{**stage.__dict__, "G": G, "h": h})
    w = solve_condensed(CondensedAssembler(st).assemble(stage))
    w_wide = solve_condensed(CondensedAssembler(wide).assemble(padded))
    assert np.allclose(w_wide[: st.n_inputs], w[: st.n_inputs], atol=1e-9)
    slack_wide = w_wide[wide.n_inputs :].reshape(N, wide.slots)
    assert np.allclose(slack_wide[:, st.slots :], 0.0, atol=1e-12)


def test_recorded_stages_cover_active_rows_and_slack():
    reasons = {meta["reason"] for meta, _, _ in RECORDED}
    assert any(meta["slack_total"] > 1e-3 for meta, _, _ in RECORDED)
    assert any(meta["active_rows"] > 0 for meta, _, _ in RECORDED)
    assert any(meta["inside_rows"] > 0 for meta, _, _ in RECORDED)
    assert {m["scenario"] for m, _, _ in RECORDED} == {"paper_formation", "paper_obstacles"}
    assert len(reasons) >= 6
    # And the slack is really used at the optimum of the stage that recorded it.
    meta, st, stage = max(RECORDED, key=lambda r: r[0]["slack_total"])
    w = solve_condensed(CondensedAssembler(st).assemble(stage))
    per_source = w[st.n_inputs :].reshape(st.horizon, st.slots).max(axis=0)
    assert float(per_source.sum()) == pytest.approx(meta["slack_total"], rel=1e-4)
