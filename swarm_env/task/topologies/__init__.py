"""Initial configurations: the ``Topology`` base class and its registry ``TOPOLOGIES``, with every
built-in start registered where it is defined, so importing this package registers them all.

- ``base``: the base class, the registry, the sampling option and the small-swarm starts
  (``complete``, ``path``, ``sparse``, ``medium``, ``dense``), each testing every pair;
- ``large_starts``: the large-swarm starts (``geometric``, ``lattice``, ``blob``), found with a
  k-d tree.

Every public name of both is a name of this package (``swarm_env.task.topologies.Geometric``).
"""

from swarm_env.task.topologies.base import (
    SAMPLINGS,
    TOPOLOGIES,
    Complete,
    Dense,
    Medium,
    Path,
    RandomConnected,
    Sparse,
    Topology,
    check_sampling,
    custom_positions,
    get_topology,
    initial_positions,
    register_topology,
    uniform_in_ball,
    uniform_in_cube,
    with_sampling,
)
from swarm_env.task.topologies.large_starts import (
    LATTICES,
    MAX_SPACING,
    Blob,
    Geometric,
    Lattice,
    visible_pairs,
)

__all__ = [
    "Blob",
    "Complete",
    "Dense",
    "Geometric",
    "LATTICES",
    "Lattice",
    "MAX_SPACING",
    "Medium",
    "Path",
    "RandomConnected",
    "SAMPLINGS",
    "Sparse",
    "TOPOLOGIES",
    "Topology",
    "check_sampling",
    "custom_positions",
    "get_topology",
    "initial_positions",
    "register_topology",
    "uniform_in_ball",
    "uniform_in_cube",
    "visible_pairs",
    "with_sampling",
]
