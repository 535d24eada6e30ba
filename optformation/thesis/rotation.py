r"""The thesis's self-centre-based rotation (Section 2.3.5), faithfully, as a baseline.

For each agent :math:`E_i` and the agent :math:`E_j` closest to it
(smallest minimum distance),

(i) :math:`\phi_i' = \phi_i + \gamma`, :math:`\phi_i'' = \phi_i - \gamma`
    (:math:`\gamma = 1^\circ` in the thesis);
(ii) the minimum distances :math:`d_{ij}^{min}`, :math:`d_{ij}'^{min}`,
     :math:`d_{ij}''^{min}` between :math:`E_j` and :math:`E_i` with the
     headings :math:`\phi_i`, :math:`\phi_i'`, :math:`\phi_i''` are computed;
(iii) the heading with the largest of the three becomes the new heading.

The heading rate is :math:`u_{\phi_i} = (\phi_i^{new} - \phi_i)/\Delta t`.
All :math:`3N` distances are computed in one batched call of the exact kernel
(:func:`optformation.separation.distances`) when ``params.distance`` is
``"fast"``, by the convex program when it is ``"qp"``, or by the thesis's
search (Algorithm 1,
:func:`optformation.thesis.search.search_min_distance`) when it is
``"search"``.

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Section 2.3.5
   (self-centre-based rotation; also used in Chapter 3).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..control.base import RotationStep, StepContext
from ..errors import ValidationError
from ..geometry import EllipseArray
from ..params import Ch2Params, Ch3Params
from ..proximity import ProximityCache, exact_pair_distances
from ..separation import _arrays_distances
from .avoidance import _first_per_group

__all__ = ["SelfCentreRotation", "nearest_agents"]


def nearest_agents(ellipses: EllipseArray) -> tuple[np.ndarray, np.ndarray]:
    """For each ellipse, the index of the closest other one and the exact distance.

    :meth:`optformation.proximity.ProximityCache.nearest` (exact, k-d tree
    culling; ties go to the lower index).

    Returns
    -------
    nearest : ndarray of int, shape (N,)
        -1 when there is no other agent.
    distance : ndarray, shape (N,)
        ``inf`` when there is no other agent.
    """
    d, idx = ProximityCache(ellipses).nearest()
    return np.array(idx, dtype=np.int64), np.array(d, dtype=float)


class SelfCentreRotation(RotationStep):
    r"""Self-centre-based rotation of Section 2.3.5 (also used in Chapter 3).

    Parameters
    ----------
    params : Ch2Params or Ch3Params, optional
        Uses ``gamma`` (radians; the thesis's :math:`1^\circ`), ``rotation``
        (``False`` turns the step off: zero heading rates), ``distance``
        and, for the search, ``delta`` (Ch2Params; Ch3Params has none, the
        search's default is used).

    Notes
    -----
    The rotation is evaluated at the positions the agents reach in this
    step, :math:`p_i^c + \Delta t\,u_i` (Algorithm 6 rotates after the
    positions are updated, line 25), with the other agents' current
    headings; the nearest agent is the one at the smallest exact minimum
    distance there (:func:`nearest_agents`).

    Thesis note: step (iii) does not say what happens on ties; the current
    heading is kept unless a rotated one is strictly farther, then
    :math:`+\gamma` before :math:`-\gamma`.  A circle (:math:`a_i = b_i`)
    never turns: its three headings give the same set and the same distance,
    so no distance is computed for it (computed, the three exact distances
    differ by round-off, up to about 1e-14, and the strict comparison would
    turn circles at random; with the search, by its sampling error).

    Thesis note: the rotation is applied every iteration against the nearest
    agent, however far (the thesis attributes the larger heading changes of
    Example 1 to its larger number of rounds, Section 2.4); the heading
    settles where neither :math:`\pm\gamma` increases the distance.

    :meth:`info` gives ``nearest`` (per agent that can turn; -1 for
    circles and when there is no other agent), ``rotated`` (-1, 0, +1 per
    agent) and ``n_rotated``.

    Cost per step: the nearest agents at the moved positions of the
    :math:`N_e` agents that are not circles (:meth:`moved_nearest`, from the
    step's proximity cache) and one batched distance call for their
    :math:`3N_e` candidate headings; nothing for circles.
    """

    name = "thesis-rotation"

    #: agents not settled by the proximity cache that are compared with every other agent (more: a fresh search)
    BRUTE_AGENTS = 4

    def __init__(self, params: Ch2Params | Ch3Params | None = None):
        if params is None:
            params = Ch2Params()
        if not isinstance(params, (Ch2Params, Ch3Params)):
            raise ValidationError("params", params, "must be a Ch2Params or a Ch3Params")
        self.params = params
        self._info: dict[str, Any] = {}

    def __repr__(self) -> str:
        return f"SelfCentreRotation({self.params!r})"

    def reset(self, state, rng) -> None:
        self._info = {}

    def info(self) -> dict[str, Any]:
        return dict(self._info)

    def candidate_distances(self, ellipses: EllipseArray, nearest: np.ndarray, rng=None) -> np.ndarray:
        r"""Distances ``(N, 3)`` from :math:`E_i` with headings :math:`\phi_i, \phi_i + \gamma, \phi_i - \gamma` to its nearest agent.

        Rows of agents without a nearest agent are NaN.
        """
        n = len(ellipses)
        out = np.full((n, 3), np.nan)
        has = np.nonzero(nearest >= 0)[0]
        if has.size == 0:
            return out
        g = self.params.gamma
        offsets = np.array([0.0, g, -g])
        m = has.size
        I = np.tile(has, 3)
        J = np.tile(nearest[has], 3)
        heads = ellipses.headings[I] + np.repeat(offsets, m)
        if self.params.distance in ("search", "qp"):
            A = EllipseArray(ellipses.centers[I], ellipses.a[I], ellipses.b[I], heads)
            B = ellipses[J]
            if self.params.distance == "search":
                from .search import search_min_distance

                delta = getattr(self.params, "delta", Ch2Params().delta)
                d = np.array([search_min_distance(A[k], B[k], seed=rng, delta=delta).distance for k in range(3 * m)])
            else:
                from ..separation import min_distance

                d = np.array([min_distance(A[k], B[k], method="qp").distance for k in range(3 * m)])
        else:
            # the exact kernel, on the pairs' arrays (what distances(A, B) computes, without building A and B)
            c, a, b = ellipses.centers, ellipses.a, ellipses.b
            d = _arrays_distances(c[I], a[I], b[I], heads, c[J], a[J], b[J], ellipses.headings[J])[0]
        out[has] = d.reshape(3, m).T
        return out

    def moved_nearest(self, ctx: StepContext, moved: EllipseArray, u: np.ndarray, agents: np.ndarray) -> np.ndarray:
        r"""The nearest agent of each of ``agents`` (bool mask) at the moved positions, -1 for the others.

        Exactly :func:`nearest_agents` of ``moved`` for those agents (the same
        exact distances, ties to the lower index), found from the step's
        proximity cache: with :math:`s_i = \Delta t\,|u_i|`, the moved
        distance of a pair is within :math:`s_i + s_j` of its current one, and
        every pair with current distance :math:`\le R` (:math:`R =
        \max(R_{sen}, R_{avo})`) is known
        (:meth:`~optformation.proximity.ProximityCache.query`).  Agent
        :math:`i` is settled when the smallest upper bound :math:`B_i` over
        its known pairs is below :math:`R - s_i - \max_j s_j`, the lower bound
        of every pair beyond :math:`R`; then only its known pairs with lower
        bound :math:`\le B_i` are evaluated at the moved positions
        (:func:`optformation.proximity.exact_pair_distances`).  Up to
        :attr:`BRUTE_AGENTS` other agents are compared with every agent; more
        of them, or a step without a proximity cache, go through
        :func:`nearest_agents`.
        """
        n = ctx.state.n
        out = np.full(n, -1, dtype=np.int64)
        if not np.any(agents):
            return out
        prox = ctx.cache.get("proximity")
        settled = np.zeros(n, dtype=bool)
        R = max(float(self.params.R_sen), float(self.params.R_avo))
        sp = ctx.dt * np.hypot(u[:, 0], u[:, 1])
        if prox is not None and hasattr(prox, "query") and 2.0 * float(sp.max()) < 0.5 * R:  # else hardly any can settle
            w = prox.query(R)
            i = np.concatenate([w.i, w.j]).astype(np.int64)
            j = np.concatenate([w.j, w.i]).astype(np.int64)
            d = np.concatenate([w.distance, w.distance])
            mine = agents[i]
            i, j, d = i[mine], j[mine], d[mine]
            slack = sp[i] + sp[j]
            tol = 1e-9 * (1.0 + np.abs(d) + slack)  # round-off of the distances and of the moved centres
            upper = np.full(n, np.inf)
            np.minimum.at(upper, i, d + slack + tol)
            beyond = R - sp - sp.max() - 1e-9 * (1.0 + R + 2.0 * sp.max())
            settled = agents & (upper < beyond)
            cand = settled[i] & (d - slack - tol <= upper[i])
            i, j = i[cand], j[cand]
            if i.size:
                lo, hi = np.minimum(i, j), np.maximum(i, j)
                key, inv = np.unique(lo * n + hi, return_inverse=True)
                dd = exact_pair_distances(moved.centers, moved.a, moved.b, moved.headings, key // n, key % n).distance[inv]
                first = _first_per_group(i, dd, j)  # per agent: smallest distance, then lowest index
                out[i[first]] = j[first]
        rest = np.flatnonzero(agents & ~settled)
        if rest.size and rest.size <= self.BRUTE_AGENTS:
            # a few agents (isolated ones, say): every other agent at the moved positions
            i = np.repeat(rest, n - 1)
            j = (i + 1 + np.tile(np.arange(n - 1), rest.size)) % n
            lo, hi = np.minimum(i, j), np.maximum(i, j)
            dd = exact_pair_distances(moved.centers, moved.a, moved.b, moved.headings, lo, hi).distance
            first = _first_per_group(i, dd, j)
            out[i[first]] = j[first]
        elif rest.size:
            nearest, _ = nearest_agents(moved)
            out[rest] = nearest[rest]
        return out

    def apply(self, ctx: StepContext, u: np.ndarray, u_phi: np.ndarray) -> np.ndarray:
        """Heading rates ``(N,)``: the chosen offset (0, +gamma or -gamma) over ``dt``."""
        n = ctx.state.n
        s = ctx.state
        # a circle's rotated copies are the same set: it keeps its heading (no distances computed)
        turns = np.asarray(s.a) != np.asarray(s.b)
        if not self.params.rotation or n < 2 or not np.any(turns):
            self._info = {"nearest": np.full(n, -1, dtype=np.int64), "rotated": np.zeros(n, dtype=np.int64), "n_rotated": 0}
            return np.zeros(n)
        u = np.asarray(u, dtype=float)
        moved = EllipseArray(s.positions + ctx.dt * u, s.a, s.b, s.headings)
        nearest = self.moved_nearest(ctx, moved, u, turns)
        turns &= nearest >= 0
        D = self.candidate_distances(moved, np.where(turns, nearest, -1), ctx.rng)
        choice = np.zeros(n, dtype=np.int64)
        ok = turns
        Dk = D[ok]
        c = np.zeros(Dk.shape[0], dtype=np.int64)
        plus = Dk[:, 1] > Dk[:, 0]
        c[plus] = 1
        minus = (Dk[:, 2] > Dk[:, 0]) & (Dk[:, 2] > Dk[:, 1])
        c[minus] = 2
        choice[ok] = c
        sign = np.array([0, 1, -1])[choice]
        self._info = {"nearest": nearest, "rotated": sign, "n_rotated": int(np.count_nonzero(sign))}
        return sign * self.params.gamma / ctx.dt
