r"""An optimisation-based safety filter: one small QP per step on exact distances.

The filter replaces the thesis's collision avoidance (Algorithm 5, eqs.
2.23-2.31; the adaptive update 3.7-3.12) with a discrete-time control
barrier function on the *exact* distance of every close pair.

Formulation
-----------
With the nominal controls :math:`\hat x_i = (\hat u_i, \hat\omega_i)` of
agent :math:`i` (velocity and heading rate), the filter solves

.. math::

    \min_{x}\ \sum_i \|u_i - \hat u_i\|^2 + w_i\,(\omega_i - \hat\omega_i)^2

    \text{s.t.}\quad
    h_{ij} + \Delta t\,\nabla h_{ij}\cdot(x_i, x_j) \;\ge\; (1 - \gamma\Delta t)\,h_{ij}
    \quad\text{for every close pair } (i, j),

    |u_{i,x}| \le u_{max},\quad |u_{i,y}| \le u_{max},\quad |\omega_i| \le \omega_{max},

where :math:`h_{ij} = d(E_i, E_j) - d_{safe}` is the margin of the exact
minimum distance (:mod:`optformation.separation`), :math:`0 < \gamma\Delta t
\le 1`, and :math:`w_i = r_i^2` (the bounding radius squared, so that turning
is priced like the speed of the boundary point it moves; ``omega_weight``).
The constraint is the linearised discrete barrier condition
:math:`h_{k+1} \ge (1 - \gamma\Delta t) h_k`; dividing by :math:`\Delta t`,
each pair is the row

.. math::

    -n\cdot u_i + n\cdot u_j - n\cdot J(x_i^* - c_i)\,\omega_i
    + n\cdot J(y_j^* - c_j)\,\omega_j \;\ge\; -\gamma\, h_{ij},

with the gradient of the exact distance from the closest points
:math:`x_i^* \in E_i`, :math:`y_j^* \in E_j` and the unit normal :math:`n`
of the optimal separating line (from :math:`E_i` to :math:`E_j`), by the
envelope theorem on :math:`d = \max_{|n|=1} \min_{y\in E_j} n\cdot y -
\max_{x\in E_i} n\cdot x`:

.. math::

    \frac{\partial d}{\partial c_i} = -n,\quad
    \frac{\partial d}{\partial c_j} = n,\quad
    \frac{\partial d}{\partial \phi_i} = -n\cdot J(x_i^* - c_i),\quad
    \frac{\partial d}{\partial \phi_j} = n\cdot J(y_j^* - c_j),\qquad
    J = \begin{bmatrix}0 & -1\\ 1 & 0\end{bmatrix}.

Written in :math:`d`, the row is :math:`d + \Delta t\,\nabla d\cdot(x_i, x_j)
\ge d_{safe} + (1 - \gamma\Delta t)(d - d_{safe})`: the barrier acts on the
margin :math:`h`, so the distance approaches :math:`d_{safe}` at most
geometrically and never crosses it (a right-hand side without the
:math:`d_{safe}` term would only keep :math:`d` positive).

Rows are built only for the pairs that some admissible control could bring
within :math:`d_{safe}` in one step: a pair with :math:`d > d_{safe} +
V^{max}_{ij}/\gamma`, :math:`V^{max}_{ij} = 2\sqrt2\,u_{max} + (r_i + r_j)
\omega_{max}`, satisfies its row for every admissible control and cannot come
within :math:`d_{safe}` since :math:`d` decreases by at most
:math:`V^{max}_{ij}\Delta t \le V^{max}_{ij}/\gamma`.  Those pairs come from
the step's shared k-d tree cache (``ctx.cache["proximity"]``).

Exactness
---------
The rows use the margin :math:`h_{ij} = d - d_{safe} - m` with a small
:math:`m` (``margin``, default 1e-6, which absorbs the solver's feasibility
tolerance); the guarantee is stated for :math:`d_{safe}`.

*Pairs whose agents do not turn* are exact without any check: for fixed
headings the distance is the distance from :math:`c_i - c_j` to the convex
set :math:`(E_j - c_j) - (E_i - c_i)`, a convex function of the relative
translation, so its linearisation is a lower bound: along the whole step,
:math:`d(s) \ge d_k + s\,\nabla d\cdot(u_i, u_j) \ge d_{safe}` whenever
:math:`d_k \ge d_{safe}` and the row holds.

*Rotation* breaks the convexity, so the next state is verified with the exact
distance: every row pair must satisfy :math:`d_{k+1} \ge \min(d_{safe},
d_k)` (a pair already inside :math:`d_{safe}`, possible only initially, must
not come closer) and, when one of its agents turns, be certified
contact-free during the step (the audit bound of
:func:`optformation.simulation.sweep_min_distance`).  A failing pair with a
turning agent first gets a *second-order correction*: its row is tightened
by the observed linearisation defect,

.. math::

    h_{ij} \leftarrow h_{ij} + \frac{1}{\Delta t}\max\bigl(\delta_{ij},\
    \min(d_{safe}, d_k) - d_{k+1}\bigr),\qquad
    \delta_{ij} = d_k + \Delta t\,\nabla d\cdot(x_i, x_j) - d_{k+1},

(the curvature the linearisation missed) and the QP is re-solved, at most
``max_corrections`` times per step (``info()["corrected"]``); the agents of
a pair that still fails with a turning agent get their heading rates held
at zero and the QP is re-solved (``info()["frozen"]``); a pair that still
fails (round-off only) has the controls of its agents halved, repeatedly
(``max_backtracks`` times, then set to zero, which leaves its distance
unchanged).  The correction only changes which control is proposed; every
proposed step goes through the same exact verification.  Without it
(``max_corrections=0``) a pair in contact at :math:`d_{safe}` whose QP
answer turns (because turning is what makes room) fails the verification
by the second-order term at every step, is frozen, and stops: a deadlock
(the Chapter 2 Example 3 with random mapping stalled so at a formation
error of 0.894).  So, if every pair
starts at least :math:`d_{safe}` apart, every pair stays at least
:math:`d_{safe}` apart at every step, exactly (up to the round-off of the
distance kernel) and not only to first order.

Liveness
--------
A barrier filter is safe but not live: two agents that push into each other
head-on reach an equilibrium where the closest safe control to the nominal
is zero (the component of :math:`\hat u` along the separating normal is
removed and nothing else is asked for).  The filter breaks such deadlocks
by a deterministic *right-hand-traffic detour* of the nominal, applied only
to agents detected as blocked:

- Agent :math:`i`'s *blockers* at a step are the neighbours :math:`b` of the
  rows the clipped nominal violates towards which :math:`i` pushes,
  :math:`s_{ib} = n_{ib}\cdot\hat u_i > 0` (:math:`n_{ib}` the unit
  normal from :math:`E_i` to :math:`E_b`); the *main* blocker :math:`b^*`
  maximises :math:`s_{ib}`.
- The agent is *stuck* at the step when it has a blocker and its filtered
  speed is at most ``deadlock_ratio`` (:math:`\rho`, default 0.1) times
  its clipped nominal speed, :math:`|u_i| \le \rho\,|\hat u_i|`.  (A
  nominal controller pushes only when the agent is away from its target,
  so "far from the target" is measured by the nominal itself.)
- After :math:`W = \lceil T_w/\Delta t\rceil` consecutive stuck steps
  (:math:`T_w` = ``params.deadlock_window``) the agent *goes round*: from
  the next step on, and for as long as it has a blocker, its nominal
  velocity becomes

  .. math::

      \hat u_i \leftarrow \hat u_i + \beta\, s_{ib^*}\, J^\top n_{ib^*},
      \qquad J^\top n = (n_y, -n_x),

  a sidestep to its right, as large as :math:`\beta`
  (``params.deadlock_bias``) times the blocked component of its nominal
  (:math:`J^\top n` is :math:`n` turned clockwise by 90 degrees).  Two agents
  head-on both step to their right and pass each other; the detour ends
  when the agent no longer pushes into a neighbour (it has gone past).  The
  heading-rate nominal is not changed (the QP turns an agent by itself when
  turning makes room, see the second-order correction above).

The detour only changes the nominal the QP stays close to; rows,
verification and fallbacks are untouched, so safety is never traded for
liveness.  It uses no randomness (a run is reproduced exactly, whatever the
seed); :math:`\beta = 0` switches it off (``info()["detour"]`` counts the
agents going round at a step).  The thesis's Chapter 4 meets the same
"stuck problem" with a random rotation of the nominal, :math:`u_i = \gamma
R_i (f_i - p_i)` with a random angle in :math:`(-90^\circ, 90^\circ)`
(eq. 4.18); a random side can send both agents of a head-on pair to the
same side, where they stay blocked, so the filter uses one side for all.

Solving
-------
When the nominal controls, clipped to the speed limits, satisfy every row,
they are the answer (the QP's optimum; no solve).  Otherwise one QP is
solved over the agents of the connected components (of the graph of rows)
that contain a violated row; the others keep their clipped nominal controls
(the QP decouples over components).

- ``backend="cvxpy"``: the QP written once with cvxpy parameters (DPP) for a
  capacity of :math:`n_{cap}` agents and :math:`p_{cap}` rows (powers of
  two), padded with inactive rows (:math:`0 \ge -1`) and idle agents; a
  problem is built only when a larger capacity is needed, then re-solved
  with new parameter values by clarabel.  The constraint matrix is a dense
  :math:`p_{cap} \times 3 n_{cap}` parameter, which suits the small QPs of
  typical steps.
- ``backend="clarabel"``: the same QP assembled as sparse matrices (six
  entries per row) and passed to clarabel directly; for large QPs.
- ``backend="auto"`` (default): cvxpy while :math:`3 n_{cap} p_{cap} \le`
  ``dense_limit``, clarabel beyond; the default ``dense_limit = 0`` means
  the direct clarabel assembly throughout (measured 2-3 ms per solve against
  5-15 ms through cvxpy on the thesis's examples; the two agree, see the
  tests).

Every solve checks its status (``Solved``/``optimal``; the near-optimal
``AlmostSolved``/``optimal_inaccurate`` are accepted because the step is
verified anyway).  On any other status, with ``on_failure="raise"`` a
:class:`~optformation.errors.SolverError` carrying the status is raised;
with ``on_failure="fallback"`` (default) the QP is re-solved with every row
relaxed to :math:`\ge \min(-\gamma h_{ij}, 0)` ("do not approach", feasible
for :math:`x = 0`), and if that fails too the agents of the QP are stopped.
Never an unverified step.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from .._validate import as_choice, as_float, as_int
from ..errors import SolverError, ValidationError
from ..params import SafetyFilterParams
from ..proximity import PairDistances, ProximityCache, exact_pair_distances, sweep_min_distance
from ._agent_qp import bound_controls, components, main_blockers
from .base import AgentState, AvoidanceStep, StepContext

__all__ = ["SafetyFilter", "barrier_rows"]

_SQRT2 = math.sqrt(2.0)


def _pow2(n: int, low: int) -> int:
    return max(low, 1 << max(0, int(n - 1).bit_length()))


def barrier_rows(centers: np.ndarray, i: np.ndarray, j: np.ndarray, point1: np.ndarray, point2: np.ndarray,
                 normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""Gradient of the exact distance of pairs ``(i, j)`` w.r.t. ``(u_i, omega_i)`` and ``(u_j, omega_j)``.

    Returns ``(Gi, Gj)``, each ``(P, 3)``:
    :math:`G_i = (-n,\ -n\cdot J(x_i^* - c_i))`,
    :math:`G_j = (n,\ n\cdot J(y_j^* - c_j))` with
    :math:`J v = (-v_y, v_x)`.
    """
    n = normal
    xi = point1 - centers[i]
    yj = point2 - centers[j]
    # n . J v = n_x (-v_y) + n_y v_x
    ai = -(-n[:, 0] * xi[:, 1] + n[:, 1] * xi[:, 0])
    bj = -n[:, 0] * yj[:, 1] + n[:, 1] * yj[:, 0]
    Gi = np.column_stack([-n[:, 0], -n[:, 1], ai])
    Gj = np.column_stack([n[:, 0], n[:, 1], bj])
    return Gi, Gj


class _DenseQP:
    """The filter's QP for a capacity of agents and rows, written once with cvxpy parameters (DPP)."""

    def __init__(self, n_cap: int, p_cap: int, soc: bool = False):
        import cvxpy as cp

        self.n_cap, self.p_cap, self.soc = n_cap, p_cap, soc
        m = 3 * n_cap
        self.y = cp.Variable(m, name="x")
        self.sw = cp.Parameter(m, name="sqrt_weights", nonneg=True)
        self.c = cp.Parameter(m, name="weighted_nominal")
        self.G = cp.Parameter((p_cap, m), name="G")
        self.h = cp.Parameter(p_cap, name="h")
        self.ub = cp.Parameter(m, name="bounds", nonneg=True)
        cons = [self.G @ self.y >= self.h, self.y <= self.ub, self.y >= -self.ub]
        self.vmax = cp.Parameter(nonneg=True, name="v_max")
        if soc:
            # |u_i| <= v_max: a second-order cone per agent
            Y = cp.reshape(self.y, (n_cap, 3), order="C")
            cons.append(cp.norm(Y[:, :2], 2, axis=1) <= self.vmax)
        self.problem = cp.Problem(cp.Minimize(cp.sum_squares(cp.multiply(self.sw, self.y) - self.c)), cons)
        assert self.problem.is_dcp(dpp=True)

    def solve(self, G: np.ndarray, h: np.ndarray, yhat: np.ndarray, w: np.ndarray, ub: np.ndarray,
              v_max: float = math.inf) -> tuple[str, np.ndarray | None]:
        import cvxpy as cp

        if self.soc:
            self.vmax.value = float(v_max)
        m = 3 * self.n_cap
        k = yhat.size
        p = h.size
        Gf = np.zeros((self.p_cap, m))
        Gf[:p, :k] = G
        hf = np.full(self.p_cap, -1.0)
        hf[:p] = h
        sw = np.ones(m)
        sw[:k] = np.sqrt(w)
        c = np.zeros(m)
        c[:k] = sw[:k] * yhat
        bound = np.zeros(m)
        bound[:k] = ub
        self.G.value, self.h.value, self.sw.value, self.c.value, self.ub.value = Gf, hf, sw, c, bound
        try:
            self.problem.solve(solver=cp.CLARABEL)
        except cp.error.SolverError as exc:
            return f"SolverError: {exc}", None
        status = str(self.problem.status)
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.y.value is None:
            return status, None
        return status, np.asarray(self.y.value, dtype=float)[:k].copy()


def _sparse_solve(cols: np.ndarray, vals: np.ndarray, h: np.ndarray, yhat: np.ndarray, w: np.ndarray,
                  ub: np.ndarray, v_max: float = math.inf, row_of: np.ndarray | None = None) -> tuple[str, np.ndarray | None]:
    r"""The same QP for clarabel, its matrices assembled directly in compressed-column form.

    Rows ``cols, vals`` ``(p, 6)``: row :math:`r` is :math:`\sum_t` ``vals[r, t]``
    :math:`x_{cols[r, t]} \ge h_r`; or, with ``row_of``, flat entries (``row_of[e]``,
    ``cols[e]``, ``vals[e]``), no two on the same row and column.  Constraints
    :math:`s = b - Ax` in the cones: the rows (:math:`-G x + s = -h`), the bounds
    :math:`\pm x \le ub` (nonnegative cone), and with a finite ``v_max`` one
    second-order cone :math:`(v_{max}, u_{i,x}, u_{i,y})` per agent.
    """
    import clarabel
    import scipy.sparse as sp

    k = yhat.size
    p = h.size
    soc = v_max < math.inf
    n = k // 3
    var = np.arange(k)
    rows = [np.repeat(np.arange(p), 6) if row_of is None else np.asarray(row_of, dtype=np.int64), p + var, p + k + var]
    colv = [cols.ravel(), var, var]
    data = [-vals.ravel(), np.ones(k), -np.ones(k)]
    b = [-h, ub, ub]
    if soc:
        # s = b - A x = (v_max, u_x, u_y) for each agent
        uv = (3 * np.arange(n)[:, None] + np.arange(2)).ravel()
        rows.append(p + 2 * k + uv + 1)
        colv.append(uv)
        data.append(-np.ones(2 * n))
        bs = np.zeros((n, 3))
        bs[:, 0] = v_max
        b.append(bs.ravel())
    rows = np.concatenate(rows)
    colv = np.concatenate(colv)
    order = np.lexsort((rows, colv))  # by column, then row
    indptr = np.zeros(k + 1, dtype=np.int64)
    np.cumsum(np.bincount(colv, minlength=k), out=indptr[1:])
    m = p + 2 * k + (3 * n if soc else 0)
    A = sp.csc_matrix((np.concatenate(data)[order], rows[order], indptr), shape=(m, k))
    P = sp.csc_matrix((2.0 * w, var, np.arange(k + 1)), shape=(k, k))
    q = -2.0 * w * yhat
    cones = [clarabel.NonnegativeConeT(p + 2 * k)]
    if soc:
        cones += [clarabel.SecondOrderConeT(3)] * n
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = 200
    solver = clarabel.DefaultSolver(P, q, A, np.concatenate(b), cones, settings)
    sol = solver.solve()
    status = str(sol.status)
    if status not in ("Solved", "AlmostSolved"):
        return status, None
    return status, np.asarray(sol.x, dtype=float)


class SafetyFilter(AvoidanceStep):
    r"""QP safety filter on exact distances (see the module docstring for the formulation).

    Parameters
    ----------
    params : SafetyFilterParams, optional
        ``d_safe``, ``gamma``, ``u_max``, ``omega_max``, ``deadlock_bias``,
        ``deadlock_window`` (the ``nominal`` and
        ``dt`` fields are used by :func:`optformation.simulation.run_problem`;
        the filter uses the loop's :math:`\Delta t`).
    backend : {"auto", "cvxpy", "clarabel"}
        How the QP is solved (module docstring).
    dense_limit : int
        ``auto`` uses cvxpy while :math:`3 n_{cap} p_{cap}` is at most this.
    omega_weight : "radius" or float
        Weight :math:`w_i` of the heading-rate deviation: :math:`r_i^2`, or
        a constant > 0.
    on_failure : {"fallback", "raise"}
        What a QP whose status is not (almost) optimal does.
    max_backtracks : int
        Halvings of the controls of the agents of a pair that fails the exact
        verification before they are stopped.
    contact_tol : float
        Contact tolerance of the continuous check of the step.
    margin : float
        Extra distance :math:`m \ge 0` the rows aim for beyond
        :math:`d_{safe}` (module docstring).
    max_corrections : int
        Second-order corrections of the rows of failing turning pairs per
        step before their headings are frozen (module docstring,
        "Exactness"); 0 freezes at once.
    deadlock_ratio : float
        :math:`\rho \ge 0`: an agent with a blocker is stuck at a step when
        its filtered speed is at most :math:`\rho` times its nominal speed
        (module docstring, "Liveness").  The detour's strength
        ``params.deadlock_bias`` (0: off) and window
        ``params.deadlock_window`` are method parameters.

    Notes
    -----
    It must be the last part that changes the controls (``requires_last``):
    :class:`~optformation.simulation.Simulation` refuses a rotation step
    after it.

    Raises
    ------
    ValidationError
        For bad parameters, or a loop step with :math:`\gamma\Delta t > 1`.
    SolverError
        With ``on_failure="raise"``, when a QP's status is not usable.
    """

    name = "safety-filter"
    requires_last = True

    def __init__(
        self,
        params: SafetyFilterParams | None = None,
        *,
        backend: str = "auto",
        dense_limit: int = 0,
        omega_weight: Any = "radius",
        on_failure: str = "fallback",
        max_backtracks: int = 30,
        contact_tol: float = 1e-9,
        margin: float = 1e-6,
        max_corrections: int = 3,
        deadlock_ratio: float = 0.1,
    ):
        if params is None:
            params = SafetyFilterParams()
        if not isinstance(params, SafetyFilterParams):
            raise ValidationError("params", params, "must be a SafetyFilterParams")
        self.params = params
        self.d_safe = float(params.d_safe)
        self.gamma = float(params.gamma)
        self.u_max = float(params.u_max)
        self.v_max = math.inf if params.v_max is None else float(params.v_max)
        #: the largest speed any admissible control gives, :math:`\min(v_{max}, \sqrt2 u_{max})`
        self.speed_max = min(self.v_max, _SQRT2 * self.u_max)
        self.omega_max = float(params.omega_max)
        self.backend = as_choice("backend", backend, ("auto", "cvxpy", "clarabel"))
        self.dense_limit = as_int("dense_limit", dense_limit, low=0)
        if isinstance(omega_weight, str):
            as_choice("omega_weight", omega_weight, ("radius",))
            self.omega_weight: Any = "radius"
        else:
            self.omega_weight = as_float("omega_weight", omega_weight, positive=True)
        self.on_failure = as_choice("on_failure", on_failure, ("fallback", "raise"))
        self.max_backtracks = as_int("max_backtracks", max_backtracks, low=0)
        self.contact_tol = as_float("contact_tol", contact_tol, nonnegative=True)
        self.margin = as_float("margin", margin, nonnegative=True)
        self.max_corrections = as_int("max_corrections", max_corrections, low=0)
        self.deadlock_bias = float(params.deadlock_bias)
        self.deadlock_window = float(params.deadlock_window)
        self.deadlock_ratio = as_float("deadlock_ratio", deadlock_ratio, nonnegative=True)
        self._count: np.ndarray | None = None
        self._detour: np.ndarray | None = None
        self._ub = np.array([self.u_max, self.u_max, self.omega_max])
        self._qps: dict[tuple[int, int, bool], _DenseQP] = {}
        self._info: dict[str, Any] = {}
        self._reset_stats()

    def __repr__(self) -> str:
        return (f"SafetyFilter(d_safe={self.d_safe:g}, gamma={self.gamma:g}, u_max={self.u_max:g}, "
                f"v_max={self.v_max:g}, omega_max={self.omega_max:g}, backend={self.backend!r})")

    def _reset_stats(self) -> None:
        self.stats = {"steps": 0, "qp_solves": 0, "dense_solves": 0, "sparse_solves": 0, "builds": 0,
                      "fallbacks": 0, "stops": 0, "backtracks": 0, "frozen": 0, "corrections": 0, "detours": 0,
                      "rows": 0, "max_rows": 0, "solve_seconds": 0.0,
                      "last_status": None}

    def reset(self, state: AgentState, rng: np.random.Generator) -> None:
        """Clear the counters and the liveness memory (the built QPs are kept)."""
        self._reset_stats()
        self._info = {}
        self._count = self._detour = None

    def info(self) -> dict[str, Any]:
        """Per step: ``rows``, ``violated`` (rows the clipped nominal violates), ``qp`` (0/1), ``active`` (rows at
        their bound), ``frozen`` (agents whose turning was stopped), ``backtracked`` (agents whose step was scaled),
        ``corrected`` (second-order corrections), ``detour`` (agents going round a blocker)."""
        return dict(self._info)

    def summary(self) -> dict[str, Any]:
        """Totals since :meth:`reset` (QP solves, builds, fallbacks, backtracks, ...)."""
        return dict(self.stats)

    # -- geometry ------------------------------------------------------------
    def reach(self, radii: np.ndarray) -> float:
        r"""Largest distance at which a pair gets a row: :math:`d_{safe} + (2 s_{max} + 2 r_{max}\omega_{max})/\gamma`,
        :math:`s_{max} = \min(v_{max}, \sqrt2 u_{max})` the largest admissible speed."""
        rmax = float(np.max(radii)) if len(radii) else 0.0
        return self.d_safe + self.margin + (2 * self.speed_max + 2 * rmax * self.omega_max) / self.gamma

    def _bound(self, xhat: np.ndarray) -> np.ndarray:
        """The nominal controls projected on the bounds (``u_max``, ``v_max``, ``omega_max``)."""
        return bound_controls(xhat, self.u_max, self.v_max, self.omega_max)

    def _weights(self, radii: np.ndarray) -> np.ndarray:
        wo = radii ** 2 if self.omega_weight == "radius" else np.full(radii.shape, self.omega_weight)
        return np.column_stack([np.ones_like(radii), np.ones_like(radii), wo])

    def _begin(self, ctx: StepContext):
        r"""The step's ``(dt, state, N, proximity cache, bounding radii)``, after the check
        :math:`\gamma\,\Delta t \le 1` of the discrete barrier condition (both filters)."""
        dt = float(ctx.dt)
        if self.gamma * dt > 1.0 + 1e-12:
            raise ValidationError("gamma", self.gamma, f"gamma*dt = {self.gamma * dt:g} must be <= 1 (discrete barrier condition)")
        state = ctx.state
        prox = ctx.cache.get("proximity")
        if prox is None:
            prox = ProximityCache(state.ellipses())
            ctx.cache["proximity"] = prox
        return dt, state, state.n, prox, prox.radii

    # -- the step ------------------------------------------------------------
    def apply(self, ctx: StepContext, u: np.ndarray, u_phi: np.ndarray, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the filtered ``(u, u_phi)`` (see the module docstring)."""
        dt, state, N, prox, radii = self._begin(ctx)
        centers = np.asarray(state.positions, dtype=float)
        xhat = np.column_stack([np.asarray(u, dtype=float), np.asarray(u_phi, dtype=float)])
        x0 = self._bound(xhat)
        self.stats["steps"] += 1
        info = {"rows": 0, "violated": 0, "qp": 0, "active": 0, "frozen": 0, "backtracked": 0, "corrected": 0,
                "detour": 0}
        self._info = info
        count, detour = self._liveness_memory(N)
        if N < 2:
            count[:] = 0
            detour[:] = False
            return x0[:, :2].copy(), x0[:, 2].copy()

        # rows: every pair some admissible control could bring within d_safe
        pd = prox.query(self.reach(radii))
        if len(pd):
            vmax = 2 * self.speed_max + (radii[pd.i] + radii[pd.j]) * self.omega_max
            pd = pd.subset(pd.distance <= self.d_safe + self.margin + vmax / self.gamma)
        P = len(pd)
        info["rows"] = P
        self.stats["rows"] += P
        self.stats["max_rows"] = max(self.stats["max_rows"], P)
        if P == 0:
            count[:] = 0
            detour[:] = False
            return x0[:, :2].copy(), x0[:, 2].copy()
        i, j = pd.i, pd.j
        Gi, Gj = barrier_rows(centers, i, j, pd.point1, pd.point2, pd.normal)
        h = -self.gamma * (pd.distance - self.d_safe - self.margin)
        rows = (i, j, Gi, Gj, h)
        viol = self._row_values(x0, rows) < h
        info["violated"] = int(np.count_nonzero(viol))
        # liveness (module docstring, "Liveness"): agents stuck for a window of steps
        # go round their main blocker by a sidestep to their right
        u_unbiased = x0[:, :2].copy()
        blocker, push, toward = self._blockers(N, i, j, pd.normal, u_unbiased, viol)
        blocked = blocker >= 0
        go_round = detour & blocked
        if self.deadlock_bias > 0.0 and np.any(go_round):
            k = np.flatnonzero(go_round)
            right = np.column_stack([toward[k, 1], -toward[k, 0]])
            xhat[k, :2] += self.deadlock_bias * push[k, None] * right
            x0 = self._bound(xhat)
            viol = self._row_values(x0, rows) < h
            info["detour"] = int(k.size)
            self.stats["detours"] += int(k.size)
        label = components(N, i, j)  # the QP decouples over the components of the graph of rows
        in_qp = np.isin(label, label[i[viol]])
        frozen = np.zeros(N, dtype=bool)  # agents whose heading rate is held at 0
        x = self._solve(x0, xhat, radii, rows, in_qp, frozen, info) if np.any(in_qp) else x0

        # exact verification of the next state: correct, then freeze rotations, then backtrack
        a = np.asarray(state.a, dtype=float)
        b = np.asarray(state.b, dtype=float)
        phi = np.asarray(state.headings, dtype=float)
        d_now = pd.distance
        required = np.minimum(self.d_safe, d_now)
        pairs = np.stack([i, j], axis=1)
        sigma = np.ones(N)
        halvings = 0
        corrections = 0
        corr = np.zeros(P)
        while True:
            y = sigma[:, None] * x
            c1 = centers + dt * y[:, :2]
            h1 = phi + dt * y[:, 2]
            res = exact_pair_distances(c1, a, b, h1, i, j)
            bad = res.distance < required
            # a circle's turning moves none of its points
            turning = ((y[i, 2] != 0.0) & (a[i] != b[i])) | ((y[j, 2] != 0.0) & (a[j] != b[j]))
            if np.any(turning):
                sweep = sweep_min_distance(centers, phi, a, b, y[:, :2], y[:, 2], dt, pairs, d_now, res.distance,
                                           tol=self.contact_tol)
                bad |= sweep["collided"] | sweep["uncertified"]  # a step must be certified contact-free
            if not np.any(bad):
                break
            agents = np.unique(np.concatenate([i[bad], j[bad]]))
            turning_bad = np.unique(np.concatenate([i[bad & turning], j[bad & turning]]))
            tb = bad & turning
            if np.any(tb) and corrections < self.max_corrections:
                # second-order correction: tighten the rows of the failing turning pairs by the
                # observed linearisation defect and re-solve (module docstring, "Exactness")
                lin = d_now + dt * self._row_values(y, rows)
                defect = np.maximum(lin - res.distance, required - res.distance)
                corr[tb] += np.maximum(defect[tb], 0.0) / dt
                rows = (i, j, Gi, Gj, h + corr)
                in_qp |= np.isin(label, label[agents])
                x = self._solve(x0, xhat, radii, rows, in_qp, frozen, info)
                sigma[:] = 1.0
                corrections += 1
                info["corrected"] = corrections
                self.stats["corrections"] += 1
                continue
            if turning_bad.size:
                # the rotation made the linearisation optimistic: hold those headings and
                # re-solve (translation-only pairs are exact, see the Notes)
                frozen[turning_bad] = True
                x0[frozen, 2] = 0.0
                in_qp |= np.isin(label, label[agents])
                x = self._solve(x0, xhat, radii, rows, in_qp, frozen, info)
                sigma[:] = 1.0
                info["frozen"] = int(np.count_nonzero(frozen))
                continue
            if halvings >= self.max_backtracks:
                sigma[agents] = 0.0
            else:
                sigma[agents] *= 0.5
            halvings += 1
            info["backtracked"] = int(np.count_nonzero(sigma < 1.0))
            if halvings > self.max_backtracks + 1:  # pragma: no cover - sigma = 0 always passes
                raise SolverError("safety-filter", "verification", "the step could not be made safe")
        self.stats["backtracks"] += int(np.count_nonzero(sigma < 1.0))
        self.stats["frozen"] += int(np.count_nonzero(frozen))
        if info["qp"]:
            lhs = self._row_values(y, rows)
            hb = rows[4]
            info["active"] = int(np.count_nonzero(lhs <= hb + 1e-7 * (1.0 + np.abs(hb))))
        u_out, w_out = y[:, :2].copy(), y[:, 2].copy()
        # liveness memory: consecutive steps blocked (speed at most deadlock_ratio of the nominal's)
        nominal_speed = np.hypot(u_unbiased[:, 0], u_unbiased[:, 1])
        stuck = blocked & (np.hypot(u_out[:, 0], u_out[:, 1]) <= self.deadlock_ratio * nominal_speed)
        count[:] = np.where(stuck, count + 1, 0)
        detour[:] = blocked & (detour | (count >= self._window(dt)))
        # hand the verified next-state distances to the loop's audit (used only if
        # the controls it applies are exactly these)
        ctx.cache["next_state"] = {
            "u": u_out, "u_phi": w_out,
            "pairs": PairDistances(i, j, res.distance, res.point1, res.point2, res.normal, res.overlap),
        }
        return u_out, w_out

    # -- liveness ------------------------------------------------------------
    def _liveness_memory(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The per-agent blocked-step counters and detour flags (re-created when the number of agents changes)."""
        if self._count is None or self._count.shape[0] != n:
            self._count = np.zeros(n, dtype=np.int64)
            self._detour = np.zeros(n, dtype=bool)
        return self._count, self._detour

    def _window(self, dt: float) -> int:
        """The detection window in steps, :math:`W = \\lceil T_w / \\Delta t \\rceil` (at least 1)."""
        return max(1, int(math.ceil(self.deadlock_window / dt - 1e-9)))

    @staticmethod
    def _blockers(n: int, i, j, normal, u, viol) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r"""The main blocker of every agent: ``(blocker (N,) int, push (N,), toward (N, 2))``.

        Among the pairs whose row the (clipped) nominal violates, agent :math:`i`'s
        blockers are the neighbours :math:`b` it pushes towards,
        :math:`s_{ib} = n_{ib}\cdot\hat u_i > 0` (:math:`n_{ib}` the unit normal from
        :math:`E_i` to :math:`E_b`); the main one maximises :math:`s_{ib}` (ties: the lowest
        neighbour).  ``blocker`` is -1, ``push`` 0 and ``toward`` 0 for an agent without
        blockers (:func:`optformation.control._agent_qp.main_blockers`).
        """
        return main_blockers(n, i, j, normal, u, viol)

    @staticmethod
    def _row_values(x: np.ndarray, rows) -> np.ndarray:
        i, j, Gi, Gj, _ = rows
        return np.einsum("pk,pk->p", Gi, x[i]) + np.einsum("pk,pk->p", Gj, x[j])

    # -- the QP --------------------------------------------------------------
    def _solve(self, x0, xhat, radii, rows, in_qp, frozen, info) -> np.ndarray:
        """Solve the QP over the agents ``in_qp`` (the others keep ``x0``)."""
        i, j, Gi, Gj, h = rows
        N = x0.shape[0]
        agents = np.flatnonzero(in_qp)
        sel = np.flatnonzero(in_qp[i])
        local = np.full(N, -1, dtype=np.int64)
        local[agents] = np.arange(agents.size)
        n, p = agents.size, sel.size
        li, lj = local[i[sel]], local[j[sel]]
        cols = np.concatenate([3 * li[:, None] + np.arange(3), 3 * lj[:, None] + np.arange(3)], axis=1)
        vals = np.concatenate([Gi[sel], Gj[sel]], axis=1)
        hr = h[sel]
        yhat = xhat[agents].copy()
        ub = np.tile(self._ub, (n, 1))
        ub[frozen[agents], 2] = 0.0
        yhat = yhat.ravel()
        ub = ub.ravel()
        w = self._weights(radii[agents]).ravel()
        info["qp"] = 1
        t0 = time.perf_counter()
        status, y = self._qp(n, p, cols, vals, hr, yhat, w, ub)
        if y is None:
            if self.on_failure == "raise":
                raise SolverError("clarabel", status, f"safety-filter QP with {n} agents and {p} rows")
            self.stats["fallbacks"] += 1
            status2, y = self._qp(n, p, cols, vals, np.minimum(hr, 0.0), yhat, w, ub)
            status = f"{status} -> relaxed: {status2}"
            if y is None:
                self.stats["stops"] += 1
                y = np.zeros(3 * n)
        self.stats["solve_seconds"] += time.perf_counter() - t0
        self.stats["last_status"] = status
        x = x0.copy()
        # the bounds hold exactly (the solver's answer is within its tolerance)
        x[agents] = bound_controls(np.clip(y, -ub, ub).reshape(n, 3), self.u_max, self.v_max, ub.reshape(n, 3)[:, 2])
        return x

    def _qp(self, n, p, cols, vals, h, yhat, w, ub) -> tuple[str, np.ndarray | None]:
        n_cap, p_cap = _pow2(n, 2), _pow2(p, 4)
        dense = self.backend == "cvxpy" or (self.backend == "auto" and 3 * n_cap * p_cap <= self.dense_limit)
        self.stats["qp_solves"] += 1
        if dense:
            self.stats["dense_solves"] += 1
            soc = self.v_max < math.inf
            key = (n_cap, p_cap, soc)
            qp = self._qps.get(key)
            if qp is None:
                qp = _DenseQP(n_cap, p_cap, soc)
                self._qps[key] = qp
                self.stats["builds"] += 1
            G = np.zeros((p, 3 * n))
            np.put_along_axis(G, cols, vals, axis=1)
            return qp.solve(G, h, yhat, w, ub, self.v_max)
        self.stats["sparse_solves"] += 1
        return _sparse_solve(cols, vals, h, yhat, w, ub, self.v_max)
