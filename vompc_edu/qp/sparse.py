r"""The sparse form of the QP: $z = (x_1..x_N, \tau_0..\tau_{N-1}, s)$, dynamics as equality rows.

A fixed sparsity pattern is set up once and each step only writes values (for PIQP, OSQP,
Clarabel; the size grows linearly with $N$).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from vompc_edu.qp.kernels import sparse_kernel
from vompc_edu.qp.problem import QPStructure, QuadraticProgram, StageData, TrackingTargets

__all__ = [
    "Pattern",
    "SparseAssembler",
    "block_entries",
]


class Pattern:
    """A sparse matrix whose nonzero positions are fixed and whose values change.

    `rows`, `cols` list the entries in the order values will be given; `fill(values)` writes
    them into the CSC data array through a permutation computed once.
    """

    def __init__(self, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> None:
        ids = np.arange(1, rows.size + 1, dtype=float)
        m = sp.csc_matrix((ids, (rows, cols)), shape=shape)
        m.sort_indices()
        if m.nnz != rows.size:
            raise AssertionError("duplicate entries in a sparsity pattern")
        self.perm = m.data.astype(np.int64) - 1
        self.position = np.argsort(self.perm)
        """Where entry `i` (in the order given) lives in the CSC data array."""
        m.data = np.zeros(m.nnz)
        self.matrix = m

    def fill(self, values: np.ndarray) -> sp.csc_matrix:
        """Write `values` (in the order of the entries given at set-up) into the matrix."""
        self.matrix.data[:] = values[self.perm]
        return self.matrix

    def filled(self, values: np.ndarray) -> sp.csc_matrix:
        """A new matrix of the pattern holding `values` (the pattern's own is untouched)."""
        m = self.matrix.copy()
        m.data = values[self.perm]
        return m


def block_entries(
    row0: np.ndarray, col0: np.ndarray, nr: int, nc: int
) -> tuple[np.ndarray, np.ndarray]:
    """Row/column indices of dense `nr x nc` blocks at offsets `(row0[i], col0[i])`, C order."""
    r = row0[:, None, None] + np.arange(nr)[None, :, None] + np.zeros(nc, dtype=int)[None, None, :]
    c = col0[:, None, None] + np.zeros(nr, dtype=int)[None, :, None] + np.arange(nc)[None, None, :]
    return r.reshape(-1), c.reshape(-1)


class SparseAssembler:
    r"""The sparse form: $z = (x_1..x_N, \tau_0..\tau_{N-1}, s)$ with dynamics as equalities."""

    form = "sparse"

    def __init__(self, structure: QPStructure) -> None:
        self.structure = st = structure
        N, nx, nu, M = st.horizon, st.nx, st.nu, st.slots
        nX, nU, nS = st.n_states, st.n_inputs, st.n_slack
        self.n = n = nX + nU + nS
        self.layout = {"x": slice(0, nX), "u": slice(nX, nX + nU), "s": slice(nX + nU, n)}
        k = np.arange(N)
        # P: dense state blocks, diagonal input and slack blocks.
        rx, cx = block_entries(k * nx, k * nx, nx, nx)
        diag = np.arange(nX, n)
        self._P = Pattern(np.concatenate([rx, diag]), np.concatenate([cx, diag]), (n, n))
        self._P_diag = np.concatenate(
            [np.full(nU, 2.0 * st.weights.input), np.full(nS, st.weights.slack_quadratic)]
        )
        # A: x_{k+1} - A_k x_k - B_k tau_k = c_k  (x_0 is data).
        eye_r = np.arange(nX)
        ra, ca = block_entries(k[1:] * nx, (k[1:] - 1) * nx, nx, nx)
        rb, cb = block_entries(k * nx, nX + k * nu, nx, nu)
        self._A = Pattern(np.concatenate([eye_r, ra, rb]), np.concatenate([eye_r, ca, cb]), (nX, n))
        self._A_eye = np.ones(nX)
        # G: G_k x_{k+1} - s_m <= h_k.
        rg, cg = block_entries(np.arange(N * M), np.repeat(k * nx, M), 1, nx)
        rs = np.arange(N * M)
        cs = nX + nU + st.slack_columns()
        self._G = Pattern(np.concatenate([rg, rs]), np.concatenate([cg, cs]), (N * M, n))
        self._G_slack = -np.ones(N * M)
        self.lb = np.concatenate([np.full(nX, -np.inf), np.tile(-st.input_bound, N), np.zeros(nS)])
        self.ub = np.concatenate(
            [np.full(nX, np.inf), np.tile(st.input_bound, N), np.full(nS, np.inf)]
        )
        self._q = np.zeros(n)
        self._q[self.layout["s"]] = st.weights.slack
        self._reg = 2.0 * st.weights.regularisation * st.regularisation
        self._targets = TrackingTargets(st)
        self._b = np.zeros(nX)
        # the constant entries (input and slack diagonal, identity, slack columns) once
        self._P.matrix.data[self._P.position[N * nx * nx :]] = self._P_diag
        self._A.matrix.data[self._A.position[:nX]] = self._A_eye
        self._G.matrix.data[self._G.position[N * M * nx :]] = self._G_slack

    def assemble(self, stage: StageData) -> QuadraticProgram:
        """Write this step's values into the fixed pattern (one compiled call).

        The matrices are the assembler's buffers, rewritten by the next call.
        """
        W, t, const = self._targets(stage)
        const += sparse_kernel(
            stage.x0,
            stage.A,
            stage.B,
            stage.c,
            stage.C,
            stage.e,
            W,
            t,
            self._reg,
            stage.G,
            self._P.matrix.data,
            self._P.position,
            self._q,
            self._A.matrix.data,
            self._A.position,
            self._b,
            self._G.matrix.data,
            self._G.position,
        )
        return QuadraticProgram(
            self._P.matrix,
            self._q,
            self._G.matrix,
            stage.h.reshape(-1),
            self._A.matrix,
            self._b,
            self.lb,
            self.ub,
            const,
            self.form,
            self.layout,
        )

    def assemble_numpy(self, stage: StageData) -> QuadraticProgram:
        """`assemble` in numpy, on copies of the patterns: the oracle of the compiled form."""
        st = self.structure
        W, t, const = self._targets(stage)
        C = stage.C
        WC = W[:, :, None] * C
        Pxx = 2.0 * np.matmul(C.transpose(0, 2, 1), WC)
        Pxx[:, np.arange(st.nx), np.arange(st.nx)] += self._reg
        resid = stage.e - t
        q = self._q.copy()
        q[self.layout["x"]] = 2.0 * np.einsum("kij,ki->kj", WC, resid).reshape(-1)
        const += float(np.sum(W * resid**2))
        P = self._P.filled(np.concatenate([Pxx.reshape(-1), self._P_diag]))
        A = self._A.filled(
            np.concatenate([self._A_eye, -stage.A[1:].reshape(-1), -stage.B.reshape(-1)])
        )
        b = stage.c.reshape(-1).copy()
        b[: st.nx] += stage.A[0] @ stage.x0
        G = self._G.filled(np.concatenate([stage.G.reshape(-1), self._G_slack]))
        return QuadraticProgram(
            P, q, G, stage.h.reshape(-1), A, b, self.lb, self.ub, const, self.form, self.layout
        )

    def unpack(self, z: np.ndarray, stage: StageData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`(X (N+1, nx) including x0, U (N, nu), s (n_slack,))` from a solution vector."""
        st = self.structure
        X = np.empty((st.horizon + 1, st.nx))
        X[0] = stage.x0
        X[1:] = z[self.layout["x"]].reshape(st.horizon, st.nx)
        return X, z[self.layout["u"]].reshape(st.horizon, st.nu), z[self.layout["s"]].copy()
