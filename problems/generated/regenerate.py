"""Regenerate the committed generated problem files of this directory.

Run from the repository root::

    python problems/generated/regenerate.py

Each file is ``optformation.problem.generate_problem(kind, n, seed=seed, **options)``
written with ``dump_problem``; the same seed always gives the same file (the
test suite checks that the committed files equal a fresh generation).
"""

from __future__ import annotations

from pathlib import Path

from optformation.problem import dump_problem, generate_problem

HERE = Path(__file__).resolve().parent

#: file stem -> (kind, n, seed, options)
FAMILIES: dict[str, tuple[str, int, int, dict]] = {
    "formation-n10": ("formation", 10, 10, {}),
    "formation-n100": ("formation", 100, 100, {}),
    "formation-n500": ("formation", 500, 500, {}),
    "event-triggered-n20": ("event_triggered", 20, 20, {}),
    "special-ellipses-n20": ("special_formation", 20, 20, {"shape": "ellipse"}),
    "special-ellipses-n50": ("special_formation", 50, 50, {"shape": "ellipse"}),
    "special-circles-n200": ("special_formation", 200, 200, {"shape": "circle"}),
}


def generate(stem: str):
    """The problem of the family ``stem`` (named after the file)."""
    kind, n, seed, options = FAMILIES[stem]
    return generate_problem(kind, n, seed=seed, name=stem, **options)


def main() -> None:
    for stem in FAMILIES:
        path = dump_problem(generate(stem), HERE / f"{stem}.toml")
        print(path)


if __name__ == "__main__":
    main()
