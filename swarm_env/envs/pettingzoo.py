"""Range-only dispersion: the PettingZoo environment.

==================  =========================================================================
Import              ``swarm_env.parallel_env()``, or ``swarm_env.env()`` for AEC
Registered as       ``pettingzoo.make("parallel", "swarm_env/range_only_dispersion_v0")``
Actions             Continuous (default), angle or discrete
Parallel API        Yes (native); AEC through ``pettingzoo.utils.parallel_to_aec``
Manual Control      No
Agents              ``agents = ['agent_0', ..., 'agent_{n-1}']``
Number of agents    ``n_agents`` (10), all present from reset to the end of the episode
Action Shape        ``(dim,)``, ``(1,)`` or ``Discrete(n_directions + 1)``
Action Values       ``[-1, 1]``
Observation Shape   ``((max_neighbors + 1) * (history + 1) + history * dim,)``, or bins + 2
Observation Values  ``[-1, 1]`` (float32; ranges in units of V, ``-1`` pads absent ones)
State Shape         ``(n_agents * dim,)``: positions relative to the centroid (privileged)
==================  =========================================================================

``n`` anonymous agents disperse in the plane (or in space). Each senses only the ranges to the
agents within its visibility radius ``V``: no bearings, identities, positions or shared compass.
It chooses a direction in its own body frame (and optionally how much of its step to use); a
safety shield caps the step at the agent's certified radius ``(V - d_max) / 2``, which provably
never breaks a visibility edge, whatever the directions (A. Barel, "Connectivity Preservation
and Graph Stretching in Range-Only Swarm Dispersion"). Learning can only choose directions; the
shield keeps the swarm connected.

### Arguments

``swarm_env.parallel_env(**options)`` and ``swarm_env.env(**options)`` take the keywords of
``swarm_env.options.EnvOptions``; the class docstring of ``RangeOnlyDispersion`` describes each.
An unknown keyword is a TypeError; a bad value a ValueError naming the argument and what it
accepts.

### Version History

* v0: Initial release (swarm-env 0.1.0)
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import logger
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from swarm_env import checks
from swarm_env.engine import Engine, SwarmState, check_seed
from swarm_env.options import EnvOptions, flag
from swarm_env.sim.core import RangeView, SparseView
from swarm_env.task.actions import action_values
from swarm_env.task.rewards import REWARDS

if TYPE_CHECKING:
    from swarm_env.envs.rendering import SwarmWindow

__all__ = ["ENV_ID", "REWARDS", "RangeOnlyDispersion", "env", "parallel_env", "raw_env"]

ENV_ID = "swarm_env/range_only_dispersion_v0"
RENDER_MODES = ("human", "rgb_array")


class RangeOnlyDispersion(ParallelEnv):
    """Range-only swarm dispersion with a certified-radius shield, as a PettingZoo ParallelEnv.

    ## Description
    Agents ``agent_0 .. agent_{n-1}`` start in a connected configuration and, every round, all
    move at once. The environment is a batch of one swarm of the engine (``swarm_env.engine``)
    seen through PettingZoo's dicts: the rules (start, actions, the shielded step, observations,
    rewards, episode end, infos, state) are the engine's, the same as the vector environment's.

    ## Action Space
    A displacement request in the agent's own body frame (``swarm_env.task.actions``):

    - ``"vector"`` (default): ``Box(-1, 1, (dim,), float32)``. Projected onto the unit ball;
      its length is the fraction of the certified radius used; zero means stay.
    - ``"angle"`` (2-D only): ``Box(-1, 1, (1,), float32)``; heading ``pi * a``, full radius.
    - ``"discrete"``: ``Discrete(n_directions + 1)``; 0 = stay, ``k`` = heading ``k - 1`` of
      ``n_directions`` evenly spaced ones (Fibonacci lattice in 3-D), full radius.

    The body frame is a rotation drawn per agent at reset and kept for the episode
    (``compass=False``), or the world frame (``compass=True``). NaN or infinite actions, wrong
    shapes, out-of-range discrete actions and missing or unknown agents are ValueErrors naming the
    agent; nothing moves (the AEC form refuses a bad action at its agent's own turn).

    ## Observation Space
    ``Box(float32)``, a permutation-invariant encoding of the agent's range multiset in units of
    V (``swarm_env.task.observations``):

    ===============  =============================================  ===========================
    ``obs_mode``     frame                                          values
    ===============  =============================================  ===========================
    ``"sorted"``     ranges sorted descending, padded to            ranges in [0, 1], pad -1,
                     ``max_neighbors``, then count / (n - 1)        count in [0, 1]
    ``"histogram"``  ``bins`` counts per range bin / (n - 1), then  all in [0, 1]
                     count / (n - 1) and d_max / V
    ===============  =============================================  ===========================

    With ``history = k > 0`` the observation is the current frame, the last ``k`` frames and
    the agent's last ``k`` body-frame requests (each ``dim`` numbers in ``[-1, 1]``).

    ## Rewards
    The same for every agent unless stated; each is a change over one round, so an episode's
    return is the final minus the initial value of the quantity:

    - ``"diameter"`` (default): change of the normalised diameter (largest pairwise range / V).
    - ``"tree_stretch"``: change of the mean length, in V, of the edges of the spanning tree of
      the initial graph (BFS from agent 0, ``swarm_env.sim.metrics.spanning_tree``).
    - ``"local"`` (per agent): change of the agent's mean range, in V, to the neighbours visible
      at the time (the neighbour set itself may grow between the two rounds). With range noise
      these are its measured ranges (what the agent can compute itself); the other rewards are
      true quantities.

    With ``loss_penalty = c > 0`` (only where edges can be lost: range noise or no shield) ``c``
    is subtracted per visibility edge lost in the round: from the team reward for each edge the
    swarm lost, from a per-agent reward for each edge the agent was an end of.

    ## Starting State
    Positions from ``topology`` (``swarm_env.task.topologies``), drawn with ``self.np_random``, or
    ``reset(options={"positions": array (n_agents, dim)})`` in world units (validated: finite,
    connected). Other option keys are ignored.

    ## Episode End
    - Termination: every agent together, when the configuration is absorbing (every agent
      locked, per the tolerance band): nothing can move any more. With random range noise or
      without the shield an agent can always move, so episodes only truncate; with quantized
      noise the swarm is absorbing when every measured radius is 0.
    - Truncation: every agent together after ``max_cycles`` rounds.

    Agents are never removed mid-episode; at the end ``agents`` becomes empty (PettingZoo's
    convention) and ``step`` raises RuntimeError until ``reset``.

    ## Infos
    Per agent: ``certified_radius`` (its radius for the next round, in V, 0 if locked; with range
    noise the robust radius of its measured ranges; without the shield the radius the shield
    would allow), ``farthest_range`` (``d_max / V``, measured), ``n_neighbors`` (int), ``locked``
    (bool). Swarm-wide, repeated in every agent's dict: ``diameter`` (normalised, true),
    ``edges_lost`` (since reset; always 0 with exact ranges and the shield), ``edges_gained``
    (since reset), ``connected`` (bool), all on the true positions.

    ## State
    ``state()``: float32 ``(n_agents * dim,)``, the positions relative to the centroid in units
    of V, flattened (``reshape(n_agents, dim)``: row ``i`` is ``agent_i``). Privileged (not
    range-only): for centralised critics only. Bounded by ``n_agents - 1`` in absolute value
    because the graph stays connected (unbounded where edges can be lost).

    ## Arguments
    Keyword-only; every option of ``swarm_env.options.EnvOptions`` (where each is declared, with
    its help text and bounds) and the render options. The list below is generated from those
    declarations when the module is imported:
    """

    metadata: dict[str, Any] = {
        "name": "range_only_dispersion_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 15,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        *,
        render_mode: str | None = None,
        render_disks: bool = True,
        render_size: int = 512,
        **options: Any,
    ):
        # help() and inspect show the declared signature (``_declared_signature`` below).
        self.engine = Engine(EnvOptions.from_kwargs(**options))
        self.render_mode = _render_mode(render_mode)
        self.render_disks = flag("render_disks", render_disks)
        self.render_size = checks.integer("render_size", render_size, 64)
        self._state: SwarmState = self.engine.new_state(1)

        self.possible_agents = [f"agent_{i}" for i in range(self.options.n_agents)]
        self.agents: list[str] = []
        self.observation_spaces = {a: self.engine.observation_space() for a in self.possible_agents}
        self.action_spaces = {a: self.engine.action_space() for a in self.possible_agents}
        self.state_space = self.engine.state_space()
        self._window: SwarmWindow | None = None
        self.np_random, self.np_random_seed = seeding.np_random(None)

    @property
    def np_random(self) -> np.random.Generator:
        """The swarm's generator: starts and body frames (seeded by ``reset(seed=...)``)."""
        return self._state.rngs[0]

    @np_random.setter
    def np_random(self, rng: np.random.Generator) -> None:
        self._state.rngs[0] = rng

    @property
    def options(self) -> EnvOptions:
        """The options of this environment, resolved (``max_neighbors``) and validated: the
        engine's, so ``options.max_cycles`` is the one in use."""
        return self.engine.options

    @property
    def max_cycles(self) -> int:
        """Rounds before truncation; setting it (validated, an integer >= 1) changes the
        engine's options from the next step on."""
        return self.engine.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.engine.max_cycles = value

    @property
    def cycle(self) -> int:
        """Rounds stepped since the last reset (the AEC env counts a round when its last
        agent acts)."""
        return int(self._state.cycle[0])

    @property
    def swarms(self) -> SwarmState:
        """The engine's state of this env's one swarm (``swarm_env.engine.SwarmState``, a batch
        of one): the live arrays, not copies, as ``SwarmBatch.swarms``; read, do not write."""
        return self._state

    # -- spaces ---------------------------------------------------------------------------

    def observation_space(self, agent: str):
        return self.observation_spaces[agent]

    def action_space(self, agent: str):
        return self.action_spaces[agent]

    # -- privileged views -----------------------------------------------------------------

    @property
    def positions(self) -> np.ndarray:
        """A copy of the positions ``(n_agents, dim)``, float64 world units (privileged)."""
        self._require_reset()
        return self._state.positions[0].copy()

    @property
    def body_frames(self) -> np.ndarray:
        """A copy of the rotations ``(n_agents, dim, dim)`` from body to world axes."""
        self._require_reset()
        return self._state.frames[0].copy()

    def range_view(self) -> RangeView | SparseView:
        """The range view of the swarm now, a batch of one (``swarm_env.sim.core.RangeView``): what
        the agents sense (with range noise each visible range is the agent's own measurement,
        the one its observation holds).

        Privileged as a whole (it holds every pair's range, seen or not): for code that runs a
        policy with its own encoding of what each agent senses (``baselines.policies``).
        """
        self._require_reset()
        view = self.engine.sensed(self._state)
        return type(view)(
            **{f.name: getattr(view, f.name).copy() for f in dataclasses.fields(view)}
        )

    def state(self) -> np.ndarray:
        """Positions relative to the centroid, units of V, float32, flat ``(n_agents * dim,)``.

        ``state().reshape(n_agents, dim)[i]`` is ``agent_i``. Privileged: agents sense only
        ranges; use the state for centralised critics.
        """
        self._require_reset()
        return self.engine.global_state(self._state, 0)

    def _require_reset(self) -> None:
        if not self._state.started:
            raise RuntimeError("call reset() first")

    # -- episode --------------------------------------------------------------------------

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is not None:
            seed = check_seed(seed)
        given = None
        if options is not None:
            if not isinstance(options, dict):
                raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
            if options.get("positions") is not None:
                given = {0: self.engine.check_positions(options["positions"])[0]}
        if seed is not None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
        obs = self.engine.reset(self._state, None, given)[0]
        self.agents = self.possible_agents[:]
        infos = self._infos()
        if self.render_mode == "human":
            self.render()
        return dict(zip(self.agents, obs, strict=True)), infos

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError(
                "step() with no live agents: the episode is over (or never began); call reset()"
            )
        agents = self.agents
        kind = self.engine.action
        values = kind.stack(action_values(actions, agents), agents)
        out = self.engine.step(self._state, values, lambda row: f"agent {agents[row]!r}")
        if self.engine.reward.per_agent:
            rewards = dict(zip(agents, out.rewards[0].tolist(), strict=True))
        else:
            rewards = dict.fromkeys(agents, float(out.rewards[0]))
        terminated = bool(out.terminated[0])
        truncated = bool(out.truncated[0])
        observations = dict(zip(agents, out.observations[0], strict=True))
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        infos = self._infos()
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _infos(self) -> dict[str, dict[str, Any]]:
        infos = self.engine.agent_infos(self._state, 0)
        return dict(zip(self.agents, infos, strict=True))

    # -- rendering ------------------------------------------------------------------------

    def render(self, *_: Any) -> np.ndarray | None:
        """The current frame (``rgb_array``), or show it in a window (``human``).

        Extra positional arguments are ignored (some wrappers pass the render mode again).
        """
        if self.render_mode is None:
            logger.warn(
                "render() without a render_mode; construct with render_mode='rgb_array' or 'human'"
            )
            return None
        self._require_reset()
        from swarm_env.envs.rendering import SwarmWindow, draw_swarm

        o = self.options
        frame = draw_swarm(
            self._state.positions[0], o.visibility, o.band, self.render_size, self.render_disks
        )
        if self.render_mode == "rgb_array":
            return frame
        if self._window is None:
            self._window = SwarmWindow(
                caption=self.metadata["name"], fps=self.metadata["render_fps"]
            )
        self._window.show(frame)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None


def _render_mode(mode: Any) -> str | None:
    if mode is not None and mode not in RENDER_MODES:
        raise ValueError(f"render_mode must be None, 'human' or 'rgb_array'; got {mode!r}")
    if mode == "human":
        try:
            import pygame  # noqa: F401
        except ImportError:
            from swarm_env.install import extra_hint

            raise ValueError(
                f"render_mode='human' needs pygame: {extra_hint('render')} "
                "(or use render_mode='rgb_array', which needs only numpy)"
            ) from None
    return mode


raw_env = RangeOnlyDispersion


def parallel_env(**kwargs: Any) -> RangeOnlyDispersion:
    """The environment with PettingZoo's Parallel API: every agent acts at once each round.

    Args:
        **kwargs: the options of an episode (``EnvOptions``: ``n_agents``, ``topology``,
            ``obs_mode``, ``reward``, ``max_cycles``, the noise and asynchrony options, ...) and
            the render options (``render_mode``, ``render_size``, ``render_disks``); the
            signature lists every one with its default, and ``RangeOnlyDispersion`` says what
            each means.

    Returns:
        A ``RangeOnlyDispersion``: ``reset(seed=...)``, ``step(actions)``, ``state()``,
        ``render()`` and the PettingZoo spaces.

    Raises:
        ValueError: an option out of its range, of the wrong type, or an unknown registered
            name; the message names the option and what it accepts.
        TypeError: a keyword that is not an option.
    """
    return RangeOnlyDispersion(**kwargs)


class _CheckedAEC(parallel_to_aec_wrapper):
    """PettingZoo's Parallel-to-AEC conversion, checking each action at its own agent's turn.

    The plain conversion only sees the actions when the last agent has acted; a bad action of an
    earlier agent would then stay queued. Here it is refused (ValueError naming the agent) before
    it is queued, so the agent can simply act again.
    """

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if not (self.terminations[agent] or self.truncations[agent]):
            engine = self.env.engine
            engine.requests(engine.action.stack([action], [agent]), lambda row: f"agent {agent!r}")
        super().step(action)


def env(**kwargs: Any) -> OrderEnforcingWrapper:
    """The environment with PettingZoo's AEC API (``parallel_to_aec``, the order enforced): the
    agents act one at a time, and a round runs when the last has acted.

    Args:
        **kwargs: the options of ``parallel_env``.

    Returns:
        The AEC environment; each action is checked at its own agent's turn.

    Raises:
        ValueError: a bad option (as ``parallel_env``); at ``step``, a bad action, naming the
            agent (nothing is queued; the agent may act again).
        TypeError: a keyword that is not an option.
    """
    return OrderEnforcingWrapper(_CheckedAEC(RangeOnlyDispersion(**kwargs)))


RENDER_OPTIONS = {
    "render_mode": "None, 'human' or 'rgb_array'",
    "render_disks": "draw the certified disks",
    "render_size": "frame side in pixels, >= 64",
}
"""The keywords of the environment that are not ``EnvOptions`` (they change no episode)."""


def _declared_signature() -> inspect.Signature:
    """``__init__``'s signature as declared: every option (``EnvOptions.signature``), then the
    render options with the defaults ``__init__`` gives them."""
    params = inspect.signature(RangeOnlyDispersion.__init__).parameters
    render = [params[name] for name in RENDER_OPTIONS]
    return inspect.Signature([params["self"], *EnvOptions.signature(), *render])


def _declared_arguments() -> str:
    """The docstring's Arguments list: the declared options, then the render options."""
    params = inspect.signature(RangeOnlyDispersion.__init__).parameters
    render = [f"- ``{k}`` ({params[k].default!r}): {v}." for k, v in RENDER_OPTIONS.items()]
    return "\n".join([EnvOptions.docs(), *render])


_init: Any = RangeOnlyDispersion.__init__  # a function takes attributes; its type declares none
_init.__signature__ = _declared_signature()
RangeOnlyDispersion.__doc__ = inspect.cleandoc(RangeOnlyDispersion.__doc__ or "") + (
    "\n\n" + _declared_arguments() + "\n"
)


def _signature_of_the_env(factory, returns) -> None:
    """Give ``factory(**kwargs)`` the keyword arguments of ``RangeOnlyDispersion`` in its
    signature (``help``, ``inspect.signature``, the API pages), as if it spelled them out."""
    params = list(inspect.signature(RangeOnlyDispersion.__init__).parameters.values())[1:]
    factory.__signature__ = inspect.Signature(params, return_annotation=returns)


_signature_of_the_env(parallel_env, RangeOnlyDispersion)
_signature_of_the_env(env, OrderEnforcingWrapper)


def _register() -> None:
    """Register both APIs with PettingZoo's registry, where the installed PettingZoo has one."""
    try:
        from pettingzoo.env_registry import registration
    except ImportError:  # PettingZoo < 1.25 has no registry
        return
    for kind, entry in (("parallel", "parallel_env"), ("aec", "env")):
        registry = registration.aec_registry if kind == "aec" else registration.parallel_registry
        if ENV_ID.replace("_v0", "-v0") not in registry:
            registration.register(kind, ENV_ID, entry_point=f"swarm_env.envs.pettingzoo:{entry}")


_register()
