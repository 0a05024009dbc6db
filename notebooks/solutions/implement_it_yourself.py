"""Solutions of the implement-it-yourself exercises of notebooks 1-5.

Kept apart from the students' notebooks: each notebook holds the empty function (it raises
`NotImplementedError`) and the call of its checker in `vompc_edu.exercises`. The test suite
runs every checker on these solutions (they must pass) and on a wrong answer (it must fail
with a message naming the case). Each function uses plain numpy and at most the library's
model functions (and, in notebook 5, notebook 1's escape vector), never the function it
reimplements.
"""

import numpy as np


def my_escape_vector(p_rel, v_rel, radius, tau, dt):
    """Notebook 1: the escape vector u of eq. (12), RVO2's construction."""
    p, v = np.asarray(p_rel, float), np.asarray(v_rel, float)
    dist2 = p @ p
    if dist2 < radius**2:  # overlapping discs: escape the disc of the next period
        w = v - p / dt
        return (radius / dt - np.linalg.norm(w)) * w / np.linalg.norm(w)
    w = v - p / tau  # from the cut-off centre to v_rel
    wlen = np.linalg.norm(w)
    if w @ p < 0 and (w @ p) ** 2 > radius**2 * wlen**2:  # nearest point on the cut-off arc
        return (radius / tau - wlen) * w / wlen
    leg = np.sqrt(dist2 - radius**2)  # tangent length; half-angle asin(R / |p|)
    if p[0] * w[1] - p[1] * w[0] > 0:  # left of p: the left leg, p turned by +asin(R/|p|)
        d = np.array([p[0] * leg - p[1] * radius, p[0] * radius + p[1] * leg]) / dist2
    else:  # the right leg, p turned by -asin(R/|p|)
        d = np.array([p[0] * leg + p[1] * radius, -p[0] * radius + p[1] * leg]) / dist2
    return (v @ d) * d - v  # projection of v_rel on the leg, minus v_rel


def my_condensed_matrices(A, B, c, x0):
    """Notebook 2: F, Gamma with x_{k+1} = F_k + Gamma_k U."""
    N, nx, nu = B.shape
    F = np.zeros((N, nx))
    Gamma = np.zeros((N, nx, N * nu))
    x_free, gamma = x0, np.zeros((nx, N * nu))
    for k in range(N):
        x_free = A[k] @ x_free + c[k]
        gamma = A[k] @ gamma
        gamma[:, k * nu : (k + 1) * nu] += B[k]
        F[k], Gamma[k] = x_free, gamma
    return F, Gamma


def my_linearised_oca_row(model, x_bar, normal, offset):
    """Notebook 3: the row normal @ w(x) <= offset linearised at x_bar, as g @ x <= h."""
    J = model.world_velocity_jacobian(x_bar)
    g = normal @ J
    h = offset - normal @ model.world_velocity(x_bar) + g @ x_bar
    return g, h


def my_formation_term(positions, predictions, offset, neighbour_offsets, w_f):
    """Notebook 4: w_f sum_k sum_j |p_k - p_j,k - (d_i - d_j)|^2, k = 1..N."""
    N = len(positions)
    total = 0.0
    for pred, d_j in zip(predictions, neighbour_offsets):
        gap = positions - pred[1 : N + 1] - (offset - d_j)  # the same instants t + k dt
        total += np.sum(gap**2)
    return w_f * total


def my_oca_row_along(model, x_k, k, p_obs, v_obs, radius, settings):
    """Notebook 5: row [k, m] (eq. 13 at the guessed state of step k), turned."""
    from vompc_edu.geometry import escape_vector  # eq. (12) is notebook 1's exercise

    p_a = model.position(x_k)
    v_a = model.world_velocity(x_k)
    p_b = p_obs + k * settings.dt * v_obs  # the obstacle at t + k dt, constant velocity
    e = escape_vector(p_b - p_a, v_a - v_obs, radius, settings.tau, settings.dt)
    n = -e.normal  # the paper's n, into the VO
    point = v_a + settings.obstacle_responsibility * e.u  # the boundary point of eq. (13)
    a = settings.passing_angle  # the toolkit's turn about that point
    n = np.array([np.cos(a) * n[0] - np.sin(a) * n[1], np.sin(a) * n[0] + np.cos(a) * n[1]])
    return n, n @ point
