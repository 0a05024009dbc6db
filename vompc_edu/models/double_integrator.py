"""A point mass in the plane, for the lectures."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from vompc_edu import checks
from vompc_edu.checks import InputError
from vompc_edu.models.base import (
    FloatArray,
    RobotModel,
    check_input_bound,
    check_params,
    check_substeps,
    check_world_quantities,
)
from vompc_edu.models.kernels import (
    Kernels,
    double_integrator_derivatives,
    double_integrator_linearise,
    double_integrator_rollout,
    double_integrator_step_jacobians,
    double_integrator_world_velocity,
)

__all__ = ["DoubleIntegrator"]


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
    _kernels = Kernels(
        double_integrator_rollout,
        double_integrator_step_jacobians,
        double_integrator_derivatives,
        double_integrator_world_velocity,
        double_integrator_linearise,
    )

    def __init__(
        self,
        mass: float = 1.0,
        input_bound: float | tuple[float, float] = (1.0, 1.0),
        max_speed: float | None = 1.0,
        linear_damping: float = 0.0,
        substeps: int = 1,
    ) -> None:
        self.mass = checks.number(mass, "mass", positive=True)
        self.linear_damping = checks.number(linear_damping, "linear_damping", nonnegative=True)
        if max_speed is None:
            if self.linear_damping == 0.0:
                raise InputError(
                    "max_speed", "must be given (positive) when linear_damping is zero, got None"
                )
            self._speed_cap = None
        else:
            self._speed_cap = checks.number(max_speed, "max_speed", positive=True)
        bound = np.array(check_input_bound(input_bound, 2), dtype=np.float64)
        bound.setflags(write=False)
        self.input_bound = bound
        self.substeps = check_substeps(substeps)
        self._kernel_params = np.array([self.mass, self.linear_damping])

    @classmethod
    def from_params(cls, **params: Any) -> DoubleIntegrator:
        """Build from keyword arguments (the constructor's)."""
        known = ["mass", "input_bound", "max_speed", "linear_damping", "substeps"]
        check_params(params, known, cls.name)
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
        pos, vel, _ = check_world_quantities(position, velocity, heading)
        pos, vel = np.broadcast_arrays(pos, vel)
        return np.concatenate((pos, vel), axis=-1)

    def brake_input(
        self, x: ArrayLike, time_constant: float = 0.5, *, check: bool = True
    ) -> FloatArray:
        r"""Braking force $F = -\mathrm{clip}(m v / T, -\mathrm{bound}, \mathrm{bound})$.

        It opposes the velocity, so $v \cdot F \le 0$.
        """
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        t = checks.number(time_constant, "time_constant", positive=True)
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
