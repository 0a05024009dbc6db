r"""Accuracy: the default controller against the converged iteration, a nonlinear MPC and ORCA.

    python benchmarks/bench_accuracy.py [--quick] [--nmpc] [--seeds N]

Scenario 2 (ASR, three robots, two obstacles) and the first `N` encounters of the packaged
`encounters` study, in closed loop with

* the library's default controller;
* the previous default (the paper's OCA rows on every horizon step with t_h = 5 s, the
  shifted-plan guess, one QP per step);
* the successive linearisation iterated to convergence (`max_iterations = 50`,
  `iteration_tol = 1e-4` N, with the line search);
* a full nonlinear MPC (`CasadiNMPC`): multiple shooting with the exact RK4 of the ASR as
  equality constraints, the same cost with the exact world velocity, the default's
  avoidance rows on the exact predicted states (the OCA row of eq. (13) on the first
  `vo_steps` steps, computed at the previous solution shifted like the library's, and the
  exact separation from each disc beyond), per-row slack with the same penalty, solved by
  IPOPT (CasADi, `tol = 1e-8`) warm-started from the shifted previous solution;
* ORCA (`vompc_edu.baselines.ORCAController`).

The closed-loop cost is `vompc_edu.metrics.closed_loop_cost`, the stage cost of
`vompc_edu.settings` evaluated on what happened (no terminal weight, no slack).
`--quick` runs the first 30 s of scenario 2 and 4 encounters, and leaves out the nonlinear
MPC unless `--nmpc` is given.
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
from types import SimpleNamespace  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks.peers import RobotConfig, asr_rk4_casadi, casadi_available, oca_for  # noqa: E402
from benchmarks.problems import paper_scenario, shifted_guess  # noqa: E402
from benchmarks.timing import markdown_table  # noqa: E402
from vompc_edu.metrics import closed_loop_cost, compute_metrics  # noqa: E402
from vompc_edu.mpc import HalfPlaneRows, StepResult  # noqa: E402
from vompc_edu.sim import Simulation  # noqa: E402

__all__ = ["CasadiNMPC", "closed_loop_cost", "run"]  # closed_loop_cost: vompc_edu.metrics

NMPC_IPOPT = {"tol": 1e-8, "max_iter": 300, "print_level": 0, "sb": "yes"}
"""IPOPT options of the nonlinear MPC."""


class CasadiNMPC:
    """A nonlinear MPC of one robot written with CasADi and solved by IPOPT (see module).

    `make_step(x0, t, obstacles, team)` returns a `StepResult` like `VOMPCController`'s,
    so `Simulation.make_step(results)` can apply it.
    """

    def __init__(self, sim: Simulation, index: int) -> None:
        import casadi as ca

        self.cfg = cfg = RobotConfig.from_sim(sim, index)
        s = cfg.settings
        model = cfg.model
        w = s.weights
        N, nx, nu = s.horizon, model.nx, model.nu
        self.N, self.nx, self.nu = N, nx, nu
        n_nb = cfg.neighbours.size
        M = (len(sim.obstacles) if s.avoid_obstacles else 0) + (
            sim.n_robots - 1 if s.avoid_robots else 0
        )
        self.M = M
        _, W, Fx = asr_rk4_casadi(model, s.dt, s.substeps or model.substeps)
        X = ca.SX.sym("X", nx, N)
        U = ca.SX.sym("U", nu, N)
        S = ca.SX.sym("S", M, N)
        x0 = ca.SX.sym("x0", nx)
        R = ca.SX.sym("R", 4, N)
        Q = ca.SX.sym("Q", 2 * n_nb, N)
        Nr = ca.SX.sym("Nr", 2 * M, N)
        Of = ca.SX.sym("Of", M, N)
        Oc = ca.SX.sym("Oc", 2 * M, N)
        Rad = ca.SX.sym("Rad", M)
        self.vo_steps = K = min(s.vo_steps, N)
        reg = w.regularisation * model.stage_regularisation()
        cost = 0
        g = []
        for k in range(N):
            prev = x0 if k == 0 else X[:, k - 1]
            g.append(X[:, k] - Fx(prev, U[:, k]))
            vel = W(X[:, k])[0]
            pos = X[:2, k]
            scale = w.terminal if k == N - 1 else 1.0
            cost += scale * w.position * ca.sumsqr(pos - R[:2, k])
            cost += scale * w.velocity * ca.sumsqr(vel - R[2:, k])
            for j in range(n_nb):
                cost += w.formation * ca.sumsqr(pos - Q[2 * j : 2 * j + 2, k])
            cost += ca.dot(reg, X[:, k] ** 2) + w.input * ca.sumsqr(U[:, k])
            for m in range(M):
                if k < K:  # OCA row of eq. (13) on the exact world velocity
                    g.append(ca.dot(Nr[2 * m : 2 * m + 2, k], vel) - S[m, k] - Of[m, k])
                else:  # the exact separation, where the QP has its linearisation
                    gap = ca.sqrt(ca.sumsqr(pos - Oc[2 * m : 2 * m + 2, k]) + 1e-12)
                    g.append(Rad[m] - gap - S[m, k])
        if M:
            cost += w.slack * ca.sum1(ca.vec(S)) + 0.5 * w.slack_quadratic * ca.sumsqr(S)
        z = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(S))
        p = ca.vertcat(x0, ca.vec(R), ca.vec(Q), ca.vec(Nr), ca.vec(Of), ca.vec(Oc), Rad)
        self.solver = ca.nlpsol(
            "nmpc",
            "ipopt",
            {"x": z, "p": p, "f": cost, "g": ca.vertcat(*g)},
            {"ipopt": dict(NMPC_IPOPT), "print_time": False, "error_on_fail": False},
        )
        lbg = np.zeros((N, nx + M))
        lbg[:, nx:] = -np.inf
        self.lbg, self.ubg = lbg.reshape(-1), np.zeros(N * (nx + M))
        bound = np.asarray(model.input_bound, dtype=float)
        self.lbx = np.concatenate([np.full(N * nx, -np.inf), np.tile(-bound, N), np.zeros(N * M)])
        self.ubx = np.concatenate(
            [np.full(N * nx, np.inf), np.tile(bound, N), np.full(N * M, np.inf)]
        )
        self.plan: tuple[np.ndarray, np.ndarray] | None = None
        self.plan_time: float | None = None
        self.lam_g = self.lam_x = None

    def make_step(self, x0, t, obstacles, team) -> StepResult:
        """Solve the NLP at `t` from `x0`; OCA rows at the shifted previous solution."""
        cfg, N, nx, nu, M = self.cfg, self.N, self.nx, self.nu, self.M
        s = cfg.settings
        t0 = time.perf_counter()
        fresh = self.plan_time is not None and abs(t - self.plan_time - s.dt) < 1e-9
        plan = self.plan if fresh else None
        Xg, Ug = shifted_guess(plan, x0, N, cfg.model, s.dt)
        inst = SimpleNamespace(t=t, x0=x0, obstacles=obstacles, team=team)
        rows = oca_for(cfg, Xg, inst)
        centres, radius = cfg.controller.separation_discs(obstacles, team)
        times = t + s.dt * np.arange(1, N + 1)
        ref = np.empty((N, 4))
        ref[:, :2] = cfg.leader.position(times) + cfg.offset
        ref[:, 2:] = cfg.leader.velocity(times)
        targets = team.positions[cfg.neighbours, 1:].transpose(1, 0, 2) + (
            cfg.offset[None, None, :] - cfg.neighbour_offsets[None]
        )
        p = np.concatenate(
            [
                x0,
                ref.reshape(-1),
                targets.reshape(N, -1).reshape(-1),
                rows["normals"].reshape(N, -1).reshape(-1),
                rows["offsets"].reshape(-1),
                centres.reshape(N, -1).reshape(-1),
                radius,
            ]
        )
        X_init = np.vstack([Xg[1:], cfg.model.step(Xg[-1], Ug[-1], s.dt)[None]])
        z0 = np.concatenate([X_init.reshape(-1), Ug.reshape(-1), np.zeros(N * M)])
        build = time.perf_counter() - t0
        t1 = time.perf_counter()
        out = self.solver(x0=z0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=self.lbg, ubg=self.ubg)
        solve = time.perf_counter() - t1
        stats = self.solver.stats()
        z = np.asarray(out["x"]).reshape(-1)
        X = np.vstack([x0[None], z[: N * nx].reshape(N, nx)])
        U = z[N * nx : N * (nx + nu)].reshape(N, nu)
        slack = z[N * (nx + nu) :].reshape(N, M)
        ok = bool(stats.get("success", False)) and np.all(np.isfinite(z))
        status = "solved" if ok else str(stats.get("return_status", "failed"))
        self.plan, self.plan_time = (X, U), t
        used = M
        v = cfg.model.world_velocity(X[1:])
        violation = np.einsum("kmi,ki->km", rows["normals"], v) - rows["offsets"]
        r = rows["rows"]
        halfplanes = HalfPlaneRows(
            normals=rows["normals"],
            offsets=rows["offsets"],
            escape=r.u,
            relative_velocity=rows["v_rel"],
            relative_position=rows["p_rel"],
            radius=rows["radius"],
            inside=r.inside,
            violation=violation,
            sources=rows["sources"],
            used=used,
        )
        return StepResult(
            input=U[0].copy(),
            states=X,
            inputs=U,
            status=status,
            solver="ipopt",
            backend="casadi",
            fallback="none",
            halfplanes=halfplanes,
            slack=slack.max(axis=0),
            slack_first=slack[0].copy(),
            objective=float(out["f"]),
            solve_time=solve,
            build_time=build,
            iterations=int(stats.get("iter_count", 0)),
            time=t,
        )


def _run(scenario, settings, duration: float, kind: str = "vompc"):
    """Closed loop of `kind` (`"vompc"`, `"orca"` or `"nmpc"`) and its CPU timing."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        controller = "vompc" if kind == "nmpc" else kind
        sim = Simulation(scenario, controller, settings=settings)
        controllers = [CasadiNMPC(sim, i) for i in range(sim.n_robots)] if kind == "nmpc" else None
        steps = round(duration / settings.dt)
        t0, c0 = time.perf_counter(), time.process_time()
        per_step = []
        for _ in range(steps):
            s0 = time.process_time()
            if controllers is None:
                sim.make_step()
            else:
                team = sim.team_plan()
                sim.make_step(
                    [
                        c.make_step(sim.states[i], sim.t, sim.obstacles, team)
                        for i, c in enumerate(controllers)
                    ]
                )
            per_step.append((time.process_time() - s0) / sim.n_robots)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return sim, {"wall": wall, "cpu": cpu, "robot_step_cpu": float(np.median(per_step))}


def controllers_compared(horizon: int, with_nmpc: bool) -> dict[str, tuple[dict, str]]:
    """Name -> (settings changes, kind) of the compared controllers, the default first."""
    out = {
        "default": ({}, "vompc"),
        "previous default (paper rows, t_h = 5 s, shifted guess, 1 QP)": (
            {"vo_steps": horizon, "tau": 5.0, "guess": "shifted", "max_iterations": 1},
            "vompc",
        ),
        "converged (line search, 1e-4 N)": (
            {"max_iterations": 50, "iteration_tol": 1e-4},
            "vompc",
        ),
    }
    if with_nmpc:
        out["nonlinear MPC (CasADi + IPOPT)"] = ({}, "nmpc")
    out["ORCA"] = ({}, "orca")
    return out


def _one_run(scenario, changes: dict, kind: str, duration: float) -> dict:
    settings = scenario.mpc.with_changes(**changes) if changes else scenario.mpc
    sim, timing = _run(scenario, settings, duration, kind)
    m = compute_metrics(sim.log)
    it = sim.log.arrays()["iterations"]
    shape = getattr(m, "mean_shape_error", math.nan)
    return {
        "cost": closed_loop_cost(sim.log, scenario, settings),
        "timing": timing,
        "collisions": m.collisions,
        "min_clearance": float(np.min(m.min_obstacle_clearance)),
        "mean_tracking": float(np.mean(m.mean_tracking_error)),
        "shape_error": float(shape),
        "first_slack_steps": m.steps_with_first_slack,
        "iterations_mean": float(np.mean(it)),
        "statuses": dict(m.status_counts),
    }


def _encounter_scenarios(seeds: int) -> list:
    """The first `seeds` encounters of the packaged `encounters` study (its VO-MPC runs)."""
    from vompc_edu.scenario import scenario_from_toml
    from vompc_edu.sweep import load_spec

    tasks = [t for t in load_spec("encounters").tasks() if t["controller"] == "vompc"]
    return [
        scenario_from_toml(t["scenario"], f"encounter {k}") for k, t in enumerate(tasks[:seeds])
    ]


def run(quick: bool = False, nmpc: bool | None = None, seeds: int | None = None) -> dict:
    """The accuracy tables: scenario 2, and the medians over seeded encounters."""
    sc = paper_scenario()
    duration = 30.0 if quick else sc.duration
    with_nmpc = (not quick) if nmpc is None else nmpc
    with_nmpc = with_nmpc and casadi_available()
    seeds = (4 if quick else 20) if seeds is None else seeds
    compared = controllers_compared(sc.mpc.horizon, with_nmpc)
    paper = {name: _one_run(sc, ch, kind, duration) for name, (ch, kind) in compared.items()}
    encounters = _encounter_scenarios(seeds)
    per_seed: dict[str, list[dict]] = {name: [] for name in compared}
    for scenario in encounters:
        for name, (ch, kind) in compared.items():
            per_seed[name].append(_one_run(scenario, ch, kind, scenario.duration))
    note = "" if with_nmpc else " (nonlinear MPC left out; run with --nmpc for it)"
    text = (
        f"### Scenario 2 ({duration:.0f} s simulated){note}\n\n"
        + _paper_table(paper)
        + f"\n\n### {len(encounters)} encounters of the `encounters` study (medians over "
        "encounters; cost relative to the converged run of the same encounter)\n\n"
        + _encounter_table(per_seed)
    )
    return {
        "text": text,
        "duration": duration,
        "variants": paper,
        "encounters": per_seed,
        "baseline": paper["default"]["cost"]["total"],
    }


def _paper_table(out: dict) -> str:
    best = min(v["cost"]["total"] for v in out.values())
    rows = []
    for name, r in out.items():
        c = r["cost"]
        rows.append(
            [
                name,
                f"{c['total']:.1f}",
                f"{100 * (c['total'] / best - 1):+.1f} %",
                f"{c['position']:.1f} / {c['velocity']:.1f} / {c['formation']:.1f} / "
                f"{c['regularisation']:.1f} / {c['input']:.1f}",
                r["collisions"],
                f"{r['min_clearance']:.3f}",
                f"{r['mean_tracking']:.3f}",
                f"{r['shape_error']:.3f}",
                r["first_slack_steps"],
                f"{r['iterations_mean']:.2f}",
                f"{1e3 * r['timing']['robot_step_cpu']:.2f}",
            ]
        )
    return markdown_table(
        [
            "controller",
            "J",
            "vs best",
            "position / velocity / formation / yaw rate / input",
            "collisions",
            "min clearance [m]",
            "mean tracking [m]",
            "shape error [m]",
            "first-row slack steps",
            "QPs or NLPs per step",
            "CPU per robot-step [ms]",
        ],
        rows,
    )


def _encounter_table(per_seed: dict[str, list[dict]]) -> str:
    ref_name = next((n for n in per_seed if n.startswith("converged")), next(iter(per_seed)))
    ref = [r["cost"]["total"] for r in per_seed[ref_name]]
    rows = []
    for name, runs in per_seed.items():
        cost = np.array([r["cost"]["total"] for r in runs])
        ratio = cost / np.asarray(ref)
        rows.append(
            [
                name,
                f"{np.median(cost):.1f}",
                f"{np.median(ratio):.3f} (90 %: {np.quantile(ratio, 0.9):.3f})",
                sum(r["collisions"] > 0 for r in runs),
                f"{min(r['min_clearance'] for r in runs):.3f}",
                f"{np.median([r['mean_tracking'] for r in runs]):.3f}",
                f"{np.median([r['shape_error'] for r in runs]):.3f}",
                f"{np.mean([r['iterations_mean'] for r in runs]):.2f}",
                f"{1e3 * np.median([r['timing']['robot_step_cpu'] for r in runs]):.2f}",
            ]
        )
    return markdown_table(
        [
            "controller",
            "median J",
            "J / converged (median)",
            "runs with a collision",
            "min clearance [m]",
            "median tracking [m]",
            "median shape error [m]",
            "QPs or NLPs per step",
            "CPU per robot-step [ms]",
        ],
        rows,
    )


def main(argv=None) -> int:
    """Print the accuracy table."""
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--nmpc", action="store_true", help="include the nonlinear MPC")
    parser.add_argument("--seeds", type=int, default=None, help="encounters (default 20)")
    args = parser.parse_args(argv)
    print(run(args.quick, True if args.nmpc else None, args.seeds)["text"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
