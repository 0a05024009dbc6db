"""The `vompc` command.

    vompc run SCENARIO_OR_FILE [--controller vompc|mpc|orca|orca_formation] [--solver NAME]
              [--backend direct|qpsolvers|cvxpy] [--duration S] [--out DIR] [--json FILE]
              [--no-progress] [--animate FILE.gif|FILE.mp4]
    vompc scenarios
    vompc solvers
    vompc viewer [SCENARIO_OR_FILE] [--host H] [--port P]
                 [--controller vompc|mpc|orca|orca_formation]
                 [--mode shared|present|sandbox] [--max-sandboxes N]
    vompc sweep STUDY_OR_FILE [--scheduler ADDRESS] [--workers N] [--out DIR]
                [--format parquet|csv] [--limit N] [--dry-run] [--no-progress]
    vompc report DIR [--out DIR]

Bad input (a malformed scenario, an unknown solver, a bad number) ends with exit code 2 and
one line on standard error naming what is wrong; no traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vompc_edu import checks

__all__ = ["main"]


class UsageError(Exception):
    """Bad input from the command line: reported in one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line instead of usage + message
        raise UsageError(message)


_positive_float = checks.command_line_type(
    float, lambda v: checks.number(v, None, "duration", positive=True), "a number"
)
_count = checks.command_line_type(int, lambda v: checks.integer(v, None, minimum=0), "an integer")


_SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "inproc", "ucx")


def _scheduler_address(text: str) -> str:
    scheme, sep, rest = text.partition("://")
    if not sep:
        scheme, rest = "tcp", text
    host, colon, port = rest.rpartition(":")
    if scheme not in _SCHEDULER_SCHEMES:
        known = ", ".join(_SCHEDULER_SCHEMES)
        raise argparse.ArgumentTypeError(
            f"unknown scheme {scheme!r} in {text!r} (known: {known}); e.g. tcp://host:8786"
        )
    if scheme != "inproc" and (not colon or not host or not port.isdigit()):
        raise argparse.ArgumentTypeError(
            f"not a scheduler address: {text!r} (expected tcp://host:port)"
        )
    return text if sep else f"tcp://{text}"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of `vompc` (exposed for the docs and tests)."""
    from vompc_edu.controllers import CONTROLLER_KINDS

    parser = _Parser(prog="vompc", description="VO-MPC formation control toolkit.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="run a scenario in closed loop")
    run.add_argument("scenario", help="packaged scenario name or path to a .toml file")
    run.add_argument("--controller", default="vompc", choices=CONTROLLER_KINDS)
    run.add_argument("--solver", default=None, help="solver name (see `vompc solvers`)")
    run.add_argument("--backend", default=None, choices=("direct", "qpsolvers", "cvxpy"))
    run.add_argument("--duration", type=_positive_float, default=None, help="[s]")
    run.add_argument("--out", type=Path, default=None, help="directory for figures and log")
    run.add_argument("--json", type=Path, default=None, help="write the metrics as JSON")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.add_argument(
        "--animate",
        type=Path,
        default=None,
        metavar="FILE",
        help="write the run as an animation: .gif, or .mp4 when ffmpeg is installed",
    )

    sub.add_parser("scenarios", help="list the packaged scenarios")
    sub.add_parser("solvers", help="list the installed solvers per backend")

    from vompc_edu.viewer.options import add_arguments as add_viewer_arguments

    add_viewer_arguments(sub.add_parser("viewer", help="open the interactive browser viewer"))

    sweep = sub.add_parser("sweep", help="run a parameter sweep or Monte Carlo study on Dask")
    sweep.add_argument("spec", help="packaged study name (e.g. encounters) or a .toml study file")
    sweep.add_argument(
        "--scheduler",
        type=_scheduler_address,
        default=None,
        metavar="ADDRESS",
        help="address of a running Dask scheduler (tcp://host:8786); "
        "default: start a local cluster on this machine",
    )
    sweep.add_argument(
        "--workers",
        type=_count,
        default=None,
        metavar="N",
        help="local worker processes (default: CPUs); with --scheduler, wait for this many; "
        "0 runs in this process without Dask",
    )
    sweep.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="output directory (results/sweeps/NAME)",
    )
    sweep.add_argument("--format", default=None, choices=("parquet", "csv"), help="table format")
    sweep.add_argument(
        "--limit", type=_count, default=None, metavar="N", help="run at most N missing runs"
    )
    sweep.add_argument("--dry-run", action="store_true", help="check the study, count the runs")
    sweep.add_argument("--no-progress", action="store_true", help="no progress bar")

    report = sub.add_parser("report", help="summary tables and figures of a sweep")
    report.add_argument("directory", type=Path, help="a sweep's output directory")
    report.add_argument("--out", type=Path, default=None, help="where to write (DIR/report)")
    return parser


def _cmd_run(args) -> int:
    from vompc_edu.backends import UnknownSolverError, available_solvers
    from vompc_edu.metrics import compute_metrics
    from vompc_edu.scenario import load_scenario
    from vompc_edu.sim import Simulation

    if args.animate is not None:
        from vompc_edu.plots import animation_writer

        try:  # the file type is checked before the run, not after it
            animation_writer(args.animate, 8.0)
        except ValueError as exc:
            raise UsageError(f"--animate {exc}") from None
    scenario = load_scenario(args.scenario)
    settings = scenario.mpc
    changes = {}
    if args.solver is not None:
        changes["solver"] = args.solver.lower()
    if args.backend is not None:
        changes["backend"] = args.backend
    if changes:
        settings = settings.with_changes(**changes)
    if not args.controller.startswith("orca"):
        names = available_solvers(settings.backend)
        if settings.solver != "auto" and settings.solver not in names:
            origin = "--solver" if args.solver is not None else f"{scenario.source}: mpc.solver"
            shown = ", ".join(names) or "none"
            raise UnknownSolverError(
                f"{origin}: unknown or missing solver {settings.solver!r} for backend "
                f"{settings.backend!r} (available: {shown})"
            )
    sim = Simulation(scenario, args.controller, settings)
    log = sim.run(args.duration, progress=not args.no_progress)
    metrics = compute_metrics(log)
    rows = metrics.summary_rows()
    width = max(len(k) for k, _ in rows)
    print(f"\n{scenario.name}: {scenario.description}")
    for key, value in rows:
        print(f"  {key:<{width}}  {value}")
    if args.out is not None:
        from vompc_edu.plots import save_figures

        args.out.mkdir(parents=True, exist_ok=True)
        paths = save_figures(log, args.out)
        log_path = args.out / "log.npz"
        log.save(log_path)
        (args.out / "metrics.json").write_text(json.dumps(metrics.to_dict(), indent=2))
        print(f"  figures and log written to {args.out}/ ({len(paths)} figures, {log_path.name})")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(metrics.to_dict(), indent=2))
    if args.animate is not None:
        from vompc_edu.plots import animate_run

        args.animate.parent.mkdir(parents=True, exist_ok=True)
        frames = animate_run(log, args.animate)
        print(f"  animation written to {args.animate} ({frames} frames)")
    return 0


def _cmd_scenarios(_args) -> int:
    from vompc_edu.scenario import list_scenarios

    items = list_scenarios()
    width = max((len(name) for name, _ in items), default=0)
    for name, description in items:
        print(f"{name:<{width}}  {description}")
    return 0


def _cmd_solvers(_args) -> int:
    from vompc_edu.backends import solver_table

    rows = solver_table()
    print(f"{'backend':<10} {'solver':<10} {'form':<10} description")
    for r in rows:
        print(f"{r['backend']:<10} {r['solver']:<10} {r['form']:<10} {r['description']}")
    return 0


def _cmd_viewer(args) -> int:
    from vompc_edu.viewer.options import serve

    return serve(args)


def _cmd_sweep(args) -> int:
    from vompc_edu.sweep import load_spec, run_sweep

    spec = load_spec(args.spec)
    out = args.out if args.out is not None else Path("results") / "sweeps" / spec.name
    if args.dry_run:
        tasks = spec.tasks()
        axes = ", ".join(f"{a.key} ({len(a.values)})" for a in spec.grid) or "none"
        print(
            f"{spec.name}: {len(tasks)} runs = {spec.n_grid} grid points x {spec.seeds} seeds; "
            f"grid: {axes}; base scenario {spec.base.name!r} ({spec.base.duration:g} s)"
        )
        return 0
    try:
        summary = run_sweep(
            spec,
            out,
            scheduler=args.scheduler,
            workers=args.workers,
            progress=not args.no_progress,
            limit=args.limit,
            fmt=args.format,
        )
    except ConnectionError as exc:
        print(f"vompc: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    if summary.ran == 0:
        where = "(nothing to run)"
    elif summary.scheduler == "in-process":
        where = "in this process"
    else:
        where = f"on {summary.workers} workers ({summary.scheduler} scheduler)"
    print(
        f"{spec.name}: {summary.total} runs: {summary.skipped} already done, {summary.ran} run "
        f"now {where} in {summary.wall_time:.1f} s, {summary.failed} failed"
        + (f", {summary.remaining} still missing" if summary.remaining else "")
    )
    if summary.extra:
        print(f"{summary.extra} rows from runs outside this study kept in the table")
    print(f"results: {summary.results}")
    return 0


def _cmd_report(args) -> int:
    from vompc_edu.report import make_report

    report = make_report(args.directory, args.out)
    table = report.tables["controllers"]
    width = max(len(str(c)) for c in table["controller"])
    for _, row in table.iterrows():
        print(
            f"{row['controller']:<{width}}  {row['runs']:>5} runs  collision rate "
            f"{row['collision_rate']:.3f} [{row['rate_low']:.3f}, {row['rate_high']:.3f}]  "
            f"min clearance {row['clearance_min']:.3f} m"
        )
    print(f"report: {report.markdown} ({len(report.figures)} figures)")
    return 0


COMMANDS = {
    "run": _cmd_run,
    "scenarios": _cmd_scenarios,
    "solvers": _cmd_solvers,
    "viewer": _cmd_viewer,
    "sweep": _cmd_sweep,
    "report": _cmd_report,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `vompc` console script; returns the exit code."""
    from vompc_edu.backends import UnknownSolverError

    try:
        args = build_parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except UsageError as exc:
        print(f"vompc: error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, UnknownSolverError, FileNotFoundError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"vompc: error: {message}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("vompc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
