"""Scaling of one robot's step with the horizon and the obstacles, and of a team step.

    python benchmarks/bench_scaling.py [--quick]

* horizon N = 10, 20, 40, 80 on scenario 2 (ASR, two obstacles, two neighbours);
* obstacles 0, 2, 8, 32: one ASR (no neighbours) among synthetic obstacles drawn with
  `numpy.random.default_rng(0)` (`benchmarks.problems.obstacle_scenario`), N = 20;
* robots 3, 10, 30: a whole closed-loop step of the team (every robot's `make_step`, then
  the integration) of `benchmarks.problems.team_scenario`, ring neighbours, two obstacles;
  the team first approaches the obstacles for 36 steps under PIQP, then switches to the
  path timed, which gets two untimed steps before eight timed ones.

Each per-robot table replays instants recorded from a run driven by PIQP (quick at every
size) round-robin over the paths, like the step benchmark; the library's own split of a
step (`StepResult.build_time`, `.solve_time`) is reported beside the totals. Growth from
N = 10 to 80 is summarised by the exponent `b = log(t_80 / t_10) / log 8` (1 is linear).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.machine import pin_threads

pin_threads()

import math  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.peers import LibraryPath  # noqa: E402
from benchmarks.problems import (  # noqa: E402
    attach_references,
    obstacle_scenario,
    paper_scenario,
    record_instants,
    team_scenario,
)
from benchmarks.timing import fmt_time, markdown_table, round_robin  # noqa: E402
from vompc_edu.sim import Simulation  # noqa: E402

HORIZONS = (10, 20, 40, 80)
OBSTACLES = (0, 2, 8, 32)
ROBOTS = (3, 10, 30)
TOL = 1e-4


def _record(scenario, steps, label):
    """Instants of a run driven by PIQP (sparse; robust and quick at every size)."""
    return record_instants(
        scenario, steps, settings=scenario.mpc.with_changes(solver="piqp"), label=label
    )


def _paths(full: bool, cvxpy: bool = True):
    paths = [LibraryPath("direct", "daqp"), LibraryPath("direct", "piqp")]
    if full:
        paths.append(LibraryPath("direct", "osqp"))
        if cvxpy:
            paths.append(LibraryPath("cvxpy", "clarabel"))
    return paths


def _time_instants(sim, instants, paths, reps: int) -> dict:
    attach_references(instants)
    for p in paths:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p.setup(sim)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        timings = round_robin(paths, instants, reps)
    ref = np.array([inst.reference.u0 for inst in instants])
    out = {}
    for p in paths:
        t = timings[p.name]
        res = list(p.results.values())
        out[p.name] = {
            "median": t.median,
            "p90": t.p90,
            "cpu_median": t.cpu_median,
            "build_time": float(np.median([r.build_time for r in res])),
            "solve_time": float(np.median([r.solve_time for r in res])),
            "agreement": t.agreement(ref),
            "failures": t.failures,
        }
    return out


def horizon_table(quick: bool) -> dict:
    """One robot-step of scenario 2 for each horizon."""
    steps = range(44, 52, 4) if quick else range(40, 56, 3)
    data = {}
    for N in HORIZONS:
        sim, instants = _record(paper_scenario(horizon=N), steps, f"N{N}")
        data[N] = _time_instants(sim, instants, _paths(not quick, cvxpy=N <= 40), 1 if quick else 4)
    return data


def obstacle_table(quick: bool) -> dict:
    """One robot-step among 0..32 random obstacles."""
    steps = range(40, 55, 5) if quick else range(40, 60)
    data = {}
    for n in OBSTACLES:
        sim, instants = _record(obstacle_scenario(n, seed=0), steps, f"M{n}")
        data[n] = _time_instants(sim, instants, _paths(not quick), 1 if quick else 4)
    return data


def robot_table(quick: bool) -> dict:
    """Whole team steps of 3, 10, 30 robots, fast path and (small teams) cvxpy path."""
    approach = 0 if quick else 36
    warm = 2
    timed = 2 if quick else 8
    data = {}
    for n in ROBOTS:
        sc = team_scenario(n)
        kinds = {"fast path (direct/auto)": sc.mpc}
        if not quick and n <= 10:
            kinds["cvxpy path (cvxpy/auto)"] = sc.mpc.with_changes(backend="cvxpy")
        sims = {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for name, settings in kinds.items():
                # approach the obstacles with PIQP (quick at every size), then switch
                sim = Simulation(sc, settings=sc.mpc.with_changes(solver="piqp"))
                for _ in range(approach):
                    sim.make_step()
                t0 = time.perf_counter()
                sim.set_settings(settings)
                sim.build = time.perf_counter() - t0
                sims[name] = sim
        walls = {name: [] for name in sims}
        cpus = {name: [] for name in sims}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for k in range(warm + timed):
                for name, sim in sims.items():  # interleaved: one team step each
                    c0, t0 = time.process_time(), time.perf_counter()
                    sim.make_step()
                    if k >= warm:
                        walls[name].append(time.perf_counter() - t0)
                        cpus[name].append(time.process_time() - c0)
        data[n] = {}
        for name, sim in sims.items():
            solver = sim.controllers[0].solver.name
            data[n][name] = {
                "solver": solver,
                "median": float(np.median(walls[name])),
                "p90": float(np.percentile(walls[name], 90)),
                "cpu_median": float(np.median(cpus[name])),
                "per_robot": float(np.median(walls[name])) / n,
                "sources": sim.controllers[0].structure.slots,
                "build": sim.build,
            }
    return data


def growth(t_small: float, t_large: float, factor: float) -> float:
    """Exponent `b` with `t_large / t_small = factor ** b`."""
    if not (t_small > 0 and t_large > 0):
        return math.nan
    return math.log(t_large / t_small) / math.log(factor)


def format_results(res: dict) -> str:
    """The three scaling tables."""
    parts = []
    hz = res["horizon"]
    names = list(next(iter(hz.values())).keys())
    rows = []
    for N, per in hz.items():
        for name in names:
            if name not in per:
                continue
            r = per[name]
            rows.append(
                [
                    N,
                    name,
                    fmt_time(r["median"]),
                    fmt_time(r["p90"]),
                    fmt_time(r["cpu_median"]),
                    fmt_time(r["build_time"]),
                    fmt_time(r["solve_time"]),
                    f"{r['agreement']:.1e}",
                ]
            )
    parts.append(
        "### Horizon (scenario 2, one robot-step)\n\n"
        + markdown_table(
            [
                "N",
                "path",
                "median",
                "p90",
                "CPU median",
                "build (lib)",
                "solve (lib)",
                "max abs du0 [N]",
            ],
            rows,
        )
    )
    grow = []
    for name in names:
        if all(name in hz[N] for N in (10, 80)):
            b = growth(hz[10][name]["cpu_median"], hz[80][name]["cpu_median"], 8)
            bw = growth(hz[10][name]["median"], hz[80][name]["median"], 8)
            grow.append(
                [
                    name,
                    f"{bw:.2f}",
                    f"{b:.2f}",
                    "at most linear" if b <= 1.0 else "faster than linear",
                ]
            )
    res["horizon_growth"] = {g[0]: float(g[2]) for g in grow}
    parts.append(
        "Growth N = 10 -> 80, `t ~ N^b`:\n\n"
        + markdown_table(["path", "b (wall)", "b (CPU)", ""], grow)
    )
    ob = res["obstacles"]
    rows = []
    per_obs = {}
    for n, per in ob.items():
        for name, r in per.items():
            base = ob[0][name]["cpu_median"]
            inc = (r["cpu_median"] - base) / n if n else math.nan
            per_obs.setdefault(name, {})[n] = inc
            rows.append(
                [
                    n,
                    name,
                    fmt_time(r["median"]),
                    fmt_time(r["p90"]),
                    fmt_time(r["cpu_median"]),
                    "-" if n == 0 else fmt_time(inc),
                    fmt_time(r["build_time"]),
                    fmt_time(r["solve_time"]),
                    f"{r['agreement']:.1e}",
                ]
            )
    res["per_obstacle"] = per_obs
    parts.append(
        "### Obstacles (one ASR, N = 20, random obstacles, seed 0)\n\n"
        + markdown_table(
            [
                "obstacles",
                "path",
                "median",
                "p90",
                "CPU median",
                "CPU per obstacle",
                "build (lib)",
                "solve (lib)",
                "max abs du0 [N]",
            ],
            rows,
        )
    )
    rb = res["robots"]
    rows = []
    for n, per in rb.items():
        for name, r in per.items():
            rows.append(
                [
                    n,
                    f"{name}: {r['solver']}",
                    r["sources"],
                    fmt_time(r["median"]),
                    fmt_time(r["p90"]),
                    fmt_time(r["cpu_median"]),
                    fmt_time(r["per_robot"]),
                    f"{r['build']:.2f} s",
                ]
            )
    parts.append(
        "### Robots (whole team step: every robot's make_step + integration)\n\n"
        + markdown_table(
            [
                "robots",
                "path",
                "sources per robot",
                "median",
                "p90",
                "CPU median",
                "per robot",
                "switch-over set-up",
            ],
            rows,
        )
    )
    return "\n\n".join(parts)


def run(quick: bool = False) -> dict:
    """All three tables."""
    res = {
        "horizon": horizon_table(quick),
        "obstacles": obstacle_table(quick),
        "robots": robot_table(quick),
    }
    res["text"] = format_results(res)
    return res


def main(argv=None) -> int:
    """Print the scaling tables."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args(argv)
    print(run(args.quick)["text"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
