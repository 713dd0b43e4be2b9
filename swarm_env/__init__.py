"""swarm-env: range-only swarm dispersion with a certified-radius safety shield."""

from swarm_env.band import DEFAULT_BAND, ToleranceBand
from swarm_env.core import (
    StepResult,
    certified_radius,
    farthest_range,
    pairwise_ranges,
    random_directions,
    step,
    visibility_graph,
)

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_BAND",
    "StepResult",
    "ToleranceBand",
    "certified_radius",
    "farthest_range",
    "pairwise_ranges",
    "random_directions",
    "step",
    "visibility_graph",
]
