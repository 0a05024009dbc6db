"""One robot's control step, every path and peer side by side; the entry point of the suite.

    python benchmarks/bench_step.py --quick            # headline summary, under a minute
    python benchmarks/bench_step.py --json out.json    # every section, full size
    python benchmarks/bench_step.py --sections step,dompc --plot docs/images/benchmarks.png

The step section replays real control steps of the paper's scenario 2 (ASR model, N = 20,
two obstacles and two neighbours, so four OCA sources and 80 rows): each path gets the same
measured state, linearisation guess, obstacles and team predictions, and must return the
same first input as the reference: Clarabel at 1e-10 polished to a certified KKT point.
The paths take turns on every instant (see `benchmarks.timing`). Ratios are of medians,
against the fastest path whose answers agree with the reference; `paired` is the median of
per-round ratios.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.machine import pin_threads

pin_threads()

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.machine import describe, machine_info  # noqa: E402
from benchmarks.peers import (  # noqa: E402
    CasadiPeer,
    CvxpyRebuilt,
    DaqpFloor,
    DoMPCPeer,
    LibraryPath,
    SplitPath,
    casadi_available,
    dompc_available,
)
from benchmarks.problems import (  # noqa: E402
    attach_references,
    di_scenario,
    paper_scenario,
    record_instants,
)
from benchmarks.timing import fmt_time, markdown_table, paired_ratio, round_robin  # noqa: E402
from vompc_edu.settings import MPCSettings  # noqa: E402

TOL_TIGHT = 1e-3
"""Agreement tolerance on the first input [N] (0.024 % of the 4.2 N bound). The cost is
flat along some input directions of this QP class, so interior-point solvers at tight
tolerances (PIQP at 1e-8..1e-10, Clarabel at 1e-8) stop up to about 4e-3 N from the
certified optimum on a few instants while their objectives agree to 1e-7 relative; the
tables print the largest deviation of every path, so nothing hides behind the threshold."""
TOL_OSQP = TOL_TIGHT
"""The same tolerance for OSQP (eps 1e-6 in the library and the CasADi peer)."""

OSQP_DEFAULTS = {"eps_abs": 1e-3, "eps_rel": 1e-3, "max_iter": 4000, "polish": False}
"""OSQP's own default settings, for the 'as shipped' CasADi variant."""

ONE_QP = {"max_iterations": 1, "guess": "shifted", "vo_steps": 20}
"""The step every path solves: one QP, linearised at the previous plan shifted, OCA rows
(eq. 13) on every horizon step, as the peers state it. The library's default iterates
(`CONVERGED`); its cost per robot-step is a target of its own."""

CONVERGED = {k: getattr(MPCSettings(), k) for k in ONE_QP}
"""The library's default: successive linearisation with line search, rows frozen."""

TARGETS = (
    ("cvxpy Parameters", "vompc cvxpy/auto", 20.0),
    ("CasADi qpsol (piqp)", "CasADi qpsol (piqp)", 3.0),
    ("CasADi nlpsol (ipopt)", "CasADi nlpsol (ipopt)", 25.0),
)
"""(what, path name, required speed-up of the fast path) of the step targets."""

FLOOR_FACTOR = 1.5
"""make_step (one QP) may cost at most this many times the DAQP solve alone (CPU medians)."""

PAIR_REPS = (40, 100)
"""Repetitions (quick, full) of the floor pair: make_step (one QP) and the DAQP floor alone,
taking turns on every instant with nothing else between them. In the round of every path
each library step follows a peer (cvxpy, CasADi) whose Python and C code evict the step's
from the CPU caches, which costs the step's interpreted glue far more than DAQP's small C
loop; the pair measures what the library adds to the solve in the steady state of a
control loop. Both ratios are printed; the target is judged on the pair's. The floor's
instants fall in two groups (six below 140 us, six above 210 us), so its median sits
between them and moves with few samples: at 8 repetitions the pair's ratio ranged from
1.18 to 1.52 over fifteen runs of one commit, at 40 from 1.27 to 1.41 over sixteen (the
pair takes about a second)."""

TEAM_ROBOTS = 30
TEAM_PER_ROBOT = 1.5e-3
"""A team step of `TEAM_ROBOTS` robots may cost at most this CPU time per robot [s]."""

ONE_QP_BEFORE = 4.4
"""CPU median of the one-QP `make_step` before its compiled kernels (commit 5fde3eb), in
units of the DAQP floor measured in the same process: the median of four runs on the
machine of docs/benchmarks.md (3.96, 4.29, 4.51 and 5.13 floors, 1.5 to 2.6 ms at a load
of 5 to 6). The converged default may cost at most this many floors."""

FAST = "vompc direct/auto"
CONVERGED_NAME = "vompc direct/auto, converged default"


def _with(path, **attrs):
    for key, value in attrs.items():
        setattr(path, key, value)
    return path


def step_paths(quick: bool, casadi: bool = True) -> list:
    """The paths of the step section (fewer solver variants with `quick`)."""
    paths = [
        _with(LibraryPath("direct", "auto"), tolerance=TOL_TIGHT),
        _with(
            LibraryPath("direct", "auto", label=CONVERGED_NAME, changes=CONVERGED),
            tolerance=math.inf,
            group="converged",
        ),
        _with(LibraryPath("direct", "piqp"), tolerance=TOL_TIGHT),
        _with(LibraryPath("direct", "osqp"), tolerance=TOL_OSQP, every=3 if quick else 2),
        _with(LibraryPath("cvxpy", "auto"), tolerance=TOL_TIGHT),
    ]
    if not quick:
        paths += [
            _with(LibraryPath("cvxpy", "piqp"), tolerance=TOL_TIGHT),
            _with(LibraryPath("cvxpy", "daqp"), tolerance=TOL_TIGHT),
            _with(LibraryPath("cvxpy", "osqp"), tolerance=TOL_OSQP, every=2),
            _with(LibraryPath("qpsolvers", "daqp"), tolerance=TOL_TIGHT),
            _with(LibraryPath("qpsolvers", "piqp"), tolerance=TOL_TIGHT),
        ]
    paths.append(
        _with(
            CvxpyRebuilt("clarabel"),
            tolerance=TOL_TIGHT,
            every=4 if quick else 1,
            reps_limit=1 if quick else 2,
        )
    )
    if casadi:
        paths += [
            _with(CasadiPeer("osqp"), tolerance=TOL_OSQP, every=3 if quick else 2),
            _with(
                CasadiPeer("osqp", OSQP_DEFAULTS, tag="OSQP defaults"),
                tolerance=TOL_OSQP,
            ),
            _with(CasadiPeer("piqp"), tolerance=TOL_TIGHT),
            _with(CasadiPeer("ipopt"), tolerance=TOL_TIGHT),
        ]
    paths += [
        _with(DaqpFloor(), tolerance=TOL_TIGHT),
        _with(DaqpFloor(all_slacks=True), tolerance=TOL_TIGHT),
        _with(SplitPath("direct", "auto"), tolerance=TOL_TIGHT),
    ]
    return paths


def _resolve_names(paths) -> None:
    """Name `auto` paths after the solver the library picked."""
    for p in paths:
        solver = getattr(p, "solver", None)
        if solver == "auto" and hasattr(p, "controllers") and p.group != "converged":
            p.resolved = p.controllers[0].solver.name
            p.name = p.name + f" ({p.resolved})"


def _instant_rows(instants) -> list[list]:
    rows = []
    for inst in instants:
        ref = inst.reference
        rows.append(
            [
                inst.label,
                f"{inst.t:.1f}",
                ref.active_rows,
                ref.slack_rows,
                f"{float(np.sum(ref.slack)):.3g}",
                "yes" if ref.certified else "NO",
                f"{ref.cross_check:.1e}",
            ]
        )
    return rows


def run_paths(paths, sim, instants, reps: int, time_budget: float | None = None) -> dict:
    """Set up every path (timed once), then time them all round-robin on `instants`.

    A path whose set-up fails (e.g. a solver plugin missing from this casadi build) is
    removed from `paths` and listed under `unavailable`.
    """
    setup, unavailable, ready = [], {}, []
    for p in paths:
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                p.setup(sim)
        except Exception as exc:
            unavailable[p.name] = f"{type(exc).__name__}: {exc}".splitlines()[0][:200]
            continue
        setup.append(time.perf_counter() - t0)
        ready.append(p)
    paths[:] = ready
    _resolve_names(paths)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        timings = round_robin(paths, instants, reps, time_budget=time_budget)
    return {
        "setup": {p.name: v for p, v in zip(paths, setup, strict=True)},
        "unavailable": unavailable,
        "timings": timings,
    }


def summarise(paths, timings, instants) -> dict:
    """Per-path statistics, agreement, ratios against the fastest agreeing path."""
    ref = np.array([inst.reference.u0 for inst in instants])
    rows = {}
    for p in paths:
        t = timings[p.name]
        agree = t.agreement(ref)
        tol = getattr(p, "tolerance", TOL_TIGHT)
        rows[p.name] = {
            "group": p.group,
            "includes": p.includes,
            "median": t.median,
            "p90": t.p90,
            "cpu_median": t.cpu_median,
            "samples": t.samples,
            "failures": t.failures,
            "agreement": agree,
            "tolerance": tol,
            "agrees": bool(agree <= tol),
            "errors": t.errors,
        }
    contenders = [n for n, r in rows.items() if r["group"] in ("library", "peer") and r["agrees"]]
    fastest = min(contenders, key=lambda n: rows[n]["median"]) if contenders else None
    for name, r in rows.items():
        if fastest is None:
            r["ratio"] = r["paired"] = r["cpu_ratio"] = math.nan
            continue
        r["ratio"] = r["median"] / rows[fastest]["median"]
        r["paired"] = paired_ratio(timings[name], timings[fastest])
        r["cpu_ratio"] = r["cpu_median"] / rows[fastest]["cpu_median"]
    return {"rows": rows, "fastest": fastest}


def format_paths(summary: dict) -> str:
    """The path table (and the paths that could not be set up)."""
    header = [
        "path",
        "median",
        "p90",
        "x fastest",
        "paired",
        "CPU median",
        "CPU x fastest",
        "max abs du0 [N]",
        "agrees (tol)",
    ]
    out = []
    order = sorted(
        summary["rows"].items(),
        key=lambda kv: (
            {"library": 0, "converged": 1, "peer": 2, "floor": 3, "split": 4}[kv[1]["group"]],
            kv[1]["median"] if math.isfinite(kv[1]["median"]) else 1e9,
        ),
    )
    for name, r in order:
        if r["group"] == "split":
            continue
        fail = f", {r['failures']} failed" if r["failures"] else ""
        agrees = f"{'yes' if r['agrees'] else 'NO'} ({r['tolerance']:.0e}){fail}"
        if r["group"] == "converged":
            agrees = "another problem (iterated)" + fail
        out.append(
            [
                name,
                fmt_time(r["median"]),
                fmt_time(r["p90"]),
                f"{r['ratio']:.1f}",
                f"{r['paired']:.1f}",
                fmt_time(r["cpu_median"]),
                f"{r['cpu_ratio']:.1f}",
                f"{r['agreement']:.1e}",
                agrees,
            ]
        )
    text = markdown_table(header, out)
    for name, why in summary.get("unavailable", {}).items():
        text += f"\n\nnot run: {name} ({why})"
    return text


def split_table(split_path, summary: dict, fast_name: str, fast_results) -> tuple[str, dict]:
    """Where the fast path's time goes, beside the floor (wall and CPU medians)."""
    rows_s = summary["rows"]
    out, data = [], {"wall": {}, "cpu": {}}
    for clock, pieces_of, key in (
        ("wall", split_path.pieces, "median"),
        ("cpu", split_path.cpu_pieces, "cpu_median"),
    ):
        pieces = {k: float(np.median(v)) for k, v in pieces_of.items() if v}
        total = rows_s[fast_name][key]
        data[clock] = {
            "pieces": pieces,
            "sum": sum(pieces.values()),
            "make_step": total,
            "rest": total - sum(pieces.values()),
            "floor": rows_s["floor: DAQP solve only"][key],
        }
    w, c = data["wall"], data["cpu"]
    for k in w["pieces"]:
        out.append(
            [
                k,
                fmt_time(w["pieces"][k]),
                fmt_time(c["pieces"][k]),
                f"{100 * c['pieces'][k] / c['make_step']:.0f} %",
            ]
        )
    out.append(
        [
            "rest of make_step (checks, unpack, result; difference of medians)",
            fmt_time(w["rest"]),
            fmt_time(c["rest"]),
            f"{100 * c['rest'] / c['make_step']:.0f} %",
        ]
    )
    out.append(["= make_step", fmt_time(w["make_step"]), fmt_time(c["make_step"]), "100 %"])
    out.append(
        [
            "floor: DAQP solve only, prebuilt matrices",
            fmt_time(w["floor"]),
            fmt_time(c["floor"]),
            f"{100 * c['floor'] / c['make_step']:.0f} %",
        ]
    )
    build = float(np.median([r.build_time for r in fast_results.values()]))
    solve = float(np.median([r.solve_time for r in fast_results.values()]))
    data["library_build_time"], data["library_solve_time"] = build, solve
    out.append(
        [
            "StepResult.build_time / solve_time (wall)",
            f"{fmt_time(build)} / {fmt_time(solve)}",
            "",
            "",
        ]
    )
    table = markdown_table(["piece of the fast path", "median", "CPU median", "CPU share"], out)
    return table, data


def step_section(quick: bool, reps: int | None = None) -> dict:
    """The headline: one robot's step on scenario 2, every path, with targets."""
    steps = range(40, 56, 5) if quick else range(40, 56)
    reps = reps or (2 if quick else 5)
    t0 = time.perf_counter()
    sim, instants = record_instants(paper_scenario(**ONE_QP), steps)
    attach_references(instants)
    casadi = casadi_available()
    paths = step_paths(quick, casadi)
    run = run_paths(paths, sim, instants, reps)
    summary = summarise(paths, run["timings"], instants)
    summary["unavailable"] = run["unavailable"]
    fast = next(p for p in paths if p.name.startswith(FAST))
    split = next(p for p in paths if p.group == "split")
    split_text, split_data = split_table(split, summary, fast.name, fast.results)
    pair = floor_pair(sim, instants, PAIR_REPS[0] if quick else PAIR_REPS[1])
    targets = step_targets(summary, run["timings"], fast.name, quick, pair)
    n_slack = sum(1 for i in instants if i.reference.slack_rows)
    n_active = sum(1 for i in instants if i.reference.active_rows and not i.reference.slack_rows)
    n_free = len(instants) - n_slack - n_active
    mix = (
        f"{len(instants)} instants (steps {steps.start}-{steps.stop - 1} every {steps.step}, "
        f"3 robots): {n_slack} with slack on some OCA row, {n_active} with active rows but no "
        f"slack, {n_free} with no active row; {reps} timed repetitions after one warm-up pass."
    )
    text = "\n\n".join(
        [
            "### Instants (scenario 2, ASR, N = 20; rows = OCA rows of 80)\n\n"
            + mix
            + "\n\n"
            + markdown_table(
                [
                    "instant",
                    "t [s]",
                    "active rows",
                    "rows with slack",
                    "slack sum [m/s]",
                    "KKT certified",
                    "PIQP 1e-10 off by [N]",
                ],
                _instant_rows(instants),
            ),
            "### One robot's control step\n\n" + format_paths(summary),
            "### Where the fast path's time goes\n\n" + split_text,
            "### Targets (CPU medians, same run)\n\n" + format_targets(targets),
        ]
    )
    return {
        "text": text,
        "instants": [
            {
                "label": i.label,
                "t": i.t,
                "active_rows": i.reference.active_rows,
                "slack_rows": i.reference.slack_rows,
                "certified": i.reference.certified,
                "piqp_off_by": i.reference.cross_check,
            }
            for i in instants
        ],
        "reps": reps,
        "setup": run["setup"],
        "paths": summary["rows"],
        "fastest": summary["fastest"],
        "split": split_data,
        "targets": targets,
        "wall": time.perf_counter() - t0,
    }


def _speedup_target(summary, timings, fast_name, what, prefix, need) -> dict:
    name = next((n for n in summary["rows"] if n.startswith(prefix)), None)
    row = {"target": f"make_step >= {need:g}x faster than {what}", "need": f">= {need:g}x"}
    if name is None:
        return {**row, "measured": "not run", "holds": None}
    r, f = summary["rows"][name], summary["rows"][fast_name]
    cpu = r["cpu_median"] / f["cpu_median"]
    paired = paired_ratio(timings[name], timings[fast_name])
    note = "" if r["agrees"] else " (peer misses the reference)"
    return {
        **row,
        "measured": f"{cpu:.1f}x (wall {r['median'] / f['median']:.1f}x, paired {paired:.1f}x)",
        "value": cpu,
        "holds": bool(cpu >= need),
        "note": note,
    }


def team_step_cpu(n_robots: int, quick: bool) -> float:
    """Median CPU time [s] of one whole team step of `n_robots` (default settings)."""
    from benchmarks.problems import team_scenario
    from vompc_edu.sim import Simulation

    sc = team_scenario(n_robots)
    sim = Simulation(sc)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(2):
            sim.make_step()
        cpus = []
        for _ in range(3 if quick else 8):
            c0 = time.process_time()
            sim.make_step()
            cpus.append(time.process_time() - c0)
    return float(np.median(cpus))


def floor_pair(sim, instants, reps: int) -> dict:
    """make_step (one QP) and the DAQP floor alone, in turns on every instant (`PAIR_REPS`).

    Returns both CPU medians [s], their ratio and the median of per-round ratios.
    """
    paths = [
        _with(LibraryPath("direct", "auto"), tolerance=TOL_TIGHT),
        _with(DaqpFloor(), tolerance=TOL_TIGHT),
    ]
    timings = run_paths(paths, sim, instants, reps)["timings"]
    fast, floor = (timings[p.name] for p in paths)
    return {
        "reps": reps,
        "make_step": fast.cpu_median,
        "floor": floor.cpu_median,
        "ratio": fast.cpu_median / floor.cpu_median,
        "paired": paired_ratio(fast, floor, cpu=True),
    }


def step_targets(summary, timings, fast_name: str, quick: bool, pair: dict) -> list[dict]:
    """Every target of the step section, needed against measured (CPU medians)."""
    rows = summary["rows"]
    fast, floor = rows[fast_name], rows["floor: DAQP solve only"]
    among_all = fast["cpu_median"] / floor["cpu_median"]
    ratio = pair["ratio"]
    out = [
        {
            "target": "make_step (one QP) within the DAQP solve alone (the two in turns, "
            f"{pair['reps']} repetitions; `PAIR_REPS`)",
            "need": f"<= {FLOOR_FACTOR:g}x floor",
            "measured": f"{ratio:.2f}x ({fmt_time(pair['make_step'])} against "
            f"{fmt_time(pair['floor'])}; paired {pair['paired']:.2f}x); in the round of "
            f"every path {among_all:.2f}x ({fmt_time(fast['cpu_median'])} against "
            f"{fmt_time(floor['cpu_median'])})",
            "value": ratio,
            "among_all": among_all,
            "holds": bool(ratio <= FLOOR_FACTOR),
        }
    ]
    for what, prefix, need in TARGETS:
        out.append(_speedup_target(summary, timings, fast_name, what, prefix, need))
    conv = rows.get(CONVERGED_NAME)
    if conv is not None:
        floors = conv["cpu_median"] / floor["cpu_median"]
        out.append(
            {
                "target": "converged default per robot-step, no more than the one-QP step "
                "before the compiled kernels",
                "need": f"<= {ONE_QP_BEFORE:g}x floor",
                "measured": f"{floors:.2f}x floor ({fmt_time(conv['cpu_median'])}; "
                f"{conv['cpu_median'] / fast['cpu_median']:.2f}x the one-QP make_step)",
                "value": floors,
                "holds": bool(floors <= ONE_QP_BEFORE),
            }
        )
    team = team_step_cpu(TEAM_ROBOTS, quick) / TEAM_ROBOTS
    out.append(
        {
            "target": f"team step of {TEAM_ROBOTS} robots (default settings), CPU per robot",
            "need": f"<= {fmt_time(TEAM_PER_ROBOT)}",
            "measured": fmt_time(team),
            "value": team,
            "holds": bool(team <= TEAM_PER_ROBOT),
        }
    )
    return out


def format_targets(targets) -> str:
    """Target table: needed and measured side by side."""
    rows = []
    for t in targets:
        holds = "n/a" if t["holds"] is None else ("holds" if t["holds"] else "DOES NOT HOLD")
        rows.append([t["target"], t["need"], t["measured"], holds + t.get("note", "")])
    return markdown_table(["target", "needed", "measured (CPU medians)", ""], rows)


def dompc_section(quick: bool) -> dict:
    """do-mpc against the library on a double integrator with two moving obstacles."""
    if not (casadi_available() and dompc_available()):
        return {"text": "do-mpc is not installed: section skipped.", "skipped": True}
    t0 = time.perf_counter()
    steps = range(6, 30, 4 if quick else 2)
    sim, instants = record_instants(di_scenario(), steps)
    attach_references(instants)
    paths = [
        _with(LibraryPath("direct", "auto"), tolerance=TOL_TIGHT),
        _with(
            LibraryPath("direct", "auto", label=CONVERGED_NAME, changes=CONVERGED),
            tolerance=math.inf,
            group="converged",
        ),
        _with(LibraryPath("direct", "piqp"), tolerance=TOL_TIGHT),
        _with(LibraryPath("cvxpy", "auto"), tolerance=TOL_TIGHT),
        _with(DoMPCPeer(), tolerance=TOL_TIGHT),
        _with(DaqpFloor(), tolerance=TOL_TIGHT),
    ]
    run = run_paths(paths, sim, instants, 2 if quick else 6)
    summary = summarise(paths, run["timings"], instants)
    summary["unavailable"] = run["unavailable"]
    text = (
        "### do-mpc on a double integrator (N = 20, two moving obstacles, one robot)\n\n"
        + format_paths(summary)
    )
    return {
        "text": text,
        "paths": summary["rows"],
        "setup": run["setup"],
        "wall": time.perf_counter() - t0,
    }


SECTIONS = ("step", "dompc", "scaling", "closed_loop", "accuracy")


def main(argv=None) -> int:
    """Run the chosen sections, print their tables, optionally write JSON and the plot."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="reduced sizes (under a minute)")
    parser.add_argument("--json", metavar="FILE", help="write machine-readable results")
    parser.add_argument(
        "--sections",
        default=None,
        help=f"comma-separated subset of {','.join(SECTIONS)} (default: all)",
    )
    parser.add_argument("--plot", metavar="PNG", help="write the summary figure")
    parser.add_argument("--reps", type=int, default=None, help="repetitions of the step section")
    args = parser.parse_args(argv)
    sections = SECTIONS if args.sections is None else tuple(args.sections.split(","))
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        parser.error(f"unknown sections: {', '.join(sorted(unknown))}")
    info = machine_info()
    print(describe(info), flush=True)
    results: dict = {"machine": info, "quick": args.quick}
    start = time.perf_counter()
    for name in sections:
        t0 = time.perf_counter()
        if name == "step":
            out = step_section(args.quick, args.reps)
        elif name == "dompc":
            out = dompc_section(args.quick)
        else:
            module = __import__(f"benchmarks.bench_{name}", fromlist=["run"])
            out = module.run(args.quick)
        # a section's own "wall" entry (e.g. the closed loop's per-run wall times) is kept
        out["section_wall"] = time.perf_counter() - t0
        results[name] = out
        print(f"\n## {name} ({out['section_wall']:.1f} s)\n\n{out['text']}", flush=True)
    results["wall"] = time.perf_counter() - start
    results["machine"]["load_average_end"] = machine_info()["load_average"]
    print(
        f"\ntotal {results['wall']:.1f} s; load average at the end "
        f"{results['machine']['load_average_end']}"
    )
    if args.plot:
        from benchmarks.plot import plot_results

        plot_results(results, args.plot)
        print(f"figure written to {args.plot}")
    if args.json:
        Path(args.json).write_text(json.dumps(_jsonable(results), indent=1))
        print(f"results written to {args.json}")
    return 0


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items() if k != "text"}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


if __name__ == "__main__":
    raise SystemExit(main())
