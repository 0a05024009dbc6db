"""Half-planes ``normal @ v <= offset``: the rows every velocity obstacle becomes.

A half-plane is kept with a unit ``normal`` [-] and an ``offset`` [m/s] (or [m] for a row
on positions): the same rows as ``G x <= h`` in qpsolvers. The OCA half-plane of eq. (13)
(`vompc_edu.geometry.oca_halfplane`) and the controller's rows (`vompc_edu.plans`) are of
this kind.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vompc_edu import checks
from vompc_edu.checks import InputError

__all__ = ["HalfPlane", "stack_halfplanes"]

FloatArray = NDArray[np.float64]

_UNIT_TOL = 1e-9
"""How far from 1 the norm of a given unit normal may be."""


def _vectors(value: ArrayLike, name: str) -> FloatArray:
    """``value`` as a finite float array ``(..., 2)``."""
    try:
        ndim = np.ndim(value)
    except ValueError:  # a ragged nested list: checks.array names the problem
        ndim = 1
    return checks.array(value, name, (None,) * (max(ndim, 1) - 1) + (2,), None)


def _unit(normal: ArrayLike, name: str = "normal") -> tuple[FloatArray, float]:
    """A finite non-zero 2-vector and its norm."""
    n = checks.vector(normal, name)
    norm = math.hypot(float(n[0]), float(n[1]))
    if norm == 0.0:
        raise InputError(name, "must be non-zero, got [0.0, 0.0]")
    return n, norm


@dataclass(frozen=True, eq=False)
class HalfPlane:
    """Closed half-plane ``{v : normal @ v <= offset}`` in velocity space [m/s].

    Parameters
    ----------
    normal : array_like, shape (2,)
        Unit normal pointing *out of* the allowed set (towards the forbidden side).
        The raw constructor refuses a normal whose norm differs from 1 by more than
        ``1e-9``; use ``from_normal_offset`` or ``from_point_normal`` to build
        one from a non-unit normal (they rescale the offset accordingly).
    offset : float
        Signed distance [m/s] of the boundary line from the origin along ``normal``.

    Notes
    -----
    The stored ``normal`` is a read-only copy, so a frozen half-plane is immutable.
    Equality is exact (same normal, same offset) and consistent with ``hash``; use
    ``isclose`` to compare computed half-planes.

    In the seed paper's notation, eq. (13) reads
    ``(v_{t+1} - (v_t + u)) . n_paper <= 0``: ``n_paper`` is this ``normal`` and
    ``offset = n_paper . (v_t + u)``.
    """

    normal: FloatArray
    offset: float

    def __post_init__(self) -> None:
        n, norm = _unit(self.normal)
        if abs(norm - 1.0) > _UNIT_TOL:
            raise InputError(
                "normal",
                f"must be a unit vector (|normal| = {norm!r}); "
                "use HalfPlane.from_normal_offset to normalise",
            )
        object.__setattr__(self, "normal", n)
        object.__setattr__(self, "offset", checks.number(self.offset, "offset"))

    # construction -------------------------------------------------------------------
    @classmethod
    def from_normal_offset(cls, normal: ArrayLike, offset: float) -> HalfPlane:
        """Build ``{v : normal @ v <= offset}`` for any non-zero ``normal``.

        The normal is divided by its norm and so is the offset, which leaves the set
        unchanged.
        """
        n, norm = _unit(normal)
        off = checks.number(offset, "offset")
        return cls(n / norm, off / norm)

    @classmethod
    def from_point_normal(cls, point: ArrayLike, normal: ArrayLike) -> HalfPlane:
        """Half-plane whose boundary passes through ``point`` with outward ``normal``.

        The set is ``{v : n_hat @ (v - point) <= 0}`` with ``n_hat = normal / |normal|``.
        """
        p = checks.vector(point, "point")
        n, norm = _unit(normal)
        n_hat = n / norm
        return cls(n_hat, float(n_hat @ p))

    # queries ------------------------------------------------------------------------
    def signed_violation(self, v: ArrayLike) -> float | FloatArray:
        """Return ``normal @ v - offset`` [m/s]: positive means ``v`` is outside.

        ``v`` has shape ``(2,)`` (returns a float) or ``(..., 2)`` (returns ``(...)``).
        For a unit normal this is the signed Euclidean distance to the boundary line.
        """
        arr = _vectors(v, "v")
        out = arr @ self.normal - self.offset
        return float(out) if out.ndim == 0 else out

    def contains(self, v: ArrayLike, tol: float = 1e-9) -> bool | NDArray[np.bool_]:
        """Return whether ``normal @ v <= offset + tol`` (batched like ``signed_violation``)."""
        out = np.asarray(self.signed_violation(v)) <= tol
        return bool(out) if out.ndim == 0 else out

    def boundary_point(self) -> FloatArray:
        """Return the point of the boundary line closest to the origin, ``offset * normal``."""
        return self.offset * self.normal

    def boundary_direction(self) -> FloatArray:
        """Return the unit direction of the boundary line: ``normal`` rotated by +90 deg.

        Walking along it, the allowed side is on the left (as in RVO2's ``Line``).
        """
        return np.array([-self.normal[1], self.normal[0]])

    def shifted(self, delta: ArrayLike) -> HalfPlane:
        """Return the half-plane translated by ``delta`` [m/s]: ``{v + delta : v in self}``."""
        d = checks.vector(delta, "delta")
        return HalfPlane(self.normal, self.offset + float(self.normal @ d))

    def isclose(self, other: HalfPlane, tol: float = 1e-9) -> bool:
        """Return whether normals and offsets agree to within ``tol``."""
        return bool(
            np.all(np.abs(self.normal - other.normal) <= tol)
            and abs(self.offset - other.offset) <= tol
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, HalfPlane):
            return NotImplemented
        return bool(np.array_equal(self.normal, other.normal)) and self.offset == other.offset

    def __hash__(self) -> int:
        return hash((float(self.normal[0]), float(self.normal[1]), self.offset))

    def __repr__(self) -> str:
        return (
            f"HalfPlane(normal=[{self.normal[0]:.6g}, {self.normal[1]:.6g}], "
            f"offset={self.offset:.6g})"
        )


def stack_halfplanes(halfplanes: Iterable[HalfPlane]) -> tuple[FloatArray, FloatArray]:
    """Stack half-planes into ``(G, h)`` with ``G`` of shape ``(m, 2)`` and ``h`` of ``(m,)``.

    Row ``k`` is ``G[k] @ v <= h[k]``; for ``m = 0`` the shapes are ``(0, 2)`` and ``(0,)``.
    """
    hps = list(halfplanes)
    for k, hp in enumerate(hps):
        if not isinstance(hp, HalfPlane):
            raise InputError(f"halfplanes[{k}]", f"must be a HalfPlane, got {checks.describe(hp)}")
    if not hps:
        return np.zeros((0, 2)), np.zeros(0)
    g = np.array([hp.normal for hp in hps], dtype=np.float64)
    h = np.array([hp.offset for hp in hps], dtype=np.float64)
    return g, h
