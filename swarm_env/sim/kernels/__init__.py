"""The compiled loops of the model (numba), by concern. Private to ``swarm_env.sim``'s modules and
the tests: the public functions are in ``swarm_env.sim.core``.

- ``geometry``: squared ranges (``_sq_range``, the vectorised ``_row``), the widest pair and
  coordinate, the body-to-world rotation of requests. Imports no other kernel.
- ``shield``: the range view, the certified radius (``_radius``), the shielded and free steps
  (``_move``, ``_halve``, ``_all_settled``), the measured ranges. Builds on ``geometry``.
- ``graph``: components, breadth-first searches, edge counts and connectivity, on dense adjacency
  or neighbour lists. Builds on ``geometry``.
- ``sampling``: the acceptance of candidate starts (density window and connectivity). Builds on
  ``graph``.
- ``frames``: the observation encodings' frames (each agent's ranges sorted or binned). Builds on
  ``swarm_env.sim.simd``.

``swarm_env.sim.grid`` (the cell-list index for large swarms) inlines the shield's ``_radius``,
``_move``, ``_halve`` and ``_all_settled``, so both steps share one rule and the same bits.

Numba's cache (``cache=True``) is keyed on the source file of each compiled function, and a
compiled function embeds the kernels it calls from other files (inlined or not) without
recording them. So after editing a kernel that another file calls, touch the files that call it
too, callers of callers included (an edit of ``geometry`` reaches ``shield``, ``graph`` and
``sampling``; of ``graph``, ``sampling``; of ``shield``, ``swarm_env/sim/grid.py``; of
``swarm_env/sim/simd.py``, ``frames``), or delete
``swarm_env/**/__pycache__/*.nb*``: else the cached callers keep running the old code.
"""

from swarm_env.sim.kernels import frames, geometry, graph, sampling, shield

__all__ = ["frames", "geometry", "graph", "sampling", "shield"]
