"""``SwarmBatch``: ``B`` swarms of the environment stepped as one batch, in plain numpy.

The engine (``swarm_env.engine``) and the state of ``B`` swarms behind the attribute interface
the vector environment (``swarm_env.envs.sb3.SwarmVecEnv``) and its users read: options, spaces, the
per-swarm fields, ``reset_swarms`` / ``step`` / ``agent_infos`` / ``state``. No auto-reset.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_env import checks
from swarm_env.engine import Engine, SwarmState
from swarm_env.options import EnvOptions, flag

__all__ = ["SWARM_FIELDS", "SwarmBatch"]

SWARM_FIELDS = (
    "positions",
    "body_frames",
    "cycle",
    "diameter",
    "edges_lost",
    "edges_gained",
    "connected",
)
"""Per-swarm fields that ``get_attr`` reads for a slot's own swarm."""

RENDER_MODES = (None, "rgb_array")
"""The batch draws ``rgb_array`` frames only (a window is the PettingZoo environment's)."""


class SwarmBatch:
    """``num_swarms`` independent swarms of the environment, stepped as one batch by the engine.

    Plain numpy, batch-first, no auto-reset (the vector env does that): ``reset_swarms``
    restarts a subset, ``step`` moves all of them. Each swarm has its own generator.

    Attributes (per swarm, batch-first, read from the engine's state): ``positions``
    ``(B, n, dim)`` float64 world units, ``body_frames`` ``(B, n, dim, dim)`` (identity with
    ``compass``), ``cycle`` ``(B,)`` rounds since reset, ``diameter`` ``(B,)`` normalised,
    ``edges_lost`` / ``edges_gained`` ``(B,)`` since reset, ``connected`` ``(B,)``; the options
    (``options``, the engine's ``EnvOptions``: ``options.n_agents``, ...; ``max_cycles`` may be
    set) and one agent's ``observation_space`` / ``action_space``. ``engine`` and ``swarms``
    (the ``SwarmState``) are the parts themselves.

    Rendering: ``render_mode`` None (default) or ``"rgb_array"``, ``render_disks`` (True) and
    ``render_size`` (512, >= 64) as in ``parallel_env``; ``render(swarm)`` draws one swarm's
    frame, the same picture as the PettingZoo environment's ``render()`` for the same positions.
    ``"human"`` is refused (ValueError): watch a swarm in ``parallel_env(render_mode="human")``.
    The render options are not environment options: ``options`` does not hold them.
    """

    def __init__(
        self,
        num_swarms: int = 64,
        *,
        render_mode: str | None = None,
        render_disks: bool = True,
        render_size: int = 512,
        **env_kwargs: Any,
    ):
        num_swarms = checks.integer("num_swarms", num_swarms, 1)
        if render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be None or 'rgb_array' for the vector environment, got "
                f"{render_mode!r}; watch a swarm in a window with "
                "swarm_env.parallel_env(render_mode='human')"
            )
        self.render_mode = render_mode
        self.render_disks = flag("render_disks", render_disks)
        self.render_size = checks.integer("render_size", render_size, 64)
        self.num_swarms = num_swarms
        self.engine = Engine(EnvOptions.from_kwargs(**env_kwargs))
        self.swarms: SwarmState = self.engine.new_state(num_swarms)
        self.observation_space = self.engine.observation_space()
        self.action_space = self.engine.action_space()

    @property
    def options(self) -> EnvOptions:
        """The options of every swarm (the engine's: ``options.max_cycles`` is the one in use)."""
        return self.engine.options

    @property
    def max_cycles(self) -> int:
        """Rounds before truncation; setting it (validated) changes the engine's options."""
        return self.engine.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.engine.max_cycles = value

    # The swarm fields, as arrays of the state.
    positions = property(lambda self: self.swarms.positions)
    body_frames = property(lambda self: self.swarms.frames)
    cycle = property(lambda self: self.swarms.cycle)
    diameter = property(lambda self: self.swarms.diameter)
    edges_lost = property(lambda self: self.swarms.edges_lost)
    edges_gained = property(lambda self: self.swarms.edges_gained)
    connected = property(lambda self: self.swarms.connected)
    rngs = property(lambda self: self.swarms.rngs)

    # -- episode --------------------------------------------------------------------------

    def seed(self, seeds: list[int | None]) -> None:
        """Re-seed each swarm's generator (``None`` keeps it), as ``reset(seed=...)`` does."""
        self.engine.seed(self.swarms, seeds)

    def reset_swarms(self, swarm=None, positions: dict | None = None) -> np.ndarray:
        """Start new episodes of ``swarm`` (all if None; an index, indices or a bool mask).

        ``positions`` maps a swarm index to its own ``(n_agents, dim)`` start (world units,
        validated as ``reset(options={"positions": ...})``). Returns the observations of the
        whole batch ``(B, n, obs_dim)`` float32.
        """
        return self.engine.reset(self.swarms, swarm, positions)

    def step(self, actions: np.ndarray):
        """Move every swarm one round; ``actions`` ``(B * n, ...)`` one row per slot.

        Returns ``(obs (B, n, obs_dim) float32, rewards (B,) or (B, n) float64, terminated (B,),
        truncated (B,))``.
        """
        return self.step_requests(self.decode(actions))

    def decode(self, actions: np.ndarray, first_slot: int = 0) -> np.ndarray:
        """The checked body-frame requests ``(B, n, dim)`` of ``actions`` (``Engine.decode``),
        changing nothing: ValueError naming the slot (numbered from ``first_slot``) of a bad
        action, or the shape expected."""
        if not self.swarms.started:
            raise RuntimeError("call reset_swarms() (or the vector env's reset()) first")
        n = self.options.n_agents
        return self.engine.decode(
            self.swarms,
            actions,
            lambda row: f"slot {first_slot + row} (swarm {row // n}, agent_{row % n})",
        )

    def step_requests(self, requests: np.ndarray):
        """``step`` from the requests ``decode`` returned."""
        out = self.engine.step_requests(self.swarms, requests)
        return out.observations, out.rewards, out.terminated.copy(), out.truncated

    # -- views ----------------------------------------------------------------------------

    def agent_infos(self, swarm: int) -> list[dict[str, Any]]:
        """The PettingZoo environment's info dicts of one swarm's agents, in agent order."""
        return self.engine.agent_infos(self.swarms, swarm)

    def swarm_info(self, swarm: int) -> dict[str, Any]:
        """``diameter``, ``edges_lost``, ``edges_gained`` and ``connected`` of one swarm."""
        return self.engine.swarm_info(self.swarms, swarm)

    def render(self, swarm: int) -> np.ndarray:
        """One swarm's frame ``(render_size, render_size, 3)`` uint8, drawn as the PettingZoo
        environment draws it (``swarm_env.envs.rendering.draw_swarm``), whatever ``render_mode``."""
        if not self.swarms.started:
            raise RuntimeError("call reset_swarms() (or the vector env's reset()) first")
        from swarm_env.envs.rendering import draw_swarm

        swarm = checks.integer("swarm", swarm, 0, self.num_swarms - 1)
        o = self.options
        return draw_swarm(
            self.positions[swarm], o.visibility, o.band, self.render_size, self.render_disks
        )

    def state(self, swarm: int | None = None) -> np.ndarray:
        """Positions relative to each centroid in units of V, float32 ``(B, n * dim)``, or one
        swarm's ``(n * dim,)`` as ``parallel_env().state()`` (privileged)."""
        return self.engine.global_state(self.swarms, swarm)
