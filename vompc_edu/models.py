r"""Robot models: the ASR's 3-DOF horizontal dynamics and a double integrator.

Every model shares one interface (:class:`RobotModel`): continuous dynamics
``xdot = f(x, u)`` with analytic Jacobians, an RK4 discretisation with zero-order-hold
input, the exact Jacobians of that discrete map, and the affine model
``x_next ~= A x + B u + c`` that the MPC uses for successive linearisation of eq. (7)
around the previous plan. All functions broadcast over leading batch axes: ``x`` is
``(..., nx)`` and ``u`` is ``(..., nu)``.

The ASR model (eqs. 1-3)
------------------------
State ``x = (px, py, psi, u, v, r)``: world position [m], heading [rad], body-frame
surge and sway velocity [m/s] and yaw rate [rad/s]. Input ``tau = (tau_u, tau_v, tau_r)``
[N, N, N m] in the body frame. With ``eta = (px, py, psi)`` and ``nu = (u, v, r)``:

.. math::

    \dot\eta = J(\psi)\,\nu, \qquad
    J(\psi) = \begin{bmatrix} \cos\psi & -\sin\psi & 0 \\
                              \sin\psi & \cos\psi & 0 \\ 0 & 0 & 1 \end{bmatrix}

    M \dot\nu + C(\nu)\nu + D(\nu)\nu = \tau

with ``M = M_RB + M_A = diag(m11, m22, m33)`` (rigid body plus added mass),
Fossen's skew-symmetric Coriolis-centripetal matrix for a body with its centre of
gravity at the origin

.. math::

    C(\nu) = C_{RB}(\nu) + C_A(\nu) = \begin{bmatrix} 0 & 0 & -m_{22} v \\
        0 & 0 & m_{11} u \\ m_{22} v & -m_{11} u & 0 \end{bmatrix}

and ``D(nu) = D_lin + D_quad diag(|nu_h|, |nu_h|, |r|)`` with the horizontal speed
``|nu_h| = sqrt(u^2 + v^2)``: a sphere's drag opposes its velocity with a magnitude set by
its speed, whatever the direction of travel relative to its body axes (a per-axis
``|u| u, |v| v`` drag would make moving diagonally cheaper, which no sphere does). The
restoring term ``g`` of eq. (2) is zero (neutral buoyancy). Written out, ``f`` of eq. (3) is::

    px'  = cos(psi) u - sin(psi) v
    py'  = sin(psi) u + cos(psi) v
    psi' = r
    u'   = ( tau_u + m22 v r - (Xu + Xuu |nu_h|) u ) / m11
    v'   = ( tau_v - m11 u r - (Yv + Yvv |nu_h|) v ) / m22
    r'   = ( tau_r - (m22 - m11) u v - (Nr + Nrr |r|) r ) / m33

Mapping to the paper: its eq. (1) writes ``eta_dot = v`` with ``eta = (x, y)`` and
``v = (u, v)``, i.e. the kinematics without the rotation ``J(psi)``. That is the special
case ``psi = 0`` (body axes aligned with the world axes); we keep the heading so that
body-frame thrust and damping act correctly when the robot turns. Because ``C`` is
skew-symmetric, ``nu^T C nu = 0``: the kinetic energy ``T = 1/2 nu^T M nu`` changes only
through damping and input, ``dT/dt = nu^T tau - nu^T D(nu) nu``. For a sphere
(``m11 = m22``) the Coriolis terms exactly cancel the turning of the body frame: the
world velocity ``w = R(psi) (u, v)`` obeys
``w' = (R(psi) (tau_u, tau_v) - (Xu + Xuu |w|) w) / m11`` (isotropic drag, equal
surge and sway coefficients) whatever the yaw rate, and thrust acts along both body
axes, so every world direction can be driven at any heading; only the orientation of the
box ``|tau_u|, |tau_v| <= 4.2 N`` depends on ``psi``. The heading is free, which is why
the MPC only damps the yaw rate (:meth:`RobotModel.stage_regularisation`).

Hot path
--------
For both models every entry of ``f`` and of ``[A_c | B_c]`` is a linear combination of a
few monomials ``phi(x, u)`` (``cos psi * u``, ``|nu_h| u``, ``v r``, ...). The RK4 kernel keeps
``phi`` for a whole batch in one feature buffer (one row per monomial), refreshes it with
a handful of in-place ufunc calls per RK4 stage, and gets ``f`` and ``[A_c | B_c]`` for the
whole batch from one matrix product with a constant weight matrix built from the
parameters. The readable :meth:`RobotModel.f` and :meth:`RobotModel.jacobians` implement the
same equations directly and serve as the reference in the tests. For a single state
(the simulator's step, :meth:`RobotModel.rollout`) the ASR integrates on plain Python
floats instead, which is several times faster than numpy on arrays of six numbers.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "MODELS",
    "WATER_DENSITY",
    "ASRModel",
    "ASRParams",
    "DoubleIntegrator",
    "RobotModel",
    "make_model",
]

FloatArray = NDArray[np.float64]

WATER_DENSITY = 1000.0
"""Density of (fresh) water [kg/m^3]."""

# Classical RK4: stage points x + (h/2) k1, x + (h/2) k2, x + h k3 and the update
# x + h (k1 + 2 k2 + 2 k3 + k4) / 6. The kernel scales stage i's output by
# _RK4_STAGE_SCALE[i] * h, so the update weights relative to the scaled outputs are
# (1/6) / (1/2), (2/6) / (1/2), (2/6) / 1, (1/6) / 1.
_RK4_STAGE_SCALE = (0.5, 0.5, 1.0, 1.0)
_RK4_FINAL = np.array([1.0 / 3.0, 2.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0])


# --------------------------------------------------------------------------------------
# argument checks
# --------------------------------------------------------------------------------------
def _as_float_array(value: ArrayLike, name: str) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers, got {value!r}") from exc
    return arr


def _check_finite_array(arr: FloatArray, name: str) -> None:
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got non-finite entries in {arr!r}")


def _check_number(name: str, value: Any, *, minimum: str = "any") -> float:
    """Return ``value`` as float after checking it is a finite real number.

    ``minimum`` is ``"positive"``, ``"non-negative"`` or ``"any"``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    val = float(value)
    if not math.isfinite(val):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if minimum == "positive" and val <= 0.0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if minimum == "non-negative" and val < 0.0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return val


def _check_dt(dt: Any) -> float:
    return _check_number("dt", dt, minimum="positive")


def _check_bound(value: Any, size: int, name: str = "input_bound") -> tuple[float, ...]:
    """Input bound: a positive finite scalar (same for every input) or ``size`` of them."""
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return (_check_number(name, value, minimum="positive"),) * size
    try:
        items = list(value)
    except TypeError as exc:
        raise ValueError(f"{name} must be a number or {size} numbers, got {value!r}") from exc
    if len(items) != size:
        raise ValueError(f"{name} must have {size} entries, got {len(items)}: {value!r}")
    return tuple(_check_number(f"{name}[{i}]", v, minimum="positive") for i, v in enumerate(items))


def _check_substeps(substeps: Any) -> int:
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    return int(substeps)


# --------------------------------------------------------------------------------------
# base class
# --------------------------------------------------------------------------------------
class RobotModel(ABC):
    """Common interface of the robot models; RK4 and its exact Jacobians live here.

    Subclasses define the continuous dynamics ``xdot = f(x, u)`` (:meth:`f`), its analytic
    Jacobians (:meth:`jacobians`), the world-frame read-outs, and a feature representation
    for the hot path (see the module docstring): ``phi(x, u)`` rows in a buffer ``Z`` of
    shape ``(n_features, batch)`` whose first ``nx`` rows are the state, next ``nu`` rows the
    input and next row the constant 1, and weight matrices with
    ``f = Z^T W_f`` and ``vec([A_c | B_c]) = Z^T W_ab``.

    Attributes
    ----------
    name : str
        Registry name (lower case), as accepted by :func:`make_model`.
    nx, nu : int
        Number of states and inputs.
    state_names, input_names : tuple of str
        Names of the state and input components, in order.
    input_bound : ndarray, shape (nu,)
        Symmetric input bound, ``|u_i| <= input_bound[i]`` [N or N m].
    substeps : int
        Default number of RK4 sub-steps per call of :meth:`step` and friends.
    """

    name: ClassVar[str]
    nx: ClassVar[int]
    nu: ClassVar[int]
    state_names: ClassVar[tuple[str, ...]]
    input_names: ClassVar[tuple[str, ...]]
    input_bound: FloatArray
    substeps: int

    # optional single-state RK4 on Python floats (faster than numpy for one state)
    _scalar_step: Callable[[list[float], list[float], float, int], tuple[float, ...]] | None = None

    # hot-path feature representation, set by subclasses
    _n_features: int
    _weights_f: FloatArray  # (n_features, nx)
    _weights_all: FloatArray  # (n_features, nx + nx * (nx + nu))

    # ---------------------------------------------------------------- continuous model
    @abstractmethod
    def f(self, x: ArrayLike, u: ArrayLike, *, check: bool = True) -> FloatArray:
        """Continuous dynamics ``xdot = f(x, u)``, shape ``(..., nx)``."""

    @abstractmethod
    def jacobians(
        self, x: ArrayLike, u: ArrayLike, *, check: bool = True
    ) -> tuple[FloatArray, FloatArray]:
        """Analytic ``A_c = df/dx`` ``(..., nx, nx)`` and ``B_c = df/du`` ``(..., nx, nu)``."""

    @abstractmethod
    def kinetic_energy(self, x: ArrayLike) -> FloatArray:
        """Kinetic energy [J], shape ``(...)``."""

    # ------------------------------------------------------------------- read-outs
    def position(self, x: ArrayLike) -> FloatArray:
        """World position ``(px, py)`` [m], shape ``(..., 2)``."""
        return self.validate_state(x)[..., :2].copy()

    @abstractmethod
    def heading(self, x: ArrayLike) -> FloatArray:
        """Heading ``psi`` [rad], shape ``(...)`` (zero for models without heading)."""

    @abstractmethod
    def world_velocity(self, x: ArrayLike, *, check: bool = True) -> FloatArray:
        """World-frame velocity [m/s], shape ``(..., 2)``; the OCA rows constrain it."""

    @abstractmethod
    def world_velocity_jacobian(self, x: ArrayLike, *, check: bool = True) -> FloatArray:
        """Jacobian of :meth:`world_velocity` with respect to ``x``, shape ``(..., 2, nx)``."""

    @abstractmethod
    def make_state(
        self, position: ArrayLike, velocity: ArrayLike = (0.0, 0.0), heading: ArrayLike = 0.0
    ) -> FloatArray:
        """Build a state ``(..., nx)`` from world position [m], velocity [m/s], heading [rad]."""

    @abstractmethod
    def brake_input(self, x: ArrayLike, time_constant: float = 0.5) -> FloatArray:
        """Return an input that decelerates the robot, within the input bounds."""

    @abstractmethod
    def max_speed(self) -> float:
        """Steady-state top world speed [m/s] (see the subclasses)."""

    @abstractmethod
    def fastest_rate(self) -> float:
        """Largest rate [1/s] of the velocity dynamics over the reachable envelope."""

    def min_substeps(self, dt: float, margin: float = 2.0) -> int:
        """Fewest RK4 sub-steps for period ``dt`` [s] with ``h * fastest_rate() <= margin``.

        RK4 is stable for ``h lambda`` up to 2.78 on the negative real axis and 2.83 on
        the imaginary axis; beyond that it diverges or, worse, settles on a wrong steady
        state. The default margin of 2 leaves room for the linearisation's own errors.
        """
        dt = _check_dt(dt)
        margin = _check_number("margin", margin, minimum="positive")
        return max(1, math.ceil(dt * self.fastest_rate() / margin - 1e-12))

    @abstractmethod
    def stage_regularisation(self) -> FloatArray:
        """Diagonal weights ``(nx,)`` of states to damp that have no reference."""

    @abstractmethod
    def params_dict(self) -> dict[str, Any]:
        """Keyword arguments that rebuild this model through :func:`make_model`."""

    # ------------------------------------------------------------------- validation
    def validate_state(self, x: ArrayLike, name: str = "x") -> FloatArray:
        """Return ``x`` as a float array of shape ``(..., nx)``; raise ``ValueError`` if not.

        Raises
        ------
        ValueError
            If the last axis is not ``nx`` long or any entry is not finite; the message
            names ``name``.
        """
        arr = _as_float_array(x, name)
        if arr.ndim == 0 or arr.shape[-1] != self.nx:
            names = ", ".join(self.state_names)
            raise ValueError(
                f"{name} must have shape (..., {self.nx}) with components ({names}), "
                f"got shape {arr.shape}"
            )
        _check_finite_array(arr, name)
        return arr

    def validate_input(self, u: ArrayLike, name: str = "u") -> FloatArray:
        """Return ``u`` as a float array of shape ``(..., nu)``; raise ``ValueError`` if not."""
        arr = _as_float_array(u, name)
        if arr.ndim == 0 or arr.shape[-1] != self.nu:
            names = ", ".join(self.input_names)
            raise ValueError(
                f"{name} must have shape (..., {self.nu}) with components ({names}), "
                f"got shape {arr.shape}"
            )
        _check_finite_array(arr, name)
        return arr

    def clip_input(self, u: ArrayLike) -> FloatArray:
        """Clip ``u`` component-wise into ``[-input_bound, input_bound]``."""
        arr = self.validate_input(u)
        return np.clip(arr, -self.input_bound, self.input_bound)

    def _resolve_substeps(self, substeps: int | None) -> int:
        return self.substeps if substeps is None else _check_substeps(substeps)

    # ------------------------------------------------------------------- hot path
    def _set_features(self, n_features: int, weights_f: FloatArray, weights_ab: FloatArray) -> None:
        """Install the hot-path weights: ``f = Z^T W_f`` and ``vec([A_c | B_c]) = Z^T W_ab``."""
        self._n_features = n_features
        self._weights_f = weights_f
        self._weights_all = np.concatenate((weights_f, weights_ab), axis=1)
        self._weight_cache: dict[tuple[float, bool], tuple[FloatArray, ...]] = {}
        self._eye_aug = np.eye(self.nx + self.nu)

    def _feature_filler(self, z: FloatArray) -> Callable[[], None]:
        """Return a function that refreshes the derived feature rows of ``z`` in place.

        Rows ``0..nx-1`` (state), ``nx..nx+nu-1`` (input) and ``nx+nu`` (one) are written
        by the caller; the default model has no derived features.
        """
        return _noop

    def _scaled_weights(self, h: float, jac: bool) -> tuple[FloatArray, ...]:
        """Feature weights of the four RK4 stages, pre-multiplied by ``(h/2, h/2, h, h)``.

        Stage ``i`` then yields ``a_{i+1} h k_i`` and ``a_{i+1} h K_i`` directly, the
        increments of the next stage point and its sensitivity.
        """
        key = (h, jac)
        cached = self._weight_cache.get(key)
        if cached is None:
            w = self._weights_all if jac else self._weights_f
            cached = tuple(w * (s * h) for s in _RK4_STAGE_SCALE)
            if len(self._weight_cache) > 16:
                self._weight_cache.clear()
            self._weight_cache[key] = cached
        return cached

    def _integrate(
        self, x: FloatArray, u: FloatArray, dt: float, n: int, jac: bool
    ) -> tuple[FloatArray, FloatArray | None]:
        """RK4 with ``n`` equal sub-steps; optionally the sensitivity ``d x_next / d(x, u)``.

        Works on flattened batches in a structure-of-arrays feature buffer. With
        ``jac``, the sensitivity ``S = [dx/dx0 | dx/du]`` (``nx x (nx+nu)``, stored as the
        top of a square ``(nx+nu)`` matrix whose bottom is ``[0 | I]``) follows the chain
        rule through every stage: for stage point ``X_i = x + a_i h k_{i-1}`` it is
        ``S_i = S + a_i h K_{i-1}``, and ``K_i = [A_c | B_c](X_i) @ [[S_i], [0, I]]``; at the
        end of a sub-step ``x += h sum_i w_i k_i`` and ``S += h sum_i w_i K_i``.
        """
        nx, nu = self.nx, self.nu
        nz = nx + nu
        batch = x.shape[:-1]
        if u.shape[:-1] != batch:
            batch = np.broadcast_shapes(batch, u.shape[:-1])
            x = np.broadcast_to(x, (*batch, nx))
            u = np.broadcast_to(u, (*batch, nu))
        m = math.prod(batch)
        z = np.empty((self._n_features, m))
        z[nx:nz] = u.reshape(m, nu).T
        z[nz] = 1.0
        xr = x.reshape(m, nx).T.copy()  # (nx, m): state at the start of the sub-step
        fill = self._feature_filler(z)
        zs = z[:nx]
        zt = z.T
        w0, w1, w2, w3 = self._scaled_weights(dt / n, jac)
        add, matmul, copyto = np.add, np.matmul, np.copyto
        final = _RK4_FINAL

        if not jac:
            kb = np.empty((4, m, nx))
            k0, k1, k2, k3 = kb
            kflat = kb.reshape(4, -1)
            for _ in range(n):
                copyto(zs, xr)
                fill()
                matmul(zt, w0, out=k0)
                add(k0.T, xr, out=zs)
                fill()
                matmul(zt, w1, out=k1)
                add(k1.T, xr, out=zs)
                fill()
                matmul(zt, w2, out=k2)
                add(k2.T, xr, out=zs)
                fill()
                matmul(zt, w3, out=k3)
                xr += (final @ kflat).reshape(m, nx).T
            return xr.T.reshape(*batch, nx), None

        nout = w0.shape[1]
        ob = np.empty((4, m, nout))  # per stage: scaled (k_i, [A_c | B_c]_i)
        oflat = ob.reshape(4, -1)
        ks = (ob[0, :, :nx], ob[1, :, :nx], ob[2, :, :nx])
        abs_ = ob[:, :, nx:].reshape(4, m, nx, nz)
        kb = np.empty((4, m, nx, nz))  # per stage: scaled K_i
        kbflat = kb.reshape(4, -1)
        sens = np.empty((m, nz, nz))
        sens[:] = self._eye_aug
        stage = sens.copy()
        top = sens[:, :nx]
        stage_top = stage[:, :nx]
        ws = (w1, w2, w3)
        for sub in range(n):
            copyto(zs, xr)
            fill()
            matmul(zt, w0, out=ob[0])
            if sub == 0:
                copyto(kb[0], abs_[0])  # the sensitivity is still [I | 0]
            else:
                matmul(abs_[0], sens, out=kb[0])
            for i in range(3):
                add(ks[i].T, xr, out=zs)
                add(kb[i], top, out=stage_top)
                fill()
                matmul(zt, ws[i], out=ob[i + 1])
                matmul(abs_[i + 1], stage, out=kb[i + 1])
            xr += (final @ oflat).reshape(m, nout)[:, :nx].T
            top += (final @ kbflat).reshape(m, nx, nz)
        return xr.T.reshape(*batch, nx), top.reshape(*batch, nx, nz)

    def _prepare(
        self, x: ArrayLike, u: ArrayLike, dt: Any, substeps: int | None, check: bool
    ) -> tuple[FloatArray, FloatArray, float, int]:
        if check:
            return (
                self.validate_state(x),
                self.validate_input(u),
                _check_dt(dt),
                self._resolve_substeps(substeps),
            )
        n = self.substeps if substeps is None else substeps
        return np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64), dt, n

    def _integrate_checked(
        self, x: FloatArray, u: FloatArray, dt: float, n: int, check: bool
    ) -> tuple[FloatArray, FloatArray]:
        """:meth:`_integrate` with sensitivities; with ``check``, a divergence is an error."""
        if not check:
            x_next, s = self._integrate(x, u, dt, n, True)
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                x_next, s = self._integrate(x, u, dt, n, True)
            self._check_result(x_next, dt, n)
            self._check_result(s, dt, n)  # type: ignore[arg-type]
        return x_next, s  # type: ignore[return-value]

    def _check_result(self, arr: FloatArray, dt: float, n: int) -> None:
        if not np.isfinite(arr).all():
            raise ValueError(
                f"RK4 integration diverged with dt={dt!r} and substeps={n}: "
                "use a smaller dt or more substeps"
            )

    # ------------------------------------------------------------------- discrete model
    def step(
        self,
        x: ArrayLike,
        u: ArrayLike,
        dt: float,
        substeps: int | None = None,
        *,
        check: bool = True,
    ) -> FloatArray:
        """One period ``dt`` [s] of RK4 with ``substeps`` equal sub-steps, input held.

        Parameters
        ----------
        x : array_like, shape (..., nx)
            State at the start of the period.
        u : array_like, shape (..., nu)
            Input, held constant over the period (zero-order hold).
        dt : float
            Period [s], positive.
        substeps : int, optional
            Number of RK4 sub-steps; the model's default :attr:`substeps` if omitted.
        check : bool
            Validate the arguments and the result (``False`` skips it for the hot loop).

        Returns
        -------
        ndarray, shape (..., nx)
            The state after ``dt``.
        """
        xa, ua, dt, n = self._prepare(x, u, dt, substeps, check)
        if xa.ndim == 1 and ua.ndim == 1 and self._scalar_step is not None:
            x_next = np.array(self._run_scalar(xa.tolist(), ua.tolist(), dt, n))
        elif not check:
            return self._integrate(xa, ua, dt, n, False)[0]
        else:
            with np.errstate(over="ignore", invalid="ignore"):
                x_next, _ = self._integrate(xa, ua, dt, n, False)
        if check:
            self._check_result(x_next, dt, n)
        return x_next

    def _run_scalar(self, x: list[float], u: list[float], dt: float, n: int) -> tuple[float, ...]:
        assert self._scalar_step is not None
        try:
            return self._scalar_step(x, u, dt, n)
        except (OverflowError, ValueError) as exc:  # math.cos(inf) is a domain error
            raise ValueError(
                f"RK4 integration diverged with dt={dt!r} and substeps={n}: "
                "use a smaller dt or more substeps"
            ) from exc

    def step_with_jacobians(
        self,
        x: ArrayLike,
        u: ArrayLike,
        dt: float,
        substeps: int | None = None,
        *,
        check: bool = True,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`step` and the exact Jacobians of that discrete RK4 map.

        ``A = d x_next / d x`` and ``B = d x_next / d u`` follow by the chain rule through
        every RK4 stage and sub-step from the analytic continuous Jacobians (no finite
        differences), so they are exact up to rounding for the discrete map.

        Returns
        -------
        x_next : ndarray, shape (..., nx)
        A : ndarray, shape (..., nx, nx)
        B : ndarray, shape (..., nx, nu)
        """
        xa, ua, dt, n = self._prepare(x, u, dt, substeps, check)
        x_next, s = self._integrate_checked(xa, ua, dt, n, check)
        return x_next, s[..., : self.nx], s[..., self.nx :]

    def linearize(
        self,
        x: ArrayLike,
        u: ArrayLike,
        dt: float,
        substeps: int | None = None,
        *,
        check: bool = True,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Affine model ``x_next ~= A x + B u + c`` of :meth:`step` around ``(x, u)``.

        ``A`` and ``B`` are the exact discrete Jacobians (:meth:`step_with_jacobians`)
        and ``c = step(x, u) - A x - B u``, so the model is exact at the point and
        first-order accurate near it. Batched: ``x (N, nx)``, ``u (N, nu)`` give
        ``A (N, nx, nx)``, ``B (N, nx, nu)``, ``c (N, nx)``.
        """
        xa, ua, dt, n = self._prepare(x, u, dt, substeps, check)
        x_next, s = self._integrate_checked(xa, ua, dt, n, check)
        batch = x_next.shape[:-1]
        xz = np.concatenate(
            (np.broadcast_to(xa, (*batch, self.nx)), np.broadcast_to(ua, (*batch, self.nu))),
            axis=-1,
        )
        c = x_next - (s @ xz[..., None])[..., 0]
        return s[..., : self.nx], s[..., self.nx :], c

    def linearize_trajectory(
        self,
        xs: ArrayLike,
        us: ArrayLike,
        dt: float,
        substeps: int | None = None,
        *,
        check: bool = True,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Linearise along a trajectory: successive linearisation of eq. (7).

        The MPC integrates eq. (7) over the horizon with the nonlinear ``f``; in each
        control step it replaces the map ``x_{k+1} = step(x_k, u_k)`` by its affine model
        around the previous plan shifted by one step, ``x_{k+1} ~= A_k x_k + B_k u_k + c_k``.
        Same as :meth:`linearize` with ``xs (N, nx)`` and ``us (N, nu)`` (``xs[k]`` and
        ``us[k]`` are the linearisation point of step ``k``).
        """
        if check:
            xa = self.validate_state(xs, "xs")
            ua = self.validate_input(us, "us")
            if xa.ndim != 2 or ua.ndim != 2 or xa.shape[0] != ua.shape[0]:
                raise ValueError(
                    f"xs and us must have shapes (N, {self.nx}) and (N, {self.nu}), "
                    f"got {xa.shape} and {ua.shape}"
                )
            return self.linearize(xa, ua, dt, substeps, check=True)
        return self.linearize(xs, us, dt, substeps, check=False)

    def rollout(
        self,
        x0: ArrayLike,
        us: ArrayLike,
        dt: float,
        substeps: int | None = None,
        *,
        check: bool = True,
    ) -> FloatArray:
        """Simulate ``N`` periods: ``X[0] = x0``, ``X[k+1] = step(X[k], us[k])``.

        Parameters
        ----------
        x0 : array_like, shape (..., nx)
            Initial state (leading axes simulate several robots at once).
        us : array_like, shape (N, ..., nu)
            Inputs, one per period.

        Returns
        -------
        ndarray, shape (N + 1, ..., nx)
        """
        if check:
            xa = self.validate_state(x0, "x0")
            ua = self.validate_input(us, "us")
            if ua.ndim < 2:
                raise ValueError(f"us must have shape (N, ..., {self.nu}), got {ua.shape}")
            dt = _check_dt(dt)
            n = self._resolve_substeps(substeps)
        else:
            xa = np.asarray(x0, dtype=np.float64)
            ua = np.asarray(us, dtype=np.float64)
            n = self.substeps if substeps is None else substeps
        batch = np.broadcast_shapes(xa.shape[:-1], ua.shape[1:-1])
        if not batch and self._scalar_step is not None:
            states = [xa.tolist()]
            run = self._run_scalar
            for uk in ua.reshape(-1, self.nu).tolist():
                states.append(run(states[-1], uk, dt, n))
            out = np.array(states)
        else:
            out = np.empty((ua.shape[0] + 1, *batch, self.nx))
            out[0] = xa
            integrate = self._integrate
            with np.errstate(over="ignore", invalid="ignore"):
                for k in range(ua.shape[0]):
                    out[k + 1] = integrate(out[k], ua[k], dt, n, False)[0]
        if check:
            self._check_result(out, dt, n)
        return out

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params_dict().items())
        return f"{type(self).__name__}({args})"


def _noop() -> None:
    return None


# --------------------------------------------------------------------------------------
# ASR
# --------------------------------------------------------------------------------------
def _sphere_coefficients(
    diameter: float,
    fluid_density: float,
    drag_coefficient: float,
    inertia_factor: float,
    linear_damping: float,
    linear_yaw_damping: float,
    top_yaw_rate: float,
    yaw_torque: float,
) -> dict[str, float]:
    """Model coefficients of a neutrally buoyant sphere (see :meth:`ASRParams.from_sphere`)."""
    radius = 0.5 * diameter
    volume = 4.0 / 3.0 * math.pi * radius**3
    mass = fluid_density * volume
    added = 0.5 * fluid_density * volume
    quad = 0.5 * fluid_density * drag_coefficient * math.pi * radius**2
    yaw_quad = (yaw_torque - linear_yaw_damping * top_yaw_rate) / top_yaw_rate**2
    return {
        "mass": mass,
        "yaw_inertia": inertia_factor * mass * radius**2,
        "added_mass_surge": added,
        "added_mass_sway": added,
        "added_inertia_yaw": 0.0,
        "linear_damping_surge": linear_damping,
        "linear_damping_sway": linear_damping,
        "linear_damping_yaw": linear_yaw_damping,
        "quadratic_damping_surge": quad,
        "quadratic_damping_sway": quad,
        "quadratic_damping_yaw": yaw_quad,
    }


_SPHERE_DEFAULTS = {
    "diameter": 0.3,
    "fluid_density": WATER_DENSITY,
    "drag_coefficient": 0.47,
    "inertia_factor": 0.3,
    "linear_damping": 1.0,
    "linear_yaw_damping": 0.1,
    "top_yaw_rate": 2.0 * math.pi,
    "yaw_torque": 4.2,
}
_D = _sphere_coefficients(**_SPHERE_DEFAULTS)


@dataclass(frozen=True)
class ASRParams:
    """Physical parameters of the ASR 3-DOF horizontal model (eqs. 2-3).

    The seed paper gives no numbers. The defaults describe a neutrally buoyant sphere
    of 0.3 m diameter in water, the size of the amphibious spherical robot of Xing et
    al. (the paper's ref. [20]); they are derived in :meth:`from_sphere`, which a lecture
    can call with other sizes. Symbols in brackets follow Fossen's notation (his
    ``X_udot``, ``X_u``, ... are the negatives of the positive numbers stored here).
    Change a value with ``dataclasses.replace(params, mass=...)``; every value is checked.
    """

    mass: float = _D["mass"]
    """Rigid-body mass ``m`` [kg]: ``rho V`` of the 0.3 m sphere (neutral buoyancy), 14.1 kg."""
    yaw_inertia: float = _D["yaw_inertia"]
    """Rigid-body yaw inertia ``I_z`` [kg m^2]: ``0.3 m R^2`` = 0.095 kg m^2. A thin hull
    with 30 % of the mass (``2/3 m R^2``) around a uniform core of radius ``0.6 R`` holding
    the rest (``2/5 m (0.6 R)^2``) gives ``0.30 m R^2``, between a uniform ball (0.4) and
    a mass concentrated at the centre."""
    added_mass_surge: float = _D["added_mass_surge"]
    """Added mass in surge ``-X_udot`` [kg]: ``1/2 rho V`` (potential flow round a sphere)."""
    added_mass_sway: float = _D["added_mass_sway"]
    """Added mass in sway ``-Y_vdot`` [kg]: ``1/2 rho V``, equal to surge by symmetry."""
    added_inertia_yaw: float = _D["added_inertia_yaw"]
    """Added yaw inertia ``-N_rdot`` [kg m^2]: zero, a sphere spinning about its centre
    displaces no fluid."""
    linear_damping_surge: float = _D["linear_damping_surge"]
    """Linear surge damping ``-X_u`` [N s/m]: small (1 N s/m); dominates the quadratic term
    only below about 0.06 m/s, and keeps a finite decay time ``m11 / X_u`` of about 21 s
    at rest, so the model linearised at rest is strictly stable."""
    linear_damping_sway: float = _D["linear_damping_sway"]
    """Linear sway damping ``-Y_v`` [N s/m]: as surge (symmetry)."""
    linear_damping_yaw: float = _D["linear_damping_yaw"]
    """Linear yaw damping ``-N_r`` [N m s]: small (0.1 N m s), same role as in surge."""
    quadratic_damping_surge: float = _D["quadratic_damping_surge"]
    """Quadratic surge drag ``-X_|u|u`` [N s^2/m^2]: ``1/2 rho C_d A`` with ``C_d = 0.47``
    (smooth sphere, subcritical Reynolds number, about 1e5 at 0.4 m/s) and
    ``A = pi R^2``: 16.6 kg/m. Top speed under 4.2 N: 0.47 m/s."""
    quadratic_damping_sway: float = _D["quadratic_damping_sway"]
    """Quadratic sway drag ``-Y_|v|v`` [N s^2/m^2]: as surge (symmetry)."""
    quadratic_damping_yaw: float = _D["quadratic_damping_yaw"]
    """Quadratic yaw drag ``-N_|r|r`` [N m s^2]: chosen so that the full 4.2 N m yaw
    torque gives a top yaw rate of one turn per second (2 pi rad/s): 0.090 N m s^2. A bare
    sphere has almost no yaw drag; protruding leg and thruster housings of a few tens of
    cm^2 at about 0.17 m from the axis give the same order. A slower top rate would make
    the yaw mode stiffer: its fastest rate ``(N_r + 2 N_rr r_max) / I_z`` is 13 1/s here,
    which RK4 integrates stably with sub-steps up to 0.2 s."""
    input_bound: tuple[float, float, float] = (4.2, 4.2, 4.2)
    """Symmetric bounds of ``(tau_u, tau_v, tau_r)`` [N, N, N m], the +-4.2 of the paper's
    Figs. 6 and 10 (a single number applies to all three)."""

    _POSITIVE: ClassVar[tuple[str, ...]] = ("mass", "yaw_inertia")

    def __post_init__(self) -> None:
        for fld in fields(self):
            if fld.name == "input_bound":
                object.__setattr__(self, "input_bound", _check_bound(self.input_bound, 3))
                continue
            minimum = "positive" if fld.name in self._POSITIVE else "non-negative"
            value = _check_number(fld.name, getattr(self, fld.name), minimum=minimum)
            object.__setattr__(self, fld.name, value)
        for axis in ("surge", "sway", "yaw"):
            lin = getattr(self, f"linear_damping_{axis}")
            quad = getattr(self, f"quadratic_damping_{axis}")
            if lin == 0.0 and quad == 0.0:
                raise ValueError(
                    f"linear_damping_{axis} and quadratic_damping_{axis} are both zero: the "
                    "ASR needs some damping on every axis for a finite top speed "
                    "(use the double integrator for undamped dynamics)"
                )

    @classmethod
    def from_sphere(
        cls,
        diameter: float = _SPHERE_DEFAULTS["diameter"],
        *,
        fluid_density: float = _SPHERE_DEFAULTS["fluid_density"],
        drag_coefficient: float = _SPHERE_DEFAULTS["drag_coefficient"],
        inertia_factor: float = _SPHERE_DEFAULTS["inertia_factor"],
        linear_damping: float = _SPHERE_DEFAULTS["linear_damping"],
        linear_yaw_damping: float = _SPHERE_DEFAULTS["linear_yaw_damping"],
        top_yaw_rate: float = _SPHERE_DEFAULTS["top_yaw_rate"],
        input_bound: float | tuple[float, float, float] = (4.2, 4.2, 4.2),
    ) -> ASRParams:
        r"""Parameters of a neutrally buoyant sphere of the given diameter.

        With radius ``R``, volume ``V = 4/3 pi R^3`` and fluid density ``rho``:

        * ``m = rho V`` (neutral buoyancy, the paper's ``g = 0``);
        * added mass ``1/2 rho V`` in surge and sway, none in yaw (potential flow);
        * ``I_z = inertia_factor * m R^2``;
        * quadratic drag ``1/2 rho C_d pi R^2`` in surge and sway;
        * quadratic yaw drag such that the yaw bound gives ``top_yaw_rate``:
          ``N_r r_max + N_rr r_max^2 = tau_r_max``.

        Parameters
        ----------
        diameter : float
            Sphere diameter [m].
        fluid_density : float
            ``rho`` [kg/m^3].
        drag_coefficient : float
            ``C_d`` of the sphere [-].
        inertia_factor : float
            ``I_z / (m R^2)`` [-]: 0.4 for a uniform ball, 2/3 for a thin shell.
        linear_damping : float
            Linear surge and sway damping [N s/m].
        linear_yaw_damping : float
            Linear yaw damping [N m s].
        top_yaw_rate : float
            Steady yaw rate under the full yaw torque [rad/s].
        input_bound : float or tuple of 3 floats
            Input bounds [N, N, N m].
        """
        values = {
            "diameter": diameter,
            "fluid_density": fluid_density,
            "drag_coefficient": drag_coefficient,
            "inertia_factor": inertia_factor,
            "top_yaw_rate": top_yaw_rate,
        }
        for key, value in values.items():
            _check_number(key, value, minimum="positive")
        _check_number("linear_damping", linear_damping, minimum="non-negative")
        _check_number("linear_yaw_damping", linear_yaw_damping, minimum="non-negative")
        bound = _check_bound(input_bound, 3)
        if linear_yaw_damping * top_yaw_rate >= bound[2]:
            raise ValueError(
                f"top_yaw_rate={top_yaw_rate!r} is out of reach: the linear yaw damping "
                f"{linear_yaw_damping!r} alone needs more than the yaw bound {bound[2]!r}"
            )
        coeffs = _sphere_coefficients(
            diameter,
            fluid_density,
            drag_coefficient,
            inertia_factor,
            linear_damping,
            linear_yaw_damping,
            top_yaw_rate,
            bound[2],
        )
        return cls(**coeffs, input_bound=bound)  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        """Plain mapping of the fields (``input_bound`` as a list), e.g. for TOML export."""
        data: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self)}
        data["input_bound"] = list(self.input_bound)
        return data


_TRIG_PHASE = np.array([[0.0], [0.5 * math.pi], [0.0]])

# Feature rows of the ASR's hot path; ``f`` and ``[A_c | B_c]`` are linear in them.
_ASR_FEATURES = (
    "px", "py", "psi", "u", "v", "r",                  # 0-5: stage state
    "tau_u", "tau_v", "tau_r", "1",                    # 6-9: input and constant
    "c", "s", "c'",                                    # 10-12: cos psi, sin psi, cos psi
    "nh", "uu/nh", "|r|",                              # 13-15: |nu_h| = sqrt(u^2 + v^2)
    "uv", "vr", "ur",                                  # 16-18: Coriolis products
    "nh*u", "nh*v", "|r|r",                            # 19-21: quadratic drag
    "cu", "sv", "su", "cv",                            # 22-25: kinematics
    "vv/nh", "uv/nh",                                  # 26-27: drag Jacobian
)  # fmt: skip


class ASRModel(RobotModel):
    """The ASR's 3-DOF horizontal model (eqs. 1-3 with the heading; module docstring).

    Parameters
    ----------
    params : ASRParams, optional
        Physical parameters; the 0.3 m sphere of :class:`ASRParams` by default.
    substeps : int
        Default RK4 sub-steps per period. The fastest mode of the default parameters,
        the yaw rate near its top value, decays at about 13 1/s (:meth:`fastest_rate`);
        RK4 is stable for ``h * 13 <= 2.78``, so four sub-steps suffice for periods up to
        0.8 s, and :meth:`min_substeps` gives four for the MPC's default 0.5 s.
    """

    name = "asr"
    nx = 6
    nu = 3
    state_names = ("px", "py", "psi", "u", "v", "r")
    input_names = ("tau_u", "tau_v", "tau_r")

    def __init__(self, params: ASRParams | None = None, substeps: int = 4) -> None:
        if params is None:
            params = ASRParams()
        if not isinstance(params, ASRParams):
            raise ValueError(f"params must be ASRParams, got {type(params).__name__}")
        self.params = params
        self.substeps = _check_substeps(substeps)
        bound = np.array(params.input_bound, dtype=np.float64)
        bound.setflags(write=False)
        self.input_bound = bound
        p = params
        self.m11 = p.mass + p.added_mass_surge
        self.m22 = p.mass + p.added_mass_sway
        self.m33 = p.yaw_inertia + p.added_inertia_yaw
        self._lin = np.array([p.linear_damping_surge, p.linear_damping_sway, p.linear_damping_yaw])
        self._quad = np.array(
            [p.quadratic_damping_surge, p.quadratic_damping_sway, p.quadratic_damping_yaw]
        )
        self._mdiag = np.array([self.m11, self.m22, self.m33])
        self._scalar_constants = (
            self.m11,
            self.m22,
            self.m33,
            *map(float, self._lin),
            *map(float, self._quad),
        )
        self._build_weights()

    @classmethod
    def from_params(cls, **params: Any) -> ASRModel:
        """Build from flat keyword arguments: :class:`ASRParams` fields and ``substeps``."""
        known = [f.name for f in fields(ASRParams)]
        substeps = params.pop("substeps", 4)
        _reject_unknown(params, [*known, "substeps"], cls.name)
        return cls(ASRParams(**params), substeps=substeps)

    def params_dict(self) -> dict[str, Any]:
        """Keyword arguments that rebuild this model through :func:`make_model`."""
        return {**self.params.to_dict(), "substeps": self.substeps}

    # ------------------------------------------------------------------ matrices
    def mass_matrix(self) -> FloatArray:
        """``M = M_RB + M_A = diag(m + a_u, m + a_v, I_z + a_r)``, shape (3, 3)."""
        return np.diag(self._mdiag)

    def coriolis_matrix(self, nu: ArrayLike) -> FloatArray:
        """``C(nu) = C_RB(nu) + C_A(nu)`` (module docstring), shape ``(..., 3, 3)``.

        Fossen's skew-symmetric parametrisation for a body with the centre of gravity
        at the origin, ``C_RB`` with ``m`` and ``C_A`` with the added masses.
        """
        nu = _as_float_array(nu, "nu")
        u, v = nu[..., 0], nu[..., 1]
        out = np.zeros((*nu.shape[:-1], 3, 3))
        out[..., 0, 2] = -self.m22 * v
        out[..., 1, 2] = self.m11 * u
        out[..., 2, 0] = self.m22 * v
        out[..., 2, 1] = -self.m11 * u
        return out

    def damping_matrix(self, nu: ArrayLike) -> FloatArray:
        """``D(nu) = D_lin + D_quad diag(|nu_h|, |nu_h|, |r|)``, shape ``(..., 3, 3)``."""
        nu = _as_float_array(nu, "nu")
        speed = np.hypot(nu[..., 0], nu[..., 1])
        d = self._lin + self._quad * np.stack((speed, speed, np.abs(nu[..., 2])), axis=-1)
        out = np.zeros((*nu.shape[:-1], 3, 3))
        idx = np.arange(3)
        out[..., idx, idx] = d
        return out

    # ------------------------------------------------------------------ continuous model
    def f(self, x: ArrayLike, u: ArrayLike, *, check: bool = True) -> FloatArray:
        """Eq. (3) with the heading: ``[J(psi) nu ; M^-1 (tau - C(nu) nu - D(nu) nu)]``."""
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        tau = self.validate_input(u) if check else np.asarray(u, dtype=np.float64)
        psi = xa[..., 2]
        nu = xa[..., 3:]
        c, s = np.cos(psi), np.sin(psi)
        vel = nu[..., 0], nu[..., 1]
        eta_dot = np.stack((c * vel[0] - s * vel[1], s * vel[0] + c * vel[1], nu[..., 2]), -1)
        cnu = (self.coriolis_matrix(nu) @ nu[..., None])[..., 0]
        dnu = (self.damping_matrix(nu) @ nu[..., None])[..., 0]
        nu_dot = (tau - cnu - dnu) / self._mdiag
        eta_dot, nu_dot = np.broadcast_arrays(eta_dot, nu_dot)
        return np.concatenate((eta_dot, nu_dot), axis=-1)

    def jacobians(
        self, x: ArrayLike, u: ArrayLike, *, check: bool = True
    ) -> tuple[FloatArray, FloatArray]:
        """Analytic ``A_c = df/dx`` ``(..., 6, 6)`` and ``B_c = df/dtau`` ``(..., 6, 3)``.

        ``d(|nu_h| u)/du = |nu_h| + u^2/|nu_h|``, ``d(|nu_h| u)/dv = u v/|nu_h|`` (zero at
        rest, their limits); ``d(|r| r)/dr = 2 |r|``; ``B_c = [0 ; M^-1]`` is constant.
        """
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        tau = self.validate_input(u) if check else np.asarray(u, dtype=np.float64)
        batch = np.broadcast_shapes(xa.shape[:-1], tau.shape[:-1])
        psi, uu, vv, rr = xa[..., 2], xa[..., 3], xa[..., 4], xa[..., 5]
        c, s = np.cos(psi), np.sin(psi)
        m11, m22, m33 = self._mdiag
        lin, quad = self._lin, self._quad
        a = np.zeros((*batch, 6, 6))
        a[..., 0, 2] = -s * uu - c * vv
        a[..., 0, 3] = c
        a[..., 0, 4] = -s
        a[..., 1, 2] = c * uu - s * vv
        a[..., 1, 3] = s
        a[..., 1, 4] = c
        a[..., 2, 5] = 1.0
        speed = np.hypot(uu, vv)
        inv = 1.0 / np.maximum(speed, 1e-300)
        a[..., 3, 3] = -(lin[0] + quad[0] * (speed + uu * uu * inv)) / m11
        a[..., 3, 4] = (m22 * rr - quad[0] * uu * vv * inv) / m11
        a[..., 3, 5] = m22 * vv / m11
        a[..., 4, 3] = -(m11 * rr + quad[1] * uu * vv * inv) / m22
        a[..., 4, 4] = -(lin[1] + quad[1] * (speed + vv * vv * inv)) / m22
        a[..., 4, 5] = -m11 * uu / m22
        a[..., 5, 3] = -(m22 - m11) * vv / m33
        a[..., 5, 4] = -(m22 - m11) * uu / m33
        a[..., 5, 5] = -(lin[2] + 2.0 * quad[2] * np.abs(rr)) / m33
        b = np.zeros((*batch, 6, 3))
        b[..., 3:, :] = np.diag(1.0 / self._mdiag)
        return a, b

    def kinetic_energy(self, x: ArrayLike) -> FloatArray:
        """``T = 1/2 nu^T M nu`` [J], added mass included, shape ``(...)``."""
        nu = self.validate_state(x)[..., 3:]
        return 0.5 * np.sum(self._mdiag * nu * nu, axis=-1)

    # ------------------------------------------------------------------ hot path
    def _build_weights(self) -> None:
        idx = {name: i for i, name in enumerate(_ASR_FEATURES)}
        nf, nx, nz = len(_ASR_FEATURES), self.nx, self.nx + self.nu
        wf = np.zeros((nf, nx))
        wab = np.zeros((nf, nx, nz))
        m11, m22, m33 = self._mdiag
        xu, yv, nr = self._lin
        xuu, yvv, nrr = self._quad
        dm = m22 - m11
        f_terms = {
            0: {"cu": 1.0, "sv": -1.0},
            1: {"su": 1.0, "cv": 1.0},
            2: {"r": 1.0},
            3: {"tau_u": 1 / m11, "vr": m22 / m11, "u": -xu / m11, "nh*u": -xuu / m11},
            4: {"tau_v": 1 / m22, "ur": -m11 / m22, "v": -yv / m22, "nh*v": -yvv / m22},
            5: {"tau_r": 1 / m33, "uv": -dm / m33, "r": -nr / m33, "|r|r": -nrr / m33},
        }
        # (row, column) of [A_c | B_c]; columns 0-5 state, 6-8 input
        ab_terms = {
            (0, 2): {"su": -1.0, "cv": -1.0},
            (0, 3): {"c": 1.0},
            (0, 4): {"s": -1.0},
            (1, 2): {"cu": 1.0, "sv": -1.0},
            (1, 3): {"s": 1.0},
            (1, 4): {"c": 1.0},
            (2, 5): {"1": 1.0},
            (3, 3): {"1": -xu / m11, "nh": -xuu / m11, "uu/nh": -xuu / m11},
            (3, 4): {"r": m22 / m11, "uv/nh": -xuu / m11},
            (3, 5): {"v": m22 / m11},
            (4, 3): {"r": -m11 / m22, "uv/nh": -yvv / m22},
            (4, 4): {"1": -yv / m22, "nh": -yvv / m22, "vv/nh": -yvv / m22},
            (4, 5): {"u": -m11 / m22},
            (5, 3): {"v": -dm / m33},
            (5, 4): {"u": -dm / m33},
            (5, 5): {"1": -nr / m33, "|r|": -2 * nrr / m33},
            (3, 6): {"1": 1 / m11},
            (4, 7): {"1": 1 / m22},
            (5, 8): {"1": 1 / m33},
        }
        for row, terms in f_terms.items():
            for feat, coef in terms.items():
                wf[idx[feat], row] += coef
        for (row, col), terms in ab_terms.items():
            for feat, coef in terms.items():
                wab[idx[feat], row, col] += coef
        self._set_features(nf, wf, wab.reshape(nf, nx * nz))

    def _feature_filler(self, z: FloatArray) -> Callable[[], None]:
        psi, uu, vv, rr = z[2:3], z[3], z[4], z[5]
        uv, vr = z[3:5], z[4:6]
        trig, cs, sc = z[10:13], z[10:12], z[11:13]
        nh, uu_nh, ar, vv_nh, uv_nh = z[13], z[14], z[15], z[26], z[27]
        o_cor, o_ur, o_drag, o_kin1, o_kin2 = z[16:18], z[18], z[19:21], z[22:24], z[24:26]
        o_rr = z[21]
        inv = np.empty_like(nh)
        cos, subtract, absolute, multiply = np.cos, np.subtract, np.abs, np.multiply
        hypot, maximum, divide = np.hypot, np.maximum, np.divide
        phase = _TRIG_PHASE

        def fill() -> None:
            # (cos psi, sin psi, cos psi) = cos(psi - (0, pi/2, 0)) in one call
            subtract(psi, phase, out=trig)
            cos(trig, out=trig)
            hypot(uu, vv, out=nh)
            maximum(nh, 1e-300, out=inv)
            divide(1.0, inv, out=inv)  # u^2 / |nu_h| etc. vanish at rest, as their limits do
            absolute(rr, out=ar)
            multiply(uv, vr, out=o_cor)  # (u v, v r)
            multiply(uu, rr, out=o_ur)
            multiply(nh, uv, out=o_drag)  # (|nu_h| u, |nu_h| v)
            multiply(ar, rr, out=o_rr)
            multiply(uu, uu, out=uu_nh)
            multiply(uu_nh, inv, out=uu_nh)
            multiply(vv, vv, out=vv_nh)
            multiply(vv_nh, inv, out=vv_nh)
            multiply(o_cor[0], inv, out=uv_nh)
            multiply(cs, uv, out=o_kin1)  # (cos psi u, sin psi v)
            multiply(sc, uv, out=o_kin2)  # (sin psi u, cos psi v)

        return fill

    def _scalar_step(  # type: ignore[override]
        self, x: list[float], tau: list[float], dt: float, n: int
    ) -> tuple[float, ...]:
        """RK4 of the module docstring's ``f`` on Python floats, for a single state."""
        m11, m22, m33, xu, yv, nr, xuu, yvv, nrr = self._scalar_constants
        cos, sin, hypot = math.cos, math.sin, math.hypot
        au, av, ar = tau[0] / m11, tau[1] / m22, tau[2] / m33
        cu, cv, cr = m22 / m11, m11 / m22, (m22 - m11) / m33

        def f(psi: float, u: float, v: float, r: float) -> tuple[float, ...]:
            c, s = cos(psi), sin(psi)
            return (
                c * u - s * v,
                s * u + c * v,
                r,
                au + cu * v * r - (xu + xuu * hypot(u, v)) * u / m11,
                av - cv * u * r - (yv + yvv * hypot(u, v)) * v / m22,
                ar - cr * u * v - (nr + nrr * abs(r)) * r / m33,
            )

        px, py, psi, u, v, r = x
        h = dt / n
        h2, h6 = 0.5 * h, h / 6.0
        for _ in range(n):
            k1 = f(psi, u, v, r)
            k2 = f(psi + h2 * k1[2], u + h2 * k1[3], v + h2 * k1[4], r + h2 * k1[5])
            k3 = f(psi + h2 * k2[2], u + h2 * k2[3], v + h2 * k2[4], r + h2 * k2[5])
            k4 = f(psi + h * k3[2], u + h * k3[3], v + h * k3[4], r + h * k3[5])
            px += h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
            py += h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
            psi += h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
            u += h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
            v += h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
            r += h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
        return (px, py, psi, u, v, r)

    # ------------------------------------------------------------------ read-outs
    def heading(self, x: ArrayLike) -> FloatArray:
        """Heading ``psi`` [rad], shape ``(...)``."""
        return self.validate_state(x)[..., 2].copy()

    def world_velocity(self, x: ArrayLike, *, check: bool = True) -> FloatArray:
        """``R(psi) (u, v)`` [m/s], shape ``(..., 2)``: rows 1-2 of ``J(psi) nu``."""
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        c, s = np.cos(xa[..., 2]), np.sin(xa[..., 2])
        u, v = xa[..., 3], xa[..., 4]
        return np.stack((c * u - s * v, s * u + c * v), axis=-1)

    def world_velocity_jacobian(self, x: ArrayLike, *, check: bool = True) -> FloatArray:
        """Jacobian of :meth:`world_velocity`, shape ``(..., 2, 6)``.

        ``d/dpsi = (-sin psi u - cos psi v, cos psi u - sin psi v)``,
        ``d/du = (cos psi, sin psi)``, ``d/dv = (-sin psi, cos psi)``.
        """
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        c, s = np.cos(xa[..., 2]), np.sin(xa[..., 2])
        u, v = xa[..., 3], xa[..., 4]
        out = np.zeros((*xa.shape[:-1], 2, 6))
        out[..., 0, 2] = -s * u - c * v
        out[..., 1, 2] = c * u - s * v
        out[..., 0, 3] = c
        out[..., 1, 3] = s
        out[..., 0, 4] = -s
        out[..., 1, 4] = c
        return out

    def make_state(
        self, position: ArrayLike, velocity: ArrayLike = (0.0, 0.0), heading: ArrayLike = 0.0
    ) -> FloatArray:
        """State with world position [m], world velocity [m/s], heading [rad], ``r = 0``.

        The body velocity is ``(u, v) = R(psi)^T velocity``.
        """
        pos, vel, psi = _check_world_quantities(position, velocity, heading)
        c, s = np.cos(psi), np.sin(psi)
        u = c * vel[..., 0] + s * vel[..., 1]
        v = -s * vel[..., 0] + c * vel[..., 1]
        out = np.zeros((*np.broadcast_shapes(pos.shape[:-1], u.shape), 6))
        out[..., :2] = pos
        out[..., 2] = psi
        out[..., 3] = u
        out[..., 4] = v
        return out

    def brake_input(self, x: ArrayLike, time_constant: float = 0.5) -> FloatArray:
        """Braking input ``tau = -clip(M nu / T, -bound, bound)``.

        It opposes each body velocity component and the yaw rate, so
        ``nu^T tau <= 0`` and the kinetic energy falls faster than without input
        (``dT/dt = nu^T tau - nu^T D nu``). Far from rest it saturates (full braking);
        within ``T`` [s] of stopping it is proportional, so it does not chatter.
        """
        xa = self.validate_state(x)
        t = _check_number("time_constant", time_constant, minimum="positive")
        return -np.clip(self._mdiag * xa[..., 3:] / t, -self.input_bound, self.input_bound)

    def max_speed(self) -> float:
        """Top speed [m/s] driving straight along a body axis at its input bound.

        Along surge (``v = r = 0``) the Coriolis and Munk terms vanish and the damping
        balance ``X_u u + X_uu u^2 = tau_u_max`` gives
        ``u = (-X_u + sqrt(X_u^2 + 4 X_uu tau_max)) / (2 X_uu)``; the same holds in sway.
        Returns the larger of the two. Driving diagonally with both forces at their
        bounds is faster (by up to sqrt 2 for a sphere), because the bounds are per
        component.
        """
        return max(self._axis_top_speed(0), self._axis_top_speed(1))

    def _axis_top_speed(self, axis: int) -> float:
        """Root of ``lin s + quad s^2 = bound`` for body axis 0, 1 or 2."""
        lin, quad = float(self._lin[axis]), float(self._quad[axis])
        bound = float(self.input_bound[axis])
        if quad == 0.0:
            return bound / lin
        # the cancellation-free form of (-lin + sqrt(lin^2 + 4 quad bound)) / (2 quad)
        return 2.0 * bound / (lin + math.sqrt(lin * lin + 4.0 * quad * bound))

    def max_yaw_rate(self) -> float:
        """Steady yaw rate [rad/s] under the full yaw torque: ``N_r r + N_rr r^2 = bound``."""
        return self._axis_top_speed(2)

    def fastest_rate(self) -> float:
        """Largest rate [1/s] of the velocity dynamics over the reachable envelope.

        Decay rate of each body axis at its top speed, ``(lin + 2 quad s_top) / m_ii``,
        and the surge-sway pair's coupled mode ``|-decay +- i r|`` at the top yaw rate
        (the Coriolis terms turn the body velocity at rate ``r``).
        """
        decay = [
            (float(self._lin[i]) + 2.0 * float(self._quad[i]) * self._axis_top_speed(i))
            / float(self._mdiag[i])
            for i in range(3)
        ]
        coupled = math.hypot(max(decay[:2]), self.max_yaw_rate())
        return max(*decay, coupled)

    def stage_regularisation(self) -> FloatArray:
        """``(0, 0, 0, 0, 0, 1)``: damp the yaw rate ``r``.

        A sphere's heading is free (it has no preferred direction of travel), so the
        formation cost gives no reference for ``psi`` or ``r``. Left alone, the MPC may
        spin the robot at no cost in the linear model, which wastes energy and makes
        the prediction leave the region where the linearisation holds (the rotation
        ``J(psi)`` is the strongest nonlinearity).
        """
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------------------
# double integrator
# --------------------------------------------------------------------------------------
class DoubleIntegrator(RobotModel):
    """Point mass in the plane: ``p' = v``, ``m v' = F - c v`` (for the lectures).

    State ``(px, py, vx, vy)`` [m, m, m/s, m/s], input ``(fx, fy)`` [N], all in the world
    frame. With zero damping the RK4 discretisation with zero-order-hold input is exact
    (the solution is a quadratic polynomial in time, which RK4 integrates exactly):
    ``p+ = p + v dt + F dt^2 / (2 m)``, ``v+ = v + F dt / m``.

    Parameters
    ----------
    mass : float
        ``m`` [kg], positive.
    input_bound : float or tuple of 2 floats
        Bound on ``|fx|, |fy|`` [N].
    max_speed : float or None
        Speed cap [m/s] reported by :meth:`max_speed` (an undamped point mass has no
        top speed; callers use this to scale obstacle speeds). ``None`` is allowed with
        positive damping and then means the terminal speed.
    linear_damping : float
        ``c`` [N s/m], non-negative.
    substeps : int
        Default RK4 sub-steps (1: exact without damping).
    """

    name = "double_integrator"
    nx = 4
    nu = 2
    state_names = ("px", "py", "vx", "vy")
    input_names = ("fx", "fy")

    def __init__(
        self,
        mass: float = 1.0,
        input_bound: float | tuple[float, float] = (1.0, 1.0),
        max_speed: float | None = 1.0,
        linear_damping: float = 0.0,
        substeps: int = 1,
    ) -> None:
        self.mass = _check_number("mass", mass, minimum="positive")
        self.linear_damping = _check_number(
            "linear_damping", linear_damping, minimum="non-negative"
        )
        if max_speed is None:
            if self.linear_damping == 0.0:
                raise ValueError(
                    "max_speed must be given (positive) when linear_damping is zero, got None"
                )
            self._speed_cap = None
        else:
            self._speed_cap = _check_number("max_speed", max_speed, minimum="positive")
        bound = np.array(_check_bound(input_bound, 2), dtype=np.float64)
        bound.setflags(write=False)
        self.input_bound = bound
        self.substeps = _check_substeps(substeps)
        # features: rows (px, py, vx, vy, fx, fy, 1); f and [A_c | B_c] are linear
        a, b = self._matrices()
        wf = np.zeros((7, 4))
        wf[:6] = np.concatenate((a, b), axis=1).T
        wab = np.zeros((7, 4 * 6))
        wab[6] = np.concatenate((a, b), axis=1).ravel()
        self._set_features(7, wf, wab)

    @classmethod
    def from_params(cls, **params: Any) -> DoubleIntegrator:
        """Build from keyword arguments (the constructor's)."""
        known = ["mass", "input_bound", "max_speed", "linear_damping", "substeps"]
        _reject_unknown(params, known, cls.name)
        return cls(**params)

    def params_dict(self) -> dict[str, Any]:
        """Keyword arguments that rebuild this model through :func:`make_model`."""
        return {
            "mass": self.mass,
            "input_bound": [float(b) for b in self.input_bound],
            "max_speed": self._speed_cap,
            "linear_damping": self.linear_damping,
            "substeps": self.substeps,
        }

    def _matrices(self) -> tuple[FloatArray, FloatArray]:
        a = np.zeros((4, 4))
        a[0, 2] = a[1, 3] = 1.0
        a[2, 2] = a[3, 3] = -self.linear_damping / self.mass
        b = np.zeros((4, 2))
        b[2, 0] = b[3, 1] = 1.0 / self.mass
        return a, b

    def f(self, x: ArrayLike, u: ArrayLike, *, check: bool = True) -> FloatArray:
        """``(vx, vy, (fx - c vx) / m, (fy - c vy) / m)``, shape ``(..., 4)``."""
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        ua = self.validate_input(u) if check else np.asarray(u, dtype=np.float64)
        vel = xa[..., 2:]
        acc = (ua - self.linear_damping * vel) / self.mass
        vel, acc = np.broadcast_arrays(vel, acc)
        return np.concatenate((vel, acc), axis=-1)

    def jacobians(
        self, x: ArrayLike, u: ArrayLike, *, check: bool = True
    ) -> tuple[FloatArray, FloatArray]:
        """Constant ``A_c`` ``(..., 4, 4)`` and ``B_c`` ``(..., 4, 2)`` (broadcast copies)."""
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        ua = self.validate_input(u) if check else np.asarray(u, dtype=np.float64)
        batch = np.broadcast_shapes(xa.shape[:-1], ua.shape[:-1])
        a, b = self._matrices()
        return np.broadcast_to(a, (*batch, 4, 4)).copy(), np.broadcast_to(b, (*batch, 4, 2)).copy()

    def kinetic_energy(self, x: ArrayLike) -> FloatArray:
        """``1/2 m |v|^2`` [J], shape ``(...)``."""
        vel = self.validate_state(x)[..., 2:]
        return 0.5 * self.mass * np.sum(vel * vel, axis=-1)

    def heading(self, x: ArrayLike) -> FloatArray:
        """Zeros of shape ``(...)``: a point mass has no heading."""
        return np.zeros(self.validate_state(x).shape[:-1])

    def world_velocity(self, x: ArrayLike, *, check: bool = True) -> FloatArray:
        """``(vx, vy)`` [m/s], shape ``(..., 2)``."""
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        return xa[..., 2:].copy()

    def world_velocity_jacobian(self, x: ArrayLike, *, check: bool = True) -> FloatArray:
        """Constant ``[[0, 0, 1, 0], [0, 0, 0, 1]]`` broadcast to ``(..., 2, 4)``."""
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        out = np.zeros((*xa.shape[:-1], 2, 4))
        out[..., 0, 2] = out[..., 1, 3] = 1.0
        return out

    def make_state(
        self, position: ArrayLike, velocity: ArrayLike = (0.0, 0.0), heading: ArrayLike = 0.0
    ) -> FloatArray:
        """State ``(px, py, vx, vy)``; ``heading`` is checked and ignored."""
        pos, vel, _ = _check_world_quantities(position, velocity, heading)
        pos, vel = np.broadcast_arrays(pos, vel)
        return np.concatenate((pos, vel), axis=-1)

    def brake_input(self, x: ArrayLike, time_constant: float = 0.5) -> FloatArray:
        """``F = -clip(m v / T, -bound, bound)``: opposes the velocity, so ``v . F <= 0``."""
        xa = self.validate_state(x)
        t = _check_number("time_constant", time_constant, minimum="positive")
        return -np.clip(self.mass * xa[..., 2:] / t, -self.input_bound, self.input_bound)

    def max_speed(self) -> float:
        """Top speed [m/s]: the smaller of the ``max_speed`` cap and the terminal speed.

        With damping ``c > 0`` the terminal speed along an axis is ``F_max / c`` (the
        larger axis is taken); without damping only the cap applies.
        """
        terminal = math.inf
        if self.linear_damping > 0.0:
            terminal = float(np.max(self.input_bound)) / self.linear_damping
        if self._speed_cap is None:
            return terminal
        return min(self._speed_cap, terminal)

    def fastest_rate(self) -> float:
        """``c / m`` [1/s]: the velocity decay rate (zero without damping)."""
        return self.linear_damping / self.mass

    def stage_regularisation(self) -> FloatArray:
        """Zeros: every state of the point mass has a reference."""
        return np.zeros(4)


# --------------------------------------------------------------------------------------
# world-quantity checks and the model registry
# --------------------------------------------------------------------------------------
def _check_world_quantities(
    position: ArrayLike, velocity: ArrayLike, heading: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    pos = _as_float_array(position, "position")
    vel = _as_float_array(velocity, "velocity")
    psi = _as_float_array(heading, "heading")
    for arr, name in ((pos, "position"), (vel, "velocity")):
        if arr.ndim == 0 or arr.shape[-1] != 2:
            raise ValueError(f"{name} must have shape (..., 2), got shape {arr.shape}")
        _check_finite_array(arr, name)
    _check_finite_array(psi, "heading")
    try:
        np.broadcast_shapes(pos.shape[:-1], vel.shape[:-1], psi.shape)
    except ValueError as exc:
        raise ValueError(
            f"position {pos.shape}, velocity {vel.shape} and heading {psi.shape} do not broadcast"
        ) from exc
    return pos, vel, psi


def _reject_unknown(params: Mapping[str, Any], known: list[str], model: str) -> None:
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise ValueError(
            f"unknown parameter {unknown[0]!r} for model {model!r}; "
            f"known parameters: {', '.join(known)}"
        )


MODELS: dict[str, type[ASRModel] | type[DoubleIntegrator]] = {
    ASRModel.name: ASRModel,
    DoubleIntegrator.name: DoubleIntegrator,
}
"""Registry of the robot models by lower-case name."""


def make_model(name: str, **params: Any) -> RobotModel:
    """Build a model by registry name from flat keyword parameters (a scenario table).

    Parameters
    ----------
    name : str
        ``"asr"`` or ``"double_integrator"``.
    **params
        For ``"asr"``: any :class:`ASRParams` field and ``substeps``; for
        ``"double_integrator"``: the :class:`DoubleIntegrator` constructor's arguments.

    Raises
    ------
    ValueError
        For an unknown model name (the message lists the known ones) or an unknown or
        invalid parameter (the message names it).
    """
    if not isinstance(name, str) or name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known models: {', '.join(MODELS)}")
    return MODELS[name].from_params(**params)
