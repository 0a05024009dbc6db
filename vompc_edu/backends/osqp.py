"""OSQP on the sparse form, its workspace updated in place (`OsqpDirect`)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from vompc_edu.backends.base import QPSolver
from vompc_edu.qp import QPStructure, QuadraticProgram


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

        A, G = qp.A, qp.G
        # the sparse form (this unit's) has CSC equality and inequality rows
        assert A is not None, "sparse form: equality rows"
        assert not isinstance(A, np.ndarray), "sparse form: CSC equality rows"
        assert G is not None, "sparse form: inequality rows"
        assert not isinstance(G, np.ndarray), "sparse form: CSC inequality rows"
        self._box = np.flatnonzero(np.isfinite(qp.lb) | np.isfinite(qp.ub))
        nbox = self._box.size
        nA, nG = A.nnz, G.nnz
        eye = sp.csc_matrix(
            (np.arange(nA + nG + 1, nA + nG + nbox + 1, dtype=float), (np.arange(nbox), self._box)),
            shape=(nbox, qp.n),
        )
        stacked = sp.vstack([ids(A, 0), ids(G, nA), eye], format="csc")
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
