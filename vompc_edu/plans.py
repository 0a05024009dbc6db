"""What a controller step takes and gives, and the checks of a step's arguments.

A step of any controller (`vompc_edu.controllers`) takes the robot's measured state, the
time, the moving obstacles (`Obstacles`, predicted at constant velocity) and the team's
broadcast predictions (`TeamPlan`, the paper's Assumption 1), and returns a `StepResult`
with the OCA half-planes it used (`HalfPlaneRows`). The arguments are checked once here, at
the step's public entry; the controllers' inner loops then run unchecked.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from vompc_edu import checks
from vompc_edu.checks import InputError
from vompc_edu.halfplane import HalfPlane
from vompc_edu.models import RobotModel
from vompc_edu.settings import MPCSettings

__all__ = [
    "FALLBACK_KINDS",
    "HalfPlaneRows",
    "Obstacles",
    "StepResult",
    "TeamPlan",
    "check_controller_arguments",
    "check_step_arguments",
    "robot_indices",
]

FALLBACK_KINDS = ("none", "backend", "shifted_plan", "brake")
"""What a step's input came from: the chosen solver, another solver, the previous plan
shifted by one step, or the model's braking input."""


@dataclass(frozen=True)
class Obstacles:
    """Moving discs predicted at constant velocity (Section III-B).

    `positions` `(n, 2)` [m] at the current time, `velocities` `(n, 2)` [m/s],
    `radii` `(n,)` [m] body radii.
    """

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray

    def __post_init__(self) -> None:
        p = checks.array(self.positions, "obstacle positions", (None, 2))
        n = p.shape[0]
        v = checks.array(self.velocities, "obstacle velocities", (n, 2))
        r = checks.array(self.radii, "obstacle radii", (n,), "scale")
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "velocities", v)
        object.__setattr__(self, "radii", r)

    @classmethod
    def none(cls) -> Obstacles:
        """No obstacles."""
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))

    def __len__(self) -> int:
        return int(self.positions.shape[0])


@dataclass(frozen=True)
class TeamPlan:
    """What the robots broadcast (Assumption 1): predicted positions and velocities.

    `positions`, `velocities`: `(n_robots, N + 1, 2)` at `t_k + k dt`, `k = 0..N` (row 0 is
    the measured state); `radii` `(n_robots,)` body radii [m]. A robot ignores its own row.
    """

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray

    def __post_init__(self) -> None:
        p = checks.array(self.positions, "team positions", (None, None, 2))
        v = checks.array(self.velocities, "team velocities", p.shape)
        r = checks.array(self.radii, "team radii", (p.shape[0],), "scale")
        object.__setattr__(self, "positions", p)
        object.__setattr__(self, "velocities", v)
        object.__setattr__(self, "radii", r)

    @property
    def n_robots(self) -> int:
        """Number of robots in the team."""
        return int(self.positions.shape[0])


@dataclass
class HalfPlaneRows:
    """The OCA half-planes of one step, for drawing and inspection.

    Row `[k, m]` constrains the world velocity of predicted state `k + 1` against source
    `m` (`sources[m]` is `("obstacle", j)` or `("robot", j)`); only the first `used` slots
    belong to a source, the rest are inert.
    """

    normals: np.ndarray
    """`(N, M, 2)` unit normals; allowed set `normal @ v <= offset` [m/s]."""
    offsets: np.ndarray
    """`(N, M)` [m/s]."""
    escape: np.ndarray
    """`(N, M, 2)` escape vectors `u` of eq. (12) [m/s]."""
    relative_velocity: np.ndarray
    """`(N, M, 2)` `v_rel = v_a - v_b` the rows were built from [m/s]."""
    relative_position: np.ndarray
    """`(N, M, 2)` `p_rel = p_b - p_a` [m]."""
    radius: np.ndarray
    """`(M,)` combined radius of each source [m]."""
    inside: np.ndarray
    """`(N, M)` whether `v_rel` was inside the truncated VO (a collision within `tau`)."""
    violation: np.ndarray
    """`(N, M)` `normal @ v_{k+1} - offset` on the returned plan (positive: slack used) [m/s]."""
    sources: tuple[tuple[str, int], ...]
    used: int

    @classmethod
    def empty(cls, steps: int) -> HalfPlaneRows:
        """No rows over `steps` horizon steps (a step without any source)."""
        z2 = np.zeros((steps, 0, 2))
        z = np.zeros((steps, 0))
        return cls(z2, z, z2, z2, z2, np.zeros(0), np.zeros((steps, 0), bool), z, (), 0)

    def at(self, k: int = 0) -> list[HalfPlane]:
        """The half-planes of horizon step `k` as `HalfPlane` objects (used slots only)."""
        return [HalfPlane(self.normals[k, m], float(self.offsets[k, m])) for m in range(self.used)]


@dataclass
class StepResult:
    """Everything one control step produced; no solver object needs to be consulted."""

    input: np.ndarray
    """`(nu,)` the input applied now [N] (Algorithm 1, line 6)."""
    states: np.ndarray
    """`(N + 1, nx)` predicted states, row 0 the measured state."""
    inputs: np.ndarray
    """`(N, nu)` planned inputs [N]."""
    status: str
    """Status of the chosen solver's (last) attempt; `"solved"` when it succeeded."""
    solver: str
    """Solver that produced the plan (`""` for the shifted plan or braking)."""
    backend: str
    fallback: str
    """One of `FALLBACK_KINDS`."""
    halfplanes: HalfPlaneRows
    slack: np.ndarray
    """`(M,)` slack used per source, the largest over its rows [m/s] (0 when every row holds)."""
    slack_first: np.ndarray
    """`(M,)` slack of each source's first row, the one on the velocity about to be applied
    [m/s]; slack further along the horizon mostly marks rows built at a guessed state that
    the next steps will revise."""
    objective: float
    solve_time: float
    """Solver wall time over all iterations and attempts [s]."""
    build_time: float
    """Linearisation, VO rows and QP assembly wall time [s]."""
    iterations: int
    """QPs solved (successive-linearisation iterations)."""
    attempts: list[tuple[str, str, str]] = field(default_factory=list)
    """`(backend, solver, status)` of every solve attempted, in order."""
    timings: dict[str, float] = field(default_factory=dict)
    """Wall time [s] of the step's pieces, summed over iterations and attempts: `guess`,
    `linearise` (dynamics and outputs along the guess, references), `vo_rows` (the OCA
    rows), `assemble` (the QP's matrices), `solve` (the solver calls), `total` (the whole
    `make_step`, checks and result included)."""
    time: float = 0.0
    """Time `t_k` of the step [s]."""

    @property
    def slack_total(self) -> float:
        """Sum of the slack [m/s]."""
        return float(np.sum(self.slack))

    @property
    def positions(self) -> np.ndarray:
        """`(N + 1, 2)` predicted positions [m]."""
        return self.states[:, :2]


# ---------------------------------------------------------------------------------------------
# the checks every controller shares


def check_controller_arguments(model: Any, settings: Any, leader: Any, safety_radius: Any) -> None:
    """The arguments every controller shares: raise `InputError` naming a bad one."""
    if not isinstance(model, RobotModel):
        raise InputError(
            "model", f"must be a RobotModel (make_model), got {checks.describe(model)}"
        )
    if not isinstance(settings, MPCSettings):
        raise InputError("settings", f"must be an MPCSettings, got {checks.describe(settings)}")
    if not (
        callable(getattr(leader, "position", None)) and callable(getattr(leader, "velocity", None))
    ):
        raise InputError(
            "leader", f"must be a path with position(t) and velocity(t), got {leader!r}"
        )
    checks.number(safety_radius, "safety_radius", "scale", positive=True)


def robot_indices(value: Any, field: str) -> tuple[int, ...]:
    """`value` as a tuple of robot indices (non-negative integers)."""
    if isinstance(value, str | bytes | Mapping) or not isinstance(value, Iterable):
        raise InputError(field, f"must be robot indices, got {checks.describe(value)}")
    items = tuple(value)
    return tuple(checks.integer(j, f"{field}[{k}]", minimum=0) for k, j in enumerate(items))


def check_step_arguments(
    model: RobotModel,
    x0: Any,
    t: Any,
    obstacles: Any,
    team: Any,
    horizon: int,
    neighbours: tuple[int, ...] = (),
) -> tuple[np.ndarray, float, Obstacles]:
    """A step's arguments, checked: `(x0, t, obstacles)` (None obstacles: none).

    `x0` must be one state and `t` [s] a time, both within `BOUNDS["magnitude"]`, the range
    the rows are built for without further checks; `team` must hold `horizon + 1`
    predicted steps and every neighbour.
    """
    x0 = checks.array(x0, "x0", (model.nx,))
    t = checks.number(t, "t", "magnitude")
    if obstacles is None:
        obstacles = Obstacles.none()
    elif not isinstance(obstacles, Obstacles):
        got = checks.describe(obstacles)
        raise InputError("obstacles", f"must be an Obstacles or None, got {got}")
    if team is not None:
        if not isinstance(team, TeamPlan):
            raise InputError("team", f"must be a TeamPlan or None, got {checks.describe(team)}")
        if team.positions.shape[1] < horizon + 1:
            raise InputError(
                "team", f"team predictions need {horizon + 1} steps, got {team.positions.shape[1]}"
            )
        needed = max(neighbours, default=-1) + 1
        if team.n_robots < needed:
            raise InputError(
                "team", f"has {team.n_robots} robots, but neighbours {neighbours} need {needed}"
            )
    return x0, t, obstacles
