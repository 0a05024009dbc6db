r"""The condensed form of the QP: states eliminated, $x_k = F_k + \Gamma_k U$.

The decision vector is $w = (\tau_0..\tau_{N-1}, s)$ with a dense Hessian (for DAQP,
quadprog, ProxQP; best at small $N$).
"""

from __future__ import annotations

import numpy as np

from vompc_edu.qp.kernels import (
    CONDENSED_KERNELS,
    condensed_check,
    condensed_check_states,
    condensed_kernel,
    row_residuals,
    rows_kernel,
    rows_of,
    states_kernel,
)
from vompc_edu.qp.problem import OUTPUTS, QPStructure, QuadraticProgram, StageData, TrackingTargets

__all__ = [
    "CondensedAssembler",
]


class CondensedAssembler:
    r"""The condensed form: states eliminated, $w = (\tau_0..\tau_{N-1}, s)$, dense matrices.

    With $T_k = [F_k \mid \Gamma_k]$ so that $x_{k+1} = T_k [1; U]$, the recursion
    $T_0 = [A_0 x_0 + c_0 \mid B_0\ 0 \cdots]$, $T_k = A_k T_{k-1} + [c_k \mid 0 \cdots B_k \cdots]$
    gives every predicted state as an affine map of the inputs. All weighted residual rows of
    the cost are stacked into one matrix $R$ over $[1; U]$, so one product $R^T \mathrm{diag}(w) R$
    yields the constant, the gradient and the Hessian together.
    """

    form = "condensed"

    def __init__(self, structure: QPStructure) -> None:
        self.structure = st = structure
        N, nx, M = st.horizon, st.nx, st.slots
        nU, nS = st.n_inputs, st.n_slack
        self.n = nU + nS
        self.layout = {"u": slice(0, nU), "s": slice(nU, nU + nS)}
        self._T = np.zeros((N, nx, 1 + nU))
        self._E = np.zeros((N, nx, 1 + nU))
        nu = st.nu
        k = np.arange(N)[:, None, None]
        self._e_k = np.broadcast_to(k, (N, nx, nu))
        self._e_i = np.broadcast_to(np.arange(nx)[None, :, None], (N, nx, nu))
        self._e_j = np.broadcast_to(1 + nu * k + np.arange(nu)[None, None, :], (N, nx, nu))
        self._targets = TrackingTargets(st)
        self._kernel = CONDENSED_KERNELS.get((nx, nu), condensed_kernel)
        self._reg_idx = np.flatnonzero(st.regularisation > 0)
        reg_w = st.weights.regularisation * st.regularisation[self._reg_idx]
        self._reg_w = np.tile(reg_w, N)
        self._P = np.zeros((self.n, self.n))
        self._P[np.arange(nU, self.n), np.arange(nU, self.n)] = st.weights.slack_quadratic
        self._input_diag = 2.0 * st.weights.input
        self._q = np.zeros(self.n)
        self._q[nU:] = st.weights.slack
        self._G = np.zeros((N * M, self.n))
        self._G[np.arange(N * M), nU + st.slack_columns()] = -1.0
        self._h = np.zeros(N * M)
        self._slack_col = np.ascontiguousarray(st.slack_columns(), dtype=np.int64)
        # DAQP's soft-row problem (`soft`), written by the same kernel
        self._H_soft = np.zeros((nU, nU))
        self._A_soft = np.zeros((N * M, nU))
        self._bu_soft = np.concatenate([np.tile(st.input_bound, N), np.zeros(N * M)])
        self._bl_soft = np.concatenate([-np.tile(st.input_bound, N), np.full(N * M, -1e30)])
        self._reg_state = st.weights.regularisation * st.regularisation
        """`(nx,)` weight of every state's regularisation (0 where none)."""
        self._S = np.zeros((nx, nx))
        self._s = np.zeros(nx)
        self._pending: tuple[np.ndarray, np.ndarray] | None = None
        self._stage_G = np.zeros((N, M, nx))
        self._stage_h = np.zeros((N, M))
        self._X_res = np.zeros((N, nx))
        self.lb = np.concatenate([np.tile(-st.input_bound, N), np.zeros(nS)])
        self.ub = np.concatenate([np.tile(st.input_bound, N), np.full(nS, np.inf)])

    def propagate(self, stage: StageData) -> np.ndarray:
        """`T (N, nx, 1 + N nu)` with `x_{k+1} = T[k] @ [1, U]` (the prediction matrices)."""
        st = self.structure
        T, E = self._T, self._E
        # E[k] = [c_k | 0 .. B_k .. 0], written in two vectorised assignments
        E[:, :, 0] = stage.c
        E[self._e_k, self._e_i, self._e_j] = stage.B
        np.matmul(stage.A[0], stage.x0, out=T[0, :, 0])
        T[0, :, 0] += E[0, :, 0]
        T[0, :, 1:] = E[0, :, 1:]
        for k in range(1, st.horizon):
            np.matmul(stage.A[k], T[k - 1], out=T[k])
            T[k] += E[k]
        return T

    def assemble(self, stage: StageData, rows: bool = True) -> QuadraticProgram:
        """Propagate, then form the dense Hessian, gradient and OCA rows (one compiled call).

        The matrices are the assembler's buffers, rewritten by the next call. With
        `rows=False` the OCA rows on the inputs are left for later: `rows_of` forms some,
        `row_residuals` evaluates all of them at a point from the predicted states, and
        `fill_rows` forms every one; the Hessian is then written into `soft` only, and
        `fill_rows` copies it into the input block of `P` too.
        """
        if rows:
            self._pending = None
        else:  # kept: the stage's arrays are the controller's buffers, rewritten later
            np.copyto(self._stage_G, stage.G)
            np.copyto(self._stage_h, stage.h)
            self._pending = (self._stage_G, self._stage_h)
        W, t, const = self._targets(stage)
        gram00, finite = self._kernel(
            stage.x0,
            stage.A,
            stage.B,
            stage.c,
            stage.C,
            stage.e,
            W,
            t,
            self._reg_state,
            self._input_diag,
            self.structure.slots,
            self._T,
            self._S,
            self._s,
            self._P,
            self._q,
            self._G,
            self._h,
            stage.G,
            stage.h,
            self._H_soft,
            self._A_soft,
            self._bu_soft,
            rows,
        )
        return QuadraticProgram(
            self._P,
            self._q,
            self._G,
            self._h,
            None,
            None,
            self.lb,
            self.ub,
            const + gram00,
            self.form,
            self.layout,
            finite=finite,
        )

    @property
    def rows_pending(self) -> bool:
        """Whether the last `assemble` left its OCA rows unformed (`rows=False`)."""
        return self._pending is not None

    def fill_rows(self) -> None:
        """Form what the last `assemble(rows=False)` left: the rows (`G`, `h`, `soft`), `P`."""
        if self._pending is None:
            return
        G, h = self._pending
        rows_kernel(self._T, G, h, self.structure.nu, self._G, self._h, self._A_soft, self._bu_soft)
        nU = self.structure.n_inputs
        self._P[:nU, :nU] = self._H_soft
        self._pending = None

    def row_residuals(self, U: np.ndarray, out: np.ndarray) -> None:
        """`out[r] = G_r U - h_r` of every OCA row of the last `assemble` at inputs `U`."""
        if self._pending is None:
            np.subtract(self._A_soft @ U, self._h, out=out)
            return
        G, h = self._pending
        row_residuals(self._T, G, h, U, self._X_res, out)

    def rows_of(self, idx: np.ndarray, A_out: np.ndarray, b_out: np.ndarray) -> None:
        """Rows `idx` of the last `assemble(rows=False)` on the inputs: `A_out[j] U <= b_out[j]`."""
        if self._pending is None:
            raise RuntimeError("rows_of needs a preceding assemble(rows=False)")
        G, h = self._pending
        rows_of(self._T, G, h, idx, A_out, b_out)

    def assemble_numpy(self, stage: StageData) -> QuadraticProgram:
        """`assemble` in numpy: propagate, then form the dense Hessian, gradient and OCA rows.

        The oracle of the compiled `assemble`; its arrays are fresh (not the buffers).
        """
        st = self.structure
        N, M, nU = st.horizon, st.slots, st.n_inputs
        W, t, const = self._targets(stage)
        T = self.propagate(stage)
        Ry = np.matmul(stage.C, T)
        Ry[:, :, 0] += stage.e - t
        rows = [Ry.reshape(N * OUTPUTS, -1)]
        weights = [W.reshape(-1)]
        if self._reg_idx.size:
            rows.append(T[:, self._reg_idx, :].reshape(-1, 1 + nU))
            weights.append(self._reg_w)
        R = np.concatenate(rows) if len(rows) > 1 else rows[0]
        w = np.concatenate(weights) if len(weights) > 1 else weights[0]
        gram = R.T @ (w[:, None] * R)
        P = self._P.copy()
        P[:nU, :nU] = 2.0 * gram[1:, 1:]
        P[np.arange(nU), np.arange(nU)] += self._input_diag
        q = self._q.copy()
        q[:nU] = 2.0 * gram[0, 1:]
        const += float(gram[0, 0])
        GT = np.matmul(stage.G, T)
        G = self._G.copy()
        G[:, :nU] = GT[:, :, 1:].reshape(N * M, nU)
        h = stage.h.reshape(-1) - GT[:, :, 0].reshape(-1)
        return QuadraticProgram(
            P, q, G, h, None, None, self.lb, self.ub, const, self.form, self.layout
        )

    def _check_arguments(self, z: np.ndarray) -> tuple:
        """The arguments of `condensed_check` for the point `z` on the last assembly."""
        w = self.structure.weights
        # rows left unformed: the caller's slack is each row's residual, so only the
        # objective and the bounds are left to test
        pending = self._pending is not None
        return (
            self._H_soft,
            self._q,
            self._A_soft[:0] if pending else self._A_soft,
            self._h[:0] if pending else self._h,
            self._slack_col,
            self.structure.n_inputs,
            w.slack,
            w.slack_quadratic,
            self.lb,
            self.ub,
            z,
        )

    def check(self, qp: QuadraticProgram, z: np.ndarray) -> tuple[float, float, float, bool]:
        """`(objective, largest violation, max |h|, finite)` of `z` on this assembler's QP.

        The same numbers as `QuadraticProgram.objective` and `residuals`, from the blocks
        (one compiled call); `qp` must be this assembler's last `assemble`.
        """
        value, worst, scale, finite = condensed_check(*self._check_arguments(z))
        return value + qp.constant, worst, scale, finite

    def check_unpack(
        self, qp: QuadraticProgram, z: np.ndarray, stage: StageData
    ) -> tuple[float, float, float, bool, np.ndarray, np.ndarray, np.ndarray]:
        """`check` and `unpack` in one compiled call.

        Returns `(objective, largest violation, max |h|, finite, X, U, s)`; `z` must be
        C-contiguous float64, and `X` is meaningful only where `z` is finite.
        """
        st = self.structure
        X = np.empty((st.horizon + 1, st.nx))
        arguments = (*self._check_arguments(z), self._T, stage.x0, X)
        value, worst, scale, finite = condensed_check_states(*arguments)
        U = z[self.layout["u"]].reshape(st.horizon, st.nu)
        return value + qp.constant, worst, scale, finite, X, U, z[self.layout["s"]].copy()

    @property
    def soft(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """`(H, f, A, bupper, blower)` of the last `assemble` without the slack variables.

        The input block of the problem, every OCA row on the inputs with its bounds below
        the input box, for a solver that takes the rows as soft constraints (DAQP); buffers
        rewritten by the next `assemble`.
        """
        nU = self.structure.n_inputs
        return self._H_soft, self._q[:nU], self._A_soft, self._bu_soft, self._bl_soft

    def unpack(self, z: np.ndarray, stage: StageData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(X (N+1, nx), U (N, nu), s (n_slack,))`; states from the last `propagate` call."""
        st = self.structure
        U = z[self.layout["u"]]
        X = np.empty((st.horizon + 1, st.nx))
        states_kernel(self._T, stage.x0, np.ascontiguousarray(U, dtype=np.float64), X)
        return X, U.reshape(st.horizon, st.nu), z[self.layout["s"]].copy()

    def unpack_numpy(
        self, z: np.ndarray, stage: StageData
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`unpack` in numpy, `X[k+1] = T_k [1; U]`: the oracle of its compiled form."""
        st = self.structure
        U = z[self.layout["u"]]
        X = np.empty((st.horizon + 1, st.nx))
        X[0] = stage.x0
        X[1:] = self._T[:, :, 1:] @ U + self._T[:, :, 0]
        return X, U.reshape(st.horizon, st.nu), z[self.layout["s"]].copy()
