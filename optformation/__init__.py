"""optformation: optimisation-centric formation planning for elliptical agents.

Public API (see the README for a tour):

- geometry: :class:`Ellipse`, :func:`Circle`, :class:`EllipseArray`
- separation: :func:`min_distance`, :func:`distances`, :func:`pairwise_distances`,
  :func:`contact_function`, :func:`relation`
- errors: :class:`ValidationError`, :class:`SolverError`, ...
"""

from .errors import (
    CollisionError,
    CollisionWarning,
    InitialOverlapError,
    MissingDependencyError,
    OptformationError,
    OverlapError,
    ProblemFileError,
    SolverError,
    UncertifiedStepWarning,
    ValidationError,
)
from .geometry import Circle, Ellipse, EllipseArray, as_ellipse_array
from .separation import (
    ContactResult,
    DistanceBatch,
    DistanceQP,
    DistanceResult,
    contact_function,
    distance_matrix,
    distances,
    min_distance,
    pairwise_distances,
    relation,
)
from .tangency import TangentBatch, TangentLine, Tangents, tangents, tangents_batch
from .neighbourhood import avoidance_graph, groups, proximity_pairs, sensing_graph
from .assignment import (
    AssignmentResult,
    ExactMapper,
    FixedMapper,
    Mapper,
    MapperStats,
    MappingContext,
    MappingResult,
    assign,
    distance_cost,
    make_mapper,
    sum_of_distances_cost,
)
from .mapping_compare import compare_mapping
from .thesis.mappers import AdaptiveRandomMapper, Ch5RandomMapper, NearestMapper, RandomMapper
from .reconfiguration import SpecialFormationResult, expected_cost, special_formation
from .simulation import Simulation, SimulationResult, formation_error, load_result
from .navigation import simulate
from .control.proportional import ProportionalController
from .control.safety_filter import SafetyFilter
from .control.event_triggered import EventTriggeredController
from .control.displacement import Ch2Controller, Ch3Controller
from . import thesis
from .problem import (
    Agents,
    Problem,
    Reference,
    dump_problem,
    dumps_problem,
    generate_problem,
    load_problem,
    loads_problem,
)

from ._version import __version__

__all__ = [
    "__version__",
    "OptformationError",
    "ValidationError",
    "ProblemFileError",
    "SolverError",
    "CollisionError",
    "CollisionWarning",
    "UncertifiedStepWarning",
    "InitialOverlapError",
    "MissingDependencyError",
    "Ellipse",
    "Circle",
    "EllipseArray",
    "as_ellipse_array",
    "min_distance",
    "distances",
    "pairwise_distances",
    "distance_matrix",
    "contact_function",
    "relation",
    "DistanceResult",
    "DistanceBatch",
    "ContactResult",
    "DistanceQP",
    "tangents",
    "tangents_batch",
    "Tangents",
    "TangentLine",
    "TangentBatch",
    "OverlapError",
    "sensing_graph",
    "avoidance_graph",
    "proximity_pairs",
    "groups",
    "assign",
    "AssignmentResult",
    "Mapper",
    "MappingContext",
    "MapperStats",
    "MappingResult",
    "ExactMapper",
    "FixedMapper",
    "make_mapper",
    "sum_of_distances_cost",
    "distance_cost",
    "RandomMapper",
    "AdaptiveRandomMapper",
    "NearestMapper",
    "Ch5RandomMapper",
    "compare_mapping",
    "special_formation",
    "SpecialFormationResult",
    "expected_cost",
    "Simulation",
    "SimulationResult",
    "formation_error",
    "load_result",
    "simulate",
    "ProportionalController",
    "SafetyFilter",
    "EventTriggeredController",
    "Ch2Controller",
    "Ch3Controller",
    "thesis",
    "load_problem",
    "loads_problem",
    "dump_problem",
    "dumps_problem",
    "generate_problem",
    "Problem",
    "Agents",
    "Reference",
]
