r"""Method parameters: one frozen dataclass per method, the single source of truth.

Every method of optformation takes its parameters as one of the frozen
dataclasses below.  Each validates itself in ``__post_init__`` (raising
:class:`optformation.errors.ValidationError` naming the parameter), carries the
thesis's name for each parameter, the thesis's value as default and the
thesis's range as its check.  :mod:`optformation.problem` builds them from the
``[method]``, ``[mapping]`` and ``[stop]`` tables of a problem file, so the
meaning and the range of a parameter are defined here and nowhere else.

=====================  ========================  ==============================
method name            dataclass                 kind
=====================  ========================  ==============================
``"thesis-ch2"``       :class:`Ch2Params`        ``formation``
``"thesis-ch3"``       :class:`Ch3Params`        ``formation``
``"safety-filter"``    :class:`SafetyFilterParams` ``formation``
``"thesis-ch4"``       :class:`Ch4Params`        ``event_triggered``
``"nlp"``              :class:`SpecialNLPParams`   ``special_formation``
``"thesis"``           :class:`SpecialThesisParams` ``special_formation``
=====================  ========================  ==============================

plus :class:`ProportionalParams` (the ``"proportional"`` nominal controller of
the safety filter), :class:`MappingParams` and :class:`StopParams`.

Angles are radians in every dataclass.  In problem files the same angles are
written in degrees under a key ending in ``_deg`` (e.g. the field
:attr:`Ch2Params.gamma` is the file key ``gamma_deg``); the field metadata
``file_key`` / ``unit`` records the correspondence and
:func:`from_file_table` / :func:`to_file_table` convert.  The one exception is
the search step ``delta`` of Algorithms 1-3, a step of the *parameter* angle
:math:`\theta` of eq. (2.2) (not an orientation), which keeps the thesis's own
number and unit (radians) in files.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from . import registry
from ._deprecated import warn_renamed
from ._validate import as_bool, as_choice, as_float, as_int, as_permutation, did_you_mean
from .errors import ValidationError

__all__ = [
    "Ch2Params",
    "Ch3Params",
    "ProportionalParams",
    "SafetyFilterParams",
    "Ch4Params",
    "SpecialNLPParams",
    "SpecialThesisParams",
    "MappingParams",
    "StopParams",
    "GoalParams",
    "METHODS",
    "KIND_METHODS",
    "MAPPING_NAMES",
    "KIND_MAPPINGS",
    "method_params",
    "from_file_table",
    "to_file_table",
    "file_keys",
    "carried_keys",
]


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------

def _p(default: Any = dataclasses.MISSING, *, file_key: str | None = None, unit: str | None = None,
       local: bool = False, only_with: str | None = None, **kw):
    """A dataclass field with file metadata (``file_key``, ``unit``).

    ``local=True`` marks a parameter whose meaning is particular to its
    method although another method has a key of the same name (the thesis's
    loop cap ``max_iter`` against ipopt's iteration limit): a ``--method``
    switch does not carry it over (:func:`carried_keys`).  ``only_with``
    names a field that the parameter qualifies: a file written by
    :func:`to_file_table` has the key only when that field is set (not None).
    """
    md = {"file_key": file_key, "unit": unit, "local": bool(local), "only_with": only_with}
    if default is dataclasses.MISSING:
        return field(metadata=md, **kw)
    return field(default=default, metadata=md, **kw)


def _set(obj: Any, name: str, value: Any) -> None:
    object.__setattr__(obj, name, value)


_DEG = math.pi / 180.0


def _angle(name: str, value: Any, *, low: float, high: float, low_open: bool = False, high_open: bool = False) -> float:
    """An angle in radians with a range check whose message also gives degrees."""
    x = as_float(name, value)
    ok_low = x > low if low_open else x >= low
    ok_high = x < high if high_open else x <= high
    if not (ok_low and ok_high):
        lb = "(" if low_open else "["
        hb = ")" if high_open else "]"
        raise ValidationError(
            name,
            value,
            f"must lie in {lb}{low:.6g}, {high:.6g}{hb} rad, i.e. "
            f"{lb}{low / _DEG:.6g}, {high / _DEG:.6g}{hb} deg",
        )
    return x


def _float_tuple(name: str, value: Any, *, positive: bool = False, nonempty: bool = True) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise ValidationError(name, value, "must be a sequence of real numbers")
    out = []
    for k, v in enumerate(list(value)):
        out.append(as_float(f"{name}[{k}]", v, positive=positive))
    if nonempty and not out:
        raise ValidationError(name, value, "must not be empty")
    return tuple(out)


class _Params:
    """Mixin: file-key lookup shared by every parameter dataclass."""

    method_name: ClassVar[str] = ""

    def replace(self, **changes):
        """A copy with ``changes`` applied (and validated again)."""
        return dataclasses.replace(self, **changes)


# ---------------------------------------------------------------------------
# Chapter 2
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Ch2Params(_Params):
    r"""Parameters of the Chapter 2 formation control (Algorithm 6).

    Parameters
    ----------
    R_sen : float
        Sensing range :math:`R_{sen} > 0` (Assumption 2, eq. 2.8): agent
        :math:`E_j` is a neighbour of :math:`E_i` when some boundary points are
        within :math:`R_{sen}`.  Thesis Section 2.4: 9.
    R_avo : float
        Avoidance range, :math:`0 < R_{avo} \le R_{sen}` (eq. 2.9).  Section
        2.4: 5.
    zeta : float
        Step coefficient of the avoiding displacement,
        :math:`|u_i^d| = \zeta (d_{il}^{min} - d_{stop})` (eq. 2.30), with
        :math:`0 < \zeta \le 1`.  Section 2.4: 0.3.
    d_stop : float
        Stop distance of eq. (2.30), :math:`0 < d_{stop} < R_{avo}`.  Section
        2.4: 0.1.
    delta : float
        Step of the boundary-parameter angle in the searches of Algorithms 1-3
        (eq. 2.3), radians, in :math:`(0, \pi)`.  Default 0.01.
    gamma : float
        Rotation step of the self-centre-based rotation (Section 2.3.5 (i)),
        radians in :math:`(0, \pi)`; file key ``gamma_deg``.  Thesis: 1 deg.
    rotation : bool
        Apply the self-centre-based rotation (Section 2.3.5).  Default True.
    dt : float
        Time represented by one iteration of Algorithm 6 (> 0).  Default 0.1.
        Thesis note: the thesis's update is :math:`p_i \leftarrow p_i + u_i`,
        i.e. ``dt = 1``, which with :math:`u_i = g_i - p_i` (2.19) jumps an
        agent with an empty avoidance group onto its desired position (on
        Example 1 straight through another agent); 0.1 is the default and
        the step of the problem files.
    distance : {"search", "fast", "qp"}
        Minimum-distance routine: the thesis's search (Algorithm 1, default,
        faithful) or the exact ones of :mod:`optformation.separation`.

    Notes
    -----
    Thesis note: the listing of Algorithm 1 (and of Algorithm 2) sets
    :math:`\delta = 1.8/\pi`, while Section 2.4 states :math:`\delta = 0.01`
    for the simulations; the default follows Section 2.4.

    Thesis note: (2.30) allows :math:`0 < \zeta \le 1`, while the
    collision-freeness argument (2.34)-(2.36) only covers
    :math:`\zeta \le 0.5`; the wider range is accepted as printed.
    """

    method_name: ClassVar[str] = "thesis-ch2"

    R_sen: float = _p(9.0)
    R_avo: float = _p(5.0)
    zeta: float = _p(0.3)
    d_stop: float = _p(0.1)
    delta: float = _p(0.01)
    gamma: float = _p(math.radians(1.0), file_key="gamma_deg", unit="deg")
    rotation: bool = _p(True)
    dt: float = _p(0.1)
    distance: str = _p("search")

    def __post_init__(self):
        _check_ranges(self)
        _set(self, "zeta", as_float("zeta", self.zeta, low=0.0, high=1.0, low_open=True))
        if not self.d_stop < self.R_avo:
            raise ValidationError("d_stop", self.d_stop, f"must be < R_avo = {self.R_avo:g}")
        _set(self, "delta", as_float("delta", self.delta, low=0.0, high=math.pi, low_open=True, high_open=True))
        _check_motion(self)


def _check_ranges(p) -> None:
    """Validate the ranges shared by Chapters 2 and 3: R_sen, R_avo <= R_sen, d_stop."""
    _set(p, "R_sen", as_float("R_sen", p.R_sen, positive=True))
    _set(p, "R_avo", as_float("R_avo", p.R_avo, positive=True))
    if p.R_avo > p.R_sen:
        raise ValidationError("R_avo", p.R_avo, f"must be <= R_sen = {p.R_sen:g} (the avoidance group is part of the neighbourhood)")
    _set(p, "d_stop", as_float("d_stop", p.d_stop, positive=True))


def _check_motion(p) -> None:
    """Validate the rotation step gamma, rotation, dt and the distance routine (Chapters 2-3)."""
    _set(p, "gamma", _angle("gamma", p.gamma, low=0.0, high=math.pi, low_open=True, high_open=True))
    _set(p, "rotation", as_bool("rotation", p.rotation))
    # dt = 1 is the thesis's own step p <- p + u; with u = g - p (2.19) a larger dt
    # overshoots the desired position and dt >= 2 diverges (|1 - dt| >= 1)
    _set(p, "dt", as_float("dt", p.dt, low=0.0, high=1.0, low_open=True))
    _set(p, "distance", as_choice("distance", p.distance, ("search", "fast", "qp")))


# ---------------------------------------------------------------------------
# Chapter 3
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Ch3Params(_Params):
    r"""Parameters of the Chapter 3 adaptive formation control.

    Parameters
    ----------
    R_sen : float
        Sensing range: the sensing oval has semi-axes
        :math:`a_i + R_{sen}`, :math:`b_i + R_{sen}` (eq. 3.4).  Section 3.5: 4.
    R_avo : float
        Avoidance range, :math:`0 < R_{avo} \le R_{sen}` (avoidance oval with
        semi-axes :math:`a_i + R_{avo}`, :math:`b_i + R_{avo}`).  Section 3.5: 2.
    sigma : float
        Control step of :math:`u_i(k) = \sigma (g_i(k) - p_i^c(k))` (eq. 3.5),
        :math:`0 < \sigma \le 1`.  Section 3.5: 0.1.
    d_stop : float
        Anti-collision parameter of eq. (3.10), :math:`d_{stop} > 0`.
        Section 3.5: 0.1.
    epsilon : float
        Clearance :math:`\varepsilon` of eq. (3.3) and Theorem 1 (3.16)-(3.20),
        :math:`\varepsilon > d_{stop}` (the bound (3.20) contains
        :math:`\varepsilon - d_{stop}` in a denominator).  Section 3.5: 0.5.
    lam : float
        :math:`\lambda > 0` of the adaptive coefficient
        :math:`\tilde\zeta_i(k) = \lambda d_i(k) / \sum_j d_{ij}^{min}(k)`
        (eq. 3.12); file key ``lambda``.  Section 3.5: 0.5.
    gamma : float
        Rotation step of the self-centre-based rotation (Section 2.3.5, used
        again in Chapter 3), radians; file key ``gamma_deg``.  Default 1 deg.
    rotation : bool
        Apply the self-centre-based rotation.  Default True.
    dt : float
        Time of one iteration (> 0), default 1.
    distance : {"search", "fast", "qp"}
        Minimum-distance routine (default the thesis's search).

    Notes
    -----
    Theorem 1 bounds :math:`\lambda` by
    :math:`(n-1) R_{avo} (1 + d_{stop}/(\varepsilon - d_{stop})) / (d_i(k) + d_l(k))`
    (eq. 3.20), which depends on the state; it is not checked here.  The
    adaptive mapping parameters :math:`\kappa` and :math:`\eta` of Section 3.4
    belong to :class:`MappingParams` (``name="adaptive"``).

    Thesis note: Section 3.5 does not state :math:`\eta` (mappings per round)
    for the adaptive mapping; the problem file of the Chapter 3 example uses
    Chapter 2's :math:`\eta = 5`.
    """

    method_name: ClassVar[str] = "thesis-ch3"

    R_sen: float = _p(4.0)
    R_avo: float = _p(2.0)
    sigma: float = _p(0.1)
    d_stop: float = _p(0.1)
    epsilon: float = _p(0.5)
    lam: float = _p(0.5, file_key="lambda")
    gamma: float = _p(math.radians(1.0), file_key="gamma_deg", unit="deg")
    rotation: bool = _p(True)
    dt: float = _p(1.0)
    distance: str = _p("search")

    def __post_init__(self):
        _check_ranges(self)
        _set(self, "sigma", as_float("sigma", self.sigma, low=0.0, high=1.0, low_open=True))
        _set(self, "epsilon", as_float("epsilon", self.epsilon, positive=True))
        if not self.epsilon > self.d_stop:
            raise ValidationError("epsilon", self.epsilon, f"must be > d_stop = {self.d_stop:g} (Theorem 1, eq. 3.20)")
        _set(self, "lam", as_float("lam", self.lam, positive=True))
        _check_motion(self)


# ---------------------------------------------------------------------------
# Safety filter
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ProportionalParams(_Params):
    r"""The ``"proportional"`` nominal controller :math:`u_i = k (f_{\pi(i)} - p_i)`.

    Parameters
    ----------
    gain : float
        Gain :math:`k > 0` (1/time).  Default 1.
    """

    method_name: ClassVar[str] = "proportional"

    gain: float = _p(1.0)

    def __post_init__(self):
        _set(self, "gain", as_float("gain", self.gain, positive=True))


_NOMINALS: dict[str, type] = {}  # filled after the classes are defined


@dataclass(frozen=True)
class SafetyFilterParams(_Params):
    r"""A QP safety filter around a nominal controller (control barrier functions).

    At every step the filter solves

    .. math::

        \min_{u, \omega} \sum_i \|u_i - \hat u_i\|^2
        \quad\text{s.t.}\quad
        \dot h_{ij}(u, \omega) \ge -\gamma\,h_{ij},\quad
        \|u_i\|_\infty \le u_{max},\quad |\omega_i| \le \omega_{max},

    where :math:`\hat u` is the nominal control and
    :math:`h_{ij} = d(E_i, E_j) - d_{safe}` the exact distance margin
    (:mod:`optformation.separation`).  It replaces the thesis's avoidance
    (Algorithm 5, eqs. 2.23-2.31 / 3.7-3.11).

    Parameters
    ----------
    nominal : {"proportional", "thesis-ch2", "thesis-ch3"}
        The nominal controller: :math:`u = k (f - p)`, or the
        neighbourhood-based desired position of eq. (2.18) / (3.5)-(3.6)
        without the thesis's avoidance step.  Default ``"proportional"``.
    nominal_params : ProportionalParams, Ch2Params or Ch3Params, optional
        Parameters of the nominal controller (its class must match
        ``nominal``); default: that class's defaults.  File sub-table
        ``[method.nominal_params]``.
    d_safe : float
        Safety margin :math:`d_{safe} > 0` kept between agents.  Default 0.1
        (the thesis's :math:`d_{stop}`).
    gamma : float
        Barrier rate :math:`\gamma > 0` (1/time), with
        :math:`\gamma\,dt \le 1` so that the discrete condition
        :math:`h_{k+1} \ge (1 - \gamma\,dt) h_k` keeps :math:`h \ge 0`.
        Default 1.
    u_max : float
        Bound on each velocity component (> 0), :math:`|u_{i,x}|, |u_{i,y}|
        \le u_{max}` (the thesis controllers' bound).  Default 1.
    v_max : float, optional
        Euclidean speed bound (> 0), :math:`|u_i| \le v_{max}` exactly (a
        second-order cone in the central QP, a disc in each agent's QP of
        the decentralised filter); ``None`` (default): only ``u_max``.
    filter : {"central", "decentralised"}
        ``"central"``: one QP over the agents of the constrained components
        (:class:`optformation.control.safety_filter.SafetyFilter`);
        ``"decentralised"``: one small QP per agent with the reciprocal
        split of every pair's barrier budget
        (:class:`optformation.control.decentralised.DecentralisedFilter`).
        Default ``"central"``.
    omega_max : float
        Bound on the turn rate, rad per unit time (>= 0; 0 disables
        rotation); file key ``omega_max_deg`` (deg per unit time).  Default
        30 deg.
    dt : float
        Time step (> 0).  Default 0.1.
    deadlock_bias : float
        Strength :math:`\beta \ge 0` of the filter's deadlock breaking: an
        agent blocked for ``deadlock_window`` goes round its blocker
        :math:`b` by a sidestep to its right, :math:`\hat u_i \leftarrow
        \hat u_i + \beta\,(n_{ib}\cdot\hat u_i)\,J^\top n_{ib}` with
        :math:`n_{ib}` the unit normal towards :math:`E_b` and
        :math:`J^\top n = (n_y, -n_x)` (see
        :mod:`optformation.control.safety_filter`, "Liveness"); 0 switches
        it off.  Default 1.
    deadlock_window : float
        Time (> 0) an agent must stay blocked (filtered speed at most a tenth
        of its nominal speed, pushing into a neighbour) before it goes round;
        :math:`\lceil` ``deadlock_window`` / ``dt`` :math:`\rceil` steps.
        Default 1.
    """

    method_name: ClassVar[str] = "safety-filter"

    nominal: str = _p("proportional")
    nominal_params: Any = _p(None)
    d_safe: float = _p(0.1)
    gamma: float = _p(1.0)
    u_max: float = _p(1.0)
    omega_max: float = _p(math.radians(30.0), file_key="omega_max_deg", unit="deg")
    dt: float = _p(0.1)
    deadlock_bias: float = _p(1.0)
    deadlock_window: float = _p(1.0)
    v_max: float | None = _p(None)
    filter: str = _p("central")

    def __post_init__(self):
        _set(self, "nominal", as_choice("nominal", self.nominal, tuple(_NOMINALS)))
        if self.v_max is not None:
            _set(self, "v_max", as_float("v_max", self.v_max, positive=True))
        _set(self, "filter", as_choice("filter", self.filter, ("central", "decentralised")))
        cls = _NOMINALS[self.nominal]
        if self.nominal_params is None:
            _set(self, "nominal_params", cls())
        elif isinstance(self.nominal_params, dict):
            _set(self, "nominal_params", _from_plain(cls, self.nominal_params, "nominal_params"))
        elif not isinstance(self.nominal_params, cls):
            raise ValidationError("nominal_params", self.nominal_params, f"must be a {cls.__name__} for nominal {self.nominal!r}")
        _set(self, "d_safe", as_float("d_safe", self.d_safe, positive=True))
        _set(self, "gamma", as_float("gamma", self.gamma, positive=True))
        _set(self, "u_max", as_float("u_max", self.u_max, positive=True))
        _set(self, "omega_max", as_float("omega_max", self.omega_max, nonnegative=True))
        _set(self, "dt", as_float("dt", self.dt, positive=True))
        _set(self, "deadlock_bias", as_float("deadlock_bias", self.deadlock_bias, nonnegative=True))
        _set(self, "deadlock_window", as_float("deadlock_window", self.deadlock_window, positive=True))
        if self.gamma * self.dt > 1.0:
            raise ValidationError("gamma", self.gamma, f"gamma*dt = {self.gamma * self.dt:g} must be <= 1 (discrete barrier condition)")


# ---------------------------------------------------------------------------
# Chapter 4
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class Ch4Params(_Params):
    r"""Parameters of the Chapter 4 event-triggered formation control (Algorithms 7-9).

    Parameters
    ----------
    alpha : float
        Collision-time reduction :math:`\tilde\tau_i^{col} = \alpha\tau_i^{col}`,
        :math:`0.5 < \alpha < 1` (Remark 4).  Section 4.4: 0.8.
    beta : float
        Deviation-time reduction of eq. (4.16), :math:`0 < \beta < 1`
        (Remark 5).  Section 4.4: 0.6.
    gamma : float
        Control gain of :math:`u_i = \gamma R_i(\theta_i)(f_i^{F^s} - p_i^c)`
        (eq. 4.18), :math:`\gamma > 0` (Theorem 2's bound (4.28) depends on the
        state and is not checked).  Section 4.4: 0.5.
    T_ref : tuple of float, optional
        Reference times :math:`T^{ref} \in \mathbb R^N` of the trigger
        (4.17), one positive entry per agent.  ``None`` (only outside problem
        files) means: draw them uniformly in (0, 1) (Section 4.4) with
        :meth:`T_ref_array`.
    dt : float
        Minimum time unit :math:`\Delta t > 0`: the simulation step and the
        minimum inter-event time (no Zeno behaviour, Section 4.3.2).  Default
        0.01.
    timer_decrement : float, optional
        The thesis's constant :math:`dt` by which the Timer decreases per
        :math:`\Delta t` while the control is held (Section 4.3.1, Algorithm 7
        line 29); default equal to ``dt`` (the Timer counts elapsed time).
    rho : tuple of float
        Candidate heading increments :math:`\rho\,\pi/180` of eq. (4.31),
        radians; file key ``rho_deg``.  Thesis: ``[1, 0, -1]`` deg.
    rotation : bool
        Apply the heading rotation of Algorithm 9.  Default True.
    theta_max : float
        Half-width of the interval of the probability rotation angle
        :math:`\theta_i \in (-\theta_{max}, \theta_{max})` of eq. (4.18),
        radians in :math:`[0, \pi/2]`; file key ``theta_max_deg``.  Thesis:
        90 deg; 0 disables the random rotation.
    collision_time : {"thesis", "toi"}
        ``"thesis"``: collision distance along the relative velocity from the
        parallel-tangent points of eq. (4.9), time (4.11); ``"toi"``: the exact
        time of impact of the moving ellipses.

    Notes
    -----
    Thesis note: the thesis uses both :math:`\Delta t` (the minimum time unit)
    and :math:`dt` (the Timer decrement); they are the fields ``dt`` and
    ``timer_decrement``.  Neither value is given in Section 4.4.

    Thesis note: Section 4.4, Example 2 says the mapping of "Algorithm 2" is
    used; the mapping algorithm of Chapter 4 is Algorithm 8 (mapping name
    ``"nearest"``).
    """

    method_name: ClassVar[str] = "thesis-ch4"

    alpha: float = _p(0.8)
    beta: float = _p(0.6)
    gamma: float = _p(0.5)
    T_ref: tuple[float, ...] | None = _p(None)
    dt: float = _p(0.01)
    timer_decrement: float | None = _p(None)
    rho: tuple[float, ...] = _p((math.radians(1.0), 0.0, math.radians(-1.0)), file_key="rho_deg", unit="deg")
    rotation: bool = _p(True)
    theta_max: float = _p(math.pi / 2, file_key="theta_max_deg", unit="deg")
    collision_time: str = _p("thesis")

    def __post_init__(self):
        _set(self, "alpha", as_float("alpha", self.alpha, low=0.5, high=1.0, low_open=True, high_open=True))
        _set(self, "beta", as_float("beta", self.beta, low=0.0, high=1.0, low_open=True, high_open=True))
        _set(self, "gamma", as_float("gamma", self.gamma, positive=True))
        if self.T_ref is not None:
            _set(self, "T_ref", _float_tuple("T_ref", self.T_ref, positive=True))
        _set(self, "dt", as_float("dt", self.dt, positive=True))
        if self.timer_decrement is None:
            _set(self, "timer_decrement", self.dt)
        else:
            _set(self, "timer_decrement", as_float("timer_decrement", self.timer_decrement, positive=True))
        rho = _float_tuple("rho", self.rho)
        for k, r in enumerate(rho):
            _angle(f"rho[{k}]", r, low=-math.pi, high=math.pi, low_open=True, high_open=True)
        _set(self, "rho", rho)
        _set(self, "rotation", as_bool("rotation", self.rotation))
        _set(self, "theta_max", _angle("theta_max", self.theta_max, low=0.0, high=math.pi / 2))
        _set(self, "collision_time", as_choice("collision_time", self.collision_time, ("thesis", "toi")))

    def replace(self, **changes) -> "Ch4Params":
        """A copy with ``changes``; a ``timer_decrement`` that followed ``dt`` keeps following it."""
        if "dt" in changes and "timer_decrement" not in changes and self.timer_decrement == self.dt:
            changes["timer_decrement"] = None
        return dataclasses.replace(self, **changes)

    def T_ref_array(self, n: int, seed: Any = None) -> np.ndarray:
        """Return ``T_ref`` as an ``(n,)`` array; draw it in (0, 1) from ``seed`` if unset."""
        n = as_int("n", n, low=1)
        if self.T_ref is None:
            from ._validate import as_rng

            rng = as_rng(seed)
            return rng.uniform(np.nextafter(0.0, 1.0), 1.0, size=n)
        if len(self.T_ref) != n:
            raise ValidationError("T_ref", self.T_ref, f"must have one entry per agent ({n})")
        return np.array(self.T_ref, dtype=float)


# ---------------------------------------------------------------------------
# Chapter 5
# ---------------------------------------------------------------------------

#: the objectives of the special formation (Chapter 5): expected sum of
#: distances (the thesis's eq. 5.9), of squared distances, of the largest
#: distance ("bottleneck", as in :func:`optformation.assignment.assign`;
#: ``"makespan"`` is its deprecated name)
SPECIAL_OBJECTIVES: tuple[str, ...] = ("sum", "sumsq", "bottleneck")

#: ``d_safe`` (and the thesis's :math:`\varepsilon`) may be at most this many
#: times the extent :math:`L` of the scene (see
#: :func:`optformation.reconfiguration.check_scene`)
D_SAFE_SCENE_RATIO: float = 1e6

#: ipopt's ``max_iter`` is a C ``int``
IPOPT_MAX_ITER_LIMIT: int = 2**31 - 1

#: the thesis's own loop bound, Algorithm 10 line 3: "for k = 1 : 10000000"
THESIS_MAX_ITER_LIMIT: int = 10_000_000

#: upper bound of :math:`\eta` (mappings per round) and :math:`\kappa`
#: (initial rounds) of the random mappings: a round holds :math:`\eta`
#: mappings of N entries in memory (the thesis uses 5 and 10)
MAPPINGS_LIMIT: int = 100_000


def as_objective(value: Any, name: str = "objective") -> str:
    """A special-formation objective; ``"makespan"`` is accepted as ``"bottleneck"`` with a DeprecationWarning."""
    if isinstance(value, str) and value == "makespan":
        warn_renamed(name, "makespan", "bottleneck", stacklevel=3)
        return "bottleneck"
    return as_choice(name, value, SPECIAL_OBJECTIVES)


def _renamed_fields(cls):
    """Class decorator: the deprecated names of ``cls.renamed`` (old -> new) keep working for one release.

    As constructor keywords (a :class:`DeprecationWarning`; an error names
    the old name the caller wrote; old and new together are an error) and as
    read-only attributes (a warning).  Problem files get the same through
    :func:`from_file_table`.  They are not dataclass fields, so
    :func:`file_keys` (and ``--method``, which keeps only the new method's
    keys) never sees them.
    """
    init = cls.__init__
    renamed = dict(cls.renamed)

    @functools.wraps(init)
    def __init__(self, *args, **kwargs):
        used = {}
        for old, new in renamed.items():
            if old in kwargs:
                if new in kwargs:
                    raise ValidationError(old, kwargs[old], f"is the deprecated name of {new!r}, which is given too")
                warn_renamed(cls.__name__, old, new)
                kwargs[new] = kwargs.pop(old)
                used[new] = old
        try:
            init(self, *args, **kwargs)
        except ValidationError as exc:
            if exc.field in used:
                raise ValidationError(used[exc.field], exc.value, exc.reason) from None
            raise

    cls.__init__ = __init__

    def alias(old: str, new: str):
        def get(self):
            warn_renamed(cls.__name__, old, new)
            return getattr(self, new)

        return property(get, doc=f"Deprecated name of :attr:`{new}`.")

    for old, new in renamed.items():
        setattr(cls, old, alias(old, new))
    return cls


def _optional(name: str, value: Any, **kw) -> float | None:
    return None if value is None else as_float(name, value, **kw)


def _auto_bool(name: str, value: Any) -> bool | str:
    if value == "auto" and isinstance(value, str):
        return "auto"
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    raise ValidationError(name, value, "must be true, false or 'auto'")


def _starts(value: Any) -> tuple | None:
    if value is None:
        return None
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise ValidationError("starts", value, "must be a sequence of (N, 2) arrays of positions")
    out = []
    for k, s in enumerate(list(value)):
        try:
            arr = np.asarray(s, dtype=float)
        except (TypeError, ValueError):
            raise ValidationError(f"starts[{k}]", s, "must be an (N, 2) array of numbers") from None
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
            raise ValidationError(f"starts[{k}]", s, f"must be an (N, 2) array, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValidationError(f"starts[{k}]", s, "must contain only finite numbers")
        out.append(tuple((float(x), float(y)) for x, y in arr))
    return tuple(out)


@_renamed_fields
@dataclass(frozen=True)
class SpecialNLPParams(_Params):
    r"""The special formation (Chapter 5) as a nonlinear program (casadi + ipopt).

    Positions :math:`p_j` (and, with ``free_headings``, headings) minimise the
    expected reconfiguration cost over the predefined formations :math:`F^s`
    with probabilities :math:`q^s` under exact mappings :math:`\pi_s`,

    .. math::

        \text{sum: } \sum_s q^s \sum_j \|p_j - f^s_{\pi_s(j)}\|,\quad
        \text{sumsq: } \sum_s q^s \sum_j \|p_j - f^s_{\pi_s(j)}\|^2,\quad
        \text{bottleneck: } \sum_s q^s \max_j \|p_j - f^s_{\pi_s(j)}\|,

    subject to non-overlap with a gap, :math:`d(E_j, E_l) \ge` ``d_safe``
    (replacing eq. 5.13 and the anti-overlap Theorems 3-4).  See
    :mod:`optformation.reconfiguration` for the method.

    Parameters
    ----------
    objective : {"sum", "sumsq", "bottleneck"}
        Default ``"sum"`` (the thesis's distances, eq. 5.9).  ``"makespan"``
        is the deprecated name of ``"bottleneck"``.
    d_safe : float
        The gap kept between agents (exact distance, >= 0; the word of the
        safety filter).  Default 0.2 (the thesis's :math:`\varepsilon` of
        Examples 2-3).  At most :data:`D_SAFE_SCENE_RATIO` times the extent
        of the scene (checked when solving).
    free_headings : bool
        Optimise the headings of non-circular agents too.  Default False.
    n_starts : int or "auto"
        Own starts, 1..1000: the barycenter of the exact assignments from the
        current positions, then (for "sum" and "bottleneck") the "sumsq"
        answer, then random perturbations of the barycenter.  ``"auto"`` (the
        default): 4 for N <= 10, 2 for N <= 50, else 1.
    starts : sequence of (N, 2) arrays, optional
        Extra starting positions (feasible ones are candidates too).
    thesis_start : bool or "auto"
        Also start from the thesis heuristic's answer (reached through
        :mod:`optformation.registry`, with its :math:`\varepsilon` =
        ``d_safe``); ``"auto"`` (default): for shaped agents with N <= 20.
    max_alternations : int
        Cap on the assignment / NLP alternations per start (1..10000).
        Default 30.
    ipopt_max_iter : int
        ipopt's iteration limit per NLP call (1 .. 2**31 - 1, ipopt's C int).
        Default 3000.  (Formerly ``max_iter``, which is now only the thesis's
        loop cap of :class:`SpecialThesisParams`.)
    ipopt_max_wall_time : float
        ipopt's wall-clock limit per NLP call, seconds (> 0).  Default 120.
    tol : float
        ipopt's tolerance (> 0).  Default 1e-8.
    smoothing : float
        The smoothing :math:`\epsilon` of the norms relative to the slot
        spacing (0 < smoothing <= 1).  Default 1e-2.
    alternation_tol : float, optional
        Relative improvement below which an alternation counts as no progress
        (>= 0); default (None): 1e-12 for points, 1e-5 for N <= 50, else 1e-4.
    patience : int
        Non-improving alternations tolerated in a row (0..1000).  Default 1.
    polish : bool or "auto"
        Re-solve the best answer with :math:`\epsilon/100` ("sum",
        "bottleneck") and keep it if better; ``"auto"`` (default): N <= 50.
    time_limit : float, optional
        Seconds after which no new start or alternation is begun (the best
        verified answer so far is returned).  Default None (no limit; each
        ipopt call is still limited by ``ipopt_max_wall_time``).
    all_pairs_max : int
        Constrain all pairs up to this N (>= 0).  Default 40.
    neighbour_margin : float, optional
        The distance between bounding discs within which pairs are
        constrained (>= 0); default (None): :math:`2R_{max} + d_{safe} +`
        spacing.
    max_repairs : int
        Repair rounds of the neighbour audit (0..1000).  Default 8.

    Notes
    -----
    Deprecated names (one release, with a DeprecationWarning): ``clearance``
    for ``d_safe``, ``max_iter`` for ``ipopt_max_iter``, the objective
    ``"makespan"`` for ``"bottleneck"``.
    """

    method_name: ClassVar[str] = "nlp"
    renamed: ClassVar[dict[str, str]] = {"clearance": "d_safe", "max_iter": "ipopt_max_iter"}

    objective: str = _p("sum")
    d_safe: float = _p(0.2)
    free_headings: bool = _p(False)
    n_starts: int | str = _p("auto")
    starts: tuple | None = _p(None)
    thesis_start: bool | str = _p("auto")
    max_alternations: int = _p(30)
    ipopt_max_iter: int = _p(3000)
    ipopt_max_wall_time: float = _p(120.0)
    tol: float = _p(1e-8)
    smoothing: float = _p(1e-2)
    alternation_tol: float | None = _p(None)
    patience: int = _p(1)
    polish: bool | str = _p("auto")
    time_limit: float | None = _p(None)
    all_pairs_max: int = _p(40)
    neighbour_margin: float | None = _p(None)
    max_repairs: int = _p(8)

    def __post_init__(self):
        _set(self, "objective", as_objective(self.objective))
        _set(self, "d_safe", as_float("d_safe", self.d_safe, nonnegative=True))
        _set(self, "free_headings", as_bool("free_headings", self.free_headings))
        if not (isinstance(self.n_starts, str) and self.n_starts == "auto"):
            _set(self, "n_starts", as_int("n_starts", self.n_starts, low=1, high=1000))
        _set(self, "starts", _starts(self.starts))
        _set(self, "thesis_start", _auto_bool("thesis_start", self.thesis_start))
        _set(self, "max_alternations", as_int("max_alternations", self.max_alternations, low=1, high=10_000))
        _set(self, "ipopt_max_iter", as_int("ipopt_max_iter", self.ipopt_max_iter, low=1, high=IPOPT_MAX_ITER_LIMIT))
        _set(self, "ipopt_max_wall_time", as_float("ipopt_max_wall_time", self.ipopt_max_wall_time, positive=True))
        _set(self, "tol", as_float("tol", self.tol, positive=True))
        _set(self, "smoothing", as_float("smoothing", self.smoothing, low=0.0, high=1.0, low_open=True))
        _set(self, "alternation_tol", _optional("alternation_tol", self.alternation_tol, nonnegative=True))
        _set(self, "patience", as_int("patience", self.patience, low=0, high=1000))
        _set(self, "polish", _auto_bool("polish", self.polish))
        _set(self, "time_limit", _optional("time_limit", self.time_limit, positive=True))
        _set(self, "all_pairs_max", as_int("all_pairs_max", self.all_pairs_max, low=0))
        _set(self, "neighbour_margin", _optional("neighbour_margin", self.neighbour_margin, nonnegative=True))
        _set(self, "max_repairs", as_int("max_repairs", self.max_repairs, low=0, high=1000))


@_renamed_fields
@dataclass(frozen=True)
class SpecialThesisParams(_Params):
    r"""The thesis's two-stage reconfiguration (Algorithm 10, Theorems 3-4).

    Parameters
    ----------
    kappa : int
        Initial iterations :math:`\kappa` of the random mapping of Section 5.2
        (eqs. 5.6-5.12), 1 .. :data:`MAPPINGS_LIMIT`.  Section 5.5: 10.
    eta : int
        Mappings generated per iteration, :math:`\eta`, 1 ..
        :data:`MAPPINGS_LIMIT`.  Section 5.5: 5.
    mu : float
        Moving coefficient :math:`0 < \mu < 1` of Theorems 3 and 4
        (eqs. 5.24-5.30, 5.44, 5.55).  Section 5.5: 0.3.
    epsilon : float
        :math:`\varepsilon > 0`: the clearance of the reference distance
        :math:`d^f_{jl} = r_j + r_l + \varepsilon` (eq. 5.15) for circles and
        the extra moving length of eq. (5.44) for ellipses.  Section 5.5: 0.2.
    max_iter : int
        Cap on the anti-overlap loop of Remarks 7-8 ("the algorithm will loop
        until ...") and on the mapping iterations of Algorithm 10, 1 ..
        :data:`THESIS_MAX_ITER_LIMIT` (the thesis's own ``for k = 1 :
        10000000``).  Default 1000.  (The NLP's ipopt limit is
        :attr:`SpecialNLPParams.ipopt_max_iter`: the two never share a name.)
    objective : {"sum", "sumsq", "bottleneck"}
        The objective the answer is evaluated under (with exact assignments);
        the heuristic itself minimises the thesis's sum of distances (5.9).
        Default ``"sum"``.
    d_safe : float, optional
        The gap the answer is judged against (``clearance_met`` and
        ``warnings`` of the result; the heuristic does not take it).  Default
        (None): :math:`\varepsilon`, the thesis's own clearance.

    Notes
    -----
    Thesis note: :math:`\kappa` and :math:`\eta` are stated for Example 1
    only; Examples 2 and 3 reuse them.

    Deprecated names (one release): ``clearance`` for ``d_safe``,
    ``thesis_max_iter`` (the old keyword of ``special_formation``) for
    ``max_iter``.
    """

    method_name: ClassVar[str] = "thesis"
    renamed: ClassVar[dict[str, str]] = {"clearance": "d_safe", "thesis_max_iter": "max_iter"}

    kappa: int = _p(10)
    eta: int = _p(5)
    mu: float = _p(0.3)
    epsilon: float = _p(0.2)
    max_iter: int = _p(1000, local=True)
    objective: str = _p("sum")
    d_safe: float | None = _p(None)

    def __post_init__(self):
        _set(self, "kappa", as_int("kappa", self.kappa, low=1, high=MAPPINGS_LIMIT))
        _set(self, "eta", as_int("eta", self.eta, low=1, high=MAPPINGS_LIMIT))
        _set(self, "mu", as_float("mu", self.mu, low=0.0, high=1.0, low_open=True, high_open=True))
        _set(self, "epsilon", as_float("epsilon", self.epsilon, positive=True))
        _set(self, "max_iter", as_int("max_iter", self.max_iter, low=1, high=THESIS_MAX_ITER_LIMIT))
        _set(self, "objective", as_objective(self.objective))
        _set(self, "d_safe", _optional("d_safe", self.d_safe, nonnegative=True))

    @property
    def required_gap(self) -> float:
        """``d_safe``, or :math:`\\varepsilon` when it is not set."""
        return self.epsilon if self.d_safe is None else self.d_safe


# ---------------------------------------------------------------------------
# Mapping and stopping rules
# ---------------------------------------------------------------------------

#: the mapper names (the keys of :mod:`optformation.registry`'s ``"mapper"`` table)
MAPPING_NAMES: tuple[str, ...] = registry.names("mapper")

#: Default (eta, kappa) per mapping; None: the parameter is not used.
_MAPPING_DEFAULTS: dict[str, tuple[int | None, int | None]] = {
    "fixed": (None, None),
    "random": (5, None),
    "adaptive": (5, 6),
    "nearest": (None, None),
    "exact": (None, None),
    # Algorithm 10's kappa and eta: one source, SpecialThesisParams (Section 5.5)
    "ch5-random": (SpecialThesisParams.eta, SpecialThesisParams.kappa),
}


@dataclass(frozen=True)
class MappingParams(_Params):
    r"""How agents are assigned to formation slots (``perm[i]`` = slot of agent ``i``).

    Parameters
    ----------
    name : str
        ``"fixed"``: the mapping ``initial`` throughout (Chapter 2 Example 1,
        Chapter 4 Example 1); ``"random"``: Algorithm 4 (eqs. 2.20-2.22),
        :math:`\eta` random mappings per round; ``"adaptive"``: the adaptive
        random mapping of Section 3.4 (:math:`\kappa` initial iterations,
        :math:`\eta` mappings each); ``"nearest"``: Algorithm 8 (Chapter 4);
        ``"exact"``: the optimal linear assignment
        (:func:`optformation.assignment.assign`); ``"ch5-random"``: the random
        mapping of Section 5.2 (eqs. 5.6-5.12) for special formations.
    initial : tuple of int, optional
        Initial (or fixed) mapping, **0-based** slots (problem files use the
        thesis's 1-based identities and are converted); ``None`` means the
        identity.
    eta : int, optional
        Mappings generated per round (1 .. :data:`MAPPINGS_LIMIT`) for
        ``random``, ``adaptive`` and ``ch5-random``; default 5 (Section 2.4,
        Section 5.5).  Must be ``None`` for the other mappings.
    kappa : int, optional
        Initial iterations (1 .. :data:`MAPPINGS_LIMIT`) for ``adaptive``
        (default 6, Section 3.5) and ``ch5-random`` (default 10, Section 5.5,
        :class:`SpecialThesisParams`); ``None`` for the others.
    every : int
        Simulations call the mapper at the first state and then every
        ``every`` (>= 1) states (:class:`optformation.simulation.Simulation`,
        ``remap_every``).  Default 1 (every state, as the thesis's mappers
        do); an exact assignment costs :math:`O(N^3)`, so at swarm sizes a
        larger value (e.g. 10) keeps it a small part of a step.
    """

    method_name: ClassVar[str] = "mapping"

    name: str = _p("fixed")
    initial: tuple[int, ...] | None = _p(None)
    eta: int | None = _p(None)
    kappa: int | None = _p(None)
    every: int = _p(1)

    def __post_init__(self):
        _set(self, "name", as_choice("name", self.name, MAPPING_NAMES))
        _set(self, "every", as_int("every", self.every, low=1))
        eta_d, kappa_d = _MAPPING_DEFAULTS[self.name]
        for fname, default in (("eta", eta_d), ("kappa", kappa_d)):
            value = getattr(self, fname)
            if default is None:
                if value is not None:
                    raise ValidationError(fname, value, f"is not used by mapping {self.name!r}")
            elif value is None:
                _set(self, fname, default)
            else:
                _set(self, fname, as_int(fname, value, low=1, high=MAPPINGS_LIMIT))
        if self.initial is not None:
            if isinstance(self.initial, (str, bytes)) or not hasattr(self.initial, "__len__"):
                raise ValidationError("initial", self.initial, "must be a sequence of integers")
            perm = as_permutation("initial", list(self.initial), len(self.initial))
            _set(self, "initial", tuple(int(v) for v in perm))

    def initial_array(self, n: int) -> np.ndarray:
        """The initial mapping as an ``(n,)`` int array (identity if unset)."""
        n = as_int("n", n, low=1)
        if self.initial is None:
            return np.arange(n)
        if len(self.initial) != n:
            raise ValidationError("initial", self.initial, f"must have {n} entries")
        return np.array(self.initial, dtype=np.int64)


@dataclass(frozen=True)
class StopParams(_Params):
    r"""Stopping rules of simulations.

    Parameters
    ----------
    max_steps : int
        Maximum number of iterations / time steps, 1 .. 10**9.  Default 5000
        (the thesis's listings loop "for t = 1:100000000").
    tol : float
        Stop when the formation error (the sum of distances between the agents
        and their desired positions, eqs. 2.22, 3.21, 4.30) is <= ``tol``
        (> 0); the thesis stops at "= 0".  Default 1e-3.
    max_time : float, optional
        Maximum simulated time (> 0); ``None``: no limit.
    max_wall_s : float, optional
        Maximum wall-clock time of the run in seconds (> 0); the run stops
        and says so.  ``None``: no limit.
    stall_window : float, optional
        A formation run *stalls for lack of progress* (and stops, with
        ``stalled`` true) when the best formation error so far,
        :math:`B(t) = \min_{s \le t} e(s)`, has fallen by less than
        ``stall_ratio`` of itself over the last ``stall_window`` (> 0) of
        simulated time: :math:`B(t - w) - B(t) < \rho\, B(t - w)`.  A run
        that oscillates or is jammed short of the formation (a thesis
        controller whose avoidance and formation terms cancel) then stops
        instead of running to ``max_steps``.  ``None`` (default): no test
        (only the fixed-point stall of eqs. 2.22/3.21).  Not for goal
        navigation, which has ``[goals] deadlock_time``.
    stall_ratio : float
        The :math:`\rho` of ``stall_window``, in (0, 1).  Default 0.01.
    """

    method_name: ClassVar[str] = "stop"

    max_steps: int = _p(5000)
    tol: float = _p(1e-3)
    max_time: float | None = _p(None)
    max_wall_s: float | None = _p(None)
    stall_window: float | None = _p(None)
    stall_ratio: float = _p(0.01, only_with="stall_window")

    def __post_init__(self):
        _set(self, "max_steps", as_int("max_steps", self.max_steps, low=1, high=10**9))
        _set(self, "tol", as_float("tol", self.tol, positive=True))
        if self.max_time is not None:
            _set(self, "max_time", as_float("max_time", self.max_time, positive=True))
        if self.max_wall_s is not None:
            _set(self, "max_wall_s", as_float("max_wall_s", self.max_wall_s, positive=True))
        if self.stall_window is not None:
            _set(self, "stall_window", as_float("stall_window", self.stall_window, positive=True))
        _set(self, "stall_ratio", as_float("stall_ratio", self.stall_ratio, low=0.0, high=1.0, low_open=True, high_open=True))


@dataclass(frozen=True)
class GoalParams(_Params):
    r"""Goal navigation: explicit goals instead of a formation (the ``[goals]`` table of a problem file).

    The goal points themselves are the problem's data (``[goals] points``,
    one per agent); these are the rules around them.

    Parameters
    ----------
    mapping : {"fixed", "exact"}
        ``"fixed"``: agent ``i`` goes to goal ``i``; ``"exact"``: the goals
        are assigned once at the start by the exact assignment
        (:func:`optformation.assignment.assign`, cost ``"sumsq"``: for equal
        discs moving on straight lines at equal times the minimiser has no
        crossing paths, the CAPT result of Turpin, Michael and Kumar), and
        again only on request.  Default ``"fixed"``.
    arrival_tol : float
        An agent has arrived when its centre is within ``arrival_tol`` (> 0)
        of its goal; the run stops when every agent has.  Default 0.1.
    deadlock_time : float
        The run is *deadlocked* (and stops) when the remaining distance to the
        goals has fallen by less than ``arrival_tol`` over the last
        ``deadlock_time`` (> 0) time units.  Default 20.
    """

    method_name: ClassVar[str] = "goals"

    mapping: str = _p("fixed")
    arrival_tol: float = _p(0.1)
    deadlock_time: float = _p(20.0)

    def __post_init__(self):
        _set(self, "mapping", as_choice("mapping", self.mapping, ("fixed", "exact")))
        _set(self, "arrival_tol", as_float("arrival_tol", self.arrival_tol, positive=True))
        _set(self, "deadlock_time", as_float("deadlock_time", self.deadlock_time, positive=True))


# ---------------------------------------------------------------------------
# registries
# ---------------------------------------------------------------------------

_NOMINALS.update({"proportional": ProportionalParams, "thesis-ch2": Ch2Params, "thesis-ch3": Ch3Params})

#: method name -> parameter dataclass
METHODS: dict[str, type] = {
    "thesis-ch2": Ch2Params,
    "thesis-ch3": Ch3Params,
    "safety-filter": SafetyFilterParams,
    "thesis-ch4": Ch4Params,
    "nlp": SpecialNLPParams,
    "thesis": SpecialThesisParams,
}

#: problem kind -> the method names it accepts
KIND_METHODS: dict[str, tuple[str, ...]] = {
    "formation": ("thesis-ch2", "thesis-ch3", "safety-filter"),
    "event_triggered": ("thesis-ch4",),
    "special_formation": ("nlp", "thesis"),
}

#: problem kind -> the mapping names it accepts
KIND_MAPPINGS: dict[str, tuple[str, ...]] = {
    "formation": ("fixed", "random", "adaptive", "nearest", "exact"),
    "event_triggered": ("fixed", "random", "adaptive", "nearest", "exact"),
    "special_formation": ("ch5-random", "exact", "fixed"),
}


def method_params(name: str, **values) -> Any:
    """Build the parameter dataclass of method ``name`` from keyword values (radians)."""
    name = as_choice("method", name, tuple(METHODS))
    return METHODS[name](**values)


# ---------------------------------------------------------------------------
# file tables <-> dataclasses
# ---------------------------------------------------------------------------

def carried_keys(old: str, new: str) -> set[str]:
    """File keys of method ``old``'s table that a switch to method ``new`` keeps (``--method``).

    A key is kept when both methods take it with the same meaning: it is a
    file key of both parameter classes and neither marks it ``local`` (see
    :func:`_p`).  Switching to the same method keeps every key.
    """
    old_cls, new_cls = METHODS.get(old), METHODS[new]
    new_keys = {(f.metadata.get("file_key") or f.name): f for f in dataclasses.fields(new_cls)}
    if old_cls is new_cls:
        return set(new_keys)
    if old_cls is None:
        return set()
    old_keys = {(f.metadata.get("file_key") or f.name): f for f in dataclasses.fields(old_cls)}
    return {k for k in old_keys.keys() & new_keys.keys()
            if not old_keys[k].metadata.get("local") and not new_keys[k].metadata.get("local")}


def file_keys(cls) -> dict[str, str]:
    """Map each field of a parameter dataclass to its key in problem files."""
    out = {}
    for f in dataclasses.fields(cls):
        out[f.name] = f.metadata.get("file_key") or f.name
    return out


def _from_plain(cls, values: dict, where: str):
    """Build ``cls`` from a dict of *field* names (radians); used for nested params."""
    try:
        return cls(**values)
    except TypeError as exc:
        raise ValidationError(where, values, str(exc)) from None


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def from_file_table(cls, table: dict, *, where: str) -> Any:
    """Build the dataclass ``cls`` from a problem-file table.

    ``table`` uses file keys (degrees for ``unit == "deg"`` fields) and must not
    contain a ``name`` key (the caller handles it).  Errors are
    :class:`ValidationError` whose ``field`` is the dotted file key, e.g.
    ``"method.gamma_deg"`` or ``"method.T_ref[3]"``, and whose ``value`` is the
    value written in the file.
    """
    if not isinstance(table, dict):
        raise ValidationError(where, table, "must be a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    by_key = {(f.metadata.get("file_key") or f.name): f for f in fields.values()}
    kwargs: dict[str, Any] = {}
    file_values: dict[str, Any] = {}
    renamed = getattr(cls, "renamed", {})  # deprecated keys (old -> new), one release
    for key, value in table.items():
        f = by_key.get(renamed.get(key, key))
        if f is not None and key in renamed:
            if renamed[key] in table:
                raise ValidationError(f"{where}.{key}", value, f"is the deprecated name of {renamed[key]!r}, which is given too")
            warn_renamed(f"[{where}]", key, renamed[key], stacklevel=4)
        if f is None:
            allowed = ", ".join(sorted(by_key))
            hint = ""
            for fname, fl in fields.items():
                fk = fl.metadata.get("file_key")
                if fk and key == fname:
                    hint = f" (write it as {fk!r})"
            if not hint:
                hint = did_you_mean(key, list(by_key))
            raise ValidationError(f"{where}.{key}", value, f"unknown key{hint}; allowed keys: {allowed}")
        file_values[f.name] = (key, value)
        if f.name == "nominal_params":
            if not isinstance(value, dict):
                raise ValidationError(f"{where}.{key}", value, "must be a table")
            kwargs[f.name] = value  # converted below, once `nominal` is known
            continue
        if f.metadata.get("unit") == "deg":
            if _is_number(value):
                value = math.radians(value)
            elif isinstance(value, list) and all(_is_number(v) for v in value):
                value = [math.radians(v) for v in value]
            # otherwise leave it: the dataclass reports the type error
        kwargs[f.name] = value
    if "nominal_params" in kwargs:
        nominal = kwargs.get("nominal", fields["nominal"].default)
        ncls = _NOMINALS.get(nominal) if isinstance(nominal, str) else None
        if ncls is None:
            # let the dataclass report the bad `nominal`
            kwargs.pop("nominal_params")
        else:
            kwargs["nominal_params"] = from_file_table(ncls, kwargs["nominal_params"], where=f"{where}.nominal_params")
    try:
        return cls(**kwargs)
    except ValidationError as exc:
        base, _, rest = exc.field.partition("[")
        if base in fields:
            key, fvalue = file_values.get(base, (fields[base].metadata.get("file_key") or base, exc.value))
            dotted = f"{where}.{key}" + (f"[{rest}" if rest else "")
            value = exc.value
            if fields[base].metadata.get("unit") == "deg":
                if rest and isinstance(fvalue, list):
                    try:
                        value = fvalue[int(rest.rstrip("]"))]
                    except (ValueError, IndexError):
                        value = fvalue
                else:
                    value = fvalue
            raise ValidationError(dotted, value, exc.reason) from None
        if exc.field.startswith(where + "."):
            raise
        raise ValidationError(f"{where}.{exc.field}", exc.value, exc.reason) from None


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    if isinstance(v, (np.floating,)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    return v


def _deg(x: float) -> float | int:
    d = round(math.degrees(x), 10) + 0.0  # no -0.0
    return int(d) if d.is_integer() and abs(d) < 1e15 else d


def to_file_table(params: Any, *, defaults: bool = True) -> dict:
    """The problem-file table of a parameter dataclass (file keys, degrees).

    With ``defaults=False``, fields equal to their default are left out.
    ``None`` values are always left out (TOML has no null).
    """
    out: dict[str, Any] = {}
    ref = type(params)() if not defaults else None
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        if value is None:
            continue
        if f.metadata.get("only_with") and getattr(params, f.metadata["only_with"]) is None:
            continue
        if ref is not None and getattr(ref, f.name) == value:
            continue
        key = f.metadata.get("file_key") or f.name
        if f.name == "nominal_params":
            out[key] = to_file_table(value, defaults=defaults)
            continue
        if f.metadata.get("unit") == "deg":
            value = [_deg(v) for v in value] if isinstance(value, tuple) else _deg(value)
        out[key] = _plain(value)
    return out
