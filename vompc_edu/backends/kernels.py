"""The compiled (numba) kernels of the solver units, all in this one file.

numba's on-disk cache notices edits only to the file a compiled function lives in, and a
compiled function calls only compiled functions of its own file.
"""

from __future__ import annotations

from numba import njit

DAQP_SOFT = 8
"""DAQP's `sense` bit of a soft constraint."""


@njit(cache=True)
def fill_working(bupper, blower, sense_all, idx, Aw, bu, bl, sense) -> None:
    """DAQP's bounds and warm start of the working set `idx`.

    Its rows are already in `Aw[:len(idx)]`, `bu[nU:nU+len(idx)]`; the other slots are
    padded with a row that never binds (bounds +-1e30).
    """
    nU = Aw.shape[1]
    for i in range(nU):
        bu[i] = bupper[i]
        bl[i] = blower[i]
        sense[i] = sense_all[i]
    for j in range(Aw.shape[0]):
        if j < idx.shape[0]:
            bl[nU + j] = -1e30
            sense[nU + j] = sense_all[nU + idx[j]] | DAQP_SOFT
        else:
            for i in range(nU):
                Aw[j, i] = 0.0
            Aw[j, 0] = 1.0
            bu[nU + j] = 1e30
            bl[nU + j] = -1e30
            sense[nU + j] = DAQP_SOFT


@njit(cache=True)
def store_sense(sense_all, idx, lam, nU) -> None:
    """Every bound's and row's warm start from the working set's multipliers `lam`.

    Active (1) where `lam > 0`, active at the lower bound (3) where `lam < 0`, rows
    outside the working set inactive.
    """
    for i in range(sense_all.shape[0]):
        sense_all[i] = 0
    for j in range(nU + idx.shape[0]):
        i = j if j < nU else nU + idx[j - nU]
        if lam[j] > 0:
            sense_all[i] = 1
        elif lam[j] < 0:
            sense_all[i] = 3


@njit(cache=True)
def screen_rows(res, sense_all, nU, margin, working) -> int:
    """The first working set of the rows with residuals `res` at the reference point.

    A row joins `working` when it is within `margin` of binding (`res > -margin`) or
    starts active in the warm start `sense_all` (bit 1). Returns how many rows the
    reference point violates (`res > 0`).
    """
    violated = 0
    for r in range(res.shape[0]):
        working[r] = res[r] > -margin or (sense_all[nU + r] & 1) != 0
        if res[r] > 0.0:
            violated += 1
    return violated


@njit(cache=True)
def strictly_inside(x, bupper, blower) -> bool:
    """Whether every `x[i]` is off its bounds `blower[i] < x[i] < bupper[i]` (by 1e-9 relative)."""
    for i in range(x.shape[0]):
        if x[i] >= bupper[i] - 1e-9 * (1.0 + abs(bupper[i])):
            return False
        if x[i] <= blower[i] + 1e-9 * (1.0 + abs(blower[i])):
            return False
    return True


@njit(cache=True)
def join_violated(res, working) -> int:
    """Rows violated at `res` (`res > 0`) outside `working` join it; returns how many."""
    joined = 0
    for r in range(res.shape[0]):
        if res[r] > 0.0 and not working[r]:
            working[r] = True
            joined += 1
    return joined
