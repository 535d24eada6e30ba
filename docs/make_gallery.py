"""Regenerate the README's gallery (``docs/gallery/*.png``).

Run from the repository root::

    python docs/make_gallery.py

It runs ``optformation demo`` and a few thesis examples through the public
command ``optformation run`` and copies a selection of their figures, so every
picture in the README is one a user gets from ``optformation demo`` or
``optformation run``.
"""

from __future__ import annotations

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
    """``separations.png``, ``special_formation.png`` and ``mapping.png``: run ``optformation demo`` and copy them."""
    out = tmp / "demo"
    rc = subprocess.run([sys.executable, "-m", "optformation", "demo", "--out", str(out)],
                        stdout=subprocess.DEVNULL).returncode
    if rc != 0:
        raise SystemExit(f"optformation demo: exit status {rc}")
    for name in ("separations.png", "special_formation.png", "mapping.png"):
        shutil.copy(out / name, GALLERY / name)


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
