r"""Metrics of a closed-loop run, computed from its `SimLog`.

* tracking error $\|p_i(t) - (p_r(t) + d_i)\|$ [m] (the paper's Figs. 5 and 9);
* formation error, the RMS over neighbours of $\|p_i - p_j - (d_i - d_j)\|$ [m] (eq. 5);
* shape error of the whole team, independent of where the formation is (`shape_error`),
  over the run and during encounters with obstacles (`encounter_mask`);
* minimum centre distance to every obstacle and between robots [m] (Fig. 8), measured at
  `SAMPLES_PER_PERIOD` instants per control period and between them (the closest approach
  of the straight segment joining two samples, so that an obstacle crossing a robot
  within one sample interval is seen), and the clearance left after the sum of the two
  **body** radii; a collision is a clearance below zero;
* the largest input component [N] against the bound (Figs. 6 and 10);
* slack used by the soft OCA rows, solver statuses, fallbacks by kind, and solve times.
"""

from __future__ import annotations

import json
import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from vompc_edu import checks

__all__ = [
    "ENCOUNTER_MARGIN",
    "Metrics",
    "clearances",
    "closed_loop_cost",
    "closest_approach",
    "compute_metrics",
    "encounter_mask",
    "shape_error",
    "swept_contacts",
]

ENCOUNTER_MARGIN = 1.0
"""Edge-to-edge distance [m] within which a robot and an obstacle are in an encounter
whatever their relative speed (`encounter_mask`)."""


@dataclass
class Metrics:
    """Summary of one run; the arrays keep the time series for plotting."""

    controller: str
    scenario: str
    duration: float
    """Simulated time [s]."""
    times: np.ndarray = field(repr=False)
    tracking_error: np.ndarray = field(repr=False)
    """`(K+1, n)` [m]."""
    formation_error: np.ndarray = field(repr=False)
    """`(K+1, n)` [m]."""
    sample_times: np.ndarray = field(repr=False)
    obstacle_distance: np.ndarray = field(repr=False)
    """`(samples, n, n_obs)` centre distances [m] at the sample instants."""
    robot_distance: np.ndarray = field(repr=False)
    """`(samples, n, n)` centre distances [m] at the sample instants (diagonal inf)."""
    final_tracking_error: np.ndarray
    """`(n,)` [m] at the end."""
    mean_tracking_error: np.ndarray
    """`(n,)` [m] over the whole run."""
    final_formation_error: np.ndarray
    shape_error: np.ndarray = field(repr=False)
    """`(samples,)` [m] team shape error at `sample_times` (`shape_error`)."""
    in_encounter: np.ndarray = field(repr=False)
    """`(samples,)` bool: the sample instants of an encounter (`encounter_mask`)."""
    encounter_margin: float
    """Edge-to-edge distance [m] that defines an encounter (`encounter_mask`)."""
    mean_shape_error: float
    """Mean of `shape_error` over every sample instant of the run [m]."""
    max_shape_error: float
    """Largest `shape_error` of the run [m]."""
    encounter_samples: int
    """Sample instants in an encounter (0: the run had none)."""
    encounter_mean_shape_error: float
    """Mean of `shape_error` over the encounter samples [m]; NaN without an encounter."""
    encounter_max_shape_error: float
    """Largest `shape_error` at an encounter sample [m]; NaN without an encounter."""
    min_obstacle_distance: np.ndarray
    """`(n, n_obs)` [m]: the smallest centre distance at the samples or between two of them
    (`closest_approach`), so it may lie below `obstacle_distance.min(axis=0)`."""
    min_obstacle_clearance: np.ndarray
    """`(n, n_obs)` distance minus the sum of body radii [m]."""
    min_robot_distance: float
    """Smallest distance between two robots [m], at the samples or between them (inf for
    one robot)."""
    min_robot_clearance: float
    obstacle_collisions: int
    """Robot-obstacle pairs that came closer than the sum of body radii, at a sample or
    between two."""
    robot_collisions: int
    """Robot-robot pairs that did."""
    collision_samples: int
    """Sample instants at which any pair was in collision (a pass through contact between
    two samples counts in the pairs above, not here)."""
    max_abs_input: float
    """Largest input component [N]."""
    input_bound: float
    slack_total: float
    """Sum over steps and robots of the slack used [m/s]."""
    slack_max: float
    steps_with_slack: int
    slack_first_total: float
    """Slack of the first rows only (the velocity applied next) [m/s]."""
    steps_with_first_slack: int
    status_counts: dict[str, int]
    """Robot-steps by the chosen solver's status (`"solved"`, `"time_limit"`, ...)."""
    fallback_counts: dict[str, int]
    """Robot-steps by where their input came from (`vompc_edu.mpc.FALLBACK_KINDS`)."""
    attempt_failures: dict[str, int]
    """Failed solves by `"solver: status"` over every attempt, fallback solvers included
    (an error's message is cut to `"error"`)."""
    solve_time_median: float
    """[s] per robot-step (all iterations and attempts)."""
    solve_time_p90: float
    solve_time_max: float
    build_time_median: float
    """[s] per robot-step: linearisation, VO rows, assembly."""

    @property
    def collisions(self) -> int:
        """All colliding pairs, robot-obstacle and robot-robot."""
        return self.obstacle_collisions + self.robot_collisions

    @property
    def fallbacks(self) -> int:
        """Robot-steps whose input did not come from the chosen solver."""
        return sum(v for k, v in self.fallback_counts.items() if k != "none")

    def to_dict(self) -> dict:
        """JSON-ready summary (no time series; NaN and inf become None)."""

        def clean(v):
            if isinstance(v, np.ndarray):
                return [clean(x) for x in v.tolist()]
            if isinstance(v, list):
                return [clean(x) for x in v]
            if isinstance(v, float | np.floating):
                return float(v) if math.isfinite(v) else None
            if isinstance(v, np.integer):
                return int(v)
            return v

        out = {
            "controller": self.controller,
            "scenario": self.scenario,
            "duration": self.duration,
            "collisions": self.collisions,
            "obstacle_collisions": self.obstacle_collisions,
            "robot_collisions": self.robot_collisions,
            "collision_samples": self.collision_samples,
            "min_obstacle_clearance": clean(
                float(np.min(self.min_obstacle_clearance))
                if self.min_obstacle_clearance.size
                else math.inf
            ),
            "min_obstacle_distance_per_pair": clean(self.min_obstacle_distance),
            "min_robot_distance": clean(self.min_robot_distance),
            "min_robot_clearance": clean(self.min_robot_clearance),
            "final_tracking_error": clean(self.final_tracking_error),
            "mean_tracking_error": clean(self.mean_tracking_error),
            "final_formation_error": clean(self.final_formation_error),
            "mean_shape_error": clean(self.mean_shape_error),
            "max_shape_error": clean(self.max_shape_error),
            "encounter_margin": clean(self.encounter_margin),
            "encounter_samples": self.encounter_samples,
            "encounter_mean_shape_error": clean(self.encounter_mean_shape_error),
            "encounter_max_shape_error": clean(self.encounter_max_shape_error),
            "max_abs_input": clean(self.max_abs_input),
            "input_bound": clean(self.input_bound),
            "slack_total": clean(self.slack_total),
            "slack_max": clean(self.slack_max),
            "steps_with_slack": self.steps_with_slack,
            "slack_first_total": clean(self.slack_first_total),
            "steps_with_first_slack": self.steps_with_first_slack,
            "status_counts": dict(self.status_counts),
            "fallback_counts": dict(self.fallback_counts),
            "fallbacks": self.fallbacks,
            "attempt_failures": dict(self.attempt_failures),
            "solve_time_median": clean(self.solve_time_median),
            "solve_time_p90": clean(self.solve_time_p90),
            "solve_time_max": clean(self.solve_time_max),
            "build_time_median": clean(self.build_time_median),
        }
        return out

    def summary_rows(self) -> list[tuple[str, str]]:
        """`(name, value)` rows of the CLI's summary table."""
        clearance = (
            float(np.min(self.min_obstacle_clearance))
            if self.min_obstacle_clearance.size
            else math.inf
        )
        fb = ", ".join(f"{k} {v}" for k, v in sorted(self.fallback_counts.items()) if k != "none")
        st = ", ".join(f"{k} {v}" for k, v in sorted(self.status_counts.items()))
        return [
            ("controller", self.controller),
            ("simulated time [s]", f"{self.duration:.1f}"),
            (
                "collisions (robot-obstacle, robot-robot)",
                f"{self.obstacle_collisions}, {self.robot_collisions}",
            ),
            ("min obstacle clearance [m]", f"{clearance:.3f}"),
            ("min robot distance [m]", f"{self.min_robot_distance:.3f}"),
            ("final tracking error [m]", " ".join(f"{e:.3f}" for e in self.final_tracking_error)),
            ("mean tracking error [m]", " ".join(f"{e:.3f}" for e in self.mean_tracking_error)),
            ("final formation error [m]", " ".join(f"{e:.3f}" for e in self.final_formation_error)),
            (
                "shape error mean / max [m]",
                f"{self.mean_shape_error:.3f} / {self.max_shape_error:.3f}",
            ),
            (
                "encounter shape error mean / max [m]",
                (
                    f"{self.encounter_mean_shape_error:.3f} / "
                    f"{self.encounter_max_shape_error:.3f} "
                    f"({self.encounter_samples} of {self.shape_error.size} samples)"
                    if self.encounter_samples
                    else "no encounter"
                ),
            ),
            ("max |input| [N] (bound)", f"{self.max_abs_input:.3f} ({self.input_bound:.2f})"),
            (
                "slack total [m/s], steps with slack",
                f"{self.slack_total:.4f}, {self.steps_with_slack}",
            ),
            (
                "first-row slack [m/s], steps with it",
                f"{self.slack_first_total:.4f}, {self.steps_with_first_slack}",
            ),
            ("solver status", st or "-"),
            ("fallbacks", fb or "none"),
            (
                "failed solves",
                ", ".join(f"{k} {v}" for k, v in sorted(self.attempt_failures.items())) or "none",
            ),
            (
                "solve time median / p90 [ms]",
                f"{1e3 * self.solve_time_median:.3f} / {1e3 * self.solve_time_p90:.3f}",
            ),
            ("build time median [ms]", f"{1e3 * self.build_time_median:.3f}"),
        ]


def _sampled_obstacles(
    a: dict[str, np.ndarray], samples: int, per_period: int
) -> tuple[np.ndarray, np.ndarray]:
    """Obstacle positions `(samples, n_obs, 2)` at the log's sample times, and steps.

    Sample `j >= 1` lies in period `k = (j - 1) // S`, a fraction `((j - 1) % S + 1) / S`
    of the way through it; obstacles move at constant velocity within a period. The steps
    `(samples, n_obs, 2)` are each obstacle's displacement over the sample interval ending
    at that sample (zero at sample 0). That interval lies in the same period, so it starts
    at the position minus the step, even where an edit moved an obstacle between periods.
    """
    pos, vel = a["obstacle_positions"], a["obstacle_velocities"]
    if pos.ndim < 3 or pos.shape[1] == 0:
        empty = np.zeros((samples, 0, 2))
        return empty, empty
    S = per_period
    j = np.arange(samples)
    k = np.minimum(np.where(j == 0, 0, (j - 1) // S), pos.shape[0] - 1)
    frac = np.where(j == 0, 0.0, ((j - 1) % S + 1) / S)
    times = a["times"]
    period = np.diff(times) if times.size > 1 else np.zeros(1)
    period = np.concatenate([period, period[-1:]])[k]
    step = np.where(j == 0, 0.0, period / S)[:, None, None] * vel[k]
    return pos[k] + (frac * period)[:, None, None] * vel[k], step


def closest_approach(start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Smallest norm of `start + s (end - start)` over `s` in `[0, 1]`, shape `(...)`.

    `start`, `end` `(..., 2)` are relative positions at two consecutive samples [m]; between
    them both discs are taken to move in a straight line, exact for the obstacles and, over
    one sample interval, close for the robots. NaN (an absent obstacle) gives inf.
    """
    d = end - start
    dd = np.sum(d * d, axis=-1)
    s = -np.sum(start * d, axis=-1) / np.where(dd > 0.0, dd, 1.0)
    s = np.clip(s, 0.0, 1.0)
    out = np.linalg.norm(start + s[..., None] * d, axis=-1)
    return np.where(np.isnan(out), np.inf, out)


def swept_contacts(
    samples: ArrayLike,
    radii: ArrayLike,
    obstacles: ArrayLike | None = None,
    obstacle_radii: ArrayLike | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Which pairs came closer than the sum of their body radii over a run of samples.

    `samples` `(s, n, 2)` are the robots' positions [m] at `s` consecutive sample instants,
    `obstacles` `(s, m, 2)` the obstacles' at the same instants (NaN: absent), `radii` `(n,)`
    and `obstacle_radii` `(m,)` the body radii [m]. A pair is in contact when its distance
    at a sample, or between two samples along straight segments (`closest_approach`), is
    below the sum of the radii, as `compute_metrics` counts collisions. Returns the
    robot-obstacle contacts `(n, m)` and the robot-robot contacts `(n, n)` (symmetric, the
    diagonal false).
    """
    samples = np.asarray(samples, dtype=float)
    radii = np.asarray(radii, dtype=float)
    n = samples.shape[1]
    if obstacles is None or np.size(obstacles) == 0:
        obstacle_hit = np.zeros((n, 0), dtype=bool)
    else:
        obstacles = np.asarray(obstacles, dtype=float)
        rel = samples[:, :, None, :] - obstacles[:, None, :, :]
        d = _swept_distance(rel)
        obstacle_hit = d < radii[:, None] + np.asarray(obstacle_radii, dtype=float)[None, :]
    rel = samples[:, :, None, :] - samples[:, None, :, :]
    robot_hit = _swept_distance(rel) < radii[:, None] + radii[None, :]
    robot_hit[np.arange(n), np.arange(n)] = False
    return obstacle_hit, robot_hit


def _swept_distance(rel: np.ndarray) -> np.ndarray:
    """Smallest norm of relative positions `(s, ...)` at or between samples, `(...)`."""
    if rel.shape[0] < 2:
        d = np.linalg.norm(rel[0], axis=-1)
        return np.where(np.isnan(d), np.inf, d)
    return closest_approach(rel[:-1], rel[1:]).min(axis=0)


def clearances(
    positions: ArrayLike,
    radii: ArrayLike,
    obstacle_positions: ArrayLike,
    obstacle_radii: ArrayLike,
) -> np.ndarray:
    """Each robot's distance to the nearest obstacle or other robot minus both radii [m].

    `positions` `(n, 2)` and `obstacle_positions` `(m, 2)` [m] at one instant (a NaN row: an
    absent obstacle), `radii` `(n,)` and `obstacle_radii` `(m,)` [m]. Returns `(n,)`, inf
    for a robot with nothing else in the plane. Its smallest value over a run's samples is
    the run's `Metrics.min_obstacle_clearance` / `min_robot_clearance` at those samples.
    """
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    radii = np.asarray(radii, dtype=float)
    ob_pos = np.asarray(obstacle_positions, dtype=float).reshape(-1, 2)
    ob_radii = np.asarray(obstacle_radii, dtype=float).reshape(-1)
    n = pos.shape[0]
    out = np.full(n, np.inf)
    ok = np.all(np.isfinite(ob_pos), axis=1)
    if np.any(ok):
        d = np.linalg.norm(pos[:, None, :] - ob_pos[None, ok], axis=2)
        out = np.minimum(out, np.min(d - radii[:, None] - ob_radii[None, ok], axis=1))
    if n > 1:
        d = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=2) - (
            radii[:, None] + radii[None, :]
        )
        d[np.arange(n), np.arange(n)] = np.inf
        out = np.minimum(out, d.min(axis=1))
    return out


def shape_error(positions: ArrayLike, offsets: ArrayLike) -> np.ndarray:
    r"""Team shape error `(...)` [m] of positions `(..., n, 2)` [m] and offsets `(n, 2)` [m].

    With $e_i = p_i - d_i$ and their centroid $\bar e = \frac1n \sum_i e_i$,
    $$\sigma = \min_{c} \sqrt{\frac1n \sum_i \|p_i - (c + d_i)\|^2}
      = \sqrt{\frac1n \sum_i \|e_i - \bar e\|^2},$$
    the RMS distance of the robots from the desired formation (the offsets $d_i$ of
    eq. 5) placed where it fits them best, $c = \bar e$. It is translation invariant
    (adding one vector to every $p_i$ leaves it unchanged) and, as the offsets are fixed
    in the world frame, a turned formation is a shape error. Over the $n(n-1)/2$ pairs,
    $$\sum_{i<j} \|(p_i - p_j) - (d_i - d_j)\|^2 = \sum_{i<j} \|e_i - e_j\|^2
      = n \sum_i \|e_i - \bar e\|^2,$$
    so the RMS pairwise error is $\sqrt{2n/(n-1)}\,\sigma$: the same measure up to a
    factor. $\sigma$ is preferred because it reads as the tracking error does (metres per
    robot, with the leader's reference $p_r$ replaced by the best translation), so at every
    instant it is at most the RMS over robots of the tracking error
    $\|p_i - (p_r + d_i)\|$, and it is 0, not undefined, for one robot.
    """
    e = np.asarray(positions, dtype=float) - np.asarray(offsets, dtype=float)
    dev = e - e.mean(axis=-2, keepdims=True)
    return np.sqrt(np.mean(np.sum(dev * dev, axis=-1), axis=-1))


def encounter_mask(
    obstacle_distance: ArrayLike,
    contact: ArrayLike,
    margin: float = ENCOUNTER_MARGIN,
    *,
    vo_radius: ArrayLike | None = None,
    relative_speed: ArrayLike | None = None,
    tau: float | None = None,
) -> np.ndarray:
    r"""Sample instants `(samples,)` at which some robot meets some obstacle.

    With $\delta_{io}$ the centre distance of robot $i$ and obstacle $o$
    (`obstacle_distance`, `(samples, n, n_obs)` [m]), $r_i + r_o$ their body radii
    (`contact`, `(n, n_obs)`), $R_{io} = r^s_i + r_o$ the radius of their velocity
    obstacle (`vo_radius`: safety radius plus obstacle radius, as the OCA rows use it)
    and $\|v_{rel}\|$ their relative speed (`relative_speed`, `(samples, n, n_obs)`
    [m/s]), an instant is an *encounter* when for some pair
    $$\delta_{io} - (r_i + r_o) < m \quad\text{or}\quad
      \delta_{io} - R_{io} < \tau \|v_{rel}\|.$$
    The second test is the VO horizon: the truncated VO of eq. (11) lies at least
    $(\delta_{io} - R_{io}) / \tau$ from the origin of relative velocities, so the current
    relative velocity can be in it only when the obstacle's disc (grown by the safety
    radius) is less than $\tau$ away at the current relative speed. A straight pass at
    relative speed $v$ that would bring the centres together at $t_c$ meets this test for
    $|t - t_c| < \tau + R_{io} / v$: about $\tau$ before and after, whatever the speed, so
    encounters of slow and fast obstacles are compared over like windows (the team's
    window joins those of every robot the obstacle passes). The first test, `margin` $m$
    [m] edge to edge (`ENCOUNTER_MARGIN`), keeps a pair that is close but moving together
    (a robot backing away at the obstacle's speed) in the encounter. Without `tau` (or `vo_radius`,
    `relative_speed`) only the first test applies. Absent obstacles (infinite or NaN
    distance) never meet a robot.
    """
    d = np.asarray(obstacle_distance, dtype=float)
    if d.ndim != 3 or d.shape[2] == 0:
        return np.zeros(d.shape[0] if d.ndim else 0, dtype=bool)
    near = d - np.asarray(contact, dtype=float)[None] < margin
    if tau is not None and vo_radius is not None and relative_speed is not None:
        reach = float(tau) * np.asarray(relative_speed, dtype=float)
        near |= d - np.asarray(vo_radius, dtype=float)[None] < reach
    return np.any(near, axis=(1, 2))


def _relative_speeds(rel: np.ndarray, start: np.ndarray, sample_times: np.ndarray) -> np.ndarray:
    """Relative speed `(samples, n, n_obs)` [m/s] of each robot and obstacle at the samples.

    `rel` `(samples, n, n_obs, 2)` are the relative positions at the samples, `start`
    `(samples - 1, n, n_obs, 2)` where each sample interval began (the obstacle moves within
    one period only). The speed at sample `j >= 1` is the mean over the interval ending
    there, at sample 0 that of the first interval.
    """
    if rel.shape[0] < 2:
        return np.zeros(rel.shape[:3])
    h = np.diff(sample_times)
    h = np.where(h > 0.0, h, np.nan)
    speed = np.linalg.norm(rel[1:] - start, axis=-1) / h[:, None, None]
    return np.concatenate([speed[:1], speed])


def _attempt_failures(attempts: np.ndarray | None) -> dict[str, int]:
    """Failed solves by `"solver: status"` from the log's JSON attempt lists."""
    counts: Counter = Counter()
    if attempts is None or not attempts.size:
        return {}
    for text in attempts.reshape(-1).tolist():
        try:
            items = json.loads(text) if text else []
        except ValueError:
            continue
        for item in items:
            if not (isinstance(item, list) and len(item) == 3):
                continue
            _backend, solver, status = (str(x) for x in item)
            if status != "solved":
                counts[f"{solver}: {status.split(':', 1)[0]}"] += 1
    return dict(sorted(counts.items()))


def _check_log(log) -> tuple[dict[str, np.ndarray], dict]:
    """The log's arrays and metadata, checked for consistent shapes.

    Raises `ValueError` naming the record that disagrees.
    """
    if not (
        callable(getattr(log, "arrays", None)) and isinstance(getattr(log, "meta", None), dict)
    ):
        raise ValueError(f"log must be a SimLog, got {type(log).__name__}")
    try:
        a = log.arrays()
    except (ValueError, TypeError, KeyError) as exc:
        raise ValueError(f"log records are inconsistent: {exc}") from None
    meta = log.meta
    states, times = a.get("states"), a.get("times")
    if states is None or states.ndim != 3 or states.shape[0] == 0:
        raise ValueError("log has no recorded state (states must have shape (K+1, n, nx))")
    inputs = a.get("inputs")
    n = states.shape[1]
    K = inputs.shape[0] if inputs is not None and inputs.ndim >= 1 else 0
    expect = {
        "states": (K + 1, n),
        "times": (K + 1,),
        "slots": (K + 1, n, 2),
        "inputs": (K, n),
        "status": (K, n),
        "fallback": (K, n),
        "slack": (K, n),
        "solve_time": (K, n),
        "build_time": (K, n),
    }
    for key, shape in expect.items():
        arr = a.get(key)
        if K == 0 and key not in ("states", "times", "slots"):
            continue
        if arr is None or arr.shape[: len(shape)] != shape:
            got = None if arr is None else arr.shape
            raise ValueError(
                f"log {key} must have shape {shape} for {K} steps (the length of inputs) "
                f"of {n} robots, got {got}"
            )
    samples = a.get("sample_positions")
    if samples is None or samples.ndim != 3 or samples.shape[1:] != (n, 2) or not samples.size:
        got = None if samples is None else samples.shape
        raise ValueError(f"log sample_positions must have shape (samples, {n}, 2), got {got}")
    per_period = meta.get("samples_per_period", 1)
    sample_times = a.get("sample_times")
    if sample_times is None or sample_times.shape != (samples.shape[0],):
        raise ValueError("log sample_times and sample_positions must have the same length")
    if isinstance(per_period, int) and samples.shape[0] != K * per_period + 1:
        raise ValueError(
            f"log sample_positions must hold {K * per_period + 1} samples for {K} steps "
            f"({per_period} per period), got {samples.shape[0]}"
        )
    for key in ("radii", "safety_radii"):
        if key in meta and np.shape(meta[key]) != (n,):
            raise ValueError(f"log meta {key} must hold {n} values, got {np.shape(meta[key])}")
    if "offsets" in meta and np.shape(meta["offsets"]) != (n, 2):
        raise ValueError(
            f"log meta offsets must have shape ({n}, 2), got {np.shape(meta['offsets'])}"
        )
    neighbours = meta.get("neighbours")
    if neighbours is not None and (
        len(neighbours) != n
        or not all(isinstance(j, int) and 0 <= j < n for nb in neighbours for j in nb)
    ):
        raise ValueError(f"log meta neighbours must list indices of the {n} robots")
    if not np.all(np.isfinite(times)):
        raise ValueError("log times must be finite")
    return a, meta


def _vo_horizon(meta: dict) -> float | None:
    """The run's VO horizon `tau` [s] from its settings, `None` when the log has none."""
    settings = meta.get("settings")
    tau = settings.get("tau") if isinstance(settings, dict) else None
    if isinstance(tau, bool) or not isinstance(tau, int | float):
        return None
    return float(tau) if math.isfinite(tau) and tau > 0 else None


def compute_metrics(log, encounter_margin: float = ENCOUNTER_MARGIN) -> Metrics:
    """All metrics of a `SimLog`.

    `encounter_margin` [m] is the edge-to-edge distance of a robot and an obstacle that
    makes an encounter whatever their relative speed; the VO horizon of the encounter
    test is the `tau` of the log's settings (`encounter_mask`).

    Raises
    ------
    ValueError
        When `log` is not a log, holds no state, or its records disagree in shape, or
        `encounter_margin` is not a non-negative finite number.
    """
    encounter_margin = checks.number(encounter_margin, "encounter_margin", "distance")
    a, meta = _check_log(log)
    states = a["states"]
    n = states.shape[1]
    pos = states[:, :, :2]
    slots = a["slots"]
    tracking = np.linalg.norm(pos - slots, axis=2)
    offsets = np.asarray(meta.get("offsets", np.zeros((n, 2))), dtype=float).reshape(n, 2)
    neighbours = meta.get("neighbours", [[] for _ in range(n)])
    formation = np.zeros_like(tracking)
    for i in range(n):
        nb = list(neighbours[i])
        if nb:
            rel = pos[:, i : i + 1, :] - pos[:, nb, :] - (offsets[i] - offsets[nb])[None]
            formation[:, i] = np.sqrt(np.mean(np.sum(rel**2, axis=2), axis=1))
    samples = a["sample_positions"]
    n_samp = samples.shape[0]
    radii = np.asarray(meta.get("radii", np.zeros(n)), dtype=float)
    obs, obs_step = _sampled_obstacles(a, n_samp, int(meta.get("samples_per_period", 1)))
    obs_radii = a["obstacle_radii"]
    if obs.shape[1]:
        rel = samples[:, :, None, :] - obs[:, None, :, :]
        d_obs = np.linalg.norm(rel, axis=3)
        d_obs = np.where(np.isnan(d_obs), np.inf, d_obs)
        r_obs = np.nanmax(obs_radii, axis=0) if obs_radii.ndim == 2 else obs_radii
        contact_obs = radii[:, None] + r_obs[None, :]
        min_obs = d_obs.min(axis=0)
        start = samples[:-1, :, None, :] - (obs[1:] - obs_step[1:])[:, None, :, :]
        if n_samp > 1:
            between = closest_approach(start, rel[1:])
            min_obs = np.minimum(min_obs, between.min(axis=0))
        safety = np.asarray(meta.get("safety_radii", radii), dtype=float)
        vo_radius = safety[:, None] + r_obs[None, :]
        rel_speed = _relative_speeds(rel, start, a["sample_times"])
        clearance = min_obs - contact_obs
        obs_hit = d_obs < contact_obs[None]
        obs_pairs = int(np.count_nonzero(min_obs < contact_obs))
    else:
        d_obs = np.zeros((n_samp, n, 0))
        min_obs = clearance = contact_obs = vo_radius = np.zeros((n, 0))
        rel_speed = np.zeros((n_samp, n, 0))
        obs_hit = np.zeros((n_samp, n, 0), dtype=bool)
        obs_pairs = 0
    rel_rob = samples[:, :, None, :] - samples[:, None, :, :]
    d_rob = np.linalg.norm(rel_rob, axis=3)
    d_rob[:, np.arange(n), np.arange(n)] = np.inf
    contact_rob = radii[:, None] + radii[None, :]
    rob_hit = d_rob < contact_rob[None]
    iu = np.triu_indices(n, 1)
    min_rob_pair = d_rob[:, iu[0], iu[1]].min(axis=0) if n > 1 else np.zeros(0)
    if n > 1 and n_samp > 1:
        rel_pairs = rel_rob[:, iu[0], iu[1]]
        min_rob_pair = np.minimum(
            min_rob_pair, closest_approach(rel_pairs[:-1], rel_pairs[1:]).min(axis=0)
        )
    min_rob = float(min_rob_pair.min()) if n > 1 else math.inf
    min_rob_clear = float(np.min(min_rob_pair - contact_rob[iu])) if n > 1 else math.inf
    shape = shape_error(samples, offsets)
    tau = _vo_horizon(meta)
    meeting = encounter_mask(
        d_obs,
        contact_obs,
        float(encounter_margin),
        vo_radius=vo_radius,
        relative_speed=rel_speed,
        tau=tau,
    )
    inputs = a["inputs"]
    bound = meta.get("input_bound", [math.inf])
    slack = a["slack"]
    slack_first = a.get("slack_first", np.zeros_like(slack))
    solve_time = a["solve_time"]
    build_time = a["build_time"]
    status_counts = Counter(a["status"].reshape(-1).tolist()) if a["status"].size else Counter()
    fallback_counts = (
        Counter(a["fallback"].reshape(-1).tolist()) if a["fallback"].size else Counter()
    )
    for kind in ("none", "backend", "shifted_plan", "brake"):
        fallback_counts.setdefault(kind, 0)
    attempt_failures = _attempt_failures(a.get("attempts"))
    times = a["times"]
    return Metrics(
        controller=str(meta.get("controller", "")),
        scenario=str(meta.get("scenario", "")),
        duration=float(times[-1] - times[0]) if times.size else 0.0,
        times=times,
        tracking_error=tracking,
        formation_error=formation,
        sample_times=a["sample_times"],
        obstacle_distance=d_obs,
        robot_distance=d_rob,
        final_tracking_error=tracking[-1],
        mean_tracking_error=tracking.mean(axis=0),
        final_formation_error=formation[-1],
        shape_error=shape,
        in_encounter=meeting,
        encounter_margin=float(encounter_margin),
        mean_shape_error=float(shape.mean()),
        max_shape_error=float(shape.max()),
        encounter_samples=int(np.count_nonzero(meeting)),
        encounter_mean_shape_error=float(shape[meeting].mean()) if meeting.any() else math.nan,
        encounter_max_shape_error=float(shape[meeting].max()) if meeting.any() else math.nan,
        min_obstacle_distance=min_obs,
        min_obstacle_clearance=clearance,
        min_robot_distance=min_rob,
        min_robot_clearance=min_rob_clear,
        obstacle_collisions=obs_pairs,
        robot_collisions=int(np.count_nonzero(min_rob_pair < contact_rob[iu])),
        collision_samples=int(
            np.count_nonzero(obs_hit.any(axis=(1, 2)) | rob_hit.any(axis=(1, 2)))
        ),
        max_abs_input=float(np.max(np.abs(inputs))) if inputs.size else 0.0,
        input_bound=float(np.min(bound)),
        slack_total=float(np.sum(slack)) if slack.size else 0.0,
        slack_max=float(np.max(slack)) if slack.size else 0.0,
        steps_with_slack=int(np.count_nonzero(np.any(slack > 1e-6, axis=1))) if slack.size else 0,
        slack_first_total=float(np.sum(slack_first)) if slack_first.size else 0.0,
        steps_with_first_slack=(
            int(np.count_nonzero(np.any(slack_first > 1e-6, axis=1))) if slack_first.size else 0
        ),
        status_counts=dict(status_counts),
        fallback_counts=dict(fallback_counts),
        attempt_failures=attempt_failures,
        solve_time_median=float(np.median(solve_time)) if solve_time.size else math.nan,
        solve_time_p90=float(np.percentile(solve_time, 90)) if solve_time.size else math.nan,
        solve_time_max=float(np.max(solve_time)) if solve_time.size else math.nan,
        build_time_median=float(np.median(build_time)) if build_time.size else math.nan,
    )


def closed_loop_cost(log, scenario, settings) -> dict[str, float]:
    r"""The closed-loop cost of a run, and its terms.

    Keys `total`, `position`, `velocity`, `formation`, `regularisation`, `input`: the stage
    cost of `vompc_edu.settings` on what happened rather than on a plan,

    $$ J = \sum_{k=1}^{K} \sum_i \big( w_p \|p_{ik} - (p_r + d_i)\|^2 + w_v \|v_{ik} - v_r\|^2
       + w_f \sum_j \|p_{ik} - p_{jk} - (d_i - d_j)\|^2 + w_g\, g^T x_{ik}^2 \big)
       + \sum_{k=0}^{K-1} \sum_i w_u \|\tau_{ik}\|^2 $$

    at the control instants, with the weights of `settings` (no terminal weight, no slack):
    one number to compare controllers by on the same scenario.
    """
    a = log.arrays()
    w = settings.weights
    model = scenario.build_model()
    states, inputs, slots, times = a["states"], a["inputs"], a["slots"], a["times"]
    K = inputs.shape[0]
    x = states[1 : K + 1]
    pos = x[..., :2]
    vel = model.world_velocity(x)
    v_ref = scenario.leader.velocity(times[1 : K + 1])
    offsets = np.asarray(log.meta["offsets"], dtype=float)
    terms = {
        "position": w.position * float(np.sum((pos - slots[1 : K + 1]) ** 2)),
        "velocity": w.velocity * float(np.sum((vel - v_ref[:, None, :]) ** 2)),
        "formation": 0.0,
        "regularisation": w.regularisation * float(np.sum(model.stage_regularisation() * x**2)),
        "input": w.input * float(np.sum(inputs**2)),
    }
    for i, nb in enumerate(log.meta["neighbours"]):
        for j in nb:
            rel = pos[:, i] - pos[:, j] - (offsets[i] - offsets[j])
            terms["formation"] += w.formation * float(np.sum(rel**2))
    terms["total"] = sum(terms.values())
    return terms
