"""Driver of ``special_formation`` problems (thesis Chapter 5): problem -> solve -> files, and Section 5.5.

:func:`run_problem` solves one problem file's special formation with its
method and writes the result and its figure; :func:`reproduce_section_5_5`
runs every example of Section 5.5 with the thesis's heuristic, its printed
positions and the NLP, and tabulates them.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from .._deprecated import warn_renamed
from ..errors import ProblemFileError, ValidationError
from ..params import SpecialThesisParams, as_objective
from ..problem import load_problem
from ..progress import progress as _progress
from ..reconfiguration import OBJECTIVES, expected_cost, min_clearance, special_formation, special_positions

__all__ = ["run_problem", "solve", "reproduce_section_5_5", "ComparisonRow", "ComparisonTable", "TABLE_NOTES"]


def _shape(agents) -> str:
    """``"point"``, ``"circle"`` (every agent round) or ``"ellipse"``."""
    if agents.shape == "point":
        return "point"
    a, b = agents.semi_axes
    return "circle" if np.all(np.asarray(a) == np.asarray(b)) else "ellipse"


def _reference_positions(problem) -> tuple[np.ndarray | None, str]:
    """The thesis's printed positions, or those implied by its printed mappings via (5.13)."""
    ref = problem.reference
    if ref is None:
        return None, ""
    if ref.positions is not None:
        return np.array(ref.positions, dtype=float), "printed positions"
    if ref.mappings is not None and len(ref.mappings) == len(problem.formations):
        return special_positions(problem.formations, problem.probabilities, ref.mappings), "eq. (5.13) of the printed mappings"
    return None, ""


def _solve(problem):
    """The problem's special formation with its method; a refused method parameter names ``method.<key>``."""
    try:
        return special_formation(problem.agents, problem.formations, problem.probabilities,
                                 params=problem.method, seed=problem.seed)
    except ValidationError as exc:
        names = {f.name for f in dataclasses.fields(problem.method)}
        if exc.field in names and not isinstance(exc, ProblemFileError):
            raise ProblemFileError(problem.path or problem.name, f"method.{exc.field}", exc.value, exc.reason) from None
        raise


def _summary(problem, res) -> dict:
    return {
        "problem": problem.name,
        "kind": problem.kind,
        **res.to_dict(),  # "collided", "clearance_met" and "warnings" among them
        "n_agents": res.n,
    }


def run_problem(problem, out_dir, *, progress: bool = True, animate: bool = False) -> dict:
    """Runner of kind ``special_formation`` (see :mod:`optformation.runs`).

    Solves the problem with its method (``nlp`` or ``thesis``), evaluates the
    thesis's printed positions when the file has them, writes
    ``result.json`` and ``special_formation.png`` (a figure like the thesis's
    Figures 5.1-5.12) into ``out_dir`` and returns the summary.
    ``"collided"`` is True when two shaped agents overlap by the exact
    distance (only the thesis heuristic can return that; the NLP raises
    instead); ``"clearance_met"`` is False, and ``"warnings"`` says why,
    when the smallest exact distance is below the required ``d_safe`` (the
    thesis's Theorem 4 does not keep its :math:`\varepsilon`).  A method
    parameter refused while solving (a ``d_safe`` beyond the scale of the
    scene) is a :class:`~optformation.errors.ProblemFileError` naming
    ``method.<key>``.  ``animate`` is accepted for the runner interface and
    ignored: a special formation is a static answer, not a simulation.
    """
    from ..plotting import save
    from ..plotting.reconfiguration import plot_special_formation

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with _progress(total=1, enabled=progress, desc=f"{problem.name}: {problem.method_name}") as bar:
        res = _solve(problem)
        bar.update(1)
    summary: dict[str, Any] = _summary(problem, res)
    if res.method == "thesis":
        summary["thesis"] = {k: res.info[k] for k in ("theorem", "thesis_mappings", "expected_cost_thesis_mappings") if k in res.info}
        summary["thesis"]["stage1_positions"] = res.info["stage1_positions"]
    refX, how = _reference_positions(problem)
    if refX is not None:
        summary["reference"] = {
            "source": problem.reference.source,
            "how": how,
            "positions": refX.tolist(),
            "costs": {o: expected_cost(refX, problem.formations, problem.probabilities, objective=o)
                      for o in OBJECTIVES},
            "min_clearance": min_clearance(problem.agents, refX),
        }
    from .._io import figures_or_warn, write_json, writing_results

    summary["figures"] = []
    # the outcome first (before any write can fail), then the result, then the figure
    if summary["collided"]:
        print(f"WARNING: OVERLAP in {problem.name}: the {res.method} method's special formation has overlapping "
              f"agents (minimum clearance {res.min_clearance:.3g})", file=sys.stderr)
    with writing_results(summary):
        write_json(out / "result.json", summary)

    def _figure():
        point = problem.agents.shape == "point"
        a, b = problem.agents.semi_axes
        fig = plot_special_formation(
            problem.formations, problem.agents.positions, res.positions,
            a=None if point else a, b=None if point else b,
            headings=res.headings, current_headings=problem.agents.headings, names=problem.formation_names,
            probabilities=problem.probabilities,
            title=(problem.title or problem.name) + f"\n{res.method} ({res.objective}): expected cost {res.expected_cost:.4g}",
        )
        return [save(fig, out / "special_formation.png")]

    if figures_or_warn(_figure, what="special_formation.png"):
        summary["figures"] = ["special_formation.png"]
        figures_or_warn(lambda: [write_json(out / "result.json", summary)], what="the figure list of result.json")
    return summary


# ---------------------------------------------------------------------------
# Section 5.5
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class ComparisonRow:
    """One (example, located-in, objective) row of :func:`reproduce_section_5_5`."""

    problem: str
    example: int
    located_in: str
    shape: str
    objective: str
    thesis_cost: float
    thesis_min_clearance: float
    thesis_converged: bool
    printed_cost: float | None
    printed_min_clearance: float | None
    nlp_cost: float
    nlp_min_clearance: float
    nlp_status: str
    nlp_time: float

    # deprecated names (one release): the measured smallest distance is "min_clearance"
    @property
    def thesis_clearance(self) -> float:
        """Deprecated name of :attr:`thesis_min_clearance`."""
        warn_renamed("ComparisonRow", "thesis_clearance", "thesis_min_clearance")
        return self.thesis_min_clearance

    @property
    def printed_clearance(self) -> float | None:
        """Deprecated name of :attr:`printed_min_clearance`."""
        warn_renamed("ComparisonRow", "printed_clearance", "printed_min_clearance")
        return self.printed_min_clearance

    @property
    def nlp_clearance(self) -> float:
        """Deprecated name of :attr:`nlp_min_clearance`."""
        warn_renamed("ComparisonRow", "nlp_clearance", "nlp_min_clearance")
        return self.nlp_min_clearance

    @property
    def best_thesis(self) -> float:
        """The better of the thesis baseline and its printed positions."""
        vals = [self.thesis_cost] + ([self.printed_cost] if self.printed_cost is not None else [])
        return min(vals)

    @property
    def improvement(self) -> float:
        """Relative reduction of the expected cost by the NLP against :attr:`best_thesis`."""
        b = self.best_thesis
        return (b - self.nlp_cost) / b if b > 0 else 0.0


@dataclass(frozen=True)
class ComparisonTable:
    """Rows of the Section 5.5 comparison and their Markdown rendering."""

    rows: tuple
    markdown: str

    def __str__(self) -> str:
        return self.markdown


def _fmt(x, digits=4):
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "inf"
    return f"{x:.{digits}g}"


def _markdown(rows: Sequence[ComparisonRow]) -> str:
    head = ("| problem | shape | objective | thesis cost | thesis min clearance | printed cost | printed min clearance "
            "| NLP cost | NLP min clearance | NLP vs best thesis |")
    sep = "|" + "---|" * 10
    lines = [head, sep]
    for r in rows:
        thesis_c = _fmt(r.thesis_min_clearance, 3) + ("" if r.thesis_converged else " (not converged)")
        lines.append(
            f"| {r.problem} | {r.shape} | {r.objective} | {_fmt(r.thesis_cost, 6)} | {thesis_c} | "
            f"{_fmt(r.printed_cost, 6)} | {_fmt(r.printed_min_clearance, 3)} | {_fmt(r.nlp_cost, 6)} | "
            f"{_fmt(r.nlp_min_clearance, 3)} | {-100 * r.improvement:+.2f}% |"
        )
    return "\n".join(lines) + "\n"


#: notes printed under the table by :func:`reproduce_section_5_5`
TABLE_NOTES = (
    "Costs are expected costs with exact per-formation assignments at the given positions "
    "(`expected_cost`); \"printed\" are the thesis's P_k(c), P_k(e) (Example 1 prints mappings: "
    "their positions by eq. (5.13)); min clearances are exact smallest distances (centre distances "
    "for point agents); the NLP keeps a gap d_safe = 0.2; the last column is the NLP's change "
    "against the better of the thesis baseline and the printed positions."
)


def reproduce_section_5_5(
    problems_dir: str | Path = "problems",
    *,
    objectives: Sequence[str] = OBJECTIVES,
    d_safe: float | None = None,
    **nlp_options,
) -> ComparisonTable:
    r"""Reproduce Section 5.5 (Examples 1-3, agents located in :math:`F^1 \dots F^4`) and compare.

    For each problem file ``ch5-example*-F*.toml`` under ``problems_dir``
    (searched recursively): the thesis baseline (the file's
    ``[method]``, Algorithm 10 with Theorem 3 or 4, seeded by the file), the
    thesis's printed positions (Example 1 prints mappings: their positions by
    eq. 5.13), and the NLP for each objective, all evaluated by
    :func:`expected_cost` with exact assignments; the min clearance of each
    is the exact smallest distance.

    Parameters
    ----------
    problems_dir : path
    objectives : sequence of str
        Default every objective (``"makespan"``: deprecated name of
        ``"bottleneck"``).
    d_safe : float, optional
        The NLP's gap (default that of
        :class:`~optformation.params.SpecialNLPParams`, 0.2, the thesis's
        :math:`\varepsilon`).
    **nlp_options
        Passed to :func:`special_formation` (e.g. ``thesis_start=False``).

    Returns
    -------
    ComparisonTable
        ``rows`` (one per problem and objective) and ``markdown``.
    """
    root = Path(problems_dir)
    files = sorted(root.rglob("ch5-example*-F*.toml"))
    if not files:
        raise ValidationError("problems_dir", str(problems_dir), "contains no ch5-example*-F*.toml problem files")
    objectives = [as_objective(o, "objectives") for o in objectives]
    rows = []
    for f in files:
        pb = load_problem(f)
        ex = int(pb.name.split("example")[1].split("-")[0]) if "example" in pb.name else 0
        loc = pb.name.rsplit("-", 1)[-1]
        tparams = pb.method if isinstance(pb.method, SpecialThesisParams) else SpecialThesisParams()
        thesis = special_formation(pb.agents, pb.formations, pb.probabilities, params=tparams, seed=pb.seed)
        refX, _ = _reference_positions(pb)
        ref_clear = None if refX is None else min_clearance(pb.agents, refX)
        for obj in objectives:
            nlp = special_formation(pb.agents, pb.formations, pb.probabilities, objective=obj, method="nlp",
                                    d_safe=d_safe, seed=pb.seed, **nlp_options)
            rows.append(ComparisonRow(
                problem=pb.name, example=ex, located_in=loc, shape=_shape(pb.agents), objective=obj,
                thesis_cost=thesis.costs[obj], thesis_min_clearance=thesis.min_clearance,
                thesis_converged=thesis.converged,
                printed_cost=None if refX is None else expected_cost(refX, pb.formations, pb.probabilities,
                                                                     objective=obj),
                printed_min_clearance=ref_clear,
                nlp_cost=nlp.expected_cost, nlp_min_clearance=nlp.min_clearance, nlp_status=nlp.status,
                nlp_time=nlp.solve_time,
            ))
    rows.sort(key=lambda r: (r.example, r.located_in, OBJECTIVES.index(r.objective)))
    return ComparisonTable(tuple(rows), _markdown(rows))


def solve(problem: Any, *, progress: bool = False) -> dict:
    """Solve a ``special_formation`` problem in memory; return the summary of :meth:`SpecialFormationResult.to_dict`."""
    return _summary(problem, _solve(problem))
