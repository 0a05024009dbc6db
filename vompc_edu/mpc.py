r"""The VO-MPC controller of one robot (the paper's eq. 14 and Algorithm 1).

At each control step $t_k$ robot $i$

1. samples its state $x_i(t_k)$ (Algorithm 1, line 3);
2. linearises its dynamics (eq. 7) and its world-frame velocity along a guess of the
   horizon: the previous plan shifted by one step, or a rollout of zero input at the first
   step (successive linearisation);
3. predicts every obstacle at constant velocity and takes every other robot's broadcast
   prediction, and builds one OCA half-plane (eq. 13) per obstacle and robot per horizon
   step from the velocity obstacle (eqs. 10-12) at the guessed state of step $k$; the row
   constrains the world-frame velocity of step $k+1$ (line 4);
4. solves the QP (`vompc_edu.qp`) with the chosen backend (line 5), falling back to
   another solver, then to the previous plan shifted, then to braking if it fails;
5. applies the first input (line 6) and keeps the plan to broadcast and to shift.

With `max_iterations > 1` steps 2-4 repeat around the new plan until the planned input
changes by less than `iteration_tol`.
"""

from __future__ import annotations

import copy
import math
import time

import numpy as np

from vompc_edu import checks
from vompc_edu.backends import QPSolution, QPSolver, available_solvers, make_solver
from vompc_edu.checks import InputError
from vompc_edu.formation import LeaderPath
from vompc_edu.plans import (
    FALLBACK_KINDS,
    HalfPlaneRows,
    Obstacles,
    StepResult,
    TeamPlan,
    check_controller_arguments,
    check_step_arguments,
    robot_indices,
)
from vompc_edu.qp import OUTPUTS, QPStructure, QuadraticProgram, StageData
from vompc_edu.rows import (
    RowSources,
    disc_centres,
    oca_rows_along,
    oca_stage_rows,
    row_violation,
    separation_rows,
    settings_row_sources,
)
from vompc_edu.settings import MPCSettings
from vompc_edu.step_kernels import (
    merit_kernel,
    offset_and_targets_kernel,
    shift_plan_kernel,
    slack_per_source_kernel,
)

__all__ = [
    "FALLBACK_KINDS",
    "HalfPlaneRows",
    "Obstacles",
    "StepResult",
    "TeamPlan",
    "VOMPCController",
]

LINE_SEARCH_STEPS = (1.0, 0.5, 0.25, 0.125)
"""Step lengths the globalised iteration tries, longest first (`MPCSettings.line_search`)."""

_NO_ROWS_3 = np.zeros((1, 0, 2))
_NO_ROWS_2 = np.zeros((1, 0))
_NO_RADII = np.zeros(0)
_NO_TEAM = np.zeros((0, 1, 2))


class VOMPCController:
    """One robot's VO-MPC (eq. 14), compiled once and re-solved every step.

    Parameters
    ----------
    model
        A `vompc_edu.models.RobotModel`; its state starts with the world position.
    settings
        Horizon, periods, weights, solver.
    leader
        The virtual leader's path (`position(t)`, `velocity(t)`), from `vompc_edu.formation`.
    offset
        `d_i` `(2,)` [m]: this robot's formation slot relative to the leader (eq. 6; the slot
        is `p_r + d_i`).
    index
        This robot's row in the team's broadcast predictions.
    neighbours
        Indices `j` with `a_ij = 1` (eq. 5), with their offsets in `neighbour_offsets`.
    safety_radius
        The robot's safe radius `r_rob` [m]; a VO's combined radius is this plus the other
        disc's body radius (the paper's `r_VO = r_obs + r_rob`).
    n_obstacles, n_robots
        Size the half-plane slots (`settings.halfplane_slots` may reserve more).
    """

    def __init__(
        self,
        model,
        settings: MPCSettings,
        leader,
        *,
        offset=(0.0, 0.0),
        index: int = 0,
        neighbours: tuple[int, ...] = (),
        neighbour_offsets=None,
        safety_radius: float = 0.3,
        n_obstacles: int = 0,
        n_robots: int = 1,
    ) -> None:
        check_controller_arguments(model, settings, leader, safety_radius)
        self.model = model
        self.settings = settings
        self.leader = leader
        self.offset = checks.array(offset, "offset", (2,))
        self.index = checks.integer(index, "index", minimum=0)
        self.neighbours = robot_indices(neighbours, "neighbours")
        if neighbour_offsets is None:
            neighbour_offsets = np.zeros((len(self.neighbours), 2))
        self.neighbour_offsets = checks.array(
            neighbour_offsets, "neighbour_offsets", (len(self.neighbours), 2)
        )
        self.safety_radius = float(safety_radius)
        self.n_robots = checks.integer(n_robots, "n_robots", "robots")
        n_obstacles = checks.integer(n_obstacles, "n_obstacles", "obstacles")
        if self.index >= self.n_robots:
            raise InputError("index", f"{index} is outside the team of {n_robots}")
        if any(j >= self.n_robots or j == self.index for j in self.neighbours):
            raise InputError("neighbours", f"{self.neighbours} must be other robots of the team")
        self.substeps = settings.substeps or None
        self._neighbour_index = np.asarray(self.neighbours, dtype=int)
        self._formation_shift = self.offset[None, None, :] - self.neighbour_offsets[None]
        self._plan_X: np.ndarray | None = None
        self._plan_U: np.ndarray | None = None
        self._plan_time: float | None = None
        self._plan_shifts: int | None = None
        """Steps the stored plan has been shifted since a solver made it (None: braking)."""
        self._vo_time = 0.0
        """Wall time [s] of the last step's OCA rows (read into `StepResult.timings`)."""
        self._build(self._slots_needed(n_obstacles))

    # ------------------------------------------------------------------ structure

    def _slots_needed(self, n_obstacles: int) -> int:
        s = self.settings
        need = (n_obstacles if s.avoid_obstacles else 0) + (
            self.n_robots - 1 if s.avoid_robots else 0
        )
        return max(need, s.halfplane_slots)

    def _build(self, slots: int) -> None:
        s = self.settings
        self.structure = QPStructure(
            horizon=s.horizon,
            nx=self.model.nx,
            nu=self.model.nu,
            slots=slots,
            neighbours=len(self.neighbours),
            weights=s.weights,
            input_bound=self.model.input_bound,
            regularisation=self.model.stage_regularisation(),
            slack_per_row=s.slack_per_row,
        )
        self.solver: QPSolver = make_solver(s.backend, s.solver, self.structure, s.time_limit)
        self._fallbacks: dict[str, QPSolver] = {}
        self._sources_made: tuple[tuple, RowSources] | None = None
        """The last step's row sources, with the key (radii, settings) they were made for."""

    def reconfigure(self, settings: MPCSettings) -> None:
        """Change settings; rebuilds the problem (weights and sizes are compiled in)."""
        if not isinstance(settings, MPCSettings):
            raise InputError("settings", f"must be an MPCSettings, got {checks.describe(settings)}")
        old = self.settings
        self.settings = settings
        self.substeps = settings.substeps or None
        try:
            self._build(max(self.structure.slots, settings.halfplane_slots))
        except Exception:
            self.settings = old
            self.substeps = old.substeps or None
            self._build(self.structure.slots)
            raise
        if settings.horizon != old.horizon or settings.dt != old.dt:
            self.reset()

    def reset(self) -> None:
        """Forget the previous plan (the next step starts from a zero-input rollout)."""
        self._plan_X = self._plan_U = self._plan_time = self._plan_shifts = None

    def set_plan(self, states, inputs, t: float) -> None:
        """Take `(states (N+1, nx), inputs (N, nu))` as the plan made at time `t` [s].

        The next `make_step` at `t + dt` then linearises around it shifted by one step, as
        if this controller had made it (e.g. to replay a recorded instant).
        """
        N, nx, nu = self.settings.horizon, self.model.nx, self.model.nu
        X = checks.array(states, "states", (N + 1, nx))
        U = checks.array(inputs, "inputs", (N, nu))
        t = checks.number(t, "t", "magnitude")
        self._plan_X, self._plan_U, self._plan_time = X.copy(), U.copy(), t
        self._plan_shifts = 0

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last plan `(X (N+1, nx), U (N, nu))`, or None before the first step."""
        if self._plan_X is None:
            return None
        assert self._plan_U is not None, "a plan's inputs are set with its states"
        return self._plan_X, self._plan_U

    # --------------------------------------------------------------- linearisation

    def _initial_guess(self, x0: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Linearisation trajectory `(X (N, nx) with X[0] = x0, U (N, nu))`."""
        N, dt = self.settings.horizon, self.settings.dt
        if self._plan_X is not None and self._plan_U is not None and self._plan_time is not None:
            lag = t - self._plan_time
            if abs(lag - dt) < 1e-9 * max(1.0, abs(t)) + 1e-12:
                U = np.empty((N, self.model.nu))
                X = np.empty((N, self.model.nx))
                shift_plan_kernel(self._plan_X, self._plan_U, x0, X, U)
                if self.settings.guess == "rollout":
                    rolled = self._rollout_guess(x0, U)
                    if rolled is not None:
                        return rolled, U
                return X, U
            if abs(lag) < 1e-12:
                X = self._plan_X[:N].copy()
                X[0] = x0
                return X, self._plan_U.copy()
        U = np.zeros((N, self.model.nu))
        X = self.model.rollout(x0, U, dt, self.substeps, check=False)[:N]
        if not np.all(np.isfinite(X)):  # RK4 diverges from a state far beyond the top speed
            raise InputError("x0", f"cannot be integrated at dt = {dt:g} s: RK4 diverged")
        return X, U

    def _rollout_guess(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray | None:
        """States `(N, nx)` of the nonlinear model driven by `U` from `x0` (None: diverged)."""
        X = self.model.rollout(x0, U, self.settings.dt, self.substeps, check=False)
        if not np.all(np.isfinite(X)):
            return None
        return X[:-1]

    def _buffers(self) -> dict[str, np.ndarray]:
        """Per-structure work arrays of the stage (reused from step to step)."""
        st = self.structure
        key = (st.horizon, st.slots, len(self.neighbours), self.settings.dt)
        if getattr(self, "_buffer_key", None) != key:
            N, nx, nu, M = st.horizon, st.nx, st.nu, st.slots
            self._buffer = {
                "x_next": np.empty((N, nx)),
                "A": np.empty((N, nx, nx)),
                "B": np.empty((N, nx, nu)),
                "c": np.empty((N, nx)),
                "C": np.zeros((N, OUTPUTS, nx)),
                "e": np.zeros((N, OUTPUTS)),
                "reference": np.empty((N, OUTPUTS)),
                "targets": np.zeros((N, len(self.neighbours), 2)),
                "G": np.zeros((N, M, nx)),
                "h": np.ones((N, M)),
                "times_ahead": self.settings.dt * np.arange(1, N + 1, dtype=float),
            }
            self._rows_used = 0
            """Half-plane sources written into the buffers' `G`, `h` at the last stage."""
            self._linearised = tuple(self._buffer[k] for k in ("x_next", "A", "B", "c", "C", "e"))
            """The outputs of `RobotModel.linearise_into`, in its order."""
            self._buffer_key = key
        return self._buffer

    def _stage(
        self,
        x0,
        t,
        Xg,
        Ug,
        obstacles: Obstacles,
        team: TeamPlan | None,
        rows=None,
        references: bool = True,
        sources: RowSources | None = None,
    ):
        """StageData of one linearisation; its arrays are work buffers (copy to keep).

        `rows` (from `oca_rows_along`) keeps a previous iteration's half-planes; without
        them they are built at the guess `Xg`. `references=False` keeps the references
        and formation targets of the previous call (the same step's earlier iteration).
        `sources` are the step's `RowSources` if the caller has them.
        """
        model, s = self.model, self.settings
        dt = s.dt
        buf = self._buffers()
        Xg = np.ascontiguousarray(Xg, dtype=np.float64)
        Ug = np.ascontiguousarray(Ug, dtype=np.float64)
        linearised = self._linearised
        x_next, A, B, c, C, e = linearised
        model.linearise_into(Xg, Ug, dt, self.substeps or model.substeps, linearised)
        reference, targets = buf["reference"], buf["targets"]
        if references:
            times = buf["times_ahead"] + t  # t + k dt, k = 1..N
            if isinstance(self.leader, LeaderPath):  # t and dt are checked: no second check
                self.leader.reference_into(times, reference)
            else:
                reference[:, :2] = self.leader.position(times)
                reference[:, 2:] = self.leader.velocity(times)
            team_positions = _NO_TEAM
            if self.neighbours:
                if team is None:
                    raise ValueError("a controller with neighbours needs the team's predictions")
                team_positions = team.positions
            offset_and_targets_kernel(
                reference,
                self.offset,
                team_positions,
                self._neighbour_index,
                self._formation_shift,
                targets,
            )
        G, h = buf["G"], buf["h"]
        t_vo = time.perf_counter()
        src = self._row_sources(obstacles, team) if sources is None else sources
        if rows is None:
            rows = self._oca_rows(Xg, obstacles, team, src)
        used = 0 if rows is None else rows["normals"].shape[1]
        if used < self._rows_used:  # sources removed since the last step: inert again
            G[:, used:] = 0.0
            h[:, used:] = 1.0
        self._rows_used = used
        if rows is not None:
            first = min(s.vo_steps, s.horizon)
            # n . (w(x̄) + J (x - x̄)) <= offset  ->  (n J) x <= offset - n . e
            oca_stage_rows(rows["normals"], rows["offsets"], C, e, first, G, h)
            if first < s.horizon:
                self._separation_rows(G, h, first, used, Xg, x_next, obstacles, team, src)
        self._vo_time = time.perf_counter() - t_vo
        stage = StageData(x0, A, B, c, C, e, reference, targets, G, h, Ug)
        return stage, rows

    def separation_discs(
        self, obstacles: Obstacles, team: TeamPlan | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Every source's disc along the horizon, in the order of `oca_rows_along`.

        Returns centres `(N, M, 2)` [m] at `t + k dt`, `k = 1..N` (obstacles at constant
        velocity, robots from their broadcast plans), and combined radii `(M,)` [m] (the
        other disc's body radius plus this robot's safety radius).
        """
        s = self.settings
        src = self._row_sources(obstacles, team)
        centres = disc_centres(obstacles, team, src, s.horizon + 1, s.dt)[1:]
        return centres, src.radius

    def _separation_rows(self, G, h, first, used, Xg, x_next, obstacles, team, src) -> None:
        """Rows `first..N-1`: each source's disc linearised at the guess (`separation_rows`)."""
        s = self.settings
        separation_rows(
            first,
            Xg[:, :2],
            x_next[:, :2],
            obstacles,
            team,
            src,
            G,
            h,
            dt=s.dt,
            passing_angle=s.passing_angle,
        )

    def oca_rows_along(self, guess: np.ndarray, obstacles: Obstacles, team: TeamPlan | None):
        """The OCA rows of a step, `(N, used)`, from guessed states (eq. 13 along the horizon).

        Row `k` uses the robot's guessed state `guess[k]` (`guess` is `(N, nx)`, row 0 the
        measured state) and every other disc predicted to `t + k dt` (obstacles at constant
        velocity, robots from their broadcast plans), turned by `passing_angle`. Returns
        `None` without sources, else a mapping with `normals (N, M, 2)`, `offsets (N, M)`
        (the rows `normal @ v <= offset` on the world velocity of state `k + 1`), `escape`,
        `inside`, `v_rel`, `p_rel`, `radius (M,)` and `sources`
        (`vompc_edu.rows.oca_rows_along`, one compiled call).
        """
        return self._oca_rows(guess, obstacles, team, self._row_sources(obstacles, team))

    def _oca_rows(self, guess, obstacles: Obstacles, team: TeamPlan | None, src: RowSources):
        """`oca_rows_along` with the step's `RowSources` at hand."""
        Xg = np.ascontiguousarray(guess, dtype=np.float64)
        s = self.settings
        if not src.count:
            return None
        v_a = np.empty((Xg.shape[0], 2))
        self.model.world_velocity_into(Xg, v_a)
        return oca_rows_along(
            Xg[:, :2],
            v_a,
            obstacles,
            team,
            src,
            tau=s.tau,
            dt=s.dt,
            passing_angle=s.passing_angle,
        )

    def _row_sources(self, obstacles: Obstacles, team: TeamPlan | None) -> RowSources:
        """The step's `RowSources` (reused while the discs' count and radii stay)."""
        s = self.settings
        key = (
            obstacles.radii.tobytes() if s.avoid_obstacles else b"",
            None if team is None or not s.avoid_robots else team.radii.tobytes(),
            s.avoid_obstacles,
            s.avoid_robots,
            s.obstacle_responsibility,
            s.robot_responsibility,
        )
        if self._sources_made is None or self._sources_made[0] != key:
            made = settings_row_sources(
                s, obstacles, team, index=self.index, safety_radius=self.safety_radius
            )
            self._sources_made = (key, made)
        return self._sources_made[1]

    # ---------------------------------------------------------------------- solve

    def _ensure_slots(self, obstacles: Obstacles, team: TeamPlan | None) -> RowSources:
        """The step's `RowSources`, after making room for a row per source."""
        src = self._row_sources(obstacles, team)
        if src.count > self.structure.slots:
            self._build(src.count)
        return src

    def _fallback_units(self) -> list[QPSolver]:
        units = []
        direct = available_solvers("direct")
        for name in self.settings.fallback_solvers:
            if name == self.solver.name and self.solver.backend == "direct":
                continue
            if name not in direct:
                continue
            if name not in self._fallbacks:
                self._fallbacks[name] = make_solver(
                    "direct", name, self.structure, self.settings.time_limit
                )
            units.append(self._fallbacks[name])
        return units

    def build_stage(
        self, x0, t: float, obstacles: Obstacles | None = None, team: TeamPlan | None = None
    ) -> StageData:
        """The step's `StageData` (linearisation, references, OCA rows) without solving."""
        x0, t, obstacles = self._check_step(x0, t, obstacles, team)
        src = self._ensure_slots(obstacles, team)
        Xg, Ug = self._initial_guess(x0, t)
        return self._stage(x0, t, Xg, Ug, obstacles, team, sources=src)[0].copy()

    def _check_step(self, x0, t, obstacles, team) -> tuple[np.ndarray, float, Obstacles]:
        return check_step_arguments(
            self.model, x0, t, obstacles, team, self.settings.horizon, self.neighbours
        )

    def build_qp(
        self,
        x0,
        t: float,
        obstacles: Obstacles | None = None,
        team: TeamPlan | None = None,
        form: str = "sparse",
    ) -> QuadraticProgram:
        """The step's QP in the `"sparse"` or `"condensed"` form, to print and inspect."""
        from vompc_edu.qp import CondensedAssembler, SparseAssembler

        stage = self.build_stage(x0, t, obstacles, team)
        if form == "sparse":
            return SparseAssembler(self.structure).assemble(stage).copy()
        if form == "condensed":
            return CondensedAssembler(self.structure).assemble(stage).copy()
        raise InputError("form", f"must be 'sparse' or 'condensed', got {checks.describe(form)}")

    def make_step(
        self, x0, t: float, obstacles: Obstacles | None = None, team: TeamPlan | None = None
    ) -> StepResult:
        """Solve one control step at time `t` [s] from the measured state `x0`.

        With `settings.time_limit` set, every QP solve of the step (each iteration, the
        chosen solver and each fallback solver) shares that one budget, counted from the
        call: a solver gets what the earlier ones left, and once it is spent the chain
        goes straight to the shifted plan or braking (whose cost is a rollout).
        """
        t_start = time.perf_counter()
        s = self.settings
        deadline = None if s.time_limit is None else time.perf_counter() + s.time_limit

        def budget() -> float | None:
            return None if deadline is None else deadline - time.perf_counter()

        x0, t, obstacles = self._check_step(x0, t, obstacles, team)
        src = self._ensure_slots(obstacles, team)
        t_guess = time.perf_counter()
        Xg, Ug = self._initial_guess(x0, t)
        guess_time = time.perf_counter() - t_guess
        build_time = solve_time = vo_time = assemble_time = 0.0
        attempts: list[tuple[str, str, str]] = []
        solution: QPSolution | None = None
        primary_status = ""
        fallback = "none"
        iterations = 0
        rows: dict | None = None
        merit = discs = None
        line_search_time = 0.0
        for iteration in range(s.max_iterations):
            if iteration and deadline is not None and time.perf_counter() >= deadline:
                break  # no time for another linearisation: keep the last iteration's plan
            t0 = time.perf_counter()
            keep = rows if iteration and s.freeze_rows else None
            stage, rows = self._stage(x0, t, Xg, Ug, obstacles, team, keep, not iteration, src)
            build_time += time.perf_counter() - t0
            vo_time += self._vo_time
            sol = self.solver.solve(stage, budget(), continued=iteration > 0)
            iterations += 1
            attempts.append((sol.backend, sol.solver, sol.status))
            build_time += sol.assemble_time
            assemble_time += sol.assemble_time
            solve_time += sol.solve_time
            chosen_status = sol.status
            if not sol.found:
                for unit in self._fallback_units():
                    sol = unit.solve(stage, budget())
                    attempts.append((sol.backend, sol.solver, sol.status))
                    build_time += sol.assemble_time
                    assemble_time += sol.assemble_time
                    solve_time += sol.solve_time
                    if sol.found:
                        fallback = "backend"
                        break
            if not sol.found:  # keep an earlier iteration's plan and its status, if any
                if solution is None:
                    primary_status = chosen_status
                break
            primary_status = chosen_status
            # a unit sets the plan of every solution it reports found
            assert sol.X is not None, "a found solution has its states"
            assert sol.U is not None, "a found solution has its inputs"
            globalised = s.line_search and s.max_iterations > 1 and s.guess == "rollout"
            if globalised:
                t_ls = time.perf_counter()
                if merit is None:
                    discs = self.separation_discs(obstacles, team)
                    merit = self._merit(x0, Ug, stage, rows, discs)[0]
                found, merit, step = self._line_search(x0, Ug, sol, merit, stage, rows, discs)
                line_search_time += time.perf_counter() - t_ls
                if found is None:  # no step towards this QP's plan lowers the merit
                    if solution is None:  # the first QP's plan stands, as with one QP
                        solution = sol
                    break
                sol, change = found, step
            elif solution is None:
                change = np.inf
            else:
                assert solution.U is not None, "an earlier iteration's found plan"
                change = float(np.max(np.abs(sol.U - solution.U)))
            solution = sol
            if change < s.iteration_tol or iteration == s.max_iterations - 1:
                break
            assert sol.X is not None, "the accepted plan has its states"
            assert sol.U is not None, "the accepted plan has its inputs"
            Ug = sol.U.copy()
            if globalised:  # the line search's plan is already the rollout of its inputs
                Xg = sol.X[:-1].copy()
                continue
            rolled = self._rollout_guess(x0, Ug) if s.guess == "rollout" else None
            if rolled is None:
                rolled = sol.X[:-1].copy()
                rolled[0] = x0
            Xg = rolled
        if solution is not None:
            self._plan_shifts = 0
            X, U = solution.X, solution.U
            assert X is not None, "the step's found solution has its states"
            assert U is not None, "the step's found solution has its inputs"
            slack = solution.s if solution.s is not None else np.zeros(self.structure.n_slack)
            if self.structure.slack_per_row and slack.size:
                slots = slack.size // s.horizon
                slack_first = np.empty(slots)
                slack = slack_per_source_kernel(slack, s.horizon, np.empty(slots), slack_first)
            else:
                slack_first = slack
            solver_name, backend, objective = solution.solver, solution.backend, solution.objective
        else:
            X, U, fallback = self._emergency_plan(x0, t)
            slack = slack_first = np.zeros(self.structure.slots)
            solver_name, backend, objective = "", "", math.nan
        halfplanes = self._halfplane_rows(rows, X)
        if merit is not None and solution is not None and halfplanes.used:
            # the globalised plan is the nonlinear rollout, not the QP's prediction: its first
            # rows' slack is what they actually lack on the velocity about to be applied
            used = halfplanes.used
            lack = np.maximum(halfplanes.violation[0], 0.0)
            slack_first = np.asarray(slack_first, dtype=float).copy()
            slack_first[:used] = lack
            slack = np.maximum(np.asarray(slack, dtype=float)[: slack_first.size], slack_first)
        self._plan_X, self._plan_U, self._plan_time = X, U, t
        return StepResult(
            input=U[0].copy(),
            states=X,
            inputs=U,
            status=primary_status,
            solver=solver_name,
            backend=backend,
            fallback=fallback,
            halfplanes=halfplanes,
            slack=np.asarray(slack, dtype=float)[: halfplanes.used].copy(),
            slack_first=np.asarray(slack_first, dtype=float)[: halfplanes.used].copy(),
            objective=objective,
            solve_time=solve_time,
            build_time=build_time,
            iterations=iterations,
            attempts=attempts,
            time=t,
            timings={
                "guess": guess_time,
                "linearise": build_time - assemble_time - vo_time,
                "vo_rows": vo_time,
                "assemble": assemble_time,
                "solve": solve_time,
                "line_search": line_search_time,
                "total": time.perf_counter() - t_start,
            },
        )

    def _merit(self, x0, U, stage: StageData, rows, discs) -> tuple[float, np.ndarray]:
        r"""Exact-penalty merit of the inputs `U`: `(value, states (N+1, nx))`.

        The cost of `vompc_edu.settings` on the nonlinear rollout from `x0` (exact world
        velocity), plus $\rho \sum e + \frac{\sigma}{2} \sum e^2$ over the excess
        $e = \max(0, \cdot)$ of every avoidance row: the step's OCA half-planes on the
        exact world velocity of steps `1..vo_steps`, and the exact separation
        $r - \|p_k - o_k\|$ beyond. This is the function whose local minimum the
        iterated QPs approach; the line search only accepts steps that lower it. One
        compiled rollout (with the world velocities) and one compiled sum
        (`_merit_numpy` is the same in numpy).
        """
        s, st = self.settings, self.structure
        w, N = s.weights, s.horizon
        U = np.ascontiguousarray(U, dtype=np.float64)
        X = np.empty((N + 1, st.nx))
        v = np.empty((N, 2))
        if not self.model.rollout_into(x0, U, s.dt, self.substeps or self.model.substeps, X, v):
            return math.inf, X
        if rows is None:
            normals, offsets, first = _NO_ROWS_3, _NO_ROWS_2, 0
            centres, radius = _NO_ROWS_3, _NO_RADII
        else:
            normals, offsets = rows["normals"], rows["offsets"]
            first = min(s.vo_steps, N)
            centres, radius = discs if first < N else (_NO_ROWS_3, _NO_RADII)
        value = merit_kernel(
            X,
            v,
            U,
            stage.reference,
            stage.neighbour_targets,
            st.regularisation,
            w.position,
            w.velocity,
            w.terminal,
            w.formation,
            w.regularisation,
            w.input,
            w.slack,
            w.slack_quadratic,
            normals,
            offsets,
            first,
            centres,
            radius,
            rows is not None,
        )
        return value, X

    def _merit_numpy(self, x0, U, stage: StageData, rows, discs) -> tuple[float, np.ndarray]:
        r"""`_merit` in numpy: the oracle of its compiled form.

        The cost of `vompc_edu.settings` on the nonlinear rollout from `x0` (exact world
        velocity), plus $\rho \sum e + \frac{\sigma}{2} \sum e^2$ over the excess
        $e = \max(0, \cdot)$ of every avoidance row: the step's OCA half-planes on the
        exact world velocity of steps `1..vo_steps`, and the exact separation
        $r - \|p_k - o_k\|$ beyond. This is the function whose local minimum the
        iterated QPs approach; the line search only accepts steps that lower it.
        """
        s, st = self.settings, self.structure
        w, N = s.weights, s.horizon
        X = self.model.rollout(x0, U, s.dt, self.substeps, check=False)
        if not np.all(np.isfinite(X)):
            return math.inf, X
        x = X[1:]
        p = x[:, :2]
        v = self.model.world_velocity(x, check=False)
        ref = stage.reference
        stage_cost = w.position * np.sum((p - ref[:, :2]) ** 2, axis=-1) + w.velocity * np.sum(
            (v - ref[:, 2:]) ** 2, axis=-1
        )
        stage_cost[-1] *= w.terminal
        value = float(np.sum(stage_cost))
        targets = stage.neighbour_targets
        if targets.size:
            value += w.formation * float(np.sum((p[:, None, :] - targets) ** 2))
        value += w.regularisation * float(np.sum(st.regularisation * x * x))
        value += w.input * float(np.sum(U * U))
        if rows is not None:
            first = min(s.vo_steps, N)
            normals, offsets = rows["normals"], rows["offsets"]
            vo = np.einsum("kmi,ki->km", normals[:first], v[:first]) - offsets[:first]
            excess = np.maximum(vo, 0.0).ravel()
            if first < N:
                centres, radius = discs
                gap = p[first:, None, :] - centres[first:]
                sep = radius[None] - np.sqrt(np.sum(gap * gap, axis=-1))
                excess = np.concatenate([excess, np.maximum(sep, 0.0).ravel()])
            value += w.slack * float(np.sum(excess)) + 0.5 * w.slack_quadratic * float(
                np.sum(excess * excess)
            )
        return value, X

    def _line_search(self, x0, Ug, sol: QPSolution, merit: float, stage, rows, discs):
        """Backtrack from the current inputs `Ug` towards the QP's plan `sol.U`.

        Tries the steps `1, 1/2, 1/4, 1/8` and takes the first that lowers the merit
        (`_merit`); returns `(solution, merit, largest input change [N])` with the plan's
        states re-simulated by the nonlinear model, or `(None, merit, 0)` when none does.
        """
        direction = sol.U - Ug
        for alpha in LINE_SEARCH_STEPS:
            U = Ug + alpha * direction
            value, X = self._merit(x0, U, stage, rows, discs)
            if value < merit:
                step = alpha * float(np.max(np.abs(direction)))
                found = copy.copy(sol)  # dataclasses.replace re-runs __init__: 10x dearer
                found.U, found.X = U, X
                return found, value, step
        return None, merit, 0.0

    def _emergency_plan(self, x0: np.ndarray, t: float):
        """The previous plan shifted by one step, while it has unused solved inputs; else brake.

        A solved plan has `N` inputs, so it can stand in for `N - 1` failed steps in a row;
        after that (or with no plan for `t`, or after braking) the robot brakes from its
        current state: braking is re-evaluated every step, never replayed open loop (a
        replayed braking force would drive the robot backwards once it has stopped).
        """
        s, model = self.settings, self.model
        if (
            self._plan_X is not None
            and self._plan_U is not None
            and self._plan_time is not None
            and self._plan_shifts is not None
        ):
            lag = t - self._plan_time
            if abs(lag - s.dt) < 1e-9 * max(1.0, abs(t)) + 1e-12 or abs(lag) < 1e-12:
                shift = 1 if abs(lag) > 1e-12 else 0
                if self._plan_shifts + shift <= s.horizon - 1:
                    U = np.concatenate([self._plan_U[shift:], self._plan_U[-1:].repeat(shift, 0)])
                    X = model.rollout(x0, U, s.dt, self.substeps, check=False)
                    if np.all(np.isfinite(X)) and np.all(np.isfinite(U)):  # else brake
                        self._plan_shifts += shift
                        return X, U, "shifted_plan"
        # closed-loop braking over the horizon: the prediction the robot broadcasts
        X = np.empty((s.horizon + 1, model.nx))
        U = np.empty((s.horizon, model.nu))
        X[0] = x0
        for k in range(s.horizon):
            U[k] = model.brake_input(X[k], check=False)
            X[k + 1] = model.step(X[k], U[k], s.dt, self.substeps, check=False)
        self._plan_shifts = None
        return X, U, "brake"

    def _halfplane_rows(self, rows, X: np.ndarray) -> HalfPlaneRows:
        N = self.settings.horizon
        if rows is None:
            return HalfPlaneRows.empty(N)
        used = rows["normals"].shape[1]
        w = np.empty((N, 2))
        self.model.world_velocity_into(np.ascontiguousarray(X[1:], dtype=np.float64), w)
        violation = row_violation(rows["normals"], rows["offsets"], w)
        return HalfPlaneRows(
            normals=rows["normals"],
            offsets=rows["offsets"],
            escape=rows["escape"],
            relative_velocity=rows["v_rel"],
            relative_position=rows["p_rel"],
            radius=rows["radius"],
            inside=rows["inside"],
            violation=violation,
            sources=rows["sources"],
            used=used,
        )
