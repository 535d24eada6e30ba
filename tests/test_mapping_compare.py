"""The random-versus-exact comparison (optformation.mapping_compare, `optformation compare-mapping`)."""

from __future__ import annotations

import csv
import itertools
import math
import os
import re

import numpy as np
import pytest

from optformation.cli import main
from optformation.errors import ValidationError
from optformation.plotting.mapping import plot_mapping_gap
from optformation.mapping_compare import (
    THESIS_TABLE_2_1,
    THESIS_TABLE_2_2,
    MappingComparison,
    compare_mapping,
    random_instance,
)

THESIS_TEXT = "/work/shared/seed/000_8dbaa42999852e9d.txt"


def L(P, F, perm):
    return sum(math.dist(P[i], F[perm[i]]) for i in range(len(P)))


def brute_min(P, F):
    return min(L(P, F, p) for p in itertools.permutations(range(len(F)), len(P)))


@pytest.fixture(scope="module")
def small():
    return compare_mapping(ns=(3, 5), etas=(0, 2), seeds=3, patience=5, max_rounds=200)


def test_random_instance_is_deterministic_and_validated():
    a = random_instance(5, seed=2)
    b = random_instance(5, seed=2)
    c = random_instance(5, seed=3)
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.array_equal(a[0], c[0])
    assert a[0].shape == (5, 2) and a[1].shape == (5, 2)
    assert random_instance(3, seed=0, m=6)[1].shape == (6, 2)
    with pytest.raises(ValidationError):
        random_instance(0)
    with pytest.raises(ValidationError):
        random_instance(4, m=3)


def test_exact_cost_and_gaps_against_brute_force(small):
    for rec in small.records:
        P, F = random_instance(rec["n"], seed=rec["seed"])
        best = brute_min(P, F)
        assert rec["exact_cost"] == pytest.approx(best, rel=1e-12)
        assert rec["gap"] == pytest.approx(rec["cost"] / best - 1, rel=1e-9, abs=1e-12)
        assert rec["gap"] >= -1e-12
        if rec["mapper"] == "exact":
            assert rec["gap"] == pytest.approx(0.0, abs=1e-12)
        if rec["mapper"] == "random" and rec["eta"] == 0:
            # the fixed initial mapping (identity): cost of the identity, no change
            assert rec["cost"] == pytest.approx(L(P, F, range(rec["n"])))
            assert rec["changes"] == 0 and rec["rounds"] == 1


def test_rows_are_the_means_of_the_records(small):
    # adaptive and ch5 need eta >= 1: only eta = 2 for them; nearest and exact have no eta
    keys = {(r["mapper"], r["n"], r["eta"]) for r in small.rows}
    expect = {("exact", n, None) for n in (3, 5)} | {("nearest", n, None) for n in (3, 5)}
    expect |= {("random", n, e) for n in (3, 5) for e in (0, 2)}
    expect |= {(m, n, 2) for m in ("adaptive", "ch5-random") for n in (3, 5)}
    assert keys == expect
    for row in small.rows:
        recs = [r for r in small.records if (r["mapper"], r["n"], r["eta"]) == (row["mapper"], row["n"], row["eta"])]
        assert row["runs"] == len(recs) == 3
        assert row["gap_mean"] == pytest.approx(sum(r["gap"] for r in recs) / 3)
        assert row["gap_max"] == pytest.approx(max(r["gap"] for r in recs))
        assert row["rounds_mean"] == pytest.approx(sum(r["rounds"] for r in recs) / 3)
        assert row["changes_mean"] == pytest.approx(sum(r["changes"] for r in recs) / 3)
        assert row["time_ms_mean"] == pytest.approx(1e3 * sum(r["time_s"] for r in recs) / 3)
        assert row["optimal"] == pytest.approx(sum(r["gap"] <= 1e-9 for r in recs) / 3)
    # n = 3 has 6 mappings: the random mapper with 2 per round and patience 5 always finds the optimum here
    assert small.row("random", 3, 2)["gap_max"] == pytest.approx(0.0, abs=1e-12)


def test_patience_and_cap_are_honoured():
    res = compare_mapping(ns=(6,), etas=(3,), seeds=2, patience=4, max_rounds=3, mappers=("random",))
    recs = [r for r in res.records if r["mapper"] == "random"]
    assert all(r["rounds"] == 3 and r["capped"] for r in recs)
    assert res.row("random", 6, 3)["capped"] == 2
    res = compare_mapping(ns=(6,), etas=(3,), seeds=2, patience=4, max_rounds=500, mappers=("random",))
    for r in res.records:
        if r["mapper"] == "random":
            assert not r["capped"] and r["rounds"] == r["rounds_to_best"] + 4


def test_markdown_and_csv(small, tmp_path):
    md = small.to_markdown()
    assert "| mapper | eta | n = 3 | n = 5 |" in md
    assert "Table 2.1 analogue" in md and "Table 2.2 analogue" in md
    assert "thesis's" in md and "whole simulation" in md
    for value in ("345", "122.34", "96", "102.24", "43.66", "8400.27"):
        assert value in md
    # the Table 2.1 analogue has one line per eta of ours or of the thesis
    t21 = md.split("Table 2.1 analogue")[1].split("Table 2.2 analogue")[0]
    assert len(re.findall(r"^\| \d+ \|", t21, flags=re.M)) == len({0, 2} | set(THESIS_TABLE_2_1))
    path = tmp_path / "rows.csv"
    small.to_csv(path)
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(small.rows)
    assert float(rows[0]["gap_mean"]) == pytest.approx(small.rows[0]["gap_mean"])
    small.to_csv(tmp_path / "runs.csv", raw=True)
    with open(tmp_path / "runs.csv") as fh:
        assert len(list(csv.DictReader(fh))) == len(small.records)


def test_figure(small, tmp_path):
    path = tmp_path / "cmp.png"
    fig = plot_mapping_gap(small, path)
    assert len(fig.axes) == 4
    assert path.stat().st_size > 10_000
    with open(path, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValidationError):
        plot_mapping_gap("not a result")


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"ns": (0,)}, "ns"),
        ({"ns": ()}, "ns"),
        ({"etas": (-1,)}, "etas"),
        ({"seeds": 0}, "seeds"),
        ({"seeds": []}, "seeds"),
        ({"cost": "max"}, "cost"),
        ({"patience": 0}, "patience"),
        ({"mappers": ("genetic",)}, "mappers"),
    ],
)
def test_bad_arguments(kwargs, field):
    with pytest.raises(ValidationError) as info:
        compare_mapping(**{"ns": (3,), "etas": (1,), "seeds": 1, **kwargs})
    assert info.value.field == field


def test_other_costs_use_the_same_cost_for_all():
    res = compare_mapping(ns=(4,), etas=(3,), seeds=2, cost="bottleneck", patience=5)
    for rec in res.records:
        P, F = random_instance(4, seed=rec["seed"])
        best = min(max(math.dist(P[i], F[p[i]]) for i in range(4)) for p in itertools.permutations(range(4)))
        assert rec["exact_cost"] == pytest.approx(best)
        assert rec["cost"] >= best - 1e-12


def test_command_writes_files(tmp_path, capsys):
    out = tmp_path / "cm"
    code = main(["compare-mapping", "--n", "3", "4", "--eta", "0", "2", "--seeds", "2", "--patience", "3", "--out", str(out)])
    assert code == 0
    printed = capsys.readouterr().out
    assert "## Mapping" in printed and "Table 2.2 analogue" in printed
    for name in ("compare-mapping.md", "compare-mapping.csv", "compare-mapping-runs.csv", "compare-mapping.png"):
        assert (out / name).stat().st_size > 0
    with open(out / "compare-mapping.md") as fh:
        assert fh.read().strip() in printed
    code = main(["compare-mapping", "--n", "3", "--eta", "1", "--seeds", "1", "--mappers", "random", "--out-dir", str(out / "q"), "--quiet"])
    assert code == 0
    assert capsys.readouterr().out == ""
    assert os.path.exists(out / "q" / "compare-mapping.md")


def test_command_bad_input_is_one_error_line(tmp_path, capsys):
    assert main(["compare-mapping", "--n", "0", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "error" in err and "ns" in err and "Traceback" not in err
    with pytest.raises(SystemExit) as info:
        main(["compare-mapping", "--cost", "max"])
    assert info.value.code == 2


@pytest.mark.skipif(not os.path.exists(THESIS_TEXT), reason="thesis text not available")
def test_thesis_tables_are_the_thesis_numbers():
    text = open(THESIS_TEXT, encoding="utf-8").read()
    t21 = text.split("TABLE 2.1")[1].split("TABLE 2.2")[0]
    for eta, (rounds, seconds) in THESIS_TABLE_2_1.items():
        assert re.search(rf"\$\\eta = {eta}\$\s+{rounds}\s+{re.escape(f'{seconds:.2f}')}", t21)
    t22 = text.split("TABLE 2.2")[1].split("## 2.5")[0]
    etas = [int(e) for e in re.findall(r"\$\\eta = (\d+)\$", t22.splitlines()[2])]
    assert etas == [3, 5, 10, 20, 30]
    for line in t22.splitlines():
        m = re.match(r"\$n = (\d+)\$\s+(.*)", line)
        if not m:
            continue
        cells = m.group(2).split()
        expect = {e: float(c) for e, c in zip(etas, cells) if c != "-"}
        assert dict(THESIS_TABLE_2_2[int(m.group(1))]) == expect
    assert sorted(THESIS_TABLE_2_2) == [3, 5, 7, 10]


def test_result_type(small):
    assert isinstance(small, MappingComparison)
    assert small.settings["seeds"] == 3 and small.settings["cost"] == "sum"
