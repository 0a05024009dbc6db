"""Scenario 2 end to end with the fast path and the cvxpy path: wall time and metrics.

    python benchmarks/bench_closed_loop.py [--quick]

Both simulations advance in lockstep (one team step of each in turn), so machine load
falls on both alike. Timed: building the `Simulation` (the controllers) and every
`Simulation.make_step` (three robots' control steps and the integration of the true
dynamics); cvxpy compiles its problems in the first step, which is also shown apart.
A third run, the fast path with PIQP instead of DAQP, is the control: it shows how much
two runs differ when only the QP solver changes. `--quick` runs the first 35 s, which
hold both encounters; the full run is the scenario's 70 s.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.machine import pin_threads

pin_threads()

import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.problems import paper_scenario  # noqa: E402
from benchmarks.timing import markdown_table  # noqa: E402
from vompc_edu.metrics import compute_metrics  # noqa: E402
from vompc_edu.sim import Simulation  # noqa: E402

METRICS = (
    ("collisions", lambda m: str(m.collisions)),
    ("min obstacle clearance [m]", lambda m: f"{float(np.min(m.min_obstacle_clearance)):.4f}"),
    ("min robot distance [m]", lambda m: f"{m.min_robot_distance:.4f}"),
    ("mean tracking error [m]", lambda m: " ".join(f"{e:.4f}" for e in m.mean_tracking_error)),
    ("final tracking error [m]", lambda m: " ".join(f"{e:.4f}" for e in m.final_tracking_error)),
    ("final formation error [m]", lambda m: " ".join(f"{e:.4f}" for e in m.final_formation_error)),
    ("max abs input [N]", lambda m: f"{m.max_abs_input:.4f}"),
    ("slack total [m/s]", lambda m: f"{m.slack_total:.4f}"),
    ("steps with slack", lambda m: str(m.steps_with_slack)),
    ("fallbacks", lambda m: str(m.fallbacks)),
    (
        "solver statuses",
        lambda m: ", ".join(f"{k} {n}" for k, n in sorted(m.status_counts.items())),
    ),
)


def run(quick: bool = False) -> dict:
    """Both runs side by side."""
    sc = paper_scenario()
    duration = 35.0 if quick else sc.duration
    kinds = {
        "fast path (direct/auto)": sc.mpc,
        "cvxpy path (cvxpy/auto)": sc.mpc.with_changes(backend="cvxpy"),
        "control: direct/piqp": sc.mpc.with_changes(solver="piqp"),
    }
    sims, setup = {}, {}
    for name, settings in kinds.items():
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sims[name] = Simulation(sc, settings=settings)
        setup[name] = time.perf_counter() - t0
    steps = round(duration / sc.mpc.dt)
    first = dict.fromkeys(sims, 0.0)
    wall = dict.fromkeys(sims, 0.0)
    cpu = dict.fromkeys(sims, 0.0)
    per_step = {name: [] for name in sims}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(steps):
            for name, sim in sims.items():
                c0, t0 = time.process_time(), time.perf_counter()
                sim.make_step()
                dt = time.perf_counter() - t0
                wall[name] += dt
                cpu[name] += time.process_time() - c0
                per_step[name].append(dt)
                if len(per_step[name]) == 1:
                    first[name] = dt  # cvxpy compiles its problems in the first solve
    names = list(sims)
    metrics = {name: compute_metrics(sims[name].log) for name in names}
    fast, slow, control = names
    states = {name: sims[name].log.arrays()["states"] for name in names}
    inputs = {name: sims[name].log.arrays()["inputs"] for name in names}

    def apart(a: str, b: str) -> dict:
        gap = np.max(np.abs(states[a][..., :2] - states[b][..., :2]), axis=(1, 2))
        over = np.flatnonzero(gap > 1e-3)
        return {
            "position": float(gap.max()),
            "input": float(np.max(np.abs(inputs[a] - inputs[b]))),
            "first_step_over_1mm": int(over[0]) if over.size else None,
        }

    pairs = {"fast vs cvxpy": apart(fast, slow), "fast vs control": apart(fast, control)}
    deviation = pairs["fast vs cvxpy"]["position"]
    input_dev = pairs["fast vs cvxpy"]["input"]

    def col(fn):
        return [fn(name) for name in names]

    rows = [
        ["simulated time [s]", *col(lambda n: f"{duration:.0f}")],
        ["solver", *col(lambda n: sims[n].controllers[0].solver.name)],
        ["set-up: Simulation(...) [s]", *col(lambda n: f"{setup[n]:.2f}")],
        ["first step (cvxpy compiles) [s]", *col(lambda n: f"{first[n]:.2f}")],
        ["wall time of all steps [s]", *col(lambda n: f"{wall[n]:.2f}")],
        ["end to end: set-up + steps [s]", *col(lambda n: f"{setup[n] + wall[n]:.2f}")],
        ["CPU time of the run [s]", *col(lambda n: f"{cpu[n]:.2f}")],
        ["median team step [ms]", *col(lambda n: f"{1e3 * np.median(per_step[n]):.2f}")],
    ]
    for label, fn in METRICS:
        rows.append([label, *col(lambda n, fn=fn: fn(metrics[n]))])
    speedup = (setup[slow] + wall[slow]) / (setup[fast] + wall[fast])
    steady = (wall[slow] - first[slow]) / (wall[fast] - first[fast])
    cpu_speedup = cpu[slow] / cpu[fast]
    text = (
        f"### Scenario 2 end to end ({duration:.0f} s simulated, {steps} steps, 3 robots)\n\n"
        + markdown_table(["", *names], rows)
        + f"\n\nSpeed-up end to end: {speedup:.1f}x wall (target >= 10x); steps after the "
        f"first: {steady:.1f}x wall; all steps: {cpu_speedup:.1f}x CPU."
        + "\n\nHow far the runs drift apart (the same QP each step, solved by other solvers):\n\n"
        + markdown_table(
            ["pair", "max position gap [m]", "max input gap [N]", "first step with gap > 1 mm"],
            [
                [k, f"{v['position']:.2e}", f"{v['input']:.2e}", str(v["first_step_over_1mm"])]
                for k, v in pairs.items()
            ],
        )
    )
    return {
        "text": text,
        "duration": duration,
        "wall": wall,
        "cpu": cpu,
        "setup": setup,
        "speedup": speedup,
        "steady_speedup": steady,
        "first_step": first,
        "cpu_speedup": cpu_speedup,
        "position_deviation": deviation,
        "input_deviation": input_dev,
        "pairs": pairs,
        "metrics": {name: metrics[name].to_dict() for name in names},
        "target_holds": bool(speedup >= 10.0),
    }


def main(argv=None) -> int:
    """Print the side-by-side table."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    print(run(args.quick)["text"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
