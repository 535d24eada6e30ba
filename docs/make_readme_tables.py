"""Write every results table and every timing claim of the README into its marked block.

Run from the repository root::

    python docs/make_readme_tables.py            # the results blocks (about 2 minutes)
    python docs/make_readme_tables.py --timings  # and the timing blocks (the benchmarks: long)
    python docs/make_readme_tables.py --check    # compare the results blocks with a fresh run (exit 1 if they differ)
    python docs/make_readme_tables.py --only mapping-gap section-5-5

A block in ``README.md`` is delimited by

.. code-block:: text

    <!-- BEGIN generated: NAME -->
    ...
    <!-- END generated: NAME -->

Two kinds of blocks:

*results* blocks (:data:`RESULTS`) hold numbers that depend only on the code
and the seeds (costs, clearances, steps, gaps, errors).  They are rewritten by
every run of this script, and ``tests/test_readme.py`` regenerates them and
fails when the README differs: the README cannot drift from the code.

*timing* blocks (:data:`TIMINGS`) hold the output of a benchmark command,
verbatim, under a line naming the command, the machine and the date.  They
are rewritten only with ``--timings`` (they take long and their figures vary
from run to run); the test checks that each exists and names its command and
machine, not its figures.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import importlib.util
import io
import math
import os
import platform
import re
import subprocess
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"

_BLOCK = re.compile(r"(<!-- BEGIN generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- END generated: (?P=name) -->)", re.S)


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------

def _pct(x: float) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    if abs(x) < 5e-13:
        return "0"
    v = 100.0 * x
    return f"{v:.0f} %" if abs(v) >= 100 else (f"{v:.1f} %" if abs(v) >= 1 else f"{v:.2f} %")


def _g(x, digits: int = 3) -> str:
    if x is None:
        return "-"
    x = float(x)
    if not math.isfinite(x):
        return "inf" if x > 0 else "-"
    return f"{x:.{digits}g}"


def _table(head: list[str], rows: list[list[str]], align: list[str] | None = None) -> str:
    align = align or ["---"] * len(head)
    out = ["| " + " | ".join(head) + " |", "| " + " | ".join(align) + " |"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out) + "\n"


def machine() -> str:
    """One line naming this machine, for the timing blocks."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import optformation

    return (f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"optformation {optformation.__version__}, {datetime.date.today().isoformat()}")


def _quiet():
    return contextlib.redirect_stdout(io.StringIO())


# ---------------------------------------------------------------------------
# results blocks
# ---------------------------------------------------------------------------

def block_geometry_accuracy() -> str:
    """Errors of the three distance methods against an independent reference (seeded random pairs)."""
    import numpy as np

    from optformation import min_distance
    from optformation._reference import reference_distances
    from optformation.geometry import EllipseArray
    from optformation.separation import distances

    rng = np.random.default_rng(0)
    n = 2000
    a = rng.uniform(0.2, 6.0, (2, n))
    ratio = rng.uniform(1.0, 30.0, (2, n))
    b = a / ratio
    h = rng.uniform(-np.pi, np.pi, (2, n))
    c1 = rng.uniform(-1, 1, (n, 2))
    direction = rng.normal(size=(n, 2))
    direction /= np.hypot(*direction.T)[:, None]
    c2 = c1 + direction * rng.uniform(0.0, 1.5, (n, 1)) * (a[0] + a[1])[:, None]
    E1 = EllipseArray(c1, a[0], b[0], h[0])
    E2 = EllipseArray(c2, a[1], b[1], h[1])
    ref = np.asarray(reference_distances(E1, E2), dtype=float)
    fast = distances(E1, E2)
    rows = []
    err = np.abs(fast.distance - ref)
    wrong = int(np.sum(fast.overlap != (ref <= 0)))
    rows.append(["fast kernel (`distances`)", str(n), _g(err.max(), 2), str(wrong)])
    k = 100
    for name, method, opts in (("convex program (`method=\"qp\"`, clarabel)", "qp", {}),
                               ("thesis search (Algorithm 1, delta = 0.01)", "search", {"seed": 0})):
        errs, wr = [], 0
        for i in range(k):
            r = min_distance(E1[i], E2[i], method=method, **opts)
            errs.append(abs(r.distance - ref[i]))
            wr += int(r.overlap != (ref[i] <= 0))
        rows.append([name, str(k), _g(max(errs), 2), str(wr)])
    share = float(np.mean(ref <= 0))
    return (f"{n} seeded random pairs (aspect ratios up to 30:1, {share:.0%} overlapping); the reference is "
            "an independent sampled dual refined by `scipy.optimize.brentq` (`optformation/_reference.py`):\n\n"
            + _table(["method", "pairs", "largest error", "wrong overlap verdicts"], rows))


def _mapping(ns, etas, seeds):
    from optformation.mapping_compare import compare_mapping

    return compare_mapping(ns=ns, etas=etas, seeds=seeds, progress=False)


def block_mapping_gap() -> str:
    """Mean optimality gap of the thesis's mappers against exact assignment (eta = 5)."""
    from optformation.mapping_compare import LABELS

    ns = (3, 5, 7, 10, 20, 50, 100, 1000)
    res = _mapping(ns, (5,), 5)
    series = list(dict.fromkeys(r["mapper"] for r in res.rows))
    rows = []
    for m in series:
        cells = []
        for n in ns:
            r = next((r for r in res.rows if r["mapper"] == m and r["n"] == n), None)
            cells.append("-" if r is None else _pct(r["gap_mean"]))
        rows.append([LABELS[m]] + cells)
    return _table(["mapper"] + [f"n = {n}" for n in ns], rows, ["---"] + ["---:"] * len(ns))


def block_mapping_table_2_1() -> str:
    """The Table 2.1 analogue at n = 5: our mapping rounds and gaps against the thesis's whole-simulation rounds."""
    from optformation.mapping_compare import THESIS_TABLE_2_1

    etas = (0, 3, 5, 10, 20, 30)
    res = _mapping((5,), etas, 5)
    rows = []
    for eta in etas:
        r = next(r for r in res.rows if r["mapper"] == "random" and r["eta"] == eta)
        th = THESIS_TABLE_2_1.get(eta)
        rows.append([str(eta), f"{r['rounds_mean']:.1f}", _pct(r["gap_mean"]), f"{100 * r['optimal']:.0f} %",
                     "-" if th is None else f"**{th[0]}**"])
    return _table(["eta", "ours: mapping rounds", "ours: gap", "ours: runs optimal", "thesis: rounds of the whole simulation"],
                  rows, ["---:"] * 5)


#: (label, problem file, thesis reference of the steps or None)
_EXAMPLES = (
    ("Ch. 2, Example 1 (fixed mapping)", "problems/thesis/ch2-example1.toml", "345 rounds (Table 2.1)"),
    ("Ch. 2, Example 2 (random mapping, eta = 5)", "problems/thesis/ch2-example2.toml", "96 rounds"),
    ("Ch. 2, Example 3 (ten agents, eta = 10)", "problems/thesis/ch2-example3.toml", None),
    ("Ch. 3 example (adaptive mapping)", "problems/thesis/ch3-example.toml", None),
)


def _run_formation(path: str, *, method: str | None = None, overrides=()):
    from optformation.errors import CollisionWarning, UncertifiedStepWarning
    from optformation.problem import load_problem
    from optformation.runs.formation import simulate_problem

    pb = load_problem(ROOT / path, method=method, overrides=list(overrides))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CollisionWarning)
        warnings.simplefilter("ignore", UncertifiedStepWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        return simulate_problem(pb)


def block_formation_examples() -> str:
    """The thesis's formation examples: the thesis's method (exact kernel) and the safety filter."""
    rows = []
    for label, path, ref in _EXAMPLES:
        th = _run_formation(path, overrides=['method.distance="fast"']).summary()
        sf = _run_formation(path, method="safety-filter").summary()

        def verdict(s):
            return "yes" if s["converged"] else ("stalled" if s.get("stalled") else "no")

        steps = f"{th['steps']}" + (f" (**thesis: {ref}**)" if ref else "")
        rows.append([label, verdict(th), steps, _g(th["min_clearance"]), str(th["n_collisions"]),
                     verdict(sf), str(sf["steps"]), _g(sf["min_clearance"]), str(sf["n_collisions"])])
    return _table(["example", "thesis method: converged", "steps", "min clearance", "collisions",
                   "safety filter: converged", "steps", "min clearance (d_safe = 0.1)", "collisions"], rows)


def block_event_triggered() -> str:
    """Chapter 4: the event-triggered scheme and its exact variants, against the time-triggered baseline."""
    from optformation.runs.event_triggered import compare_variants

    names = {"thesis": "thesis (Algorithms 7-9)", "exact-toi": "exact time of impact",
             "exact-assignment": "exact assignment", "time-triggered": "time-triggered baseline"}
    printed = {"ch4-example1": "about 110", "ch4-example2": "about 80"}
    with _quiet(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rows = compare_variants([ROOT / "problems/thesis/ch4-example1.toml", ROOT / "problems/thesis/ch4-example2.toml"],
                                print_table=False)
    out = []
    for r in rows:
        ratio = r.get("events_vs_time_triggered")
        start = f"{r['distance_start']:.1f}"
        if r["variant"] == "thesis":
            start += f" (**thesis: {printed[r['problem']]}**)"
        out.append([r["problem"].replace("ch4-example", "Example "), names[r["variant"]], f"{r['events_mean']:.1f}",
                    "-" if ratio is None else _pct(ratio), f"{start} -> {r['distance_end']:.3f}",
                    _g(r["min_clearance"]), str(r["n_collisions"])])
    return _table(["problem", "variant", "events per agent", "of time-triggered", "distance to formation, start -> end",
                   "min clearance", "collisions"], out)


def block_section_5_5() -> str:
    """Section 5.5 reproduced: the thesis's heuristic, its printed positions and the NLP, every example and objective."""
    from optformation.runs.special_formation import TABLE_NOTES, reproduce_section_5_5

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        table = reproduce_section_5_5(ROOT / "problems")
    worst = max(r.nlp_cost / r.best_thesis - 1.0 for r in table.rows)
    gains = {o: [-100 * (r.nlp_cost / r.best_thesis - 1.0) for r in table.rows if r.objective == o]
             for o in dict.fromkeys(r.objective for r in table.rows)}
    summary = "; ".join(f"`{o}` {min(g):.1f}-{max(g):.1f} %" for o, g in gains.items())
    clear = min(r.nlp_min_clearance for r in table.rows)
    return (table.markdown + "\n" + TABLE_NOTES + "\n\n"
            f"Over the {len(table.rows)} rows: the NLP's largest change against the better of the thesis's answers is "
            f"{100 * worst:+.2f} % (never worse); its reduction per objective: {summary}; its smallest clearance "
            f"{clear:.3g}.\n")


def _param_rows(cls) -> list[list[str]]:
    import dataclasses

    from optformation import params as P

    docs = _param_docs(cls)
    try:
        defaults = P.to_file_table(cls())
    except Exception:  # noqa: BLE001 - a class without a default for every field
        defaults = {}
    keys = P.file_keys(cls)
    rows = []
    for f in dataclasses.fields(cls):
        key = keys[f.name]
        d = defaults.get(key)
        if isinstance(d, bool):
            default = "true" if d else "false"
        elif isinstance(d, str):
            default = f'"{d}"'
        elif isinstance(d, dict):
            default = "table"
        elif isinstance(d, (list, tuple)):
            default = "[" + ", ".join(f"{v:g}" if isinstance(v, float) else str(v) for v in d) + "]"
        elif d is None:
            default = "none"
        else:
            default = f"{d:g}" if isinstance(d, float) else str(d)
        unit = " (degrees in files)" if f.metadata.get("unit") == "deg" else ""
        rows.append([f"`{key}`", f"`{default}`", docs.get(f.name, "") + unit])
    return rows


def _param_docs(cls) -> dict[str, str]:
    """First paragraph of each parameter's description in the class docstring (NumPy style), as Markdown."""
    import inspect

    lines = inspect.cleandoc(cls.__doc__ or "").splitlines()
    out: dict[str, str] = {}
    try:
        k = next(i for i, l in enumerate(lines) if l.strip() == "Parameters") + 2
    except StopIteration:
        return out
    name, para, done = None, [], False
    for line in lines[k:]:
        if line and not line.startswith(" "):  # a parameter line, or the next section
            if name and para:
                out.setdefault(name, " ".join(para))
            if line.strip() in ("Notes", "Examples", "References", "Attributes", "Returns", "Raises", "See Also"):
                break
            names = line.split(" : ")[0]
            name, para, done = tuple(n.strip() for n in names.split(",")), [], False
            continue
        if name is None or done:
            continue
        if not line.strip():
            done = bool(para)
            continue
        para.append(line.strip())
    if name and para:
        out.setdefault(name, " ".join(para))
    clean = {}
    for names, v in out.items():
        v = re.sub(r":math:`([^`]+)`", r"$\1$", v)
        v = re.sub(r":(?:func|class|mod|meth|attr|data):`~?(?:[\w.]+\.)?([^`.]+)`", r"`\1`", v)
        v = v.replace("``", "`").replace("|", "\\|")
        for n in names:
            clean[n] = re.sub(r"\s+", " ", v).strip()
    return clean


def block_method_keys() -> str:
    """The keys of every `[method]` table, `[mapping]`, `[goals]` and `[stop]`, with their defaults (from params.py)."""
    from optformation import params as P

    kinds: dict[str, list[str]] = {}
    for kind, names in P.KIND_METHODS.items():
        for n in names:
            kinds.setdefault(n, []).append(kind)
    parts = []
    for name, cls in P.METHODS.items():
        where = ", ".join(f"`{k}`" for k in kinds.get(name, []))
        parts.append(f"**`[method] name = \"{name}\"`** (kind {where}; `optformation.params.{cls.__name__}`)\n\n"
                     + _table(["key", "default", "meaning"], _param_rows(cls)))
    for table, cls in (("[mapping]", P.MappingParams), ("[goals]", P.GoalParams), ("[stop]", P.StopParams)):
        extra = ""
        if table == "[goals]":
            extra = " and `points`: one `[x, y]` goal per agent (required)"
        parts.append(f"**`{table}`** (`optformation.params.{cls.__name__}`{extra})\n\n"
                     + _table(["key", "default", "meaning"], _param_rows(cls)))
    return "\n".join(parts)


#: name -> (function, about how many seconds)
RESULTS = {
    "geometry-accuracy": block_geometry_accuracy,
    "mapping-gap": block_mapping_gap,
    "mapping-table-2-1": block_mapping_table_2_1,
    "formation-examples": block_formation_examples,
    "event-triggered": block_event_triggered,
    "section-5-5": block_section_5_5,
    "method-keys": block_method_keys,
}


# ---------------------------------------------------------------------------
# timing blocks: a benchmark command's output, verbatim
# ---------------------------------------------------------------------------

#: name -> the command (run from the repository root; its standard output goes into the block)
TIMINGS = {
    "bench-geometry": [sys.executable, "benchmarks/bench_geometry.py"],
    "bench-assignment": [sys.executable, "benchmarks/bench_assignment.py"],
    "example-3-timings": [sys.executable, "docs/make_readme_tables.py", "--example-3"],
    "bench-formation": [sys.executable, "benchmarks/bench_formation.py", "--sizes", "10", "100", "500"],
    "bench-reconfiguration": [sys.executable, "benchmarks/bench_reconfiguration.py", "--objectives", "sum", "bottleneck"],
    "bench-navigation": [sys.executable, "benchmarks/bench_navigation.py"],
    "bench-sweep": [sys.executable, "benchmarks/bench_sweep.py"],
}


def example_3_timings() -> None:
    """Chapter 2 Example 3 end to end with each method (printed; the ``example-3-timings`` block)."""
    cases = (
        ("thesis method, the file's default (the thesis's search, Algorithms 1-3)", None, ()),
        ("thesis method with the exact kernel (`--set method.distance='\"fast\"'`)", None, ('method.distance="fast"',)),
        ("safety filter, central (`--method safety-filter`)", "safety-filter", ()),
        ("safety filter, decentralised (`--set method.filter='\"decentralised\"'`)", "safety-filter",
         ('method.filter="decentralised"',)),
    )
    print("| method | converged | steps | wall time (s) |")
    print("| --- | --- | ---: | ---: |")
    for label, method, overrides in cases:
        t0 = time.perf_counter()
        s = _run_formation("problems/thesis/ch2-example3.toml", method=method, overrides=overrides).summary()
        wall = time.perf_counter() - t0
        print(f"| {label} | {'yes' if s['converged'] else 'no'} | {s['steps']} | {wall:.1f} |")


def run_timing(name: str) -> str:
    cmd = TIMINGS[name]
    shown = " ".join(["python"] + [str(c) for c in cmd[1:]])
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{shown}: exit status {proc.returncode}\n{proc.stderr[-2000:]}")
    body = proc.stdout.rstrip()
    fence = "" if name == "example-3-timings" else "```text\n"
    end = "" if name == "example-3-timings" else "\n```"
    return (f"`{shown}` on {machine()} ({time.perf_counter() - t0:.0f} s):\n\n" + fence + body + end + "\n")


# ---------------------------------------------------------------------------
# the README
# ---------------------------------------------------------------------------

def read_blocks(text: str) -> dict[str, str]:
    return {m.group("name"): m.group("body") for m in _BLOCK.finditer(text)}


def write_blocks(text: str, new: dict[str, str]) -> str:
    def repl(m):
        name = m.group("name")
        if name not in new:
            return m.group(0)
        return m.group(1) + new[name].rstrip("\n") + "\n" + m.group(4)

    return _BLOCK.sub(repl, text)


def generate(names) -> dict[str, str]:
    out = {}
    for name in names:
        t0 = time.perf_counter()
        out[name] = RESULTS[name]() if name in RESULTS else run_timing(name)
        print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return out


def check(names=None) -> list[str]:
    """Regenerate the results blocks and return the names of those that differ from the README (empty: all agree)."""
    text = README.read_text(encoding="utf-8")
    have = read_blocks(text)
    problems = [f"missing block {n}" for n in list(RESULTS) + list(TIMINGS) if n not in have]
    names = list(RESULTS) if names is None else list(names)
    fresh = generate([n for n in names if n in have])
    for n, body in fresh.items():
        if body.rstrip("\n") != have[n].rstrip("\n"):
            problems.append(f"block {n} differs from what the code produces now")
    return problems


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timings", action="store_true", help="also rerun the benchmarks of the timing blocks (long)")
    ap.add_argument("--check", action="store_true", help="compare the results blocks with a fresh run; write nothing")
    ap.add_argument("--only", nargs="+", metavar="NAME", choices=list(RESULTS) + list(TIMINGS), help="only these blocks")
    ap.add_argument("--example-3", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.example_3:
        example_3_timings()
        return 0
    if args.check:
        problems = check(args.only)
        for p in problems:
            print(p)
        return 1 if problems else 0
    names = args.only or (list(RESULTS) + (list(TIMINGS) if args.timings else []))
    new = generate(names)
    text = README.read_text(encoding="utf-8")
    missing = [n for n in new if n not in read_blocks(text)]
    if missing:
        print(f"README.md has no block for: {', '.join(missing)}", file=sys.stderr)
        return 1
    README.write_text(write_blocks(text, new), encoding="utf-8")
    print(f"README.md: {len(new)} block(s) rewritten", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
