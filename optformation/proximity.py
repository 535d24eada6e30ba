r"""Proximity: which pairs of agents can be close, and their exact distances.

Shared low-level code below the controllers, filters, the simulation loop,
problem files and reconfiguration: the bounding-disc culling with a k-d tree
(:func:`candidate_pairs`, written once), the memoised exact distances of one
state (:class:`ProximityCache`), the swept bounding discs of a step
(:func:`swept_pairs`) and the certified between-steps distance bound
(:func:`sweep_min_distance`), and the initial-separation check of
Assumption 3 (:func:`first_contact`).

Culling
-------
A pair can be within distance :math:`R` only if its bounding discs are:
:math:`d(E_i, E_j) \ge |c_i - c_j| - r_i - r_j` with
:math:`r_i = \max(a_i, b_i)`.  A k-d tree (:class:`scipy.spatial.cKDTree`)
on the centres returns the pairs with :math:`|c_i - c_j| \le R + 2\max_k
r_k`, and the bound above keeps the candidates; so a query costs
:math:`O(N \log N + P)` for :math:`P` candidate pairs instead of
:math:`O(N^2)`.

References
----------
.. [1] J. L. Bentley, "Multidimensional binary search trees used for
   associative searching", Commun. ACM 18 (1975) 509-517 (the k-d tree).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .geometry import EllipseArray, as_ellipse_array
from .separation import _arrays_distances, distances

__all__ = [
    "CONTACT_TOL",
    "PairDistances",
    "ProximityCache",
    "candidate_pairs",
    "check_goal_separation",
    "exact_pair_distances",
    "first_contact",
    "swept_pairs",
    "sweep_min_distance",
]

#: Two agents at most this far apart (exact distance) count as touching: a
#: collision in the audit, a violation of Assumption 3 in an initial state.
CONTACT_TOL = 1e-9

#: the k-d tree squares coordinate differences: beyond this magnitude they overflow
_TREE_LIMIT = 1e150


def _tree_scale(centers: np.ndarray, extent: float = 0.0) -> float:
    """1, or the power of two that brings ``max(|centers|, extent)`` below :data:`_TREE_LIMIT`."""
    big = max(float(np.max(np.abs(centers))) if centers.size else 0.0, float(extent))
    if not big < _TREE_LIMIT or not math.isfinite(big):
        return 2.0 ** -(math.frexp(big)[1] - 300) if math.isfinite(big) else 1.0
    return 1.0


def candidate_pairs(centers, radii, reach: float, *, tree=None) -> np.ndarray:
    r"""Pairs ``(P, 2)``, ``i < j`` in lexicographic order, whose discs come within ``reach``.

    .. math::

        \{(i, j) : |c_i - c_j| - r_i - r_j \le \mathrm{reach}\},

    a superset of the pairs of agents (inside discs of radii :math:`r`) whose
    exact distance is at most ``reach``.  A k-d tree on the centres finds the
    pairs with :math:`|c_i - c_j| \le \mathrm{reach} + 2\max r`; a relative
    margin of 1e-12 on both tests keeps round-off from dropping a pair.

    Parameters
    ----------
    centers : array_like, shape (N, 2)
    radii : array_like, shape (N,)
        Bounding radii (>= 0).
    reach : float
        >= 0; ``inf`` gives every pair.
    tree : scipy.spatial.cKDTree, optional
        A tree already built on ``centers``.

    Examples
    --------
    >>> candidate_pairs([[0, 0], [3, 0], [10, 0]], [1, 1, 1], 1.5).tolist()
    [[0, 1]]
    """
    c = np.asarray(centers, dtype=float).reshape(-1, 2)
    r = np.asarray(radii, dtype=float).reshape(-1)
    return _candidates(c, r, float(reach), tree, None)


def _candidates(c: np.ndarray, r: np.ndarray, reach: float, tree, scale: float | None) -> np.ndarray:
    """:func:`candidate_pairs` on validated arrays (``scale``: the tree's :func:`_tree_scale` if known)."""
    n = c.shape[0]
    if n < 2:
        return _empty_pairs()
    rmax = float(r.max())
    radius = (reach + 2.0 * rmax) * (1.0 + 1e-12)
    if not math.isfinite(radius):
        i, j = np.triu_indices(n, 1)
        i = i.astype(np.int64)
        j = j.astype(np.int64)
        scale = 0.0
    else:
        if scale is None:
            scale = _tree_scale(c, radius)
        elif scale == 1.0 and not radius < _TREE_LIMIT:
            scale = _tree_scale(c, radius)
        if scale != 1.0:
            # the tree squares coordinate differences: scale by a power of two
            # (exact) into a range where that cannot overflow
            tree = cKDTree(c * scale)
            radius = radius * scale
        elif tree is None:
            tree = cKDTree(c)
        pairs = tree.query_pairs(radius, output_type="ndarray")
        if len(pairs) == 0:
            return _empty_pairs()
        i = pairs[:, 0].astype(np.int64, copy=False)
        j = pairs[:, 1].astype(np.int64, copy=False)
    dx = c[i, 0] - c[j, 0]
    dy = c[i, 1] - c[j, 1]
    if scale == 1.0:
        cd = np.hypot(dx, dy)  # |c| < 1e150: no overflow
    else:
        s = np.maximum(np.maximum(np.abs(dx), np.abs(dy)), 1e-300)
        cd = s * np.hypot(dx / s, dy / s)  # no overflow for |d| up to 1e308
    if math.isfinite(reach):
        ri, rj = r[i], r[j]
        keep = np.flatnonzero(cd - ri - rj <= reach + 1e-12 * (abs(reach) + ri + rj + cd))
        i, j = i[keep], j[keep]
    return _sorted_ij(i, j, n)


def _sorted_ij(i: np.ndarray, j: np.ndarray, n: int) -> np.ndarray:
    """Pairs ``(P, 2)`` with ``i < j`` in lexicographic order (one sort of the keys ``lo * n + hi``)."""
    if i.size == 0:
        return _empty_pairs()
    lo = np.minimum(i, j)
    key = lo * n + np.maximum(i, j)
    key.sort()
    out = np.empty((key.size, 2), dtype=np.int64)
    np.floor_divide(key, n, out=out[:, 0])
    np.subtract(key, out[:, 0] * n, out=out[:, 1])
    return out


def exact_pair_distances(centers, a, b, headings, i, j) -> "PairDistances":
    r"""Exact distances of pairs ``(i[k], j[k])`` of one state, circles in closed form.

    For two circles (:math:`a = b` for both agents) the distance is
    :math:`\max(|c_j - c_i| - r_i - r_j, 0)` with normal
    :math:`n = (c_j - c_i)/|c_j - c_i|` and closest points :math:`c_i + r_i n`,
    :math:`c_j - r_j n` (exact, a few flops); every other pair goes through
    :func:`optformation.separation.distances`.  ``point1`` lies on agent
    ``i[k]`` and ``normal`` points from it to ``j[k]`` (the order is kept).
    """
    centers = np.asarray(centers, dtype=float)
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    P = i.shape[0]
    circ = (a == b)
    cc = circ[i] & circ[j]
    if P and cc.all():
        return PairDistances(i, j, *_circle_pairs(centers, a, i, j))
    dist = np.empty(P)
    p1 = np.empty((P, 2))
    p2 = np.empty((P, 2))
    nrm = np.empty((P, 2))
    ov = np.zeros(P, dtype=bool)
    if P == 0:
        return PairDistances(i, j, dist, p1, p2, nrm, ov)
    k = np.flatnonzero(cc)
    if k.size:
        dist[k], p1[k], p2[k], nrm[k], ov[k] = _circle_pairs(centers, a, i[k], j[k])
    if k.size < P:
        g = np.flatnonzero(~cc)
        ig, jg = i[g], j[g]
        dist[g], p1[g], p2[g], ov[g], nrm[g] = _ellipse_pairs(centers, a, b, headings, ig, jg)
    return PairDistances(i, j, dist, p1, p2, nrm, ov)


def _ellipse_pairs(centers, a, b, headings, i, j):
    """``(distance, point1, point2, overlap, normal)`` of pairs ``(i[k], j[k])`` by the exact kernel
    (:func:`optformation.separation._arrays_distances`: what :func:`distances` computes, without
    building the two EllipseArrays)."""
    return _arrays_distances(centers[i], a[i], b[i], headings[i], centers[j], a[j], b[j], headings[j])


def _circle_pairs(centers: np.ndarray, r: np.ndarray, i: np.ndarray, j: np.ndarray):
    r"""Closed form for circle pairs: ``(distance, point1, point2, normal, overlap)``
    (:math:`\max(L - r_i - r_j, 0)`, :math:`n = (c_j - c_i)/L`, :math:`(1, 0)` for coincident centres)."""
    ci = centers[i]
    cj = centers[j]
    d = cj - ci
    L = np.hypot(d[:, 0], d[:, 1])
    ri = r[i]
    rj = r[j]
    gap = L - ri - rj
    zero = L == 0.0
    if zero.any():
        n = np.where(zero[:, None], np.array([1.0, 0.0]), d / np.where(zero, 1.0, L)[:, None])
    else:
        n = d / L[:, None]
    return np.maximum(gap, 0.0), ci + ri[:, None] * n, cj - rj[:, None] * n, n, gap < 0.0


def check_goal_separation(goals, b, d_safe: float, *, field: str = "goals") -> None:
    r"""Refuse goals that no safe final state can reach.

    Goals :math:`g_k, g_l` (of agents with semi-minor axes :math:`b_k, b_l`)
    must satisfy :math:`|g_k - g_l| \ge b_k + b_l + d_{safe}`: otherwise the
    two agents, centred on their goals, are closer than ``d_safe`` whatever
    their headings (and when it holds, headings with the minor axes along
    the line of centres keep them ``d_safe`` apart).  The pairs are found by
    :func:`candidate_pairs`.

    Raises
    ------
    ValidationError
        Naming ``field``, the two goals and their distance.
    """
    from .errors import ValidationError

    g = np.asarray(goals, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1)
    if g.shape[0] < 2:
        return
    pairs = candidate_pairs(g, b, d_safe)
    if not len(pairs):
        return
    k, l = pairs[:, 0], pairs[:, 1]
    d = np.hypot(g[k, 0] - g[l, 0], g[k, 1] - g[l, 1])
    need = b[k] + b[l] + d_safe
    bad = np.flatnonzero(d < need)
    if bad.size:
        q = int(bad[np.argmin(d[bad] - need[bad])])
        raise ValidationError(
            field, f"<{g.shape[0]} points>",
            f"goals {int(k[q])} and {int(l[q])} (0-based) are {d[q]:.6g} apart, closer than the sum of their agents' "
            f"semi-minor axes plus d_safe ({need[q]:.6g}): no safe final state exists")


def first_contact(ellipses, *, tol: float = CONTACT_TOL) -> tuple[int, int, float] | None:
    """The first pair (lexicographic) of agents at exact distance ``<= tol``, or ``None``.

    Assumption 3 of the thesis (no initial overlap or contact); used by the
    problem files and by :class:`~optformation.simulation.Simulation`.
    Returns ``(i, j, distance)`` with ``i < j`` (0-based).

    Examples
    --------
    >>> from optformation.geometry import EllipseArray
    >>> first_contact(EllipseArray([[0, 0], [1.5, 0], [9, 0]], 1.0, 1.0, 0.0))
    (0, 1, 0.0)
    >>> first_contact(EllipseArray([[0, 0], [3, 0]], 1.0, 1.0, 0.0)) is None
    True
    """
    E = as_ellipse_array(ellipses)
    pairs = candidate_pairs(E.centers, E.bounding_radii, 2.0 * tol)
    if len(pairs) == 0:
        return None
    d = distances(E[pairs[:, 0]], E[pairs[:, 1]]).distance
    bad = np.flatnonzero(d <= tol)
    if not bad.size:
        return None
    k = int(bad[0])
    return int(pairs[k, 0]), int(pairs[k, 1]), float(d[k])


@dataclass(frozen=True)
class PairDistances:
    """Exact distances of a set of pairs ``i < j`` (see :meth:`ProximityCache.query`).

    Attributes
    ----------
    i, j : ndarray of int, shape (P,)
        The pairs, ``i < j``, in lexicographic order.
    distance : ndarray, shape (P,)
        Exact minimum distances (0 for overlapping pairs).
    point1, point2 : ndarray, shape (P, 2)
        Closest points on :math:`E_i` and :math:`E_j`.
    normal : ndarray, shape (P, 2)
        Unit normal of the optimal separating line, from :math:`E_i` to
        :math:`E_j`.
    overlap : ndarray of bool, shape (P,)
    """

    i: np.ndarray
    j: np.ndarray
    distance: np.ndarray
    point1: np.ndarray
    point2: np.ndarray
    normal: np.ndarray
    overlap: np.ndarray

    def __len__(self) -> int:
        return int(self.i.shape[0])

    @property
    def pairs(self) -> np.ndarray:
        """``(P, 2)`` array of the pairs."""
        return np.stack([self.i, self.j], axis=1)

    def subset(self, mask) -> "PairDistances":
        """The pairs selected by a boolean mask or an index array."""
        return PairDistances(self.i[mask], self.j[mask], self.distance[mask], self.point1[mask],
                             self.point2[mask], self.normal[mask], self.overlap[mask])

    @staticmethod
    def empty() -> "PairDistances":
        z = np.zeros(0, dtype=np.int64)
        return PairDistances(z, z.copy(), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=bool))


def _empty_pairs() -> np.ndarray:
    return np.zeros((0, 2), dtype=np.int64)


def _sorted_pairs(pairs: np.ndarray) -> np.ndarray:
    if len(pairs) == 0:
        return _empty_pairs()
    pairs = np.sort(np.asarray(pairs, dtype=np.int64), axis=1)
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))
    return pairs[order]


class ProximityCache:
    r"""Neighbour culling and memoised exact distances for one state.

    Parameters
    ----------
    ellipses : EllipseArray
        The agents at this state.

    Notes
    -----
    A pair can be within distance :math:`R` only if its bounding discs are:
    :math:`d(E_i, E_j) \ge |c_i - c_j| - r_i - r_j` with
    :math:`r_i = \max(a_i, b_i)`.  :meth:`candidate_pairs` finds the pairs
    with :math:`|c_i - c_j| - r_i - r_j \le R` from a k-d tree on the
    centres (query radius :math:`R + 2\max_k r_k`); only those get the exact
    kernel.  Every exact result computed for this state (distance, closest
    points, normal) is remembered and reused by :meth:`query`,
    :meth:`pair_data`, :meth:`pair_distance` and :meth:`nearest`, and parts
    may hand in results they computed (:meth:`remember`).  The candidate
    pairs of the widest query are kept too: :meth:`swept_pairs` (the audit's
    culling of the step from this state) and :meth:`nearest` reuse them
    when they cover what is asked, so that the tree is searched once per
    state.
    """

    #: neighbours (by centre distance) examined first by :meth:`nearest`
    K_NEAREST = 6

    def __init__(self, ellipses: EllipseArray):
        E = as_ellipse_array(ellipses)
        self._setup(np.asarray(E.centers, dtype=float), np.asarray(E.a, dtype=float), np.asarray(E.b, dtype=float),
                    np.asarray(E.headings, dtype=float), E)

    @classmethod
    def from_arrays(cls, centers: np.ndarray, a: np.ndarray, b: np.ndarray, headings: np.ndarray, *,
                    radii: np.ndarray | None = None, all_circles: bool | None = None) -> "ProximityCache":
        """The cache of a state given as arrays that are already valid (the simulation loop's own state:
        finite centres ``(N, 2)``, semi-axes > 0, headings ``(N,)``); :attr:`ellipses` is built on first use."""
        self = cls.__new__(cls)
        self._setup(centers, a, b, headings, None, radii=radii, all_circles=all_circles)
        return self

    def _setup(self, centers, a, b, headings, E, *, radii=None, all_circles=None) -> None:
        self._E = E
        self.centers = centers
        self._a, self._b, self._h = a, b, headings
        self.n = centers.shape[0]
        self.radii = np.maximum(a, b) if radii is None else radii
        self.rmax = float(self.radii.max()) if self.n else 0.0
        self._tree = None
        #: power of two (exact) that brings the centres into the k-d tree's safe range
        self._scale = _tree_scale(self.centers, self.rmax)
        self._reach = -math.inf
        self._within = PairDistances.empty()
        self._memo = PairDistances.empty()
        self._keys = np.zeros(0, dtype=np.int64)
        self._nearest: tuple[np.ndarray, np.ndarray] | None = None
        self._cand: np.ndarray | None = None
        self._cand_reach = -math.inf
        #: every agent a circle: pair distances are closed form, cheaper than a memo look-up
        self.all_circles = bool(np.all(a == b)) if all_circles is None else bool(all_circles)
        #: number of exact pair distances evaluated for this state
        self.evaluations = 0

    @property
    def ellipses(self) -> EllipseArray:
        """The agents as an :class:`~optformation.geometry.EllipseArray` (built on first use)."""
        if self._E is None:
            self._E = EllipseArray(self.centers, self._a, self._b, self._h)
        return self._E

    @property
    def tree(self):
        """The k-d tree on the centres (built on first use)."""
        if self._tree is None:
            self._tree = cKDTree(self.centers * self._scale)
        return self._tree

    # -- culling -------------------------------------------------------------
    def candidate_pairs(self, reach: float) -> np.ndarray:
        """Pairs ``(P, 2)``, ``i < j``, whose bounding discs come within ``reach`` (:func:`candidate_pairs`)."""
        reach = float(reach)
        if self._cand is not None and reach == self._cand_reach:
            return self._cand
        tree = self.tree if self.n >= 2 and self._scale == 1.0 else None
        pairs = _candidates(self.centers, self.radii, reach, tree, self._scale if tree is not None else None)
        if reach > self._cand_reach:
            self._cand, self._cand_reach = pairs, reach
        return pairs

    def swept_pairs(self, u: np.ndarray, dt: float, *, margin: float = 0.0) -> np.ndarray:
        r"""The pairs of :func:`swept_pairs` for the step from this state with controls ``u`` (same result).

        Every pair whose swept discs meet has :math:`|c_i - c_j| - r_i - r_j
        \le m + \Delta t\,(|u_i| + |u_j|)` (the midpoints move by
        :math:`\tfrac12\Delta t|u|`); when the kept candidate pairs cover that
        reach (with a round-off allowance) they are filtered by the same test,
        otherwise a k-d tree is built on the midpoints.
        """
        u = np.asarray(u, dtype=float)
        sp = np.hypot(u[:, 0], u[:, 1])
        mid = self.centers + 0.5 * dt * u
        R = self.radii + 0.5 * dt * sp
        if self._cand is not None and self.n >= 2 and self._scale == 1.0:
            need = margin + 2.0 * dt * float(sp.max())
            cmax = float(np.max(np.abs(mid)))
            big = max(cmax, (margin + 2.0 * float(R.max())) * (1.0 + 1e-12))
            if (self._cand_reach >= need + 1e-9 * (need + self.rmax) + 1e-13 * cmax
                    and big < _TREE_LIMIT and math.isfinite(need)):
                pairs = self._cand
                if not len(pairs):
                    return pairs
                i, j = pairs[:, 0], pairs[:, 1]
                cd = np.hypot(mid[i, 0] - mid[j, 0], mid[i, 1] - mid[j, 1])
                Ri, Rj = R[i], R[j]
                return pairs[cd - Ri - Rj <= margin + 1e-12 * (abs(margin) + Ri + Rj + cd)]
        return candidate_pairs(mid, R, margin)

    # -- exact distances, memoised --------------------------------------------
    def remember(self, pd: PairDistances) -> None:
        """Add exact results for pairs of this state (``pd.i < pd.j``) to the memory (circles: not needed)."""
        if len(pd) == 0 or self.all_circles:
            return
        new = pd.i * self.n + pd.j
        if not len(self._keys) and (new[1:] > new[:-1]).all():  # the first results of the state, sorted
            self._keys, self._memo = new, pd
            return
        keys = np.concatenate([self._keys, new])
        m = self._memo
        both = PairDistances(np.concatenate([m.i, pd.i]), np.concatenate([m.j, pd.j]),
                             np.concatenate([m.distance, pd.distance]), np.concatenate([m.point1, pd.point1]),
                             np.concatenate([m.point2, pd.point2]), np.concatenate([m.normal, pd.normal]),
                             np.concatenate([m.overlap, pd.overlap]))
        keys, idx = np.unique(keys, return_index=True)
        self._keys, self._memo = keys, both.subset(idx)

    def pair_data(self, pairs: np.ndarray) -> PairDistances:
        """Exact results for pairs ``(P, 2)`` (``i != j``), in the given order with ``i < j``
        swapped in where needed (``point1`` then lies on the lower-numbered agent)."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        if len(pairs) == 0:
            return PairDistances.empty()
        lo = np.minimum(pairs[:, 0], pairs[:, 1])
        hi = np.maximum(pairs[:, 0], pairs[:, 1])
        if self.all_circles:
            self.evaluations += lo.size
            return PairDistances(lo, hi, *_circle_pairs(self.centers, self._a, lo, hi))
        keys = lo * self.n + hi
        if len(self._keys):
            pos = np.minimum(np.searchsorted(self._keys, keys), len(self._keys) - 1)
            known = self._keys[pos] == keys
        else:
            known = np.zeros(len(keys), dtype=bool)
        if not np.all(known):
            miss = np.unique(keys[~known])
            i, j = miss // self.n, miss % self.n
            self.evaluations += miss.size
            self.remember(exact_pair_distances(self.centers, self._a, self._b, self._h, i, j))
        pos = np.searchsorted(self._keys, keys)
        return self._memo.subset(pos)

    def pair_distance(self, pairs: np.ndarray) -> np.ndarray:
        """Exact distances of pairs ``(P, 2)`` (``i != j``, either order)."""
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        if self.all_circles and len(pairs):
            i, j = pairs[:, 0], pairs[:, 1]
            self.evaluations += i.size
            c = self.centers
            return np.maximum(np.hypot(c[j, 0] - c[i, 0], c[j, 1] - c[i, 1]) - self._a[i] - self._a[j], 0.0)
        return self.pair_data(pairs).distance

    def query(self, reach: float) -> PairDistances:
        """Every pair whose exact distance is at most ``reach`` (>= 0), with closest points and normals."""
        reach = float(reach)
        if reach <= self._reach:
            return self._within.subset(self._within.distance <= reach)
        pd = self.pair_data(self.candidate_pairs(reach))
        pd = pd.subset(pd.distance <= reach)
        self._within, self._reach = pd, reach
        return pd

    def nearest(self) -> tuple[np.ndarray, np.ndarray]:
        r"""Exact distance of each agent to its nearest neighbour, and that neighbour.

        Returns ``(distance (N,), index (N,))``; ``inf`` and ``-1`` when there
        is no other agent; ties go to the lowest index.  Exact:

        - an agent with a pair among those of the widest :meth:`query`
          (reach :math:`R`: *every* pair with exact distance :math:`\le R`)
          has its nearest neighbour among them;
        - for the others, the distances to the :attr:`K_NEAREST` agents with
          the nearest centres give an upper bound :math:`D_i`; an agent
          :math:`j` not among them has :math:`|c_i - c_j| \ge \rho_i` (the
          K-th centre distance), hence :math:`d_{ij} \ge \rho_i - r_i -
          \max_k r_k`.  When that does not exceed :math:`D_i`, every agent
          with :math:`|c_i - c_j| \le D_i + r_i + \max_k r_k` is examined too.
        """
        if self._nearest is not None:
            return self._nearest
        N = self.n
        dist = np.full(N, math.inf)
        idx = np.full(N, -1, dtype=np.int64)
        if N >= 2:
            rest = None
            if self._reach >= 0.0:
                w = self._within
                if len(w):
                    agent = np.concatenate([w.i, w.j])
                    self._scatter_min(dist, idx, agent, np.concatenate([w.j, w.i]),
                                      np.concatenate([w.distance, w.distance]))
                    rest = np.flatnonzero(idx < 0)
            self._nearest_by_tree(dist, idx, rest)
        dist.setflags(write=False)
        idx.setflags(write=False)
        self._nearest = (dist, idx)
        return self._nearest

    def _nearest_by_tree(self, dist: np.ndarray, idx: np.ndarray, agents: np.ndarray | None) -> None:
        """The K-nearest search of :meth:`nearest` for ``agents`` (``None``: all)."""
        N = self.n
        if agents is not None and agents.size == 0:
            return
        k = min(N, self.K_NEAREST + 1)
        sc = self._scale
        sel = np.arange(N) if agents is None else agents
        q = self.centers if agents is None else self.centers[agents]
        cd, nn = self.tree.query(q * sc if sc != 1.0 else q, k=k)
        if sc != 1.0:
            cd = cd / sc
        nn = nn.astype(np.int64, copy=False)
        agent = np.broadcast_to(sel[:, None], nn.shape)
        # exact distances only where they can be the smallest: the inscribed and the bounding discs
        # bound a pair's distance, max(|c_i - c_j| - m_i - m_j, 0) >= d_ij >= |c_i - c_j| - r_i - r_j
        # (m = min(a, b)); a pair whose lower bound exceeds its row's smallest upper bound (with a
        # round-off allowance) is farther than the nearest one
        inner = np.minimum(self._a, self._b)
        other = nn != agent
        up = np.where(other, np.maximum(cd - inner[agent] - inner[nn], 0.0), math.inf).min(axis=1)
        low = cd - self.radii[agent] - self.radii[nn]
        need = other & (low <= up[:, None] + 1e-9 * (1.0 + cd + self.radii[agent] + self.radii[nn]))
        d = np.full(nn.shape, math.inf)
        d[need] = self._distances_of(agent[need], nn[need], cd[need])
        dm = d.min(axis=1)
        im = np.where(d == dm[:, None], nn, np.iinfo(np.int64).max).min(axis=1)
        finite = np.isfinite(dm)
        dist[sel[finite]] = dm[finite]
        idx[sel[finite]] = im[finite]
        if k < N:
            rho = cd[:, -1]
            unsure = sel[rho - self.radii[sel] - self.rmax <= dist[sel]]
            if unsure.size:
                lists = self.tree.query_ball_point(self.centers[unsure] * sc,
                                                   (dist[unsure] + self.radii[unsure] + self.rmax) * sc * (1 + 1e-12))
                sizes = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
                ag = np.repeat(unsure, sizes)
                ot = np.fromiter((v for x in lists for v in x), dtype=np.int64, count=int(sizes.sum()))
                keep = ot != ag
                ag, ot = ag[keep], ot[keep]
                d = self.pair_distance(np.stack([ag, ot], axis=1))
                self._scatter_min(dist, idx, ag, ot, d)

    def _distances_of(self, agent: np.ndarray, other: np.ndarray, centre_dist: np.ndarray) -> np.ndarray:
        r"""Exact distances of pairs given with their centre distances: circle pairs in closed form
        (:math:`\max(|c_i - c_j| - r_i - r_j, 0)`, no memo needed), the others from the memo or the kernel."""
        a = self._a
        if self.all_circles:
            return np.maximum(centre_dist - a[agent] - a[other], 0.0)
        circ = a == self._b
        cc = circ[agent] & circ[other] | (agent == other)
        d = np.empty(agent.size)
        d[cc] = np.maximum(centre_dist[cc] - a[agent[cc]] - a[other[cc]], 0.0)
        g = ~cc
        d[g] = self.pair_distance(np.stack([agent[g], other[g]], axis=1))
        return d

    @staticmethod
    def _scatter_min(dist, idx, agent, other, d) -> None:
        """``dist[a] = min(dist[a], d)`` over the entries of each agent (ties: lowest index)."""
        if len(d) == 0:
            return
        best = np.full(dist.shape, math.inf)
        np.minimum.at(best, agent, d)
        tie = d == best[agent]
        cand = np.full(idx.shape, np.iinfo(np.int64).max)
        np.minimum.at(cand, agent[tie], other[tie])
        a = np.flatnonzero(np.isfinite(best))
        v, o = best[a], cand[a]
        better = (v < dist[a]) | ((v == dist[a]) & ((o < idx[a]) | (idx[a] < 0)))
        dist[a[better]] = v[better]
        idx[a[better]] = o[better]


# ---------------------------------------------------------------------------
# the between-steps audit
# ---------------------------------------------------------------------------

def swept_pairs(centers: np.ndarray, u: np.ndarray, radii: np.ndarray, dt: float, *, margin: float = 0.0) -> np.ndarray:
    r"""Pairs whose swept bounding discs meet during a step (a superset of the pairs that can come within ``margin``).

    With the control :math:`u_i` held over :math:`[0, \Delta t]`, agent
    :math:`i` (translating and rotating about its centre) stays inside the
    disc of centre :math:`c_i + \tfrac12\Delta t\,u_i` and radius
    :math:`r_i + \tfrac12\Delta t\,|u_i|`.
    """
    mid = centers + 0.5 * dt * u
    R = radii + 0.5 * dt * np.hypot(u[:, 0], u[:, 1])
    return candidate_pairs(mid, R, margin)


def _support(q11, q12, q22, nx, ny):
    r"""Support radius :math:`\sqrt{n^\top Q n}` of centred ellipses along unit normals."""
    return np.sqrt(np.maximum(q11 * nx * nx + 2.0 * q12 * nx * ny + q22 * ny * ny, 0.0))


def _passes_side_by_side(centers, a, b, headings, i, j, wrel, tol) -> np.ndarray:
    """Certificate 2 of :func:`sweep_min_distance`: a separating line parallel to the relative motion."""
    wx, wy = wrel[:, 0], wrel[:, 1]
    wn = np.hypot(wx, wy)
    ok = wn > 0
    wn = np.where(ok, wn, 1.0)
    nx, ny = -wy / wn, wx / wn
    hs = np.zeros(i.size)
    for k in (i, j):
        c, s_ = np.cos(headings[k]), np.sin(headings[k])
        a2, b2 = a[k] ** 2, b[k] ** 2
        hs = hs + _support(a2 * c * c + b2 * s_ * s_, (a2 - b2) * c * s_, a2 * s_ * s_ + b2 * c * c, nx, ny)
    proj = nx * (centers[j, 0] - centers[i, 0]) + ny * (centers[j, 1] - centers[i, 1])
    eps = 4.0 * np.finfo(float).eps
    slack = eps * (np.abs(nx) * (np.abs(centers[i, 0]) + np.abs(centers[j, 0]))
                   + np.abs(ny) * (np.abs(centers[i, 1]) + np.abs(centers[j, 1])) + hs + np.abs(proj))
    return ok & (np.abs(proj) - hs > tol + slack)


def sweep_min_distance(
    centers: np.ndarray,
    headings: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    u: np.ndarray,
    u_phi: np.ndarray,
    dt: float,
    pairs: np.ndarray,
    d_start: np.ndarray,
    d_end: np.ndarray,
    *,
    tol: float = CONTACT_TOL,
    max_depth: int = 60,
) -> dict[str, np.ndarray]:
    r"""Certify, or refute, that pairs stay farther than ``tol`` apart during one step.

    The motion is :math:`c_i(s) = c_i + s u_i`, :math:`\phi_i(s) = \phi_i + s
    u_{\phi_i}`, :math:`s \in [0, \Delta t]`.  A circle's heading rate moves
    none of its points, so it counts as zero.  Three certificates, from the
    cheapest:

    0. *Two circles*: :math:`d(s) = |\Delta c + s\,\Delta u| - r_i - r_j` is
       minimised in closed form at the clipped stationary point (exact, no
       bisection).
    1. *Lipschitz* (every other pair; module docstring of
       :mod:`optformation.simulation`): :math:`\min d \ge \tfrac12 (d_a + d_b
       - V h)` on an interval of length :math:`h` with end-point distances
       :math:`d_a, d_b`, :math:`V = |u_i| + |u_j| + r_i|u_{\phi_i}| +
       r_j|u_{\phi_j}|`.
    2. *Separating line along the motion* (pairs that do not turn): the
       support-function dual :math:`g_s(n) = n\cdot(c_j(s) - c_i(s)) -
       h_i(n) - h_j(-n) \le d(s)` is affine in :math:`s`; for
       :math:`n \perp w`, :math:`w = u_j - u_i`, it is constant, so
       :math:`g(n) > \tau` (both signs of :math:`n` are tried, with a
       round-off allowance) certifies the whole step: the two agents pass
       side by side.
    3. *Tangents* (pairs that do not turn): the distance of two translating
       convex sets is a convex function of :math:`s` with derivative
       :math:`d'(s) = n(s)\cdot w` (:math:`n(s)` the unit normal from
       :math:`E_i` to :math:`E_j`), so on :math:`[s_a, s_b]` it is at least
       the meeting value of the tangents at the ends (or :math:`d_a` when
       :math:`d'(s_a) \ge 0`, :math:`d_b` when :math:`d'(s_b) \le 0`).

    Intervals that certificates 1 and 3 do not clear are bisected, with exact
    distances at the midpoints; certificate 2 is tried on the pairs whose
    bisection reaches the resolution or ``max_depth``, before they are
    reported uncertified (so that ordinary pairs are still sampled near their
    closest approach).

    Returns
    -------
    dict
        ``"collided"`` (P,) bool: *proven* contact, some exact sampled
        distance :math:`\le` ``tol``; ``"uncertified"`` (P,) bool: no
        contact found, but an interval was still uncertified at the
        resolution :math:`V h \le` ``tol`` (on it the distance stays within
        ``tol`` of its end values, all :math:`> \tau`: the pair came within
        about :math:`2\tau` but did not touch) or at ``max_depth``
        (floating-point resolution of the step, e.g. speeds of 1e147);
        ``"distance"`` (P,): the smallest sampled distance; ``"s"`` (P,): the
        time offset of that sample; ``"evaluations"``: the number of exact
        distances evaluated.
    """
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    P = pairs.shape[0]
    d_start = np.asarray(d_start, dtype=float)
    d_end = np.asarray(d_end, dtype=float)
    dmin = np.minimum(d_start, d_end)
    smin = np.where(d_start <= d_end, 0.0, dt)
    collided = dmin <= tol
    uncertified = np.zeros(P, dtype=bool)
    evaluations = 0
    if P == 0:
        return {"collided": collided, "uncertified": uncertified, "distance": dmin, "s": smin, "evaluations": 0}
    centers = np.asarray(centers, dtype=float)
    u = np.asarray(u, dtype=float)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    headings = np.asarray(headings, dtype=float)
    i, j = pairs[:, 0], pairs[:, 1]
    r = np.maximum(a, b)
    w_eff = np.where(a == b, 0.0, np.asarray(u_phi, dtype=float))
    speed = np.hypot(u[:, 0], u[:, 1]) + r * np.abs(w_eff)
    V = speed[i] + speed[j]
    still = (w_eff[i] == 0.0) & (w_eff[j] == 0.0)  # translation only: convex in s
    wrel = u[j] - u[i]
    # two circles: the minimum over the step is closed form, |dc + s dw| - r_i - r_j at the
    # clipped stationary point (exact; no bound needed)
    circ = (a == b)
    cp = np.flatnonzero(circ[i] & circ[j] & ~collided)
    if cp.size:
        dc = centers[j[cp]] - centers[i[cp]]
        dw = wrel[cp]
        ww = np.einsum("pk,pk->p", dw, dw)
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            s_star = np.where(ww > 0, -np.einsum("pk,pk->p", dc, dw) / np.where(ww > 0, ww, 1.0), 0.0)
        s_star = np.clip(np.nan_to_num(s_star, nan=0.0), 0.0, dt)
        rel = dc + s_star[:, None] * dw
        dm = np.hypot(rel[:, 0], rel[:, 1]) - a[i[cp]] - a[j[cp]]
        dm = np.where(np.isfinite(dm), dm, np.minimum(d_start[cp], d_end[cp]))
        better = dm < dmin[cp]
        dmin[cp[better]] = np.maximum(dm[better], 0.0)
        smin[cp[better]] = s_star[better]
        collided[cp[dm <= tol]] = True
    # 1. Lipschitz on the whole step
    done = np.zeros(P, dtype=bool)
    done[cp] = True
    # (a bound counts only beyond its own round-off, 4 eps of the magnitudes it is made of)
    eps4 = 4.0 * np.finfo(float).eps
    k = np.flatnonzero(~collided & ~done
                       & ~(0.5 * (d_start + d_end - V * dt) > tol + eps4 * (d_start + d_end + V * dt)))
    if not k.size:
        return {"collided": collided, "uncertified": uncertified, "distance": dmin, "s": smin, "evaluations": 0}
    # end-point slopes of the translation-only pairs (for the tangent bound)
    ka = np.zeros(k.size)
    kb = np.zeros(k.size)
    cv = still[k]
    if np.any(cv):
        kc = k[cv]
        ic, jc = i[kc], j[kc]
        e0 = exact_pair_distances(centers, a, b, headings, ic, jc)
        e1 = exact_pair_distances(centers + dt * u, a, b, headings, ic, jc)
        evaluations += 2 * kc.size
        ka[cv] = np.einsum("pk,pk->p", e0.normal, wrel[kc])
        kb[cv] = np.einsum("pk,pk->p", e1.normal, wrel[kc])
    s0 = np.zeros(k.size)
    s1 = np.full(k.size, float(dt))
    da = d_start[k]
    db = d_end[k]
    depth = 0
    while k.size:
        h = s1 - s0
        bound = 0.5 * (da + db - V[k] * h)
        slack = eps4 * (np.abs(da) + np.abs(db) + V[k] * h + (np.abs(ka) + np.abs(kb)) * (np.abs(s0) + np.abs(s1)))
        cvx = still[k]
        if np.any(cvx):
            # meeting value of the tangents at the ends of the interval
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                den = kb - ka
                sx = np.where(den > 0, (da - db - ka * s0 + kb * s1) / np.where(den > 0, den, 1.0), s0)
                sx = np.clip(sx, s0, s1)
                tb = np.where(ka >= 0, da, np.where(kb <= 0, db, da + ka * (sx - s0)))
            tb = np.where(np.isfinite(tb), tb, -np.inf)
            bound = np.where(cvx, np.maximum(bound, tb), bound)
        ok = bound > tol + slack
        keep = ~ok & ~collided[k]
        k, s0, s1, da, db, h, ka, kb = k[keep], s0[keep], s1[keep], da[keep], db[keep], h[keep], ka[keep], kb[keep]
        if not k.size:
            break
        sm = 0.5 * (s0 + s1)
        floor = (V[k] * h <= tol) | (depth >= max_depth) | (sm <= s0) | (sm >= s1)
        if np.any(floor):
            f = k[floor]
            st = still[f]
            if np.any(st):
                # last resort before "uncertified": the pair passes side by side (certificate 2)
                g = f[st]
                passed = np.zeros(f.size, dtype=bool)
                passed[st] = _passes_side_by_side(centers, a, b, headings, i[g], j[g], wrel[g], tol)
                f = f[~passed]
            uncertified[f] = True
            nf = ~floor
            k, s0, s1, da, db, ka, kb, sm = k[nf], s0[nf], s1[nf], da[nf], db[nf], ka[nf], kb[nf], sm[nf]
            if not k.size:
                break
        ik, jk = i[k], j[k]
        res = exact_pair_distances(
            np.concatenate([centers[ik] + sm[:, None] * u[ik], centers[jk] + sm[:, None] * u[jk]]),
            np.concatenate([a[ik], a[jk]]), np.concatenate([b[ik], b[jk]]),
            np.concatenate([headings[ik] + sm * w_eff[ik], headings[jk] + sm * w_eff[jk]]),
            np.arange(k.size), np.arange(k.size, 2 * k.size))
        dm = res.distance
        km = np.einsum("pk,pk->p", res.normal, wrel[k])
        evaluations += k.size
        # record the smallest sample per pair
        order = np.lexsort((dm, k))
        ko, dmo, smo = k[order], dm[order], sm[order]
        first = np.ones(ko.size, dtype=bool)
        first[1:] = ko[1:] != ko[:-1]
        kf, df, sf = ko[first], dmo[first], smo[first]
        better = df < dmin[kf]
        dmin[kf[better]] = df[better]
        smin[kf[better]] = sf[better]
        collided[kf[df <= tol]] = True
        live = ~collided[k]
        k, s0, s1, sm, da, db, dm, ka, kb, km = (k[live], s0[live], s1[live], sm[live], da[live], db[live], dm[live],
                                                 ka[live], kb[live], km[live])
        k = np.concatenate([k, k])
        s0, s1 = np.concatenate([s0, sm]), np.concatenate([sm, s1])
        da, db = np.concatenate([da, dm]), np.concatenate([dm, db])
        ka, kb = np.concatenate([ka, km]), np.concatenate([km, kb])
        depth += 1
    uncertified &= ~collided
    return {"collided": collided, "uncertified": uncertified, "distance": dmin, "s": smin, "evaluations": evaluations}
