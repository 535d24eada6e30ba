"""Exception hierarchy of optformation.

Every error raised on bad input is a :class:`ValidationError`, a subclass of
:class:`ValueError` that names the offending field and value.  Every failure of
a numerical solver is a :class:`SolverError` that carries the solver's status.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "OptformationError",
    "ValidationError",
    "ProblemFileError",
    "SolverError",
    "CollisionError",
    "InitialOverlapError",
    "OverlapError",
    "MissingDependencyError",
    "OutputError",
    "CollisionWarning",
    "UncertifiedStepWarning",
]


class OptformationError(Exception):
    """Base class of all errors raised by optformation."""


class ValidationError(OptformationError, ValueError):
    """Bad input at an API boundary.

    Parameters
    ----------
    field : str
        Name of the offending argument or attribute, e.g. ``"a"`` or
        ``"method.alpha"``.
    value : Any
        The value that was given.
    reason : str
        What is wrong with it, phrased so that ``f"{field}={value!r}: {reason}"``
        reads as a sentence.
    """

    def __init__(self, field: str, value: Any, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field}={_short_repr(value)}: {reason}")

    def __reduce__(self):
        return (type(self), (self.field, self.value, self.reason))


class ProblemFileError(ValidationError):
    """A problem file is malformed; the message names the file and the key."""

    def __init__(self, path: str, key: str, value: Any, reason: str):
        self.path = str(path)
        self.key = key
        # Bypass ValidationError.__init__ to get a file-oriented message.
        self.field = key
        self.value = value
        self.reason = reason
        # the path once; "[key] = value" only for a key inside the file and a value that is there
        if key in ("file", None):
            text = f"{self.path}: {reason}"
        elif value is None:
            text = f"{self.path}: [{key}]: {reason}"
        else:
            text = f"{self.path}: [{key}] = {_short_repr(value)}: {reason}"
        OptformationError.__init__(self, text)

    def __reduce__(self):
        return (type(self), (self.path, self.key, self.value, self.reason))


class SolverError(OptformationError, RuntimeError):
    """A numerical solver did not return a usable solution.

    Attributes
    ----------
    solver : str
        Name of the solver (``"clarabel"``, ``"ipopt"``, ...).
    status : str
        The status string the solver reported.
    """

    def __init__(self, solver: str, status: str, message: str = ""):
        self.solver = solver
        self.status = str(status)
        text = f"{solver} failed with status {self.status!r}"
        if message:
            text += f": {message}"
        self.message = message
        super().__init__(text)

    def __reduce__(self):
        return (type(self), (self.solver, self.status, self.message))


class CollisionError(OptformationError):
    """Two agents overlap where the caller required that they do not.

    Raised by ``SimulationResult.raise_if_collided()`` for the first proven
    collision of a run (``pair`` 0-based, ``distance`` the sampled distance).
    """

    def __init__(self, i: int, j: int, distance: float, message: str = ""):
        self.pair = (int(i), int(j))
        self.distance = float(distance)
        text = f"agents {i} and {j} overlap or touch (distance {distance:.3g})"
        if message:
            text += f": {message}"
        self.message = message
        super().__init__(text)

    def __reduce__(self):
        return (type(self), (self.pair[0], self.pair[1], self.distance, self.message))


class InitialOverlapError(ValidationError):
    """Assumption 3 violated: two agents overlap or touch in the initial state.

    A :class:`ValidationError` (hence a ``ValueError``): bad input, not a
    failure of the run.  ``pair`` holds the 0-based agents and ``distance``
    their exact minimum distance.
    """

    def __init__(self, i: int, j: int, distance: float, tol: float):
        self.pair = (int(i), int(j))
        self.distance = float(distance)
        self.tol = float(tol)
        super().__init__(
            "agents",
            [int(i), int(j)],
            f"agents {i} and {j} (identities {i + 1} and {j + 1}) overlap or touch in the initial state: "
            f"exact minimum distance {distance:.3g} <= {tol:.3g}; Assumption 3 requires a positive distance",
        )

    def __reduce__(self):
        return (type(self), (self.pair[0], self.pair[1], self.distance, self.tol))


class OverlapError(ValidationError):
    """Two ellipses overlap or touch, so they have no (inner) common tangents.

    Attributes
    ----------
    pair : tuple
        The two ellipses.
    distance : float
        Their exact minimum distance (0).
    """

    def __init__(self, e1: Any, e2: Any, distance: float, what: str = "tangents"):
        self.pair = (e1, e2)
        self.distance = float(distance)
        super().__init__(
            "e1, e2",
            (e1, e2),
            f"the ellipses overlap or touch (distance {self.distance:.3g}); {what} exist only for disjoint ellipses",
        )
        # ValidationError shortens the value's repr; name both ellipses in full
        self.args = (f"e1={e1!r}, e2={e2!r}: {self.reason}",)
        self._what = what

    def __reduce__(self):
        return (type(self), (self.pair[0], self.pair[1], self.distance, self._what))

    def __str__(self) -> str:
        return self.args[0]


class OutputError(OptformationError, OSError):
    """An output file could not be written (disk full, permissions, ...).

    Raised by the drivers of :mod:`optformation.runs` after the run, so that
    the caller still has the run's outcome.

    Attributes
    ----------
    path : str
        The file that could not be written.
    reason : str
        The operating system's message (``"No space left on device"``).
    summary : dict or None
        The run's summary (what ``result.json`` would have held).
    """

    def __init__(self, path: Any, reason: str, summary: dict | None = None):
        self.path = str(path)
        self.reason = str(reason)
        self.summary = summary
        OptformationError.__init__(self, f"cannot write {self.path}: {self.reason}")

    def __reduce__(self):
        return (type(self), (self.path, self.reason, self.summary))


class MissingDependencyError(OptformationError, ImportError):
    """A name was asked for whose implementation needs a package that is not installed.

    The message says which package to install (e.g. ``pip install pyrvo``).
    """


class UncertifiedStepWarning(UserWarning):
    """The audit could not certify some steps of a run (see ``SimulationResult.uncertified``); not a collision."""


class CollisionWarning(UserWarning):
    """A simulation run reported a proven collision (see ``SimulationResult.collisions``)."""


def _short_repr(value: Any, limit: int = 80) -> str:
    text = repr(value)
    if len(text) > limit:
        text = text[: limit - 3] + "..."
    return text
