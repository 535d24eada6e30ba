"""pyplot, with the non-interactive Agg backend when no display backend can be used.

Imported by :mod:`optformation.plotting` and :mod:`optformation.plotting.style`
(one place, so that neither imports the other back).
"""

from __future__ import annotations

__all__ = ["plt"]


def _pyplot():
    import matplotlib

    if matplotlib.get_backend().lower() not in ("agg", "module://matplotlib_inline.backend_inline"):
        try:
            import matplotlib.pyplot as _p  # noqa: F401
        except Exception:  # pragma: no cover - no display
            matplotlib.use("Agg")
    import matplotlib.pyplot as p

    return p


plt = _pyplot()
