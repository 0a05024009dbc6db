"""DAQP on the condensed form, the OCA rows as soft constraints (`DaqpDirect`)."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from vompc_edu.backends.base import QPSolver
from vompc_edu.backends.kernels import (
    DAQP_SOFT,
    fill_working,
    join_violated,
    screen_rows,
    store_sense,
    strictly_inside,
)
from vompc_edu.qp import CondensedAssembler, QPStructure, QuadraticProgram, StageData

DAQP_STATUS = {
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "max_iter",
    -5: "nonconvex",
    -6: "overdetermined_initial_set",
    -7: "time_limit",
}
"""DAQP's exit flags of a failed solve and the unit status each is reported as."""


def daqp_sense(lam: np.ndarray, base: np.ndarray) -> np.ndarray:
    """DAQP's warm-start flags: `base` (e.g. soft rows) plus active (1) and lower (+2).

    The numpy form of `store_sense` (its test oracle).
    """
    sense = base.copy()
    sense[lam > 0] |= 1
    sense[lam < 0] |= 3
    return sense


def screen_rows_numpy(res, sense_all, nU, margin) -> np.ndarray:
    """The numpy form of `screen_rows` (its test oracle): the first working set."""
    return (res > -margin) | ((sense_all[nU:] & 1) != 0)


def join_violated_numpy(res, working) -> int:
    """The numpy form of `join_violated` (its test oracle)."""
    joined = (res > 0.0) & ~working
    working |= joined
    return int(joined.sum())


SCREEN_MARGIN = 0.3
"""A soft row joins DAQP's first working set when its residual `G_r U - h_r` at the
stage's linearisation inputs (else the last solution) is above `-SCREEN_MARGIN` [m/s]
(or it was active last time); only the cost of the solve
depends on it, never the answer (`DaqpDirect`)."""

WORKING_CHUNK = 8
"""DAQP models are kept for working sets in multiples of this many rows (the rest padding)."""


class DaqpDirect(QPSolver):
    r"""DAQP (dual active set) on the condensed form, the OCA rows as soft constraints.

    The condensed QP has one slack per OCA row; a dense solver would pay for each as a
    variable. DAQP instead takes a row as *soft*: it solves
    $\min \tfrac12 U^T H U + f^T U + \sum_r (w_r s_r + s_r^2 / (2 \rho_r))$ subject to
    $G_r U \le h_r + s_r$, $s_r \ge 0$ in its dual, with one weight pair per row in the
    units of the original problem. With $w_r$ the L1 slack weight and $\rho_r = 1/\sigma$
    ($\sigma$ the quadratic slack weight) that is exactly the slack penalty of the QP, so
    the optimum is the same and the slack is the row's violation,
    $s_r = \max(0, G_r U - h_r)$. With one slack shared per source (`slack_per_row=False`)
    the rows are coupled through their slack and the full condensed QP is solved instead.

    DAQP's cost grows with every row it is given (each is multiplied by the inverse
    Cholesky factor of $H$ when the data change), while few rows bind. So the unit solves
    over a *working set* $W$ of rows: those active at the last solution or within
    `SCREEN_MARGIN` of binding there. Dropping soft rows only removes non-negative
    penalty terms, so the working-set problem's optimum $U_W$ lower-bounds the QP's
    objective; if $U_W$ also satisfies every row outside $W$, their slack and penalty are
    0 there and $U_W$ is the QP's optimum. Otherwise the violated rows join $W$ and the
    problem is solved again (finitely often: $W$ only grows). The rows outside $W$ are
    never formed on the inputs: their residuals come from the predicted states,
    $G_{k} x_{k+1} - h_k$ (`CondensedAssembler.row_residuals`). DAQP models persist per
    working-set size (in multiples of `WORKING_CHUNK`); a later round whose working set
    fits the same model updates only the rows, keeping DAQP's factor of $H$ (with 60
    inputs and 48 rows, the factorisation is 35 of an update's 63 us). The first solve
    of a step starts cold; a later iteration of the same step
    (`solve(..., continued=True)`) and every later round start from the last active set.

    Before DAQP, when the reference point holds every bound and row and there is no
    active set to continue from, the unit tries the unconstrained optimum
    $u^* = -H^{-1} f$ (LAPACK's Cholesky): if it too holds every bound and row, it is the
    QP's optimum with zero slack (`_unconstrained`), and DAQP's factorisation and row
    transformation are skipped (`daqp.Model.update` does not test this itself).
    """

    backend, name, form, module = "direct", "daqp", "condensed", "daqp"
    assembler: CondensedAssembler  # form "condensed": `QPSolver.__init__` made this one
    description = "dual active set, dense; condensed form; OCA rows as weighted soft rows"
    no_limit: ClassVar[float] = 0.0
    """DAQP's own default `time_limit` [s], meaning none."""

    def __init__(self, structure: QPStructure, time_limit: float | None = None) -> None:
        super().__init__(structure, time_limit)
        self._model = None
        """The DAQP model of the last solve (one per working-set size in `_models`)."""
        self._models: dict[int, list] = {}
        self._model_limit = self.no_limit
        self._sense: np.ndarray | None = None
        """Warm start of every bound and row (the QP's row order), from the last solve."""
        self._x: np.ndarray | None = None
        self._reference: np.ndarray | None = None
        self._last_qp: QuadraticProgram | None = None
        self._own_rows: tuple | None = None
        """`_rows` of this unit's own assemblies (its buffers and their methods)."""
        self.screen_margin = SCREEN_MARGIN
        self.last_rounds = 0
        """Working-set solves of the last solve (1: the first working set held; 0: the
        unconstrained optimum held every bound and row, DAQP was not called)."""
        self.last_working = 0
        """Rows in the last working set."""
        self.last_factorisations = 0
        """Rounds of the last solve whose DAQP model factorised H (a later round whose
        working set fits the same model keeps its factor)."""

    @property
    def last_qp(self) -> QuadraticProgram | None:
        """The last QP assembled, its OCA rows formed (on first reading) if left for later."""
        if self._last_qp is not None and self._last_qp.P is self.assembler._P:
            self.assembler.fill_rows()
        return self._last_qp

    @last_qp.setter
    def last_qp(self, qp: QuadraticProgram | None) -> None:
        self._last_qp = qp

    def _assemble(self, stage: StageData) -> QuadraticProgram:
        # the working-set solve forms only the rows it needs, screened at the stage's
        # linearisation inputs (else at the last solution)
        g = stage.guess_inputs
        self._reference = None if g is None else np.ascontiguousarray(g, dtype=float).reshape(-1)
        return self.assembler.assemble(stage, rows=not self.structure.slack_per_row)

    def _options(self) -> dict | None:
        """DAQP's settings for the next call: what remains of the limit, or None if nothing."""
        left = self.remaining()
        if left is None:
            return {}
        return {"time_limit": left} if left > 0 else None

    def _model_for(self, size: int) -> list:
        """`[model, A, bupper, blower, sense, time limit]` with `size` row slots (made once)."""
        entry = self._models.get(size)
        if entry is None:
            import daqp

            st = self.structure
            nU = st.n_inputs
            m = nU + size
            A = np.zeros((size, nU))
            A[:, 0] = 1.0
            bu = np.full(m, 1e30)
            bl = np.full(m, -1e30)
            sense = np.zeros(m, dtype=np.int32)
            sense[nU:] = DAQP_SOFT  # DAQP sizes its soft-row workspace at setup
            model = daqp.Model()
            model.setup(np.eye(nU), np.zeros(nU), A, bu, bl, sense)
            rho = np.zeros(m)
            rho[nU:] = 1.0 / max(st.weights.slack_quadratic, 1e-12)
            w = np.zeros(m)
            w[nU:] = st.weights.slack
            model.soft_weights(rho_l=rho, rho_u=rho, w_l=w, w_u=w)
            entry = [model, A, bu, bl, sense, self.no_limit]
            self._models[size] = entry
        return entry

    def _rows(self, qp):
        """`(H, f, bupper, blower, residuals(U, out), rows(idx, A_out, b_out))` of `qp`."""
        st = self.structure
        nU = st.n_inputs
        asm = self.assembler
        if qp.P is asm._P:  # this unit's own assembly: its buffers, rows formed on demand
            if asm.rows_pending:
                if self._own_rows is None:  # the same buffers and methods at every step
                    H, f, _A, bupper, blower = asm.soft
                    self._own_rows = (H, f, bupper, blower, asm.row_residuals, asm.rows_of)
                return self._own_rows
            H, f, _A, bupper, blower = asm.soft
            A, h = _A, bupper[nU:]
        else:
            H = np.ascontiguousarray(qp.P[:nU, :nU])
            f = np.ascontiguousarray(qp.q[:nU])
            A = np.ascontiguousarray(qp.G[:, :nU])
            h = np.asarray(qp.h, dtype=float)
            bupper = np.concatenate([qp.ub[:nU], h])
            blower = np.concatenate([qp.lb[:nU], np.full(h.size, -1e30)])

        def residuals(U, out):
            np.subtract(A @ U, h, out=out)

        def rows(idx, A_out, b_out):
            A_out[:] = A[idx]
            b_out[:] = h[idx]

        return H, f, bupper, blower, residuals, rows

    def _solve_qp(self, qp):
        st = self.structure
        opts = self._options()
        if opts is None:  # nothing left of the limit
            return None, "time_limit", 0
        if not st.slack_per_row or qp.h.size == 0:
            if qp.P is self.assembler._P:
                self.assembler.fill_rows()  # the full QP is read: P, and the rows if any
            return self._solve_full(qp, opts)
        nU = st.n_inputs
        m = qp.h.size
        H, f, bupper, blower, residuals, rows = self._rows(qp)
        starts_cold = not self.continued
        if self._sense is None or self._sense.size != nU + m:
            self._sense = np.zeros(nU + m, dtype=np.int32)
            starts_cold = True
        elif starts_cold:
            # a new step starts cold: starting from the guess's active set (the bounds it
            # holds, the rows binding there) cost DAQP 14 % more time on the recorded steps,
            # as DAQP adds a warm set's constraints one at a time; a later iteration of the
            # same step starts from the last solve's active set (docs/benchmarks.md)
            self._sense[:] = 0
        x_ref = self._reference
        if x_ref is None or x_ref.size != nU:
            x_ref = self._x if self._x is not None else np.zeros(nU)
        res = np.empty(m)
        residuals(x_ref, res)
        working = np.empty(m, dtype=np.bool_)
        violated = screen_rows(res, self._sense, nU, self.screen_margin, working)
        # a reference point inside every bound and row, with no active set to continue
        # from, is the common case of a closed loop away from obstacles (79 % of scenario
        # 2's solves end after one DAQP iteration): try the unconstrained optimum first
        no_active = starts_cold or not self._sense.any()
        if not violated and no_active and strictly_inside(x_ref, bupper, blower):
            x = self._unconstrained(H, f, bupper, blower, residuals, res)
            if x is not None:
                self._x = x  # dpotrs's own array, not kept elsewhere
                self.last_rounds = self.last_working = self.last_factorisations = 0
                z = np.zeros(qp.n)
                z[:nU] = x
                return z, "solved", 0
        rounds = total_iterations = 0
        cold = False  # whether a warm start DAQP rejected was retried cold
        factored = None  # the model entry holding this solve's H and f
        factorisations = 0
        while True:
            rounds += 1
            idx = working.nonzero()[0]
            n_w = idx.size
            if factored is not None and n_w <= factored[1].shape[0]:  # its row slots
                entry = factored  # the joined rows fit: keep its factor of H
            else:
                entry = self._model_for(-(-max(n_w, 1) // WORKING_CHUNK) * WORKING_CHUNK)
            model, Aw, bu, bl, sense = entry[:5]
            rows(idx, Aw[:n_w], bu[nU : nU + n_w])
            fill_working(bupper, blower, self._sense, idx, Aw, bu, bl, sense)
            if entry is factored:
                # rows joined within the model's slots: its factor of H and its f hold,
                # only the rows are transformed again (DAQP's Cholesky of H is most of
                # an update)
                model.update(A=Aw, bupper=bu, blower=bl, sense=sense)
            else:
                model.update(H=H, f=f, A=Aw, bupper=bu, blower=bl, sense=sense)
                factored = entry
                factorisations += 1
            self._model = model
            if rounds > 1:
                opts = self._options()
                if opts is None:
                    self._sense[:] = 0
                    return None, "time_limit", total_iterations
            limit = opts.get("time_limit", self.no_limit)
            if limit != entry[5]:
                model.settings = {"time_limit": limit}
                entry[5] = limit
            self._model_limit = limit
            x, _fval, exitflag, info = model.solve()
            iterations = info.get("iterations") if isinstance(info, dict) else None
            total_iterations += iterations or 0
            if exitflag not in (1, 2) and not cold and self._sense.any():
                # a warm start DAQP rejects (e.g. an overdetermined initial set): once cold
                self._sense[:] = 0
                cold = True
                continue
            if exitflag not in (1, 2):
                self._sense[:] = 0
                self._x = None
                return None, DAQP_STATUS.get(exitflag, f"exitflag {exitflag}"), total_iterations
            x = np.asarray(x, dtype=float)
            residuals(x, res)
            lam = info.get("lam") if isinstance(info, dict) else None
            # the working set's optimum is the QP's when no row outside it is violated
            if not join_violated(res, working):
                break
            if lam is not None:  # the next round starts from this round's active set
                store_sense(self._sense, idx, np.asarray(lam, dtype=float), nU)
        if lam is None:
            self._sense[:] = 0
        else:
            store_sense(self._sense, idx, np.asarray(lam, dtype=float), nU)
        self._x = x.copy()
        self.last_rounds, self.last_working = rounds, int(n_w)
        self.last_factorisations = factorisations
        z = np.empty(qp.n)
        z[:nU] = x
        np.maximum(res, 0.0, out=z[nU:])
        return z, "solved", total_iterations

    def _unconstrained(self, H, f, bupper, blower, residuals, res) -> np.ndarray | None:
        r"""$u^* = -H^{-1} f$ if it holds every bound and row, else None.

        A soft row's penalty is zero where the row holds and never negative, so an
        unconstrained minimiser of the smooth part that holds every bound and row is the
        QP's optimum, with zero slack.
        """
        from scipy.linalg.lapack import dpotrf, dpotrs

        factor, info = dpotrf(H, lower=0, clean=0, overwrite_a=0)
        if info != 0:
            return None
        x, info = dpotrs(factor, f)
        if info != 0:
            return None
        np.negative(x, out=x)
        if not strictly_inside(x, bupper, blower):  # the first x.size entries: the inputs'
            return None
        residuals(x, res)
        if not res.max(initial=-np.inf) <= 0.0:
            return None
        return x

    def _solve_full(self, qp, opts: dict):
        import daqp

        bupper = np.concatenate([qp.ub, qp.h])
        blower = np.concatenate([qp.lb, np.full(qp.h.size, -1e30)])
        bupper[~np.isfinite(bupper)] = 1e30
        sense = np.zeros(bupper.size, dtype=np.int32)
        x, _fval, exitflag, info = daqp.solve(qp.P, qp.q, qp.G, bupper, blower, sense, **opts)
        iterations = info.get("iterations") if isinstance(info, dict) else None
        if exitflag in (1, 2):
            return x, "solved", iterations
        return None, DAQP_STATUS.get(exitflag, f"exitflag {exitflag}"), iterations
