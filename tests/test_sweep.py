"""The sweep engine on a real dask LocalCluster of two worker processes.

One cluster is shared by the module (starting one costs seconds); each test
connects to it through ``--scheduler`` / ``scheduler=`` as a user on a cluster
would.  Tasks are the trivial ``echo`` kind, whose metrics have a closed
form (``value = x + z`` with ``z`` the first standard normal draw of
``numpy.random.default_rng(seed)``), so every row can be checked independently.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from optformation import cli
from optformation.sweep import expand, load_sweep, local_cluster, run_sweep
from optformation.sweep.rows import read_row

ROOT = Path(__file__).resolve().parents[1]
XS = [0.5, 1.0, 1.5, 2.0, 2.5]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cluster():
    # one re-run per task after a worker death: enough to test recovery, and a task that kills its
    # workers costs two restarts only
    with local_cluster(2, retries=1) as c:
        yield c


@pytest.fixture
def address(cluster):
    """The shared scheduler, with both worker processes up (a test may have killed one)."""
    from distributed import Client

    with Client(cluster.scheduler_address) as client:
        try:
            client.wait_for_workers(2, timeout=90)
        except TimeoutError:
            # a nanny may give up restarting a killed worker on a loaded machine: start fresh workers
            cluster.scale(0)
            cluster.scale(2)
            client.wait_for_workers(2, timeout=180)
    return cluster.scheduler_address


def _sweep_file(path: Path, *, name="echo", seeds=2, sleep=0.02, fail=(False, True), xs=XS, plots=False) -> Path:
    fails = ", ".join("true" if f else "false" for f in fail)
    path.write_text(textwrap.dedent(f"""\
        [sweep]
        name = "{name}"
        kind = "echo"
        seeds = {seeds}

        [axes]
        x = [{", ".join(map(repr, xs))}]
        fail = [{fails}]

        [fixed]
        sleep = {sleep}

        [record]
        plots = {"true" if plots else "false"}
        """))
    return path


def _main(argv) -> int:
    """``optformation sweep ...`` through the real command line (wired here if the lead has not yet)."""
    cli.COMMANDS.setdefault("sweep", ("optformation.commands.sweep", "run a sweep on dask.distributed"))
    return cli.main(["sweep", *map(str, argv)])


def _expected(x: float, seed: int) -> tuple[float, bool]:
    z = float(np.random.default_rng(seed).standard_normal())
    return x + z, z > 0


@pytest.fixture(scope="module")
def finished(cluster, tmp_path_factory):
    """An uninterrupted sweep of 20 tasks (10 of which fail), run through the command line."""
    d = tmp_path_factory.mktemp("finished")
    f = _sweep_file(d / "echo.toml", plots=True)
    out = d / "out"
    assert _main([f, "--out", out, "--scheduler", cluster.scheduler_address, "--quiet"]) == 0
    return f, out


def test_every_task_has_exactly_one_row(finished):
    f, out = finished
    tasks = expand(load_sweep(f))
    assert len(tasks) == 20
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["task"] for r in table] == [t.hash for t in tasks]
    assert sorted(p.stem for p in (out / "rows").glob("*.parquet")) == sorted(t.hash for t in tasks)
    assert not [p for p in (out / "rows").iterdir() if not p.name.endswith(".parquet")]  # no temp files left
    for r, t in zip(table, tasks):
        assert (r["x"], r["fail"], r["seed"], r["index"]) == (t.labels["x"], t.labels["fail"], t.seed, t.index)
        if t.labels["fail"]:
            continue
        value, flag = _expected(t.labels["x"], t.seed)
        assert r["status"] == "ok" and r["error"] == ""
        assert r["value"] == value and r["flag"] == flag and r["slept_s"] == 0.02
        assert r["wall_time_s"] >= 0.02
    # the CSV holds the same table
    import csv

    with open(out / "results.csv", newline="") as fh:
        csv_rows = list(csv.DictReader(fh))
    assert [r["task"] for r in csv_rows] == [t.hash for t in tasks]
    assert [float(r["value"]) for r in csv_rows if r["status"] == "ok"] == [
        r["value"] for r in table if r["status"] == "ok"]


def test_failing_task_is_a_failed_row_with_its_message(finished):
    f, out = finished
    table = pq.read_table(out / "results.parquet").to_pylist()
    failed = [r for r in table if r["fail"]]
    assert len(failed) == 10
    for r in failed:
        assert r["status"] == "failed"
        assert r["error"] == f"RuntimeError: echo asked to fail (x={r['x']!r}, seed={r['seed']})"
        assert r["value"] is None and r["flag"] is None
    summary = (out / "summary.md").read_text()
    assert "20 rows, 10 failed, 0 missing" in summary


def test_summary_matches_an_independent_computation(finished):
    import statistics

    from scipy import stats

    import csv

    f, out = finished

    with open(out / "summary.csv", newline="") as fh:
        summary = list(csv.DictReader(fh))
    table = pq.read_table(out / "results.parquet").to_pylist()
    for x in XS:
        ok = [r["value"] for r in table if r["x"] == x and r["status"] == "ok"]
        values = [_expected(x, s)[0] for s in (0, 1)]
        assert sorted(ok) == sorted(values)
        line = next(s for s in summary if float(s["x"]) == x and s["fail"] == "false")
        m = statistics.fmean(values)
        sd = statistics.stdev(values)
        lo, hi = stats.t.interval(0.95, len(values) - 1, loc=m, scale=sd / len(values) ** 0.5)
        assert int(line["values"]) == 2 and int(line["runs"]) == 2 and int(line["failed"]) == 0
        assert float(line["mean"]) == pytest.approx(m, rel=1e-12)
        assert float(line["std"]) == pytest.approx(sd, rel=1e-12)
        assert float(line["ci_low"]) == pytest.approx(lo, rel=1e-12)
        assert float(line["ci_high"]) == pytest.approx(hi, rel=1e-12)
        assert int(line["flag_count"]) == sum(_expected(x, s)[1] for s in (0, 1))
        bad = next(s for s in summary if float(s["x"]) == x and s["fail"] == "true")
        assert int(bad["failed"]) == 2 and int(bad["values"]) == 0
    assert (out / "plots" / "value.png").stat().st_size > 0
    assert (out / "plots" / "counts.png").stat().st_size > 0


def test_resume_after_completion_runs_no_task(finished, monkeypatch):
    f, out = finished
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "rows").iterdir()}
    before = pq.read_table(out / "results.parquet")
    from optformation.sweep import engine

    def no_cluster(*a, **k):
        raise AssertionError("a resumed, finished sweep must not start or contact a cluster")

    monkeypatch.setattr(engine, "_client", no_cluster)
    res = run_sweep(load_sweep(f), out, resume=True, quiet=True)
    assert res.submitted == 0 and res.skipped == 20 and not res.missing
    assert {p.name: p.stat().st_mtime_ns for p in (out / "rows").iterdir()} == stamps
    assert res.table.equals(before)


def _deterministic(table):
    keep = ["task", "index", "kind", "x", "fail", "seed", "status", "error", "value", "flag", "slept_s"]
    return [{k: r[k] for k in keep} for r in table.to_pylist()]


def test_in_process_run_gives_the_cluster_s_table(finished, tmp_path, monkeypatch):
    """``--workers 0``: the same tasks, rows and table, run here without a cluster; ``out_dir=None`` writes nothing."""
    f, out_whole = finished
    from optformation.sweep import engine

    def no_cluster(*a, **k):
        raise AssertionError("workers=0 must not start or contact a cluster")

    monkeypatch.setattr(engine, "_client", no_cluster)
    out = tmp_path / "here"
    assert _main([f, "--out", out, "--workers", "0", "--quiet"]) == 0
    whole = pq.read_table(out_whole / "results.parquet")
    here = pq.read_table(out / "results.parquet")
    assert _deterministic(here) == _deterministic(whole)
    host = f"{__import__('socket').gethostname()}:{os.getpid()}"
    assert set(here.column("worker").to_pylist()) == {host}
    assert host not in set(whole.column("worker").to_pylist())  # the cluster's rows came from its workers
    sweep = load_sweep(f)
    monkeypatch.chdir(tmp_path)
    res = run_sweep(sweep, None, workers=0, quiet=True)
    assert res.out_dir is None and res.files == {} and _deterministic(res.table) == _deterministic(whole)
    assert [r["task"] for r in res.rows] == whole.column("task").to_pylist()
    assert os.listdir(tmp_path) == ["here"]  # in memory: nothing written


def test_interrupted_then_resumed_gives_the_same_table(finished, address, tmp_path):
    f, out_whole = finished
    out = tmp_path / "out"
    sweep = load_sweep(f)
    seen = []

    def interrupt(row, client):
        seen.append(row["task"])
        if len(seen) == 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(sweep, out, scheduler=address, quiet=True, on_row=interrupt)
    assert sorted(p.stem for p in (out / "rows").glob("*.parquet")) == sorted(seen)
    res = run_sweep(sweep, out, scheduler=address, resume=True, quiet=True)
    assert res.skipped == 6 and res.submitted == 14 and not res.missing
    whole = pq.read_table(out_whole / "results.parquet")
    assert _deterministic(res.table) == _deterministic(whole)


def test_worker_killed_mid_sweep_loses_and_duplicates_nothing(address, tmp_path):
    f = _sweep_file(tmp_path / "slow.toml", name="slow", seeds=4, sleep=0.3, fail=(False,))
    sweep = load_sweep(f)
    tasks = expand(sweep)
    assert len(tasks) == 20
    killed = {}

    def kill_one(row, client):
        if killed:
            return
        deadline = time.monotonic() + 10
        while True:
            busy = {w: keys for w, keys in client.processing().items() if keys}
            if busy or time.monotonic() > deadline:
                break
            time.sleep(0.02)
        assert busy, "no worker was running a task"
        worker, keys = next(iter(busy.items()))
        pid = client.run(os.getpid)[worker]
        killed.update(pid=pid, hashes={k.split("-")[2] for k in keys})
        os.kill(pid, signal.SIGKILL)

    res = run_sweep(sweep, tmp_path / "out", scheduler=address, quiet=True, on_row=kill_one)
    assert killed["hashes"]
    rows = res.table.to_pylist()
    assert [r["task"] for r in rows] == [t.hash for t in tasks]  # one row per task, in order, none lost
    assert len({r["task"] for r in rows}) == 20
    assert sorted(p.stem for p in (tmp_path / "out" / "rows").glob("*.parquet")) == sorted(t.hash for t in tasks)
    assert all(r["status"] == "ok" for r in rows), [r["error"] for r in rows if r["status"] != "ok"]
    for r, t in zip(rows, tasks):
        assert r["value"] == _expected(t.labels["x"], t.seed)[0]
    # the tasks the killed worker held were run again elsewhere
    redo = [r for r in rows if r["task"] in killed["hashes"]]
    assert redo and all(not r["worker"].endswith(f":{killed['pid']}") for r in redo)


def test_workers_run_with_the_quiet_housekeeping_also_after_a_restart(cluster, address):
    # dask's defaults sample each worker's stack every 10 ms and tick every 20 ms; local_cluster sets
    # WORKER_CONFIG, and a worker restarted by its nanny after a death must keep it
    from dask.utils import parse_timedelta
    from distributed import Client

    from optformation.sweep.engine import WORKER_CONFIG

    def ms(key):
        return 1000 * parse_timedelta(WORKER_CONFIG[key])

    def callbacks(dask_worker):
        return {k: v.callback_time for k, v in dask_worker.periodic_callbacks.items()}

    with Client(address) as client:
        before = client.run(os.getpid)
        victim = sorted(before)[0]
        os.kill(before[victim], signal.SIGKILL)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # the scheduler's view: no call to a dead worker
            now = set(client.scheduler_info()["workers"])  # a restarted worker has a new address
            if len(now) == 2 and victim not in now:
                break
            time.sleep(0.1)
        assert len(now) == 2 and victim not in now, "the killed worker was not restarted"
        assert before[victim] not in client.run(os.getpid).values()
        seen = client.run(callbacks)
        scheduler = client.run_on_scheduler(callbacks)
    assert len(seen) == 2
    for cb in seen.values():
        assert "profile" not in cb and "profile-cycle" not in cb  # dask's default: 10 ms
        assert cb["tick"] == ms("distributed.admin.tick.interval") != 20
        assert cb["monitor"] == ms("distributed.admin.system-monitor.interval") != 500
        assert cb["memory_monitor"] == ms("distributed.worker.memory.monitor-interval") != 100
    assert scheduler["tick"] == ms("distributed.admin.tick.interval")
    for nanny in cluster.workers.values():  # the nannies' own memory monitors
        assert nanny.periodic_callbacks["memory_monitor"].callback_time == ms("distributed.worker.memory.monitor-interval")


def test_limit_runs_the_first_tasks_and_dry_run_lists_them(finished, address, tmp_path, capsys):
    f, _ = finished
    tasks = expand(load_sweep(f))
    assert _main([f, "--dry-run", "--show", "3", "--out", tmp_path / "never"]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].startswith("sweep echo (kind echo): 20 tasks = 2 seeds x 10 cells")
    listed = [line.split()[1] for line in text.splitlines()[2:5]]
    assert listed == [t.hash for t in tasks[:3]]
    assert not (tmp_path / "never").exists()
    out = tmp_path / "lim"
    assert _main([f, "--limit", "3", "--out", out, "--scheduler", address, "--quiet"]) == 0
    table = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["task"] for r in table] == [t.hash for t in tasks[:3]]


def test_bad_sweep_file_is_one_line_and_starts_no_cluster(tmp_path, monkeypatch, capsys):
    from optformation.sweep import engine

    def no_cluster(*a, **k):
        raise AssertionError("a bad sweep file must not start a cluster")

    monkeypatch.setattr(engine, "_client", no_cluster)
    monkeypatch.setattr(engine, "local_cluster", no_cluster)
    bad = tmp_path / "bad.toml"
    bad.write_text(_sweep_file(tmp_path / "good.toml").read_text().replace('x = [0.5', 'x = ["half"'))
    assert _main([bad, "--out", tmp_path / "out"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "[axes.x[0]]" in err[0] and "must be a number" in err[0]
    assert not (tmp_path / "out").exists()


def test_ctrl_c_on_the_command_line_keeps_finished_rows(address, tmp_path):
    """Ctrl-C as a terminal sends it: SIGINT to the whole process group, the LocalCluster's workers included."""
    f = _sweep_file(tmp_path / "sigint.toml", name="sigint", seeds=4, sleep=0.3, fail=(False,))
    out = tmp_path / "out"
    code = textwrap.dedent(f"""\
        import sys
        from optformation import cli
        if __name__ == "__main__":
            cli.COMMANDS.setdefault("sweep", ("optformation.commands.sweep", "sweep"))
            sys.exit(cli.main(["sweep", {str(f)!r}, "--out", {str(out)!r}, "--workers", "2", "--quiet"]))
        """)
    script = tmp_path / "main.py"
    script.write_text(code)
    proc = subprocess.Popen([sys.executable, str(script)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)

    def n_rows():
        return len(list((out / "rows").glob("*.parquet"))) if (out / "rows").exists() else 0

    try:
        deadline = time.monotonic() + 120
        while n_rows() < 3 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr, stderr  # the workers leave Ctrl-C to the client
    rows = sorted((out / "rows").glob("*.parquet"))
    assert 3 <= len(rows) < 20
    assert "interrupted:" in stderr and "--resume" in stderr
    hashes = {t.hash for t in expand(load_sweep(f))}
    for p in rows:
        assert p.stem in hashes and read_row(p)["status"] == "ok"
    res = run_sweep(load_sweep(f), out, scheduler=address, resume=True, quiet=True)
    assert res.skipped == len(rows) and res.submitted == 20 - len(rows)
    assert sorted(r["task"] for r in res.table.to_pylist()) == sorted(hashes)


def test_task_that_keeps_killing_its_workers_ends_as_a_failed_row(address, tmp_path):
    # last in the module: it kills both worker processes, which the other tests need alive
    f = tmp_path / "crash.toml"
    f.write_text(textwrap.dedent("""\
        [sweep]
        name = "crash"
        kind = "echo"
        [[axes]]
        crash = [false]
        x = [1.0, 2.0]
        [[axes]]
        crash = [true]
        sleep = [0.5]  # the quick tasks are done before it kills a worker (a task queued behind it would die too)
        [record]
        plots = false
        """))
    sweep = load_sweep(f)
    tasks = expand(sweep)
    res = run_sweep(sweep, tmp_path / "out", scheduler=address, quiet=True)
    rows = res.table.to_pylist()
    assert [r["task"] for r in rows] == [t.hash for t in tasks] and len(rows) == 3
    for r in rows:
        if r["crash"]:
            # the scheduler gave up after allowed_failures + 1 deaths: a failed row, not a lost task
            assert r["status"] == "failed" and r["error"].startswith("not run: KilledWorker"), r["error"]
        else:
            assert r["status"] == "ok" and r["value"] == _expected(r["x"], r["seed"])[0], r["error"]


def test_a_log_that_is_not_a_terminal_gets_progress_lines(tmp_path, monkeypatch, capsys):
    """Standard error not a terminal: no bar, one line per LOG_EVERY seconds and one at the end, counts exact."""
    from optformation.sweep import engine

    f = _sweep_file(tmp_path / "echo.toml", seeds=1, sleep=0.0)
    monkeypatch.setattr(engine._Keeper, "LOG_EVERY", 0.0)  # a line after every task
    res = run_sweep(load_sweep(f), None, workers=0, quiet=False)
    lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("sweep echo: ") and "tasks (" in x]
    n = len(XS) * 2
    assert res.table.num_rows == n
    assert [int(x.split(": ")[1].split("/")[0]) for x in lines] == list(range(1, n + 1))
    # the tasks with fail = true fail: the failed count of each line is the number of failed rows so far
    failed = np.cumsum([r["status"] != "ok" for r in res.rows])
    assert [int(x.split("(")[1].split(" failed")[0]) for x in lines] == failed.tolist()
    assert "left" in lines[0] and "left" not in lines[-1]
    # quiet: nothing at all
    run_sweep(load_sweep(f), None, workers=0, quiet=True)
    assert "tasks (" not in capsys.readouterr().err
