r"""The thesis's searching algorithms (Section 2.2), faithfully, as baselines.

- :func:`search_min_distance`: Algorithm 1, the minimum distance searching
  algorithm (``optformation.separation.min_distance(..., method="search")``).
- :func:`search_tangent`: Algorithms 2-3, the tangent searching algorithm
  under one of the conditions 1-4.
- :func:`search_tangents`: the four tangents found by the search, in the form
  of :class:`optformation.tangency.Tangents` for side-by-side comparison
  with the exact :func:`optformation.tangency.tangents`.

Both searches walk the parameter angles of eq. (2.2),
:math:`x(\theta) = c + R(\phi)(a\cos\theta, b\sin\theta)`, over the 3x3
angle sets (2.3) :math:`\Theta = \{\theta - \delta, \theta, \theta + \delta\}`
from random start angles :math:`2\pi\,\mathrm{rand}(1)` (drawn from
:func:`optformation._validate.as_rng`, so a seed fixes the result).  The
exact replacements are :func:`optformation.separation.min_distance`
(``method="fast"``) and :func:`optformation.tangency.tangents`.

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Section 2.2.2
   (Algorithm 1) and Section 2.3.3 (Algorithms 2-3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validate import as_float, as_int, as_rng
from ..errors import ValidationError
from ..geometry import Ellipse
from ..separation import DistanceResult

__all__ = [
    "V1",
    "V2",
    "CONDITIONS",
    "TangentSearchResult",
    "search_min_distance",
    "search_tangent",
    "search_tangents",
    "check_condition",
]

#: :math:`V_1` of Section 2.2.3
V1 = ((0.0, -1.0), (1.0, 0.0))
#: :math:`V_2` of Section 2.2.3
V2 = ((0.0, 1.0), (-1.0, 0.0))
#: the matrices applied to the points of ``(E_i, E_j)`` in conditions 1-4 (text of Section 2.2.3)
CONDITIONS = {1: (V1, V1), 2: (V2, V2), 3: (V1, V2), 4: (V2, V1)}

#: order in which Algorithm 2 tries the nine lines (0-based indices into the
#: angle sets): the initial line first (lines 19-21), then lines 22-53
_TANGENT_ORDER = ((1, 1), (0, 0), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1), (2, 2))


def _check_pair(e1, e2):
    for name, e in (("e1", e1), ("e2", e2)):
        if not isinstance(e, Ellipse):
            raise ValidationError(name, e, "must be an Ellipse")


def _start_angles(seed, start) -> tuple[float, float]:
    """The two starting boundary angles: ``start`` if given, else drawn as
    ``2 pi rand(1)`` each (Algorithms 1-2, lines 2-3) from the seeded generator."""
    if start is None:
        rng = as_rng(seed)
        return 2.0 * math.pi * float(rng.random()), 2.0 * math.pi * float(rng.random())
    try:
        ti, tj = (as_float("start", s) for s in start)
    except TypeError:
        raise ValidationError("start", start, "must be a pair of angles") from None
    return ti, tj


def _params(e: Ellipse):
    x0, y0 = float(e.center[0]), float(e.center[1])
    return e.a, e.b, math.cos(e.heading), math.sin(e.heading), x0, y0


def _point(p, theta: float) -> tuple[float, float]:
    """Boundary point of eq. (2.2), as in lines 10-11 / 16-17 of the listings."""
    a, b, cp, sp, x0, y0 = p
    ct, st = math.cos(theta), math.sin(theta)
    return (a * ct * cp - b * st * sp + x0, a * ct * sp + b * st * cp + y0)


def _wrap(theta: float) -> float:
    return theta % (2.0 * math.pi)


# ---------------------------------------------------------------------------
# Algorithm 1
# ---------------------------------------------------------------------------

def search_min_distance(
    e1: Ellipse,
    e2: Ellipse,
    *,
    seed: Any = None,
    delta: float = 0.01,
    max_iter: int = 1_000_000,
    start: Any = None,
) -> DistanceResult:
    r"""Minimum distance by the thesis's searching algorithm (Algorithm 1, Section 2.2.2).

    From random start angles :math:`\theta_i, \theta_j` (lines 2-3), each
    iteration forms the angle sets (2.3)
    :math:`\Theta_i = \{\theta_i - \delta, \theta_i, \theta_i + \delta\}`,
    :math:`\Theta_j` likewise, the three boundary points (2.2) of each, and
    the nine distances :math:`value(n, m) = |x_1(n) - x_2(m)|` (lines 9-23).
    If the smallest belongs to :math:`\Theta_i(2), \Theta_j(2)` the search
    stops with :math:`d_{min} = value_{min}` (lines 25-26); otherwise the
    angles move to the minimising pair and the loop repeats (lines 28-29).

    Parameters
    ----------
    e1, e2 : Ellipse
        The agents :math:`E_i, E_j`.
    seed : int, numpy.random.Generator or None
        Source of the two random start angles :math:`2\pi\,\mathrm{rand}(1)`.
    delta : float
        The angle step :math:`\delta` in radians (default 0.01, Section 2.4).
    max_iter : int
        Safety bound on the number of iterations.
    start : (float, float), optional
        Start angles instead of random ones (for experiments).

    Returns
    -------
    DistanceResult
        ``method="search"``; ``distance`` is :math:`d_{min}`, ``point1``,
        ``point2`` the final boundary points; ``overlap`` is
        ``distance == 0`` (all the search can know); ``info`` has
        ``iterations``, ``start_angles``, ``final_angles`` (in
        :math:`[0, 2\pi)`), ``converged`` (False only when ``max_iter`` was
        reached) and ``delta``.

    Notes
    -----
    Every move strictly decreases the distance, so the loop terminates.
    Where several of the nine distances tie for the minimum, the initial pair
    wins (the search stops); otherwise the first in the order of the loops of
    lines 19-23 is taken.

    Where it fails:

    - *Local minima.* It is a local pattern search on
      :math:`D(\theta_i, \theta_j) = |x_i(\theta_i) - x_j(\theta_j)|`, a
      non-convex function on the torus.  For an elongated agent it has local
      minima that are not global: a point just outside the flat side of an
      ellipse with :math:`a > \sqrt 2\, b` lies inside its evolute, so the
      distance to it also has a local minimum at the far vertex.  E.g.
      :math:`E_i` with :math:`a = 10, b = 1` at the origin and a circle of
      radius 0.5 at :math:`(0, 2.5)`: the search started near the bottom
      vertex stops at distance 3 while the distance is 1 (see the tests).
    - *Step-size error.* It stops at a minimum of the grid
      :math:`\theta_0 + k\delta`, so the answer exceeds the true distance by
      a resolution error of order :math:`\delta^2` (more along the shallow
      valley of nearly touching pairs), and its closest points are off by
      order :math:`\delta\max(a, b)`.
    - *Overlap.* Only boundary points are compared, so for nested ellipses it
      returns the (positive) gap between the boundaries, and for crossing
      ones a small positive number near a crossing point, instead of 0.

    Thesis note: line 4 of Algorithm 1 prints :math:`\delta = 1.8/\pi`
    (0.573 rad, about 33 degrees), whereas Section 2.4 states that
    :math:`\delta` is 0.01 in the minimum distance and tangent searching
    algorithms; 0.01 is the default and the parameter is exposed.
    """
    _check_pair(e1, e2)
    delta = as_float("delta", delta, positive=True, high=math.pi)
    max_iter = as_int("max_iter", max_iter, low=1)
    ti, tj = start_angles = _start_angles(seed, start)
    p1, p2 = _params(e1), _params(e2)
    converged = False
    iterations = 0
    for iterations in range(1, max_iter + 1):
        Ti = (ti - delta, ti, ti + delta)
        Tj = (tj - delta, tj, tj + delta)
        X1 = [_point(p1, t) for t in Ti]
        X2 = [_point(p2, t) for t in Tj]
        value = [[math.hypot(X1[n][0] - X2[m][0], X1[n][1] - X2[m][1]) for m in range(3)] for n in range(3)]
        vmin = min(min(row) for row in value)
        if value[1][1] <= vmin:
            converged = True
            break
        n, m = next((n, m) for n in range(3) for m in range(3) if value[n][m] == vmin)
        ti, tj = Ti[n], Tj[m]
    x1 = _point(p1, ti)
    x2 = _point(p2, tj)
    d = math.hypot(x1[0] - x2[0], x1[1] - x2[1])
    info = {
        "iterations": iterations,
        "start_angles": start_angles,
        "final_angles": (_wrap(ti), _wrap(tj)),
        "converged": converged,
        "delta": delta,
    }
    return DistanceResult(d, np.array(x1), np.array(x2), bool(d <= 0.0), "search", info)


# ---------------------------------------------------------------------------
# Algorithms 2-3
# ---------------------------------------------------------------------------

def _row_times(d, M):
    """Row vector ``d`` times the 2x2 matrix ``M``."""
    return (d[0] * M[0][0] + d[1] * M[1][0], d[0] * M[0][1] + d[1] * M[1][1])


def check_condition(p_itan, p_jtan, points_i, points_j, condition: int) -> bool:
    r"""The check of Algorithm 3 (``check01``) for one of the conditions 1-4.

    With :math:`d = p_{itan} - p_{jtan}` and the matrices
    :math:`(M_i, M_j)` of the condition (:data:`CONDITIONS`), the values

    .. math::

        value_1(n) = d\, M_i\, (x_1(n) - p_{jtan})^\top,\qquad
        value_2(n) = d\, M_j\, (x_2(n) - p_{jtan})^\top

    are formed for the sample points ``points_i`` on :math:`E_i` and
    ``points_j`` on :math:`E_j`, and the check holds when none of them is
    negative (line 7: ``(sum value_1 < 0 == 0) and (sum value_2 < 0 == 0)``).
    :math:`d\,V_2\,v^\top = d \times v` (the 2-D cross product), so
    :math:`V_2` asks for the points to lie to the left of the direction
    :math:`p_{jtan} \to p_{itan}` and :math:`V_1` to its right.
    """
    Mi, Mj = CONDITIONS[condition]
    d = (p_itan[0] - p_jtan[0], p_itan[1] - p_jtan[1])
    ri = _row_times(d, Mi)
    rj = _row_times(d, Mj)
    for x in points_i:
        if ri[0] * (x[0] - p_jtan[0]) + ri[1] * (x[1] - p_jtan[1]) < 0:
            return False
    for x in points_j:
        if rj[0] * (x[0] - p_jtan[0]) + rj[1] * (x[1] - p_jtan[1]) < 0:
            return False
    return True


@dataclass(frozen=True)
class TangentSearchResult:
    """Result of :func:`search_tangent`.

    Attributes
    ----------
    point1, point2 : ndarray, shape (2,)
        The tangent points :math:`p_{itan}` on ``e1`` and :math:`p_{jtan}` on ``e2``.
    condition : int
        The condition (1-4) searched for.
    converged : bool
        True when the initial line satisfied the check (lines 19-21).
    iterations : int
        Number of passes through the listing (calls of ``tangent``).
    reason : str
        ``"tangent"`` (converged), ``"stalled"`` (no line of the 3x3 set
        satisfied the check) or ``"max_iter"``.
    start_angles, final_angles : tuple of float
        Parameter angles (2.2) at the start and at the end (in :math:`[0, 2\\pi)`).
    delta : float
    """

    point1: np.ndarray
    point2: np.ndarray
    condition: int
    converged: bool
    iterations: int
    reason: str
    start_angles: tuple
    final_angles: tuple
    delta: float
    info: dict = field(default_factory=dict, compare=False)

    @property
    def direction(self) -> np.ndarray:
        """Unit vector from ``point1`` to ``point2``."""
        d = self.point2 - self.point1
        return d / math.hypot(d[0], d[1])


def search_tangent(
    e1: Ellipse,
    e2: Ellipse,
    condition: int,
    *,
    seed: Any = None,
    delta: float = 0.01,
    max_iter: int = 10_000,
    start: Any = None,
) -> TangentSearchResult:
    r"""One common tangent by the thesis's searching algorithm (Algorithms 2-3, Section 2.2.3).

    From random start angles (lines 1-2), each pass (the function
    ``tangent`` of line 4) forms the angle sets
    :math:`\Theta_{in}, \Theta_{jn}` and their boundary points
    :math:`x_1(1..3)`, :math:`x_2(1..3)` (lines 5-18) and checks the nine
    lines between them against the condition with :func:`check_condition`,
    always against the sample points of the current sets: first the initial
    line :math:`(x_1(2), x_2(2))` -- if it satisfies the check, it is the
    tangent (lines 19-21) -- then, in the order of lines 22-53, the other
    eight; the first that satisfies the check gives the angles of the next
    pass.

    Parameters
    ----------
    e1, e2 : Ellipse
        :math:`E_i` and :math:`E_j`.
    condition : {1, 2, 3, 4}
        Which tangent (see Notes).
    seed : int, numpy.random.Generator or None
        Source of the random start angles.
    delta : float
        Angle step (default 0.01, Section 2.4; Algorithm 2 line 3 prints
        :math:`1.8/\pi`).
    max_iter : int
        Bound on the number of passes.
    start : (float, float), optional
        Start angles instead of random ones.

    Returns
    -------
    TangentSearchResult

    Notes
    -----
    With :math:`u` the direction from the tangent point on :math:`E_i` to the
    one on :math:`E_j`, the four conditions select (verified in the tests
    against :func:`optformation.tangency.tangents`):

    ========= ============= ============================ =======================
    condition matrices       sides, walking along u       ``tangents(e1, e2)``
    ========= ============= ============================ =======================
    1         V1, V1        both agents on the left      ``outer[1]``
    2         V2, V2        both agents on the right     ``outer[0]``
    3         V1, V2        E_i on the left, E_j right   ``inner[1]`` (l3)
    4         V2, V1        E_i on the right, E_j left   ``inner[0]`` (l2)
    ========= ============= ============================ =======================

    The check only looks at the three sample points of each angle set, so a
    line passes when its second crossing with each ellipse lies within about
    :math:`\delta` of the tangent point: the result is a tangent to the
    resolution of the grid (points off by order :math:`\delta\max(a, b)`).

    Thesis note: the text states each condition as "for any
    :math:`s_1, s_2 \in S`, :math:`s_1 s_2 \ge 0`" (all values of one sign),
    under which conditions 1 and 2 coincide, and so do 3 and 4 (swapping
    :math:`V_1` and :math:`V_2` only flips every sign).  Algorithm 3 instead
    requires that no value be negative.  We read every condition as
    Algorithm 3 does, with the matrices of the text (condition 1:
    :math:`V_1, V_1`; 2: :math:`V_2, V_2`; 3: :math:`V_1, V_2`; 4:
    :math:`V_2, V_1`); this is the reading under which the four conditions
    pick the four distinct tangents.  Algorithm 3, "checking condition 1",
    prints :math:`V_2 = [[0, 1], [-1, 0]]` where the text of condition 1 has
    :math:`V_1`; with the no-negative reading that matrix would make
    condition 1 identical to condition 2, so the text's :math:`V_1` is used
    (the listing's check is :func:`check_condition` with ``condition=2``).
    The text also writes :math:`x_{jtan}` for :math:`p_{jtan}` in
    conditions 1 and 2 (a typo).

    Thesis note: the chain of lines 19-53 has no final ``else``: when none of
    the nine lines satisfies the check the listing is silent (the recursion
    returns without assigning :math:`p_{itan}, p_{jtan}`).  We stop there and
    return the current points with ``converged=False`` and
    ``reason="stalled"``.  For disjoint agents we have not met this case
    (from random starts some candidate line always passed); it happens when
    the tangent sought does not exist, e.g. inner tangents of overlapping
    agents, for which the search otherwise cycles until ``max_iter``
    (``reason="max_iter"``).
    """
    _check_pair(e1, e2)
    condition = as_int("condition", condition, low=1, high=4)
    delta = as_float("delta", delta, positive=True, high=math.pi)
    max_iter = as_int("max_iter", max_iter, low=1)
    ti, tj = start_angles = _start_angles(seed, start)
    p1, p2 = _params(e1), _params(e2)
    reason = "max_iter"
    iterations = 0
    for iterations in range(1, max_iter + 1):
        Ti = (ti - delta, ti, ti + delta)
        Tj = (tj - delta, tj, tj + delta)
        X1 = [_point(p1, t) for t in Ti]
        X2 = [_point(p2, t) for t in Tj]
        chosen = None
        for n, m in _TANGENT_ORDER:
            if check_condition(X1[n], X2[m], X1, X2, condition):
                chosen = (n, m)
                break
        if chosen is None:
            reason = "stalled"
            break
        if chosen == (1, 1):
            reason = "tangent"
            break
        ti, tj = Ti[chosen[0]], Tj[chosen[1]]
    x1, x2 = _point(p1, ti), _point(p2, tj)
    return TangentSearchResult(
        np.array(x1),
        np.array(x2),
        condition,
        reason == "tangent",
        iterations,
        reason,
        start_angles,
        (_wrap(ti), _wrap(tj)),
        delta,
    )


def _searched_line(res: TangentSearchResult, kind: str, turn: float):
    """A :class:`~optformation.tangency.TangentLine` through the two searched points.

    The normal follows the convention of :mod:`optformation.tangency`:
    :math:`n = R(\\mathrm{turn})\\,u` with ``turn`` = +pi/2 for ``inner[0]`` and
    ``outer[0]``, -pi/2 for ``inner[1]`` and ``outer[1]``.
    """
    from ..tangency import TangentLine

    u = res.direction
    if turn > 0:
        n = np.array([-u[1], u[0]])
    else:
        n = np.array([u[1], -u[0]])
    off = 0.5 * float(n @ res.point1 + n @ res.point2)
    return TangentLine(res.point1.copy(), res.point2.copy(), n, off, kind)


def search_tangents(
    e1: Ellipse,
    e2: Ellipse,
    *,
    seed: Any = None,
    delta: float = 0.01,
    max_iter: int = 10_000,
):
    r"""The four common tangents found by the thesis's search (Algorithms 2-3, conditions 1-4).

    Runs :func:`search_tangent` for the four conditions with one random
    stream (``seed``) and assembles the lines in the layout of
    :func:`optformation.tangency.tangents`: ``inner = (condition 4,
    condition 3)`` (:math:`l_2, l_3`), ``outer = (condition 2, condition 1)``.
    The collision angle :math:`\psi` (2.23) and the midline (2.25) are
    computed from the searched inner tangent points exactly as the thesis
    does.

    Returns
    -------
    optformation.tangency.Tangents
        With ``info = {"method": "search", "results": {condition:
        TangentSearchResult}, "converged": bool}``.  Lines of searches that
        did not converge are still returned (``converged`` False).
    """
    from ..tangency import Tangents

    _check_pair(e1, e2)
    rng = as_rng(seed)
    results = {c: search_tangent(e1, e2, c, seed=rng, delta=delta, max_iter=max_iter) for c in (1, 2, 3, 4)}
    inner = (_searched_line(results[4], "inner", +1), _searched_line(results[3], "inner", -1))
    outer = (_searched_line(results[2], "outer", +1), _searched_line(results[1], "outer", -1))
    u2, u3 = inner[0].direction, inner[1].direction
    psi = math.acos(max(-1.0, min(1.0, float(u2 @ u3))))  # (2.23)
    midline = u2 + u3  # (2.25)
    info = {"method": "search", "results": results, "converged": all(r.converged for r in results.values())}
    return Tangents(inner, outer, psi, midline, info)
