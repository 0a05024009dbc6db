"""Every numba-compiled function of the robot models, in one file.

numba's on-disk cache notices edits only to the file a compiled function lives in: a kernel
inlined from another file would keep its stale cached code. So the generic RK4 kernels and
each model's dynamics and entry points live here together (see "Compiled kernels" in
`vompc_edu.models`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def all_finite(flat):
    """Whether every entry of the flat float array `flat` is finite."""
    finite = True
    for value in flat:
        finite &= math.isfinite(value)
    return finite


# --------------------------------------------------------------------------------------
# compiled kernels, generic over the model's dynamics
# --------------------------------------------------------------------------------------
# A model's dynamics is a compiled function `dynamics(x, u, p, f, jac, with_jac)` of one
# state `x (nx,)` and input `u (nu,)` with parameter vector `p`: it writes `f (nx,)` and,
# with `with_jac`, the structurally non-zero entries of `jac = [A_c | B_c] (nx, nx + nu)`
# (the kernels zero `jac` once, so the structural zeros are never written). The generic
# kernels below are inlined into each model's cached entry points (numba cannot cache a
# kernel that receives a compiled function as a run-time argument, and its dispatch
# would cost microseconds per call), which also makes `nx`, `nu` compile-time constants.
jit = njit(cache=True, error_model="numpy")
inline = njit(inline="always", error_model="numpy")

# Classical RK4: stage i is evaluated at X_i = x + NODE[i] h k_{i-1}, and the sub-step is
# x+ = x + h sum_i WEIGHT[i] k_i.
RK4_NODE = (0.0, 0.5, 0.5, 1.0)
RK4_WEIGHT = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)


@inline
def rk4_advance(dynamics, x, u, p, h, n, xi, k, acc, jac):
    """Advance one state `x (nx,)` in place by `n` RK4 sub-steps of `h` [s], input `u` held.

    `xi`, `k`, `acc` `(nx,)` and `jac` `(nx, nx + nu)` are scratch arrays.
    """
    nx = x.shape[0]
    for _ in range(n):
        for i in range(nx):
            xi[i] = x[i]
            acc[i] = 0.0
        for stage in range(4):
            dynamics(xi, u, p, k, jac, False)
            w = RK4_WEIGHT[stage] * h
            for i in range(nx):
                acc[i] += w * k[i]
            if stage < 3:
                a = RK4_NODE[stage + 1] * h
                for i in range(nx):
                    xi[i] = x[i] + a * k[i]
        for i in range(nx):
            x[i] += acc[i]


@inline
def rollout_kernel(dynamics, nx, nu, x0, us, p, h, n, out):
    """`out[k, b]` = state of robot `b` after `k + 1` periods from `x0[b]` under `us[:, b]`.

    `x0 (m, nx)`, `us (N, m, nu)`, `out (N, m, nx)`; each period is `n` RK4 sub-steps of
    `h`. Sequential over the horizon, one robot at a time. Returns whether every state
    written is finite.
    """
    x = np.empty(nx)
    xi = np.empty(nx)
    k = np.empty(nx)
    acc = np.empty(nx)
    jac = np.zeros((nx, nx + nu))
    finite = True
    for b in range(x0.shape[0]):
        for i in range(nx):
            x[i] = x0[b, i]
        for t in range(us.shape[0]):
            rk4_advance(dynamics, x, us[t, b], p, h, n, xi, k, acc, jac)
            for i in range(nx):
                out[t, b, i] = x[i]
                finite &= math.isfinite(x[i])
    return finite


@inline
def step_jacobians_kernel(dynamics, nx, nu, npos, x0, u, p, h, n, out_x, out_a, out_b):
    r"""RK4 step of each state `x0[b]` under `u[b]` and its exact Jacobians `out_a`, `out_b`.

    The sensitivity $S = \partial x / \partial (x_0, u)$ `(nx, nx + nu)` starts at
    $[I \mid 0]$ and follows the chain rule through the stages: for stage point
    $X_i = x + a_i h k_{i-1}$ it is $S_i = S + a_i h K_{i-1}$, and
    $K_i = [A_c \mid B_c](X_i) \begin{bmatrix} S_i \\ 0 \;\; I \end{bmatrix}
    = A_c S_i + [0 \mid B_c]$; a sub-step ends with $x \mathrel{+}= h \sum_i b_i k_i$,
    $S \mathrel{+}= h \sum_i b_i K_i$. The state arithmetic is that of `rk4_advance`, so
    `out_x` equals the plain step bit for bit.

    Structure used: `f` does not depend on the first `npos` states (the position:
    translation invariance), so those columns of $A_c$ are zero, the matching columns of
    $S$ stay the unit vectors, and only rows `npos:` of $S_i$ enter the product; entries
    of $A_c$ that are zero at the point are skipped; the first stage of the first
    sub-step has $S = [I \mid 0]$, so $K = [A_c \mid B_c]$ there. Returns whether every
    output is finite.
    """
    nz = nx + nu
    x = np.empty(nx)
    xi = np.empty(nx)
    k = np.empty(nx)
    acc = np.empty(nx)
    jac = np.zeros((nx, nz))
    s = np.empty((nx, nz))
    si = np.empty((nx, nz))
    kk = np.empty((nx, nz))
    acc_s = np.empty((nx, nz))
    finite = True
    for b in range(x0.shape[0]):
        ub = u[b]
        for i in range(nx):
            x[i] = x0[b, i]
            for j in range(nz):
                s[i, j] = 1.0 if i == j else 0.0
        for sub in range(n):
            for i in range(nx):
                xi[i] = x[i]
                acc[i] = 0.0
                for j in range(npos, nz):
                    si[i, j] = s[i, j]
                    acc_s[i, j] = 0.0
            for stage in range(4):
                dynamics(xi, ub, p, k, jac, True)
                if sub == 0 and stage == 0:
                    for i in range(nx):
                        for j in range(npos, nz):
                            kk[i, j] = jac[i, j]
                else:
                    for i in range(nx):
                        for j in range(npos, nx):
                            kk[i, j] = 0.0
                        for j in range(nx, nz):
                            kk[i, j] = jac[i, j]
                        for m in range(npos, nx):
                            a_im = jac[i, m]
                            if a_im == 0.0:
                                continue
                            for j in range(npos, nz):
                                kk[i, j] += a_im * si[m, j]
                w = RK4_WEIGHT[stage] * h
                for i in range(nx):
                    acc[i] += w * k[i]
                    for j in range(npos, nz):
                        acc_s[i, j] += w * kk[i, j]
                if stage < 3:
                    a = RK4_NODE[stage + 1] * h
                    for i in range(nx):
                        xi[i] = x[i] + a * k[i]
                    for i in range(npos, nx):
                        for j in range(npos, nz):
                            si[i, j] = s[i, j] + a * kk[i, j]
            for i in range(nx):
                x[i] += acc[i]
                for j in range(npos, nz):
                    s[i, j] += acc_s[i, j]
        for i in range(nx):
            out_x[b, i] = x[i]
            finite &= math.isfinite(x[i])
            for j in range(nx):
                out_a[b, i, j] = s[i, j]
                finite &= math.isfinite(s[i, j])
            for j in range(nu):
                out_b[b, i, j] = s[i, nx + j]
                finite &= math.isfinite(s[i, nx + j])
    return finite


@inline
def derivatives_kernel(dynamics, nx, nu, x, u, p, out_f, out_a, out_b, with_jac):
    """`f` and, with `with_jac`, `A_c`, `B_c` of each state `x[b]` under input `u[b]`."""
    jac = np.zeros((nx, nx + nu))
    for b in range(x.shape[0]):
        dynamics(x[b], u[b], p, out_f[b], jac, with_jac)
        if with_jac:
            for i in range(nx):
                for j in range(nx):
                    out_a[b, i, j] = jac[i, j]
                for j in range(nu):
                    out_b[b, i, j] = jac[i, nx + j]


@inline
def world_velocity_kernel(dynamics, nx, nu, x, p, out_w, out_j, with_jac):
    """Position rows of `f` (and of `A_c`): the world velocity is the position's rate.

    For every model here those rows do not depend on the input; zero input is used.
    """
    u = np.zeros(nu)
    f = np.empty(nx)
    jac = np.zeros((nx, nx + nu))
    for b in range(x.shape[0]):
        dynamics(x[b], u, p, f, jac, with_jac)
        out_w[b, 0] = f[0]
        out_w[b, 1] = f[1]
        if with_jac:
            for i in range(2):
                for j in range(nx):
                    out_j[b, i, j] = jac[i, j]


@inline
def linearise_kernel(dynamics, nx, nu, npos, X, U, p, h, n, out_x, out_a, out_b, out_c, C, e):
    r"""The affine model of every step and its output map, in one pass over the horizon.

    `step_jacobians_kernel` at `(X[k], U[k])` gives $x^+_k$, $A_k$, $B_k$; then
    $c_k = x^+_k - A_k X_k - B_k U_k$ (eq. 7 linearised), and the output map of
    $x^+_k$: rows 0-1 of `C[k] (4, nx)` pick the position, rows 2-3 are the Jacobian $J_k$
    of the world velocity $w$ (the position rows of $f$), `e[k] = (0, 0, w(x^+_k) - J_k x^+_k)`.
    Returns whether every output is finite.
    """
    finite = step_jacobians_kernel(dynamics, nx, nu, npos, X, U, p, h, n, out_x, out_a, out_b)
    u0 = np.zeros(nu)
    f = np.empty(nx)
    jac = np.zeros((nx, nx + nu))
    for b in range(X.shape[0]):
        for i in range(nx):
            acc = out_x[b, i]
            for j in range(nx):
                acc -= out_a[b, i, j] * X[b, j]
            for j in range(nu):
                acc -= out_b[b, i, j] * U[b, j]
            out_c[b, i] = acc
        xb = out_x[b]
        dynamics(xb, u0, p, f, jac, True)
        for i in range(4):
            for j in range(nx):
                C[b, i, j] = 0.0
        C[b, 0, 0] = 1.0
        C[b, 1, 1] = 1.0
        e[b, 0] = 0.0
        e[b, 1] = 0.0
        for i in range(2):
            acc = f[i]
            for j in range(nx):
                C[b, 2 + i, j] = jac[i, j]
                acc -= jac[i, j] * xb[j]
            e[b, 2 + i] = acc
            finite &= math.isfinite(acc)
    return finite


NO_MATRICES = np.empty((0, 0, 0))  # placeholder output where a kernel skips the Jacobians


@dataclass(frozen=True)
class Kernels:
    """A model's compiled entry points (see "Compiled kernels" in the module docstring)."""

    rollout: Callable[..., bool]
    step_jacobians: Callable[..., bool]
    derivatives: Callable[..., None]
    world_velocity: Callable[..., None]
    linearise: Callable[..., bool]


# --------------------------------------------------------------------------------------
# ASR
# --------------------------------------------------------------------------------------
@jit
def asr_f_jac(x, tau, p, f, jac, with_jac):
    r"""The ASR's $f$ (eq. 3, module docstring) and, with `with_jac`, $[A_c \mid B_c]$.

    `p = (m11, m22, m33, X_u, Y_v, N_r, X_uu, Y_vv, N_rr)`. The drag terms'
    derivatives are $\partial (|\nu_h| u) / \partial u = |\nu_h| + u^2 / |\nu_h|$,
    $\partial (|\nu_h| u) / \partial v = u v / |\nu_h|$ (zero at rest, their limits: the
    unit vector $e = (u, v) / |\nu_h|$ is taken as zero there) and
    $\partial (|r| r) / \partial r = 2 |r|$; $B_c = [0 ; M^{-1}]$ is constant. Only the
    structurally non-zero entries of `jac` are written.
    """
    m11, m22, m33 = p[0], p[1], p[2]
    xu, yv, nr = p[3], p[4], p[5]
    xuu, yvv, nrr = p[6], p[7], p[8]
    psi, u, v, r = x[2], x[3], x[4], x[5]
    c, s = math.cos(psi), math.sin(psi)
    # |nu_h|; not hypot, whose overflow guard costs a third of a rollout (an overflow of
    # u^2 means |u| > 1e154 m/s, a divergence that the kernels report anyway)
    speed = math.sqrt(u * u + v * v)
    # eta' = J(psi) nu
    f[0] = c * u - s * v
    f[1] = s * u + c * v
    f[2] = r
    # M nu' = tau - C(nu) nu - D(nu) nu
    f[3] = (tau[0] + m22 * v * r - (xu + xuu * speed) * u) / m11
    f[4] = (tau[1] - m11 * u * r - (yv + yvv * speed) * v) / m22
    f[5] = (tau[2] - (m22 - m11) * u * v - (nr + nrr * abs(r)) * r) / m33
    if not with_jac:
        return
    eu = u / speed if speed > 0.0 else 0.0
    ev = v / speed if speed > 0.0 else 0.0
    jac[0, 2] = -s * u - c * v
    jac[0, 3] = c
    jac[0, 4] = -s
    jac[1, 2] = c * u - s * v
    jac[1, 3] = s
    jac[1, 4] = c
    jac[2, 5] = 1.0
    jac[3, 3] = -(xu + xuu * (speed + u * eu)) / m11
    jac[3, 4] = (m22 * r - xuu * u * ev) / m11
    jac[3, 5] = m22 * v / m11
    jac[4, 3] = -(m11 * r + yvv * v * eu) / m22
    jac[4, 4] = -(yv + yvv * (speed + v * ev)) / m22
    jac[4, 5] = -m11 * u / m22
    jac[5, 3] = -(m22 - m11) * v / m33
    jac[5, 4] = -(m22 - m11) * u / m33
    jac[5, 5] = -(nr + 2.0 * nrr * abs(r)) / m33
    jac[3, 6] = 1.0 / m11
    jac[4, 7] = 1.0 / m22
    jac[5, 8] = 1.0 / m33


# ASR entry points: nx = 6, nu = 3; f does not depend on the first 2 states
@jit
def asr_rollout(x0, us, p, h, n, out):
    """`rollout_kernel` for the ASR."""
    return rollout_kernel(asr_f_jac, 6, 3, x0, us, p, h, n, out)


@jit
def asr_step_jacobians(x0, u, p, h, n, out_x, out_a, out_b):
    """`step_jacobians_kernel` for the ASR."""
    return step_jacobians_kernel(asr_f_jac, 6, 3, 2, x0, u, p, h, n, out_x, out_a, out_b)


@jit
def asr_derivatives(x, u, p, out_f, out_a, out_b, with_jac):
    """`derivatives_kernel` for the ASR."""
    derivatives_kernel(asr_f_jac, 6, 3, x, u, p, out_f, out_a, out_b, with_jac)


@jit
def asr_world_velocity(x, p, out_w, out_j, with_jac):
    """`world_velocity_kernel` for the ASR."""
    world_velocity_kernel(asr_f_jac, 6, 3, x, p, out_w, out_j, with_jac)


@jit
def asr_linearise(x, u, p, h, n, out_x, out_a, out_b, out_c, out_C, out_e):
    """`linearise_kernel` for the ASR."""
    return linearise_kernel(
        asr_f_jac, 6, 3, 2, x, u, p, h, n, out_x, out_a, out_b, out_c, out_C, out_e
    )


# --------------------------------------------------------------------------------------
# double integrator
# --------------------------------------------------------------------------------------
@jit
def double_integrator_f_jac(x, force, p, f, jac, with_jac):
    r"""$\dot p = v$, $m \dot v = F - c v$ and, with `with_jac`, its constant $[A_c \mid B_c]$.

    `p = (m, c)`; only the structurally non-zero entries of `jac` are written.
    """
    mass, damping = p[0], p[1]
    vx, vy = x[2], x[3]
    f[0] = vx
    f[1] = vy
    f[2] = (force[0] - damping * vx) / mass
    f[3] = (force[1] - damping * vy) / mass
    if not with_jac:
        return
    jac[0, 2] = 1.0
    jac[1, 3] = 1.0
    jac[2, 2] = -damping / mass
    jac[3, 3] = -damping / mass
    jac[2, 4] = 1.0 / mass
    jac[3, 5] = 1.0 / mass


# double integrator entry points: nx = 4, nu = 2; f does not depend on the first 2 states
@jit
def double_integrator_rollout(x0, us, p, h, n, out):
    """`rollout_kernel` for the double integrator."""
    return rollout_kernel(double_integrator_f_jac, 4, 2, x0, us, p, h, n, out)


@jit
def double_integrator_step_jacobians(x0, u, p, h, n, out_x, out_a, out_b):
    """`step_jacobians_kernel` for the double integrator."""
    return step_jacobians_kernel(
        double_integrator_f_jac, 4, 2, 2, x0, u, p, h, n, out_x, out_a, out_b
    )


@jit
def double_integrator_derivatives(x, u, p, out_f, out_a, out_b, with_jac):
    """`derivatives_kernel` for the double integrator."""
    derivatives_kernel(double_integrator_f_jac, 4, 2, x, u, p, out_f, out_a, out_b, with_jac)


@jit
def double_integrator_world_velocity(x, p, out_w, out_j, with_jac):
    """`world_velocity_kernel` for the double integrator."""
    world_velocity_kernel(double_integrator_f_jac, 4, 2, x, p, out_w, out_j, with_jac)


@jit
def double_integrator_linearise(x, u, p, h, n, out_x, out_a, out_b, out_c, out_C, out_e):
    """`linearise_kernel` for the double integrator."""
    return linearise_kernel(
        double_integrator_f_jac, 4, 2, 2, x, u, p, h, n, out_x, out_a, out_b, out_c, out_C, out_e
    )
