"""The README cannot drift from the code (issue 14): its tables are regenerated and compared, its API tour runs."""

from __future__ import annotations

import importlib.util
import re
import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"


def _generator():
    spec = importlib.util.spec_from_file_location("make_readme_tables", ROOT / "docs" / "make_readme_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


GEN = _generator()
TEXT = README.read_text(encoding="utf-8")
BLOCKS = GEN.read_blocks(TEXT)


def test_every_block_of_the_generator_is_in_the_readme_and_only_those():
    names = set(GEN.RESULTS) | set(GEN.TIMINGS)
    assert set(BLOCKS) == names
    # each block appears once
    for n in names:
        assert TEXT.count(f"<!-- BEGIN generated: {n} -->") == 1 and TEXT.count(f"<!-- END generated: {n} -->") == 1


@pytest.mark.slow
@pytest.mark.parametrize("name", list(GEN.RESULTS))
def test_results_block_is_what_the_code_produces(name):
    fresh = GEN.RESULTS[name]().rstrip("\n")
    have = BLOCKS[name].rstrip("\n")
    assert have == fresh, (f"README block {name!r} differs from what the code produces now; "
                           f"run: python docs/make_readme_tables.py --only {name}")


@pytest.mark.parametrize("name", list(GEN.TIMINGS))
def test_timing_block_names_its_command_and_machine(name):
    body = BLOCKS[name]
    cmd = " ".join(["python"] + [str(c) for c in GEN.TIMINGS[name][1:]])
    first = body.strip().splitlines()[0] if body.strip() else ""
    assert first.startswith(f"`{cmd}` on "), f"timing block {name!r} must start with its command; run --timings"
    assert "cores" in first and "optformation" in first  # the machine and the version


def test_write_blocks_round_trip():
    # the writer replaces only the bodies of the named blocks
    text = "a\n<!-- BEGIN generated: x -->\nold\n<!-- END generated: x -->\nb\n<!-- BEGIN generated: y -->\nkeep\n<!-- END generated: y -->\n"
    out = GEN.write_blocks(text, {"x": "new line\n"})
    assert GEN.read_blocks(out) == {"x": "new line\n", "y": "keep\n"}
    assert out.startswith("a\n") and "\nb\n" in out


def _tour() -> str:
    section = TEXT.split("## A short API tour", 1)[1].split("\n## ", 1)[0]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_the_api_tour_runs(monkeypatch):
    monkeypatch.chdir(ROOT)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # the tour uses only current names
        namespace: dict = {}
        exec(compile(_tour(), "README.md (API tour)", "exec"), namespace)
    sim = namespace["sim"]
    s = sim.summary()
    # a circle swap: every agent arrived, no proven contact, every pair kept d_safe apart
    assert s["arrived"] and not s["collided"] and s["min_clearance"] >= 0.1 - 1e-9
    res, m = namespace["res"], namespace["m"]
    assert m.cost >= res.cost - 1e-9  # the heuristic is never better than the exact assignment
