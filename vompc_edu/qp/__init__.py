r"""One robot's VO-MPC step as a quadratic program, in three equal forms.

The controller (`vompc_edu.mpc`) reduces a control step to `StageData`: the linearised
dynamics of eq. (7) along the horizon, the linearised outputs (position and world-frame
velocity), the references of eqs. (5)-(6), and the OCA half-planes of eq. (13) as rows on
the predicted states. This module turns those numbers into the QP of eq. (14),

$$
\min_{X, U, s}\ \sum_{k=1}^{N} \|W_k^{1/2}(C_k x_k + e_k - r_k)\|^2 + \ldots
\quad \text{s.t.}\quad x_{k+1} = A_k x_k + B_k \tau_k + c_k,\
|\tau_k| \le \bar\tau,\ G_k x_k \le h_k + s,\ s \ge 0,
$$

(the full cost is stated in `vompc_edu.settings`) in three forms that describe the same
problem, one module each (`problem` holds the data, `kernels` every compiled kernel):

* `CvxpyFormulation`: the readable statement, a cvxpy problem compiled once with
  Parameters (DPP), re-solved by assigning parameter values;
* `SparseAssembler`: $z = (x_1..x_N, \tau_0..\tau_{N-1}, s)$ with the dynamics as
  equality rows; a fixed sparsity pattern is set up once and each step only writes values
  (for PIQP, OSQP, Clarabel; size grows linearly with $N$);
* `CondensedAssembler`: the states eliminated, $x_k = F_k + \Gamma_k U$, leaving
  $w = (\tau_0..\tau_{N-1}, s)$ with a dense Hessian (for DAQP, quadprog, ProxQP; best at
  small $N$).

Every OCA row has its own non-negative slack with an exact L1 penalty (`slack_per_row`,
the default), so the QP is always feasible and a row that cannot hold does not loosen the
others. The alternative, one slack per source shared by its rows over the horizon, keeps the
condensed problem at $N n_u + M$ variables (a dense solver's factorisation is cubic in the
variable count: DAQP at $N = 20$ took 35 us with 64 variables, 210 us with 140), but lets
every row of a source be violated as much as its worst one; on the packaged scenarios that
led to collisions.

Sign and scale conventions follow qpsolvers: minimise $\tfrac12 z^T P z + q^T z + c_0$
subject to $G z \le h$, $A z = b$, $lb \le z \le ub$.
"""

from vompc_edu.qp.condensed import CondensedAssembler
from vompc_edu.qp.cvxpy_form import CvxpyFormulation
from vompc_edu.qp.kernels import dense_violation
from vompc_edu.qp.problem import OUTPUTS, QPStructure, QuadraticProgram, StageData
from vompc_edu.qp.sparse import SparseAssembler

__all__ = [
    "OUTPUTS",
    "CondensedAssembler",
    "CvxpyFormulation",
    "QPStructure",
    "QuadraticProgram",
    "SparseAssembler",
    "StageData",
    "dense_violation",
]
