r"""The pluggable parts of a formation simulation.

A simulation step (see :mod:`optformation.simulation`) is

1. the *mapper* (any :class:`optformation.assignment.Mapper`) chooses the
   mapping ``perm`` (agent ``i`` -> formation slot ``perm[i]``), using the
   cost the *controller* provides (:meth:`Controller.mapping_cost`, e.g. the
   thesis's :math:`L` of eq. 2.22 with the desired positions of eq. 2.18);
2. the *controller* gives desired positions :math:`g_i` and nominal controls
   :math:`(u_i, u_{\phi_i})`;
3. the *avoidance step* corrects the controls (the thesis's Algorithm 5, the
   adaptive update (3.7)-(3.11), or the optimisation-based safety filter);
4. the *rotation step* sets the heading rates (Section 2.3.5, Algorithm 9, or
   none);
5. the loop integrates the single-integrator dynamics (2.7),
   :math:`p_i \leftarrow p_i + \Delta t\, u_i`, :math:`\phi_i \leftarrow
   \phi_i + \Delta t\, u_{\phi_i}`, audits the step for collisions and
   records it.

Each part sees a :class:`StepContext` whose ``cache`` holds what the step has
already computed (candidate pairs, exact distances, neighbourhood graphs), so
that two parts never compute the same thing twice.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..assignment import sum_of_distances_cost
from ..geometry import EllipseArray

__all__ = ["AgentState", "StepContext", "Controller", "AvoidanceStep", "RotationStep"]


@dataclass(frozen=True)
class AgentState:
    """State of all agents at one instant.

    Attributes
    ----------
    t : float
        Time.
    step : int
        Step index (0 at the initial state).
    positions : ndarray, shape (N, 2)
        Centres :math:`p_i^c`.
    headings : ndarray, shape (N,)
        Headings :math:`\\phi_i` in radians.
    a, b : ndarray, shape (N,)
        Semi-axes (along and across the heading).
    velocities : ndarray, shape (N, 2)
        The position controls applied over the previous step (zeros at t = 0).
    """

    t: float
    step: int
    positions: np.ndarray
    headings: np.ndarray
    a: np.ndarray
    b: np.ndarray
    velocities: np.ndarray

    @property
    def n(self) -> int:
        return self.positions.shape[0]

    def ellipses(self) -> EllipseArray:
        """The agents as an :class:`~optformation.geometry.EllipseArray`."""
        return EllipseArray(self.positions, self.a, self.b, self.headings)


@dataclass
class StepContext:
    """What every pluggable part sees during one step.

    Attributes
    ----------
    state : AgentState
    formation : ndarray, shape (M, 2)
        The reference formation :math:`F` (slots).
    mapping : ndarray of int, shape (N,)
        Current mapping, agent ``i`` -> slot ``mapping[i]`` (0-based).
    dt : float
        Time step.
    rng : numpy.random.Generator
        The run's random stream (seeded).
    cache : dict
        Per-step shared results.  The loop provides ``"proximity"`` (an
        :class:`optformation.simulation.ProximityCache`: k-d tree on the
        centres with bounding radii, memoised exact distances, closest points
        and normals); a part that verifies the next state (the safety filter)
        may leave ``"next_state"`` for the audit.  Parts add what they compute
        (e.g. ``"sensing_graph"``, ``"avoidance_graph"``, ``"tangents"``) and
        reuse what is there.

    Notes
    -----
    Optional attributes the loop honours on the parts: ``requires_last``
    (an avoidance step that must see the final controls, so no rotation step
    may follow it) and ``displacement`` (a controller whose formation is
    defined up to translation, so the formation error is measured after the
    best translation).
    """

    state: AgentState
    formation: np.ndarray
    mapping: np.ndarray
    dt: float
    rng: np.random.Generator
    cache: dict = field(default_factory=dict)


class Controller(ABC):
    """Nominal formation controller (e.g. thesis eqs. 2.18-2.19 or 3.5-3.6)."""

    name: str = "controller"

    def reset(self, state: AgentState, formation: np.ndarray, rng: np.random.Generator) -> None:
        """Called once before the first step."""

    @abstractmethod
    def desired(self, ctx: StepContext) -> np.ndarray:
        """Desired positions :math:`g_i`, shape (N, 2), under ``ctx.mapping``."""

    @abstractmethod
    def control(self, ctx: StepContext, desired: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nominal controls ``(u (N, 2), u_phi (N,))``."""

    def mapping_cost(self, ctx: StepContext) -> Callable[[np.ndarray], np.ndarray]:
        """Cost of candidate mappings for the mapper: ``(K, N) int -> (K,)``.

        The default is the sum of distances from the agents to their slots.
        """
        return sum_of_distances_cost(ctx.state.positions, ctx.formation)

    def converged(self, ctx: StepContext, desired: np.ndarray) -> bool:
        """Whether the formation is reached (the loop also has its own tolerance)."""
        return False

    def info(self) -> dict[str, Any]:
        """Per-step diagnostics to record (e.g. adaptive coefficients)."""
        return {}


class AvoidanceStep(ABC):
    """Corrects nominal controls to avoid collisions."""

    name: str = "avoidance"

    def reset(self, state: AgentState, rng: np.random.Generator) -> None:
        """Called once before the first step."""

    @abstractmethod
    def apply(
        self, ctx: StepContext, u: np.ndarray, u_phi: np.ndarray, desired: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Return corrected ``(u, u_phi)``."""

    def info(self) -> dict[str, Any]:
        return {}


class RotationStep(ABC):
    """Chooses heading rates (e.g. the self-centre rotation of Section 2.3.5)."""

    name: str = "rotation"

    def reset(self, state: AgentState, rng: np.random.Generator) -> None:
        """Called once before the first step."""

    @abstractmethod
    def apply(self, ctx: StepContext, u: np.ndarray, u_phi: np.ndarray) -> np.ndarray:
        """Return the heading rates ``u_phi`` (N,)."""

    def info(self) -> dict[str, Any]:
        return {}
