"""Checkers for the lecture notebooks' implement-it-yourself exercises.

Each `check_*` function takes a student's function, calls it on random and degenerate cases
and compares every answer with the library's own (the oracle named in its docstring). On the
first disagreement it raises `ExerciseFailure` (an `AssertionError`) whose message names the
case, its inputs, the expected and the received answer. When every case agrees it returns a
`CheckReport`. A student function that still raises `NotImplementedError` gives a report with
`implemented=False`, so that a notebook with the exercise left open still runs top to bottom.

| notebook | checker | the student writes |
| --- | --- | --- |
| 1 | `check_escape_vector` | the escape vector `u` of eq. (12) |
| 2 | `check_condensed_matrices` | the prediction matrices of the condensed QP |
| 3 | `check_linearised_oca_row` | an OCA row linearised on the state |
| 4 | `check_formation_term` | the formation cost of eq. (5) |
| 5 | `check_oca_row_along` | OCA row `[k, m]` of the horizon (eq. 13), with `passing_angle` |

Solutions are kept apart from the students' notebooks, in `notebooks/solutions/`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from vompc_edu.formation import make_leader
from vompc_edu.geometry import escape_vector
from vompc_edu.models import make_model
from vompc_edu.mpc import Obstacles, TeamPlan, VOMPCController
from vompc_edu.qp import CondensedAssembler
from vompc_edu.settings import CostWeights, MPCSettings

__all__ = [
    "CheckReport",
    "ExerciseFailure",
    "check_condensed_matrices",
    "check_escape_vector",
    "check_formation_term",
    "check_linearised_oca_row",
    "check_oca_row_along",
]

RTOL = 1e-7
"""Relative tolerance of every comparison (the answers are exact up to round-off)."""
ATOL = 1e-9
"""Absolute tolerance of every comparison, in the answer's units."""


class ExerciseFailure(AssertionError):
    """A student's answer differs from the library's on a named case."""


@dataclass(frozen=True)
class CheckReport:
    """What a checker found: how many cases agreed, or that the function is not written yet."""

    exercise: str
    cases: int
    implemented: bool = True

    def __repr__(self) -> str:
        if not self.implemented:
            return (
                f"{self.exercise}: not written yet (the function raises NotImplementedError); "
                "fill it in and run the check again"
            )
        return f"{self.exercise}: all {self.cases} cases agree with the library"

    __str__ = __repr__


@dataclass(frozen=True)
class _Case:
    name: str
    args: tuple[Any, ...]
    expected: Any
    shown: dict[str, Any]
    """The inputs printed in a failure message."""


def _fmt(value: Any) -> str:
    if isinstance(value, tuple):
        return "(" + ", ".join(_fmt(v) for v in value) + ")"
    arr = np.asarray(value, dtype=float) if _numeric(value) else None
    if arr is None:
        return repr(value)
    if arr.ndim == 0:
        return f"{float(arr):.6g}"
    if arr.size > 12:
        return f"array of shape {arr.shape}"
    return np.array2string(arr, precision=6, suppress_small=True, separator=", ")


def _numeric(value: Any) -> bool:
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


def _compare(got: Any, expected: Any, path: str = "") -> str | None:
    """`None` when `got` matches `expected` (a number, an array or a tuple of them)."""
    if isinstance(expected, tuple):
        if not isinstance(got, tuple | list) or len(got) != len(expected):
            return f"expected a tuple of {len(expected)} values{path}, got {_fmt(got)}"
        for n, (g, e) in enumerate(zip(got, expected, strict=True)):
            problem = _compare(g, e, f"{path} [item {n}]")
            if problem:
                return problem
        return None
    if not _numeric(got):
        return f"expected numbers{path}, got {got!r}"
    g = np.asarray(got, dtype=float)
    e = np.asarray(expected, dtype=float)
    if g.shape != e.shape:
        return f"expected shape {e.shape}{path}, got shape {g.shape}"
    if not np.all(np.isfinite(g)):
        return f"expected finite numbers{path}, got {_fmt(g)}"
    if not np.allclose(g, e, rtol=RTOL, atol=ATOL):
        worst = float(np.max(np.abs(g - e)))
        return f"expected{path} {_fmt(e)}, got {_fmt(g)} (largest difference {worst:.3g})"
    return None


def _run(exercise: str, student: Callable, cases: Iterable[_Case]) -> CheckReport:
    if not callable(student):
        raise TypeError(f"{exercise}: pass your function itself, got {student!r}")
    n = 0
    for case in cases:
        try:
            got = student(*case.args)
        except NotImplementedError:
            if n == 0:
                return CheckReport(exercise, 0, implemented=False)
            raise
        except Exception as exc:
            raise ExerciseFailure(
                f"{exercise}, case '{case.name}' ({_inputs(case)}): your function raised "
                f"{type(exc).__name__}: {exc}"
            ) from exc
        problem = _compare(got, case.expected)
        if problem:
            raise ExerciseFailure(f"{exercise}, case '{case.name}' ({_inputs(case)}): {problem}")
        n += 1
    return CheckReport(exercise, n)


def _inputs(case: _Case) -> str:
    return ", ".join(f"{k}={_fmt(v)}" for k, v in case.shown.items())


# --------------------------------------------------------------------------------------
# notebook 1: the escape vector


def _escape_cases(rng: np.random.Generator) -> list[_Case]:
    radius, tau, dt = 0.65, 5.0, 0.5
    p = np.array([2.4, 0.2])
    dist = np.linalg.norm(p)
    leg = np.sqrt(dist**2 - radius**2)
    # RVO2's left leg direction: p rotated by the half-angle asin(R / |p|)
    left = np.array([p[0] * leg - p[1] * radius, p[0] * radius + p[1] * leg]) / dist**2
    named = [
        ("cut-off arc, inside", p, np.array([0.44, 0.07]), radius, tau),
        ("left leg, inside", p, np.array([0.7, 0.2]), radius, tau),
        ("right leg, inside", p, np.array([0.7, -0.05]), radius, tau),
        ("outside, above the cone", p, np.array([0.5, 0.35]), radius, tau),
        ("outside, slower than the cut-off", p, np.array([0.2, 0.0]), radius, tau),
        ("relative velocity zero (the apex)", p, np.zeros(2), radius, tau),
        ("exactly on the left leg (u = 0)", p, 0.9 * left, radius, tau),
        (
            "exactly on the cut-off circle (u = 0)",
            p,
            p / tau - radius / tau * p / dist,
            radius,
            tau,
        ),
        ("a very long horizon (a cone)", p, np.array([0.3, 0.15]), radius, 1e4),
        ("discs just apart", np.array([0.0, 0.651]), np.array([0.05, 0.3]), radius, tau),
        ("overlapping discs", np.array([0.5, 0.1]), np.array([0.7, 0.0]), radius, tau),
        ("overlapping, moving apart", np.array([0.3, -0.2]), np.array([-0.4, 0.1]), radius, tau),
    ]
    for n in range(12):
        p_r = rng.uniform(-3, 3, 2)
        if np.linalg.norm(p_r) < 0.2:
            p_r += 0.5
        v_r = rng.uniform(-1, 1, 2)
        named.append((f"random {n + 1}", p_r, v_r, float(rng.uniform(0.2, 1.0)), 5.0))
    cases = []
    for name, p_rel, v_rel, r, t in named:
        e = escape_vector(p_rel, v_rel, r, t, dt)
        shown = {"p_rel": p_rel, "v_rel": v_rel, "radius": r, "tau": t, "dt": dt}
        cases.append(_Case(name, (p_rel.copy(), v_rel.copy(), r, t, dt), e.u, shown))
    return cases


def check_escape_vector(student: Callable, *, seed: int = 0) -> CheckReport:
    r"""Check `student(p_rel, v_rel, radius, tau, dt) -> u`, the escape vector of eq. (12).

    `p_rel = p_B - p_A` [m], `v_rel = v_A - v_B` [m/s], `radius` $= r_A + r_B$ [m], `tau` the
    VO horizon [s], `dt` the control period [s]; `u` `(2,)` [m/s] is the smallest change of
    $v_{rel}$ that reaches the boundary of the truncated VO (RVO2's construction: the
    cut-off arc when $w = v_{rel} - p_{rel}/\tau$ has $w \cdot p_{rel} < -R\|w\|$, else the
    nearer leg; with overlapping discs the disc of centre $p_{rel}/\Delta t$ and radius
    $R/\Delta t$). Oracle: `vompc_edu.geometry.escape_vector(...).u` on named cases (each
    branch, velocities exactly on the boundary, the apex, overlap) and random ones. No case
    sits on a tie (the relative velocity at the cut-off centre or on the axis between legs).
    """
    return _run("escape vector", student, _escape_cases(np.random.default_rng(seed)))


# --------------------------------------------------------------------------------------
# notebook 2: the condensed matrices


def _controller(model_name: str, horizon: int) -> VOMPCController:
    model = make_model(model_name)
    leader = make_leader("circle", center=(0.0, 0.0), radius=1.5, speed=0.3, phase=0.0)
    return VOMPCController(model, MPCSettings(horizon=horizon, avoid_robots=False), leader)


def _condensed_cases(rng: np.random.Generator) -> list[_Case]:
    named = []
    for model_name, horizons in (("double_integrator", (1, 3)), ("asr", (1, 4, 8))):
        for N in horizons:
            ctl = _controller(model_name, N)
            model = ctl.model
            starts = {"at rest at the origin": np.zeros(model.nx)}
            x = np.zeros(model.nx)
            x[:2] = rng.uniform(-2, 2, 2)
            x[model.nx // 2 :] = rng.uniform(-0.3, 0.3, model.nx - model.nx // 2)
            starts["moving"] = x
            for label, x0 in starts.items():
                stage = ctl.build_stage(x0, 0.0)
                T = CondensedAssembler(ctl.structure).propagate(stage)
                expected = (T[:, :, 0].copy(), T[:, :, 1:].copy())
                shown = {"model": model_name, "N": N, "x0": x0}
                args = (stage.A.copy(), stage.B.copy(), stage.c.copy(), stage.x0.copy())
                named.append(_Case(f"{model_name}, N = {N}, {label}", args, expected, shown))
    return named


def check_condensed_matrices(student: Callable, *, seed: int = 0) -> CheckReport:
    r"""Check `student(A, B, c, x0) -> (F, Gamma)`, the condensed QP's prediction matrices.

    With `A (N, nx, nx)`, `B (N, nx, nu)`, `c (N, nx)` of the affine model
    $x_{k+1} = A_k x_k + B_k \tau_k + c_k$ and `x0 (nx,)`, the answer satisfies
    $x_{k+1} = F_k + \Gamma_k U$ for every input sequence $U = (\tau_0, ..., \tau_{N-1})$:
    `F (N, nx)`, `Gamma (N, nx, N nu)`, from the recursion $F_0 = A_0 x_0 + c_0$,
    $F_k = A_k F_{k-1} + c_k$, $\Gamma_k = A_k \Gamma_{k-1} + [0 \cdots B_k \cdots 0]$.
    Oracle: `CondensedAssembler.propagate` on the `StageData` of a controller's step, for
    the double integrator and the ASR, horizons from 1 (degenerate) to 8, at rest and moving.
    """
    return _run("condensed matrices", student, _condensed_cases(np.random.default_rng(seed)))


# --------------------------------------------------------------------------------------
# notebook 3: one linearisation


def _row_cases(rng: np.random.Generator) -> list[_Case]:
    cases = []
    for model_name in ("asr", "double_integrator"):
        model = make_model(model_name)
        states = {"at rest": np.zeros(model.nx)}
        for n in range(4):
            x = rng.uniform(-1, 1, model.nx)
            states[f"random {n + 1}"] = x
        if model_name == "asr":
            states["heading pi, surging"] = model.make_state((0.5, 0.5), (-0.3, 0.0), np.pi)
            states["heading -pi/2, swaying"] = model.make_state((0.0, 0.0), (0.0, 0.2), -np.pi / 2)
        for label, x_bar in states.items():
            angle = rng.uniform(-np.pi, np.pi)
            normal = np.array([np.cos(angle), np.sin(angle)])
            offset = float(rng.uniform(-0.5, 0.5))
            J = model.world_velocity_jacobian(x_bar)
            g = normal @ J
            h = offset - normal @ model.world_velocity(x_bar) + g @ x_bar
            shown = {"model": model_name, "x_bar": x_bar, "normal": normal, "offset": offset}
            args = (model, x_bar.copy(), normal.copy(), offset)
            cases.append(_Case(f"{model_name}, {label}", args, (g, float(h)), shown))
    return cases


def check_linearised_oca_row(student: Callable, *, seed: int = 0) -> CheckReport:
    r"""Check `student(model, x_bar, normal, offset) -> (g, h)`: an OCA row on the state.

    The row `normal @ w(x) <= offset` on the world velocity $w(x)$ is linearised at the guess
    $\bar x$: $w(x) \approx w(\bar x) + J_w(\bar x)(x - \bar x)$ gives the row $g \cdot x \le h$
    with $g = n^T J_w(\bar x)$ `(nx,)` and $h = o - n \cdot w(\bar x) + g \cdot \bar x$.
    Oracle: `RobotModel.world_velocity` and `world_velocity_jacobian` (the ASR's
    $w = R(\psi)(u, v)$ and the double integrator's linear one), at rest, at headings
    $\pm\pi$ and random states.
    """
    return _run("linearised OCA row", student, _row_cases(np.random.default_rng(seed)))


# --------------------------------------------------------------------------------------
# notebook 4: the formation term


def _formation_cases(rng: np.random.Generator) -> list[_Case]:
    cases = []
    model = make_model("double_integrator")
    leader = make_leader("line", start=(0.0, 0.0), velocity=(0.2, 0.0))
    w_f = 2.0
    settings = MPCSettings(
        horizon=5, avoid_robots=False, avoid_obstacles=False, weights=CostWeights(formation=w_f)
    )
    N = settings.horizon
    teams: tuple[tuple[str, int, tuple[int, ...]], ...] = (  # (label, robots, neighbours)
        ("no neighbour", 2, ()),
        ("one neighbour", 2, (1,)),
        ("two neighbours", 3, (1, 2)),
        ("a neighbour further down the list", 4, (3,)),
        ("neighbour sits exactly on its target", 2, (1,)),
    )
    for label, n_robots, neighbours in teams:
        offsets = rng.uniform(-1, 1, (n_robots, 2))
        ctl = VOMPCController(
            model,
            settings,
            leader,
            offset=offsets[0],
            index=0,
            neighbours=neighbours,
            neighbour_offsets=offsets[list(neighbours)] if neighbours else None,
            n_robots=n_robots,
        )
        times = settings.dt * np.arange(N + 1)
        positions = rng.uniform(-2, 2, (n_robots, 1, 2)) + 0.3 * times[None, :, None]
        velocities = np.broadcast_to([0.3, 0.0], positions.shape).copy()
        plan = rng.uniform(-2, 2, (N, 2))
        if label.startswith("neighbour sits"):
            j = neighbours[0]
            plan = positions[j, 1:] + offsets[0] - offsets[j]
        team = TeamPlan(positions, velocities, np.full(n_robots, 0.2))
        x0 = np.concatenate([positions[0, 0], velocities[0, 0]])
        stage = ctl.build_stage(x0, 0.0, None, team)
        q = stage.neighbour_targets  # (N, neighbours, 2): p_j(t_{k+1}) + d_i - d_j
        cost = w_f * float(np.sum((plan[:, None, :] - q) ** 2))
        predictions = positions[list(neighbours)] if neighbours else np.zeros((0, N + 1, 2))
        d_nb = offsets[list(neighbours)] if neighbours else np.zeros((0, 2))
        args = (plan.copy(), predictions.copy(), offsets[0].copy(), d_nb.copy(), w_f)
        shown = {"positions": plan, "offset": offsets[0], "neighbour_offsets": d_nb, "w_f": w_f}
        cases.append(_Case(label, args, cost, shown))
    return cases


def check_formation_term(student: Callable, *, seed: int = 0) -> CheckReport:
    r"""Check `student(positions, predictions, offset, neighbour_offsets, w_f) -> J_fo`.

    `positions (N, 2)` [m] are robot $i$'s planned $p_{i,1..N}$, `predictions (n, N + 1, 2)` the
    broadcast plans of its $n$ neighbours (row 0 at the current time, as in `TeamPlan`),
    `offset (2,)` its slot $d_i$ and `neighbour_offsets (n, 2)` the $d_j$. The answer [m^2,
    times `w_f`] is eq. (5)'s formation term as the toolkit states it,
    $J_{fo} = w_f \sum_{k=1}^{N} \sum_j \|p_{i,k} - \hat p_{j,k} - (d_i - d_j)\|^2$, with the
    prediction of the same instant $t + k\Delta t$. Oracle: the targets
    `StageData.neighbour_targets` of a controller's step (no neighbour, one, two, one far down
    the team, a plan exactly on its targets).
    """
    return _run("formation term", student, _formation_cases(np.random.default_rng(seed)))


# --------------------------------------------------------------------------------------
# notebook 5: one OCA row along the horizon


def _along_cases(rng: np.random.Generator) -> list[_Case]:
    model = make_model("asr")
    leader = make_leader("line", start=(0.0, 0.0), velocity=(0.3, 0.0))
    cases = []
    for angle in (0.0, 0.1):
        settings = MPCSettings(horizon=8, avoid_robots=False, passing_angle=angle)
        N, dt = settings.horizon, settings.dt
        ctl = VOMPCController(model, settings, leader, safety_radius=0.3, n_obstacles=2)
        # a guess along a gentle turn (the shape of a shifted plan)
        guess = np.zeros((N, model.nx))
        guess[:, 0] = 0.3 * dt * np.arange(N)
        guess[:, 2] = np.linspace(0.0, 0.4, N)
        guess[:, 3] = 0.3
        guess[:, 5] = 0.1
        guess[:, :2] += rng.normal(0.0, 0.05, (N, 2))
        # ahead on a collision course; overlapping (the fields are declared as arrays)
        obstacles = Obstacles(
            positions=np.array([[2.4, 0.2], [0.35, -0.1]]),
            velocities=np.array([[-0.25, 0.0], [0.0, 0.0]]),
            radii=np.array([0.35, 0.2]),
        )
        rows = ctl.oca_rows_along(guess, obstacles, None)
        for k in (0, 1, N // 2, N - 1):
            for m, label in ((0, "head-on obstacle"), (1, "overlapping obstacle at rest")):
                radius = float(rows["radius"][m])
                expected = (rows["normals"][k, m].copy(), float(rows["offsets"][k, m]))
                args = (
                    model,
                    guess[k].copy(),
                    k,
                    obstacles.positions[m].copy(),
                    obstacles.velocities[m].copy(),
                    radius,
                    settings,
                )
                shown = {"k": k, "x_k": guess[k], "p_obs": obstacles.positions[m], "radius": radius}
                name = f"{label}, k = {k}, passing_angle = {angle:g}"
                cases.append(_Case(name, args, expected, shown))
    return cases


def check_oca_row_along(student: Callable, *, seed: int = 0) -> CheckReport:
    r"""Check `student(model, x_k, k, p_obs, v_obs, radius, settings) -> (normal, offset)`.

    Row $[k, m]$ of a step: the OCA half-plane of eq. (13) built at the guessed state `x_k`
    of horizon step $k$ against obstacle $m$ predicted at constant velocity to
    $t + k\Delta t$ (`p_obs`, `v_obs` are its position and velocity at $t$), with combined
    `radius` [m], `settings.tau`, `settings.dt`, `settings.obstacle_responsibility`, and then
    turned counterclockwise by `settings.passing_angle` about its boundary point
    $v_A + \rho u$ (the toolkit's departure from eq. 13; 0 turns it off). Oracle:
    `VOMPCController.oca_rows_along` on a guess along a turn, steps $k = 0, 1, N/2, N-1$, an
    obstacle on a collision course and one overlapping, with and without the turn.
    """
    return _run("OCA row along the horizon", student, _along_cases(np.random.default_rng(seed)))
