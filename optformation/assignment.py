r"""Exact mapping of agents to formation slots, and the mapper interface.

A *mapping* sends agent :math:`i` to formation slot :math:`\pi(i)`
(``perm[i]``, 0-based).  The thesis searches the :math:`n!` mappings at random
(Algorithm 4, Section 3.4, Section 5.2) for the one that minimises the total
moving distance

.. math::

    L(\pi) = \sum_{i=1}^{N} |p_i - f_{\pi(i)}|
    \qquad \text{(eqs. 2.22, 3.21, 5.9)}.

That is a linear assignment problem, solved exactly in :math:`O(n^3)` by
:func:`assign` (scipy's ``linear_sum_assignment``).  :func:`assign` also solves
the energy cost :math:`\sum_i |p_i - f_{\pi(i)}|^2` and the bottleneck cost
:math:`\max_i |p_i - f_{\pi(i)}|` (the reconfiguration time at equal top
speed), and the displacement-based formation of eqs. (2.10)-(2.11), in which
the formation may be translated by an offset :math:`c`.

The second half of the module is the interface that makes every mapper, exact
or heuristic, swappable (see ``DEVELOPERS.md``): :class:`Mapper` with
``reset`` / ``step`` / ``solve``, :class:`MappingContext`, :class:`MapperStats`,
:class:`ExactMapper` and :class:`FixedMapper`.  The thesis's heuristics live in
:mod:`optformation.thesis.mappers`.

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide (Algorithm 4,
   Sections 3.4 and 5.2: the random mappers this module's exact assignment replaces).
.. [2] R. Burkard, M. Dell'Amico and S. Martello, *Assignment Problems*,
   SIAM, 2009 (linear and bottleneck assignment, threshold algorithms).
.. [3] D. F. Crouse, "On implementing 2D rectangular assignment
   algorithms", IEEE Trans. Aerospace and Electronic Systems 52 (2016)
   1679-1696 (the algorithm of ``scipy.optimize.linear_sum_assignment``).
.. [4] M. Turpin, N. Michael and V. Kumar, "CAPT: Concurrent assignment and
   planning of trajectories for multiple robots", Int. J. Robotics Research
   33 (2014) 98-112 (the ``sumsq`` cost).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_flow
from scipy.spatial.distance import cdist

from . import registry
from ._validate import as_agents_and_slots, as_array, as_bool, as_choice, as_float, as_int, as_permutation, as_rng
from ._deprecated import keyword_only, moved
from .errors import SolverError, ValidationError

__all__ = [
    "COSTS",
    "AssignmentResult",
    "assign",
    "DistanceCost",
    "distance_cost",
    "sum_of_distances_cost",
    "MapperStats",
    "MappingContext",
    "MappingResult",
    "Mapper",
    "ExactMapper",
    "FixedMapper",
    "make_mapper",
]

#: The costs understood by :func:`assign` and :func:`distance_cost`.
COSTS: tuple[str, ...] = ("sum", "sumsq", "bottleneck")


# ---------------------------------------------------------------------------
# validation helpers
# ---------------------------------------------------------------------------


def _offset(value: Any) -> np.ndarray:
    if value is None:
        return np.zeros(2)
    return as_array("offset", value, shape=(2,)).astype(float)


# ---------------------------------------------------------------------------
# exact assignment
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class AssignmentResult:
    r"""Result of :func:`assign`.

    Attributes
    ----------
    permutation : ndarray of int, shape (N,)
        Agent ``i`` goes to formation slot ``permutation[i]`` (0-based).
    cost : float
        The optimised cost: :math:`\sum_i d_i` (``"sum"``),
        :math:`\sum_i d_i^2` (``"sumsq"``) or :math:`\max_i d_i`
        (``"bottleneck"``), with
        :math:`d_i = |p_i - (f_{\pi(i)} + c)|`.
    offset : ndarray, shape (2,)
        The translation :math:`c` applied to the formation (zero unless
        ``free_translation``).
    cost_name : str
        ``"sum"``, ``"sumsq"`` or ``"bottleneck"``.
    distances : ndarray, shape (N,)
        Per-agent distances :math:`d_i`.
    targets : ndarray, shape (N, 2)
        The target of each agent, :math:`f_{\pi(i)} + c`.
    free_translation : bool
        Whether the formation was allowed to translate.
    exact : bool
        True when the result is a proven global optimum (always, except the
        alternating translation/assignment of ``free_translation`` with
        ``"sum"``, ``"bottleneck"`` and rectangular ``"sumsq"``, which give a
        local optimum).
    iterations : int
        Rounds of the translation/assignment alternation (0 when none ran).
    history : tuple of float
        The cost after each round of the alternation (non-increasing).
    """

    permutation: np.ndarray
    cost: float
    offset: np.ndarray
    cost_name: str
    distances: np.ndarray
    targets: np.ndarray
    free_translation: bool = False
    exact: bool = True
    iterations: int = 0
    history: tuple[float, ...] = ()

    @property
    def total_distance(self) -> float:
        """:math:`\\sum_i d_i`, the thesis's :math:`L` (eq. 2.22)."""
        return float(self.distances.sum())

    @property
    def max_distance(self) -> float:
        """:math:`\\max_i d_i`, the reconfiguration time at unit top speed."""
        return float(self.distances.max())

    @property
    def sum_of_squares(self) -> float:
        """:math:`\\sum_i d_i^2`."""
        return float(np.dot(self.distances, self.distances))


def _perm_from_lsa(C: np.ndarray) -> np.ndarray:
    rows, cols = linear_sum_assignment(C)
    perm = np.empty(C.shape[0], dtype=np.int64)
    perm[rows] = cols
    return perm


def _has_full_matching(mask: np.ndarray) -> bool:
    """Whether the bipartite graph ``mask`` (N x M) matches every row.

    Maximum flow by Dinic's algorithm (``scipy.sparse.csgraph.maximum_flow``)
    on source -> rows -> columns -> sink with unit capacities: that is the
    Hopcroft-Karp matching, and it was measured to run in a steady ~10 ms at
    N = 1000, whereas ``maximum_bipartite_matching`` took up to 2 s on the
    near-critical graphs that a threshold search visits.  Graphs of at most
    4096 entries are tested by a 0/1 linear assignment instead (perfect iff
    its cost is 0), which is much cheaper for the few agents of the thesis's
    examples.
    """
    N, M = mask.shape
    if N * M <= 4096:
        # small graphs: a 0/1 assignment (cost 1 for a missing edge) is
        # cheaper than building the flow network; perfect iff its cost is 0
        rows_, cols_ = linear_sum_assignment(~mask)
        return not bool(np.any(~mask[rows_, cols_]))
    r, c = np.nonzero(mask)
    if np.unique(r).size < N or np.unique(c).size < N:
        return False
    s, t = N + M, N + M + 1
    rows = np.concatenate([np.full(N, s), r, N + np.arange(M)])
    cols = np.concatenate([np.arange(N), N + c, np.full(M, t)])
    graph = csr_matrix(
        (np.ones(rows.size, dtype=np.int32), (rows, cols)), shape=(N + M + 2, N + M + 2)
    )
    return int(maximum_flow(graph, s, t, method="dinic").flow_value) == N


def _bottleneck_perm(D: np.ndarray) -> np.ndarray:
    r"""Exact bottleneck assignment, ties broken by the smallest sum.

    :math:`t^* = \min_\pi \max_i D_{i\pi(i)}` is one of the entries of ``D``;
    it is found by binary search over the sorted entries between the lower
    bound :math:`\max_i \min_j D_{ij}` (and :math:`\max_j \min_i D_{ij}` when
    square) and the bottleneck of the min-sum assignment, each threshold being
    tested by a maximum bipartite matching.  Then the sum is minimised over the
    assignments that use only entries :math:`\le t^*`.
    """
    N, M = D.shape
    sum_perm = _perm_from_lsa(D)
    ub = D[np.arange(N), sum_perm].max()
    lb = D.min(axis=1).max()
    if N == M:
        lb = max(lb, D.min(axis=0).max())
    if lb >= ub:
        return sum_perm
    cand = np.unique(D[(D >= lb) & (D <= ub)])
    lo, hi = 0, cand.size - 1  # cand[hi] = ub is feasible
    while lo < hi:
        mid = (lo + hi) // 2
        if _has_full_matching(D <= cand[mid]):
            hi = mid
        else:
            lo = mid + 1
    t = cand[lo]
    if t == ub:
        return sum_perm  # the min-sum assignment already attains t*
    return _perm_from_lsa(np.where(D <= t, D, np.inf))


def _solve_fixed(kind: str, P: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Optimal permutation of ``kind`` for fixed slots ``F``."""
    if kind == "sum":
        return _perm_from_lsa(cdist(P, F))
    if kind == "sumsq":
        return _perm_from_lsa(cdist(P, F, "sqeuclidean"))
    return _bottleneck_perm(cdist(P, F))


def _distances(P: np.ndarray, F: np.ndarray, perm: np.ndarray, c: np.ndarray) -> np.ndarray:
    d = F[perm] + c - P
    return np.hypot(d[:, 0], d[:, 1])


def _key(kind: str, d: np.ndarray) -> tuple[float, ...]:
    """Comparison key of per-agent distances: bottleneck ties go to the smaller sum."""
    if kind == "sum":
        return (float(d.sum()),)
    if kind == "sumsq":
        return (float(np.dot(d, d)),)
    return (float(d.max()), float(d.sum()))


class _Centre:
    r"""Best translation for a fixed permutation, from the residuals :math:`r_i = p_i - f_{\pi(i)}`.

    ``"sumsq"``: the mean of the residuals (closed form); ``"sum"``: their
    geometric median :math:`\arg\min_c \sum_i |r_i - c|`; ``"bottleneck"``:
    their minimax centre :math:`\arg\min_c \max_i |r_i - c|` (the centre of the
    smallest enclosing circle).  The last two are second-order cone programs,

    .. math::

        \min_{c, t} \sum_i t_i \;\; \text{or} \;\; \min_{c, \tau} \tau
        \quad \text{s.t.} \quad (t_i \text{ or } \tau,\; r_i - c) \in
        \mathcal{Q}^3,

    handed to clarabel directly (its conic form :math:`s = b - Ax`, one
    second-order cone of dimension 3 per agent; the sparsity pattern is built
    at the first solve of an :func:`assign` call): the mapper solves them at
    every step of a run, where cvxpy's canonicalisation cost ten times the
    solve.  The solver's status is checked
    (:class:`~optformation.errors.SolverError`).

    The geometric median is first sought by the certified Newton method of
    :func:`optformation._centres.geometric_median` (compiled, a few
    microseconds, returned only with a duality certificate of relative gap
    at most 1e-9); the SOCP is solved when it gives none (collinear
    residuals, or a minimiser inside a cluster of residuals agreeing to about
    1e-9: agents resting in their slots).
    """

    def __init__(self, kind: str, n: int):
        self.kind = kind
        self.n = n
        self._A = None

    def _structure(self):
        import scipy.sparse as sp

        n, kind = self.n, self.kind
        k = n if kind == "sum" else 1  # epigraph variables t_i, or one tau
        nv = 2 + k
        rows = np.arange(3 * n).reshape(n, 3)
        tcol = 2 + (np.arange(n) if kind == "sum" else np.zeros(n, dtype=np.int64))
        self._A = sp.csc_matrix((np.concatenate([-np.ones(n), np.ones(n), np.ones(n)]),
                                 (np.concatenate([rows[:, 0], rows[:, 1], rows[:, 2]]),
                                  np.concatenate([tcol, np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.int64)]))),
                                shape=(3 * n, nv))
        self._P = sp.csc_matrix((nv, nv))
        self._q = np.concatenate([np.zeros(2), np.ones(k)])

    def __call__(self, R: np.ndarray) -> np.ndarray:
        if self.kind == "sumsq":
            return R.mean(axis=0)
        R = np.asarray(R, dtype=float)
        if self.kind == "sum":
            from ._centres import geometric_median

            c = geometric_median(R)
            if c is not None:
                return c
        return self.socp(R)

    def socp(self, R: np.ndarray) -> np.ndarray:
        """The centre of ``kind`` as the SOCP above, solved by clarabel."""
        import clarabel

        R = np.asarray(R, dtype=float)
        # shift and scale to the residuals' own box: the solve sees numbers of order one
        mid = 0.5 * (R.min(axis=0) + R.max(axis=0))
        scale = float(np.max(np.abs(R - mid)))
        if not scale > 0.0:
            return mid.copy()
        if self._A is None:
            self._structure()
        Z = (R - mid) / scale
        b = np.zeros(3 * self.n)
        b[1::3] = Z[:, 0]
        b[2::3] = Z[:, 1]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        try:
            solver = clarabel.DefaultSolver(self._P, self._q, self._A, b, [clarabel.SecondOrderConeT(3)] * self.n,
                                            settings)
            sol = solver.solve()
        except Exception as exc:  # a panic or a bad argument inside the solver
            raise SolverError("clarabel", "error", f"{self.kind} centre of the residuals: {exc}") from exc
        status = str(sol.status)
        if status not in ("Solved", "AlmostSolved"):
            raise SolverError("clarabel", status, f"{self.kind} centre of the residuals")
        x = np.asarray(sol.x, dtype=float)
        if not np.all(np.isfinite(x[:2])):
            raise SolverError("clarabel", status, f"{self.kind} centre of the residuals is not finite")
        return mid + scale * x[:2]


def _alternate(kind, P, F, c0, centre, max_iter, tol, memo=None):
    """Alternate translation and assignment from offset ``c0``; monotone in ``_key``.

    Both steps are deterministic functions of their input, which gives exact
    short cuts (the result is the one of the plain alternation):

    - an offset that was not accepted leaves ``c`` where the last assignment
      was solved, so that assignment is not solved again;
    - a round whose assignment did not change ends the loop: the next round
      would see the same residuals, hence the same centre, and change nothing;
    - ``memo`` (a dict shared by the starts of one :func:`assign` call) keeps
      the assignment of each offset and the centre of each permutation
      already solved: two starts that meet solve the rest once.
    """
    if memo is None:
        memo = {}

    def fixed(c):
        k = ("a", c.tobytes())
        out = memo.get(k)
        if out is None:
            out = memo[k] = _solve_fixed(kind, P, F + c)
        return out

    def best_centre(perm):
        k = ("c", perm.tobytes())
        out = memo.get(k)
        if out is None:
            out = memo[k] = centre(P - F[perm])
        return out

    c = np.asarray(c0, dtype=float)
    perm = fixed(c)
    key = _key(kind, _distances(P, F, perm, c))
    history = [key[0]]
    rounds = 0
    for _ in range(max_iter):
        rounds += 1
        before = key
        c_new = best_centre(perm)
        k_new = _key(kind, _distances(P, F, perm, c_new))
        changed = False
        if k_new < key:  # accept only if it helps (guards solver round-off)
            c, key = c_new, k_new
            p_new = fixed(c)
            k_new = _key(kind, _distances(P, F, p_new, c))
            if k_new < key:
                perm, key, changed = p_new, k_new, True
        history.append(key[0])
        if not changed or before[0] - key[0] <= tol * max(abs(before[0]), 1e-300):
            break
    return perm, c, key, history, rounds


@keyword_only
def assign(
    positions: Any,
    formation: Any,
    *,
    cost: str = "sum",
    free_translation: bool = False,
    max_iter: int = 100,
    tol: float = 1e-10,
) -> AssignmentResult:
    r"""Optimal mapping of agents to formation slots.

    Finds the injective map :math:`\pi: \{1..N\} \to \{1..M\}` (and, with
    ``free_translation``, the offset :math:`c \in \mathbb R^2`) minimising,
    with :math:`d_i = |p_i - (f_{\pi(i)} + c)|`,

    - ``"sum"``: :math:`\sum_i d_i`, the thesis's total moving distance
      :math:`L` (eqs. 2.22, 3.21, 5.9), which Algorithm 4 and Sections 3.4 and
      5.2 search at random;
    - ``"sumsq"``: :math:`\sum_i d_i^2`, the energy; for interchangeable disc
      robots moving synchronously on straight lines the minimiser gives
      collision-free motions (the CAPT result of Turpin, Michael and Kumar);
    - ``"bottleneck"``: :math:`\max_i d_i`, the reconfiguration time at equal
      top speed; among the bottleneck-optimal maps the one of smallest
      :math:`\sum_i d_i` is returned.

    Parameters
    ----------
    positions : array_like, shape (N, 2)
        Current agent positions :math:`p_i` (eq. 2.5).
    formation : array_like, shape (M, 2)
        Formation slots :math:`f_j` (eq. 2.10), ``M >= N``; with ``M > N``
        some slots stay empty.
    cost : {"sum", "sumsq", "bottleneck"}
        The cost to minimise.
    free_translation : bool
        Allow the formation to translate (the displacement-based formation of
        eqs. 2.10-2.11: only :math:`f_j - f_i` matters).
    max_iter : int
        Cap on the translation/assignment alternation (see Notes).
    tol : float
        The alternation stops when a round improves the cost by at most
        ``tol`` times the cost.

    Returns
    -------
    AssignmentResult

    Notes
    -----
    Without translation: ``"sum"`` and ``"sumsq"`` are linear assignment
    problems solved exactly by ``scipy.optimize.linear_sum_assignment``
    (:math:`O(n^3)`).  ``"bottleneck"`` is solved exactly by a threshold
    search: :math:`t^*` is the smallest entry :math:`t` of the distance matrix
    for which the bipartite graph :math:`\{(i,j): D_{ij} \le t\}` has a
    matching of all agents (binary search over the sorted entries, each test a
    maximum flow); then ``linear_sum_assignment`` minimises the sum over the
    entries :math:`\le t^*`.

    With ``free_translation`` and ``"sumsq"`` and ``M == N`` the problem is
    solved exactly in closed form: for any :math:`\pi` the best offset is
    :math:`c = \bar p - \bar f_\pi = \bar p - \bar f` (centroid alignment, the
    same for every :math:`\pi`), so one assignment at that offset is optimal.

    With ``free_translation`` and ``"sum"`` or ``"bottleneck"`` (or
    rectangular ``"sumsq"``), translation and assignment alternate: for fixed
    :math:`\pi` the best :math:`c` is the geometric median (``"sum"``, an SOCP
    solved by clarabel), the minimax centre (``"bottleneck"``, an
    SOCP) or the mean (``"sumsq"``) of the residuals
    :math:`p_i - f_{\pi(i)}`; for fixed :math:`c` the assignment is exact.
    Each step is accepted only if it lowers the cost, so the cost never
    increases, and the loop stops when a round brings no improvement.  **The
    result is a local optimum** (a fixed point of both steps), not in general
    the global one: the joint problem is not convex.  Two starts are run, no
    translation and centroid alignment, and the better kept, so the result is
    never worse than ``free_translation=False``.  ``result.exact`` is False in
    these cases.

    Examples
    --------
    >>> res = assign([[0, 0], [10, 0]], [[9, 1], [1, 1]])
    >>> res.permutation.tolist()
    [1, 0]
    """
    P, F = as_agents_and_slots(positions, formation)
    kind = as_choice("cost", cost, COSTS)
    free = as_bool("free_translation", free_translation)
    max_iter = as_int("max_iter", max_iter, low=1)
    tol = as_float("tol", tol, nonnegative=True)
    N, M = P.shape[0], F.shape[0]
    # the assignment is invariant under a uniform scaling: solve in coordinates
    # scaled by a power of two (exact) when they are so large or so small that
    # squared distances would overflow or underflow
    s = _scale_of(P, F)
    Ps, Fs = P * s, F * s

    c = np.zeros(2)
    exact = True
    rounds = 0
    history: list[float] = []
    if not free:
        perm = _solve_fixed(kind, Ps, Fs)
    elif kind == "sumsq" and N == M:
        c = Ps.mean(axis=0) - Fs.mean(axis=0)
        perm = _solve_fixed(kind, Ps, Fs + c)
        history = [_key(kind, _distances(Ps, Fs, perm, c))[0]]
    else:
        exact = False
        centre = _Centre(kind, N)
        best = None
        memo: dict = {}
        for c0 in (np.zeros(2), Ps.mean(axis=0) - Fs.mean(axis=0)):
            run = _alternate(kind, Ps, Fs, c0, centre, max_iter, tol, memo)
            if best is None or run[2] < best[2]:
                best = run
        perm, c, _, history, rounds = best

    power = 2 if kind == "sumsq" else 1
    if s != 1.0:
        c = c / s
        history = [h / s ** power for h in history]
    d = _distances(Ps, Fs, perm, c * s) / s
    with np.errstate(over="ignore"):
        value = d.sum() if kind == "sum" else (np.dot(d, d) if kind == "sumsq" else d.max())
    if not math.isfinite(float(value)):
        raise ValidationError("positions", f"<coordinates up to {max(np.abs(P).max(), np.abs(F).max()):.3g}>",
                              f"the {kind!r} cost of these points overflows double precision")
    targets = F[perm] + c
    for arr in (perm, c, d, targets):
        arr.setflags(write=False)
    return AssignmentResult(
        permutation=perm,
        cost=float(value),
        offset=c,
        cost_name=kind,
        distances=d,
        targets=targets,
        free_translation=free,
        exact=exact,
        iterations=rounds,
        history=tuple(float(h) for h in history),
    )


def _scale_of(P: np.ndarray, F: np.ndarray) -> float:
    """1, or a power of two that brings the coordinates near 1 when squares would overflow or underflow."""
    m = max(float(np.abs(P).max(initial=0.0)), float(np.abs(F).max(initial=0.0)))
    if m == 0.0 or 2.0 ** -300 <= m <= 2.0 ** 300:
        return 1.0
    return 2.0 ** -math.frexp(m)[1]


# ---------------------------------------------------------------------------
# vectorised costs of candidate permutations
# ---------------------------------------------------------------------------


class DistanceCost:
    r"""Vectorised cost of candidate permutations.

    Calling it with an integer array ``perms`` of shape ``(K, N)`` (row ``s``
    a candidate mapping :math:`r_s`) returns the ``(K,)`` costs

    .. math::

        L_s = \sum_{i=1}^N |p_i - (f_{r_s(i)} + c)|
        \quad (\text{eqs. 2.22, 3.21, 5.9}),

    or :math:`\sum_i |\cdot|^2` (``"sumsq"``) or :math:`\max_i |\cdot|`
    (``"bottleneck"``), computed at once by fancy indexing in
    :math:`O(KN)` (the ``N x M`` distance matrix is never formed).  A 1-D
    ``perms`` of shape ``(N,)`` is treated as ``(1, N)``.

    Use :func:`sum_of_distances_cost` or :func:`distance_cost` to build one.
    """

    #: Cache the N x M distance matrix only below this many entries (~200 MB).
    _MAX_CACHE = 25_000_000

    @keyword_only
    def __init__(self, positions: Any, formation: Any, *, cost: str = "sum", offset: Any = None):
        P, F = as_agents_and_slots(positions, formation)
        self.kind = as_choice("cost", cost, COSTS)
        self.offset = _offset(offset)
        self.positions = P
        self.formation = F
        self._targets = F + self.offset
        self._matrix: np.ndarray | None = None

    def __call__(self, perms: Any) -> np.ndarray:
        arr = np.asarray(perms)
        if arr.ndim == 1:
            arr = arr[None, :]
        N, M = self.positions.shape[0], self.formation.shape[0]
        if arr.ndim != 2 or arr.shape[1] != N or arr.dtype.kind not in "iu":
            raise ValidationError("perms", perms, f"must be an integer array of shape (K, {N})")
        if arr.size and (arr.min() < 0 or arr.max() >= M):
            raise ValidationError("perms", perms, f"entries must lie in 0..{M - 1}")
        K = arr.shape[0]
        if self._matrix is None and 4 * K >= M and N * M <= self._MAX_CACHE:
            # a large batch: gathering from the distance matrix is cheaper than
            # recomputing K*N distances; the same elementwise arithmetic as
            # below, so a mapping gets the same cost bit for bit either way
            dx = self._targets[None, :, 0] - self.positions[:, None, 0]
            dy = self._targets[None, :, 1] - self.positions[:, None, 1]
            self._matrix = np.sqrt(dx * dx + dy * dy).ravel()
        if self._matrix is not None:
            d = self._matrix.take(arr + (np.arange(N) * M)[None, :])
        else:
            dx = self._targets[arr, 0] - self.positions[None, :, 0]
            dy = self._targets[arr, 1] - self.positions[None, :, 1]
            d = np.sqrt(dx * dx + dy * dy)
        if self.kind == "sum":
            return d.sum(axis=1)
        if self.kind == "sumsq":
            return (d * d).sum(axis=1)
        return d.max(axis=1) if N else np.zeros(K)

    def __repr__(self) -> str:
        return (
            f"DistanceCost(kind={self.kind!r}, N={self.positions.shape[0]}, "
            f"M={self.formation.shape[0]}, offset={self.offset.tolist()})"
        )


@keyword_only
def distance_cost(positions: Any, formation: Any, *, cost: str = "sum", offset: Any = None) -> DistanceCost:
    """Vectorised cost callable ``(K, N) -> (K,)`` of kind ``cost`` (see :class:`DistanceCost`)."""
    return DistanceCost(positions, formation, cost=cost, offset=offset)


@keyword_only
def sum_of_distances_cost(positions: Any, formation: Any, *, offset: Any = None) -> DistanceCost:
    r"""The thesis's cost :math:`L_s = \sum_i |p_i - (f_{r_s(i)} + c)|` (eqs. 2.22, 3.21, 5.9).

    Returns a callable mapping a ``(K, N)`` int array of candidate
    permutations to their ``(K,)`` costs; ``offset`` is the translation
    :math:`c` of the formation (default zero).
    """
    return DistanceCost(positions, formation, cost="sum", offset=offset)


# ---------------------------------------------------------------------------
# the mapper interface
# ---------------------------------------------------------------------------


@dataclass
class MapperStats:
    """Counters of a mapper since its last ``reset``.

    Attributes
    ----------
    iterations : int
        Calls of ``step`` (rounds; the thesis's iterations :math:`k`).
    cost_evaluations : int
        Candidate mappings whose cost was evaluated (rows passed to the
        context's cost).
    changes : int
        Rounds in which the mapping changed.  The thesis's agents communicate
        only when the mapping decision changes (Section 2.4, Figure 2.22), so
        this is its "communication times".
    """

    iterations: int = 0
    cost_evaluations: int = 0
    changes: int = 0

    def copy(self) -> "MapperStats":
        return MapperStats(self.iterations, self.cost_evaluations, self.changes)

    def as_dict(self) -> dict[str, int]:
        return {"iterations": self.iterations, "cost_evaluations": self.cost_evaluations, "changes": self.changes}


@dataclass(frozen=True)
class MappingContext:
    r"""What a mapper sees in one round.

    Parameters
    ----------
    positions : array_like, shape (N, 2)
        Current agent positions :math:`p_i^c` (eq. 2.5).
    formation : array_like, shape (M, 2)
        Formation slots :math:`f_j` (eq. 2.10), ``M >= N``.
    cost : callable, optional
        Maps a ``(K, N)`` int array of candidate permutations to their
        ``(K,)`` costs.  Default :func:`sum_of_distances_cost` (eq. 2.22);
        simulations pass a cost built on the neighbourhood desired positions
        of eq. (2.18).
    previous : array_like of int, shape (N,), optional
        The mapping in use before this round; a mapper without a current
        mapping (just reset without ``initial``) starts from it.
    """

    positions: Any
    formation: Any
    cost: Callable[[np.ndarray], np.ndarray] | None = None
    previous: Any = None

    def __post_init__(self):
        P, F = as_agents_and_slots(self.positions, self.formation)
        object.__setattr__(self, "positions", P)
        object.__setattr__(self, "formation", F)
        if self.cost is None:
            object.__setattr__(self, "cost", sum_of_distances_cost(P, F))
        elif not callable(self.cost):
            raise ValidationError("cost", self.cost, "must be a callable mapping (K, N) permutations to (K,) costs")
        if self.previous is not None:
            object.__setattr__(self, "previous", as_permutation("previous", self.previous, P.shape[0], m=F.shape[0]))

    @property
    def n(self) -> int:
        """Number of agents ``N``."""
        return int(self.positions.shape[0])

    @property
    def m(self) -> int:
        """Number of formation slots ``M``."""
        return int(self.formation.shape[0])


@dataclass(frozen=True)
class MappingResult:
    """Result of :meth:`Mapper.solve`.

    Attributes
    ----------
    permutation : ndarray of int, shape (N,)
        The best mapping seen (agent ``i`` -> slot ``permutation[i]``).
    cost : float
        Its cost under the context's cost.
    rounds : int
        Rounds run (calls of ``step``).
    rounds_to_best : int
        The round at which ``cost`` was first reached.
    stats : MapperStats
        Counters at the end.
    history : ndarray, shape (rounds,)
        Cost of the mapping returned by each round.
    converged : bool
        True when the run stopped because the cost had not improved for
        ``patience`` rounds or the mapper declared itself finished; False when
        it hit ``max_rounds``.
    mapper : str
        Name of the mapper.
    """

    permutation: np.ndarray
    cost: float
    rounds: int
    rounds_to_best: int
    stats: MapperStats
    history: np.ndarray
    converged: bool
    mapper: str

    @property
    def capped(self) -> bool:
        """True when the run was stopped by ``max_rounds``."""
        return not self.converged


class Mapper:
    r"""Base class of all mappers (exact and thesis baselines).

    A mapper keeps a *current* mapping (the thesis's :math:`r_{op}^{k-1}`) and
    improves it one round at a time:

    - ``reset(initial=None, seed=None)`` clears the state and the counters;
      ``initial`` is the starting mapping (0-based; see
      :func:`optformation.thesis.mappers.from_thesis` for the thesis's 1-based
      notation), ``None`` meaning the context's ``previous`` or else the
      identity; ``seed`` replaces the constructor's seed (``None`` keeps it,
      re-creating the generator so that an integer seed replays the same
      stream);
    - ``step(ctx) -> permutation`` runs one round on a :class:`MappingContext`
      and returns the new current mapping;
    - ``solve(positions, formation, ...)`` iterates ``step`` on a fixed
      context until the cost has not improved for ``patience`` rounds.

    Subclasses implement ``_step(ctx, current) -> (perm, cost)`` and
    evaluate candidates through ``self._evaluate(ctx, perms)`` (which counts
    them).  ``finished`` is True when further rounds on the same context
    cannot change the mapping; ``solve`` then stops.
    """

    name: str = "mapper"

    def __init__(self, *, seed: Any = None):
        as_rng(seed)  # validate early
        self._seed = seed
        self.reset()

    # -- state ---------------------------------------------------------------
    def reset(self, initial: Any = None, seed: Any = None) -> None:
        """Clear the current mapping, the counters and the mapper's memory."""
        if seed is not None:
            as_rng(seed)
            self._seed = seed
        self.rng = as_rng(self._seed)
        self.stats = MapperStats()
        self._pending_initial = initial
        self._current: np.ndarray | None = None
        self.last_cost: float = math.nan
        self._finished = False
        self._reset_state()

    def _reset_state(self) -> None:
        """Hook for subclasses: clear their own memory."""

    @property
    def current(self) -> np.ndarray | None:
        """The current mapping (``None`` before the first ``step``)."""
        return None if self._current is None else self._current.copy()

    @property
    def finished(self) -> bool:
        """True when more rounds on the same context cannot change the mapping."""
        return self._finished

    def _start(self, ctx: MappingContext) -> np.ndarray:
        N, M = ctx.n, ctx.m
        if self._current is not None:
            if self._current.shape[0] != N or self._current.max(initial=-1) >= M:
                raise ValidationError(
                    "ctx.positions",
                    ctx.positions,
                    f"has {N} agents and {M} slots, but the mapper's current mapping has "
                    f"{self._current.shape[0]} entries; call reset()",
                )
            return self._current
        if self._pending_initial is not None:
            return as_permutation("initial", self._pending_initial, N, m=M)
        if ctx.previous is not None:
            return np.asarray(ctx.previous, dtype=np.int64).copy()
        return np.arange(N, dtype=np.int64)

    # -- one round -----------------------------------------------------------
    def step(self, ctx: MappingContext) -> np.ndarray:
        """Run one round and return the new mapping (a fresh ``(N,)`` int array)."""
        if not isinstance(ctx, MappingContext):
            raise ValidationError("ctx", ctx, "must be a MappingContext")
        current = self._start(ctx)
        perm, cost = self._step(ctx, current)
        perm = np.asarray(perm, dtype=np.int64)
        self.stats.iterations += 1
        if not np.array_equal(perm, current):
            self.stats.changes += 1
        self._current = perm.copy()
        self.last_cost = float(cost)
        return perm.copy()

    def _step(self, ctx: MappingContext, current: np.ndarray) -> tuple[np.ndarray, float]:
        raise NotImplementedError

    def _evaluate(self, ctx: MappingContext, perms: np.ndarray) -> np.ndarray:
        """Costs of the ``(K, N)`` candidates under ``ctx.cost``, counted in the stats."""
        perms = np.asarray(perms, dtype=np.int64)
        costs = np.asarray(ctx.cost(perms), dtype=float)
        if costs.shape != (perms.shape[0],):
            raise ValidationError("cost", ctx.cost, f"must return one cost per candidate, shape ({perms.shape[0]},), got {costs.shape}")
        if not np.all(np.isfinite(costs)):
            raise ValidationError("cost", ctx.cost, "returned a cost that is not finite")
        self.stats.cost_evaluations += perms.shape[0]
        return costs

    def _best_of(self, ctx: MappingContext, pool: np.ndarray) -> tuple[np.ndarray, float]:
        """The first minimiser of the cost over the ``(K, N)`` pool."""
        costs = self._evaluate(ctx, pool)
        s = int(np.argmin(costs))
        return pool[s].copy(), float(costs[s])

    # -- convenience ---------------------------------------------------------
    def solve(
        self,
        positions: Any,
        formation: Any,
        *,
        patience: int = 20,
        max_rounds: int = 10_000,
        cost: Callable[[np.ndarray], np.ndarray] | None = None,
        initial: Any = None,
        seed: Any = None,
        tol: float = 1e-12,
    ) -> MappingResult:
        r"""Run rounds on a fixed context until the cost stops improving.

        Resets the mapper (``initial``, ``seed`` as in :meth:`reset`), then
        calls :meth:`step` until the cost has not improved (by more than
        ``tol`` times its value) for ``patience`` consecutive rounds, the
        mapper is ``finished``, or ``max_rounds`` rounds have run.

        Parameters
        ----------
        positions, formation : array_like
            As in :class:`MappingContext`.
        patience : int
            Rounds without improvement before stopping (>= 1).
        max_rounds : int
            Hard cap on the rounds (>= 1).
        cost : callable, optional
            Cost of candidate permutations (default :func:`sum_of_distances_cost`).
        initial, seed
            Passed to :meth:`reset`.
        tol : float
            Relative improvement that counts.

        Returns
        -------
        MappingResult
            With the best mapping seen (for the thesis's mappers, which keep
            their previous optimum in the pool, that is the last one).
        """
        patience = as_int("patience", patience, low=1)
        max_rounds = as_int("max_rounds", max_rounds, low=1)
        tol = as_float("tol", tol, nonnegative=True)
        ctx = MappingContext(positions, formation, cost=cost)
        self.reset(initial=initial, seed=seed)
        best_cost = math.inf
        best_perm = None
        best_round = 0
        since = 0
        history = []
        converged = False
        for r in range(1, max_rounds + 1):
            perm = self.step(ctx)
            c = self.last_cost
            history.append(c)
            if best_perm is None or c < best_cost - tol * abs(best_cost):
                best_cost, best_perm, best_round, since = c, perm, r, 0
            else:
                since += 1
            if self.finished or since >= patience:
                converged = True
                break
        hist = np.asarray(history)
        hist.setflags(write=False)
        best_perm.setflags(write=False)
        return MappingResult(
            permutation=best_perm,
            cost=float(best_cost),
            rounds=len(history),
            rounds_to_best=best_round,
            stats=self.stats.copy(),
            history=hist,
            converged=converged,
            mapper=self.name,
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(seed={self._seed!r})"


class ExactMapper(Mapper):
    """The optimal mapping by :func:`assign`, reported under the context's cost.

    Each round solves the assignment exactly for the context's positions and
    formation (``ctx.cost`` is not used to choose, only to report the cost of
    the answer, one evaluation per round), so that exact and heuristic mappers
    are compared on equal terms.  When ``ctx.cost`` is the default sum of
    distances and ``cost="sum"``, the answer is optimal for it; for other
    context costs (e.g. the neighbourhood desired positions of eq. 2.18) it is
    the exact optimum of the proxy ``cost``.

    Parameters
    ----------
    cost : {"sum", "sumsq", "bottleneck"}
        Passed to :func:`assign`.
    free_translation : bool
        Passed to :func:`assign`; the offset of the last round is
        ``last_result.offset``.
    seed : ignored
        Accepted for a uniform constructor.
    """

    name = "exact"

    @keyword_only
    def __init__(self, *, cost: str = "sum", free_translation: bool = False, seed: Any = None):
        self.cost = as_choice("cost", cost, COSTS)
        self.free_translation = as_bool("free_translation", free_translation)
        self.last_result: AssignmentResult | None = None
        super().__init__(seed=seed)

    def _step(self, ctx, current):
        res = assign(ctx.positions, ctx.formation, cost=self.cost, free_translation=self.free_translation)
        self.last_result = res
        perm = np.array(res.permutation, dtype=np.int64)
        cost = self._evaluate(ctx, perm[None, :])[0]
        self._finished = True
        return perm, cost

    def __repr__(self) -> str:
        return f"ExactMapper(cost={self.cost!r}, free_translation={self.free_translation})"


class FixedMapper(Mapper):
    """Keeps the initial mapping for ever (thesis Chapter 2, Example 1: :math:`F_{opt}` fixed).

    The mapping is the ``initial`` of :meth:`reset` (or ``ctx.previous``, or
    the identity); each round evaluates its cost once.
    """

    name = "fixed"

    def _step(self, ctx, current):
        cost = self._evaluate(ctx, current[None, :])[0]
        self._finished = True
        return current.copy(), cost


def make_mapper(name: str, *, eta: int | None = None, kappa: int | None = None, seed: Any = None, **options) -> Mapper:
    """Build a mapper by its name in :mod:`optformation.registry` (table ``"mapper"``).

    ``"fixed"``, ``"exact"`` (options ``cost``, ``free_translation``),
    ``"random"`` (``eta``), ``"adaptive"`` (``eta``, ``kappa``),
    ``"nearest"``, ``"ch5-random"`` (``eta``, ``kappa``, ``r_min``).
    ``None`` for ``eta``/``kappa`` means the mapper's default (from
    :mod:`optformation.params`).

    Examples
    --------
    >>> make_mapper("exact").name
    'exact'
    """
    cls = registry.get("mapper", as_choice("name", name, registry.names("mapper")))
    kwargs = dict(options)
    if eta is not None:
        kwargs["eta"] = eta
    if kappa is not None:
        kwargs["kappa"] = kappa
    try:
        return cls(seed=seed, **kwargs)
    except TypeError as exc:
        raise ValidationError("options", kwargs, f"not accepted by mapper {name!r}: {exc}") from None


__getattr__ = moved(__name__, {"_pair": "optformation._validate:as_agents_and_slots",
                               "_as_bool": "optformation._validate:as_bool"})
