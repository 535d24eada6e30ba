"""Running a sweep on dask.distributed: submit, collect, write rows, resume.

:func:`run_sweep` expands a validated :class:`~optformation.sweep.spec.Sweep`
into tasks, skips (with ``resume``) the tasks whose rows exist, submits the
others to a dask cluster and writes each row as soon as its result arrives;
at the end it assembles ``DIR/results.parquet`` and ``results.csv`` (one row
per task, in task order), the Markdown summary and the plots.

The cluster is a :class:`distributed.LocalCluster` of ``workers`` processes
with one thread each (default: one per core), or the scheduler at
``scheduler`` (``tcp://HOST:8786``, started with ``dask-scheduler`` and
``dask-worker``, or by dask-jobqueue).  ``workers=0`` runs the tasks in the
calling process, one after another, through the same worker wrapper, rows and
table (no cluster to start: what ``compare-mapping`` and ``bench`` do by
default).  ``out_dir=None`` keeps the rows in memory only (the commands that
write their own files from the table).

The same engine serves every command that runs many tasks: ``optformation
sweep`` (a sweep file), ``compare-mapping`` (the ``mapping`` kind, an
in-memory sweep from :func:`optformation.sweep.kind_mapping.comparison_sweep`)
and ``bench`` (the ``bench`` kind, :mod:`optformation.sweep.kind_bench`).

Faults
------
- A task whose function raises becomes a *failed row* carrying its one-line
  message (:func:`optformation.sweep._worker.execute` catches it in the
  worker), and the sweep goes on.
- A worker that dies mid-task (killed, out of memory) loses nothing: the
  scheduler runs the task again on another worker, at most ``retries`` times
  (the scheduler's ``allowed_failures``; a task that keeps killing its workers
  ends as a failed row saying so).  Rows are written by the client, one file
  per task hash, so a task that ran twice still has one row.
- Ctrl-C cancels the outstanding tasks; every row already written stays on
  disk and ``--resume`` carries on from there.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from .._io import write_text
from ..errors import ValidationError
from . import _worker
from .rows import ROWS_DIR, collect, existing_rows, to_table, write_row, write_table
from .spec import Sweep
from .tasks import Task, expand

__all__ = ["SweepRun", "run_sweep", "plan", "columns", "local_cluster", "make_row"]

_log = logging.getLogger(__name__)


@dataclass
class SweepRun:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    sweep : Sweep
    out_dir : Path or None
        None: the rows were kept in memory only.
    tasks : list of Task
        The tasks of this run (after ``limit``), in order.
    submitted : int
        Tasks sent to the cluster.
    skipped : int
        Tasks whose rows existed (``resume``).
    failed : int
        Failed rows in the final table.
    missing : list of Task
        Tasks without a row at the end (lost when the cluster went away).
    table : pyarrow.Table
        The final table (one row per task that has one).
    rows : list of dict
        The same rows as dicts, in task order, each value with the type its
        task gave it (the table gives a column one type).
    files : dict
        ``"results.parquet"``, ``"results.csv"``, ``"summary.md"``, ... -> path.
    wall_time_s : float
        From the first submission to the last row.
    """

    sweep: Sweep
    out_dir: Path | None
    tasks: list
    submitted: int
    skipped: int
    failed: int
    missing: list
    table: Any
    files: dict = field(default_factory=dict)
    rows: list = field(default_factory=list)
    wall_time_s: float = 0.0


def columns(sweep: Sweep) -> list[str]:
    """The row columns: task, index, kind, the axis labels, seed, status, error, wall_time_s, worker, metrics."""
    return ["task", "index", "kind", *sweep.axis_names, "seed", "status", "error", "wall_time_s", "worker",
            *sweep.metrics]


def make_row(task: Task, result: dict | None, *, error: str | None = None) -> dict:
    """The row of ``task`` from the worker's ``result`` (or a failure ``error`` of the cluster)."""
    row: dict[str, Any] = {"task": task.hash, "index": task.index, "kind": task.kind}
    row.update(task.labels)
    row["seed"] = task.seed
    if result is None:
        row.update(status="failed", error=error or "", wall_time_s=None, worker=None)
        return row
    row.update(status=result["status"], error=result["error"], wall_time_s=result["wall_time_s"],
               worker=result["worker"])
    row.update(result["metrics"])
    return row


def plan(sweep: Sweep, out_dir: str | os.PathLike | None, *, resume: bool = False, retry_failed: bool = False,
         limit: int | None = None) -> tuple[list[Task], list[Task], dict[str, dict]]:
    """``(selected, todo, done)``: the tasks of this run, those to submit, and the rows kept (by hash).

    ``limit`` keeps the first ``limit`` tasks of the stable order; with
    ``resume`` the tasks whose rows exist are not run again (failed ones too,
    unless ``retry_failed``); ``resume`` needs an ``out_dir``.
    """
    tasks = expand(sweep)
    if limit is not None:
        if isinstance(limit, bool) or not isinstance(limit, int) or limit < 1:
            raise ValidationError("--limit", limit, "must be an integer >= 1")
        tasks = tasks[:limit]
    done: dict[str, dict] = {}
    if resume:
        if out_dir is None:
            raise ValidationError("--resume", True, "needs an output directory (the rows on disk)")
        done = existing_rows(Path(out_dir) / ROWS_DIR, [t.hash for t in tasks])
        if retry_failed:
            done = {h: r for h, r in done.items() if r.get("status") == "ok"}
    todo = [t for t in tasks if t.hash not in done]
    return tasks, todo, done


#: dask settings of the LocalCluster's scheduler, nannies and workers (:func:`local_cluster`): the
#: periodic housekeeping that shares the worker's GIL and the machine's cores with the task.  dask's
#: defaults sample the task's stack every 10 ms (the dashboard's profile, which nothing here reads),
#: check the event loop every 20 ms and the memory every 100 ms; with these values a task runs as
#: fast in a worker as in the calling process, about 5 % faster than with the defaults (measured
#: side by side; docs/sweeps.md, which also gives the same settings for your own cluster's workers).
WORKER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}


def local_cluster(workers: int | None = None, *, retries: int = 3, **kwargs):
    """A :class:`distributed.LocalCluster` of ``workers`` one-thread processes (default: one per core).

    ``retries`` bounds how often a task may be re-run after its worker died
    (the scheduler's ``allowed_failures``).  No dashboard; dask's log
    messages are silenced (the sweep reports failures in its rows); the
    workers ignore SIGINT (:mod:`optformation.sweep._preload`), so that
    Ctrl-C is handled by the client alone; dask's periodic housekeeping runs
    with :data:`WORKER_CONFIG` (no stack sampling, slower ticks), which the
    nannies keep for the workers they restart.
    """
    import dask
    from distributed import LocalCluster

    n = (os.cpu_count() or 1) if workers is None else workers
    # dask's own log lines (a worker's heartbeat failing while Ctrl-C closes the cluster, a killed
    # worker) would only repeat what the rows and the messages of the sweep say
    kwargs.setdefault("silence_logs", logging.CRITICAL)
    kwargs.setdefault("preload", ["optformation.sweep._preload"])  # Ctrl-C is the client's
    # the scheduler and the nannies read the settings when they are built.  A nanny's copy of the
    # configuration for its worker process is shallow (it would see the defaults come back when this
    # block ends, and give them to the worker it restarts after a death): it gets a deep copy
    with dask.config.set(WORKER_CONFIG):
        kwargs.setdefault("config", copy.deepcopy(dask.config.config))
        return LocalCluster(
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            # no dashboard; the scheduler's small HTTP server (health, metrics) on a free local port, not 8787
            scheduler_kwargs={"allowed_failures": int(retries), "dashboard_address": "127.0.0.1:0"},
            **kwargs,
        )


@contextlib.contextmanager
def _client(scheduler: str | None, workers: int | None, retries: int):
    from distributed import Client

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ValidationError("--scheduler", scheduler, f"cannot connect ({exc})") from None
        try:
            yield client, f"scheduler {scheduler}"
        finally:
            client.close()
        return
    with local_cluster(workers, retries=retries) as cluster, Client(cluster) as client:
        yield client, f"LocalCluster({len(cluster.workers)} worker processes)"


def run_sweep(
    sweep: Sweep,
    out_dir: str | os.PathLike | None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    retry_failed: bool = False,
    limit: int | None = None,
    quiet: bool = False,
    on_row: Callable[[dict, Any], None] | None = None,
    echo: Callable[[str], None] | None = None,
) -> SweepRun:
    """Run ``sweep`` on dask.distributed and write its rows, table, summary and plots under ``out_dir``.

    Parameters
    ----------
    sweep : Sweep
        From :func:`~optformation.sweep.spec.load_sweep` (already validated).
    out_dir : path or None
        ``out_dir/rows/<hash>.parquet`` per task, then ``results.parquet``,
        ``results.csv``, ``summary.md``, ``summary.csv``, ``plots/``.  None:
        nothing is written, the rows stay in memory (``SweepRun.table``).
    scheduler : str, optional
        Address of a running dask scheduler; default: a LocalCluster.
    workers : int, optional
        Worker processes of the LocalCluster (default: number of cores);
        0 runs the tasks in this process, one after another, without dask
        (same rows, same table).
    resume : bool
        Skip tasks whose rows exist.
    retry_failed : bool
        With ``resume``, run failed tasks again.
    limit : int, optional
        Run only the first ``limit`` tasks of the stable order.
    quiet : bool
        No progress bar and no messages.
    on_row : callable, optional
        ``on_row(row, client)`` after each row is written (tests use it to
        kill a worker or interrupt the sweep).
    echo : callable, optional
        Where messages go (default ``print`` unless ``quiet``).

    Returns
    -------
    SweepRun

    Raises
    ------
    KeyboardInterrupt
        After cancelling the outstanding tasks; finished rows stay on disk.
    """
    from .summary import write_summary

    say = (lambda s: None) if quiet else (echo or print)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 0):
        raise ValidationError("--workers", workers, "must be an integer >= 0 (0: in this process)")
    out = None if out_dir is None else Path(out_dir)
    rows_dir = None if out is None else out / ROWS_DIR
    tasks, todo, done = plan(sweep, out, resume=resume, retry_failed=retry_failed, limit=limit)
    if out is not None:
        rows_dir.mkdir(parents=True, exist_ok=True)
        if sweep.text:
            write_text(out / "sweep.toml", sweep.text)
    cols = columns(sweep)
    t_start = time.perf_counter()
    say(f"sweep {sweep.name}: {len(tasks)} tasks, {len(done)} with rows already, {len(todo)} to run")
    rows = dict(done)
    if todo:
        keep = _Keeper(sweep, rows_dir, rows, quiet=quiet, on_row=on_row, total=len(todo))
        if scheduler is None and workers == 0:
            _run_in_process(sweep, todo, keep, say=say)
        else:
            _submit_and_collect(sweep, todo, keep, scheduler=scheduler, workers=workers, say=say)
    wall = time.perf_counter() - t_start
    row_list, missing = collect(rows_dir, tasks, known=rows)
    table = to_table(row_list, cols)
    files: dict = {}
    if out is not None:
        files.update(zip(("results.parquet", "results.csv"), write_table(table, out)))
        files.update(write_summary(sweep, table, out, expected=len(tasks), missing=len(missing)))
    failed = sum(1 for s in table.column("status").to_pylist() if s != "ok") if table.num_rows else 0
    where = f" in {out}" if out is not None else ""
    say(f"sweep {sweep.name}: {table.num_rows} rows ({failed} failed, {len(missing)} missing){where}")
    return SweepRun(sweep=sweep, out_dir=out, tasks=tasks, submitted=len(todo), skipped=len(done), failed=failed,
                    missing=missing, table=table, files=files, wall_time_s=wall, rows=row_list)


class _Keeper:
    """Where each finished task's row goes: its row file (unless in memory), ``written``, the bar, ``on_row``.

    Standard error not a terminal (a log file, ``nohup``, a batch job): no bar,
    but one line every :attr:`LOG_EVERY` seconds and at the end, ``sweep NAME:
    k/total tasks (f failed), elapsed 12m03s, about 40m left``, so that a long
    sweep's log says how far it is.
    """

    #: seconds between two progress lines when standard error is not a terminal
    LOG_EVERY = 60.0

    def __init__(self, sweep: Sweep, rows_dir: Path | None, written: dict, *, quiet: bool, on_row, total: int):
        from ..progress import is_enabled, progress

        self.rows_dir = rows_dir
        self.written = written
        self.on_row = on_row
        self.failed = 0
        self.total = total
        self.done = 0
        self.name = sweep.name
        self.bar = progress(total=total, enabled=not quiet, desc=f"sweep {sweep.name}", unit="task")
        self.log_lines = not quiet and not is_enabled(True) and total > 0
        self.t0 = self.last = time.monotonic()

    def _log(self, force: bool = False) -> None:
        now = time.monotonic()
        if not self.log_lines or (not force and now - self.last < self.LOG_EVERY):
            return
        self.last = now
        el = now - self.t0
        left = el / self.done * (self.total - self.done) if self.done else math.nan

        def hms(x: float) -> str:
            x = int(round(x))
            return f"{x // 3600}h{x % 3600 // 60:02d}m" if x >= 3600 else f"{x // 60}m{x % 60:02d}s"

        eta = f", about {hms(left)} left" if self.done and self.done < self.total else ""
        print(f"sweep {self.name}: {self.done}/{self.total} tasks ({self.failed} failed), elapsed {hms(el)}{eta}",
              file=sys.stderr, flush=True)

    def __call__(self, task: Task, row: dict, client=None) -> None:
        if self.rows_dir is not None:
            write_row(self.rows_dir, row)
        self.written[task.hash] = row
        if row["status"] != "ok":
            self.failed += 1
            self.bar.set_postfix(failed=self.failed)
        self.bar.update(1)
        self.done += 1
        self._log(force=self.done == self.total)
        if self.on_row is not None:
            self.on_row(row, client)

    def close(self) -> None:
        self.bar.close()


def _run_in_process(sweep: Sweep, todo: Sequence[Task], keep: _Keeper, *, say) -> None:
    """Run ``todo`` here, one after another, through the worker wrapper (``workers=0``)."""
    say("running in this process")
    metrics = tuple(sweep.metrics)
    try:
        for task in todo:
            keep(task, make_row(task, _worker.execute(task.kind, dict(task.payload), task.seed, metrics)))
    finally:
        keep.close()


def _submit_and_collect(sweep: Sweep, todo: Sequence[Task], keep: _Keeper, *, scheduler, workers, say) -> None:
    """Submit ``todo`` to the cluster and hand each row to ``keep`` as it arrives."""
    from distributed import as_completed

    version = _worker.package_version()
    nonce = f"{os.getpid():x}{time.monotonic_ns():x}"  # keys unique per run: a cancelled key is never resubmitted
    try:
        with _client(scheduler, workers, sweep.retries) as (client, where):
            say(f"running on {where}")
            keys = [f"sweep-{sweep.name}-{t.hash}-{nonce}" for t in todo]
            by_key = dict(zip(keys, todo))
            futures = client.map(
                _worker.execute,
                [t.kind for t in todo],
                [dict(t.payload) for t in todo],
                [t.seed for t in todo],
                key=keys,
                retries=sweep.retries,
                pure=False,
                metrics=tuple(sweep.metrics),
            )
            try:
                # results are gathered on the client's event loop and handed over in batches: no
                # round trip per task between this thread and the loop
                finished = as_completed(futures, with_results=True, raise_errors=False)
                for batch in finished.batches():
                    for fut, result in batch:
                        task = by_key[fut.key]
                        status = fut.status
                        fut.release()
                        if status == "cancelled":
                            continue  # lost with the cluster: no row, --resume runs it again
                        if status == "error":  # KilledWorker and the like: result is (type, exception, traceback)
                            row = make_row(task, None, error=f"not run: {_worker.one_line(result[1])}")
                        else:
                            row = make_row(task, result)
                            worker_version = result.get("version", version)
                            if worker_version != version:
                                row = make_row(task, None,
                                               error=f"worker runs optformation {worker_version}, client {version}")
                        keep(task, row, client)
            except KeyboardInterrupt:
                client.cancel([f for f in futures if not f.done()])
                raise
    finally:
        keep.close()
