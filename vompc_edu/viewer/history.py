"""What the viewer remembers of a run: per-step overlays and names, trails, collisions, series.

`History` is made afresh with each loaded session (so nothing cached survives a load) and
extended by `record_step` after every control period; `History.frame` assembles what is
drawn of a step. Recorded steps never change, so the
trails are cached and extended by the steps recorded since; the obstacles' positions at the
shown step itself follow edits and are appended fresh.
"""

from __future__ import annotations

import bisect

import numpy as np

from vompc_edu.metrics import clearances, swept_contacts
from vompc_edu.sim import SAMPLES_PER_PERIOD
from vompc_edu.viewer.scene import Frame

__all__ = ["TRAIL_STEPS", "History", "Series"]

TRAIL_STEPS = 400
"""Control steps of history drawn in a trail."""


class Series:
    """Per-step values for the live plots: state `k` and the input applied at step `k`."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.t: list[float] = []
        self.tracking: list[np.ndarray] = []
        self.clearance: list[np.ndarray] = []
        self.input: list[np.ndarray] = []

    def record_step(self, sim, k: int) -> None:
        """Append the values of step `k` (its state and the input applied there)."""
        rec = sim.log.records
        states = np.asarray(rec["states"][k], dtype=float)
        pos = sim.model.position(states)
        slots = np.asarray(rec["slots"][k], dtype=float)
        self.t.append(float(rec["times"][k]))
        self.tracking.append(np.linalg.norm(pos - slots, axis=1))
        ob = np.asarray(rec["obstacle_positions"][k], dtype=float).reshape(-1, 2)
        rad = np.asarray(rec["obstacle_radii"][k], dtype=float).reshape(-1)
        self.clearance.append(clearances(pos, sim.radii, ob, rad))
        self.input.append(np.max(np.abs(np.asarray(rec["inputs"][k], dtype=float)), axis=1))

    def input_at(self, k: int) -> np.ndarray:
        """Largest input component of each robot at step `k` [N]."""
        return self.input[k] if k < len(self.input) else np.zeros(self.n)

    def arrays(self, upto: int) -> dict[str, np.ndarray]:
        """Steps `0..upto-1` as arrays `(k,)` and `(k, n)`."""
        upto = min(upto, len(self.t))
        empty = np.zeros((0, self.n))
        if upto == 0:
            return {"t": np.zeros(0), "tracking": empty, "clearance": empty, "input": empty}
        return {
            "t": np.asarray(self.t[:upto]),
            "tracking": np.asarray(self.tracking[:upto]),
            "clearance": np.asarray(self.clearance[:upto]),
            "input": np.asarray(self.input[:upto]),
        }


LEADER_PATH_PERIOD = 0.25
"""Time between the drawn points of the leader's path [s]."""


class History:
    """The recorded steps of `sim`, a simulation of `scenario`, beyond its log.

    See the module docstring.
    """

    def __init__(self, sim, scenario) -> None:
        self.sim = sim
        self.scenario = scenario
        times = np.arange(0.0, scenario.duration + 1e-9, LEADER_PATH_PERIOD)
        self.leader_path = np.asarray(scenario.leader.position(times), dtype=float)
        """The leader's path over the scenario's duration [m], `(k, 2)`."""
        self.links: list[tuple[int, int]] = sorted(
            {
                (min(i, int(j)), max(i, int(j)))
                for i in range(sim.n_robots)
                for j in sim.formation.neighbours(i)
            }
        )
        """Pairs of neighbours in the formation graph, each once."""
        self.names_at: list[tuple[str, ...]] = [tuple(o.name for o in scenario.obstacles)]
        """Names of the obstacles at each step (the last entry: now)."""
        self.overlays: list[list] = []
        """The drawn overlays of every recorded step."""
        self.series = Series(sim.n_robots)
        self.collided: set[tuple[str, int, str]] = set()
        """Pairs in contact so far: `("obstacle", i, name)` or `("robot", i, str(j))`."""
        self.collision_counts: list[int] = [0]
        """Pairs in contact up to each step."""
        self._trail_key: tuple | None = None
        self._trail_value: tuple = ()
        self._tracks: dict[str, dict] = {}

    def rename(self, obstacle_names) -> None:
        """The obstacles now have `obstacle_names` (one added or removed)."""
        self.names_at[-1] = tuple(obstacle_names)

    def record_step(self, overlays, obstacle_names, before) -> None:
        """Keep the step just made: its overlays, its obstacles (`before` the step), contacts."""
        sim = self.sim
        self.overlays.append(overlays)
        self.names_at.append(tuple(obstacle_names))
        self._record_collisions(before)
        self.series.record_step(sim, sim.log.n_steps - 1)

    def collisions_at(self, k: int) -> int:
        """Pairs in contact up to step `k`."""
        return self.collision_counts[min(k, len(self.collision_counts) - 1)]

    def _record_collisions(self, before) -> None:
        """Add the pairs in contact during the last period (as `compute_metrics` counts).

        In contact at one of its samples or between two of them, the sample that starts
        the period included (`vompc_edu.metrics.swept_contacts`).
        """
        sim = self.sim
        S = SAMPLES_PER_PERIOD
        samples = np.asarray(sim.log.records["sample_positions"][-S - 1 :], dtype=float)
        frac = (np.arange(0, S + 1) / S)[:, None, None]
        obs = before.positions[None] + frac * sim.dt * before.velocities[None]
        names = self.names_at[-2] if len(self.names_at) >= 2 else self.names_at[-1]
        obstacle_hit, robot_hit = swept_contacts(samples, sim.radii, obs, before.radii)
        for i, j in zip(*np.nonzero(obstacle_hit), strict=True):
            label = names[j] if j < len(names) else str(j)
            self.collided.add(("obstacle", int(i), label))
        for i, j in zip(*np.nonzero(np.triu(robot_hit, 1)), strict=True):
            self.collided.add(("robot", int(i), str(int(j))))
        self.collision_counts.append(len(self.collided))

    # ------------------------------------------------------------------ frames
    def frame(self, k: int, live=None) -> Frame:
        """What is drawn of step `k`: the recording, or with `live` the step being solved.

        `live` is `(results, overlays, obstacle_names)` of the live end of the run (step
        `k = sim.log.n_steps`): its predictions and overlays are the current solve's.
        """
        sim, scenario = self.sim, self.scenario
        rec = sim.log.records
        model = sim.model
        states = np.asarray(rec["states"][k], dtype=float)
        if live is not None:
            results, overlays, obstacle_names = live
            predictions = np.stack([np.asarray(r.states)[:, :2] for r in results])
            overlays = list(overlays)
        else:
            predictions = np.asarray(rec["predictions"][k], dtype=float)[:, :, :2]
            overlays = list(self.overlays[k])
            obstacle_names = self.names_at[k]
        positions = np.asarray(rec["obstacle_positions"][k], dtype=float).reshape(-1, 2)
        present = np.all(np.isfinite(positions), axis=1)
        vel = np.asarray(rec["obstacle_velocities"][k], dtype=float).reshape(-1, 2)
        radii = np.asarray(rec["obstacle_radii"][k], dtype=float).reshape(-1)
        m = min(len(obstacle_names), int(np.count_nonzero(present)))
        robot_trails, obstacle_trails = self.trails(k, tuple(obstacle_names[:m]))
        t = float(rec["times"][k])
        return Frame(
            step=k,
            t=t,
            live=live is not None,
            names=tuple(r.name for r in scenario.robots),
            positions=model.position(states),
            headings=np.asarray(model.heading(states), dtype=float).reshape(-1),
            velocities=model.world_velocity(states),
            radii=sim.radii,
            safety_radii=sim.safety_radii,
            predictions=predictions,
            slots=np.asarray(rec["slots"][k], dtype=float),
            leader=np.asarray(rec["leader"][k], dtype=float),
            links=self.links,
            obstacle_names=tuple(obstacle_names[:m]),
            obstacle_positions=positions[:m],
            obstacle_velocities=vel[:m],
            obstacle_radii=radii[:m],
            overlays=overlays,
            tau=float(sim.settings.tau),
            vmax=float(model.max_speed()),
            leader_path=self.leader_path,
            robot_trails=robot_trails,
            obstacle_trails=obstacle_trails,
            preferred_velocities=self.preferred_velocities(t),
        )

    def preferred_velocities(self, t: float) -> np.ndarray:
        """`(n, 2)` the tracking cost's reference velocity [m/s] at `t + dt`.

        Every slot moves with the leader (eq. 14's references), so each robot's preferred
        velocity is the leader's velocity at the step the first rows constrain.
        """
        v = np.asarray(self.scenario.leader.velocity(np.array([t + self.sim.dt])), dtype=float)
        return np.repeat(v.reshape(-1, 2)[:1], self.sim.n_robots, axis=0)

    # ------------------------------------------------------------------ trails
    def trails(self, k: int, names: tuple[str, ...]):
        """Robot samples up to step `k`; obstacle positions per step, NaN where broken."""
        rec = self.sim.log.records
        key = (k, names)
        if self._trail_key != key:
            first = max(0, k - TRAIL_STEPS)
            samples = rec["sample_positions"][
                first * SAMPLES_PER_PERIOD : k * SAMPLES_PER_PERIOD + 1
            ]
            robot = np.asarray(samples, dtype=float).reshape(-1, self.sim.n_robots, 2)
            tracks = [self.obstacle_track(name, first, k) for name in names]
            self._trail_key, self._trail_value = key, (robot, tracks)
        robot, tracks = self._trail_value
        at = self.names_at[min(k, len(self.names_at) - 1)]
        obstacle = []
        for name, (pts, last) in zip(names, tracks, strict=True):
            if name not in at:
                obstacle.append(pts)
                continue
            j = at.index(name)
            p = np.asarray(rec["obstacle_positions"][k][j], dtype=float)
            tail = [p] if self._continues(last, p) else [np.full(2, np.nan), p]
            obstacle.append(np.vstack([pts, *tail]) if len(pts) else np.array(tail))
        return robot, obstacle

    def obstacle_track(self, name: str, first: int, k: int):
        """Positions of obstacle `name` at steps `first..k-1` and its last `(p, v)`.

        A NaN row breaks the track where the obstacle was absent or moved by an edit (and
        before its first point). The track is kept per obstacle and extended by the steps
        recorded since (while playing, one per step) instead of walked again.
        """
        rec = self.sim.log.records
        track = self._tracks.get(name)
        if track is None or not (track["first"] <= first and track["upto"] <= k):
            track = {"first": first, "upto": first, "last": None, "steps": [], "points": []}
            self._tracks[name] = track
        steps, points, last = track["steps"], track["points"], track["last"]
        for step in range(track["upto"], k):
            at = self.names_at[step]
            if name not in at:
                last = None
                continue
            j = at.index(name)
            p = np.asarray(rec["obstacle_positions"][step][j], dtype=float)
            v = np.asarray(rec["obstacle_velocities"][step][j], dtype=float)
            if not self._continues(last, p):
                steps.append(step)
                points.append(np.full(2, np.nan))
            steps.append(step)
            points.append(p)
            last = (p, v)
        track["upto"], track["last"] = k, last
        drop = bisect.bisect_left(steps, first)
        if drop:
            del steps[:drop], points[:drop]
            track["first"] = first
        pts = points if not points or np.isnan(points[0][0]) else [np.full(2, np.nan), *points]
        return np.array(pts).reshape(-1, 2), last

    def _continues(self, last, p: np.ndarray) -> bool:
        """Whether `p` follows `last = (p, v)` by one period of motion (else: an edit)."""
        if last is None:
            return False
        p0, v0 = last
        return bool(np.hypot(*(p - p0)) <= 1.5 * np.hypot(*v0) * self.sim.dt + 1e-6)
