"""A small shared progress bar (a thin tqdm wrapper).

Use it for anything that may take more than a couple of seconds::

    from optformation.progress import progress

    for step in progress(range(max_steps), enabled=show, desc="simulating", unit="step"):
        ...

    with progress(total=n, enabled=show, desc="solving") as bar:
        ...
        bar.update(1)
        bar.set_postfix(error=f"{err:.3g}")

Rules (kept deliberately simple):

- ``enabled=False`` (e.g. ``optformation run --quiet``) silences it;
- it is also silent when standard error is not a terminal (pipes, CI, test
  runs), so logs stay clean;
- the bar only appears after ``delay`` seconds (default 2), so quick runs
  print nothing;
- it writes to standard error, never to standard output;
- when the number of items is not known in advance (a simulation ends when
  it converges, long before its ``max_steps``), pass ``total=None`` and
  optionally ``limit=max_steps``: instead of a bar whose total is the limit
  (``53/5000 [00:10<20:58]`` for a run that ends at 459 steps) it shows a
  spinner, the count, the elapsed time, the limit and the postfix (e.g. the
  current error): ``simulating | 53 steps (limit 5000) [00:10, error=3.2]``.

The returned object is always a ``tqdm`` instance (disabled when silent), so
``update``, ``set_postfix``, ``set_description`` and ``close`` are always
available.
"""

from __future__ import annotations

import sys
from typing import Any, Iterable

__all__ = ["progress", "is_enabled"]


def is_enabled(enabled: bool = True, stream: Any = None) -> bool:
    """Whether a bar would be shown: ``enabled`` and the stream is a terminal."""
    if not enabled:
        return False
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


_SPIN = "|/-\\"


def _spinner_class():
    from tqdm import tqdm

    class _Spinner(tqdm):
        """A tqdm without a total: a spinner, the count, the elapsed time and the postfix."""

        @property
        def format_dict(self):
            d = super().format_dict
            d["spinner"] = _SPIN[int(d.get("elapsed", 0) * 4) % len(_SPIN)]
            return d

    return _Spinner


def progress(
    iterable: Iterable | None = None,
    *,
    total: int | float | None = None,
    desc: str | None = None,
    enabled: bool = True,
    unit: str = "it",
    delay: float = 2.0,
    leave: bool = False,
    limit: int | None = None,
    **kwargs,
):
    """Return a tqdm progress bar over ``iterable`` (or a manual one with ``total``).

    Parameters
    ----------
    iterable : iterable, optional
        Iterate over it; omit it for a manual bar (``bar.update(k)``).
    total : int or float, optional
        Expected number of items (taken from ``len(iterable)`` if possible).
        Without it (and without a sized ``iterable``) the bar is a spinner
        with the count and the elapsed time, no ETA.
    limit : int, optional
        The most items there can be (e.g. ``max_steps``), shown beside the
        count of a spinner; never used as the total.
    desc : str, optional
        Label shown before the bar.
    enabled : bool
        False silences the bar (``--quiet``).
    unit : str
        Unit name shown in the rate.
    delay : float
        Seconds before the bar first appears (tqdm's ``delay``).
    leave : bool
        Keep the finished bar on screen.
    **kwargs
        Passed to ``tqdm.tqdm``.
    """
    from tqdm import tqdm

    stream = kwargs.pop("file", sys.stderr)
    disable = not is_enabled(enabled, stream)
    known = total is not None or (iterable is not None and hasattr(iterable, "__len__"))
    if not known:
        tail = f" (limit {limit})" if limit is not None else ""
        head = "{desc}: " if desc else ""
        kwargs.setdefault("bar_format", head + "{spinner} {n_fmt} " + unit + "s" + tail + " [{elapsed}{postfix}]")
        cls = _spinner_class()
        return cls(iterable, total=None, desc=desc, unit=unit, delay=delay, leave=leave, disable=disable,
                   file=stream, dynamic_ncols=True, **kwargs)
    return tqdm(
        iterable,
        total=total,
        desc=desc,
        unit=unit,
        delay=delay,
        leave=leave,
        disable=disable,
        file=stream,
        dynamic_ncols=True,
        **kwargs,
    )
