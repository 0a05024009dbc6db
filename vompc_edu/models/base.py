"""The interface every robot model shares: RK4 with exact discrete Jacobians, linearisation."""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vompc_edu import checks
from vompc_edu.checks import InputError
from vompc_edu.models.kernels import NO_MATRICES, Kernels, all_finite

__all__ = [
    "FloatArray",
    "RobotModel",
    "check_batch",
    "check_dt",
    "check_input_bound",
    "check_params",
    "check_substeps",
    "check_world_quantities",
]

FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------------------
# argument checks (the messages come from `vompc_edu.checks`)
# --------------------------------------------------------------------------------------
def check_batch(value: ArrayLike, field: str, size: int, names: tuple[str, ...] = ()) -> FloatArray:
    """`value` as a float array `(..., size)` of finite numbers (states, inputs, vectors).

    The finiteness test is compiled: `np.isfinite(arr).all()` costs microseconds on the few
    numbers of a state. Only a failure goes through `checks.array` for its message.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        checks.array(value, field, (None,), None)  # raises: not an array of numbers
        raise
    if arr.ndim == 0 or arr.shape[-1] != size:
        parts = f" with components ({', '.join(names)})" if names else ""
        raise InputError(field, f"must have shape (..., {size}){parts}, got shape {arr.shape}")
    flat = arr.reshape(-1)
    if not flat.flags.writeable:
        flat = flat.copy()  # one compiled specialisation (writeable) only
    if not all_finite(flat):
        checks.array(arr, field, arr.shape, None)  # raises: must be finite
    return arr


def check_input_bound(value: Any, size: int, field: str = "input_bound") -> tuple[float, ...]:
    """Input bound [N or N m]: one positive number for every input, or `size` of them."""
    if not isinstance(value, (list, tuple, np.ndarray)):
        return (checks.number(value, field, positive=True),) * size
    items = checks.vector(value, field, size=size)
    return tuple(checks.number(v, f"{field}[{i}]", positive=True) for i, v in enumerate(items))


def check_substeps(substeps: Any) -> int:
    """RK4 sub-steps per period: an integer of at least 1."""
    return checks.integer(substeps, "substeps", minimum=1)


def check_dt(dt: Any) -> float:
    """A period [s]: positive, within `BOUNDS["duration"]`."""
    return checks.number(dt, "dt", "duration", positive=True)


def _diverged(dt: float, n: int) -> ValueError:
    return ValueError(
        f"RK4 integration diverged with dt={dt!r} and substeps={n}: "
        "use a smaller dt or more substeps"
    )


def _kernel_array(arr: FloatArray, batch: tuple[int, ...], size: int) -> FloatArray:
    """`arr (..., size)` broadcast to `batch` and flattened to a `(m, size)` kernel argument.

    The result is always float64, C-contiguous, aligned and writeable: numba compiles one
    specialisation per array type, and this is the only one the kernels see.
    """
    if arr.shape[:-1] != batch:
        arr = np.broadcast_to(arr, (*batch, size))
    if arr.ndim != 2:
        arr = arr.reshape(-1, size)
    flags = arr.flags
    if not (flags.c_contiguous and flags.writeable and flags.aligned):
        arr = arr.copy()
    return arr


# --------------------------------------------------------------------------------------
# base class
# --------------------------------------------------------------------------------------
class RobotModel(ABC):
    r"""Common interface of the robot models; RK4 and its exact Jacobians live here.

    A subclass provides its compiled dynamics through `_kernels` (see the module
    docstring) with the parameter vector `_kernel_params`, plus the read-outs and
    physical summaries below; the continuous model, its discretisation and the
    linearisation are shared.

    Attributes
    ----------
    name : str
        Registry name (lower case), as accepted by `make_model`.
    nx, nu : int
        Number of states and inputs.
    state_names, input_names : tuple of str
        Names of the state and input components, in order.
    input_bound : ndarray, shape (nu,)
        Symmetric input bound, $|u_i| \le$ `input_bound[i]` [N or N m].
    substeps : int
        Default number of RK4 sub-steps per call of `step` and friends.
    """

    name: ClassVar[str]
    nx: ClassVar[int]
    nu: ClassVar[int]
    state_names: ClassVar[tuple[str, ...]]
    input_names: ClassVar[tuple[str, ...]]
    input_bound: FloatArray
    substeps: int

    _kernels: ClassVar[Kernels]
    _kernel_params: FloatArray  # float64 parameter vector of the compiled dynamics

    # ---------------------------------------------------------------- continuous model
    def f(self, x: ArrayLike, u: ArrayLike, *, check: bool = True) -> FloatArray:
        r"""Continuous dynamics $\dot x = f(x, u)$, shape `(..., nx)` (broadcast batch)."""
        xa, ua = self._pair(x, u, check)
        batch, x2, u2 = self._flat_pair(xa, ua)
        out = np.empty((x2.shape[0], self.nx))
        self._kernels.derivatives(x2, u2, self._kernel_params, out, NO_MATRICES, NO_MATRICES, False)
        return out.reshape(*batch, self.nx)

    def jacobians(
        self, x: ArrayLike, u: ArrayLike, *, check: bool = True
    ) -> tuple[FloatArray, FloatArray]:
        r"""Analytic continuous Jacobians $A_c$ `(..., nx, nx)` and $B_c$ `(..., nx, nu)`.

        $A_c = \partial f / \partial x$ and $B_c = \partial f / \partial u$ at each
        `(x, u)` of the broadcast batch.
        """
        xa, ua = self._pair(x, u, check)
        batch, x2, u2 = self._flat_pair(xa, ua)
        m = x2.shape[0]
        a = np.empty((m, self.nx, self.nx))
        b = np.empty((m, self.nx, self.nu))
        f = np.empty((m, self.nx))
        self._kernels.derivatives(x2, u2, self._kernel_params, f, a, b, True)
        return a.reshape(*batch, self.nx, self.nx), b.reshape(*batch, self.nx, self.nu)

    @abstractmethod
    def kinetic_energy(self, x: ArrayLike) -> FloatArray:
        """Kinetic energy [J], shape `(...)`."""

    # ------------------------------------------------------------------- read-outs
    def position(self, x: ArrayLike) -> FloatArray:
        """World position $(p_x, p_y)$ [m], shape `(..., 2)`."""
        return self.validate_state(x)[..., :2].copy()

    @abstractmethod
    def heading(self, x: ArrayLike) -> FloatArray:
        r"""Heading $\psi$ [rad], shape `(...)` (zero for models without heading)."""

    def world_velocity(self, x: ArrayLike, *, check: bool = True) -> FloatArray:
        r"""World-frame velocity $(\dot p_x, \dot p_y)$ [m/s], shape `(..., 2)`.

        The position rows of `f` (they do not depend on the input); the OCA rows
        constrain it.
        """
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        batch = xa.shape[:-1]
        x2 = _kernel_array(xa, batch, self.nx)
        out = np.empty((x2.shape[0], 2))
        self._kernels.world_velocity(x2, self._kernel_params, out, NO_MATRICES, False)
        return out.reshape(*batch, 2)

    def world_velocity_into(self, X: FloatArray, out: FloatArray) -> None:
        """Unchecked `world_velocity` of `X (m, nx)` into `out (m, 2)` [m/s], one compiled call.

        Both C-contiguous float64 (the caller checked and shaped them, as the controller
        has for its plans at every step).
        """
        self._kernels.world_velocity(X, self._kernel_params, out, NO_MATRICES, False)

    def world_velocity_jacobian(self, x: ArrayLike, *, check: bool = True) -> FloatArray:
        """Jacobian of `world_velocity` with respect to `x`, shape `(..., 2, nx)`.

        The position rows of $A_c$.
        """
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        batch = xa.shape[:-1]
        x2 = _kernel_array(xa, batch, self.nx)
        m = x2.shape[0]
        w = np.empty((m, 2))
        out = np.empty((m, 2, self.nx))
        self._kernels.world_velocity(x2, self._kernel_params, w, out, True)
        return out.reshape(*batch, 2, self.nx)

    @abstractmethod
    def make_state(
        self, position: ArrayLike, velocity: ArrayLike = (0.0, 0.0), heading: ArrayLike = 0.0
    ) -> FloatArray:
        """Build a state `(..., nx)` from world position [m], velocity [m/s], heading [rad]."""

    @abstractmethod
    def brake_input(
        self, x: ArrayLike, time_constant: float = 0.5, *, check: bool = True
    ) -> FloatArray:
        """Return an input that decelerates the robot, within the input bounds."""

    @abstractmethod
    def max_speed(self) -> float:
        """Steady-state top world speed [m/s] (see the subclasses)."""

    @abstractmethod
    def fastest_rate(self) -> float:
        """Largest rate [1/s] of the velocity dynamics over the reachable envelope."""

    def min_substeps(self, dt: float, margin: float = 2.0) -> int:
        r"""Fewest RK4 sub-steps for period `dt` [s] with $h$ `fastest_rate()` $\le$ `margin`.

        RK4 is stable for $h \lambda$ up to 2.78 on the negative real axis and 2.83 on
        the imaginary axis; beyond that it diverges or, worse, settles on a wrong steady
        state. The default margin of 2 leaves room for the linearisation's own errors.
        """
        dt = check_dt(dt)
        margin = checks.number(margin, "margin", positive=True)
        return max(1, math.ceil(dt * self.fastest_rate() / margin - 1e-12))

    @abstractmethod
    def stage_regularisation(self) -> FloatArray:
        """Diagonal weights `(nx,)` of states to damp that have no reference."""

    @abstractmethod
    def params_dict(self) -> dict[str, Any]:
        """Keyword arguments that rebuild this model through `make_model`."""

    # ------------------------------------------------------------------- validation
    def validate_state(self, x: ArrayLike, name: str = "x") -> FloatArray:
        """Return `x` as a float array of shape `(..., nx)` of finite numbers.

        Raises
        ------
        vompc_edu.checks.InputError
            If the last axis is not `nx` long or any entry is not finite; the error's
            field is `name`.
        """
        return check_batch(x, name, self.nx, self.state_names)

    def validate_input(self, u: ArrayLike, name: str = "u") -> FloatArray:
        """Return `u` as a float array of shape `(..., nu)` of finite numbers."""
        return check_batch(u, name, self.nu, self.input_names)

    def clip_input(self, u: ArrayLike) -> FloatArray:
        """Clip `u` component-wise into `[-input_bound, input_bound]`."""
        arr = self.validate_input(u)
        return np.clip(arr, -self.input_bound, self.input_bound)

    def _resolve_substeps(self, substeps: int | None) -> int:
        return self.substeps if substeps is None else check_substeps(substeps)

    # ------------------------------------------------------------------- kernel calls
    def _pair(self, x: ArrayLike, u: ArrayLike, check: bool) -> tuple[FloatArray, FloatArray]:
        if check:
            return self.validate_state(x), self.validate_input(u)
        return np.asarray(x, dtype=np.float64), np.asarray(u, dtype=np.float64)

    def _flat_pair(
        self, xa: FloatArray, ua: FloatArray
    ) -> tuple[tuple[int, ...], FloatArray, FloatArray]:
        """Common batch shape of `x` and `u` and both flattened to kernel arguments."""
        batch = xa.shape[:-1]
        if ua.shape[:-1] != batch:
            batch = np.broadcast_shapes(batch, ua.shape[:-1])
        return batch, _kernel_array(xa, batch, self.nx), _kernel_array(ua, batch, self.nu)

    def _prepare(
        self, x: ArrayLike, u: ArrayLike, dt: Any, substeps: int | None, check: bool
    ) -> tuple[FloatArray, FloatArray, float, int]:
        xa, ua = self._pair(x, u, check)
        if check:
            return xa, ua, check_dt(dt), self._resolve_substeps(substeps)
        return xa, ua, float(dt), int(self.substeps if substeps is None else substeps)

    def _step_jacobians_flat(
        self, x: ArrayLike, u: ArrayLike, dt: Any, substeps: int | None, check: bool
    ) -> tuple[tuple[int, ...], FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Batch shape, flat `x`, `u` and the kernel's flat `x_next`, `A`, `B`."""
        xa, ua, dt, n = self._prepare(x, u, dt, substeps, check)
        batch, x2, u2 = self._flat_pair(xa, ua)
        m = x2.shape[0]
        x_next = np.empty((m, self.nx))
        a = np.empty((m, self.nx, self.nx))
        b = np.empty((m, self.nx, self.nu))
        finite = self._kernels.step_jacobians(x2, u2, self._kernel_params, dt / n, n, x_next, a, b)
        if check and not finite:
            raise _diverged(dt, n)
        return batch, x2, u2, x_next, a, b

    def linearise_into(
        self, X: FloatArray, U: FloatArray, dt: float, substeps: int, out: tuple
    ) -> bool:
        r"""Unchecked: the affine model and output map of every step, in one compiled call.

        `X (N, nx)`, `U (N, nu)` C-contiguous float64 (the caller checked them); `out` is
        `(x_next (N, nx), A (N, nx, nx), B (N, nx, nu), c (N, nx), C (N, 4, nx), e (N, 4))`,
        written in place: `step_with_jacobians` with $c = x^+ - A X - B U$ (`linearize`),
        and the output map of $x^+$, position rows and the world velocity's Jacobian $J$
        with `e = (0, 0, w(x^+) - J x^+)`. Returns whether every output is finite.
        """
        n = int(substeps)
        return self._kernels.linearise(X, U, self._kernel_params, dt / n, n, *out)

    def rollout_into(
        self, x0: FloatArray, U: FloatArray, dt: float, substeps: int, X: FloatArray, w: FloatArray
    ) -> bool:
        """Unchecked `rollout` of one state into `X (N+1, nx)`, world velocities `w (N, 2)`.

        `x0 (nx,)` and `U (N, nu)` are C-contiguous float64 (the caller checked them);
        `w[k]` is the world velocity of `X[k + 1]`. Returns whether `X` is finite (`w` is
        then written too).
        """
        n = int(substeps)
        X[0] = x0
        states = X[1:].reshape(U.shape[0], 1, self.nx)
        finite = self._kernels.rollout(
            X[:1], U.reshape(U.shape[0], 1, self.nu), self._kernel_params, dt / n, n, states
        )
        if finite:
            self._kernels.world_velocity(X[1:], self._kernel_params, w, NO_MATRICES, False)
        return bool(finite)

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
        """One period `dt` [s] of RK4 with `substeps` equal sub-steps, input held.

        Parameters
        ----------
        x : array_like, shape (..., nx)
            State at the start of the period.
        u : array_like, shape (..., nu)
            Input, held constant over the period (zero-order hold).
        dt : float
            Period [s], positive.
        substeps : int, optional
            Number of RK4 sub-steps; the model's default `substeps` if omitted.
        check : bool
            Validate the arguments and the result (`False` skips it for the hot loop).

        Returns
        -------
        ndarray, shape (..., nx)
            The state after `dt`.

        Raises
        ------
        ValueError
            With `check`, for invalid arguments or if the integration diverged
            (a non-finite result).
        """
        xa, ua, dt, n = self._prepare(x, u, dt, substeps, check)
        batch, x2, u2 = self._flat_pair(xa, ua)
        out = np.empty((1, x2.shape[0], self.nx))
        finite = self._kernels.rollout(x2, u2[None], self._kernel_params, dt / n, n, out)
        if check and not finite:
            raise _diverged(dt, n)
        return out.reshape(*batch, self.nx)

    def step_with_jacobians(
        self,
        x: ArrayLike,
        u: ArrayLike,
        dt: float,
        substeps: int | None = None,
        *,
        check: bool = True,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        r"""`step` and the exact Jacobians of that discrete RK4 map.

        $A = \partial x^+ / \partial x$ and $B = \partial x^+ / \partial u$ follow by the
        chain rule through every RK4 stage and sub-step from the analytic continuous
        Jacobians (no finite differences), so they are exact up to rounding for the
        discrete map.

        Returns
        -------
        x_next : ndarray, shape (..., nx)
        A : ndarray, shape (..., nx, nx)
        B : ndarray, shape (..., nx, nu)
        """
        batch, _, _, x_next, a, b = self._step_jacobians_flat(x, u, dt, substeps, check)
        nx, nu = self.nx, self.nu
        return x_next.reshape(*batch, nx), a.reshape(*batch, nx, nx), b.reshape(*batch, nx, nu)

    def linearize(
        self,
        x: ArrayLike,
        u: ArrayLike,
        dt: float,
        substeps: int | None = None,
        *,
        check: bool = True,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        r"""Affine model $x^+ \approx A x + B u + c$ of `step` around `(x, u)`.

        $A$ and $B$ are the exact discrete Jacobians (`step_with_jacobians`) and
        $c = \mathrm{step}(x, u) - A x - B u$, so the model is exact at the point and
        first-order accurate near it. Batched: `x (N, nx)`, `u (N, nu)` give
        `A (N, nx, nx)`, `B (N, nx, nu)`, `c (N, nx)`.
        """
        batch, x2, u2, x_next, a, b = self._step_jacobians_flat(x, u, dt, substeps, check)
        c = x_next - (a @ x2[:, :, None])[:, :, 0] - (b @ u2[:, :, None])[:, :, 0]
        nx, nu = self.nx, self.nu
        return a.reshape(*batch, nx, nx), b.reshape(*batch, nx, nu), c.reshape(*batch, nx)

    def linearize_trajectory(
        self,
        xs: ArrayLike,
        us: ArrayLike,
        dt: float,
        substeps: int | None = None,
        *,
        check: bool = True,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        r"""Linearise along a trajectory: successive linearisation of eq. (7).

        The MPC integrates eq. (7) over the horizon with the nonlinear $f$; in each
        control step it replaces the map $x_{k+1} = \mathrm{step}(x_k, u_k)$ by its affine
        model around the previous plan shifted by one step,
        $x_{k+1} \approx A_k x_k + B_k u_k + c_k$. Same as `linearize` with `xs (N, nx)`
        and `us (N, nu)` (`xs[k]` and `us[k]` are the linearisation point of step $k$).
        """
        if check:
            xa = self.validate_state(xs, "xs")
            ua = self.validate_input(us, "us")
            if xa.ndim != 2 or ua.ndim != 2 or xa.shape[0] != ua.shape[0]:
                raise InputError(
                    None,
                    f"xs and us must have shapes (N, {self.nx}) and (N, {self.nu}), "
                    f"got {xa.shape} and {ua.shape}",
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
        """Simulate `N` periods: `X[0] = x0`, `X[k+1] = step(X[k], us[k])`.

        One compiled call integrates the whole horizon.

        Parameters
        ----------
        x0 : array_like, shape (..., nx)
            Initial state (leading axes simulate several robots at once).
        us : array_like, shape (N, ..., nu)
            Inputs, one per period.
        dt : float
            Period [s], positive.
        substeps : int, optional
            RK4 sub-steps per period; the model's default `substeps` if omitted.
        check : bool
            Validate the arguments and the result.

        Returns
        -------
        ndarray, shape (N + 1, ..., nx)
        """
        if check:
            xa = self.validate_state(x0, "x0")
            ua = self.validate_input(us, "us")
            if ua.ndim < 2:
                raise InputError("us", f"must have shape (N, ..., {self.nu}), got {ua.shape}")
            dt = check_dt(dt)
            n = self._resolve_substeps(substeps)
        else:
            xa = np.asarray(x0, dtype=np.float64)
            ua = np.asarray(us, dtype=np.float64)
            dt = float(dt)
            n = int(self.substeps if substeps is None else substeps)
        horizon = ua.shape[0]
        batch = xa.shape[:-1]
        if ua.shape[1:-1] != batch:
            batch = np.broadcast_shapes(batch, ua.shape[1:-1])
        x2 = _kernel_array(xa, batch, self.nx)
        m = x2.shape[0]
        u3 = _kernel_array(ua, (horizon, *batch), self.nu).reshape(horizon, m, self.nu)
        out = np.empty((horizon + 1, m, self.nx))
        out[0] = x2
        finite = self._kernels.rollout(x2, u3, self._kernel_params, dt / n, n, out[1:])
        if check and not finite:
            raise _diverged(dt, n)
        return out.reshape(horizon + 1, *batch, self.nx)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params_dict().items())
        return f"{type(self).__name__}({args})"


# --------------------------------------------------------------------------------------
# world-quantity checks and parameter names
# --------------------------------------------------------------------------------------
def check_world_quantities(
    position: ArrayLike, velocity: ArrayLike, heading: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """World position `(..., 2)` [m], velocity `(..., 2)` [m/s] and heading `(...)` [rad]."""
    pos = check_batch(position, "position", 2)
    vel = check_batch(velocity, "velocity", 2)
    psi = checks.array(heading, "heading", np.shape(heading), None)
    try:
        np.broadcast_shapes(pos.shape[:-1], vel.shape[:-1], psi.shape)
    except ValueError:
        raise InputError(
            None,
            f"position {pos.shape}, velocity {vel.shape} and heading {psi.shape} do not broadcast",
        ) from None
    return pos, vel, psi


def check_params(params: Mapping[str, Any], known: list[str], model: str) -> None:
    """Raise naming the first of `params` that is not one of the `known` parameters."""
    unknown = sorted(set(params) - set(known))
    if unknown:
        hint = checks.closest(unknown[0], known)
        more = f" (did you mean {hint!r}?)" if hint else ""
        raise InputError(
            checks.field_path(None, unknown[0]),
            f"unknown parameter of model {model!r}{more}; known parameters: {', '.join(known)}",
        )
