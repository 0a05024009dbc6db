"""cvxpy calling a named solver on the Parameter-based formulation (`CvxpyUnit`)."""

from __future__ import annotations

import time

import numpy as np

from vompc_edu.backends.base import QPSolution, QPSolver
from vompc_edu.qp import CvxpyFormulation, QPStructure, StageData

CVXPY_NAMES = {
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
CVXPY_OPTIONS = {
    "osqp": {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 20000, "polish": True},
    "scs": {"eps_abs": 1e-7, "eps_rel": 1e-7, "max_iters": 100000},
    "piqp": {"eps_abs": 1e-8, "eps_rel": 1e-9},
}


class CvxpyUnit(QPSolver):
    """cvxpy calling the named solver on the Parameter-based formulation.

    It has no `assembler`: cvxpy writes the problem from the formulation's Parameters.
    """

    backend, form, module = "cvxpy", "cvxpy", "cvxpy"
    description = "cvxpy problem compiled once with Parameters (DPP), re-solved"

    def __init__(self, structure: QPStructure, time_limit: float | None = None) -> None:
        self.structure = structure
        self.time_limit = time_limit
        self.formulation = CvxpyFormulation(structure)
        self.last_qp = None
        self._deadline = None

    def solve(
        self, stage: StageData, budget: float | None = None, *, continued: bool = False
    ) -> QPSolution:
        """Assign the Parameters and let cvxpy call the solver.

        A cvxpy solve cannot be interrupted: the limit is checked before it and after it
        (a late answer is reported as `"time_limit"`). cvxpy warm-starts from its last
        solve whether `continued` or not.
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
                solver=CVXPY_NAMES[self.name],
                warm_start=self.name != "proxqp",
                **CVXPY_OPTIONS.get(self.name, {}),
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


def cvxpy_unit_type(solver: str) -> type[QPSolver]:
    """The `CvxpyUnit` subclass calling cvxpy's solver `solver`."""
    return type(f"Cvxpy_{solver}", (CvxpyUnit,), {"name": solver})
