r"""The QP of eq. (14) as data: its structure, one step's stage numbers, and the matrices.

`QPStructure` fixes the sizes and weights, `StageData` holds one control step's linearised
dynamics, outputs, references and rows, and `QuadraticProgram` the matrices
$\tfrac12 z^T P z + q^T z$ s.t. $G z \le h$, $A z = b$, $lb \le z \le ub$ (qpsolvers' convention)
that an assembler writes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from vompc_edu.qp.kernels import targets_kernel
from vompc_edu.settings import CostWeights

__all__ = [
    "OUTPUTS",
    "QPStructure",
    "QuadraticProgram",
    "StageData",
    "TrackingTargets",
    "sum_is_finite",
]

OUTPUTS = 4
"""Rows of the output map: world position (2) and world-frame velocity (2)."""


@dataclass(frozen=True)
class QPStructure:
    """The fixed shape of one robot's QP: what stays the same from step to step.

    Changing any field means building a new problem; everything else is a value.
    """

    horizon: int
    nx: int
    nu: int
    slots: int
    """`M`: half-plane sources (obstacles and robots) with a row at every step."""
    neighbours: int
    """Number of formation neighbours `j` with `a_ij = 1` (eq. 5)."""
    weights: CostWeights
    input_bound: np.ndarray
    """`(nu,)` symmetric bound `|tau_i| <= input_bound_i` [N]."""
    regularisation: np.ndarray
    """`(nx,)` diagonal weights of states without a reference (times `weights.regularisation`)."""
    slack_per_row: bool = False
    """One slack per OCA row (`N M` slacks) instead of one per source shared over the horizon."""

    def __post_init__(self) -> None:
        for name in ("horizon", "nx", "nu"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        for name in ("slots", "neighbours"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)!r}")
        bound = np.asarray(self.input_bound, dtype=float).reshape(-1)
        reg = np.asarray(self.regularisation, dtype=float).reshape(-1)
        if bound.shape != (self.nu,) or not np.all(np.isfinite(bound)) or np.any(bound <= 0):
            raise ValueError(f"input_bound must be {self.nu} positive finite numbers")
        if reg.shape != (self.nx,) or not np.all(np.isfinite(reg)) or np.any(reg < 0):
            raise ValueError(f"regularisation must be {self.nx} non-negative finite numbers")
        bound.setflags(write=False)
        reg.setflags(write=False)
        object.__setattr__(self, "input_bound", bound)
        object.__setattr__(self, "regularisation", reg)

    def __hash__(self) -> int:
        return hash(
            (
                self.horizon,
                self.nx,
                self.nu,
                self.slots,
                self.neighbours,
                self.slack_per_row,
                self.weights,
                self.input_bound.tobytes(),
                self.regularisation.tobytes(),
            )
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, QPStructure) and hash(self) == hash(other)

    @property
    def n_states(self) -> int:
        """Number of state unknowns `N nx` in the sparse form."""
        return self.horizon * self.nx

    @property
    def n_slack(self) -> int:
        """Number of slack unknowns: `M`, or `N M` with `slack_per_row`."""
        return self.horizon * self.slots if self.slack_per_row else self.slots

    def slack_columns(self) -> np.ndarray:
        """`(N M,)` slack index of each OCA row (row `k M + m`)."""
        if self.slack_per_row:
            return np.arange(self.horizon * self.slots)
        return np.tile(np.arange(self.slots), self.horizon)

    @property
    def n_inputs(self) -> int:
        """Number of input unknowns `N nu`."""
        return self.horizon * self.nu

    def stage_weights(self) -> np.ndarray:
        """`(N, 4)` weights of the position and velocity tracking rows (terminal at `k = N`)."""
        w = self.weights
        rows = np.empty((self.horizon, OUTPUTS))
        rows[:, :2] = w.position
        rows[:, 2:] = w.velocity
        rows[-1] *= w.terminal
        return rows


@dataclass
class StageData:
    """The numbers of one control step, shared by the three QP forms.

    Index `k = 0..N-1` of every array refers to the transition from `x_k` to `x_{k+1}`:
    the dynamics, and the cost and OCA rows on `x_{k+1}` (the state being chosen).
    """

    x0: np.ndarray
    """`(nx,)` measured state `x_i(t_k)` (eq. 9, initial condition)."""
    A: np.ndarray
    """`(N, nx, nx)` linearised dynamics, eq. (7): `x_{k+1} = A_k x_k + B_k tau_k + c_k`."""
    B: np.ndarray
    """`(N, nx, nu)`."""
    c: np.ndarray
    """`(N, nx)`."""
    C: np.ndarray
    """`(N, 4, nx)` output map: position and world velocity of `x_{k+1}` ~ `C_k x_{k+1} + e_k`."""
    e: np.ndarray
    """`(N, 4)`."""
    reference: np.ndarray
    """`(N, 4)` tracking target of the outputs: the formation slot `p_r + d_i` [m] and the
    leader's velocity `v_r` [m/s] at `t_{k+1}` (eq. 6)."""
    neighbour_targets: np.ndarray
    """`(N, neighbours, 2)` targets of the formation term (eq. 5): `p_j + d_i - d_j` [m],
    from neighbour `j`'s broadcast prediction."""
    G: np.ndarray
    """`(N, M, nx)` OCA rows on `x_{k+1}` (eq. 13 linearised); inert slots are zero rows."""
    h: np.ndarray
    """`(N, M)`; inert slots hold 1."""
    guess_inputs: np.ndarray | None = None
    """`(N, nu)` the inputs the stage was linearised at, if known: where a working-set
    solver (`DaqpDirect`) looks for the rows near binding; never part of the QP."""

    def check_finite(self) -> None:
        """Raise ValueError naming the first array with a NaN or inf."""
        for name in ("x0", "A", "B", "c", "C", "e", "reference", "neighbour_targets", "G", "h"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"stage data {name} is not finite")

    def copy(self) -> StageData:
        """Deep copy (the controller reuses its buffers)."""
        copied: dict[str, Any] = {
            k: None if v is None else np.array(v, copy=True) for k, v in self.__dict__.items()
        }
        return StageData(**copied)


class TrackingTargets:
    """Collapse tracking and formation terms into one weighted target per output row.

    `w_p |p - r|^2 + w_f sum_j |p - q_j|^2 = W |p - t|^2 + const` with `W = w_p + w_f n`
    and `t = (w_p r + w_f sum_j q_j) / W`; the weights depend only on the structure, so
    they are computed once.
    """

    def __init__(self, structure: QPStructure) -> None:
        self.weights = structure.stage_weights()
        self.n = structure.neighbours
        self.w_f = structure.weights.formation if self.n else 0.0
        if self.w_f > 0:
            self.w_p = self.weights[:, 0].copy()
            total = self.w_p + self.w_f * self.n
            self.share_r = (self.w_p / total)[:, None]
            self.share_q = (self.w_f / total)[:, None]
            self.total = total
            self.weights[:, :2] = total[:, None]
        self.weights.setflags(write=False)

    def __call__(self, stage: StageData) -> tuple[np.ndarray, np.ndarray, float]:
        """`(W (N,4), t (N,4), const)` for one step (`t` is a buffer of this object)."""
        if self.w_f <= 0:
            return self.weights, stage.reference, 0.0
        if not hasattr(self, "_target"):
            self._target = np.empty_like(stage.reference)
        const = targets_kernel(
            stage.reference,
            stage.neighbour_targets,
            self.share_r[:, 0],
            self.share_q[:, 0],
            self.w_p,
            self.total,
            self.w_f,
            self._target,
        )
        return self.weights, self._target, const

    def numpy(self, stage: StageData) -> tuple[np.ndarray, np.ndarray, float]:
        """`__call__` in numpy: the oracle of its compiled form."""
        if self.w_f <= 0:
            return self.weights, stage.reference, 0.0
        ref = stage.reference
        q = stage.neighbour_targets
        target = ref.copy()
        target[:, :2] = self.share_r * ref[:, :2] + self.share_q * q.sum(axis=1)
        const = float(
            self.w_p @ np.einsum("ki,ki->k", ref[:, :2], ref[:, :2])
            + self.w_f * np.vdot(q, q)
            - self.total @ np.einsum("ki,ki->k", target[:, :2], target[:, :2])
        )
        return self.weights, target, const


def sum_is_finite(*arrays) -> bool:
    """One cheap test for NaN or inf in several arrays: their sums (a NaN propagates)."""
    total = 0.0
    for a in arrays:
        if a is not None:
            total += float(np.sum(a.data if sp.issparse(a) else a))
    return bool(np.isfinite(total))


@dataclass
class QuadraticProgram:
    """`min 1/2 z'Pz + q'z + constant  s.t.  G z <= h,  A z = b,  lb <= z <= ub`.

    Like qpsolvers' `Problem`, with the variable layout kept so a solution can be read
    back. Matrices of the sparse form are scipy CSC; of the condensed form dense arrays.
    An assembler reuses its buffers: call `copy()` to keep a QP beyond the next step.
    """

    P: np.ndarray | sp.csc_matrix
    q: np.ndarray
    G: np.ndarray | sp.csc_matrix | None
    h: np.ndarray | None
    A: np.ndarray | sp.csc_matrix | None
    b: np.ndarray | None
    lb: np.ndarray
    ub: np.ndarray
    constant: float = 0.0
    form: str = "sparse"
    layout: dict[str, slice] = field(default_factory=dict)
    finite: bool | None = None
    """Whether every entry is finite, when the assembler already knows (else tested)."""

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.q.shape[0])

    def objective(self, z: np.ndarray) -> float:
        """Cost at `z`, including the constant (equal to the cvxpy objective value)."""
        z = np.asarray(z, dtype=float)
        return float(0.5 * z @ (self.P @ z) + self.q @ z + self.constant)

    def residuals(self, z: np.ndarray) -> dict[str, float]:
        """Largest violation of each constraint group at `z` (0 when satisfied)."""
        z = np.asarray(z, dtype=float)
        out = {"equality": 0.0, "inequality": 0.0, "bounds": 0.0}
        if self.A is not None and self.b is not None and self.b.size:
            out["equality"] = float(np.max(np.abs(self.A @ z - self.b)))
        if self.G is not None and self.h is not None and self.h.size:
            out["inequality"] = float(max(0.0, np.max(self.G @ z - self.h)))
        out["bounds"] = float(max(0.0, np.max(self.lb - z), np.max(z - self.ub)))
        return out

    def is_finite(self) -> bool:
        """True when no matrix or vector holds a NaN or inf (bounds may be infinite).

        Tested on sums, which a NaN or inf entry makes non-finite; finite entries above
        about 1e307 could overflow a sum and be reported too, which no QP here contains.
        """
        if self.finite is not None:
            return self.finite
        if not sum_is_finite(self.P, self.q, self.G, self.h, self.A, self.b):
            return False
        return not (np.isnan(self.lb.sum()) or np.isnan(self.ub.sum()))

    def copy(self) -> QuadraticProgram:
        """Deep copy, independent of the assembler's buffers."""

        def cp_(m):
            return None if m is None else m.copy()

        return QuadraticProgram(
            cp_(self.P),
            self.q.copy(),
            cp_(self.G),
            cp_(self.h),
            cp_(self.A),
            cp_(self.b),
            self.lb.copy(),
            self.ub.copy(),
            self.constant,
            self.form,
            dict(self.layout),
        )

    def to_qpsolvers(self):
        """The same problem as a `qpsolvers.Problem` (dense or sparse as stored)."""
        import qpsolvers

        return qpsolvers.Problem(self.P, self.q, self.G, self.h, self.A, self.b, self.lb, self.ub)
