"""PIQP on the sparse form, its workspace updated in place (`PiqpDirect`)."""

from __future__ import annotations

import time
from typing import ClassVar

import numpy as np

from vompc_edu.backends.base import QPSolver
from vompc_edu.qp import QPStructure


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

    def _iteration_cap(self) -> int:
        """`max_iter` for the next solve: PIQP's default, or fewer to meet the limit."""
        assert self._max_iter is not None, "PIQP's default max_iter is read at its set-up"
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
        if cap < 1:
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
