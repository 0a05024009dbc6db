r"""Avoidance rows of one robot: which discs it keeps clear of, and their half-planes.

A robot keeps clear of *row sources*: the moving obstacles (predicted at constant velocity)
and the other robots of the team (from their broadcast predictions, Assumption 1). Both
controllers read them through `RowSources`: `VOMPCController` builds an OCA half-plane
(eq. 13) per source at every horizon step, or a position-space separation row beyond
`vo_steps`; `ORCAController` builds the OCA rows at the current state only.

The rows of all sources and all steps come from one compiled call each:

* `oca_rows_along`: eq. (13) at the guessed states, turned by `passing_angle` about the
  boundary point $v_a + r u$ (eqs. 10-12 for the escape vector $u$);
* `separation_rows`: the tangent half-planes of the inflated discs (see the function).

Both read the obstacles' and the team's arrays in place (no per-robot copy of the team's
predictions), through the source indices of a `RowSources`. The numpy implementations
they replaced stay as the oracles the tests compare them with (`oca_rows_along_numpy`,
`separation_rows_numpy`).

Every numba kernel of these calls lives in this file: numba's cache only notices edits
to the file a compiled function is defined in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from vompc_edu.geometry import MIN_SCALE, oca_rows

__all__ = [
    "RowSources",
    "oca_rows_along",
    "oca_rows_along_numpy",
    "oca_stage_rows",
    "oca_stage_rows_numpy",
    "row_sources",
    "row_violation",
    "row_violation_numpy",
    "separation_rows",
    "separation_rows_numpy",
    "settings_row_sources",
]

_TINY_SQ = 1e-200
"""Squared lengths below this count as zero (as in `vompc_edu.geometry`)."""

_jit = njit(cache=True, error_model="numpy")


@dataclass(frozen=True)
class RowSources:
    """The discs one robot keeps clear of: obstacles first, then the other robots.

    Source `m < n_obstacles` is obstacle `m`; source `n_obstacles + i` is robot
    `others[i]` of the team.
    """

    n_obstacles: int
    others: np.ndarray
    """`(n_rob,)` int64 team indices of the other robots with rows."""
    radius: np.ndarray
    """`(M,)` combined radius [m]: the other disc's body radius plus the safety radius."""
    responsibility: np.ndarray
    """`(M,)` share of the escape vector this robot takes (eq. 13)."""
    tie: np.ndarray
    """`(M,)` +1 or -1: the x direction taken where centres and velocities coincide;
    opposite for the two robots of a pair, so that coincident robots part."""
    sources: tuple[tuple[str, int], ...]
    """`("obstacle", j)` or `("robot", j)` per source."""

    @property
    def count(self) -> int:
        """`M`, the number of sources."""
        return int(self.radius.size)


_NO_ROBOTS = np.zeros(0, dtype=np.int64)
_EMPTY_TEAM = np.zeros((0, 1, 2))


def row_sources(
    obstacles,
    team,
    *,
    index: int,
    safety_radius: float,
    avoid_obstacles: bool = True,
    avoid_robots: bool = True,
    obstacle_responsibility: float = 1.0,
    robot_responsibility: float = 0.5,
) -> RowSources:
    """The `RowSources` of robot `index` among `obstacles` and the `team` (None: alone)."""
    n_obs = len(obstacles) if avoid_obstacles else 0
    if avoid_robots and team is not None and team.n_robots > 1:
        n = team.n_robots
        others = np.concatenate(
            [np.arange(index, dtype=np.int64), np.arange(index + 1, n, dtype=np.int64)]
        )
    else:
        others = _NO_ROBOTS
    n_rob = others.size
    radius = np.empty(n_obs + n_rob)
    radius[:n_obs] = obstacles.radii[:n_obs]
    if n_rob:
        radius[n_obs:] = team.radii[others]
    radius += safety_radius
    resp = np.empty(n_obs + n_rob)
    resp[:n_obs] = obstacle_responsibility
    resp[n_obs:] = robot_responsibility
    tie = np.ones(n_obs + n_rob)
    tie[n_obs:] = np.where(others > index, 1.0, -1.0)
    sources = tuple(("obstacle", j) for j in range(n_obs)) + tuple(
        ("robot", int(j)) for j in others
    )
    return RowSources(n_obs, others, radius, resp, tie, sources)


def settings_row_sources(
    settings, obstacles, team, *, index: int, safety_radius: float
) -> RowSources:
    """`row_sources` with the choices of `settings` (an `MPCSettings`).

    Which sources to avoid and the share of each escape robot `index` takes: VO-MPC and ORCA
    build their sources alike.
    """
    return row_sources(
        obstacles,
        team,
        index=index,
        safety_radius=safety_radius,
        avoid_obstacles=settings.avoid_obstacles,
        avoid_robots=settings.avoid_robots,
        obstacle_responsibility=settings.obstacle_responsibility,
        robot_responsibility=settings.robot_responsibility,
    )


def _team_arrays(team, sources: RowSources):
    if sources.others.size:
        return team.positions, team.velocities
    return _EMPTY_TEAM, _EMPTY_TEAM


# ------------------------------------------------------------------------------ OCA rows


@_jit
def _oca_rows_kernel(
    pa,
    va,
    obs_p,
    obs_v,
    n_obs,
    team_p,
    team_v,
    others,
    radius,
    resp,
    tie,
    dt,
    inv_tau,
    inv_dt,
    cos_a,
    sin_a,
    normals,
    offsets,
    escape,
    inside,
    v_rel,
    p_rel,
):
    """Eq. (13) for every step `k < K` and source `m < M`; the math of `_escape_core`."""
    K = pa.shape[0]
    M = radius.shape[0]
    for k in range(K):
        lead = dt * k
        for m in range(M):
            if m < n_obs:
                pbx = obs_p[m, 0] + lead * obs_v[m, 0]
                pby = obs_p[m, 1] + lead * obs_v[m, 1]
                vbx = obs_v[m, 0]
                vby = obs_v[m, 1]
            else:
                j = others[m - n_obs]
                pbx = team_p[j, k, 0]
                pby = team_p[j, k, 1]
                vbx = team_v[j, k, 0]
                vby = team_v[j, k, 1]
            px = pbx - pa[k, 0]
            py = pby - pa[k, 1]
            vx = va[k, 0] - vbx
            vy = va[k, 1] - vby
            r = radius[m]
            dist2 = px * px + py * py
            r2 = r * r
            overlap = dist2 < r2
            inv_t = inv_dt if overlap else inv_tau
            wx = vx - inv_t * px
            wy = vy - inv_t * py
            w2 = wx * wx + wy * wy
            pv = px * vx + py * vy
            det = px * vy - py * vx
            pw = pv - inv_t * dist2
            wlen = math.sqrt(w2)
            circle = (pw + r * wlen < 0.0) or overlap
            if circle:
                if w2 < _TINY_SQ:
                    if dist2 >= _TINY_SQ:
                        pdist = math.sqrt(dist2)
                        nx = -px / pdist
                        ny = -py / pdist
                    else:
                        nx = tie[m]
                        ny = 0.0
                else:
                    nx = wx / wlen
                    ny = wy / wlen
                sep = r * inv_t - wlen
            else:
                ds = max(dist2, r2)
                neg_inv_ds = -1.0 / ds
                leg = math.sqrt(ds - r2)
                s_leg = leg if det > 0.0 else -leg
                s_leg *= neg_inv_ds
                r_inv = r * neg_inv_ds
                nx = r_inv * px + s_leg * py
                ny = r_inv * py - s_leg * px
                sep = s_leg * det - r_inv * pv
            inside[k, m] = (sep > 0.0) or overlap
            ux = sep * nx
            uy = sep * ny
            escape[k, m, 0] = ux
            escape[k, m, 1] = uy
            v_rel[k, m, 0] = vx
            v_rel[k, m, 1] = vy
            p_rel[k, m, 0] = px
            p_rel[k, m, 1] = py
            off = nx * va[k, 0]
            off += ny * va[k, 1]
            off += resp[m] * sep
            n0 = -nx
            n1 = -ny
            if sin_a != 0.0:
                # turn the line counterclockwise about its boundary point v_a + resp u
                t0 = cos_a * n0 - sin_a * n1
                t1 = sin_a * n0 + cos_a * n1
                qx = va[k, 0] + resp[m] * ux
                qy = va[k, 1] + resp[m] * uy
                normals[k, m, 0] = t0
                normals[k, m, 1] = t1
                offsets[k, m] = t0 * qx + t1 * qy
            else:
                normals[k, m, 0] = n0
                normals[k, m, 1] = n1
                offsets[k, m] = -off


def oca_rows_along(
    positions: np.ndarray,
    velocities: np.ndarray,
    obstacles,
    team,
    sources: RowSources,
    *,
    tau: float,
    dt: float,
    passing_angle: float = 0.0,
) -> dict | None:
    r"""The OCA rows (eq. 13) of every step and source, in one compiled call.

    Row `[k, m]` is built from the robot's position `positions[k]` [m] and world velocity
    `velocities[k]` [m/s] (`(K, 2)` each, row 0 the measured state) against source `m`
    predicted to `t + k dt` (obstacles at constant velocity, robots from the team's
    broadcast step `k`), with VO horizon `tau` [s] and overlap period `dt` [s], turned
    counterclockwise by `passing_angle` [rad] about its boundary point $v_a + r u$.
    Returns None without sources, else a mapping with `normals (K, M, 2)`, `offsets
    (K, M)` (allowed set `normal @ v <= offset`), `escape`, `inside`, `v_rel`, `p_rel`,
    `radius (M,)` and `sources`. Arguments are not validated: the caller has checked them.
    """
    M = sources.count
    if not M:
        return None
    K = positions.shape[0]
    normals = np.empty((K, M, 2))
    offsets = np.empty((K, M))
    escape = np.empty((K, M, 2))
    inside = np.empty((K, M), dtype=np.bool_)
    v_rel = np.empty((K, M, 2))
    p_rel = np.empty((K, M, 2))
    team_p, team_v = _team_arrays(team, sources)
    _oca_rows_kernel(
        np.ascontiguousarray(positions, dtype=np.float64),
        np.ascontiguousarray(velocities, dtype=np.float64),
        obstacles.positions,
        obstacles.velocities,
        sources.n_obstacles,
        team_p,
        team_v,
        sources.others,
        sources.radius,
        sources.responsibility,
        sources.tie,
        float(dt),
        1.0 / tau,
        1.0 / dt,
        math.cos(passing_angle),
        math.sin(passing_angle),
        normals,
        offsets,
        escape,
        inside,
        v_rel,
        p_rel,
    )
    return {
        "normals": normals,
        "offsets": offsets,
        "escape": escape,
        "inside": inside,
        "v_rel": v_rel,
        "p_rel": p_rel,
        "radius": sources.radius,
        "sources": sources.sources,
    }


def oca_rows_along_numpy(
    positions, velocities, obstacles, team, sources: RowSources, *, tau, dt, passing_angle=0.0
) -> dict | None:
    """`oca_rows_along` in numpy on `vompc_edu.geometry.oca_rows`: the oracle of the kernel."""
    M = sources.count
    if not M:
        return None
    K = positions.shape[0]
    n_obs, others = sources.n_obstacles, sources.others
    p_a = np.asarray(positions, dtype=float)[:, None, :]
    v_a = np.asarray(velocities, dtype=float)[:, None, :]
    p_b = np.empty((K, M, 2))
    v_b = np.empty((K, M, 2))
    if n_obs:
        lead = dt * np.arange(K, dtype=float)
        p_b[:, :n_obs] = lead[:, None, None] * obstacles.velocities[None, :n_obs]
        p_b[:, :n_obs] += obstacles.positions[None, :n_obs]
        v_b[:, :n_obs] = obstacles.velocities[None, :n_obs]
    if others.size:
        p_b[:, n_obs:] = team.positions[others, :K].transpose(1, 0, 2)
        v_b[:, n_obs:] = team.velocities[others, :K].transpose(1, 0, 2)
    resp = sources.responsibility
    rows = oca_rows(
        p_a, v_a, p_b, v_b, sources.radius, tau, dt, resp, tie=sources.tie, validate=False
    )
    normals, offsets = rows.normals, rows.offsets
    if passing_angle > 0:
        c, sn = math.cos(passing_angle), math.sin(passing_angle)
        turned = np.empty_like(normals)
        turned[..., 0] = c * normals[..., 0] - sn * normals[..., 1]
        turned[..., 1] = sn * normals[..., 0] + c * normals[..., 1]
        point = v_a + resp[None, :, None] * rows.u
        normals, offsets = turned, np.einsum("kmi,kmi->km", turned, point)
    return {
        "normals": normals,
        "offsets": offsets,
        "escape": rows.u,
        "inside": rows.inside,
        "v_rel": v_a - v_b,
        "p_rel": p_b - p_a,
        "radius": sources.radius,
        "sources": sources.sources,
    }


@_jit
def _oca_stage_kernel(normals, offsets, C, e, first, G, h):
    K = min(first, normals.shape[0])
    M = normals.shape[1]
    nx = G.shape[2]
    for k in range(K):
        for m in range(M):
            n0 = normals[k, m, 0]
            n1 = normals[k, m, 1]
            for j in range(nx):
                G[k, m, j] = n0 * C[k, 2, j] + n1 * C[k, 3, j]
            h[k, m] = offsets[k, m] - (n0 * e[k, 2] + n1 * e[k, 3])


def oca_stage_rows(normals, offsets, C, e, first: int, G, h) -> None:
    r"""The OCA rows of steps `0..first-1` as rows on the states, into `G`, `h` in place.

    A row $n^T w_{k+1} \le o$ on the world velocity, linearised by the output map
    $w_{k+1} \approx J_k x_{k+1} + e_k$ (rows 2-3 of `C (N, 4, nx)` and `e (N, 4)`),
    becomes $(n^T J_k) x_{k+1} \le o - n^T e_k$.
    """
    _oca_stage_kernel(normals, offsets, C, e, int(first), G, h)


def oca_stage_rows_numpy(normals, offsets, C, e, first: int, G, h) -> None:
    """`oca_stage_rows` in numpy: the oracle of the kernel."""
    K, M = min(first, normals.shape[0]), normals.shape[1]
    G[:K, :M] = np.matmul(normals[:K], C[:K, 2:])
    h[:K, :M] = offsets[:K] - np.einsum("kmi,ki->km", normals[:K], e[:K, 2:])


@_jit
def _violation_kernel(normals, offsets, velocities, out):
    for k in range(normals.shape[0]):
        w0 = velocities[k, 0]
        w1 = velocities[k, 1]
        for m in range(normals.shape[1]):
            out[k, m] = (normals[k, m, 0] * w0 + normals[k, m, 1] * w1) - offsets[k, m]


def row_violation(normals, offsets, velocities) -> np.ndarray:
    """`normals[k, m] @ velocities[k] - offsets[k, m]` of every row `(K, M)` [m/s].

    Positive where the world velocity `velocities (K, 2)` leaves the row's half-plane (the
    slack it takes); one compiled call.
    """
    out = np.empty(offsets.shape)
    _violation_kernel(normals, offsets, velocities, out)
    return out


def row_violation_numpy(normals, offsets, velocities) -> np.ndarray:
    """`row_violation` in numpy: the oracle of the kernel."""
    return np.einsum("kmi,ki->km", normals, velocities) - offsets


# ------------------------------------------------------------------------ separation rows


@_jit
def _separation_kernel(
    first,
    guess_p,
    next_p,
    obs_p,
    obs_v,
    n_obs,
    team_p,
    team_v,
    others,
    radius,
    dt,
    min_scale,
    cos_a,
    sin_a,
    G,
    h,
):
    """Rows `first..N-1` of every source into `G (N, M, nx)` (position columns) and `h`."""
    N = next_p.shape[0]
    M = radius.shape[0]
    nx = G.shape[2]
    for k in range(first, N):
        lead_next = dt * (k + 1)
        lead_now = dt * k
        for m in range(M):
            if m < n_obs:
                ox = obs_p[m, 0] + lead_next * obs_v[m, 0]
                oy = obs_p[m, 1] + lead_next * obs_v[m, 1]
                if k == 0:
                    bx = obs_p[m, 0]
                    by = obs_p[m, 1]
                else:
                    bx = obs_p[m, 0] + lead_now * obs_v[m, 0]
                    by = obs_p[m, 1] + lead_now * obs_v[m, 1]
            else:
                j = others[m - n_obs]
                ox = team_p[j, k + 1, 0]
                oy = team_p[j, k + 1, 1]
                bx = team_p[j, k, 0]
                by = team_p[j, k, 1]
            dx = next_p[k, 0] - ox
            dy = next_p[k, 1] - oy
            mx = dx - (guess_p[k, 0] - bx)
            my = dy - (guess_p[k, 1] - by)
            dist = math.sqrt(dx * dx + dy * dy)
            along = (mx * dx + my * dy) / (dist if dist > min_scale else 1.0)
            across = max(mx * mx + my * my - along * along, 0.0)
            rr = math.sqrt(radius[m] ** 2 + 0.25 * across)
            if dist < min_scale:
                n0 = 1.0
                n1 = 0.0
            else:
                n0 = dx / dist
                n1 = dy / dist
            tx = ox + rr * n0
            ty = oy + rr * n1
            if sin_a != 0.0 and along < 0.0 and across < 0.25 * along * along:
                t0 = cos_a * n0 + sin_a * n1
                n1 = -sin_a * n0 + cos_a * n1
                n0 = t0
            for i in range(nx):
                G[k, m, i] = 0.0
            G[k, m, 0] = -n0
            G[k, m, 1] = -n1
            h[k, m] = -(n0 * tx + n1 * ty)


def separation_rows(
    first: int,
    guess_positions: np.ndarray,
    next_positions: np.ndarray,
    obstacles,
    team,
    sources: RowSources,
    G: np.ndarray,
    h: np.ndarray,
    *,
    dt: float,
    passing_angle: float = 0.0,
) -> None:
    r"""Separation rows of steps `first..N-1` into `G (N, M', nx)` and `h (N, M')`, in place.

    The separation $\|p_{k+1} - o_{k+1}\| \ge r$ is replaced by its tangent half-plane at
    the guess $\bar p_{k+1}$ (`next_positions[k]` [m]): $n^T p_{k+1} \ge n^T o_{k+1} + r'$
    with $n = (\bar p_{k+1} - o_{k+1}) / \|\bar p_{k+1} - o_{k+1}\|$, a convex inner
    approximation of the outside of the disc, exact at the guess ($n = (1, 0)$ for a guess
    on the centre). Between two samples the relative position moves along a straight chord;
    one that ends on the circle of radius $r'$ dips to $\sqrt{r'^2 - (L/2)^2}$ from the
    centre, $L$ its length across the line of sight (from `guess_positions[k]` to the next
    guess), so $r'^2 = r^2 + (L/2)^2$ keeps the rows true between the samples. A disc
    closing in along the line of sight (head on, or from behind faster than the robot)
    gives the plain tangent no first-order reason to step aside: those rows are turned
    clockwise by `passing_angle` [rad] about the tangent point, as the OCA rows are turned
    to pass on the right; rows of a crossing disc stay tangents. Only the first
    `sources.count` slots are written; arguments are not validated.
    """
    if first >= next_positions.shape[0] or not sources.count:
        return
    team_p, _ = _team_arrays(team, sources)
    _separation_kernel(
        int(first),
        np.ascontiguousarray(guess_positions, dtype=np.float64),
        np.ascontiguousarray(next_positions, dtype=np.float64),
        obstacles.positions,
        obstacles.velocities,
        sources.n_obstacles,
        team_p,
        team_p,
        sources.others,
        sources.radius,
        float(dt),
        MIN_SCALE,
        math.cos(passing_angle),
        math.sin(passing_angle),
        G,
        h,
    )


def disc_centres(obstacles, team, sources: RowSources, steps: int, dt: float) -> np.ndarray:
    """`(steps, M, 2)` centres [m] of the sources at `t + k dt`, `k = 0..steps-1`."""
    M, n_obs, others = sources.count, sources.n_obstacles, sources.others
    out = np.empty((steps, M, 2))
    if n_obs:
        lead = dt * np.arange(steps, dtype=float)
        out[:, :n_obs] = (
            obstacles.positions[None, :n_obs]
            + lead[:, None, None] * obstacles.velocities[None, :n_obs]
        )
    if others.size:
        out[:, n_obs:] = team.positions[others, :steps].transpose(1, 0, 2)
    return out


def separation_rows_numpy(
    first, guess_positions, next_positions, obstacles, team, sources, G, h, *, dt, passing_angle=0.0
) -> None:
    """`separation_rows` in numpy: the oracle of the kernel."""
    N = next_positions.shape[0]
    used = sources.count
    if first >= N or not used:
        return
    all_centres = disc_centres(obstacles, team, sources, N + 1, dt)
    centres, now = all_centres[1:], all_centres[0]
    o = centres[first:]
    d = next_positions[first:, None, :2] - o
    previous = np.concatenate([now[None], centres[:-1]])[first:]
    move = d - (guess_positions[first:, None, :2] - previous)
    dist0 = np.sqrt(np.sum(d * d, axis=-1))
    along = np.sum(move * d, axis=-1) / np.where(dist0 > MIN_SCALE, dist0, 1.0)
    across = np.maximum(np.sum(move * move, axis=-1) - along * along, 0.0)
    radius = np.sqrt(sources.radius[None] ** 2 + 0.25 * across)
    dist = np.sqrt(np.sum(d * d, axis=-1))
    tiny = dist < MIN_SCALE
    dist[tiny] = 1.0
    n = d / dist[..., None]
    n[tiny] = (1.0, 0.0)
    point = o + radius[..., None] * n
    closing = (along < 0.0) & (across < 0.25 * along * along)
    if passing_angle > 0 and np.any(closing):
        c, sn = math.cos(passing_angle), math.sin(passing_angle)
        turned = np.stack(
            [c * n[..., 0] + sn * n[..., 1], -sn * n[..., 0] + c * n[..., 1]], axis=-1
        )
        n = np.where(closing[..., None], turned, n)
    G[first:, :used, :] = 0.0
    G[first:, :used, :2] = -n
    h[first:, :used] = -np.einsum("kmi,kmi->km", n, point)
