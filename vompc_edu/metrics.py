r"""Metrics of a closed-loop run, computed from its `SimLog`.

* tracking error $\|p_i(t) - (p_r(t) + d_i)\|$ [m] (the paper's Figs. 5 and 9);
* formation error, the RMS over neighbours of $\|p_i - p_j - (d_i - d_j)\|$ [m] (eq. 5);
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

__all__ = ["Metrics", "closest_approach", "compute_metrics"]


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


def compute_metrics(log) -> Metrics:
    """All metrics of a `SimLog`.

    Raises
    ------
    ValueError
        When `log` is not a log, holds no state, or its records disagree in shape.
    """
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
        if n_samp > 1:
            start = samples[:-1, :, None, :] - (obs[1:] - obs_step[1:])[:, None, :, :]
            between = closest_approach(start, rel[1:])
            min_obs = np.minimum(min_obs, between.min(axis=0))
        clearance = min_obs - contact_obs
        obs_hit = d_obs < contact_obs[None]
        obs_pairs = int(np.count_nonzero(min_obs < contact_obs))
    else:
        d_obs = np.zeros((n_samp, n, 0))
        min_obs = clearance = np.zeros((n, 0))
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
