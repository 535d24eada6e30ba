r"""A decentralised safety filter: one small QP per agent, the barrier budget of every pair split in half.

The central filter (:mod:`optformation.control.safety_filter`) solves one QP
over all the agents of the constrained components.  Here every agent
:math:`i` solves its own QP over its own controls :math:`x_i = (u_i,
\omega_i)`, as each robot of a swarm would on board, and all :math:`N` of
them are solved at once (:mod:`optformation.control._agent_qp`).

Formulation
-----------
With the notation of :mod:`optformation.control.safety_filter` (exact
distance :math:`d_{ij}`, margin :math:`h_{ij} = d_{ij} - d_{safe} - m`,
gradients :math:`G_i, G_j` of the exact distance with respect to each
agent's controls, from the closest points and the separating normal), the
pair condition of the central filter is

.. math::

    G_i\cdot x_i + G_j\cdot x_j \;\ge\; -\gamma\,h_{ij}.

The *reciprocal split* (Wang, Ames and Egerstedt [1]_; ORCA [2]_ splits the
velocity obstacle in half the same way) gives each agent half of the budget:

.. math::

    G_i\cdot x_i \;\ge\; c_{ij} := \min\bigl(-\tfrac12\gamma h_{ij},\ 0\bigr),\qquad
    G_j\cdot x_j \;\ge\; c_{ij},

and agent :math:`i` solves

.. math::

    \min_{x_i}\ \|u_i - \hat u_i\|^2 + w_i(\omega_i - \hat\omega_i)^2
    \quad\text{s.t.}\quad G_i\cdot x_i \ge c_{ij}\ \text{for its close pairs},\quad
    |u_i| \le v_{max},\ |u_{i,x}|, |u_{i,y}| \le u_{max},\ |\omega_i| \le \omega_{max}.

When both agents of a pair hold their halves, the pair condition holds
(for :math:`h_{ij} \ge 0`, :math:`2c_{ij} = -\gamma h_{ij}`; a pair already
inside the margin, possible only initially, gets "do not approach",
:math:`\ge 0`).  Since every :math:`c_{ij} \le 0`, *stopping* (:math:`x_i =
0`) satisfies every row and every bound: each QP is feasible, and an agent
whose QP still fails (round-off) stops.  The same holds for any scaling
:math:`t x_i`, :math:`t \in [0, 1]`, of a feasible answer, which is what the
backtracking below relies on.  An agent holding its halves keeps every pair
it is in safe to first order *whatever the other agent does among its own
feasible controls, the stop included*.

Rows exist only for the pairs that some admissible controls could bring
within :math:`d_{safe}` in one step, or whose half rows could bind: with
:math:`s_i = s_{max} + r_i\omega_{max}` the largest speed of a boundary
point (:math:`s_{max} = \min(v_{max}, \sqrt2 u_{max})`), a pair with
:math:`d_{ij} > d_{safe} + m + 2\max(s_i, s_j)/\gamma` satisfies both halves
for all admissible controls and cannot come within :math:`d_{safe}`, since
its distance falls by at most :math:`(s_i + s_j)\Delta t \le (s_i +
s_j)/\gamma`.

Exactness
---------
The first-order argument is exact for pairs that do not turn (the distance
of two translating convex sets is convex in the translation; see the central
filter).  Every step is verified with the exact distance as in the central
filter: each row pair must have :math:`d_{k+1} \ge \min(d_{safe}, d_k)`, and
a pair with a turning agent (a turning circle moves none of its points and
does not count) must be certified contact-free during the step
(:func:`optformation.proximity.sweep_min_distance`).  A failing pair with a
turning agent first gets the second-order correction (each half tightened by
half the observed defect, :math:`c_{ij} \leftarrow c_{ij} +
\tfrac1{2\Delta t}\max(\delta_{ij}, \min(d_{safe}, d_k) - d_{k+1})`, and
the QPs of its two agents re-solved, at most ``max_corrections`` rounds);
then its agents' heading rates are frozen and their QPs re-solved; a pair
that still fails has the controls of both its agents halved (each agent at
most ``max_backtracks`` times, then stopped).  An agent whose every pair
fails with it stopped, and the other agent of each such pair stopped too,
has its distances unchanged: the loop ends, at the latest, with the agents
of the failing pairs at rest, which is safe.  So no agent is ever left
without a safe control and no unverified control is returned.

Liveness
--------
*Plan exchange.*  Each agent also solves its QP with the rows
:math:`G_i\cdot x_i \ge -\gamma h_{ij} - G_j\cdot\hat x_j`: the pair's whole
budget less the contribution of the neighbour's announced (bounded) nominal
:math:`\hat x_j`, as robots that broadcast their intentions would.  An
agent that follows a neighbour moving away may then close up, and one that
a neighbour approaches makes room early (the anticipation keeps slack, as
ORCA's time horizon does).  These answers are kept only where the pair
condition holds jointly at first order (a pair that fails sends both its
agents back to their conservative answers, until no pair fails) and then
under the exact verification (a failing pair with an exchanged answer sends
its agents back before any other fallback), so the guarantee is the one of
the conservative split.

*Detour.*  As in the central filter, an agent blocked for
``deadlock_window`` (its filtered speed at most ``deadlock_ratio`` of its
nominal's, pushing into a neighbour) goes round; here its nominal is turned
to its right by :math:`\beta \times 90^\circ` (:math:`\beta` =
``deadlock_bias``, at most 2; 0: off), for as long as it is blocked.  A
rim agent of a jam then circles the jam (right-hand traffic: all of them the
same way) until its goal lies away from it, and leaves.  The detour lasts
while the agent is blocked and for ``deadlock_window`` after its last blocked
step (so that going round does not stop as soon as the first step frees it),
and the agent's main blocker *makes way*: its nominal gets a sidestep of
:math:`\tfrac12 s_{max}\min(\beta, 1)` perpendicular to the blocked agent's
direction, on its own side of it (an agent resting on its goal is otherwise
a fixed obstacle: with the split budget nothing asks it to move).

*Side flips.*  A detour that gets nowhere in a window (net displacement at
most ``deadlock_ratio`` of what the nominal speed covers in it, while moving
at least a third of that way) is blocked on its side too: it takes the other
side for the next window (``stats["side_flips"]``).

*Jams.*  A detour that got nowhere on both sides, or that has lasted
``JAM_WINDOWS`` windows, round a main blocker at rest (its nominal at most a
tenth of the top speed: on its goal) is a jam: its agents and those within
two rows of them negotiate one joint QP (the central filter's, whole budgets
inside the cluster, halves towards the others), kept as the exchanged plans
are (``stats["joint_solves"]``).

*Livelock.*  Blocked by speed alone misses a jam whose agents keep moving:
two agents head-on along a wall of agents resting on their goals (the last
jams of the 1024-agent circle swap: two such pairs stayed put for over 1000
steps, until the run stopped as deadlocked with those 4 agents not arrived)
slide to and fro across the corridor at 0.3 to 1 times their top speed, a
new direction every step or two.  Their filtered speed was never at most
``deadlock_ratio`` of the nominal's, the blocked-step counter never reached
a window, and no detour (hence no side flip and no joint QP) ever started.
So an agent blocked at each step of the last ``LIVELOCK_WINDOWS`` deadlock
windows (4: 4 s at the defaults) whose *net displacement* over them is at
most ``deadlock_ratio`` of what its nominal speed covers in that time (the
side flips' test, applied before any detour) starts its detour too
(``stats["livelocks"]``); an agent that slides along its blocker, getting
somewhere, keeps its course.  (With a single window the test also fired on
jiggles that clear by themselves, 1476 times on the random 1024-agent
instance, and the detours it started built a jam at rest of 9 agents there;
with four windows it fires 149 times there and 28 times on the circle
swap.)  The test reads only the agent's own recent positions, as a robot on
board would, and changes only the nominal: every control still goes through
the rows and the exact verification above.

Design note: the central filter's sidestep (:math:`\hat u_i + \beta
s_{ib} J^\top n_{ib}`, right of the main blocker) points out of a
symmetric jam (its blockers are its neighbours on the rim): with the split
budget, which forbids approaching a neighbour at :math:`d_{safe}` whatever
the neighbour does, such a jam never dissolves (the 128-agent circle swap
stalled with 44 agents in the centre); the turned nominal makes the rim
circulate.

Thesis note: the thesis has no decentralised optimisation-based filter; its
avoidance (Algorithm 5, eqs. 2.23-2.31) is per agent and heuristic.  This
filter keeps the per-agent structure and replaces the heuristic by the
barrier condition on the exact distance.

References
----------
.. [1] L. Wang, A. D. Ames and M. Egerstedt, "Safety barrier certificates
   for collision-free multirobot systems", IEEE Trans. Robotics 33 (2017)
   661-674.
.. [2] J. van den Berg, S. J. Guy, M. Lin and D. Manocha, "Reciprocal
   n-body collision avoidance", Robotics Research, Springer (2011) 3-19.
"""

from __future__ import annotations

import math
import time
from collections import deque
from typing import Any

import numpy as np

from ..errors import ValidationError
from ..params import SafetyFilterParams
from ..proximity import PairDistances, exact_pair_distances, sweep_min_distance
from ._agent_qp import HAVE_NUMBA, assemble_rows, main_blockers, solve_into
from .base import StepContext
from .safety_filter import SafetyFilter

__all__ = ["DecentralisedFilter"]


class DecentralisedFilter(SafetyFilter):
    r"""One QP per agent with the reciprocal split of each pair's barrier budget (module docstring).

    Parameters
    ----------
    params : SafetyFilterParams, optional
        ``d_safe``, ``gamma``, ``u_max``, ``v_max``, ``omega_max``,
        ``deadlock_bias``, ``deadlock_window`` (``filter`` is ignored here).
    omega_weight, max_backtracks, contact_tol, margin, max_corrections, deadlock_ratio
        As for :class:`~optformation.control.safety_filter.SafetyFilter`.

    Notes
    -----
    ``info()`` has the keys of the central filter plus ``solved`` (agents
    whose QP was solved at the step) and ``stopped`` (agents stopped because
    their QP failed); ``summary()`` adds ``agent_qps``, ``agent_stops`` and
    ``kernel`` (``"numba"`` or ``"python"``).
    """

    name = "decentralised-filter"
    requires_last = True
    #: a detour lasting this many deadlock windows is a jam (joint QP)
    JAM_WINDOWS = 4
    #: an agent blocked for this many deadlock windows without net displacement is livelocked (a detour)
    LIVELOCK_WINDOWS = 4
    RECIPROCAL = True

    def __init__(
        self,
        params: SafetyFilterParams | None = None,
        *,
        omega_weight: Any = "radius",
        max_backtracks: int = 30,
        contact_tol: float = 1e-9,
        margin: float = 1e-6,
        max_corrections: int = 3,
        deadlock_ratio: float = 0.1,
        exchange_plans: bool = True,
        joint_jams: bool = True,
    ):
        super().__init__(params, omega_weight=omega_weight, max_backtracks=max_backtracks, contact_tol=contact_tol,
                         margin=margin, max_corrections=max_corrections, deadlock_ratio=deadlock_ratio)
        if not isinstance(exchange_plans, (bool, np.bool_)):
            raise ValidationError("exchange_plans", exchange_plans, "must be true or false")
        self.exchange_plans = bool(exchange_plans)
        if not isinstance(joint_jams, (bool, np.bool_)):
            raise ValidationError("joint_jams", joint_jams, "must be true or false")
        self.joint_jams = bool(joint_jams)
        self._free: np.ndarray | None = None  # steps since each agent was last blocked
        self._side: np.ndarray | None = None  # the side of each agent's detour: +1 right, -1 left
        self._dcount: np.ndarray | None = None  # consecutive steps each agent has gone round
        self._hist: deque = deque()  # the positions of the last LIVELOCK_WINDOWS deadlock windows
        self._traps: np.ndarray | None = None  # windows each agent's detour has got nowhere
        self._bcount: np.ndarray | None = None  # consecutive steps each agent has been blocked

    def __repr__(self) -> str:
        return (f"DecentralisedFilter(d_safe={self.d_safe:g}, gamma={self.gamma:g}, u_max={self.u_max:g}, "
                f"v_max={self.v_max:g}, omega_max={self.omega_max:g})")

    def reset(self, state, rng) -> None:
        """Clear the counters and the liveness memory."""
        super().reset(state, rng)
        self._free = self._side = self._dcount = self._traps = self._bcount = None
        self._hist = deque()

    def _reset_stats(self) -> None:
        super()._reset_stats()
        self.stats.update({"agent_qps": 0, "agent_stops": 0, "side_flips": 0, "joint_solves": 0,
                           "joint_failures": 0, "livelocks": 0,
                           "kernel": "numba" if HAVE_NUMBA else "python"})

    def reach(self, radii: np.ndarray) -> float:
        r"""Largest distance at which a pair gets rows: :math:`d_{safe} + m + 2(s_{max} + r_{max}\omega_{max})/\gamma`."""
        rmax = float(np.max(radii)) if len(radii) else 0.0
        return self.d_safe + self.margin + 2.0 * (self.speed_max + rmax * self.omega_max) / self.gamma

    def _detour_sides(self, n: int) -> np.ndarray:
        """The side of each agent's detour (+1 right, -1 left).

        The per-agent liveness memory (sides, detour steps, fruitless windows,
        blocked steps, the positions' history) is created here, all of it at
        once, when the number of agents changes.
        """
        if self._side is None or self._side.shape[0] != n:
            self._side = np.ones(n)
            self._dcount = np.zeros(n, dtype=np.int64)
            self._traps = np.zeros(n, dtype=np.int64)
            self._bcount = np.zeros(n, dtype=np.int64)
            self._free = None
            self._hist = deque()
        return self._side

    def _liveness_update(self, centers: np.ndarray, dt: float, blocked: np.ndarray, u_nominal: np.ndarray,
                         u_out: np.ndarray) -> int:
        """Update the liveness memory after a step (module docstring, "Liveness"); return the side flips."""
        N = blocked.shape[0]
        count, detour = self._liveness_memory(N)
        side = self._detour_sides(N)
        nominal_speed = np.hypot(u_nominal[:, 0], u_nominal[:, 1])
        stuck = blocked & (np.hypot(u_out[:, 0], u_out[:, 1]) <= self.deadlock_ratio * nominal_speed)
        count[:] = np.where(stuck, count + 1, 0)
        # hysteresis: a detour lasts while the agent is blocked and for a window after its last blocked step
        W = self._window(dt)
        self._free = np.where(blocked, 0, self._free + 1) if self._free is not None else np.where(blocked, 0, W)
        L = self.LIVELOCK_WINDOWS * W
        self._hist.append(np.array(centers, dtype=float))
        while len(self._hist) > max(W, L) + 1:
            self._hist.popleft()
        # a livelock before any detour: blocked at each of the last L steps and moving (to and fro, too fast for
        # the stuck test) without getting anywhere: net displacement over them at most deadlock_ratio of what the
        # nominal speed covers in them
        idle = np.zeros(N, dtype=bool)
        blocked_for = self._bcount
        blocked_for[:] = np.where(blocked, blocked_for + 1, 0)  # consecutive blocked steps, this one included
        if len(self._hist) > L:
            cand = (blocked_for >= L) & ~detour & (count < W)
            if cand.any():
                k = np.flatnonzero(cand)
                moved = np.hypot(*(self._hist[-1][k] - self._hist[-1 - L][k]).T)
                idle[k[moved <= self.deadlock_ratio * L * dt * nominal_speed[k]]] = True
                self.stats["livelocks"] += int(np.count_nonzero(idle))
        detour[:] = (detour & (blocked | (self._free < W))) | (blocked & ((count >= W) | idle))
        dcount = self._dcount
        dcount[:] = np.where(detour, dcount + 1, 0)
        side[~detour] = 1.0
        self._traps[~detour] = 0
        # a detour that got nowhere in a window (net displacement at most deadlock_ratio of what the nominal
        # speed covers in it) is blocked on its side too: the other side for the next window
        flipped = 0
        if len(self._hist) > W:
            due = detour & (dcount >= W) & (dcount % W == 0)
            if due.any():
                k = np.flatnonzero(due)
                H = np.stack([self._hist[-1 - m][k] for m in range(W, -1, -1)])  # (W + 1, K, 2)
                moved = np.hypot(*(H[-1] - H[0]).T)
                steps = np.diff(H, axis=0)
                path = np.hypot(steps[..., 0], steps[..., 1]).sum(axis=0)
                reach = W * dt * nominal_speed[k]
                # a livelock: moving (at least a third of the nominal's way) without getting anywhere (at most
                # deadlock_ratio of it); an agent at rest in a jam waits for the jam to clear
                trapped = k[(moved <= self.deadlock_ratio * reach) & (path >= reach / 3.0)]
                side[trapped] = -side[trapped]
                self._traps[trapped] += 1
                flipped = int(trapped.size)
                self.stats["side_flips"] += flipped
        return flipped

    def _jammed(self, W: int) -> np.ndarray:
        """Agents whose detour got nowhere on both sides (two windows without net displacement), or has lasted
        ``JAM_WINDOWS`` windows of ``W`` steps (after :meth:`_detour_sides` of this step)."""
        return (self._traps >= 2) | (self._dcount >= self.JAM_WINDOWS * W)

    @staticmethod
    def _cluster(n: int, i: np.ndarray, j: np.ndarray, seed: np.ndarray, hops: int = 2, cap: int = 256) -> np.ndarray:
        """``seed`` and the agents within ``hops`` rows of it (growth stops beyond ``cap`` agents)."""
        inside = seed.copy()
        for _ in range(hops):
            grow = inside[i] | inside[j]
            new = inside.copy()
            new[i[grow]] = True
            new[j[grow]] = True
            if np.count_nonzero(new) > cap:
                break
            inside = new
        return inside

    def _joint_solve(self, cluster, i, j, Gi, Gj, half, xhat, radii):
        r"""One QP over the agents of ``cluster`` (the central filter's, clarabel): for pairs inside, the whole
        budget :math:`G_i x_i + G_j x_j \ge 2c_{ij}`; for pairs with one agent outside, that agent's half
        :math:`c_{ij}` (the other keeps its own); each tightened by 1e-7 (the solver's tolerance).
        Returns ``(agents, controls (K, 3))`` or ``None`` when the solve fails."""
        from ._agent_qp import bound_controls
        from .safety_filter import _sparse_solve

        N = cluster.shape[0]
        ag = np.flatnonzero(cluster)
        local = np.full(N, -1, dtype=np.int64)
        local[ag] = np.arange(ag.size)
        ci, cj = cluster[i], cluster[j]
        both = np.flatnonzero(ci & cj)
        only_i = np.flatnonzero(ci & ~cj)
        only_j = np.flatnonzero(cj & ~ci)
        three = np.arange(3)
        nb, ni, nj = both.size, only_i.size, only_j.size
        row_of = np.concatenate([np.repeat(np.arange(nb), 6), nb + np.repeat(np.arange(ni), 3),
                                 nb + ni + np.repeat(np.arange(nj), 3)])
        cols = np.concatenate([np.concatenate([3 * local[i[both]][:, None] + three, 3 * local[j[both]][:, None] + three],
                                              axis=1).ravel(),
                               (3 * local[i[only_i]][:, None] + three).ravel(),
                               (3 * local[j[only_j]][:, None] + three).ravel()])
        vals = np.concatenate([np.concatenate([Gi[both], Gj[both]], axis=1).ravel(), Gi[only_i].ravel(),
                               Gj[only_j].ravel()])
        rhs = np.concatenate([2.0 * half[both], half[only_i], half[only_j]]) + 1e-7
        n = ag.size
        ub = np.tile(self._ub, n)
        # priority to the agents that have farther to go: an agent resting on its goal yields at a tenth of the price
        speed = np.hypot(xhat[ag, 0], xhat[ag, 1])
        prio = np.clip(speed / max(self.speed_max, 1e-300), 0.1, 1.0)
        w = (self._weights(radii[ag]) * prio[:, None]).ravel()
        t0 = time.perf_counter()
        status, y = _sparse_solve(cols, vals, rhs, xhat[ag].ravel(), w, ub, self.v_max, row_of=row_of)
        self.stats["solve_seconds"] += time.perf_counter() - t0
        self.stats["joint_solves"] += 1
        if y is None:
            self.stats["joint_failures"] += 1
            return None
        y = bound_controls(np.clip(y, -ub, ub).reshape(n, 3), self.u_max, self.v_max, self.omega_max)
        return ag, y

    def _scales(self, radii: np.ndarray) -> np.ndarray:
        """:math:`\\sigma_i = \\sqrt{w_i}`, the scales of the heading-rate variables (kept for the same radii)."""
        key = getattr(self, "_sig_key", None)
        if key is not None and key[0] is radii:
            return key[1]
        sig = np.sqrt(self._weights(radii)[:, 2])
        if not radii.flags.writeable:  # the loop's radii, the same array at every step
            self._sig_key = (radii, sig)
        return sig

    # -- the step ------------------------------------------------------------
    def apply(self, ctx: StepContext, u: np.ndarray, u_phi: np.ndarray, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the filtered ``(u, u_phi)`` (see the module docstring)."""
        dt, state, N, prox, radii = self._begin(ctx)
        a = np.asarray(state.a, dtype=float)
        b = np.asarray(state.b, dtype=float)
        circle = a == b
        centers = np.asarray(state.positions, dtype=float)
        phi = np.asarray(state.headings, dtype=float)
        xhat = np.empty((N, 3))
        xhat[:, :2] = u
        xhat[:, 2] = u_phi
        x0 = self._bound(xhat)
        self.stats["steps"] += 1
        info = {"rows": 0, "violated": 0, "qp": 0, "active": 0, "frozen": 0, "backtracked": 0, "corrected": 0,
                "detour": 0, "solved": 0, "stopped": 0, "optimistic": 0, "flipped": 0,
                "joint": 0}
        self._info = info
        count, detour = self._liveness_memory(N)
        side = self._detour_sides(N)
        if N < 2:
            self._liveness_update(centers, dt, np.zeros(N, dtype=bool), x0[:, :2], x0[:, :2])
            return x0[:, :2].copy(), x0[:, 2].copy()

        # rows: the pairs whose half rows can bind or that can come within d_safe
        pd = prox.query(self.reach(radii))
        if len(pd):
            s = self.speed_max + radii * self.omega_max
            lim = self.d_safe + self.margin + 2.0 * np.maximum(s[pd.i], s[pd.j]) / self.gamma
            keep = pd.distance <= lim
            if not keep.all():
                pd = pd.subset(keep)
        P = len(pd)
        info["rows"] = P
        self.stats["rows"] += P
        self.stats["max_rows"] = max(self.stats["max_rows"], P)
        if P == 0:
            self._liveness_update(centers, dt, np.zeros(N, dtype=bool), x0[:, :2], x0[:, :2])
            return x0[:, :2].copy(), x0[:, 2].copy()
        i, j = pd.i, pd.j
        # the pairs' gradients (a circle's heading rate moves none of its points), the half budgets, and
        # the agents' rows grouped by agent (scaled variables z = (u, sigma * omega))
        sig = self._scales(radii)
        rows = assemble_rows(centers, i, j, pd.point1, pd.point2, pd.normal, pd.distance, circle, sig, x0,
                             self.gamma, self.d_safe, self.margin)
        Gi, Gj, half, ptr = rows["Gi"], rows["Gj"], rows["half"], rows["ptr"]
        owner, pair_of, G, other, G_other = rows["owner"], rows["pair_of"], rows["G"], rows["other"], rows["G_other"]
        viol_rows, viol_pair, need = rows["viol_rows"], rows["viol_pair"], rows["need"]
        s3 = sig * self.omega_max
        frozen = np.zeros(N, dtype=bool)
        corr = np.zeros(P)

        def half_rows() -> np.ndarray:
            return (half + 0.5 * corr)[pair_of]

        def row_values(x: np.ndarray) -> np.ndarray:
            z = x[owner]
            return G[:, 0] * z[:, 0] + G[:, 1] * z[:, 1] + G[:, 2] * z[:, 2] * sig[owner]

        info["violated"] = int(np.count_nonzero(viol_pair))
        # liveness: agents stuck for a window of steps go round their main blocker
        u_unbiased = x0[:, :2].copy()
        xhat_plain = xhat.copy()
        blocker, push, toward = main_blockers(N, i, j, pd.normal, u_unbiased, viol_pair)
        blocked = blocker >= 0
        go_round = detour & blocked
        if self.deadlock_bias > 0.0 and go_round.any():
            # go round: the nominal turned to its side (right, right-hand traffic, unless a window on that
            # side got the agent nowhere) by deadlock_bias x 90 degrees
            k = np.flatnonzero(go_round)
            right = side[k, None] * np.column_stack([xhat[k, 1], -xhat[k, 0]])
            ang = 0.5 * math.pi * min(self.deadlock_bias, 2.0)
            # the main blocker makes way: a sidestep off the blocked agent's line, on its own side
            bk = blocker[k]
            e = xhat[k, :2] / np.maximum(np.hypot(xhat[k, 0], xhat[k, 1]), 1e-300)[:, None]
            perp = np.column_stack([-e[:, 1], e[:, 0]])
            side = np.sign(np.einsum("pk,pk->p", perp, centers[bk] - centers[k]))
            side[side == 0] = 1.0
            yield_v = np.zeros((N, 2))
            np.add.at(yield_v, bk, 0.5 * self.speed_max * min(self.deadlock_bias, 1.0) * side[:, None] * perp)
            xhat[k, :2] = math.cos(ang) * xhat[k, :2] + math.sin(ang) * right
            xhat[:, :2] += yield_v
            x0 = self._bound(xhat)
            viol_rows = row_values(x0) < half_rows()
            need = np.zeros(N, dtype=bool)
            need[owner[viol_rows]] = True
            info["detour"] = int(k.size)
            self.stats["detours"] += int(k.size)

        x = x0.copy()
        # rows of the plan exchange: the pair's whole budget less the other agent's announced contribution

        def plan_rows() -> np.ndarray:
            contrib = np.einsum("pk,pk->p", G_other, x0[other])
            return 2.0 * (half + 0.5 * corr)[pair_of] - contrib

        def solve(agents_mask: np.ndarray, cons: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            ag = np.flatnonzero(agents_mask)
            out = x.copy()
            ok = np.zeros(N, dtype=bool)
            if not ag.size:
                return out, ok
            t0 = time.perf_counter()
            solve_into(ag, ptr, G, cons, xhat, sig, s3, frozen, self.u_max, self.v_max, self.omega_max, out, ok)
            self.stats["solve_seconds"] += time.perf_counter() - t0
            info["qp"] = 1
            info["solved"] += int(ag.size)
            self.stats["qp_solves"] += 1
            self.stats["agent_qps"] += int(ag.size)
            return out, ok

        def solve_safe(agents_mask: np.ndarray) -> None:
            """The conservative answer (equal split) for ``agents_mask``; failures stop."""
            out, ok = solve(agents_mask, half_rows())
            x[agents_mask] = out[agents_mask]
            stopped = int(np.count_nonzero(agents_mask & ~ok))
            info["stopped"] += stopped
            self.stats["agent_stops"] += stopped

        solve_safe(need)
        x_safe = x.copy()
        optimistic = np.zeros(N, dtype=bool)
        pair_need = 2.0 * half + corr

        def settle() -> None:
            """Send the agents of pairs whose joint first-order condition fails back to their conservative answers."""
            while True:
                lhs = np.einsum("pk,pk->p", Gi, x[i]) + np.einsum("pk,pk->p", Gj, x[j])
                fail = (lhs < pair_need - 1e-9 * (1.0 + np.abs(pair_need))) & (optimistic[i] | optimistic[j])
                if not np.any(fail):
                    return
                back = np.zeros(N, dtype=bool)
                back[i[fail]] = True
                back[j[fail]] = True
                back &= optimistic
                if (back & ~joint_agents).any():
                    back &= ~joint_agents  # exchanged plans go back before a jam's joint answer
                optimistic[back] = False
                x[back] = x_safe[back]

        joint_agents = np.zeros(N, dtype=bool)
        if self.exchange_plans and self.RECIPROCAL and np.any(need):
            # reciprocal split of the deficit (ORCA's): with the announced (bounded) nominals, the pair's
            # deficit is shared by urgency, each agent doing at least its nominal's part less its share
            urg = np.clip(np.hypot(x0[:, 0], x0[:, 1]) / max(self.speed_max, 1e-300), 0.1, 1.0)
            own = row_values(x0)
            contrib = np.zeros(P)
            np.add.at(contrib, pair_of, own)
            deficit = np.maximum(pair_need - contrib, 0.0)
            share = urg[other] / (urg[owner] + urg[other])
            out, ok = solve(need, own + share * deficit[pair_of])
            optimistic = need & ok
            x[optimistic] = out[optimistic]
            settle()
            # plan exchange for the others: every agent announces its (bounded) nominal, and takes the pair's
            # budget that its neighbour's announced plan leaves; kept only where the joint
            # first-order condition and then the exact verification hold
        if self.exchange_plans and np.any(need):
            rest = need & ~optimistic
            if rest.any():
                out, ok = solve(rest, plan_rows())
                took = rest & ok
                x[took] = out[took]
                optimistic |= took
                settle()
        # a jam: a detour that neither side resolves, or that goes on round a blocker at rest (its nominal at most
        # a tenth of the top speed: on its goal)
        resting = np.hypot(u_unbiased[:, 0], u_unbiased[:, 1]) <= 0.1 * self.speed_max
        jam = self._jammed(self._window(dt)) & blocked
        jam[jam] = resting[blocker[jam]]
        if self.joint_jams and jam.any():
            # a jam that neither side of the detour resolves: its agents and their neighbours negotiate one joint
            # QP (whole budgets inside, halves towards the others), kept as the exchanged plans are
            cluster = self._cluster(N, i, j, jam)
            # the nominal of the joint QP: the plain one, the jammed agents stepping to the right of their
            # main blocker as in the central filter
            xj = xhat_plain.copy()
            k = np.flatnonzero(jam)
            xj[k, :2] += self.deadlock_bias * push[k, None] * np.column_stack([toward[k, 1], -toward[k, 0]])
            joint = self._joint_solve(cluster, i, j, Gi, Gj, half, xj, radii)
            if joint is not None:
                ag, y_joint = joint
                x[ag] = y_joint
                optimistic[ag] = True
                joint_agents[ag] = True
                settle()
                info["joint"] = int(np.count_nonzero(optimistic & cluster))
        info["optimistic"] = int(np.count_nonzero(optimistic))

        # exact verification of the next state: correct, then freeze rotations, then backtrack
        d_now = pd.distance
        required = np.minimum(self.d_safe, d_now)
        pairs = None
        sigma = np.ones(N)
        halvings = np.zeros(N, dtype=np.int64)
        corrections = 0
        d1 = np.empty(P)
        p1 = np.empty((P, 2))
        p2 = np.empty((P, 2))
        n1 = np.empty((P, 2))
        ov1 = np.zeros(P, dtype=bool)
        check = np.ones(P, dtype=bool)  # pairs whose next state must be (re-)evaluated
        swept_ok = np.ones(P, dtype=bool)
        w_geo = np.zeros(N)
        rounds = 0
        while True:
            rounds += 1
            y = sigma[:, None] * x
            w_geo[:] = np.where(circle, 0.0, y[:, 2])
            q = np.flatnonzero(check)
            if q.size:
                c1 = centers + dt * y[:, :2]
                h1 = phi + dt * y[:, 2]
                res = exact_pair_distances(c1, a, b, h1, i[q], j[q])
                d1[q], p1[q], p2[q], n1[q], ov1[q] = res.distance, res.point1, res.point2, res.normal, res.overlap
                turning_q = (w_geo[i[q]] != 0.0) | (w_geo[j[q]] != 0.0)
                swept_ok[q] = True
                if turning_q.any():
                    t = q[turning_q]
                    if pairs is None:
                        pairs = np.stack([i, j], axis=1)
                    sw = sweep_min_distance(centers, phi, a, b, y[:, :2], y[:, 2], dt, pairs[t], d_now[t], d1[t],
                                            tol=self.contact_tol)
                    swept_ok[t] = ~(sw["collided"] | sw["uncertified"])
            turning = (w_geo[i] != 0.0) | (w_geo[j] != 0.0)
            bad = (d1 < required) | ~swept_ok
            if not np.any(bad):
                break
            agents_bad = np.zeros(N, dtype=bool)
            agents_bad[i[bad]] = True
            agents_bad[j[bad]] = True
            back = agents_bad & optimistic
            if np.any(back):
                # an exchanged plan that fails the exact check: back to the conservative answer
                optimistic &= ~back
                x[back] = x_safe[back]
                check = back[i] | back[j]
                continue
            tb = bad & turning
            if np.any(tb) and corrections < self.max_corrections:
                # second-order correction of the failing turning pairs; re-solve their agents
                lin = d_now + dt * (np.einsum("pk,pk->p", Gi, y[i]) + np.einsum("pk,pk->p", Gj, y[j]))
                defect = np.maximum(lin - d1, required - d1)
                corr[tb] += np.maximum(defect[tb], 0.0) / dt
                again = np.zeros(N, dtype=bool)
                again[i[tb]] = True
                again[j[tb]] = True
                sigma[again] = 1.0
                halvings[again] = 0
                solve_safe(again)
                x_safe[again] = x[again]
                corrections += 1
                info["corrected"] = corrections
                self.stats["corrections"] += 1
                check = again[i] | again[j]
                continue
            turning_bad = np.zeros(N, dtype=bool)
            turning_bad[i[tb]] = w_geo[i[tb]] != 0.0
            turning_bad[j[tb]] |= w_geo[j[tb]] != 0.0
            turning_bad &= ~frozen
            if np.any(turning_bad):
                # the rotation made the linearisation optimistic: hold those headings and re-solve
                frozen |= turning_bad
                sigma[turning_bad] = 1.0
                halvings[turning_bad] = 0
                solve_safe(turning_bad)
                x[frozen, 2] = 0.0
                x_safe[turning_bad] = x[turning_bad]
                info["frozen"] = int(np.count_nonzero(frozen))
                check = turning_bad[i] | turning_bad[j]
                continue
            # backtrack: halve the controls of the agents of failing pairs, then stop them
            move = agents_bad & (sigma > 0.0)
            halvings[move] += 1
            sigma[move] = np.where(halvings[move] > self.max_backtracks, 0.0, sigma[move] * 0.5)
            info["backtracked"] = int(np.count_nonzero(sigma < 1.0))
            check = move[i] | move[j]
            if not np.any(move):  # pragma: no cover - pairs of agents at rest keep their distance
                raise RuntimeError("decentralised filter: a pair of agents at rest failed the verification")
        self.stats["backtracks"] += int(np.count_nonzero(sigma < 1.0))
        self.stats["frozen"] += int(np.count_nonzero(frozen))
        if info["qp"]:
            lhs = row_values(y)
            cb = half_rows()
            info["active"] = int(np.count_nonzero(lhs <= cb + 1e-7 * (1.0 + np.abs(cb))))
        u_out, w_out = y[:, :2].copy(), y[:, 2].copy()
        info["flipped"] = self._liveness_update(centers, dt, blocked, u_unbiased, u_out)
        ctx.cache["next_state"] = {"u": u_out, "u_phi": w_out, "pairs": PairDistances(i, j, d1, p1, p2, n1, ov1)}
        return u_out, w_out
