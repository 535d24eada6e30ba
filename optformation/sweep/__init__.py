"""Experiments at scale: sweeps over problems, methods, parameters and seeds on dask.distributed.

A *sweep file* (TOML, ``problems/sweeps/*.toml``; format in
:mod:`optformation.sweep.spec`) names a task kind and the axes whose product
are the tasks.  ``optformation sweep SWEEP.toml`` (:mod:`optformation.commands.sweep`)
validates it, expands it into tasks identified by stable hashes
(:mod:`~optformation.sweep.tasks`), runs them on a dask ``LocalCluster`` or a
running scheduler (:mod:`~optformation.sweep.engine`), writes each row at once
(:mod:`~optformation.sweep.rows`), and ends with one table and a summary
grouped over seeds (:mod:`~optformation.sweep.summary`).  What a task computes
is pluggable by name (:mod:`~optformation.sweep.kinds`).

Example
-------
>>> from optformation.sweep import loads_sweep, expand
>>> sweep = loads_sweep('''
... [sweep]
... name = "demo"
... kind = "echo"
... seeds = 2
... [axes]
... x = [1.0, 2.0, 3.0]
... ''')
>>> [(t.labels["x"], t.seed) for t in expand(sweep)][:4]
[(1.0, 0), (2.0, 0), (3.0, 0), (1.0, 1)]

References
----------
Dask Development Team, *Dask: Library for dynamic task scheduling*, 2016,
https://dask.org (dask.distributed: https://distributed.dask.org).
"""

from .engine import SweepRun, columns, local_cluster, plan, run_sweep
from .kinds import KINDS, Param, TaskKind, get_kind, kind_names
from .spec import Axis, Sweep, load_sweep, loads_sweep, sweep_from_dict
from .summary import mean_ci, summarise, write_summary
from .tasks import Task, expand, task_hash

__all__ = [
    "KINDS",
    "Axis",
    "Param",
    "Sweep",
    "SweepRun",
    "Task",
    "TaskKind",
    "columns",
    "expand",
    "get_kind",
    "kind_names",
    "load_sweep",
    "loads_sweep",
    "local_cluster",
    "mean_ci",
    "plan",
    "run_sweep",
    "summarise",
    "sweep_from_dict",
    "task_hash",
    "write_summary",
]
