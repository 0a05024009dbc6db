r"""Baselines to compare VO-MPC with, on the same dynamics, input bounds and scenarios.

* `ORCAController`: the paper's "traditional VO". Each period the robot picks the velocity
  closest to its preferred one (towards its formation slot) among those allowed by the
  same OCA half-planes (eq. 13, only at the current state) and a speed limit, then a
  one-step velocity tracker computes the input that best reaches it under the input
  bounds. It plans nothing ahead, so the dynamics and the bounds are felt only after the
  velocity is chosen: the weakness VO-MPC removes.
* The formation MPC without OCA rows (the paper's scenario-1 controller) is
  `VOMPCController` with `avoid_obstacles=False, avoid_robots=False`:
  `mpc_without_vo_settings` returns those settings.
"""

from __future__ import annotations

import math
import time

import numpy as np

from vompc_edu.geometry import oca_rows
from vompc_edu.mpc import (
    HalfPlaneRows,
    Obstacles,
    StepResult,
    TeamPlan,
    _as_array,
    _check_count,
    check_controller_arguments,
    check_step_arguments,
)
from vompc_edu.settings import MPCSettings

__all__ = ["ORCAController", "mpc_without_vo_settings"]


def mpc_without_vo_settings(settings: MPCSettings) -> MPCSettings:
    """The formation-tracking MPC of eq. (9): the same settings with no OCA rows at all."""
    return settings.with_changes(avoid_obstacles=False, avoid_robots=False)


def _polygon_speed_limit(vmax: float, sides: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Rows `G v <= h` of a regular polygon around the disc `|v| <= vmax` [m/s].

    The polygon's inscribed circle has radius `vmax`, so it contains the disc; its corners
    reach `vmax / cos(pi / sides)` (2 % more at 16 sides).
    """
    angles = 2 * np.pi * np.arange(sides) / sides
    return np.stack([np.cos(angles), np.sin(angles)], axis=1), np.full(sides, vmax)


class ORCAController:
    """Pure ORCA velocity selection plus a one-step velocity tracker.

    Parameters mirror `VOMPCController`; `position_gain` [1/s] sets the preferred velocity
    `v_pref = v_r + k (p_r + d_i - p)`, capped at `speed_fraction * model.max_speed()`.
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
        slack_weight: float = 1e4,
        **_unused,
    ) -> None:
        check_controller_arguments(model, settings, leader, safety_radius)
        self.model = model
        self.settings = settings
        self.leader = leader
        self.offset = _as_array(offset, (2,), "offset")
        self.index = _check_count(index, "index", 0)
        self.safety_radius = float(safety_radius)
        self.position_gain = float(position_gain)
        vmax = float(model.max_speed())
        self.max_speed = speed_fraction * vmax if math.isfinite(vmax) else 1.0
        self.slack_weight = float(slack_weight)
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

    def preferred_velocity(self, x0: np.ndarray, t: float) -> np.ndarray:
        """`v_pref` [m/s]: leader velocity plus a pull towards the formation slot."""
        slot = self.leader.position(np.array([t]))[0] + self.offset
        v = self.leader.velocity(np.array([t]))[0] + self.position_gain * (
            slot - self.model.position(x0)
        )
        speed = float(np.linalg.norm(v))
        return v if speed <= self.max_speed else v * (self.max_speed / speed)

    def _rows(self, x0, obstacles: Obstacles, team: TeamPlan | None):
        s = self.settings
        p_a = self.model.position(x0)
        v_a = self.model.world_velocity(x0)
        pb, vb, radius, resp, sources = [], [], [], [], []
        if s.avoid_obstacles and len(obstacles):
            pb.append(obstacles.positions)
            vb.append(obstacles.velocities)
            radius.append(self.safety_radius + obstacles.radii)
            resp.append(np.full(len(obstacles), s.obstacle_responsibility))
            sources += [("obstacle", j) for j in range(len(obstacles))]
        if s.avoid_robots and team is not None and team.n_robots > 1:
            others = np.array([j for j in range(team.n_robots) if j != self.index])
            pb.append(team.positions[others, 0])
            vb.append(team.velocities[others, 0])
            radius.append(self.safety_radius + team.radii[others])
            resp.append(np.full(others.size, s.robot_responsibility))
            sources += [("robot", int(j)) for j in others]
        if not sources:
            return None
        p_b, v_b = np.concatenate(pb), np.concatenate(vb)
        radius, resp = np.concatenate(radius), np.concatenate(resp)
        tie = np.array(
            [1.0 if kind == "obstacle" or j > self.index else -1.0 for kind, j in sources]
        )
        rows = oca_rows(p_a[None], v_a[None], p_b, v_b, radius, s.tau, s.dt, resp, tie=tie)
        return {
            "normals": rows.normals[None],
            "offsets": rows.offsets[None],
            "escape": rows.u[None],
            "inside": rows.inside[None],
            "v_rel": (v_a[None] - v_b)[None],
            "p_rel": (p_b - p_a[None])[None],
            "radius": radius,
            "sources": tuple(sources),
        }

    def select_velocity(self, v_pref: np.ndarray, normals: np.ndarray, offsets: np.ndarray):
        """`argmin |v - v_pref|^2 + rho sum(s)` s.t. `n_m v <= o_m + s_m`, `s >= 0`, speed limit.

        The slack keeps the choice defined when the half-planes leave no common velocity
        (RVO2 then minimises the largest violation; an exact L1 penalty is the same idea).
        Returns `(v, status)`.
        """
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
            x0[None], u0[None], dt, self.settings.substeps or None
        )
        x_bar, B = x_bar[0], B[0]
        J = model.world_velocity_jacobian(x_bar[None])[0] @ B
        r = model.world_velocity(x_bar[None])[0] - v_des
        reg = model.stage_regularisation()
        Breg = np.sqrt(reg)[:, None] * B
        H = 2.0 * (J.T @ J + Breg.T @ Breg + 1e-6 * np.eye(model.nu))
        f = 2.0 * (J.T @ r + Breg.T @ (np.sqrt(reg) * x_bar))
        bound = np.array(model.input_bound, dtype=float)
        u, _f, flag, _info = daqp.solve(
            H, f, np.zeros((0, model.nu)), bound, -bound, np.zeros(model.nu, np.int32)
        )
        if flag not in (1, 2) or not np.all(np.isfinite(u)):
            return model.brake_input(x0)
        return np.clip(u, -bound, bound)

    def make_step(
        self, x0, t: float, obstacles: Obstacles | None = None, team: TeamPlan | None = None
    ) -> StepResult:
        """Choose a velocity by ORCA and the input that tracks it."""
        t0 = time.perf_counter()
        model, s = self.model, self.settings
        x0, t, obstacles = check_step_arguments(model, x0, t, obstacles, team, horizon=0)
        v_pref = self.preferred_velocity(x0, t)
        rows = self._rows(x0, obstacles, team)
        t1 = time.perf_counter()
        if rows is None:
            v_des, status = v_pref, "solved"
            normals = np.zeros((1, 0, 2))
            offsets = np.zeros((1, 0))
        else:
            normals, offsets = rows["normals"], rows["offsets"]
            v_des, status = self.select_velocity(v_pref, normals[0], offsets[0])
        u = self.track_velocity(x0, v_des)
        t2 = time.perf_counter()
        U = np.tile(u, (s.horizon, 1))
        X = model.rollout(x0, U, s.dt, s.substeps or None)
        used = normals.shape[1]
        w1 = model.world_velocity(X[1:2])
        violation = np.einsum("kmi,ki->km", normals, w1) - offsets
        if rows is None:
            z2 = np.zeros((1, 0, 2))
            hp = HalfPlaneRows(
                z2,
                np.zeros((1, 0)),
                z2,
                z2,
                z2,
                np.zeros(0),
                np.zeros((1, 0), bool),
                np.zeros((1, 0)),
                (),
                0,
            )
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
