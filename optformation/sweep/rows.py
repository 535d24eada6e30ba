"""Rows on disk: one small Parquet file per finished task, and the final table.

Each finished task's row is written by the client the moment its result
arrives, as ``DIR/rows/<hash>.parquet``: first to a temporary file in the same
directory, then renamed over the final name with :func:`os.replace` (atomic on
POSIX and Windows), so a row file is either absent or complete whatever
interrupts the sweep, and a task that ran twice (its worker died after
finishing) still leaves one file.

The final table (:func:`assemble`) takes exactly one row per task of the
expansion, in task order: rows of other sweeps or older package versions that
share the directory are ignored.
"""

from __future__ import annotations

import numbers
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

__all__ = ["ROWS_DIR", "row_path", "write_row", "read_row", "existing_rows", "collect", "assemble", "write_table", "to_table", "clean_value"]

ROWS_DIR = "rows"
_SUFFIX = ".parquet"
_READ_THREADS = 8


def row_path(rows_dir: str | os.PathLike, task_hash: str) -> Path:
    """``rows_dir/<hash>.parquet``."""
    return Path(rows_dir) / f"{task_hash}{_SUFFIX}"


def _column_type(values: Sequence[Any]) -> pa.DataType:
    present = [v for v in values if v is not None]
    if not present:
        return pa.null()
    if all(isinstance(v, bool) for v in present):
        return pa.bool_()
    if all(isinstance(v, numbers.Integral) and not isinstance(v, bool) for v in present):
        return pa.int64()
    if all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in present):
        return pa.float64()
    return pa.string()


def _cast(values: Sequence[Any], typ: pa.DataType) -> list:
    if typ == pa.string():
        return [None if v is None else str(v) for v in values]
    if typ == pa.float64():
        return [None if v is None else float(v) for v in values]
    return list(values)


def to_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str] | None = None) -> pa.Table:
    """A :class:`pyarrow.Table` of ``rows`` (dicts), one type per column.

    ``columns`` fixes the order (missing values are null); by default the
    union of the rows' keys in order of appearance.  A column of bools stays
    bool, of ints int64, of mixed ints and floats float64, anything else
    string.
    """
    if columns is None:
        seen: dict[str, None] = {}
        for r in rows:
            for k in r:
                seen.setdefault(k, None)
        columns = list(seen)
    arrays, names = [], []
    for c in columns:
        values = [r.get(c) for r in rows]
        typ = _column_type(values)
        arrays.append(pa.array(_cast(values, typ), type=typ))
        names.append(c)
    return pa.Table.from_arrays(arrays, names=names)


def write_row(rows_dir: str | os.PathLike, row: Mapping[str, Any]) -> Path:
    """Write one task's row atomically to ``rows_dir/<row['task']>.parquet``.

    Temporary file, then :func:`os.replace`; not ``fsync``-ed (that would cost
    ten times the write, per task): after a power cut a row file may be
    unreadable, and an unreadable row counts as absent, so ``--resume`` runs
    its task again.
    """
    rows_dir = Path(rows_dir)
    rows_dir.mkdir(parents=True, exist_ok=True)
    final = row_path(rows_dir, row["task"])
    tmp = rows_dir / f".{row['task']}.{os.getpid()}.tmp"
    pq.write_table(to_table([row]), tmp)
    os.replace(tmp, final)
    return final


def read_row(path: str | os.PathLike) -> dict:
    """The row stored in one row file."""
    rows = pq.read_table(path).to_pylist()
    if len(rows) != 1:
        raise ValueError(f"{path}: a row file must hold one row, found {len(rows)}")
    return rows[0]


def _try_read(path: Path) -> dict | None:
    if not path.is_file():
        return None
    try:
        return read_row(path)
    except (OSError, ValueError, pa.ArrowException):
        return None


def existing_rows(rows_dir: str | os.PathLike, hashes: Iterable[str]) -> dict[str, dict]:
    """``hash -> row`` for those of ``hashes`` whose row file exists and reads.

    A row file that cannot be read (it cannot be half-written, but it may
    have been damaged by hand) counts as absent, so ``--resume`` runs the task
    again.  The files are read by a few threads (Parquet reading releases
    the GIL; thousands of small files are mostly per-file overhead).
    """
    from concurrent.futures import ThreadPoolExecutor

    rows_dir = Path(rows_dir)
    hashes = list(hashes)
    paths = [row_path(rows_dir, h) for h in hashes]
    if len(paths) < 64:
        found = [_try_read(p) for p in paths]
    else:
        with ThreadPoolExecutor(max_workers=_READ_THREADS) as pool:
            found = list(pool.map(_try_read, paths, chunksize=64))
    return {h: r for h, r in zip(hashes, found) if r is not None}


def collect(rows_dir: str | os.PathLike | None, tasks: Sequence[Any],
            known: Mapping[str, Mapping[str, Any]] | None = None) -> tuple[list[dict], list]:
    """The rows of ``tasks`` that have one, in task order, as dicts; and the tasks without one.

    ``known`` maps hashes to rows already in memory (those just written, or
    read by ``--resume``); the other tasks' rows are read from ``rows_dir``
    (None: rows in memory only).  Each row's ``index`` is set to its task's
    index (its position in the current expansion, which ``--limit`` does not
    change).  The values keep their Python types (one row file holds one
    row, typed by itself).
    """
    known = dict(known or {})
    rest = [t.hash for t in tasks if t.hash not in known]
    if rest and rows_dir is not None:
        known.update(existing_rows(rows_dir, rest))
    rows, missing = [], []
    for t in tasks:
        r = known.get(t.hash)
        if r is None:
            missing.append(t)
            continue
        r = dict(r)
        r["index"] = t.index
        rows.append(r)
    return rows, missing


def assemble(rows_dir: str | os.PathLike | None, tasks: Sequence[Any], columns: Sequence[str],
             known: Mapping[str, Mapping[str, Any]] | None = None) -> tuple[pa.Table, list]:
    """The table of one row per task of ``tasks`` that has a row, in task order (:func:`collect`).

    Returns ``(table, missing)`` with ``missing`` the tasks without a row.
    """
    rows, missing = collect(rows_dir, tasks, known)
    return to_table(rows, columns), missing


def write_table(table: pa.Table, out_dir: str | os.PathLike, stem: str = "results") -> tuple[Path, Path]:
    """Write ``out_dir/<stem>.parquet`` and ``out_dir/<stem>.csv`` (each atomically, ``fsync``-ed)."""
    from .._io import atomic_path

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    pqp, csvp = out_dir / f"{stem}.parquet", out_dir / f"{stem}.csv"
    with atomic_path(pqp) as tmp:
        pq.write_table(table, tmp)
    with atomic_path(csvp) as tmp:
        pacsv.write_csv(table, tmp)
    return pqp, csvp


def clean_value(v: Any) -> Any:
    """A metric value as a Parquet scalar: bool, int, float, str or None.

    numpy scalars become Python scalars; anything else raises ``TypeError``.
    """
    import numpy as np

    if v is None:
        return None
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (numbers.Integral, np.integer)):
        return int(v)
    if isinstance(v, (numbers.Real, np.floating)):
        return float(v)
    if isinstance(v, str):
        return v
    raise TypeError(f"is a {type(v).__name__}, not a scalar (bool, int, float, str or None)")

