r"""Velocity-obstacle geometry: truncated VOs, escape vectors and OCA half-planes.

This module is the geometric core of the VO-MPC controller (section III-B of the seed
paper, eqs. 10-13). All quantities live in the 2-D world frame; positions are in [m],
velocities in [m/s], times in [s].

Conventions
-----------
* Relative quantities are "other minus self" for positions and "self minus other" for
  velocities: ``p_rel = p_b - p_a`` [m], ``v_rel = v_a - v_b`` [m/s].
* A half-plane (`vompc_edu.halfplane.HalfPlane`, re-exported here) is ``normal @ v <= offset``
  with a unit ``normal``: the same rows as
  ``G x <= h`` in qpsolvers.
* The truncated velocity obstacle of robot A induced by B over the horizon ``tau`` is
  (eqs. 10-11) $VO(\tau) = \{v : \exists t \in [0, \tau],\ t v \in D(p_{rel}, R)\}$ with
  the open disc $D(p, R) = \{q : |q - p| < R\}$ and $R = r_a + r_b$.

  For ``|p_rel| > R`` it is the cone with apex at the origin tangent to
  ``D(p_rel, R)``, cut off by the circle of centre ``p_rel / tau`` and radius
  ``R / tau``. It is open and convex.
* The escape vector ``u`` (eq. 12) is the smallest change of ``v_rel`` reaching the
  boundary of the VO; ``n`` is the *outward* unit normal of the boundary at
  ``v_rel + u``. As in RVO2, ``u`` is defined for ``v_rel`` inside the VO (``u`` points
  out, ``u . n >= 0``) and outside it (``u`` points back to the boundary,
  ``u . n <= 0``).
* The OCA half-plane (eq. 13) on robot A's next velocity ``v`` is RVO2's ORCA line
  through ``v_a + responsibility * u`` with allowed side
  ``(v - (v_a + responsibility * u)) . n >= 0``.

Vectorisation
-------------
The batched functions (``escape_vectors``, ``oca_rows``) broadcast over leading
axes ``(..., 2)``. Their core works on separate x and y component arrays with a few
dozen numpy calls and no Python loop, since for the few dozen rows of an MPC step the
per-call overhead dominates the cost. The scalar functions (``escape_vector``,
``oca_halfplane``) are thin wrappers over the same core.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vompc_edu import checks
from vompc_edu.checks import MAX_MAGNITUDE, MIN_SCALE, InputError
from vompc_edu.halfplane import HalfPlane, stack_halfplanes

__all__ = [
    "CASE_CUTOFF",
    "CASE_LEFT_LEG",
    "CASE_NAMES",
    "CASE_OVERLAP",
    "CASE_RIGHT_LEG",
    "MAX_MAGNITUDE",
    "MIN_SCALE",
    "Escape",
    "EscapeRows",
    "HalfPlane",
    "OCARows",
    "TruncatedVO",
    "escape_vector",
    "escape_vectors",
    "oca_halfplane",
    "oca_halfplanes",
    "oca_rows",
    "stack_halfplanes",
]

FloatArray = NDArray[np.float64]
_RowsT = TypeVar("_RowsT", bound=tuple)

#: Case code: ``v_rel + u`` lies on the cut-off arc of radius ``R / tau``.
CASE_CUTOFF = 0
#: Case code: ``v_rel + u`` lies on the left (counter-clockwise) leg.
CASE_LEFT_LEG = 1
#: Case code: ``v_rel + u`` lies on the right (clockwise) leg.
CASE_RIGHT_LEG = 2
#: Case code: the discs already overlap (``|p_rel| < R``); projection on the circle of
#: centre ``p_rel / dt`` and radius ``R / dt`` (RVO2's collision branch).
CASE_OVERLAP = 3
#: Names of the case codes, indexed by code.
CASE_NAMES: tuple[str, ...] = ("cutoff", "left_leg", "right_leg", "overlap")

# The accepted ranges are the package's (`vompc_edu.checks.BOUNDS`): every coordinate within
# ``MAX_MAGNITUDE``, ``radius``, ``tau`` and ``dt`` in ``[MIN_SCALE, MAX_MAGNITUDE]``, which
# keeps every squared term far from overflow and ``1 / tau``, ``1 / dt`` finite.

# Below this squared length [m^2/s^2] the direction of ``w`` is numerically meaningless
# and a deterministic fallback direction is used instead (see ``escape_vector``).
_TINY_SQ = 1e-200

_I8_CUTOFF = np.int8(CASE_CUTOFF)
_I8_LEFT = np.int8(CASE_LEFT_LEG)
_I8_RIGHT = np.int8(CASE_RIGHT_LEG)
_I8_OVERLAP = np.int8(CASE_OVERLAP)


# --------------------------------------------------------------------------------------
# Input checks, at the public entry points only (messages from `vompc_edu.checks`)
# --------------------------------------------------------------------------------------


def _vectors(value: ArrayLike, name: str, bound: str | None = "magnitude") -> FloatArray:
    """``value`` as a finite float array ``(..., 2)`` within ``BOUNDS[bound]``."""
    try:
        ndim = np.ndim(value)
    except ValueError:  # a ragged nested list: checks.array names the problem
        ndim = 1
    return checks.array(value, name, (None,) * (max(ndim, 1) - 1) + (2,), bound)


def _positive(value: float, name: str) -> float:
    """A length [m] or time [s] in ``[MIN_SCALE, MAX_MAGNITUDE]``."""
    return checks.number(value, name, "scale", positive=True)


def _scalars(value: ArrayLike, name: str, bound: str) -> FloatArray | float:
    """A number (returned as a float) or an array of them, each within ``BOUNDS[bound]``."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if not isinstance(value, list | tuple | np.ndarray):
        return checks.number(value, name, bound, positive=checks.BOUNDS[bound].low > 0)
    return checks.array(value, name, np.shape(value), bound)


def _tie(tie: ArrayLike) -> FloatArray | float:
    out = _scalars(tie, "tie", "magnitude")
    if not np.all(np.abs(out) == 1.0):
        raise InputError("tie", f"must be +1 or -1, got {checks.describe(tie)}")
    return out


def _check_broadcast(**shapes: tuple[int, ...]) -> None:
    """Raise naming the arguments when their leading shapes do not broadcast together."""
    try:
        np.broadcast_shapes(*shapes.values())
    except ValueError:
        shown = ", ".join(f"{name} {shape}" for name, shape in shapes.items())
        raise InputError(None, f"leading shapes must broadcast together, got {shown}") from None


# --------------------------------------------------------------------------------------
# Truncated velocity obstacle (eq. 11)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TruncatedVO:
    """Truncated velocity obstacle of eq. (11) in relative-velocity space [m/s].

    ``VO = {v : exists t in [0, tau], t v in D(p_rel, radius)}`` with ``D`` the open
    disc of eq. (10).

    Parameters
    ----------
    p_rel : array_like, shape (2,)
        Relative position ``p_b - p_a`` [m].
    radius : float
        Combined radius ``R = r_a + r_b`` [m], positive.
    tau : float
        Time horizon [s], positive.

    Notes
    -----
    If ``|p_rel| < R`` (``overlapping``) then ``t = 0`` already gives a collision, so
    the VO is the whole plane: it has no legs (``left_leg`` and ``right_leg`` are
    ``None``) and ``boundary`` is empty. For ``|p_rel| = R`` exactly the VO is the
    open half-plane ``{v : v . p_rel > 0}``; its legs are the two halves of the boundary
    line and the cut-off arc shrinks to the apex.
    """

    p_rel: FloatArray
    radius: float
    tau: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "p_rel", checks.vector(self.p_rel, "p_rel", "magnitude"))
        object.__setattr__(self, "radius", _positive(self.radius, "radius"))
        object.__setattr__(self, "tau", _positive(self.tau, "tau"))

    @classmethod
    def from_agents(
        cls, p_a: ArrayLike, p_b: ArrayLike, r_a: float, r_b: float, tau: float
    ) -> TruncatedVO:
        """VO of robot A (position ``p_a`` [m], radius ``r_a`` [m]) induced by B."""
        pa = checks.vector(p_a, "p_a", "magnitude")
        pb = checks.vector(p_b, "p_b", "magnitude")
        return cls(pb - pa, checks.number(r_a, "r_a") + checks.number(r_b, "r_b"), tau)

    # shape --------------------------------------------------------------------------
    @property
    def apex(self) -> FloatArray:
        """Apex of the cone: the origin of relative-velocity space [m/s]."""
        return np.zeros(2)

    @property
    def cutoff_center(self) -> FloatArray:
        """Centre ``p_rel / tau`` [m/s] of the cut-off circle."""
        return self.p_rel / self.tau

    @property
    def cutoff_radius(self) -> float:
        """Radius ``R / tau`` [m/s] of the cut-off circle."""
        return self.radius / self.tau

    @property
    def overlapping(self) -> bool:
        """Whether the discs already overlap, ``|p_rel| < R`` (then the VO is the plane)."""
        return bool(self.p_rel @ self.p_rel < self.radius * self.radius)

    def _legs(self) -> tuple[FloatArray, FloatArray] | None:
        dist2 = float(self.p_rel @ self.p_rel)
        r2 = self.radius * self.radius
        if dist2 < r2:
            return None
        leg = math.sqrt(dist2 - r2)
        px, py = float(self.p_rel[0]), float(self.p_rel[1])
        rr = self.radius
        left = np.array([px * leg - py * rr, px * rr + py * leg]) / dist2
        right = np.array([px * leg + py * rr, -px * rr + py * leg]) / dist2
        return left, right

    @property
    def left_leg(self) -> FloatArray | None:
        """Unit direction of the left leg, or ``None`` when ``overlapping``.

        "Left" is the counter-clockwise side seen from the apex looking along
        ``p_rel``: ``p_rel_hat`` rotated by ``+asin(R / |p_rel|)``.
        """
        legs = self._legs()
        return None if legs is None else legs[0]

    @property
    def right_leg(self) -> FloatArray | None:
        """Unit direction of the right leg (clockwise side), or ``None`` when overlapping."""
        legs = self._legs()
        return None if legs is None else legs[1]

    def tangent_points(self) -> tuple[FloatArray, FloatArray] | None:
        """Points [m/s] where the left and right legs touch the cut-off circle.

        They lie at distance ``sqrt(|p_rel|^2 - R^2) / tau`` from the apex; ``None``
        when ``overlapping``.
        """
        legs = self._legs()
        if legs is None:
            return None
        length = math.sqrt(max(float(self.p_rel @ self.p_rel) - self.radius**2, 0.0)) / self.tau
        return legs[0] * length, legs[1] * length

    # membership ---------------------------------------------------------------------
    def contains(self, v: ArrayLike) -> bool | NDArray[np.bool_]:
        """Return whether relative velocity ``v`` [m/s] lies in the (open) VO.

        Computed from the definition, independently of the escape-vector code: the
        closest approach of the segment ``{t v : t in [0, tau]}`` to ``p_rel`` is
        strictly less than ``R``. Accepts ``(2,)`` or batched ``(..., 2)``.
        """
        arr = _vectors(v, "v", None)
        vv = np.einsum("...i,...i->...", arr, arr)
        vp = arr @ self.p_rel
        safe = np.where(vv > 0.0, vv, 1.0)
        t = np.where(vv > 0.0, np.clip(vp / safe, 0.0, self.tau), 0.0)
        closest = t[..., None] * arr - self.p_rel
        d2 = np.einsum("...i,...i->...", closest, closest)
        out = d2 < self.radius * self.radius
        return bool(out) if out.ndim == 0 else out

    def boundary(self, n_points: int = 64, extent: float | None = None) -> FloatArray:
        """Polyline [m/s] of the VO boundary for drawing, shape ``(k, 2)``.

        The polyline runs from the far end of the left leg to its tangent point, along
        the cut-off arc (the side facing the apex) to the right tangent point, then out
        along the right leg. ``n_points`` points sample the arc; each leg contributes
        its two end points. Legs end at distance ``extent`` [m/s] from the apex (default:
        twice the farthest point of the cut-off circle). When ``overlapping`` the
        VO is the whole plane and the result is empty, shape ``(0, 2)``.
        """
        n_points = checks.integer(n_points, "n_points", minimum=2)
        legs = self._legs()
        tangents = self.tangent_points()
        if legs is None or tangents is None:
            return np.zeros((0, 2))
        left, right = legs
        center = self.cutoff_center
        rc = self.cutoff_radius
        far = 2.0 * (math.hypot(float(center[0]), float(center[1])) + rc)
        if extent is None:
            extent = far
        extent = checks.number(extent, "extent", positive=True)
        # Arc between the outward normals of the legs, passing through -p_rel_hat.
        beta = math.atan2(-float(self.p_rel[1]), -float(self.p_rel[0]))
        half = math.acos(min(1.0, self.radius / math.hypot(*self.p_rel)))
        ang = np.linspace(beta - half, beta + half, int(n_points))
        arc = center + rc * np.column_stack([np.cos(ang), np.sin(ang)])
        t_left, t_right = tangents
        start = left * max(extent, float(np.hypot(*t_left)))
        end = right * max(extent, float(np.hypot(*t_right)))
        return np.vstack([start, arc, end])

    def escape(self, v_rel: ArrayLike, dt: float) -> Escape:
        """Escape vector of ``v_rel`` [m/s] from this VO (see ``escape_vector``)."""
        return escape_vector(self.p_rel, v_rel, self.radius, self.tau, dt)


# --------------------------------------------------------------------------------------
# Escape vector (eq. 12): vectorised core
# --------------------------------------------------------------------------------------


class EscapeRows(NamedTuple):
    """Batched escape vectors (eq. 12), leading shape ``(...)``.

    Attributes
    ----------
    u : ndarray, shape (..., 2)
        Smallest change [m/s] taking ``v_rel`` to the VO boundary.
    outward : ndarray, shape (..., 2)
        Outward unit normal of the boundary at ``v_rel + u``.
    cases : ndarray of int8, shape (...)
        ``CASE_CUTOFF``, ``CASE_LEFT_LEG``, ``CASE_RIGHT_LEG`` or ``CASE_OVERLAP``.
    inside : ndarray of bool, shape (...)
        Whether ``v_rel`` lies in the (open) truncated VO.
    """

    u: FloatArray
    outward: FloatArray
    cases: NDArray[np.int8]
    inside: NDArray[np.bool_]


def _escape_core(px, py, vx, vy, radius, inv_tau: float, inv_dt: float, tie=1.0):
    """Escape vectors of eq. (12) on component arrays (see ``escape_vector``).

    ``px, py`` (relative position [m]) and ``vx, vy`` (relative velocity [m/s]) are
    float arrays of one shape ``S`` with ``ndim >= 1``; ``radius`` [m] is a float or an
    array of shape ``S``. Returns the outward normal ``(nx, ny)``, the signed depth
    ``sep = n . u`` [m/s] (so ``u = sep * n``), int8 case codes and the inside flags,
    each of shape ``S``. Selection between branches uses ``np.copyto(..., where=...)``,
    several times cheaper than ``np.where`` on small arrays. ``tie`` (+1 or -1, a float or
    an array of shape ``S``) is the sign of the x direction taken as the normal where the
    centres coincide and the relative velocity vanishes.
    """
    dist2 = px * px + py * py
    r2 = radius * radius
    overlap = dist2 < r2
    inv_t = np.where(overlap, inv_dt, inv_tau)
    # w: from the cut-off centre (p_rel / tau, or p_rel / dt when overlapping) to v_rel.
    wx = vx - inv_t * px
    wy = vy - inv_t * py
    w2 = wx * wx + wy * wy
    pv = px * vx + py * vy  # dot(p, v)
    det = px * vy - py * vx  # det(p, v) = det(p, w)
    pw = pv - inv_t * dist2  # dot(p, w)
    wlen = np.sqrt(w2)
    # RVO2's cut-off test, "p.w < 0 and (p.w)^2 > R^2 |w|^2", is p.w < -R |w|: w points
    # inside the cone of half-angle acos(R / |p|) around -p.
    circle = pw + radius * wlen < 0.0
    circle |= overlap

    # Circle branch: n = w / |w|, u = (R / t - |w|) n.
    sep_circle = radius * inv_t - wlen
    if w2.min() < _TINY_SQ:
        # v_rel at the cut-off centre: every boundary direction ties. Use -p_hat
        # (escape away from the obstacle), or tie * x when the centres coincide too.
        degenerate = w2 < _TINY_SQ
        safe = np.where(degenerate, 1.0, wlen)
        ncx = wx / safe
        ncy = wy / safe
        apart = dist2 >= _TINY_SQ
        pdist = np.where(apart, np.sqrt(dist2), 1.0)
        np.copyto(ncx, np.where(apart, -px / pdist, tie), where=degenerate)
        np.copyto(ncy, np.where(apart, -py / pdist, 0.0), where=degenerate)
    else:
        ncx = wx / wlen
        ncy = wy / wlen

    # Leg branch, only kept where not overlapping (dist2 > R^2); the maximum keeps the
    # discarded rows finite. With s = +1 (left, det > 0) or -1 (right), the leg
    # direction is d = p (leg + i s R) / |p|^2 in complex notation (RVO2's formula) and
    # the outward normal n = i s d = -p (R - i s leg) / |p|^2. Since u = (v.d) d - v is
    # orthogonal to d, sep = n . u = -(n . v) = (R (p.v) - s leg det(p, v)) / |p|^2.
    ds = np.maximum(dist2, r2)
    neg_inv_ds = -1.0 / ds
    leg = np.sqrt(ds - r2)
    left = det > 0.0
    s_leg = -leg
    np.copyto(s_leg, leg, where=left)
    s_leg *= neg_inv_ds  # -s leg / |p|^2
    r_inv = radius * neg_inv_ds  # -R / |p|^2
    nx = r_inv * px
    nx += s_leg * py
    ny = r_inv * py
    ny -= s_leg * px
    sep = s_leg * det
    sep -= r_inv * pv

    np.copyto(nx, ncx, where=circle)
    np.copyto(ny, ncy, where=circle)
    np.copyto(sep, sep_circle, where=circle)
    cases = np.subtract(_I8_RIGHT, left.view(np.int8))
    np.copyto(cases, _I8_CUTOFF, where=circle)
    np.copyto(cases, _I8_OVERLAP, where=overlap)
    # Overlapping discs make the VO the whole plane.
    inside = sep > 0.0
    inside |= overlap
    return nx, ny, sep, cases, inside


def _pair(x: FloatArray, y: FloatArray) -> FloatArray:
    """Pack two component arrays of shape ``S`` into one C-contiguous ``S + (2,)`` array."""
    out = np.empty((*x.shape, 2))
    out[..., 0] = x
    out[..., 1] = y
    return out


def _common_shape(
    comps: list[FloatArray], extras: list[FloatArray | float]
) -> tuple[list[FloatArray], list[FloatArray | float], tuple[int, ...]]:
    """Broadcast component arrays and array-valued extras to one shape of ``ndim >= 1``.

    Returns the broadcast components, the broadcast extras (floats stay floats) and the
    broadcast leading shape (``()`` for unbatched input, computed on a ``(1,)`` shape).
    """
    shape = comps[0].shape
    if any(c.shape != shape for c in comps) or any(type(e) is not float for e in extras):
        shape = np.broadcast_shapes(*(c.shape for c in comps), *(np.shape(e) for e in extras))
        comps = [np.broadcast_to(c, shape) for c in comps]
        extras = [e if type(e) is float else np.broadcast_to(e, shape) for e in extras]
    if shape == ():
        comps = [np.reshape(c, (1,)) for c in comps]
        extras = [e if type(e) is float else np.reshape(e, (1,)) for e in extras]
    return comps, extras, shape


def escape_vectors(
    p_rel: ArrayLike,
    v_rel: ArrayLike,
    radius: ArrayLike,
    tau: float,
    dt: float,
    *,
    validate: bool = True,
) -> EscapeRows:
    """Batched escape vectors of eq. (12), broadcasting over leading axes.

    Parameters
    ----------
    p_rel : array_like, shape (..., 2)
        Relative positions ``p_b - p_a`` [m].
    v_rel : array_like, shape (..., 2)
        Relative velocities ``v_a - v_b`` [m/s].
    radius : float or array_like, shape (...)
        Combined radii ``R = r_a + r_b`` [m], positive.
    tau : float
        VO time horizon [s], positive.
    dt : float
        Control time step [s], positive; used instead of ``tau`` when overlapping.
    validate : bool
        Check shapes, finiteness and ranges (default). A hot caller that already
        validated its inputs may pass ``False``.

    Returns
    -------
    EscapeRows
        See ``escape_vector`` for the math and the degenerate cases.
    """
    if validate:
        p, v = _vectors(p_rel, "p_rel"), _vectors(v_rel, "v_rel")
        radius = _scalars(radius, "radius", "scale")
        tau, dt = _positive(tau, "tau"), _positive(dt, "dt")
        _check_broadcast(p_rel=p.shape[:-1], v_rel=v.shape[:-1], radius=np.shape(radius))
    else:
        p, v = np.asarray(p_rel, dtype=np.float64), np.asarray(v_rel, dtype=np.float64)
        radius = _as_float_or_array(radius)
    (px, py, vx, vy), (r,), shape = _common_shape(
        [p[..., 0], p[..., 1], v[..., 0], v[..., 1]], [radius]
    )
    nx, ny, sep, cases, inside = _escape_core(px, py, vx, vy, r, 1.0 / tau, 1.0 / dt)
    outward = _pair(nx, ny)
    u = sep[..., None] * outward
    rows = EscapeRows(u, outward, cases, inside)
    return _drop_unit_axis(rows) if shape == () else rows


def _drop_unit_axis(rows: _RowsT) -> _RowsT:
    """Drop the leading length-1 axis used to compute unbatched input."""
    return type(rows)(*(a[0] for a in rows))


def _as_float_or_array(x: ArrayLike) -> FloatArray | float:
    """Return a Python float for scalars, else a float64 array (no checks)."""
    if isinstance(x, float | int):
        return float(x)
    arr = np.asarray(x, dtype=np.float64)
    return float(arr) if arr.ndim == 0 else arr


@dataclass(frozen=True, eq=False)
class Escape:
    """Escape vector of one relative velocity (eq. 12).

    Attributes
    ----------
    u : ndarray, shape (2,)
        Smallest change [m/s] taking ``v_rel`` to the VO boundary (read-only).
    normal : ndarray, shape (2,)
        *Outward* unit normal of the VO boundary at ``v_rel + u`` (read-only): RVO2's
        ``n``, the opposite of the seed paper's ``n`` in eq. (13).
    case : str
        One of ``"cutoff"``, ``"left_leg"``, ``"right_leg"``, ``"overlap"``.
    inside : bool
        Whether ``v_rel`` lies in the (open) truncated VO.
    """

    u: FloatArray
    normal: FloatArray
    case: str
    inside: bool

    def __post_init__(self) -> None:
        object.__setattr__(self, "u", checks.vector(self.u, "u"))
        object.__setattr__(self, "normal", checks.vector(self.normal, "normal"))
        checks.choice(self.case, "case", CASE_NAMES)
        object.__setattr__(self, "inside", bool(self.inside))

    @property
    def depth(self) -> float:
        """Signed distance ``u . normal`` [m/s] of ``v_rel`` to the boundary (> 0 inside)."""
        return float(self.u @ self.normal)


def escape_vector(
    p_rel: ArrayLike, v_rel: ArrayLike, radius: float, tau: float, dt: float
) -> Escape:
    """Escape vector ``u`` of eq. (12) and the outward boundary normal, as in RVO2.

    ``u = argmin_{b in dVO} |b - v_rel| - v_rel``: the smallest change taking
    ``v_rel = v_a - v_b`` [m/s] to the boundary of the truncated VO of eq. (11), whether
    ``v_rel`` is inside (``u`` points out) or outside (``u`` points back). The algorithm
    is RVO2's (``Agent::computeNewVelocity``), with ``R = radius`` [m]:

    * Not overlapping (``|p_rel| >= R``): ``w = v_rel - p_rel / tau``.
      If ``w . p_rel < 0`` and ``(w . p_rel)^2 > R^2 |w|^2`` the nearest boundary point is
      on the cut-off arc: ``n = w / |w|``, ``u = (R / tau - |w|) n`` (case ``"cutoff"``).
      Otherwise it is on the leg on the side of ``det(p_rel, w)``: the left leg if
      ``det > 0``, else the right leg, with unit direction ``d`` and
      ``u = (v_rel . d) d - v_rel``; ``n`` is ``d`` rotated +90 deg (left) or -90 deg
      (right). This partition is exact: ``v_rel + u`` is the nearest boundary point.
    * Overlapping (``|p_rel| < R``): the VO is the whole plane, so RVO2 instead
      escapes the disc of the next time step: ``w = v_rel - p_rel / dt``,
      ``n = w / |w|``, ``u = (R / dt - |w|) n`` (case ``"overlap"``).

    At exact tangency (``|p_rel| = R``) RVO2 takes the overlap branch; here the discs
    touch without overlapping (the open disc of eq. 10 excludes ``t = 0``), the VO is
    the open half-plane ``v . p_rel > 0`` and the leg formulas above give exactly its
    boundary line (``leg = 0``), so the leg branch is kept.

    Degenerate cases (all finite, with unit normals):

    * ``w = 0`` without overlap (``v_rel`` at the cut-off centre): the arc and both legs
      are all at distance ``R / tau``; RVO2's strict ``det > 0`` test picks the right
      leg, and so does this function.
    * ``w = 0`` with overlap (``v_rel = p_rel / dt``): ``n = -p_rel / |p_rel|`` (escape
      away from the obstacle); if also ``p_rel = 0`` (hence ``v_rel = 0``), ``n = +x``.
      RVO2 divides by zero here. ``|w|^2 < 1e-200`` counts as ``w = 0``.
    * Coincident centres with ``v_rel != 0``: ``n = v_rel / |v_rel|``.

    Parameters
    ----------
    p_rel : array_like, shape (2,)
        Relative position ``p_b - p_a`` [m].
    v_rel : array_like, shape (2,)
        Relative velocity ``v_a - v_b`` [m/s].
    radius : float
        Combined radius ``r_a + r_b`` [m], positive.
    tau : float
        VO time horizon [s], positive.
    dt : float
        Time step [s], positive, used when overlapping.

    Returns
    -------
    Escape
    """
    rows = escape_vectors(
        checks.array(p_rel, "p_rel", (2,)),
        checks.array(v_rel, "v_rel", (2,)),
        _positive(radius, "radius"),
        _positive(tau, "tau"),
        _positive(dt, "dt"),
        validate=False,
    )
    return Escape(rows.u, rows.outward, CASE_NAMES[int(rows.cases)], bool(rows.inside))


# --------------------------------------------------------------------------------------
# OCA half-planes (eq. 13)
# --------------------------------------------------------------------------------------


class OCARows(NamedTuple):
    """Batched OCA constraint rows ``normals @ v <= offsets`` (eq. 13), leading shape ``(...)``.

    Attributes
    ----------
    normals : ndarray, shape (..., 2)
        Unit normals of the rows (``-outward``; the seed paper's ``n`` in eq. 13).
    offsets : ndarray, shape (...)
        Right-hand sides [m/s].
    u : ndarray, shape (..., 2)
        Escape vectors of eq. (12) [m/s].
    outward : ndarray, shape (..., 2)
        Outward unit normals of the VO boundary (RVO2's ``n``).
    cases : ndarray of int8, shape (...)
        Case codes, see ``CASE_NAMES``.
    inside : ndarray of bool, shape (...)
        Whether ``v_a - v_b`` lies in the truncated VO.
    """

    normals: FloatArray
    offsets: FloatArray
    u: FloatArray
    outward: FloatArray
    cases: NDArray[np.int8]
    inside: NDArray[np.bool_]

    def stacked(self) -> tuple[FloatArray, FloatArray]:
        """Return ``(G, h)`` with shapes ``(m, 2)`` and ``(m,)``, rows in C order."""
        return self.normals.reshape(-1, 2), self.offsets.reshape(-1)


def oca_rows(
    p_a: ArrayLike,
    v_a: ArrayLike,
    p_b: ArrayLike,
    v_b: ArrayLike,
    radius: ArrayLike,
    tau: float,
    dt: float,
    responsibility: ArrayLike = 1.0,
    *,
    tie: ArrayLike = 1.0,
    validate: bool = True,
) -> OCARows:
    """Batched OCA half-planes of eq. (13) on robot A's next velocity.

    Broadcasts ``p_a``, ``v_a``, ``p_b``, ``v_b`` (each ``(..., 2)``) over their leading
    axes, and ``radius``, ``responsibility`` (scalars or ``(...)`` arrays) against them;
    ``tau`` and ``dt`` are scalars. This is the call the MPC makes on the whole
    horizon x obstacles grid at once. See ``oca_halfplane`` for the math.

    Parameters
    ----------
    p_a, v_a : array_like, shape (..., 2)
        Position [m] and current velocity [m/s] of robot A.
    p_b, v_b : array_like, shape (..., 2)
        Position [m] and velocity [m/s] of obstacle B.
    radius : float or array_like, shape (...)
        Combined radius ``r_a + r_b`` [m], positive.
    tau : float
        VO time horizon [s], positive.
    dt : float
        Time step [s], positive (used when the discs overlap).
    responsibility : float or array_like, shape (...)
        Share of the escape vector A takes, in ``(0, 1]``: 1 for a non-cooperative
        obstacle (the paper), 0.5 for a reciprocal robot (ORCA).
    tie : float or array_like, shape (...)
        +1 or -1: the sign of the x direction taken as the normal when the centres
        coincide and the relative velocity is zero, where every direction is equally
        short. Give the two robots of a pair opposite signs, so their reciprocal rows push
        them apart instead of the same way.
    validate : bool
        Check shapes, finiteness and ranges (default). Pass ``False`` only for inputs
        already validated by the caller.

    Returns
    -------
    OCARows
    """
    if validate:
        pa, va = _vectors(p_a, "p_a"), _vectors(v_a, "v_a")
        pb, vb = _vectors(p_b, "p_b"), _vectors(v_b, "v_b")
        radius = _scalars(radius, "radius", "scale")
        responsibility = _scalars(responsibility, "responsibility", "responsibility")
        tie = _tie(tie)
        tau, dt = _positive(tau, "tau"), _positive(dt, "dt")
        _check_broadcast(
            p_a=pa.shape[:-1],
            v_a=va.shape[:-1],
            p_b=pb.shape[:-1],
            v_b=vb.shape[:-1],
            radius=np.shape(radius),
            responsibility=np.shape(responsibility),
            tie=np.shape(tie),
        )
    else:
        pa, va = np.asarray(p_a, dtype=np.float64), np.asarray(v_a, dtype=np.float64)
        pb, vb = np.asarray(p_b, dtype=np.float64), np.asarray(v_b, dtype=np.float64)
        radius = _as_float_or_array(radius)
        responsibility = _as_float_or_array(responsibility)
        tie = _as_float_or_array(tie)
    (px, py, vx, vy), (r, resp, tie), shape = _common_shape(
        [
            pb[..., 0] - pa[..., 0],
            pb[..., 1] - pa[..., 1],
            va[..., 0] - vb[..., 0],
            va[..., 1] - vb[..., 1],
        ],
        [radius, responsibility, tie],
    )
    nx, ny, sep, cases, inside = _escape_core(px, py, vx, vy, r, 1.0 / tau, 1.0 / dt, tie)
    # Allowed: n . (v - (v_a + resp u)) >= 0  <=>  (-n) . v <= -(n . v_a + resp n . u),
    # and n . u = sep.
    offsets = nx * va[..., 0]
    offsets += ny * va[..., 1]
    offsets += resp * sep
    np.negative(offsets, out=offsets)
    outward = _pair(nx, ny)
    rows = OCARows(-outward, offsets, sep[..., None] * outward, outward, cases, inside)
    return _drop_unit_axis(rows) if shape == () else rows


_AGENTS = ("p_a", "v_a", "p_b", "v_b")


def oca_halfplane(
    p_a: ArrayLike,
    v_a: ArrayLike,
    p_b: ArrayLike,
    v_b: ArrayLike,
    radius: float,
    tau: float,
    dt: float,
    responsibility: float = 1.0,
) -> HalfPlane:
    r"""OCA half-plane of eq. (13): the constraint on robot A's next velocity ``v``.

    With ``(u, n)`` the escape vector and outward normal of ``v_rel = v_a - v_b`` from
    the truncated VO of ``p_rel = p_b - p_a`` (``escape_vector``), the allowed set is
    RVO2's ORCA half-plane through ``v_a + responsibility * u``,
    $(v - (v_a + r u)) \cdot n \ge 0$, returned in the ``normal @ v <= offset`` convention
    as ``normal = -n``, ``offset = -n . (v_a + responsibility * u)``.

    Sign mapping to the seed paper: eq. (13) writes
    ``(v_{t+1} - (v_t + u)) . n_paper <= 0``, so the paper's ``n_paper`` points *into*
    the VO and equals ``normal`` here (RVO2's ``n`` is ``-normal``); the paper's
    responsibility is 1. With ``responsibility = 1`` and no overlap the allowed set
    excludes the whole VO shifted by ``v_b``: every allowed velocity is collision-free
    for ``tau`` against B moving at constant ``v_b``. With ``responsibility = 0.5`` the
    half-plane is RVO2's ORCA line (RVO2's ``Line`` has ``direction = (n_y, -n_x)``,
    ``point = v_a + 0.5 u``; allowed side on the left of ``direction``).

    Parameters
    ----------
    p_a, v_a : array_like, shape (2,)
        Position [m] and current velocity [m/s] of robot A.
    p_b, v_b : array_like, shape (2,)
        Position [m] and velocity [m/s] of obstacle B.
    radius : float
        Combined radius ``r_a + r_b`` [m], positive.
    tau : float
        VO time horizon [s], positive.
    dt : float
        Time step [s], positive (used when the discs overlap, see ``escape_vector``).
    responsibility : float
        Share of ``u`` taken by A, in ``(0, 1]``.

    Returns
    -------
    HalfPlane
    """
    agents = zip(_AGENTS, (p_a, v_a, p_b, v_b), strict=True)
    pa, va, pb, vb = (checks.array(val, name, (2,)) for name, val in agents)
    rows = oca_rows(
        pa,
        va,
        pb,
        vb,
        _positive(radius, "radius"),
        _positive(tau, "tau"),
        _positive(dt, "dt"),
        checks.number(responsibility, "responsibility", "responsibility", positive=True),
        validate=False,
    )
    return HalfPlane(rows.normals, float(rows.offsets))


def oca_halfplanes(
    p_a: ArrayLike,
    v_a: ArrayLike,
    p_b: ArrayLike,
    v_b: ArrayLike,
    radius: ArrayLike,
    tau: float,
    dt: float,
    responsibility: ArrayLike = 1.0,
) -> list[HalfPlane]:
    """``oca_rows`` as a list of ``HalfPlane`` (rows in C order), e.g. for drawing."""
    g, h = oca_rows(p_a, v_a, p_b, v_b, radius, tau, dt, responsibility).stacked()
    return [HalfPlane(gk, float(hk)) for gk, hk in zip(g, h, strict=True)]
