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
bounded size and density this is about :math:`N\log N`.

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


def _oval_meets(E: EllipseArray, i: np.ndarray, j: np.ndarray, R: float) -> np.ndarray:
    """Whether ``E[j]`` meets the oval of ``E[i]`` (axes ``a_i + R``, ``b_i + R``)."""
    ov = EllipseArray(E.centers[i], E.a[i] + R, E.b[i] + R, E.headings[i])
    return distances(ov, E[j]).overlap


def _graph(ellipses, R: float, model: str, field: str):
    E = as_ellipse_array(ellipses)
    R = as_float(field, R, positive=True)
    model = as_choice("model", model, ("edge", "oval"))
    n = len(E)
    i, j = candidate_pairs(E, R)
    d, _ = _exact(E, i, j) if i.size else (np.zeros(0), None)
    if model == "edge":
        G = nx.Graph()
        G.add_nodes_from(range(n))
        keep = d <= R
        G.add_edges_from((int(a), int(b), {"distance": float(x)}) for a, b, x in zip(i[keep], j[keep], d[keep]))
        return G
    G = nx.DiGraph()
    G.add_nodes_from(range(n))
    if i.size:
        fwd = _oval_meets(E, i, j, R)  # E_j meets the oval of E_i: i -> j
        bwd = _oval_meets(E, j, i, R)  # E_i meets the oval of E_j: j -> i
        G.add_edges_from((int(a), int(b), {"distance": float(x)}) for a, b, x in zip(i[fwd], j[fwd], d[fwd]))
        G.add_edges_from((int(b), int(a), {"distance": float(x)}) for a, b, x in zip(i[bwd], j[bwd], d[bwd]))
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
