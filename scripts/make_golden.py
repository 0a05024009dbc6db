"""Regenerate the recorded data of the test suite in `tests/golden/`.

What it writes
--------------
* `tests/golden/paper_formation.json`, `tests/golden/paper_obstacles.json`: the metrics of
  the closed-loop run of the paper's two scenarios with the packaged settings (controller
  `"vompc"`, default backend and solver), as `Metrics.to_dict()` without the wall-time
  entries, plus the settings and versions they were made with. `tests/test_sim.py`
  compares a fresh run with them (the golden runs).
  With them, the sensitivity of each metric: the largest change seen when one robot's
  initial x position is perturbed by `PERTURBATIONS` [m] (solver-tolerance-sized changes).
  The closed loop of `paper_obstacles` amplifies such changes (the reciprocal robot-robot
  rows of the transient), so its path-dependent metrics are reproducible only to this
  spread; the tests check that their stated tolerances cover it. The tracking error is also
  stored as a time series (`SERIES_PERIOD`), compared tightly where it is reproducible.
* `tests/golden/stages.npz`: the `StageData` of one robot's control step (the numbers of
  one QP of eq. 14) recorded in those same runs at chosen instants: the first step, the
  transient, steady state, steps where an OCA row is active, where a row is inside the
  velocity obstacle, and the steps with the most slack. With each stage its `QPStructure`
  fields and why it was chosen (`index_json`). `tests/test_qp.py` checks the three QP
  forms on them and `tests/test_backends.py` compares every installed solver on them.

How and when to regenerate
--------------------------
From the repository root::

    PYTHONPATH=. python scripts/make_golden.py            # the golden runs
    PYTHONPATH=. python scripts/make_golden.py --stages   # and the recorded QPs

The recorded QPs are test *inputs*: they stay valid while the QP itself (cost,
constraints, model, scenario) is unchanged, whichever solver made the run they were taken
from, so they are rewritten only with `--stages`. A change of solver moves the golden runs
(the closed loop of `paper_obstacles` is chaotic) but not the meaning of the stages.

Regenerate only after an *intended* change of behaviour: the cost or constraints of the
QP, a model, a scenario file, the default settings or the default solver. Say in the
commit why the numbers changed. A change that is meant to keep the behaviour (a speed-up,
a refactor) must pass the tests against the data as it is; regenerating to make such a
change pass would hide exactly what the golden tests are for. The run is deterministic, so
running the script twice on the same code gives the same files.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from vompc_edu import __version__  # noqa: E402
from vompc_edu.metrics import compute_metrics  # noqa: E402
from vompc_edu.scenario import load_scenario  # noqa: E402
from vompc_edu.sim import Simulation  # noqa: E402

GOLDEN = ROOT / "tests" / "golden"
SCENARIOS = ("paper_formation", "paper_obstacles")
TIMING_KEYS = ("solve_time_median", "solve_time_p90", "solve_time_max", "build_time_median")
STAGE_FIELDS = ("x0", "A", "B", "c", "C", "e", "reference", "neighbour_targets", "G", "h")
PERTURBATIONS = (1e-9, -1e-7, 1e-6)
"""Initial-position perturbations [m] of the sensitivity runs, applied to each robot in turn."""
SERIES_PERIOD = 1.0
"""Sampling period [s] of the stored tracking-error series."""
ACTIVE_TOL = 1e-6
"""A row counts as active when `|normal @ v - offset| < ACTIVE_TOL` [m/s]."""


def golden_metrics(metrics) -> dict:
    """`Metrics.to_dict()` without wall times (they are not behaviour)."""
    data = metrics.to_dict()
    for key in TIMING_KEYS:
        data.pop(key, None)
    return data


def tracking_series(metrics) -> tuple[list[float], list[list[float]]]:
    """Tracking error `(times, (T, n))` every `SERIES_PERIOD` seconds [s, m]."""
    times = metrics.times
    step = round(SERIES_PERIOD / float(times[1] - times[0]))
    keep = np.arange(0, times.size, step)
    return times[keep].tolist(), metrics.tracking_error[keep].tolist()


def _flat(value) -> np.ndarray:
    if isinstance(value, dict):
        return np.array([value[k] for k in sorted(value)], dtype=float)
    return np.atleast_1d(np.asarray(value, dtype=float))


def sensitivity(name: str, golden: dict, series: list) -> dict:
    """Largest change of every numeric metric under `PERTURBATIONS` of the initial state."""
    scenario = load_scenario(name)
    spread: dict[str, float] = {}
    series_spread = np.zeros_like(np.asarray(series, dtype=float))
    for robot in range(len(scenario.robots)):
        for eps in PERTURBATIONS:
            sim = Simulation(scenario, "vompc")
            sim.states[robot, 0] += eps
            metrics = compute_metrics(sim.run())
            data = golden_metrics(metrics)
            for key, value in data.items():
                if key in ("controller", "scenario") or value is None:
                    continue
                ref = golden[key]
                if isinstance(value, dict) and set(value) != set(ref):
                    spread[key] = float("inf")
                    continue
                diff = float(np.max(np.abs(_flat(value) - _flat(ref)), initial=0.0))
                spread[key] = max(spread.get(key, 0.0), diff)
            _, values = tracking_series(metrics)
            series_spread = np.maximum(series_spread, np.abs(np.asarray(values) - series))
    return {
        "perturbations_m": list(PERTURBATIONS),
        "spread": spread,
        "tracking_error_series_spread": series_spread.max(axis=1).tolist(),
    }


def run_recording(name: str):
    """Run a scenario with the packaged settings, recording every QP's `StageData`.

    Returns `(simulation, records)`; `records` holds `(step, robot, time, stage, result)`.
    """
    scenario = load_scenario(name)
    sim = Simulation(scenario, "vompc")
    pending: dict[int, object] = {}

    def recorder(i, solve):
        def wrapped(stage):
            pending[i] = stage.copy()
            return solve(stage)

        return wrapped

    units = []
    for i, controller in enumerate(sim.controllers):
        # with several QPs per step, the last one's stage is kept (each call overwrites)
        controller.solver.solve = recorder(i, controller.solver.solve)
        units.append(controller.solver)
    records = []
    n_steps = round(scenario.duration / sim.dt)
    for step in range(n_steps):
        t = sim.t
        pending.clear()
        results = sim.make_step()
        for i, res in enumerate(results):
            records.append((step, i, t, pending[i], res))
    for controller, unit in zip(sim.controllers, units, strict=True):
        if controller.solver is not unit:
            raise RuntimeError("a controller rebuilt its problem; the recording is incomplete")
    return sim, records


def _pick(records, chosen, reason, key=None, where=None):
    """Add the record maximising `key` among those satisfying `where` (not yet chosen)."""
    pool = [r for r in records if (r[0], r[1]) not in {(c[0], c[1]) for c, _ in chosen}]
    if where is not None:
        pool = [r for r in pool if where(r)]
    if not pool:
        return
    record = max(pool, key=key) if key is not None else pool[0]
    chosen.append((record, reason))


def _obstacle_rows(res):
    hp = res.halfplanes
    return [m for m, (kind, _j) in enumerate(hp.sources) if kind == "obstacle"]


def _active_obstacle_row(res) -> bool:
    rows = _obstacle_rows(res)
    if not rows:
        return False
    v = res.halfplanes.violation[:, rows]
    return bool(np.any(np.abs(v) < ACTIVE_TOL)) and res.slack_total < 1e-9


def _active_obstacle_count(res) -> int:
    rows = _obstacle_rows(res)
    return int(np.sum(np.abs(res.halfplanes.violation[:, rows]) < ACTIVE_TOL))


def _inside_obstacle_row(res) -> bool:
    rows = _obstacle_rows(res)
    return bool(rows) and bool(np.any(res.halfplanes.inside[:, rows]))


def select(name: str, records) -> list:
    """The instants kept for `name`, each with the reason it was chosen."""
    chosen: list = []
    by_time = {(r[0], r[1]): r for r in records}
    n_steps = max(r[0] for r in records) + 1
    chosen.append((by_time[(0, 0)], "first step (zero-input rollout guess, saturated inputs)"))
    _pick(records, chosen, "transient", where=lambda r: r[0] == n_steps // 8 and r[1] == 1)
    _pick(records, chosen, "steady state", where=lambda r: r[0] == n_steps - 2 and r[1] == 2)
    _pick(records, chosen, "most slack", key=lambda r: r[4].slack_total)
    _pick(records, chosen, "second most slack", key=lambda r: r[4].slack_total)
    _pick(
        records,
        chosen,
        "slack in the transient (robot-robot rows)",
        key=lambda r: r[4].slack_total,
        where=lambda r: r[4].slack_total > 1e-6 and r[0] < n_steps // 4,
    )
    if name == "paper_obstacles":
        _pick(
            records,
            chosen,
            "active obstacle rows, no slack",
            key=lambda r: _active_obstacle_count(r[4]),
            where=lambda r: _active_obstacle_row(r[4]),
        )
        _pick(
            records,
            chosen,
            "obstacle row inside the velocity obstacle",
            key=lambda r: int(np.sum(r[4].halfplanes.inside)),
            where=lambda r: _inside_obstacle_row(r[4]),
        )
    return chosen


def structure_fields(structure) -> dict:
    """JSON-ready fields of a `QPStructure`."""
    w = structure.weights
    return {
        "horizon": structure.horizon,
        "nx": structure.nx,
        "nu": structure.nu,
        "slots": structure.slots,
        "neighbours": structure.neighbours,
        "weights": {k: float(getattr(w, k)) for k in w.__dataclass_fields__},
        "input_bound": [float(b) for b in structure.input_bound],
        "regularisation": [float(g) for g in structure.regularisation],
        "slack_per_row": bool(structure.slack_per_row),
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Regenerate the recorded test data.")
    parser.add_argument(
        "--stages",
        action="store_true",
        help="also rewrite tests/golden/stages.npz (the recorded QPs; see the module docstring)",
    )
    args = parser.parse_args(argv)
    GOLDEN.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    index = []
    for name in SCENARIOS:
        sim, records = run_recording(name)
        metrics = compute_metrics(sim.log)
        data = golden_metrics(metrics)
        times, values = tracking_series(metrics)
        data["tracking_error_series"] = {"times": times, "values": values}
        data["sensitivity"] = sensitivity(name, golden_metrics(metrics), values)
        data["generator"] = {
            "script": "scripts/make_golden.py",
            "vompc_edu": __version__,
            "numpy": np.__version__,
            "python": platform.python_version(),
            "settings": sim.settings.to_dict(),
        }
        path = GOLDEN / f"{name}.json"
        path.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")
        print(f"wrote {path.relative_to(ROOT)}")
        for (step, robot, t, stage, res), reason in select(name, records):
            k = len(index)
            for f in STAGE_FIELDS:
                arrays[f"s{k}_{f}"] = np.asarray(getattr(stage, f), dtype=float)
            hp = res.halfplanes
            index.append(
                {
                    "scenario": name,
                    "step": step,
                    "robot": robot,
                    "time": t,
                    "reason": reason,
                    "sources": [list(s) for s in hp.sources],
                    "slack_total": res.slack_total,
                    "active_rows": int(np.sum(np.abs(hp.violation) < ACTIVE_TOL)),
                    "inside_rows": int(np.sum(hp.inside)),
                    "structure": structure_fields(sim.controllers[robot].structure),
                }
            )
            print(f"  stage {k}: {name} t = {t:.1f} s robot {robot}: {reason}")
    if not args.stages:
        return
    arrays["index_json"] = np.asarray(json.dumps(index))
    path = GOLDEN / "stages.npz"
    np.savez_compressed(path, **arrays)
    print(f"wrote {path.relative_to(ROOT)} ({len(index)} stages, {path.stat().st_size} bytes)")


if __name__ == "__main__":
    main()
