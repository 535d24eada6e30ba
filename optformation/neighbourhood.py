r"""Sensing and avoidance groups as networkx graphs.

Two models of who senses (or must avoid) whom:

``model="edge"`` -- Assumption 2 and eqs. (2.8)-(2.9), Section 2.3.1
    Displacement sensors with circular range :math:`R` sit on the edge of
    each agent, so :math:`E_j` is in the neighbourhood :math:`H_{E_i}(R)` of
    :math:`E_i` iff some point of :math:`E_j` is within :math:`R` of a point
    of the edge of :math:`E_i`, i.e. iff the exact minimum distance
    :math:`d(E_i, E_j) \le R`.  The relation is symmetric: an undirected
    :class:`networkx.Graph`.

``model="oval"`` -- Section 3.2, eq. (3.4)
    The sensing range of :math:`E_i` is the oval with the centre and heading
    of :math:`E_i` and semi-axes :math:`a_i + R`, :math:`b_i + R`; a point
    :math:`p` is sensed when it lies outside :math:`E_i` and inside the oval
    (3.4), and :math:`E_j` is a neighbour of :math:`E_i` when a point of it is
    sensed (Remark 3).  Agents of different shapes do not sense each other
    symmetrically: a :class:`networkx.DiGraph` with an edge ``i -> j`` when
    :math:`E_j` meets the oval of :math:`E_i`.

Every edge carries the attribute ``"distance"``, the exact minimum distance
between the two agents.  Nodes are the agent indices ``0..N-1``, all present.

The oval with axes :math:`a + R, b + R` lies inside the region within
:math:`R` of the ellipse (its support function
:math:`\sqrt{(a+R)^2 u^2 + (b+R)^2 v^2}` is at most
:math:`\sqrt{a^2u^2 + b^2v^2} + R` by Cauchy-Schwarz), so every oval edge
``i -> j`` is also an edge of the edge model with the same :math:`R`.

Cost: a :class:`scipy.spatial.cKDTree` on the centres culls the pairs whose
centres are farther apart than :math:`R` plus the two bounding radii (such
pairs can be neither), and only the remaining candidates go through the
exact batched kernel of :mod:`optformation.separation`; for agents of
bounded size and density this is about :math:`N\log N`.  The ovals are
tested by inscribed discs first (a pair whose inscribed discs overlap meets
for certain), and only the others by the kernel.

:func:`neighbour_edges` gives the same relations as directed edge arrays
(``rows``, ``cols``), without a graph: the form the simulation loop's parts
use each step (:mod:`optformation.control.displacement`), reading the step's
:class:`~optformation.proximity.ProximityCache` (exact distances and
candidate pairs shared with the audit).

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Assumption 2,
   eqs. (2.8)-(2.9) and the ovals of eq. (3.4).
"""

from __future__ import annotations


import networkx as nx
import numpy as np

from ._validate import as_choice, as_float, as_int
from .errors import ValidationError
from .geometry import EllipseArray, as_ellipse_array
from .proximity import candidate_pairs as _candidate_pairs
from .separation import distances

__all__ = [
    "proximity_pairs",
    "candidate_pairs",
    "neighbour_edges",
    "sensing_graph",
    "avoidance_graph",
    "groups",
]


def candidate_pairs(ellipses, reach: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Unordered pairs ``(i, j)``, ``i < j``, with
    :math:`|c_i - c_j| \le \mathrm{reach} + \rho_i + \rho_j` (:math:`\rho` the
    bounding radii ``max(a, b)``), found with a k-d tree.

    Every pair at exact distance :math:`\le` ``reach`` is among them, since
    :math:`d(E_i, E_j) \ge |c_i - c_j| - \rho_i - \rho_j`.
    """
    E = as_ellipse_array(ellipses)
    pairs = _candidate_pairs(E.centers, E.bounding_radii, reach)
    return pairs[:, 0].copy(), pairs[:, 1].copy()


def _exact(E: EllipseArray, i: np.ndarray, j: np.ndarray):
    res = distances(E[i], E[j])
    return np.where(res.overlap, 0.0, res.distance), res.overlap


def proximity_pairs(ellipses, R: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""All unordered pairs of agents whose exact minimum distance is at most ``R``.

    Parameters
    ----------
    ellipses : EllipseArray or sequence of Ellipse
    R : float
        Range, > 0.

    Returns
    -------
    i, j : ndarray of int
        Indices with ``i < j``, sorted lexicographically.
    distance : ndarray
        The exact distances (0 for overlapping pairs).

    Notes
    -----
    k-d tree culling (:func:`candidate_pairs`), then the exact batched kernel
    of :func:`optformation.separation.distances` on the candidates.
    """
    E = as_ellipse_array(ellipses)
    R = as_float("R", R, positive=True)
    i, j = candidate_pairs(E, R)
    if i.size == 0:
        return i, j, np.zeros(0)
    d, _ = _exact(E, i, j)
    keep = d <= R
    return i[keep], j[keep], d[keep]


#: Relative margin of the inscribed-disc test of :func:`_oval_meets` (pairs nearer to touching go to the kernel).
_SURE_MARGIN = 1e-6


def _oval_meets(E: EllipseArray, i: np.ndarray, j: np.ndarray, R: float) -> np.ndarray:
    r"""Whether ``E[j]`` meets the oval of ``E[i]`` (axes ``a_i + R``, ``b_i + R``), vectorised.

    The oval contains the disc of radius :math:`b_i + R` about :math:`c_i`
    and :math:`E_j` the disc of radius :math:`b_j` about :math:`c_j` (with
    :math:`b` the smaller semi-axis), so the two meet when
    :math:`|c_i - c_j| < (\min(a_i, b_i) + R + \min(a_j, b_j))(1 - 10^{-6})`;
    only the other pairs go through the exact kernel
    (:func:`optformation.separation.distances`, whose ``overlap`` is a
    certified verdict).  Circles are decided by the disc test except within
    the relative margin of touching.
    """
    i = np.asarray(i, dtype=np.int64)
    j = np.asarray(j, dtype=np.int64)
    out = np.zeros(i.shape[0], dtype=bool)
    if i.size == 0:
        return out
    c = E.centers
    inner = np.minimum(E.a, E.b)
    cd = np.hypot(c[i, 0] - c[j, 0], c[i, 1] - c[j, 1])
    sure = cd < (inner[i] + R + inner[j]) * (1.0 - _SURE_MARGIN)
    out[sure] = True
    k = np.flatnonzero(~sure)
    if k.size:
        ik, jk = i[k], j[k]
        ov = EllipseArray(c[ik], E.a[ik] + R, E.b[ik] + R, E.headings[ik])
        out[k] = distances(ov, E[jk]).overlap
    return out


def _lexsorted(rows: np.ndarray, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.lexsort((cols, rows))
    return rows[order], cols[order]


def neighbour_edges(ellipses, R: float, *, model: str = "edge", proximity=None) -> tuple[np.ndarray, np.ndarray]:
    r"""The sensing (or avoidance) relation as directed edge arrays, without building a graph.

    ``cols[k]`` is a neighbour of ``rows[k]``: for ``model="edge"``
    (Assumption 2, eq. 2.8) both directions of every pair with exact
    distance :math:`d(E_i, E_j) \le R`; for ``model="oval"`` (eq. 3.4) the
    edge ``i -> j`` when :math:`E_j` meets the oval of :math:`E_i` (axes
    :math:`a_i + R, b_i + R`).  The edges are sorted by ``(row, col)``, with
    no self-loops: the order of :func:`sensing_graph`'s edges after
    ``numpy.unique``, so that sums over them are evaluated in one order.

    Parameters
    ----------
    ellipses : EllipseArray or sequence of Ellipse
    R : float
        Range, > 0.
    model : {"edge", "oval"}
    proximity : optformation.proximity.ProximityCache, optional
        The cache of the same state (the simulation's ``ctx.cache["proximity"]``):
        the edge model reads :meth:`~optformation.proximity.ProximityCache.query`
        (exact distances shared with the audit), the oval model its
        candidate pairs (:meth:`~optformation.proximity.ProximityCache.candidate_pairs`).

    Returns
    -------
    rows, cols : ndarray of int

    Notes
    -----
    Cost: the k-d tree's candidate pairs (bounding discs within :math:`R`),
    then the exact kernel on them (edge model); for the oval model each
    candidate pair is tested in both directions, first by inscribed discs
    (:func:`_oval_meets`), then by the kernel.
    """
    E = as_ellipse_array(ellipses)
    R = as_float("R", R, positive=True)
    model = as_choice("model", model, ("edge", "oval"))
    if model == "edge":
        if proximity is not None:
            pd = proximity.query(R)
            i, j = pd.i, pd.j
        else:
            i, j, _ = proximity_pairs(E, R)
        i = np.asarray(i, dtype=np.int64)
        j = np.asarray(j, dtype=np.int64)
        return _lexsorted(np.concatenate([i, j]), np.concatenate([j, i]))
    if proximity is not None:
        pairs = proximity.candidate_pairs(R)
        i = np.asarray(pairs[:, 0], dtype=np.int64)
        j = np.asarray(pairs[:, 1], dtype=np.int64)
    else:
        i, j = candidate_pairs(E, R)
    if i.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    meets = _oval_meets(E, np.concatenate([i, j]), np.concatenate([j, i]), R)
    m = i.size
    fwd, bwd = meets[:m], meets[m:]  # E_j meets the oval of E_i: i -> j; E_i meets that of E_j: j -> i
    return _lexsorted(np.concatenate([i[fwd], j[bwd]]), np.concatenate([j[fwd], i[bwd]]))


def _graph(ellipses, R: float, model: str, field: str):
    E = as_ellipse_array(ellipses)
    R = as_float(field, R, positive=True)
    model = as_choice("model", model, ("edge", "oval"))
    n = len(E)
    if model == "edge":
        G = nx.Graph()
        G.add_nodes_from(range(n))
        i, j, d = proximity_pairs(E, R)
        G.add_edges_from((int(a), int(b), {"distance": float(x)}) for a, b, x in zip(i, j, d))
        return G
    G = nx.DiGraph()
    G.add_nodes_from(range(n))
    rows, cols = neighbour_edges(E, R, model="oval")
    if rows.size:
        # the exact distance of each unordered pair once
        key, inv = np.unique(np.minimum(rows, cols) * n + np.maximum(rows, cols), return_inverse=True)
        d, _ = _exact(E, key // n, key % n)
        G.add_edges_from((int(a), int(b), {"distance": float(x)}) for a, b, x in zip(rows, cols, d[inv]))
    return G


def sensing_graph(ellipses, R: float, *, model: str = "edge"):
    r"""The neighbourhoods :math:`H_{E_i}(R_{sen})` of all agents as a graph.

    Parameters
    ----------
    ellipses : EllipseArray or sequence of Ellipse
        The agents; node ``k`` is agent ``k``.
    R : float
        Sensing range :math:`R_{sen} > 0`.
    model : {"edge", "oval"}
        ``"edge"``: Assumption 2 / eq. (2.8), :math:`E_j \in H_{E_i}` iff
        :math:`d(E_i, E_j) \le R` -- an undirected :class:`networkx.Graph`.
        ``"oval"``: Section 3.2 / eq. (3.4), edge ``i -> j`` iff :math:`E_j`
        meets the oval of :math:`E_i` (axes :math:`a_i + R, b_i + R`) -- a
        :class:`networkx.DiGraph`.

    Returns
    -------
    networkx.Graph or networkx.DiGraph
        Edges carry ``"distance"``, the exact distance between the agents.

    Notes
    -----
    Thesis note: (3.4) senses the points outside :math:`E_i` and strictly
    inside the oval.  We take both sets closed (an agent touching the oval
    is sensed) and count an agent that overlaps :math:`E_i` as a neighbour
    even in the degenerate case where it lies entirely inside :math:`E_i`
    (then no point of it satisfies the first inequality of (3.4)); agents
    never overlap in a valid configuration.  The edge model likewise counts
    :math:`d \le R` (Assumption 2 uses :math:`\le`).
    """
    return _graph(ellipses, R, model, "R")


def avoidance_graph(ellipses, R_avo: float, *, model: str = "edge"):
    r"""The avoidance groups :math:`A_{E_i}(R_{avo})` (eq. 2.9 / Section 3.2) as a graph.

    The same relation as :func:`sensing_graph` with the avoidance range
    :math:`R_{avo}`.
    """
    return _graph(ellipses, R_avo, model, "R_avo")


def groups(graph, i: int) -> list[int]:
    """The neighbours of agent ``i`` in ``graph`` (successors for a DiGraph), sorted.

    Raises
    ------
    ValidationError
        If ``i`` is not a node of the graph.
    """
    i = as_int("i", i)
    if i not in graph:
        raise ValidationError("i", i, f"is not an agent of the graph (nodes 0..{graph.number_of_nodes() - 1})")
    nbrs = graph.successors(i) if graph.is_directed() else graph.neighbors(i)
    return sorted(int(k) for k in nbrs)
