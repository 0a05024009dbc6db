"""Solver registry: one small unit per (backend, solver), chosen by lower-case name.

Three backends solve the same QP (`vompc_edu.qp`):

* `"direct"`: the matrices assembled by hand, handed to the solver's own Python API with
  a persistent workspace (DAQP on the condensed form; OSQP and PIQP on the sparse form,
  updated in place). The default, and the fast path.
* `"qpsolvers"`: the same matrices through `qpsolvers.solve_problem`, so any installed
  qpsolvers solver can be tried (dense solvers get the condensed form, sparse ones the
  sparse form).
* `"cvxpy"`: the `CvxpyFormulation`, solved by cvxpy calling the named solver.

Every unit returns a `QPSolution` and never raises for a numerical failure: it reports a
status. A unit's `time_limit` (and the `budget` a caller passes to `solve`, whichever is
smaller) bounds the wall time of assembly and solve together: DAQP and OSQP get what
remains as their own time limit, PIQP (which has none) an iteration limit from its measured
cost per iteration, and a unit that finishes after its limit reports `"time_limit"` and
discards the point (docs/robustness.md states what each solver guarantees). Inputs are
checked finite before a solve; the answer is checked finite and feasible within
`FEASIBILITY_TOL` after it. On the direct backend `"auto"` is DAQP on the
condensed form with slack variables added on demand, handing over to PIQP on the sparse
form when a step needs many slacks; on qpsolvers it is PIQP, on cvxpy Clarabel.
"""

from __future__ import annotations

import importlib.util
import math
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from vompc_edu.qp import (
    CondensedAssembler,
    CvxpyFormulation,
    QPStructure,
    QuadraticProgram,
    SparseAssembler,
    StageData,
)

__all__ = [
    "FEASIBILITY_TOL",
    "QPSolution",
    "QPSolver",
    "UnknownSolverError",
    "available_solvers",
    "make_solver",
    "resolve_solver",
    "solver_table",
]

FEASIBILITY_TOL = 1e-4
"""Largest accepted constraint violation of a returned point, relative to `1 + |rhs|`."""


class UnknownSolverError(ValueError):
    """A solver or backend name that is unknown or not installed; lists what is available."""


@dataclass
class QPSolution:
    """What a solver unit returns for one step (never raised, always reported)."""

    found: bool
    status: str
    """`"solved"`, or what went wrong: `"infeasible"`, `"max_iter"`, `"time_limit"`,
    `"non_finite_input"`, `"non_finite_output"`, `"infeasible_point"`, `"no_solution"`,
    `"error: ..."`."""
    solver: str
    backend: str
    form: str
    X: np.ndarray | None = None
    """`(N+1, nx)` predicted states including `x0`."""
    U: np.ndarray | None = None
    """`(N, nu)` planned inputs [N]."""
    s: np.ndarray | None = None
    """`(M,)` slack of each half-plane source [m/s]."""
    objective: float = math.nan
    solve_time: float = 0.0
    """Wall time of the solver call [s]."""
    assemble_time: float = 0.0
    """Wall time spent writing the QP (matrices or cvxpy Parameters) [s]."""
    iterations: int | None = None


def _installed(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def _smaller(a: float | None, b: float | None) -> float | None:
    """The smaller of two optional limits [s] (None: no limit)."""
    if a is None:
        return b
    if b is None:
        return a
    return min(a, b)


class QPSolver:
    """Base of a solver unit: holds the structure, the assembler and any warm-start state."""

    backend: ClassVar[str] = ""
    name: ClassVar[str] = ""
    form: ClassVar[str] = "sparse"
    module: ClassVar[str] = ""
    description: ClassVar[str] = ""

    def __init__(self, structure: QPStructure, time_limit: float | None = None) -> None:
        self.structure = structure
        self.time_limit = time_limit
        self.assembler = (
            CondensedAssembler(structure)
            if self.form == "condensed"
            else SparseAssembler(structure)
        )
        self.last_qp: QuadraticProgram | None = None
        self._deadline: float | None = None

    def remaining(self) -> float | None:
        """Wall time [s] left of the current solve's limit (negative once past it), or None."""
        return None if self._deadline is None else self._deadline - time.perf_counter()

    def _start(self, budget: float | None) -> float | None:
        """Set the deadline of a solve starting now; return its limit [s] (None: none)."""
        limit = _smaller(self.time_limit, budget)
        self._deadline = None if limit is None else time.perf_counter() + limit
        return limit

    @classmethod
    def installed(cls) -> bool:
        """Whether the Python module this unit needs can be imported."""
        return _installed(cls.module)

    def _result(self, status: str, **kw) -> QPSolution:
        return QPSolution(
            found=status == "solved",
            status=status,
            solver=self.name,
            backend=self.backend,
            form=self.form,
            **kw,
        )

    def solve(self, stage: StageData, budget: float | None = None) -> QPSolution:
        """Assemble, check, solve, check; a failure is a status, not an exception.

        `budget` [s] is the wall time the caller can spare (the rest of a control step's
        limit); the solve is bounded by the smaller of it and `time_limit`. With nothing
        left the unit returns `"time_limit"` at once.
        """
        t0 = time.perf_counter()
        limit = self._start(budget)
        if limit is not None and limit <= 0:
            return self._result("time_limit")
        qp = self.assembler.assemble(stage)
        self.last_qp = qp
        t1 = time.perf_counter()
        if not (qp.is_finite() and np.isfinite(stage.x0.sum())):
            return self._result("non_finite_input", assemble_time=t1 - t0)
        if self._deadline is not None and t1 >= self._deadline:
            return self._result("time_limit", assemble_time=t1 - t0)
        try:
            z, status, iterations = self._solve_qp(qp)
        except Exception as exc:  # a solver binding may raise anything
            return self._result(
                f"error: {type(exc).__name__}: {exc}".splitlines()[0][:200],
                assemble_time=t1 - t0,
                solve_time=time.perf_counter() - t1,
            )
        t2 = time.perf_counter()
        timing = {"assemble_time": t1 - t0, "solve_time": t2 - t1, "iterations": iterations}
        if self._deadline is not None and t2 > self._deadline and status == "solved":
            status = "time_limit"  # late: the caller has moved on to its fallbacks
        if status != "solved":
            return self._result(status, **timing)
        if z is None:
            return self._result("no_solution", **timing)
        status = check_point(qp, z)
        if status != "solved":
            return self._result(status, **timing)
        X, U, s = self.assembler.unpack(z, stage)
        return self._result("solved", X=X, U=U, s=s, objective=qp.objective(z), **timing)

    def _solve_qp(self, qp: QuadraticProgram) -> tuple[np.ndarray | None, str, int | None]:
        raise NotImplementedError


def check_point(qp: QuadraticProgram, z: np.ndarray) -> str:
    """`"solved"` if `z` is finite and feasible within `FEASIBILITY_TOL`, else why not."""
    z = np.asarray(z, dtype=float)
    if z.shape != (qp.n,) or not np.all(np.isfinite(z)):
        return "non_finite_output"
    res = qp.residuals(z)
    scale = 1.0 + max(
        float(np.max(np.abs(qp.b))) if qp.b is not None and qp.b.size else 0.0,
        float(np.max(np.abs(qp.h))) if qp.h is not None and qp.h.size else 0.0,
    )
    if max(res.values()) > FEASIBILITY_TOL * scale:
        return "infeasible_point"
    return "solved"


# ----------------------------------------------------------------------------- direct


_DAQP_STATUS = {
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "max_iter",
    -5: "nonconvex",
    -6: "overdetermined_initial_set",
    -7: "time_limit",
}


def _daqp_sense(lam: np.ndarray) -> np.ndarray:
    """DAQP's warm-start flags from multipliers: active (1), and lower bound active (+2)."""
    sense = np.zeros(lam.size, dtype=np.int32)
    sense[lam > 0] = 1
    sense[lam < 0] = 3
    return sense


class DaqpDirect(QPSolver):
    r"""DAQP (dual active set) on the condensed form, with slack variables added on demand.

    The soft QP has one slack per OCA row, most of them zero at the optimum, and a dense
    solver pays for every variable. So the unit solves the QP with only a working set
    $\mathcal S$ of slack variables (the others fixed at zero) and checks the exact-penalty
    certificate of the full problem: a slack $s_j \notin \mathcal S$ may stay at zero
    exactly when its rows' multipliers satisfy $\sum_{r \to j} \lambda_r \le \rho$
    (stationarity in $s_j$ with $\mu_j = \rho - \sum \lambda_r \ge 0$). Slacks that fail
    the test join $\mathcal S$ and the QP is solved again; when none fail, the point with
    $s_j = 0$ outside $\mathcal S$ satisfies the KKT conditions of the full QP, so it is
    its optimum. $\mathcal S$ starts from the slacks in use at the previous step. When a
    working QP is infeasible, a phase-one QP with one slack per source (small and always
    feasible) tells which rows cannot hold, and their slacks join $\mathcal S$.
    """

    backend, name, form, module = "direct", "daqp", "condensed", "daqp"
    description = "dual active-set, dense; condensed form; slacks added on demand, warm start"
    max_rounds = 8
    max_working: int | None = None
    """Give up (status `"working_set_limit"`) when more slacks than this are needed."""

    def __init__(self, structure: QPStructure, time_limit: float | None = None) -> None:
        super().__init__(structure, time_limit)
        self._working: np.ndarray = np.zeros(0, dtype=np.int64)
        self._sense: dict[int, np.ndarray] = {}
        self._columns = structure.slack_columns()

    def _solve_working(self, qp, row_slack: np.ndarray, k: int, opts: dict):
        """Solve with `k` slack variables; row `r` uses slack `row_slack[r]` (-1: none)."""
        import daqp

        nU = self.structure.n_inputs
        n = nU + k
        H = np.zeros((n, n))
        H[:nU, :nU] = qp.P[:nU, :nU]
        idx = np.arange(nU, n)
        H[idx, idx] = self.structure.weights.slack_quadratic
        f = np.empty(n)
        f[:nU] = qp.q[:nU]
        f[nU:] = self.structure.weights.slack
        m = qp.h.size
        A = np.zeros((m, n))
        A[:, :nU] = qp.G[:, :nU]
        rows = np.flatnonzero(row_slack >= 0)
        A[rows, nU + row_slack[rows]] = -1.0
        bupper = np.concatenate([qp.ub[:nU], np.full(k, 1e30), qp.h])
        blower = np.concatenate([qp.lb[:nU], np.zeros(k), np.full(m, -1e30)])
        sense = self._sense.get(k)
        if sense is None or sense.size != bupper.size:
            sense = np.zeros(bupper.size, dtype=np.int32)
        x, _fval, exitflag, info = daqp.solve(H, f, A, bupper, blower, sense, **opts)
        iterations = info.get("iterations") if isinstance(info, dict) else None
        lam = info.get("lam") if isinstance(info, dict) else None
        return x, exitflag, iterations, lam

    def _row_slack(self, working: np.ndarray) -> np.ndarray:
        """Each row's position in `working` (sorted slack indices), or -1."""
        position = np.searchsorted(working, self._columns)
        found = position < working.size
        found[found] = working[position[found]] == self._columns[found]
        return np.where(found, position, -1)

    def _violated_by_phase_one(self, qp, opts: dict) -> np.ndarray | None:
        """Slack indices of the rows a shared-slack solve cannot satisfy.

        One slack per source shared by its rows keeps the QP small and always feasible; the
        rows its optimum still violates are the ones that need their own slack.
        """
        st = self.structure
        M = st.slots
        shared = np.tile(np.arange(M), st.horizon)
        x, flag, _its, _lam = self._solve_working(qp, shared, M, opts)
        if flag not in (1, 2):
            return None
        U = x[: st.n_inputs]
        violated = qp.G[:, : st.n_inputs] @ U - qp.h > 1e-9
        return np.unique(self._columns[violated])

    def _options(self) -> dict | None:
        """DAQP's settings for the next call: what remains of the limit, or None if nothing."""
        left = self.remaining()
        if left is None:
            return {}
        return {"time_limit": left} if left > 0 else None

    def _solve_qp(self, qp):
        st = self.structure
        nU, nS = st.n_inputs, st.n_slack
        working = self._working[self._working < nS]
        iterations = 0
        phase_one_done = False
        for _ in range(self.max_rounds):
            opts = self._options()
            if opts is None:  # the limit ran out between two working sets
                return None, "time_limit", iterations
            x, flag, its, lam = self._solve_working(
                qp, self._row_slack(working), working.size, opts
            )
            iterations += its or 0
            if flag in (1, 2) and lam is not None:
                self._sense[working.size] = _daqp_sense(lam)
                row_lam = lam[nU + working.size :]
                pull = np.bincount(self._columns, weights=np.maximum(row_lam, 0.0), minlength=nS)
                pull[working] = 0.0
                extra = np.flatnonzero(pull > st.weights.slack * (1.0 + 1e-9))
                if extra.size == 0:
                    z = np.zeros(nU + nS)
                    z[:nU] = x[:nU]
                    z[nU + working] = x[nU:]
                    # next step starts from the slacks in use now, not from every slack tried
                    self._working = working[x[nU:] > 1e-9]
                    return z, "solved", iterations
                working = np.union1d(working, extra)
            elif flag == -1 and working.size < nS:
                opts = self._options()
                if opts is None:
                    return None, "time_limit", iterations
                needed = None if phase_one_done else self._violated_by_phase_one(qp, opts)
                phase_one_done = True
                if needed is None or np.all(np.isin(needed, working)):
                    needed = np.arange(nS)
                working = np.union1d(working, needed)
            else:
                self._working = np.zeros(0, dtype=np.int64)
                self._sense.clear()
                return None, _DAQP_STATUS.get(flag, f"exitflag {flag}"), iterations
            if self.max_working is not None and working.size > self.max_working:
                self._working = np.zeros(0, dtype=np.int64)
                return None, "working_set_limit", iterations
        self._working = working
        return None, "max_iter", iterations


class OsqpDirect(QPSolver):
    """OSQP on the sparse form, set up once and updated in place (warm-started ADMM)."""

    backend, name, form, module = "direct", "osqp", "sparse", "osqp"
    description = "ADMM, sparse; workspace updated in place; warm start on"
    settings: ClassVar[dict] = {
        "eps_abs": 1e-6,
        "eps_rel": 1e-6,
        "max_iter": 20000,
        "polishing": True,
        "verbose": False,
        "warm_starting": True,
    }

    no_limit: ClassVar[float] = 1e10
    """OSQP's own default `time_limit` [s], meaning none."""

    def __init__(self, structure: QPStructure, time_limit: float | None = None) -> None:
        super().__init__(structure, time_limit)
        self._solver = None
        self._limited = False

    def _patterns(self, qp: QuadraticProgram) -> None:
        """Permutations from the assembler's CSC data to OSQP's stacked matrices (once)."""
        import scipy.sparse as sp

        def ids(m, start):
            out = m.copy()
            out.data = np.arange(start + 1, start + m.nnz + 1, dtype=float)
            return out

        self._box = np.flatnonzero(np.isfinite(qp.lb) | np.isfinite(qp.ub))
        nbox = self._box.size
        nA, nG = qp.A.nnz, qp.G.nnz
        eye = sp.csc_matrix(
            (np.arange(nA + nG + 1, nA + nG + nbox + 1, dtype=float), (np.arange(nbox), self._box)),
            shape=(nbox, qp.n),
        )
        stacked = sp.vstack([ids(qp.A, 0), ids(qp.G, nA), eye], format="csc")
        stacked.sort_indices()
        self._A_perm = stacked.data.astype(np.int64) - 1
        self._A_template = stacked
        upper = sp.triu(ids(qp.P, 0), format="csc")
        upper.sort_indices()
        self._P_perm = upper.data.astype(np.int64) - 1
        self._P_template = upper
        self._ones = np.ones(nbox)

    def _solve_qp(self, qp):
        import osqp

        if self._solver is None:
            self._patterns(qp)
        Ax = np.concatenate([qp.A.data, qp.G.data, self._ones])[self._A_perm]
        Px = qp.P.data[self._P_perm]
        lo = np.concatenate([qp.b, np.full(qp.h.size, -np.inf), qp.lb[self._box]])
        u = np.concatenate([qp.b, qp.h, qp.ub[self._box]])
        left = self.remaining()
        if left is not None and left <= 0:
            return None, "time_limit", 0
        if self._solver is None:
            opts = dict(self.settings)
            if left is not None:
                opts["time_limit"] = left  # OSQP counts its set-up against it too
            self._limited = left is not None
            A = self._A_template.copy()
            A.data = Ax
            P = self._P_template.copy()
            P.data = Px
            solver = osqp.OSQP()
            solver.setup(P, qp.q, A, lo, u, **opts)
            self._solver = solver
        else:
            self._solver.update(Px=Px, q=qp.q, Ax=Ax, l=lo, u=u)
            if left is not None:
                self._solver.update_settings(time_limit=max(self.remaining() or 0.0, 1e-9))
                self._limited = True
            elif self._limited:
                self._solver.update_settings(time_limit=self.no_limit)
                self._limited = False
        res = self._solver.solve(raise_error=False)
        status = str(res.info.status).lower()
        if res.info.status_val == 1:
            return res.x, "solved", int(res.info.iter)
        if res.info.status_val == 2:  # "solved inaccurate": measured up to 2.5e-3 N off
            return None, "inaccurate", int(res.info.iter)
        if "time" in status:
            return None, "time_limit", int(res.info.iter)
        if "infeasible" in status:
            return None, "infeasible", int(res.info.iter)
        if "max" in status:
            return None, "max_iter", int(res.info.iter)
        return None, status.replace(" ", "_"), int(res.info.iter)


class PiqpDirect(QPSolver):
    """PIQP (proximal interior point) on the sparse form; set up once, then updated.

    PIQP has no time limit, so under one the unit caps its iterations: `max_iter` is what
    remains of the limit divided by the measured wall time of one iteration (at first a
    quarter of the set-up's, which factorises the KKT matrix once after analysing and
    scaling it, measured here at about ten iterations). An iteration cannot be
    interrupted, so a solve may overrun by the spread of its cost; stopped at the cap it
    reports `"time_limit"`.
    """

    backend, name, form, module = "direct", "piqp", "sparse", "piqp"
    description = "proximal interior point, sparse; workspace updated in place"
    shortest_iteration: ClassVar[float] = 1e-7
    """Floor of the per-iteration estimate [s], so a coarse clock cannot make it zero."""

    def __init__(self, structure: QPStructure, time_limit: float | None = None) -> None:
        super().__init__(structure, time_limit)
        self._solver = None
        self._max_iter: int | None = None
        self.per_iteration: float | None = None
        """Measured wall time of one interior-point iteration [s] (None before a solve)."""

    def _iteration_cap(self) -> int | None:
        """`max_iter` for the next solve: PIQP's default, or fewer to meet the limit."""
        left = self.remaining()
        if left is None:
            return self._max_iter
        per = max(self.per_iteration or 0.0, self.shortest_iteration)
        return min(self._max_iter, int(left / per))

    def _solve_qp(self, qp):
        import piqp

        P = qp.P
        lb = np.where(np.isfinite(qp.lb), qp.lb, -1e30)
        ub = np.where(np.isfinite(qp.ub), qp.ub, 1e30)
        h_l = np.full(qp.h.size, -1e30)
        if self._solver is None:
            t0 = time.perf_counter()
            solver = piqp.SparseSolver()
            solver.settings.eps_abs = 1e-8
            solver.settings.eps_rel = 1e-9
            solver.settings.verbose = False
            solver.setup(P, qp.q, qp.A, qp.b, qp.G, h_l, qp.h, lb, ub)
            self._solver = solver
            if self._max_iter is None:
                self._max_iter = int(solver.settings.max_iter)
            if self.per_iteration is None:
                self.per_iteration = (time.perf_counter() - t0) / 4
        else:
            self._solver.update(
                P=P, c=qp.q, A=qp.A, b=qp.b, G=qp.G, h_l=h_l, h_u=qp.h, x_l=lb, x_u=ub
            )
        cap = self._iteration_cap()
        if cap is not None and cap < 1:
            return None, "time_limit", 0
        self._solver.settings.max_iter = cap
        t1 = time.perf_counter()
        status = self._solver.solve()
        elapsed = time.perf_counter() - t1
        info = self._solver.result.info
        if info.iter > 0:
            # follow a slower iteration at once, a faster one slowly (a cap must not overrun)
            measured = elapsed / int(info.iter)
            self.per_iteration = max(measured, 0.9 * (self.per_iteration or measured))
        if status == piqp.PIQP_SOLVED:
            return np.array(self._solver.result.x), "solved", int(info.iter)
        if status == piqp.PIQP_MAX_ITER_REACHED and cap < self._max_iter:
            return None, "time_limit", int(info.iter)  # stopped by the cap, not by PIQP
        self._solver = None  # a fresh set-up next time
        name = {
            piqp.PIQP_PRIMAL_INFEASIBLE: "infeasible",
            piqp.PIQP_DUAL_INFEASIBLE: "unbounded",
            piqp.PIQP_MAX_ITER_REACHED: "max_iter",
        }.get(status, "numerics")
        return None, name, int(info.iter)


# -------------------------------------------------------------------------- qpsolvers

_QPSOLVERS_OPTIONS = {
    "osqp": {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 20000, "polishing": True},
    "piqp": {"eps_abs": 1e-8, "eps_rel": 1e-9},
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "scs": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iters": 100000},
    "clarabel": {},
    "daqp": {},
    "quadprog": {},
    "highs": {},
}
"""Per-solver options on the qpsolvers backend; the tolerances the comparison tests state."""


class QpsolversUnit(QPSolver):
    """Any qpsolvers solver on the condensed (dense solvers) or sparse form."""

    backend, module = "qpsolvers", "qpsolvers"
    description = "qpsolvers.solve_problem on the assembled matrices"

    def _solve_qp(self, qp):
        import qpsolvers

        problem = qp.to_qpsolvers()
        opts = dict(_QPSOLVERS_OPTIONS.get(self.name, {}))
        left = self.remaining()
        if left is not None and self.name in ("osqp", "clarabel", "highs", "scs"):
            if left <= 0:
                return None, "time_limit", None
            opts["time_limit"] = left
        sol = qpsolvers.solve_problem(problem, solver=self.name, **opts)
        if not sol.found or sol.x is None:
            return None, "no_solution", None
        return np.asarray(sol.x, dtype=float), "solved", None


def _qpsolvers_unit(solver: str) -> type[QPSolver]:
    import qpsolvers

    dense_only = solver in qpsolvers.dense_solvers and solver not in qpsolvers.sparse_solvers
    return type(
        f"Qpsolvers_{solver}",
        (QpsolversUnit,),
        {"name": solver, "form": "condensed" if dense_only or solver == "proxqp" else "sparse"},
    )


# ------------------------------------------------------------------------------ cvxpy

_CVXPY_NAMES = {
    "osqp": "OSQP",
    "piqp": "PIQP",
    "clarabel": "CLARABEL",
    "daqp": "DAQP",
    "proxqp": "PROXQP",
    "scs": "SCS",
    "highs": "HIGHS",
    "ecos": "ECOS",
    "gurobi": "GUROBI",
    "mosek": "MOSEK",
}
_CVXPY_OPTIONS = {
    "osqp": {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 20000, "polish": True},
    "scs": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iters": 100000},
    "piqp": {"eps_abs": 1e-8, "eps_rel": 1e-9},
}


class CvxpyUnit(QPSolver):
    """cvxpy calling the named solver on the Parameter-based formulation."""

    backend, form, module = "cvxpy", "cvxpy", "cvxpy"
    description = "cvxpy problem compiled once with Parameters (DPP), re-solved"

    def __init__(self, structure: QPStructure, time_limit: float | None = None) -> None:
        self.structure = structure
        self.time_limit = time_limit
        self.formulation = CvxpyFormulation(structure)
        self.assembler = None
        self.last_qp = None
        self._deadline = None

    def solve(self, stage: StageData, budget: float | None = None) -> QPSolution:
        """Assign the Parameters and let cvxpy call the solver.

        A cvxpy solve cannot be interrupted: the limit is checked before it and after it
        (a late answer is reported as `"time_limit"`).
        """
        import cvxpy as cp

        t0 = time.perf_counter()
        limit = self._start(budget)
        if limit is not None and limit <= 0:
            return self._result("time_limit")
        try:
            stage.check_finite()
        except ValueError:
            return self._result("non_finite_input")
        self.formulation.assign(stage)
        t1 = time.perf_counter()
        problem = self.formulation.problem
        try:
            problem.solve(
                solver=_CVXPY_NAMES[self.name],
                warm_start=self.name != "proxqp",
                **_CVXPY_OPTIONS.get(self.name, {}),
            )
        except Exception as exc:
            return self._result(
                f"error: {type(exc).__name__}: {exc}".splitlines()[0][:200],
                assemble_time=t1 - t0,
                solve_time=time.perf_counter() - t1,
            )
        t2 = time.perf_counter()
        timing = {"assemble_time": t1 - t0, "solve_time": t2 - t1}
        if self._deadline is not None and t2 > self._deadline:
            return self._result("time_limit", **timing)
        if problem.status != cp.OPTIMAL:  # OPTIMAL_INACCURATE was seen 5.7e-2 N off
            return self._result(str(problem.status).replace(" ", "_"), **timing)
        X, U, s = self.formulation.unpack()
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(U)) and np.all(np.isfinite(s))):
            return self._result("non_finite_output", **timing)
        return self._result("solved", X=X, U=U, s=s, objective=float(problem.value), **timing)


def _cvxpy_unit(solver: str) -> type[QPSolver]:
    return type(f"Cvxpy_{solver}", (CvxpyUnit,), {"name": solver})


class AutoDirect(QPSolver):
    """DAQP with slacks on demand while few slacks are active, PIQP on the sparse form beyond.

    Most control steps need no slack or a few (DAQP on a small dense QP, tens of
    microseconds); in a tight encounter many rows may need slack, and the dense QP grows
    with every one while the sparse form does not. The step's result names the solver that
    produced it.
    """

    backend, name, form, module = "direct", "auto", "condensed", "daqp"
    description = "daqp with slacks on demand; piqp (sparse) when many slacks are active"

    def __init__(self, structure: QPStructure, time_limit: float | None = None) -> None:
        self.structure = structure
        self.time_limit = time_limit
        self.dense = DaqpDirect(structure, time_limit)
        self.dense.max_working = max(16, 4 * structure.slots)
        self.sparse = PiqpDirect(structure, time_limit)
        self.assembler = self.dense.assembler
        self.last_qp = None
        self._deadline = None

    @classmethod
    def installed(cls) -> bool:
        """Both DAQP and PIQP are needed."""
        return _installed("daqp") and _installed("piqp")

    def solve(self, stage: StageData, budget: float | None = None) -> QPSolution:
        """DAQP first; PIQP on the sparse form when DAQP gives up or fails.

        Both share one limit: PIQP gets what DAQP left of it.
        """
        limit = self._start(budget)
        first = self.dense.solve(stage, limit)
        self.last_qp = self.dense.last_qp
        if first.found:
            return first
        second = self.sparse.solve(stage, self.remaining())
        second.assemble_time += first.assemble_time
        second.solve_time += first.solve_time
        self.last_qp = self.sparse.last_qp
        return second


# --------------------------------------------------------------------------- registry

_DIRECT: dict[str, type[QPSolver]] = {
    u.name: u for u in (AutoDirect, DaqpDirect, OsqpDirect, PiqpDirect)
}


def available_solvers(backend: str = "direct") -> tuple[str, ...]:
    """Installed solver names on a backend, sorted."""
    if backend == "direct":
        return tuple(sorted(n for n, u in _DIRECT.items() if u.installed()))
    if backend == "qpsolvers":
        if not _installed("qpsolvers"):
            return ()
        import qpsolvers

        return tuple(sorted(qpsolvers.available_solvers))
    if backend == "cvxpy":
        if not _installed("cvxpy"):
            return ()
        import cvxpy as cp

        installed = set(cp.installed_solvers())
        return tuple(sorted(n for n, c in _CVXPY_NAMES.items() if c in installed))
    raise UnknownSolverError(f"unknown backend {backend!r} (known: direct, qpsolvers, cvxpy)")


def solver_table() -> list[dict[str, str]]:
    """One row per installed (backend, solver) with its QP form, for `vompc solvers`."""
    rows = []
    for backend in ("direct", "qpsolvers", "cvxpy"):
        for name in available_solvers(backend):
            unit = _unit(backend, name)
            rows.append(
                {
                    "backend": backend,
                    "solver": name,
                    "form": unit.form,
                    "description": unit.description,
                }
            )
    return rows


def resolve_solver(backend: str, solver: str, structure: QPStructure) -> str:
    """The concrete solver name for `solver` (which may be `"auto"`), or UnknownSolverError."""
    names = available_solvers(backend)
    if solver == "auto":
        preferred = {
            "direct": ("auto", "piqp", "daqp", "osqp"),
            "qpsolvers": ("piqp", "clarabel", "osqp"),
            "cvxpy": ("clarabel", "piqp", "osqp"),
        }[backend]
        for name in preferred:
            if name in names:
                return name
        if names:
            return names[0]
        raise UnknownSolverError(f"no solver is installed for backend {backend!r}")
    if solver not in names:
        shown = ", ".join(names) if names else "none"
        raise UnknownSolverError(
            f"unknown or missing solver {solver!r} for backend {backend!r} (available: {shown})"
        )
    return solver


def _unit(backend: str, name: str) -> type[QPSolver]:
    if backend == "direct":
        return _DIRECT[name]
    if backend == "qpsolvers":
        return _qpsolvers_unit(name)
    return _cvxpy_unit(name)


def make_solver(
    backend: str, solver: str, structure: QPStructure, time_limit: float | None = None
) -> QPSolver:
    """A stateful solver unit for one controller (holds workspaces and warm starts)."""
    name = resolve_solver(backend, solver, structure)
    return _unit(backend, name)(structure, time_limit)
