"""Every compiled (numba) kernel of the QP assembly, in one file.

numba's cache only notices edits to the file a compiled function is defined in, so the
kernels that call one another live together here; the assemblers (`sparse`, `condensed`)
call them with arrays they own.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "CONDENSED_KERNELS",
    "condensed_check",
    "condensed_check_states",
    "condensed_kernel",
    "dense_violation",
    "row_residuals",
    "rows_kernel",
    "rows_of",
    "sparse_kernel",
    "states_kernel",
    "targets_kernel",
]


@njit(cache=True, error_model="numpy")
def targets_kernel(ref, q, share_r, share_q, w_p, total, w_f, target):
    """`TrackingTargets` of one step into `target (N, 4)`; returns the constant."""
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


@njit(cache=True, error_model="numpy")
def sparse_kernel(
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


@njit(inline="always", error_model="numpy")
def _condensed(
    nx,
    nu,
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

    `nx`, `nu` are the state and input sizes (`condensed_kernel` reads them from `B`; the
    entry points of `CONDENSED_KERNELS` fix them, which lets the compiler unroll the small
    matrix loops of the backward pass).

    Forward, the prediction matrices `T[k] = [F_k | Gamma_k]` (`propagate`; zero beyond
    column `1 + nu (k + 1)` by causality) and the OCA rows on the inputs. Backward, the
    cost-to-go of the state cost $x_{k+1}^T Q_k x_{k+1} + 2 g_k^T x_{k+1}$ with
    $Q_k = C_k^T W_k C_k + \mathrm{diag}(r)$, $g_k = C_k^T W_k (e_k - t_k)$:
    $S_k = Q_k + A_{k+1}^T S_{k+1} A_{k+1}$ and $s_k = Q_k F_k + g_k + A_{k+1}^T s_{k+1}$,
    so that the Hessian blocks are $H_{ij} = 2\, \Gamma_{j,i}^T S_j B_j$ ($i \le j$) and
    the gradient blocks $q_i = 2 B_i^T s_i$: $O(N^2 n_x n_u^2)$ instead of the
    $O(N^3 n_u^2)$ of forming $\Gamma^T Q \Gamma$. Without `with_rows` the OCA rows on the
    inputs are not formed (`rows_kernel` forms them when asked) and the Hessian is written
    into `H_soft` only, not into the input block of `P`. Returns the cost's constant and
    whether every entry written is finite.
    """
    N = B.shape[0]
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
            # row by row over contiguous columns (the loop numba vectorises)
            prev = L - nu
            for i in range(nx):
                row = T[k, i]
                for col in range(prev):
                    row[col] = 0.0
                for j in range(nx):
                    a_ij = A[k, i, j]
                    if a_ij == 0.0:
                        continue
                    src = T[k - 1, j]
                    for col in range(prev):
                        row[col] += a_ij * src[col]
                row[0] += c[k, i]
        for i in range(nx):
            for j in range(nu):
                T[k, i, L - nu + j] = B[k, i, j]
    # backward: cost-to-go S_k, s_k; Hessian column blocks j and gradient blocks
    const = 0.0
    Q = np.empty((nx, nx))
    g = np.empty(nx)
    SB = np.empty((nx, nu))
    HB = np.empty((nu, nU))
    tmp = np.empty((nx, nx))
    Hm = P if with_rows else H_soft  # where the Hessian's input block is written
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
                    tmp[i, j] = 0.0
                for m in range(nx):
                    s_im = S[i, m]
                    for j in range(nx):
                        tmp[i, j] += s_im * A[k + 1, m, j]
            for i in range(nx):
                for j in range(nx):
                    S[i, j] = Q[i, j]
            for m in range(nx):
                for i in range(nx):
                    a_mi = A[k + 1, m, i]
                    if a_mi == 0.0:
                        continue
                    for j in range(nx):
                        S[i, j] += a_mi * tmp[m, j]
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
        width = nu * (k + 1)
        for b in range(nu):
            block = HB[b]
            for col in range(width):
                block[col] = 0.0
            for m in range(nx):
                sb = 2.0 * SB[m, b]
                src = T[k, m]
                for col in range(width):
                    block[col] += src[1 + col] * sb
            prow = Hm[cj + b]
            for col in range(width):
                v = block[col]
                prow[col] = v
                Hm[col, cj + b] = v
        for b in range(nu):
            acc = 0.0
            for m in range(nx):
                acc += B[k, m, b] * sv[m]
            q[cj + b] = 2.0 * acc
    for a in range(nU):
        Hm[a, a] += input_diag
    # one finiteness test of everything written (a NaN or inf makes the sum non-finite),
    # in the same pass as the copy into DAQP's soft-row form (the input block of P)
    total = const
    for a in range(nU):
        total += q[a]
    if with_rows and H_soft.shape[0] == nU:
        for a in range(nU):
            for b in range(nU):
                v = P[a, b]
                H_soft[a, b] = v
                total += v
    else:
        for a in range(nU):
            for b in range(nU):
                total += Hm[a, b]
    if with_rows:
        finite = rows_kernel(T, G, h, nu, G_rows, h_rows, A_soft, b_soft)
    else:  # the rows' numbers enter through G and h, tested when they are read
        for k in range(N):
            for m in range(M):
                total += h[k, m]
                for j in range(nx):
                    total += G[k, m, j]
        finite = True
    return const, finite and math.isfinite(total)


# The entry points repeat `_condensed`'s parameter list: the sizes are compile-time
# constants of the inlined body only where they are literal arguments of its call.
# fmt: off
@njit(cache=True, error_model="numpy")
def condensed_kernel(x0, A, B, c, C, e, W, target, reg_w, input_diag, M, T, S, sv, P, q,
                     G_rows, h_rows, G, h, H_soft, A_soft, b_soft, with_rows):
    """`_condensed` for any state and input sizes (read from `B (N, nx, nu)`)."""
    return _condensed(B.shape[1], B.shape[2], x0, A, B, c, C, e, W, target, reg_w,
                      input_diag, M, T, S, sv, P, q, G_rows, h_rows, G, h, H_soft, A_soft,
                      b_soft, with_rows)


@njit(cache=True, error_model="numpy")
def condensed_kernel_6x3(x0, A, B, c, C, e, W, target, reg_w, input_diag, M, T, S, sv, P, q,
                         G_rows, h_rows, G, h, H_soft, A_soft, b_soft, with_rows):
    """`_condensed` with `nx = 6`, `nu = 3` (the ASR's sizes)."""
    return _condensed(6, 3, x0, A, B, c, C, e, W, target, reg_w, input_diag, M, T, S, sv,
                      P, q, G_rows, h_rows, G, h, H_soft, A_soft, b_soft, with_rows)


@njit(cache=True, error_model="numpy")
def condensed_kernel_4x2(x0, A, B, c, C, e, W, target, reg_w, input_diag, M, T, S, sv, P, q,
                         G_rows, h_rows, G, h, H_soft, A_soft, b_soft, with_rows):
    """`_condensed` with `nx = 4`, `nu = 2` (the double integrator's sizes)."""
    return _condensed(4, 2, x0, A, B, c, C, e, W, target, reg_w, input_diag, M, T, S, sv,
                      P, q, G_rows, h_rows, G, h, H_soft, A_soft, b_soft, with_rows)
# fmt: on


CONDENSED_KERNELS = {(6, 3): condensed_kernel_6x3, (4, 2): condensed_kernel_4x2}
"""Entry points of `_condensed` with the sizes fixed, by `(nx, nu)`; others use
`condensed_kernel` (the same numbers, 18 % slower for the ASR's sizes, measured)."""


@njit(cache=True, error_model="numpy")
def rows_kernel(T, G, h, nu, G_rows, h_rows, A_soft, b_soft):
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
def row_residuals(T, G, h, U, X, out):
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
def states_kernel(T, x0, U, X):
    """`X[0] = x0`, `X[k+1] = T_k [1; U]` into `X (N+1, nx)`: the condensed plan's states.

    Only the causal columns `1..nu (k+1)` of `T_k` are read (the rest are zero).
    """
    N, nx = T.shape[0], T.shape[1]
    nu = U.shape[0] // N
    for i in range(nx):
        X[0, i] = x0[i]
    for k in range(N):
        L = nu * (k + 1)
        for i in range(nx):
            acc = T[k, i, 0]
            for col in range(L):
                acc += T[k, i, 1 + col] * U[col]
            X[k + 1, i] = acc


@njit(cache=True, error_model="numpy")
def rows_of(T, G, h, idx, A_out, b_out):
    """Rows `idx` (of `kM + m`) on the inputs into `A_out[j]`, `b_out[j]` (`rows_kernel`)."""
    M, nx = G.shape[1], G.shape[2]
    nU = A_out.shape[1]
    nu = nU // G.shape[0]
    for jj in range(idx.shape[0]):
        rr = idx[jj]
        k, m = rr // M, rr % M
        L = 1 + nu * (k + 1)
        row = A_out[jj]
        for col in range(nU):
            row[col] = 0.0
        acc = 0.0
        # the sum over j in the same order as a dot product per column, over contiguous
        # columns of T (the loop the compiler vectorises)
        for j in range(nx):
            g = G[k, m, j]
            acc += g * T[k, j, 0]
            src = T[k, j]
            for col in range(1, L):
                row[col - 1] += g * src[col]
        b_out[jj] = h[k, m] - acc


@njit(cache=True, error_model="numpy")
def condensed_check(H, f, A, h, slack_col, n_inputs, w_slack, w_slack_quadratic, lb, ub, z):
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
def condensed_check_states(
    H, f, A, h, slack_col, n_inputs, w_slack, w_slack_quadratic, lb, ub, z, T, x0, X
):
    """`condensed_check`, then (if `z` is finite) `states_kernel` of its inputs into `X`."""
    value, worst, scale, finite = condensed_check(
        H, f, A, h, slack_col, n_inputs, w_slack, w_slack_quadratic, lb, ub, z
    )
    if finite:
        states_kernel(T, x0, z[:n_inputs], X)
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
