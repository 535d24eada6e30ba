"""``compare-mapping`` and ``bench`` on the sweep engine: in this process, on two worker processes, and the library agree.

One LocalCluster of two worker processes is shared by the module; the
commands reach it through ``--scheduler`` as on a real cluster.  What is
compared is every deterministic output (the times are the machine's): the
CSV tables the commands write, the library's own results, and quantities
recomputed here (moving distances by hand, the gaps from the costs).
"""

from __future__ import annotations

import csv
import json
import math
import os
import socket
from pathlib import Path

import pytest

from optformation.cli import main

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow

#: columns that hold wall or CPU times (different at every run)
TIMES = ("time_s", "time_ms_mean", "time per pair (us)", "time (ms)", "time (s)", "ms per step")


@pytest.fixture(scope="module")
def address():
    from optformation.sweep import local_cluster

    with local_cluster(2, retries=1) as cluster:
        yield cluster.scheduler_address


def _csv(path) -> list[dict]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in r.items() if k not in TIMES} for r in csv.DictReader(fh)]


CM = ["compare-mapping", "--n", "3", "6", "--eta", "0", "2", "--seeds", "3", "--patience", "5",
      "--max-rounds", "200", "--quiet"]


def test_compare_mapping_is_the_same_in_process_on_two_workers_and_in_the_library(address, tmp_path):
    from optformation.mapping_compare import compare_mapping

    assert main([*CM, "--out", str(tmp_path / "here")]) == 0
    assert main([*CM, "--out", str(tmp_path / "cluster"), "--scheduler", address]) == 0
    lib = compare_mapping(ns=(3, 6), etas=(0, 2), seeds=3, patience=5, max_rounds=200)
    lib.to_csv(tmp_path / "lib.csv")
    lib.to_csv(tmp_path / "lib-runs.csv", raw=True)
    for name, ref in (("compare-mapping.csv", "lib.csv"), ("compare-mapping-runs.csv", "lib-runs.csv")):
        here = _csv(tmp_path / "here" / name)
        assert here == _csv(tmp_path / "cluster" / name) == _csv(tmp_path / ref), name
    runs = _csv(tmp_path / "here" / "compare-mapping-runs.csv")
    # 2 sizes x 3 seeds x (exact, nearest, random at eta 0 and 2, adaptive and ch5 at eta 2)
    assert len(runs) == 2 * 3 * 6
    for out in ("here", "cluster"):
        files = json.loads((tmp_path / out / "outputs.json").read_text())["files"]
        assert sorted(files) == ["compare-mapping-runs.csv", "compare-mapping.csv", "compare-mapping.md",
                                 "compare-mapping.png"]


def test_compare_mapping_runs_ran_on_the_workers_and_are_the_library_s_records(address):
    from optformation.mapping_compare import comparison_settings, compare_mapping
    from optformation.sweep import run_sweep
    from optformation.sweep.kind_mapping import comparison_from_table, comparison_sweep

    settings = comparison_settings(ns=(4,), etas=(1, 3), seeds=[2, 5], patience=4, max_rounds=50,
                                   mappers=("ch5-random", "random"))
    done = run_sweep(comparison_sweep(settings), None, scheduler=address, quiet=True)
    me = f"{socket.gethostname()}:{os.getpid()}"
    assert done.rows and all(r["worker"] != me for r in done.rows)
    got = comparison_from_table(done.table, settings)
    lib = compare_mapping(ns=(4,), etas=(1, 3), seeds=[2, 5], patience=4, max_rounds=50,
                          mappers=("ch5-random", "random"))
    strip = lambda recs: [{k: v for k, v in r.items() if k != "time_s"} for r in recs]  # noqa: E731
    assert strip(got.records) == strip(lib.records)
    # a mapper's runs do not depend on which other mappers run with it
    full = compare_mapping(ns=(4,), etas=(1, 3), seeds=[2, 5], patience=4, max_rounds=50)
    key = lambda r: (r["mapper"], r["n"], r["seed"], -1 if r["eta"] is None else r["eta"])  # noqa: E731
    subset = [r for r in full.records if r["mapper"] in ("ch5-random", "random", "exact")]
    assert strip(sorted(subset, key=key)) == strip(sorted(lib.records, key=key))


def _path_length(P, F, perm) -> float:
    return sum(math.dist(P[i], F[perm[i]]) for i in range(len(P)))


def test_bench_is_the_same_in_process_and_on_two_workers(address, tmp_path):
    from optformation.commands import bench

    user = tmp_path / "solvers"
    user.mkdir()
    (user / "mapping_reversed.py").write_text(
        'import numpy as np\nTASK = "mapping"\nNAME = "reversed"\n'
        'def solve(p, f, seed):\n    return np.arange(len(p))[::-1]\n')
    (user / "mapping_broken.py").write_text(
        'TASK = "mapping"\nNAME = "broken"\ndef solve(p, f, seed):\n    raise RuntimeError("boom")\n')
    argv = ["bench", "--task", "mapping", "--task", "distance", "--quick", "--quiet", "--solvers", str(user)]
    assert main([*argv, "--out", str(tmp_path / "here")]) == 0
    assert main([*argv, "--out", str(tmp_path / "cluster"), "--scheduler", address]) == 0
    for task in ("mapping", "distance"):
        assert _csv(tmp_path / "here" / f"bench-{task}.csv") == _csv(tmp_path / "cluster" / f"bench-{task}.csv")
    rows = _csv(tmp_path / "cluster" / "bench-mapping.csv")
    contenders = bench.discover_solvers(user, "mapping")
    names = [c.name for c in contenders]
    instances = bench.mapping_instances(True)
    assert [(r["instance"], r["contender"]) for r in rows] == [(label, n) for label, _, _ in instances for n in names]
    for label, P, F in instances:
        sub = {r["contender"]: r for r in rows if r["instance"] == label}
        assert sub["broken"]["status"] == "error: boom" and sub["broken"]["cost (sum of distances)"] == "nan"
        costs = {}
        for c in contenders:
            if c.name != "broken":
                costs[c.name] = _path_length(P, F, c.solve(P, F, 0))  # the contenders are deterministic
                assert float(sub[c.name]["cost (sum of distances)"]) == pytest.approx(costs[c.name], rel=1e-12)
        best = min(costs.values())
        for name, cost in costs.items():
            assert float(sub[name]["gap to best"]) == pytest.approx(cost / best - 1, rel=1e-9, abs=1e-12)
        assert float(sub["exact assignment"]["gap to best"]) == 0.0


def test_bench_contenders_travel_to_the_workers_as_source(address, tmp_path):
    """A worker needs no access to the solvers folder: the task carries the file's text (and its hash covers it)."""
    from optformation.commands import bench
    from optformation.sweep import run_sweep

    user = tmp_path / "solvers"
    user.mkdir()
    f = user / "mapping_identity.py"
    f.write_text('import numpy as np\nTASK = "mapping"\nNAME = "identity"\n'
                 'def solve(p, f, seed):\n    return np.arange(len(p))\n')
    contenders = bench.discover_solvers(user, "mapping", shipped=False)
    sweep, found = bench.bench_sweep(["mapping"], quick=True, contenders={"mapping": contenders})
    f.unlink()
    done = run_sweep(sweep, None, scheduler=address, quiet=True)
    rows = bench.bench_rows(done, "mapping", found["mapping"])
    assert [r["status"] for r in rows] == ["ok"] * len(bench.mapping_instances(True))
    for r, (label, P, F) in zip(rows, bench.mapping_instances(True)):
        assert r["instance"] == label and r["cost (sum of distances)"] == pytest.approx(
            _path_length(P, F, range(len(P))), rel=1e-12)
    f.write_text('TASK = "mapping"\nNAME = "identity"\ndef solve(p, f, seed):\n    return list(range(len(p)))\n')
    other, _ = bench.bench_sweep(["mapping"], quick=True,
                                 contenders={"mapping": bench.discover_solvers(user, "mapping", shipped=False)})
    from optformation.sweep import expand

    assert not {t.hash for t in expand(sweep)} & {t.hash for t in expand(other)}  # another source, other tasks
