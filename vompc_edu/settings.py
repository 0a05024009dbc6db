r"""Settings of the VO-MPC controller: horizon, periods, cost weights, solver choice.

The cost of the paper's eq. (4) is discretised over the horizon $k = 1..N$ as

$$
J_i = \sum_{k=1}^{N} \Big( w_p \|p_k - (p_r(t_k) + d_i)\|^2
      + w_v \|v_k - v_r(t_k)\|^2
      + w_f \sum_j a_{ij} \|p_k - \hat p_{j,k} - (d_i - d_j)\|^2
      + w_g\, x_k^T \operatorname{diag}(g)\, x_k \Big)
      + \sum_{k=0}^{N-1} w_u \|\tau_k\|^2
      + \rho \textstyle\sum s + \tfrac{\sigma}{2} \|s\|^2
$$

with the last stage's position and velocity weights multiplied by `terminal`. The
tracking terms are eq. (6), the formation term eq. (5), the input term eq. (8); $g$ is the
model's `stage_regularisation()` (the ASR's yaw rate) and $s$ the slack of the soft OCA
rows of eq. (13).
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from vompc_edu import checks
from vompc_edu.checks import BOUNDS, Bound, InputError

__all__ = ["BACKEND_NAMES", "CostWeights", "MPCSettings"]

BACKEND_NAMES = ("direct", "qpsolvers", "cvxpy")
GUESS_KINDS = ("rollout", "shifted")
_SOLVER_NAME = re.compile(r"[a-z][a-z0-9_]*")
MAX_HORIZON = int(BOUNDS["horizon"].high)
"""Largest accepted number of prediction steps (`BOUNDS["horizon"]`)."""
MAX_ITERATIONS = int(BOUNDS["iterations"].high)
"""Largest accepted `max_iterations` and `substeps` (`BOUNDS["iterations"]`)."""
MAX_HALFPLANE_SLOTS = int(BOUNDS["slots"].high)
"""Largest accepted `halfplane_slots` (`BOUNDS["slots"]`)."""


@dataclass(frozen=True)
class CostWeights:
    """Weights of the discretised cost (module docstring); all non-negative.

    The defaults were chosen on the paper's scenarios with the ASR model: position error in
    metres dominates, the input term keeps `|tau|` well inside its 4.2 N bound in steady
    state, and the slack weight makes the L1 penalty exact for the OCA rows met there.
    """

    position: float = 10.0
    """`w_p` [1/m^2]: formation-slot tracking, eq. (6)."""
    velocity: float = 2.0
    """`w_v` [s^2/m^2]: tracking of the leader's velocity, eq. (6)."""
    formation: float = 2.0
    """`w_f` [1/m^2]: relative position to each neighbour's prediction, eq. (5)."""
    input: float = 0.05
    """`w_u` [1/N^2]: input energy, eq. (8)."""
    regularisation: float = 100.0
    """`w_g`: damping of states without a reference (the ASR's yaw rate). It also keeps the
    plan where the linearisation holds: with weaker damping the QP turns the hull to redirect
    saturated thrust (a first-order effect of the heading) further than the linear model is
    valid, and the successive linearisation diverges."""
    terminal: float = 5.0
    """Factor on the last stage's position and velocity weights."""
    slack: float = 1e4
    """`rho` [s/m]: exact (L1) penalty on OCA slack; large enough to exceed the OCA rows'
    multipliers on the packaged scenarios, so slack is used only where no input meets a row."""
    slack_quadratic: float = 1.0
    """`sigma` [s^2/m^2]: small quadratic on slack, so the QP is strictly convex."""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = checks.number(
                getattr(self, f.name), f"weights.{f.name}", "weight", nonnegative=True
            )
            object.__setattr__(self, f.name, value)  # 5 and 5.0 give one record
        if self.terminal <= 0:
            raise InputError("weights.terminal", f"must be positive, got {self.terminal!r}")


@dataclass(frozen=True)
class MPCSettings:
    """Settings of one robot's VO-MPC (the paper's eq. 14 and Algorithm 1)."""

    horizon: int = 20
    """`N`: number of prediction steps."""
    dt: float = 0.5
    """Control period `t_s` [s]; also the period of the discretised dynamics."""
    tau: float = 2.0
    """VO time horizon `t_h` of eq. (11) [s]. The paper gives none; 2 s (four control
    periods) measured best with the default rows (docs/vo-vs-mpc.md): a longer horizon
    makes the first row forbid velocities that the plan would turn away from in time, and
    with two obstacles at once the rows then leave no reachable velocity."""
    weights: CostWeights = field(default_factory=CostWeights)
    avoid_obstacles: bool = True
    """Add the OCA rows of eq. (13) for every obstacle; off gives the paper's scenario-1 MPC."""
    avoid_robots: bool = True
    """Add reciprocal OCA rows between formation members."""
    obstacle_responsibility: float = 1.0
    """Share of the escape vector taken against a non-cooperative obstacle (the paper: 1)."""
    robot_responsibility: float = 0.5
    """Share taken against another robot running the same controller (ORCA: 1/2)."""
    passing_angle: float = 0.1
    """Pass on the right [rad]: every OCA half-plane is turned counterclockwise by this
    angle about its boundary point `v_a + r u`, so that of two velocities equally far
    from the VO the one passing the other disc on the right is allowed first. In a
    symmetric encounter (a head-on obstacle, robots swapping places through one point)
    the rows alone point along the line of sight and the optimum is to brake and back
    away, which an exact solver keeps doing; the shared convention (COLREG rule 14: alter
    course to starboard) breaks the tie the same way for every robot. The turned line
    cuts a sliver of width about `angle |u|` off the VO near its boundary point, which
    the safety radius covers. 0 turns it off."""
    guess: str = "rollout"
    """Linearisation point of each QP: `"rollout"` drives the nonlinear model from the
    measured state with the previous plan's inputs shifted by one step (and, when
    iterating, with each new plan's inputs); `"shifted"` takes the previous plan's predicted
    states shifted, with the measured state in front (docs/theory/successive-linearisation.md)."""
    vo_steps: int = 1
    """Horizon steps, from the first, that carry the OCA rows of eq. (13) (`N` or more: all,
    as in the paper). Beyond them each obstacle and robot gets a position-space separation
    row instead, linearised at the guessed position (`VOMPCController._separation_rows`)."""
    max_iterations: int = 3
    """Most QPs per control step: 1 is the real-time iteration; more iterate the
    linearisation (with `line_search`) until the input changes by less than
    `iteration_tol`. Three measured within 0.1 % of the converged iteration's closed-loop
    cost on scenario 2 and the packaged encounters, where one QP was 11 % above it on
    scenario 2 (docs/theory/successive-linearisation.md)."""
    freeze_rows: bool = True
    """Keep the OCA half-planes of a step's first linearisation through its later
    iterations (only the dynamics and the world velocity are re-linearised), so that the
    iterations solve one nonlinear program; `False` rebuilds them at every iterate."""
    line_search: bool = True
    """With `max_iterations > 1` (and the rollout guess), take each QP's plan only as far
    as it lowers the exact-penalty merit of the nonlinear problem (backtracking from the
    full step), and stop when no step does: a globalised SQP. `False` takes full steps."""
    iteration_tol: float = 1e-3
    """Stop iterating when the largest change of the planned input is below this [N]."""
    substeps: int = 0
    """RK4 sub-steps per period in the prediction model; 0 uses the model's default."""
    solver: str = "auto"
    """Lower-case solver name, or `"auto"` to pick by problem size."""
    backend: str = "direct"
    """`"direct"` (assembled matrices, native solver interfaces), `"qpsolvers"` (the
    same matrices through qpsolvers) or `"cvxpy"` (the cvxpy problem with Parameters)."""
    fallback_solvers: tuple[str, ...] = ("piqp", "osqp")
    """Tried in order, on the `direct` backend, when the chosen solver fails."""
    time_limit: float | None = None
    """Wall-time budget [s] of one control step's QP solves; `None` for none. The chosen
    solver, each fallback solver and each iteration of `max_iterations` get what the
    earlier ones left; a solver that runs out reports `"time_limit"`, and with the budget
    spent the step takes the shifted previous plan (or brakes). DAQP and OSQP stop
    themselves at the limit, PIQP caps its iterations by their measured cost, cvxpy is
    checked before and after (docs/robustness.md)."""
    slack_per_row: bool = True
    """One slack per OCA row (the default). `False` shares one slack per obstacle or robot over
    the horizon: a much smaller dense QP, but once an early row must be violated every later
    row of that source may be violated as much, and the packaged scenarios then collide."""
    halfplane_slots: int = 0
    """OCA rows per horizon step kept in the compiled problem; 0 sizes them to the scene."""

    def __post_init__(self) -> None:
        for name, bound in (
            ("horizon", "horizon"),
            ("max_iterations", "iterations"),
            ("substeps", Bound(0, MAX_ITERATIONS)),
            ("halfplane_slots", "slots"),
            ("vo_steps", Bound(0, MAX_HORIZON, "steps")),
        ):
            object.__setattr__(self, name, checks.integer(getattr(self, name), name, bound))
        for name in ("avoid_obstacles", "avoid_robots", "slack_per_row", "freeze_rows"):
            checks.flag(getattr(self, name), name)
        checks.flag(self.line_search, "line_search")
        # the OCA rows are built without validation (`oca_rows(validate=False)`), so the
        # periods must lie in the range its validation accepts
        set_ = object.__setattr__  # numbers are kept as floats: 5 and 5.0 give one record
        set_(self, "dt", checks.number(self.dt, "dt", "duration", positive=True))
        set_(self, "tau", checks.number(self.tau, "tau", "duration", positive=True))
        set_(
            self,
            "iteration_tol",
            checks.number(self.iteration_tol, "iteration_tol", "tolerance", positive=True),
        )
        set_(
            self,
            "passing_angle",
            checks.number(self.passing_angle, "passing_angle", nonnegative=True),
        )
        if self.passing_angle >= 0.5:
            raise InputError("passing_angle", f"must be below 0.5 rad, got {self.passing_angle!r}")
        for name in ("obstacle_responsibility", "robot_responsibility"):
            set_(
                self, name, checks.number(getattr(self, name), name, Bound(0.0, 1.0), positive=True)
            )
        if self.time_limit is not None:
            set_(
                self,
                "time_limit",
                checks.number(self.time_limit, "time_limit", "duration", positive=True),
            )
        if not isinstance(self.weights, CostWeights):
            raise InputError("weights", f"must be CostWeights, got {type(self.weights).__name__}")
        checks.text(self.solver, "solver")
        if not _SOLVER_NAME.fullmatch(self.solver):
            raise InputError(
                "solver", f"must be a lower-case name (letters, digits, '_'), got {self.solver!r}"
            )
        checks.choice(self.guess, "guess", GUESS_KINDS)
        checks.choice(self.backend, "backend", BACKEND_NAMES)
        solvers = checks.strings(self.fallback_solvers, "fallback_solvers")
        for k, name in enumerate(solvers):
            if not _SOLVER_NAME.fullmatch(name):
                raise InputError(
                    f"fallback_solvers[{k}]", f"must be a lower-case solver name, got {name!r}"
                )
        object.__setattr__(self, "fallback_solvers", tuple(self.fallback_solvers))

    def with_changes(self, **changes: Any) -> MPCSettings:
        """Return a copy with fields replaced; `weights` may be given as a mapping."""
        known = {f.name for f in fields(self)}
        for name in changes:
            if name not in known:
                raise InputError(name, f"unknown setting (known: {', '.join(sorted(known))})")
        weights = changes.get("weights")
        if isinstance(weights, dict):
            names = {f.name for f in fields(CostWeights)}
            for name in weights:
                if name not in names:
                    raise InputError(f"weights.{name}", "unknown weight")
            changes["weights"] = replace(self.weights, **weights)
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested mapping (for TOML export and content hashes)."""
        data = asdict(self)
        data["fallback_solvers"] = list(self.fallback_solvers)
        if data["time_limit"] is None:
            del data["time_limit"]
        return data
