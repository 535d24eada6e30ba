"""The command line: help texts, the demo and the bench (its solvers/ plug-ins)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from optformation.commands import bench, demo
from optformation.cli import COMMANDS, main
from optformation.errors import ValidationError

ROOT = Path(__file__).resolve().parent.parent


def test_top_level_help_lists_every_command():
    out = subprocess.run([sys.executable, "-m", "optformation", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for name in COMMANDS:
        assert name in out.stdout


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_option_of_every_command_has_help(command, capsys):
    with pytest.raises(SystemExit) as exc:
        main([command, "--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    parser = __import__("argparse").ArgumentParser()
    __import__(COMMANDS[command][0], fromlist=["x"]).add_arguments(parser)
    for action in parser._actions:
        if action.option_strings and action.dest != "help":
            assert action.help, f"{command} {action.option_strings} has no help text"
            assert action.option_strings[0] in text


def test_no_command_prints_help_and_fails(capsys):
    assert main([]) == 2
    assert "COMMAND" in capsys.readouterr().out


def test_demo_writes_its_figures_and_its_numbers_hold(tmp_path, capsys):
    import json

    assert main(["demo", "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    for name in ("separations.png", "special_formation.png", "mapping.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    assert {"separations.png", "special_formation.png", "mapping.png"} <= set(
        json.loads((tmp_path / "outputs.json").read_text())["files"])
    assert "Ellipse separations" in out and "Special formation" in out and "Mapping" in out


def test_demo_tables_agree_with_independent_computations(tmp_path):
    from optformation._reference import reference_distance

    rows = demo.separation_demo(tmp_path, verbose=False)
    for r, (_, e1, e2) in zip(rows, demo.DEMO_PAIRS):
        ref = reference_distance(e1, e2)
        assert abs(r["fast"] - ref) <= 1e-9 and abs(r["qp"] - ref) <= 1e-8
        assert (r["relation"] == "disjoint") == (ref > 0)
    rows = demo.special_formation_demo(tmp_path, verbose=False)
    by = {r["method"].split(",")[0].split(" (")[0]: r for r in rows}
    nlp, thesis, printed = by["NLP"], by["thesis"], by["thesis's printed P_1(e)"]
    assert nlp["sum"] <= min(thesis["sum"], printed["sum"]) + 1e-9
    assert nlp["min_clearance"] >= 0.2 - 1e-9


def _solvers(tmp_path, names):
    d = tmp_path / "solvers"
    d.mkdir()
    for n in names:
        shutil.copy(ROOT / "solvers" / n, d / n)
    return d


def test_bench_distance_measures_every_contender(tmp_path):
    rows = bench.run_bench("distance", out_dir=tmp_path, quick=True, verbose=False)
    names = {r["contender"] for r in rows}
    assert {"fast kernel", "convex program", "thesis search (Alg. 1)"} <= names
    fast = [r for r in rows if r["contender"] == "fast kernel"]
    assert all(r["status"] == "ok" and r["max error"] <= 1e-9 and r["misclassified overlaps"] == 0 for r in fast)
    qp = [r for r in rows if r["contender"] == "convex program"]
    assert all(r["max error"] <= 1e-8 for r in qp)
    # the thesis search compares boundary points only: it misses overlaps
    search_ov = next(r for r in rows if r["contender"].startswith("thesis") and r["instance"] == "overlapping")
    assert search_ov["misclassified overlaps"] > 0
    for ext in ("md", "csv", "png"):
        assert (tmp_path / f"bench-distance.{ext}").is_file()


def test_bench_mapping_gap_is_zero_for_exact_and_never_negative(tmp_path):
    rows = bench.run_bench("mapping", out_dir=tmp_path, quick=True, verbose=False)
    from optformation.assignment import assign

    for label, P, F in bench.mapping_instances(True):
        exact = assign(P, F).cost
        sub = [r for r in rows if r["instance"] == label]
        assert all(r["gap to best"] >= -1e-12 for r in sub)
        best = min(r["cost (sum of distances)"] for r in sub)
        assert best == pytest.approx(exact, rel=1e-12)


def test_bench_special_formation_and_avoidance_on_small_problem_sets(tmp_path):
    probs = tmp_path / "problems" / "thesis"
    probs.mkdir(parents=True)
    shutil.copy(ROOT / "problems" / "thesis" / "ch5-example3-F2.toml", probs)
    from optformation.problem import dump_problem, load_problem

    # the thesis's controller with the exact distances (its search is slow, and is benchmarked in "distance")
    fast = load_problem(ROOT / "problems" / "thesis" / "ch2-example2.toml", overrides=['method.distance="fast"'])
    dump_problem(fast, probs / "ch2-example2.toml")
    rows = bench.run_bench("special_formation", problems_dir=tmp_path / "problems", out_dir=tmp_path, quick=True, verbose=False)
    nlp = next(r for r in rows if r["contender"].startswith("NLP"))
    thesis = next(r for r in rows if r["contender"].startswith("thesis"))
    assert nlp["expected cost (sum)"] <= thesis["expected cost (sum)"] and nlp["min clearance"] >= 0.2 - 1e-9
    rows = bench.run_bench("avoidance", problems_dir=tmp_path / "problems", out_dir=tmp_path, quick=True, verbose=False)
    assert {r["contender"] for r in rows} >= {"safety filter (thesis nominal)", "safety filter (proportional nominal)"}
    for r in rows:
        assert r["status"] == "ok" and not r["collided"], r


def test_a_failing_contender_is_a_row_not_a_crash(tmp_path):
    d = _solvers(tmp_path, ["mapping_exact.py"])
    (d / "mapping_broken.py").write_text(
        'TASK = "mapping"\nNAME = "broken"\ndef solve(p, f, seed):\n    raise RuntimeError("boom")\n'
    )
    rows = bench.run_bench("mapping", solvers_dir=d, out_dir=tmp_path, quick=True, verbose=False)
    broken = [r for r in rows if r["contender"] == "broken"]
    assert broken and all(r["status"].startswith("error") and np.isnan(r["cost (sum of distances)"]) for r in broken)


def test_a_contender_must_declare_its_task(tmp_path):
    d = tmp_path / "solvers"
    d.mkdir()
    (d / "nameless.py").write_text("def solve(x):\n    return x\n")
    with pytest.raises(ValidationError):
        bench.discover_solvers(d)
    (d / "nameless.py").write_text('TASK = "cooking"\nNAME = "x"\ndef solve(x):\n    return x\n')
    with pytest.raises(ValidationError):
        bench.discover_solvers(d)
    with pytest.raises(ValidationError):
        bench.run_bench("cooking", solvers_dir=d, out_dir=tmp_path)


def test_a_bench_task_without_problems_is_an_error_not_an_empty_table(tmp_path):
    # issue 14: "--task avoidance" wrote a table "(no rows)", "--task special_formation" ended in IndexError
    probs = tmp_path / "problems" / "thesis"
    probs.mkdir(parents=True)
    shutil.copy(ROOT / "problems" / "thesis" / "ch5-example3-F2.toml", probs)  # no formation problem
    with pytest.raises(ValidationError) as info:
        bench.run_bench("avoidance", problems_dir=tmp_path / "problems", out_dir=tmp_path / "o", quick=True, verbose=False)
    assert info.value.field == "--problems" and "'formation'" in str(info.value)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(ValidationError):
        bench.run_bench("special_formation", problems_dir=empty, out_dir=tmp_path / "o", quick=True, verbose=False)
    assert not list((tmp_path / "o").glob("bench-*")) if (tmp_path / "o").exists() else True


def test_bench_runs_the_shipped_contenders_and_adds_the_users(tmp_path):
    d = _solvers(tmp_path, ["mapping_exact.py"])  # identical to a shipped file: not run twice
    (d / "other_exact.py").write_text(  # another file with a shipped NAME: labelled with its file
        'from optformation.assignment import assign\nTASK = "mapping"\nNAME = "exact assignment"\n'
        'def solve(p, f, seed):\n    return assign(p, f).permutation\n')
    names = [c.name for c in bench.discover_solvers(d, "mapping")]
    shipped = [c.name for c in bench.discover_solvers(None, "mapping")]
    assert names == shipped + ["exact assignment [other_exact.py]"]
    assert [c.name for c in bench.discover_solvers(d, "mapping", shipped=False)] == [
        "exact assignment", "exact assignment [other_exact.py]"]


@pytest.mark.parametrize("command", [["demo"], ["bench", "--task", "mapping", "--quick"], ["compare-mapping", "--n", "5"]])
def test_every_command_refuses_an_earlier_runs_directory(tmp_path, capsys, command):
    from optformation._io import MANIFEST

    d = tmp_path / "out"
    d.mkdir()
    (d / "result.json").write_text("{}")
    (d / MANIFEST).write_text('{"command": "run", "problem": "x", "files": ["result.json"]}')
    assert main([*command, "--out", str(d), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--force" in err[0] and "earlier run" in err[0]
    assert (d / "result.json").read_text() == "{}"
