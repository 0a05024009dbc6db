r"""The paths compared by the benchmarks: the library's, and the same step written by peers.

Every path has `prepare(instant)` (untimed: e.g. hand the library controller the recorded
plan) and `step(instant) -> u0` (timed: everything the path needs per control step, from
the measured state to the first input). All solve the QP of one robot's VO-MPC step
(`vompc_edu.qp`): the linearised ASR dynamics of eq. (7) around the same guess, the cost of
eqs. (4)-(8) with the same weights, input bounds, and one OCA row per source and horizon
step (eq. 13) with its own slack, penalised by $\rho s + \tfrac{\sigma}{2} s^2$.

* `LibraryPath`: `VOMPCController.make_step` with a backend and solver (guess, linearise,
  VO rows, assemble, solve, checks, result);
* `CvxpyRebuilt`: the library's `build_stage` (guess, linearise, VO rows) and a cvxpy
  problem written from the `StageData` anew every step, as tutorials do, solved by the
  same solver as the cvxpy Parameters path;
* `CasadiPeer`: the idiomatic CasADi way: the ASR's RK4 written symbolically, its
  Jacobians by CasADi's AD, the QP as a parametric `qpsol` (OSQP, PIQP) or `nlpsol`
  (IPOPT) built once; per step the VO rows from `vompc_edu.geometry.oca_rows` and the
  references are computed in numpy and passed as parameters with the guess;
* `DaqpFloor`: DAQP alone on prebuilt condensed matrices (no linearisation, no rows, no
  assembly): the least a step can cost with this solver;
* `SplitPath`: the fast path's pieces timed one by one from outside;
* `DoMPCPeer`: do-mpc on the double integrator (see its docstring for what differs).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from benchmarks.problems import Instant, condensed_working_qp, prime
from vompc_edu.qp import StageData
from vompc_edu.sim import Simulation

__all__ = [
    "CasadiPeer",
    "CvxpyRebuilt",
    "DaqpFloor",
    "DoMPCPeer",
    "LibraryPath",
    "RobotConfig",
    "SplitPath",
    "asr_rk4_casadi",
    "casadi_available",
    "dompc_available",
    "oca_for",
    "references_for",
    "solve_rebuilt",
]

CASADI_OSQP = {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 20000, "polish": True}
"""OSQP options of the CasADi peer: those of the library's direct OSQP unit."""
CASADI_PIQP = {"eps_abs": 1e-8, "eps_rel": 1e-9}
"""PIQP options of the CasADi peer: those of the library's direct PIQP unit."""
CASADI_IPOPT = {"tol": 1e-8, "max_iter": 500}
"""IPOPT options of the CasADi peer (the QP flags `hessian_constant` etc. are set too)."""


def casadi_available() -> bool:
    """Whether casadi imports (the `bench` extra)."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def dompc_available() -> bool:
    """Whether do-mpc imports (the `bench` extra)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc  # noqa: F401
    except ImportError:
        return False
    return True


# ------------------------------------------------------------------ per-robot configuration


@dataclass
class RobotConfig:
    """What a peer knows about robot `index`: its slot, neighbours, radii and settings."""

    index: int
    offset: np.ndarray
    neighbours: np.ndarray
    neighbour_offsets: np.ndarray
    safety_radius: float
    leader: object
    settings: object
    model: object
    controller: object = None
    """The library's controller of this robot: the source of the OCA rows every peer uses."""

    @classmethod
    def from_sim(cls, sim: Simulation, i: int) -> RobotConfig:
        """Robot `i` of a simulation, as `Simulation` configures its controller."""
        nb = np.asarray(sim.formation.neighbours(i), dtype=int)
        return cls(
            index=i,
            offset=np.asarray(sim.scenario.robots[i].offset, dtype=float),
            neighbours=nb,
            neighbour_offsets=sim.offsets[nb].reshape(-1, 2),
            safety_radius=float(sim.scenario.robots[i].safety_radius),
            leader=sim.scenario.leader,
            settings=sim.settings,
            model=sim.model,
            controller=sim.controllers[i],
        )


def oca_for(cfg: RobotConfig, Xg: np.ndarray, instant: Instant) -> dict:
    """OCA rows `(N, M)` of eq. (13) at the guessed states: the library controller's own.

    `VOMPCController.oca_rows_along` builds row `k` from the guessed state `k` and every
    other disc at `t + k dt` (obstacles at constant velocity, robots from the broadcast
    plan), turned by `passing_angle`; every peer takes these same rows as parameters.
    """
    N = cfg.settings.horizon
    rows = cfg.controller.oca_rows_along(Xg, instant.obstacles, instant.team)
    if rows is None:
        return {"normals": np.zeros((N, 0, 2)), "offsets": np.zeros((N, 0)), "rows": None}
    return {**rows, "rows": SimpleNamespace(u=rows["escape"], inside=rows["inside"])}


def references_for(cfg: RobotConfig, instant: Instant) -> tuple[np.ndarray, np.ndarray]:
    """`(reference (N, 4), neighbour targets (N, nb, 2))` of eqs. (5)-(6) at `t + k dt`."""
    s = cfg.settings
    N, dt = s.horizon, s.dt
    times = instant.t + dt * np.arange(1, N + 1)
    ref = np.empty((N, 4))
    ref[:, :2] = cfg.leader.position(times) + cfg.offset
    ref[:, 2:] = cfg.leader.velocity(times)
    team = instant.team
    targets = team.positions[cfg.neighbours, 1:].transpose(1, 0, 2) + (
        cfg.offset[None, None, :] - cfg.neighbour_offsets[None]
    )
    return ref, targets


# ----------------------------------------------------------------------------- the paths


class Path:
    """A timed way to compute one robot's first input from an `Instant`."""

    name = ""
    includes = ""
    group = "library"

    def setup(self, sim: Simulation) -> None:
        """Build what the path keeps between steps (untimed)."""

    def prepare(self, instant: Instant) -> None:
        """Untimed work before a timed step (e.g. hand over the recorded plan)."""

    def step(self, instant: Instant) -> np.ndarray:
        """One control step; returns the first input `(nu,)` [N]."""
        raise NotImplementedError


class LibraryPath(Path):
    """`VOMPCController.make_step` on a backend and solver, primed with the recorded plan."""

    group = "library"

    def __init__(
        self, backend: str, solver: str, label: str | None = None, changes: dict | None = None
    ) -> None:
        self.backend, self.solver = backend, solver
        self.changes = dict(changes or {})
        """Settings changed from the recorded run's (e.g. another iteration scheme)."""
        self.name = label or f"vompc {backend}/{solver}"
        form = {"direct": {"daqp": "condensed"}, "cvxpy": {}}.get(backend, {}).get(solver)
        what = "guess, linearise, VO rows, assemble, solve, checks (make_step)"
        if backend == "cvxpy":
            what = "guess, linearise, VO rows, assign Parameters, cvxpy solve (make_step)"
        self.includes = what + (f"; {form} form" if form else "")
        self.results: dict[str, object] = {}

    def setup(self, sim: Simulation) -> None:
        """Controllers built as `Simulation` builds them, on this backend and solver."""
        settings = sim.settings.with_changes(
            backend=self.backend, solver=self.solver, **self.changes
        )
        self.sim = Simulation(sim.scenario, settings=settings)
        self.controllers = self.sim.controllers

    def prepare(self, instant: Instant) -> None:  # noqa: D102
        prime(self.controllers[instant.robot], instant)

    def step(self, instant: Instant) -> np.ndarray:  # noqa: D102
        res = self.controllers[instant.robot].make_step(
            instant.x0, instant.t, instant.obstacles, instant.team
        )
        self.results[instant.label] = res
        return res.input


class SplitPath(Path):
    """The fast path's pieces, from `StepResult.timings` of a full `make_step`.

    guess, linearise (RK4 with Jacobians, output map, references), VO rows, assemble, solve,
    in wall time measured inside the step; the CPU column splits the step's CPU time in the
    same proportions.
    """

    group = "split"
    PIECES = ("guess", "linearise", "vo_rows", "assemble", "solve")

    def __init__(self, backend: str = "direct", solver: str = "daqp") -> None:
        self.backend, self.solver = backend, solver
        self.name = f"split {backend}/{solver}"
        self.includes = "pieces of make_step timed from outside"
        self.pieces: dict[str, list[float]] = {p: [] for p in self.PIECES}
        self.cpu_pieces: dict[str, list[float]] = {p: [] for p in self.PIECES}
        self.recording = False

    def setup(self, sim: Simulation) -> None:  # noqa: D102
        settings = sim.settings.with_changes(backend=self.backend, solver=self.solver)
        self.sim = Simulation(sim.scenario, settings=settings)
        self.controllers = self.sim.controllers

    def prepare(self, instant: Instant) -> None:  # noqa: D102
        prime(self.controllers[instant.robot], instant)

    def step(self, instant: Instant) -> np.ndarray:  # noqa: D102
        c = self.controllers[instant.robot]
        cpu = time.process_time()
        res = c.make_step(instant.x0, instant.t, instant.obstacles, instant.team)
        cpu = time.process_time() - cpu
        if self.recording:
            t = res.timings
            values = (t["guess"], t["linearise"], t["vo_rows"], t["assemble"], t["solve"])
            # CPU time is measured for the whole step; the pieces share it as wall time does
            scale = cpu / max(t["total"], 1e-12)
            for key, value in zip(self.PIECES, values, strict=True):
                self.pieces[key].append(value)
                self.cpu_pieces[key].append(value * scale)
        return res.input


class DaqpFloor(Path):
    """DAQP on prebuilt condensed matrices: the solve alone, cold (no warm start)."""

    group = "floor"

    def __init__(self, all_slacks: bool = False) -> None:
        self.all_slacks = all_slacks
        which = "all N M slacks" if all_slacks else "only the slacks the optimum uses"
        self.name = "floor: DAQP solve only" + (" (all slacks)" if all_slacks else "")
        self.includes = f"daqp.solve on prebuilt condensed matrices, {which}, cold start"
        self.qps: dict[str, dict] = {}

    def prepare(self, instant: Instant) -> None:  # noqa: D102
        if instant.label not in self.qps:
            self.qps[instant.label] = condensed_working_qp(instant, self.all_slacks)

    def step(self, instant: Instant) -> np.ndarray:  # noqa: D102
        import daqp

        a = self.qps[instant.label]
        x, _f, flag, _info = daqp.solve(
            a["H"], a["f"], a["A"], a["bupper"], a["blower"], a["sense"]
        )
        if flag not in (1, 2):
            raise RuntimeError(f"DAQP exit flag {flag}")
        return np.asarray(x[: instant.structure.nu])


class CvxpyRebuilt(Path):
    """A fresh cvxpy problem written from the step's `StageData` every step (tutorial style).

    Per step: `VOMPCController.build_stage` (guess, linearisation, VO rows, copy), then
    the problem is written with constants, compiled and solved by `solver`.
    """

    group = "peer"

    def __init__(self, solver: str = "clarabel") -> None:
        self.solver = solver
        self.name = f"cvxpy rebuilt every step ({solver})"
        self.includes = "build_stage (guess, linearise, VO rows) + new cvxpy problem + solve"

    def setup(self, sim: Simulation) -> None:  # noqa: D102
        self.sim = Simulation(sim.scenario, settings=sim.settings)
        self.controllers = self.sim.controllers

    def prepare(self, instant: Instant) -> None:  # noqa: D102
        prime(self.controllers[instant.robot], instant)

    def step(self, instant: Instant) -> np.ndarray:  # noqa: D102
        c = self.controllers[instant.robot]
        stage = c.build_stage(instant.x0, instant.t, instant.obstacles, instant.team)
        return solve_rebuilt(c.structure, stage, self.solver)


def solve_rebuilt(structure, stage: StageData, solver: str = "clarabel") -> np.ndarray:
    """Write the step's QP in cvxpy with constants, solve it, return the first input."""
    import cvxpy as cp

    from vompc_edu.backends.cvxpy_unit import CVXPY_NAMES, CVXPY_OPTIONS

    st = structure
    w = st.weights
    N, nx, nu, M = st.horizon, st.nx, st.nu, st.slots
    X = cp.Variable((N + 1, nx))
    U = cp.Variable((N, nu))
    S = cp.Variable((N, M), nonneg=True) if M else None
    sqrt_reg = np.sqrt(w.regularisation * st.regularisation)
    cost = w.input * cp.sum_squares(U)
    cons = [X[0] == stage.x0, cp.abs(U) <= np.tile(st.input_bound, (N, 1))]
    for k in range(N):
        scale = w.terminal if k == N - 1 else 1.0
        cons.append(X[k + 1] == stage.A[k] @ X[k] + stage.B[k] @ U[k] + stage.c[k])
        y = stage.C[k] @ X[k + 1] + stage.e[k]
        cost += scale * w.position * cp.sum_squares(y[:2] - stage.reference[k, :2])
        cost += scale * w.velocity * cp.sum_squares(y[2:] - stage.reference[k, 2:])
        for j in range(st.neighbours):
            cost += w.formation * cp.sum_squares(y[:2] - stage.neighbour_targets[k, j])
        cost += cp.sum_squares(cp.multiply(sqrt_reg, X[k + 1]))
        if M:
            cons.append(stage.G[k] @ X[k + 1] <= stage.h[k] + S[k])
    if M:
        cost += w.slack * cp.sum(S) + 0.5 * w.slack_quadratic * cp.sum_squares(S)
    problem = cp.Problem(cp.Minimize(cost), cons)
    problem.solve(solver=CVXPY_NAMES[solver], **CVXPY_OPTIONS.get(solver, {}))
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise RuntimeError(f"cvxpy rebuilt: {problem.status}")
    return np.asarray(U.value[0], dtype=float)


# ------------------------------------------------------------------------------ CasADi


def asr_rk4_casadi(model, dt: float, substeps: int):
    """CasADi functions of the ASR (eq. 3 with the heading): RK4 step and world velocity.

    `F(x, u) -> (x_next, dx_next/dx, dx_next/du)` by CasADi's AD on the symbolic RK4 with
    `substeps` equal sub-steps, input held; `W(x) -> (w, dw/dx)` the world-frame velocity.
    The horizontal speed is `sqrt(u^2 + v^2 + 1e-18)` so that its derivative exists at
    rest (the library takes the limit there).
    """
    import casadi as ca

    p = model.params
    m11 = p.mass + p.added_mass_surge
    m22 = p.mass + p.added_mass_sway
    m33 = p.yaw_inertia + p.added_inertia_yaw

    def f(x, u):
        psi, uu, vv, rr = x[2], x[3], x[4], x[5]
        nh = ca.sqrt(uu**2 + vv**2 + 1e-18)
        c, s = ca.cos(psi), ca.sin(psi)
        return ca.vertcat(
            c * uu - s * vv,
            s * uu + c * vv,
            rr,
            (u[0] + m22 * vv * rr - (p.linear_damping_surge + p.quadratic_damping_surge * nh) * uu)
            / m11,
            (u[1] - m11 * uu * rr - (p.linear_damping_sway + p.quadratic_damping_sway * nh) * vv)
            / m22,
            (
                u[2]
                - (m22 - m11) * uu * vv
                - (p.linear_damping_yaw + p.quadratic_damping_yaw * ca.fabs(rr)) * rr
            )
            / m33,
        )

    x = ca.SX.sym("x", 6)
    u = ca.SX.sym("u", 3)
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u)
        k2 = f(xk + h / 2 * k1, u)
        k3 = f(xk + h / 2 * k2, u)
        k4 = f(xk + h * k3, u)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    F = ca.Function("F", [x, u], [xk, ca.jacobian(xk, x), ca.jacobian(xk, u)])
    w = ca.vertcat(
        ca.cos(x[2]) * x[3] - ca.sin(x[2]) * x[4], ca.sin(x[2]) * x[3] + ca.cos(x[2]) * x[4]
    )
    W = ca.Function("W", [x], [w, ca.jacobian(w, x)])
    Fx = ca.Function("Fx", [x, u], [xk])
    return F, W, Fx


class CasadiPeer(Path):
    """The QP written the CasADi way and solved by a CasADi plugin (`osqp`, `piqp`, `ipopt`).

    Built once per (neighbours, sources): decision `z = (x_1..x_N, tau_0..tau_{N-1}, s)`,
    parameters `p = (x0, guess X, guess U, references, neighbour targets, OCA normals,
    offsets)`. The dynamics are `x_{k+1} = F(xg_k, ug_k) + A_k (x_k - xg_k) + B_k (u_k - ug_k)`
    with `A_k, B_k` CasADi's Jacobians of the symbolic RK4 (eq. 7); the world velocity
    of `x_{k+1}` is linearised at `F(xg_k, ug_k)` as the library does. Per step: VO rows
    by `oca_rows` and references in numpy, then one call of the solver with the guess as
    the initial point. `"osqp"`/`"piqp"` are `qpsol` conic plugins, `"ipopt"` `nlpsol`.
    """

    group = "peer"

    def __init__(self, solver: str = "osqp", options: dict | None = None, tag: str = "") -> None:
        self.solver = solver
        kind = "nlpsol" if solver == "ipopt" else "qpsol"
        self.name = f"CasADi {kind} ({solver}{', ' + tag if tag else ''})"
        self.includes = (
            f"VO rows (oca_rows) + references in numpy, CasADi AD linearisation + {kind} call"
        )
        defaults = {"osqp": CASADI_OSQP, "piqp": CASADI_PIQP, "ipopt": CASADI_IPOPT}[solver]
        self.options = dict(defaults if options is None else options)
        self._cache: dict[tuple[int, int], object] = {}

    def setup(self, sim: Simulation) -> None:  # noqa: D102
        s = sim.settings
        model = sim.model
        if model.name != "asr":
            raise ValueError("the CasADi peer writes the ASR model")
        substeps = s.substeps or model.substeps
        self.F, self.W, _ = asr_rk4_casadi(model, s.dt, substeps)
        self.configs = [RobotConfig.from_sim(sim, i) for i in range(sim.n_robots)]
        self.sim = sim

    def _build(self, n_nb: int, M: int):
        import casadi as ca

        s = self.sim.settings
        w = s.weights
        model = self.sim.model
        N, nx, nu = s.horizon, model.nx, model.nu
        reg = w.regularisation * model.stage_regularisation()
        X = ca.SX.sym("X", nx, N)
        U = ca.SX.sym("U", nu, N)
        S = ca.SX.sym("S", M, N)
        x0 = ca.SX.sym("x0", nx)
        Xg = ca.SX.sym("Xg", nx, N)
        Ug = ca.SX.sym("Ug", nu, N)
        R = ca.SX.sym("R", 4, N)
        Q = ca.SX.sym("Q", 2 * n_nb, N)
        Nr = ca.SX.sym("Nr", 2 * M, N)
        Of = ca.SX.sym("Of", M, N)
        cost = 0
        g = []
        for k in range(N):
            xb, A, B = self.F(Xg[:, k], Ug[:, k])
            prev = x0 if k == 0 else X[:, k - 1]
            g.append(X[:, k] - (xb + A @ (prev - Xg[:, k]) + B @ (U[:, k] - Ug[:, k])))
            wb, Jw = self.W(xb)
            vel = wb + Jw @ (X[:, k] - xb)
            pos = X[:2, k]
            scale = w.terminal if k == N - 1 else 1.0
            cost += scale * w.position * ca.sumsqr(pos - R[:2, k])
            cost += scale * w.velocity * ca.sumsqr(vel - R[2:, k])
            for j in range(n_nb):
                cost += w.formation * ca.sumsqr(pos - Q[2 * j : 2 * j + 2, k])
            cost += ca.dot(reg, X[:, k] ** 2)
            cost += w.input * ca.sumsqr(U[:, k])
            for m in range(M):
                g.append(ca.dot(Nr[2 * m : 2 * m + 2, k], vel) - S[m, k] - Of[m, k])
        if M:
            cost += w.slack * ca.sum1(ca.vec(S)) + 0.5 * w.slack_quadratic * ca.sumsqr(S)
        z = ca.vertcat(ca.vec(X), ca.vec(U), ca.vec(S))
        p = ca.vertcat(ca.vec(x0), ca.vec(Xg), ca.vec(Ug), ca.vec(R), ca.vec(Q), ca.vec(Nr))
        p = ca.vertcat(p, ca.vec(Of))
        g = ca.vertcat(*g)
        problem = {"x": z, "p": p, "f": cost, "g": g}
        if self.solver == "ipopt":
            opts = {
                "ipopt": {
                    **self.options,
                    "print_level": 0,
                    "sb": "yes",
                    "hessian_constant": "yes",
                    "jac_c_constant": "yes",
                    "jac_d_constant": "yes",
                },
                "print_time": False,
                "error_on_fail": False,
            }
            fn = ca.nlpsol("peer", "ipopt", problem, opts)
        else:
            opts = {self.solver: {**self.options, "verbose": False}, "error_on_fail": False}
            fn = ca.qpsol("peer", self.solver, problem, opts)
        n_row = nx + M
        lbg = np.zeros((N, n_row))
        lbg[:, nx:] = -np.inf
        bound = np.asarray(model.input_bound, dtype=float)
        lbx = np.concatenate([np.full(N * nx, -np.inf), np.tile(-bound, N), np.zeros(N * M)])
        ubx = np.concatenate([np.full(N * nx, np.inf), np.tile(bound, N), np.full(N * M, np.inf)])
        return {
            "fn": fn,
            "lbg": lbg.reshape(-1),
            "ubg": np.zeros(N * n_row),
            "lbx": lbx,
            "ubx": ubx,
            "nz": (N * nx, N * nu, N * M),
        }

    def solver_for(self, n_nb: int, M: int):
        """The built solver for `n_nb` neighbours and `M` sources (cached)."""
        key = (n_nb, M)
        if key not in self._cache:
            self._cache[key] = self._build(n_nb, M)
        return self._cache[key]

    def prepare(self, instant: Instant) -> None:  # noqa: D102
        cfg = self.configs[instant.robot]
        M = len(instant.obstacles) + instant.team.n_robots - 1
        self.solver_for(cfg.neighbours.size, M)

    def step(self, instant: Instant) -> np.ndarray:  # noqa: D102
        cfg = self.configs[instant.robot]
        Xg, Ug = instant.guess
        rows = oca_for(cfg, Xg, instant)
        ref, targets = references_for(cfg, instant)
        M = rows["offsets"].shape[1]
        built = self.solver_for(cfg.neighbours.size, M)
        N = Xg.shape[0]
        p = np.concatenate(
            [
                instant.x0,
                Xg.reshape(-1),
                Ug.reshape(-1),
                ref.reshape(-1),
                targets.reshape(N, -1).reshape(-1),
                rows["normals"].reshape(N, -1).reshape(-1),
                rows["offsets"].reshape(-1),
            ]
        )
        nX, _, nS = built["nz"]
        # initial point: the guess (its last state repeated), no slack
        X_init = np.vstack([Xg[1:], Xg[-1:]])
        z0 = np.concatenate([X_init.reshape(-1), Ug.reshape(-1), np.zeros(nS)])
        out = built["fn"](
            x0=z0, p=p, lbx=built["lbx"], ubx=built["ubx"], lbg=built["lbg"], ubg=built["ubg"]
        )
        stats = built["fn"].stats()
        if not stats.get("success", False):
            raise RuntimeError(f"{self.name}: {stats.get('return_status')}")
        z = np.asarray(out["x"]).reshape(-1)
        return z[nX : nX + instant.structure.nu].copy()


# ------------------------------------------------------------------------------- do-mpc


class DoMPCPeer(Path):
    r"""do-mpc on the double integrator: the same QP as far as do-mpc can state it.

    A discrete do-mpc model `x+ = A x + B u` (the double integrator's exact discretisation,
    so no linearisation is involved), time-varying parameters for the slot, the leader's
    velocity and the OCA rows, `lterm` = tracking at `x_k` plus `w_u |u_k|^2`,
    `mterm` = the terminal-weighted tracking at `x_N`, input bounds, and one soft
    `nl_cons` per source: the row of `x_{k+1} = A x_k + B u_k` written on `(x_k, u_k)`.
    Per step: the rows from `oca_rows` at the guess and the references in numpy (inside
    do-mpc's `tvp_fun`), then `mpc.make_step(x0)` (IPOPT, do-mpc's default NLP solver).

    One difference remains: do-mpc penalises slack linearly only (`penalty_term_cons`
    $= \rho$), without the library's $\tfrac{\sigma}{2} s^2$; the optima coincide when no
    slack is used.
    """

    group = "peer"

    def __init__(self) -> None:
        self.name = "do-mpc (IPOPT)"
        self.includes = "VO rows (oca_rows) + references in tvp_fun, do-mpc make_step"
        self.current: Instant | None = None

    def setup(self, sim: Simulation) -> None:  # noqa: D102
        import casadi as ca

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import do_mpc
        model = sim.model
        if model.name != "double_integrator":
            raise ValueError("the do-mpc peer is written for the double integrator")
        s = sim.settings
        w = s.weights
        N, dt = s.horizon, s.dt
        self.cfg = RobotConfig.from_sim(sim, 0)
        if self.cfg.neighbours.size:
            raise ValueError("the do-mpc peer handles one robot without neighbours")
        M = len(sim.obstacles) + (sim.n_robots - 1 if s.avoid_robots else 0)
        x_probe = np.zeros(model.nx)
        _, A, B = model.step_with_jacobians(x_probe[None], np.zeros((1, model.nu)), dt)
        A, B = A[0], B[0]
        m = do_mpc.model.Model("discrete")
        x = m.set_variable("_x", "x", (model.nx, 1))
        u = m.set_variable("_u", "u", (model.nu, 1))
        rp = m.set_variable("_tvp", "rp", (2, 1))
        rv = m.set_variable("_tvp", "rv", (2, 1))
        nrm = m.set_variable("_tvp", "nrm", (2 * M, 1)) if M else None
        off = m.set_variable("_tvp", "off", (M, 1)) if M else None
        x_next = ca.DM(A) @ x + ca.DM(B) @ u
        m.set_rhs("x", x_next)
        m.setup()
        mpc = do_mpc.controller.MPC(m)
        mpc.settings.n_horizon = N
        mpc.settings.t_step = dt
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "print_time": 0,
            "ipopt.tol": 1e-8,
        }
        x, u, rp, rv = m.x["x"], m.u["u"], m.tvp["rp"], m.tvp["rv"]
        track = w.position * ca.sumsqr(x[:2] - rp) + w.velocity * ca.sumsqr(x[2:] - rv)
        mpc.set_objective(lterm=track + w.input * ca.sumsqr(u), mterm=w.terminal * track)
        mpc.set_rterm(u=0.0)
        bound = np.asarray(model.input_bound, dtype=float)
        mpc.bounds["lower", "_u", "u"] = -bound
        mpc.bounds["upper", "_u", "u"] = bound
        # do-mpc rebuilds its symbols in `setup`: take them from the model again
        x, u = m.x["x"], m.u["u"]
        nrm, off = (m.tvp["nrm"], m.tvp["off"]) if M else (None, None)
        vel_next = (ca.DM(A) @ x + ca.DM(B) @ u)[2:]
        for j in range(M):
            expr = ca.dot(nrm[2 * j : 2 * j + 2], vel_next) - off[j]
            mpc.set_nl_cons(
                f"oca{j}", expr, ub=0.0, soft_constraint=True, penalty_term_cons=w.slack
            )
        template = mpc.get_tvp_template()

        def tvp_fun(t_now):
            inst = self.current
            if inst is None:  # do-mpc probes the function once while it is being set
                return template
            Xg, _ = inst.guess
            times = inst.t + dt * np.arange(N + 1)
            pos = self.cfg.leader.position(times) + self.cfg.offset
            vel = self.cfg.leader.velocity(times)
            rows = oca_for(self.cfg, Xg, inst) if M else None
            for k in range(N + 1):
                template["_tvp", k, "rp"] = pos[k]
                template["_tvp", k, "rv"] = vel[k]
                if M:
                    if k < N:
                        template["_tvp", k, "nrm"] = rows["normals"][k].reshape(-1)
                        template["_tvp", k, "off"] = rows["offsets"][k]
                    else:  # no row on x_{N+1}: inert
                        template["_tvp", k, "nrm"] = np.zeros(2 * M)
                        template["_tvp", k, "off"] = np.ones(M)
            return template

        mpc.set_tvp_fun(tvp_fun)
        mpc.setup()
        self.mpc = mpc
        self._initialised = False

    def prepare(self, instant: Instant) -> None:  # noqa: D102
        self.current = instant
        if not self._initialised:
            self.mpc.x0 = instant.x0.reshape(-1, 1)
            self.mpc.set_initial_guess()
            self._initialised = True

    def step(self, instant: Instant) -> np.ndarray:  # noqa: D102
        self.current = instant
        u0 = self.mpc.make_step(instant.x0.reshape(-1, 1))
        if not self.mpc.solver_stats.get("success", False):
            raise RuntimeError(f"do-mpc: {self.mpc.solver_stats.get('return_status')}")
        return np.asarray(u0, dtype=float).reshape(-1)
