"""The compiled loops of the model (numba), by concern: ``shield`` (the range view, the certified
radius, the shielded and free steps), ``geometry`` (squared ranges, the widest pair, rotations),
``graph`` (components, searches, connectivity) and ``sampling`` (the acceptance of starts).
Private to ``swarm_env.sim``'s modules and the tests: the public functions are in ``core``."""

from swarm_env.sim.kernels import geometry, graph, sampling, shield

__all__ = ["geometry", "graph", "sampling", "shield"]
