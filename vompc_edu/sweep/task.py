"""One run of a study, as plain data that travels to any worker: its hash, its execution, its row.

A run is described by plain data (the scenario's TOML text, the controller kind, the seed),
so `run_task` can execute on any worker that has the package installed; its content hash is
the SHA-256 of the canonical JSON of that description. The run's row holds the varied values,
the drawn encounter and the closed-loop metrics, flattened into columns.
"""

from __future__ import annotations

import hashlib
import json
import math
import socket
import sys
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from vompc_edu.checks import one_line
from vompc_edu.scenario import scenario_from_toml

__all__ = [
    "ERROR_LENGTH",
    "HASH_FORMAT",
    "TIMING_COLUMNS",
    "content_hash",
    "failed_row",
    "json_value",
    "package_version",
    "run_task",
    "worker_info",
]

HASH_FORMAT = 1
"""Version of the hashed run description; bump it when the description changes meaning."""

TIMING_COLUMNS = (
    "solve_time_median",
    "solve_time_p90",
    "solve_time_max",
    "build_time_median",
    "run_time",
    "host",
)
"""Columns that depend on the machine and its load, not on the run's content."""

ERROR_LENGTH = 500
"""Longest error message kept in a failed row (characters)."""


def json_value(value: Any) -> Any:
    """A grid value as plain JSON data (tuples become lists)."""
    if isinstance(value, tuple):
        return [json_value(v) for v in value]
    return value


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def content_hash(task: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of a run's full description, independent of how the study spelled it.

    The description is the scenario as `scenario_from_toml` reads back its TOML text (so
    `tau = 5` and `tau = 5.0` agree, and every default is written out), without its
    free-text description, plus the controller kind and the seed. The study's name, the
    run's index and the order of the grid's keys do not enter.
    """
    scenario = scenario_from_toml(task["scenario"], "<run>").to_dict()
    scenario["scenario"].pop("description", None)
    description = {
        "format": HASH_FORMAT,
        "controller": task["controller"],
        "seed": task.get("seed"),
        "scenario": scenario,
    }
    return hashlib.sha256(_canonical(description).encode()).hexdigest()


def package_version() -> str:
    """The installed vompc-edu version (a worker's must match the client's)."""
    from vompc_edu import __version__

    return __version__


def worker_info() -> dict[str, Any]:
    """What a worker offers: package version, host, and installed solvers per backend."""
    from vompc_edu.backends import available_solvers

    return {
        "version": package_version(),
        "host": socket.gethostname(),
        "python": sys.version.split()[0],
        "solvers": {b: list(available_solvers(b)) for b in ("direct", "qpsolvers", "cvxpy")},
    }


def _mean(values: Any) -> float | None:
    vals = [v for v in (values or []) if v is not None]
    return float(np.mean(vals)) if vals else None


def _max(values: Any) -> float | None:
    vals = [v for v in (values or []) if v is not None]
    return float(np.max(vals)) if vals else None


def _flatten_metrics(metrics: dict, log_arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """One row's metric columns from `Metrics.to_dict()` (per-robot lists: mean and max)."""
    fb = metrics.get("fallback_counts", {})
    solvers = [s for s in np.asarray(log_arrays["solver"]).reshape(-1).tolist() if s]
    status = metrics.get("status_counts", {})
    out = {
        "simulated_time": metrics["duration"],
        "collisions": metrics["collisions"],
        "collided": bool(metrics["collisions"] > 0),
        "obstacle_collisions": metrics["obstacle_collisions"],
        "robot_collisions": metrics["robot_collisions"],
        "collision_samples": metrics["collision_samples"],
        "min_obstacle_clearance": metrics["min_obstacle_clearance"],
        "min_robot_distance": metrics["min_robot_distance"],
        "min_robot_clearance": metrics["min_robot_clearance"],
    }
    for name in ("mean_tracking_error", "final_tracking_error", "final_formation_error"):
        out[name] = _mean(metrics[name])
        out[f"{name}_max"] = _max(metrics[name])
    out.update(
        {
            "mean_shape_error": metrics["mean_shape_error"],
            "max_shape_error": metrics["max_shape_error"],
            "encounter_samples": metrics["encounter_samples"],
            "encounter_mean_shape_error": metrics["encounter_mean_shape_error"],
            "encounter_max_shape_error": metrics["encounter_max_shape_error"],
            "max_abs_input": metrics["max_abs_input"],
            "input_bound": metrics["input_bound"],
            "slack_total": metrics["slack_total"],
            "slack_max": metrics["slack_max"],
            "steps_with_slack": metrics["steps_with_slack"],
            "fallbacks": metrics["fallbacks"],
            "fallback_backend": fb.get("backend", 0),
            "fallback_shifted_plan": fb.get("shifted_plan", 0),
            "fallback_brake": fb.get("brake", 0),
            "robot_steps": int(sum(status.values())),
            "robot_steps_solved": int(status.get("solved", 0)),
            "status_counts": _canonical(dict(sorted(status.items()))),
            "solver_used": Counter(solvers).most_common(1)[0][0] if solvers else "",
            "solve_time_median": metrics["solve_time_median"],
            "solve_time_p90": metrics["solve_time_p90"],
            "solve_time_max": metrics["solve_time_max"],
            "build_time_median": metrics["build_time_median"],
        }
    )
    return out


def _encounter_columns(drawn: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    fractions = [o["speed_fraction"] for o in drawn]
    return {
        "obstacles": len(drawn),
        "obstacle_speed_fraction": max(fractions) if fractions else None,
        "obstacle_speed_fraction_min": min(fractions) if fractions else None,
        "obstacle_speed": max(float(np.hypot(*o["velocity"])) for o in drawn) if drawn else None,
        "obstacle_radius_max": max(o["radius"] for o in drawn) if drawn else None,
        "encounter": _canonical(drawn) if drawn else "",
    }


def _base_row(task: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(task, Mapping):
        task = {}
    row = {
        "run": task.get("run"),
        "hash": task.get("hash", ""),
        "study": task.get("study", ""),
        "scenario": "",
        "controller": task.get("controller", ""),
        "seed_index": task.get("seed_index"),
        "seed": task.get("seed"),
    }
    for key, value in dict(task.get("values", {})).items():
        row[key] = _canonical(value) if isinstance(value, (list, dict)) else value
    row.update(_encounter_columns(task.get("encounter", ())))
    return row


def _error_line(exc: BaseException) -> str:
    text = one_line(exc)
    line = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return line[:ERROR_LENGTH]


def failed_row(task: Mapping[str, Any], exc: BaseException, run_time: float = math.nan) -> dict:
    """The row of a run that raised: `status = "failed"`, the error on one line."""
    row = _base_row(task)
    row.update({"status": "failed", "error": _error_line(exc), "run_time": run_time})
    row.update({"host": socket.gethostname(), "version": package_version()})
    return row


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Execute one run and return its row; never raises for a failing run.

    Parameters
    ----------
    task
        One entry of `SweepSpec.tasks()`: plain data, so it can travel to a remote worker.

    Returns
    -------
    dict
        The varied values, the seed, the encounter summary, `status` (`"ok"` or
        `"failed"`), `error` (one line, empty when ok), the closed-loop metrics, `run_time`
        [s] (wall time of the run on its worker), `host` and the package `version`.
    """
    t0 = time.perf_counter()
    try:
        from vompc_edu.metrics import compute_metrics
        from vompc_edu.sim import Simulation

        row = _base_row(task)
        scenario = scenario_from_toml(task["scenario"], f"run {task.get('run')}")
        row["scenario"] = scenario.name
        log = Simulation(scenario, task["controller"]).run()
        metrics = compute_metrics(log).to_dict()
        row.update({"status": "ok", "error": ""})
        row.update(_flatten_metrics(metrics, log.arrays()))
    except Exception as exc:  # a failing run is a result, never a lost task
        return failed_row(task, exc, time.perf_counter() - t0)
    row.update(
        {
            "run_time": time.perf_counter() - t0,
            "host": socket.gethostname(),
            "version": package_version(),
        }
    )
    return row
