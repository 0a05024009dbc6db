"""Solver registry: one small unit per (backend, solver), chosen by lower-case name.

Three backends solve the same QP (`vompc_edu.qp`):

* `"direct"`: the matrices assembled by hand, handed to the solver's own Python API with
  a persistent workspace (DAQP on the condensed form; OSQP and PIQP on the sparse form,
  updated in place). The default, and the fast path.
* `"qpsolvers"`: the same matrices through `qpsolvers.solve_problem`, so any installed
  qpsolvers solver can be tried (dense solvers get the condensed form, sparse ones the
  sparse form).
* `"cvxpy"`: the `CvxpyFormulation`, solved by cvxpy calling the named solver.

Every unit returns a `QPSolution` and never raises for a numerical failure: it reports a
status. A unit's `time_limit` (and the `budget` a caller passes to `solve`, whichever is
smaller) bounds the wall time of assembly and solve together: DAQP and OSQP get what
remains as their own time limit, PIQP (which has none) an iteration limit from its measured
cost per iteration, and a unit that finishes after its limit reports `"time_limit"` and
discards the point (docs/robustness.md states what each solver guarantees). Inputs are
checked finite before a solve; the answer is checked finite and feasible within
`FEASIBILITY_TOL` after it. On the direct backend `"auto"` is DAQP on the condensed form
(the OCA rows as DAQP's weighted soft rows) for short horizons and PIQP on the sparse form
for long ones (`AUTO_DENSE_INPUTS`); on qpsolvers it is PIQP, on cvxpy Clarabel.

One file per unit: `base` (`QPSolution`, `QPSolver`, `check_point`), `daqp`, `osqp`,
`piqp`, `qpsolvers_unit`, `cvxpy_unit`, and `kernels` (every numba kernel of the package,
in one file so that numba's cache sees an edit to any of them); this module is the registry.
"""

from __future__ import annotations

from vompc_edu.backends.base import (
    FEASIBILITY_TOL,
    QPSolution,
    QPSolver,
    UnknownSolverError,
    check_point,
    installed_module,
)
from vompc_edu.backends.cvxpy_unit import CVXPY_NAMES, CvxpyUnit, cvxpy_unit_type
from vompc_edu.backends.daqp import SCREEN_MARGIN, WORKING_CHUNK, DaqpDirect
from vompc_edu.backends.osqp import OsqpDirect
from vompc_edu.backends.piqp import PiqpDirect
from vompc_edu.backends.qpsolvers_unit import QpsolversUnit, qpsolvers_unit_type
from vompc_edu.qp import QPStructure

__all__ = [
    "AUTO_DENSE_INPUTS",
    "FEASIBILITY_TOL",
    "SCREEN_MARGIN",
    "WORKING_CHUNK",
    "CvxpyUnit",
    "DaqpDirect",
    "OsqpDirect",
    "PiqpDirect",
    "QPSolution",
    "QPSolver",
    "QpsolversUnit",
    "UnknownSolverError",
    "available_solvers",
    "check_point",
    "make_solver",
    "resolve_solver",
    "solver_table",
]

_DIRECT: dict[str, type[QPSolver]] = {u.name: u for u in (DaqpDirect, OsqpDirect, PiqpDirect)}

AUTO_DENSE_INPUTS = 90
"""`"auto"` on the direct backend takes DAQP on the condensed form while the
horizon has at most this many input variables `N nu` (its cost grows with their cube),
PIQP on the sparse form beyond. Measured on scenario 2 (ASR, 3 inputs): DAQP's median step
is the faster at N = 30 (1.7 against 2.2 ms), PIQP's at N = 40 (2.8 against 3.2 ms)."""


def available_solvers(backend: str = "direct") -> tuple[str, ...]:
    """Installed solver names on a backend, sorted."""
    if backend == "direct":
        return tuple(sorted(n for n, u in _DIRECT.items() if u.installed()))
    if backend == "qpsolvers":
        if not installed_module("qpsolvers"):
            return ()
        import qpsolvers

        return tuple(sorted(qpsolvers.available_solvers))
    if backend == "cvxpy":
        if not installed_module("cvxpy"):
            return ()
        import cvxpy as cp

        installed = set(cp.installed_solvers())
        return tuple(sorted(n for n, c in CVXPY_NAMES.items() if c in installed))
    raise UnknownSolverError(f"unknown backend {backend!r} (known: direct, qpsolvers, cvxpy)")


def solver_table() -> list[dict[str, str]]:
    """One row per installed (backend, solver) with its QP form, for `vompc solvers`."""
    rows = []
    for backend in ("direct", "qpsolvers", "cvxpy"):
        for name in available_solvers(backend):
            unit = _unit(backend, name)
            rows.append(
                {
                    "backend": backend,
                    "solver": name,
                    "form": unit.form,
                    "description": unit.description,
                }
            )
    return rows


def resolve_solver(backend: str, solver: str, structure: QPStructure) -> str:
    """The concrete solver name for `solver` (which may be `"auto"`), or UnknownSolverError."""
    names = available_solvers(backend)
    if solver == "auto":
        small = structure.n_inputs <= AUTO_DENSE_INPUTS
        preferred = {
            "direct": ("daqp", "piqp", "osqp") if small else ("piqp", "daqp", "osqp"),
            "qpsolvers": ("piqp", "clarabel", "osqp"),
            "cvxpy": ("clarabel", "piqp", "osqp"),
        }[backend]
        for name in preferred:
            if name in names:
                return name
        if names:
            return names[0]
        raise UnknownSolverError(f"no solver is installed for backend {backend!r}")
    if solver not in names:
        shown = ", ".join(names) if names else "none"
        raise UnknownSolverError(
            f"unknown or missing solver {solver!r} for backend {backend!r} (available: {shown})"
        )
    return solver


def _unit(backend: str, name: str) -> type[QPSolver]:
    if backend == "direct":
        return _DIRECT[name]
    if backend == "qpsolvers":
        return qpsolvers_unit_type(name)
    return cvxpy_unit_type(name)


def make_solver(
    backend: str, solver: str, structure: QPStructure, time_limit: float | None = None
) -> QPSolver:
    """A stateful solver unit for one controller (holds workspaces and warm starts)."""
    name = resolve_solver(backend, solver, structure)
    return _unit(backend, name)(structure, time_limit)
