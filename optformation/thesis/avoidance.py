r"""The thesis's collision avoidance by collision angles, faithfully, as baselines.

Two avoidance steps plug into :mod:`optformation.simulation` after the
controllers of :mod:`optformation.control.displacement`:

- :class:`CollisionAngleAvoidance`: Chapter 2, Algorithm 5, eqs. (2.23)-(2.32),
  with :math:`\zeta` and :math:`d_{stop}`;
- :class:`AdaptiveAvoidance`: Chapter 3, eqs. (3.7)-(3.12), with the adaptive
  coefficient :math:`\tilde\zeta_i(k) = \lambda d_i(k) / \sum_j d_{ij}^{min}(k)`.

Each has two readings: ``reading="printed"``, the equations as printed
(with the unavoidable repairs of notation listed in the Thesis notes), and
``reading="safe"`` (the default), which makes the step do what its text says
it does -- leave every collision wedge and never close a gap faster than the
argument (2.33)-(2.36) allows.  On Example 1 of Section 2.4 the printed
reading collides (its tangent can point into another agent's wedge) and on
Example 3 it locks two agents at :math:`d_{stop}` for ever; the safe reading
reaches the formation of all the thesis's examples without a collision.

Geometry of one pair (:math:`E_i`, :math:`E_j` with :math:`E_j` in the
avoidance group :math:`A_{E_i}(R_{avo})` of :math:`E_i`).  The two inner
("intersect") common tangents :math:`l_2, l_3` touch :math:`E_i` at
:math:`p_i^{l_k}` and :math:`E_j` at :math:`p_j^{l_k}`; with the tangent
vectors :math:`t_k = p_j^{l_k} - p_i^{l_k}` (from :math:`E_i` to
:math:`E_j`),

.. math::

    \psi_{ij} = \arccos\frac{t_2\cdot t_3}{|t_2||t_3|} \quad (2.23),\qquad
    m_{ij} = \frac{t_2}{|t_2|} + \frac{t_3}{|t_3|} \quad (2.25),\qquad
    \varphi_{ij} = \arccos\frac{u_i\cdot m_{ij}}{|u_i||m_{ij}|} \quad (2.27).

:math:`\psi_{ij}` is the opening of the wedge of directions along which a
translating :math:`E_i` runs into :math:`E_j`, and :math:`m_{ij}` its
bisector, so :math:`\varphi_{ij} < \psi_{ij}/2` says that :math:`u_i` points
into the wedge ("moves through the possible collision area").  The wedge is
exactly the translational collision cone, for ellipses as for circles (for
two circles :math:`\psi = 2\arcsin((r_i + r_j)/|c_i - c_j|)`): a ray from
the origin touches the Minkowski difference :math:`E_j - E_i` along a
direction :math:`t` when the line with that direction through a support
point of :math:`E_i` also supports :math:`E_j` from the other side, i.e. is
an inner common tangent.  The angles are evaluated as
:math:`\operatorname{atan2}(|a\times b|, a\cdot b)`, the same angle as the
printed arccos, accurate near 0 and :math:`\pi`.

The tangents and the minimum distances come from the geometry core
(:func:`optformation.tangency.tangents_batch`, one batched call for all pairs
of all avoidance groups, whose ``distance`` is exact) when
``params.distance`` is ``"fast"`` or ``"qp"``, and from the thesis's
searches (:func:`optformation.thesis.search.search_tangents`, Algorithms 2-3,
and :func:`~optformation.thesis.search.search_min_distance`, Algorithm 1)
when it is ``"search"``, the faithful default.  Which of the two inner
tangents is called :math:`l_2` and which :math:`l_3` does not matter: every
formula above and below is symmetric in them (:mod:`optformation.tangency`
documents its orientation).

Both steps are synchronous (every agent's correction is computed from the
same state and the loop moves all agents at once), as the
collision-freeness arguments (2.33)-(2.36) and (3.13)-(3.20) assume (both
:math:`E_i` and :math:`E_l` move in the same iteration).

Thesis note: Algorithm 6 (lines 18-24) updates :math:`p_i^c` inside the loop
over the agents, so that, read literally, later agents see the earlier ones
already moved; that Gauss-Seidel order is not the one the analysis uses and
depends on the agents' numbering, so the synchronous order is used.

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Algorithm 5 and
   eqs. (2.23)-(2.25) (Chapter 2), eqs. (3.7)-(3.12) (Chapter 3).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._validate import as_choice
from ..control.base import AvoidanceStep, StepContext
from ..control.displacement import PreviousDesired, neighbourhood_edges, theorem1_bound
from ..errors import ValidationError
from ..params import Ch2Params, Ch3Params
from ..separation import distances

__all__ = [
    "CollisionAngleAvoidance",
    "AdaptiveAvoidance",
    "PairGeometry",
    "pair_geometry",
    "vector_angle",
    "avoidance_angles",
    "travel_limit",
    "READINGS",
]


def vector_angle(a: Any, b: Any) -> np.ndarray:
    r"""Angle :math:`\langle a, b\rangle = \arccos(a\cdot b / (|a||b|)) \in [0, \pi]`, vectorised.

    Computed as :math:`\operatorname{atan2}(|a \times b|, a\cdot b)` (the same
    angle, accurate near 0 and :math:`\pi`).  Broadcasts over leading
    dimensions; the last dimension has size 2.  A zero vector gives 0.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    dot = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]
    return np.arctan2(np.abs(cross), dot)


class PairGeometry:
    r"""Inner tangents and minimum distances of the directed pairs ``(rows[k], cols[k])``.

    Attributes
    ----------
    rows, cols : ndarray of int, shape (P,)
        Agent :math:`i` and the agent :math:`j` of its avoidance group.
    vectors : ndarray, shape (P, 2, 2)
        ``vectors[k, m]`` is the tangent vector :math:`t = p_j^{l} - p_i^{l}`
        of inner tangent ``m`` (0: :math:`l_2`, 1: :math:`l_3`), from the
        tangent point on :math:`E_i` to the one on :math:`E_j`.
    distance : ndarray, shape (P,)
        Minimum distance :math:`d_{ij}^{min}` (0 for pairs that touch or
        overlap).
    valid : ndarray of bool, shape (P,)
        False where the pair touches or overlaps (no inner tangents;
        ``vectors`` is NaN).
    psi : ndarray, shape (P,)
        Collision angle (2.23).
    midline : ndarray, shape (P, 2)
        Midline (2.25).
    normal : ndarray, shape (P, 2)
        Unit vector from the closest point of :math:`E_i` to the closest
        point of :math:`E_j` (the direction of :math:`d_{ij}^{min}` in
        Remark 2); NaN where not ``valid``.
    """

    def __init__(self, rows, cols, vectors, distance, valid, normal=None):
        self.rows = rows
        self.cols = cols
        self.vectors = vectors
        self.distance = distance
        self.valid = valid
        self.normal = np.full((rows.shape[0], 2), np.nan) if normal is None else normal
        with np.errstate(invalid="ignore", divide="ignore"):
            t2, t3 = vectors[:, 0], vectors[:, 1]
            self.psi = vector_angle(t2, t3)
            self.midline = t2 / np.hypot(t2[:, :1], t2[:, 1:]) + t3 / np.hypot(t3[:, :1], t3[:, 1:])

    def __len__(self) -> int:
        return self.rows.shape[0]


class _PairTable:
    """Distances and inner tangents of unordered pairs ``a < b`` of one state, sorted by the key ``a * n + b``.

    Distances, normals and overlap flags are filled for every pair added;
    the tangent points only where ``has_t`` (computed on demand).
    """

    def __init__(self, n: int):
        self.n = n
        self.keys = np.zeros(0, dtype=np.int64)
        self.distance = np.zeros(0)
        self.normal = np.zeros((0, 2))
        self.overlap = np.zeros(0, dtype=bool)
        self.has_t = np.zeros(0, dtype=bool)
        self.tvalid = np.zeros(0, dtype=bool)
        self.p1 = np.zeros((0, 2, 2))
        self.p2 = np.zeros((0, 2, 2))

    def find(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions of ``keys`` in the table and whether each is there."""
        if self.keys.size == 0:
            return np.zeros(keys.shape[0], dtype=np.int64), np.zeros(keys.shape[0], dtype=bool)
        pos = np.minimum(np.searchsorted(self.keys, keys), self.keys.size - 1)
        return pos, self.keys[pos] == keys

    def add(self, keys, distance, normal, overlap, *, p1=None, p2=None, tvalid=None) -> None:
        """Add rows for new (sorted, distinct) ``keys``; with ``p1, p2, tvalid`` their tangents too."""
        m = keys.shape[0]
        has = p1 is not None
        if not has:
            p1 = p2 = np.full((m, 2, 2), np.nan)
            tvalid = np.zeros(m, dtype=bool)
        allkeys = np.concatenate([self.keys, keys])
        order = np.argsort(allkeys, kind="stable")
        self.keys = allkeys[order]
        for name, new in (("distance", distance), ("normal", normal), ("overlap", overlap), ("has_t", np.full(m, has)),
                          ("tvalid", tvalid), ("p1", p1), ("p2", p2)):
            setattr(self, name, np.concatenate([getattr(self, name), new])[order])


#: Distance above which a pair is clear for certain (the exact kernels agree that it has tangents),
#: so that its tangents may be left uncomputed when no decision needs them.
_CLEAR = 1e-6


def pair_geometry(ctx: StepContext, rows: np.ndarray, cols: np.ndarray, *, distance: str, delta: float,
                  tangents: Any = True) -> PairGeometry:
    """Tangents and distances of the directed pairs, each unordered pair computed once.

    ``distance="fast"``/``"qp"``: one call of
    :func:`optformation.tangency.tangents_batch` (exact tangents and exact
    distances); ``"search"``: the thesis's Algorithms 1-3 per pair, with
    ``delta`` and the run's random stream ``ctx.rng`` (the pairs in
    increasing order of ``(min(i, j), max(i, j))``).  For the exact methods
    the distances and the separating normals come from the step's proximity
    cache (``ctx.cache["proximity"]``, shared with the audit) or
    :func:`optformation.separation.distances`; for the search, from its
    closest points.  Results are kept in ``ctx.cache["tangents"]`` (a dict
    ``method -> table`` of the unordered pairs ``a < b`` seen in the step:
    distance, unit normal from :math:`E_a` to :math:`E_b`, overlap, and the
    inner tangent points on :math:`E_a` and on :math:`E_b` where computed),
    so that a later call computes only what it has not seen.  Vectorised over
    the pairs (the search excepted).

    ``tangents``: ``True`` (all pairs), ``False`` (none) or a boolean mask
    of the pairs whose tangents are wanted (exact methods; the search always
    gives both).  A pair without computed tangents has ``valid`` False and
    NaN ``vectors``; its ``normal`` is given when its distance exceeds
    ``_CLEAR`` (then the tangents exist), NaN otherwise.
    """
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    P = rows.shape[0]
    if P == 0:
        return PairGeometry(rows, cols, np.full((0, 2, 2), np.nan), np.zeros(0), np.zeros(0, dtype=bool), np.full((0, 2), np.nan))
    n = ctx.state.n
    a = np.minimum(rows, cols)
    b = np.maximum(rows, cols)
    keys = a * n + b
    method = "search" if distance == "search" else "exact"
    store = ctx.cache.setdefault("tangents", {})
    table = store.get(method)
    if table is None or table.n != n:
        table = store[method] = _PairTable(n)
    pos, known = table.find(keys)
    E = None
    if not np.all(known):
        miss = np.unique(keys[~known])  # increasing keys: lexicographic (a, b)
        ma, mb = miss // n, miss % n
        E = _ellipses(ctx)
        if method == "exact":
            prox = ctx.cache.get("proximity")
            if prox is not None and hasattr(prox, "pair_data"):
                db = prox.pair_data(np.stack([ma, mb], 1))  # shared with the audit
            else:
                db = distances(E[ma], E[mb])
            table.add(miss, np.asarray(db.distance, dtype=float), np.asarray(db.normal, dtype=float).reshape(-1, 2),
                      np.asarray(db.overlap, dtype=bool))
        else:
            found = [_search_pair(E[int(x)], E[int(y)], ctx.rng, delta) for x, y in zip(ma, mb)]
            table.add(miss, np.array([f[2] for f in found], dtype=float), np.array([f[4] for f in found], dtype=float).reshape(-1, 2),
                      np.zeros(miss.size, dtype=bool), p1=np.array([f[0] for f in found]).reshape(-1, 2, 2),
                      p2=np.array([f[1] for f in found]).reshape(-1, 2, 2), tvalid=np.array([f[3] for f in found], dtype=bool))
        pos, known = table.find(keys)
    if method == "exact":
        want = np.ones(P, dtype=bool) if tangents is True else (np.zeros(P, dtype=bool) if tangents is False
                                                                else np.asarray(tangents, dtype=bool))
        need = want & ~table.has_t[pos]
        if np.any(need):
            from ..tangency import tangents_batch

            mk = np.unique(keys[need])
            mpos = table.find(mk)[0]
            E = _ellipses(ctx) if E is None else E
            tb = tangents_batch(E[mk // n], E[mk % n])
            table.p1[mpos] = tb.inner_point1
            table.p2[mpos] = tb.inner_point2
            table.tvalid[mpos] = tb.valid
            table.has_t[mpos] = True
    has_t = table.has_t[pos]
    valid = has_t & table.tvalid[pos] & ~table.overlap[pos]
    dist = table.distance[pos]
    forward = rows == a
    pa, pb = table.p1[pos], table.p2[pos]
    vectors = np.where(forward[:, None, None], pb - pa, pa - pb)
    vectors[~valid] = np.nan
    w = table.normal[pos]
    normal = np.where(forward[:, None], w, -w)
    normal[~(valid | (~has_t & ~table.overlap[pos] & (dist > _CLEAR)))] = np.nan
    return PairGeometry(rows, cols, vectors, dist.copy(), valid, normal)


def _ellipses(ctx: StepContext):
    """The state's EllipseArray, built once per step (``ctx.cache["ellipses"]``)."""
    E = ctx.cache.get("ellipses")
    if E is None:
        E = ctx.state.ellipses()
        ctx.cache["ellipses"] = E
    return E


def _search_pair(e1, e2, rng, delta):
    """Algorithms 1-3 for one pair: ``(inner points on e1, on e2, distance, valid, normal)``."""
    from ..tangency import OverlapError
    from .search import search_min_distance, search_tangents

    nan = (np.full((2, 2), np.nan), np.full((2, 2), np.nan), 0.0, False, np.full(2, np.nan))
    d = search_min_distance(e1, e2, seed=rng, delta=delta)
    if d.overlap or not d.distance > 0:
        return nan
    try:
        t = search_tangents(e1, e2, seed=rng, delta=delta)
    except OverlapError:
        return nan
    p1 = np.array([t.inner[0].point1, t.inner[1].point1], dtype=float)
    p2 = np.array([t.inner[0].point2, t.inner[1].point2], dtype=float)
    w = np.asarray(d.point2, dtype=float) - np.asarray(d.point1, dtype=float)
    return p1, p2, float(d.distance), True, w / math.hypot(w[0], w[1])


def avoidance_angles(geom: PairGeometry, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""The angles :math:`\varphi_{ij}` (2.27) and the conflict flags :math:`\varphi_{ij} < \psi_{ij}/2`.

    Pairs that touch or overlap (no tangents) count as conflicts.
    """
    ui = u[geom.rows]
    with np.errstate(invalid="ignore"):
        phi = vector_angle(ui, geom.midline)
        conflict = np.where(geom.valid, phi < 0.5 * geom.psi, True)
    return phi, conflict


def _first_per_group(groups: np.ndarray, keys: np.ndarray, *ties: np.ndarray) -> np.ndarray:
    """Index of the smallest ``keys`` entry in each group (``groups`` any order); equal keys go to the
    smallest ``ties[0]``, then ``ties[1]``, ... (else to the earlier entry)."""
    order = np.lexsort((*ties[::-1], keys, groups))
    g = groups[order]
    first = np.ones(g.shape[0], dtype=bool)
    first[1:] = g[1:] != g[:-1]
    return order[first]


#: Readings of the tangent choice (2.29) and step length (2.30); see CollisionAngleAvoidance.
READINGS: tuple[str, ...] = ("safe", "printed")

#: Largest share of a gap one agent may close per step in the safe reading:
#: two agents closing at most half of (d - d_stop) each keep d >= d_stop (2.34)-(2.36).
SAFE_SHARE = 0.5

#: Angular tolerance (radians) of "outside every wedge" for a tangent ray,
#: which lies on the boundary of its own wedge.
_WEDGE_TOL = 1e-9


def _group_min(geom: PairGeometry, n: int) -> np.ndarray:
    """Minimum distance from each agent to its avoidance group (``inf`` if empty)."""
    out = np.full(n, np.inf)
    np.minimum.at(out, geom.rows, geom.distance)
    return out


def travel_limit(geom: PairGeometry, agents: np.ndarray, directions: np.ndarray, coef: np.ndarray, d_stop: float) -> np.ndarray:
    r"""Longest step along each direction that keeps Remark 2's travel bound with every member.

    Remark 2 bounds the travel of :math:`E_i` *projected on the direction of*
    :math:`d_{ij}^{min}` (2.33): with :math:`n_{ij}` the unit vector of
    :math:`d_{ij}^{min}` and :math:`\cos\alpha_{ij} = \hat t\cdot n_{ij}`,

    .. math::

        s_i = \min_{j:\ \cos\alpha_{ij} > 0}\ \frac{c_i\,(d_{ij}^{min} - d_{stop})^+}{\cos\alpha_{ij}},

    so that :math:`s_i\cos\alpha_{ij} \le c_i (d_{ij}^{min} - d_{stop})`
    for every member (``inf`` when the direction approaches none).  The
    bound is rigorous: the distance between :math:`E_i + a` and :math:`E_j +
    b` is convex in :math:`(a, b)`, so :math:`d \ge d_{ij}^{min} -
    a\cdot n_{ij} + b\cdot n_{ij}`, which is (2.33); with :math:`c_i, c_j
    \le 1/2` the pair keeps :math:`d \ge d_{stop}` (2.34)-(2.36).

    ``directions`` are unit vectors (rows for ``agents``, sorted), ``coef``
    the per-agent :math:`c_i` (:math:`\zeta`, or :math:`\sigma\tilde\zeta_i`).
    A touching pair (NaN normal) allows no step.
    """
    out = np.full(agents.shape[0], np.inf)
    if agents.size == 0 or len(geom) == 0:
        return out
    pos = np.searchsorted(agents, geom.rows)
    member = (pos < agents.shape[0]) & (agents[np.minimum(pos, agents.shape[0] - 1)] == geom.rows)
    k = np.nonzero(member)[0]
    q = pos[k]
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.einsum("ij,ij->i", directions[q], geom.normal[k])
        share = coef[geom.rows[k]] * np.maximum(0.0, geom.distance[k] - d_stop)
        limit = np.where(np.isnan(cos), 0.0, np.where(cos > 0, share / np.where(cos > 0, cos, 1.0), np.inf))
    np.minimum.at(out, q, limit)
    return out


def _printed_tangent(geom: PairGeometry, u: np.ndarray, conflict: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""(2.29) as printed: the tangent of a conflicting pair closest in angle to :math:`u_i`.

    For each agent with a conflict (in increasing order), the pair index and
    the tangent (0, 1); a touching pair (no tangents) gives -1 (stop).
    """
    k = np.nonzero(conflict)[0]
    ok = geom.valid[k]
    theta = vector_angle(u[geom.rows[k]][:, None, :], geom.vectors[k])  # (c, 2)
    theta = np.where(ok[:, None], theta, -1.0)  # a touching pair wins and stops the agent
    which = _first_per_group(np.repeat(geom.rows[k], 2), theta.ravel())
    pair = k[which // 2]
    tk = which % 2
    return np.where(geom.valid[pair], pair, -1), np.where(geom.valid[pair], tk, -1)


def _free_tangent(geom: PairGeometry, u: np.ndarray, agents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""The tangent ray closest in angle to :math:`u_i` that lies outside every collision wedge.

    Candidates are the two inner tangent vectors of every pair of the
    avoidance group of :math:`E_i`; a candidate is feasible when its angle to
    every midline :math:`m_{ij}` is at least :math:`\psi_{ij}/2` (it does not
    point into any wedge).  Returns, per agent of ``agents``, the pair index
    and tangent (0, 1), or -1 when no candidate is feasible (the agent is
    surrounded) or a pair of its group touches.  Ties go to the first
    candidate in the order (pair index, tangent).

    Vectorised over all agents at once: the :math:`\sum_i 2 m_i^2`
    (candidate, member) combinations of the groups (:math:`m_i` members) in
    one array.
    """
    agents = np.asarray(agents, dtype=np.int64)
    A = agents.shape[0]
    pair = np.full(A, -1, dtype=np.int64)
    tk = np.full(A, -1, dtype=np.int64)
    if A == 0 or len(geom) == 0:
        return pair, tk
    order = np.argsort(geom.rows, kind="stable")
    rows_sorted = geom.rows[order]
    lo = np.searchsorted(rows_sorted, agents, side="left")
    hi = np.searchsorted(rows_sorted, agents, side="right")
    m = hi - lo
    # an agent whose group has a touching pair (no tangents) is left at -1
    bad = np.concatenate([[0], np.cumsum(~geom.valid[order])])
    good = (m > 0) & (bad[hi] - bad[lo] == 0)
    q = np.flatnonzero(good)
    if q.size == 0:
        return pair, tk
    mq, loq = m[q], lo[q]
    start = np.concatenate([[0], np.cumsum(mq)[:-1]])  # offset of each agent's members in ``sel``
    M = int(mq.sum())
    owner = np.repeat(np.arange(q.size), mq)  # agent (index into q) of each member
    sel = order[np.repeat(loq, mq) + (np.arange(M) - np.repeat(start, mq))]  # pair index of each member
    # candidates: (member, tangent), member-major as in vectors[ks].reshape(-1, 2)
    cand_pair = np.repeat(sel, 2)
    cand_t = np.tile(np.array([0, 1]), M)
    cand_owner = np.repeat(owner, 2)
    V = geom.vectors[cand_pair, cand_t]  # (2M, 2)
    # combinations (candidate, member of the same group)
    reps = mq[cand_owner]
    C = np.repeat(np.arange(2 * M), reps)
    cstart = np.concatenate([[0], np.cumsum(reps)[:-1]])
    member = sel[np.repeat(start[cand_owner], reps) + (np.arange(C.size) - np.repeat(cstart, reps))]
    ang = vector_angle(V[C], geom.midline[member])
    inside = ang < 0.5 * geom.psi[member] - _WEDGE_TOL
    feasible = np.bincount(C, weights=inside, minlength=2 * M) == 0
    theta = np.where(feasible, vector_angle(u[agents[q]][cand_owner], V), np.inf)
    # the first minimiser per agent (candidates are in their order within each agent)
    best = _first_per_group(cand_owner, theta)
    hit = feasible[best]
    pair[q[hit]] = cand_pair[best[hit]]
    tk[q[hit]] = cand_t[best[hit]]
    return pair, tk


class _AngleAvoidance(AvoidanceStep):
    """Shared machinery of the two avoidance steps (see the subclasses)."""

    _params_class: type = Ch2Params
    _model = "edge"

    def __init__(self, params=None, *, reading: str = "safe"):
        if params is None:
            params = self._params_class()
        if not isinstance(params, self._params_class):
            raise ValidationError("params", params, f"must be a {self._params_class.__name__}")
        self.params = params
        self.reading = as_choice("reading", reading, READINGS)
        self._info: dict[str, Any] = {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r}, reading={self.reading!r})"

    def reset(self, state, rng) -> None:
        self._info = {}

    def info(self) -> dict[str, Any]:
        return dict(self._info)

    def geometry(self, ctx: StepContext, tangents: Any = True) -> PairGeometry:
        """Tangents and distances of every (agent, member of its avoidance group) pair.

        ``tangents`` as in :func:`pair_geometry` (``True``: all, cached for
        the step; ``False``: distances and normals only; a mask over the
        pairs of :func:`neighbourhood_edges`).
        """
        delta = getattr(self.params, "delta", Ch2Params().delta)
        rows, cols = neighbourhood_edges(ctx, "avoidance", self.params.R_avo, self._model)
        if tangents is not True:
            return pair_geometry(ctx, rows, cols, distance=self.params.distance, delta=delta, tangents=tangents)
        key = ("avoidance_geometry", float(self.params.R_avo), self._model, self.params.distance, float(delta))
        geom = ctx.cache.get(key)
        if geom is None:
            geom = pair_geometry(ctx, rows, cols, distance=self.params.distance, delta=delta)
            ctx.cache[key] = geom
        return geom

    def _conflicts(self, ctx: StepContext, u: np.ndarray, speed: np.ndarray, coef: np.ndarray):
        r"""The pair geometry and the conflicting pairs of the step (the pairs that trigger a correction).

        A pair :math:`(i, j)` conflicts when :math:`u_i \ne 0` points into
        the wedge of :math:`E_j` (:math:`\varphi_{ij} < \psi_{ij}/2`, or the
        pair touches) and, in the safe reading, the travel of :math:`u_i`
        towards :math:`E_j` exceeds its share,
        :math:`|u_i|\cos\alpha_{ij} > c_i (d_{ij}^{min} - d_{stop})^+`.

        The share test needs only the distances and normals, so in the safe
        reading with the exact kernels the tangents are computed (in one
        batch) only for the groups of the agents that have a pair failing it:
        only such a pair can conflict, and the free tangent and the travel
        limit of a conflicting agent look at every member of its group.  The
        decisions are those of computing every tangent.  The printed reading
        and the search compute all of them.
        """
        prm = self.params
        if self.reading == "printed" or prm.distance == "search":
            geom = self.geometry(ctx)
            need = None
        else:
            geom = self.geometry(ctx, tangents=False)
            need = self._share_exceeded(geom, u, speed, coef) & (speed > 0)[geom.rows]
            if np.any(need):
                geom = self.geometry(ctx, tangents=np.isin(geom.rows, np.unique(geom.rows[need])))
        phi, conflict = avoidance_angles(geom, u)
        conflict &= (speed > 0)[geom.rows]
        if self.reading == "safe":
            conflict &= self._share_exceeded(geom, u, speed, coef)
        if need is not None:
            # the other pairs keep their nominal step by the share test (their normal is known; said again here)
            conflict &= need
        return geom, phi, conflict

    def _share_exceeded(self, geom: PairGeometry, u: np.ndarray, speed: np.ndarray, coef: np.ndarray) -> np.ndarray:
        """Pairs whose nominal travel towards the member exceeds its share (2.33)-(2.34); NaN normals (touching) count."""
        with np.errstate(invalid="ignore", divide="ignore"):
            u_hat = u[geom.rows] / speed[geom.rows][:, None]
            cos = np.einsum("ij,ij->i", u_hat, geom.normal)
        share = coef[geom.rows] * np.maximum(0.0, geom.distance - self.params.d_stop)
        return ~(speed[geom.rows] * cos <= share)  # NaN (touching) stays a conflict

    # hooks ------------------------------------------------------------------
    def _coefficient(self, ctx, geom, desired) -> np.ndarray:
        """Per-agent factor ``c_i`` of the corrected length ``c_i (d - d_stop)^+``."""
        raise NotImplementedError

    def _printed_choice(self, geom, u, phi, conflict):
        """(pair, tangent) per conflicting agent, as printed."""
        raise NotImplementedError

    # the step ---------------------------------------------------------------
    def apply(self, ctx: StepContext, u: np.ndarray, u_phi: np.ndarray, desired: np.ndarray):
        """Corrected ``(u, u_phi)``; ``u_phi`` is returned unchanged."""
        prm = self.params
        n = ctx.state.n
        u = np.array(u, dtype=float, copy=True)
        desired = np.asarray(desired, dtype=float)
        info = {
            "corrected": np.zeros(n, dtype=bool),
            "partner": np.full(n, -1, dtype=np.int64),
            "tangent": np.full(n, -1, dtype=np.int64),
            "d_min": np.full(n, np.nan),
        }
        coef = self._coefficient(ctx, None, desired)
        if self.reading == "safe":
            coef = np.minimum(coef, SAFE_SHARE)
        speed = np.hypot(u[:, 0], u[:, 1])
        geom, phi, conflict = self._conflicts(ctx, u, speed, coef)
        if len(geom):
            agents = np.unique(geom.rows[conflict])
            if agents.size:
                if self.reading == "printed":
                    pair, tk = self._printed_choice(geom, u, phi, conflict)
                else:
                    pair, tk = _free_tangent(geom, u, agents)
                found = pair >= 0
                pk = np.where(found, pair, 0)
                t = geom.vectors[pk, np.where(found, tk, 0)]
                with np.errstate(invalid="ignore", divide="ignore"):
                    t_hat = t / np.hypot(t[:, :1], t[:, 1:])
                if self.reading == "printed":
                    d = geom.distance[pk]
                    length = np.where(found, coef[agents] * np.maximum(0.0, d - prm.d_stop), 0.0)
                else:
                    d = _group_min(geom, n)[agents]
                    limit = travel_limit(geom, agents, np.where(found[:, None], t_hat, 0.0), coef, prm.d_stop)
                    length = np.where(found, np.minimum(limit, speed[agents]), 0.0)
                u[agents] = np.where((length > 0)[:, None], length[:, None] * t_hat, 0.0)
                info["corrected"][agents] = True
                info["partner"][agents] = np.where(found, geom.cols[pk], -1)
                info["tangent"][agents] = np.where(found, tk, -1)
                info["d_min"][agents] = d
        info["n_corrected"] = int(np.count_nonzero(info["corrected"]))
        self._finish(ctx, info, u, desired, coef)
        self._info = info
        return u, np.asarray(u_phi, dtype=float)

    def _finish(self, ctx, info, u, desired, coef) -> None:
        g = np.array(desired, dtype=float, copy=True)
        c = info["corrected"]
        g[c] = ctx.state.positions[c] + u[c]
        ctx.cache["avoidance_desired"] = g


class CollisionAngleAvoidance(_AngleAvoidance):
    r"""Chapter 2 collision avoidance: Algorithm 5, eqs. (2.23)-(2.32).

    For each agent :math:`E_i` with avoidance group :math:`A_{E_i}(R_{avo})`
    (Assumption 2, eq. 2.9: boundaries within :math:`R_{avo}`), the nominal
    control :math:`u_i` of (2.19) is kept when every
    :math:`\varphi_{ij} \ge \psi_{ij}/2`.  Otherwise it is replaced by a step
    along an inner tangent,

    .. math::

        |u_i^d| = \zeta\,\bigl(d_{il}^{min} - d_{stop}\bigr)^+ \quad (2.30),\qquad
        u_i^d = |u_i^d|\,\frac{t}{|t|} \quad (2.31),\qquad
        g_i^d = p_i^c + u_i^d \quad (2.32).

    ``reading="printed"``: :math:`t` is the inner tangent vector (of
    :math:`l_2^{ij}` or :math:`l_3^{ij}`, from :math:`E_i` to :math:`E_j`)
    closest in angle to :math:`u_i` among the agents :math:`E_j` with
    :math:`\varphi_{ij} < \psi_{ij}/2`,

    .. math::

        \vartheta_i = \min_{j,\,k}\ \langle u_i, p_j^{l_k} - p_i^{l_k}\rangle \quad (2.29),

    :math:`E_l` its agent and :math:`d_{il}^{min}` the distance to it.

    ``reading="safe"`` (default) makes the step do what the text says it does
    ("find an optimal path by removing the possible collision areas on the
    path of each agent", collision-free by (2.33)-(2.36)); see the Thesis
    notes:

    - :math:`t` is the inner tangent vector of the avoidance group closest in
      angle to :math:`u_i` *that points into no collision wedge* (the
      boundary of the union of the wedges, :math:`\varphi \ge \psi/2` for
      every member of the group); none: the agent stops;
    - the step length keeps Remark 2's bound on the travel *projected on
      the direction of* :math:`d_{ij}^{min}` (2.33) for every member:
      :math:`|u_i^d| = \min\bigl(|u_i|,\ \min_{j:\cos\alpha_{ij} > 0}
      c\,(d_{ij}^{min} - d_{stop})^+/\cos\alpha_{ij}\bigr)` with
      :math:`\cos\alpha_{ij} = \hat t\cdot n_{ij}` and :math:`c =
      \min(\zeta, 1/2)` (:func:`travel_limit`): no pair closes more than
      :math:`2c(d - d_{stop}) \le d - d_{stop}` in a step (2.34)-(2.36),
      and the step is never longer than the agent intends;
    - a nominal step whose travel towards each member whose wedge it enters
      is already within that share (:math:`|u_i|\cos\alpha_{ij} \le
      c\,(d_{ij}^{min} - d_{stop})`) is kept.

    Parameters
    ----------
    params : Ch2Params, optional
        Uses ``R_avo``, ``zeta``, ``d_stop``, ``distance``, ``delta``.
    reading : {"safe", "printed"}

    Notes
    -----
    Thesis note: (2.29) prints :math:`\langle u_i, (p_i^{l_j}, p_j^{l_k})\rangle`
    with :math:`k = 2, 3` and Algorithm 5 line 12 :math:`k = 1, 2`; both
    mean the two inner tangents of a pair, as vectors from :math:`E_i` to
    :math:`E_j`.

    Thesis note: the printed choice can point into the wedge of another
    member of the group, and its length :math:`\zeta(d_{il} - d_{stop})`
    concerns :math:`E_l` only: in Example 1 (with :math:`\Delta t = 0.1`) it
    drives agent 2 into agent 3 (:math:`d_{23} = 0.13` while
    :math:`d_{21} = 1.5` sets the step).  It also walks along the tangent
    towards :math:`E_l` with a step that shrinks as :math:`\zeta(d -
    d_{stop})`, so that two agents whose paths cross close in on
    :math:`d_{stop}` and stay there (Example 3; the "stuck problem" that
    Chapter 4 introduces its probability-driven controller for).  The safe
    reading leaves the wedges through their common boundary and brakes only
    the component of the step that closes a gap, which is what the argument
    (2.33)-(2.36) is about (:math:`d_{il}` there is the travel "projected
    onto the direction of :math:`d_{il}^{min}`"); the bound is rigorous,
    since the distance between :math:`E_i + a` and :math:`E_j + b` is convex
    in :math:`(a, b)`.

    Thesis note: (2.30) makes the corrected step independent of
    :math:`|u_i|`.  Near the formation, agents within :math:`R_{avo}` of each
    other have tiny nominal steps that point into a wedge every other
    iteration, and steps of :math:`\zeta (d - d_{stop}) \approx 1` (the
    "jagged" control signals of Figures 2.20-2.21) keep them from settling
    (Example 1 stalls at a displacement error of about 0.6).  Remark 2 says
    :math:`\zeta` sets "the moving distance that an agent intends to go";
    the safe reading never moves an agent farther than it intends, and
    leaves alone a step that is as safe as the corrected one would be.

    Thesis note: (2.36) needs :math:`\zeta \le 1/2` while (2.30) allows
    :math:`\zeta \le 1`; the safe reading uses :math:`\min(\zeta, 1/2)` in
    the travel bound.

    Thesis note: "agents will stop moving when their minimum distance
    :math:`d_{min}^{il} \le d_{stop}`" is the positive part in (2.30).  An
    agent whose nominal control points out of every wedge keeps it.  A pair
    that touches or overlaps (no inner tangents; it cannot happen while the
    audit reports no collision) stops the agent, and so does
    :math:`u_i = 0`.

    :meth:`info` gives ``corrected`` (bool per agent), ``partner`` (the
    agent whose tangent is followed, -1), ``tangent`` (0 for :math:`l_2`,
    1 for :math:`l_3`, -1), ``d_min`` (:math:`d_{il}^{min}` of (2.30) as
    printed; the distance to the nearest member in the safe reading; NaN)
    and ``n_corrected``.  The desired positions :math:`g_i^d`
    of (2.32) are put in ``ctx.cache["avoidance_desired"]``.
    """

    name = "thesis-ch2-avoidance"
    _params_class = Ch2Params
    _model = "edge"

    def __init__(self, params: Ch2Params | None = None, *, reading: str = "safe"):
        super().__init__(params, reading=reading)

    def _coefficient(self, ctx, geom, desired) -> np.ndarray:
        return np.full(ctx.state.n, self.params.zeta)

    def _printed_choice(self, geom, u, phi, conflict):
        return _printed_tangent(geom, u, conflict)


class AdaptiveAvoidance(_AngleAvoidance):
    r"""Chapter 3 adaptive collision avoidance: eqs. (3.7)-(3.12).

    The avoidance group :math:`A_{E_i}(R_{avo})` is the set of agents that
    meet the avoidance oval of :math:`E_i` (semi-axes :math:`a_i + R_{avo}`,
    :math:`b_i + R_{avo}`, Section 3.2).  With :math:`\psi_{ij}(k)` (3.7) and
    :math:`\varphi_{ij}(k)` the angle between :math:`u_i(k)` of (3.5) and the
    midline :math:`m_{ij}(k)` (3.8), agent :math:`E_i` moves through the
    possible collision area when some :math:`\varphi_{ij}(k) <
    \psi_{ij}(k)/2`; then

    .. math::

        u_i^d(k) = \sigma\,|u_i^d(k)|\,\frac{t}{|t|} \quad (3.9),\qquad
        |u_i^d(k)| = \tilde\zeta_i(k)\,\bigl(d_{il}^{min}(k) - d_{stop}\bigr)^+ \quad (3.10),

    .. math::

        g_i(k) = p_i^c(k) + u_i^d(k)/\sigma \quad (3.11),\qquad
        \tilde\zeta_i(k) = \lambda\,\frac{d_i(k)}{\sum_{j \in A_{E_i}} d_{ij}^{min}(k)} \quad (3.12),

    with :math:`d_i(k) = |g_i(k-1) - p_i^c(k)|`
    (:class:`optformation.control.displacement.PreviousDesired`; see its
    Thesis note).

    ``reading="printed"``: :math:`E_l` is the agent of smallest
    :math:`\varphi_{il}(k)` among those that trigger the update and
    :math:`t` the inner tangent vector of :math:`(E_i, E_l)`
    (:math:`l_1^{il}` or :math:`l_2^{il}`) closest in angle to
    :math:`u_i(k)`.  ``reading="safe"`` (default): the tangent, the
    projected-travel bound and the kept nominal steps of
    :class:`CollisionAngleAvoidance`, with :math:`\zeta` replaced by
    :math:`\sigma\tilde\zeta_i(k)` (capped at 1/2 in the travel bound:
    (3.12) grows without bound as the agents get close,
    :math:`\sigma\tilde\zeta_i = 3.5` was seen in the Section 3.5 example
    with other seeds).

    Parameters
    ----------
    params : Ch3Params, optional
        Uses ``R_avo``, ``sigma``, ``d_stop``, ``epsilon``, ``lam``,
        ``distance`` (Ch3Params has no ``delta``; the searches use
        Chapter 2's 0.01).
    reading : {"safe", "printed"}

    Notes
    -----
    Thesis note: (3.8) prints :math:`\arccos(u_i\cdot u_j / (|u_i||u_j|))`,
    the angle between the controls of the two agents, while the text defines
    :math:`\varphi_{ij}(k)` as the angle between :math:`u_i(k)` and the
    midline :math:`m_{ij}(k)` of :math:`\psi_{ij}(k)`; the midline is used.

    Thesis note: the text says "if :math:`\varphi_{ij}(k) > \psi_{ij}(k)`
    exists, then agent :math:`E_i` will move through possible collision
    area".  A direction farther from the midline than the whole wedge is
    *outside* it; the reading consistent with "moves through the possible
    collision area" is Chapter 2's :math:`\varphi_{ij}(k) < \psi_{ij}(k)/2`
    (inside the wedge of half-angle :math:`\psi/2` about the midline).

    Thesis note: (3.12) names the coefficient :math:`\xi_i(k)` while (3.10)
    and Figure 3.7 use :math:`\tilde\zeta_i(k)`; they are one coefficient.
    Its sum runs over the avoidance group :math:`A_{E_i}(R_{avo})` (the
    :math:`p` agents named after (3.12)).  ``info()["zeta"]`` is
    :math:`\tilde\zeta_i(k)` for the agents that avoid and 0 for the others
    (Figure 3.7: "ζ = 0 implies that there is no possibility of collision").

    Thesis note: "E_l satisfying :math:`\varphi_{il}(k)` is the minimum
    among the avoidance group" is read among the agents that trigger the
    update (the minimum over the whole group may belong to an agent whose
    wedge :math:`u_i` does not enter); which tangent of :math:`(E_i, E_l)` is
    followed (":math:`o = 1, 2`") is not stated and is taken, as in (2.29),
    as the one closest in angle to :math:`u_i(k)`.

    :meth:`info` also gives ``lam``, ``theorem1_bound`` (the smallest bound
    (3.20) over the avoiding agents :math:`E_i` and the agents
    :math:`E_l` whose tangent they follow, ``inf`` when none avoids) and
    ``lam_within_bound``.  The desired positions of (3.11) are put in
    ``ctx.cache["avoidance_desired"]``.
    """

    name = "thesis-ch3-avoidance"
    _params_class = Ch3Params
    _model = "oval"

    def __init__(self, params: Ch3Params | None = None, *, reading: str = "safe"):
        super().__init__(params, reading=reading)
        self._previous = PreviousDesired()
        self._zeta = np.zeros(0)
        self._d_goal = np.zeros(0)

    def reset(self, state, rng) -> None:
        super().reset(state, rng)
        self._previous.reset()

    def _coefficient(self, ctx, geom, desired) -> np.ndarray:
        prm = self.params
        n = ctx.state.n
        self._d_goal = self._previous.distance(ctx, desired)
        g = self.geometry(ctx, tangents=False)  # the distances only
        sums = np.bincount(g.rows, weights=g.distance, minlength=n) if len(g) else np.zeros(n)
        with np.errstate(invalid="ignore", divide="ignore"):
            zeta = np.where(sums > 0, prm.lam * self._d_goal / np.where(sums > 0, sums, 1.0), 0.0)
        self._zeta = zeta
        return prm.sigma * zeta

    def _printed_choice(self, geom, u, phi, conflict):
        k = np.nonzero(conflict)[0]
        key = np.where(geom.valid[k], phi[k], -1.0)  # a touching pair wins and stops the agent
        pair = k[_first_per_group(geom.rows[k], key)]
        theta = vector_angle(u[geom.rows[pair]][:, None, :], geom.vectors[pair])  # (c, 2)
        tk = np.where(theta[:, 1] < theta[:, 0], 1, 0)
        ok = geom.valid[pair]
        return np.where(ok, pair, -1), np.where(ok, tk, -1)

    def _finish(self, ctx, info, u, desired, coef) -> None:
        prm = self.params
        n = ctx.state.n
        c = info["corrected"]
        info["zeta"] = np.where(c, self._zeta, 0.0)
        info["d_goal"] = self._d_goal
        info["lam"] = prm.lam
        bound = math.inf
        i = np.nonzero(c & (info["partner"] >= 0))[0]
        if n >= 2 and i.size:
            b = theorem1_bound(n, prm.R_avo, prm.d_stop, prm.epsilon, self._d_goal[i], self._d_goal[info["partner"][i]])
            bound = float(np.min(b))
        info["theorem1_bound"] = bound
        info["lam_within_bound"] = bool(prm.lam < bound)
        g = np.array(desired, dtype=float, copy=True)
        g[c] = ctx.state.positions[c] + u[c] / prm.sigma
        ctx.cache["avoidance_desired"] = g
