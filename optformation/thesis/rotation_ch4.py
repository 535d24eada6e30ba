r"""The heading rule of thesis Chapter 4 (eqs. 4.31-4.35, Algorithm 9), faithfully.

At an event :math:`t_k^i` of agent :math:`E_i`:

1. its collision distances :math:`D_i^{col}` (4.10) to the agents of its
   collision set :math:`C_i` (4.8) are computed and the agent
   :math:`E_j` with the smallest, :math:`d_j = \min D_i^{col}`, is taken;
2. the candidate headings :math:`\bar\phi_i = \phi_i + \bar u_{\phi_i}`,
   :math:`\bar u_{\phi_i} = \rho\,\pi/180` with :math:`\rho = [1, 0, -1]`
   (4.31)-(4.32), give the reference collision distances
   :math:`\bar d_j^1, \bar d_j^2, \bar d_j^3` between :math:`E_i` (rotated)
   and :math:`E_j`;
3. the candidate :math:`\zeta` with the largest of them (4.33) is applied:
   :math:`u_{\phi_i} = \bar u_{\phi_i}(\zeta)`,
   :math:`\phi_i \leftarrow \phi_i + \bar u_{\phi_i}(\zeta)` (4.34)-(4.35).

The collision distances are the exact ones of
:func:`optformation.control.event_triggered.collision_times` (the first
contact along the relative velocity), with the controls the agents hold after
the step's events.

Thesis note: (4.35) updates the heading by :math:`\bar u_{\phi_i}(\zeta)` at
the event; the increment is applied during the event's step, as the rate
:math:`\bar u_{\phi_i}(\zeta)/\Delta t`, and the heading is held between
events (the loop integrates :math:`\phi \leftarrow \phi + \Delta t\,
u_\phi`).  :math:`\rho` is in degrees per event, not per unit time.

Thesis note: when :math:`D_i^{col}` is empty or all its distances are
infinite (no agent of :math:`C_i` can be met along the relative
velocity), the minimum of (4.33) is undefined and the heading is kept
(:math:`\zeta` of :math:`\rho = 0`).  Ties of (4.33) go to the smallest
:math:`|\rho|` (no rotation without gain), then to the order of ``rho``.

Without the event-triggered controller (no ``ctx.cache["ch4"]`` and no linked
controller), every step counts as an event of every agent.

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Algorithm 9
   and eqs. (4.31)-(4.35).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..control.base import RotationStep, StepContext
from ..errors import ValidationError
from ..geometry import EllipseArray
from ..kinematics import collision_set, collision_times
from ..params import Ch4Params

__all__ = ["Algorithm9Rotation", "algorithm9_increments", "candidate_collision_distances"]


def candidate_collision_distances(
    ellipses: EllipseArray, u: np.ndarray, agents: np.ndarray, rho: np.ndarray, collision_mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Steps 1-2 of Algorithm 9 for the agents ``agents``.

    Returns
    -------
    partner : ndarray of int (K,)
        :math:`E_j` with the smallest collision distance (-1: none finite).
    dmin : ndarray (K,)
        That distance :math:`\min D_i^{col}` (``inf`` if none).
    cand : ndarray (K, len(rho))
        :math:`\bar d_j^k`, the collision distance with :math:`E_i` at heading
        :math:`\phi_i + \rho_k` (``inf`` rows when there is no partner).
    """
    n = len(ellipses)
    agents = np.asarray(agents, dtype=np.int64)
    K = agents.size
    partner = np.full(K, -1, dtype=np.int64)
    dmin = np.full(K, np.inf)
    cand = np.full((K, len(rho)), np.inf)
    if K == 0 or n < 2:
        return partner, dmin, cand
    I = np.repeat(agents, n)
    J = np.tile(np.arange(n), K)
    row = np.repeat(np.arange(K), n)
    keep = (I != J) & collision_mask[I, J]
    I, J, row = I[keep], J[keep], row[keep]
    if I.size:
        d = collision_times(ellipses[I], ellipses[J], u[J] - u[I]).distance
        order = np.lexsort((d, row))
        first = np.ones(order.size, dtype=bool)
        first[1:] = row[order][1:] != row[order][:-1]
        best = order[first]
        fin = np.isfinite(d[best])
        partner[row[best][fin]] = J[best][fin]
        dmin[row[best]] = d[best]
    has = np.flatnonzero(partner >= 0)
    if has.size:
        i = agents[has]
        j = partner[has]
        m = len(rho)
        ii = np.repeat(i, m)
        jj = np.repeat(j, m)
        rr = np.tile(np.asarray(rho, dtype=float), has.size)
        Ei = EllipseArray(ellipses.centers[ii], ellipses.a[ii], ellipses.b[ii], ellipses.headings[ii] + rr)
        d = collision_times(Ei, ellipses[jj], u[jj] - u[ii]).distance
        cand[has] = d.reshape(has.size, m)
    return partner, dmin, cand


def algorithm9_increments(
    ellipses: EllipseArray, u: np.ndarray, agents: np.ndarray, rho: np.ndarray, collision_mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""Algorithm 9 for the agents ``agents``: the heading increments (4.34).

    Returns ``(increment (N,), dmin (N,), chosen (N,))``: the chosen
    :math:`\bar u_{\phi_i}(\zeta)` (0 for the other agents and when there is
    no finite collision distance), :math:`\min D_i^{col}` and the maximum of
    (4.33) (NaN where not evaluated).  Ties of (4.33) go to the smallest
    :math:`|\rho|`, then to the order of ``rho``.
    """
    n = len(ellipses)
    rho = np.asarray(rho, dtype=float)
    agents = np.asarray(agents, dtype=np.int64)
    inc = np.zeros(n)
    dmin_all = np.full(n, np.nan)
    chosen = np.full(n, np.nan)
    if agents.size == 0:
        return inc, dmin_all, chosen
    partner, dmin, cand = candidate_collision_distances(ellipses, u, agents, rho, np.asarray(collision_mask, dtype=bool))
    dmin_all[agents] = dmin
    pref = np.lexsort((np.arange(rho.size), np.abs(rho)))
    for r, i in enumerate(agents):
        if partner[r] < 0:
            continue
        vals = cand[r]
        best = np.max(vals)
        k = next(k for k in pref if vals[k] == best)
        inc[i] = rho[k]
        chosen[i] = best
    return inc, dmin_all, chosen


class Algorithm9Rotation(RotationStep):
    r"""Thesis Algorithm 9: at each event, the heading increment of :math:`\rho` that
    maximises the minimum collision distance (eqs. 4.31-4.35).

    Parameters
    ----------
    params : Ch4Params, optional
        ``rho`` (radians) is taken from it; default ``Ch4Params()``
        (:math:`\rho = [1, 0, -1]^\circ`).
    controller : EventTriggeredController, optional
        Where to read the events when ``ctx.cache["ch4"]`` is missing.

    Notes
    -----
    :meth:`info` reports, per step, ``increment`` (the applied
    :math:`\bar u_{\phi_i}(\zeta)`, radians, 0 without an event),
    ``min_collision_distance`` (:math:`\min D_i^{col}` at the agent's event,
    NaN otherwise) and ``chosen_collision_distance`` (the maximum of 4.33).
    """

    name = "algorithm-9"

    #: Algorithm 9's increments (4.31)-(4.35) for given controls (used by the Chapter 4 controller)
    increments = staticmethod(algorithm9_increments)

    def __init__(self, params: Ch4Params | None = None, *, controller: Any = None):
        if params is None:
            params = Ch4Params()
        if not isinstance(params, Ch4Params):
            raise ValidationError("params", params, "must be a Ch4Params")
        self.params = params
        self.rho = np.asarray(params.rho, dtype=float)
        self.controller = controller
        self._info: dict[str, Any] = {}

    def __repr__(self) -> str:
        return f"Algorithm9Rotation(rho_deg={np.degrees(self.rho).round(6).tolist()})"

    def reset(self, state, rng) -> None:
        self._info = {}

    def info(self) -> dict[str, Any]:
        return dict(self._info)

    def _events(self, ctx: StepContext, n: int) -> tuple[np.ndarray, np.ndarray | None, dict | None]:
        ch4 = ctx.cache.get("ch4")
        if ch4 is not None:
            return np.asarray(ch4["events"], dtype=bool), ch4.get("collision_set"), ch4
        c = self.controller
        events = c.events_at(ctx.state.step) if c is not None and hasattr(c, "events_at") else None
        if events is not None:
            return np.asarray(events, dtype=bool), None, None
        return np.ones(n, dtype=bool), None, None

    def apply(self, ctx: StepContext, u: np.ndarray, u_phi: np.ndarray) -> np.ndarray:

        st = ctx.state
        n = st.n
        u = np.asarray(u, dtype=float)
        events, mask, ch4 = self._events(ctx, n)
        pre = None if ch4 is None else ch4.get("algorithm9")
        if pre is not None and np.array_equal(pre["u"], u) and np.array_equal(pre["rho"], self.rho):
            # the event-triggered controller evaluated (4.33) with these controls already
            inc, dmin_all, chosen = pre["increment"], pre["min_collision_distance"], pre["chosen_collision_distance"]
        else:
            if mask is None or np.asarray(mask).shape != (n, n) or (ch4 is not None and not np.array_equal(ch4.get("u"), u)):
                mask = collision_set(u)
            E = ctx.cache.get("ellipses")
            if not isinstance(E, EllipseArray) or len(E) != n:
                E = st.ellipses()
            inc, dmin_all, chosen = algorithm9_increments(E, u, np.flatnonzero(events), self.rho, mask)
        self._info = {"increment": np.array(inc), "min_collision_distance": np.array(dmin_all),
                      "chosen_collision_distance": np.array(chosen)}
        return np.asarray(u_phi, dtype=float) + np.asarray(inc) / float(ctx.dt)
