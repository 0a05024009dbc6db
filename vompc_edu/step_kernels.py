"""The controller's compiled kernels, all in this one file.

numba's cache notices edits only to the file a compiled function is defined in. Here: the
step's small array work, where a few numpy operations on arrays of 20 to 80 entries cost
a microsecond each (the shifted plan, the robot's reference offset and its neighbours'
targets, the per-source slack), and the merit of the globalised iteration
(`VOMPCController._merit`, whose numpy form `_merit_numpy` is its oracle).
"""

from __future__ import annotations

import math

from numba import njit

__all__ = [
    "merit_kernel",
    "offset_and_targets_kernel",
    "shift_plan_kernel",
    "slack_per_source_kernel",
]


@njit(cache=True, error_model="numpy")
def shift_plan_kernel(plan_X, plan_U, x0, X, U):
    """The last plan shifted by one step, into `U (N, nu)` and `X (N, nx)`.

    `U = (U_1..U_{N-1}, U_{N-1})` (the last input held) and `X = (x0, X_2..X_N)` from the
    plan's states `(N + 1, nx)`.
    """
    N, nu = U.shape
    for k in range(N):
        src = k + 1 if k + 1 < N else N - 1
        for i in range(nu):
            U[k, i] = plan_U[src, i]
    for i in range(X.shape[1]):
        X[0, i] = x0[i]
    for k in range(1, N):
        for i in range(X.shape[1]):
            X[k, i] = plan_X[k + 1, i]


@njit(cache=True, error_model="numpy")
def slack_per_source_kernel(slack, horizon, largest, first):
    """Each source's slack [m/s] from the per-row slack `(horizon M,)` (row `k M + m`).

    Its largest over the horizon into `largest (M,)` (NaN propagates, as in numpy's max)
    and its first row's into `first (M,)`; returns `largest`.
    """
    M = first.shape[0]
    for m in range(M):
        first[m] = slack[m]
        largest[m] = slack[m]
        for k in range(1, horizon):
            value = slack[k * M + m]
            if value > largest[m] or value != value:
                largest[m] = value
    return largest


@njit(cache=True, error_model="numpy")
def offset_and_targets_kernel(reference, offset, positions, index, shift, targets):
    """The robot's own reference and its neighbours' targets along the horizon, in place.

    `reference[k, :2] += offset` (the leader's position to the robot's slot); and, for
    every neighbour `j` (`index[j]` in the team), `targets[k, j] = positions[index[j],
    k + 1] + shift[0, j]` (its broadcast position plus the offset between the two slots).
    """
    for k in range(reference.shape[0]):
        reference[k, 0] += offset[0]
        reference[k, 1] += offset[1]
        for j in range(index.shape[0]):
            for d in range(2):
                targets[k, j, d] = positions[index[j], k + 1, d] + shift[0, j, d]


@njit(cache=True, error_model="numpy")
def merit_kernel(
    X,
    v,
    U,
    ref,
    targets,
    reg,
    w_position,
    w_velocity,
    w_terminal,
    w_formation,
    w_regularisation,
    w_input,
    w_slack,
    w_slack_quadratic,
    normals,
    offsets,
    first,
    centres,
    radius,
    with_rows,
):
    """The sum of `VOMPCController._merit` on the rollout `X (N+1, nx)`, `v (N, 2)`."""
    N, nx = v.shape[0], X.shape[1]
    value = 0.0
    for k in range(N):
        x = X[k + 1]
        dp = (x[0] - ref[k, 0]) ** 2 + (x[1] - ref[k, 1]) ** 2
        dv = (v[k, 0] - ref[k, 2]) ** 2 + (v[k, 1] - ref[k, 3]) ** 2
        term = w_position * dp + w_velocity * dv
        value += w_terminal * term if k == N - 1 else term
    formation = 0.0
    for k in range(N):
        for j in range(targets.shape[1]):
            formation += (X[k + 1, 0] - targets[k, j, 0]) ** 2
            formation += (X[k + 1, 1] - targets[k, j, 1]) ** 2
    regular = 0.0
    for k in range(N):
        for i in range(nx):
            regular += reg[i] * X[k + 1, i] * X[k + 1, i]
    energy = 0.0
    for k in range(U.shape[0]):
        for i in range(U.shape[1]):
            energy += U[k, i] * U[k, i]
    value += w_formation * formation + w_regularisation * regular + w_input * energy
    if with_rows:
        linear = 0.0
        square = 0.0
        M = normals.shape[1]
        for k in range(min(first, N)):
            for m in range(M):
                excess = normals[k, m, 0] * v[k, 0] + normals[k, m, 1] * v[k, 1] - offsets[k, m]
                if excess > 0.0:
                    linear += excess
                    square += excess * excess
        for k in range(first, N):
            for m in range(radius.shape[0]):
                gx = X[k + 1, 0] - centres[k, m, 0]
                gy = X[k + 1, 1] - centres[k, m, 1]
                excess = radius[m] - math.sqrt(gx * gx + gy * gy)
                if excess > 0.0:
                    linear += excess
                    square += excess * excess
        value += w_slack * linear + 0.5 * w_slack_quadratic * square
    return value
