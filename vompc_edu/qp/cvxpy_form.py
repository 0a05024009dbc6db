"""The QP of eq. (14) stated in cvxpy, compiled once with Parameters (DPP).

The readable statement of the problem the assemblers write as matrices; re-solved by
assigning parameter values.
"""

from __future__ import annotations

import numpy as np

from vompc_edu.qp.problem import OUTPUTS, QPStructure, StageData

__all__ = [
    "CvxpyFormulation",
]


class CvxpyFormulation:
    """The QP of eq. (14) stated in cvxpy, compiled once with Parameters.

    Every term of the cost is written as in the paper (tracking eq. 6, formation eq. 5 per
    neighbour, input energy eq. 8, terminal weight, L1 slack penalty), so this is the form
    to read and to print. A step assigns parameter values and re-solves; the problem is
    DPP (`problem.is_dcp(dpp=True)`), so cvxpy reuses its compiled parameter-to-data map.
    """

    form = "cvxpy"

    def __init__(self, structure: QPStructure) -> None:
        import cvxpy as cp

        self.structure = st = structure
        N, nx, nu, M, n_nb = st.horizon, st.nx, st.nu, st.slots, st.neighbours
        w = st.weights
        self.X = cp.Variable((N + 1, nx), name="x")
        self.U = cp.Variable((N, nu), name="tau")
        s_shape = (N, M) if st.slack_per_row else (M,)
        self.s = cp.Variable(s_shape, nonneg=True, name="s") if M else None
        self.x0 = cp.Parameter(nx, name="x0")
        self.A = [cp.Parameter((nx, nx), name=f"A{k}") for k in range(N)]
        self.B = [cp.Parameter((nx, nu), name=f"B{k}") for k in range(N)]
        self.c = cp.Parameter((N, nx), name="c")
        self.C = [cp.Parameter((OUTPUTS, nx), name=f"C{k}") for k in range(N)]
        self.e = cp.Parameter((N, OUTPUTS), name="e")
        self.reference = cp.Parameter((N, OUTPUTS), name="reference")
        self.neighbour_targets = [cp.Parameter((N, 2), name=f"q{j}") for j in range(n_nb)]
        self.G = [cp.Parameter((M, nx), name=f"G{k}") for k in range(N)] if M else []
        self.h = cp.Parameter((N, M), name="h") if M else None

        X, U = self.X, self.U
        sqrt_reg = np.sqrt(w.regularisation * st.regularisation)
        cost = 0
        constraints = [X[0] == self.x0]
        for k in range(N):
            scale = w.terminal if k == N - 1 else 1.0
            y = self.C[k] @ X[k + 1] + self.e[k]
            cost += scale * w.position * cp.sum_squares(y[:2] - self.reference[k, :2])
            cost += scale * w.velocity * cp.sum_squares(y[2:] - self.reference[k, 2:])
            for q in self.neighbour_targets:
                cost += w.formation * cp.sum_squares(y[:2] - q[k])
            if np.any(sqrt_reg > 0):
                cost += cp.sum_squares(cp.multiply(sqrt_reg, X[k + 1]))
            constraints.append(X[k + 1] == self.A[k] @ X[k] + self.B[k] @ U[k] + self.c[k])
            if M:
                assert self.s is not None  # made above when M > 0
                assert self.h is not None
                slack = self.s[k] if st.slack_per_row else self.s
                constraints.append(self.G[k] @ X[k + 1] <= self.h[k] + slack)
        cost += w.input * cp.sum_squares(U)
        if M:
            cost += w.slack * cp.sum(self.s) + 0.5 * w.slack_quadratic * cp.sum_squares(self.s)
        bound = np.tile(st.input_bound, (N, 1))
        constraints += [U <= bound, U >= -bound]
        self.problem = cp.Problem(cp.Minimize(cost), constraints)

    def assign(self, stage: StageData) -> None:
        """Copy a step's numbers into the Parameters."""
        st = self.structure
        self.x0.value = stage.x0
        for k in range(st.horizon):
            self.A[k].value = stage.A[k]
            self.B[k].value = stage.B[k]
            self.C[k].value = stage.C[k]
            if st.slots:
                self.G[k].value = stage.G[k]
        self.c.value = stage.c
        self.e.value = stage.e
        self.reference.value = stage.reference
        for j, q in enumerate(self.neighbour_targets):
            q.value = stage.neighbour_targets[:, j, :]
        if st.slots:
            assert self.h is not None  # a Parameter whenever there are rows
            self.h.value = stage.h

    def unpack(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(X (N+1, nx), U (N, nu), s (n_slack,))` after a solve."""
        s = np.zeros(0) if self.s is None else np.asarray(self.s.value, dtype=float).reshape(-1)
        return (
            np.asarray(self.X.value, dtype=float),
            np.asarray(self.U.value, dtype=float),
            s,
        )

    def sparse_vector(self) -> np.ndarray:
        """The current cvxpy solution in the sparse form's variable order."""
        X, U, s = self.unpack()
        return np.concatenate([X[1:].reshape(-1), U.reshape(-1), s])
