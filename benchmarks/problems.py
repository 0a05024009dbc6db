r"""Benchmark problems: real control steps recorded from closed-loop runs, and references.

An `Instant` holds everything one robot's control step receives at one time $t_k$: the
measured state, the obstacles, the team's broadcast predictions, and the robot's previous
plan (made at $t_k - \Delta t$) from which the controller shifts its linearisation guess.
Replaying instants lets every path solve exactly the same QP: the library's controllers
are primed with the recorded plan (`prime`), the peers are handed the recorded guess.

The reference answer of an instant is the sparse QP solved by Clarabel through qpsolvers
(gap and feasibility tolerances `1e-10`) and polished on its active set to an exact KKT
point whose certificate is checked (`polish_kkt`); PIQP at `eps_abs = 1e-10` is the
cross-check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vompc_edu.mpc import Obstacles, TeamPlan, VOMPCController
from vompc_edu.qp import CondensedAssembler, QPStructure, SparseAssembler, StageData
from vompc_edu.scenario import Scenario, load_scenario, scenario_from_dict
from vompc_edu.settings import MPCSettings
from vompc_edu.sim import Simulation

__all__ = [
    "Instant",
    "Reference",
    "di_scenario",
    "obstacle_scenario",
    "paper_scenario",
    "polish_kkt",
    "prime",
    "record_instants",
    "reference_solution",
    "team_scenario",
]

REFERENCE_PIQP = {"eps_abs": 1e-10, "eps_rel": 1e-11, "max_iter": 500}
"""PIQP settings of the reference solve (sparse form)."""

REFERENCE_CLARABEL = {
    "tol_gap_abs": 1e-10,
    "tol_gap_rel": 1e-10,
    "tol_feas": 1e-10,
    "max_iter": 500,
}
"""Clarabel settings of the cross-check (sparse form, through qpsolvers)."""


@dataclass
class Reference:
    """The tight-tolerance answer of one instant's QP."""

    u0: np.ndarray
    """`(nu,)` first input [N]."""
    U: np.ndarray
    """`(N, nu)` planned inputs [N]."""
    slack: np.ndarray
    """`(n_slack,)` slack of every OCA row [m/s]."""
    objective: float
    cross_check: float
    """`max |u0_piqp - u0|` [N]: how far PIQP at tight tolerances stops from it."""
    active_rows: int
    """OCA rows holding with equality or violated (`G z - h >= -1e-7`)."""
    slack_rows: int
    """OCA rows with slack above `1e-7` m/s."""
    certified: bool = False
    """Whether `u0` comes with a KKT certificate (`polish_kkt`)."""


@dataclass
class Instant:
    """One robot's inputs at one control step of a recorded run."""

    label: str
    robot: int
    step: int
    t: float
    x0: np.ndarray
    obstacles: Obstacles
    team: TeamPlan
    plan: tuple[np.ndarray, np.ndarray] | None
    """Previous plan `(X (N+1, nx), U (N, nu))` made at `t - dt`, or None (first step)."""
    guess: tuple[np.ndarray, np.ndarray]
    """Linearisation trajectory `(X (N, nx) with X[0] = x0, U (N, nu))` shifted from `plan`."""
    stage: StageData
    structure: QPStructure
    reference: Reference | None = None
    extra: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------ scenarios


def paper_scenario(horizon: int = 20, **mpc_changes) -> Scenario:
    """Scenario 2 of the paper (`paper_obstacles`), optionally with another horizon."""
    sc = load_scenario("paper_obstacles")
    changes = dict(mpc_changes)
    if horizon != sc.mpc.horizon:
        changes["horizon"] = horizon
    return sc.with_mpc(**changes) if changes else sc


def team_scenario(n_robots: int, spacing: float = 1.0) -> Scenario:
    """`n_robots` ASRs in a lattice formation (rows of five) on scenario 2's leader and obstacles.

    Robot `i` has its two ring neighbours `i - 1`, `i + 1` (a cycle), starts at rest on its
    slot, and avoids the two moving obstacles and every other robot.
    """
    base = load_scenario("paper_obstacles").to_dict()
    cols = 5
    rows = math.ceil(n_robots / cols)
    start = np.asarray(base["leader"]["start"], dtype=float)
    robots = []
    for i in range(n_robots):
        r, c = divmod(i, cols)
        offset = [spacing * (c - (min(cols, n_robots) - 1) / 2), spacing * ((rows - 1) / 2 - r)]
        nb = sorted({(i - 1) % n_robots, (i + 1) % n_robots} - {i})
        robots.append(
            {
                "name": f"asr{i + 1}",
                "position": [float(start[0] + offset[0]), float(start[1] + offset[1])],
                "heading": 0.0,
                "radius": 0.15,
                "safety_radius": 0.3,
                "offset": offset,
                "neighbours": [f"asr{j + 1}" for j in nb],
            }
        )
    base["robots"] = robots
    base["scenario"] = {
        "name": f"team_{n_robots}",
        "description": f"{n_robots} ASRs in a lattice on scenario 2's path",
        "duration": base["scenario"]["duration"],
    }
    return scenario_from_dict(base, f"team_scenario({n_robots})")


def obstacle_scenario(n_obstacles: int, seed: int = 0) -> Scenario:
    """One ASR (scenario 2's `asr1`, no neighbours) and `n_obstacles` synthetic obstacles.

    Obstacles are drawn with `numpy.random.default_rng(seed)`: each is placed where the
    robot's slot will be at a random time in `[20, 40]` s, displaced by up to 3 m, and moves
    at up to 0.25 m/s in a random direction (radius 0.2-0.4 m). The first obstacles of a
    larger set are the same as those of a smaller one with the same seed.
    """
    base = load_scenario("paper_obstacles").to_dict()
    robot = dict(base["robots"][0])
    robot["neighbours"] = []
    base["robots"] = [robot]
    rng = np.random.default_rng(seed)
    start = np.asarray(base["leader"]["start"], dtype=float)
    lead_v = np.asarray(base["leader"]["velocity"], dtype=float)
    draws = rng.random((max(n_obstacles, 32), 6))
    obstacles = []
    for j in range(n_obstacles):
        a, b, c, d, e, f = draws[j]
        t_meet = 20.0 + 20.0 * a
        speed, heading = 0.25 * b, 2 * math.pi * c
        disp_r, disp_a = 3.0 * math.sqrt(d), 2 * math.pi * e
        vel = np.array([speed * math.cos(heading), speed * math.sin(heading)])
        slot = start + t_meet * lead_v + np.asarray(robot["offset"])
        meet = slot + disp_r * np.array([math.cos(disp_a), math.sin(disp_a)])
        pos = meet - t_meet * vel
        obstacles.append(
            {
                "name": f"obs{j}",
                "position": [float(pos[0]), float(pos[1])],
                "velocity": [float(vel[0]), float(vel[1])],
                "radius": float(0.2 + 0.2 * f),
            }
        )
    base["obstacles"] = obstacles
    base["scenario"] = {
        "name": f"obstacles_{n_obstacles}",
        "description": f"one ASR among {n_obstacles} random obstacles",
        "duration": base["scenario"]["duration"],
    }
    return scenario_from_dict(base, f"obstacle_scenario({n_obstacles})")


def di_scenario(horizon: int = 20) -> Scenario:
    """One double integrator (1 kg, |F| <= 1 N, 1 m/s) crossing two moving obstacles."""
    data = {
        "scenario": {
            "name": "di_crossing",
            "description": "a double integrator follows a line past two moving obstacles",
            "duration": 40.0,
        },
        "model": {"name": "double_integrator"},
        "mpc": {"horizon": horizon, "dt": 0.5, "tau": 5.0},
        "leader": {"kind": "line", "start": [-4.0, 0.0], "velocity": [0.3, 0.0]},
        "robots": [
            {
                "name": "di",
                "position": [-4.0, 0.0],
                "radius": 0.15,
                "safety_radius": 0.3,
                "offset": [0.0, 0.0],
            }
        ],
        "obstacles": [
            {"name": "o1", "position": [6.0, 0.1], "velocity": [-0.25, 0.0], "radius": 0.35},
            {"name": "o2", "position": [0.5, -4.0], "velocity": [0.0, 0.3], "radius": 0.35},
        ],
    }
    return scenario_from_dict(data, "di_scenario")


# ------------------------------------------------------------------------------- instants


def shifted_guess(plan, x0: np.ndarray, horizon: int, model, dt: float):
    """The controller's linearisation guess: the previous plan shifted by one step.

    `X[0] = x0`, `X[k] = plan_X[k + 1]`, `U[k] = plan_U[k + 1]` with the last input
    repeated; a zero-input rollout when there is no plan (as `VOMPCController` does).
    """
    nx, nu = model.nx, model.nu
    if plan is None:
        U = np.zeros((horizon, nu))
        return model.rollout(x0, U, dt)[:horizon], U
    PX, PU = plan
    X = np.empty((horizon, nx))
    X[0] = x0
    X[1:] = PX[2:]
    U = np.empty((horizon, nu))
    U[:-1] = PU[1:]
    U[-1] = PU[-1]
    return X, U


def prime(controller: VOMPCController, instant: Instant) -> None:
    """Give `controller` the plan `instant` was recorded with, so its guess is the same.

    Uses `VOMPCController.set_plan(X, U, t)`.
    """
    if instant.plan is None:
        controller.reset()
        return
    X, U = instant.plan
    controller.set_plan(X, U, instant.t - controller.settings.dt)


def record_instants(
    scenario: Scenario,
    steps: range,
    robots: tuple[int, ...] | None = None,
    settings: MPCSettings | None = None,
    label: str = "",
) -> tuple[Simulation, list[Instant]]:
    """Run `scenario` (fast path) and record the instants of `steps` for `robots`.

    Returns the simulation (advanced past the last step) and the instants in time order,
    robots inner.
    """
    sim = Simulation(scenario, settings=settings)
    robots = tuple(range(sim.n_robots)) if robots is None else tuple(robots)
    out: list[Instant] = []
    last = max(steps)
    for k in range(last + 1):
        if k in steps:
            team = sim.team_plan()
            for i in robots:
                c = sim.controllers[i]
                plan = c.plan
                if plan is not None:
                    plan = (plan[0].copy(), plan[1].copy())
                x0 = sim.states[i].copy()
                guess = shifted_guess(plan, x0, c.settings.horizon, c.model, c.settings.dt)
                stage = c.build_stage(x0, sim.t, sim.obstacles, team)
                out.append(
                    Instant(
                        label=f"{label}k{k}r{i}",
                        robot=i,
                        step=k,
                        t=sim.t,
                        x0=x0,
                        obstacles=sim.obstacles,
                        team=team,
                        plan=plan,
                        guess=guess,
                        stage=stage,
                        structure=c.structure,
                    )
                )
        sim.make_step()
    return sim, out


# ------------------------------------------------------------------------------ references


def _piqp_sparse(qp, settings: dict) -> np.ndarray:
    import piqp

    solver = piqp.SparseSolver()
    for key, value in settings.items():
        setattr(solver.settings, key, value)
    solver.settings.verbose = False
    big = 1e30
    solver.setup(
        qp.P,
        qp.q,
        qp.A,
        qp.b,
        qp.G,
        np.full(qp.h.size, -big),
        qp.h,
        np.where(np.isfinite(qp.lb), qp.lb, -big),
        np.where(np.isfinite(qp.ub), qp.ub, big),
    )
    status = solver.solve()
    if status != piqp.PIQP_SOLVED:
        raise RuntimeError(f"reference PIQP solve failed: {status}")
    return np.array(solver.result.x)


def polish_kkt(qp, z: np.ndarray, max_rounds: int = 20) -> tuple[np.ndarray, bool]:
    r"""The exact optimum of a convex QP from an approximate one, with its KKT certificate.

    Takes the constraints active at `z` (rows and finite bounds within `1e-7 (1 + |rhs|)`)
    as equalities and solves the KKT system
    $P z + q + A^T y + G_a^T \mu + E^T \nu = 0$, $A z = b$, $G_a z = h_a$, $E z = e$
    densely; then drops the active constraint with the most negative multiplier, or adds
    the most violated inactive one, until the point is feasible and every multiplier has
    the right sign (a primal active-set method warm-started from `z`). Returns the point
    and whether the certificate holds (within `1e-9` relative); if not, `z` unchanged.
    """
    P = qp.P.toarray() if hasattr(qp.P, "toarray") else np.asarray(qp.P)
    A = qp.A.toarray() if hasattr(qp.A, "toarray") else qp.A
    G = qp.G.toarray() if hasattr(qp.G, "toarray") else qp.G
    n = qp.n
    A = np.zeros((0, n)) if A is None else A
    b = np.zeros(0) if qp.b is None else qp.b
    G = np.zeros((0, n)) if G is None else G
    h = np.zeros(0) if qp.h is None else qp.h
    lo_idx = np.flatnonzero(np.isfinite(qp.lb))
    hi_idx = np.flatnonzero(np.isfinite(qp.ub))
    # one list of inequalities c_i . z <= d_i: rows, then -z_j <= -lb_j, then z_j <= ub_j
    C = np.vstack([G, -np.eye(n)[lo_idx], np.eye(n)[hi_idx]])
    d = np.concatenate([h, -qp.lb[lo_idx], qp.ub[hi_idx]])
    scale = 1.0 + np.abs(d)
    active = C @ z - d >= -1e-7 * scale
    tol = 1e-9 * (1.0 + np.max(np.abs(qp.q)) + (np.max(np.abs(d)) if d.size else 0.0))
    for _ in range(max_rounds):
        Ca, da = C[active], d[active]
        m_eq, m_a = A.shape[0], Ca.shape[0]
        K = np.zeros((n + m_eq + m_a, n + m_eq + m_a))
        K[:n, :n] = P
        K[:n, n : n + m_eq] = A.T
        K[:n, n + m_eq :] = Ca.T
        K[n : n + m_eq, :n] = A
        K[n + m_eq :, :n] = Ca
        rhs = np.concatenate([-qp.q, b, da])
        try:
            sol = np.linalg.solve(K, rhs)
            if not np.allclose(K @ sol, rhs, rtol=0.0, atol=1e-9 * (1 + np.max(np.abs(rhs)))):
                raise np.linalg.LinAlgError("inaccurate")
        except np.linalg.LinAlgError:  # dependent active constraints: least squares
            sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        x, mu = sol[:n], sol[n + m_eq :]
        slack = C @ x - d
        worst_dual = int(np.argmin(mu)) if mu.size else -1
        if mu.size and mu[worst_dual] < -tol:
            active[np.flatnonzero(active)[worst_dual]] = False
            continue
        violated = np.where(active, -np.inf, slack / scale)
        worst_primal = int(np.argmax(violated)) if violated.size else -1
        if violated.size and violated[worst_primal] > 1e-9:
            active[worst_primal] = True
            continue
        stationarity = P @ x + qp.q + A.T @ sol[n : n + m_eq] + Ca.T @ mu
        eq_gap = float(np.max(np.abs(A @ x - b))) if b.size else 0.0
        eq_scale = 1.0 + (float(np.max(np.abs(b))) if b.size else 0.0)
        ok = np.max(np.abs(stationarity)) <= 1e3 * tol and eq_gap <= 1e-9 * eq_scale
        if ok:
            return x, True
        break
    return z, False


def reference_solution(structure: QPStructure, stage: StageData) -> Reference:
    """The instant's sparse QP solved exactly: Clarabel, polished to a KKT certificate.

    Clarabel (tolerances `1e-10`) finds the active set, `polish_kkt` solves the KKT system
    on it and checks signs and feasibility. PIQP (`eps_abs = 1e-10`) is the cross-check:
    `cross_check` is how far its first input lies from the certified one. (On this QP
    class PIQP and Clarabel can stop up to 3e-4 N apart while their objectives agree to
    1e-7: the cost is flat along some input directions.)
    """
    import qpsolvers

    asm = SparseAssembler(structure)
    qp = asm.assemble(stage).copy()
    sol = qpsolvers.solve_problem(qp.to_qpsolvers(), solver="clarabel", **REFERENCE_CLARABEL)
    z_piqp = _piqp_sparse(qp, REFERENCE_PIQP)
    start = np.asarray(sol.x) if sol.found and sol.x is not None else z_piqp
    z, certified = polish_kkt(qp, start)
    if not certified:  # keep the better of the two interior-point answers
        z = min((start, z_piqp), key=qp.objective)
    _, U, s = asm.unpack(z, stage)
    _, U2, _ = asm.unpack(z_piqp, stage)
    row = qp.G @ z - qp.h if qp.G is not None and qp.h.size else np.zeros(0)
    return Reference(
        u0=U[0].copy(),
        U=U.copy(),
        slack=s.copy(),
        objective=qp.objective(z),
        cross_check=float(np.max(np.abs(U[0] - U2[0]))),
        active_rows=int(np.count_nonzero(row >= -1e-7)),
        slack_rows=int(np.count_nonzero(s > 1e-7)),
        certified=certified,
    )


def attach_references(instants: list[Instant]) -> None:
    """Compute and attach every instant's `Reference`."""
    for inst in instants:
        inst.reference = reference_solution(inst.structure, inst.stage)


def condensed_working_qp(instant: Instant, all_slacks: bool = False) -> dict:
    """DAQP's arguments for the instant's condensed QP, built once (for the solve-only floor).

    With `all_slacks=False` only the slack variables the reference optimum uses (slack above
    `1e-9`) are kept, the others fixed at zero: by the exact-penalty argument this smaller
    QP has the same optimum, and it is the least a dense solver must factorise.
    """
    st = instant.structure
    qp = CondensedAssembler(st).assemble(instant.stage).copy()
    nU, nS = st.n_inputs, st.n_slack
    cols = st.slack_columns()
    if all_slacks or instant.reference is None:
        working = np.arange(nS)
    else:
        working = np.flatnonzero(instant.reference.slack > 1e-9)
    k = working.size
    n = nU + k
    H = np.zeros((n, n))
    H[:nU, :nU] = qp.P[:nU, :nU]
    H[np.arange(nU, n), np.arange(nU, n)] = st.weights.slack_quadratic
    f = np.concatenate([qp.q[:nU], np.full(k, st.weights.slack)])
    m = qp.h.size
    A = np.zeros((m, n))
    A[:, :nU] = qp.G[:, :nU]
    if k:
        rows = np.flatnonzero(np.isin(cols, working))
        A[rows, nU + np.searchsorted(working, cols[rows])] = -1.0
    bupper = np.concatenate([qp.ub[:nU], np.full(k, 1e30), qp.h])
    blower = np.concatenate([qp.lb[:nU], np.zeros(k), np.full(m, -1e30)])
    return {
        "H": np.ascontiguousarray(H),
        "f": f,
        "A": np.ascontiguousarray(A),
        "bupper": bupper,
        "blower": blower,
        "sense": np.zeros(bupper.size, dtype=np.int32),
        "n_slack": k,
    }
