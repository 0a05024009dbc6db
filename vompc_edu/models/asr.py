"""The ASR's 3-DOF horizontal model (eqs. 1-3) and its physical parameters."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike

from vompc_edu import checks
from vompc_edu.checks import InputError
from vompc_edu.models.base import (
    FloatArray,
    RobotModel,
    check_batch,
    check_input_bound,
    check_params,
    check_substeps,
    check_world_quantities,
)
from vompc_edu.models.kernels import (
    Kernels,
    asr_derivatives,
    asr_linearise,
    asr_rollout,
    asr_step_jacobians,
    asr_world_velocity,
)

__all__ = ["WATER_DENSITY", "ASRModel", "ASRParams"]

WATER_DENSITY = 1000.0
"""Density of (fresh) water [kg/m^3]."""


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
                object.__setattr__(self, "input_bound", check_input_bound(self.input_bound, 3))
                continue
            positive = fld.name in self._POSITIVE
            value = checks.number(
                getattr(self, fld.name), fld.name, positive=positive, nonnegative=not positive
            )
            object.__setattr__(self, fld.name, value)
        for axis in ("surge", "sway", "yaw"):
            lin = getattr(self, f"linear_damping_{axis}")
            quad = getattr(self, f"quadratic_damping_{axis}")
            if lin == 0.0 and quad == 0.0:
                raise InputError(
                    None,
                    f"linear_damping_{axis} and quadratic_damping_{axis} are both zero: the "
                    "ASR needs some damping on every axis for a finite top speed "
                    "(use the double integrator for undamped dynamics)",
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
            checks.number(value, key, positive=True)
        checks.number(linear_damping, "linear_damping", nonnegative=True)
        checks.number(linear_yaw_damping, "linear_yaw_damping", nonnegative=True)
        bound = check_input_bound(input_bound, 3)
        if linear_yaw_damping * top_yaw_rate >= bound[2]:
            raise InputError(
                "top_yaw_rate",
                f"{top_yaw_rate!r} is out of reach: the linear yaw damping "
                f"{linear_yaw_damping!r} alone needs more than the yaw bound {bound[2]!r}",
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
    _kernels = Kernels(
        asr_rollout, asr_step_jacobians, asr_derivatives, asr_world_velocity, asr_linearise
    )

    def __init__(self, params: ASRParams | None = None, substeps: int = 4) -> None:
        if params is None:
            params = ASRParams()
        if not isinstance(params, ASRParams):
            raise InputError("params", f"must be ASRParams, got {checks.describe(params)}")
        self.params = params
        self.substeps = check_substeps(substeps)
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
        check_params(params, [*known, "substeps"], cls.name)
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
        nu = check_batch(nu, "nu", 3)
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
        nu = check_batch(nu, "nu", 3)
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
        pos, vel, psi = check_world_quantities(position, velocity, heading)
        c, s = np.cos(psi), np.sin(psi)
        u = c * vel[..., 0] + s * vel[..., 1]
        v = -s * vel[..., 0] + c * vel[..., 1]
        out = np.zeros((*np.broadcast_shapes(pos.shape[:-1], u.shape), 6))
        out[..., :2] = pos
        out[..., 2] = psi
        out[..., 3] = u
        out[..., 4] = v
        return out

    def brake_input(
        self, x: ArrayLike, time_constant: float = 0.5, *, check: bool = True
    ) -> FloatArray:
        r"""Braking input $\tau = -\mathrm{clip}(M \nu / T, -\mathrm{bound}, \mathrm{bound})$.

        It opposes each body velocity component and the yaw rate, so
        $\nu^T \tau \le 0$ and the kinetic energy falls faster than without input
        ($\dot T = \nu^T \tau - \nu^T D \nu$). Far from rest it saturates (full braking);
        within $T$ [s] of stopping it is proportional, so it does not chatter.
        """
        xa = self.validate_state(x) if check else np.asarray(x, dtype=np.float64)
        t = checks.number(time_constant, "time_constant", positive=True)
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
