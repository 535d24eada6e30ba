"""Deprecated: moved to :mod:`optformation.commands.bench` (this alias goes in the next release)."""

from ._deprecated import moved

__getattr__ = moved(__name__, {name: "optformation.commands.bench:" + name for name in ('TASKS', 'discover_solvers', 'run_bench', 'add_arguments', 'run', 'default_solvers_dir', 'default_problems_dir', 'Contender', 'to_markdown', 'distance_instances', 'mapping_instances', 'bench_distance', 'bench_mapping', 'bench_special_formation', 'bench_avoidance')})
