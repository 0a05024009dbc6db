"""Draw every figure of the documentation site from the library.

    python scripts/make_docs_figures.py [--out DIR] [--only NAME ...] [--list]

Writes PNG files into `DIR` (default `build/docs-generated/images`, which the MkDocs hook
`scripts/docs_hooks.py` serves as `docs/images/`). Every number in a figure comes from a
call into `vompc_edu`: the geometry functions for the velocity-obstacle pictures, the
models and the controller for the MPC and linearisation pictures, closed-loop runs of the
packaged scenarios for the paper's figures. Nothing opens a window (matplotlib `Figure`
objects only).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrowPatch

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from vompc_edu import plots  # noqa: E402
from vompc_edu.formation import make_leader  # noqa: E402
from vompc_edu.geometry import TruncatedVO, escape_vector, oca_halfplane  # noqa: E402
from vompc_edu.metrics import compute_metrics  # noqa: E402
from vompc_edu.models import make_model  # noqa: E402
from vompc_edu.mpc import VOMPCController  # noqa: E402
from vompc_edu.plots import (  # noqa: E402
    draw_arrow,
    draw_halfplane,
    draw_velocity_obstacle,
    velocity_axes,
)
from vompc_edu.scenario import load_scenario  # noqa: E402
from vompc_edu.settings import CostWeights, MPCSettings  # noqa: E402
from vompc_edu.sim import Simulation, run_scenario  # noqa: E402

DEFAULT_OUT = ROOT / "build" / "docs-generated" / "images"
DPI = 110

FIGURES: dict[str, Callable[[Path], list[Path]]] = {}


def figure(func: Callable[[Path], list[Path]]) -> Callable[[Path], list[Path]]:
    """Register a figure function under its name without the `fig_` prefix."""
    FIGURES[func.__name__.removeprefix("fig_")] = func
    return func


def _save(fig: Figure, out: Path, name: str) -> Path:
    path = out / f"{name}.png"
    fig.savefig(path, dpi=DPI)
    return path


# --------------------------------------------------------------------------------------
# drawing helpers (matplotlib only; the geometry comes from vompc_edu.geometry)


def _velocity_axes(ax, lim, title):
    velocity_axes(ax, lim[0], lim[1], title)


# The encounter drawn on the velocity-obstacle page: robot A at the origin moving right,
# obstacle B ahead and above, moving left (like obstacle 1 of the paper's scenario 2).
P_A, V_A, R_A = np.array([0.0, 0.0]), np.array([0.45, 0.0]), 0.3
P_B, V_B, R_B = np.array([2.4, 0.2]), np.array([-0.25, 0.0]), 0.35
TAU, DT = 5.0, 0.5


# --------------------------------------------------------------------------------------
# theory: velocity obstacles


@figure
def fig_vo_position_space(out: Path) -> list[Path]:
    fig = Figure(figsize=(6.4, 3.6), layout="constrained")
    ax = fig.add_subplot()
    ax.add_patch(Circle(P_A, R_A, color="tab:blue", alpha=0.6, label="robot A, radius $r_A$"))
    ax.add_patch(Circle(P_B, R_B, color="0.4", alpha=0.6, label="obstacle B, radius $r_B$"))
    ax.add_patch(
        Circle(
            P_B,
            R_A + R_B,
            fill=False,
            ls="--",
            color="tab:red",
            label="$D(p_B - p_A, r_A + r_B)$ around $p_B$",
        )
    )
    draw_arrow(ax, P_A, P_A + 2 * V_A, color="tab:blue")
    draw_arrow(ax, P_B, P_B + 2 * V_B, color="0.3")
    ax.annotate("$2 v_A$", P_A + 2 * V_A, xytext=(4, -12), textcoords="offset points")
    ax.annotate("$2 v_B$", P_B + 2 * V_B, xytext=(-6, 6), textcoords="offset points")
    # relative motion: A seen from B moves with v_A - v_B for TAU seconds
    t = np.linspace(0.0, TAU, 50)
    rel = P_A + t[:, None] * (V_A - V_B)
    ax.plot(
        rel[:, 0],
        rel[:, 1],
        color="tab:purple",
        lw=1,
        ls=":",
        label=r"$p_A + t\,(v_A - v_B)$, $0 \leq t \leq \tau$",
    )
    ax.set_aspect("equal")
    ax.set_xlim(-0.8, 5.2)
    ax.set_ylim(-1.0, 1.6)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(True, alpha=0.2)
    ax.set_title(
        "position space: A reaches B's disc within $\\tau$ if the relative path enters it",
        fontsize=9,
    )
    return [_save(fig, out, "vo_position_space")]


@figure
def fig_vo_velocity_space(out: Path) -> list[Path]:
    p_rel, v_rel, radius = P_B - P_A, V_A - V_B, R_A + R_B
    vo = TruncatedVO(p_rel, radius, TAU)
    cone = TruncatedVO(p_rel, radius, 1e4)  # tau -> infinity: the collision cone
    fig = Figure(figsize=(10, 4.4), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    draw_velocity_obstacle(ax1, cone, color="0.5", label=r"collision cone ($\tau \to \infty$)")
    draw_velocity_obstacle(ax1, vo, label=rf"truncated VO, $\tau$ = {TAU:g} s (eq. 11)")
    ax1.add_patch(
        Circle(vo.cutoff_center, vo.cutoff_radius, fill=False, ls="--", color="tab:red", lw=0.8)
    )
    ax1.plot(*vo.cutoff_center, "r+")
    ax1.annotate(
        r"$(p_B - p_A)/\tau$",
        vo.cutoff_center,
        xytext=(-30, 14),
        textcoords="offset points",
        fontsize=8,
    )
    # membership from the definition, sampled: agrees with the drawn boundary
    g = np.linspace(-0.4, 1.2, 161)
    grid = np.stack(np.meshgrid(g, g - 0.4), axis=-1)
    inside = vo.contains(grid)
    ax1.scatter(
        grid[inside][::23, 0],
        grid[inside][::23, 1],
        s=1,
        color="tab:red",
        alpha=0.5,
        label="sampled `contains(v)` (the definition)",
    )
    ax1.plot(*v_rel, "ko")
    ax1.annotate(r"$v_A - v_B$", v_rel, xytext=(6, -14), textcoords="offset points")
    _velocity_axes(ax1, ((-0.4, 1.2), (-0.6, 0.8)), "relative velocity space")
    ax1.legend(fontsize=7, loc="lower left")

    # escape vectors for three relative velocities: inside (cut-off), inside (leg), outside
    draw_velocity_obstacle(ax2, vo)
    cases = [np.array([0.44, 0.07]), v_rel, np.array([0.5, 0.35])]
    for v in cases:
        esc = escape_vector(p_rel, v, radius, TAU, DT)
        ax2.plot(*v, "ko", ms=4)
        draw_arrow(ax2, v, v + esc.u, color="tab:purple")
        tip = v + esc.u
        draw_arrow(ax2, tip, tip + 0.12 * esc.normal, color="tab:green", lw=1)
        where = "inside" if esc.inside else "outside"
        ax2.annotate(
            f"{esc.case}, {where}", v, xytext=(6, -12), textcoords="offset points", fontsize=7
        )
    ax2.plot([], [], color="tab:purple", label="escape vector $u$ (eq. 12)")
    ax2.plot([], [], color="tab:green", label="outward normal at $v_{rel} + u$")
    _velocity_axes(ax2, ((-0.1, 1.0), (-0.35, 0.65)), "escape vectors")
    ax2.legend(fontsize=7, loc="lower left")
    return [_save(fig, out, "vo_velocity_space")]


@figure
def fig_vo_oca_halfplane(out: Path) -> list[Path]:
    radius = R_A + R_B
    vo = TruncatedVO(P_B - P_A, radius, TAU)
    fig = Figure(figsize=(10, 4.4), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, resp in zip(axes, (1.0, 0.5), strict=True):
        hp = oca_halfplane(P_A, V_A, P_B, V_B, radius, TAU, DT, responsibility=resp)
        esc = escape_vector(P_B - P_A, V_A - V_B, radius, TAU, DT)
        draw_velocity_obstacle(ax, vo, shift=V_B, label="$VO + v_B$ (A's own velocity space)")
        draw_halfplane(ax, hp, label=f"OCA line, responsibility {resp:g}")
        ax.plot(*V_A, "ko")
        ax.annotate("$v_A$", V_A, xytext=(-14, 6), textcoords="offset points")
        draw_arrow(ax, V_A, V_A + resp * esc.u, color="tab:purple")
        ax.annotate(
            f"{resp:g} u", V_A + resp * esc.u, xytext=(4, 4), textcoords="offset points", fontsize=8
        )
        ax.plot(*V_B, "s", color="0.4")
        ax.annotate("$v_B$", V_B, xytext=(4, 4), textcoords="offset points")
        title = (
            "full responsibility (the paper, obstacles)"
            if resp == 1.0
            else "reciprocal (ORCA, between robots)"
        )
        _velocity_axes(ax, ((-0.6, 1.0), (-0.5, 0.8)), title)
        ax.legend(fontsize=7, loc="lower left")
    fig.suptitle("OCA half-plane of eq. (13): hatched side forbidden", fontsize=10)
    return [_save(fig, out, "vo_oca_halfplane")]


@figure
def fig_vo_overlap(out: Path) -> list[Path]:
    p_b = np.array([0.5, 0.1])  # closer than r_A + r_B = 0.65 m: the discs overlap
    radius = R_A + R_B
    vo = TruncatedVO(p_b - P_A, radius, TAU)
    esc = escape_vector(p_b - P_A, V_A - V_B, radius, TAU, DT)
    hp = oca_halfplane(P_A, V_A, p_b, V_B, radius, TAU, DT)
    fig = Figure(figsize=(6.0, 4.4), layout="constrained")
    ax = fig.add_subplot()
    centre, r = (p_b - P_A) / DT, radius / DT
    ax.add_patch(
        Circle(
            centre,
            r,
            color="tab:orange",
            alpha=0.15,
            label=r"$D((p_B - p_A)/\Delta t,\ (r_A + r_B)/\Delta t)$",
        )
    )
    v_rel = V_A - V_B
    ax.plot(*v_rel, "ko")
    draw_arrow(ax, v_rel, v_rel + esc.u, color="tab:purple")
    draw_halfplane(ax, hp.shifted(-V_B), size=20, label="OCA line (relative velocity)")
    ax.set_title(
        f"overlapping discs: VO is the whole plane (overlapping={vo.overlapping}), "
        f"case '{esc.case}'",
        fontsize=9,
    )
    _velocity_axes(ax, ((-2.5, 3.5), (-2.5, 2.5)), ax.get_title())
    ax.legend(fontsize=7, loc="lower left")
    return [_save(fig, out, "vo_overlap")]


# --------------------------------------------------------------------------------------
# theory: MPC as a QP, successive linearisation


def _paper_step(t_stop: float = 25.0, robot: int = 2):
    """The paper's scenario 2 run to `t_stop` [s]: the simulation and one robot's index."""
    sim = Simulation(load_scenario("paper_obstacles"))
    while sim.t < t_stop - 1e-9:
        sim.make_step()
    return sim, robot


@figure
def fig_vo_horizon_rows(out: Path) -> list[Path]:
    sim, i = _paper_step(24.5, robot=2)
    result = sim.solve()[i]
    model = sim.model
    w = model.world_velocity(result.states)
    fig = Figure(figsize=(10, 3.6), layout="constrained")
    axes = fig.subplots(1, 3)
    colours = ("tab:green", "tab:olive", "tab:cyan", "tab:blue")
    for ax, k in zip(axes, (0, 3, 8), strict=True):
        for m, hp in enumerate(result.halfplanes.at(k)):
            kind, j = result.halfplanes.sources[m]
            draw_halfplane(
                ax,
                hp,
                size=5,
                color=colours[m % 4],
                label=f"{kind} {j + 1}",
                shade=kind == "obstacle",
                ls="-" if kind == "obstacle" else "--",
            )
        ax.plot(w[:, 0], w[:, 1], ".-", color="0.6", lw=0.8, ms=3, label="planned velocities")
        ax.plot(*w[k + 1], "o", color="tab:red", label=f"$v_{{k+1}}$, k = {k}")
        _velocity_axes(ax, ((-0.7, 0.7), (-0.7, 0.7)), f"OCA rows of step k = {k}")
        ax.legend(fontsize=6, loc="lower left")
    fig.suptitle(
        f"paper scenario 2, robot {i + 1} at t = {sim.t:.1f} s: one row per source "
        "and horizon step, built at the predicted state k",
        fontsize=9,
    )
    return [_save(fig, out, "vo_horizon_rows")]


@figure
def fig_qp_sparsity(out: Path) -> list[Path]:
    sim, i = _paper_step(25.0)
    ctl = sim.controllers[i]
    args = (sim.states[i], sim.t, sim.obstacles, sim.team_plan())
    sparse = ctl.build_qp(*args, form="sparse")
    dense = ctl.build_qp(*args, form="condensed")
    fig = Figure(figsize=(11, 3.4), layout="constrained")
    axes = fig.subplots(1, 5)
    mats = [
        (sparse.P, "sparse P"),
        (sparse.A, "sparse A (dynamics)"),
        (sparse.G, "sparse G (OCA rows)"),
        (dense.P, "condensed P"),
        (dense.G, "condensed G"),
    ]
    for ax, (m, name) in zip(axes, mats, strict=True):
        ax.spy(m, markersize=0.4, precision=1e-12, color="k")
        nnz = m.nnz if hasattr(m, "nnz") else int(np.count_nonzero(np.abs(m) > 1e-12))
        ax.set_title(f"{name}\n{m.shape[0]} x {m.shape[1]}, {nnz} nonzeros", fontsize=8)
        ax.tick_params(labelsize=6)
    return [_save(fig, out, "qp_sparsity")]


@figure
def fig_mpc_lqr(out: Path) -> list[Path]:
    import scipy.linalg as sla

    model = make_model("double_integrator", mass=1.0, input_bound=(1.0, 1.0), max_speed=1.0)
    dt = 0.5
    A, B, _ = model.linearize(np.zeros(4), np.zeros(2), dt)
    w = CostWeights(position=10.0, velocity=2.0, input=0.05, formation=0.0, terminal=1.0)
    Q = np.diag([w.position] * 2 + [w.velocity] * 2)
    R = w.input * np.eye(2)
    P = sla.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    leader = make_leader("line", start=(0.0, 0.0), velocity=(0.0, 0.0))
    x0 = np.array([0.05, -0.03, 0.0, 0.02])
    horizons = np.arange(1, 16)
    gap = []
    for n in horizons:
        s = MPCSettings(horizon=int(n), dt=dt, weights=w, avoid_obstacles=False, avoid_robots=False)
        u = VOMPCController(model, s, leader).make_step(x0, 0.0).input
        gap.append(np.max(np.abs(u + K @ x0)))
    fig = Figure(figsize=(5.2, 3.4), layout="constrained")
    ax = fig.add_subplot()
    ax.semilogy(horizons, np.maximum(gap, 1e-16), "o-")
    ax.set_xlabel("horizon N")
    ax.set_ylabel(r"$\max_i |u^{MPC}_0 - (-K x_0)|_i$ [N]")
    ax.set_title("double integrator: MPC's first input tends to LQR's", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    return [_save(fig, out, "mpc_lqr")]


@figure
def fig_sl_prediction_error(out: Path) -> list[Path]:
    model = make_model("asr")
    leader = make_leader("waypoints", points=[(0, 0), (4, 0), (4, 3), (0, 3)], speed=0.4, loop=True)
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    x0 = model.make_state(np.array([0.5, -0.5]), (0.0, 0.0), 0.0)
    base = MPCSettings(horizon=16, dt=0.5, avoid_obstacles=False, avoid_robots=False)
    for iters, style in ((1, "--"), (30, "-")):
        ctl = VOMPCController(
            model, base.with_changes(max_iterations=iters, iteration_tol=1e-6), leader
        )
        res = ctl.make_step(x0, 0.0)
        true = model.rollout(x0, res.inputs, base.dt)
        label = "one QP" if iters == 1 else f"iterated ({res.iterations} QPs)"
        ax1.plot(
            res.states[:, 0],
            res.states[:, 1],
            style,
            color="tab:blue",
            label=f"QP prediction, {label}",
        )
        ax1.plot(
            true[:, 0], true[:, 1], style, color="tab:red", label=f"nonlinear rollout, {label}"
        )
    ref = leader.position(base.dt * np.arange(base.horizon + 1))
    ax1.plot(ref[:, 0], ref[:, 1], "k:", lw=1, label="leader")
    ax1.set_aspect("equal", adjustable="box")
    ax1.set_ylim(-1.0, 0.6)
    ax1.set_xlabel("x [m]")
    ax1.set_ylabel("y [m]")
    ax1.set_title("first step, linearised around rest", fontsize=9)
    ax1.legend(fontsize=7)
    ax1.grid(True, alpha=0.3)
    for dt, colour in ((0.5, "tab:blue"), (1.0, "tab:orange"), (2.0, "tab:red")):
        n = round(8.0 / dt)
        ctl = VOMPCController(model, base.with_changes(horizon=n, dt=dt), leader)
        x, t, times, errs = x0, 0.0, [], []
        while t < 40.0:
            res = ctl.make_step(x, t)
            true = model.rollout(x, res.inputs, dt)
            errs.append(np.max(np.linalg.norm(true[:, :2] - res.states[:, :2], axis=1)))
            times.append(t)
            x = model.step(x, res.input, dt, 8)
            t += dt
        ax2.semilogy(times[1:], errs[1:], color=colour, lw=1, label=f"dt = {dt:g} s")
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("largest position error over the horizon [m]")
    ax2.set_title(
        "one QP per step along a 4 m x 3 m rectangle (corners at 10, 17.5, 27.5, 35 s)", fontsize=8
    )
    ax2.grid(True, which="both", alpha=0.3)
    ax2.legend(fontsize=7)
    return [_save(fig, out, "sl_prediction_error")]


@figure
def fig_model_speed(out: Path) -> list[Path]:
    model = make_model("asr")
    dt, steps = 0.1, 150
    t = dt * np.arange(steps + 1)
    x0 = model.make_state((0.0, 0.0))
    bound = model.input_bound
    fig = Figure(figsize=(5.6, 3.4), layout="constrained")
    ax = fig.add_subplot()
    for tau, label in (
        ((bound[0], 0.0, 0.0), "surge thrust at its bound"),
        ((bound[0], bound[1], 0.0), "surge and sway at their bounds"),
    ):
        X = model.rollout(x0, np.tile(tau, (steps, 1)), dt)
        speed = np.linalg.norm(model.world_velocity(X), axis=1)
        ax.plot(t, speed, label=label)
    ax.axhline(model.max_speed(), color="k", ls="--", lw=0.8, label="`max_speed()`")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("world speed [m/s]")
    ax.set_title("ASR from rest under the 4.2 N bounds", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return [_save(fig, out, "model_speed")]


@figure
def fig_formation_graph(out: Path) -> list[Path]:
    scenario = load_scenario("paper_formation")
    form = scenario.formation
    d = form.offsets
    fig = Figure(figsize=(4.8, 3.6), layout="constrained")
    ax = fig.add_subplot()
    ax.plot(0, 0, "k*", ms=12, label="virtual leader $p_r$")
    for i in range(form.n_robots):
        colour = plots.ROBOT_COLOURS[i]
        ax.add_patch(Circle(d[i], 0.12, color=colour))
        ax.annotate(
            f"{scenario.robots[i].name}\n$d_{i + 1}$ = ({d[i][0]:g}, {d[i][1]:g})",
            d[i],
            xytext=(10, -4),
            textcoords="offset points",
            fontsize=7,
        )
        draw_arrow(ax, (0, 0), d[i] * 0.9, color="0.7", lw=0.8)
        for j in form.neighbours(i):
            # robot i receives robot j's prediction: an edge j -> i
            ax.add_patch(
                FancyArrowPatch(
                    tuple(d[j]),
                    tuple(d[i]),
                    connectionstyle="arc3,rad=0.15",
                    arrowstyle="-|>",
                    mutation_scale=10,
                    color=colour,
                    lw=0.8,
                    shrinkA=8,
                    shrinkB=8,
                )
            )
    ax.set_aspect("equal")
    ax.set_xlim(-1.4, 1.9)
    ax.set_ylim(-1.0, 1.0)
    ax.set_xlabel("offset x [m]")
    ax.set_ylabel("offset y [m]")
    ax.set_title(
        "paper formation: slots $p_r + d_i$ and edges $j \\to i$ ($a_{ij} = 1$)", fontsize=8
    )
    ax.legend(fontsize=7, loc="upper left")
    ax.grid(True, alpha=0.3)
    return [_save(fig, out, "formation_graph")]


# --------------------------------------------------------------------------------------
# the paper's figures

CONTROLLER_NAMES = {"vompc": "VO-MPC", "mpc": "MPC without VO", "orca": "ORCA (pure VO)"}


def metrics_table(metrics: dict, out: Path, name: str) -> Path:
    """Write a Markdown table comparing the runs' metrics (included by the docs pages)."""
    rows = [
        (
            "collisions (robot-obstacle, robot-robot)",
            lambda m: f"{m.obstacle_collisions}, {m.robot_collisions}",
        ),
        (
            "smallest obstacle clearance [m]",
            lambda m: (
                f"{m.min_obstacle_clearance.min():.3f}" if m.min_obstacle_clearance.size else "-"
            ),
        ),
        ("smallest robot distance [m]", lambda m: f"{m.min_robot_distance:.3f}"),
        ("mean tracking error [m]", lambda m: f"{m.mean_tracking_error.mean():.3f}"),
        ("final tracking error [m]", lambda m: f"{m.final_tracking_error.max():.3f}"),
        (
            "shape error mean / max [m]",
            lambda m: f"{m.mean_shape_error:.3f} / {m.max_shape_error:.3f}",
        ),
        (
            "shape error in encounters mean / max [m]",
            lambda m: (
                f"{m.encounter_mean_shape_error:.3f} / {m.encounter_max_shape_error:.3f}"
                if m.encounter_samples
                else "no encounter"
            ),
        ),
        ("largest input [N]", lambda m: f"{m.max_abs_input:.2f}"),
        (
            "slack used [m/s], robot-steps with slack",
            lambda m: f"{m.slack_total:.2f}, {m.steps_with_slack}",
        ),
        (
            "first-row slack [m/s], robot-steps with it",
            lambda m: f"{m.slack_first_total:.3f}, {m.steps_with_first_slack}",
        ),
        ("median solve time [ms]", lambda m: f"{1e3 * m.solve_time_median:.2f}"),
    ]
    header = "| | " + " | ".join(CONTROLLER_NAMES[k] for k in metrics) + " |"
    lines = [header, "| --- |" + " --- |" * len(metrics)]
    for label, fmt in rows:
        lines.append(f"| {label} | " + " | ".join(fmt(m) for m in metrics.values()) + " |")
    path = out / f"{name}.md"
    path.write_text("\n".join(lines) + "\n")
    return path


@figure
def fig_paper_formation(out: Path) -> list[Path]:
    scenario = load_scenario("paper_formation")
    log = run_scenario(scenario)
    metrics = compute_metrics(log)
    table = {"vompc": metrics, "mpc": compute_metrics(run_scenario(scenario, "mpc"))}
    return [
        metrics_table(table, out, "paper_formation_metrics"),
        _save(
            plots.plot_trajectories(log, title="Fig. 4 analogue: trajectories"),
            out,
            "paper_fig4_trajectories",
        ),
        _save(plots.plot_tracking_errors(metrics), out, "paper_fig5_tracking_errors"),
        _save(plots.plot_inputs(log), out, "paper_fig6_inputs"),
    ]


@figure
def fig_paper_obstacles(out: Path) -> list[Path]:
    scenario = load_scenario("paper_obstacles")
    logs = {kind: run_scenario(scenario, kind) for kind in ("vompc", "mpc", "orca")}
    log = logs["vompc"]
    metrics = compute_metrics(log)
    table = {kind: compute_metrics(lg) for kind, lg in logs.items()}
    paths = [
        metrics_table(table, out, "paper_obstacles_metrics"),
        _save(
            plots.plot_trajectories(log, title="VO-MPC: trajectories"),
            out,
            "paper_obstacles_trajectories",
        ),
        _save(plots.plot_snapshots(log), out, "paper_fig7_snapshots"),
        _save(plots.plot_distances(metrics), out, "paper_fig8_distances"),
        _save(plots.plot_tracking_errors(metrics), out, "paper_fig9_tracking_errors"),
        _save(plots.plot_inputs(log), out, "paper_fig10_inputs"),
    ]
    fig = Figure(figsize=(15, 4.2), layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    for ax, kind in zip(axes, logs, strict=True):
        plots.plot_distances(table[kind], ax=ax)
        ax.set_ylim(0.0, 3.0)
        ax.set_xlim(10.0, 50.0)
    paths.append(_save(fig, out, "paper_compare_distances"))
    fig = Figure(figsize=(15, 4.6), layout="constrained")
    axes = fig.subplots(1, 3)
    for ax, (kind, lg) in zip(axes, logs.items(), strict=True):
        plots.plot_trajectories(lg, ax=ax, title=kind)
    paths.append(_save(fig, out, "paper_compare_trajectories"))
    return paths


# --------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory")
    parser.add_argument("--only", nargs="*", choices=sorted(FIGURES), help="figure groups")
    parser.add_argument("--list", action="store_true", help="list the figure groups")
    args = parser.parse_args(argv)
    if args.list:
        print("\n".join(sorted(FIGURES)))
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    for name in args.only or FIGURES:
        start = time.perf_counter()
        paths = FIGURES[name](args.out)
        names = ", ".join(p.name for p in paths)
        print(f"{name}: {names} ({time.perf_counter() - start:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
