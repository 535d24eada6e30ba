"""Sweep files, task expansion and hashes, rows on disk, the worker wrapper (no cluster)."""

from __future__ import annotations

import itertools
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import optformation
from optformation.errors import ProblemFileError
from optformation.sweep import expand, get_kind, load_sweep, loads_sweep, task_hash
from optformation.sweep import kinds as K
from optformation.sweep._worker import execute
from optformation.sweep.rows import assemble, existing_rows, read_row, to_table, write_row

ROOT = Path(__file__).resolve().parents[1]

GOOD = textwrap.dedent("""\
    [sweep]
    name = "demo"
    kind = "echo"
    seeds = 3

    [axes]
    x = [1, 2.5, 4]
    fail = [false, true]

    [fixed]
    sleep = 0.0

    [record]
    summary = ["value"]
    counts = ["flag"]
    """)


def test_order_is_seeds_slowest_then_axes_in_file_order():
    tasks = expand(loads_sweep(GOOD))
    want = [(s, x, f) for s, x, f in itertools.product(range(3), [1.0, 2.5, 4.0], [False, True])]
    assert [(t.seed, t.labels["x"], t.labels["fail"]) for t in tasks] == want
    assert [t.index for t in tasks] == list(range(len(want)))
    assert list(tasks[0].labels) == ["x", "fail"]
    # labels of one axis have one type (ints and floats mixed -> floats)
    assert all(type(t.labels["x"]) is float for t in tasks)
    assert tasks[0].payload == {"x": 1.0, "sleep": 0.0, "fail": False, "crash": False}
    assert type(tasks[0].payload["x"]) is float  # 1 and 1.0 are one input


BLOCKS = textwrap.dedent("""\
    [sweep]
    name = "blocks"
    kind = "echo"
    seeds = 2
    [[axes]]
    x = [1, 2]
    sleep = [0.0, 0.5]
    [[axes]]
    fail = [true]
    [fixed]
    x = 7.0
    """)


def test_axes_blocks_are_a_union_of_products():
    with pytest.raises(ProblemFileError, match=r"\[fixed.x\].*also an axis"):
        loads_sweep(BLOCKS)
    sweep = loads_sweep(BLOCKS.replace("x = 7.0", ""))
    assert sweep.axis_names == ("x", "sleep", "fail") and sweep.n_cells == 5 and sweep.n_tasks == 10
    tasks = expand(sweep)
    want = []
    for seed in (0, 1):
        want += [(seed, {"x": x, "sleep": s, "fail": None}) for x in (1.0, 2.0) for s in (0.0, 0.5)]
        want += [(seed, {"x": None, "sleep": None, "fail": True})]
    assert [(t.seed, dict(t.labels)) for t in tasks] == want
    # a block that does not vary a parameter uses its default (x = 0, sleep = 0, fail = false)
    assert tasks[4].payload == {"x": 0.0, "sleep": 0.0, "fail": True, "crash": False}
    assert tasks[0].payload == {"x": 1.0, "sleep": 0.0, "fail": False, "crash": False}
    # two blocks giving the same task are an error naming both
    dup = BLOCKS.replace("x = 7.0", "").replace("fail = [true]", "x = [2.0]\nsleep = [0.5]")
    with pytest.raises(ProblemFileError, match=r"\[axes\].*same task inputs"):
        loads_sweep(dup)


@pytest.mark.parametrize("seeds,want", [("4", [0, 1, 2, 3]), ("[7, 3]", [7, 3]),
                                        ("{start = 10, count = 3}", [10, 11, 12])])
def test_seed_forms(seeds, want):
    sweep = loads_sweep(GOOD.replace("seeds = 3", f"seeds = {seeds}"))
    assert list(sweep.seeds) == want
    assert sorted({t.seed for t in expand(sweep)}) == sorted(want)


def test_hash_is_stable_and_depends_on_every_input(monkeypatch):
    a = expand(loads_sweep(GOOD))
    # reordering keys and tables of the file changes the order, never a task's hash
    swapped = GOOD.replace('x = [1, 2.5, 4]\nfail = [false, true]', 'fail = [false, true]\nx = [1, 2.5, 4]')
    swapped = swapped.replace("[fixed]\nsleep = 0.0\n", "")
    swapped = swapped.replace('[sweep]\nname = "demo"\nkind = "echo"', '[sweep]\nkind = "echo"\nname = "demo"')
    swapped += "\n[fixed]\nsleep = 0.0\n"
    b = expand(loads_sweep(swapped))
    key = lambda t: (t.seed, t.labels["x"], t.labels["fail"])  # noqa: E731
    assert {key(t): t.hash for t in a} == {key(t): t.hash for t in b}
    assert [key(t) for t in a] != [key(t) for t in b]
    hashes = [t.hash for t in a]
    assert len(set(hashes)) == len(hashes) and all(len(h) == 16 for h in hashes)
    # any input changes it: a parameter, the seed, the package version
    t = a[0]
    assert task_hash(t.kind, {**t.payload, "sleep": 0.5}, t.seed) != t.hash
    assert task_hash(t.kind, t.payload, t.seed + 100) != t.hash
    assert task_hash(t.kind, t.payload, t.seed) == t.hash
    from optformation import _version

    monkeypatch.setattr(_version, "__version__", "99.0")
    c = expand(loads_sweep(GOOD))
    assert not set(x.hash for x in c) & set(hashes)


def test_hash_is_the_same_in_another_process():
    code = textwrap.dedent(f"""\
        from optformation.sweep import expand, loads_sweep
        print(" ".join(t.hash for t in expand(loads_sweep({GOOD!r}))))
        """)
    env = dict(os.environ, PYTHONHASHSEED="12345")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120, check=True)
    assert out.stdout.split() == [t.hash for t in expand(loads_sweep(GOOD))]


@pytest.mark.parametrize(
    "old,new,key,reason",
    [
        ('kind = "echo"', 'kind = "echoo"', "sweep.kind", "must be one of"),
        ('name = "demo"', 'name = "de mo"', "sweep.name", "letters, digits"),
        ('seeds = 3', 'seeds = 0', "sweep.seeds", "must be >= 1"),
        ('seeds = 3', 'seeds = [1, 1]', "sweep.seeds[1]", "repeats"),
        ('seeds = 3', 'seeds = 3\nretries = -1', "sweep.retries", "must be >= 0"),
        ('seeds = 3', 'seeds = 3\nworkers = 2', "sweep.workers", "unknown key"),
        ('x = [1, 2.5, 4]', 'x = [1, "2", 4]', "axes.x[1]", "must be a number"),
        ('x = [1, 2.5, 4]', 'x = [1, 2.5, 1.0]', "axes.x[2]", "repeats axes.x[0]"),
        ('x = [1, 2.5, 4]', 'x = 1', "axes.x", "must be an array"),
        ('x = [1, 2.5, 4]', 'x = []', "axes.x", "must not be empty"),
        ('x = [1, 2.5, 4]', 'y = [1]', "axes.y", "takes no parameter 'y'"),
        ('x = [1, 2.5, 4]', 'seed = [1]', "axes.seed", "[sweep] seeds"),
        ('sleep = 0.0', 'sleep = -1.0', "fixed.sleep", "must be >= 0"),
        ('sleep = 0.0', 'x = 2.0', "fixed.x", "also an axis"),
        ('summary = ["value"]', 'summary = ["valu"]', "record.summary[0]", "not one of"),
        ('counts = ["flag"]', 'counts = ["flag"]\ngroup_by = ["seed"]', "record.group_by[0]", "not one of the axis"),
        ('counts = ["flag"]', 'counts = ["flag"]\nplots = "yes"', "record.plots", "true or false"),
        ('[record]', '[recrd]', "recrd", "unknown table"),
        ('seeds = 3', 'seeds = = 3', "toml", "invalid TOML"),
    ],
)
def test_bad_sweep_file_is_one_line_naming_the_key(tmp_path, old, new, key, reason):
    assert old in GOOD
    path = tmp_path / "bad.toml"
    path.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(ProblemFileError) as info:
        load_sweep(path)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(str(path)) and reason in msg
    if key != "toml":
        assert f"[{key}]" in msg


def test_missing_sweep_file_and_required_parameter(tmp_path):
    with pytest.raises(ProblemFileError, match="no such file"):
        load_sweep(tmp_path / "nope.toml")
    with pytest.raises(ProblemFileError, match=r"\[sweep.kind\].*missing required key"):
        loads_sweep('[sweep]\nname = "a"\n')
    with pytest.raises(ProblemFileError, match=r"missing required table \[sweep\]"):
        loads_sweep('[axes]\nx = [1]\n')


def test_rows_are_written_atomically_and_read_back(tmp_path):
    rows_dir = tmp_path / "rows"
    row = {"task": "abc", "index": 3, "kind": "echo", "x": 1.5, "seed": 2, "status": "ok", "error": "",
           "value": 2.25, "flag": True, "n": 7, "note": None}
    p = write_row(rows_dir, row)
    assert p == rows_dir / "abc.parquet" and os.listdir(rows_dir) == ["abc.parquet"]
    assert read_row(p) == row
    write_row(rows_dir, {**row, "value": 3.0})  # a task that ran twice: still one file, the last row
    assert os.listdir(rows_dir) == ["abc.parquet"] and read_row(p)["value"] == 3.0
    (rows_dir / "broken.parquet").write_bytes(b"not parquet")
    assert set(existing_rows(rows_dir, ["abc", "broken", "absent"])) == {"abc"}


def test_to_table_gives_one_type_per_column():
    t = to_table([{"a": 1, "b": True, "c": "s"}, {"a": 2.5, "b": None, "c": 3}, {"d": None}])
    assert str(t.schema.field("a").type) == "double" and t.column("a").to_pylist() == [1.0, 2.5, None]
    assert str(t.schema.field("b").type) == "bool"
    assert t.column("c").to_pylist() == ["s", "3", None]
    assert t.column("d").to_pylist() == [None, None, None]


def test_assemble_takes_one_row_per_task_and_ignores_others(tmp_path):
    sweep = loads_sweep(GOOD)
    tasks = expand(sweep)
    rows_dir = tmp_path / "rows"
    for t in tasks[::2]:
        write_row(rows_dir, {"task": t.hash, "index": 999, "kind": "echo", **t.labels, "seed": t.seed, "status": "ok"})
    write_row(rows_dir, {"task": "0" * 16, "index": 0, "kind": "echo", "status": "ok"})  # another sweep's row
    from optformation.sweep import columns

    table, missing = assemble(rows_dir, tasks, columns(sweep))
    assert table.column("task").to_pylist() == [t.hash for t in tasks[::2]]
    assert table.column("index").to_pylist() == [t.index for t in tasks[::2]]
    assert [t.hash for t in missing] == [t.hash for t in tasks[1::2]]
    assert table.column_names[:5] == ["task", "index", "kind", "x", "fail"]


def test_execute_turns_errors_into_failed_results(monkeypatch):
    ok = execute("echo", {"x": 2.0, "sleep": 0.0, "fail": False, "crash": False}, 5, ("value", "flag"))
    z = np.random.default_rng(5).standard_normal()
    assert ok["status"] == "ok" and ok["metrics"] == {"value": 2.0 + z, "flag": bool(z > 0)}
    assert ok["version"] == optformation.__version__
    bad = execute("fail", {"message": "line one\nline two"}, 0, ())
    assert bad["status"] == "failed" and bad["error"] == "RuntimeError: line one | line two"

    def returns(value):
        return lambda seed: value

    for name, value, msg in [("nodict", [1, 2], "not a dict of metrics"),
                             ("array", {"m": np.zeros(3)}, "metric 'm' is a ndarray")]:
        kind = K.TaskKind(name=name, run=returns(value), params=(), metrics=("m",))
        monkeypatch.setitem(K.KINDS, name, "unused:unused")
        monkeypatch.setitem(K._CACHE, name, kind)
        res = execute(name, {}, 0, ("m",))
        assert res["status"] == "failed" and msg in res["error"] and res["metrics"] == {"m": None}
    # numpy scalars become plain Python values; a metric not returned is None
    kind = K.TaskKind(name="np", run=returns({"m": np.float32(0.5), "k": np.int64(3)}), params=(), metrics=("m", "k", "z"))
    monkeypatch.setitem(K.KINDS, "np", "unused:unused")
    monkeypatch.setitem(K._CACHE, "np", kind)
    res = execute("np", {}, 0, ("m", "k", "z"))
    assert res["metrics"] == {"m": 0.5, "k": 3, "z": None} and type(res["metrics"]["k"]) is int


def test_kinds_table_resolves_and_kinds_reject_clashing_names():
    for name in K.kind_names():
        assert get_kind(name).name == name
    with pytest.raises(optformation.ValidationError, match="kind='nope'"):
        get_kind("nope")
    with pytest.raises(optformation.ValidationError, match="reserved"):
        K.TaskKind(name="t", run=print, params=(K.Param("status", K.number()),), metrics=())
    with pytest.raises(optformation.ValidationError, match="reserved"):
        K.TaskKind(name="t", run=print, params=(K.Param("mean", K.number()),), metrics=())
    with pytest.raises(optformation.ValidationError, match="clash"):
        K.TaskKind(name="t", run=print, params=(K.Param("a", K.number()),), metrics=("a",))


def test_shipped_sweep_files_load():
    files = sorted((ROOT / "problems" / "sweeps").glob("*.toml"))
    for f in files:
        sweep = load_sweep(f)
        assert sweep.n_tasks == len(expand(sweep)) >= 1
    json.dumps([f.name for f in files])


def test_sweep_files_share_the_problem_files_reader_and_checks(tmp_path, monkeypatch):
    """One reader and one set of checks (optformation._files) for problem and sweep files."""
    from optformation import _files
    from optformation.problem import load_problem

    bad = tmp_path / "typo.toml"
    bad.write_text(GOOD.replace("seeds = 3", "seds = 3"))
    with pytest.raises(ProblemFileError, match=r"\[sweep.seds\].*unknown key \(did you mean 'seeds'\?\)"):
        load_sweep(bad)
    bad.write_text(GOOD.replace("[record]", "[recrd]", 1))
    with pytest.raises(ProblemFileError, match=r"\[recrd\].*unknown table \(did you mean 'record'\?\)"):
        load_sweep(bad)
    deep = tmp_path / "deep.toml"
    deep.write_text(GOOD + "\n[extra]\nv = " + "[" * 40 + "]" * 40 + "\n")
    for loader in (load_sweep, load_problem):
        with pytest.raises(ProblemFileError, match=r"too deeply \(the limit is 32 levels\)"):
            loader(deep)
    with pytest.raises(ProblemFileError, match="is a directory, not a sweep file"):
        load_sweep(tmp_path)
    with pytest.raises(ProblemFileError, match="is a directory, not a problem file"):
        load_problem(tmp_path)
    (tmp_path / "latin1.toml").write_bytes(GOOD.encode() + b"# caf\xe9\n")
    with pytest.raises(ProblemFileError, match="is not UTF-8 text"):
        load_sweep(tmp_path / "latin1.toml")
    # the size limit: never read beyond it (the limit made small here)
    monkeypatch.setattr(_files, "MAX_FILE_BYTES", 64)
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    with pytest.raises(ProblemFileError, match="the limit for sweep files"):
        load_sweep(path)
    with pytest.raises(ProblemFileError, match="the limit for sweep files"):
        loads_sweep(GOOD)
    with pytest.raises(ProblemFileError, match="the limit for problem files"):
        load_problem(ROOT / "problems" / "thesis" / "ch2-example1.toml")


def test_safety_audit_runs_the_thesis_controllers_with_exact_geometry():
    """1000 scenarios per method; the thesis's controllers with distance = "fast", the filter as generated;
    all with the no-progress stall rule."""
    from collections import Counter

    from optformation.params import Ch2Params, Ch3Params, SafetyFilterParams
    from optformation.sweep.kind_problem import build_problem

    tasks = expand(load_sweep(ROOT / "problems" / "sweeps" / "safety-audit.toml"))
    assert Counter(t.labels["method"] for t in tasks) == {"safety-filter": 1000, "thesis-ch2": 1000, "thesis-ch3": 1000}
    assert len({(t.labels["method"], t.labels["problem"], t.seed) for t in tasks}) == 3000
    for t in tasks[:30]:  # seed 0 of every cell
        p = t.payload
        pb = build_problem(p["problem"], p["method"], p["set"], p["reseed"], t.seed)
        assert pb.agents.n == p["problem"]["n"] and pb.seed == t.seed
        assert bool(np.array_equal(pb.agents.a, pb.agents.b)) == (p["problem"]["options"]["shape"] == "circle")
        # every method with the same no-progress stall rule
        assert pb.stop.stall_window == 20.0 and pb.stop.stall_ratio == 0.01 and pb.stop.max_steps == 5000
        if p["method"] == "safety-filter":
            assert isinstance(pb.method, SafetyFilterParams) and p["set"] == ["stop.stall_window=20"]
        else:
            assert isinstance(pb.method, (Ch2Params, Ch3Params)) and pb.method.distance == "fast"


def test_docs_give_the_local_cluster_s_worker_settings_for_your_own_workers():
    # docs/sweeps.md's export block for `dask worker` must say what WORKER_CONFIG says, read as dask
    # reads its environment
    import re

    import dask.config

    from optformation.sweep.engine import WORKER_CONFIG

    text = (ROOT / "docs" / "sweeps.md").read_text(encoding="utf-8")
    block = re.search(r"```bash\n(export DASK_.*?)```", text, re.S)
    assert block, "no `export DASK_...` block in docs/sweeps.md"
    env = dict(re.findall(r"(DASK_[A-Z_]+)=(\S+)", block.group(1)))
    given = dask.config.collect_env(env)
    for key, value in WORKER_CONFIG.items():
        assert dask.config.get(key, default=None, config=given) == value, key
    assert len(env) == len(WORKER_CONFIG)
