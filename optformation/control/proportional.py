r"""A proportional formation controller: the simplest nominal controller.

.. math::

    g_i = f_{\pi(i)} + t,\qquad u_i = k\,(g_i - p_i),\qquad u_{\phi_i} = 0,

with the mapping :math:`\pi` (agent :math:`i` -> slot :math:`\pi(i)`), the
gain :math:`k > 0` and the translation

- :math:`t = 0` for the *absolute* form (the agents go to the slots
  themselves), or
- :math:`t = \bar p - \bar f_\pi = \frac1N\sum_i (p_i - f_{\pi(i)})` for the
  *displacement* form (the formation is defined up to a translation, as in
  eq. 2.11 of the thesis; :math:`t` is the least-squares translation).

Under the single-integrator Euler step of the loop,
:math:`p \leftarrow p + \Delta t\,u`, the error :math:`e_i = p_i - g_i`
obeys :math:`e^{(k+1)} = (1 - k\Delta t)\,e^{(k)}`: it decays geometrically
for :math:`0 < k\Delta t < 2` (monotonically for :math:`k\Delta t \le 1`).
In the displacement form :math:`\sum_i u_i = 0`, so the centroid and hence
:math:`t` stay constant.

It is the default nominal controller of the safety filter
(:class:`optformation.control.safety_filter.SafetyFilter`) and the controller
the simulation loop is tested with.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..errors import ValidationError
from ..params import ProportionalParams
from .base import Controller, StepContext

__all__ = ["ProportionalController"]


class ProportionalController(Controller):
    r"""Nominal control :math:`u_i = k\,(f_{\pi(i)} + t - p_i)` towards the mapped slots.

    Parameters
    ----------
    params : ProportionalParams, optional
        ``gain`` :math:`k` (default ``ProportionalParams()``, gain 1).
    displacement : bool
        False (default): absolute slots, :math:`t = 0`.  True: the
        displacement form with free translation, :math:`t = \bar p - \bar
        f_\pi` (see the module docstring).

    Notes
    -----
    :meth:`mapping_cost` is the sum of distances to the (translated) slots,
    :math:`L(\pi) = \sum_i |p_i - f_{\pi(i)} - t(\pi)|`, i.e. the thesis's
    :math:`L` of eq. (2.22) with this controller's desired positions.
    Heading rates are zero; a rotation or avoidance step may set them.
    """

    name = "proportional"

    def __init__(self, params: ProportionalParams | None = None, *, displacement: bool = False):
        if params is None:
            params = ProportionalParams()
        if not isinstance(params, ProportionalParams):
            raise ValidationError("params", params, "must be a ProportionalParams")
        if not isinstance(displacement, (bool, np.bool_)):
            raise ValidationError("displacement", displacement, "must be true or false")
        self.params = params
        self.gain = float(params.gain)
        self.displacement = bool(displacement)
        self._info: dict[str, Any] = {}

    def __repr__(self) -> str:
        return f"ProportionalController(gain={self.gain:g}, displacement={self.displacement})"

    def translation(self, positions: np.ndarray, slots: np.ndarray) -> np.ndarray:
        r"""The translation :math:`t` (``(..., 2)``) for slots ``(..., N, 2)``."""
        if not self.displacement:
            return np.zeros(slots.shape[:-2] + (2,))
        return (positions - slots).mean(axis=-2)

    def desired(self, ctx: StepContext) -> np.ndarray:
        r"""Desired positions :math:`g_i = f_{\pi(i)} + t`, shape (N, 2)."""
        p = ctx.state.positions
        slots = np.asarray(ctx.formation, dtype=float)[ctx.mapping]
        g = slots + self.translation(p, slots)[None, :]
        return g

    def control(self, ctx: StepContext, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""``u = gain * (desired - p)`` and zero heading rates."""
        u = self.gain * (np.asarray(desired, dtype=float) - ctx.state.positions)
        return u, np.zeros(ctx.state.n)

    def mapping_cost(self, ctx: StepContext) -> Callable[[np.ndarray], np.ndarray]:
        r"""Cost of candidate mappings: :math:`\sum_i |p_i - f_{\pi(i)} - t(\pi)|`."""
        p = np.array(ctx.state.positions, dtype=float)
        f = np.array(ctx.formation, dtype=float)

        def cost(perms: np.ndarray) -> np.ndarray:
            perms = np.atleast_2d(np.asarray(perms, dtype=np.int64))
            slots = f[perms]  # (K, N, 2)
            t = self.translation(p[None, :, :], slots)  # (K, 2)
            d = p[None, :, :] - slots - t[:, None, :]
            return np.hypot(d[..., 0], d[..., 1]).sum(axis=1)

        return cost

    def info(self) -> dict[str, Any]:
        return {}
