"""The thesis's algorithms, faithful, as baselines.

Modules: :mod:`optformation.thesis.mappers` (Algorithm 4, Section 3.4,
Algorithm 8, Section 5.2); the others are listed in ``DEVELOPERS.md``.
"""

from .mappers import (
    AdaptiveRandomMapper,
    Ch5RandomMapper,
    NearestMapper,
    RandomMapper,
    from_thesis,
    nearest_choice,
    random_mappings,
    to_thesis,
)

__all__ = [
    "RandomMapper",
    "AdaptiveRandomMapper",
    "NearestMapper",
    "Ch5RandomMapper",
    "from_thesis",
    "to_thesis",
    "nearest_choice",
    "random_mappings",
]
