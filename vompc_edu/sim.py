"""The closed loop: every robot's controller, the true nonlinear dynamics, moving obstacles.

Each control period all robots step from the same synchronised information (the paper's
Assumption 1): the measured states of the team, the obstacles' current positions and
velocities, and every robot's prediction broadcast at the previous step, shifted by one
period. The true model is then integrated over the period with finer RK4 steps, and the
obstacles move at constant velocity. `SimLog` records everything a figure, a metric or
the viewer's time slider needs, and saves to / loads from `.npz`.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vompc_edu import checks
from vompc_edu.checks import InputError
from vompc_edu.controllers import CONTROLLER_KINDS, check_kind, make_controller, settings_for
from vompc_edu.plans import Obstacles, StepResult, TeamPlan
from vompc_edu.scenario import Scenario
from vompc_edu.settings import MPCSettings

__all__ = ["CONTROLLER_KINDS", "SimLog", "Simulation", "run_scenario"]

# `CONTROLLER_KINDS` is the registry's (`vompc_edu.controllers`), kept here for its readers.

SAMPLES_PER_PERIOD = 5
"""Positions recorded per control period, so distance metrics see between the steps."""


def _pad(arrays: list[np.ndarray], fill=np.nan) -> np.ndarray:
    """Stack arrays of the same rank whose axes may differ in length, padding with `fill`.

    The log's ragged records come from edits during a run: obstacles added (more half-plane
    slots, more obstacle rows) or a new horizon (longer predictions).
    """
    if not arrays:
        return np.zeros((0,))
    arrays = [np.asarray(a, dtype=float) for a in arrays]
    shape = np.max([a.shape for a in arrays], axis=0)
    if all(a.shape == tuple(shape) for a in arrays):
        return np.stack(arrays)
    out = np.full((len(arrays), *shape), fill, dtype=float)
    for i, a in enumerate(arrays):
        index: tuple[int | slice, ...] = (i, *(slice(0, n) for n in a.shape))
        out[index] = a
    return out


@dataclass
class SimLog:
    """Everything recorded by a run, one entry per control step `k = 0..K-1`.

    Arrays (after `arrays()`): `times (K+1,)` [s]; `states (K+1, n, nx)`; `inputs (K, n, nu)`
    [N]; `leader (K+1, 2)` [m]; `slots (K+1, n, 2)` formation slots `p_r + d_i` [m];
    `obstacle_positions (K+1, n_obs, 2)` [m] (NaN rows for obstacles absent at that step),
    `obstacle_velocities`, `obstacle_radii (K+1, n_obs)`; `predictions (K, n, N+1, nx)`;
    `halfplane_normals (K, n, N, M, 2)`, `halfplane_offsets (K, n, N, M)`;
    `status`, `fallback`, `solver (K, n)` strings; `attempts (K, n)` every solve tried, in
    order, as JSON `[[backend, solver, status], ...]`; `solve_time`, `build_time`, `slack` (per
    robot, summed over sources of the largest row slack), `slack_first` (first rows only),
    `objective (K, n)`; `iterations (K, n)`; `sample_times (K*S+1,)`,
    `sample_positions (K*S+1, n, 2)` [m] positions at finer times for distance metrics.
    """

    meta: dict = field(default_factory=dict)
    records: dict[str, list] = field(default_factory=dict)

    KEYS_STEP = (
        "inputs",
        "predictions",
        "halfplane_normals",
        "halfplane_offsets",
        "status",
        "fallback",
        "solver",
        "attempts",
        "solve_time",
        "build_time",
        "slack",
        "slack_first",
        "objective",
        "iterations",
    )
    KEYS_STATE = (
        "times",
        "states",
        "leader",
        "slots",
        "obstacle_positions",
        "obstacle_velocities",
        "obstacle_radii",
    )

    def __post_init__(self) -> None:
        for key in (*self.KEYS_STEP, *self.KEYS_STATE, "sample_times", "sample_positions"):
            self.records.setdefault(key, [])
        self._cache: dict[str, np.ndarray] | None = None

    @property
    def n_steps(self) -> int:
        """Number of control steps recorded."""
        return len(self.records["inputs"])

    def append_state(self, sim: Simulation) -> None:
        """Record the state of the world at the current time."""
        r = self.records
        r["times"].append(sim.t)
        r["states"].append(sim.states.copy())
        r["leader"].append(sim.leader_position())
        r["slots"].append(sim.slot_positions())
        r["obstacle_positions"].append(sim.obstacles.positions.copy())
        r["obstacle_velocities"].append(sim.obstacles.velocities.copy())
        r["obstacle_radii"].append(sim.obstacles.radii.copy())
        self._cache = None

    def replace_obstacles(self, obstacles: Obstacles) -> None:
        """Record `obstacles` as those of the current time, replacing the last record."""
        r = self.records
        r["obstacle_positions"][-1] = obstacles.positions.copy()
        r["obstacle_velocities"][-1] = obstacles.velocities.copy()
        r["obstacle_radii"][-1] = obstacles.radii.copy()
        self._cache = None

    def append_step(self, results: list[StepResult]) -> None:
        """Record the controllers' results of one step."""
        r = self.records
        r["inputs"].append(np.stack([res.input for res in results]))
        r["predictions"].append(_pad([res.states for res in results]))
        r["halfplane_normals"].append(_pad([res.halfplanes.normals for res in results]))
        r["halfplane_offsets"].append(_pad([res.halfplanes.offsets for res in results]))
        r["status"].append([res.status for res in results])
        r["fallback"].append([res.fallback for res in results])
        r["solver"].append([res.solver for res in results])
        r["attempts"].append([json.dumps([list(a) for a in res.attempts]) for res in results])
        r["solve_time"].append([res.solve_time for res in results])
        r["build_time"].append([res.build_time for res in results])
        r["slack"].append([res.slack_total for res in results])
        r["slack_first"].append([float(np.sum(res.slack_first)) for res in results])
        r["objective"].append([res.objective for res in results])
        r["iterations"].append([res.iterations for res in results])
        self._cache = None

    def append_samples(self, times: np.ndarray, positions: np.ndarray) -> None:
        """Record positions `(S, n, 2)` at intermediate times `(S,)`."""
        self.records["sample_times"].extend(float(t) for t in times)
        self.records["sample_positions"].extend(positions)
        self._cache = None

    def arrays(self) -> dict[str, np.ndarray]:
        """All records as arrays (cached until the next append)."""
        if self._cache is not None:
            return self._cache
        r = self.records
        out: dict[str, np.ndarray] = {}
        out["times"] = np.asarray(r["times"], dtype=float)
        for key in (
            "states",
            "leader",
            "slots",
            "inputs",
            "solve_time",
            "build_time",
            "slack",
            "slack_first",
            "objective",
            "sample_times",
        ):
            out[key] = np.asarray(r[key], dtype=float)
        out["iterations"] = np.asarray(r["iterations"], dtype=int)
        out["sample_positions"] = np.asarray(r["sample_positions"], dtype=float)
        for key in ("obstacle_positions", "obstacle_velocities", "obstacle_radii"):
            out[key] = _pad(r[key])
        for key in ("predictions", "halfplane_normals", "halfplane_offsets"):
            out[key] = _pad(r[key])
        for key in ("status", "fallback", "solver", "attempts"):
            out[key] = np.asarray(r[key], dtype=str)
        self._cache = out
        return out

    def save(self, path: str | Path | io.BytesIO) -> None:
        """Write every array and the metadata (as JSON) to a compressed `.npz`."""
        arrays = dict(self.arrays())
        arrays["meta_json"] = np.asarray(json.dumps(self.meta))
        # numpy's stub lets a ** mapping match its `allow_pickle: bool` keyword
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]

    @classmethod
    def load(cls, path: str | Path | io.BytesIO) -> SimLog:
        """Read a log written by `save`."""
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta_json"]))
            log = cls(meta=meta)
            arrays = {k: data[k] for k in data.files if k != "meta_json"}
        if "attempts" not in arrays and "status" in arrays:  # a log saved before attempts were
            arrays["attempts"] = np.full(arrays["status"].shape, "[]")
        log._cache = arrays
        for key in (*cls.KEYS_STEP, *cls.KEYS_STATE, "sample_times", "sample_positions"):
            arr = arrays[key]
            log.records[key] = [arr[i] for i in range(arr.shape[0])] if arr.ndim else []
        return log

    def truncate(self, n_steps: int) -> None:
        """Keep the first `n_steps` steps (and states up to step `n_steps`)."""
        r = self.records
        for key in self.KEYS_STEP:
            del r[key][n_steps:]
        for key in self.KEYS_STATE:
            del r[key][n_steps + 1 :]
        keep = n_steps * SAMPLES_PER_PERIOD + 1
        del r["sample_times"][keep:]
        del r["sample_positions"][keep:]
        self._cache = None


class Simulation:
    """A scenario in closed loop with one controller per robot.

    Parameters
    ----------
    scenario
        A `vompc_edu.scenario.Scenario`.
    controller
        One of `vompc_edu.controllers.CONTROLLER_KINDS`.
    settings
        MPC settings replacing the scenario's (`None` keeps them).
    integration_substeps
        RK4 sub-steps per recorded sample of the true dynamics.
    """

    def __init__(
        self,
        scenario,
        controller: str = "vompc",
        settings: MPCSettings | None = None,
        integration_substeps: int = 2,
    ) -> None:
        if not isinstance(scenario, Scenario):
            got = checks.describe(scenario)
            raise InputError("scenario", f"must be a Scenario (see load_scenario), got {got}")
        self.kind = check_kind(controller)
        self.integration_substeps = checks.integer(
            integration_substeps, "integration_substeps", "iterations"
        )
        self.scenario = scenario
        self.model = scenario.build_model()
        self.settings = scenario.mpc if settings is None else _settings(settings)
        self.formation = scenario.formation
        self.reset()

    # ----------------------------------------------------------------- set-up

    @property
    def n_robots(self) -> int:
        """Number of robots."""
        return len(self.scenario.robots)

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return self.settings.dt

    def controller_settings(self) -> MPCSettings:
        """Settings given to each robot's controller for this controller kind."""
        return settings_for(self.kind, self.settings)

    def _make_controller(self, i: int):
        spec = self.scenario.robots[i]
        neighbours = self.formation.neighbours(i)
        neighbour_offsets = np.array([self.scenario.robots[j].offset for j in neighbours]).reshape(
            -1, 2
        )
        return make_controller(
            self.kind,
            self.model,
            self.settings,
            self.scenario.leader,
            offset=spec.offset,
            index=i,
            neighbours=neighbours,
            neighbour_offsets=neighbour_offsets,
            safety_radius=spec.safety_radius,
            n_obstacles=len(self.obstacles),
            n_robots=self.n_robots,
        )

    def reset(self) -> None:
        """Back to the scenario's initial state (obstacles as in the scenario)."""
        sc = self.scenario
        self.t = 0.0
        self.step_index = 0
        self._time_origin = 0.0
        self._steps_since_origin = 0
        self.states = np.asarray(sc.initial_states(self.model), dtype=float).reshape(
            self.n_robots, self.model.nx
        )
        if sc.obstacles:
            self.obstacles = Obstacles(
                np.array([o.position for o in sc.obstacles], dtype=float),
                np.array([o.velocity for o in sc.obstacles], dtype=float),
                np.array([o.radius for o in sc.obstacles], dtype=float),
            )
        else:
            self.obstacles = Obstacles.none()
        self.radii = np.array([r.radius for r in sc.robots], dtype=float)
        self.safety_radii = np.array([r.safety_radius for r in sc.robots], dtype=float)
        self.offsets = np.array([r.offset for r in sc.robots], dtype=float).reshape(-1, 2)
        self.controllers = [self._make_controller(i) for i in range(self.n_robots)]
        self.results: list[StepResult] | None = None
        self.log = SimLog(meta=self._meta())
        self.log.append_state(self)
        self.log.append_samples(np.array([self.t]), self.model.position(self.states)[None])

    def _meta(self) -> dict:
        sc = self.scenario
        return {
            "scenario": sc.name,
            "controller": self.kind,
            "settings": self.settings.to_dict(),
            "model": sc.model.name,
            "robots": [r.name for r in sc.robots],
            "radii": [r.radius for r in sc.robots],
            "safety_radii": [r.safety_radius for r in sc.robots],
            "input_bound": [float(b) for b in self.model.input_bound],
            "dt": self.settings.dt,
            "samples_per_period": SAMPLES_PER_PERIOD,
            "neighbours": [list(self.formation.neighbours(i)) for i in range(self.n_robots)],
            "offsets": [list(map(float, r.offset)) for r in sc.robots],
        }

    def set_settings(self, settings: MPCSettings) -> None:
        """Change the MPC settings of every controller (the run continues)."""
        settings = _settings(settings)
        for c in self.controllers:
            c.reconfigure(settings_for(self.kind, settings))
        if settings.dt != self.settings.dt:
            self._time_origin, self._steps_since_origin = self.t, 0
        self.settings = settings
        self.log.meta["settings"] = settings.to_dict()

    def set_obstacles(self, obstacles: Obstacles) -> None:
        """Replace the obstacles at the current time (controllers grow slots if needed)."""
        if not isinstance(obstacles, Obstacles):
            raise InputError("obstacles", f"must be an Obstacles, got {checks.describe(obstacles)}")
        self.obstacles = obstacles
        self.log.replace_obstacles(obstacles)

    # --------------------------------------------------------------- quantities

    def leader_position(self, t: float | None = None) -> np.ndarray:
        """Virtual leader position `p_r(t)` [m]."""
        t = self.t if t is None else t
        return np.asarray(self.scenario.leader.position(np.array([t]))[0], dtype=float)

    def slot_positions(self, t: float | None = None) -> np.ndarray:
        """Formation slots `p_r(t) + d_i` `(n, 2)` [m]."""
        return self.leader_position(t)[None] + self.offsets

    def team_plan(self) -> TeamPlan:
        """The team's broadcast predictions for the current step (Assumption 1).

        Row 0 is each robot's measured state; rows `1..N` its previous plan shifted by one
        period, the last extrapolated at constant velocity. Before any plan exists (or after
        the horizon changed), the current velocity is extrapolated.
        """
        N, dt = self.settings.horizon, self.settings.dt
        n = self.n_robots
        model = self.model
        pos = np.empty((n, N + 1, 2))
        vel = np.empty((n, N + 1, 2))
        # the simulator's own states and plans: finite by construction, read unchecked
        p_now = self.states[:, :2]
        v_now = model.world_velocity(self.states, check=False)
        steps = np.arange(N + 1) * dt
        for i in range(n):
            plan = None
            if self.results is not None:
                res = self.results[i]
                if res.states.shape[0] == N + 1 and abs(res.time + dt - self.t) < 1e-9:
                    plan = res.states
            if plan is None:
                pos[i] = p_now[i] + steps[:, None] * v_now[i]
                vel[i] = v_now[i]
                continue
            p_plan = plan[:, :2]
            v_plan = model.world_velocity(plan, check=False)
            pos[i, :N] = p_plan[1:]
            vel[i, :N] = v_plan[1:]
            pos[i, N] = p_plan[N] + dt * v_plan[N]
            vel[i, N] = v_plan[N]
            pos[i, 0] = p_now[i]
            vel[i, 0] = v_now[i]
        return TeamPlan(pos, vel, self.radii)

    # --------------------------------------------------------------------- loop

    def solve(self) -> list[StepResult]:
        """Every robot's step at the current time, without advancing it."""
        team = self.team_plan()
        return [
            c.make_step(self.states[i], self.t, self.obstacles, team)
            for i, c in enumerate(self.controllers)
        ]

    def make_step(self, results: list[StepResult] | None = None) -> list[StepResult]:
        """Solve (unless `results` for the current time are given), apply, integrate."""
        if results is None:
            results = self.solve()
        elif (
            isinstance(results, str | bytes)
            or len(results) != self.n_robots
            or not all(isinstance(r, StepResult) for r in results)
        ):
            raise InputError("results", f"must hold one StepResult per robot ({self.n_robots})")
        self.results = results
        inputs = np.stack([r.input for r in results])
        self.log.append_step(results)
        dt = self.dt
        h = dt / SAMPLES_PER_PERIOD
        times, positions = [], []
        x = self.states
        for j in range(1, SAMPLES_PER_PERIOD + 1):
            x = self.model.step(x, inputs, h, self.integration_substeps)
            times.append(self.t + j * h)
            positions.append(self.model.position(x))
        if not np.all(np.isfinite(x)):
            raise FloatingPointError(f"the true dynamics diverged at t = {self.t:.2f} s")
        self.states = x
        self.obstacles = Obstacles(
            self.obstacles.positions + dt * self.obstacles.velocities,
            self.obstacles.velocities,
            self.obstacles.radii,
        )
        self.step_index += 1
        self._steps_since_origin += 1
        self.t = self._time_origin + self._steps_since_origin * dt
        self.log.append_state(self)
        self.log.append_samples(np.array(times), np.stack(positions))
        return results

    def run(self, duration: float | None = None, progress: bool = False) -> SimLog:
        """Run for `duration` [s] (the scenario's by default) and return the log."""
        if duration is None:
            duration = self.scenario.duration
        duration = checks.number(duration, "duration", "duration", positive=True)
        n_steps = round(duration / self.dt)
        if n_steps < 1:  # nothing would run, and the caller would read an empty log
            raise InputError(
                "duration",
                f"must be at least half a control period ({self.dt / 2:g} s), got {duration!r}",
            )
        iterator = range(n_steps)
        if progress:
            from tqdm import tqdm

            iterator = tqdm(iterator, desc=f"{self.scenario.name} [{self.kind}]", unit="step")
        for _ in iterator:
            self.make_step()
        return self.log


def _settings(settings: object) -> MPCSettings:
    if not isinstance(settings, MPCSettings):
        raise InputError("settings", f"must be an MPCSettings, got {checks.describe(settings)}")
    return settings


def run_scenario(
    scenario,
    controller: str = "vompc",
    settings: MPCSettings | None = None,
    duration: float | None = None,
    progress: bool = False,
) -> SimLog:
    """Run a scenario in closed loop and return its log."""
    return Simulation(scenario, controller, settings).run(duration, progress)
