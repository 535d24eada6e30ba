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
    \max_j \|p_j - f^s_{\sigma^s(j)}\| & \text{"bottleneck" (time at unit speed)}
    \end{cases}

and for fixed :math:`P` the best :math:`\sigma^s` is an exact linear (or
bottleneck) assignment per formation (:func:`optformation.assignment.assign`;
``"bottleneck"`` is the word of ``assign``, ``"makespan"`` its deprecated
name here).  For point agents and "sumsq" the minimiser is the free-support
Wasserstein barycenter of the formations.  Shaped agents must not overlap:
every pair is kept at least ``d_safe`` apart by the exact distance (the word
of the safety filter; ``clearance`` is its deprecated name, and the measured
smallest distance of an answer is ``min_clearance``).

:func:`special_formation` dispatches by ``method`` through
:mod:`optformation.registry` (interface ``"special_formation"``, in the
style of qpsolvers' ``solve_function`` table): ``"nlp"`` is
:func:`special_formation_nlp` below, ``"thesis"`` the thesis's two-stage
heuristic (Algorithm 10 with Theorem 3 or 4,
``optformation.thesis.anti_overlap.special_formation_thesis``), which sits
beside this module and is never imported by it.  Every registered solver
takes one signature,

.. code-block:: python

    solver(agents, formations, probabilities, *, objective=None, d_safe=None,
           seed=0, params=None, **options) -> SpecialFormationResult

with its parameters in one dataclass of :mod:`optformation.params`
(:class:`~optformation.params.SpecialNLPParams`,
:class:`~optformation.params.SpecialThesisParams`), the one source of their
defaults and ranges; the helpers a solver needs (:func:`agent_shapes`,
:func:`formation_data`, :func:`resolve_params`, :func:`check_scene` (and
:func:`check_scene_of`),
:func:`evaluate`) are public to the package.  :func:`expected_cost`
evaluates any positions the same way.  The driver of problem kind
``special_formation`` and the Section 5.5 comparison live in
:mod:`optformation.runs.special_formation`.

The NLP (``method="nlp"``)
--------------------------
*Variables*: the positions :math:`p_j` (headings fixed; with
``free_headings=True`` the headings :math:`\phi_j` of non-circular agents
too), one angle :math:`\alpha_{jl}` per constrained pair of agents of which
at least one is not a circle, and for "bottleneck" one epigraph variable
:math:`z_s` per formation.

*Objective* (fixed assignments): "sumsq" is smooth.  "sum" and "bottleneck"
use the smoothed norm :math:`\|d\|_\epsilon = \sqrt{\|d\|^2 + \epsilon^2}`
(for "bottleneck" in the epigraph constraints :math:`\|p_j -
f^s_{\sigma^s(j)}\|_\epsilon \le z_s`, objective :math:`\sum_s q^s z_s`).
It is smooth everywhere, including where an agent sits on a slot (which is
where the weighted Fermat-Weber optimum of "sum" often is), adds no variables
or degenerate constraints (an epigraph :math:`t^2 \ge \|d\|^2` loses its
constraint qualification at :math:`t = 0`), and is within :math:`\epsilon`
of the norm, so the minimiser of the smoothed problem is within
:math:`N\epsilon` (sum) or :math:`\epsilon` (bottleneck) of the optimal
expected cost of the exact one.  :math:`\epsilon` = ``smoothing`` times the
median slot spacing (default 1e-2: smaller values made ipopt need up to 30
times more iterations on 200 agents for a change of the cost below 1e-5
relative); the best answer is re-solved once with :math:`\epsilon/100`
(``polish``, N <= 50) and kept if its exact cost is lower.  The cost reported
is always the exact one, recomputed afterwards.

*Constraints*, exact for the shapes with the gap :math:`c` = ``d_safe``:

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
so that ipopt's constraint tolerance cannot eat into the gap.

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
(for "sum" and "bottleneck"), random perturbations of the first; plus the
thesis's heuristic answer when cheap (``thesis_start``, by default for
shaped agents with N <= 20; reached through the registry, with its
:math:`\varepsilon` = ``d_safe``) and any user ``starts``.  Feasible starts are candidates themselves, so the answer is
never worse than them.

*Limits*: every ipopt call is bounded by ``ipopt_max_iter`` iterations
(default 3000) and ``ipopt_max_wall_time`` seconds (default 120); a call that
reaches a limit reports ipopt's status (``Maximum_Iterations_Exceeded``,
``Maximum_WallTime_Exceeded``), its iterate is kept only if it passes the
exact audit, and when no start gives a verified answer
:class:`~optformation.errors.SolverError` carries that status.
``time_limit`` bounds the whole search (no new start or alternation after
it).  Inputs whose scale makes the problem meaningless are rejected before
any solve (:func:`check_scene`): a ``d_safe`` more than
:data:`~optformation.params.D_SAFE_SCENE_RATIO` (1e6) times the extent of
the scene (such a gap overflowed ipopt's arithmetic and hung it for minutes
at 1e160 and beyond).

*Scale*: the solver's tolerances are absolute numbers tuned on scenes whose
slot spacing is of order 1-100, so a scene whose spacing lies outside
[1/16, 65536] is solved in units of a power of two (:func:`solve_scale`;
exact both ways): the answer of a scene scaled by :math:`2^m` is the scaled
answer, bit for bit (before, a scene scaled by 1e-10 came back verified
but with 3000 times the optimal cost, and one scaled by 1e10 took 70 times
longer).

*Large N*: only pairs that can come close are constrained: those whose
bounding discs are within ``neighbour_margin`` of each other at the start
(a k-d tree).  After each solve an exact audit of all pairs (bounding discs
prove the far pairs, the exact kernel measures the rest) adds every pair
closer than the margin and the solve is repeated, warm-started, until the
audit passes (``max_repairs``).

*Verification*: the returned positions are audited with the exact distance
(:func:`optformation.separation.pairwise_distances`; for two circles the
closed form :math:`|p_j - p_l| - r_j - r_l`) and every pair is at least
``d_safe`` apart, or :class:`~optformation.errors.SolverError` (carrying
ipopt's status) is raised.  Point agents have no shape and get no
constraint (the thesis: "no collision will occur among the dots");
``min_clearance`` is then the smallest distance between centres.

References
----------
.. [1] The thesis this package is built from, Chapter 5 ("Two-stage
   reconfiguration strategy for multi-agent systems"): Sections 5.2-5.5,
   Algorithm 10, Theorems 3-4, eqs. (5.6)-(5.61).
.. [2] A. Wächter and L. T. Biegler, "On the implementation of an
   interior-point filter line-search algorithm for large-scale nonlinear
   programming", Mathematical Programming 106(1), 25-57, 2006 (ipopt).
.. [3] J. A. E. Andersson, J. Gillis, G. Horn, J. B. Rawlings and M. Diehl,
   "CasADi: a software framework for nonlinear optimization and optimal
   control", Mathematical Programming Computation 11(1), 1-36, 2019.
.. [4] M. Cuturi and A. Doucet, "Fast computation of Wasserstein
   barycenters", Proceedings of the 31st International Conference on
   Machine Learning (ICML), PMLR 32(2), 685-693, 2014 (the free-support
   barycenter; POT's ``ot.lp.free_support_barycenter``: R. Flamary et al.,
   "POT: Python Optimal Transport", JMLR 22(78), 1-8, 2021).

Examples
--------
Point agents with the energy objective: the answer is the barycenter of the
assigned slots (closed form, no ipopt).

>>> import numpy as np
>>> from optformation.reconfiguration import special_formation, expected_cost
>>> F = [np.array([[0.0, 0.0], [4.0, 0.0]]), np.array([[0.0, 4.0], [4.0, 4.0]])]
>>> res = special_formation(np.array([[0.0, 0.0], [4.0, 0.0]]), F, [0.5, 0.5], objective="sumsq")
>>> res.positions.tolist(), res.expected_cost
([[0.0, 2.0], [4.0, 2.0]], 8.0)
>>> expected_cost(res.positions, F, [0.5, 0.5], objective="bottleneck")
2.0

Two unit circles that both want to be near the origin are kept ``d_safe``
apart (verified with the exact distance):

>>> from optformation.geometry import Circle
>>> res = special_formation([Circle((-5, 0), 1), Circle((5, 0), 1)], [np.array([[-0.5, 0.0], [0.5, 0.0]])], [1.0],
...                         objective="sumsq", d_safe=0.2)
>>> (res.positions.round(3) + 0.0).tolist(), round(res.min_clearance, 3), res.clearance_met, res.collided
([[-1.1, 0.0], [1.1, 0.0]], 0.2, True, False)

A gap far beyond the scene is refused before any solve:

>>> special_formation([Circle((-5, 0), 1), Circle((5, 0), 1)], [np.array([[-0.5, 0.0], [0.5, 0.0]])], [1.0],
...                   d_safe=1e300)  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
optformation.errors.ValidationError: d_safe=1e+300: is more than 1e+06 times the extent of the scene (12: ...
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.spatial import cKDTree

from . import registry
from ._deprecated import keyword_only, moved, warn_renamed
from ._validate import as_choice, as_permutation, as_points, as_rng, did_you_mean
from .errors import SolverError, ValidationError
from .geometry import Ellipse, EllipseArray
from .params import D_SAFE_SCENE_RATIO, SPECIAL_OBJECTIVES, SpecialNLPParams, as_objective
from .proximity import candidate_pairs, exact_pair_distances
from .separation import distances, pairwise_distances

__all__ = [
    "OBJECTIVES",
    "SpecialFormationResult",
    "expected_cost",
    "expected_costs",
    "optimal_assignments",
    "special_positions",
    "min_clearance",
    "special_formation",
    "special_formation_nlp",
]

#: the objectives of :func:`special_formation` (``"makespan"`` is accepted as
#: the deprecated name of ``"bottleneck"``)
OBJECTIVES: tuple[str, ...] = SPECIAL_OBJECTIVES

_OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
_LIMIT_STATUS = {"Maximum_Iterations_Exceeded": "ipopt_max_iter", "Maximum_WallTime_Exceeded": "ipopt_max_wall_time",
                 "Maximum_CpuTime_Exceeded": "ipopt_max_wall_time"}
PROBABILITY_TOL = 1e-9


# ---------------------------------------------------------------------------
# result
# ---------------------------------------------------------------------------

class RenamedKeys(dict):
    """A dict whose deprecated keys (``renamed``: old -> new) still read, with a DeprecationWarning.

    Only the new keys are stored (and written to JSON); ``d["makespan"]``
    returns ``d["bottleneck"]`` for one release.
    """

    def __init__(self, data: Any = (), renamed: dict | None = None, where: str = "result"):
        super().__init__(data)
        self._renamed = dict(renamed or {})
        self._where = where

    def __missing__(self, key):
        new = self.__dict__.get("_renamed", {}).get(key)
        if new is None or new not in self:
            raise KeyError(key)
        warn_renamed(self._where, key, new)
        return self[new]

    def get(self, key, default=None):
        try:
            return self[key]
        except KeyError:
            return default


def cost_table(values: dict) -> RenamedKeys:
    """The expected costs by objective; ``"makespan"`` still reads ``"bottleneck"`` (deprecated)."""
    return RenamedKeys(values, {"makespan": "bottleneck"}, "costs")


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
        ``"sum"``, ``"sumsq"`` or ``"bottleneck"``.
    costs : dict
        The expected cost under every objective (each with its own exact
        assignments); ``costs["makespan"]`` still reads ``"bottleneck"``
        (deprecated).
    min_clearance : float
        Smallest exact distance between two agents (0 when two overlap; the
        smallest distance between centres for point agents; ``inf`` for one
        agent).
    d_safe : float
        The gap that was required: ``nlp``: its ``d_safe``; ``thesis``:
        its ``d_safe``, by default the thesis's :math:`\varepsilon`.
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
    clearance_met : bool
        ``min_clearance >= d_safe`` (always for ``nlp``, which raises
        otherwise; the thesis's heuristic does not guarantee it: Theorem 4
        only separates the ellipses).  True for point agents and for one agent
        (no pair to keep apart).
    warnings : tuple of str
        What a reader must know about this answer, e.g. ``"the thesis's
        heuristic does not guarantee the clearance: 0.0194 < 0.2"``.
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
    d_safe: float
    status: str
    converged: bool
    solve_time: float
    method: str
    shape: str
    iterations: int = 0
    message: str = ""
    clearance_met: bool = True
    warnings: tuple = ()
    info: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def n(self) -> int:
        return int(self.positions.shape[0])

    @property
    def collided(self) -> bool:
        """True when two shaped agents overlap in this answer (exact distance 0); the word of simulation summaries."""
        return self.shape != "point" and self.n > 1 and not self.min_clearance > 0.0

    @property
    def overlapping(self) -> bool:
        """Deprecated name of :attr:`collided`."""
        warn_renamed("SpecialFormationResult", "overlapping", "collided")
        return self.collided

    @property
    def clearance(self) -> float:
        """Deprecated name of :attr:`d_safe` (the required gap; the measured one is :attr:`min_clearance`)."""
        warn_renamed("SpecialFormationResult", "clearance", "d_safe")
        return self.d_safe

    def to_dict(self) -> dict:
        """Plain JSON-ready fields (assignments 0-based, as in the library).

        The old key ``"clearance"`` still reads ``"d_safe"`` (deprecated).
        """
        return RenamedKeys({
            "method": self.method,
            "objective": self.objective,
            "shape": self.shape,
            "positions": self.positions.tolist(),
            "headings": self.headings.tolist(),
            "headings_deg": np.degrees(self.headings).tolist(),
            "assignments": [np.asarray(a).tolist() for a in self.assignments],
            "expected_cost": self.expected_cost,
            "costs": cost_table(self.costs),
            "min_clearance": self.min_clearance,
            "d_safe": self.d_safe,
            "clearance_met": bool(self.clearance_met),
            "collided": bool(self.collided),
            "warnings": list(self.warnings),
            "status": self.status,
            "converged": self.converged,
            "solve_time": self.solve_time,
            "iterations": self.iterations,
            "message": self.message,
        }, {"clearance": "d_safe"}, "SpecialFormationResult.to_dict()")


# ---------------------------------------------------------------------------
# inputs (public to the package: the helpers of every registered solver)
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class AgentShapes:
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


def agent_shapes(agents: Any) -> AgentShapes:
    """Accept Ellipse sequences, an EllipseArray, problem ``Agents``, an :class:`AgentShapes` or an (N, 2) array of points."""
    if isinstance(agents, AgentShapes):
        return agents
    if all(hasattr(agents, k) for k in ("positions", "semi_axes", "headings", "shape")):  # problem Agents
        a, b = agents.semi_axes
        return AgentShapes(np.array(agents.positions, dtype=float), np.array(a, float), np.array(b, float),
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
        return AgentShapes(np.array(agents.centers), a, b, np.array(agents.headings), kind)
    if isinstance(agents, (list, tuple)) and any(isinstance(e, Ellipse) for e in agents):
        raise ValidationError("agents", agents, "must be all Ellipse, or an (N, 2) array of points")
    P = as_points("agents", agents)
    z = np.zeros(P.shape[0])
    return AgentShapes(np.array(P, dtype=float), z, z.copy(), z.copy(), "point")


def formation_data(formations: Any, probabilities: Any, n: int):
    """``(forms, q)``: the formations as (n, 2) float arrays and the probabilities, validated."""
    if isinstance(formations, np.ndarray) and formations.ndim == 2:
        raise ValidationError("formations", formations, "must be a sequence of (N, 2) arrays (one per formation)")
    try:
        forms = list(formations)
    except TypeError:
        raise ValidationError("formations", formations, "must be a sequence of (N, 2) arrays") from None
    if not forms:
        raise ValidationError("formations", formations, "must contain at least one formation")
    forms = [np.array(as_points(f"formations[{s}]", F, n=n), dtype=float) for s, F in enumerate(forms)]
    from ._validate import as_array

    q = as_array("probabilities", probabilities, shape=(len(forms),), nonnegative=True)
    total = math.fsum(q.tolist())
    if abs(total - 1.0) > PROBABILITY_TOL:
        raise ValidationError("probabilities", probabilities, f"must sum to 1 within {PROBABILITY_TOL:g}, got {total!r}")
    return forms, np.array(q, dtype=float)


def resolve_params(cls, params: Any, *, method: str, options: dict, **explicit) -> Any:
    """The parameter dataclass ``cls`` of a special-formation solver, from ``params`` or from keywords.

    ``explicit`` are the named keywords of the entry point (``objective``,
    ``d_safe``; ``None`` = not given), ``options`` the rest.  ``params`` and
    any keyword given together is a :class:`ValidationError` (not a silent
    override); an option that is not a field of ``cls`` is one too, naming
    it, with "did you mean" and, when it belongs to the other method, which.
    Deprecated names (``cls.renamed``) warn and map to the new ones.
    """
    given = {k: v for k, v in explicit.items() if v is not None}
    if params is not None:
        if not isinstance(params, cls):
            owner = getattr(type(params), "method_name", "")
            hint = f" (it holds the parameters of method {owner!r})" if owner else ""
            raise ValidationError("params", params, f"must be a {cls.__name__} for method {method!r}{hint}")
        both = {**given, **options}
        if both:
            key = next(iter(both))
            raise ValidationError(key, both[key], f"is given together with params=: set it in the parameters "
                                  f"(params.replace({key}=...)) or leave params out")
        return params
    names = [f.name for f in dataclasses.fields(cls)]
    renamed = getattr(cls, "renamed", {})
    kwargs = dict(given)
    used: dict[str, str] = {}
    for key, value in options.items():
        new = renamed.get(key, key)
        if new not in names:
            reason = f"is not an option of method {method!r}"
            for other in registry.names("special_formation"):
                ocls = _params_class(other)
                if other != method and ocls is not None and (key in {f.name for f in dataclasses.fields(ocls)}
                                                             or key in getattr(ocls, "renamed", {})):
                    reason += f" (it is one of method {other!r})"
                    break
            else:
                reason += did_you_mean(key, names + list(renamed))
            raise ValidationError(key, value, reason + "; its options: " + ", ".join(names))
        if new != key:
            if new in kwargs or new in options:
                raise ValidationError(key, value, f"is the deprecated name of {new!r}, which is given too")
            warn_renamed(f"special_formation(method={method!r})", key, new, stacklevel=4)
            used[new] = key
        kwargs[new] = value
    try:
        return cls(**kwargs)
    except ValidationError as exc:
        if exc.field in used:
            raise ValidationError(used[exc.field], exc.value, exc.reason) from None
        raise


def check_scene_of(cls, options: dict, shapes: AgentShapes, forms, gap: float, *, field: str) -> float:
    """:func:`check_scene`, its error naming ``field`` as the caller wrote it (a deprecated name of ``options``)."""
    try:
        return check_scene(shapes, forms, gap, field=field)
    except ValidationError as exc:
        old = next((o for o, new in getattr(cls, "renamed", {}).items() if new == field and o in options), None)
        if old is None:
            raise
        raise ValidationError(old, exc.value, exc.reason) from None


def _params_class(method: str):
    from .params import METHODS

    cls = METHODS.get(method)
    return cls if cls is not None and getattr(cls, "method_name", None) == method else None


def scene_extent(shapes: AgentShapes, forms: Sequence[np.ndarray]) -> float:
    r"""The extent :math:`L` of a special-formation scene.

    :math:`L` = the diagonal of the bounding box of the agents' current
    positions and of every formation slot, plus twice the largest bounding
    radius of an agent.
    """
    pts = np.vstack(list(forms) + [shapes.positions])
    with np.errstate(over="ignore", invalid="ignore"):
        span = pts.max(axis=0) - pts.min(axis=0)
    return float(math.hypot(float(span[0]), float(span[1]))) + 2.0 * float(shapes.radii.max())


def check_scene(shapes: AgentShapes, forms: Sequence[np.ndarray], gap: float, *, field: str = "d_safe") -> float:
    r"""Reject a required gap that makes the problem meaningless at the scale of the scene; return :math:`L`.

    The bound is ``gap`` :math:`\le` :data:`~optformation.params.D_SAFE_SCENE_RATIO`
    :math:`\cdot L` (1e6 :math:`L`), :math:`L` from :func:`scene_extent`.  A
    larger gap spreads the agents over a region more than a million times the
    size of everything the problem is about: the formations then sit below
    the resolution of the solution (the NLP's constraint margin is 1e-6 of
    the slot spacing and ipopt's tolerance 1e-8), so the answer would be a
    spreading pattern that no longer depends on the formations, and from
    about 1e150 its squared distances overflow double precision (such gaps
    hung ipopt inside one iteration).  Point agents and a single agent have
    no pair to keep apart and are not checked.

    Raises
    ------
    ValidationError
        Naming ``field`` and saying why.
    """
    if shapes.kind == "point" or shapes.n < 2:
        return math.nan
    L = scene_extent(shapes, forms)
    if not math.isfinite(L):
        raise ValidationError("formations", "(extent overflows)",
                              "the agents and formation slots span more than double precision can represent")
    if not gap <= D_SAFE_SCENE_RATIO * L:
        raise ValidationError(field, gap, f"is more than {D_SAFE_SCENE_RATIO:g} times the extent of the scene "
                              f"({L:.3g}: the bounding box of the agents and the formation slots plus the largest "
                              "agent): the formations would lie below the resolution of the solution; "
                              "use a gap at the scale of the agents")
    return L


# ---------------------------------------------------------------------------
# assignment and expected cost
# ---------------------------------------------------------------------------

def _assign(P: np.ndarray, F: np.ndarray, objective: str) -> np.ndarray:
    from .assignment import assign

    return np.array(assign(P, F, cost=objective).permutation, dtype=np.int64)


def _formation_cost(P: np.ndarray, F: np.ndarray, perm: np.ndarray, objective: str) -> float:
    d = np.hypot(*(P - F[perm]).T)
    if objective == "sum":
        return float(d.sum())
    if objective == "sumsq":
        return float(np.dot(d, d))
    return float(d.max())


@keyword_only
def optimal_assignments(positions: Any, formations: Sequence[Any], *, objective: str = SpecialNLPParams.objective) -> tuple:
    """The exact assignment of ``objective`` per formation (bottleneck for ``"bottleneck"``)."""
    objective = as_objective(objective)
    P = as_points("positions", positions)
    return tuple(_assign(P, np.asarray(F, dtype=float), objective) for F in formations)


def _expected(P, forms, q, objective, assignments=None):
    if assignments is None:
        assignments = tuple(_assign(P, F, objective) for F in forms)
    per = np.array([_formation_cost(P, F, m, objective) for F, m in zip(forms, assignments)])
    return float(np.dot(q, per)), tuple(assignments), per


def evaluate(P: np.ndarray, forms, q, objective: str, assignments=None):
    """``(expected_cost, assignments, per_formation)`` of validated data (exact assignments unless given)."""
    return _expected(np.asarray(P, dtype=float), forms, q, objective, assignments)


@keyword_only
def expected_cost(
    positions: Any,
    formations: Sequence[Any],
    probabilities: Any,
    *,
    objective: str = SpecialNLPParams.objective,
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
    objective : {"sum", "sumsq", "bottleneck"}
        Sum of distances, sum of squared distances, or largest distance
        (``"makespan"``: deprecated name of ``"bottleneck"``).
    assignments : sequence of permutations, optional
        :math:`\sigma^s` (``perm[i]`` = slot of agent i); default the exact
        optimal ones (linear assignment; bottleneck for ``"bottleneck"``).

    Examples
    --------
    >>> expected_cost([[0, 0], [2, 0]], [[[0, 1], [2, 1]], [[0, 3], [2, 3]]], [0.5, 0.5], objective="sum")
    4.0
    """
    objective = as_objective(objective)
    P = as_points("positions", positions)
    forms, q = formation_data(formations, probabilities, P.shape[0])
    if assignments is not None:
        if len(assignments) != len(forms):
            raise ValidationError("assignments", assignments, f"must have one permutation per formation ({len(forms)})")
        assignments = tuple(as_permutation(f"assignments[{s}]", m, P.shape[0]) for s, m in enumerate(assignments))
    return _expected(P, forms, q, objective, assignments)[0]


def expected_costs(positions: Any, formations: Sequence[Any], probabilities: Any) -> dict:
    """:func:`expected_cost` under every objective, each with its own exact assignments."""
    return cost_table({o: expected_cost(positions, formations, probabilities, objective=o) for o in OBJECTIVES})


# ---------------------------------------------------------------------------
# exact audit
# ---------------------------------------------------------------------------

def _pair_distances(shapes: AgentShapes, P: np.ndarray, headings: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Exact distances of the pairs ``(i, j)`` (:func:`optformation.proximity.exact_pair_distances`:
    closed form for two circles, the exact kernel otherwise)."""
    return exact_pair_distances(P, shapes.a, shapes.b, headings, i, j).distance


def _min_clearance(shapes: AgentShapes, P: np.ndarray, headings: np.ndarray) -> float:
    """Smallest exact distance between two agents (centre distance for points)."""
    n = shapes.n
    if n < 2:
        return math.inf
    if shapes.kind == "point":
        d, _ = cKDTree(P).query(P, k=2)
        return float(d[:, 1].min())
    if shapes.kind == "ellipse" and n <= 400 and not np.any(shapes.circle):
        D = pairwise_distances(shapes.ellipses(P, headings))
        iu = np.triu_indices(n, 1)
        return float(D[iu].min())
    # a pair of nearest centres bounds the minimum from above (U); a pair
    # whose bounding discs are more than U apart cannot attain it
    R = shapes.radii
    tree = cKDTree(P)
    _, nn = tree.query(P, k=2)
    i0 = np.arange(n)
    lo, hi = np.minimum(i0, nn[:, 1]), np.maximum(i0, nn[:, 1])
    U = float(_pair_distances(shapes, P, headings, lo, hi).min())
    if not U > 0.0:
        return 0.0
    pairs = candidate_pairs(P, R, U, tree=tree)
    return float(min(U, _pair_distances(shapes, P, headings, pairs[:, 0], pairs[:, 1]).min(initial=math.inf)))


def _audit(shapes: AgentShapes, P: np.ndarray, headings: np.ndarray, clearance: float, near: float):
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
    d = _pair_distances(shapes, P, headings, i, j)
    viol = d < clearance
    nr = d < near
    return (np.column_stack([i[viol], j[viol]]).astype(np.int64),
            np.column_stack([i[nr], j[nr]]).astype(np.int64), float(d.min()))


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

    def __init__(self, shapes: AgentShapes, q: np.ndarray, objective: str, pairs: np.ndarray,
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
            pass  # the status below says why
        try:
            stats = opti.stats()
        except RuntimeError as exc:  # ipopt never started (e.g. an option it refused)
            raise SolverError("ipopt", "not_started", f"ipopt did not start: {str(exc).strip().splitlines()[-1]}") from None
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


def _slot_spacing(forms: Sequence[np.ndarray]) -> float:
    """The median over the formations of the median distance from a slot to its nearest other slot (0 if none)."""
    spacing = []
    for F in forms:
        if F.shape[0] >= 2:
            d, _ = cKDTree(F).query(F, k=2)
            spacing.append(float(np.median(d[:, 1])))
    return float(np.median(spacing)) if spacing else 0.0


#: slot spacings for which the NLP is solved as given (outside: in scaled units, see :func:`solve_scale`)
_UNSCALED = (2.0 ** -4, 2.0 ** 16)


def solve_scale(shapes: AgentShapes, forms: Sequence[np.ndarray]) -> float:
    r"""The power of two :math:`s` by which the NLP divides the scene before it is solved.

    The solver's tolerances (ipopt's ``tol`` 1e-8 and constraint tolerance
    1e-9, the box padding, the floor of the relative alternation test) are
    absolute numbers, tuned on scenes whose slot spacing is of order 1-100.
    A scene whose median slot spacing lies outside [1/16, 65536] (the
    spacing of :func:`_slot_spacing`, or the scene's extent when the
    formations have single slots) is solved in units of :math:`s = 2^{k}`
    with the scaled spacing in [4, 8): positions, sizes, ``d_safe`` and the
    starts are divided by :math:`s` and the answer multiplied back.  A
    power of two makes both steps exact in floating point, so the answer of
    a scene scaled by :math:`2^m` is the scaled answer, bit for bit; inside
    the range :math:`s = 1` and nothing changes.
    """
    sp = _slot_spacing(forms)
    if not (sp > 0 and math.isfinite(sp)):
        sp = scene_extent(shapes, forms)
    if not (sp > 0 and math.isfinite(sp)) or _UNSCALED[0] <= sp <= _UNSCALED[1]:
        return 1.0
    return math.ldexp(1.0, math.floor(math.log2(sp)) - 2)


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
        sp = _slot_spacing(forms)
        self.spacing = sp if sp > 0 else 1.0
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
            "max_wall_time": opts["max_wall_time"],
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
    agents' own, ``headings`` too.  ``inf`` for fewer than two agents.  Two
    circles are measured in closed form, :math:`|p_j - p_l| - r_j - r_l`
    (0 when they overlap), any other pair by the exact kernel.

    Examples
    --------
    >>> from optformation.geometry import Circle
    >>> min_clearance([Circle((0, 0), 1), Circle((3, 0), 1e-300)])
    2.0
    """
    shapes = agent_shapes(agents)
    P = shapes.positions if positions is None else as_points("positions", positions, n=shapes.n)
    H = shapes.headings if headings is None else np.asarray(headings, dtype=float)
    return _min_clearance(shapes, P, H)


def clearance_verdict(shapes: AgentShapes, mc: float, gap: float, *, who: str, tol: float = 0.0) -> tuple[bool, tuple]:
    """``(clearance_met, warnings)`` of an answer with smallest exact distance ``mc`` against the gap ``gap``.

    ``tol`` is the solver's own stopping tolerance on the gap (the thesis's
    Theorem 3 stops at 1e-9); point agents and one agent always meet it.
    """
    if shapes.kind == "point" or shapes.n < 2:
        return True, ()
    warns = []
    if not mc > 0.0:
        warns.append(f"agents overlap in this answer (smallest exact distance {mc:g})")
    met = bool(mc >= gap - tol)
    if not met:
        shown = f"{mc:.3g}"
        if float(shown) >= gap:
            shown = repr(float(mc))
        warns.append(f"{who} does not guarantee the clearance: {shown} < {gap:g}")
    return met, tuple(warns)


# ---------------------------------------------------------------------------
# the NLP entry point (registered as "nlp")
# ---------------------------------------------------------------------------

def special_formation_nlp(
    agents: Any,
    formations: Sequence[Any],
    probabilities: Any,
    *,
    objective: str | None = None,
    d_safe: float | None = None,
    seed: Any = 0,
    params: SpecialNLPParams | None = None,
    **options: Any,
) -> SpecialFormationResult:
    r"""The special formation as a constrained NLP (casadi + ipopt), verified by the exact distance.

    The solver registered as ``"nlp"`` (see the module docstring for the
    method); the arguments are those of :func:`special_formation`, the
    options the fields of :class:`~optformation.params.SpecialNLPParams`
    (``free_headings``, ``n_starts``, ``starts``, ``thesis_start``,
    ``max_alternations``, ``ipopt_max_iter``, ``ipopt_max_wall_time``,
    ``tol``, ``smoothing``, ``alternation_tol``, ``patience``, ``polish``,
    ``time_limit``, ``all_pairs_max``, ``neighbour_margin``,
    ``max_repairs``), with their defaults and ranges.

    Raises
    ------
    ValidationError
        Bad input, an unknown option, ``params`` together with a keyword, or
        a ``d_safe`` beyond :func:`check_scene`'s bound.
    SolverError
        No start gave a verified non-overlapping answer; carries ipopt's
        status (e.g. ``Maximum_Iterations_Exceeded``,
        ``Maximum_WallTime_Exceeded``).
    """
    t0 = time.perf_counter()
    p = resolve_params(SpecialNLPParams, params, method="nlp", options=options, objective=objective, d_safe=d_safe)
    objective, clearance = p.objective, p.d_safe
    shapes = agent_shapes(agents)
    forms, q = formation_data(formations, probabilities, shapes.n)
    check_scene_of(SpecialNLPParams, options, shapes, forms, clearance, field="d_safe")
    extra = [] if p.starts is None else [as_points(f"starts[{k}]", s, n=shapes.n) for k, s in enumerate(p.starts)]
    # the scene in the solver's units (a power of two: exact; 1 for ordinary scenes)
    scale = solve_scale(shapes, forms)
    shapes0, forms0, clearance0 = shapes, forms, clearance
    if scale != 1.0:
        shapes = AgentShapes(shapes.positions / scale, shapes.a / scale, shapes.b / scale, shapes.headings, shapes.kind)
        forms = [F / scale for F in forms]
        clearance = clearance / scale
        extra = [x / scale for x in extra]
    opts = {
        "max_alternations": p.max_alternations,
        "max_iter": p.ipopt_max_iter,
        "max_wall_time": p.ipopt_max_wall_time,
        "tol": p.tol,
        "smoothing": p.smoothing,
        "all_pairs_max": p.all_pairs_max,
        "neighbour_margin": None if p.neighbour_margin is None else p.neighbour_margin / scale,
        "max_repairs": p.max_repairs,
        "alternation_tol": (1e-12 if shapes.kind == "point" else (1e-5 if shapes.n <= 50 else 1e-4))
        if p.alternation_tol is None else p.alternation_tol,
        "patience": p.patience,
        "deadline": None if p.time_limit is None else t0 + p.time_limit,
    }
    n_starts = p.n_starts
    if n_starts == "auto":
        n_starts = 4 if shapes.n <= 10 else (2 if shapes.n <= 50 else 1)
    use_thesis = (shapes.kind != "point" and shapes.n <= 20) if p.thesis_start == "auto" else bool(p.thesis_start)

    thesis_res = None
    thesis_skipped = ""
    if use_thesis:
        # the registered thesis solver with this seed and its epsilon = d_safe
        # (its clearance; the defaults agree): the same answer as
        # method="thesis" (its stream is the first child of the seed's).  A
        # start, not a requirement: when its parameters do not fit the scene it
        # is skipped, and said so in info["starts"].
        from .params import SpecialThesisParams

        thesis = registry.get("special_formation", "thesis")
        tp = SpecialThesisParams(objective=objective, **({"epsilon": clearance0} if clearance0 > 0 else {}))
        try:
            thesis_res = thesis(shapes0, forms0, q, seed=seed, params=tp)
        except ValidationError as exc:
            thesis_skipped = f"skipped ({exc})"
    rng_random = as_rng(seed).spawn(2)[1]

    solver = _Solver(shapes, forms, q, objective, clearance, p.free_headings, opts)
    P = shapes.positions
    a0 = tuple(_assign(P, F, objective) for F in forms)
    start_list = [("barycenter", special_positions(forms, q, a0), a0, False)]
    if thesis_res is not None:
        start_list.append(("thesis", thesis_res.positions / scale, None, True))
    for k, s in enumerate(extra):
        start_list.append((f"user{k}", s, None, True))
    n_own = n_starts
    if objective != "sumsq" and n_own >= 2:
        # the energy optimum (smooth, quick) as a start for "sum" and "bottleneck"
        sq = _Solver(shapes, forms, q, "sumsq", clearance, p.free_headings, opts)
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
    statuses = {"thesis": thesis_skipped} if thesis_skipped else {}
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
    info = {"starts": statuses, "log": solver.log, "smoothing_eps": solver.eps * scale, "spacing": solver.spacing * scale,
            "n_candidates": len(cands)}
    if not cands:
        last = next((e[1] for e in reversed(solver.log) if e[0] == "ipopt"), "not_run")
        limits = sorted({_LIMIT_STATUS[e[1]] for e in solver.log if e[0] == "ipopt" and e[1] in _LIMIT_STATUS})
        hint = ""
        if limits:
            hint = "; ipopt reached its limit " + " and ".join(
                f"{k}={getattr(p, k):g}" for k in limits) + " (raise it, or give time)"
        raise SolverError("ipopt", last, "no start gave a special formation that passes the exact non-overlap audit "
                          f"(d_safe {clearance0:g}); starts: {statuses}{hint}")
    best = min(cands, key=lambda c: c["cost"])
    polish = shapes.n <= 50 if p.polish == "auto" else p.polish
    if polish and objective != "sumsq" and "pairs" in best and not solver.out_of_time():
        pol = solver.polish(best)
        if pol is not None and pol["cost"] < best["cost"]:
            cands.append(pol)
            best = pol
    # back to the caller's units (exact), then the final verification by the
    # exact distance over all pairs and the exact costs, on the given data
    shapes, forms, clearance = shapes0, forms0, clearance0
    X = np.array(best["X"]) * scale
    mc = _min_clearance(shapes, X, best["headings"])
    if shapes.kind != "point" and shapes.n > 1 and not mc >= clearance:
        raise SolverError("ipopt", best.get("ipopt_status", best["status"]),
                          f"the best answer fails the exact audit: min distance {mc!r} < d_safe {clearance!r}")
    cost, perms, _ = _expected(X, forms, q, objective)
    costs = {o: _expected(X, forms, q, o)[0] for o in OBJECTIVES}
    if thesis_res is not None:
        info["thesis_cost"] = thesis_res.expected_cost
    info["best_start"] = best["start"]
    info["ipopt_status"] = best.get("ipopt_status", "")
    info["scale"] = scale
    met, warns = clearance_verdict(shapes, mc, clearance, who="the NLP")
    best = {**best, "cost": cost}
    return SpecialFormationResult(
        positions=X,
        headings=np.array(best["headings"]),
        assignments=tuple(np.array(a) for a in perms),
        expected_cost=float(cost),
        objective=objective,
        costs=cost_table(costs),
        min_clearance=float(mc),
        d_safe=clearance,
        status=best["status"],
        converged=True,
        solve_time=time.perf_counter() - t0,
        method="nlp",
        shape=shapes.kind,
        iterations=int(best["iterations"]),
        message=(f"NLP ({objective}): expected cost {best['cost']:.6g} from start {best['start']!r}, "
                 f"min clearance {mc:.4g} >= d_safe {clearance:g}, {len(cands)} candidate(s), {elapsed:.2f} s"),
        clearance_met=met,
        warnings=warns,
        info=info,
    )


# ---------------------------------------------------------------------------
# the public entry point
# ---------------------------------------------------------------------------

@keyword_only
def special_formation(
    agents: Any,
    formations: Sequence[Any],
    probabilities: Any,
    *,
    objective: str | None = None,
    method: str | None = None,
    d_safe: float | None = None,
    seed: Any = 0,
    params: Any = None,
    **options: Any,
) -> SpecialFormationResult:
    r"""The special formation of Chapter 5: the NLP, or the thesis's two-stage heuristic.

    Dispatches to ``registry.get("special_formation", method)`` with one
    signature for every solver (the module docstring says which).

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
    objective : {"sum", "sumsq", "bottleneck"}, optional
        Expected total distance (the thesis's, Section 5.2; the default of
        :mod:`optformation.params`), expected energy (for points: the W2
        barycenter) or expected reconfiguration time at unit speed.
        ``"makespan"``: deprecated name of ``"bottleneck"``.
    method : {"nlp", "thesis"}, optional
        ``"nlp"`` (the default, or the method of ``params``):
        :func:`special_formation_nlp`.  ``"thesis"``: Algorithm 10 and, for
        circles, Theorem 3 (Remark 7) or, for ellipses, Theorem 4 (Remark 8)
        (``optformation.thesis.anti_overlap.special_formation_thesis``); its
        result is evaluated under ``objective`` with exact assignments.
    d_safe : float, optional
        The gap between agents (exact distance, >= 0).  ``nlp``: kept
        (default 0.2, :class:`~optformation.params.SpecialNLPParams`);
        ``thesis``: the gap the answer is judged against (default its
        :math:`\varepsilon`).  At most 1e6 times the extent of the scene
        (:func:`check_scene`).  ``clearance`` is its deprecated name.
    seed : int or Generator
        All randomness (random starts; the thesis's random mapping).
    params : SpecialNLPParams or SpecialThesisParams, optional
        All parameters of the method at once; giving a keyword for one of
        them as well is a :class:`~optformation.errors.ValidationError` (not a
        silent override).
    **options
        The other fields of the method's parameter dataclass
        (:class:`~optformation.params.SpecialNLPParams`: ``free_headings``,
        ``n_starts``, ``starts``, ``thesis_start``, ``ipopt_max_iter``,
        ``ipopt_max_wall_time``, ``time_limit``, ...;
        :class:`~optformation.params.SpecialThesisParams`: ``kappa``,
        ``eta``, ``mu``, ``epsilon``, ``max_iter``).  An unknown option is a
        :class:`~optformation.errors.ValidationError` naming it.

    Returns
    -------
    SpecialFormationResult

    Raises
    ------
    ValidationError
        Bad input.
    SolverError
        ``nlp`` found no verified non-overlapping answer (carries ipopt's status).

    Notes
    -----
    Deprecated (one release, with a DeprecationWarning): ``clearance=`` for
    ``d_safe=``, ``max_iter=`` (nlp) for ``ipopt_max_iter=``,
    ``thesis_max_iter=`` for ``max_iter=`` (thesis), the objective
    ``"makespan"``, and passing ``objective``, ``method``, ``clearance``,
    ``seed`` by position.
    """
    owner = getattr(type(params), "method_name", None) if params is not None else None
    if method is None:
        method = owner if owner in registry.names("special_formation") else "nlp"
    method = as_choice("method", method, registry.names("special_formation"))
    if owner is not None and owner != method:
        raise ValidationError("params", params, f"holds the parameters of method {owner!r}, not of method {method!r}")
    solver = registry.get("special_formation", method)
    return solver(agents, formations, probabilities, objective=objective, d_safe=d_safe, seed=seed,
                  params=params, **options)


__getattr__ = moved(__name__, {
    "run_problem": "optformation.runs.special_formation:run_problem",
    "reproduce_section_5_5": "optformation.runs.special_formation:reproduce_section_5_5",
    "ComparisonRow": "optformation.runs.special_formation:ComparisonRow",
    "ComparisonTable": "optformation.runs.special_formation:ComparisonTable",
    "TABLE_NOTES": "optformation.runs.special_formation:TABLE_NOTES",
})
