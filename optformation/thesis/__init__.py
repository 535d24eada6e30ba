"""The thesis's algorithms, faithful, as baselines.

Each has an optimisation counterpart with the same interface elsewhere in the
package, so that a run or the bench can swap one for the other:

===========================  ===============================================  ==========================================
module                       the thesis                                       optformation's counterpart
===========================  ===============================================  ==========================================
:mod:`.search`               Algorithms 1-3 (minimum distance, tangents)     :func:`optformation.min_distance`, :func:`optformation.tangents`
:mod:`.mappers`              Algorithm 4, Section 3.4, Algorithm 8, Sec. 5.2  :func:`optformation.assign` / :class:`~optformation.ExactMapper`
:mod:`.avoidance`            Algorithm 5 (2.23-2.32), eqs. 3.7-3.12           :class:`optformation.SafetyFilter`
:mod:`.rotation`             self-centre rotation (Section 2.3.5)             heading rates inside the safety filter
:mod:`.rotation_ch4`         Algorithm 9 (4.31-4.35)                          exact time of impact (Chapter 4 variant)
:mod:`.anti_overlap`         Algorithm 10, Theorems 3-4                       :func:`optformation.special_formation` (NLP)
===========================  ===============================================  ==========================================

Thesis notes (ambiguities and the readings chosen) are in each docstring.
"""

from .anti_overlap import algorithm10, theorem3, theorem4, two_stage_reconfiguration
from .avoidance import AdaptiveAvoidance, CollisionAngleAvoidance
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
from .rotation import SelfCentreRotation
from .rotation_ch4 import Algorithm9Rotation
from .search import search_min_distance, search_tangent, search_tangents

__all__ = [
    "search_min_distance",
    "search_tangent",
    "search_tangents",
    "RandomMapper",
    "AdaptiveRandomMapper",
    "NearestMapper",
    "Ch5RandomMapper",
    "from_thesis",
    "to_thesis",
    "nearest_choice",
    "random_mappings",
    "CollisionAngleAvoidance",
    "AdaptiveAvoidance",
    "SelfCentreRotation",
    "Algorithm9Rotation",
    "algorithm10",
    "theorem3",
    "theorem4",
    "two_stage_reconfiguration",
]
