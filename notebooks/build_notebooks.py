"""Build the notebooks of ``notebooks/`` from the cell lists in this file.

The notebooks are generated artefacts: edit the cells here, then run

    python notebooks/build_notebooks.py            # (re)write notebooks/*.ipynb
    python notebooks/build_notebooks.py --check    # exit 1 if a notebook differs from this file

Each notebook is written without outputs, with deterministic cell ids, so that
the committed ``.ipynb`` files are exactly what this script produces
(``tests/test_notebooks.py`` checks that, and executes every notebook).

Notebooks (issue 7, section 4):

- ``ch5_reconfiguration.ipynb``: Section 5.5, Examples 1-3 (Figures 5.1-5.12),
  the cost and clearance table against the thesis's printed positions, one
  crowded instance.
- ``ch2_mapping.ipynb``: the thesis's random mappings against exact
  assignment (the Table 2.1 / 2.2 analogues).
- ``ch2_ch3_formation.ipynb``: Section 2.4, Examples 1-3 and Section 3.5
  (Figures 2.10-2.28, 3.4-3.8), and the safety filter.
- ``ch4_event_triggered.ipynb``: Section 4.4, Examples 1-2 (Figures
  4.2-4.12), event counts, exact time of impact, exact assignment.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent

KERNELSPEC = {"name": "python3", "display_name": "Python 3", "language": "python"}


def md(text: str) -> tuple[str, str]:
    return ("markdown", textwrap.dedent(text).strip("\n"))


def code(text: str) -> tuple[str, str]:
    return ("code", textwrap.dedent(text).strip("\n"))


# ---------------------------------------------------------------------------
# shared cells
# ---------------------------------------------------------------------------

SETUP = code('''
    %matplotlib inline
    import time
    import warnings
    from pathlib import Path

    import matplotlib.pyplot as plt
    import numpy as np
    from IPython.display import Markdown, display

    import optformation as of

    T_START = time.perf_counter()
    plt.rcParams["figure.dpi"] = 72


    def find_problems() -> Path:
        """The repository's problems/ folder: searched upwards from the working directory, then from the package."""
        starts = [Path.cwd().resolve(), Path(of.__file__).resolve().parent]
        for start in starts:
            for d in (start, *start.parents):
                if (d / "problems" / "thesis").is_dir():
                    return d / "problems"
        raise FileNotFoundError(f"no problems/thesis folder above {starts[0]} or {starts[1]}")


    def md_table(header, rows):
        """A Markdown table (for display)."""
        lines = ["| " + " | ".join(map(str, header)) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(map(str, r)) + " |" for r in rows]
        return Markdown("\\n".join(lines))


    def fmt(x, spec=".4g"):
        return "-" if x is None else format(x, spec)


    PROBLEMS = find_problems()
    THESIS = PROBLEMS / "thesis"
    print("optformation", of.__version__, "| problem files:", THESIS)
''')

FOOTER = code('''
    print(f"notebook run time: {time.perf_counter() - T_START:.1f} s")
''')


# ---------------------------------------------------------------------------
# ch5_reconfiguration.ipynb
# ---------------------------------------------------------------------------

CH5 = [
    md(r'''
    # Chapter 5: the special formation (Section 5.5, Examples 1-3)

    During idle time the group moves to a *special formation* $P$ from which the next, still unknown,
    formation $F^s$ (probability $q^s$) is reached as cheaply as possible.

    **The thesis** (Chapter 5) builds $P$ in two stages:

    1. *Algorithm 10* (Section 5.2): for each predefined formation $F^s$ the random mapping of eqs. (5.6)-(5.12)
       ($\kappa = 10$ initial iterations of $\eta = 5$ random mappings) from the current positions, then the
       weighted mean of eq. (5.13), $p_j(a) = \sum_s q^s f^s_{m^s_{op}(j)}$;
    2. an anti-overlap shift: *Theorem 3* for circles (eqs. 5.14-5.37, clearance $\varepsilon = 0.2$, moving
       coefficient $\mu = 0.3$, Remark 7) or *Theorem 4* for ellipses (eqs. 5.38-5.61, Remark 8).

    **optformation** solves the problem the two stages approximate as one constrained NLP
    (`optformation.special_formation`, casadi + ipopt): the expected cost $\sum_s q^s c(P, F^s_{\sigma^s})$ with
    *exact* per-formation assignments $\sigma^s$ (`optformation.assign`), under *exact* non-overlap (one
    separating line per pair of ellipses, exact by convex duality; every answer is verified with the exact
    distance), for three objectives: the thesis's expected total distance ("sum", eq. 5.9), the expected energy
    ("sumsq") and the expected reconfiguration time at unit speed ("bottleneck").  Every answer (the thesis's
    printed positions included) is evaluated by `optformation.expected_cost` with exact assignments.

    This notebook runs all twelve cases of Section 5.5 (agents located in $F^1 \dots F^4$ for Examples 1-3),
    draws them like Figures 5.1-5.12, tabulates costs and min clearances against the thesis's printed positions, and
    runs one crowded instance where the heuristic's shifts are costly.  Everything runs at full size here
    (about 20 s); the benchmark with 50 and 200 agents is
    `python benchmarks/bench_reconfiguration.py --objectives sum sumsq bottleneck`.
    '''),
    SETUP,
    md(r'''
    ## The twelve problem files

    `problems/thesis/ch5-example{1,2,3}-F{1,2,3,4}.toml`: Example 1 has dot agents, Example 2 circles with radii
    $r = \{2, 3, 4, 3, 2\}$, Example 3 ellipses; in file `-Fk` agent $j$ starts at point $j$ of $F^k$.  Their
    `[reference]` holds what the thesis printed: the positions $P_k(c)$ (Example 2) and $P_k(e)$ (Example 3), and
    for Example 1 the mappings $m_{op}$, whose positions follow from eq. (5.13).
    '''),
    code(r'''
    from optformation.plotting.reconfiguration import plot_comparison, plot_special_formation
    from optformation.runs.special_formation import reproduce_section_5_5
    from optformation.reconfiguration import special_positions

    files = sorted(THESIS.glob("ch5-example*-F*.toml"))
    problems = [of.load_problem(f) for f in files]
    assert len(problems) == 12, [f.name for f in files]


    def printed_positions(pb):
        """The thesis's printed P_k(c) / P_k(e); Example 1 prints the mappings m_op: their positions by eq. (5.13)."""
        ref = pb.reference
        if ref.positions is not None:
            return np.asarray(ref.positions, dtype=float), "thesis printed"
        return special_positions(pb.formations, pb.probabilities, ref.mappings), "thesis printed m_op, eq. (5.13)"


    display(md_table(
        ["problem", "agents", "N", "probabilities q", "printed reference"],
        [[pb.name, pb.agents.shape, pb.n, ", ".join(f"{q:g}" for q in pb.probabilities), pb.reference.source]
         for pb in problems],
    ))
    '''),
    md(r'''
    ## Costs and min clearances: thesis heuristic, thesis's printed positions, NLP

    `reproduce_section_5_5` runs, for every file, the thesis baseline (the file's `[method]`: Algorithm 10 with
    Theorem 3 or 4, seeded by the file), evaluates the thesis's printed positions, and solves the NLP for each
    objective (the gap `d_safe` = 0.2, the thesis's $\varepsilon$).  Costs are expected costs with exact
    per-formation assignments; min clearances are exact smallest distances (centre distances for dots).  The last
    column is the NLP's
    change against the better of the thesis baseline and the printed positions.
    '''),
    code(r'''
    t0 = time.perf_counter()
    table = reproduce_section_5_5(THESIS)
    print(f"reproduce_section_5_5: {len(table.rows)} rows in {time.perf_counter() - t0:.1f} s")
    display(Markdown(table.markdown))
    '''),
    md(r'''
    Per example and objective (over the four starting formations): the NLP's mean and worst change against the
    best thesis answer, and the smallest min clearance of each method.
    '''),
    code(r'''
    rows = []
    for ex in (1, 2, 3):
        for obj in ("sum", "sumsq", "bottleneck"):
            rs = [r for r in table.rows if r.example == ex and r.objective == obj]
            printed = [r.printed_min_clearance for r in rs if r.printed_min_clearance is not None]
            rows.append([
                ex, rs[0].shape, obj,
                f"{-100 * np.mean([r.improvement for r in rs]):+.2f}%",
                f"{-100 * min(r.improvement for r in rs):+.2f}%",
                fmt(min(r.thesis_min_clearance for r in rs), ".3g"),
                fmt(min(printed) if printed else None, ".3g"),
                fmt(min(r.nlp_min_clearance for r in rs), ".3g"),
            ])
    display(md_table(["example", "shape", "objective", "NLP vs best thesis (mean)", "(worst)",
                      "thesis min clearance", "printed min clearance", "NLP min clearance"], rows))
    never_worse = all(r.nlp_cost <= r.best_thesis * (1 + 1e-9) for r in table.rows)
    shaped_ok = all(r.nlp_min_clearance >= 0.2 for r in table.rows if r.shape != "point")
    print("NLP never worse than the thesis's best:", never_worse, "| shaped agents at least 0.2 apart:", shaped_ok)
    '''),
    md(r'''
    ## Figures like 5.1-5.12

    For each case: the predefined formations (`*`, one colour each), the current positions $P$ (triangles) and
    the special formation (circles; for shaped agents their ellipses, filled).  Figures 5.1-5.4 are Example 1
    (dots), 5.5-5.8 Example 2 (circles), 5.9-5.12 Example 3 (ellipses), each for agents located in
    $F^1 \dots F^4$.  The first grid is the thesis's two-stage heuristic as run here, with the thesis's printed
    positions (squares; dashed ellipses); the second is the NLP's answer for "sum".
    '''),
    code(r'''
    solutions = {}
    t0 = time.perf_counter()
    for pb in problems:
        thesis = of.special_formation(pb.agents, pb.formations, pb.probabilities, params=pb.method, seed=pb.seed)
        nlp = of.special_formation(pb.agents, pb.formations, pb.probabilities, objective="sum", method="nlp",
                                   seed=pb.seed)
        printed, how = printed_positions(pb)
        solutions[pb.name] = {"thesis": thesis, "nlp": nlp, "printed": printed, "how": how}
    print(f"24 solves in {time.perf_counter() - t0:.1f} s")
    # the same seeds give the same answers as in the table above
    by_name = {r.problem: r for r in table.rows if r.objective == "sum"}
    print("largest difference to the table (thesis cost, NLP cost):",
          max(abs(s["thesis"].costs["sum"] - by_name[n].thesis_cost) for n, s in solutions.items()),
          max(abs(s["nlp"].expected_cost - by_name[n].nlp_cost) for n, s in solutions.items()))
    '''),
    code(r'''
    def special_grid(which, label, with_printed):
        """The twelve cases in a 3 x 4 grid: the special formation `which` ("thesis" or "nlp")."""
        fig, axes = plt.subplots(3, 4, figsize=(24, 18))
        for k, pb in enumerate(problems):
            ax = axes.flat[k]
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(True, alpha=0.3)
            s = solutions[pb.name]
            shaped = pb.agents.shape != "point"
            a, b = pb.agents.semi_axes
            plot_special_formation(
                pb.formations, pb.agents.positions, s[which].positions,
                a=a if shaped else None, b=b if shaped else None, headings=pb.agents.headings,
                names=pb.formation_names, ax=ax, title=f"like Figure 5.{k + 1}: {pb.name}", label=label,
                extra={s["how"]: s["printed"]} if with_printed else None,
            )
        fig.tight_layout()
        plt.show()


    special_grid("thesis", "thesis two-stage (run here)", with_printed=True)
    '''),
    code(r'''
    special_grid("nlp", "NLP (sum)", with_printed=False)
    '''),
    md(r'''
    ### The printed positions against the reproduction (Example 2, agents located in $F^1$)

    The random mapping of Section 5.2 depends on its random draws, so the reproduction finds other mappings
    $m_{op}$ than the thesis did and its positions differ from the printed $P_1(c)$; the last row compares the
    expected costs.  The NLP moves the agents to lower the expected cost while the circles stay at least 0.2
    apart.
    '''),
    code(r'''
    name = "ch5-example2-F1"
    s = solutions[name]
    pb = next(p for p in problems if p.name == name)
    rows = []
    for j in range(pb.n):
        rows.append([j + 1] + [f"({x:.2f}, {y:.2f})" for x, y in
                               (s["printed"][j], s["thesis"].positions[j], s["nlp"].positions[j])])
    costs = [of.expected_cost(s["printed"], pb.formations, pb.probabilities, objective="sum"),
             s["thesis"].costs["sum"], s["nlp"].expected_cost]
    rows.append(["expected cost (sum)"] + [f"{c:.4f}" for c in costs])
    display(md_table(["agent", "thesis printed P_1(c)", "thesis heuristic (run here)", "NLP (sum)"], rows))
    '''),
    md(r'''
    ### Thesis heuristic against the NLP for each objective (agents located in $F^1$)

    "bottleneck" is the expected time to reach the next formation at unit speed, which the thesis does not
    optimise; its optimum is visibly different from the "sum" optimum.
    '''),
    code(r'''
    for name in ("ch5-example1-F1", "ch5-example2-F1", "ch5-example3-F1"):
        pb = next(p for p in problems if p.name == name)
        s = solutions[name]
        mk = of.special_formation(pb.agents, pb.formations, pb.probabilities, objective="bottleneck", seed=pb.seed)
        shaped = pb.agents.shape != "point"
        a, b = pb.agents.semi_axes
        results = {
            f"thesis (sum {s['thesis'].costs['sum']:.2f}, bottleneck {s['thesis'].costs['bottleneck']:.2f})":
                s["thesis"].positions,
            f"NLP sum ({s['nlp'].costs['sum']:.2f})": s["nlp"].positions,
            f"NLP bottleneck ({mk.costs['bottleneck']:.2f})": mk.positions,
        }
        plot_comparison(pb.formations, pb.agents.positions, results, a=a if shaped else None,
                        b=b if shaped else None, headings=pb.agents.headings, title=name)
        plt.show()
    '''),
    md(r'''
    ## A crowded instance

    Section 5.5's formations are far apart, so non-overlap hardly binds and eq. (5.13) is nearly optimal (the
    gains above are about 1% for "sum").  Here 20 ellipses have four predefined formations occupying the *same*
    region (`generate_problem(..., overlap=1.0)`): the weighted means of eq. (5.13) pile up, and the thesis's
    shifts of (5.49) (a whole semi-major axis) and (5.55) push the agents far.
    '''),
    code(r'''
    crowd = of.generate_problem("special_formation", 20, seed=20, shape="ellipse", overlap=1.0)
    t0 = time.perf_counter()
    th = of.special_formation(crowd.agents, crowd.formations, crowd.probabilities, method="thesis", seed=crowd.seed)
    t_th = time.perf_counter() - t0
    t0 = time.perf_counter()
    nl = of.special_formation(crowd.agents, crowd.formations, crowd.probabilities, objective="sum", seed=crowd.seed)
    t_nl = time.perf_counter() - t0
    display(md_table(
        ["method", "expected sum", "expected sumsq", "expected bottleneck", "min clearance", "status", "seconds"],
        [[f"thesis (Algorithm 10 + Theorem 4)", f"{th.costs['sum']:.2f}", f"{th.costs['sumsq']:.1f}",
          f"{th.costs['bottleneck']:.3f}", f"{th.min_clearance:.3g}", th.status, f"{t_th:.2f}"],
         [f"NLP (sum)", f"{nl.costs['sum']:.2f}", f"{nl.costs['sumsq']:.1f}", f"{nl.costs['bottleneck']:.3f}",
          f"{nl.min_clearance:.3g}", nl.status, f"{t_nl:.2f}"]],
    ))
    print(f"NLP reduces the expected total distance by {100 * (1 - nl.costs['sum'] / th.costs['sum']):.1f}%")
    a, b = crowd.agents.semi_axes
    plot_comparison(crowd.formations, crowd.agents.positions, {"thesis": th.positions, "NLP (sum)": nl.positions},
                    a=a, b=b, headings=crowd.agents.headings, title="crowded: 20 ellipses, four overlapping formations")
    plt.show()
    '''),
    md(r'''
    ## Summary

    - All twelve cases of Section 5.5 run through the public API; the thesis's heuristic (as reproduced) and its
      printed positions are evaluated on the same exact cost.
    - The NLP is checked above never to be worse than the better of the two, and it keeps shaped agents at least
      0.2 apart by the exact distance; Theorem 3 keeps $\varepsilon = 0.2$ between circles, Theorem 4 only
      non-overlap (its $\varepsilon$ is an extra moving length), which is why the thesis min clearances of
      Example 3 and the printed $P_2(e)$, $P_4(e)$ fall below 0.2 (the thesis's answers say so:
      `clearance_met` is False and `warnings` names the shortfall).
    - With five agents and far-apart formations, eq. (5.13) is nearly optimal for "sum" and "sumsq" and the
      gains are small; "bottleneck", which the thesis does not optimise, gains more; on the crowded instance the
      heuristic's shifts cost far more than the NLP's answer.
    - For the same probabilities the optimum does not depend on where the agents start (only the assignments
      do), which is why the NLP costs of the four files of an example nearly agree.
    '''),
    FOOTER,
]


# ---------------------------------------------------------------------------
# ch2_mapping.ipynb
# ---------------------------------------------------------------------------

MAPPING = [
    md(r'''
    # Mapping: the thesis's random mappings against exact assignment (Tables 2.1 and 2.2)

    The thesis chooses which agent goes to which formation point by searching for the mapping of least total
    moving distance $L = \sum_i |p_i - f_{\pi(i)}|$ (eqs. 2.22, 3.21, 5.9) *at random*:

    - *Algorithm 4* (Section 2.3.3): $\eta$ random mappings per round, keep the best;
    - the *adaptive random mapping* of Section 3.4 ($\kappa$ initial iterations, then a shrinking pool);
    - the random mapping of Section 5.2 (eqs. 5.6-5.12), used by Algorithm 10;
    - *Algorithm 8* (Section 4.3.3): agent by agent, each takes its nearest free point.

    Its Tables 2.1 and 2.2 report rounds and run times of whole formation simulations against $\eta$ and the
    number of agents $n$.

    **optformation**: the minimum of $L$ over mappings is a linear assignment problem, solved exactly in
    $O(n^3)$ by `optformation.assign` (scipy's `linear_sum_assignment`; with `free_translation=True` for the
    displacement formations of Chapters 2-3).  `optformation.compare_mapping` runs every heuristic and the exact
    assignment on the same random instances and reports the optimality gap $L/L_{exact} - 1$, rounds and times.

    This notebook uses 3 instances per $n$ and $n \le 100$ (about 2 s).  The full numbers (5 instances, $n$ up to
    1000, about 15 s) come from `optformation compare-mapping` (or `python -m optformation compare-mapping`).
    '''),
    SETUP,
    md(r'''
    ## The thesis's own instances

    The initial positions and formations of the thesis's examples, taken as mapping instances: the cost $L$ of
    the file's initial mapping, of each heuristic run to convergence (no improvement for 20 rounds, with the
    file's $\eta$ or 5), and of the exact assignment to the absolute points.  For the displacement formations
    (Chapters 2-3) the exact assignment with a free translation is also given; there only displacements matter.
    '''),
    code(r'''
    from optformation.assignment import make_mapper

    names = ["ch2-example1", "ch2-example2", "ch2-example3", "ch3-example", "ch4-example1"]
    rows = []
    for name in names:
        pb = of.load_problem(THESIS / f"{name}.toml")
        P, F = pb.agents.positions, pb.formation
        init = pb.mapping.initial_array(pb.n)
        eta = pb.mapping.eta or 5
        cost_init = float(np.linalg.norm(P - F[init], axis=1).sum())
        heur = {}
        for mapper in ("random", "adaptive", "ch5-random", "nearest"):
            m = make_mapper(mapper, eta=None if mapper == "nearest" else eta, seed=pb.seed)
            heur[mapper] = m.solve(P, F, initial=init, patience=20, max_rounds=2000).cost
        exact = of.assign(P, F).cost
        exact_tr = of.assign(P, F, free_translation=True).cost if pb.kind == "formation" else None
        rows.append([name, pb.n, eta, f"{cost_init:.2f}"] + [f"{heur[k]:.2f}" for k in heur]
                    + [f"{exact:.2f}", fmt(exact_tr, ".2f")])
    display(md_table(["problem", "n", "eta", "initial mapping", "random (Alg. 4)", "adaptive (Sec. 3.4)",
                      "ch5 random (Sec. 5.2)", "nearest (Alg. 8)", "exact", "exact, free translation"], rows))
    '''),
    md(r'''
    The adaptive mapping of Section 3.4 freezes as soon as its screening group of the last $\kappa$ optima holds
    one mapping only: when none of its $\kappa\eta$ initial random mappings beats the initial mapping, it
    returns the initial mapping unchanged (as the thesis specifies).

    For Chapter 4's agents, the thesis reads off Figures 4.3 and 4.8 an initial distance to the formation of
    "about 110" with the identity mapping and "about 80" with Algorithm 8 (the `[reference]` of
    `ch4-example{1,2}.toml`); the row `ch4-example1` gives the identity's and Algorithm 8's costs next to the
    exact optimum.
    '''),
    code(r'''
    for name in ("ch4-example1", "ch4-example2"):
        pb = of.load_problem(THESIS / f"{name}.toml")
        print(f"{name}: thesis's read-off initial distance ~{pb.reference.distance:g} ({pb.reference.source})")
    '''),
    md(r'''
    ## Random instances: the gap against $n$ and $\eta$

    $n$ agents and $n$ points uniform in a square of side $10\sqrt n$; every heuristic starts from the identity
    and stops after 20 rounds without improvement (capped at 2000 rounds).
    '''),
    code(r'''
    from optformation.mapping_compare import LABELS, THESIS_TABLE_2_1, THESIS_TABLE_2_2
    from optformation.plotting.mapping import plot_mapping_gap

    NS = (3, 5, 7, 10, 20, 50, 100)
    ETAS = (0, 3, 5, 10, 20, 30)
    t0 = time.perf_counter()
    result = of.compare_mapping(ns=NS, etas=ETAS, seeds=3)
    print(f"compare_mapping: {len(result.records)} runs in {time.perf_counter() - t0:.1f} s "
          f"(3 instances per n; the full command uses 5 and n up to 1000)")
    header = ["mapper", "eta"] + [f"n = {n}" for n in NS]
    rows = []
    for mapper, eta in dict.fromkeys((r["mapper"], r["eta"]) for r in result.rows):
        cells = []
        for n in NS:
            r = result.row(mapper, n, eta)
            cells.append("-" if r is None else f"{100 * r['gap_mean']:.1f}%")
        rows.append([LABELS[mapper], "-" if eta is None else eta] + cells)
    display(Markdown("**Mean optimality gap** $L/L_{exact} - 1$:"))
    display(md_table(header, rows))
    '''),
    code(r'''
    display(plot_mapping_gap(result))
    '''),
    code(r'''
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.4))
    for ax, n in zip(axes, (5, 10, 50)):
        for mapper, style in (("random", "o-"), ("adaptive", "s--"), ("ch5-random", "^--")):
            pts = sorted((r["eta"], 100 * r["gap_mean"]) for r in result.rows
                         if r["mapper"] == mapper and r["n"] == n)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=LABELS[mapper])
        near = result.row("nearest", n)
        ax.axhline(100 * near["gap_mean"], color="k", linestyle=":", label=LABELS["nearest"])
        ax.set_title(f"n = {n}")
        ax.set_xlabel("eta (random mappings per round)")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("mean optimality gap (%)")
    axes[0].legend(fontsize=8)
    fig.suptitle("Gap against eta (exact assignment: 0)")
    plt.show()
    '''),
    md(r'''
    ## Tables 2.1 and 2.2 next to ours

    **The thesis's numbers are not reproduced here and are not comparable one to one**: its rounds are control
    rounds of a whole formation simulation until the formation is established, and its times are those of whole
    simulations on the thesis's machine.  Ours are rounds of the mapper alone on a fixed instance and the mapper's
    wall time.  The thesis's tables as printed (`THESIS_TABLE_2_1`, `THESIS_TABLE_2_2`):
    '''),
    code(r'''
    display(md_table(["eta", "thesis Table 2.1: rounds", "thesis Table 2.1: time (s)"],
                     [[eta, r, t] for eta, (r, t) in sorted(THESIS_TABLE_2_1.items())]))
    etas22 = sorted({e for row in THESIS_TABLE_2_2.values() for e in row})
    display(md_table(["n"] + [f"thesis Table 2.2: eta = {e} (s)" for e in etas22],
                     [[n] + [fmt(row.get(e), ".2f") for e in etas22] for n, row in sorted(THESIS_TABLE_2_2.items())]))
    '''),
    md(r'''
    And the analogues from this run (`MappingComparison.thesis_tables_markdown`, which labels the thesis's
    columns):
    '''),
    code(r'''
    display(Markdown(result.thesis_tables_markdown()))
    '''),
    md(r'''
    ## Exact assignment at scale

    One instance with 1000 agents: the exact assignment takes well under a second for each cost, while the
    heuristics' gap keeps growing with $n$ (see the figure above).
    '''),
    code(r'''
    from optformation.mapping_compare import random_instance

    P, F = random_instance(1000, seed=0)
    for cost in ("sum", "sumsq", "bottleneck"):
        t0 = time.perf_counter()
        res = of.assign(P, F, cost=cost)
        print(f"n = 1000, {cost:10s}: cost {res.cost:12.2f}, exact {res.exact}, {1e3 * (time.perf_counter() - t0):.1f} ms")
    '''),
    md(r'''
    ## Summary

    - The exact assignment has gap 0 by construction and costs about a millisecond up to $n = 100$.
    - The random mappings are exact only for very small groups: their gap grows quickly with $n$ and is only
      slowly reduced by a larger $\eta$; Algorithm 8 (greedy nearest) stays within tens of percent.
    - Full numbers: `optformation compare-mapping` (writes `compare-mapping.md`, `.csv`, `.png`).
    '''),
    FOOTER,
]


# ---------------------------------------------------------------------------
# ch2_ch3_formation.ipynb
# ---------------------------------------------------------------------------

FORMATION = [
    md(r'''
    # Chapters 2-3: displacement-based formation control of elliptical agents

    **The thesis.**  Chapter 2 (Algorithm 6) drives elliptical agents to the *displacements* of a formation $F$
    (eq. 2.11) with the neighbourhood consensus control of eqs. (2.12)-(2.19) (sensing range $R_{sen}$,
    Assumption 2), avoids collisions with Algorithm 5 (collision angle (2.23), midline (2.25), step (2.30) within
    the avoidance range $R_{avo}$), turns the agents by the self-centre-based rotation of Section 2.3.5, and
    chooses the mapping by Algorithm 4 (random mappings).  Chapter 3 replaces the controller by the adaptive one
    of eqs. (3.5)-(3.6) with oval sensing ranges (3.4), the avoidance by eqs. (3.7)-(3.12) with the adaptive
    $\zeta$, and the mapping by the adaptive random mapping of Section 3.4.  Section 2.4 has three examples
    (Figures 2.10-2.28, Tables 2.1-2.2), Section 3.5 one (Figures 3.4-3.8).

    **optformation** runs the thesis's parts faithfully as baselines (`optformation.control.displacement`,
    `optformation.thesis.avoidance`, `optformation.thesis.rotation`) in one simulation loop
    (`optformation.simulation.Simulation`) that audits every step with the *exact* distance
    (`optformation.separation`), and replaces the avoidance by a safety filter
    (`optformation.control.safety_filter.SafetyFilter`): one small QP per step, a discrete-time control barrier
    function on the exact distance of every close pair, which keeps every pair at least $d_{safe}$ apart.

    **Settings** (the problem files', except where said):

    - the Chapter 2 files use the step $\Delta t = 0.1$ (their Thesis note: Algorithm 6 applies the whole control
      (2.19) once per iteration, i.e. $\Delta t = 1$, which jumps agent 1 of Example 1, whose avoidance group is
      empty at the start, onto agent 2 in the first step; shown below);
    - here the thesis's methods use the exact distance kernel (`method.distance = "fast"`) instead of the boundary
      search of Algorithms 1-3 (`"search"`, the files' default: the same distance, approximately, and many times
      slower per step);
    - every run is capped at `MAX_STEPS` steps (`stop.max_steps`, a guard; the table says when a run was stopped
      by it).

    The runs use `optformation.simulation.simulate_problem` (the problem's method, mapping, stop rules and seed;
    no files written).

    The full comparison, including the thesis's own search, is `python benchmarks/bench_formation.py
    --thesis-search`; one problem with all its figures is `optformation run problems/thesis/ch3-example.toml`.
    '''),
    SETUP,
    code(r'''
    from optformation.plotting import formation as pf
    from optformation.errors import CollisionWarning
    from optformation.runs.formation import simulate_problem

    MAX_STEPS = 1500
    NAMES = ["ch2-example1", "ch2-example2", "ch2-example3", "ch3-example"]
    EXACT_DISTANCE = ['method.distance="fast"']  # for the thesis's methods (see above)


    def load(name, overrides=(), method=None, max_steps=MAX_STEPS):
        "The problem file `name`, with `overrides` and at most `max_steps` steps."
        return of.load_problem(THESIS / f"{name}.toml", method=method,
                               overrides=[*overrides, f"stop.max_steps={max_steps}"])


    def simulate(problem):
        "Simulate a formation problem with its method and mapping (no files written); (result, seconds)."
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", CollisionWarning)  # collisions are counted in the tables
            res = simulate_problem(problem)
        return res, time.perf_counter() - t0


    def summary_row(label, res, wall):
        s = res.summary()
        reached = "yes" if res.converged else ("stalled" if res.stalled else f"no (stopped at {res.steps} steps)")
        return [label, reached, fmt(s["time_to_formation"], ".4g"), res.steps, f"{s['path_length']:.1f}",
                fmt(s["min_clearance"], ".3g"), f"{s['n_collisions']} ({s['collided_pairs']} pairs)",
                f"{s['formation_error']:.3g}", s["communication"], f"{wall:.1f}"]


    HEADER = ["problem / method", "formation reached", "time to formation", "steps", "path length",
              "min clearance", "colliding steps", "final distance to formation", "communications", "wall (s)"]
    '''),
    md(r'''
    ## The thesis's examples with the thesis's methods

    | file | thesis | method | mapping |
    | --- | --- | --- | --- |
    | `ch2-example1.toml` | Section 2.4, Example 1 (Figures 2.10-2.15) | Algorithm 6 | fixed $\{3\,1\,2\,5\,4\}$ |
    | `ch2-example2.toml` | Example 2 (Figures 2.16-2.22) | Algorithm 6 | Algorithm 4, $\eta = 5$ |
    | `ch2-example3.toml` | Example 3, ten agents (Figures 2.23-2.28) | Algorithm 6 | Algorithm 4, $\eta = 10$ |
    | `ch3-example.toml` | Section 3.5 (Figures 3.4-3.8) | eqs. (3.5)-(3.12) | Section 3.4, $\kappa = 6$ |

    "time to formation" is simulated time (steps times $\Delta t$); the thesis counts rounds (Table 2.1: 345 for
    Example 1, 96 for Example 2, averages of five runs).
    '''),
    code(r'''
    FIGS = {"ch2-example1": "2.10, 2.11, 2.13", "ch2-example2": "2.16, 2.17, 2.19",
            "ch2-example3": "2.23, 2.24, 2.26", "ch3-example": "3.4, 3.5"}
    runs = {}
    for name in NAMES:
        pb = load(name, EXACT_DISTANCE)
        runs[name] = (pb, *simulate(pb))
    display(md_table(HEADER, [summary_row(f"{n} / {runs[n][0].method_name}", runs[n][1], runs[n][2]) for n in NAMES]))
    for name in ("ch2-example1", "ch2-example2"):
        ref = runs[name][0].reference
        print(f"{name}: {ref.source} (the thesis's number): {ref.rounds} rounds; here: {runs[name][1].steps} steps")
    # why dt = 0.1: one step of Example 1 with Algorithm 6's dt = 1
    pb1 = load("ch2-example1", EXACT_DISTANCE + ["method.dt=1"], max_steps=1)
    res1, _ = simulate(pb1)
    print(f"ch2-example1 with dt = {pb1.method.dt:g}, one step: colliding pairs (1-based) "
          f"{sorted({(i + 1, j + 1) for _, i, j, _ in res1.collisions})}")
    '''),
    md(r'''
    Trajectories (ellipses at the start dashed, at the end solid, every few steps faint; triangles the initial
    centres, crosses the formation points), the exact distance of each agent to its nearest neighbour, and the
    distance to the formation (sum of distances to the mapped points after the best translation), like the
    thesis's figures named in each title.
    '''),
    code(r'''
    for name in NAMES:
        pb, res, _ = runs[name]
        fig, axes = plt.subplots(1, 3, figsize=(19, 5.6))
        axes[0].set_aspect("equal", adjustable="datalim")
        pf.plot_trajectories(res, ax=axes[0], title=f"{name}: trajectories")
        pf.plot_min_distance(res, ax=axes[1])
        pf.plot_formation_error(res, ax=axes[2], log=True)
        fig.suptitle(f"{pb.title} (like Figures {FIGS[name]})")
        fig.tight_layout()
        plt.show()
    '''),
    md(r'''
    Headings (Figures 2.12/2.18/2.25), controls (Figures 2.14-2.15), the communication times of the random
    mappings (Figures 2.22, 3.8) and the adaptive $\zeta$ of eq. (3.10) (Figure 3.7; zero while no agent is in
    another's avoidance range):
    '''),
    code(r'''
    fig, axes = plt.subplots(2, 3, figsize=(19, 9))
    ex1, ex2, ch3 = runs["ch2-example1"][1], runs["ch2-example2"][1], runs["ch3-example"][1]
    pf.plot_headings(ex1, ax=axes[0, 0], title="ch2-example1: heading angles (Figure 2.12)")
    pf.plot_controls(ex1, "x", ax=axes[0, 1], title="ch2-example1: u_x (Figure 2.14)")
    pf.plot_controls(ex1, "y", ax=axes[0, 2], title="ch2-example1: u_y (Figure 2.15)")
    pf.plot_communication(ex2, ax=axes[1, 0], title="ch2-example2: communication times (Figure 2.22)")
    pf.plot_communication(ch3, ax=axes[1, 1], title="ch3-example: communication times (Figure 3.8)")
    pf.plot_info(ch3, "avoidance.zeta", ax=axes[1, 2], title="ch3-example: adaptive zeta (Figure 3.7)")
    fig.tight_layout()
    plt.show()
    '''),
    md(r'''
    ## The safety filter

    The same problems (same step, same mapping), with the avoidance replaced by the safety filter
    (`method="safety-filter"`) around the thesis's own nominal controller (`method.nominal` = the file's method;
    Algorithm 5 or eqs. (3.7)-(3.12) and the rotation removed).  The filter keeps $d_{safe} = 0.1$ by
    construction; the thesis's avoidance has no such margin.  Both are judged by the same exact audit ("colliding
    steps").  "stalled" means the controller reached a fixed point short of the formation (for instance a sensing
    graph that fell apart).  Around a plain proportional controller toward the absolute points
    (`load_problem(path, method="safety-filter")`): see `benchmarks/bench_formation.py`.
    '''),
    code(r'''
    sf_runs = {}
    rows = []
    for name in NAMES:
        base = runs[name][0]
        pb = load(name, [f'method.nominal="{base.method_name}"'], method="safety-filter")
        res, wall = simulate(pb)
        sf_runs[name] = res
        rows.append(summary_row(f"{name} / {base.method_name} (thesis)", runs[name][1], runs[name][2]))
        rows.append(summary_row(f"{name} / safety filter around {base.method_name}", res, wall))
    display(md_table(HEADER, rows))
    '''),
    md(r'''
    Where a run stalled: the sensing graph at its last state (Assumption 2 for Chapter 2, the ovals of eq. (3.4)
    for Chapter 3).  The displacement controllers only couple agents that sense each other, so with a graph that
    is not connected each part settles on its own and the formation is never reached.
    '''),
    code(r'''
    import networkx as nx

    for name, res in {**{(n, "thesis"): runs[n][1] for n in NAMES}, **{(n, "safety filter"): sf_runs[n] for n in NAMES}}.items():
        if not res.stalled:
            continue
        prm = runs[name[0]][0].method
        G = of.sensing_graph(res.ellipses(-1), prm.R_sen, model="oval" if name[0].startswith("ch3") else "edge")
        parts = nx.weakly_connected_components(G) if G.is_directed() else nx.connected_components(G)
        print(f"{name[0]} / {name[1]}: stalled at t = {res.t[-1]:g} with distance to formation "
              f"{res.formation_error[-1]:.3g}; sensing graph components (agents, 1-based): "
              f"{sorted(sorted(i + 1 for i in c) for c in parts)}")
    '''),
    md(r'''
    Example 1 (fixed mapping), the thesis's avoidance against the safety filter around the same nominal
    controller: trajectories and the exact distance to the nearest agent (the dashed line is $d_{safe}$), and the
    comparison in numbers.
    '''),
    code(r'''
    name = "ch2-example1"
    th, sf = runs[name][1], sf_runs[name]
    fig, axes = plt.subplots(2, 2, figsize=(14, 11))
    for ax in axes[0]:
        ax.set_aspect("equal", adjustable="datalim")
    pf.plot_trajectories(th, ax=axes[0, 0], title="thesis: Algorithm 5 + rotation")
    pf.plot_trajectories(sf, ax=axes[0, 1], title="safety filter (nominal: thesis-ch2)")
    pf.plot_min_distance(th, ax=axes[1, 0], title="thesis: distance to the nearest agent")
    pf.plot_min_distance(sf, ax=axes[1, 1], title="safety filter: distance to the nearest agent", d_safe=0.1)
    fig.tight_layout()
    plt.show()
    s_th, s_sf = th.summary(), sf.summary()
    display(md_table(["", "time to formation", "path length", "min clearance", "colliding steps"],
                     [["thesis (Algorithm 5)", fmt(s_th["time_to_formation"]), f"{s_th['path_length']:.1f}",
                       fmt(s_th["min_clearance"], ".3g"), s_th["n_collisions"]],
                      ["safety filter", fmt(s_sf["time_to_formation"]), f"{s_sf['path_length']:.1f}",
                       fmt(s_sf["min_clearance"], ".3g"), s_sf["n_collisions"]]]))
    '''),
    md(r'''
    ## Summary

    The tables above give, for each example, whether and when the formation was reached, the path length, the
    exact minimum clearance and the steps with contact found by the audit, for the thesis's methods and for the
    safety filter around the same nominal controllers.  The filter's guarantee is a margin $d_{safe}$ on the
    exact distance, which the audit confirms; the thesis's avoidance is judged by the same audit.  The thesis's
    own distance search and the proportional nominal controller: `python benchmarks/bench_formation.py
    --thesis-search`.
    '''),
    FOOTER,
]


# ---------------------------------------------------------------------------
# ch4_event_triggered.ipynb
# ---------------------------------------------------------------------------

EVENT = [
    md(r'''
    # Chapter 4: event-triggered probability-driven formation control (Section 4.4, Examples 1-2)

    **The thesis** (Algorithm 7): each agent updates its control only at its own events.  At an event it computes
    the control of eq. (4.18), $u_i = \gamma R(\theta_i)(f_i - p_i)$ with a random rotation $\theta_i$ when it is
    "stuck", its collision time (eqs. 4.8-4.12, Remark 4: along the relative velocity, scaled by $\alpha$) and its
    deviation time (eqs. 4.13-4.16, $\beta$), and sets its Timer; the next event is triggered by (4.17), when the
    decreasing Timer reaches the agent's reference time $T_i^{ref}$.  Theorem 2 bounds $\gamma$ (4.28).  Example 2
    adds the mapping of Algorithm 8 (nearest free point, agent by agent) and the heading rotation of Algorithm 9
    (4.31).  Ten ellipses, $\alpha = 0.8$, $\beta = 0.6$, $\gamma = 0.5$; Figures 4.2-4.6 (Example 1) and 4.7-4.12
    (Example 2).

    **optformation** computes the thesis's collision geometry exactly
    (`optformation.control.event_triggered`, every run audited with the exact distance) and compares variants of
    the same scheme (`VARIANTS`):

    - `thesis`: as in the problem file;
    - `exact-toi`: the collision time replaced by the exact time of impact (conservative advancement on the exact
      distance, every pair, with the heading rates);
    - `exact-assignment`: the mapping replaced by the exact assignment (`optformation.assign`);
    - `time-triggered`: every agent updates at every step (the baseline the events are counted against).

    **Run-time choices**: the step is the problem files' $\Delta t = 0.01$ (the thesis gives none; coarser steps
    change the results, so they are not used).  The thesis, exact-toi and exact-assignment variants run to
    formation; the time-triggered baseline, which updates every agent at every step and is several times slower to
    simulate, runs only its first `TT_STEPS` steps here (its event count over a horizon of $S$ steps is $S$ per
    agent by construction).  Full runs of all four variants: `python benchmarks/bench_event_triggered.py` (about
    two minutes), or `optformation run problems/thesis/ch4-example1.toml` for one problem with all its figures.
    '''),
    SETUP,
    code(r'''
    from optformation.runs.event_triggered import VARIANTS, event_summary, format_table, run_variant
    from optformation.plotting import event_triggered as pe

    TT_STEPS = 200
    examples = {k: of.load_problem(THESIS / f"ch4-example{k}.toml") for k in (1, 2)}
    for k, pb in examples.items():
        m = pb.method
        print(f"Example {k}: {pb.title}\n  alpha={m.alpha}, beta={m.beta}, gamma={m.gamma}, dt={m.dt}, "
              f"rotation={m.rotation}, collision_time={m.collision_time!r}, mapping={pb.mapping.name!r}\n"
              f"  T_ref={list(m.T_ref)}")
    for v, spec in VARIANTS.items():
        print(f"variant {v!r}: {spec['description']}")
    '''),
    md(r'''
    ## Running the variants
    '''),
    code(r'''
    runs = {}
    wall = {}
    for k, pb in examples.items():
        for v in ("thesis", "exact-toi", "exact-assignment", "time-triggered"):
            t0 = time.perf_counter()
            runs[k, v] = run_variant(pb, v, max_steps=TT_STEPS if v == "time-triggered" else None)
            wall[k, v] = time.perf_counter() - t0
    print({f"Example {k} / {v}": f"{s:.1f} s" for (k, v), s in wall.items()})
    '''),
    md(r'''
    ## Events, distance to formation, clearance

    `format_table` of the runs (events per agent: mean [min-max]; "dist start/end": the total distance to the
    mapped formation (4.30) at the first and last state; "gamma>bound": events at which $\gamma$ exceeded
    Theorem 2's bound).  The thesis reads off an initial distance of about 110 (Figure 4.3, identity mapping)
    and about 80 (Figure 4.8, Algorithm 8).
    '''),
    code(r'''
    rows = []
    for (k, v), (res, ctrl) in runs.items():
        row = {"problem": examples[k].name, **event_summary(res, ctrl)}
        row["variant"] = v if v != "time-triggered" else f"time-triggered (first {res.steps} steps)"
        rows.append(row)
    print(format_table(rows))
    '''),
    code(r'''
    table = []
    for k, pb in examples.items():
        for v in ("thesis", "exact-toi", "exact-assignment"):
            res, ctrl = runs[k, v]
            e = event_summary(res, ctrl)
            table.append([
                f"Example {k}", v, "yes" if e["converged"] else "no", f"{e['time']:.2f}", e["steps"],
                f"{e['events_mean']:.1f}", f"{100 * e['events_mean'] / max(e['steps'], 1):.1f}%",
                f"{e['distance_start']:.1f}", f"~{pb.reference.distance:g}",
                f"{e['min_clearance']:.3g}", e["n_collisions"],
            ])
        tt, _ = runs[k, "time-triggered"]
        table.append([f"Example {k}", f"time-triggered (first {tt.steps} steps)", "-", "-", tt.steps,
                      f"{tt.steps}", "100%", f"{tt.formation_error[0]:.1f}", f"~{pb.reference.distance:g}",
                      f"{tt.min_clearance:.3g}", len(tt.collisions)])
    display(md_table(["example", "variant", "formation reached", "time", "steps", "events per agent",
                      "events / time-triggered (same horizon)", "initial distance", "thesis (read off)",
                      "min clearance", "colliding steps"], table))
    '''),
    md(r'''
    ## Figures like 4.2-4.12 (thesis variant)

    Example 1 (Algorithm 7 alone): Figures 4.2-4.6; Example 2 (with Algorithm 8's mapping and Algorithm 9's
    rotation): Figures 4.7-4.12.  The dotted line in the distance plots is the thesis's read-off initial value.
    '''),
    code(r'''
    def thesis_figures(k, numbers):
        """Example k, thesis variant, like the thesis's Figures `numbers` = (trajectories, distance, u_x, u_y,
        minimum distance[, headings])."""
        res, ctrl = runs[k, "thesis"]
        fig, axes = plt.subplots(1, 2, figsize=(15, 6))
        axes[0].set_aspect("equal", adjustable="datalim")
        pe.plot_trajectories(res, ax=axes[0], title=f"Example {k}: trajectories (like Figure {numbers[0]})")
        pe.plot_distance_to_formation(res, reference=examples[k].reference.distance, ax=axes[1],
                                      title=f"distance to formation (like Figure {numbers[1]})")
        fig.tight_layout()
        m = len(numbers) - 2
        fig, axes = plt.subplots(1, m, figsize=(5.5 * m, 4.8))
        pe.plot_controls(res, ctrl, "x", ax=axes[0], title=f"u_x, dots: events (like Figure {numbers[2]})")
        pe.plot_controls(res, ctrl, "y", ax=axes[1], title=f"u_y, dots: events (like Figure {numbers[3]})")
        pe.plot_min_distance(res, ax=axes[2], title=f"distance to the nearest agent (like Figure {numbers[4]})")
        if m > 3:
            pe.plot_headings(res, ax=axes[3], title=f"heading angles (like Figure {numbers[5]})")
        fig.tight_layout()
        plt.show()


    thesis_figures(1, ("4.2", "4.3", "4.4", "4.5", "4.6"))
    '''),
    code(r'''
    thesis_figures(2, ("4.7", "4.8", "4.9", "4.10", "4.11", "4.12"))
    '''),
    md(r'''
    ## Event sequences and Theorem 2

    Each agent's event instants, its Timer against $T_i^{ref}$ and the bound (4.28) on $\gamma$ at each event
    (Example 2, thesis variant):
    '''),
    code(r'''
    pe.plot_events(*runs[2, "thesis"], title="Example 2: event instants, Timers and Theorem 2")
    plt.show()
    '''),
    md(r'''
    ## The variants side by side

    Distance to formation (log scale) and events per agent of the three variants run to formation (the
    time-triggered baseline has, by construction, one event per agent and step).
    '''),
    code(r'''
    for k, pb in examples.items():
        pe.plot_comparison([(v, *runs[k, v]) for v in ("thesis", "exact-toi", "exact-assignment")],
                           title=pb.name, reference=pb.reference.distance)
        plt.show()
    '''),
    md(r'''
    ## Summary

    The numbers behind the thesis's claims, from the runs above: the share of steps at which an agent updates its
    control (the communication saved against time-triggered control), the initial distance to the formation
    against the thesis's read-off values, what the exact assignment and the exact time of impact change, and the
    collisions found by the exact audit.
    '''),
    code(r'''
    for k, pb in examples.items():
        th, _ = runs[k, "thesis"]
        e_th = event_summary(*runs[k, "thesis"])
        e_toi = event_summary(*runs[k, "exact-toi"])
        e_ex = event_summary(*runs[k, "exact-assignment"])
        print(f"Example {k} ({pb.name}):")
        print(f"  events: {e_th['events_mean']:.1f} per agent in {e_th['steps']} steps "
              f"({100 * e_th['events_mean'] / max(e_th['steps'], 1):.1f}% of the time-triggered updates)")
        print(f"  initial distance to the formation: {e_th['distance_start']:.1f} "
              f"(thesis: about {pb.reference.distance:g}); exact assignment: {e_ex['distance_start']:.1f}")
        same = (e_toi["steps"] == e_th["steps"] and e_toi["events_per_agent"] == e_th["events_per_agent"]
                and np.allclose(runs[k, "exact-toi"][0].positions[-1], th.positions[-1]))
        print(f"  exact time of impact: {'the same run' if same else 'a different run'} "
              f"({e_toi['events_mean']:.1f} events per agent, {e_toi['steps']} steps)")
        print(f"  colliding steps: thesis {e_th['n_collisions']}, exact-toi {e_toi['n_collisions']}, "
              f"exact-assignment {e_ex['n_collisions']}, time-triggered (first {runs[k, 'time-triggered'][0].steps} "
              f"steps) {len(runs[k, 'time-triggered'][0].collisions)}")
    '''),
    md(r'''
    Full runs of every variant, including the time-triggered baseline to formation:
    `python benchmarks/bench_event_triggered.py`.
    '''),
    FOOTER,
]


NOTEBOOKS: dict[str, list[tuple[str, str]]] = {
    "ch5_reconfiguration.ipynb": CH5,
    "ch2_mapping.ipynb": MAPPING,
    "ch2_ch3_formation.ipynb": FORMATION,
    "ch4_event_triggered.ipynb": EVENT,
}


# ---------------------------------------------------------------------------
# building
# ---------------------------------------------------------------------------

def build(name: str) -> nbformat.NotebookNode:
    """The notebook ``name`` (a key of :data:`NOTEBOOKS`), without outputs, with deterministic cell ids."""
    stem = name.removesuffix(".ipynb").replace("_", "-")
    cells = []
    for k, (kind, source) in enumerate(NOTEBOOKS[name]):
        cell = new_markdown_cell(source) if kind == "markdown" else new_code_cell(source)
        cell["id"] = f"{stem}-{k:02d}"
        cells.append(cell)
    nb = new_notebook(cells=cells, metadata={
        "kernelspec": dict(KERNELSPEC),
        "language_info": {"name": "python"},
    })
    nbformat.validate(nb)
    return nb


def render(name: str) -> str:
    """The exact text of ``notebooks/<name>``."""
    return nbformat.writes(build(name)) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Write notebooks/*.ipynb from build_notebooks.py.")
    ap.add_argument("--check", action="store_true", help="only check that the notebooks are up to date")
    args = ap.parse_args(argv)
    stale = []
    for name in NOTEBOOKS:
        path = HERE / name
        text = render(name)
        current = path.read_text(encoding="utf-8") if path.is_file() else None
        if current == text:
            continue
        if args.check:
            stale.append(name)
        else:
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path}")
    if stale:
        print("out of date (run python notebooks/build_notebooks.py): " + ", ".join(stale), file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
