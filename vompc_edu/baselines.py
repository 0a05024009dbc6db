r"""Baselines to compare VO-MPC with, on the same dynamics, input bounds and scenarios.

* `ORCAController`: the paper's "traditional VO", here RVO2's ORCA. Each period the robot
  picks a velocity from the same OCA half-planes (eq. 13, only at the current state, not
  turned by `passing_angle`) and a speed disc, then a one-step velocity tracker computes
  the input that best reaches it under the input bounds. It plans nothing ahead, so the
  dynamics and the bounds are felt only after the velocity is chosen: the weakness VO-MPC
  removes.
* `orca_velocity`: RVO2's velocity selection (`linearProgram1/2/3` of its `Agent.cc`), a
  small incremental 2-D linear program. When the half-planes and the disc `|v| <= v_max`
  have a common velocity it returns the one closest to the preferred velocity,

      v* = argmin |v - v_pref|   s.t.  n_m . v <= o_m (all m),  |v| <= v_max;

  when they have none, the velocity of least largest violation,

      v* = argmin max_m (n_m . v - o_m)   s.t.  |v| <= v_max,

  i.e. every relaxed half-plane pushed out by the same, smallest distance. RVO2 never
  relaxes its static-polygon lines and relaxes every agent line; here every row (other
  robots and moving obstacles, both discs as RVO2's agents are) is relaxed.
* The formation MPC without OCA rows (the paper's scenario-1 controller) is
  `VOMPCController` with `avoid_obstacles=False, avoid_robots=False`:
  `mpc_without_vo_settings` returns those settings.
"""

from __future__ import annotations

import math
import time

import numpy as np

from vompc_edu import checks
from vompc_edu.checks import InputError
from vompc_edu.plans import (
    HalfPlaneRows,
    Obstacles,
    StepResult,
    TeamPlan,
    check_controller_arguments,
    check_step_arguments,
    robot_indices,
)
from vompc_edu.rows import oca_rows_along, settings_row_sources
from vompc_edu.settings import MPCSettings

__all__ = ["ORCA_TIME_HORIZON", "ORCAController", "mpc_without_vo_settings", "orca_velocity"]

SELECTIONS = ("rvo2", "l1")
"""Velocity selection rules of `ORCAController`."""


ORCA_TIME_HORIZON = 5.0
"""ORCA's VO horizon `t_h` [s] (RVO2's `timeHorizon`), its own rather than the MPC's `tau`:
measured best for ORCA on the packaged encounters (median tracking error 0.039 m at 5 s
against 0.046 m at 2 s, docs/vo-vs-mpc.md), where VO-MPC's rows do best at 2 s. `None`
takes the settings' `tau`."""


def mpc_without_vo_settings(settings: MPCSettings) -> MPCSettings:
    """The formation-tracking MPC of eq. (9): the same settings with no OCA rows at all."""
    return settings.with_changes(avoid_obstacles=False, avoid_robots=False)


_PARALLEL = 1e-5
"""`|n_a x n_b|` below which two boundary lines count as parallel (RVO2's `RVO_EPSILON`)."""


def _on_line(rows, k, n_prior, radius, target, toward):
    """Best point of row `k`'s boundary line inside the disc and rows `0..n_prior-1`.

    The line `n_k . v = o_k` is parametrised `v(t) = o_k n_k + t d_k` with the unit
    direction `d_k = (-n_ky, n_kx)` (RVO2's `Line.direction`); the disc `|v| <= radius`
    and each earlier row cut it to an interval `[t_lo, t_hi]`. With `toward` the point is
    the end of the interval furthest along `target` (a unit direction), otherwise the
    point of the interval closest to `target`. Returns the point, or None when the
    interval is empty.
    """
    nx, ny, o = rows[k]
    dx, dy = -ny, nx
    px, py = o * nx, o * ny
    half = radius * radius - o * o  # |p|^2 = o^2 and p . d = 0
    if half < 0.0:
        return None  # the whole line is faster than `radius`
    half = math.sqrt(half)
    t_lo, t_hi = -half, half
    for j in range(n_prior):
        mx, my, oj = rows[j]
        rate = mx * dx + my * dy  # d(n_j . v)/dt along the line
        room = oj - (mx * px + my * py)  # how far row j is from binding at t = 0
        if abs(rate) <= _PARALLEL:
            if room < 0.0:
                return None  # parallel and entirely on the forbidden side of row j
            continue
        if rate > 0.0:
            t_hi = min(t_hi, room / rate)
        else:
            t_lo = max(t_lo, room / rate)
        if t_lo > t_hi:
            return None
    if toward:
        t = t_hi if target[0] * dx + target[1] * dy > 0.0 else t_lo
    else:
        t = min(max(dx * (target[0] - px) + dy * (target[1] - py), t_lo), t_hi)
    return px + t * dx, py + t * dy


def _incremental_lp(rows, radius, target, toward):
    """RVO2's `linearProgram2`: add the rows one by one, re-optimising on a violated one.

    Objective: closest to `target`, or with `toward` furthest along the unit `target`.
    A row the current point violates must be tight at the new optimum (the optimum of a
    convex problem moves only onto a constraint it crosses), so the new point is the best
    point of that row's line within the disc and the rows before it (`_on_line`).
    Returns `(point, failed)`: `failed` is the index of the first row the disc and the
    rows before it leave no room for (`len(rows)` if none), and `point` the optimum of the
    rows before it.
    """
    if toward:
        v = (target[0] * radius, target[1] * radius)
    else:
        speed = math.hypot(target[0], target[1])
        v = target if speed <= radius else (target[0] * radius / speed, target[1] * radius / speed)
    for k, (nx, ny, o) in enumerate(rows):
        if nx * v[0] + ny * v[1] - o > 0.0:
            w = _on_line(rows, k, k, radius, target, toward)
            if w is None:
                return v, k
            v = w
    return v, len(rows)


def _least_violation(rows, n_hard, first, radius, v):
    """RVO2's `linearProgram3`: least largest violation of the rows from `n_hard` on.

    `min_v max_{m >= n_hard} (n_m . v - o_m)` with rows `0..n_hard-1` and the disc
    `|v| <= radius` hard.

    Rows are taken in order from `first` (the first row `_incremental_lp` could not add;
    `v` satisfies those before it). `worst` is the largest violation of the rows so far at
    `v`. A row violated by more than `worst` raises the optimum, and the new optimum has
    that row `i` among the most violated: minimise its violation (go furthest along
    `-n_i`) subject to the hard rows and, for each relaxed `j < i`, the row "`j` no more
    violated than `i`", `(n_j - n_i) . v <= o_j - o_i` (normalised; a row parallel to `i`
    and facing the same way is dominated by it and dropped).
    """
    worst = 0.0
    for i in range(first, len(rows)):
        nx, ny, o = rows[i]
        if nx * v[0] + ny * v[1] - o <= worst:
            continue
        equal = list(rows[:n_hard])
        for j in range(n_hard, i):
            mx, my, oj = rows[j]
            if abs(nx * my - ny * mx) <= _PARALLEL and nx * mx + ny * my > 0.0:
                continue
            gx, gy = mx - nx, my - ny
            norm = math.hypot(gx, gy)
            equal.append((gx / norm, gy / norm, (oj - o) / norm))
        w, failed = _incremental_lp(equal, radius, (-nx, -ny), True)
        # The current `v` satisfies these rows by construction, so a failure is rounding:
        # keep `v` then, as RVO2 does.
        if failed == len(equal):
            v = w
        worst = nx * v[0] + ny * v[1] - o
    return v


def orca_velocity(v_pref, normals, offsets, max_speed: float, *, n_hard: int = 0) -> np.ndarray:
    r"""RVO2's ORCA velocity [m/s] from half-planes `normals @ v <= offsets` and `|v| <= max_speed`.

    Feasible rows: the velocity closest to `v_pref` in all of them and the disc,
    $v^* = \arg\min |v - v_{pref}|$ s.t. $n_m \cdot v \le o_m$, $|v| \le v_{max}$ (RVO2's
    `linearProgram2`, an incremental 2-D program: each row the current optimum violates
    is added by optimising on its boundary line, `linearProgram1`). Rows with no common
    velocity: $v^* = \arg\min_v \max_{m \ge n_{hard}} (n_m \cdot v - o_m)$ s.t. the first
    `n_hard` rows and the disc (`linearProgram3`), the velocity whose largest violation
    of a relaxed row is smallest. The disc is never relaxed. The rows are taken in the
    order given, which decides only between equally good velocities of a degenerate
    least-violation problem (RVO2 takes its agent neighbours nearest first).

    Parameters
    ----------
    v_pref : array_like, shape (2,)
        Preferred velocity [m/s].
    normals : array_like, shape (m, 2)
        Unit normals of the half-planes (`vompc_edu.geometry.oca_rows`).
    offsets : array_like, shape (m,)
        Offsets [m/s].
    max_speed : float
        Radius of the speed disc [m/s], positive.
    n_hard : int
        How many leading rows are never relaxed (RVO2's static-obstacle lines); 0 for
        the rows of discs (agents, moving obstacles).
    """
    v_pref = checks.array(v_pref, "v_pref", (2,))
    normals = checks.array(normals, "normals", (None, 2))
    offsets = checks.array(offsets, "offsets", (normals.shape[0],))
    if np.any(np.abs(np.hypot(normals[:, 0], normals[:, 1]) - 1.0) > 1e-9):
        raise InputError("normals", "must be unit vectors")
    max_speed = checks.number(max_speed, "max_speed", "scale", positive=True)
    n_hard = checks.integer(n_hard, "n_hard", minimum=0)
    if n_hard > normals.shape[0]:
        raise InputError("n_hard", f"must be at most the number of rows {normals.shape[0]}")
    rows = [(float(a), float(b), float(c)) for (a, b), c in zip(normals, offsets, strict=True)]
    target = (float(v_pref[0]), float(v_pref[1]))
    v, failed = _incremental_lp(rows, max_speed, target, False)
    if failed < len(rows):
        v = _least_violation(rows, n_hard, failed, max_speed, v)
    return np.array(v)


def _polygon_speed_limit(vmax: float, sides: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Rows `G v <= h` of a regular polygon around the disc `|v| <= vmax` [m/s].

    The polygon's inscribed circle has radius `vmax`, so it contains the disc; its corners
    reach `vmax / cos(pi / sides)` (2 % more at 16 sides).
    """
    angles = 2 * np.pi * np.arange(sides) / sides
    return np.stack([np.cos(angles), np.sin(angles)], axis=1), np.full(sides, vmax)


class ORCAController:
    """ORCA velocity selection plus a one-step velocity tracker.

    Parameters mirror `VOMPCController`; `position_gain` [1/s] sets the preferred velocity
    `v_pref = v_r + k (p_r + d_i - p)`, capped at `v_max = speed_fraction * model.max_speed()`
    (1 m/s for a model without a top speed); with `formation` the slot is replaced by the
    point that minimises VO-MPC's position and formation terms (`preferred_velocity`, the
    `orca_formation` controller kind). `time_horizon` is the VO horizon of the rows
    (`ORCA_TIME_HORIZON`; `None`: the settings' `tau`). `n_obstacles` and `n_robots` are
    checked and otherwise unused (ORCA sizes nothing in advance): they keep the constructor's
    keywords those of `VOMPCController`. `selection` chooses the velocity rule:

    * `"rvo2"` (default): RVO2's, `orca_velocity` with the disc `|v| <= v_max`, every
      row relaxed when the rows leave no common velocity (least largest violation).
    * `"l1"`: `min |v - v_pref|^2 + slack_weight * sum(s)` s.t. `n_m v <= o_m + s_m`,
      `s >= 0` and a 16-sided polygon around the speed disc, solved by DAQP: the same
      velocity when the rows are feasible (up to the polygon's corners, 2 % beyond
      `v_max`), the least *total* violation (an exact L1 penalty) when they are not.
    """

    def __init__(
        self,
        model,
        settings: MPCSettings,
        leader,
        *,
        offset=(0.0, 0.0),
        index: int = 0,
        safety_radius: float = 0.3,
        position_gain: float = 0.4,
        speed_fraction: float = 0.95,
        selection: str = "rvo2",
        slack_weight: float = 1e4,
        neighbours: tuple[int, ...] = (),
        neighbour_offsets=None,
        formation: bool = False,
        time_horizon: float | None = ORCA_TIME_HORIZON,
        n_obstacles: int = 0,
        n_robots: int = 1,
    ) -> None:
        check_controller_arguments(model, settings, leader, safety_radius)
        self.selection = checks.choice(selection, "selection", SELECTIONS)
        self.model = model
        self.settings = settings
        self.leader = leader
        self.offset = checks.array(offset, "offset", (2,))
        self.index = checks.integer(index, "index", minimum=0)
        self.safety_radius = float(safety_radius)
        self.position_gain = checks.number(position_gain, "position_gain", nonnegative=True)
        speed_fraction = checks.number(speed_fraction, "speed_fraction", positive=True)
        vmax = float(model.max_speed())
        self.max_speed = speed_fraction * vmax if math.isfinite(vmax) else 1.0
        self.slack_weight = checks.number(slack_weight, "slack_weight", "weight")
        self.formation = checks.flag(formation, "formation")
        self.time_horizon = (
            None
            if time_horizon is None
            else checks.number(time_horizon, "time_horizon", "duration")
        )
        self.neighbours = robot_indices(neighbours, "neighbours")
        if neighbour_offsets is None:
            neighbour_offsets = np.zeros((len(self.neighbours), 2))
        self.neighbour_offsets = checks.array(
            neighbour_offsets, "neighbour_offsets", (len(self.neighbours), 2)
        )
        # sized like VOMPCController's, so that one factory builds either; ORCA keeps no slots
        checks.integer(n_obstacles, "n_obstacles", "obstacles")
        checks.integer(n_robots, "n_robots", "robots")
        self._speed_G, self._speed_h = _polygon_speed_limit(self.max_speed)

    def reconfigure(self, settings: MPCSettings) -> None:
        """Change settings (only `dt`, `tau`, responsibilities and horizon matter here)."""
        self.settings = settings

    def reset(self) -> None:
        """Nothing is carried between steps."""

    @property
    def plan(self):
        """ORCA keeps no plan."""
        return None

    def preferred_velocity(self, x0: np.ndarray, t: float, team: TeamPlan | None = None):
        r"""`v_pref` [m/s]: leader velocity plus a pull towards the target point.

        The target is the formation slot $p_r + d_i$; with `formation` it is the point
        that minimises the MPC's position and formation terms (eqs. 5-6) at this instant,
        $(w_p (p_r + d_i) + w_f \sum_j (p_j + d_i - d_j)) / (w_p + w_f |\mathcal N_i|)$
        with the neighbours' measured positions $p_j$: the same coupling as VO-MPC's.
        """
        target = self.leader.position(np.array([t]))[0] + self.offset
        if self.formation and self.neighbours and team is not None:
            w = self.settings.weights
            implied = team.positions[list(self.neighbours), 0] + (
                self.offset[None] - self.neighbour_offsets
            )
            total = w.position + w.formation * len(self.neighbours)
            if total > 0:
                target = (w.position * target + w.formation * implied.sum(axis=0)) / total
        v = self.leader.velocity(np.array([t]))[0] + self.position_gain * (
            target - np.asarray(x0, dtype=float)[:2]
        )
        speed = float(np.linalg.norm(v))
        return v if speed <= self.max_speed else v * (self.max_speed / speed)

    def _rows(self, x0, obstacles: Obstacles, team: TeamPlan | None):
        """The OCA rows at the current state, from VO-MPC's row sources (`vompc_edu.rows`).

        ORCA's own VO horizon, and no passing angle (RVO2's rule).
        """
        s = self.settings
        sources = settings_row_sources(
            s, obstacles, team, index=self.index, safety_radius=self.safety_radius
        )
        horizon = s.tau if self.time_horizon is None else self.time_horizon
        p_a = self.model.position(x0)[None]
        v_a = self.model.world_velocity(x0, check=False)[None]
        return oca_rows_along(p_a, v_a, obstacles, team, sources, tau=horizon, dt=s.dt)

    def select_velocity(self, v_pref: np.ndarray, normals: np.ndarray, offsets: np.ndarray):
        """The velocity [m/s] the rows `normals @ v <= offsets` allow, by `self.selection`.

        `"rvo2"`: `orca_velocity(v_pref, normals, offsets, self.max_speed)`, always
        "solved". `"l1"`: `argmin |v - v_pref|^2 + rho sum(s)` s.t. `n_m v <= o_m + s_m`,
        `s >= 0` and the speed polygon (DAQP; a failed solve gives zero velocity and
        the exit flag as status). Returns `(v, status)`.
        """
        if self.selection == "rvo2":
            return orca_velocity(v_pref, normals, offsets, self.max_speed), "solved"
        import daqp

        m = normals.shape[0]
        n = 2 + m
        H = np.zeros((n, n))
        H[0, 0] = H[1, 1] = 2.0
        H[np.arange(2, n), np.arange(2, n)] = 1e-3
        f = np.concatenate([-2.0 * v_pref, np.full(m, self.slack_weight)])
        A = np.zeros((m + self._speed_G.shape[0], n))
        A[:m, :2] = normals
        A[np.arange(m), 2 + np.arange(m)] = -1.0
        A[m:, :2] = self._speed_G
        upper = np.concatenate([np.full(n, 1e30), offsets, self._speed_h])
        lower = np.concatenate([np.full(2, -1e30), np.zeros(m), np.full(A.shape[0], -1e30)])
        x, _f, flag, _info = daqp.solve(H, f, A, upper, lower, np.zeros(upper.size, np.int32))
        if flag in (1, 2) and np.all(np.isfinite(x)):
            return np.asarray(x[:2]), "solved"
        return np.zeros(2), f"exitflag {flag}"

    def track_velocity(self, x0: np.ndarray, v_des: np.ndarray) -> np.ndarray:
        """The bounded input whose one-period response best reaches `v_des` [m/s].

        Linearises the discrete step at zero input, `x+ ~ x̄ + B u`, and solves
        `min |w(x̄) + J_w B u - v_des|^2 + g |x̄ + B u|^2_reg + eps |u|^2` with `|u| <= bound`
        (`g` weights the model's regularised states, the ASR's yaw rate).
        """
        import daqp

        model, dt = self.model, self.settings.dt
        u0 = np.zeros(model.nu)
        x_bar, _A, B = model.step_with_jacobians(
            x0[None], u0[None], dt, self.settings.substeps or None, check=False
        )
        x_bar, B = x_bar[0], B[0]
        J = model.world_velocity_jacobian(x_bar[None], check=False)[0] @ B
        r = model.world_velocity(x_bar[None], check=False)[0] - v_des
        reg = model.stage_regularisation()
        Breg = np.sqrt(reg)[:, None] * B
        H = 2.0 * (J.T @ J + Breg.T @ Breg + 1e-6 * np.eye(model.nu))
        f = 2.0 * (J.T @ r + Breg.T @ (np.sqrt(reg) * x_bar))
        bound = np.array(model.input_bound, dtype=float)
        u, _f, flag, _info = daqp.solve(
            H, f, np.zeros((0, model.nu)), bound, -bound, np.zeros(model.nu, np.int32)
        )
        if flag not in (1, 2) or not np.all(np.isfinite(u)):
            return model.brake_input(x0, check=False)
        return np.clip(u, -bound, bound)

    def _choose(self, x0, t, obstacles, team):
        """Everything one selection needs and gives.

        Returns the checked `(x0, t)`, `v_pref`, the selected velocity, its status, the
        rows (None without any) and the `perf_counter` time [s] the rows were built at.
        """
        x0, t, obstacles = check_step_arguments(self.model, x0, t, obstacles, team, horizon=0)
        v_pref = self.preferred_velocity(x0, t, team)
        rows = self._rows(x0, obstacles, team)
        built = time.perf_counter()
        if rows is None:
            return x0, t, v_pref, v_pref, "solved", None, built
        v_des, status = self.select_velocity(v_pref, rows["normals"][0], rows["offsets"][0])
        return x0, t, v_pref, v_des, status, rows, built

    def choose_velocity(
        self, x0, t: float, obstacles: Obstacles | None = None, team: TeamPlan | None = None
    ) -> np.ndarray:
        """The velocity [m/s] ORCA selects at state `x0` and time `t`.

        `make_step` tracks this velocity; with `selection="rvo2"` it is the new velocity
        RVO2 would give the robot.
        """
        return self._choose(x0, t, obstacles, team)[3]

    def make_step(
        self, x0, t: float, obstacles: Obstacles | None = None, team: TeamPlan | None = None
    ) -> StepResult:
        """Choose a velocity by ORCA and the input that tracks it."""
        t0 = time.perf_counter()
        model, s = self.model, self.settings
        x0, t, v_pref, v_des, status, rows, t1 = self._choose(x0, t, obstacles, team)
        if rows is None:
            normals = np.zeros((1, 0, 2))
            offsets = np.zeros((1, 0))
        else:
            normals, offsets = rows["normals"], rows["offsets"]
        u = self.track_velocity(x0, v_des)
        t2 = time.perf_counter()
        U = np.tile(u, (s.horizon, 1))
        X = model.rollout(x0, U, s.dt, s.substeps or None, check=False)
        used = normals.shape[1]
        w1 = model.world_velocity(X[1:2], check=False)
        violation = np.einsum("kmi,ki->km", normals, w1) - offsets
        if rows is None:
            hp = HalfPlaneRows.empty(1)
        else:
            hp = HalfPlaneRows(
                normals,
                offsets,
                rows["escape"],
                rows["v_rel"],
                rows["p_rel"],
                rows["radius"],
                rows["inside"],
                violation,
                rows["sources"],
                used,
            )
        slack = np.maximum(0.0, np.einsum("mi,i->m", normals[0], v_des) - offsets[0])
        return StepResult(
            input=u,
            states=X,
            inputs=U,
            status=status,
            solver="orca",
            backend="baseline",
            fallback="none" if status == "solved" else "brake",
            halfplanes=hp,
            slack=slack,
            slack_first=slack,
            objective=float(np.sum((v_des - v_pref) ** 2)),
            solve_time=t2 - t1,
            build_time=t1 - t0,
            iterations=1,
            attempts=[("baseline", "orca", status)],
            time=float(t),
        )
