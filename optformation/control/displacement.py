r"""The thesis's displacement-based formation controllers (Chapters 2 and 3).

Both controllers drive the agents to the *displacements* of the reference
formation :math:`F` (eq. 2.11), not to its absolute points.  With the mapping
:math:`\pi` (agent :math:`i` -> slot :math:`\pi(i)`, written :math:`f_i =
f_{\pi(i)}` below) and the closed neighbourhood
:math:`\bar H_i = \{i\} \cup H_{E_i}(R_{sen})` of :math:`m_i + 1` agents,
the desired position of eqs. (2.12)-(2.18) and (3.6) is

.. math::

    g_i = f_i + (O_i - O_{f_i}),\qquad
    O_i = \frac{1}{m_i + 1}\sum_{j \in \bar H_i} p_j^c,\qquad
    O_{f_i} = \frac{1}{m_i + 1}\sum_{j \in \bar H_i} f_j ,

i.e. with the row-stochastic averaging matrix :math:`W` of the closed
neighbourhoods, :math:`g = f_\pi + W (p - f_\pi)`.  In the formation error
:math:`e_i = p_i^c - f_i`, the control :math:`u_i = g_i - p_i^c` (2.19) is
the consensus step :math:`u_i = (W e)_i - e_i`, and (3.5) is the same step
scaled by the control step :math:`\sigma`.

- :class:`Ch2Controller`: eqs. (2.12)-(2.19), neighbourhood of Assumption 2
  (eq. 2.8; two agents are neighbours when their boundaries come within
  :math:`R_{sen}`, an undirected graph), Algorithm 6.
- :class:`Ch3Controller`: eqs. (3.5)-(3.6), the oval sensing range of
  eq. (3.4) (agent :math:`i` senses :math:`E_j` when :math:`E_j` meets the
  ellipse with semi-axes :math:`a_i + R_{sen}, b_i + R_{sen}` about
  :math:`p_i^c`, a directed graph), and the bound of Theorem 1 (eq. 3.20),
  :func:`theorem1_bound`, reported each step by :meth:`Ch3Controller.info`.

Both provide :meth:`~Ch2Controller.mapping_cost`, the thesis's :math:`L` of
eqs. (2.22)/(3.21) for a batch of candidate mappings, and
:meth:`~Ch2Controller.converged`, the termination test of Algorithm 6
(:func:`displacement_error`).

The neighbourhoods come from :mod:`optformation.neighbourhood` as directed
edge arrays (:func:`neighbourhood_edges`; no graph is built in a step) read
off the step's proximity cache, and are shared through the step's ``cache``
(keys ``("sensing_edges", R, model)`` and ``("avoidance_edges", R, model)``),
so that the avoidance steps of :mod:`optformation.thesis.avoidance` reuse
them; :func:`neighbourhood_graph` gives them as networkx graphs.

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Chapter 2
   (eqs. 2.10-2.19, Theorem 1) and Chapter 3 (eqs. 3.5-3.6, 3.12).
.. [2] K.-K. Oh, M.-C. Park and H.-S. Ahn, "A survey of multi-agent
   formation control", Automatica 53 (2015) 424-440 (displacement-based
   formation control).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np
import scipy.sparse as sp

from .._validate import as_array, as_choice, as_float, as_int
from ..errors import ValidationError
from ..params import Ch2Params, Ch3Params
from .base import Controller, StepContext

__all__ = [
    "Ch2Controller",
    "Ch3Controller",
    "theorem1_bound",
    "displacement_error",
    "neighbourhood_weights",
    "neighbourhood_desired",
    "neighbourhood_graph",
    "neighbourhood_edges",
    "closed_neighbourhood_weights",
    "PreviousDesired",
    "ISOLATED_RULES",
]

#: What an agent without any neighbour does (see :class:`Ch2Controller`).
ISOLATED_RULES: tuple[str, ...] = ("group", "slot", "hold")


# ---------------------------------------------------------------------------
# neighbourhoods
# ---------------------------------------------------------------------------

def _step_ellipses(ctx: StepContext):
    """The state's :class:`~optformation.geometry.EllipseArray`, built once per step (``ctx.cache["ellipses"]``)."""
    E = ctx.cache.get("ellipses")
    if E is None:
        E = ctx.state.ellipses()
        ctx.cache["ellipses"] = E
    return E


def _step_proximity(ctx: StepContext):
    prox = ctx.cache.get("proximity")
    return prox if prox is not None and hasattr(prox, "query") else None


def neighbourhood_edges(ctx: StepContext, kind: str, R: float, model: str) -> tuple[np.ndarray, np.ndarray]:
    r"""The sensing (``kind="sensing"``) or avoidance (``"avoidance"``) relation of the step as edge arrays.

    ``(rows, cols)``: ``cols[k]`` is a neighbour of ``rows[k]`` (directed;
    the edge model of Assumption 2 gives both directions of each pair, the
    ovals of eq. (3.4) ``i -> j`` when :math:`E_i` senses :math:`E_j`),
    sorted by ``(row, col)``, read-only
    (:func:`optformation.neighbourhood.neighbour_edges`).  Computed once per
    step and kept in ``ctx.cache`` under ``(kind + "_edges", R, model)``;
    the exact distances and candidate pairs come from the step's proximity
    cache (``ctx.cache["proximity"]``, shared with the audit) when there is
    one.
    """
    key = (f"{kind}_edges", float(R), model)
    out = ctx.cache.get(key)
    if out is None:
        from ..neighbourhood import neighbour_edges

        out = neighbour_edges(_step_ellipses(ctx), R, model=model, proximity=_step_proximity(ctx))
        for arr in out:
            arr.setflags(write=False)
        ctx.cache[key] = out
    return out


def neighbourhood_graph(ctx: StepContext, kind: str, R: float, model: str):
    r"""The sensing (``kind="sensing"``) or avoidance (``"avoidance"``) graph of the step.

    ``model="edge"`` is Assumption 2 (eqs. 2.8-2.9: :math:`d(E_i, E_j) \le
    R`, an undirected :class:`networkx.Graph`), ``model="oval"`` the ovals of
    eq. (3.4) (a :class:`networkx.DiGraph` with the edge ``i -> j`` when
    :math:`E_i` senses :math:`E_j`).  Edges carry ``"distance"``.

    The graph of :func:`neighbourhood_edges` (which the controllers and the
    avoidance steps use; they build no graph), for inspection and for graph
    algorithms; kept in ``ctx.cache`` under ``(kind + "_graph", R, model)``,
    and under the plain key ``"sensing_graph"`` / ``"avoidance_graph"`` when
    free.
    """
    key = (f"{kind}_graph", float(R), model)
    graph = ctx.cache.get(key)
    if graph is None:
        import networkx as nx

        rows, cols = neighbourhood_edges(ctx, kind, R, model)
        n = ctx.state.n
        if model == "edge":
            keep = rows < cols
            rows, cols = rows[keep], cols[keep]
        graph = nx.DiGraph() if model == "oval" else nx.Graph()
        graph.add_nodes_from(range(n))
        if rows.size:
            lo, hi = np.minimum(rows, cols), np.maximum(rows, cols)
            prox = _step_proximity(ctx)
            if prox is not None:
                d = prox.pair_distance(np.stack([lo, hi], 1))
            else:
                from ..separation import distances

                E = _step_ellipses(ctx)
                res = distances(E[lo], E[hi])
                d = np.where(res.overlap, 0.0, res.distance)
            graph.add_edges_from((int(i), int(j), {"distance": float(x)}) for i, j, x in zip(rows, cols, d))
        ctx.cache[key] = graph
        ctx.cache.setdefault(f"{kind}_graph", graph)
    return graph


def _edges(graph, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Directed edge arrays ``(rows, cols)`` of a graph: ``cols[k]`` is a neighbour of ``rows[k]``.

    An undirected graph gives both directions.  Self-loops are dropped; the
    edges are sorted by ``(row, col)`` (the order of :func:`neighbourhood_edges`).
    """
    edges = np.array([(int(i), int(j)) for i, j in graph.edges()], dtype=np.int64).reshape(-1, 2)
    if edges.size and (edges.min() < 0 or edges.max() >= n):
        raise ValidationError("graph", f"<graph with {graph.number_of_nodes()} nodes>", f"has nodes outside 0..{n - 1}")
    if not graph.is_directed():
        edges = np.concatenate([edges, edges[:, ::-1]], axis=0)
    edges = edges[edges[:, 0] != edges[:, 1]]
    if edges.size:
        edges = np.unique(edges, axis=0)
    return edges[:, 0], edges[:, 1]


def closed_neighbourhood_weights(rows: np.ndarray, cols: np.ndarray, n: int) -> tuple[sp.csr_matrix, np.ndarray]:
    r"""The averaging matrix of the closed neighbourhoods from directed edge arrays.

    .. math::

        W_{ij} = \frac{1}{m_i + 1}\quad (j \in \{i\}\cup H_i),\qquad 0 \text{ otherwise},

    with ``cols[k]`` a neighbour of ``rows[k]`` (distinct edges, no
    self-loops) and :math:`m_i` the number of edges leaving :math:`i`.  The
    CSR arrays are written directly, each row's columns in increasing order
    (the canonical form of :func:`neighbourhood_weights`).

    Returns
    -------
    W : scipy.sparse.csr_matrix, shape (n, n)
        Row-stochastic.
    isolated : ndarray of bool, shape (n,)
        Agents with :math:`m_i = 0`.
    """
    rows = np.asarray(rows, dtype=np.int64)
    cols = np.asarray(cols, dtype=np.int64)
    ekey = rows * n + cols
    diag = np.arange(n, dtype=np.int64)
    if (ekey[1:] > ekey[:-1]).all():
        # edges sorted by (row, col), as neighbourhood_edges gives them: merge the diagonal in
        key = np.insert(ekey, np.searchsorted(ekey, diag * (n + 1)), diag * (n + 1))
        r, c = np.divmod(key, n)
    else:
        r = np.concatenate([diag, rows])
        c = np.concatenate([diag, cols])
        order = np.lexsort((c, r))
        r, c = r[order], c[order]
    count = np.bincount(r, minlength=n)
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(count, out=indptr[1:])
    deg = count.astype(float)
    W = sp.csr_matrix((1.0 / deg[r], c, indptr), shape=(n, n))
    return W, count == 1


def neighbourhood_weights(graph, n: int) -> tuple[sp.csr_matrix, np.ndarray]:
    r"""The averaging matrix of the closed neighbourhoods and the isolated agents.

    .. math::

        W_{ij} = \frac{1}{m_i + 1}\quad (j \in \{i\}\cup H_i),\qquad 0 \text{ otherwise},

    where :math:`m_i = |H_i|` is the number of neighbours of agent :math:`i`
    in ``graph`` (for a directed graph, the agents :math:`i` senses); the
    graph form of :func:`closed_neighbourhood_weights`.

    Returns
    -------
    W : scipy.sparse.csr_matrix, shape (n, n)
        Row-stochastic.
    isolated : ndarray of bool, shape (n,)
        Agents with :math:`m_i = 0`.
    """
    return closed_neighbourhood_weights(*_edges(graph, n), n)


def neighbourhood_desired(
    positions: np.ndarray,
    formation: np.ndarray,
    perms: np.ndarray,
    W: sp.spmatrix,
    isolated: np.ndarray,
    isolated_rule: str = "slot",
) -> np.ndarray:
    r"""Desired positions of eq. (2.18)/(3.6) for a batch of candidate mappings.

    .. math::

        g^{(k)} = f_{\pi_k} + W\,(p - f_{\pi_k}),

    evaluated for all ``K`` mappings at once (one sparse product with a
    ``(N, 2K)`` right-hand side).  Isolated agents get
    :math:`g_i = f_{\pi_k(i)}` (``isolated_rule="slot"``) or
    :math:`g_i = p_i^c` (``"hold"``, which is what the formula gives).

    Parameters
    ----------
    positions : ndarray (N, 2)
    formation : ndarray (M, 2)
    perms : ndarray of int (K, N)
    W : sparse (N, N), row-stochastic
    isolated : ndarray of bool (N,)

    Returns
    -------
    ndarray, shape (K, N, 2)
    """
    p = np.asarray(positions, dtype=float)
    isolated = np.asarray(isolated, dtype=bool)
    perms = np.atleast_2d(np.asarray(perms, dtype=np.int64))
    K, N = perms.shape
    fk = np.asarray(formation, dtype=float)[perms]  # (K, N, 2)
    e = p[None, :, :] - fk  # formation errors, (K, N, 2)
    rhs = e.transpose(1, 0, 2).reshape(N, 2 * K)
    We = np.asarray(W @ rhs).reshape(N, K, 2)
    g = fk + We.transpose(1, 0, 2)
    if isolated.any():
        if isolated_rule == "group":
            g[:, isolated, :] = fk[:, isolated, :] + e.mean(axis=1, keepdims=True)
        elif isolated_rule == "slot":
            g[:, isolated, :] = fk[:, isolated, :]
        else:
            g[:, isolated, :] = p[None, isolated, :]
    return g


def displacement_error(positions: Any, formation: Any, perm: Any, *, pairwise: bool = False) -> float:
    r"""How far the displacements among the agents are from those of :math:`F`.

    With the formation errors :math:`e_i = p_i^c - f_{\pi(i)}` and their mean
    :math:`ar e`,

    .. math::

        \epsilon_F = \max_i\, |e_i - ar e|
                   = \max_i\, igl|(p_i^c - ar p) - (f_{\pi(i)} - ar f_\pi)igr|,

    the largest distance of an agent from its slot in the translate of
    :math:`F` with the agents' centroid (each agent's displacement from the
    centroid against that of its slot).  With ``pairwise=True``,
    :math:`\max_{i,j} |(p_i^c - p_j^c) - (f_{\pi(i)} - f_{\pi(j)})|`
    (the diameter of the :math:`e_i`, between :math:`\epsilon_F` and
    :math:`2\epsilon_F`).  Both are zero exactly when the agents form a
    translate of :math:`F` under :math:`\pi`: the termination test of
    Algorithm 6 (line 26: "displacements among the elliptical agents in their
    current positions - displacements among the elliptical agents in F = 0").
    """
    p = as_array("positions", positions, ndim=2)
    f = as_array("formation", formation, ndim=2)
    perm = np.asarray(perm, dtype=np.int64)
    e = p - f[perm]
    n = e.shape[0]
    if n < 2:
        return 0.0
    if not pairwise:
        d = e - e.mean(axis=0)
        return float(np.max(np.hypot(d[:, 0], d[:, 1])))
    if n > 64:
        from scipy.spatial import ConvexHull, QhullError

        try:
            e = e[ConvexHull(e).vertices]
        except (QhullError, ValueError):
            pass  # degenerate (collinear) errors: brute force below
    diff = e[:, None, :] - e[None, :, :]
    return float(np.sqrt(np.max(np.einsum("ijk,ijk->ij", diff, diff))))


# ---------------------------------------------------------------------------
# Theorem 1
# ---------------------------------------------------------------------------

def theorem1_bound(n: int, R_avo: float, d_stop: float, epsilon: float, d_i: Any, d_l: Any) -> np.ndarray | float:
    r"""The upper bound on :math:`\lambda` of Theorem 1 (eq. 3.20).

    .. math::

        0 < \lambda < \frac{(n - 1) R_{avo}\left(1 + \frac{d_{stop}}{\varepsilon - d_{stop}}\right)}
                           {d_i(k) + d_l(k)},

    where :math:`n` is the number of agents and :math:`d_i(k) =
    |g_i(k-1) - p_i^c(k)|`, :math:`d_l(k)` the same for the agent
    :math:`E_l` of eq. (3.9).  Vectorised over ``d_i`` and ``d_l``;
    ``d_i + d_l = 0`` gives ``inf`` (no bound).

    Raises
    ------
    ValidationError
        For ``n < 2``, non-positive ``R_avo`` or ``d_stop``, or
        ``epsilon <= d_stop``.

    Notes
    -----
    Thesis note: the bound is computed and reported, not relied on.  The
    proof needs an *upper* bound on :math:`\lambda d_i / \sum_j
    d_{ij}^{min}` (3.16), but (3.17)-(3.18) bound that ratio from *below*
    (:math:`\sum_j d_{ij}^{min} \le (n-1)R_{avo}`), so (3.19)-(3.20) are
    necessary, not sufficient, for (3.16); and (3.13) drops the control step
    :math:`\sigma` of (3.9).  Two agents close together make
    :math:`\sum_j d_{ij}^{min}` small and :math:`\tilde\zeta_i` large
    whatever the bound says.
    """
    n = as_int("n", n, low=2)
    R_avo = as_float("R_avo", R_avo, positive=True)
    d_stop = as_float("d_stop", d_stop, positive=True)
    epsilon = as_float("epsilon", epsilon, positive=True)
    if not epsilon > d_stop:
        raise ValidationError("epsilon", epsilon, f"must be > d_stop = {d_stop:g} (eq. 3.20)")
    di = as_array("d_i", d_i, nonnegative=True)
    dl = as_array("d_l", d_l, nonnegative=True)
    num = (n - 1) * R_avo * (1.0 + d_stop / (epsilon - d_stop))
    s = di + dl
    with np.errstate(divide="ignore", over="ignore"):
        out = np.where(s > 0, num / np.where(s > 0, s, 1.0), np.inf)
    return float(out) if out.ndim == 0 else out


class PreviousDesired:
    r"""Memory of the desired positions, for :math:`d_i(k) = |g_i(k-1) - p_i^c(k)|` (eq. 3.12).

    :meth:`distance` records the desired positions :math:`g(k)` of eq. (3.6)
    seen at step :math:`k` and returns :math:`|g_i(k-1) - p_i^c(k)|` from the
    ones recorded at step :math:`k - 1`; at the first step (or after a gap
    in the steps) there is no :math:`g_i(k-1)` and :math:`|g_i(k) -
    p_i^c(k)|` is returned.

    Thesis note: :math:`g_i(k-1)` is the desired position of the formation,
    eq. (3.6), not the avoidance update (3.11).  With (3.11),
    :math:`g_i(k-1) - p_i^c(k) = (1/\sigma - \Delta t)\,u_i^d(k-1)`, so an
    agent that keeps avoiding has :math:`d_i` shrink by the factor
    :math:`(1 - \sigma)\lambda (d_{il} - d_{stop})/\sum_j d_{ij} < 1` each
    iteration and freezes for ever (:math:`	ilde\zeta_i 	o 0`); Section 3.5
    describes :math:`	ilde\zeta` as "adaptive based on the distance between
    current position and desired position of each agent".
    """

    def __init__(self):
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new run)."""
        self._mem: dict[int, np.ndarray] = {}

    def distance(self, ctx: StepContext, desired: np.ndarray) -> np.ndarray:
        """Record ``desired`` for ``ctx.state.step``; return :math:`d_i(k)`, shape (N,)."""
        k = int(ctx.state.step)
        g = np.array(desired, dtype=float, copy=True)
        p = ctx.state.positions
        self._mem = {s: v for s, v in self._mem.items() if s in (k - 1, k)}
        self._mem[k] = g
        prev = self._mem.get(k - 1)
        ref = prev if prev is not None and prev.shape == g.shape else g
        d = ref - p
        return np.hypot(d[:, 0], d[:, 1])


# ---------------------------------------------------------------------------
# controllers
# ---------------------------------------------------------------------------

class Ch2Controller(Controller):
    r"""Chapter 2 formation controller: eqs. (2.12)-(2.19), Algorithm 6.

    .. math::

        g_i = f_{\pi(i)} + (O_i - O_{f_i}) \quad (2.18),\qquad
        u_i = g_i - p_i^c \quad (2.19),

    with :math:`O_i`, :math:`O_{f_i}` the means of the centres and of the
    mapped slots over agent :math:`i` and its neighbours
    :math:`H_{E_i}(R_{sen})` of Assumption 2 (boundaries within
    :math:`R_{sen}`, exact distances); (2.13) and (2.16) are the cases of one
    and two neighbours.  With :math:`\Delta t = 1` (``params.dt``), the loop's
    Euler step :math:`p \leftarrow p + \Delta t\,u` is Algorithm 6's
    :math:`p_i^c \leftarrow p_i^c + u_i^d` (line 23).  Heading rates are zero
    (the rotation step sets them).

    Parameters
    ----------
    params : Ch2Params, optional
        Uses ``R_sen`` (default: ``Ch2Params()``).
    tol : float
        Tolerance of the termination test :meth:`converged` (Algorithm 6,
        line 26): :func:`displacement_error` :math:`\le` ``tol``, i.e. every
        agent within ``tol`` of its slot in the translate of :math:`F` with
        the agents' centroid (then every displacement
        :math:`p_i^c - p_j^c` is within ``2 tol`` of
        :math:`f_{\pi(i)} - f_{\pi(j)}`).  Default 1e-3 (the default stop
        tolerance of problem files; the simulation passes ``stop.tol``).
    isolated : {"group", "slot", "hold"}
        What an agent with no neighbour does (default ``"group"``); see the
        Thesis notes.

    Notes
    -----
    Thesis note: Algorithm 6 line 13 prints
    :math:`g_i = F(r(i)) + (p_i^c + H_i)/\mathrm{length}(H_i) - (F(r(i)) +
    F(r(H_i)))/\mathrm{length}(H_i)`; the denominators must count agent
    :math:`i` too (:math:`m + 1`, as in eq. 3.6 and in the centroids
    :math:`O_{ij}`, :math:`O_{ijk}` of (2.13), (2.16)).  Here :math:`O_i` and
    :math:`O_{f_i}` are the means over :math:`\{i\} \cup H_i`.

    Thesis note: with no neighbour, (2.18) read literally gives
    :math:`g_i = p_i^c` (``isolated="hold"``): the agent holds still until
    another agent enters its range, and an agent far from the others never
    moves; in the example of Section 3.5 three of the five agents start
    without a neighbour, and one of them has none in the final formation
    either.  ``isolated="slot"`` heads for its own slot,
    :math:`g_i = f_{\pi(i)}`; it reaches the group, but the group's
    consensus translation is not :math:`F`'s, so an agent isolated at the end
    stays off the formation (by 0.05 in that example).  The default
    ``isolated="group"`` takes the whole group as the neighbourhood of an
    agent that senses nobody, :math:`g_i = f_{\pi(i)} + \frac1N\sum_j
    (p_j^c - f_{\pi(j)})`: the centroid form of (2.18), with the
    information the mapping's :math:`L` (2.22)/(3.21) already uses for every
    agent.  It joins the group's consensus, and the formation is reached.
    The mapping cost uses the same rule.

    Thesis note: Algorithm 6 moves by :math:`u_i^d` once per iteration
    (:math:`\Delta t = 1`, the default ``params.dt``), i.e. the nominal step
    is the whole way to :math:`g_i`.  In Example 1 agent 1 starts with an
    empty avoidance group (every other agent more than :math:`R_{avo} = 5`
    away) and its first step is 11.5 long: it lands on agent 2 whatever
    Algorithm 5 does.  With :math:`\Delta t = 0.1` the examples run without
    a collision, in 278 iterations for Example 1 (Table 2.1: 345 rounds).

    Thesis note: the neighbourhood (and the avoidance group of
    :mod:`optformation.thesis.avoidance`) is decided by exact distances for
    every ``params.distance``; the thesis's search routines
    (``distance="search"``) are used where the algorithms *compute* distances
    and tangents (eqs. 2.23-2.30, Section 2.3.5).
    """

    name = "thesis-ch2"
    _params_class = Ch2Params
    _model = "edge"

    def __init__(self, params: Ch2Params | None = None, *, tol: float = 1e-3, isolated: str = "group"):
        if params is None:
            params = self._params_class()
        if not isinstance(params, self._params_class):
            raise ValidationError("params", params, f"must be a {self._params_class.__name__}")
        self.params = params
        self.tol = as_float("tol", tol, positive=True)
        self.isolated = as_choice("isolated", isolated, ISOLATED_RULES)
        self._info: dict[str, Any] = {}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.params!r}, tol={self.tol:g}, isolated={self.isolated!r})"

    # -- neighbourhood ---------------------------------------------------------
    def sensing_graph(self, ctx: StepContext):
        """The neighbourhood graph :math:`H` of this step (cached in ``ctx.cache``)."""
        return neighbourhood_graph(ctx, "sensing", self.params.R_sen, self._model)

    def sensing_edges(self, ctx: StepContext) -> tuple[np.ndarray, np.ndarray]:
        """The neighbourhoods :math:`H` of this step as edge arrays (:func:`neighbourhood_edges`, cached)."""
        return neighbourhood_edges(ctx, "sensing", self.params.R_sen, self._model)

    def weights(self, ctx: StepContext) -> tuple[sp.csr_matrix, np.ndarray]:
        """``(W, isolated)`` of :func:`closed_neighbourhood_weights` for this step (cached)."""
        key = ("sensing_weights", float(self.params.R_sen), self._model)
        out = ctx.cache.get(key)
        if out is None:
            out = closed_neighbourhood_weights(*self.sensing_edges(ctx), ctx.state.n)
            ctx.cache[key] = out
        return out

    # -- Controller interface -----------------------------------------------
    def desired(self, ctx: StepContext) -> np.ndarray:
        """Desired positions :math:`g_i` of eq. (2.18)/(3.6) under ``ctx.mapping``, shape (N, 2)."""
        W, isolated = self.weights(ctx)
        g = neighbourhood_desired(ctx.state.positions, ctx.formation, ctx.mapping[None, :], W, isolated, self.isolated)[0]
        self._info = {
            "neighbours": np.diff(W.indptr).astype(np.int64) - 1,
            "isolated": int(np.count_nonzero(isolated)),
        }
        return g

    def control(self, ctx: StepContext, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""Nominal controls :math:`u_i = g_i - p_i^c` (2.19) and zero heading rates."""
        u = np.asarray(desired, dtype=float) - ctx.state.positions
        return u, np.zeros(ctx.state.n)

    def mapping_cost(self, ctx: StepContext) -> Callable[[np.ndarray], np.ndarray]:
        r"""The thesis's :math:`L` (eq. 2.22) for candidate mappings.

        .. math::

            L(\pi_k) = \sum_{i=1}^{N} |p_i^c - g^{(k)}_i|,

        with :math:`g^{(k)}` the desired positions of eq. (2.18) under the
        candidate mapping :math:`\pi_k` (the neighbourhood is that of the
        current positions).  The returned function takes a ``(K, N)`` int
        array and evaluates the ``K`` candidates at once.
        """
        W, isolated = self.weights(ctx)
        p = np.array(ctx.state.positions, dtype=float)
        f = np.array(ctx.formation, dtype=float)
        rule = self.isolated

        def cost(perms: np.ndarray) -> np.ndarray:
            perms = np.atleast_2d(np.asarray(perms, dtype=np.int64))
            g = neighbourhood_desired(p, f, perms, W, isolated, rule)
            d = g - p[None, :, :]
            return np.hypot(d[..., 0], d[..., 1]).sum(axis=1)

        return cost

    def converged(self, ctx: StepContext, desired: np.ndarray) -> bool:
        r"""Algorithm 6's termination: :func:`displacement_error` :math:`\le` ``tol``."""
        err = displacement_error(ctx.state.positions, ctx.formation, ctx.mapping)
        self._info["displacement_error"] = err
        return err <= self.tol

    def info(self) -> dict[str, Any]:
        """``neighbours`` (per agent), ``isolated`` (count), ``displacement_error``."""
        return dict(self._info)


class Ch3Controller(Ch2Controller):
    r"""Chapter 3 adaptive formation controller: eqs. (3.5)-(3.6), Theorem 1.

    .. math::

        u_i(k) = \sigma\,(g_i(k) - p_i^c(k)) \quad (3.5),\qquad
        g_i(k) = f_i(r_{op}(k)) + (O_i - O_{f_i(r_{op}(k))}) \quad (3.6),

    with the means :math:`O_i`, :math:`O_{f_i}` over agent :math:`i` and the
    agents it senses through its oval (eq. 3.4): :math:`E_j` is a neighbour
    of :math:`E_i` when it meets the ellipse centred at :math:`p_i^c` with
    :math:`E_i`'s heading and semi-axes :math:`a_i + R_{sen}`,
    :math:`b_i + R_{sen}` (a directed relation).  The avoidance update
    (3.7)-(3.12) is :class:`optformation.thesis.avoidance.AdaptiveAvoidance`.

    Each step, :meth:`info` reports the :math:`\lambda` in use next to the
    bound of Theorem 1 (eq. 3.20, :func:`theorem1_bound`), the minimum over
    the pairs :math:`(i, l)` with :math:`E_l` in the avoidance oval of
    :math:`E_i` (``inf`` when no agent has an avoidance group), with
    :math:`d_i(k) = |g_i(k-1) - p_i^c(k)|` (:class:`PreviousDesired`).

    Parameters
    ----------
    params : Ch3Params, optional
        Uses ``R_sen``, ``R_avo``, ``sigma``, ``d_stop``, ``epsilon``,
        ``lam`` (default ``Ch3Params()``).
    tol, isolated
        As for :class:`Ch2Controller` (including its Thesis notes).

    Notes
    -----
    Thesis note: (3.4) also requires the sensed point to lie outside
    :math:`E_i` itself (:math:`[x,y,1]A_i[x,y,1]^\top > 0`); for agents that
    do not overlap this excludes nothing, so a neighbour is an agent that
    meets the oval.
    """

    name = "thesis-ch3"
    _params_class = Ch3Params
    _model = "oval"

    def __init__(self, params: Ch3Params | None = None, *, tol: float = 1e-3, isolated: str = "group"):
        super().__init__(params, tol=tol, isolated=isolated)
        self._previous = PreviousDesired()

    def reset(self, state, formation, rng) -> None:
        """Forget the previous desired positions (a new run)."""
        self._previous.reset()

    def desired(self, ctx: StepContext) -> np.ndarray:
        """Desired positions :math:`g_i(k)` of eq. (3.6); also evaluates Theorem 1's bound for :meth:`info`."""
        g = super().desired(ctx)
        prm = self.params
        n = ctx.state.n
        d = self._previous.distance(ctx, g)
        bound = math.inf
        if n >= 2:
            rows, cols = neighbourhood_edges(ctx, "avoidance", prm.R_avo, self._model)
            if rows.size:
                bound = float(np.min(theorem1_bound(n, prm.R_avo, prm.d_stop, prm.epsilon, d[rows], d[cols])))
        self._info.update({"sigma": prm.sigma, "lam": prm.lam, "theorem1_bound": bound, "lam_within_bound": bool(prm.lam < bound)})
        return g

    def control(self, ctx: StepContext, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""Nominal controls :math:`u_i = \sigma (g_i - p_i^c)` (3.5), zero heading rates."""
        u = self.params.sigma * (np.asarray(desired, dtype=float) - ctx.state.positions)
        return u, np.zeros(ctx.state.n)

    def info(self) -> dict[str, Any]:
        """As :meth:`Ch2Controller.info`, plus ``sigma``, ``lam``, ``theorem1_bound`` and ``lam_within_bound``."""
        return dict(self._info)
