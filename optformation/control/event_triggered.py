r"""Event-triggered, probability-driven formation control (thesis Chapter 4).

Each agent :math:`E_i` has its own event sequence :math:`t_0^i, t_1^i,
\dots`.  At an event it receives the others' states and velocities,
recomputes its control (4.18), its collision time (4.8)-(4.12, Remark 4) and
its deviation time (4.13)-(4.16, Remark 5), and sets its Timer (4.17);
between events its control is held.  The simulation loop of
:mod:`optformation.simulation` steps with the minimum time unit
:math:`\Delta t`; :class:`EventTriggeredController` models every agent's
event sequence inside that loop and reports the event instants through
:meth:`~EventTriggeredController.info` and its :attr:`~EventTriggeredController.log`.

The event scheme as implemented
-------------------------------
At step :math:`k` (time :math:`t = k\Delta t`):

1. *Timer.*  Every Timer decreases by ``timer_decrement`` (the thesis's
   :math:`dt`) per step since it was last set.
2. *Trigger (4.17).*  Agent :math:`i` has an event when
   :math:`Timer_i \le T_i^{ref}` (and at :math:`t_0`, every agent).  At most
   one event per agent and step, so two events of one agent are at least
   :math:`\Delta t` apart: the scheme is Zeno-free by construction (Section
   4.3.2).
3. *Control (4.18).*  With :math:`f_i^{F^s}` the agent's slot under the
   current mapping, the nominal control is
   :math:`u_i^0 = \gamma (f_i^{F^s} - p_i^c)`.  The agent is *stuck* when,
   with :math:`u_i^0` and the others' velocities, some agent of its collision
   set (moving directions crossed, eq. 4.8) would be met within the reference
   time: :math:`\alpha\,\tau_i^{col} < T_i^{ref}` ("too close").  A stuck
   agent draws :math:`\theta_i \sim U(-\theta_{max}, \theta_{max})` from the
   seeded generator and uses :math:`u_i = \gamma R(\theta_i)(f_i^{F^s} -
   p_i^c)`; otherwise :math:`\theta_i = 0`.
4. *Timer (4.17).*  :math:`Timer_i = \min(\alpha\tau_i^{col}, t_i^{dev})`
   with the new control, where :math:`\tau_i^{col}` is the collision time
   (:func:`collision_times`, or :func:`time_of_impact` with
   ``collision_time="toi"``) and :math:`t_i^{dev} = \beta
   d_i^{dev}/|u_i|` (:func:`deviation_time`).  The next event is then the
   first step at which the decreasing Timer reaches :math:`T_i^{ref}`:
   after :math:`q_i = \max(1, \lceil (Timer_i - T_i^{ref}) /
   dt\rceil)` steps, so :math:`T_i^{ref}` is the time margin kept before a
   predicted collision or deviation.
5. *Group update of (4.17).*  The agents without an event receive the new
   controls (the event's communication) and refine their Timers with them:
   :math:`Timer_j \leftarrow \min(Timer_j, \alpha\tau_{ji})` for the new
   collision times :math:`\tau_{ji}` with the agents :math:`i` that just
   changed their controls.  Their controls stay held; their next event is
   advanced when a collision is now predicted sooner.
6. *Theorem 2.*  The bound (4.28) on :math:`\gamma` is evaluated with
   :math:`q_i` (:func:`theorem2_bound`) and recorded next to the
   :math:`\gamma` used.

Agents with an event at the same step decide together: the stuck test of
each uses the others' held velocities and the nominal controls of the other
agents with an event (the newest information), and the final collision times
use everybody's final controls.

``collision_time="toi"`` replaces (4.9)-(4.12) by the exact time of impact
(:func:`time_of_impact`: conservative advancement with the exact distance,
over every pair, with the heading rates of the step: with ``rotation``,
Algorithm 9's increments of the agents with an event are evaluated by the
controller first (:func:`optformation.thesis.rotation_ch4.algorithm9_increments`,
handed to the rotation step through the cache) and enter as the rates
:math:`\bar u_{\phi_i}(\zeta)/\Delta t` during the step).  With headings
held, the two coincide for the pairs of the collision set; they differ by the
set (4.8), which drops parallel controls, and by the heading rates.

Collision geometry, exactly
---------------------------
Under a held relative velocity :math:`v = u_j - u_i` (of :math:`E_j`
relative to :math:`E_i`), :math:`E_j + t v` meets :math:`E_i` iff
:math:`t v \in K = E_i - E_j`, whose support function is
:math:`h_K(n) = h_i(n) + h_j(-n)`.  Since :math:`t v \in K` iff
:math:`t\,(n\cdot v) \le h_K(n)` for every unit :math:`n`,

.. math::

    t_{enter} = \max_{n\cdot v < 0} \frac{h_K(n)}{n\cdot v},\qquad
    t_{exit} = \min_{n\cdot v > 0} \frac{h_K(n)}{n\cdot v}.

With :math:`\hat v = v/|v|` and :math:`w \perp \hat v`, the first is
:math:`-\min_\tau h_K(-\hat v + \tau w)/|v|`, a convex minimisation in
:math:`\tau`; its optimality condition :math:`w\cdot s_K(n) = 0` (the support
point :math:`s_K(n) = s_i(n) - s_j(-n)` lies on the line
:math:`\mathbb R v`) is monotone in the angle of :math:`n` and is solved by a
safeguarded Newton method on the support points of
:mod:`optformation.geometry`.  At the optimum :math:`n^*` the points
:math:`p_i = s_i(n^*)` and :math:`p_j = s_j(-n^*)` have parallel tangents
(common normal :math:`n^*`) and :math:`p_i - p_j = t_{enter} v` is parallel to
:math:`v`: they are exactly the points of eq. (4.9), and
:math:`d^{col}_{ij} = t_{enter}|v|` is the collision distance (4.10).

Thesis notes
------------
Thesis note: (4.9) as printed has typos: the quadratic forms read
:math:`[x_i, y_i, 1] A_i [x_i, x_i, 1]^T` and :math:`[x_j, y_j, 1] A_j [y_j,
y_j, 1]^T`; they are read as :math:`[x, y, 1] A [x, y, 1]^T = 0` (the point
lies on the ellipse, eq. 4.1).  The system has several solutions (the
entering and the leaving contact, and none when the line misses); the
collision distance is the one of first contact, computed exactly as above.
When the pair never collides along :math:`v` (the line :math:`\mathbb R v`
misses :math:`K`, :math:`t_{exit} < 0`, i.e. the agents separate, or
:math:`v = 0`) the collision distance and time are infinite; overlapping
agents have collision distance and time 0.

Thesis note: the collision set (4.8) keeps :math:`E_j` when
:math:`0 < \varphi_{ij} < 180^\circ`, :math:`\varphi_{ij}` the angle between
:math:`u_i` and :math:`u_j`: "moving directions crossed".  Read literally it
drops agents moving exactly in parallel (same or opposite direction) and
leaves the angle undefined when a control is zero.  The literal test is kept
for parallel controls (it is what distinguishes the thesis's collision time
from the exact time of impact, which tests every pair), and a standing agent
(zero control) is in the collision set of every moving agent: it can be hit
from any direction.

Thesis note: Algorithm 7's loop condition (line 13) is printed
:math:`\sum_{i=1}^{0} |d_s - p_i^c| > 0`; it is read as "while the total
distance to the mapped formation (4.30) exceeds a tolerance"
(:meth:`EventTriggeredController.converged`, the loop's ``tol``).

Thesis note: the Timer decreases between events by the formula
:math:`Timer - \frac{t - t_k^i}{\Delta t} dt`, i.e. by :math:`dt` per
:math:`\Delta t` (Algorithm 7, line 29: ``Timer = Timer - dt``);
:math:`dt` is ``timer_decrement`` (default :math:`\Delta t`, so that the Timer
counts down the time left).  Lines 15-16 ("if Timer <= 0 then calculate the
control") and 18-21 (recompute the times every iteration) would need the
others' states between events, contradicting "agents only need to receive
the state and velocity information in accordance with their own event
sequence"; the trigger is (4.17) applied to the decreasing Timer, and the
times are recomputed at events only (an agent's own, and, for the collision
times, the events whose new controls it receives; next note).

Thesis note: (4.17) compares :math:`\min(\tilde\tau_i^{col}, t_i^{dev})` with
:math:`T_i^{ref}`, the agent's own entry of :math:`T^{ref}` (printed as the
whole column :math:`T^{ref}`).  (4.17) is written at :math:`t_k^i` with the
collision-time vector :math:`\tilde\tau^{col}(t_k^i)` of the whole group:
at agent :math:`i`'s event the group's collision times change with
:math:`u_i`, and the other agents, which receive :math:`u_i` with the event's
communication, lower their Timers accordingly (step 5 of the scheme).
Without it (``group_update=False``) an agent learns of another's new
velocity only at its own next event: in Example 2 a fast agent then drives
into a slow one that sees it coming but cannot escape it (a collision with
seed 0).

Thesis note: "stuck" is "when two or more agents are too close to each other
and their moving directions are crossed" (Sections 4.1, 4.3.2).  "Crossed"
is membership of the collision set (4.8); "too close" is read in the
scheme's own unit, time: the scaled collision time under the nominal
control is below the reference time, :math:`\alpha\tau_i^{col} <
T_i^{ref}` (the trigger would fire again at once).  One angle is drawn per
event (``stuck_draws = 1``), unchecked, as printed; a stuck agent keeps
triggering every :math:`\Delta t` and so draws again at each step until it
is free.  This random walk is not a guarantee: the time-triggered run of
Example 1 (every agent re-plans every step with the same rule) collides;
``stuck_draws > 1`` keeps the first angle that frees the agent.

Thesis note: Theorem 2 states the bound with :math:`2p\Delta t\,C_a` in the
denominator and defines a coefficient :math:`q` that the statement never
uses; the proof (4.21), (4.28) has :math:`q = (t_{k+1}^i - t_k^i)/\Delta t`,
so :math:`p` is read as :math:`q`.  See :func:`theorem2_bound` for the other
readings (the sign of the :math:`\sin\theta` terms, the factor 2, the sum
over agents).

Thesis note: Section 4.4, Example 2 says "the mapping adaptive algorithm
given in Algorithm 2"; Chapter 4's mapping algorithm is Algorithm 8
(mapping ``"nearest"``).

References
----------
.. [1] Y. Liu, *Formation Control and Reconfiguration Strategy of
   Multi-Agent Systems*, PhD thesis, University of Adelaide, Chapter 4
   (eqs. 4.8-4.18, Theorem 2, Algorithms 7-9).
.. [2] D. V. Dimarogonas, E. Frazzoli and K. H. Johansson, "Distributed
   event-triggered control for multi-agent systems", IEEE Trans. Automatic
   Control 57 (2012) 1291-1297.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validate import as_array, as_choice, as_float, as_int, as_rng
from ..errors import ValidationError
from ..params import Ch4Params
from .. import kinematics
from .. import registry
from .._deprecated import moved
from .base import AgentState, Controller, StepContext

__all__ = [
    "deviation_distance",
    "deviation_time",
    "theorem2_bound",
    "theorem2_bounds_per_agent",
    "EventTriggeredController",
    "EventLog",
    "TRIGGERS",
]

#: how an agent's control updates are triggered
TRIGGERS: tuple[str, ...] = ("event", "time")

_HALF_PI = 0.5 * math.pi


# ---------------------------------------------------------------------------
# collision set, deviation, Theorem 2
# ---------------------------------------------------------------------------

def deviation_distance(p: Any, f: Any, u: Any) -> np.ndarray:
    r"""Deviation distance (4.13)-(4.14): where the ray along :math:`u_i` leaves the deviation circle.

    The deviation circle of :math:`E_i` has centre :math:`f_i^{F^s}` and
    radius :math:`r_i = |f_i^{F^s} - p_i^c|` (matrix :math:`B_i`), so the
    centre lies on it; the ray :math:`p_i^c + s e_i`, :math:`e_i =
    u_i/|u_i|`, meets it again at

    .. math::

        d_i^{dev} = \max(0,\ 2\, e_i\cdot(f_i^{F^s} - p_i^c)),

    0 when the control points out of the circle (or is zero).
    """
    P = np.atleast_2d(as_array("p", p))
    Fp = np.atleast_2d(as_array("f", f))
    U = np.atleast_2d(as_array("u", u))
    sp = np.hypot(U[:, 0], U[:, 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        e = U / np.where(sp > 0, sp, 1.0)[:, None]
    d = 2.0 * np.einsum("ij,ij->i", e, Fp - P)
    return np.where(sp > 0, np.maximum(d, 0.0), 0.0)


def deviation_time(p: Any, f: Any, u: Any, beta: float) -> np.ndarray:
    r"""Deviation time (4.16): :math:`t_i^{dev} = \beta\, d_i^{dev}/|u_i|` (``inf`` for a zero control).

    With :math:`\theta_i = 0` it is :math:`2\beta/\gamma` whatever the
    distance (the agent would pass its slot and leave the circle at the
    antipode); a rotated control gives :math:`2\beta\cos\theta_i/\gamma`.
    """
    beta = as_float("beta", beta, low=0.0, high=1.0, low_open=True, high_open=True)
    U = np.atleast_2d(as_array("u", u))
    sp = np.hypot(U[:, 0], U[:, 1])
    d = deviation_distance(p, f, U)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(sp > 0, beta * d / np.where(sp > 0, sp, 1.0), np.inf)


def _rot(theta: np.ndarray, x: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * x[:, 0] - s * x[:, 1], s * x[:, 0] + c * x[:, 1]], axis=1)


def theorem2_bound(
    positions: Any,
    desired: Any,
    desired_next: Any = None,
    theta: Any = 0.0,
    q: float = 1.0,
    dt: float = 0.01,
    *,
    exact: bool = False,
) -> float:
    r"""The bound (4.28) of Theorem 2 on :math:`\gamma`.

    With :math:`l_i = |f_i^{F^s}(t_k) - p_i^c(t_k)|`, :math:`f_i' =
    f_i^{F^s}(t_{k+1})` (default: the same slots) and :math:`d_i = f_i^{F^s} -
    p_i^c`,

    .. math::

        C_a = 2\sum_i l_i^2,\quad
        C_b = -2\sum_i (f_i' - p_i^c)\cdot R(\theta_i)\,d_i,\quad
        C_c = \sum_i \bigl(|p_i^c - f_i'|^2 - l_i^2\bigr),

        0 < \gamma \le \frac{-C_b + \sqrt{C_b^2 - 4C_aC_c}}{2q\Delta t\,C_a}
        \qquad (4.28).

    Parameters
    ----------
    positions, desired, desired_next : array_like, shape (N, 2) or (2,)
    theta : float or array_like (N,)
        Probability rotation angles of the controls (radians).
    q : float
        :math:`q = (t_{k+1} - t_k)/\Delta t`, the event interval in steps (> 0).
    dt : float
        :math:`\Delta t` (> 0).
    exact : bool
        Return instead the largest :math:`\gamma` for which
        :math:`\sum_i l_i^2(t_{k+1}) \le \sum_i l_i^2(t_k)` holds exactly:
        the root of :math:`\tfrac12 C_a\eta^2 + C_b\eta + C_c` (twice the
        thesis's bound when the slots do not change).

    Returns
    -------
    float
        The bound; ``inf`` when every :math:`l_i = 0`; NaN when no
        :math:`\gamma > 0` satisfies it (negative discriminant or the
        right-hand side :math:`\le 0`).

    Notes
    -----
    Thesis note: the statement has :math:`2p\Delta t` in the denominator and
    defines an unused :math:`q`; the proof's (4.28) has :math:`2q\Delta t`.

    Thesis note: the printed :math:`C_b` carries the :math:`\sin\theta_i`
    terms with the signs of :math:`R(-\theta_i)` (and one garbled factor,
    read as :math:`(x_i^{F^s} - x_{i0})`); the expansion of
    :math:`|f_i' - p_i - \eta R(\theta_i) d_i|^2` gives the signs above,
    which agree with the printed ones for :math:`\theta_i = 0`.

    Thesis note: the proof works with squared distances: (4.28) makes
    :math:`C_a\eta^2 + C_b\eta + C_c \le 0`, which implies
    :math:`\sum l_i^2(t_{k+1}) - \sum l_i^2(t_k) = \tfrac12 C_a\eta^2 + C_b\eta
    + C_c \le -\tfrac12 C_a \eta^2 \le 0` (:math:`\eta = q\Delta t\gamma`):
    a sufficient condition, and for the sum of squares rather than the sum of
    distances the theorem states.  With unchanged slots it is
    :math:`\gamma q\Delta t \le \cos\theta` (no overshoot of the slot).

    Thesis note: the theorem sums over all agents but the event intervals
    :math:`t_{k+1}^i - t_k^i` are per agent; the controller evaluates it per
    agent at each event (``N = 1``), with that agent's :math:`q_i` and
    :math:`\theta_i`: the per-agent conditions together imply the group's.
    """
    P = np.atleast_2d(as_array("positions", positions))
    Fd = np.atleast_2d(as_array("desired", desired))
    Fn = Fd if desired_next is None else np.atleast_2d(as_array("desired_next", desired_next))
    if P.shape != Fd.shape or P.shape != Fn.shape or P.shape[1] != 2:
        raise ValidationError("desired", desired, f"must have the shape of positions {P.shape}")
    th = np.broadcast_to(as_array("theta", theta), (P.shape[0],)).astype(float)
    q = as_float("q", q, positive=True)
    dt = as_float("dt", dt, positive=True)
    d = Fd - P
    l2 = np.einsum("ij,ij->i", d, d)
    Ca = 2.0 * l2.sum()
    if Ca == 0.0:
        return math.inf
    Cb = -2.0 * float(np.einsum("ij,ij->", Fn - P, _rot(th, d)))
    Cc = float(np.einsum("ij,ij->", P - Fn, P - Fn) - l2.sum())
    a = 0.5 * Ca if exact else Ca
    disc = Cb * Cb - 4.0 * a * Cc
    if disc < 0:
        return math.nan
    eta = (-Cb + math.sqrt(disc)) / (2.0 * a)
    if not eta > 0:
        return math.nan
    return eta / (q * dt)


def theorem2_bounds_per_agent(positions, desired, theta, q, dt, *, exact: bool = False) -> np.ndarray:
    r"""(4.28) for each agent alone (``N = 1`` sums), vectorised; slots unchanged.

    Each entry equals ``theorem2_bound(positions[i], desired[i], None,
    theta[i], q[i], dt, exact=exact)``; the formula's coefficients are
    :math:`C_a = 2l_i^2`, :math:`C_b = -2 d_i\cdot R(\theta_i) d_i`,
    :math:`C_c = 0`.
    """
    P = np.atleast_2d(np.asarray(positions, float))
    Fd = np.atleast_2d(np.asarray(desired, float))
    th = np.broadcast_to(np.asarray(theta, float), (P.shape[0],))
    q = np.broadcast_to(np.asarray(q, float), (P.shape[0],))
    d = Fd - P
    l2 = np.einsum("ij,ij->i", d, d)
    Ca = 2.0 * l2
    Cb = -2.0 * np.einsum("ij,ij->i", d, _rot(th, d))
    Cc = np.zeros_like(l2)
    a = 0.5 * Ca if exact else Ca
    disc = Cb * Cb - 4.0 * a * Cc
    with np.errstate(divide="ignore", invalid="ignore"):
        eta = (-Cb + np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
        out = eta / (q * float(dt))
    out = np.where((disc < 0) | ~(eta > 0) | ~np.isfinite(q), np.nan, out)
    return np.where(Ca == 0.0, np.inf, out)


# ---------------------------------------------------------------------------
# the controller
# ---------------------------------------------------------------------------

@dataclass
class EventLog:
    """Everything the controller decided, step by step and event by event.

    Attributes
    ----------
    steps : list of int
        The steps the controller was called at.
    events : list of ndarray of bool (N,)
        Which agents had an event at each step.
    u : list of ndarray (N, 2)
        The held controls after each step's events.
    timer : list of ndarray (N,)
        The Timers after each step's events (before the next decrement).
    records : list of dict
        One per event: ``step``, ``t``, ``agent``, ``u``, ``theta``,
        ``stuck``, ``tau_col`` (the collision time; ``inf`` when no collision
        within the time that matters), ``collision_distance``, ``partner``
        (the agent that sets ``tau_col``, -1 if none), ``t_dev``,
        ``timer``, ``q`` (steps to the planned next event), ``gamma``,
        ``gamma_bound`` (Theorem 2, (4.28)) and ``gamma_bound_exact``.
    """

    steps: list = field(default_factory=list)
    events: list = field(default_factory=list)
    u: list = field(default_factory=list)
    timer: list = field(default_factory=list)
    records: list = field(default_factory=list)

    def event_matrix(self) -> np.ndarray:
        """``(T, N)`` bool: events per step and agent."""
        return np.array(self.events, dtype=bool)

    def event_counts(self) -> np.ndarray:
        """Events per agent, ``(N,)``."""
        return self.event_matrix().sum(axis=0) if self.events else np.zeros(0, dtype=int)

    def event_steps(self, agent: int) -> np.ndarray:
        """The steps at which ``agent`` had an event."""
        E = self.event_matrix()
        return np.asarray(self.steps)[E[:, agent]] if E.size else np.zeros(0, dtype=int)


class EventTriggeredController(Controller):
    r"""Event-triggered, probability-driven control of thesis Chapter 4 (Algorithm 7).

    See the module docstring for the scheme and the Thesis notes.

    Parameters
    ----------
    params : Ch4Params, optional
        The method's parameters (default ``Ch4Params()``); ``**overrides``
        replace fields (validated again, e.g. ``alpha=0.9``).
    trigger : {"event", "time"}
        ``"event"``: the event-triggered scheme; ``"time"``: every agent
        updates its control at every step (the time-triggered baseline with
        the same step), with the same control law and stuck rule.
    seed : int or Generator, optional
        Stream of the random rotation angles and of a drawn ``T_ref``;
        ``None`` uses the run's generator passed to :meth:`reset`.
    tol : float
        Formation tolerance of :meth:`converged` (Algorithm 7, line 13).
    stuck_draws : int
        Angles drawn per event when stuck (>= 1): the first that frees the
        agent is kept, else the one with the latest collision.  1 (default)
        is the thesis: one angle, unchecked.
    group_update : bool
        At an event, the other agents refine their Timers with the new
        controls ((4.17) read for the group; module docstring).  Default
        True; False is the strictly per-agent reading.

    Notes
    -----
    ``collision_time="thesis"`` uses the collision set (4.8) and the exact
    collision distance along the relative velocity (:func:`collision_times`);
    ``"toi"`` tests every pair with the exact time of impact under the held
    velocities and heading rates (:func:`time_of_impact`).  Only collision
    times that can matter are computed exactly: pairs whose bounding discs
    do not meet before the horizon (:math:`T^{ref}_i/\alpha` for the stuck
    test, :math:`t_i^{dev}/\alpha` for the Timer) are skipped, so a reported
    ``tau_col`` of ``inf`` means "no collision before the deviation time".

    The controller writes ``ctx.cache["ch4"]`` (events, controls, collision
    sets) for :class:`optformation.thesis.rotation_ch4.Algorithm9Rotation`.
    With ``params.rotation`` it also evaluates Algorithm 9 for the agents
    with an event (``ctx.cache["ch4"]["algorithm9"]``), which the rotation
    step then applies without recomputing it; pair the two (as
    :func:`build_parts` does).

    Examples
    --------
    >>> from optformation.problem import load_problem           # doctest: +SKIP
    >>> pr = load_problem("problems/thesis/ch4-example1.toml")  # doctest: +SKIP
    >>> result, ctrl = run_variant(pr, "thesis")                # doctest: +SKIP
    >>> ctrl.event_counts(), result.collided                     # doctest: +SKIP

    Attributes
    ----------
    log : EventLog
        Events per step, held controls, Timers and one record per event
        (with Theorem 2's bound).
    T_ref : ndarray (N,)
        The reference times in use (set by :meth:`reset`).
    step_heading_rates : ndarray (N,)
        The heading rates of the last step (Algorithm 9's increments over
        :math:`\Delta t` of the agents with an event, 0 elsewhere), used by
        ``collision_time="toi"``.
    """

    name = "event-triggered"
    #: slots are absolute positions (the formation error is not taken up to translation)
    displacement = False

    def __init__(
        self,
        params: Ch4Params | None = None,
        *,
        trigger: str = "event",
        seed: Any = None,
        tol: float = 1e-3,
        stuck_draws: int = 1,
        group_update: bool = True,
        **overrides,
    ):
        if params is None:
            params = Ch4Params(**overrides)
        elif not isinstance(params, Ch4Params):
            raise ValidationError("params", params, "must be a Ch4Params")
        elif overrides:
            params = params.replace(**overrides)
        self.params = params
        self.trigger = as_choice("trigger", trigger, TRIGGERS)
        if seed is not None:
            as_rng(seed)
        self._seed = seed
        self.tol = as_float("tol", tol, positive=True)
        self.stuck_draws = as_int("stuck_draws", stuck_draws, low=1)
        if not isinstance(group_update, (bool, np.bool_)):
            raise ValidationError("group_update", group_update, "must be True or False")
        self.group_update = bool(group_update)
        self.log = EventLog()
        self._n = None
        self.step_heading_rates: np.ndarray | None = None

    # -- lifecycle ------------------------------------------------------------
    def reset(self, state: AgentState, formation: np.ndarray, rng: np.random.Generator) -> None:
        n = state.n
        self._n = n
        p = self.params
        self.rng = as_rng(self._seed) if self._seed is not None else rng
        self.T_ref = p.T_ref_array(n, self.rng if self._seed is None else self._seed)
        self.u = np.zeros((n, 2))
        self.theta = np.zeros(n)
        self.timer = np.full(n, -np.inf)  # everybody triggers at t_0
        self._timer0 = self.timer.copy()
        self._timer_step = np.zeros(n, dtype=np.int64)
        self.last_event = np.full(n, -1, dtype=np.int64)
        self.step_heading_rates = np.zeros(n)
        self._dt = None
        self._step = None
        self._events = np.zeros(n, dtype=bool)
        self._counts = np.zeros(n, dtype=np.int64)
        self._last_records: list = []
        self.log = EventLog()

    def _check(self, ctx: StepContext):
        if self._n is None or ctx.state.n != self._n:
            self.reset(ctx.state, ctx.formation, ctx.rng)

    # -- Controller interface --------------------------------------------------
    def desired(self, ctx: StepContext) -> np.ndarray:
        """The mapped slots :math:`f_i^{F^s}` (4.6)."""
        return np.asarray(ctx.formation, dtype=float)[np.asarray(ctx.mapping)]

    def converged(self, ctx: StepContext, desired: np.ndarray) -> bool:
        """Algorithm 7, line 13: :math:`\\sum_i |f_i^{F^s} - p_i^c| \\le` ``tol`` (eq. 4.30)."""
        d = desired - ctx.state.positions
        return bool(np.hypot(d[:, 0], d[:, 1]).sum() <= self.tol)

    def control(self, ctx: StepContext, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The held controls ``(u, u_phi)`` after this step's events (``u_phi`` is 0;
        the heading rule is the rotation step)."""
        self._check(ctx)
        k = int(ctx.state.step)
        if self._step == k:  # called twice in one step: same answer
            return self.u.copy(), np.zeros(self._n)
        self._dt = float(ctx.dt)
        p = self.params
        dec = p.timer_decrement
        first = self._step is None
        if not first:
            # Timer(t) = Timer(t_ref) - (t - t_ref)/dt * dec, t_ref its last setting
            self.timer = self._timer0 - dec * (k - self._timer_step)
        self._step = k
        if first or self.trigger == "time":
            events = np.ones(self._n, dtype=bool)
        else:
            events = self.timer <= self.T_ref * (1.0 + 1e-12)
        self._events = events
        self._counts += events
        self._last_records = []
        ids = np.flatnonzero(events)
        info = {}
        if ids.size:
            info = self._update(ctx, desired, ids)
        ctx.cache["ch4"] = {
            "events": events.copy(),
            "u": self.u.copy(),
            "collision_set": kinematics.collision_set(self.u),
            "params": p,
            **info,
        }
        self.log.steps.append(k)
        self.log.events.append(events.copy())
        self.log.u.append(self.u.copy())
        self.log.timer.append(self.timer.copy())
        return self.u.copy(), np.zeros(self._n)

    def events_at(self, step: int) -> np.ndarray | None:
        """The agents that had an event at ``step`` (bool ``(N,)``), or ``None`` if that step was not computed last.

        For a rotation step (Algorithm 9) that acts at the agents' events.
        """
        if self._step is None or self._step != step:
            return None
        return self._events.copy()

    def info(self) -> dict[str, Any]:
        """Diagnostics of the last step decided by :meth:`control`.

        ``events`` (bool (N,)), ``n_events`` (events so far per agent),
        ``timer``, ``theta``, ``tau_col`` and ``gamma_bound`` (NaN for agents
        without an event), ``gamma``.  The simulation records ``info()`` at
        each state before calling :meth:`control`, so its row ``k`` holds the
        decisions of step ``k - 1``; :attr:`log` is aligned with the steps.
        """
        if self._n is None:
            return {}
        nan = np.full(self._n, np.nan)
        bound = nan.copy()
        tau = nan.copy()
        for r in self._last_records:
            bound[r["agent"]] = r["gamma_bound"]
            tau[r["agent"]] = r["tau_col"]
        return {
            "events": self._events.copy(),
            "n_events": self._counts.copy(),
            "timer": self.timer.copy(),
            "theta": self.theta.copy(),
            "tau_col": tau,
            "gamma": self.params.gamma,
            "gamma_bound": bound,
        }

    # -- the event update --------------------------------------------------------
    def _pair_times(self, state: AgentState, U: np.ndarray, ids: np.ndarray, horizon: np.ndarray,
                    others: np.ndarray | None = None, rates: np.ndarray | None = None):
        """Collision time of each agent of ``ids`` with the others under controls ``U``.

        Returns ``(tau, partner, dcol)`` for ``ids``: the minimum over the
        collision set (thesis) or all agents (toi) of the collision time, the
        agent that sets it (-1: none) and its collision distance.  With
        ``others`` (bool (N,)), only those agents are considered; ``rates``
        are heading rates held for one step (``"toi"`` only).
        """
        p = self.params
        n = state.n
        E = state.ellipses()
        I = np.repeat(ids, n)
        J = np.tile(np.arange(n), ids.size)
        keep = I != J
        if others is not None:
            keep &= np.asarray(others, dtype=bool)[J]
        if p.collision_time == "thesis":
            M = kinematics.collision_set(U)
            keep &= M[I, J]
        I, J = I[keep], J[keep]
        tau = np.full(ids.size, np.inf)
        partner = np.full(ids.size, -1, dtype=np.int64)
        dcol = np.full(ids.size, np.inf)
        if I.size == 0:
            return tau, partner, dcol
        pos = {int(a): k for k, a in enumerate(ids)}
        row = np.array([pos[int(a)] for a in I])
        R = E.bounding_radii
        V = U[J] - U[I]
        tdisc = kinematics.disc_collision_times(E.centers[I], R[I], E.centers[J], R[J], V)
        # the bounding discs contain the ellipses, also when they rotate about their centres
        cand = tdisc <= horizon[row]
        w = np.zeros(n) if rates is None else np.asarray(rates, dtype=float)
        if not np.any(cand):
            return tau, partner, dcol
        I, J, row, V = I[cand], J[cand], row[cand], V[cand]
        if p.collision_time == "thesis":
            ct = kinematics.collision_times(E[I], E[J], V, exit=False)
            t, d = ct.time, ct.distance
        else:
            toi = kinematics.time_of_impact(E[I], E[J], U[I], U[J], w[I], w[J], horizon=horizon[row] * (1 + 1e-9) + 1e-12,
                                 tol=1e-6 * max(1.0, float(np.max(R))), rate_time=self._dt)
            t = toi.time
            d = np.where(np.isfinite(t), t * np.hypot(V[:, 0], V[:, 1]), np.inf)
        order = np.lexsort((t, row))
        first = np.ones(order.size, dtype=bool)
        first[1:] = row[order][1:] != row[order][:-1]
        best = order[first]
        tau[row[best]] = t[best]
        partner[row[best]] = np.where(np.isfinite(t[best]), J[best], -1)
        dcol[row[best]] = d[best]
        return tau, partner, dcol

    def _update(self, ctx: StepContext, desired: np.ndarray, ids: np.ndarray) -> dict:
        p = self.params
        st = ctx.state
        P = st.positions
        k = int(st.step)
        dt = float(ctx.dt)
        alpha, beta, gamma = p.alpha, p.beta, p.gamma
        T = self.T_ref[ids]
        d = desired[ids] - P[ids]
        u0 = gamma * d
        U = self.u.copy()
        U[ids] = u0
        # stuck test with the nominal controls (4.18 with theta = 0)
        tau0, _, _ = self._pair_times(st, U, ids, T / alpha)
        stuck = alpha * tau0 < T
        theta = np.zeros(ids.size)
        if p.theta_max > 0 and np.any(stuck):
            for r in np.flatnonzero(stuck):
                best, best_t = 0.0, -np.inf
                for _ in range(self.stuck_draws):
                    th = float(self.rng.uniform(-p.theta_max, p.theta_max))
                    if self.stuck_draws == 1:
                        best = th
                        break
                    Ut = U.copy()
                    Ut[ids[r]] = _rot(np.array([th]), u0[r : r + 1])[0]
                    tt, _, _ = self._pair_times(st, Ut, ids[r : r + 1], T[r : r + 1] / alpha)
                    if tt[0] > best_t:
                        best, best_t = th, tt[0]
                    if not alpha * tt[0] < T[r]:
                        break
                theta[r] = best
        unew = _rot(theta, u0)
        U[ids] = unew
        # Algorithm 9 (4.31)-(4.35) with the new controls, for the rotation step and the TOI
        rates = np.zeros(st.n)
        alg9 = None
        if p.rotation:
            # Algorithm 9 is the thesis's rotation step: reached by name (registry)
            increments = registry.get("rotation", "algorithm9").increments
            rho = np.asarray(p.rho, dtype=float)
            inc, dmin9, chosen9 = increments(st.ellipses(), U, ids, rho, kinematics.collision_set(U))
            alg9 = {"u": U.copy(), "rho": rho, "increment": inc, "min_collision_distance": dmin9,
                    "chosen_collision_distance": chosen9}
            rates = inc / dt
        self.step_heading_rates = rates
        toi_rates = rates if p.collision_time == "toi" else None
        tdev = deviation_time(P[ids], desired[ids], unew, beta)
        horizon = np.where(np.isfinite(tdev), tdev / alpha, np.inf)
        horizon = np.where(horizon > 0, horizon, np.finfo(float).tiny)
        tau, partner, dcol = self._pair_times(st, U, ids, horizon, rates=toi_rates)
        timer = np.minimum(alpha * tau, tdev)
        self.u[ids] = unew
        self.theta[ids] = theta
        self.timer[ids] = timer
        self._timer0[ids] = timer
        self._timer_step[ids] = k
        self.last_event[ids] = k
        # (4.17) at t_k^i is the group's vector: the agents without an event
        # receive the new controls and refine their Timers with them
        rest = np.flatnonzero(~np.isin(np.arange(st.n), ids))
        if rest.size and self.group_update and self.trigger == "event":
            changed = np.zeros(st.n, dtype=bool)
            changed[ids] = True
            hz = np.where(np.isfinite(self.timer[rest]), self.timer[rest] / alpha, np.inf)
            hz = np.where(hz > 0, hz, np.finfo(float).tiny)
            tr, _, _ = self._pair_times(st, self.u, rest, hz, others=changed, rates=toi_rates)
            lower = alpha * tr < self.timer[rest]
            if np.any(lower):
                r = rest[lower]
                self.timer[r] = alpha * tr[lower]
                self._timer0[r] = self.timer[r]
                self._timer_step[r] = k
        dec = p.timer_decrement
        if self.trigger == "time":
            q = np.ones(ids.size)
        else:
            with np.errstate(invalid="ignore"):
                q = np.where(np.isfinite(timer), np.maximum(1.0, np.ceil((timer - T) / dec - 1e-12)), np.inf)
        gbs = theorem2_bounds_per_agent(P[ids], desired[ids], theta, q, dt)
        gbes = theorem2_bounds_per_agent(P[ids], desired[ids], theta, q, dt, exact=True)
        n0 = len(self.log.records)
        for r, i in enumerate(ids):
            self.log.records.append({
                "step": k,
                "t": float(st.t),
                "agent": int(i),
                "u": unew[r].copy(),
                "theta": float(theta[r]),
                "stuck": bool(stuck[r]),
                "tau_col": float(tau[r]),
                "collision_distance": float(dcol[r]),
                "partner": int(partner[r]),
                "t_dev": float(tdev[r]),
                "timer": float(timer[r]),
                "q": float(q[r]),
                "gamma": gamma,
                "gamma_bound": float(gbs[r]),
                "gamma_bound_exact": float(gbes[r]),
            })
        self._last_records = self.log.records[n0:]
        out = {"stuck": ids[stuck].copy(), "tau_col": dict(zip(ids.tolist(), tau.tolist()))}
        if alg9 is not None:
            out["algorithm9"] = alg9
        return out

    # -- summaries ------------------------------------------------------------------
    def event_counts(self) -> np.ndarray:
        """Events per agent so far, ``(N,)``."""
        return self._counts.copy() if self._n is not None else np.zeros(0, dtype=np.int64)

    def gamma_report(self) -> dict[str, Any]:
        """Theorem 2 over all events: the gamma used, the smallest bound (4.28) met,
        and how many events had :math:`\\gamma` above it."""
        b = np.array([r["gamma_bound"] for r in self.log.records], dtype=float)
        be = np.array([r["gamma_bound_exact"] for r in self.log.records], dtype=float)
        g = self.params.gamma
        ok = np.isfinite(b)
        oke = np.isfinite(be)
        return {
            "gamma": g,
            "gamma_bound_min": float(b[ok].min()) if ok.any() else math.nan,
            "gamma_bound_median": float(np.median(b[ok])) if ok.any() else math.nan,
            "events_gamma_above_bound": int((g > b[ok]).sum()),
            "events_gamma_above_exact_bound": int((g > be[oke]).sum()),
            "events": int(b.size),
        }


__getattr__ = moved(__name__, {
    **{name: "optformation.kinematics:" + name
       for name in ("CollisionTimes", "TimeOfImpact", "collision_set", "collision_times", "disc_collision_times",
                    "time_of_impact")},
    **{name: "optformation.runs.event_triggered:" + name
       for name in ("VARIANTS", "build_parts", "run_variant", "event_summary", "compare_variants", "format_table",
                    "run_problem", "save_event_log")},
})
