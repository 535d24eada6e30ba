r"""Problem files (TOML) -> validated, immutable :class:`Problem` values.

A problem file describes one problem: the agents (shapes and initial
states), the formation (or, for special formations, the predefined
formations and their probabilities), the method and its parameters, the
mapping, the stopping rules and, optionally, numbers the thesis printed for
comparison.  The format is documented in the README section "Problem files";
``problems/thesis/*.toml`` transcribe every example of the thesis and
``problems/generated/*.toml`` are generated families (:func:`generate_problem`).

Everything is validated when the file is read: a bad file raises
:class:`optformation.errors.ProblemFileError` (a ``ValueError``) whose one-line
message names the file, the dotted key (``method.alpha``, ``agents.a[2]``;
indices are 0-based positions in the array) and what is wrong.  Unknown
tables and keys are errors.

Public functions: :func:`load_problem`, :func:`loads_problem`,
:func:`problem_from_dict`, :func:`problem_to_dict`, :func:`dump_problem`,
:func:`dumps_problem`, :func:`generate_problem`, :func:`apply_overrides`.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from . import params as P
from ._files import MAX_DEPTH, MAX_FILE_BYTES, FileContext, nesting_depth as _depth, parse_toml, read_text
from ._files import too_deep as _too_deep
from ._validate import as_choice, as_float, as_int, as_permutation, as_rng, did_you_mean
from .errors import ProblemFileError, ValidationError
from ._deprecated import keyword_only, warn_renamed
from .geometry import EllipseArray
from .proximity import CONTACT_TOL, candidate_pairs
from .separation import distances

__all__ = [
    "KINDS",
    "SHAPES",
    "Agents",
    "Reference",
    "Problem",
    "load_problem",
    "loads_problem",
    "problem_from_dict",
    "problem_to_dict",
    "dump_problem",
    "dumps_problem",
    "generate_problem",
    "apply_overrides",
    "check_initial_separation",
    "CONTACT_TOL",
    "MAX_FILE_BYTES",
    "MAX_DEPTH",
    "examples_dir",
    "list_examples",
    "find_example",
    "resolve_problem",
]

KINDS: tuple[str, ...] = ("formation", "event_triggered", "special_formation")
SHAPES: tuple[str, ...] = ("ellipse", "circle", "point")


#: Probabilities must sum to 1 within this tolerance.
PROBABILITY_TOL = 1e-9

# Problem files larger than MAX_FILE_BYTES are refused (read without loading
# more); arrays and tables nest at most MAX_DEPTH levels (the deepest legitimate
# one, ``[[formations]] points``, has depth 4).  Both limits and the checks of
# _Ctx are shared with sweep files (optformation._files).

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")

_PROBLEM_KEYS = ("name", "kind", "title", "source", "description", "seed")
_AGENT_KEYS = ("x", "y", "a", "b", "r", "heading_deg")
_FORMATION_KEYS = ("points",)
_GOALS_KEYS = ("points", "mapping", "arrival_tol", "deadlock_time")
_FORMATIONS_KEYS = ("name", "points", "probability")
_MAPPING_KEYS = ("name", "initial", "eta", "kappa", "every")
_REFERENCE_KEYS = ("source", "note", "positions", "mappings", "rounds", "distance")


# ---------------------------------------------------------------------------
# value types
# ---------------------------------------------------------------------------

def _frozen(arr: np.ndarray) -> np.ndarray:
    arr = np.array(arr, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Agents:
    """The agents of a problem: shapes and initial states.

    Attributes
    ----------
    positions : ndarray, shape (N, 2)
        Initial centres.
    headings : ndarray, shape (N,)
        Initial headings in radians (the file's ``heading_deg``).
    shape : {"ellipse", "circle", "point"}
    a, b : ndarray, shape (N,), or None
        Semi-axes along and across the heading (ellipses only).
    r : ndarray, shape (N,), or None
        Radii (circles only).
    """

    positions: np.ndarray
    headings: np.ndarray
    shape: str
    a: np.ndarray | None = None
    b: np.ndarray | None = None
    r: np.ndarray | None = None

    def __post_init__(self):
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 2 or pos.shape[0] < 1 or not np.all(np.isfinite(pos)):
            raise ValidationError("positions", self.positions, "must be a finite (N, 2) array with N >= 1")
        n = pos.shape[0]
        object.__setattr__(self, "positions", _frozen(pos))
        h = np.asarray(self.headings, dtype=float)
        if h.shape != (n,) or not np.all(np.isfinite(h)):
            raise ValidationError("headings", self.headings, f"must be a finite array of shape ({n},)")
        object.__setattr__(self, "headings", _frozen(h))
        if self.shape not in SHAPES:
            raise ValidationError("shape", self.shape, "must be one of " + ", ".join(map(repr, SHAPES)))
        need = {"ellipse": ("a", "b"), "circle": ("r",), "point": ()}[self.shape]
        for name in ("a", "b", "r"):
            v = getattr(self, name)
            if name in need:
                arr = np.asarray(v, dtype=float) if v is not None else None
                if arr is None or arr.shape != (n,) or not np.all(np.isfinite(arr)) or not np.all(arr > 0):
                    raise ValidationError(name, v, f"must be a positive finite array of shape ({n},) for shape {self.shape!r}")
                object.__setattr__(self, name, _frozen(arr))
            elif v is not None:
                raise ValidationError(name, v, f"must be None for shape {self.shape!r}")

    @property
    def n(self) -> int:
        """Number of agents N."""
        return self.positions.shape[0]

    @property
    def semi_axes(self) -> tuple[np.ndarray, np.ndarray]:
        """``(a, b)``: the ellipse semi-axes, ``(r, r)`` for circles, zeros for points."""
        if self.shape == "ellipse":
            return self.a, self.b
        if self.shape == "circle":
            return self.r, self.r
        z = np.zeros(self.n)
        return z, z

    @property
    def bounding_radii(self) -> np.ndarray:
        """Radius of the smallest centred disc containing each agent (0 for points)."""
        a, b = self.semi_axes
        return np.maximum(a, b)

    def ellipses(self) -> EllipseArray:
        """The agents as an :class:`~optformation.geometry.EllipseArray` (circles: ``a = b = r``).

        Raises
        ------
        ValidationError
            For point agents, which have no shape.
        """
        if self.shape == "point":
            raise ValidationError("shape", self.shape, "point agents have no ellipses")
        a, b = self.semi_axes
        return EllipseArray(self.positions, a, b, self.headings)

    def _key(self):
        return (
            self.shape,
            self.positions.tolist(),
            self.headings.tolist(),
            None if self.a is None else self.a.tolist(),
            None if self.b is None else self.b.tolist(),
            None if self.r is None else self.r.tolist(),
        )

    def __eq__(self, other):
        if not isinstance(other, Agents):
            return NotImplemented
        return self._key() == other._key()

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class Reference:
    """Numbers the thesis printed, for comparison only (never used by solvers).

    Attributes
    ----------
    source : str
        Where they were printed (e.g. ``"Thesis Section 5.5, P_1(c)"``).
    note : str
        Free text.
    positions : ndarray (N, 2) or None
        Printed positions (e.g. the special formation :math:`P_k(c)`).
    mappings : tuple of ndarray or None
        Printed mappings, **0-based** (the file has the thesis's 1-based
        identities), one per formation for special formations.
    rounds : int or None
        A printed number of rounds (Table 2.1).
    distance : float or None
        A printed (or read-off) formation distance.
    """

    source: str = ""
    note: str = ""
    positions: np.ndarray | None = None
    mappings: tuple | None = None
    rounds: int | None = None
    distance: float | None = None

    def __post_init__(self):
        if self.positions is not None:
            object.__setattr__(self, "positions", _frozen(np.asarray(self.positions, dtype=float)))
        if self.mappings is not None:
            object.__setattr__(self, "mappings", tuple(_frozen(np.asarray(m, dtype=np.int64)) for m in self.mappings))

    def _key(self):
        return (
            self.source,
            self.note,
            None if self.positions is None else self.positions.tolist(),
            None if self.mappings is None else [m.tolist() for m in self.mappings],
            self.rounds,
            self.distance,
        )

    def __eq__(self, other):
        if not isinstance(other, Reference):
            return NotImplemented
        return self._key() == other._key()

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class Problem:
    """A validated problem (see the README section "Problem files").

    Attributes
    ----------
    name, kind, title, source, description : str
    seed : int
    agents : Agents
    formation : ndarray (N, 2) or None
        The formation (kinds ``formation`` and ``event_triggered``).
    formations : tuple of ndarray (N, 2) or None
        The predefined formations :math:`F^1 \\dots F^q` (kind
        ``special_formation``).
    probabilities : ndarray (q,) or None
        Their probabilities :math:`q^s` (>= 0, sum 1).
    formation_names : tuple of str or None
        Optional labels of the formations.
    method : parameter dataclass
        One of :mod:`optformation.params` (``Ch2Params``, ...).
    mapping : MappingParams
    stop : StopParams
    reference : Reference or None
    goals : GoalParams or None
        Goal navigation (a ``[goals]`` table, kind ``formation``): the goals
        are ``formation`` (one per agent) and these are their rules
        (:class:`~optformation.params.GoalParams`); ``None`` for a formation.
    path : str or None
        The file it was read from (not part of equality).
    """

    name: str
    kind: str
    agents: Agents
    method: Any
    mapping: P.MappingParams
    stop: P.StopParams
    title: str = ""
    source: str = ""
    description: str = ""
    seed: int = 0
    formation: np.ndarray | None = None
    formations: tuple | None = None
    probabilities: np.ndarray | None = None
    formation_names: tuple | None = None
    reference: Reference | None = None
    path: str | None = None
    goals: P.GoalParams | None = None

    def __post_init__(self):
        if self.formation is not None:
            object.__setattr__(self, "formation", _frozen(np.asarray(self.formation, dtype=float)))
        if self.formations is not None:
            object.__setattr__(self, "formations", tuple(_frozen(np.asarray(f, dtype=float)) for f in self.formations))
        if self.probabilities is not None:
            object.__setattr__(self, "probabilities", _frozen(np.asarray(self.probabilities, dtype=float)))
        if self.formation_names is not None:
            object.__setattr__(self, "formation_names", tuple(self.formation_names))

    @property
    def n(self) -> int:
        """Number of agents."""
        return self.agents.n

    @property
    def method_name(self) -> str:
        """The method's name (``"thesis-ch2"``, ``"nlp"``, ...)."""
        return type(self.method).method_name

    def replace(self, **changes) -> "Problem":
        """A copy with ``changes`` applied (not re-validated: prefer editing files)."""
        return dataclasses.replace(self, **changes)

    def __eq__(self, other):
        if not isinstance(other, Problem):
            return NotImplemented
        return problem_to_dict(self) == problem_to_dict(other)

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return f"Problem(name={self.name!r}, kind={self.kind!r}, n={self.n}, method={self.method_name!r}, path={self.path!r})"


# ---------------------------------------------------------------------------
# low-level checks, all raising ProblemFileError
# ---------------------------------------------------------------------------

class _Ctx(FileContext):
    """Carries the path for error messages: the shared checks of :class:`~optformation._files.FileContext`
    (``fail``, ``table``, ``keys``, ``string``, ``number``, ``integer``) and the arrays of problem files."""

    # -- arrays -----------------------------------------------------------
    def numbers(self, key: str, v: Any, *, n: int | None = None, positive=False, scalar_ok=False) -> np.ndarray:
        if scalar_ok and not isinstance(v, list):
            x = self.number(key, v, positive=positive)
            if n is None:
                self.fail(key, v, "must be an array")
            return np.full(n, x)
        if not isinstance(v, list):
            self.fail(key, v, "must be an array of numbers" + (" (or one number for all agents)" if scalar_ok else ""))
        if n is not None and len(v) != n:
            self.fail(key, v, f"must have {n} entries (one per agent), got {len(v)}")
        return np.array([self.number(f"{key}[{k}]", x, positive=positive) for k, x in enumerate(v)], dtype=float)

    def points(self, key: str, v: Any, *, n: int | None = None) -> np.ndarray:
        if not isinstance(v, list):
            self.fail(key, v, "must be an array of [x, y] pairs")
        if n is not None and len(v) != n:
            self.fail(key, v, f"must have {n} points (one per agent), got {len(v)}")
        if not v:
            self.fail(key, v, "must not be empty")
        out = np.empty((len(v), 2))
        for k, p in enumerate(v):
            if not isinstance(p, list) or len(p) != 2:
                self.fail(f"{key}[{k}]", p, "must be a pair of numbers [x, y]")
            out[k, 0] = self.number(f"{key}[{k}][0]", p[0])
            out[k, 1] = self.number(f"{key}[{k}][1]", p[1])
        return out

    def distinct(self, key: str, pts: np.ndarray):
        if len(pts) < 2:
            return
        pairs = candidate_pairs(pts, np.zeros(len(pts)), CONTACT_TOL)
        if len(pairs):
            i, j = (int(v) for v in pairs[0])
            self.fail(f"{key}[{j}]", pts[j].tolist(), f"coincides with point [{i}]")

    def permutation(self, key: str, v: Any, n: int, m: int | None = None) -> np.ndarray:
        if not isinstance(v, list) or any(isinstance(x, bool) or not isinstance(x, numbers.Integral) for x in v):
            self.fail(key, v, "must be an array of integers (1-based identities)")
        try:
            return as_permutation(key, v, n, m=m, one_based=True)
        except ValidationError as exc:
            self.fail(key, v, exc.reason)


# ---------------------------------------------------------------------------
# parsing
# ---------------------------------------------------------------------------

def load_problem(path: str | Path, *, method: str | None = None, overrides: Iterable[str] = (),
                 notes: list | None = None) -> Problem:
    """Read and validate a problem file.

    Parameters
    ----------
    path : str or Path
        A TOML problem file (at most :data:`MAX_FILE_BYTES`; more is never
        read, so ``/dev/zero`` or a huge file is refused at once).
    method : str, optional
        Replace the file's method by this one (see :func:`apply_overrides`).
    overrides : iterable of str
        ``"KEY=VALUE"`` overrides (see :func:`apply_overrides`).
    notes : list, optional
        Receives one line per key that ``method`` / ``overrides`` dropped.

    Returns
    -------
    Problem

    Raises
    ------
    ProblemFileError
        For an unreadable, too large or too deeply nested file, a TOML
        syntax error (with the line) or any invalid content; the message
        names the file (once) and the key.
    """
    path_s = str(path)
    text = read_text(path_s, what="problem file")
    return loads_problem(text, path=path_s, method=method, overrides=overrides, notes=notes)


def loads_problem(text: str, path: str = "<string>", *, method: str | None = None, overrides: Iterable[str] = (),
                  notes: list | None = None) -> Problem:
    """Parse and validate the text of a problem file (``path`` names it in errors; see :func:`load_problem`)."""
    data = parse_toml(text, path, what="problem file")
    data = apply_overrides(data, method=method, overrides=overrides, path=path, notes=notes)
    return problem_from_dict(data, path=path)


def problem_from_dict(data: dict, path: str = "<dict>") -> Problem:
    """Validate a parsed problem file (a dict as returned by ``tomllib``)."""
    ctx = _Ctx(path)
    if not isinstance(data, dict):
        ctx.fail("file", data, "must be a TOML document")
    if _depth(data) > MAX_DEPTH:
        ctx.fail("file", None, _too_deep())

    # -- [problem] ------------------------------------------------------------
    prob = ctx.table(data, "problem", required=True)
    ctx.keys(prob, "problem", _PROBLEM_KEYS)
    name = ctx.string(prob, "problem", "name", required=True)
    if not _NAME_RE.match(name):
        ctx.fail("problem.name", name, "must start with a letter or digit and contain only letters, digits and _ . + -")
    if "kind" not in prob:
        ctx.fail("problem.kind", None, "missing required key; one of " + ", ".join(map(repr, KINDS)))
    kind = prob["kind"]
    if kind not in KINDS:
        ctx.fail("problem.kind", kind, "must be one of " + ", ".join(map(repr, KINDS)) + did_you_mean(kind, KINDS))
    title = ctx.string(prob, "problem", "title", default="")
    source = ctx.string(prob, "problem", "source", default="")
    description = ctx.string(prob, "problem", "description", default="")
    seed = ctx.integer("problem.seed", prob["seed"], low=0) if "seed" in prob else 0

    special = kind == "special_formation"
    allowed_tables = ["problem", "agents", "method", "mapping", "stop", "reference"]
    allowed_tables.append("formations" if special else "formation")
    if kind == "formation":
        allowed_tables.append("goals")
    for key, value in data.items():
        if key not in allowed_tables:
            hint = ""
            if key == "formation" and special:
                hint = " (kind 'special_formation' uses [[formations]] tables)"
            elif key == "formations" and not special:
                hint = f" (kind {kind!r} uses one [formation] table)"
            else:
                hint = did_you_mean(key, allowed_tables)
            ctx.fail(key, value if not isinstance(value, (dict, list)) else None,
                     f"unknown table for kind {kind!r}{hint}; allowed: " + ", ".join(allowed_tables))

    # -- [agents] -------------------------------------------------------------
    agents = _parse_agents(ctx, ctx.table(data, "agents", required=True), kind)
    n = agents.n

    # -- formation(s) ---------------------------------------------------------
    formation = formations = probabilities = names = None
    goals = None
    if kind == "formation" and "goals" in data:
        # goal navigation: one goal per agent instead of a formation
        formation, goals = _parse_goals(ctx, data, n)
    elif not special:
        ft = ctx.table(data, "formation", required=True)
        ctx.keys(ft, "formation", _FORMATION_KEYS)
        if "points" not in ft:
            ctx.fail("formation.points", None, "missing required key")
        formation = ctx.points("formation.points", ft["points"], n=n)
        ctx.distinct("formation.points", formation)
    else:
        formations, probabilities, names = _parse_formations(ctx, data, n)

    # -- [method] ---------------------------------------------------------------
    method = _parse_method(ctx, ctx.table(data, "method", required=True), kind, n, seed)

    # -- [mapping] --------------------------------------------------------------
    mapping = _parse_mapping(ctx, ctx.table(data, "mapping", required=False), kind, n, method)
    if goals is not None:
        _check_goal_problem(ctx, agents, formation, goals, method)

    # -- [stop] -----------------------------------------------------------------
    st = ctx.table(data, "stop", required=False)
    stop = _build(ctx, P.StopParams, st or {}, "stop")

    # -- [reference] ------------------------------------------------------------
    reference = _parse_reference(ctx, ctx.table(data, "reference", required=False), n, len(formations) if special else None)

    # -- Assumption 3: no initial overlap or contact ------------------------------
    check_initial_separation(agents, path=path)

    return Problem(
        name=name,
        kind=kind,
        title=title,
        source=source,
        description=description,
        seed=seed,
        agents=agents,
        formation=formation,
        formations=formations,
        probabilities=probabilities,
        formation_names=names,
        method=method,
        mapping=mapping,
        stop=stop,
        reference=reference,
        goals=goals,
        path=None if path in ("<dict>", "<string>", "<generated>") else path,
    )


def _parse_goals(ctx: _Ctx, data: dict, n: int):
    """The ``[goals]`` table: ``points`` (one per agent) and :class:`~optformation.params.GoalParams`."""
    gt = ctx.table(data, "goals", required=True)
    if "formation" in data:
        ctx.fail("formation", None, "a problem with [goals] has no [formation] table (the goals are the targets)")
    if "mapping" in data:
        ctx.fail("mapping", None, "a problem with [goals] sets its mapping in [goals] (mapping = 'fixed' or 'exact')")
    ctx.keys(gt, "goals", _GOALS_KEYS)
    if "points" not in gt:
        ctx.fail("goals.points", None, "missing required key (one [x, y] goal per agent)")
    points = ctx.points("goals.points", gt["points"], n=n)
    ctx.distinct("goals.points", points)
    params = _build(ctx, P.GoalParams, {k: v for k, v in gt.items() if k != "points"}, "goals")
    return points, params


def _check_goal_problem(ctx: _Ctx, agents: Agents, goals: np.ndarray, params, method) -> None:
    """A goal problem needs the safety filter (proportional nominal) and goals that a safe final state can reach."""
    from .proximity import check_goal_separation

    if not isinstance(method, P.SafetyFilterParams):
        ctx.fail("method.name", type(method).method_name, "must be 'safety-filter' for a problem with [goals]")
    if method.nominal != "proportional":
        ctx.fail("method.nominal", method.nominal, "must be 'proportional' for a problem with [goals]")
    E = agents.ellipses()
    owner = np.arange(agents.n)
    if params.mapping == "exact":
        from .assignment import assign

        perm = np.asarray(assign(E.centers, goals, cost="sumsq").permutation, dtype=np.int64)
        owner[perm] = np.arange(agents.n)
    try:
        check_goal_separation(goals, np.minimum(E.a, E.b)[owner], method.d_safe, field="goals.points")
    except ValidationError as exc:
        ctx.fail(exc.field, exc.value, exc.reason)


def _parse_agents(ctx: _Ctx, t: dict, kind: str) -> Agents:
    ctx.keys(t, "agents", _AGENT_KEYS)
    for k in ("x", "y"):
        if k not in t:
            ctx.fail(f"agents.{k}", None, "missing required key (array of agent centre coordinates)")
    x = ctx.numbers("agents.x", t["x"])
    if len(x) < 1:
        ctx.fail("agents.x", t["x"], "must not be empty")
    n = len(x)
    y = ctx.numbers("agents.y", t["y"], n=n)
    has_a, has_b, has_r = "a" in t, "b" in t, "r" in t
    if has_r and (has_a or has_b):
        ctx.fail("agents.r", t["r"], "give either r (circles) or a and b (ellipses), not both")
    if has_a != has_b:
        missing = "b" if has_a else "a"
        ctx.fail(f"agents.{missing}", None, "missing: ellipses need both a and b")
    a = b = r = None
    if has_a:
        shape = "ellipse"
        a = ctx.numbers("agents.a", t["a"], n=n, positive=True, scalar_ok=True)
        b = ctx.numbers("agents.b", t["b"], n=n, positive=True, scalar_ok=True)
    elif has_r:
        shape = "circle"
        r = ctx.numbers("agents.r", t["r"], n=n, positive=True, scalar_ok=True)
    else:
        shape = "point"
        if kind != "special_formation":
            ctx.fail("agents", None, f"kind {kind!r} needs shaped agents: give a and b (ellipses) or r (circles)")
    if "heading_deg" in t:
        headings = np.radians(ctx.numbers("agents.heading_deg", t["heading_deg"], n=n, scalar_ok=True))
    else:
        headings = np.zeros(n)
    return Agents(positions=np.column_stack([x, y]), headings=headings, shape=shape, a=a, b=b, r=r)


def _parse_formations(ctx: _Ctx, data: dict, n: int):
    if "formations" not in data:
        ctx.fail("formations", None, "missing: kind 'special_formation' needs [[formations]] tables (one per predefined formation)")
    fl = data["formations"]
    if not isinstance(fl, list) or not all(isinstance(f, dict) for f in fl):
        ctx.fail("formations", None, "must be an array of tables ([[formations]])")
    if not fl:
        ctx.fail("formations", fl, "must contain at least one formation")
    pts, probs, names = [], [], []
    for s, f in enumerate(fl):
        where = f"formations[{s}]"
        ctx.keys(f, where, _FORMATIONS_KEYS)
        if "points" not in f:
            ctx.fail(f"{where}.points", None, "missing required key")
        if "probability" not in f:
            ctx.fail(f"{where}.probability", None, "missing required key")
        p = ctx.points(f"{where}.points", f["points"], n=n)
        ctx.distinct(f"{where}.points", p)
        q = ctx.number(f"{where}.probability", f["probability"], nonnegative=True)
        if q > 1:
            ctx.fail(f"{where}.probability", f["probability"], "must be <= 1")
        pts.append(p)
        probs.append(q)
        if "name" in f:
            nm = ctx.string(f, where, "name")
            if nm in names:
                ctx.fail(f"{where}.name", nm, "duplicates the name of another formation")
            names.append(nm)
    if names and len(names) != len(fl):
        missing = next(s for s, f in enumerate(fl) if "name" not in f)
        ctx.fail(f"formations[{missing}].name", None, "missing: name all formations or none")
    total = math.fsum(probs)
    if abs(total - 1.0) > PROBABILITY_TOL:
        ctx.fail("formations.probability", probs, f"must sum to 1 (within {PROBABILITY_TOL:g}), got {total!r}")
    return tuple(pts), np.array(probs), (tuple(names) if names else None)


def _build(ctx: _Ctx, cls, table: dict, where: str):
    try:
        return P.from_file_table(cls, table, where=where)
    except ValidationError as exc:
        ctx.fail(exc.field, exc.value, exc.reason)


def _parse_method(ctx: _Ctx, t: dict, kind: str, n: int, seed: int):
    allowed = P.KIND_METHODS[kind]
    if "name" not in t:
        ctx.fail("method.name", None, f"missing required key; for kind {kind!r} one of " + ", ".join(map(repr, allowed)))
    mname = t["name"]
    if mname not in allowed:
        other = [k for k, v in P.KIND_METHODS.items() if mname in v]
        hint = f" (method {mname!r} is for kind {other[0]!r})" if other else did_you_mean(mname, allowed)
        ctx.fail("method.name", mname, f"must be one of {', '.join(map(repr, allowed))} for kind {kind!r}{hint}")
    rest = {k: v for k, v in t.items() if k != "name"}
    cls = P.METHODS[mname]
    method = _build(ctx, cls, rest, "method")
    if isinstance(method, P.Ch4Params):
        if method.T_ref is None:
            # Section 4.4: "each element is generated between 1 and 0 randomly"
            t_ref = np.round(method.T_ref_array(n, as_rng(seed)), 4)
            t_ref = np.maximum(t_ref, 1e-4)
            method = dataclasses.replace(method, T_ref=tuple(float(v) for v in t_ref))
        elif len(method.T_ref) != n:
            ctx.fail("method.T_ref", t.get("T_ref"), f"must have {n} entries (one per agent), got {len(method.T_ref)}")
    return method


def _parse_mapping(ctx: _Ctx, t: dict | None, kind: str, n: int, method) -> P.MappingParams:
    allowed = P.KIND_MAPPINGS[kind]
    special = kind == "special_formation"
    if t is None:
        t = {}
    ctx.keys(t, "mapping", _MAPPING_KEYS)
    if "name" in t:
        mname = t["name"]
        if mname not in allowed:
            ctx.fail("mapping.name", mname, f"must be one of {', '.join(map(repr, allowed))} for kind {kind!r}"
                     + did_you_mean(mname, allowed))
    elif special:
        mname = "ch5-random" if isinstance(method, P.SpecialThesisParams) else "exact"
    else:
        mname = "fixed"
    values: dict[str, Any] = {"name": mname}
    if "initial" in t:
        if special:
            ctx.fail("mapping.initial", t["initial"], "is not used by kind 'special_formation' (the initial mappings are the identity)")
        values["initial"] = tuple(int(v) for v in ctx.permutation("mapping.initial", t["initial"], n))
    for key in ("eta", "kappa", "every"):
        if key in t:
            values[key] = ctx.integer(f"mapping.{key}", t[key], low=1)
    if mname == "ch5-random" and isinstance(method, P.SpecialThesisParams):
        # Algorithm 10's kappa and eta are the method's (Section 5.5); one value each.
        for key in ("eta", "kappa"):
            mv = getattr(method, key)
            if key in values and values[key] != mv:
                ctx.fail(f"mapping.{key}", t[key], f"conflicts with method.{key} = {mv} (omit it here)")
            values[key] = mv
    try:
        return P.MappingParams(**values)
    except ValidationError as exc:
        ctx.fail(f"mapping.{exc.field}", t.get(exc.field, exc.value), exc.reason)


def _parse_reference(ctx: _Ctx, t: dict | None, n: int, q: int | None) -> Reference | None:
    if t is None:
        return None
    ctx.keys(t, "reference", _REFERENCE_KEYS)
    kw: dict[str, Any] = {}
    kw["source"] = ctx.string(t, "reference", "source", default="")
    kw["note"] = ctx.string(t, "reference", "note", default="")
    if "positions" in t:
        kw["positions"] = ctx.points("reference.positions", t["positions"], n=n)
    if "mappings" in t:
        ms = t["mappings"]
        if not isinstance(ms, list):
            ctx.fail("reference.mappings", ms, "must be an array of mappings (arrays of 1-based identities)")
        if q is not None and len(ms) != q:
            ctx.fail("reference.mappings", ms, f"must have one mapping per formation ({q}), got {len(ms)}")
        kw["mappings"] = tuple(ctx.permutation(f"reference.mappings[{k}]", m, n) for k, m in enumerate(ms))
    if "rounds" in t:
        kw["rounds"] = ctx.integer("reference.rounds", t["rounds"], low=0)
    if "distance" in t:
        kw["distance"] = ctx.number("reference.distance", t["distance"], nonnegative=True)
    return Reference(**kw)


# ---------------------------------------------------------------------------
# Assumption 3
# ---------------------------------------------------------------------------

def check_initial_separation(agents: Agents, *, path: str = "<agents>", method: str | None = None) -> float:
    """Check Assumption 3 (no initial overlap or contact); return the smallest gap found.

    Exact distances (:func:`optformation.proximity.first_contact` on the
    pairs whose bounding discs nearly touch; centre distances for points).

    Parameters
    ----------
    agents : Agents
    path : str
        File name for the error message.
    method : None
        Deprecated (the check is always exact).

    Returns
    -------
    float
        The smallest distance among the pairs whose bounding discs nearly
        touch (``inf`` when there is no such pair).

    Raises
    ------
    ProblemFileError
        Key ``agents``, naming the pair (0-based entries) and their distance,
        when two agents overlap or are closer than :data:`CONTACT_TOL`.
    """
    if method is not None:
        warn_renamed("check_initial_separation", f"method={method!r}", "no method (always exact)")
    radii = agents.bounding_radii
    pairs = candidate_pairs(agents.positions, radii, 2.0 * CONTACT_TOL)
    if len(pairs) == 0:
        return math.inf
    i, j = pairs[:, 0], pairs[:, 1]
    if agents.shape == "point":
        d = np.linalg.norm(agents.positions[i] - agents.positions[j], axis=1)
    else:
        E = agents.ellipses()
        d = np.asarray(distances(E[i], E[j]).distance, dtype=float)
    bad = np.flatnonzero(d <= CONTACT_TOL)
    if len(bad):
        i, j = (int(v) for v in pairs[bad[0]])
        what = "coincide" if agents.shape == "point" else "overlap or touch"
        raise ProblemFileError(
            path,
            "agents",
            [i, j],
            f"agents [{i}] and [{j}] (identities {i + 1} and {j + 1}) {what} in the initial state: "
            f"exact minimum distance {float(d[bad[0]]):.3g}; Assumption 3 requires a positive distance",
        )
    return float(d.min())


# ---------------------------------------------------------------------------
# overrides (--method, --set)
# ---------------------------------------------------------------------------

_SEG_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_\-]*)((?:\[\d+\])*)$")

#: the mapping a special-formation method implies (Algorithm 10's own random
#: mapping of Section 5.2 for the thesis, exact assignments for the NLP)
_SPECIAL_MAPPING = {"thesis": "ch5-random", "nlp": "exact"}


def _parse_value(text: str, path: str, key: str) -> Any:
    if len(text) > MAX_FILE_BYTES:
        raise ProblemFileError(path, key, None, "the value is too long")
    try:
        value = tomllib.loads("v = " + text)["v"]
    except tomllib.TOMLDecodeError:
        return text
    except RecursionError:
        raise ProblemFileError(path, key, None, f"the value nests arrays too deeply (the limit is {MAX_DEPTH} levels)") from None
    if _depth(value) > MAX_DEPTH:
        raise ProblemFileError(path, key, None, f"the value nests arrays too deeply (the limit is {MAX_DEPTH} levels)")
    return value


def _fmt_value(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."


def _switch_method(data: dict, method: str, overrides: Iterable[str], path: str, notes: list | None) -> None:
    """Replace ``[method]`` by ``method``, keeping the keys it takes with the same meaning (see :func:`apply_overrides`)."""
    if method not in P.METHODS:
        raise ProblemFileError(path, "--method", method,
                               "must be one of " + ", ".join(map(repr, P.METHODS)) + did_you_mean(method, list(P.METHODS)))
    old = data.get("method") if isinstance(data.get("method"), dict) else {}
    old_name = old.get("name") if isinstance(old.get("name"), str) else None
    old_cls = P.METHODS.get(old_name)
    renamed = dict(getattr(old_cls, "renamed", {}) or {}) if old_cls is not None else {}
    carried = P.carried_keys(old_name, method) if old_name is not None else set()
    new: dict[str, Any] = {"name": method}
    dropped = []
    for k, v in old.items():
        if k == "name":
            continue
        key = k
        if key not in carried and key in renamed:
            # a deprecated key of the old method: judge it by its current name
            fk = P.file_keys(old_cls).get(renamed[key], renamed[key])
            if fk in carried:
                key = fk
        if key in carried:
            new[key] = v
        else:
            dropped.append(f"method.{k} = {_fmt_value(v)}")
    data["method"] = new
    if notes is not None and dropped and old_name != method:
        notes.append(f"--method {method}: dropped {', '.join(dropped)} (not taken by {method!r}"
                     f"{' with the same meaning' if old_cls is not None else ''}; its defaults apply)")
    # special formations: the mapping follows the method
    prob = data.get("problem") if isinstance(data.get("problem"), dict) else {}
    keys = {str(item).partition("=")[0].strip() for item in overrides}
    mapping = data.get("mapping")
    if (prob.get("kind") == "special_formation" and method in _SPECIAL_MAPPING and old_name != method
            and isinstance(mapping, dict) and not any(k.startswith("mapping.") for k in keys)):
        want = _SPECIAL_MAPPING[method]
        if mapping.get("name", want) != want or set(mapping) - {"name"}:
            del data["mapping"]
            if notes is not None:
                shown = ", ".join(f"{k} = {_fmt_value(v)}" for k, v in mapping.items())
                notes.append(f"--method {method}: dropped [mapping] {shown} ({method!r} uses "
                             f"{'exact assignments' if want == 'exact' else 'the random mapping of Section 5.2'})")


def apply_overrides(data: dict, *, method: str | None = None, overrides: Iterable[str] = (), path: str = "<string>",
                    notes: list | None = None) -> dict:
    """Return a copy of a parsed problem file with command-line overrides applied.

    Parameters
    ----------
    data : dict
        The parsed TOML document.
    method : str, optional
        Replace ``[method]`` by this method: its ``name`` becomes ``method``;
        the keys that the new method takes *with the same meaning*
        (``R_sen``, ``dt``, ``d_safe``, ...; :func:`optformation.params.carried_keys`)
        are kept, the others dropped (the new method's defaults apply).  The
        thesis's loop cap ``max_iter`` of Algorithm 10 is never carried to
        the NLP, for example.  For special formations, whose mapping follows
        the method (Algorithm 10's random mapping of Section 5.2 for
        ``thesis``, exact assignments for ``nlp``), a ``[mapping]`` that is
        not the new method's is dropped too, unless ``overrides`` set
        ``mapping.*``.
    overrides : iterable of str
        ``KEY=VALUE`` items: ``KEY`` a dotted path into the file
        (``method.alpha``, ``stop.max_steps``, ``agents.x[2]``,
        ``formations[1].probability``, ``method.nominal_params.gain``; indices
        0-based), ``VALUE`` a TOML value (``0.7``, ``true``, ``[1, 2]``,
        ``"text"``; a bare word that is not TOML is taken as a string).
        Missing tables are created; the result is validated as a file would be.
        Setting ``mapping.name`` drops the file's ``eta``/``kappa`` when the
        new mapping does not use them.
    path : str
        Names the file in errors.
    notes : list, optional
        Receives one line for each group of dropped keys (the command line
        prints them).
    """
    import copy

    if _depth(data) > MAX_DEPTH:
        raise ProblemFileError(path, "file", path, _too_deep())
    data = copy.deepcopy(data)
    overrides = list(overrides)
    if method is not None:
        _switch_method(data, method, overrides, path, notes)
    for item in overrides:
        if not isinstance(item, str) or "=" not in item:
            raise ProblemFileError(path, "--set", item, "must be KEY=VALUE, e.g. method.alpha=0.7")
        key, _, text = item.partition("=")
        key = key.strip()
        segs = key.split(".")
        if len(segs) < 2:
            raise ProblemFileError(path, key, text, "must be a dotted key TABLE.KEY, e.g. method.alpha")
        node: Any = data
        parsed = []
        for seg in segs:
            m = _SEG_RE.match(seg)
            if not m:
                raise ProblemFileError(path, key, text, f"bad key segment {seg!r}")
            parsed.append((m.group(1), [int(x) for x in re.findall(r"\[(\d+)\]", m.group(2))]))
        for depth, (name, idxs) in enumerate(parsed):
            last = depth == len(parsed) - 1
            if not isinstance(node, dict):
                raise ProblemFileError(path, key, text, f"{name!r} is not inside a table")
            if last and not idxs:
                node[name] = _parse_value(text, path, key)
                break
            if name not in node:
                if idxs:
                    raise ProblemFileError(path, key, text, f"{name!r} does not exist")
                node[name] = {}
            child = node[name]
            for m_, k in enumerate(idxs):
                if not isinstance(child, list) or k >= len(child):
                    raise ProblemFileError(path, key, text, f"index [{k}] is out of range")
                if last and m_ == len(idxs) - 1:
                    child[k] = _parse_value(text, path, key)
                    child = None
                    break
                child = child[k]
            if child is None:
                break
            node = child
    _drop_unused_mapping_keys(data, overrides, notes)
    return data


def _drop_unused_mapping_keys(data: dict, overrides: Iterable[str], notes: list | None = None) -> None:
    """After ``--set mapping.name=...``, drop the file's ``eta``/``kappa`` the new mapping does not use.

    Keys set explicitly on the command line are kept (and validated).
    """
    keys = {str(item).partition("=")[0].strip() for item in overrides}
    mapping = data.get("mapping")
    if "mapping.name" not in keys or not isinstance(mapping, dict):
        return
    name = mapping.get("name")
    defaults = P._MAPPING_DEFAULTS.get(name) if isinstance(name, str) else None
    if defaults is None:
        return  # unknown name: validation reports it
    dropped = []
    for fname, default in zip(("eta", "kappa"), defaults):
        if default is None and fname in mapping and f"mapping.{fname}" not in keys:
            dropped.append(f"mapping.{fname} = {_fmt_value(mapping[fname])}")
            del mapping[fname]
    if dropped and notes is not None:
        notes.append(f"--set mapping.name={mapping.get('name')}: dropped {', '.join(dropped)} "
                     f"(not used by mapping {mapping.get('name')!r})")


# ---------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------

def _num_out(x: float) -> float | int:
    x = float(x)
    if x == 0:
        return 0
    if x.is_integer() and abs(x) < 1e15:
        return int(x)
    return x


def _deg_out(x: float) -> float | int:
    return _num_out(round(math.degrees(float(x)), 10))


def problem_to_dict(problem: Problem) -> dict:
    """The problem as a plain dict in file form (keys as in files, degrees, 1-based)."""
    prob: dict[str, Any] = {"name": problem.name, "kind": problem.kind}
    for key in ("title", "source", "description"):
        if getattr(problem, key):
            prob[key] = getattr(problem, key)
    prob["seed"] = int(problem.seed)
    out: dict[str, Any] = {"problem": prob}
    ag = problem.agents
    at: dict[str, Any] = {
        "x": [_num_out(v) for v in ag.positions[:, 0]],
        "y": [_num_out(v) for v in ag.positions[:, 1]],
    }
    if ag.shape == "ellipse":
        at["a"] = [_num_out(v) for v in ag.a]
        at["b"] = [_num_out(v) for v in ag.b]
    elif ag.shape == "circle":
        at["r"] = [_num_out(v) for v in ag.r]
    if ag.shape == "ellipse" or np.any(ag.headings != 0):
        at["heading_deg"] = [_deg_out(v) for v in ag.headings]
    out["agents"] = at
    if problem.formation is not None and getattr(problem, "goals", None) is not None:
        gt: dict[str, Any] = {"points": [[_num_out(x), _num_out(y)] for x, y in problem.formation]}
        gt.update(P.to_file_table(problem.goals))
        out["goals"] = gt
    elif problem.formation is not None:
        out["formation"] = {"points": [[_num_out(x), _num_out(y)] for x, y in problem.formation]}
    if problem.formations is not None:
        fl = []
        for s, (pts, q) in enumerate(zip(problem.formations, problem.probabilities)):
            f: dict[str, Any] = {}
            if problem.formation_names is not None:
                f["name"] = problem.formation_names[s]
            f["probability"] = _num_out(q)
            f["points"] = [[_num_out(x), _num_out(y)] for x, y in pts]
            fl.append(f)
        out["formations"] = fl
    mt = {"name": problem.method_name}
    mt.update(P.to_file_table(problem.method))
    out["method"] = mt
    mp = problem.mapping
    mpt: dict[str, Any] = {"name": mp.name}
    if mp.initial is not None:
        mpt["initial"] = [int(v) + 1 for v in mp.initial]
    if mp.eta is not None:
        mpt["eta"] = int(mp.eta)
    if mp.kappa is not None:
        mpt["kappa"] = int(mp.kappa)
    if getattr(mp, "every", 1) != 1:
        mpt["every"] = int(mp.every)
    if getattr(problem, "goals", None) is None:  # a goal problem's mapping is in [goals]
        out["mapping"] = mpt
    out["stop"] = P.to_file_table(problem.stop)
    ref = problem.reference
    if ref is not None:
        rt: dict[str, Any] = {}
        if ref.source:
            rt["source"] = ref.source
        if ref.note:
            rt["note"] = ref.note
        if ref.rounds is not None:
            rt["rounds"] = int(ref.rounds)
        if ref.distance is not None:
            rt["distance"] = _num_out(ref.distance)
        if ref.positions is not None:
            rt["positions"] = [[_num_out(x), _num_out(y)] for x, y in ref.positions]
        if ref.mappings is not None:
            rt["mappings"] = [[int(v) + 1 for v in m] for m in ref.mappings]
        out["reference"] = rt
    return out


def _check_finite(v: Any, where: str = "value") -> None:
    """Problem files hold finite numbers only (TOML's ``nan``/``inf`` would not load back as a valid problem)."""
    stack = [(v, where)]
    while stack:
        x, w = stack.pop()
        if isinstance(x, dict):
            stack.extend((y, f"{w}.{k}") for k, y in x.items())
        elif isinstance(x, (list, tuple)):
            stack.extend((y, f"{w}[{k}]") for k, y in enumerate(x))
        elif isinstance(x, float) and not math.isfinite(x):
            raise ValidationError(w, x, "TOML problem files hold finite numbers only")


#: comments written before each table by ``dumps_problem(..., comments=True)``
_TABLE_COMMENTS = {
    "problem": "The problem: its name (letters, digits, _ . + -), kind and seed (every random choice follows it).",
    "agents": "The agents: centres x, y; semi-axes a, b (ellipses) or radii r (circles); heading_deg in degrees.",
    "formation": "The formation: one [x, y] point per agent.",
    "formations": "A predefined formation F^s of Chapter 5: one [x, y] point per agent and its probability q^s.",
    "method": "The method and every one of its parameters (the defaults written out); see optformation.params.",
    "mapping": "How agents are assigned to formation slots (fixed, random, adaptive, nearest, exact, ch5-random).",
    "stop": "When a simulation stops: max_steps, tol (formation error), max_time, max_wall_s, stall_window and stall_ratio (optional).",
    "reference": "Numbers the thesis printed, for comparison only.",
}


def dumps_problem(problem: Problem, *, comments: bool = False, header: str | None = None) -> str:
    """The problem as the text of a TOML problem file (``loads_problem`` reads it back).

    Written by ``tomli_w`` after a header comment.

    Parameters
    ----------
    problem : Problem
    comments : bool
        Also write a comment before each table saying what it holds
        (``optformation new``).
    header : str, optional
        The header comment (lines without ``#``); default
        ``"optformation problem file: <name>"``.
    """
    import tomli_w

    d = problem_to_dict(problem)
    _check_finite(d, "problem")
    text = tomli_w.dumps(d)
    head = (header if header is not None else f"optformation problem file: {problem.name}").splitlines()
    lines = [("# " + h).rstrip() for h in head] + [""]
    if comments:
        body = []
        seen_formations = False
        for line in text.splitlines():
            m = re.match(r"^\[\[?([A-Za-z_]+)[\].]", line)
            if m and m.group(1) in _TABLE_COMMENTS and not line.startswith(f"[{m.group(1)}."):
                name = m.group(1)
                if name != "formations" or not seen_formations:
                    body.append(f"# {_TABLE_COMMENTS[name]}")
                seen_formations = seen_formations or name == "formations"
            body.append(line)
        text = "\n".join(body) + "\n"
    return "\n".join(lines) + "\n" + text.rstrip() + "\n"


def dump_problem(problem: Problem, path: str | Path, *, comments: bool = False) -> Path:
    """Write ``problem`` to ``path`` as a TOML problem file, atomically; return the path."""
    from ._io import write_text

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, dumps_problem(problem, comments=comments))


# ---------------------------------------------------------------------------
# shipped examples (package data: the checkout's problems/)
# ---------------------------------------------------------------------------

#: the folders of shipped problem files, in listing order
EXAMPLE_GROUPS: tuple[str, ...] = ("thesis", "generated")


def examples_dir() -> Path:
    """The shipped problem files: ``optformation/data/problems`` of the installed package.

    In a checkout this is a symbolic link to the top-level ``problems/``
    (the source of truth); a wheel holds copies of the same files.
    """
    from importlib.resources import files

    return Path(str(files("optformation").joinpath("data", "problems")))


def list_examples() -> list[Path]:
    """The shipped problem files (``thesis/`` then ``generated/``), sorted by name within each group."""
    root = examples_dir()
    out: list[Path] = []
    for group in EXAMPLE_GROUPS:
        out.extend(sorted((root / group).glob("*.toml")))
    return out


def find_example(name: str) -> Path | None:
    """The shipped problem file named ``name`` (file stem, with or without ``.toml``), or None."""
    if not isinstance(name, str) or not name or "/" in name or "\\" in name:
        return None
    stem = name[:-5] if name.endswith(".toml") else name
    for p in list_examples():
        if p.stem == stem:
            return p
    return None


def resolve_problem(arg: str | Path) -> Path:
    """A problem argument of the command line as a path: an existing file, else a shipped example's name.

    Raises
    ------
    ProblemFileError
        Neither a file nor a shipped example; the message suggests the
        closest example name.
    """
    p = Path(arg)
    if p.exists() or p.is_symlink():
        return p
    found = find_example(str(arg))
    if found is not None:
        return found
    names = [q.stem for q in list_examples()]
    hint = did_you_mean(Path(str(arg)).stem, names) if names else ""
    raise ProblemFileError(str(arg), "file", str(arg),
                           "no such file, nor a shipped example" + hint + " (optformation examples lists them)")


# ---------------------------------------------------------------------------
# generated families
# ---------------------------------------------------------------------------

def _jittered_grid(rng: np.random.Generator, n: int, spacing: float, jitter: float, aspect: float = 1.0) -> np.ndarray:
    """``n`` points on a grid of cell size ``spacing + 2*jitter``, each moved by at most ``jitter`` per axis.

    Points in different cells are at least ``spacing`` apart.
    """
    cols = max(1, int(math.ceil(math.sqrt(n * aspect))))
    rows = int(math.ceil(n / cols))
    cell = spacing + 2.0 * jitter
    cells = rng.permutation(rows * cols)[:n]
    cells.sort()
    ij = np.column_stack([cells % cols, cells // cols]).astype(float)
    pts = (ij - [(cols - 1) / 2.0, (rows - 1) / 2.0]) * cell
    pts += rng.uniform(-jitter, jitter, size=(n, 2))
    return pts


def _rotate(pts: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return pts @ np.array([[c, s], [-s, c]])


def _round(x, digits: int = 4):
    return np.round(np.asarray(x, dtype=float), digits) + 0.0


@keyword_only
def generate_problem(kind: str, n: int, *, seed: int = 0, **options) -> Problem:
    """A random feasible problem of the given kind, deterministic in ``seed``.

    Agents are placed on a jittered grid whose cells are wide enough that the
    bounding discs of any two agents are at least ``gap`` apart (so the
    initial state satisfies Assumption 3 whatever the headings); formations
    are jittered grids with the same spacing, so every assignment of agents to
    formation points is overlap-free too.

    Parameters
    ----------
    kind : {"formation", "event_triggered", "special_formation"}
    n : int
        Number of agents (>= 1).
    seed : int
        Seed (>= 0); it is also the problem's ``seed``.
    **options
        ``shape`` ("ellipse" default, "circle", or "point" for special
        formations); ``size`` = (lo, hi) range of the semi-major axis or
        radius (default (1, 3)); ``aspect`` = (lo, hi) range of b/a (default
        (0.3, 1)); ``gap`` (default 1.0); ``jitter`` (default 0.5, in units of
        the largest bounding radius); ``method`` (default "safety-filter",
        "thesis-ch4" or "nlp"); ``method_params`` (dict of file keys);
        ``mapping`` (default "exact"); ``n_formations`` (special, default 4);
        ``overlap`` (special, in [0, 1], default 0.6: how much the predefined
        formations' regions overlap); ``name``; ``title``; ``max_steps``.

    Returns
    -------
    Problem
        Validated like a file (``problem_from_dict``); numbers are rounded to
        4 decimals so that the TOML file written by :func:`dump_problem` loads
        back to an equal problem.
    """
    if kind not in KINDS:
        raise ValidationError("kind", kind, "must be one of " + ", ".join(map(repr, KINDS)))
    n = as_int("n", n, low=1)
    rng = as_rng(seed)
    seed = int(seed)
    known = {"shape", "size", "aspect", "gap", "jitter", "method", "method_params", "mapping",
             "n_formations", "overlap", "name", "title", "max_steps"}
    for k in options:
        if k not in known:
            raise ValidationError(k, options[k], "unknown option; allowed: " + ", ".join(sorted(known)))
    special = kind == "special_formation"
    shape = as_choice("shape", options.get("shape", "ellipse"), SHAPES if special else ("ellipse", "circle"))
    lo, hi = options.get("size", (1.0, 3.0))
    lo = as_float("size[0]", lo, positive=True)
    hi = as_float("size[1]", hi, positive=True)
    if hi < lo:
        raise ValidationError("size", (lo, hi), "must be (lo, hi) with lo <= hi")
    alo, ahi = options.get("aspect", (0.3, 1.0))
    alo = as_float("aspect[0]", alo, low=0.0, high=1.0, low_open=True)
    ahi = as_float("aspect[1]", ahi, low=alo, high=1.0)
    gap = as_float("gap", options.get("gap", 1.0), positive=True)
    jitter = as_float("jitter", options.get("jitter", 0.5), nonnegative=True)

    # shapes (rounded first: the spacing uses the rounded sizes)
    agents: dict[str, Any] = {}
    if shape == "ellipse":
        a = _round(rng.uniform(lo, hi, n))
        b = _round(np.maximum(a * rng.uniform(alo, ahi, n), 1e-3))
        head = _round(rng.uniform(0.0, 360.0, n), 3)
        R = np.maximum(a, b)
    elif shape == "circle":
        r = _round(rng.uniform(lo, hi, n))
        head = np.zeros(n)
        R = r
    else:
        head = np.zeros(n)
        R = np.zeros(n)
    Rmax = float(R.max())
    spacing = 2.0 * Rmax + gap
    jit = jitter * max(Rmax, gap)
    # rounding to 4 decimals moves a point by < 1e-4 per axis; keep that slack
    spacing_r = spacing + 1e-3

    if special:
        q = int(as_int("n_formations", options.get("n_formations", 4), low=1))
        overlap = as_float("overlap", options.get("overlap", 0.6), low=0.0, high=1.0)
        forms = []
        for s in range(q):
            pts = _jittered_grid(rng, n, spacing_r, jit, aspect=float(rng.uniform(0.6, 1.6)))
            pts = _rotate(pts, float(rng.uniform(0, 2 * np.pi)))
            width = float(np.ptp(pts, axis=0).max()) + spacing
            ang = 2 * np.pi * s / q + float(rng.uniform(-0.3, 0.3))
            centre = (1.0 - overlap) * width * np.array([math.cos(ang), math.sin(ang)])
            forms.append(_round(pts + centre))
        w = rng.uniform(1.0, 3.0, q)
        probs = np.round(w / w.sum(), 4)
        probs[-1] = round(1.0 - float(probs[:-1].sum()), 4)
        start = forms[0]
    else:
        start = _round(_jittered_grid(rng, n, spacing_r, jit))
        width = float(np.ptp(start, axis=0).max()) + spacing
        target = _jittered_grid(rng, n, spacing_r, jit, aspect=float(rng.uniform(0.5, 2.0)))
        target = _rotate(target, float(rng.uniform(0, 2 * np.pi)))
        direction = float(rng.uniform(0, 2 * np.pi))
        offset = 0.5 * width * np.array([math.cos(direction), math.sin(direction)])
        target = _round(target[rng.permutation(n)] + offset)

    agents["x"] = start[:, 0].tolist()
    agents["y"] = start[:, 1].tolist()
    if shape == "ellipse":
        agents["a"] = a.tolist()
        agents["b"] = b.tolist()
        agents["heading_deg"] = head.tolist()
    elif shape == "circle":
        agents["r"] = r.tolist()

    default_method = {"formation": "safety-filter", "event_triggered": "thesis-ch4", "special_formation": "nlp"}[kind]
    mname = options.get("method", default_method)
    mtable: dict[str, Any] = {"name": mname}
    mtable.update(dict(options.get("method_params", {})))
    if mname == "thesis-ch4" and "T_ref" not in mtable:
        mtable["T_ref"] = np.maximum(_round(rng.uniform(0.0, 1.0, n)), 1e-4).tolist()
    mapping_name = options.get("mapping", "exact")
    shape_text = {"ellipse": "elliptical agents", "circle": "circular agents", "point": "point agents"}[shape]
    data: dict[str, Any] = {
        "problem": {
            "name": options.get("name", f"gen-{kind.replace('_', '-')}-{shape}-n{n}-s{seed}"),
            "kind": kind,
            "title": options.get("title", f"Generated: {n} {shape_text} ({kind.replace('_', ' ')})"),
            "source": f"optformation.generate_problem({kind!r}, n={n}, seed={seed})",
            "description": (
                f"Random feasible instance: agents on a jittered grid with bounding discs at least {gap:g} apart"
                + ("; predefined formations overlapping by a fraction " + f"{overlap:g}" + " of their width, agents located in the first one"
                   if special else "; formation on a jittered grid with the same spacing, shuffled")
                + "."
            ),
            "seed": seed,
        },
        "agents": agents,
        "method": mtable,
        "mapping": {"name": mapping_name},
    }
    if special:
        data["formations"] = [
            {"name": f"F{s + 1}", "probability": float(probs[s]), "points": forms[s].tolist()} for s in range(q)
        ]
    else:
        data["formation"] = {"points": target.tolist()}
    if "max_steps" in options:
        data["stop"] = {"max_steps": options["max_steps"]}
    return problem_from_dict(data, path="<generated>")
