"""A Stable-Baselines3 vector environment over the batched core: B swarms of n agents.

| Import             | `from swarm_env.sb3 import SwarmVecEnv` (needs the `train` extra; also |
|                    | importable from here)                                                 |
|--------------------|-----------------------------------------------------------------------|
| Without SB3        | `swarm_env.vec_env.SwarmBatch`: the same batch in plain numpy          |
| Slots              | `num_envs = num_swarms * n_agents`; slot `b * n + i` is agent `i` of  |
|                    | swarm `b` (parameter sharing: one policy acts for every agent)        |
| Options            | every keyword of `swarm_env.parallel_env` except the render ones      |
| Observation, action| one agent's spaces of the PettingZoo environment, the same encodings  |
| Auto-reset         | per swarm: all `n` slots of a swarm are done together                 |

The PettingZoo environment is the engine (``swarm_env.engine``) with one swarm; here the same
engine steps all ``B`` swarms at once, so the rules (start, actions, the shielded step,
observations, rewards, episode end, infos) are the same code, and both take exactly the same
options (``swarm_env.options.EnvOptions``) with the same errors.

Same seed, same actions, same episode: swarm ``b`` seeded with ``s`` (``seed(s)`` gives swarm
``b`` the seed ``s + b``) replays ``parallel_env(**options).reset(seed=s + b)`` step for step,
bit for bit: observations, rewards, terminations, truncations and infos (``tests/test_vec_env.py``).
Later episodes of a swarm continue its own generator, as a PettingZoo ``reset()`` without a seed.

SB3 semantics (``DummyVecEnv``'s): ``reset()`` returns the observations ``(num_envs, obs_dim)``
float32 and keeps the reset infos in ``reset_infos``; ``step`` returns observations, rewards
``(num_envs,)`` float32, dones ``(num_envs,)`` bool (terminated or truncated) and a list of info
dicts. When a swarm's episode ends, each of its slots' info holds ``terminal_observation`` (the
last observation; the returned one is already the next episode's first), ``TimeLimit.truncated``
(truncated by ``max_cycles`` and not terminated by absorption), ``episode`` (``r``: the slot's
return, ``l``: rounds, ``t``: seconds since construction, as SB3's ``Monitor`` writes it, so no
monitor wrapper is needed) and the swarm's final ``diameter``, ``edges_lost``, ``edges_gained``
and ``connected``. With ``agent_infos=True`` every step's infos are the PettingZoo environment's
per-agent dicts (slower: ``B * n`` dicts a step).

``get_attr(name)`` reads, per slot, a value set with ``set_attr`` for that slot, else the swarm
fields ``positions``, ``body_frames``, ``cycle``, ``diameter``, ``edges_lost``, ``edges_gained``
and ``connected`` of the slot's swarm, else a shared attribute (the options, spaces, ...).
``set_attr`` sets ``max_cycles`` for all slots at once; any other option is fixed at construction
(ValueError); other names are stored per slot. ``env_method(name, ...)`` calls the method of the
``SwarmBatch`` once per slot, with ``swarm=`` the slot's swarm when the method takes it (``state``,
``reset_swarms``). ``env_is_wrapped`` is False for every slot (there are no gymnasium envs).
Rendering is left to the PettingZoo environment.

Importing this module needs no torch and no Stable-Baselines3; ``SwarmVecEnv`` and
``make_vec_env`` come from ``swarm_env.sb3``, which imports SB3 (on first use from here).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_env import checks
from swarm_env.engine import Engine, SwarmState
from swarm_env.options import EnvOptions

__all__ = ["SWARM_FIELDS", "SwarmBatch", "SwarmVecEnv", "make_vec_env"]  # noqa: F822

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

_RENDER_OPTIONS = ("render_mode", "render_disks", "render_size")


class SwarmBatch:
    """``num_swarms`` independent swarms of the environment, stepped as one batch by the engine.

    Plain numpy, batch-first, no auto-reset (the vector env does that): ``reset_swarms``
    restarts a subset, ``step`` moves all of them. Each swarm has its own generator.

    Attributes (per swarm, batch-first, read from the engine's state): ``positions``
    ``(B, n, dim)`` float64 world units, ``body_frames`` ``(B, n, dim, dim)`` (identity with
    ``compass``), ``cycle`` ``(B,)`` rounds since reset, ``diameter`` ``(B,)`` normalised,
    ``edges_lost`` / ``edges_gained`` ``(B,)`` since reset, ``connected`` ``(B,)``; plus every
    option (``n_agents``, ``obs_mode``, ``reward``, ...) and one agent's ``observation_space`` /
    ``action_space``. ``engine`` and ``swarms`` (the ``SwarmState``) are the parts themselves.
    """

    def __init__(self, num_swarms: int = 64, **env_kwargs: Any):
        num_swarms = checks.integer("num_swarms", num_swarms, 1)
        for name in _RENDER_OPTIONS:
            if name in env_kwargs:
                raise ValueError(
                    f"{name}: the vector environment does not render; use "
                    "swarm_env.parallel_env(render_mode=...) to watch a swarm"
                )
        options = EnvOptions.from_kwargs(**env_kwargs)
        self.options = dict(env_kwargs)
        self.env_options = options
        for name in options.keywords():
            if name != "max_cycles":
                setattr(self, name, getattr(options, name))
        self.band = options.band
        self.render_mode = None
        self.num_swarms = num_swarms
        self.engine = Engine(options)
        self.swarms: SwarmState = self.engine.new_state(num_swarms)
        self.observation_space = self.engine.observation_space()
        self.action_space = self.engine.action_space()

    @property
    def max_cycles(self) -> int:
        return self.engine.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.engine.max_cycles = checks.integer("max_cycles", value, 1)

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
        if not self.swarms.started:
            raise RuntimeError("call reset_swarms() (or the vector env's reset()) first")
        n = self.n_agents
        out = self.engine.step(
            self.swarms, actions, lambda row: f"slot {row} (swarm {row // n}, agent_{row % n})"
        )
        return out.observations, out.rewards, out.terminated.copy(), out.truncated

    # -- views ----------------------------------------------------------------------------

    def agent_infos(self, swarm: int) -> list[dict[str, Any]]:
        """The PettingZoo environment's info dicts of one swarm's agents, in agent order."""
        return self.engine.agent_infos(self.swarms, swarm)

    def swarm_info(self, swarm: int) -> dict[str, Any]:
        """``diameter``, ``edges_lost``, ``edges_gained`` and ``connected`` of one swarm."""
        return self.engine.swarm_info(self.swarms, swarm)

    def state(self, swarm: int | None = None) -> np.ndarray:
        """Positions relative to each centroid in units of V, float32 ``(B, n * dim)``, or one
        swarm's ``(n * dim,)`` as ``parallel_env().state()`` (privileged)."""
        return self.engine.global_state(self.swarms, swarm)


def __getattr__(name: str):
    if name in ("SwarmVecEnv", "make_vec_env"):  # they need stable_baselines3
        from swarm_env import sb3

        return getattr(sb3, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
