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
(`asr_f_jac`, `double_integrator_f_jac`, in `vompc_edu.models.kernels`): from a float64
parameter vector it writes $f$ `(nx,)` and $[A_c \mid B_c]$ `(nx, nx + nu)`. One generic RK4
kernel integrates any such function over a batch of states, with `n` sub-steps and the input
held, optionally with the exact Jacobians of the discrete map; each model instantiates it in a few
two-line entry points (`asr_rollout`, `asr_step_jacobians`, ...) whose compiled code
numba caches next to that file (in `__pycache__`), so only the first run on a machine
compiles them, which takes a few seconds per model; later runs load them. The public
methods check and broadcast their arguments, flatten them to C-contiguous float64 arrays
(so that each entry point has a single compiled specialisation) and make one compiled
call: `f`, `jacobians`, `step`, `step_with_jacobians` and `world_velocity` loop over the
batch, `rollout` over the batch and the whole horizon.
"""

from __future__ import annotations

from typing import Any

from vompc_edu import checks
from vompc_edu.models.asr import WATER_DENSITY, ASRModel, ASRParams
from vompc_edu.models.base import RobotModel
from vompc_edu.models.double_integrator import DoubleIntegrator

__all__ = [
    "MODELS",
    "WATER_DENSITY",
    "ASRModel",
    "ASRParams",
    "DoubleIntegrator",
    "RobotModel",
    "make_model",
]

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
    checks.choice(name, "model", list(MODELS))
    return MODELS[name].from_params(**params)
