"""Trivial task kinds for testing and measuring the sweep engine itself.

- ``echo``: returns ``value = x + z`` with ``z`` a standard normal draw of
  ``as_rng(seed)``, ``flag = z > 0``; optionally sleeps first and fails on
  request.  Its metrics are deterministic in ``(x, seed)``, so a resumed
  sweep can be compared value for value with an uninterrupted one;
  ``crash = true`` kills its worker process instead.
- ``sleep``: waits ``seconds`` (``mode = "sleep"``) or computes until its
  thread has used ``seconds`` of CPU time (``mode = "spin"``, what
  ``bench_sweep.py`` uses: two such tasks sharing one core take twice as
  long, so the speed-up it measures is that of real cores).
- ``fail``: raises ``RuntimeError(message)``.
"""

from __future__ import annotations

import os
import time

from .._validate import as_rng
from .kinds import Param, TaskKind, boolean, choice, number, string

__all__ = ["ECHO", "SLEEP", "FAIL", "echo", "sleep", "fail"]


def echo(*, x: float, sleep: float, fail: bool, crash: bool, seed: int) -> dict:
    """``value = x + z``, ``z ~ N(0, 1)`` from ``as_rng(seed)``; ``flag = z > 0``.

    ``crash`` ends the worker process abruptly (``os._exit``), as the kernel's
    out-of-memory killer would: the engine's tests use it.
    """
    if sleep > 0:
        time.sleep(sleep)
    if crash:
        os._exit(3)
    if fail:
        raise RuntimeError(f"echo asked to fail (x={x!r}, seed={seed})")
    z = float(as_rng(seed).standard_normal())
    return {"value": x + z, "flag": z > 0, "slept_s": float(sleep)}


def sleep(*, seconds: float, mode: str, seed: int) -> dict:
    """Wait ``seconds`` (``mode="sleep"``) or compute until this thread used ``seconds`` of CPU (``"spin"``)."""
    t0 = time.perf_counter()
    spins = 0
    if mode == "sleep":
        time.sleep(seconds)
    else:
        # CPU time of this thread, not wall time: on a shared core the task takes longer
        end = time.thread_time() + seconds
        while time.thread_time() < end:
            for _ in range(1000):
                spins += 1
    return {"elapsed_s": time.perf_counter() - t0, "spins": spins}


def fail(*, message: str, seed: int) -> dict:
    """Raise ``RuntimeError(message)``."""
    raise RuntimeError(message)


ECHO = TaskKind(
    name="echo",
    run=echo,
    params=(
        Param("x", number(), 0.0, "number added to a seeded N(0, 1) draw"),
        Param("sleep", number(low=0.0), 0.0, "seconds to sleep first"),
        Param("fail", boolean(), False, "raise instead of returning"),
        Param("crash", boolean(), False, "end the worker process abruptly (tests of worker deaths)"),
    ),
    metrics=("value", "flag", "slept_s"),
    deterministic=("value", "flag", "slept_s"),
    counts=("flag",),
    summary=("value",),
    doc="returns x + a seeded normal draw (engine tests)",
)

SLEEP = TaskKind(
    name="sleep",
    run=sleep,
    params=(
        Param("seconds", number(low=0.0), 0.0, "how long"),
        Param("mode", choice(("sleep", "spin")), "sleep", "'sleep' waits, 'spin' computes for that much CPU time"),
    ),
    metrics=("elapsed_s", "spins"),
    summary=("elapsed_s",),
    doc="sleeps or spins for a while (engine tests and benchmarks)",
)

FAIL = TaskKind(
    name="fail",
    run=fail,
    params=(Param("message", string(), "failed on purpose", "the error message"),),
    metrics=(),
    doc="raises RuntimeError(message) (engine tests)",
)
