r"""The two-stage reconfiguration of thesis Chapter 5, faithfully, as baselines.

Three pieces, in the order of the chapter:

:func:`algorithm10`
    Section 5.2 / Algorithm 10 for dot agents: for every predefined formation
    :math:`F^s`, the random mapping of Section 5.2 (eqs. 5.6-5.12,
    :class:`optformation.thesis.mappers.Ch5RandomMapper`, with
    :math:`\kappa` and :math:`\eta`) from the current positions :math:`P`,
    then the special formation of eq. (5.13),

    .. math::

        p_j(a) = \sum_{s=1}^{q} q^s f^s_{m^s_{op}(j)} .

:func:`theorem3`
    Section 5.3 / Theorem 3 for circular agents: the distances (5.14), the
    reference distances :math:`d^f_{jl} = r_j + r_l + \varepsilon` (5.15), the
    overlap test (5.16), the one-side move (5.18)-(5.31) and the surrounding
    move (5.32)-(5.37), iterated as Remark 7 says ("until the system reaches
    non-overlapping state").

:func:`theorem4`
    Section 5.4 / Theorem 4 for elliptical agents: the intersection points of
    (5.40) (:func:`ellipse_intersections`), the containing and inscribed
    cases (5.46)-(5.49), the chord-based overlap distance (5.52)-(5.53), the
    one-side move (5.44)-(5.56) and the surrounding move (5.57)-(5.61),
    iterated until no two ellipses overlap (Remark 8).

:func:`two_stage_reconfiguration` chains Algorithm 10 with Theorem 3 (all
agents circles) or Theorem 4 (any ellipse), and
:func:`special_formation_thesis` is that chain as the special-formation
solver registered as ``"thesis"`` in :mod:`optformation.registry` (the
signature of every such solver, see :mod:`optformation.reconfiguration`):
what ``special_formation(..., method="thesis")`` runs.  Its parameters and
their defaults are :class:`optformation.params.SpecialThesisParams` (the
thesis's Section 5.5 values), the one source of the defaults of every
function here.

Both anti-overlap loops sweep over the agents in index order and apply each
agent's move at once (Gauss-Seidel), so that agent :math:`j+1` sees the move
of agent :math:`j`; one sweep is one iteration.  They stop when no pair
overlaps, or after ``max_iter`` sweeps with ``converged=False``,
``status="max_iter"`` and the overlapping pairs listed in the result (a clear
report, never an exception: the heuristic's failure is a result to compare).

Thesis notes (the readings chosen where the text is ambiguous; each is
repeated in the docstring it concerns):

- *Order of the moves.*  The text computes every move "based on
  :math:`P(a)`" but must iterate (Remarks 7-8).  One iteration here is a
  sweep over :math:`j = 1..N` in which agent :math:`j`'s overlap set is
  computed from the current positions and its move is applied at once.
- *One side.*  Conditions (2)-(3) say "if any :math:`s_1, s_2 \in S_1`,
  :math:`s_1 s_2 > 0`"; the proof says "all agents that overlapped with
  :math:`E_j` are on one side of :math:`E_j`".  One side along x therefore
  means that all :math:`x_l - x_j` have the same strict sign (so a single
  overlapping agent is always "on one side").  When the overlap set is on
  one side along both axes the text does not say which move applies; the
  axis with the larger maximal projected overlap is used (the move along the
  other axis can be arbitrarily small and then never resolves the overlap).
  Any other sign pattern (mixed signs on both axes, or zero differences) is
  the surrounding case.
- *Signs of (5.24)-(5.30).*  :math:`\theta_{jl}` is the polar angle of
  :math:`p_l(a) - p_j(a)`; the x-move :math:`-\mu(d^f_{jl} - d^c_{jl})\cos
  \theta_{jl}` then points away from the overlapping agents on both sides,
  which is what (5.25)-(5.26) and the unit vectors :math:`e_{jl} = [\mp 1,
  0]` say; likewise the y-move with :math:`\sin\theta_{jl}` (5.28)-(5.29).
- *d^c versus d in (5.24)-(5.25).*  The :math:`d_{jl}` there is
  :math:`d^c_{jl}` of (5.14) (the only distance defined in Section 5.3).
- *cos in the second line of (5.30).*  The theorem statement and
  (5.27)-(5.29) have :math:`\sin\theta_{jl}` for the move along y; the
  :math:`\cos` of (5.30) is a typo (it would move along y by the projection
  onto x).
- *Termination of Theorem 3.*  The one-side move removes only a fraction
  :math:`\mu < 1` of the projected overlap, so on its own it reduces an
  overlap geometrically and never removes it exactly; the loop stops when
  every :math:`\tilde d_{jl} = d^f_{jl} - d^c_{jl} \le` ``tol`` (default
  1e-9).
- *(5.40).*  The intersection points of two ellipses are computed exactly:
  substituting the boundary (5.39) of :math:`E_j` into the quadratic form of
  :math:`E_l` gives a trigonometric polynomial of degree 2 in
  :math:`\vartheta`, i.e. a quartic in :math:`z = e^{i\vartheta}` whose
  roots on the unit circle are the intersection parameters (numpy's
  companion-matrix roots, polished by Newton's method).  Which of the four
  cases (1)-(2)/(5.46)-(5.48) holds is decided by the exact
  :func:`optformation.separation.relation` instead of sign checks of the
  quadratic form "for all points".
- *Which formula for which case.*  The text names three situations for
  :math:`d_{jl}` but gives two formulas: the containing and inscribed
  situations, and the first one ("more than two real solutions", crossing
  ellipses whose overlap is large), use (5.49) :math:`d_{jl} = \max(a_j,
  a_l)` with the direction (5.50) of the centres; two intersection points,
  or one point of external tangency (5.51), use the chord (5.52)-(5.53).
  ":math:`a_j`, the long axis" is read as the semi-major axis
  :math:`\max(a_j, b_j)` (the thesis always has :math:`a \ge b` in Example 3).
- *The chord distance (5.52).*  The two tangent lines parallel to the chord
  that "have shortest distance" are the tangent of :math:`E_j` on the side of
  :math:`E_l` and the tangent of :math:`E_l` on the side of :math:`E_j`;
  their distance is computed with support functions, :math:`d_{jl} =
  h_j(n) + h_l(-n)` for the unit chord normal :math:`n` (from :math:`E_j`
  towards :math:`E_l`), which equals :math:`|b_1 - b_2|/\sqrt{m_{jl}^2 + 1}`
  and needs no slope (vertical chords).  With one (tangency) point the chord
  is the common tangent.
- *(5.44), (5.55) and (5.58)-(5.61).*  ":math:`\mu|\lambda_j| e_{jl} +
  \varepsilon`" adds a scalar to a vector; it is read as the move of length
  :math:`\mu|\lambda_j| + \varepsilon` along :math:`e_{jl}` (the unit vector
  the text defines, :math:`[-1, 0]` when all overlapping agents are on the
  right, ...), which also fixes the sign of (5.55) for agents on the left.
  The surrounding move uses the theorem's final formula (5.61),
  :math:`(d_{jl} + \varepsilon) e_{jl}` (without the :math:`\mu` of (5.58)),
  with the chord normal (5.60) oriented from :math:`E_j` towards
  :math:`E_l` (arctan alone fixes it only up to sign).
- *Coincident centres.*  :math:`\theta_{jl}` is undefined; the direction
  :math:`+x` is used.
- *":math:`r \ll n`".*  Concerns the random mapping of Section 5.2 and
  lives with :class:`~optformation.thesis.mappers.Ch5RandomMapper`.
- *Probabilities per agent.*  (5.13) writes :math:`q^i_j`, "the probability
  of agent :math:`E_j` to move to :math:`F^i`"; it equals :math:`q^i` for
  every agent (every agent takes part in every formation).
- *The clearance of the answer.*  Theorem 3 keeps circles
  :math:`\varepsilon` apart (up to its stopping tolerance 1e-9); Theorem 4
  only separates the ellipses (its :math:`\varepsilon` is a moving length),
  so the returned smallest distance can be far below :math:`\varepsilon`.
  :func:`special_formation_thesis` says so in ``clearance_met`` and
  ``warnings`` instead of leaving it to the reader.

References
----------
.. [1] The thesis this package is built from, Chapter 5: Section 5.2
   (Algorithm 10, eqs. 5.6-5.13), Section 5.3 (Theorem 3, Remark 7, eqs.
   5.14-5.37), Section 5.4 (Theorem 4, Remark 8, eqs. 5.38-5.61), Section 5.5
   (the examples and the values of :math:`\kappa, \eta, \mu,
   \varepsilon`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .._validate import as_array, as_float, as_int, as_points, as_rng
from ..errors import ValidationError
from ..geometry import Ellipse, EllipseArray
from ..params import MAPPINGS_LIMIT, THESIS_MAX_ITER_LIMIT, SpecialThesisParams
from ..proximity import candidate_pairs
from ..reconfiguration import (
    OBJECTIVES,
    SpecialFormationResult,
    agent_shapes,
    check_scene,
    check_scene_of,
    clearance_verdict,
    cost_table,
    evaluate,
    formation_data,
    min_clearance,
    resolve_params,
    special_positions,
)
from ..separation import distances, relation

#: the thesis's values (Section 5.5): one source, :class:`optformation.params.SpecialThesisParams`
_TH = SpecialThesisParams()
#: Theorem 3 stops when every overlap is at most this (its circles are then ``epsilon - THEOREM3_TOL`` apart)
THEOREM3_TOL = 1e-9

__all__ = [
    "Move",
    "AntiOverlapResult",
    "Algorithm10Result",
    "TwoStageResult",
    "PairOverlap",
    "algorithm10",
    "special_positions",
    "circle_overlaps",
    "theorem3_move",
    "theorem3",
    "ellipse_intersections",
    "ellipse_pair_overlap",
    "theorem4_move",
    "theorem4",
    "two_stage_reconfiguration",
    "special_formation_thesis",
    "THEOREM3_TOL",
]


# ---------------------------------------------------------------------------
# result types
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Move:
    """One anti-overlap move of Theorem 3 or 4 for agent ``agent`` (the :math:`E_j`).

    Attributes
    ----------
    agent : int
        The agent :math:`j` whose overlap set was treated (0-based).
    case : str
        ``"none"`` (condition (1): no overlap), ``"one-side-x"``,
        ``"one-side-y"`` (condition (2)/(3): :math:`E_j` moves) or
        ``"surrounding"`` (condition (3)/(4): the others move).
    overlap_set : tuple of int
        The overlapping agents :math:`E^j` (eq. 5.17 / 5.41).
    partner : int or None
        For one-side moves, the :math:`E_l` of the maximal projected overlap.
    displacement : ndarray, shape (N, 2)
        The displacement applied to every agent by this move.
    """

    agent: int
    case: str
    overlap_set: tuple
    partner: int | None
    displacement: np.ndarray
    details: dict = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class AntiOverlapResult:
    """Result of the iterated Theorem 3 or Theorem 4.

    Attributes
    ----------
    positions : ndarray (N, 2)
        :math:`P(c)` or :math:`P(e)`.
    converged : bool
        No pair overlaps (Theorem 3: every :math:`\\tilde d_{jl} \\le` tol;
        Theorem 4: every exact distance > 0).
    status : str
        ``"converged"`` or ``"max_iter"``.
    iterations : int
        Sweeps performed.
    n_moves : int
        Moves that displaced an agent.
    history : tuple of int
        Overlapping pairs at the start of each sweep (and at the end).
    overlapping_pairs : tuple of (int, int)
        The pairs still overlapping (empty when converged).
    message : str
        A one-line report.
    """

    positions: np.ndarray
    converged: bool
    status: str
    iterations: int
    n_moves: int
    history: tuple
    overlapping_pairs: tuple
    message: str


@dataclass(frozen=True)
class Algorithm10Result:
    """Special formation of dot agents (Algorithm 10).

    Attributes
    ----------
    positions : ndarray (N, 2)
        :math:`P(a)` of eq. (5.13).
    mappings : tuple of ndarray
        The random mapping's :math:`m^s_{op}` per formation (``perm[i]`` = slot of agent i).
    costs : ndarray (q,)
        :math:`L^s_{op}`, the sum of distances (5.9) from :math:`P` under each mapping.
    info : dict
        Per-formation mapper statistics.
    """

    positions: np.ndarray
    mappings: tuple
    costs: np.ndarray
    info: dict = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class TwoStageResult:
    """Algorithm 10 followed by Theorem 3 or 4 (:func:`two_stage_reconfiguration`)."""

    positions: np.ndarray
    stage1: Algorithm10Result
    stage2: AntiOverlapResult | None
    theorem: str  # "none" (points), "theorem3", "theorem4"

    @property
    def converged(self) -> bool:
        return self.stage2 is None or self.stage2.converged


# ---------------------------------------------------------------------------
# Algorithm 10 (Section 5.2)
# ---------------------------------------------------------------------------

def _ch5_mapper(kappa: int, eta: int, r_min: int | None):
    """The Section 5.2 random mapper of :mod:`optformation.thesis.mappers`."""
    from .mappers import Ch5RandomMapper

    return Ch5RandomMapper(eta=eta, kappa=kappa, r_min=r_min)


def algorithm10(
    positions: Any,
    formations: Sequence[Any],
    probabilities: Any,
    *,
    kappa: int = _TH.kappa,
    eta: int = _TH.eta,
    seed: Any = 0,
    max_iter: int = _TH.max_iter,
    r_min: int | None = None,
) -> Algorithm10Result:
    r"""Algorithm 10: the special formation :math:`P(a)` of dot agents.

    For each formation :math:`F^s` the random mapping of Section 5.2
    (eqs. 5.6-5.12; :math:`\kappa` initial iterations of :math:`\eta` random
    mappings each, then the :math:`M_{op}` pool rules) is run from the current
    positions :math:`P` with the sum-of-distances cost (5.9), starting from
    the identity :math:`M^s_0`; then (5.13)
    :math:`p_j(a) = \sum_s q^s f^s_{m^s_{op}(j)}`.

    Parameters
    ----------
    positions : (N, 2) array
        Current positions :math:`P`.
    formations : sequence of (N, 2) arrays
        :math:`F^1 \dots F^q`.
    probabilities : (q,) array
        :math:`q^s \ge 0`, summing to 1 within 1e-9.
    kappa, eta : int
        Section 5.5: 10 and 5 (the defaults of
        :class:`~optformation.params.SpecialThesisParams`), 1 ..
        :data:`~optformation.params.MAPPINGS_LIMIT`.
    seed : int or Generator
        One stream shared by the formations in order (deterministic).
    max_iter : int
        Cap on the mapping rounds per formation (the thesis loops "for k = 1 :
        10000000" until the mapper's final mapping is found; that is the
        upper bound, :data:`~optformation.params.THESIS_MAX_ITER_LIMIT`).
    r_min : int, optional
        The mapper's reading of ":math:`r \ll n`" (see
        :class:`~optformation.thesis.mappers.Ch5RandomMapper`; default
        :math:`\lceil N/4 \rceil`).

    Notes
    -----
    Thesis note: (5.13) writes :math:`q^i_j`; every agent takes part in every
    formation, so :math:`q^i_j = q^i`.
    """
    P = as_points("positions", positions)
    n = P.shape[0]
    forms, q = formation_data(formations, probabilities, n)
    kappa = as_int("kappa", kappa, low=1, high=MAPPINGS_LIMIT)
    eta = as_int("eta", eta, low=1, high=MAPPINGS_LIMIT)
    max_iter = as_int("max_iter", max_iter, low=1, high=THESIS_MAX_ITER_LIMIT)
    rng = as_rng(seed)
    mappings, costs, info = [], [], {}
    for s, F in enumerate(forms):
        mapper = _ch5_mapper(kappa, eta, r_min)
        # "iterate until the final optimal mapping is found": the mapper's own
        # stopping rule (all rows of M_op equal), capped by max_iter rounds
        res = mapper.solve(P, F, patience=max_iter, max_rounds=max_iter, initial=np.arange(n), seed=rng)
        perm = np.array(res.permutation, dtype=np.int64)
        mappings.append(perm)
        costs.append(float(np.linalg.norm(F[perm] - P, axis=1).sum()))
        info[f"F{s + 1}"] = {"rounds": res.rounds, "converged": res.converged, **res.stats.as_dict()}
    Pa = special_positions(forms, q, mappings)
    return Algorithm10Result(Pa, tuple(mappings), np.array(costs), info)


# ---------------------------------------------------------------------------
# Theorem 3 (Section 5.3): circles
# ---------------------------------------------------------------------------

def circle_overlaps(positions: np.ndarray, radii: np.ndarray, epsilon: float, tol: float = 0.0) -> list[tuple[int, int]]:
    r"""Pairs :math:`j < l` with :math:`\tilde d_{jl} = r_j + r_l + \varepsilon - |p_j - p_l| >` ``tol`` (eq. 5.16)."""
    P = np.asarray(positions, dtype=float)
    r = np.asarray(radii, dtype=float)
    if P.shape[0] < 2:
        return []
    pairs = candidate_pairs(P, r, epsilon + abs(tol))
    if pairs.size == 0:
        return []
    i, j = pairs[:, 0], pairs[:, 1]
    dt = r[i] + r[j] + epsilon - np.linalg.norm(P[i] - P[j], axis=1)
    keep = dt > tol
    out = sorted(zip(i[keep].tolist(), j[keep].tolist()))
    return out


def _directions(P: np.ndarray, j: int, others: np.ndarray):
    """``dx, dy, dc, cos, sin`` of :math:`p_l - p_j` (coincident centres: direction +x)."""
    d = P[others] - P[j]
    dc = np.hypot(d[:, 0], d[:, 1])
    same = dc == 0.0
    safe = np.where(same, 1.0, dc)
    cos = np.where(same, 1.0, d[:, 0] / safe)
    sin = np.where(same, 0.0, d[:, 1] / safe)
    dx = np.where(same, 1.0, d[:, 0])
    dy = np.where(same, 0.0, d[:, 1])
    return dx, dy, dc, cos, sin


def _side(dx: np.ndarray, dy: np.ndarray) -> tuple[bool, bool]:
    """Whether all overlapping agents are on one side along x / along y (strict signs)."""
    one_x = bool(np.all(dx > 0) or np.all(dx < 0))
    one_y = bool(np.all(dy > 0) or np.all(dy < 0))
    return one_x, one_y


def theorem3_move(positions: Any, radii: Any, j: int, *, mu: float = _TH.mu, epsilon: float = _TH.epsilon,
                  tol: float = 0.0) -> Move:
    r"""The move of Theorem 3 for agent ``j`` at ``positions``.

    With :math:`d^c_{jl} = |p_j - p_l|` (5.14), :math:`d^f_{jl} = r_j + r_l +
    \varepsilon` (5.15) and the overlap set :math:`E^j = \{l : d^f_{jl} -
    d^c_{jl} > 0\}` (5.16)-(5.17), :math:`\theta_{jl}` the polar angle of
    :math:`p_l - p_j` (5.22):

    - condition (1), :math:`E^j = \emptyset`: no move (5.19);
    - condition (2), one side along x (all :math:`x_l - x_j` of one sign):
      :math:`p_j \leftarrow p_j - (\mu(d^f_{jl} - d^c_{jl})\cos\theta_{jl}, 0)`
      for the :math:`l` maximising :math:`|(d^f_{jl} - d^c_{jl})\cos\theta_{jl}|`
      (5.21)-(5.26), (5.30); along y with :math:`\sin\theta_{jl}`
      (5.27)-(5.30); the others stay (5.31);
    - condition (3), surrounding: :math:`p_j` stays (5.32) and every
      :math:`l \in E^j` moves radially,
      :math:`p_l \leftarrow p_l + (d^f_{jl} - d^c_{jl})
      \frac{p_l - p_j}{|p_l - p_j|}` (5.33)-(5.37).

    Parameters
    ----------
    positions : (N, 2) array
    radii : (N,) array
    j : int
        The agent (0-based).
    mu : float
        :math:`0 < \mu < 1`.
    epsilon : float
        :math:`\varepsilon > 0`.
    tol : float
        Overlaps :math:`\tilde d_{jl} \le` ``tol`` are ignored.

    Notes
    -----
    Thesis note: "one side" means all differences of one strict sign (the
    proof's "all agents ... are on one side"); when both axes qualify, the
    one with the larger maximal projected overlap is used; the y-move uses
    :math:`\sin\theta_{jl}` (the theorem statement; (5.30) prints
    :math:`\cos`); the :math:`d_{jl}` of (5.24)-(5.25) is :math:`d^c_{jl}`.
    Coincident centres use the direction +x.
    """
    P = as_points("positions", positions)
    n = P.shape[0]
    r = as_array("radii", radii, shape=(n,), positive=True)
    j = as_int("j", j, low=0, high=n - 1)
    mu = as_float("mu", mu, low=0.0, high=1.0, low_open=True, high_open=True)
    epsilon = as_float("epsilon", epsilon, positive=True)
    return _theorem3_move(P, r, j, mu, epsilon, tol)


def _theorem3_move(P, r, j, mu, epsilon, tol) -> Move:
    n = P.shape[0]
    disp = np.zeros((n, 2))
    others = np.array([k for k in range(n) if k != j], dtype=np.int64)
    if others.size == 0:
        return Move(j, "none", (), None, disp)
    dx, dy, dc, cos, sin = _directions(P, j, others)
    dt = r[j] + r[others] + epsilon - dc
    ov = dt > tol
    if not np.any(ov):
        return Move(j, "none", (), None, disp)
    idx = others[ov]
    dx, dy, dc, cos, sin, dt = dx[ov], dy[ov], dc[ov], cos[ov], sin[ov], dt[ov]
    one_x, one_y = _side(dx, dy)
    if one_x or one_y:
        px = np.abs(dt * cos)
        py = np.abs(dt * sin)
        axis = "x" if (one_x and (not one_y or px.max() >= py.max())) else "y"
        if axis == "x":
            k = int(np.argmax(px))
            disp[j] = (-mu * dt[k] * cos[k], 0.0)
        else:
            k = int(np.argmax(py))
            disp[j] = (0.0, -mu * dt[k] * sin[k])
        return Move(j, f"one-side-{axis}", tuple(idx.tolist()), int(idx[k]), disp,
                    {"d_tilde": float(dt[k]), "cos": float(cos[k]), "sin": float(sin[k])})
    # condition (3): the overlapping agents surround E_j; they move radially
    disp[idx, 0] = dt * cos
    disp[idx, 1] = dt * sin
    return Move(j, "surrounding", tuple(idx.tolist()), None, disp, {"d_tilde": dt.copy()})


def _report(kind: str, converged: bool, it: int, pairs) -> str:
    if converged:
        return f"{kind}: no overlap after {it} iteration(s)"
    shown = ", ".join(f"({a + 1},{b + 1})" for a, b in list(pairs)[:6])
    more = "" if len(pairs) <= 6 else f" and {len(pairs) - 6} more"
    return (f"{kind} did not converge: {len(pairs)} pair(s) still overlap after {it} iteration(s) "
            f"(1-based agents {shown}{more}); raise max_iter or use method='nlp'")


def theorem3(
    positions: Any,
    radii: Any,
    *,
    mu: float = _TH.mu,
    epsilon: float = _TH.epsilon,
    max_iter: int = _TH.max_iter,
    tol: float = THEOREM3_TOL,
) -> AntiOverlapResult:
    r"""Theorem 3 iterated as Remark 7 says: :math:`P(a) \to P(c)` for circles.

    Each iteration is a sweep :math:`j = 1..N` applying :func:`theorem3_move`
    to the current positions; the loop ends when every
    :math:`\tilde d_{jl} = r_j + r_l + \varepsilon - |p_j - p_l| \le` ``tol``
    (then all circles are at least :math:`\varepsilon -` ``tol`` apart) or
    after ``max_iter`` sweeps (``converged=False``).

    Notes
    -----
    Thesis note: the one-side move removes the fraction :math:`\mu` of the
    projected overlap, so alone it shrinks an overlap geometrically and never
    removes it exactly; hence the tolerance ``tol``.  The order of the moves
    (a sweep in index order, each move applied at once) is this library's
    reading: the text computes all moves "based on :math:`P(a)`" but iterates.
    """
    P = as_points("positions", positions).copy()
    n = P.shape[0]
    r = as_array("radii", radii, shape=(n,), positive=True)
    mu = as_float("mu", mu, low=0.0, high=1.0, low_open=True, high_open=True)
    epsilon = as_float("epsilon", epsilon, positive=True)
    max_iter = as_int("max_iter", max_iter, low=1, high=THESIS_MAX_ITER_LIMIT)
    tol = as_float("tol", tol, nonnegative=True)
    history = []
    moves = 0
    it = 0
    pairs = circle_overlaps(P, r, epsilon, tol)
    while pairs and it < max_iter:
        history.append(len(pairs))
        for j in range(n):
            m = _theorem3_move(P, r, j, mu, epsilon, tol)
            if m.case != "none":
                P += m.displacement
                moves += 1
        it += 1
        pairs = circle_overlaps(P, r, epsilon, tol)
    history.append(len(pairs))
    conv = not pairs
    return AntiOverlapResult(P, conv, "converged" if conv else "max_iter", it, moves, tuple(history),
                             tuple(pairs), _report("Theorem 3", conv, it, pairs))


# ---------------------------------------------------------------------------
# Theorem 4 (Section 5.4): ellipses
# ---------------------------------------------------------------------------

def _inv_sqrt_shape(e: Ellipse) -> np.ndarray:
    R = e.rotation
    return R @ np.diag([1.0 / e.a, 1.0 / e.b]) @ R.T


def ellipse_intersections(e1: Ellipse, e2: Ellipse, *, tol: float = 1e-10) -> np.ndarray:
    r"""The real solutions of (5.40): the intersection points of two ellipse boundaries.

    With the boundary (5.39) of :math:`E_1`, :math:`x(\vartheta) = c_1 +
    L_1 u(\vartheta)`, :math:`L_1 = R(\phi_1)\,\mathrm{diag}(a_1, b_1)`,
    :math:`u = (\cos\vartheta, \sin\vartheta)`, the quadratic form of
    :math:`E_2` becomes

    .. math::

        f(\vartheta) = \|M u + w\|^2 - 1
        = A_0 + A_1\cos\vartheta + B_1\sin\vartheta + A_2\cos 2\vartheta + B_2\sin 2\vartheta,

    :math:`M = Q_2^{-1/2} L_1`, :math:`w = Q_2^{-1/2}(c_1 - c_2)`.  With
    :math:`z = e^{i\vartheta}`, :math:`z^2 f` is the quartic
    :math:`\tfrac{A_2 - iB_2}{2} z^4 + \tfrac{A_1 - iB_1}{2} z^3 + A_0 z^2 +
    \tfrac{A_1 + iB_1}{2} z + \tfrac{A_2 + iB_2}{2}`; its roots on the unit
    circle are the intersection parameters.  They are found with
    ``numpy.roots`` (companion matrix), polished by Newton's method on
    :math:`f(\vartheta)` and kept when :math:`|f| \le` ``tol`` (relative to
    the size of the coefficients); double roots (tangency) count once.

    Returns
    -------
    ndarray, shape (k, 2)
        The ``k`` in {0, 1, 2, 3, 4} intersection points, by increasing
        :math:`\vartheta` on :math:`E_1`.  Identical ellipses (infinitely
        many) give ``k = 0``; decide containment with
        :func:`optformation.separation.relation`.
    """
    W = _inv_sqrt_shape(e2)
    L = e1.rotation @ np.diag([e1.a, e1.b])
    M = W @ L
    w = W @ (e1.center - e2.center)
    S = M.T @ M
    beta = M.T @ w
    A0 = 0.5 * (S[0, 0] + S[1, 1]) + float(w @ w) - 1.0
    A1, B1 = 2.0 * beta[0], 2.0 * beta[1]
    A2, B2 = 0.5 * (S[0, 0] - S[1, 1]), S[0, 1]
    scale = abs(A0) + abs(A1) + abs(B1) + abs(A2) + abs(B2) + 1.0
    coeffs = np.array([(A2 - 1j * B2) / 2, (A1 - 1j * B1) / 2, A0, (A1 + 1j * B1) / 2, (A2 + 1j * B2) / 2])
    if np.all(np.abs(coeffs) <= 1e-15 * scale):
        return np.zeros((0, 2))

    def f(t):
        return A0 + A1 * math.cos(t) + B1 * math.sin(t) + A2 * math.cos(2 * t) + B2 * math.sin(2 * t)

    def df(t):
        return -A1 * math.sin(t) + B1 * math.cos(t) - 2 * A2 * math.sin(2 * t) + 2 * B2 * math.cos(2 * t)

    roots = np.roots(coeffs)
    thetas = []
    for z in roots:
        if abs(abs(z) - 1.0) > 1e-3:
            continue
        t = float(np.angle(z))
        for _ in range(60):
            d = df(t)
            if d == 0.0:
                break
            step = f(t) / d
            t_new = t - step
            if abs(f(t_new)) >= abs(f(t)) and abs(step) > 1e-3:
                break
            t = t_new
            if abs(step) < 1e-15:
                break
        if abs(f(t)) <= tol * scale:
            thetas.append(t % (2 * math.pi))
    thetas.sort()
    uniq: list[float] = []
    for t in thetas:
        if not uniq or min(abs(t - uniq[-1]), 2 * math.pi - abs(t - uniq[-1])) > 1e-6:
            uniq.append(t)
    if len(uniq) > 1 and 2 * math.pi - (uniq[-1] - uniq[0]) <= 1e-6:
        uniq.pop()
    if not uniq:
        return np.zeros((0, 2))
    th = np.array(uniq)
    return e1.center + (L @ np.vstack([np.cos(th), np.sin(th)])).T


@dataclass(frozen=True)
class PairOverlap:
    r"""How two ellipses overlap, in the terms of Section 5.4.

    Attributes
    ----------
    kind : str
        ``"disjoint"``; ``"contains"`` / ``"inside"`` (inclusion, inscribed
        or containing, (5.46)-(5.48)); ``"multiple"`` (more than two
        intersection points); ``"chord"`` (two points); ``"tangent"`` (one
        point of external tangency, (5.51)).
    distance : float
        :math:`d_{jl}`: (5.49) for inclusion and multiple, (5.52) for chord
        and tangent; 0 when disjoint.
    normal : ndarray (2,)
        The unit moving direction from :math:`E_j` towards :math:`E_l`: the
        centre direction (5.50)/(5.59), or the chord normal (5.53)/(5.60).
    points : ndarray (k, 2)
        The intersection points of (5.40).
    """

    kind: str
    distance: float
    normal: np.ndarray
    points: np.ndarray


def _support0(e: Ellipse, n: np.ndarray) -> float:
    Q = e.shape_matrix
    return math.sqrt(float(n @ Q @ n))


def ellipse_pair_overlap(ej: Ellipse, el: Ellipse) -> PairOverlap:
    r"""The overlap distance :math:`d_{jl}` and direction of Section 5.4 for one pair.

    - disjoint (condition (1)): ``distance = 0``;
    - containing, inscribed (5.46)-(5.48), or more than two intersection
      points: :math:`d_{jl} = \max(a_j, a_l)` (5.49), direction of the
      centres :math:`\theta_{jl}` (5.50);
    - two intersection points :math:`\hat p_1, \hat p_2` (or one point of
      external tangency, (5.51)): the chord of slope :math:`m_{jl}` (5.52),
      its unit normal :math:`n` (angle :math:`\arctan(-1/m_{jl})`, (5.53)),
      oriented from :math:`E_j` to :math:`E_l`, and the distance between the
      two closest tangent lines parallel to the chord,
      :math:`d_{jl} = h_j(n) + h_l(-n) = n\cdot(c_j - c_l) +
      \sqrt{n^\top Q_j n} + \sqrt{n^\top Q_l n}`, i.e.
      :math:`|b_1 - b_2|/\sqrt{m_{jl}^2 + 1}`.

    Notes
    -----
    Thesis note: the case is decided by :func:`optformation.separation.relation`
    (exact) and the number of intersection points of
    :func:`ellipse_intersections`; ":math:`a_j`" is the semi-major axis
    :math:`\max(a_j, b_j)`; the first situation of the text ("more than two
    real solutions") gets (5.49), the formula of the large overlaps.
    """
    rel = relation(ej, el)
    d = el.center - ej.center
    dn = math.hypot(d[0], d[1])
    centre_dir = d / dn if dn > 0 else np.array([1.0, 0.0])
    if rel == "disjoint":
        return PairOverlap("disjoint", 0.0, centre_dir, np.zeros((0, 2)))
    big = max(ej.a, ej.b, el.a, el.b)
    if rel in ("contains", "inside"):
        return PairOverlap(rel, float(big), centre_dir, ellipse_intersections(ej, el))
    pts = ellipse_intersections(ej, el)
    k = pts.shape[0]
    if k == 2:
        t = pts[1] - pts[0]
        n = np.array([-t[1], t[0]])
        n /= math.hypot(n[0], n[1])
        kind = "chord"
    elif k == 1:
        # external tangency: the chord degenerates to the common tangent line;
        # its normal is the gradient of E_j's quadratic form at the point
        g = ej.inverse_shape_matrix @ (pts[0] - ej.center)
        n = g / math.hypot(g[0], g[1])
        kind = "tangent"
    else:
        return PairOverlap("multiple" if k > 2 else "intersecting", float(big), centre_dir, pts)
    if n @ d < 0 or (n @ d == 0 and n[0] < 0):
        n = -n
    dist = float(n @ (ej.center - el.center) + _support0(ej, n) + _support0(el, n))
    return PairOverlap(kind, max(dist, 0.0), n, pts)


def _overlapping_with(E: EllipseArray, j: int) -> np.ndarray:
    """Indices ``l != j`` whose closed ellipse meets :math:`E_j` (exact distance 0)."""
    n = len(E)
    R = E.bounding_radii
    d = np.hypot(*(E.centers - E.centers[j]).T)
    cand = np.nonzero((d <= R + R[j]) & (np.arange(n) != j))[0]
    if cand.size == 0:
        return cand
    res = distances(E[j], E[cand])
    return cand[res.overlap]


def _overlapping_pairs(E: EllipseArray) -> list[tuple[int, int]]:
    n = len(E)
    if n < 2:
        return []
    R = E.bounding_radii
    pairs = candidate_pairs(E.centers, R, 0.0)
    i, j = pairs[:, 0], pairs[:, 1]
    if i.size == 0:
        return []
    res = distances(E[i], E[j])
    return sorted(zip(i[res.overlap].tolist(), j[res.overlap].tolist()))


def theorem4_move(ellipses: Any, j: int, *, mu: float = _TH.mu, epsilon: float = _TH.epsilon) -> Move:
    r"""The move of Theorem 4 for agent ``j`` (an :class:`EllipseArray` at the current positions).

    With the overlap set :math:`E^j` (exact distance 0, inclusion included;
    (5.41)) and, per :math:`l \in E^j`, :math:`d_{jl}` and the unit direction
    :math:`n_{jl}` of :func:`ellipse_pair_overlap` (angle :math:`\theta_{jl}`):

    - condition (1): no move (5.43);
    - conditions (2)+(3), one side along x (all :math:`x_l - x_j` of one
      sign): :math:`|\lambda_j| = \max_l d_{jl}|\cos\theta_{jl}|` (5.45) and
      :math:`p_j \leftarrow p_j + (\mu|\lambda_j| + \varepsilon) e_{jl}` with
      :math:`e_{jl} = [-1, 0]` when all are on the right, :math:`[1, 0]` when
      all are on the left ((5.44), (5.55)); along y with
      :math:`|\sin\theta_{jl}|` (5.54); the others stay (5.56);
    - conditions (2)+(4), surrounding: :math:`p_j` stays (5.57) and every
      :math:`l` moves, :math:`p_l \leftarrow p_l + (d_{jl} + \varepsilon)
      e_{jl}` (5.61), :math:`e_{jl}` the centre direction (5.59) or the chord
      normal (5.60).

    Notes
    -----
    Thesis note: :math:`\mu|\lambda_j| e_{jl} + \varepsilon` (5.44) is read as
    the length :math:`\mu|\lambda_j| + \varepsilon` along :math:`e_{jl}`,
    which fixes the sign of (5.55) for agents on the left; the surrounding
    move is (5.61) (no :math:`\mu`, unlike (5.58)); the chord normal of (5.60)
    is oriented from :math:`E_j` towards :math:`E_l`; when both axes qualify
    the one with the larger maximal projection is used.
    """
    E = ellipses if isinstance(ellipses, EllipseArray) else EllipseArray.from_ellipses(list(ellipses))
    n = len(E)
    j = as_int("j", j, low=0, high=n - 1)
    mu = as_float("mu", mu, low=0.0, high=1.0, low_open=True, high_open=True)
    epsilon = as_float("epsilon", epsilon, positive=True)
    return _theorem4_move(E, j, mu, epsilon)


def _theorem4_move(E: EllipseArray, j: int, mu: float, epsilon: float) -> Move:
    n = len(E)
    disp = np.zeros((n, 2))
    idx = _overlapping_with(E, j)
    if idx.size == 0:
        return Move(j, "none", (), None, disp)
    ej = E[j]
    infos = [ellipse_pair_overlap(ej, E[int(l)]) for l in idx]
    dx, dy, *_ = _directions(E.centers, j, idx)
    dl = np.array([p.distance for p in infos])
    nrm = np.array([p.normal for p in infos])
    one_x, one_y = _side(dx, dy)
    kinds = tuple(p.kind for p in infos)
    if one_x or one_y:
        px = dl * np.abs(nrm[:, 0])
        py = dl * np.abs(nrm[:, 1])
        axis = "x" if (one_x and (not one_y or px.max() >= py.max())) else "y"
        if axis == "x":
            k = int(np.argmax(px))
            e = np.array([-1.0, 0.0]) if np.all(dx > 0) else np.array([1.0, 0.0])
            length = mu * px[k] + epsilon
        else:
            k = int(np.argmax(py))
            e = np.array([0.0, -1.0]) if np.all(dy > 0) else np.array([0.0, 1.0])
            length = mu * py[k] + epsilon
        disp[j] = length * e
        return Move(j, f"one-side-{axis}", tuple(idx.tolist()), int(idx[k]), disp,
                    {"d": float(dl[k]), "kinds": kinds, "length": float(length)})
    disp[idx] = (dl + epsilon)[:, None] * nrm
    return Move(j, "surrounding", tuple(idx.tolist()), None, disp, {"d": dl.copy(), "kinds": kinds})


def theorem4(
    positions: Any,
    a: Any,
    b: Any,
    headings: Any,
    *,
    mu: float = _TH.mu,
    epsilon: float = _TH.epsilon,
    max_iter: int = _TH.max_iter,
) -> AntiOverlapResult:
    r"""Theorem 4 iterated until no overlap (Remark 8): :math:`P(a) \to P(e)`.

    Each iteration is a sweep :math:`j = 1..N` applying :func:`theorem4_move`
    to the current positions (headings are kept).  The loop ends when no two
    closed ellipses meet (every exact distance > 0) or after ``max_iter``
    sweeps (``converged=False``, the remaining pairs in the result).

    Notes
    -----
    Thesis note: "without overlapping" (Remark 8) is a positive exact
    distance; Theorem 4 has no clearance (its :math:`\varepsilon` is an
    extra moving length), so the final clearance can be anything above 0.
    """
    P = as_points("positions", positions).copy()
    n = P.shape[0]
    a = as_array("a", a, shape=(n,), positive=True)
    b = as_array("b", b, shape=(n,), positive=True)
    h = as_array("headings", headings, shape=(n,))
    mu = as_float("mu", mu, low=0.0, high=1.0, low_open=True, high_open=True)
    epsilon = as_float("epsilon", epsilon, positive=True)
    max_iter = as_int("max_iter", max_iter, low=1, high=THESIS_MAX_ITER_LIMIT)
    E = EllipseArray(P.copy(), a, b, h)
    history = []
    moves = 0
    it = 0
    pairs = _overlapping_pairs(E)
    while pairs and it < max_iter:
        history.append(len(pairs))
        for j in range(n):
            m = _theorem4_move(E, j, mu, epsilon)
            if m.case != "none":
                P += m.displacement
                E = E.with_centers(P.copy())
                moves += 1
        it += 1
        pairs = _overlapping_pairs(E)
    history.append(len(pairs))
    conv = not pairs
    return AntiOverlapResult(P, conv, "converged" if conv else "max_iter", it, moves, tuple(history),
                             tuple(pairs), _report("Theorem 4", conv, it, pairs))


# ---------------------------------------------------------------------------
# both stages
# ---------------------------------------------------------------------------

def two_stage_reconfiguration(
    positions: Any,
    formations: Sequence[Any],
    probabilities: Any,
    *,
    shape: str = "point",
    a: Any = None,
    b: Any = None,
    headings: Any = None,
    kappa: int = _TH.kappa,
    eta: int = _TH.eta,
    mu: float = _TH.mu,
    epsilon: float = _TH.epsilon,
    max_iter: int = _TH.max_iter,
    seed: Any = 0,
) -> TwoStageResult:
    r"""The thesis's two-stage reconfiguration: Algorithm 10, then Theorem 3 or 4.

    Parameters
    ----------
    positions : (N, 2) array
        Current positions :math:`P`.
    formations, probabilities
        :math:`F^s` and :math:`q^s`.
    shape : {"point", "circle", "ellipse"}
        ``"point"``: :math:`P(a)` is the answer (Section 5.2); ``"circle"``:
        Theorem 3 with radii ``a``; ``"ellipse"``: Theorem 4 with semi-axes
        ``a``, ``b`` and ``headings``.
    kappa, eta, mu, epsilon, max_iter, seed
        As in the thesis (Section 5.5: 10, 5, 0.3, 0.2); ``max_iter`` caps the
        mapping iterations and the anti-overlap sweeps.
    """
    if shape not in ("point", "circle", "ellipse"):
        raise ValidationError("shape", shape, "must be 'point', 'circle' or 'ellipse'")
    st1 = algorithm10(positions, formations, probabilities, kappa=kappa, eta=eta, seed=seed, max_iter=max_iter)
    if shape == "point":
        return TwoStageResult(st1.positions.copy(), st1, None, "none")
    n = st1.positions.shape[0]
    if shape == "circle":
        st2 = theorem3(st1.positions, a, mu=mu, epsilon=epsilon, max_iter=max_iter)
        return TwoStageResult(st2.positions, st1, st2, "theorem3")
    h = np.zeros(n) if headings is None else headings
    st2 = theorem4(st1.positions, a, b, h, mu=mu, epsilon=epsilon, max_iter=max_iter)
    return TwoStageResult(st2.positions, st1, st2, "theorem4")


# ---------------------------------------------------------------------------
# the special-formation solver registered as "thesis"
# ---------------------------------------------------------------------------

def special_formation_thesis(
    agents: Any,
    formations: Sequence[Any],
    probabilities: Any,
    *,
    objective: str | None = None,
    d_safe: float | None = None,
    seed: Any = 0,
    params: SpecialThesisParams | None = None,
    **options: Any,
) -> SpecialFormationResult:
    r"""The thesis's two-stage heuristic as a special-formation solver (``method="thesis"``).

    :func:`two_stage_reconfiguration` (Algorithm 10, then Theorem 3 for
    circles or Theorem 4 for ellipses) from the agents' current positions;
    the answer is evaluated like the NLP's: the expected cost under
    ``objective`` with exact assignments (and, in ``info``, under the
    thesis's own mappings), the exact smallest distance, and whether it meets
    the gap ``d_safe`` (default :math:`\varepsilon`).

    Parameters
    ----------
    agents, formations, probabilities, objective, seed
        As in :func:`optformation.reconfiguration.special_formation`.  The
        random mapping draws from the first child of ``seed``'s stream, so
        the NLP's thesis start (which calls this function through the
        registry with the same seed) is the same answer.
    d_safe : float, optional
        The gap the answer is judged against (``clearance_met``,
        ``warnings``); default (None): the thesis's :math:`\varepsilon`.
    params : SpecialThesisParams, optional
        All parameters at once (not together with keywords).
    **options
        ``kappa``, ``eta``, ``mu``, ``epsilon``, ``max_iter`` (fields of
        :class:`~optformation.params.SpecialThesisParams`, their defaults the
        thesis's Section 5.5 values).

    Returns
    -------
    SpecialFormationResult
        ``status`` ``"converged"`` or ``"max_iter"``; ``collided`` when two
        agents overlap by the exact distance (then ``message`` says so too);
        ``clearance_met`` False and a line in ``warnings`` when the smallest
        exact distance is below ``d_safe`` (Theorem 4 does not keep
        :math:`\varepsilon`; Theorem 3 keeps it up to its stopping tolerance
        :data:`THEOREM3_TOL`, which the verdict allows).

    Notes
    -----
    Thesis note: the thesis calls :math:`\varepsilon` the clearance of the
    reference distance (5.15) for circles and uses the same symbol as an
    extra moving length (5.44) for ellipses; the answer is judged against it
    in both cases, which is what the thesis's Section 5.5 claims for its
    figures ("without overlapping", with :math:`\varepsilon = 0.2`).
    """
    t0 = time.perf_counter()
    p = resolve_params(SpecialThesisParams, params, method="thesis", options=options, objective=objective,
                       d_safe=d_safe)
    shapes = agent_shapes(agents)
    forms, q = formation_data(formations, probabilities, shapes.n)
    check_scene(shapes, forms, p.epsilon, field="epsilon")
    gap = p.required_gap
    if p.d_safe is not None:
        check_scene_of(SpecialThesisParams, options, shapes, forms, p.d_safe, field="d_safe")
    rng = as_rng(seed).spawn(2)[0]
    res = two_stage_reconfiguration(
        shapes.positions, forms, q, shape=shapes.kind, a=shapes.a, b=shapes.b, headings=shapes.headings,
        kappa=p.kappa, eta=p.eta, mu=p.mu, epsilon=p.epsilon, max_iter=p.max_iter, seed=rng,
    )
    X = np.array(res.positions)
    obj = p.objective
    cost, perms, _ = evaluate(X, forms, q, obj)
    own = evaluate(X, forms, q, obj, res.stage1.mappings)[0]
    mc = float(min_clearance(shapes, X, shapes.headings))
    st2 = res.stage2
    status = "converged" if res.converged else "max_iter"
    msg = "Algorithm 10 (dot agents)" if st2 is None else st2.message
    tol = THEOREM3_TOL if res.theorem == "theorem3" else 0.0
    met, warns = clearance_verdict(shapes, mc, gap, who="the thesis's heuristic", tol=tol)
    collided = shapes.kind != "point" and shapes.n > 1 and not mc > 0.0
    if collided and res.converged:
        # the exact distance is the judge: the loop's own test disagreed with it
        msg += f"; but the exact distance finds overlapping agents (smallest distance {mc:g})"
    if not met:
        msg += f"; {warns[-1]}"
    info = {
        "theorem": res.theorem,
        "stage1_positions": res.stage1.positions.tolist(),
        "thesis_mappings": [m.tolist() for m in res.stage1.mappings],
        "expected_cost_thesis_mappings": own,
        "mapper": res.stage1.info,
    }
    if st2 is not None:
        info.update({"sweeps": st2.iterations, "moves": st2.n_moves, "history": list(st2.history),
                     "overlapping_pairs": [list(pr) for pr in st2.overlapping_pairs]})
    return SpecialFormationResult(
        positions=X,
        headings=shapes.headings.copy(),
        assignments=tuple(perms),
        expected_cost=cost,
        objective=obj,
        costs=cost_table({o: evaluate(X, forms, q, o)[0] for o in OBJECTIVES}),
        min_clearance=mc,
        d_safe=gap,
        status=status,
        converged=res.converged,
        solve_time=time.perf_counter() - t0,
        method="thesis",
        shape=shapes.kind,
        iterations=0 if st2 is None else st2.iterations,
        message=msg,
        clearance_met=met,
        warnings=warns,
        info=info,
    )
