"""Any qpsolvers solver on the assembled matrices (`QpsolversUnit`)."""

from __future__ import annotations

import numpy as np

from vompc_edu.backends.base import QPSolver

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


def qpsolvers_unit_type(solver: str) -> type[QPSolver]:
    """The `QpsolversUnit` subclass for qpsolvers' `solver`, on the form it takes."""
    import qpsolvers

    dense_only = solver in qpsolvers.dense_solvers and solver not in qpsolvers.sparse_solvers
    return type(
        f"Qpsolvers_{solver}",
        (QpsolversUnit,),
        {"name": solver, "form": "condensed" if dense_only or solver == "proxqp" else "sparse"},
    )
