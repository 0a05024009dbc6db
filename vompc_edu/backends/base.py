"""What every solver unit shares: `QPSolution`, the `QPSolver` base, `check_point`."""

from __future__ import annotations

import importlib.util
import math
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from vompc_edu.qp import (
    CondensedAssembler,
    QPStructure,
    QuadraticProgram,
    SparseAssembler,
    StageData,
    dense_violation,
)

FEASIBILITY_TOL = 1e-4
"""Largest accepted constraint violation of a returned point, relative to `1 + |rhs|`."""


class UnknownSolverError(ValueError):
    """A solver or backend name that is unknown or not installed; lists what is available."""


@dataclass
class QPSolution:
    """What a solver unit returns for one step (never raised, always reported)."""

    found: bool
    status: str
    """`"solved"`, or what went wrong: `"infeasible"`, `"max_iter"`, `"time_limit"`,
    `"non_finite_input"`, `"non_finite_output"`, `"infeasible_point"`, `"no_solution"`,
    `"error: ..."`."""
    solver: str
    backend: str
    form: str
    X: np.ndarray | None = None
    """`(N+1, nx)` predicted states including `x0`."""
    U: np.ndarray | None = None
    """`(N, nu)` planned inputs [N]."""
    s: np.ndarray | None = None
    """`(M,)` slack of each half-plane source [m/s]."""
    objective: float = math.nan
    solve_time: float = 0.0
    """Wall time of the solver call [s]."""
    assemble_time: float = 0.0
    """Wall time spent writing the QP (matrices or cvxpy Parameters) [s]."""
    iterations: int | None = None


def installed_module(module: str) -> bool:
    """Whether the Python module `module` can be imported (without importing it)."""
    return importlib.util.find_spec(module) is not None


def _smaller(a: float | None, b: float | None) -> float | None:
    """The smaller of two optional limits [s] (None: no limit)."""
    if a is None:
        return b
    if b is None:
        return a
    return min(a, b)


class QPSolver:
    """Base of a solver unit: holds the structure, the assembler and any warm-start state."""

    backend: ClassVar[str] = ""
    name: ClassVar[str] = ""
    form: ClassVar[str] = "sparse"
    module: ClassVar[str] = ""
    description: ClassVar[str] = ""

    def __init__(self, structure: QPStructure, time_limit: float | None = None) -> None:
        self.structure = structure
        self.time_limit = time_limit
        self.assembler = (
            CondensedAssembler(structure)
            if self.form == "condensed"
            else SparseAssembler(structure)
        )
        self.last_qp: QuadraticProgram | None = None
        self._deadline: float | None = None
        self.continued = False
        """Whether the current solve continues the last one's step (`solve`)."""

    def remaining(self) -> float | None:
        """Wall time [s] left of the current solve's limit (negative once past it), or None."""
        return None if self._deadline is None else self._deadline - time.perf_counter()

    def _start(self, budget: float | None) -> float | None:
        """Set the deadline of a solve starting now; return its limit [s] (None: none)."""
        limit = _smaller(self.time_limit, budget)
        self._deadline = None if limit is None else time.perf_counter() + limit
        return limit

    @classmethod
    def installed(cls) -> bool:
        """Whether the Python module this unit needs can be imported."""
        return installed_module(cls.module)

    def _result(self, status: str, **kw) -> QPSolution:
        return QPSolution(
            found=status == "solved",
            status=status,
            solver=self.name,
            backend=self.backend,
            form=self.form,
            **kw,
        )

    def solve(
        self, stage: StageData, budget: float | None = None, *, continued: bool = False
    ) -> QPSolution:
        """Assemble, check, solve, check; a failure is a status, not an exception.

        `budget` [s] is the wall time the caller can spare (the rest of a control step's
        limit); the solve is bounded by the smaller of it and `time_limit`. With nothing
        left the unit returns `"time_limit"` at once. `continued` says the stage is a later
        iteration of the step this unit solved last (the same rows, re-linearised): a unit
        may warm-start from that solve (DAQP does; a new step starts cold).
        """
        self.continued = continued
        t0 = time.perf_counter()
        limit = self._start(budget)
        if limit is not None and limit <= 0:
            return self._result("time_limit")
        qp = self._assemble(stage)
        self.last_qp = qp
        t1 = time.perf_counter()
        if not (qp.is_finite() and all(map(math.isfinite, stage.x0.tolist()))):
            return self._result("non_finite_input", assemble_time=t1 - t0)
        if self._deadline is not None and t1 >= self._deadline:
            return self._result("time_limit", assemble_time=t1 - t0)
        try:
            z, status, iterations = self._solve_qp(qp)
        except Exception as exc:  # a solver binding may raise anything
            return self._result(
                f"error: {type(exc).__name__}: {exc}".splitlines()[0][:200],
                assemble_time=t1 - t0,
                solve_time=time.perf_counter() - t1,
            )
        t2 = time.perf_counter()
        timing = {"assemble_time": t1 - t0, "solve_time": t2 - t1, "iterations": iterations}
        if self._deadline is not None and t2 > self._deadline and status == "solved":
            status = "time_limit"  # late: the caller has moved on to its fallbacks
        if status != "solved":
            return self._result(status, **timing)
        if z is None:
            return self._result("no_solution", **timing)
        if isinstance(self.assembler, CondensedAssembler) and qp.P is self.assembler._P:
            return self._checked_condensed(qp, z, stage, timing)
        status = check_point(qp, z)
        if status != "solved":
            return self._result(status, **timing)
        X, U, s = self.assembler.unpack(z, stage)
        return self._result("solved", X=X, U=U, s=s, objective=qp.objective(z), **timing)

    def _assemble(self, stage: StageData) -> QuadraticProgram:
        return self.assembler.assemble(stage)

    def _checked_condensed(self, qp: QuadraticProgram, z, stage: StageData, timing) -> QPSolution:
        """The solution `z` of the assembler's own condensed QP, checked.

        `check_point`, the objective and the plan's states from the blocks, in one compiled
        call (`CondensedAssembler.check_unpack`).
        """
        z = np.ascontiguousarray(z, dtype=np.float64)
        if z.shape != (qp.n,):
            return self._result("non_finite_output", **timing)
        assert isinstance(self.assembler, CondensedAssembler), "called for a condensed unit only"
        objective, worst, scale, finite, X, U, s = self.assembler.check_unpack(qp, z, stage)
        if not finite:
            return self._result("non_finite_output", **timing)
        if worst > FEASIBILITY_TOL * (1.0 + scale):
            return self._result("infeasible_point", **timing)
        return self._result("solved", X=X, U=U, s=s, objective=objective, **timing)

    def _solve_qp(self, qp: QuadraticProgram) -> tuple[np.ndarray | None, str, int | None]:
        raise NotImplementedError


def check_point(qp: QuadraticProgram, z: np.ndarray) -> str:
    """`"solved"` if `z` is finite and feasible within `FEASIBILITY_TOL`, else why not."""
    z = np.asarray(z, dtype=float)
    if qp.form == "condensed" and qp.A is None and z.shape == (qp.n,):
        worst, scale, finite = dense_violation(qp.G, qp.h, qp.lb, qp.ub, z)
        if not finite:
            return "non_finite_output"
        return "infeasible_point" if worst > FEASIBILITY_TOL * (1.0 + scale) else "solved"
    if z.shape != (qp.n,) or not np.all(np.isfinite(z)):
        return "non_finite_output"
    res = qp.residuals(z)
    scale = 1.0 + max(
        float(np.max(np.abs(qp.b))) if qp.b is not None and qp.b.size else 0.0,
        float(np.max(np.abs(qp.h))) if qp.h is not None and qp.h.size else 0.0,
    )
    if max(res.values()) > FEASIBILITY_TOL * scale:
        return "infeasible_point"
    return "solved"


# ----------------------------------------------------------------------------- direct
