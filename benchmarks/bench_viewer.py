"""Edit-to-redraw time of the viewer: an obstacle moved, every robot re-solved, scene updated.

    python benchmarks/bench_viewer.py [--scenario paper_obstacles] [--time 20] [--edits 200]
                                      [--backend direct] [--solver auto] [--all-robots]
                                      [--steps 0] [--json FILE|-]
    python benchmarks/bench_viewer.py --quick [--json FILE|-]

`--quick` measures `paper_obstacles` and `swarm` with fewer edits and writes
`{"paper_obstacles": {...}, "swarm": {...}}`, each with `realtime_factor` and
`edit_to_redraw_ms` (the median) beside the full statistics.

Real-time factor. `--steps K` (default 40 with `--quick`) plays K control periods as the
viewer's Play does at its fastest, one `ViewerApp.tick` per period (solve every robot,
step the simulation, redraw), and reports simulated time over wall time: 2 means the run
plays at twice real time.

The viewer runs on a local viser server without a browser. The closed loop is first run to
`--time` (an encounter of the paper's scenario), then obstacle 2 is dragged along a small
circle as a hand would, one `move_obstacle` per event. Each sample is one `ViewerApp.tick`:
read the edit, re-solve every robot's QP at the current step, rebuild the overlays and queue
the changed scene properties (viser sends them from its own thread). The target is one
frame at 60 Hz, 16.7 ms.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

FRAME_MS = 1000.0 / 60.0


QUICK_SCENARIOS = ("paper_obstacles", "swarm")
"""Scenarios of `--quick`."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper_obstacles")
    parser.add_argument("--time", type=float, default=None, help="simulated time first [s]")
    parser.add_argument("--edits", type=int, default=None)
    parser.add_argument("--obstacle", type=int, default=1)
    parser.add_argument("--radius", type=float, default=0.6, help="drag circle [m]")
    parser.add_argument("--backend", default=None)
    parser.add_argument("--solver", default=None)
    parser.add_argument("--all-robots", action="store_true", help="overlays of every robot")
    parser.add_argument("--steps", type=int, default=None, help="periods played for the RTF")
    parser.add_argument("--quick", action="store_true", help="paper_obstacles and swarm, short")
    parser.add_argument("--json", default=None, help="write the results as JSON ('-': stdout)")
    args = parser.parse_args(argv)
    quick = args.quick
    scenarios = QUICK_SCENARIOS if quick else (args.scenario,)
    edits = args.edits if args.edits is not None else (40 if quick else 200)
    steps = args.steps if args.steps is not None else (40 if quick else 0)
    results = {}
    for name in scenarios:
        time_first = args.time if args.time is not None else (10.0 if quick else 20.0)
        result = measure(name, args, time_first=time_first, edits=edits, steps=steps)
        if result is None:
            return 2
        _print(result, edits)
        results[name] = result
    if args.json:
        data = results if quick else results[args.scenario]
        text = json.dumps(data, indent=2)
        if args.json == "-":
            print(text)
        else:
            with open(args.json, "w", encoding="utf-8") as handle:
                handle.write(text + "\n")
    return 0


def measure(name: str, args, *, time_first: float, edits: int, steps: int) -> dict | None:
    """Edit-to-redraw statistics of scenario `name` (and its real-time factor with `steps`)."""
    from vompc_edu.viewer import ViewerApp, make_server

    server = make_server("127.0.0.1", 0)
    try:
        app = ViewerApp(server, name)
        g = app.gui
        if args.backend:
            g.backend.value = args.backend
        if args.solver:
            g.solver.value = args.solver
        g.all_robots.value = args.all_robots
        app.tick()
        if app.message:
            print(f"bench_viewer: {app.message}", file=sys.stderr)
            return None
        rtf = None
        if steps > 0:
            rtf = realtime_factor(app, steps)
        for _ in range(max(0, round(time_first / app.sim.dt) - steps)):
            app.request("step")
            app.tick()
        j = min(args.obstacle, len(app.sim.obstacles) - 1)
        center = app.sim.obstacles.positions[j].copy()
        total, solve, render = [], [], []
        nodes_before = app.node_count
        for k in range(edits + 10):
            angle = 2 * math.pi * k / 60
            app.move_obstacle(
                j, center + args.radius * np.array([math.cos(angle), math.sin(angle)])
            )
            t0 = time.perf_counter()
            app.tick()
            elapsed = time.perf_counter() - t0
            if k >= 10:  # the first edits warm caches up
                total.append(1e3 * elapsed)
                solve.append(1e3 * app.last_solve_time)
                render.append(1e3 * app.last_render_time)
        stats = _stats(total)
        result = {
            "scenario": app.scenario.name,
            "robots": app.sim.n_robots,
            "obstacles": len(app.sim.obstacles),
            "horizon": app.sim.settings.horizon,
            "time": app.sim.t,
            "solver": sorted({r.solver for r in app.results}),
            "backend": app.sim.settings.backend,
            "overlays": "every robot" if args.all_robots else "the selected robot",
            "edits": edits,
            "frame_ms": FRAME_MS,
            "realtime_factor": rtf,
            "realtime_steps": steps,
            "edit_to_redraw_ms": stats["median"],
            "edit_to_redraw": stats,
            "solve_ms": _stats(solve),
            "draw_ms": _stats(render),
            "within_frame": float(np.mean(np.asarray(total) <= FRAME_MS)),
            "scene_nodes": {"before": nodes_before, "after": app.node_count},
            "cpus": os.cpu_count(),
            "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
            "python": platform.python_version(),
            "machine": platform.machine(),
        }
    finally:
        server.stop()
    return result


def realtime_factor(app, steps: int) -> float:
    """Simulated time over wall time of `steps` periods played one tick each [-].

    Each tick solves every robot's QP at the current state, steps the simulation and
    redraws, as Play does when the viewer keeps up; trails and plots are redrawn at the
    rates Play uses.
    """
    app.playing = True  # the throttles of Play (trails, plots), without its wall clock:
    speed, app.speed = app.speed, 1e-9  # no period is added by the tick's own clock
    t_sim0 = app.sim.t
    t0 = time.perf_counter()
    for _ in range(steps):
        app._step_once()
        app.tick()
    wall = time.perf_counter() - t0
    app.playing, app.speed = False, speed
    return (app.sim.t - t_sim0) / wall


def _print(result: dict, edits: int) -> None:
    t = result["edit_to_redraw"]
    print(
        f"{result['scenario']} at t = {result['time']:.1f} s, {result['robots']} robots, "
        f"{result['obstacles']} obstacles, N = {result['horizon']}, solver "
        f"{', '.join(result['solver'])} ({result['backend']}), overlays of {result['overlays']}"
    )
    print(f"  {'':<16} {'median':>8} {'p90':>8} {'max':>8}   [ms]")
    for key, label in (
        ("edit_to_redraw", "edit -> redraw"),
        ("solve_ms", "  re-solve"),
        ("draw_ms", "  scene update"),
    ):
        s = result[key]
        print(f"  {label:<16} {s['median']:8.2f} {s['p90']:8.2f} {s['max']:8.2f}")
    verdict = "within" if t["median"] <= FRAME_MS else "over"
    print(
        f"  median {t['median'] / FRAME_MS:.2f} x the {FRAME_MS:.1f} ms frame ({verdict}); "
        f"{100 * result['within_frame']:.0f} % of edits within one frame"
    )
    if result["realtime_factor"] is not None:
        print(
            f"  plays at {result['realtime_factor']:.2f} x real time "
            f"({result['realtime_steps']} periods, load average {result['load_average']:.1f} "
            f"on {result['cpus']} CPUs)"
        )
    print(
        f"  scene nodes {result['scene_nodes']['before']} before, "
        f"{result['scene_nodes']['after']} after {edits} edits"
    )


def _stats(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {
        "median": float(np.median(a)),
        "p90": float(np.percentile(a, 90)),
        "max": float(a.max()),
        "mean": float(a.mean()),
    }


if __name__ == "__main__":
    sys.exit(main())
