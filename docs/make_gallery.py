"""Regenerate the README's gallery (``docs/gallery/*.png``).

Run from the repository root::

    python docs/make_gallery.py

It runs a few thesis examples through the public command ``optformation run``
and copies a selection of their figures, and draws the demo's three figures
from the demo's own data (:data:`~optformation.commands.demo.DEMO_PAIRS`,
the rows of ``special_formation_demo`` and the comparison of
``mapping_demo``) with the functions of :mod:`optformation.plotting` that
``optformation demo`` uses (``plot_pairs_grid``, ``plotting.reconfiguration.
plot_comparison`` with the probabilities, ``plotting.mapping.plot_mapping_gap``),
so every picture in the README is one a user gets from ``optformation demo``
or ``optformation run``.
"""

from __future__ import annotations

import contextlib
import io
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GALLERY = ROOT / "docs" / "gallery"

RUNS = [
    # (problem file, extra args, [(figure in the run's output, gallery name)])
    ("problems/thesis/ch2-example3.toml", ["--set", 'method.distance="fast"'],
     [("trajectories.png", "ch2-example3-trajectories.png"), ("min_distance.png", "ch2-example3-min-distance.png")]),
    ("problems/thesis/ch2-example3.toml", ["--method", "safety-filter"],
     [("trajectories.png", "ch2-example3-safety-filter.png")]),
    ("problems/thesis/ch4-example2.toml", [],
     [("trajectories.png", "ch4-example2-trajectories.png"), ("controls_x.png", "ch4-example2-controls-x.png"),
      ("distance_to_formation.png", "ch4-example2-distance.png")]),
    ("problems/thesis/ch5-example3-F2.toml", [], [("special_formation.png", "ch5-example3-F2-thesis.png")]),
    ("problems/thesis/ch5-example3-F2.toml", ["--method", "nlp"], [("special_formation.png", "ch5-example3-F2-nlp.png")]),
]


def demo_figures(tmp: Path) -> None:
    """``separations.png``, ``special_formation.png`` and ``mapping.png`` of the demo, into the gallery."""
    import numpy as np

    from optformation.commands import demo
    from optformation.plotting import save
    from optformation.plotting.geometry import plot_pairs_grid
    from optformation.plotting.mapping import plot_mapping_gap
    from optformation.plotting.reconfiguration import plot_comparison

    plot_pairs_grid(demo.DEMO_PAIRS, GALLERY / "separations.png",
                    title="Minimum distance, closest points and common tangents")
    with contextlib.redirect_stdout(io.StringIO()):
        rows = demo.special_formation_demo(tmp, verbose=False)
        res = demo.mapping_demo(tmp, verbose=False)
    a = np.array([s[0] for s in demo.CH5_SHAPES], dtype=float)
    b = np.array([s[1] for s in demo.CH5_SHAPES], dtype=float)
    h = np.radians([s[2] for s in demo.CH5_SHAPES])
    F = [np.asarray(f, dtype=float) for f in demo.CH5_FORMATIONS]
    panels = {r["method"]: r["positions"] for r in rows if r["method"] != "NLP, makespan"}
    fig = plot_comparison(F, F[0], panels, a=a, b=b, headings=h, probabilities=demo.CH5_PROBABILITIES,
                          title="Section 5.5, Example 3: five ellipses located in F^1 (clearance 0.2)")
    save(fig, GALLERY / "special_formation.png")
    plot_mapping_gap(res, GALLERY / "mapping.png")


def main() -> int:
    GALLERY.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        demo_figures(tmp)
        for k, (problem, args, figures) in enumerate(RUNS):
            out = tmp / f"run{k}"
            rc = subprocess.run([sys.executable, "-m", "optformation", "run", problem, "--out", str(out), "--quiet", *args]).returncode
            if rc not in (0, 3):
                print(f"{problem}: exit status {rc}", file=sys.stderr)
                return rc
            for src, dst in figures:
                shutil.copy(out / src, GALLERY / dst)
    for f in sorted(GALLERY.glob("*.png")):
        print(f.relative_to(ROOT), f"{f.stat().st_size // 1024} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
