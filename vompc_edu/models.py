r"""Robot models: the ASR's 3-DOF horizontal dynamics and a double integrator.

Every model shares one interface (`RobotModel`): continuous dynamics $\dot x = f(x, u)$
with analytic Jacobians, an RK4 discretisation with zero-order-hold input, the exact
Jacobians of that discrete map, and the affine model $x^+ \approx A x + B u + c$ that the
MPC uses for successive linearisation of eq. (7) around the previous plan. All functions
broadcast over leading batch axes: `x` is `(..., nx)` and `u` is `(..., nu)`.

The ASR model (eqs. 1-3)
------------------------
State $x = (p_x, p_y, \psi, u, v, r)$: world position [m], heading [rad], body-frame
surge and sway velocity [m/s] and yaw rate [rad/s]. Input $\tau = (\tau_u, \tau_v, \tau_r)$
[N, N, N m] in the body frame. With $\eta = (p_x, p_y, \psi)$ and $\nu = (u, v, r)$:

$$
\dot\eta = J(\psi)\,\nu, \qquad
J(\psi) = \begin{bmatrix} \cos\psi & -\sin\psi & 0 \\
                          \sin\psi & \cos\psi & 0 \\ 0 & 0 & 1 \end{bmatrix}, \qquad
M \dot\nu + C(\nu)\nu + D(\nu)\nu = \tau
$$

with $M = M_{RB} + M_A = \mathrm{diag}(m_{11}, m_{22}, m_{33})$ (rigid body plus added
mass), Fossen's skew-symmetric Coriolis-centripetal matrix for a body with its centre of
gravity at the origin

$$
C(\nu) = C_{RB}(\nu) + C_A(\nu) = \begin{bmatrix} 0 & 0 & -m_{22} v \\
    0 & 0 & m_{11} u \\ m_{22} v & -m_{11} u & 0 \end{bmatrix}
$$

and $D(\nu) = D_{lin} + D_{quad}\,\mathrm{diag}(|\nu_h|, |\nu_h|, |r|)$ with the horizontal
speed $|\nu_h| = \sqrt{u^2 + v^2}$: a sphere's drag opposes its velocity with a magnitude
set by its speed, whatever the direction of travel relative to its body axes (a per-axis
$|u| u, |v| v$ drag would make moving diagonally cheaper, which no sphere does). The
restoring term $g$ of eq. (2) is zero (neutral buoyancy). Written out, $f$ of eq. (3) is

$$
\begin{aligned}
\dot p_x &= \cos\psi\, u - \sin\psi\, v, \\
\dot p_y &= \sin\psi\, u + \cos\psi\, v, \\
\dot\psi &= r, \\
m_{11} \dot u &= \tau_u + m_{22} v r - (X_u + X_{uu} |\nu_h|)\, u, \\
m_{22} \dot v &= \tau_v - m_{11} u r - (Y_v + Y_{vv} |\nu_h|)\, v, \\
m_{33} \dot r &= \tau_r - (m_{22} - m_{11})\, u v - (N_r + N_{rr} |r|)\, r.
\end{aligned}
$$

Mapping to the paper: its eq. (1) writes $\dot\eta = v$ with $\eta = (x, y)$ and
$v = (u, v)$, i.e. the kinematics without the rotation $J(\psi)$. That is the special
case $\psi = 0$ (body axes aligned with the world axes); we keep the heading so that
body-frame thrust and damping act correctly when the robot turns. Because $C$ is
skew-symmetric, $\nu^T C \nu = 0$: the kinetic energy $T = \frac12 \nu^T M \nu$ changes only
through damping and input, $\dot T = \nu^T \tau - \nu^T D(\nu)\, \nu$. For a sphere
($m_{11} = m_{22}$) the Coriolis terms exactly cancel the turning of the body frame: the
world velocity $w = R(\psi) (u, v)$ obeys
$m_{11} \dot w = R(\psi) (\tau_u, \tau_v) - (X_u + X_{uu} |w|)\, w$ (isotropic drag, equal
surge and sway coefficients) whatever the yaw rate, and thrust acts along both body
axes, so every world direction can be driven at any heading; only the orientation of the
box $|\tau_u|, |\tau_v| \le 4.2$ N depends on $\psi$. The heading is free, which is why
the MPC only damps the yaw rate (`RobotModel.stage_regularisation`).

Compiled kernels
----------------
Each model states its continuous dynamics and their analytic Jacobians once, in a
numba-compiled function of one state that reads like the equations above
(`_asr_f_jac`, `_double_integrator_f_jac`): from a float64 parameter vector it writes
$f$ `(nx,)` and $[A_c \mid B_c]$ `(nx, nx + nu)`. One generic RK4 kernel integrates any
such function over a batch of states, with `n` sub-steps and the input held, optionally
with the exact Jacobians of the discrete map; each model instantiates it in a few
two-line entry points (`_asr_rollout`, `_asr_step_jacobians`, ...) whose compiled code
numba caches next to this file (in `__pycache__`), so only the first run on a machine
compiles them, which takes a few seconds per model; later runs load them. The public
methods check and broadcast their arguments, flatten them to C-contiguous float64 arrays
(so that each entry point has a single compiled specialisation) and make one compiled
call: `f`, `jacobians`, `step`, `step_with_jacobians` and `world_velocity` loop over the
batch, `rollout` over the batch and the whole horizon.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np
from numba import njit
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


# --------------------------------------------------------------------------------------
# argument checks
# --------------------------------------------------------------------------------------
def _as_float_array(value: ArrayLike, name: str) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be an array of numbers, got {value!r}") from exc
    return arr


@njit(cache=True, error_model="numpy")
def _all_finite(flat):
    finite = True
    for value in flat:
        finite &= math.isfinite(value)
    return finite


def _check_finite_array(arr: FloatArray, name: str) -> None:
    # compiled: `np.isfinite(arr).all()` costs microseconds on the few numbers of a state
    flat = arr.reshape(-1)
    if not flat.flags.writeable:
        flat = flat.copy()  # one compiled specialisation (writeable) only
    if not _all_finite(flat):
        raise ValueError(f"{name} must be finite, got non-finite entries in {arr!r}")


def _check_number(name: str, value: Any, *, minimum: str = "any") -> float:
    """Return `value` as float after checking it is a finite real number.

    `minimum` is `"positive"`, `"non-negative"` or `"any"`.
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
    """Input bound: a positive finite scalar (same for every input) or `size` of them."""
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
# compiled kernels, generic over the model's dynamics
# --------------------------------------------------------------------------------------
# A model's dynamics is a compiled function `dynamics(x, u, p, f, jac, with_jac)` of one
# state `x (nx,)` and input `u (nu,)` with parameter vector `p`: it writes `f (nx,)` and,
# with `with_jac`, the structurally non-zero entries of `jac = [A_c | B_c] (nx, nx + nu)`
# (the kernels zero `jac` once, so the structural zeros are never written). The generic
# kernels below are inlined into each model's cached entry points (numba cannot cache a
# kernel that receives a compiled function as a run-time argument, and its dispatch
# would cost microseconds per call), which also makes `nx`, `nu` compile-time constants.
_jit = njit(cache=True, error_model="numpy")
_inline = njit(inline="always", error_model="numpy")

# Classical RK4: stage i is evaluated at X_i = x + NODE[i] h k_{i-1}, and the sub-step is
# x+ = x + h sum_i WEIGHT[i] k_i.
_RK4_NODE = (0.0, 0.5, 0.5, 1.0)
_RK4_WEIGHT = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)


@_inline
def _rk4_advance(dynamics, x, u, p, h, n, xi, k, acc, jac):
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
            w = _RK4_WEIGHT[stage] * h
            for i in range(nx):
                acc[i] += w * k[i]
            if stage < 3:
                a = _RK4_NODE[stage + 1] * h
                for i in range(nx):
                    xi[i] = x[i] + a * k[i]
        for i in range(nx):
            x[i] += acc[i]


@_inline
def _rollout_kernel(dynamics, nx, nu, x0, us, p, h, n, out):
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
            _rk4_advance(dynamics, x, us[t, b], p, h, n, xi, k, acc, jac)
            for i in range(nx):
                out[t, b, i] = x[i]
                finite &= math.isfinite(x[i])
    return finite


@_inline
def _step_jacobians_kernel(dynamics, nx, nu, npos, x0, u, p, h, n, out_x, out_a, out_b):
    r"""RK4 step of each state `x0[b]` under `u[b]` and its exact Jacobians `out_a`, `out_b`.

    The sensitivity $S = \partial x / \partial (x_0, u)$ `(nx, nx + nu)` starts at
    $[I \mid 0]$ and follows the chain rule through the stages: for stage point
    $X_i = x + a_i h k_{i-1}$ it is $S_i = S + a_i h K_{i-1}$, and
    $K_i = [A_c \mid B_c](X_i) \begin{bmatrix} S_i \\ 0 \;\; I \end{bmatrix}
    = A_c S_i + [0 \mid B_c]$; a sub-step ends with $x \mathrel{+}= h \sum_i b_i k_i$,
    $S \mathrel{+}= h \sum_i b_i K_i$. The state arithmetic is that of `_rk4_advance`, so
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
                w = _RK4_WEIGHT[stage] * h
                for i in range(nx):
                    acc[i] += w * k[i]
                    for j in range(npos, nz):
                        acc_s[i, j] += w * kk[i, j]
                if stage < 3:
                    a = _RK4_NODE[stage + 1] * h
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


@_inline
def _derivatives_kernel(dynamics, nx, nu, x, u, p, out_f, out_a, out_b, with_jac):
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


@_inline
def _world_velocity_kernel(dynamics, nx, nu, x, p, out_w, out_j, with_jac):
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


_NO_MATRICES = np.empty((0, 0, 0))  # placeholder output where a kernel skips the Jacobians


@dataclass(frozen=True)
class _Kernels:
    """A model's compiled entry points (see "Compiled kernels" in the module docstring)."""

    rollout: Callable[..., bool]
    step_jacobians: Callable[..., bool]
    derivatives: Callable[..., None]
    world_velocity: Callable[..., None]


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

    _kernels: ClassVar[_Kernels]
    _kernel_params: FloatArray  # float64 parameter vector of the compiled dynamics

    # ---------------------------------------------------------------- continuous model
    def f(self, x: ArrayLike, u: ArrayLike, *, check: bool = True) -> FloatArray:
        r"""Continuous dynamics $\dot x = f(x, u)$, shape `(..., nx)` (broadcast batch)."""
        xa, ua = self._pair(x, u, check)
        batch, x2, u2 = self._flat_pair(xa, ua)
        out = np.empty((x2.shape[0], self.nx))
        self._kernels.derivatives(
            x2, u2, self._kernel_params, out, _NO_MATRICES, _NO_MATRICES, False
        )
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
        self._kernels.world_velocity(x2, self._kernel_params, out, _NO_MATRICES, False)
        return out.reshape(*batch, 2)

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
    def brake_input(self, x: ArrayLike, time_constant: float = 0.5) -> FloatArray:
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
        dt = _check_dt(dt)
        margin = _check_number("margin", margin, minimum="positive")
        return max(1, math.ceil(dt * self.fastest_rate() / margin - 1e-12))

    @abstractmethod
    def stage_regularisation(self) -> FloatArray:
        """Diagonal weights `(nx,)` of states to damp that have no reference."""

    @abstractmethod
    def params_dict(self) -> dict[str, Any]:
        """Keyword arguments that rebuild this model through `make_model`."""

    # ------------------------------------------------------------------- validation
    def validate_state(self, x: ArrayLike, name: str = "x") -> FloatArray:
        """Return `x` as a float array of shape `(..., nx)`; raise `ValueError` if not.

        Raises
        ------
        ValueError
            If the last axis is not `nx` long or any entry is not finite; the message
            names `name`.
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
        """Return `u` as a float array of shape `(..., nu)`; raise `ValueError` if not."""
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
        """Clip `u` component-wise into `[-input_bound, input_bound]`."""
        arr = self.validate_input(u)
        return np.clip(arr, -self.input_bound, self.input_bound)

    def _resolve_substeps(self, substeps: int | None) -> int:
        return self.substeps if substeps is None else _check_substeps(substeps)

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
            return xa, ua, _check_dt(dt), self._resolve_substeps(substeps)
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
                raise ValueError(f"us must have shape (N, ..., {self.nu}), got {ua.shape}")
            dt = _check_dt(dt)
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
    """Model coefficients of a neutrally buoyant sphere (see `ASRParams.from_sphere`)."""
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
    r"""Physical parameters of the ASR 3-DOF horizontal model (eqs. 2-3).

    The seed paper gives no numbers. The defaults describe a neutrally buoyant sphere
    of 0.3 m diameter in water, the size of the amphibious spherical robot of Xing et
    al. (the paper's ref. [20]); they are derived in `from_sphere`, which a lecture
    can call with other sizes. Symbols in brackets follow Fossen's notation (his
    $X_{\dot u}$, $X_u$, ... are the negatives of the positive numbers stored here).
    Change a value with `dataclasses.replace(params, mass=...)`; every value is checked.
    """

    mass: float = _D["mass"]
    r"""Rigid-body mass $m$ [kg]: $\rho V$ of the 0.3 m sphere (neutral buoyancy), 14.1 kg."""
    yaw_inertia: float = _D["yaw_inertia"]
    r"""Rigid-body yaw inertia $I_z$ [kg m^2]: $0.3\, m R^2$ = 0.095 kg m^2. A thin hull
    with 30 % of the mass ($\frac23 m R^2$) around a uniform core of radius $0.6 R$ holding
    the rest ($\frac25 m (0.6 R)^2$) gives $0.30\, m R^2$, between a uniform ball (0.4) and
    a mass concentrated at the centre."""
    added_mass_surge: float = _D["added_mass_surge"]
    r"""Added mass in surge $-X_{\dot u}$ [kg]: $\frac12 \rho V$ (potential flow round a sphere)."""
    added_mass_sway: float = _D["added_mass_sway"]
    r"""Added mass in sway $-Y_{\dot v}$ [kg]: $\frac12 \rho V$, equal to surge by symmetry."""
    added_inertia_yaw: float = _D["added_inertia_yaw"]
    r"""Added yaw inertia $-N_{\dot r}$ [kg m^2]: zero, a sphere spinning about its centre
    displaces no fluid."""
    linear_damping_surge: float = _D["linear_damping_surge"]
    r"""Linear surge damping $-X_u$ [N s/m]: small (1 N s/m); dominates the quadratic term
    only below about 0.06 m/s, and keeps a finite decay time $m_{11} / X_u$ of about 21 s
    at rest, so the model linearised at rest is strictly stable."""
    linear_damping_sway: float = _D["linear_damping_sway"]
    r"""Linear sway damping $-Y_v$ [N s/m]: as surge (symmetry)."""
    linear_damping_yaw: float = _D["linear_damping_yaw"]
    r"""Linear yaw damping $-N_r$ [N m s]: small (0.1 N m s), same role as in surge."""
    quadratic_damping_surge: float = _D["quadratic_damping_surge"]
    r"""Quadratic surge drag $-X_{|u|u}$ [N s^2/m^2]: $\frac12 \rho C_d A$ with $C_d = 0.47$
    (smooth sphere, subcritical Reynolds number, about 1e5 at 0.4 m/s) and
    $A = \pi R^2$: 16.6 kg/m. Top speed under 4.2 N: 0.47 m/s."""
    quadratic_damping_sway: float = _D["quadratic_damping_sway"]
    r"""Quadratic sway drag $-Y_{|v|v}$ [N s^2/m^2]: as surge (symmetry)."""
    quadratic_damping_yaw: float = _D["quadratic_damping_yaw"]
    r"""Quadratic yaw drag $-N_{|r|r}$ [N m s^2]: chosen so that the full 4.2 N m yaw
    torque gives a top yaw rate of one turn per second ($2\pi$ rad/s): 0.090 N m s^2. A bare
    sphere has almost no yaw drag; protruding leg and thruster housings of a few tens of
    cm^2 at about 0.17 m from the axis give the same order. A slower top rate would make
    the yaw mode stiffer: its fastest rate $(N_r + 2 N_{rr} r_{max}) / I_z$ is 13 1/s here,
    which RK4 integrates stably with sub-steps up to 0.2 s."""
    input_bound: tuple[float, float, float] = (4.2, 4.2, 4.2)
    r"""Symmetric bounds of $(\tau_u, \tau_v, \tau_r)$ [N, N, N m], the $\pm 4.2$ of the paper's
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

        With radius $R$, volume $V = \frac43 \pi R^3$ and fluid density $\rho$:

        * $m = \rho V$ (neutral buoyancy, the paper's $g = 0$);
        * added mass $\frac12 \rho V$ in surge and sway, none in yaw (potential flow);
        * $I_z$ = `inertia_factor` $\cdot\, m R^2$;
        * quadratic drag $\frac12 \rho C_d \pi R^2$ in surge and sway;
        * quadratic yaw drag such that the yaw bound gives `top_yaw_rate`:
          $N_r r_{max} + N_{rr} r_{max}^2 = \tau_{r,max}$.

        Parameters
        ----------
        diameter : float
            Sphere diameter [m].
        fluid_density : float
            $\rho$ [kg/m^3].
        drag_coefficient : float
            $C_d$ of the sphere [-].
        inertia_factor : float
            $I_z / (m R^2)$ [-]: 0.4 for a uniform ball, 2/3 for a thin shell.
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
        """Plain mapping of the fields (`input_bound` as a list), e.g. for TOML export."""
        data: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self)}
        data["input_bound"] = list(self.input_bound)
        return data


@_jit
def _asr_f_jac(x, tau, p, f, jac, with_jac):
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


# entry points: nx = 6, nu = 3; f does not depend on the first 2 states (the position)
@_jit
def _asr_rollout(x0, us, p, h, n, out):
    return _rollout_kernel(_asr_f_jac, 6, 3, x0, us, p, h, n, out)


@_jit
def _asr_step_jacobians(x0, u, p, h, n, out_x, out_a, out_b):
    return _step_jacobians_kernel(_asr_f_jac, 6, 3, 2, x0, u, p, h, n, out_x, out_a, out_b)


@_jit
def _asr_derivatives(x, u, p, out_f, out_a, out_b, with_jac):
    _derivatives_kernel(_asr_f_jac, 6, 3, x, u, p, out_f, out_a, out_b, with_jac)


@_jit
def _asr_world_velocity(x, p, out_w, out_j, with_jac):
    _world_velocity_kernel(_asr_f_jac, 6, 3, x, p, out_w, out_j, with_jac)


class ASRModel(RobotModel):
    r"""The ASR's 3-DOF horizontal model (eqs. 1-3 with the heading; module docstring).

    Parameters
    ----------
    params : ASRParams, optional
        Physical parameters; the 0.3 m sphere of `ASRParams` by default.
    substeps : int
        Default RK4 sub-steps per period. The fastest mode of the default parameters,
        the yaw rate near its top value, decays at about 13 1/s (`fastest_rate`);
        RK4 is stable for $13 h \le 2.78$, so four sub-steps suffice for periods up to
        0.8 s, and `min_substeps` gives four for the MPC's default 0.5 s.
    """

    name = "asr"
    nx = 6
    nu = 3
    state_names = ("px", "py", "psi", "u", "v", "r")
    input_names = ("tau_u", "tau_v", "tau_r")
    _kernels = _Kernels(_asr_rollout, _asr_step_jacobians, _asr_derivatives, _asr_world_velocity)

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
        self._kernel_params = np.concatenate((self._mdiag, self._lin, self._quad))

    @classmethod
    def from_params(cls, **params: Any) -> ASRModel:
        """Build from flat keyword arguments: `ASRParams` fields and `substeps`."""
        known = [f.name for f in fields(ASRParams)]
        substeps = params.pop("substeps", 4)
        _reject_unknown(params, [*known, "substeps"], cls.name)
        return cls(ASRParams(**params), substeps=substeps)

    def params_dict(self) -> dict[str, Any]:
        """Keyword arguments that rebuild this model through `make_model`."""
        return {**self.params.to_dict(), "substeps": self.substeps}

    # ------------------------------------------------------------------ matrices
    def mass_matrix(self) -> FloatArray:
        r"""$M = M_{RB} + M_A = \mathrm{diag}(m + a_u, m + a_v, I_z + a_r)$, shape (3, 3)."""
        return np.diag(self._mdiag)

    def coriolis_matrix(self, nu: ArrayLike) -> FloatArray:
        r"""$C(\nu) = C_{RB}(\nu) + C_A(\nu)$ (module docstring), shape `(..., 3, 3)`.

        Fossen's skew-symmetric parametrisation for a body with the centre of gravity
        at the origin, $C_{RB}$ with $m$ and $C_A$ with the added masses.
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
        r"""Damping matrix $D(\nu)$ (module docstring), shape `(..., 3, 3)`.

        $D(\nu) = D_{lin} + D_{quad}\,\mathrm{diag}(|\nu_h|, |\nu_h|, |r|)$ with
        $|\nu_h| = \sqrt{u^2 + v^2}$.
        """
        nu = _as_float_array(nu, "nu")
        speed = np.hypot(nu[..., 0], nu[..., 1])
        d = self._lin + self._quad * np.stack((speed, speed, np.abs(nu[..., 2])), axis=-1)
        out = np.zeros((*nu.shape[:-1], 3, 3))
        idx = np.arange(3)
        out[..., idx, idx] = d
        return out

    def kinetic_energy(self, x: ArrayLike) -> FloatArray:
        r"""$T = \frac12 \nu^T M \nu$ [J], added mass included, shape `(...)`."""
        nu = self.validate_state(x)[..., 3:]
        return 0.5 * np.sum(self._mdiag * nu * nu, axis=-1)

    # ------------------------------------------------------------------ read-outs
    def heading(self, x: ArrayLike) -> FloatArray:
        r"""Heading $\psi$ [rad], shape `(...)`."""
        return self.validate_state(x)[..., 2].copy()

    def make_state(
        self, position: ArrayLike, velocity: ArrayLike = (0.0, 0.0), heading: ArrayLike = 0.0
    ) -> FloatArray:
        r"""State with world position [m], world velocity [m/s], heading [rad], $r = 0$.

        The body velocity is $(u, v) = R(\psi)^T$ `velocity`.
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
        r"""Braking input $\tau = -\mathrm{clip}(M \nu / T, -\mathrm{bound}, \mathrm{bound})$.

        It opposes each body velocity component and the yaw rate, so
        $\nu^T \tau \le 0$ and the kinetic energy falls faster than without input
        ($\dot T = \nu^T \tau - \nu^T D \nu$). Far from rest it saturates (full braking);
        within $T$ [s] of stopping it is proportional, so it does not chatter.
        """
        xa = self.validate_state(x)
        t = _check_number("time_constant", time_constant, minimum="positive")
        return -np.clip(self._mdiag * xa[..., 3:] / t, -self.input_bound, self.input_bound)

    def max_speed(self) -> float:
        r"""Top speed [m/s] driving straight along a body axis at its input bound.

        Along surge ($v = r = 0$) the Coriolis and Munk terms vanish and the damping
        balance $X_u u + X_{uu} u^2 = \tau_{u,max}$ gives
        $u = (-X_u + \sqrt{X_u^2 + 4 X_{uu} \tau_{max}}) / (2 X_{uu})$; the same holds in
        sway. Returns the larger of the two. Driving diagonally with both forces at their
        bounds is faster (by up to $\sqrt 2$ for a sphere), because the bounds are per
        component.
        """
        return max(self._axis_top_speed(0), self._axis_top_speed(1))

    def _axis_top_speed(self, axis: int) -> float:
        """Root of `lin s + quad s^2 = bound` for body axis 0, 1 or 2."""
        lin, quad = float(self._lin[axis]), float(self._quad[axis])
        bound = float(self.input_bound[axis])
        if quad == 0.0:
            return bound / lin
        # the cancellation-free form of (-lin + sqrt(lin^2 + 4 quad bound)) / (2 quad)
        return 2.0 * bound / (lin + math.sqrt(lin * lin + 4.0 * quad * bound))

    def max_yaw_rate(self) -> float:
        r"""Steady yaw rate [rad/s] under the full yaw torque.

        The root of $N_r r + N_{rr} r^2 = \tau_{r,max}$.
        """
        return self._axis_top_speed(2)

    def fastest_rate(self) -> float:
        r"""Largest rate [1/s] of the velocity dynamics over the reachable envelope.

        Decay rate of each body axis at its top speed, $(lin + 2\, quad\, s_{top}) / m_{ii}$,
        and the surge-sway pair's coupled mode $|-decay \pm i r|$ at the top yaw rate
        (the Coriolis terms turn the body velocity at rate $r$).
        """
        decay = [
            (float(self._lin[i]) + 2.0 * float(self._quad[i]) * self._axis_top_speed(i))
            / float(self._mdiag[i])
            for i in range(3)
        ]
        coupled = math.hypot(max(decay[:2]), self.max_yaw_rate())
        return max(*decay, coupled)

    def stage_regularisation(self) -> FloatArray:
        r"""`(0, 0, 0, 0, 0, 1)`: damp the yaw rate $r$.

        A sphere's heading is free (it has no preferred direction of travel), so the
        formation cost gives no reference for $\psi$ or $r$. Left alone, the MPC may
        spin the robot at no cost in the linear model, which wastes energy and makes
        the prediction leave the region where the linearisation holds (the rotation
        $J(\psi)$ is the strongest nonlinearity).
        """
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, 1.0])


# --------------------------------------------------------------------------------------
# double integrator
# --------------------------------------------------------------------------------------
@_jit
def _double_integrator_f_jac(x, force, p, f, jac, with_jac):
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


# entry points: nx = 4, nu = 2; f does not depend on the first 2 states (the position)
@_jit
def _double_integrator_rollout(x0, us, p, h, n, out):
    return _rollout_kernel(_double_integrator_f_jac, 4, 2, x0, us, p, h, n, out)


@_jit
def _double_integrator_step_jacobians(x0, u, p, h, n, out_x, out_a, out_b):
    return _step_jacobians_kernel(
        _double_integrator_f_jac, 4, 2, 2, x0, u, p, h, n, out_x, out_a, out_b
    )


@_jit
def _double_integrator_derivatives(x, u, p, out_f, out_a, out_b, with_jac):
    _derivatives_kernel(_double_integrator_f_jac, 4, 2, x, u, p, out_f, out_a, out_b, with_jac)


@_jit
def _double_integrator_world_velocity(x, p, out_w, out_j, with_jac):
    _world_velocity_kernel(_double_integrator_f_jac, 4, 2, x, p, out_w, out_j, with_jac)


class DoubleIntegrator(RobotModel):
    r"""Point mass in the plane: $\dot p = v$, $m \dot v = F - c v$ (for the lectures).

    State $(p_x, p_y, v_x, v_y)$ [m, m, m/s, m/s], input $(f_x, f_y)$ [N], all in the
    world frame. With zero damping the RK4 discretisation with zero-order-hold input is
    exact (the solution is a quadratic polynomial in time, which RK4 integrates exactly):
    $p^+ = p + v\, dt + F\, dt^2 / (2 m)$, $v^+ = v + F\, dt / m$.

    Parameters
    ----------
    mass : float
        $m$ [kg], positive.
    input_bound : float or tuple of 2 floats
        Bound on $|f_x|, |f_y|$ [N].
    max_speed : float or None
        Speed cap [m/s] reported by `max_speed` (an undamped point mass has no
        top speed; callers use this to scale obstacle speeds). `None` is allowed with
        positive damping and then means the terminal speed.
    linear_damping : float
        $c$ [N s/m], non-negative.
    substeps : int
        Default RK4 sub-steps (1: exact without damping).
    """

    name = "double_integrator"
    nx = 4
    nu = 2
    state_names = ("px", "py", "vx", "vy")
    input_names = ("fx", "fy")
    _kernels = _Kernels(
        _double_integrator_rollout,
        _double_integrator_step_jacobians,
        _double_integrator_derivatives,
        _double_integrator_world_velocity,
    )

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
        self._kernel_params = np.array([self.mass, self.linear_damping])

    @classmethod
    def from_params(cls, **params: Any) -> DoubleIntegrator:
        """Build from keyword arguments (the constructor's)."""
        known = ["mass", "input_bound", "max_speed", "linear_damping", "substeps"]
        _reject_unknown(params, known, cls.name)
        return cls(**params)

    def params_dict(self) -> dict[str, Any]:
        """Keyword arguments that rebuild this model through `make_model`."""
        return {
            "mass": self.mass,
            "input_bound": [float(b) for b in self.input_bound],
            "max_speed": self._speed_cap,
            "linear_damping": self.linear_damping,
            "substeps": self.substeps,
        }

    def kinetic_energy(self, x: ArrayLike) -> FloatArray:
        r"""$\frac12 m |v|^2$ [J], shape `(...)`."""
        vel = self.validate_state(x)[..., 2:]
        return 0.5 * self.mass * np.sum(vel * vel, axis=-1)

    def heading(self, x: ArrayLike) -> FloatArray:
        """Zeros of shape `(...)`: a point mass has no heading."""
        return np.zeros(self.validate_state(x).shape[:-1])

    def make_state(
        self, position: ArrayLike, velocity: ArrayLike = (0.0, 0.0), heading: ArrayLike = 0.0
    ) -> FloatArray:
        """State $(p_x, p_y, v_x, v_y)$; `heading` is checked and ignored."""
        pos, vel, _ = _check_world_quantities(position, velocity, heading)
        pos, vel = np.broadcast_arrays(pos, vel)
        return np.concatenate((pos, vel), axis=-1)

    def brake_input(self, x: ArrayLike, time_constant: float = 0.5) -> FloatArray:
        r"""Braking force $F = -\mathrm{clip}(m v / T, -\mathrm{bound}, \mathrm{bound})$.

        It opposes the velocity, so $v \cdot F \le 0$.
        """
        xa = self.validate_state(x)
        t = _check_number("time_constant", time_constant, minimum="positive")
        return -np.clip(self.mass * xa[..., 2:] / t, -self.input_bound, self.input_bound)

    def max_speed(self) -> float:
        """Top speed [m/s]: the smaller of the `max_speed` cap and the terminal speed.

        With damping $c > 0$ the terminal speed along an axis is $F_{max} / c$ (the
        larger axis is taken); without damping only the cap applies.
        """
        terminal = math.inf
        if self.linear_damping > 0.0:
            terminal = float(np.max(self.input_bound)) / self.linear_damping
        if self._speed_cap is None:
            return terminal
        return min(self._speed_cap, terminal)

    def fastest_rate(self) -> float:
        """$c / m$ [1/s]: the velocity decay rate (zero without damping)."""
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
        `"asr"` or `"double_integrator"`.
    **params
        For `"asr"`: any `ASRParams` field and `substeps`; for
        `"double_integrator"`: the `DoubleIntegrator` constructor's arguments.

    Raises
    ------
    ValueError
        For an unknown model name (the message lists the known ones) or an unknown or
        invalid parameter (the message names it).
    """
    if not isinstance(name, str) or name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known models: {', '.join(MODELS)}")
    return MODELS[name].from_params(**params)
