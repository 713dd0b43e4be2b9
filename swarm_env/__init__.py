"""swarm-env: range-only swarm dispersion with a certified-radius safety shield."""

# The large-swarm starts register themselves in ``swarm_env.task.topologies.TOPOLOGIES``: every use
# of a submodule imports this package first, so they are always there.
# The PettingZoo environment (module ``swarm_env.envs.pettingzoo``): parallel and AEC factories.
from swarm_env.envs.pettingzoo import env, parallel_env, raw_env
from swarm_env.options import EnvOptions
from swarm_env.sim.band import DEFAULT_BAND, ToleranceBand
from swarm_env.sim.core import (
    StepResult,
    certified_radius,
    farthest_range,
    pairwise_ranges,
    random_directions,
    step,
    visibility_graph,
)
from swarm_env.task import large_starts  # noqa: F401

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_BAND",
    "EnvOptions",
    "StepResult",
    "ToleranceBand",
    "certified_radius",
    "env",
    "farthest_range",
    "pairwise_ranges",
    "parallel_env",
    "random_directions",
    "raw_env",
    "step",
    "visibility_graph",
]
