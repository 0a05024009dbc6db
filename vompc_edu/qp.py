r"""One robot's VO-MPC step as a quadratic program, in three equal forms.

The controller (`vompc_edu.mpc`) reduces a control step to `StageData`: the linearised
dynamics of eq. (7) along the horizon, the linearised outputs (position and world-frame
velocity), the references of eqs. (5)-(6), and the OCA half-planes of eq. (13) as rows on
the predicted states. This module turns those numbers into the QP of eq. (14),

$$
\min_{X, U, s}\ \sum_{k=1}^{N} \|W_k^{1/2}(C_k x_k + e_k - r_k)\|^2 + \ldots
\quad \text{s.t.}\quad x_{k+1} = A_k x_k + B_k \tau_k + c_k,\
|\tau_k| \le \bar\tau,\ G_k x_k \le h_k + s,\ s \ge 0,
$$

(the full cost is stated in `vompc_edu.settings`) in three forms that describe the same
problem:

* `CvxpyFormulation`: the readable statement, a cvxpy problem compiled once with
  Parameters (DPP), re-solved by assigning parameter values;
* `SparseAssembler`: $z = (x_1..x_N, \tau_0..\tau_{N-1}, s)$ with the dynamics as
  equality rows; a fixed sparsity pattern is set up once and each step only writes values
  (for PIQP, OSQP, Clarabel; size grows linearly with $N$);
* `CondensedAssembler`: the states eliminated, $x_k = F_k + \Gamma_k U$, leaving
  $w = (\tau_0..\tau_{N-1}, s)$ with a dense Hessian (for DAQP, quadprog, ProxQP; best at
  small $N$).

Every OCA row has its own non-negative slack with an exact L1 penalty (`slack_per_row`,
the default), so the QP is always feasible and a row that cannot hold does not loosen the
others. The alternative, one slack per source shared by its rows over the horizon, keeps the
condensed problem at $N n_u + M$ variables (a dense solver's factorisation is cubic in the
variable count: DAQP at $N = 20$ took 35 us with 64 variables, 210 us with 140), but lets
every row of a source be violated as much as its worst one; on the packaged scenarios that
led to collisions.

Sign and scale conventions follow qpsolvers: minimise $\tfrac12 z^T P z + q^T z + c_0$
subject to $G z \le h$, $A z = b$, $lb \le z \le ub$.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numba import njit

from vompc_edu.settings import CostWeights

__all__ = [
    "CondensedAssembler",
    "CvxpyFormulation",
    "QPStructure",
    "QuadraticProgram",
    "SparseAssembler",
    "StageData",
]

OUTPUTS = 4
"""Rows of the output map: world position (2) and world-frame velocity (2)."""


@dataclass(frozen=True)
class QPStructure:
    """The fixed shape of one robot's QP: what stays the same from step to step.

    Changing any field means building a new problem; everything else is a value.
    """

    horizon: int
    nx: int
    nu: int
    slots: int
    """`M`: half-plane sources (obstacles and robots) with a row at every step."""
    neighbours: int
    """Number of formation neighbours `j` with `a_ij = 1` (eq. 5)."""
    weights: CostWeights
    input_bound: np.ndarray
    """`(nu,)` symmetric bound `|tau_i| <= input_bound_i` [N]."""
    regularisation: np.ndarray
    """`(nx,)` diagonal weights of states without a reference (times `weights.regularisation`)."""
    slack_per_row: bool = False
    """One slack per OCA row (`N M` slacks) instead of one per source shared over the horizon."""

    def __post_init__(self) -> None:
        for name in ("horizon", "nx", "nu"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        for name in ("slots", "neighbours"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)!r}")
        bound = np.asarray(self.input_bound, dtype=float).reshape(-1)
        reg = np.asarray(self.regularisation, dtype=float).reshape(-1)
        if bound.shape != (self.nu,) or not np.all(np.isfinite(bound)) or np.any(bound <= 0):
            raise ValueError(f"input_bound must be {self.nu} positive finite numbers")
        if reg.shape != (self.nx,) or not np.all(np.isfinite(reg)) or np.any(reg < 0):
            raise ValueError(f"regularisation must be {self.nx} non-negative finite numbers")
        bound.setflags(write=False)
        reg.setflags(write=False)
        object.__setattr__(self, "input_bound", bound)
        object.__setattr__(self, "regularisation", reg)

    def __hash__(self) -> int:
        return hash(
            (
                self.horizon,
                self.nx,
                self.nu,
                self.slots,
                self.neighbours,
                self.slack_per_row,
                self.weights,
                self.input_bound.tobytes(),
                self.regularisation.tobytes(),
            )
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, QPStructure) and hash(self) == hash(other)

    @property
    def n_states(self) -> int:
        """Number of state unknowns `N nx` in the sparse form."""
        return self.horizon * self.nx

    @property
    def n_slack(self) -> int:
        """Number of slack unknowns: `M`, or `N M` with `slack_per_row`."""
        return self.horizon * self.slots if self.slack_per_row else self.slots

    def slack_columns(self) -> np.ndarray:
        """`(N M,)` slack index of each OCA row (row `k M + m`)."""
        if self.slack_per_row:
            return np.arange(self.horizon * self.slots)
        return np.tile(np.arange(self.slots), self.horizon)

    @property
    def n_inputs(self) -> int:
        """Number of input unknowns `N nu`."""
        return self.horizon * self.nu

    def stage_weights(self) -> np.ndarray:
        """`(N, 4)` weights of the position and velocity tracking rows (terminal at `k = N`)."""
        w = self.weights
        rows = np.empty((self.horizon, OUTPUTS))
        rows[:, :2] = w.position
        rows[:, 2:] = w.velocity
        rows[-1] *= w.terminal
        return rows


@dataclass
class StageData:
    """The numbers of one control step, shared by the three QP forms.

    Index `k = 0..N-1` of every array refers to the transition from `x_k` to `x_{k+1}`:
    the dynamics, and the cost and OCA rows on `x_{k+1}` (the state being chosen).
    """

    x0: np.ndarray
    """`(nx,)` measured state `x_i(t_k)` (eq. 9, initial condition)."""
    A: np.ndarray
    """`(N, nx, nx)` linearised dynamics, eq. (7): `x_{k+1} = A_k x_k + B_k tau_k + c_k`."""
    B: np.ndarray
    """`(N, nx, nu)`."""
    c: np.ndarray
    """`(N, nx)`."""
    C: np.ndarray
    """`(N, 4, nx)` output map: position and world velocity of `x_{k+1}` ~ `C_k x_{k+1} + e_k`."""
    e: np.ndarray
    """`(N, 4)`."""
    reference: np.ndarray
    """`(N, 4)` tracking target of the outputs: the formation slot `p_r + d_i` [m] and the
    leader's velocity `v_r` [m/s] at `t_{k+1}` (eq. 6)."""
    neighbour_targets: np.ndarray
    """`(N, neighbours, 2)` targets of the formation term (eq. 5): `p_j + d_i - d_j` [m],
    from neighbour `j`'s broadcast prediction."""
    G: np.ndarray
    """`(N, M, nx)` OCA rows on `x_{k+1}` (eq. 13 linearised); inert slots are zero rows."""
    h: np.ndarray
    """`(N, M)`; inert slots hold 1."""
    guess_inputs: np.ndarray | None = None
    """`(N, nu)` the inputs the stage was linearised at, if known: where a working-set
    solver (`DaqpDirect`) looks for the rows near binding; never part of the QP."""

    def check_finite(self) -> None:
        """Raise ValueError naming the first array with a NaN or inf."""
        for name in ("x0", "A", "B", "c", "C", "e", "reference", "neighbour_targets", "G", "h"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"stage data {name} is not finite")

    def copy(self) -> StageData:
        """Deep copy (the controller reuses its buffers)."""
        return StageData(
            **{k: None if v is None else np.array(v, copy=True) for k, v in self.__dict__.items()}
        )


class _TrackingTargets:
    """Collapse tracking and formation terms into one weighted target per output row.

    `w_p |p - r|^2 + w_f sum_j |p - q_j|^2 = W |p - t|^2 + const` with `W = w_p + w_f n`
    and `t = (w_p r + w_f sum_j q_j) / W`; the weights depend only on the structure, so
    they are computed once.
    """

    def __init__(self, structure: QPStructure) -> None:
        self.weights = structure.stage_weights()
        self.n = structure.neighbours
        self.w_f = structure.weights.formation if self.n else 0.0
        if self.w_f > 0:
            self.w_p = self.weights[:, 0].copy()
            total = self.w_p + self.w_f * self.n
            self.share_r = (self.w_p / total)[:, None]
            self.share_q = (self.w_f / total)[:, None]
            self.total = total
            self.weights[:, :2] = total[:, None]
        self.weights.setflags(write=False)

    def __call__(self, stage: StageData) -> tuple[np.ndarray, np.ndarray, float]:
        """`(W (N,4), t (N,4), const)` for one step (`t` is a buffer of this object)."""
        if self.w_f <= 0:
            return self.weights, stage.reference, 0.0
        if not hasattr(self, "_target"):
            self._target = np.empty_like(stage.reference)
        const = _targets_kernel(
            stage.reference,
            stage.neighbour_targets,
            self.share_r[:, 0],
            self.share_q[:, 0],
            self.w_p,
            self.total,
            self.w_f,
            self._target,
        )
        return self.weights, self._target, const

    def numpy(self, stage: StageData) -> tuple[np.ndarray, np.ndarray, float]:
        """`__call__` in numpy: the oracle of its compiled form."""
        if self.w_f <= 0:
            return self.weights, stage.reference, 0.0
        ref = stage.reference
        q = stage.neighbour_targets
        target = ref.copy()
        target[:, :2] = self.share_r * ref[:, :2] + self.share_q * q.sum(axis=1)
        const = float(
            self.w_p @ np.einsum("ki,ki->k", ref[:, :2], ref[:, :2])
            + self.w_f * np.vdot(q, q)
            - self.total @ np.einsum("ki,ki->k", target[:, :2], target[:, :2])
        )
        return self.weights, target, const


@njit(cache=True, error_model="numpy")
def _targets_kernel(ref, q, share_r, share_q, w_p, total, w_f, target):
    """`_TrackingTargets` of one step into `target (N, 4)`; returns the constant."""
    const = 0.0
    for k in range(ref.shape[0]):
        for i in range(2):
            qs = 0.0
            for j in range(q.shape[1]):
                qs += q[k, j, i]
                const += w_f * q[k, j, i] * q[k, j, i]
            t = share_r[k] * ref[k, i] + share_q[k] * qs
            target[k, i] = t
            const += w_p[k] * ref[k, i] * ref[k, i] - total[k] * t * t
        target[k, 2] = ref[k, 2]
        target[k, 3] = ref[k, 3]
    return const


def _sum_is_finite(*arrays) -> bool:
    """One cheap test for NaN or inf in several arrays: their sums (a NaN propagates)."""
    total = 0.0
    for a in arrays:
        if a is not None:
            total += float(np.sum(a.data if sp.issparse(a) else a))
    return bool(np.isfinite(total))


@dataclass
class QuadraticProgram:
    """`min 1/2 z'Pz + q'z + constant  s.t.  G z <= h,  A z = b,  lb <= z <= ub`.

    Like qpsolvers' `Problem`, with the variable layout kept so a solution can be read
    back. Matrices of the sparse form are scipy CSC; of the condensed form dense arrays.
    An assembler reuses its buffers: call `copy()` to keep a QP beyond the next step.
    """

    P: np.ndarray | sp.csc_matrix
    q: np.ndarray
    G: np.ndarray | sp.csc_matrix | None
    h: np.ndarray | None
    A: np.ndarray | sp.csc_matrix | None
    b: np.ndarray | None
    lb: np.ndarray
    ub: np.ndarray
    constant: float = 0.0
    form: str = "sparse"
    layout: dict[str, slice] = field(default_factory=dict)
    finite: bool | None = None
    """Whether every entry is finite, when the assembler already knows (else tested)."""

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.q.shape[0])

    def objective(self, z: np.ndarray) -> float:
        """Cost at `z`, including the constant (equal to the cvxpy objective value)."""
        z = np.asarray(z, dtype=float)
        return float(0.5 * z @ (self.P @ z) + self.q @ z + self.constant)

    def residuals(self, z: np.ndarray) -> dict[str, float]:
        """Largest violation of each constraint group at `z` (0 when satisfied)."""
        z = np.asarray(z, dtype=float)
        out = {"equality": 0.0, "inequality": 0.0, "bounds": 0.0}
        if self.A is not None and self.b is not None and self.b.size:
            out["equality"] = float(np.max(np.abs(self.A @ z - self.b)))
        if self.G is not None and self.h is not None and self.h.size:
            out["inequality"] = float(max(0.0, np.max(self.G @ z - self.h)))
        out["bounds"] = float(max(0.0, np.max(self.lb - z), np.max(z - self.ub)))
        return out

    def is_finite(self) -> bool:
        """True when no matrix or vector holds a NaN or inf (bounds may be infinite).

        Tested on sums, which a NaN or inf entry makes non-finite; finite entries above
        about 1e307 could overflow a sum and be reported too, which no QP here contains.
        """
        if self.finite is not None:
            return self.finite
        if not _sum_is_finite(self.P, self.q, self.G, self.h, self.A, self.b):
            return False
        return not (np.isnan(self.lb.sum()) or np.isnan(self.ub.sum()))

    def copy(self) -> QuadraticProgram:
        """Deep copy, independent of the assembler's buffers."""

        def cp_(m):
            return None if m is None else m.copy()

        return QuadraticProgram(
            cp_(self.P),
            self.q.copy(),
            cp_(self.G),
            cp_(self.h),
            cp_(self.A),
            cp_(self.b),
            self.lb.copy(),
            self.ub.copy(),
            self.constant,
            self.form,
            dict(self.layout),
        )

    def to_qpsolvers(self):
        """The same problem as a `qpsolvers.Problem` (dense or sparse as stored)."""
        import qpsolvers

        return qpsolvers.Problem(self.P, self.q, self.G, self.h, self.A, self.b, self.lb, self.ub)


class _Pattern:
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
        self.matrix.data[:] = values[self.perm]
        return self.matrix

    def filled(self, values: np.ndarray) -> sp.csc_matrix:
        """A new matrix of the pattern holding `values` (the pattern's own is untouched)."""
        m = self.matrix.copy()
        m.data = values[self.perm]
        return m


def _block_entries(
    row0: np.ndarray, col0: np.ndarray, nr: int, nc: int
) -> tuple[np.ndarray, np.ndarray]:
    """Row/column indices of dense `nr x nc` blocks at offsets `(row0[i], col0[i])`, C order."""
    r = row0[:, None, None] + np.arange(nr)[None, :, None] + np.zeros(nc, dtype=int)[None, None, :]
    c = col0[:, None, None] + np.zeros(nr, dtype=int)[None, :, None] + np.arange(nc)[None, None, :]
    return r.reshape(-1), c.reshape(-1)


@njit(cache=True, error_model="numpy")
def _sparse_kernel(
    x0, A, B, c, C, e, W, target, reg2, G, P_data, P_pos, q, A_data, A_pos, b, G_data, G_pos
):
    """The step-dependent entries of `SparseAssembler.assemble`, straight into CSC data.

    `*_pos[i]` is where entry `i` of the pattern's given order lives in the data array.
    Returns the cost's constant (the tracking residual at `x = 0`).
    """
    N, nx, nu = B.shape[0], B.shape[1], B.shape[2]
    M = G.shape[1]
    const = 0.0
    idx = 0
    for k in range(N):
        # P: 2 C' W C + regularisation, a dense nx x nx block per step (C order)
        for i in range(nx):
            for j in range(nx):
                acc = 0.0
                for r in range(4):
                    acc += C[k, r, i] * W[k, r] * C[k, r, j]
                acc *= 2.0
                if i == j:
                    acc += reg2[i]
                P_data[P_pos[idx]] = acc
                idx += 1
        for j in range(nx):
            acc = 0.0
            for r in range(4):
                acc += W[k, r] * C[k, r, j] * (e[k, r] - target[k, r])
            q[k * nx + j] = 2.0 * acc
        for r in range(4):
            d = e[k, r] - target[k, r]
            const += W[k, r] * d * d
    # A: identity (constant), then -A_k (k >= 1) and -B_k; b = c with A_0 x0 in front
    idx = N * nx
    for k in range(1, N):
        for i in range(nx):
            for j in range(nx):
                A_data[A_pos[idx]] = -A[k, i, j]
                idx += 1
    for k in range(N):
        for i in range(nx):
            for j in range(nu):
                A_data[A_pos[idx]] = -B[k, i, j]
                idx += 1
    for k in range(N):
        for i in range(nx):
            b[k * nx + i] = c[k, i]
    for i in range(nx):
        acc = 0.0
        for j in range(nx):
            acc += A[0, i, j] * x0[j]
        b[i] += acc
    idx = 0
    for k in range(N):
        for m in range(M):
            for j in range(nx):
                G_data[G_pos[idx]] = G[k, m, j]
                idx += 1
    return const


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
        rx, cx = _block_entries(k * nx, k * nx, nx, nx)
        diag = np.arange(nX, n)
        self._P = _Pattern(np.concatenate([rx, diag]), np.concatenate([cx, diag]), (n, n))
        self._P_diag = np.concatenate(
            [np.full(nU, 2.0 * st.weights.input), np.full(nS, st.weights.slack_quadratic)]
        )
        # A: x_{k+1} - A_k x_k - B_k tau_k = c_k  (x_0 is data).
        eye_r = np.arange(nX)
        ra, ca = _block_entries(k[1:] * nx, (k[1:] - 1) * nx, nx, nx)
        rb, cb = _block_entries(k * nx, nX + k * nu, nx, nu)
        self._A = _Pattern(
            np.concatenate([eye_r, ra, rb]), np.concatenate([eye_r, ca, cb]), (nX, n)
        )
        self._A_eye = np.ones(nX)
        # G: G_k x_{k+1} - s_m <= h_k.
        rg, cg = _block_entries(np.arange(N * M), np.repeat(k * nx, M), 1, nx)
        rs = np.arange(N * M)
        cs = nX + nU + st.slack_columns()
        self._G = _Pattern(np.concatenate([rg, rs]), np.concatenate([cg, cs]), (N * M, n))
        self._G_slack = -np.ones(N * M)
        self.lb = np.concatenate([np.full(nX, -np.inf), np.tile(-st.input_bound, N), np.zeros(nS)])
        self.ub = np.concatenate(
            [np.full(nX, np.inf), np.tile(st.input_bound, N), np.full(nS, np.inf)]
        )
        self._q = np.zeros(n)
        self._q[self.layout["s"]] = st.weights.slack
        self._reg = 2.0 * st.weights.regularisation * st.regularisation
        self._targets = _TrackingTargets(st)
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
        const += _sparse_kernel(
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


@njit(cache=True, error_model="numpy")
def _condensed_kernel(
    x0,
    A,
    B,
    c,
    C,
    e,
    W,
    target,
    reg_w,
    input_diag,
    M,
    T,
    S,
    sv,
    P,
    q,
    G_rows,
    h_rows,
    G,
    h,
    H_soft,
    A_soft,
    b_soft,
    with_rows,
):
    r"""`CondensedAssembler.assemble` in one pass: the same matrices as its numpy form.

    Forward, the prediction matrices `T[k] = [F_k | Gamma_k]` (`propagate`; zero beyond
    column `1 + nu (k + 1)` by causality) and the OCA rows on the inputs. Backward, the
    cost-to-go of the state cost $x_{k+1}^T Q_k x_{k+1} + 2 g_k^T x_{k+1}$ with
    $Q_k = C_k^T W_k C_k + \mathrm{diag}(r)$, $g_k = C_k^T W_k (e_k - t_k)$:
    $S_k = Q_k + A_{k+1}^T S_{k+1} A_{k+1}$ and $s_k = Q_k F_k + g_k + A_{k+1}^T s_{k+1}$,
    so that the Hessian blocks are $H_{ij} = 2\, \Gamma_{j,i}^T S_j B_j$ ($i \le j$) and
    the gradient blocks $q_i = 2 B_i^T s_i$: $O(N^2 n_x n_u^2)$ instead of the
    $O(N^3 n_u^2)$ of forming $\Gamma^T Q \Gamma$. Without `with_rows` the OCA rows on the
    inputs are not formed (`_rows_kernel` forms them when asked). Returns the cost's
    constant and whether every entry written is finite.
    """
    N, nx, nu = B.shape[0], B.shape[1], B.shape[2]
    nU = N * nu
    # forward: T and the rows
    for k in range(N):
        L = 1 + nu * (k + 1)
        if k == 0:
            for i in range(nx):
                acc = c[0, i]
                for j in range(nx):
                    acc += A[0, i, j] * x0[j]
                T[0, i, 0] = acc
        else:
            prev = L - nu
            for i in range(nx):
                for col in range(prev):
                    acc = 0.0
                    for j in range(nx):
                        acc += A[k, i, j] * T[k - 1, j, col]
                    T[k, i, col] = acc
                T[k, i, 0] += c[k, i]
        for i in range(nx):
            for j in range(nu):
                T[k, i, L - nu + j] = B[k, i, j]
    # backward: cost-to-go S_k, s_k; Hessian column blocks j and gradient blocks
    const = 0.0
    Q = np.empty((nx, nx))
    g = np.empty(nx)
    SB = np.empty((nx, nu))
    tmp = np.empty((nx, nx))
    for k in range(N - 1, -1, -1):
        for i in range(nx):
            for j in range(nx):
                acc = 0.0
                for r in range(4):
                    acc += C[k, r, i] * W[k, r] * C[k, r, j]
                Q[i, j] = acc
            Q[i, i] += reg_w[i]
        for i in range(nx):
            acc = 0.0
            for r in range(4):
                acc += C[k, r, i] * W[k, r] * (e[k, r] - target[k, r])
            g[i] = acc
        for r in range(4):
            d = e[k, r] - target[k, r]
            const += W[k, r] * d * d
        # the constant part of step k: F' Q F + 2 g' F
        for i in range(nx):
            fi = T[k, i, 0]
            acc = 2.0 * g[i]
            for j in range(nx):
                acc += Q[i, j] * T[k, j, 0]
            const += fi * acc
        if k == N - 1:
            for i in range(nx):
                for j in range(nx):
                    S[i, j] = Q[i, j]
                acc = g[i]
                for j in range(nx):
                    acc += Q[i, j] * T[k, j, 0]
                sv[i] = acc
        else:
            # S <- Q + A_{k+1}^T S A_{k+1};  s <- Q F_k + g + A_{k+1}^T s
            for i in range(nx):
                for j in range(nx):
                    acc = 0.0
                    for m in range(nx):
                        acc += S[i, m] * A[k + 1, m, j]
                    tmp[i, j] = acc
            for i in range(nx):
                for j in range(nx):
                    acc = Q[i, j]
                    for m in range(nx):
                        acc += A[k + 1, m, i] * tmp[m, j]
                    S[i, j] = acc
            for i in range(nx):
                acc = g[i]
                for j in range(nx):
                    acc += Q[i, j] * T[k, j, 0] + A[k + 1, j, i] * sv[j]
                tmp[0, i] = acc
            for i in range(nx):
                sv[i] = tmp[0, i]
        # SB = S_k B_k; H_ij = 2 Gamma_{k,i}^T S_k B_k for every i <= k (j = k)
        for i in range(nx):
            for b in range(nu):
                acc = 0.0
                for m in range(nx):
                    acc += S[i, m] * B[k, m, b]
                SB[i, b] = acc
        cj = nu * k
        for col in range(nu * (k + 1)):
            for b in range(nu):
                acc = 0.0
                for m in range(nx):
                    acc += T[k, m, 1 + col] * SB[m, b]
                v = 2.0 * acc
                P[col, cj + b] = v
                P[cj + b, col] = v
        for b in range(nu):
            acc = 0.0
            for m in range(nx):
                acc += B[k, m, b] * sv[m]
            q[cj + b] = 2.0 * acc
    for a in range(nU):
        P[a, a] += input_diag
    # DAQP's soft-row form: the input block of P, the input columns of the rows, their h
    if H_soft.shape[0] == nU:
        for a in range(nU):
            for b in range(nU):
                H_soft[a, b] = P[a, b]
    # one finiteness test of everything written: a NaN or inf makes the sum non-finite
    total = const
    for a in range(nU):
        total += q[a]
        for b in range(nU):
            total += P[a, b]
    if with_rows:
        finite = _rows_kernel(T, G, h, nu, G_rows, h_rows, A_soft, b_soft)
    else:  # the rows' numbers enter through G and h, tested when they are read
        for k in range(N):
            for m in range(M):
                total += h[k, m]
                for j in range(nx):
                    total += G[k, m, j]
        finite = True
    return const, finite and math.isfinite(total)


@njit(cache=True, error_model="numpy")
def _rows_kernel(T, G, h, nu, G_rows, h_rows, A_soft, b_soft):
    """The OCA rows on the inputs, `G_rows[kM+m] = G_km Gamma_k`, `h_rows = h_km - G_km F_k`.

    Also into DAQP's soft-row buffers when they are sized (`A_soft`, the tail of `b_soft`).
    Returns whether every row is finite.
    """
    N, M, nx = G.shape[0], G.shape[1], G.shape[2]
    nU = N * nu
    soft = A_soft.shape[0] == N * M
    nUb = b_soft.shape[0] - N * M
    total = 0.0
    for k in range(N):
        L = 1 + nu * (k + 1)
        for m in range(M):
            rr = k * M + m
            acc = 0.0
            for j in range(nx):
                acc += G[k, m, j] * T[k, j, 0]
            h_rows[rr] = h[k, m] - acc
            total += h_rows[rr]
            for col in range(1, L):
                acc = 0.0
                for j in range(nx):
                    acc += G[k, m, j] * T[k, j, col]
                G_rows[rr, col - 1] = acc
                total += acc
            for col in range(L - 1, nU):
                G_rows[rr, col] = 0.0
            if soft:
                b_soft[nUb + rr] = h_rows[rr]
                for col in range(nU):
                    A_soft[rr, col] = G_rows[rr, col]
    return math.isfinite(total)


@njit(cache=True, error_model="numpy")
def _row_residuals(T, G, h, U, X, out):
    """`out[kM+m] = G_km x_{k+1} - h_km` with `x_{k+1} = T_k [1; U]` (into `X (N, nx)`).

    Every row's residual at `U` in `O(N n_x (N n_u + M))`, without forming the rows on
    the inputs.
    """
    N, M, nx = G.shape[0], G.shape[1], G.shape[2]
    nu = U.shape[0] // N
    for k in range(N):
        L = nu * (k + 1)
        for i in range(nx):
            acc = T[k, i, 0]
            for col in range(L):
                acc += T[k, i, 1 + col] * U[col]
            X[k, i] = acc
        for m in range(M):
            acc = -h[k, m]
            for j in range(nx):
                acc += G[k, m, j] * X[k, j]
            out[k * M + m] = acc


@njit(cache=True, error_model="numpy")
def _rows_of(T, G, h, idx, A_out, b_out):
    """Rows `idx` (of `kM + m`) on the inputs into `A_out[j]`, `b_out[j]` (`_rows_kernel`)."""
    M, nx = G.shape[1], G.shape[2]
    nU = A_out.shape[1]
    nu = nU // G.shape[0]
    for jj in range(idx.shape[0]):
        rr = idx[jj]
        k, m = rr // M, rr % M
        L = 1 + nu * (k + 1)
        acc = 0.0
        for j in range(nx):
            acc += G[k, m, j] * T[k, j, 0]
        b_out[jj] = h[k, m] - acc
        for col in range(1, L):
            acc = 0.0
            for j in range(nx):
                acc += G[k, m, j] * T[k, j, col]
            A_out[jj, col - 1] = acc
        for col in range(L - 1, nU):
            A_out[jj, col] = 0.0


@njit(cache=True, error_model="numpy")
def _condensed_check(H, f, A, h, slack_col, n_inputs, w_slack, w_slack_quadratic, lb, ub, z):
    """`(objective without its constant, largest violation, max |h|, z finite)`, condensed.

    From the input blocks (the slack block is diagonal, each row has one slack column):
    `O(n_u^2 + rows n_u)` instead of the dense `O(n^2)`.
    """
    nU = n_inputs
    finite = True
    worst = 0.0
    for i in range(z.shape[0]):
        finite &= math.isfinite(z[i])
        worst = max(worst, lb[i] - z[i], z[i] - ub[i])
    value = 0.0
    for a in range(nU):
        acc = 0.0
        for b in range(nU):
            acc += H[a, b] * z[b]
        value += z[a] * (0.5 * acc + f[a])
    for i in range(nU, z.shape[0]):
        value += z[i] * (w_slack + 0.5 * w_slack_quadratic * z[i])
    scale = 0.0
    for r in range(A.shape[0]):
        acc = -z[nU + slack_col[r]]
        for i in range(nU):
            acc += A[r, i] * z[i]
        worst = max(worst, acc - h[r])
        scale = max(scale, abs(h[r]))
    return value, worst, scale, finite


@njit(cache=True, error_model="numpy")
def dense_violation(G, h, lb, ub, z):
    """`(largest violation of G z <= h and lb <= z <= ub, max |h|, z finite)`, dense `G`."""
    finite = True
    worst = 0.0
    for i in range(z.shape[0]):
        finite &= math.isfinite(z[i])
        worst = max(worst, lb[i] - z[i], z[i] - ub[i])
    scale = 0.0
    for r in range(G.shape[0]):
        acc = 0.0
        for i in range(G.shape[1]):
            acc += G[r, i] * z[i]
        worst = max(worst, acc - h[r])
        scale = max(scale, abs(h[r]))
    return worst, scale, finite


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
        self._targets = _TrackingTargets(st)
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
        `fill_rows` (or reading `G`, `h` of the returned QP) forms every one.
        """
        if rows:
            self._pending = None
        else:  # kept: the stage's arrays are the controller's buffers, rewritten later
            np.copyto(self._stage_G, stage.G)
            np.copyto(self._stage_h, stage.h)
            self._pending = (self._stage_G, self._stage_h)
        W, t, const = self._targets(stage)
        gram00, finite = _condensed_kernel(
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
        """Form the rows the last `assemble(rows=False)` left, into `G`, `h` and `soft`."""
        if self._pending is None:
            return
        G, h = self._pending
        _rows_kernel(
            self._T, G, h, self.structure.nu, self._G, self._h, self._A_soft, self._bu_soft
        )
        self._pending = None

    def row_residuals(self, U: np.ndarray, out: np.ndarray) -> None:
        """`out[r] = G_r U - h_r` of every OCA row of the last `assemble` at inputs `U`."""
        if self._pending is None:
            np.subtract(self._A_soft @ U, self._h, out=out)
            return
        G, h = self._pending
        _row_residuals(self._T, G, h, U, self._X_res, out)

    def rows_of(self, idx: np.ndarray, A_out: np.ndarray, b_out: np.ndarray) -> None:
        """Rows `idx` of the last `assemble(rows=False)` on the inputs: `A_out[j] U <= b_out[j]`."""
        G, h = self._pending
        _rows_of(self._T, G, h, idx, A_out, b_out)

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

    def check(self, qp: QuadraticProgram, z: np.ndarray) -> tuple[float, float, float, bool]:
        """`(objective, largest violation, max |h|, finite)` of `z` on this assembler's QP.

        The same numbers as `QuadraticProgram.objective` and `residuals`, from the blocks
        (one compiled call); `qp` must be this assembler's last `assemble`.
        """
        nU = self.structure.n_inputs
        w = self.structure.weights
        # rows left unformed: the caller's slack is each row's residual, so only the
        # objective and the bounds are left to test
        pending = self._pending is not None
        value, worst, scale, finite = _condensed_check(
            self._H_soft,
            self._q,
            self._A_soft[:0] if pending else self._A_soft,
            self._h[:0] if pending else self._h,
            self._slack_col,
            nU,
            w.slack,
            w.slack_quadratic,
            self.lb,
            self.ub,
            z,
        )
        return value + qp.constant, worst, scale, finite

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
        X[0] = stage.x0
        X[1:] = self._T[:, :, 1:] @ U + self._T[:, :, 0]
        return X, U.reshape(st.horizon, st.nu), z[self.layout["s"]].copy()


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
