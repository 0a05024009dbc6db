r"""What the viewer draws, as plain numpy in world coordinates (no viser here).

The plane is the world's $z = 0$; the overlays of one robot are drawn in its **velocity
space anchored at its position** $p_a$: a velocity $v$ [m/s] is drawn at the point

$$ x(v) = p_a + S\, v \quad [\mathrm{m}], $$

with the scale $S$ [m per m/s] shown in the GUI. In that picture

* the velocity obstacle induced by a source $b$ (eq. 11) in the robot's *absolute*
  velocity space is $v_b + VO(p_{rel})$: the truncated cone of
  `vompc_edu.geometry.TruncatedVO` shifted by the source's velocity, apex at $x(v_b)$;
* the relative velocity $v_{rel} = v_a - v_b$ is the arrow from the apex to $x(v_a)$,
  so $v_a$ lies in the shifted cone exactly when $v_{rel}$ lies in the VO;
* the escape vector $u$ (eq. 12) starts at the tip $x(v_a)$;
* the OCA half-plane (eq. 13) $\{v : n \cdot v \le c\}$ is drawn as its boundary line
  $n \cdot v = c$ with the forbidden side $n \cdot v > c$ shaded.

`RobotOverlay` keeps, per control step, what those drawings need from a `StepResult`, so
the time slider can show any recorded step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from vompc_edu.geometry import TruncatedVO

__all__ = [
    "VO_ARC_POINTS",
    "RobotOverlay",
    "disc_mesh",
    "fan_faces",
    "halfplane_segment",
    "halfplane_shade",
    "later_steps",
    "overlay_from_result",
    "polygon_distance",
    "polyline_segments",
    "segments_3d",
    "to_world",
    "unit_circle_segments",
    "vo_polygon",
]

VO_ARC_POINTS = 24
"""Points on the cut-off arc of a drawn VO; with the two far leg ends a cone polygon always
has `VO_ARC_POINTS + 2` vertices, so its mesh is updated in place."""


def to_world(anchor, v, scale: float) -> np.ndarray:
    """Drawing point $p_a + S v$ [m] of velocities `v` `(..., 2)` [m/s] at `anchor` [m]."""
    return np.asarray(anchor, dtype=float) + float(scale) * np.asarray(v, dtype=float)


def segments_3d(points2: ArrayLike, z: float) -> np.ndarray:
    """Lift `(k, 2, 2)` segment end points to `(k, 2, 3)` at height `z` [m]."""
    p = np.asarray(points2, dtype=float)
    out = np.empty((*p.shape[:-1], 3))
    out[..., :2] = p
    out[..., 2] = z
    return out


def polyline_segments(points: ArrayLike, z: float = 0.0) -> np.ndarray:
    """Segments `(k - 1, 2, 3)` joining consecutive points `(k, 2)` of a polyline."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if p.shape[0] < 2:
        return np.zeros((0, 2, 3))
    return segments_3d(np.stack([p[:-1], p[1:]], axis=1), z)


def unit_circle_segments(n: int = 48) -> np.ndarray:
    """Segments `(n, 2, 3)` of the unit circle in the plane (scale it to a radius)."""
    ang = np.linspace(0.0, 2 * math.pi, n + 1)
    pts = np.column_stack([np.cos(ang), np.sin(ang)])
    return polyline_segments(pts)


def fan_faces(n_vertices: int) -> np.ndarray:
    """Triangles `(n - 2, 3)` of a convex polygon with `n` vertices, fanned from vertex 0."""
    k = np.arange(1, n_vertices - 1, dtype=np.uint32)
    return np.column_stack([np.zeros_like(k), k, k + 1]).astype(np.uint32)


def disc_mesh(n: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Unit disc as `(vertices (n + 1, 3), faces (n, 3))`: the centre and a fan of triangles."""
    ang = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    vertices = np.zeros((n + 1, 3))
    vertices[1:, 0] = np.cos(ang)
    vertices[1:, 1] = np.sin(ang)
    k = np.arange(1, n + 1, dtype=np.uint32)
    faces = np.column_stack([np.zeros_like(k), k, k % n + 1]).astype(np.uint32)
    return vertices, faces


def vo_polygon(
    p_rel, radius: float, tau: float, extent: float, n_arc: int = VO_ARC_POINTS
) -> np.ndarray | None:
    """Convex polygon `(n_arc + 2, 2)` [m/s] of the truncated VO in relative-velocity space.

    The boundary of `TruncatedVO(p_rel, radius, tau)` (eq. 11): far end of the left leg, the
    cut-off arc, far end of the right leg; legs are cut at `extent` [m/s] from the apex (or at
    the tangent points when those lie further out). The polygon closes with the straight edge
    between the two far leg ends. `None` when the discs overlap (`|p_rel| < radius`): the VO is
    then the whole plane and there is no cone to draw.
    """
    vo = TruncatedVO(np.asarray(p_rel, dtype=float), float(radius), float(tau))
    if vo.overlapping:
        return None
    return vo.boundary(n_arc, extent)


def polygon_distance(polygon, point) -> float:
    """Distance [m/s] from `point` to the convex `polygon` `(k, 2)` (0 inside or on it)."""
    poly = np.asarray(polygon, dtype=float)
    q = np.asarray(point, dtype=float)
    a = poly
    b = np.roll(poly, -1, axis=0)
    edge = b - a
    rel = q[None] - a
    cross = edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]
    if np.all(cross >= -1e-12) or np.all(cross <= 1e-12):
        return 0.0
    length2 = np.einsum("ij,ij->i", edge, edge)
    t = np.clip(np.einsum("ij,ij->i", rel, edge) / np.where(length2 > 0, length2, 1.0), 0, 1)
    closest = a + t[:, None] * edge
    return float(np.min(np.linalg.norm(q[None] - closest, axis=1)))


def halfplane_segment(normal, offset: float, center, half_length: float) -> np.ndarray:
    r"""Two points `(2, 2)` [m/s] on the line $n \cdot v = c$, centred at the foot of `center`.

    The foot is the orthogonal projection of `center` on the line,
    $f = v_0 - (n \cdot v_0 - c)\, n$; the points are $f \pm L\, t$ with $t$ the normal
    turned by +90 degrees.
    """
    n = np.asarray(normal, dtype=float)
    v0 = np.asarray(center, dtype=float)
    foot = v0 - (n @ v0 - float(offset)) * n
    t = np.array([-n[1], n[0]])
    return np.stack([foot - half_length * t, foot + half_length * t])


def halfplane_shade(normal, offset: float, center, half_length: float, depth: float) -> np.ndarray:
    r"""Quad `(4, 2)` [m/s] on the forbidden side $n \cdot v > c$ of the OCA half-plane.

    The boundary segment of `halfplane_segment` and the same segment pushed `depth` [m/s]
    along $+n$; every point of the quad has $c \le n \cdot v \le c + \text{depth}$.
    """
    a, b = halfplane_segment(normal, offset, center, half_length)
    n = np.asarray(normal, dtype=float)
    return np.stack([a, b, b + depth * n, a + depth * n])


def later_steps(horizon: int, count: int = 3) -> np.ndarray:
    """Horizon steps kept for drawing: `0` and `count` steps spread evenly over `1..N-1`."""
    if horizon <= 1:
        return np.zeros(1, dtype=int)
    picks = np.unique(np.round(np.linspace(0, horizon - 1, count + 1)).astype(int))
    return picks


@dataclass(frozen=True)
class RobotOverlay:
    """What the overlays of one robot need from one control step (a compact `StepResult`).

    `M` sources (obstacles, then other robots) and `S` kept horizon steps `steps` (first 0).
    Quantities at the current state (`k = 0`): `p_rel (M, 2)` [m], `v_rel (M, 2)` [m/s],
    `escape (M, 2)` [m/s], `radius (M,)` [m], `inside (M,)`; the half-planes at the kept
    steps: `normals (S, M, 2)`, `offsets (S, M)` [m/s], `violation (S, M)` [m/s] (positive:
    the row's slack is active). `velocity` is the robot's world velocity now and
    `planned_velocity` that of predicted state 1 [m/s], the velocity the rows of step 0
    constrain.
    """

    sources: tuple[tuple[str, int], ...]
    steps: np.ndarray
    p_rel: np.ndarray
    v_rel: np.ndarray
    escape: np.ndarray
    radius: np.ndarray
    inside: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    violation: np.ndarray
    velocity: np.ndarray
    planned_velocity: np.ndarray
    status: str
    solver: str
    backend: str
    fallback: str
    solve_time: float
    build_time: float
    slack: float
    """Slack used over the horizon, summed over sources [m/s]."""
    slack_first: float
    """Slack of the first rows, those on the velocity about to be applied [m/s]."""

    @property
    def n_sources(self) -> int:
        """Number of sources `M`."""
        return len(self.sources)

    def source_velocity(self) -> np.ndarray:
        """`v_b = v_a - v_rel` `(M, 2)` [m/s]: each source's velocity at `k = 0`."""
        return self.velocity[None, :] - self.v_rel

    def active(self, tol: float = 1e-6) -> np.ndarray:
        """`(S, M)` whether the slack of a row is active (`violation > tol`)."""
        return self.violation > tol


def overlay_from_result(result, model, steps_count: int = 3) -> RobotOverlay:
    """Keep what `RobotOverlay` needs from a `vompc_edu.mpc.StepResult`."""
    hp = result.halfplanes
    used = int(hp.used)
    horizon = int(hp.normals.shape[0])
    steps = later_steps(horizon, steps_count)
    X = np.asarray(result.states, dtype=float)
    velocity = np.asarray(model.world_velocity(X[0]), dtype=float)
    planned = np.asarray(model.world_velocity(X[min(1, X.shape[0] - 1)]), dtype=float)
    return RobotOverlay(
        sources=tuple(hp.sources[:used]),
        steps=steps,
        p_rel=np.array(hp.relative_position[0, :used], dtype=float).reshape(used, 2),
        v_rel=np.array(hp.relative_velocity[0, :used], dtype=float).reshape(used, 2),
        escape=np.array(hp.escape[0, :used], dtype=float).reshape(used, 2),
        radius=np.array(hp.radius[:used], dtype=float),
        inside=np.array(hp.inside[0, :used], dtype=bool),
        normals=np.array(hp.normals[steps, :used], dtype=float).reshape(len(steps), used, 2),
        offsets=np.array(hp.offsets[steps, :used], dtype=float).reshape(len(steps), used),
        violation=np.array(hp.violation[steps, :used], dtype=float).reshape(len(steps), used),
        velocity=velocity,
        planned_velocity=planned,
        status=str(result.status),
        solver=str(result.solver),
        backend=str(result.backend),
        fallback=str(result.fallback),
        solve_time=float(result.solve_time),
        build_time=float(result.build_time),
        slack=float(np.sum(result.slack)) if np.size(result.slack) else 0.0,
        slack_first=_first_row_slack(result),
    )


def _first_row_slack(result) -> float:
    """Sum of the slack of the first rows [m/s].

    `StepResult.slack_first` where the library reports it, else the positive violation of
    the returned plan on the rows of step 0.
    """
    first = getattr(result, "slack_first", None)
    if first is not None:
        return float(np.sum(first)) if np.size(first) else 0.0
    hp = result.halfplanes
    used = int(hp.used)
    if used == 0:
        return 0.0
    return float(np.sum(np.maximum(hp.violation[0, :used], 0.0)))
