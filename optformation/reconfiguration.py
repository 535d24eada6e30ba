r"""The special formation of thesis Chapter 5 as a constrained NLP with exact non-overlap.

During idle time the group moves to a *special formation* :math:`P` from
which the next, still unknown, formation :math:`F^s` (probability
:math:`q^s`) is reached as cheaply as possible.  With per-formation
assignments :math:`\sigma^s` (agent :math:`j` goes to slot
:math:`\sigma^s(j)`) the expected cost is

.. math::

    C(P) = \sum_s q^s \, c\bigl(P, F^s_{\sigma^s}\bigr),\qquad
    c = \begin{cases}
    \sum_j \|p_j - f^s_{\sigma^s(j)}\| & \text{"sum" (the thesis's eq. 5.9)}\\
    \sum_j \|p_j - f^s_{\sigma^s(j)}\|^2 & \text{"sumsq" (energy)}\\
    \max_j \|p_j - f^s_{\sigma^s(j)}\| & \text{"makespan" (time at unit speed)}
    \end{cases}

and for fixed :math:`P` the best :math:`\sigma^s` is an exact linear (or
bottleneck) assignment per formation (:func:`optformation.assignment.assign`).
For point agents and "sumsq" the minimiser is the free-support Wasserstein
barycenter of the formations.  Shaped agents must not overlap: every pair is
kept at least ``clearance`` apart by the exact distance.

:func:`special_formation` solves it (``method="nlp"``) or runs the thesis's
two-stage heuristic (``method="thesis"``, Algorithm 10 with Theorem 3 or 4,
:mod:`optformation.thesis.anti_overlap`).  :func:`expected_cost` evaluates
any positions the same way.  :func:`run_problem` is the runner of problem
kind ``special_formation`` and :func:`reproduce_section_5_5` builds the
comparison table of the thesis's Section 5.5.

The NLP (``method="nlp"``)
--------------------------
*Variables*: the positions :math:`p_j` (headings fixed; with
``free_headings=True`` the headings :math:`\phi_j` of non-circular agents
too), one angle :math:`\alpha_{jl}` per constrained pair of agents of which
at least one is not a circle, and for "makespan" one epigraph variable
:math:`z_s` per formation.

*Objective* (fixed assignments): "sumsq" is smooth.  "sum" and "makespan"
use the smoothed norm :math:`\|d\|_\epsilon = \sqrt{\|d\|^2 + \epsilon^2}`
(for "makespan" in the epigraph constraints :math:`\|p_j -
f^s_{\sigma^s(j)}\|_\epsilon \le z_s`, objective :math:`\sum_s q^s z_s`).
It is smooth everywhere, including where an agent sits on a slot (which is
where the weighted Fermat-Weber optimum of "sum" often is), adds no variables
or degenerate constraints (an epigraph :math:`t^2 \ge \|d\|^2` loses its
constraint qualification at :math:`t = 0`), and is within :math:`\epsilon`
of the norm, so the minimiser of the smoothed problem is within
:math:`N\epsilon` (sum) or :math:`\epsilon` (makespan) of the optimal
expected cost of the exact one.  :math:`\epsilon` = ``smoothing`` times the
median slot spacing (default 1e-2: smaller values made ipopt need up to 30
times more iterations on 200 agents for a change of the cost below 1e-5
relative); the best answer is re-solved once with :math:`\epsilon/100`
(``polish``, N <= 50) and kept if its exact cost is lower.  The cost reported
is always the exact one, recomputed afterwards.

*Constraints*, exact for the shapes with clearance :math:`c`:

- two circles: :math:`(\|p_j - p_l\|^2 - s^2)/(2s) \ge 0`,
  :math:`s = r_j + r_l + c`;
- otherwise one separating line per pair with unit normal
  :math:`n = (\cos\alpha_{jl}, \sin\alpha_{jl})`,

  .. math::

      n\cdot(p_l - p_j) - \sqrt{n^\top Q_j n} - \sqrt{n^\top Q_l n} \ge c,

  i.e. :math:`n\cdot p_j + h_j(n) + c/2 \le b \le n\cdot p_l - h_l(n) - c/2`
  with the intercept :math:`b` eliminated.  By convex duality the exact
  distance is :math:`\max_{\|n\|=1}` of the left-hand side, so the
  constraint holds for some :math:`\alpha` iff the distance is at least
  :math:`c`: exact, and any feasible point is non-overlapping whatever
  :math:`\alpha`.  With free headings, :math:`\sqrt{n^\top Q n} =
  \sqrt{a^2\cos^2(\alpha - \phi) + b^2\sin^2(\alpha - \phi)}`.
  :math:`\alpha_{jl}` is initialised from the exact kernel
  (:func:`optformation.separation.distances`, its ``normal``) and bounded to
  :math:`\alpha^0_{jl} \pm \pi` (no wrap-around; that bound was needed for
  ipopt to converge reliably on "sum").
- a box around the formations and the start (it keeps ipopt's line search
  from running away on the nearly linear "sum" objective).

Every constraint is imposed with a margin of ``1e-6`` times the slot spacing
so that ipopt's constraint tolerance cannot eat into the clearance.

*Solution*: casadi's ``Opti`` with ipopt (``mu_strategy="adaptive"``,
simple bounds detected), alternating with the exact assignment at the new
positions until the exact expected cost stops improving by more than
``alternation_tol`` (relative; one non-improving round is tolerated, since an
interior-point solve started at a feasible point is not monotone).  Each
solve is warm-started from the previous positions, and its separating
normals from the exact kernel there.  Point agents with "sumsq" need no
ipopt: for fixed assignments the minimiser is the :math:`q`-weighted mean of
the assigned slots, so the alternation is exactly the free-support
barycenter algorithm (Cuturi and Doucet 2014; POT's
``ot.lp.free_support_barycenter``).  Starts (``n_starts``, default 4 for N <=
10, 2 for N <= 50, else 1): the barycenter of the exact assignments from the
current positions (the first step of that algorithm), the "sumsq" answer
(for "sum" and "makespan"), random perturbations of the first; plus the
thesis's heuristic answer when cheap (``thesis_start``, by default for
shaped agents with N <= 20) and any user ``starts``.  Feasible starts are
candidates themselves, so the answer is never worse than them.

*Large N*: only pairs that can come close are constrained: those whose
bounding discs are within ``neighbour_margin`` of each other at the start
(a k-d tree).  After each solve an exact audit of all pairs (bounding discs
prove the far pairs, the exact kernel measures the rest) adds every pair
closer than the margin and the solve is repeated, warm-started, until the
audit passes (``max_repairs``).

*Verification*: the returned positions are audited with the exact distance
(:func:`optformation.separation.pairwise_distances`) and every pair is at
least ``clearance`` apart, or :class:`~optformation.errors.SolverError`
(carrying ipopt's status) is raised.  Point agents have no shape and get no
constraint (the thesis: "no collision will occur among the dots");
``min_clearance`` is then the smallest distance between centres.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.spatial import cKDTree

from .proximity import candidate_pairs

from ._validate import as_array, as_choice, as_float, as_int, as_points, as_rng
from .errors import SolverError, ValidationError
from .geometry import Ellipse, EllipseArray
from .separation import distances, pairwise_distances
from ._deprecated import moved

__all__ = [
    "OBJECTIVES",
    "SpecialFormationResult",
    "expected_cost",
    "expected_costs",
    "optimal_assignments",
    "special_positions",
    "min_clearance",
    "special_formation",
]

#: the objectives of :func:`special_formation`
OBJECTIVES: tuple[str, ...] = ("sum", "sumsq", "makespan")

_ASSIGN_COST = {"sum": "sum", "sumsq": "sumsq", "makespan": "bottleneck"}
_OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
PROBABILITY_TOL = 1e-9


# ---------------------------------------------------------------------------
# result
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class SpecialFormationResult:
    r"""A special formation and how it was found.

    Attributes
    ----------
    positions : ndarray (N, 2)
        The special formation :math:`P` (the thesis's :math:`P(a)`,
        :math:`P(c)`, :math:`P(e)`).
    headings : ndarray (N,)
        Headings in radians (the given ones unless ``free_headings``).
    assignments : tuple of ndarray
        One permutation per formation, exact for ``objective`` at
        ``positions`` (``perm[i]`` = slot of agent ``i``).
    expected_cost : float
        :math:`\sum_s q^s c(P, F^s_{\sigma^s})` for ``objective``, exact.
    objective : str
        ``"sum"``, ``"sumsq"`` or ``"makespan"``.
    costs : dict
        The expected cost under every objective (each with its own exact
        assignments).
    min_clearance : float
        Smallest exact distance between two agents (0 when two overlap; the
        smallest distance between centres for point agents; ``inf`` for one
        agent).
    clearance : float
        The clearance that was required (``nlp``) or the thesis's
        :math:`\varepsilon` (``thesis``).
    status : str
        ``nlp``: ``"locally_optimal"`` (ipopt converged and the alternation
        reached a fixed point), ``"feasible"`` (verified, but the last solve
        did not converge or the alternation was capped) or ``"start"`` (a
        feasible start was best).  ``thesis``: ``"converged"`` or
        ``"max_iter"`` (the anti-overlap loop did not converge: see
        ``message``).
    converged : bool
        ``thesis``: the anti-overlap loop ended without overlap; ``nlp``:
        True (a result is only returned when verified).
    solve_time : float
        Wall-clock seconds.
    method : str
        ``"nlp"`` or ``"thesis"``.
    shape : str
        ``"point"``, ``"circle"`` or ``"ellipse"``.
    iterations : int
        ``nlp``: assignment/NLP alternations of the best start; ``thesis``:
        anti-overlap sweeps.
    message : str
        One line for humans.
    info : dict
        Details (starts, ipopt statuses and iterations, pairs, repairs; the
        thesis's own mappings and the cost under them).
    """

    positions: np.ndarray
    headings: np.ndarray
    assignments: tuple
    expected_cost: float
    objective: str
    costs: dict
    min_clearance: float
    clearance: float
    status: str
    converged: bool
    solve_time: float
    method: str
    shape: str
    iterations: int = 0
    message: str = ""
    info: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])

    @property
    def overlapping(self) -> bool:
        """True when two shaped agents overlap (exact distance 0)."""
        return self.shape != "point" and self.n > 1 and not self.min_clearance > 0.0

    def to_dict(self) -> dict:
        """Plain JSON-ready fields (assignments 0-based, as in the library)."""
        return {
            "method": self.method,
            "objective": self.objective,
            "shape": self.shape,
            "positions": self.positions.tolist(),
            "headings": self.headings.tolist(),
            "headings_deg": np.degrees(self.headings).tolist(),
            "assignments": [np.asarray(a).tolist() for a in self.assignments],
            "expected_cost": self.expected_cost,
            "costs": dict(self.costs),
            "min_clearance": self.min_clearance,
            "clearance": self.clearance,
            "status": self.status,
            "converged": self.converged,
            "solve_time": self.solve_time,
            "iterations": self.iterations,
            "message": self.message,
        }


# ---------------------------------------------------------------------------
# inputs
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class _Shapes:
    """The agents: current positions and shapes (a = b = 0 for points)."""

    positions: np.ndarray
    a: np.ndarray
    b: np.ndarray
    headings: np.ndarray
    kind: str  # "point" | "circle" | "ellipse"

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    @property
    def circle(self) -> np.ndarray:
        return self.a == self.b

    @property
    def radii(self) -> np.ndarray:
        return np.maximum(self.a, self.b)

    def ellipses(self, positions=None, headings=None) -> EllipseArray:
        return EllipseArray(
            np.array(self.positions if positions is None else positions, dtype=float),
            self.a, self.b,
            np.array(self.headings if headings is None else headings, dtype=float),
        )


def _as_shapes(agents: Any) -> _Shapes:
    """Accept Ellipse sequences, an EllipseArray, problem ``Agents`` or an (N, 2) array of points."""
    from .problem import Agents

    if isinstance(agents, Agents):
        a, b = agents.semi_axes
        return _Shapes(np.array(agents.positions, dtype=float), np.array(a, float), np.array(b, float),
                       np.array(agents.headings, float), agents.shape)
    if isinstance(agents, Ellipse):
        agents = [agents]
    if isinstance(agents, (list, tuple)) and agents and all(isinstance(e, Ellipse) for e in agents):
        agents = EllipseArray.from_ellipses(agents)
    if isinstance(agents, EllipseArray):
        if len(agents) < 1:
            raise ValidationError("agents", agents, "must contain at least one agent")
        a, b = np.array(agents.a), np.array(agents.b)
        kind = "circle" if np.all(a == b) else "ellipse"
        return _Shapes(np.array(agents.centers), a, b, np.array(agents.headings), kind)
    if isinstance(agents, (list, tuple)) and any(isinstance(e, Ellipse) for e in agents):
        raise ValidationError("agents", agents, "must be all Ellipse, or an (N, 2) array of points")
    P = as_points("agents", agents)
    z = np.zeros(P.shape[0])
    return _Shapes(np.array(P, dtype=float), z, z.copy(), z.copy(), "point")


def _as_problem_data(formations: Any, probabilities: Any, n: int):
    if isinstance(formations, np.ndarray) and formations.ndim == 2:
        raise ValidationError("formations", formations, "must be a sequence of (N, 2) arrays (one per formation)")
    try:
        forms = list(formations)
    except TypeError:
        raise ValidationError("formations", formations, "must be a sequence of (N, 2) arrays") from None
    if not forms:
        raise ValidationError("formations", formations, "must contain at least one formation")
    forms = [np.array(as_points(f"formations[{s}]", F, n=n), dtype=float) for s, F in enumerate(forms)]
    q = as_array("probabilities", probabilities, shape=(len(forms),), nonnegative=True)
    total = math.fsum(q.tolist())
    if abs(total - 1.0) > PROBABILITY_TOL:
        raise ValidationError("probabilities", probabilities, f"must sum to 1 within {PROBABILITY_TOL:g}, got {total!r}")
    return forms, np.array(q, dtype=float)


# ---------------------------------------------------------------------------
# assignment and expected cost
# ---------------------------------------------------------------------------

def _assign(P: np.ndarray, F: np.ndarray, objective: str) -> np.ndarray:
    from .assignment import assign

    return np.array(assign(P, F, cost=_ASSIGN_COST[objective]).permutation, dtype=np.int64)


def _formation_cost(P: np.ndarray, F: np.ndarray, perm: np.ndarray, objective: str) -> float:
    d = np.hypot(*(P - F[perm]).T)
    if objective == "sum":
        return float(d.sum())
    if objective == "sumsq":
        return float(np.dot(d, d))
    return float(d.max())


def optimal_assignments(positions: Any, formations: Sequence[Any], objective: str = "sum") -> tuple:
    """The exact assignment of ``objective`` per formation (bottleneck for ``"makespan"``)."""
    objective = as_choice("objective", objective, OBJECTIVES)
    P = as_points("positions", positions)
    return tuple(_assign(P, np.asarray(F, dtype=float), objective) for F in formations)


def _expected(P, forms, q, objective, assignments=None):
    if assignments is None:
        assignments = tuple(_assign(P, F, objective) for F in forms)
    per = np.array([_formation_cost(P, F, m, objective) for F, m in zip(forms, assignments)])
    return float(np.dot(q, per)), tuple(assignments), per


def expected_cost(
    positions: Any,
    formations: Sequence[Any],
    probabilities: Any,
    objective: str = "sum",
    assignments: Sequence[Any] | None = None,
) -> float:
    r"""Expected reconfiguration cost :math:`\sum_s q^s c(P, F^s_{\sigma^s})`.

    Parameters
    ----------
    positions : (N, 2) array
        The special formation :math:`P`.
    formations : sequence of (N, 2) arrays
    probabilities : (q,) array
        :math:`q^s \ge 0`, summing to 1 within 1e-9.
    objective : {"sum", "sumsq", "makespan"}
        Sum of distances, sum of squared distances, or largest distance.
    assignments : sequence of permutations, optional
        :math:`\sigma^s` (``perm[i]`` = slot of agent i); default the exact
        optimal ones (linear assignment; bottleneck for ``"makespan"``).
    """
    objective = as_choice("objective", objective, OBJECTIVES)
    P = as_points("positions", positions)
    forms, q = _as_problem_data(formations, probabilities, P.shape[0])
    if assignments is not None:
        from ._validate import as_permutation

        if len(assignments) != len(forms):
            raise ValidationError("assignments", assignments, f"must have one permutation per formation ({len(forms)})")
        assignments = tuple(as_permutation(f"assignments[{s}]", m, P.shape[0]) for s, m in enumerate(assignments))
    return _expected(P, forms, q, objective, assignments)[0]


def expected_costs(positions: Any, formations: Sequence[Any], probabilities: Any) -> dict:
    """:func:`expected_cost` under every objective, each with its own exact assignments."""
    return {o: expected_cost(positions, formations, probabilities, o) for o in OBJECTIVES}


# ---------------------------------------------------------------------------
# exact audit
# ---------------------------------------------------------------------------

def _min_clearance(shapes: _Shapes, P: np.ndarray, headings: np.ndarray) -> float:
    """Smallest exact distance between two agents (centre distance for points)."""
    n = shapes.n
    if n < 2:
        return math.inf
    if shapes.kind == "point":
        d, _ = cKDTree(P).query(P, k=2)
        return float(d[:, 1].min())
    E = shapes.ellipses(P, headings)
    if n <= 400:
        D = pairwise_distances(E)
        iu = np.triu_indices(n, 1)
        return float(D[iu].min())
    # the nearest centres bound the minimum from above (U); a pair whose
    # bounding discs are more than U apart cannot attain it
    R = shapes.radii
    d, _ = cKDTree(P).query(P, k=2)
    U = float(d[:, 1].min())
    pairs = candidate_pairs(P, R, U)
    res = distances(E[pairs[:, 0]], E[pairs[:, 1]])
    return float(res.distance.min())


def _audit(shapes: _Shapes, P: np.ndarray, headings: np.ndarray, clearance: float, near: float):
    """Exact audit: ``(violating_pairs, near_pairs, min_distance_of_checked)``.

    Pairs whose bounding discs are more than ``max(clearance, near)`` apart
    are proven fine without computation; the others are measured exactly.
    ``violating_pairs`` have distance < ``clearance``; ``near_pairs`` have
    distance < ``near``.
    """
    n = shapes.n
    empty = np.zeros((0, 2), dtype=np.int64)
    if n < 2 or shapes.kind == "point":
        return empty, empty, math.inf
    R = shapes.radii
    reach = max(clearance, near)
    pairs = candidate_pairs(P, R, reach)
    i, j = pairs[:, 0], pairs[:, 1]
    if i.size == 0:
        return empty, empty, math.inf
    E = shapes.ellipses(P, headings)
    d = distances(E[i], E[j]).distance
    viol = d < clearance
    nr = d < near
    return (np.column_stack([i[viol], j[viol]]).astype(np.int64),
            np.column_stack([i[nr], j[nr]]).astype(np.int64), float(d.min()))


# ---------------------------------------------------------------------------
# the NLP for fixed assignments
# ---------------------------------------------------------------------------

@dataclass
class _Solve:
    X: np.ndarray
    headings: np.ndarray
    status: str
    success: bool
    iterations: int


class _NLPModel:
    """casadi ``Opti`` model for one set of constrained pairs; re-solved with new targets."""

    def __init__(self, shapes: _Shapes, q: np.ndarray, objective: str, pairs: np.ndarray,
                 free_headings: bool, c_eff: float, box: tuple, ipopt: dict):
        import casadi as ca

        self.shapes = shapes
        self.objective = objective
        n = shapes.n
        self.active = [s for s in range(q.size) if q[s] > 0]
        opti = ca.Opti()
        X = opti.variable(n, 2)
        self.T = {s: opti.parameter(n, 2) for s in self.active}
        self.eps = opti.parameter()
        self.opti, self.X = opti, X

        # -- objective -----------------------------------------------------
        J = 0
        self.z = None
        if objective == "sumsq":
            for s in self.active:
                J += float(q[s]) * ca.sumsqr(X - self.T[s])
        elif objective == "sum":
            for s in self.active:
                J += float(q[s]) * ca.sum1(ca.sqrt(ca.sum2((X - self.T[s]) ** 2) + self.eps ** 2))
        else:
            self.z = opti.variable(len(self.active))
            for k, s in enumerate(self.active):
                opti.subject_to(ca.sqrt(ca.sum2((X - self.T[s]) ** 2) + self.eps ** 2) <= self.z[k])
                J += float(q[s]) * self.z[k]
        opti.minimize(J)

        # -- headings ------------------------------------------------------
        self.phi = None
        phi = ca.DM(shapes.headings)
        self.ell_idx = np.nonzero(~shapes.circle)[0]
        if free_headings and self.ell_idx.size and shapes.kind != "point":
            self.phi = opti.variable(self.ell_idx.size)
            self.phi0 = opti.parameter(self.ell_idx.size)
            opti.subject_to(opti.bounded(self.phi0 - math.pi, self.phi, self.phi0 + math.pi))
            phi = ca.MX(phi)
            for k, i in enumerate(self.ell_idx.tolist()):
                phi[i] = self.phi[k]

        # -- non-overlap -----------------------------------------------------
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        circ = shapes.circle
        both = circ[pairs[:, 0]] & circ[pairs[:, 1]] if pairs.size else np.zeros(0, bool)
        self.cpairs = pairs[both]
        self.lpairs = pairs[~both]
        a, b = shapes.a, shapes.b
        if self.cpairs.shape[0]:
            I, Jn = self.cpairs[:, 0].tolist(), self.cpairs[:, 1].tolist()
            s_ = ca.DM(a[self.cpairs[:, 0]] + a[self.cpairs[:, 1]] + c_eff)
            dX = X[I, :] - X[Jn, :]
            opti.subject_to((ca.sum2(dX ** 2) - s_ ** 2) / (2 * s_) >= 0)
        self.alpha = None
        if self.lpairs.shape[0]:
            K = self.lpairs.shape[0]
            I, Jn = self.lpairs[:, 0].tolist(), self.lpairs[:, 1].tolist()
            al = opti.variable(K)
            self.alpha0 = opti.parameter(K)
            opti.subject_to(opti.bounded(self.alpha0 - math.pi, al, self.alpha0 + math.pi))
            if self.phi is None:
                # fixed headings: h(n) = sqrt(n^T Q n) with constant Q entries
                q11, q12, q22 = EllipseArray(shapes.positions, a, b, shapes.headings).q
                cs, sn = ca.cos(al), ca.sin(al)

                def h(idx):
                    return ca.sqrt(ca.DM(q11[idx]) * cs ** 2 + 2 * ca.DM(q12[idx]) * cs * sn + ca.DM(q22[idx]) * sn ** 2)

                hI, hJ = h(self.lpairs[:, 0]), h(self.lpairs[:, 1])
            else:
                cs, sn = ca.cos(al), ca.sin(al)

                def h(idx):
                    u = al - phi[idx.tolist()]
                    return ca.sqrt(ca.DM(a[idx] ** 2) * ca.cos(u) ** 2 + ca.DM(b[idx] ** 2) * ca.sin(u) ** 2)

                hI, hJ = h(self.lpairs[:, 0]), h(self.lpairs[:, 1])
            g = cs * (X[Jn, 0] - X[I, 0]) + sn * (X[Jn, 1] - X[I, 1]) - hI - hJ
            opti.subject_to(g >= c_eff)
            self.alpha = al

        lo, hi = box
        opti.subject_to(opti.bounded(lo[0], X[:, 0], hi[0]))
        opti.subject_to(opti.bounded(lo[1], X[:, 1], hi[1]))
        opti.solver("ipopt", {"print_time": False, "detect_simple_bounds": True}, dict(ipopt))

    def solve(self, targets: Sequence[np.ndarray], X0: np.ndarray, headings0: np.ndarray, eps: float) -> _Solve:
        opti = self.opti
        for s in self.active:
            opti.set_value(self.T[s], targets[s])
        opti.set_value(self.eps, eps)
        opti.set_initial(self.X, X0)
        if self.z is not None:
            opti.set_initial(self.z, [float(np.hypot(*(X0 - targets[s]).T).max()) + eps for s in self.active])
        if self.phi is not None:
            ph = headings0[self.ell_idx]
            opti.set_value(self.phi0, ph)
            opti.set_initial(self.phi, ph)
        if self.alpha is not None:
            E = self.shapes.ellipses(X0, headings0)
            nrm = distances(E[self.lpairs[:, 0]], E[self.lpairs[:, 1]]).normal
            al0 = np.arctan2(nrm[:, 1], nrm[:, 0])
            opti.set_value(self.alpha0, al0)
            opti.set_initial(self.alpha, al0)
        try:
            opti.solve()
        except RuntimeError:
            pass
        stats = opti.stats()
        status = str(stats.get("return_status", "unknown"))
        try:
            X = np.array(opti.debug.value(self.X), dtype=float).reshape(-1, 2)
            heads = np.array(headings0, dtype=float)
            if self.phi is not None:
                heads[self.ell_idx] = np.array(opti.debug.value(self.phi), dtype=float).ravel()
        except RuntimeError:  # pragma: no cover - casadi gave no iterate
            return _Solve(np.array(X0, float), np.array(headings0, float), status, False, int(stats.get("iter_count", 0)))
        if not np.all(np.isfinite(X)):
            return _Solve(np.array(X0, float), np.array(headings0, float), status, False, int(stats.get("iter_count", 0)))
        return _Solve(X, heads, status, status in _OK_STATUS, int(stats.get("iter_count", 0)))


class _Solver:
    """Alternation of the NLP (with the repair loop) and the exact assignment."""

    def __init__(self, shapes, forms, q, objective, clearance, free_headings, opts):
        self.shapes, self.forms, self.q = shapes, forms, q
        self.objective = objective
        self.clearance = clearance
        self.free_headings = free_headings
        self.opts = opts
        n = shapes.n
        allpts = np.vstack(forms + [shapes.positions])
        spacing = []
        for F in forms:
            if n >= 2:
                d, _ = cKDTree(F).query(F, k=2)
                spacing.append(float(np.median(d[:, 1])))
        self.spacing = float(np.median(spacing)) if spacing and np.median(spacing) > 0 else 1.0
        self.eps = opts["smoothing"] * self.spacing
        self.margin = 1e-6 * max(self.spacing, 1.0)
        R = shapes.radii
        pad = math.sqrt(n) * (2 * float(R.max()) + clearance) + 2 * self.spacing + 1.0
        self.box = (allpts.min(axis=0) - pad, allpts.max(axis=0) + pad)
        nm = opts["neighbour_margin"]
        self.near = (2.0 * float(R.max()) + clearance + self.spacing) if nm is None else float(nm)
        self.models: dict = {}
        self.ipopt = {
            "print_level": 0,
            "sb": "yes",
            "tol": opts["tol"],
            "max_iter": opts["max_iter"],
            "constr_viol_tol": 1e-9,
            "mu_strategy": "adaptive",
        }
        self.log: list = []

    def out_of_time(self) -> bool:
        d = self.opts.get("deadline")
        return d is not None and time.perf_counter() > d

    # -- pairs -----------------------------------------------------------
    def initial_pairs(self, X: np.ndarray) -> np.ndarray:
        n = self.shapes.n
        if self.shapes.kind == "point" or n < 2:
            return np.zeros((0, 2), dtype=np.int64)
        if n <= self.opts["all_pairs_max"]:
            return np.column_stack(np.triu_indices(n, 1)).astype(np.int64)
        R = self.shapes.radii
        return candidate_pairs(X, R, self.clearance + self.near)

    def model(self, pairs: np.ndarray) -> _NLPModel:
        key = pairs.tobytes()
        m = self.models.get(key)
        if m is None:
            if len(self.models) > 8:
                self.models.clear()
            m = _NLPModel(self.shapes, self.q, self.objective, pairs, self.free_headings,
                          self.clearance + self.margin, self.box, self.ipopt)
            self.models[key] = m
        return m

    # -- one solve for fixed assignments, with the repair loop --------------
    def solve_fixed(self, assignments, X0, headings0, pairs):
        """Returns ``(solve, pairs, feasible, repairs)``."""
        targets = [F[m] for F, m in zip(self.forms, assignments)]
        shapes = self.shapes
        if shapes.kind == "point" and self.objective == "sumsq":
            X = sum(qs * t for qs, t in zip(self.q, targets))
            return _Solve(X, headings0.copy(), "closed_form", True, 0), pairs, True, 0
        sol = None
        retried = False
        for repairs in range(self.opts["max_repairs"] + 1):
            sol = self.model(pairs).solve(targets, X0, headings0, self.eps)
            if not sol.success and self.objective != "sumsq":
                # a larger smoothing is easier for ipopt
                alt = self.model(pairs).solve(targets, X0, headings0, 10.0 * self.eps)
                self.log.append(("retry_eps", sol.status, alt.status))
                sol = alt
            self.log.append(("ipopt", sol.status, sol.iterations, int(pairs.shape[0])))
            viol, near, _ = _audit(shapes, sol.X, sol.headings, self.clearance, self.clearance + self.near)
            if viol.shape[0] == 0:
                return sol, pairs, True, repairs
            # repair: constrain every pair closer than the margin, warm start
            new = np.unique(np.vstack([pairs, np.sort(near, axis=1)]), axis=0)
            self.log.append(("repair", int(viol.shape[0]), int(pairs.shape[0]), int(new.shape[0])))
            if new.shape[0] == pairs.shape[0]:
                # the violating pairs were all constrained: ipopt's point is
                # infeasible; one more try from it, then give up
                if retried:
                    break
                retried = True
            pairs = new
            X0, headings0 = sol.X, sol.headings
        return sol, pairs, False, self.opts["max_repairs"]

    # -- alternation from one start -------------------------------------------
    def run_start(self, name, X_start, assignments0, feasible_start: bool):
        shapes, forms, q, obj = self.shapes, self.forms, self.q, self.objective
        headings = shapes.headings.copy()
        cands = []
        if feasible_start:
            c, perms, _ = _expected(X_start, forms, q, obj)
            cands.append({"X": X_start.copy(), "headings": headings.copy(), "cost": c, "assignments": perms,
                          "status": "start", "start": name, "iterations": 0})
        assignments = assignments0
        X = X_start.copy()
        pairs = self.initial_pairs(X)
        prev = math.inf
        last_status = "not_run"
        stall = 0
        it = 0
        for it in range(1, self.opts["max_alternations"] + 1):
            if it > 1 and self.out_of_time():
                break
            sol, pairs, feasible, _ = self.solve_fixed(assignments, X, headings, pairs)
            last_status = sol.status
            if not feasible:
                break
            c, perms, _ = _expected(sol.X, forms, q, obj)
            fixed_point = all(np.array_equal(a, b) for a, b in zip(perms, assignments))
            self.log.append(("alternation", name, it, c, bool(fixed_point)))
            cands.append({"X": sol.X, "headings": sol.headings, "cost": c, "assignments": perms,
                          "status": "locally_optimal" if (sol.success and fixed_point) else "feasible",
                          "start": name, "iterations": it, "ipopt_status": sol.status,
                          "pairs": pairs, "solved_assignments": assignments})
            if fixed_point:
                break
            # the interior-point solve is not monotone from a feasible start,
            # so a worse step is allowed ``patience`` times in a row
            if c >= prev - self.opts["alternation_tol"] * max(1.0, abs(prev)):
                stall += 1
                if stall > self.opts["patience"]:
                    break
            else:
                stall = 0
                prev = c
            assignments = perms
            X, headings = sol.X, sol.headings
        return cands, last_status


    def polish(self, cand):
        """Re-solve a candidate's NLP with the smoothing divided by 100 (exact cost decides)."""
        if self.shapes.kind == "point" and self.objective == "sumsq":
            return None
        eps, self.eps = self.eps, self.eps / 100.0
        try:
            sol, pairs, feasible, _ = self.solve_fixed(cand["assignments"], cand["X"], cand["headings"], cand["pairs"])
        finally:
            self.eps = eps
        if not feasible:
            return None
        c, perms, _ = _expected(sol.X, self.forms, self.q, self.objective)
        return {**cand, "X": sol.X, "headings": sol.headings, "cost": c, "assignments": perms,
                "ipopt_status": sol.status, "pairs": pairs, "polished": True,
                "status": cand["status"] if sol.success else "feasible"}


def special_positions(formations: Sequence[Any], probabilities: Any, assignments: Sequence[Any]) -> np.ndarray:
    r"""Eq. (5.13): the probability-weighted slots :math:`p_j = \sum_s q^s f^s_{m^s(j)}`.

    ``assignments[s][j]`` is the slot of agent ``j`` in formation ``s``; for
    the ``"sumsq"`` objective with optimal assignments this is the W2
    barycenter of the formations.

    Examples
    --------
    >>> special_positions([[[0, 0], [2, 0]], [[0, 4], [2, 4]]], [0.5, 0.5], [[0, 1], [1, 0]]).tolist()
    [[1.0, 2.0], [1.0, 2.0]]
    """
    out = None
    for qs, F, m in zip(probabilities, formations, assignments):
        term = float(qs) * np.asarray(F, dtype=float)[np.asarray(m, dtype=np.int64)]
        out = term if out is None else out + term
    return out


def min_clearance(agents: Any, positions: Any = None, headings: Any = None) -> float:
    """Smallest exact distance between two agents placed at ``positions`` (centre distance for points).

    ``agents`` as in :func:`special_formation`; ``positions`` default to the
    agents' own, ``headings`` too.  ``inf`` for fewer than two agents.
    """
    shapes = _as_shapes(agents)
    P = shapes.positions if positions is None else as_points("positions", positions, n=shapes.n)
    H = shapes.headings if headings is None else np.asarray(headings, dtype=float)
    return _min_clearance(shapes, P, H)


# ---------------------------------------------------------------------------
# the public entry point
# ---------------------------------------------------------------------------

def special_formation(
    agents: Any,
    formations: Sequence[Any],
    probabilities: Any,
    objective: str = "sum",
    method: str = "nlp",
    clearance: float = 0.2,
    seed: Any = 0,
    *,
    params: Any = None,
    free_headings: bool = False,
    n_starts: int | str = "auto",
    starts: Sequence[Any] | None = None,
    thesis_start: Any = "auto",
    max_alternations: int = 30,
    max_iter: int = 3000,
    tol: float = 1e-8,
    smoothing: float = 1e-2,
    alternation_tol: float | None = None,
    patience: int = 1,
    polish: bool | str = "auto",
    time_limit: float | None = None,
    all_pairs_max: int = 40,
    neighbour_margin: float | None = None,
    max_repairs: int = 8,
    kappa: int = 10,
    eta: int = 5,
    mu: float = 0.3,
    epsilon: float = 0.2,
    thesis_max_iter: int = 1000,
) -> SpecialFormationResult:
    r"""The special formation of Chapter 5: the NLP, or the thesis's two-stage heuristic.

    Parameters
    ----------
    agents : sequence of Ellipse, EllipseArray, problem Agents, or (N, 2) array
        The current agents; their centres are the current positions :math:`P`.
        Circles are ellipses with ``a == b``; an array means point agents.
    formations : sequence of (N, 2) arrays
        :math:`F^1 \dots F^q`.
    probabilities : (q,) array
        :math:`q^s \ge 0` summing to 1 within 1e-9 (else
        :class:`~optformation.errors.ValidationError`).
    objective : {"sum", "sumsq", "makespan"}
        Expected total distance (the thesis's, Section 5.2), expected energy
        (for points: the W2 barycenter) or expected reconfiguration time at
        unit speed.
    method : {"nlp", "thesis"}
        ``"nlp"``: see the module docstring.  ``"thesis"``: Algorithm 10 and,
        for circles, Theorem 3 (Remark 7) or, for ellipses, Theorem 4 (Remark
        8) (:func:`optformation.thesis.anti_overlap.two_stage_reconfiguration`);
        its result is evaluated under ``objective`` with exact assignments.
    clearance : float
        Minimum exact distance between two agents (``nlp``; >= 0).
    seed : int or Generator
        All randomness (random starts; the thesis's random mapping).
    params : SpecialNLPParams or SpecialThesisParams, optional
        Take the method and its parameters from a parameter dataclass of
        :mod:`optformation.params` (overrides the keyword values it has).
    free_headings : bool
        ``nlp``: optimise the headings of non-circular agents too.
    n_starts : int or "auto"
        ``nlp``: the number of own starts: the barycenter of the assignments
        from the current positions, then (for "sum" and "makespan") the
        "sumsq" answer, then random perturbations of the barycenter.
        ``"auto"``: 4 for N <= 10, 2 for N <= 50, else 1.
    starts : sequence of (N, 2) arrays, optional
        ``nlp``: extra starting positions (feasible ones are candidates too).
    thesis_start : bool or "auto"
        ``nlp``: also start from the thesis heuristic's answer; ``"auto"``:
        for shaped agents with N <= 20.
    max_alternations, max_iter, tol, smoothing, alternation_tol, patience, polish
        ``nlp``: alternation cap; ipopt's iteration cap and tolerance; the
        smoothing :math:`\epsilon` relative to the slot spacing (default
        1e-2); the relative improvement below which an alternation counts as
        no progress (default 1e-12 for points, 1e-5 for N <= 50, else 1e-4) and how many
        of those in a row are tolerated (default 1); re-solve the best answer
        with :math:`\epsilon/100` ("sum", "makespan") and keep it if better
        (``"auto"``: for N <= 50).
    time_limit : float, optional
        ``nlp``: seconds after which no new start or alternation is begun
        (the best verified answer so far is returned).
    all_pairs_max, neighbour_margin, max_repairs
        ``nlp``: constrain all pairs up to this N; the distance (default
        :math:`2R_{max} + c +` spacing) between bounding discs within which
        pairs are constrained; repair rounds.
    kappa, eta, mu, epsilon, thesis_max_iter
        ``thesis``: Section 5.5's :math:`\kappa = 10`, :math:`\eta = 5`,
        :math:`\mu = 0.3`, :math:`\varepsilon = 0.2`, and the cap on the
        mapping rounds and anti-overlap sweeps.

    Returns
    -------
    SpecialFormationResult

    Raises
    ------
    ValidationError
        Bad input.
    SolverError
        ``nlp`` found no verified non-overlapping answer (carries ipopt's status).
    """
    t0 = time.perf_counter()
    from . import params as P_

    if params is not None:
        if isinstance(params, P_.SpecialNLPParams):
            method = "nlp"
            objective, clearance, free_headings = params.objective, params.clearance, params.free_headings
            n_starts, max_iter, tol = params.n_starts, params.max_iter, params.tol
        elif isinstance(params, P_.SpecialThesisParams):
            method = "thesis"
            kappa, eta, mu, epsilon, thesis_max_iter = params.kappa, params.eta, params.mu, params.epsilon, params.max_iter
        else:
            raise ValidationError("params", params, "must be SpecialNLPParams or SpecialThesisParams")
    objective = as_choice("objective", objective, OBJECTIVES)
    method = as_choice("method", method, ("nlp", "thesis"))
    clearance = as_float("clearance", clearance, nonnegative=True)
    shapes = _as_shapes(agents)
    forms, q = _as_problem_data(formations, probabilities, shapes.n)
    rng = as_rng(seed)
    rng_thesis, rng_random = rng.spawn(2)
    thesis_kw = dict(kappa=as_int("kappa", kappa, low=1), eta=as_int("eta", eta, low=1),
                     mu=as_float("mu", mu, low=0.0, high=1.0, low_open=True, high_open=True),
                     epsilon=as_float("epsilon", epsilon, positive=True),
                     max_iter=as_int("thesis_max_iter", thesis_max_iter, low=1))
    if method == "thesis":
        return _thesis(shapes, forms, q, objective, rng_thesis, thesis_kw, t0)

    if not isinstance(free_headings, (bool, np.bool_)):
        raise ValidationError("free_headings", free_headings, "must be True or False")
    opts = {
        "max_alternations": as_int("max_alternations", max_alternations, low=1),
        "max_iter": as_int("max_iter", max_iter, low=1),
        "tol": as_float("tol", tol, positive=True),
        "smoothing": as_float("smoothing", smoothing, positive=True),
        "all_pairs_max": as_int("all_pairs_max", all_pairs_max, low=0),
        "neighbour_margin": None if neighbour_margin is None else as_float("neighbour_margin", neighbour_margin, nonnegative=True),
        "max_repairs": as_int("max_repairs", max_repairs, low=0),
        "alternation_tol": (1e-12 if shapes.kind == "point" else (1e-5 if shapes.n <= 50 else 1e-4))
        if alternation_tol is None
        else as_float("alternation_tol", alternation_tol, nonnegative=True),
        "patience": as_int("patience", patience, low=0),
        "deadline": None if time_limit is None else t0 + as_float("time_limit", time_limit, positive=True),
    }
    if n_starts == "auto":
        n_starts = 4 if shapes.n <= 10 else (2 if shapes.n <= 50 else 1)
    n_starts = as_int("n_starts", n_starts, low=1)
    if thesis_start == "auto":
        use_thesis = shapes.kind != "point" and shapes.n <= 20
    elif isinstance(thesis_start, (bool, np.bool_)):
        use_thesis = bool(thesis_start)
    else:
        raise ValidationError("thesis_start", thesis_start, "must be True, False or 'auto'")
    extra = [] if starts is None else [as_points(f"starts[{k}]", s, n=shapes.n) for k, s in enumerate(starts)]

    solver = _Solver(shapes, forms, q, objective, clearance, bool(free_headings), opts)
    P = shapes.positions
    a0 = tuple(_assign(P, F, objective) for F in forms)
    start_list = [("barycenter", special_positions(forms, q, a0), a0, False)]
    thesis_res = None
    if use_thesis:
        # the same stream as method="thesis" with this seed: the same answer
        thesis_res = _thesis(shapes, forms, q, objective, rng_thesis, thesis_kw, time.perf_counter())
        start_list.append(("thesis", thesis_res.positions, None, True))
    for k, s in enumerate(extra):
        start_list.append((f"user{k}", s, None, True))
    n_own = n_starts
    if objective != "sumsq" and n_own >= 2:
        # the energy optimum (smooth, quick) as a start for "sum" and "makespan"
        sq = _Solver(shapes, forms, q, "sumsq", clearance, bool(free_headings), opts)
        a_sq = tuple(_assign(P, F, "sumsq") for F in forms)
        c_sq, _ = sq.run_start("energy", special_positions(forms, q, a_sq), a_sq, False)
        solver.log.extend(sq.log)
        if c_sq:
            start_list.append(("energy", min(c_sq, key=lambda c: c["cost"])["X"], None, True))
        n_own -= 1
    for k in range(n_own - 1):
        noise = rng_random.normal(scale=0.5 * solver.spacing, size=P.shape)
        start_list.append((f"random{k}", start_list[0][1] + noise, None, False))

    cands = []
    statuses = {}
    for name, X0, assign0, feasible_flag in start_list:
        if cands and solver.out_of_time():
            statuses[name] = "skipped (time_limit)"
            continue
        X0 = np.array(X0, dtype=float)
        if assign0 is None:
            assign0 = tuple(_assign(X0, F, objective) for F in forms)
        feasible = False
        if feasible_flag:
            viol, _, _ = _audit(shapes, X0, shapes.headings, clearance, clearance)
            feasible = viol.shape[0] == 0
        c, st = solver.run_start(name, X0, assign0, feasible)
        cands.extend(c)
        statuses[name] = st
    elapsed = time.perf_counter() - t0
    info = {"starts": statuses, "log": solver.log, "smoothing_eps": solver.eps, "spacing": solver.spacing,
            "n_candidates": len(cands)}
    if not cands:
        last = next((e[1] for e in reversed(solver.log) if e[0] == "ipopt"), "not_run")
        raise SolverError("ipopt", last, "no start gave a special formation that passes the exact non-overlap audit "
                          f"(clearance {clearance:g}); starts: {statuses}")
    best = min(cands, key=lambda c: c["cost"])
    if polish == "auto":
        polish = shapes.n <= 50
    if polish and objective != "sumsq" and "pairs" in best and not solver.out_of_time():
        pol = solver.polish(best)
        if pol is not None and pol["cost"] < best["cost"]:
            cands.append(pol)
            best = pol
    # final verification by the exact distance over all pairs
    mc = _min_clearance(shapes, best["X"], best["headings"])
    if shapes.kind != "point" and shapes.n > 1 and not mc >= clearance:
        raise SolverError("ipopt", best.get("ipopt_status", best["status"]),
                          f"the best answer fails the exact audit: min distance {mc!r} < clearance {clearance!r}")
    costs = {o: _expected(best["X"], forms, q, o)[0] for o in OBJECTIVES}
    if thesis_res is not None:
        info["thesis_cost"] = thesis_res.expected_cost
    info["best_start"] = best["start"]
    info["ipopt_status"] = best.get("ipopt_status", "")
    return SpecialFormationResult(
        positions=np.array(best["X"]),
        headings=np.array(best["headings"]),
        assignments=tuple(np.array(a) for a in best["assignments"]),
        expected_cost=float(best["cost"]),
        objective=objective,
        costs=costs,
        min_clearance=float(mc),
        clearance=clearance,
        status=best["status"],
        converged=True,
        solve_time=time.perf_counter() - t0,
        method="nlp",
        shape=shapes.kind,
        iterations=int(best["iterations"]),
        message=(f"NLP ({objective}): expected cost {best['cost']:.6g} from start {best['start']!r}, "
                 f"min clearance {mc:.4g} >= {clearance:g}, {len(cands)} candidate(s), {elapsed:.2f} s"),
        info=info,
    )


def _thesis(shapes: _Shapes, forms, q, objective, rng, kw, t0) -> SpecialFormationResult:
    from .thesis.anti_overlap import two_stage_reconfiguration

    res = two_stage_reconfiguration(
        shapes.positions, forms, q, shape=shapes.kind, a=shapes.a, b=shapes.b, headings=shapes.headings,
        kappa=kw["kappa"], eta=kw["eta"], mu=kw["mu"], epsilon=kw["epsilon"], max_iter=kw["max_iter"], seed=rng,
    )
    X = np.array(res.positions)
    cost, perms, _ = _expected(X, forms, q, objective)
    own = _expected(X, forms, q, objective, res.stage1.mappings)[0]
    mc = _min_clearance(shapes, X, shapes.headings)
    st2 = res.stage2
    status = "converged" if res.converged else "max_iter"
    msg = "Algorithm 10 (dot agents)" if st2 is None else st2.message
    info = {
        "theorem": res.theorem,
        "stage1_positions": res.stage1.positions.tolist(),
        "thesis_mappings": [m.tolist() for m in res.stage1.mappings],
        "expected_cost_thesis_mappings": own,
        "mapper": res.stage1.info,
    }
    if st2 is not None:
        info.update({"sweeps": st2.iterations, "moves": st2.n_moves, "history": list(st2.history),
                     "overlapping_pairs": [list(p) for p in st2.overlapping_pairs]})
    return SpecialFormationResult(
        positions=X,
        headings=shapes.headings.copy(),
        assignments=tuple(perms),
        expected_cost=cost,
        objective=objective,
        costs={o: _expected(X, forms, q, o)[0] for o in OBJECTIVES},
        min_clearance=float(mc),
        clearance=kw["epsilon"],
        status=status,
        converged=res.converged,
        solve_time=time.perf_counter() - t0,
        method="thesis",
        shape=shapes.kind,
        iterations=0 if st2 is None else st2.iterations,
        message=msg,
        info=info,
    )


__getattr__ = moved(__name__, {
    "run_problem": "optformation.runs.special_formation:run_problem",
    "reproduce_section_5_5": "optformation.runs.special_formation:reproduce_section_5_5",
    "ComparisonRow": "optformation.runs.special_formation:ComparisonRow",
    "ComparisonTable": "optformation.runs.special_formation:ComparisonTable",
    "TABLE_NOTES": "optformation.runs.special_formation:TABLE_NOTES",
})
