"""What runs inside a dask worker: one task, its exceptions turned into a failed result.

Kept small and free of dask imports so that it pickles by reference and the
workers import as little as possible.
"""

from __future__ import annotations

import os
import socket
import time
from typing import Any, Mapping, Sequence

__all__ = ["execute", "package_version", "ERROR_LIMIT"]

#: Longest error message kept in a row (characters).
ERROR_LIMIT = 2000


def package_version() -> str:
    """``optformation.__version__`` as the worker sees it (checked against the client's)."""
    from .._version import __version__

    return str(__version__)


def one_line(exc: BaseException) -> str:
    """``"TypeName: message"`` on one line, at most :data:`ERROR_LIMIT` characters."""
    text = f"{type(exc).__name__}: {exc}".replace("\r", " ").replace("\n", " | ")
    return text if len(text) <= ERROR_LIMIT else text[: ERROR_LIMIT - 3] + "..."


def execute(kind: str, payload: Mapping[str, Any], seed: int, metrics: Sequence[str]) -> dict:
    """Run one task of ``kind`` and return its result part of the row.

    Returns ``{"status", "error", "wall_time_s", "worker", "version", "metrics"}``:
    ``status`` is ``"ok"`` or ``"failed"``; a task whose function raises
    (any :class:`Exception`) is a failed result carrying the one-line message,
    not an exception, so the sweep goes on and dask does not retry a
    deterministic failure.  Only the ``metrics`` asked for are kept; a
    missing one is ``None``, a non-scalar one makes the task failed.
    """
    from .kinds import get_kind
    from .rows import clean_value

    worker = f"{socket.gethostname()}:{os.getpid()}"
    t0 = time.perf_counter()
    try:
        out = get_kind(kind).run(**dict(payload), seed=int(seed))
        if not isinstance(out, Mapping):
            raise TypeError(f"task kind {kind!r} returned a {type(out).__name__}, not a dict of metrics")
        values = {}
        for m in metrics:
            try:
                values[m] = clean_value(out.get(m))
            except TypeError as exc:
                raise TypeError(f"metric {m!r} {exc}") from None
        status, error = "ok", ""
    except Exception as exc:  # noqa: BLE001 - every task error becomes a failed row
        values = {m: None for m in metrics}
        status, error = "failed", one_line(exc)
    return {
        "status": status,
        "error": error,
        "wall_time_s": time.perf_counter() - t0,
        "worker": worker,
        "version": package_version(),
        "metrics": values,
    }
