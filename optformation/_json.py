"""JSON-ready copies of results (numpy arrays and scalars, paths; non-finite floats -> null)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["jsonable"]


def jsonable(v: Any) -> Any:
    """A copy of ``v`` that :func:`json.dumps` accepts.

    Dicts (keys made strings), lists and tuples are converted recursively;
    numpy arrays become nested lists, numpy scalars Python scalars, paths
    strings, and non-finite floats ``None`` (JSON has no NaN or infinity).
    """
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        x = float(v)
        return x if math.isfinite(x) else None
    if isinstance(v, Path):
        return str(v)
    return v
