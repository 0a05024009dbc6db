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
`FEASIBILITY_TOL` after it. On the direct backend `"auto"` is DAQP on the condensed form
(the OCA rows as DAQP's weighted soft rows) for short horizons and PIQP on the sparse form
for long ones (`AUTO_DENSE_INPUTS`); on qpsolvers it is PIQP, on cvxpy Clarabel.
"""

from __future__ import annotations

import importlib.util
import math
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numba import njit

from vompc_edu.qp import (
    CondensedAssembler,
    CvxpyFormulation,
    QPStructure,
    QuadraticProgram,
    SparseAssembler,
    StageData,
    dense_violation,
)

__all__ = [
    "AUTO_DENSE_INPUTS",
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
        qp = self._assemble(stage)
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
        if isinstance(self.assembler, CondensedAssembler) and qp.P is self.assembler._P:
            objective, status = self._check_condensed(qp, z)
        else:
            status = check_point(qp, z)
            objective = qp.objective(z) if status == "solved" else math.nan
        if status != "solved":
            return self._result(status, **timing)
        X, U, s = self.assembler.unpack(z, stage)
        return self._result("solved", X=X, U=U, s=s, objective=objective, **timing)

    def _assemble(self, stage: StageData) -> QuadraticProgram:
        return self.assembler.assemble(stage)

    def _check_condensed(self, qp: QuadraticProgram, z) -> tuple[float, str]:
        """`check_point` and the objective of the assembler's own condensed QP, from blocks."""
        z = np.asarray(z, dtype=float)
        if z.shape != (qp.n,):
            return math.nan, "non_finite_output"
        objective, worst, scale, finite = self.assembler.check(qp, z)
        if not finite:
            return math.nan, "non_finite_output"
        if worst > FEASIBILITY_TOL * (1.0 + scale):
            return math.nan, "infeasible_point"
        return objective, "solved"

    def _solve_qp(self, qp: QuadraticProgram) -> tuple[np.ndarray | None, str, int | None]:
        raise NotImplementedError


def check_point(qp: QuadraticProgram, z: np.ndarray) -> str:
    """`"solved"` if `z` is finite and feasible within `FEASIBILITY_TOL`, else why not."""
    z = np.asarray(z, dtype=float)
    if qp.form == "condensed" and qp.A is None and z.shape == (qp.n,):
        worst, scale, finite = dense_violation(qp.G, qp.h, qp.lb, qp.ub, z)
        if not finite:
            return "non_finite_output"
        return "infeasible_point" if worst > FEASIBILITY_TOL * (1.0 + scale) else "solved"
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


def _daqp_sense(lam: np.ndarray, base: np.ndarray) -> np.ndarray:
    """DAQP's warm-start flags: `base` (e.g. soft rows) plus active (1) and lower (+2).

    The numpy form of `_store_sense` (its test oracle).
    """
    sense = base.copy()
    sense[lam > 0] |= 1
    sense[lam < 0] |= 3
    return sense


_DAQP_SOFT = 8
"""DAQP's `sense` bit of a soft constraint."""


SCREEN_MARGIN = 0.3
"""A soft row joins DAQP's first working set when its residual `G_r U - h_r` at the
stage's linearisation inputs (else the last solution) is above `-SCREEN_MARGIN` [m/s]
(or it was active last time); only the cost of the solve
depends on it, never the answer (`DaqpDirect`)."""

GUESS_ACTIVE = 1e-6
"""A row starts active in DAQP's warm start when its residual at the guess is above
`-GUESS_ACTIVE` [m/s]."""

WORKING_CHUNK = 8
"""DAQP models are kept for working sets in multiples of this many rows (the rest padding)."""


@njit(cache=True)
def _fill_working(bupper, blower, sense_all, idx, Aw, bu, bl, sense) -> None:
    """DAQP's bounds and warm start of the working set `idx`.

    Its rows are already in `Aw[:len(idx)]`, `bu[nU:nU+len(idx)]`; the other slots are
    padded with a row that never binds (bounds +-1e30).
    """
    nU = Aw.shape[1]
    for i in range(nU):
        bu[i] = bupper[i]
        bl[i] = blower[i]
        sense[i] = sense_all[i]
    for j in range(Aw.shape[0]):
        if j < idx.shape[0]:
            bl[nU + j] = -1e30
            sense[nU + j] = sense_all[nU + idx[j]] | _DAQP_SOFT
        else:
            for i in range(nU):
                Aw[j, i] = 0.0
            Aw[j, 0] = 1.0
            bu[nU + j] = 1e30
            bl[nU + j] = -1e30
            sense[nU + j] = _DAQP_SOFT


@njit(cache=True)
def _bounds_sense(U, bupper, blower, sense_all) -> None:
    """Warm start of the input bounds from inputs `U`.

    Active (1) where `U` is at its upper bound, active at the lower (3) where at its
    lower, inactive elsewhere.
    """
    for i in range(U.shape[0]):
        tol = 1e-9 * (1.0 + abs(bupper[i]))
        if U[i] >= bupper[i] - tol:
            sense_all[i] = 1
        elif U[i] <= blower[i] + tol:
            sense_all[i] = 3
        else:
            sense_all[i] = 0


@njit(cache=True)
def _store_sense(sense_all, idx, lam, nU) -> None:
    """Every bound's and row's warm start from the working set's multipliers `lam`.

    Active (1) where `lam > 0`, active at the lower bound (3) where `lam < 0`, rows
    outside the working set inactive.
    """
    for i in range(sense_all.shape[0]):
        sense_all[i] = 0
    for j in range(nU + idx.shape[0]):
        i = j if j < nU else nU + idx[j - nU]
        if lam[j] > 0:
            sense_all[i] = 1
        elif lam[j] < 0:
            sense_all[i] = 3


class DaqpDirect(QPSolver):
    r"""DAQP (dual active set) on the condensed form, the OCA rows as soft constraints.

    The condensed QP has one slack per OCA row; a dense solver would pay for each as a
    variable. DAQP instead takes a row as *soft*: it solves
    $\min \tfrac12 U^T H U + f^T U + \sum_r (w_r s_r + s_r^2 / (2 \rho_r))$ subject to
    $G_r U \le h_r + s_r$, $s_r \ge 0$ in its dual, with one weight pair per row in the
    units of the original problem. With $w_r$ the L1 slack weight and $\rho_r = 1/\sigma$
    ($\sigma$ the quadratic slack weight) that is exactly the slack penalty of the QP, so
    the optimum is the same and the slack is the row's violation,
    $s_r = \max(0, G_r U - h_r)$. With one slack shared per source (`slack_per_row=False`)
    the rows are coupled through their slack and the full condensed QP is solved instead.

    DAQP's cost grows with every row it is given (each is multiplied by the inverse
    Cholesky factor of $H$ when the data change), while few rows bind. So the unit solves
    over a *working set* $W$ of rows: those active at the last solution or within
    `SCREEN_MARGIN` of binding there. Dropping soft rows only removes non-negative
    penalty terms, so the working-set problem's optimum $U_W$ lower-bounds the QP's
    objective; if $U_W$ also satisfies every row outside $W$, their slack and penalty are
    0 there and $U_W$ is the QP's optimum. Otherwise the violated rows join $W$ and the
    problem is solved again (finitely often: $W$ only grows). The rows outside $W$ are
    never formed on the inputs: their residuals come from the predicted states,
    $G_{k} x_{k+1} - h_k$ (`CondensedAssembler.row_residuals`). DAQP models persist per
    working-set size (in multiples of `WORKING_CHUNK`) and are warm-started from the
    last active set.
    """

    backend, name, form, module = "direct", "daqp", "condensed", "daqp"
    description = "dual active set, dense; condensed form; OCA rows as weighted soft rows"
    no_limit: ClassVar[float] = 0.0
    """DAQP's own default `time_limit` [s], meaning none."""

    def __init__(self, structure: QPStructure, time_limit: float | None = None) -> None:
        super().__init__(structure, time_limit)
        self._model = None
        """The DAQP model of the last solve (one per working-set size in `_models`)."""
        self._models: dict[int, list] = {}
        self._model_limit = self.no_limit
        self._sense: np.ndarray | None = None
        """Warm start of every bound and row (the QP's row order), from the last solve."""
        self._x: np.ndarray | None = None
        self._reference: np.ndarray | None = None
        self._last_qp: QuadraticProgram | None = None
        self.screen_margin = SCREEN_MARGIN
        self.last_rounds = 0
        """Working-set solves of the last solve (1: the first working set held)."""
        self.last_working = 0
        """Rows in the last working set."""

    @property
    def last_qp(self) -> QuadraticProgram | None:
        """The last QP assembled, its OCA rows formed (on first reading) if left for later."""
        if self._last_qp is not None and self._last_qp.P is self.assembler._P:
            self.assembler.fill_rows()
        return self._last_qp

    @last_qp.setter
    def last_qp(self, qp: QuadraticProgram | None) -> None:
        self._last_qp = qp

    def _assemble(self, stage: StageData) -> QuadraticProgram:
        # the working-set solve forms only the rows it needs, screened at the stage's
        # linearisation inputs (else at the last solution)
        g = stage.guess_inputs
        self._reference = None if g is None else np.ascontiguousarray(g, dtype=float).reshape(-1)
        return self.assembler.assemble(stage, rows=not self.structure.slack_per_row)

    def _options(self) -> dict | None:
        """DAQP's settings for the next call: what remains of the limit, or None if nothing."""
        left = self.remaining()
        if left is None:
            return {}
        return {"time_limit": left} if left > 0 else None

    def _model_for(self, size: int) -> list:
        """`[model, A, bupper, blower, sense, time limit]` with `size` row slots (made once)."""
        entry = self._models.get(size)
        if entry is None:
            import daqp

            st = self.structure
            nU = st.n_inputs
            m = nU + size
            A = np.zeros((size, nU))
            A[:, 0] = 1.0
            bu = np.full(m, 1e30)
            bl = np.full(m, -1e30)
            sense = np.zeros(m, dtype=np.int32)
            sense[nU:] = _DAQP_SOFT  # DAQP sizes its soft-row workspace at setup
            model = daqp.Model()
            model.setup(np.eye(nU), np.zeros(nU), A, bu, bl, sense)
            rho = np.zeros(m)
            rho[nU:] = 1.0 / max(st.weights.slack_quadratic, 1e-12)
            w = np.zeros(m)
            w[nU:] = st.weights.slack
            model.soft_weights(rho_l=rho, rho_u=rho, w_l=w, w_u=w)
            entry = [model, A, bu, bl, sense, self.no_limit]
            self._models[size] = entry
        return entry

    def _rows(self, qp):
        """`(H, f, bupper, blower, residuals(U, out), rows(idx, A_out, b_out))` of `qp`."""
        st = self.structure
        nU = st.n_inputs
        asm = self.assembler
        if qp.P is asm._P:  # this unit's own assembly: its buffers, rows formed on demand
            H, f, _A, bupper, blower = asm.soft
            if asm.rows_pending:
                return H, f, bupper, blower, asm.row_residuals, asm.rows_of
            A, h = _A, bupper[nU:]
        else:
            H = np.ascontiguousarray(qp.P[:nU, :nU])
            f = np.ascontiguousarray(qp.q[:nU])
            A = np.ascontiguousarray(qp.G[:, :nU])
            h = np.asarray(qp.h, dtype=float)
            bupper = np.concatenate([qp.ub[:nU], h])
            blower = np.concatenate([qp.lb[:nU], np.full(h.size, -1e30)])

        def residuals(U, out):
            np.subtract(A @ U, h, out=out)

        def rows(idx, A_out, b_out):
            A_out[:] = A[idx]
            b_out[:] = h[idx]

        return H, f, bupper, blower, residuals, rows

    def _solve_qp(self, qp):
        st = self.structure
        opts = self._options()
        if opts is None:  # nothing left of the limit
            return None, "time_limit", 0
        if not st.slack_per_row or qp.h.size == 0:
            return self._solve_full(qp, opts)
        nU = st.n_inputs
        m = qp.h.size
        H, f, bupper, blower, residuals, rows = self._rows(qp)
        if self._sense is None or self._sense.size != nU + m:
            self._sense = np.zeros(nU + m, dtype=np.int32)
        x_ref = self._reference
        if x_ref is None or x_ref.size != nU:
            x_ref = self._x if self._x is not None else np.zeros(nU)
        else:  # inputs the guess holds at a bound start active there (DAQP adds them one by one)
            _bounds_sense(x_ref, bupper, blower, self._sense)
        res = np.empty(m)
        residuals(x_ref, res)
        if self._reference is not None and self._reference.size == nU:
            # rows binding at the guess start active (the guess is the plan the solution is near)
            self._sense[nU:] = np.where(res > -GUESS_ACTIVE, 1, 0)
        working = (res > -self.screen_margin) | ((self._sense[nU:] & 1) != 0)
        rounds = total_iterations = 0
        cold = False
        while True:
            rounds += 1
            idx = np.flatnonzero(working)
            n_w = idx.size
            entry = self._model_for(-(-max(n_w, 1) // WORKING_CHUNK) * WORKING_CHUNK)
            model, Aw, bu, bl, sense = entry[:5]
            rows(idx, Aw[:n_w], bu[nU : nU + n_w])
            _fill_working(bupper, blower, self._sense, idx, Aw, bu, bl, sense)
            model.update(H=H, f=f, A=Aw, bupper=bu, blower=bl, sense=sense)
            self._model = model
            if rounds > 1:
                opts = self._options()
                if opts is None:
                    self._sense[:] = 0
                    return None, "time_limit", total_iterations
            limit = opts.get("time_limit", self.no_limit)
            if limit != entry[5]:
                model.settings = {"time_limit": limit}
                entry[5] = limit
            self._model_limit = limit
            x, _fval, exitflag, info = model.solve()
            iterations = info.get("iterations") if isinstance(info, dict) else None
            total_iterations += iterations or 0
            if exitflag not in (1, 2) and not cold and self._sense.any():
                # a warm start DAQP rejects (e.g. an overdetermined initial set): once cold
                self._sense[:] = 0
                cold = True
                continue
            if exitflag not in (1, 2):
                self._sense[:] = 0
                self._x = None
                return None, _DAQP_STATUS.get(exitflag, f"exitflag {exitflag}"), total_iterations
            x = np.asarray(x, dtype=float)
            residuals(x, res)
            # the working set's optimum is the QP's when no row outside it is violated
            joined = (res > 0.0) & ~working
            lam = info.get("lam") if isinstance(info, dict) else None
            if not joined.any():
                break
            working |= joined
            if lam is not None:  # the next round starts from this round's active set
                _store_sense(self._sense, idx, np.asarray(lam, dtype=float), nU)
        if lam is None:
            self._sense[:] = 0
        else:
            _store_sense(self._sense, idx, np.asarray(lam, dtype=float), nU)
        self._x = x.copy()
        self.last_rounds, self.last_working = rounds, int(n_w)
        z = np.empty(qp.n)
        z[:nU] = x
        np.maximum(res, 0.0, out=z[nU:])
        return z, "solved", total_iterations

    def _solve_full(self, qp, opts: dict):
        import daqp

        bupper = np.concatenate([qp.ub, qp.h])
        blower = np.concatenate([qp.lb, np.full(qp.h.size, -1e30)])
        bupper[~np.isfinite(bupper)] = 1e30
        sense = np.zeros(bupper.size, dtype=np.int32)
        x, _fval, exitflag, info = daqp.solve(qp.P, qp.q, qp.G, bupper, blower, sense, **opts)
        iterations = info.get("iterations") if isinstance(info, dict) else None
        if exitflag in (1, 2):
            return x, "solved", iterations
        return None, _DAQP_STATUS.get(exitflag, f"exitflag {exitflag}"), iterations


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


# --------------------------------------------------------------------------- registry

_DIRECT: dict[str, type[QPSolver]] = {u.name: u for u in (DaqpDirect, OsqpDirect, PiqpDirect)}

AUTO_DENSE_INPUTS = 90
"""`"auto"` on the direct backend takes DAQP on the condensed form while the
horizon has at most this many input variables `N nu` (its cost grows with their cube),
PIQP on the sparse form beyond. Measured on scenario 2 (ASR, 3 inputs): DAQP's median step
is the faster at N = 30 (1.7 against 2.2 ms), PIQP's at N = 40 (2.8 against 3.2 ms)."""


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
        small = structure.n_inputs <= AUTO_DENSE_INPUTS
        preferred = {
            "direct": ("daqp", "piqp", "osqp") if small else ("piqp", "daqp", "osqp"),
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
