r"""The thesis's mapping heuristics, faithfully, as baselines.

All four subclass :class:`optformation.assignment.Mapper` and so plug into the
simulations of Chapters 2-4 and the reconfiguration of Chapter 5 in place of
:class:`optformation.assignment.ExactMapper`:

=============================  =======================================  ==============
class                          thesis                                   ``name``
=============================  =======================================  ==============
:class:`RandomMapper`          Algorithm 4, eqs. (2.20)-(2.22)          ``"random"``
:class:`AdaptiveRandomMapper`  Section 3.4, eq. (3.21)                  ``"adaptive"``
:class:`NearestMapper`         Algorithm 8, eq. (4.30)                  ``"nearest"``
:class:`Ch5RandomMapper`       Section 5.2, eqs. (5.6)-(5.12), Alg. 10  ``"ch5-random"``
=============================  =======================================  ==============

Mappings are 0-based inside (``perm[i]`` is the slot of agent ``i``); the
thesis writes them 1-based, e.g. :math:`F_{opt} = \{3\ 1\ 2\ 5\ 4\}` of
Section 2.4 ("elements represent the identities in F"), which
:func:`from_thesis` converts (``[2, 0, 1, 4, 3]``) and :func:`to_thesis`
converts back.

Each mapper takes ``seed`` (an int or a ``numpy.random.Generator``, through
:func:`optformation._validate.as_rng`) and counts iterations, cost
evaluations and mapping changes (the thesis's "communication times",
Figure 2.22) in ``mapper.stats``.

Their defaults (:math:`\eta`, :math:`\kappa`) are read from
:class:`optformation.params.MappingParams` (and, for the Chapter 5 mapper,
:class:`~optformation.params.SpecialThesisParams`), the one source of the
thesis's values; :math:`\eta` and :math:`\kappa` are bounded by
:data:`~optformation.params.MAPPINGS_LIMIT` (a round holds :math:`\eta`
mappings of N entries in memory).

References
----------
.. [1] The thesis this package is built from: Algorithm 4 and eqs.
   (2.20)-(2.22) (Section 2.3.3), Section 3.4 and eq. (3.21), Algorithm 8 and
   eq. (4.30) (Section 4.3.3), Section 5.2 and eqs. (5.6)-(5.12) with
   Algorithm 10.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from typing import Any

import numpy as np
from scipy.spatial.distance import cdist

from .._validate import as_choice, as_int, as_permutation
from .._validate import as_agents_and_slots, as_bool
from ..assignment import Mapper
from ..params import MAPPINGS_LIMIT, MappingParams

# the thesis's values, one source: optformation.params (Sections 2.4, 3.5, 5.5)
_RANDOM = MappingParams(name="random")
_ADAPTIVE = MappingParams(name="adaptive")
_CH5 = MappingParams(name="ch5-random")

__all__ = [
    "RandomMapper",
    "AdaptiveRandomMapper",
    "NearestMapper",
    "Ch5RandomMapper",
    "from_thesis",
    "to_thesis",
    "nearest_choice",
    "random_mappings",
]


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------


def from_thesis(mapping: Any, m: int | None = None) -> np.ndarray:
    """Convert a thesis mapping (1-based slot identities) to a 0-based permutation.

    >>> from_thesis([3, 1, 2, 5, 4]).tolist()
    [2, 0, 1, 4, 3]
    """
    try:
        n = len(mapping)
    except TypeError:
        n = -1
    return as_permutation("mapping", mapping, max(n, 0), m=m, one_based=True)


def to_thesis(perm: Any) -> list[int]:
    """Convert a 0-based permutation to the thesis's 1-based notation.

    >>> to_thesis([2, 0, 1, 4, 3])
    [3, 1, 2, 5, 4]
    """
    arr = np.asarray(perm)
    n = arr.shape[0] if arr.ndim == 1 else -1
    try:
        m = max(int(arr.max()) + 1, n) if n > 0 else None
    except (TypeError, ValueError):
        m = None
    return [int(v) + 1 for v in as_permutation("perm", perm, max(n, 0), m=m)]


def random_mappings(rng: np.random.Generator, k: int, n: int, m: int, *, distinct: bool = False) -> np.ndarray:
    """``k`` uniformly random injections ``{0..n-1} -> {0..m-1}`` as a ``(k, n)`` array.

    With ``distinct`` no two rows are equal (all ``m!/(m-n)!`` injections, in
    random order, when ``k`` is at least that many).
    """
    if k <= 0:
        return np.empty((0, n), dtype=np.int64)
    total = math.perm(m, n)
    if distinct and k >= total:
        allp = np.array(list(itertools.permutations(range(m), n)), dtype=np.int64).reshape(total, n)
        return allp[rng.permutation(total)]
    out = _shuffled_rows(rng, np.arange(m, dtype=np.int64), k)[:, :n]
    if distinct:
        seen: dict[bytes, np.ndarray] = {}
        while True:
            for row in out:
                seen.setdefault(row.tobytes(), row)
                if len(seen) == k:
                    break
            if len(seen) == k:
                break
            out = _shuffled_rows(rng, np.arange(m, dtype=np.int64), k)[:, :n]
        out = np.array(list(seen.values()), dtype=np.int64).reshape(k, n)
    return np.ascontiguousarray(out)


def _shuffled_rows(rng: np.random.Generator, values: np.ndarray, k: int) -> np.ndarray:
    """``k`` independent uniform shuffles of ``values`` as rows of a ``(k, len)`` array."""
    out = np.tile(values, (k, 1))
    rng.permuted(out, axis=1, out=out)
    return out


def _regenerate(rng: np.random.Generator, k: int, base: np.ndarray, fixed: np.ndarray, m: int) -> np.ndarray:
    """``k`` mappings equal to ``base`` on ``fixed`` and random elsewhere.

    The free agents receive a random injection into the slots not used by the
    fixed ones (for ``m == n`` a random permutation of their current slots).
    """
    free = np.flatnonzero(~fixed)
    if free.size == 0 or k == 0:
        return np.tile(base, (k, 1))
    used = np.zeros(m, dtype=bool)
    used[base[fixed]] = True
    avail = np.flatnonzero(~used)
    picks = _shuffled_rows(rng, avail, k)[:, : free.size]
    if free.size == base.size:
        return np.ascontiguousarray(picks)
    out = np.empty((k, base.size), dtype=np.int64)
    out[:, fixed] = base[fixed]
    out[:, free] = picks
    return out


def _eta(value: Any, low: int = 0) -> int:
    # a round holds eta mappings of N entries: bounded (params.MAPPINGS_LIMIT)
    return as_int("eta", value, low=low, high=MAPPINGS_LIMIT)


def _kappa(value: Any) -> int:
    return as_int("kappa", value, low=1, high=MAPPINGS_LIMIT)


# ---------------------------------------------------------------------------
# Algorithm 4
# ---------------------------------------------------------------------------


class RandomMapper(Mapper):
    r"""Random mapping, thesis Algorithm 4 (Section 2.3.3, eqs. 2.20-2.22).

    In the :math:`k`-th iteration, :math:`\eta` mappings are generated at
    random, :math:`R^k = \{r_1^k \dots r_\eta^k\}` (2.20); the pool is
    :math:`M^k = \{R^k,\ r_{op}^{k-1}\}` (2.21); every member is scored with
    the current positions,

    .. math::

        L_s^k = \sum_{i=1}^{N} |p_i^c - g_s^k(E_i)|, \quad 1 \le s \le \eta + 1
        \qquad (2.22),

    and :math:`r_{op}^k` is the member of least :math:`L_s^k`.  Because
    :math:`r_{op}^{k-1}` is always in the pool, the cost of the current mapping
    never increases on a fixed context.  :math:`\eta = 0` keeps the initial
    mapping (the fixed mapping of Example 1, Table 2.1's first row).

    Parameters
    ----------
    eta : int
        Random mappings per iteration, :math:`0 \le \eta \le`
        :data:`~optformation.params.MAPPINGS_LIMIT` (Section 2.4: 5, the
        default of :class:`~optformation.params.MappingParams`).
    seed : int or numpy.random.Generator, optional
        Source of the random mappings.

    Notes
    -----
    Thesis note: the desired positions :math:`g_s^k(E_i)` of (2.22) come from
    the neighbourhood rule (2.18); here they are whatever the context's cost
    uses (default :math:`g = f_{r(i)}`, the fixed slots of eqs. 3.21 and 5.9).

    Thesis note: ties in :math:`L^k` are not resolved by the text; the
    previous optimum is placed first in the pool and the first minimum is
    taken, so a tie never changes the mapping (the agents communicate only
    when the mapping changes, Section 2.4).

    Thesis note: Chapter 2 does not require the :math:`\eta` mappings of one
    iteration to differ from each other (Section 3.4 does); they are drawn
    independently.  "Terminated when desired formation establishes" is the
    caller's stopping rule (``solve`` uses a patience in rounds).
    """

    name = "random"

    def __init__(self, eta: int = _RANDOM.eta, *, seed: Any = None):
        self.eta = _eta(eta)
        super().__init__(seed=seed)

    def _step(self, ctx, current):
        if self.eta == 0:
            self._finished = True
            return current.copy(), self._evaluate(ctx, current[None, :])[0]
        pool = np.vstack([current[None, :], random_mappings(self.rng, self.eta, ctx.n, ctx.m)])
        return self._best_of(ctx, pool)

    def __repr__(self) -> str:
        return f"RandomMapper(eta={self.eta}, seed={self._seed!r})"


# ---------------------------------------------------------------------------
# Section 3.4
# ---------------------------------------------------------------------------


class AdaptiveRandomMapper(Mapper):
    r"""Adaptive random mapping, thesis Section 3.4 (eq. 3.21, Figure 3.3).

    *Initialization* (:math:`k \le \kappa`): random mapping, :math:`\eta`
    distinct random mappings :math:`R(k)` per iteration and

    .. math::

        L_{op}(k) = \min\{L_1(k) \dots L_\eta(k),\ L_{op}(k-1)\},
        \qquad L_s(k) = \sum_{i=1}^N |g_i(k) - p_i^c(k)| \quad (3.21).

    *Then* (:math:`k > \kappa`): the screening group
    :math:`R_f(k) = \{r_{op}(k-\kappa) \dots r_{op}(k-1)\}` holds the last
    :math:`\kappa` optima.  Its distinct mappings :math:`R_r(k)` are compared
    position by position; the elements that are the same in all of them are
    fixed in :math:`r_{op}(k)` and the other :math:`t` elements regenerated:
    :math:`t` mappings are generated that keep the fixed elements and place the
    other agents at random on the remaining slots, and :math:`r_{op}(k)` is the
    best of them (and of :math:`r_{op}(k-1)`, see the note).  If all mappings in
    :math:`R_f(k)` are the same, :math:`r_{op}(k) = r_{op}(k-1)`: from then on
    the screening group never changes again and the mapping is frozen
    (``finished``).

    Parameters
    ----------
    eta : int
        Mappings per iteration in the initialization, :math:`\eta \ge 1`
        (Section 3.5 does not state it; default Chapter 2's 5).
    kappa : int
        Initial iterations and size of the screening group,
        :math:`\kappa \ge 1` (Section 3.5: 6).
    keep_previous : bool
        Keep :math:`r_{op}(k-1)` in the pool of the regeneration step
        (default True, see the note).
    seed : int or numpy.random.Generator, optional

    Notes
    -----
    Thesis note: "the repeat mappings in :math:`R_f(k)` should be extracted
    :math:`R_r(k)`" is read as removing the repetitions (the distinct
    mappings of the screening group); reading it as "the mappings that occur
    more than once" would fix every element whenever a single optimum
    repeats, which leaves nothing to regenerate.

    Thesis note: the regeneration step takes "the minimum value of
    corresponding total distances of :math:`t` mappings"; the text does not
    repeat :math:`L_{op}(k-1)` there, but the result is called the optimal
    mapping and the initialization keeps it, so by default the previous
    optimum stays in the pool (the cost never increases).
    ``keep_previous=False`` gives the literal reading, in which
    :math:`r_{op}(k)` may be worse than :math:`r_{op}(k-1)`.

    Thesis note: "any two elements in :math:`R(k)` are not equal" is read as
    the :math:`\eta` mappings of one iteration being distinct.  When some
    positions are fixed, :math:`t` (the number of free positions) is at least
    2 for a square formation; with more slots than agents a free agent may
    also move to an empty slot.
    """

    name = "adaptive"

    def __init__(self, eta: int = _ADAPTIVE.eta, kappa: int = _ADAPTIVE.kappa, *, keep_previous: bool = True,
                 seed: Any = None):
        self.eta = _eta(eta, low=1)
        self.kappa = _kappa(kappa)
        self.keep_previous = as_bool("keep_previous", keep_previous)
        super().__init__(seed=seed)

    def _reset_state(self):
        self._optima: deque = deque(maxlen=self.kappa)
        self.last_fixed: np.ndarray | None = None

    def _step(self, ctx, current):
        k = self.stats.iterations + 1
        if self._finished:
            return current.copy(), self._evaluate(ctx, current[None, :])[0]
        if k <= self.kappa:
            pool = np.vstack([current[None, :], random_mappings(self.rng, self.eta, ctx.n, ctx.m, distinct=True)])
            perm, cost = self._best_of(ctx, pool)
        else:
            group = np.array(self._optima)  # r_op(k-kappa) .. r_op(k-1)
            # elements in the same position in all distinct mappings of R_f(k)
            # (repetitions do not change where they agree)
            fixed = np.all(group == group[0], axis=0)
            self.last_fixed = fixed
            t = int((~fixed).sum())
            if t == 0:
                self._finished = True
                perm, cost = current.copy(), self._evaluate(ctx, current[None, :])[0]
            else:
                cands = _regenerate(self.rng, t, current, fixed, ctx.m)
                pool = np.vstack([current[None, :], cands]) if self.keep_previous else cands
                perm, cost = self._best_of(ctx, pool)
        self._optima.append(perm.copy())
        return perm, cost

    def __repr__(self) -> str:
        return f"AdaptiveRandomMapper(eta={self.eta}, kappa={self.kappa}, keep_previous={self.keep_previous}, seed={self._seed!r})"


# ---------------------------------------------------------------------------
# Algorithm 8
# ---------------------------------------------------------------------------


def nearest_choice(positions: Any, formation: Any) -> np.ndarray:
    r"""Thesis Algorithm 8 as written: each agent's nearest desired position.

    For agent :math:`i`, with :math:`d_{ii} = |F_i - x_i^c|` and
    :math:`D_i = \{d_{ij} = |F_j - x_i^c| : j \ne i\}`: if
    :math:`d_{ii} < \min D_i` the agent keeps :math:`f_i`, else it takes the
    :math:`f_j` with :math:`d_{ij} = \min D_i` (the lowest such :math:`j`).

    The result is **not always a permutation**: every agent chooses alone, so
    two agents near the same slot both choose it.  :class:`NearestMapper`
    resolves that; this function returns the raw choice (an ``(N,)`` int
    array, 0-based).
    """
    P, F = as_agents_and_slots(positions, formation)
    D = cdist(P, F)
    N = P.shape[0]
    idx = np.arange(N)
    own = D[idx, idx].copy()
    others = D.copy()
    others[idx, idx] = np.inf
    j = np.argmin(others, axis=1)
    if F.shape[0] == 1:
        return np.zeros(N, dtype=np.int64)
    return np.where(own < others[idx, j], idx, j).astype(np.int64)


def _greedy_pairs(D: np.ndarray) -> list[tuple[int, int]]:
    """Greedy matching of the rows of ``D`` (rows <= columns): nearest pair first.

    Repeatedly matches every *mutually nearest* (row, column) pair of what is
    left (the row's nearest column whose nearest row is that row).  The
    globally nearest pair is always mutually nearest, and with distinct
    distances matching mutually nearest pairs in any order gives the same
    matching as taking the globally nearest pair one at a time.
    """
    rows = np.arange(D.shape[0])
    cols = np.arange(D.shape[1])
    pairs: list[tuple[int, int]] = []
    while rows.size:
        sub = D[np.ix_(rows, cols)]
        best_col = np.argmin(sub, axis=1)
        best_row = np.argmin(sub, axis=0)
        mutual = best_row[best_col] == np.arange(rows.size)
        r_idx = np.flatnonzero(mutual)
        c_idx = best_col[r_idx]
        pairs.extend(zip(rows[r_idx].tolist(), cols[c_idx].tolist()))
        keep_r = np.ones(rows.size, dtype=bool)
        keep_r[r_idx] = False
        keep_c = np.ones(cols.size, dtype=bool)
        keep_c[c_idx] = False
        rows, cols = rows[keep_r], cols[keep_c]
    return pairs


class NearestMapper(Mapper):
    r"""Mapping strategy of thesis Algorithm 8 (Section 4.3.3, eq. 4.30).

    Each agent takes its nearest desired position (:func:`nearest_choice`),
    which aims at the minimum of

    .. math::

        L(t_k^i) = \sum_{i=1}^N |f_i^{F^s}(t_k^i) - x_i^c(t_k^i)| \qquad (4.30)

    agent by agent.  When that choice is a permutation it is returned as is.

    Thesis note: Algorithm 8 does not look at the other agents, so two agents
    can choose the same desired position (e.g. two agents closer to slot 1
    than to any other), which would drive them to the same point.  The
    conflict is resolved (``resolve="greedy"``): every agent whose choice is
    uncontested keeps it; of the agents that chose the same slot the nearest
    keeps it (ties: lower index); the others are then placed greedily,
    nearest (agent, free slot) pair first.  When Algorithm 8's choice is a
    permutation this is Algorithm 8 itself.  ``resolve="assignment"`` places
    the displaced agents by an optimal assignment on the free slots instead.
    ``last_conflicts`` is the number of displaced agents of the last round.

    Thesis note: the inner loop over :math:`j` of Algorithm 8 recomputes the
    same minimum; it is one argmin per agent.  The strict :math:`<` of step 5
    sends a tie between :math:`f_i` and the nearest other slot to the other
    slot.  Distances are taken to the formation slots themselves (4.30), so
    ``ctx.cost`` only reports the cost (one evaluation per round); the result
    does not change on a fixed context (``finished`` after one round).
    """

    name = "nearest"

    def __init__(self, resolve: str = "greedy", *, seed: Any = None):
        self.resolve = as_choice("resolve", resolve, ("greedy", "assignment"))
        self.last_conflicts = 0
        super().__init__(seed=seed)

    def _step(self, ctx, current):
        perm, self.last_conflicts = self.resolve_choice(ctx.positions, ctx.formation, self.resolve)
        self._finished = True
        return perm, self._evaluate(ctx, perm[None, :])[0]

    @staticmethod
    def resolve_choice(positions: Any, formation: Any, resolve: str = "greedy") -> tuple[np.ndarray, int]:
        """Algorithm 8 with conflicts resolved; returns ``(perm, displaced)``."""
        resolve = as_choice("resolve", resolve, ("greedy", "assignment"))
        P, F = as_agents_and_slots(positions, formation)
        choice = nearest_choice(P, F)
        N, M = P.shape[0], F.shape[0]
        if np.unique(choice).size == N:
            return choice, 0
        D = cdist(P, F)
        dist = D[np.arange(N), choice]
        # winner of each slot: smallest distance, then lowest index
        order = np.lexsort((np.arange(N), dist, choice))
        first = np.ones(N, dtype=bool)
        first[1:] = choice[order][1:] != choice[order][:-1]
        keep = np.zeros(N, dtype=bool)
        keep[order[first]] = True
        perm = np.where(keep, choice, -1).astype(np.int64)
        losers = np.flatnonzero(~keep)
        taken = np.zeros(M, dtype=bool)
        taken[choice[keep]] = True
        free = np.flatnonzero(~taken)
        sub = D[np.ix_(losers, free)]
        if resolve == "assignment":
            from scipy.optimize import linear_sum_assignment

            r, c = linear_sum_assignment(sub)
            perm[losers[r]] = free[c]
        else:
            for a, b in _greedy_pairs(sub):
                perm[losers[a]] = free[b]
        return perm, int(losers.size)

    def __repr__(self) -> str:
        return f"NearestMapper(resolve={self.resolve!r})"


# ---------------------------------------------------------------------------
# Section 5.2
# ---------------------------------------------------------------------------


class Ch5RandomMapper(Mapper):
    r"""Random mapping of thesis Section 5.2 (eqs. 5.6-5.12, Algorithm 10 lines 2-33).

    *Initialization* (:math:`k \le \kappa`): :math:`\eta` random mappings
    :math:`M^s(k)` (5.6)-(5.7) scored by

    .. math::

        L_i^s(k) = \sum_{j=1}^N |f_j^s(M_i^s(k)) - p_j| \quad (5.9), \qquad
        L_{op}^s(k) = \min\{L^s(k), L_{op}^s(k-1)\} \quad (5.10),

    the optima stored in :math:`M_{op} = \{m_{op}^s(1); \dots; m_{op}^s(\kappa)\}`
    (5.11).  *Then* (:math:`k > \kappa`): let :math:`r` be the number of
    elements (agents) that are the same in every row of :math:`M_{op}`.

    - :math:`r = 0` or :math:`r \ll N` (here: :math:`r <` ``r_min``): a random
      round as in the initialization;
    - :math:`r_{min} \le r < N`: the :math:`r` elements are fixed and
      :math:`N - r` mappings are generated with the other :math:`N - r`
      elements at random; the best of them and :math:`m_{op}^s(k-1)` (5.10) is
      :math:`m_{op}^s(k)`;
    - :math:`r = N` (all rows the same): the final mapping is found and the
      algorithm stops (``finished``; further rounds return it unchanged).

    After each round :math:`M_{op}` slides to the last :math:`\kappa` optima
    (5.12).

    Parameters
    ----------
    eta : int
        Mappings per random round, :math:`1 \le \eta \le`
        :data:`~optformation.params.MAPPINGS_LIMIT` (Section 5.5: 5).
    kappa : int
        Initial iterations and rows of :math:`M_{op}`, :math:`1 \le \kappa
        \le` :data:`~optformation.params.MAPPINGS_LIMIT` (Section 5.5: 10).
        The defaults are those of
        :class:`~optformation.params.SpecialThesisParams`.
    r_min : int, optional
        The explicit form of "if :math:`r \ll n`, :math:`r` can be regarded as
        0": fewer than ``r_min`` common elements count as none.  Default
        :math:`\lceil N/4 \rceil` (at least 1).
    seed : int or numpy.random.Generator, optional

    Notes
    -----
    Thesis note: the text gives no number for ":math:`r \ll n`"; ``r_min`` makes
    it a parameter.  Its default :math:`\lceil N/4 \rceil` treats a handful of
    coincident elements among many agents as chance.

    Thesis note: "the final optimal mapping :math:`m_{op}^s = m_{op}^s(\kappa)`"
    is read as the last row of :math:`M_{op}`; when all rows are the same this
    is the same mapping whichever row is meant.  The outer
    ``for k = 1 : 10000000`` loop of Algorithm 10 is the caller's cap
    (``solve(max_rounds=...)``).

    Thesis note: ":math:`(n - r)` mappings with :math:`(N - r)` elements" uses
    :math:`n` for the number of agents :math:`N`; :math:`N - r` candidates are
    generated.  With more slots than agents a free agent may also take an
    empty slot.
    """

    name = "ch5-random"

    def __init__(self, eta: int = _CH5.eta, kappa: int = _CH5.kappa, r_min: int | None = None, *, seed: Any = None):
        self.eta = _eta(eta, low=1)
        self.kappa = _kappa(kappa)
        self.r_min = None if r_min is None else as_int("r_min", r_min, low=1)
        super().__init__(seed=seed)

    def _reset_state(self):
        self._window: deque = deque(maxlen=self.kappa)
        self.last_r: int | None = None
        self.last_branch: str | None = None

    def effective_r_min(self, n: int) -> int:
        """The threshold used for ``n`` agents."""
        return self.r_min if self.r_min is not None else max(1, math.ceil(n / 4))

    def _random_round(self, ctx, current):
        pool = np.vstack([current[None, :], random_mappings(self.rng, self.eta, ctx.n, ctx.m)])
        return self._best_of(ctx, pool)

    def _step(self, ctx, current):
        k = self.stats.iterations + 1
        if self._finished:
            self.last_branch = "final"
            return current.copy(), self._evaluate(ctx, current[None, :])[0]
        if k <= self.kappa:
            self.last_branch = "random"
            perm, cost = self._random_round(ctx, current)
        else:
            rows = np.array(self._window)
            fixed = np.all(rows == rows[0], axis=0)
            r = int(fixed.sum())
            self.last_r = r
            if r == ctx.n:
                self._finished = True
                self.last_branch = "final"
                return current.copy(), self._evaluate(ctx, current[None, :])[0]
            if r < self.effective_r_min(ctx.n):
                self.last_branch = "random"
                perm, cost = self._random_round(ctx, current)
            else:
                self.last_branch = "fixed"
                cands = _regenerate(self.rng, ctx.n - r, current, fixed, ctx.m)
                perm, cost = self._best_of(ctx, np.vstack([current[None, :], cands]))
        self._window.append(perm.copy())
        return perm, cost

    def __repr__(self) -> str:
        return f"Ch5RandomMapper(eta={self.eta}, kappa={self.kappa}, r_min={self.r_min}, seed={self._seed!r})"
