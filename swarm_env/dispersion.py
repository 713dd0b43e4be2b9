# noqa: D212, D415
"""
# Range-only dispersion

| Import             | `swarm_env.parallel_env()`, or `swarm_env.env()` for AEC              |
|--------------------|-----------------------------------------------------------------------|
| Registered as      | `pettingzoo.make("parallel", "swarm_env/range_only_dispersion_v0")`   |
| Actions            | Continuous (default), angle or discrete                               |
| Parallel API       | Yes (native); AEC through `pettingzoo.utils.parallel_to_aec`          |
| Manual Control     | No                                                                    |
| Agents             | `agents = ['agent_0', ..., 'agent_{n-1}']`                            |
| Number of agents   | `n_agents` (10), all present from reset to the end of the episode    |
| Action Shape       | `(dim,)`, `(1,)` or `Discrete(n_directions + 1)`                      |
| Action Values      | `[-1, 1]`                                                             |
| Observation Shape  | `((max_neighbors + 1) * (history + 1) + history * dim,)`, or bins + 2 |
| Observation Values | `[-1, 1]` (float32; ranges in units of V, `-1` pads absent ones)      |
| State Shape        | `(n_agents * dim,)`: positions relative to the centroid (privileged) |

`n` anonymous agents disperse in the plane (or in space). Each senses only the ranges to the
agents within its visibility radius `V`: no bearings, identities, positions or shared compass.
It chooses a direction in its own body frame (and optionally how much of its step to use); a
safety shield caps the step at the agent's certified radius `(V - d_max) / 2`, which provably
never breaks a visibility edge, whatever the directions (A. Barel, "Connectivity Preservation
and Graph Stretching in Range-Only Swarm Dispersion"). Learning can only choose directions; the
shield keeps the swarm connected.

### Arguments

```python
swarm_env.parallel_env(n_agents=10, visibility=1.0, dim=2, topology="sparse", max_cycles=200,
                       obs_mode="sorted", max_neighbors=None, bins=16, history=0,
                       action_type="vector", n_directions=8, compass=False, reward="diameter",
                       band_margin=1e-10, band_lock=1e-9, render_mode=None, render_disks=True,
                       render_size=512)
```

See the class docstring of `RangeOnlyDispersion` for each argument. An unknown keyword is a
TypeError; a bad value a ValueError naming the argument and what it accepts.

### Version History

* v0: Initial release (swarm-env 0.1.0)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import logger, spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv
from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from swarm_env import core, metrics
from swarm_env.actions import ACTION_TYPES, ActionDecoder, draw_body_frames
from swarm_env.band import DEFAULT_BAND, ToleranceBand
from swarm_env.observations import OBS_MODES, RangeEncoder
from swarm_env.topologies import TOPOLOGIES, Topology, custom_positions, get_topology

__all__ = ["ENV_ID", "REWARDS", "RangeOnlyDispersion", "env", "parallel_env", "raw_env"]

ENV_ID = "swarm_env/range_only_dispersion_v0"
REWARDS = ("diameter", "tree_stretch", "local")


def _integer(name: str, value: Any, low: int, high: int | None = None) -> int:
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if not ok or value < low or (high is not None and value > high):
        accepted = f"an integer >= {low}" if high is None else f"an integer in [{low}, {high}]"
        raise ValueError(f"{name} must be {accepted}, got {value!r}")
    return int(value)


def _choice(name: str, value: Any, choices: tuple) -> Any:
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}; got {value!r}")
    return value


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


class RangeOnlyDispersion(ParallelEnv):
    """Range-only swarm dispersion with a certified-radius shield, as a PettingZoo ParallelEnv.

    ## Description
    Agents ``agent_0 .. agent_{n-1}`` start in a connected configuration and, every round, all
    move at once. The environment holds one swarm and is a thin adapter over the core
    (``swarm_env.core.step``): the visibility predicate, the certified radius, the tolerance
    band and the metrics are the core's.

    ## Action Space
    A displacement request in the agent's own body frame (``swarm_env.actions``):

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
    V (``swarm_env.observations``):

    | obs_mode    | frame                                           | values                    |
    |-------------|-------------------------------------------------|---------------------------|
    | "sorted"    | ranges sorted descending, padded to             | ranges in [0, 1], pad -1, |
    |             | ``max_neighbors``, then count / (n - 1)         | count in [0, 1]           |
    | "histogram" | ``bins`` counts per range bin / (n - 1), then   | all in [0, 1]             |
    |             | count / (n - 1) and d_max / V                   |                           |

    With ``history = k > 0`` the observation is the current frame, the last ``k`` frames and
    the agent's last ``k`` body-frame requests (each ``dim`` numbers in ``[-1, 1]``).

    ## Rewards
    The same for every agent unless stated; each is a change over one round, so an episode's
    return is the final minus the initial value of the quantity:

    - ``"diameter"`` (default): change of the normalised diameter (largest pairwise range / V).
    - ``"tree_stretch"``: change of the mean length, in V, of the edges of the spanning tree of
      the initial graph (BFS from agent 0, ``swarm_env.metrics.spanning_tree``).
    - ``"local"`` (per agent): change of the agent's mean range, in V, to the neighbours visible
      at the time (the neighbour set itself may grow between the two rounds).

    ## Starting State
    Positions from ``topology`` (``swarm_env.topologies``), drawn with ``self.np_random``, or
    ``reset(options={"positions": array (n_agents, dim)})`` in world units (validated: finite,
    connected). Other option keys are ignored.

    ## Episode End
    - Termination: every agent together, when the configuration is absorbing (every agent
      locked, per the tolerance band): nothing can move any more.
    - Truncation: every agent together after ``max_cycles`` rounds.

    Agents are never removed mid-episode; at the end ``agents`` becomes empty (PettingZoo's
    convention) and ``step`` raises RuntimeError until ``reset``.

    ## Infos
    Per agent: ``certified_radius`` (its radius for the next round, in V, 0 if locked),
    ``farthest_range`` (``d_max / V``), ``n_neighbors`` (int), ``locked`` (bool). Swarm-wide,
    repeated in every agent's dict: ``diameter`` (normalised), ``edges_lost`` (since reset, always
    0), ``edges_gained`` (since reset), ``connected`` (bool).

    ## State
    ``state()``: float32 ``(n_agents * dim,)``, the positions relative to the centroid in units
    of V, flattened (``reshape(n_agents, dim)``: row ``i`` is ``agent_i``). Privileged (not
    range-only): for centralised critics only. Bounded by ``n_agents - 1`` in absolute value
    because the graph stays connected.

    ## Arguments
    - ``n_agents`` (10): number of agents, >= 2.
    - ``visibility`` (1.0): the visibility radius V, world units, > 0.
    - ``dim`` (2): 2 or 3.
    - ``topology`` ("sparse"): a name of ``swarm_env.topologies.TOPOLOGIES`` (``"complete"``,
      ``"path"``, ``"sparse"``, ``"medium"``, ``"dense"``), a ``Topology``, or ``"mixed"`` (one
      of the named classes possible for ``n_agents``, drawn uniformly per episode).
    - ``max_cycles`` (200): rounds before truncation, >= 1.
    - ``obs_mode`` ("sorted"): ``"sorted"`` or ``"histogram"``.
    - ``max_neighbors`` (None = n_agents - 1): range slots of ``"sorted"``, in [1, n_agents - 1].
    - ``bins`` (16): range bins of ``"histogram"``, >= 1.
    - ``history`` (0): frames and own requests remembered, >= 0.
    - ``action_type`` ("vector"): ``"vector"``, ``"angle"`` or ``"discrete"``.
    - ``n_directions`` (8): headings of ``"discrete"``, >= 1.
    - ``compass`` (False): True puts every body frame on the world frame.
    - ``reward`` ("diameter"): ``"diameter"``, ``"tree_stretch"`` or ``"local"``.
    - ``band_margin`` (1e-10), ``band_lock`` (1e-9): the tolerance band, units of V
      (``swarm_env.band.ToleranceBand``).
    - ``render_mode`` (None): None, ``"human"`` or ``"rgb_array"``.
    - ``render_disks`` (True): draw the certified disks.
    - ``render_size`` (512): frame side in pixels, >= 64.
    """

    metadata = {
        "name": "range_only_dispersion_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 15,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        *,
        n_agents: int = 10,
        visibility: float = 1.0,
        dim: int = 2,
        topology: str | Topology = "sparse",
        max_cycles: int = 200,
        obs_mode: str = "sorted",
        max_neighbors: int | None = None,
        bins: int = 16,
        history: int = 0,
        action_type: str = "vector",
        n_directions: int = 8,
        compass: bool = False,
        reward: str = "diameter",
        band_margin: float = DEFAULT_BAND.margin,
        band_lock: float = DEFAULT_BAND.lock,
        render_mode: str | None = None,
        render_disks: bool = True,
        render_size: int = 512,
    ):
        self.n_agents = _integer("n_agents", n_agents, 2)
        self.visibility = core.validate_visibility(visibility)
        if dim not in (2, 3) or isinstance(dim, bool):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        self.dim = int(dim)
        if topology == "mixed":
            self._topologies = []
            for candidate in TOPOLOGIES.values():
                try:
                    candidate.check(self.n_agents)
                except ValueError:
                    continue
                self._topologies.append(candidate)
        else:
            if not isinstance(topology, (str, Topology)):
                raise ValueError(
                    f"topology must be one of {', '.join(TOPOLOGIES)}, 'mixed' or a Topology; "
                    f"got {topology!r}"
                )
            try:
                chosen = get_topology(topology)
            except ValueError as err:
                raise ValueError(f"topology: {err} or 'mixed'") from None
            chosen.check(self.n_agents)
            self._topologies = [chosen]
        self.topology = topology
        self.max_cycles = _integer("max_cycles", max_cycles, 1)
        self.obs_mode = _choice("obs_mode", obs_mode, OBS_MODES)
        if max_neighbors is None:
            max_neighbors = self.n_agents - 1
        self.max_neighbors = _integer("max_neighbors", max_neighbors, 1, self.n_agents - 1)
        self.bins = _integer("bins", bins, 1)
        self.history = _integer("history", history, 0)
        self.action_type = _choice("action_type", action_type, ACTION_TYPES)
        if self.action_type == "angle" and self.dim != 2:
            raise ValueError("action_type 'angle' needs dim = 2; use 'vector' or 'discrete'")
        self.n_directions = _integer("n_directions", n_directions, 1)
        self.compass = _flag("compass", compass)
        self.reward = _choice("reward", reward, REWARDS)
        try:
            self.band = ToleranceBand(margin=band_margin, lock=band_lock)
        except ValueError as err:
            raise ValueError(f"band_margin / band_lock: {err}") from None
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None, 'human' or 'rgb_array'; got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.render_disks = _flag("render_disks", render_disks)
        self.render_size = _integer("render_size", render_size, 64)

        self.possible_agents = [f"agent_{i}" for i in range(self.n_agents)]
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._decoder = ActionDecoder(self.action_type, self.dim, self.n_directions)
        self._encoder = RangeEncoder(
            self.obs_mode,
            self.n_agents,
            self.dim,
            self.visibility,
            self.max_neighbors,
            self.bins,
            self.history,
        )
        self.observation_spaces = {a: self._encoder.space() for a in self.possible_agents}
        self.action_spaces = {a: self._decoder.space() for a in self.possible_agents}
        bound = float(self.n_agents - 1)
        self.state_space = spaces.Box(-bound, bound, (self.n_agents * self.dim,), np.float32)
        self._boundary_range = self.band.boundary_range(self.visibility)
        self._positions: np.ndarray | None = None
        self._frames: np.ndarray | None = None
        self._window = None
        self.np_random, self.np_random_seed = seeding.np_random(None)

    # -- spaces ---------------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    # -- privileged views -----------------------------------------------------------------

    @property
    def positions(self) -> np.ndarray:
        """A copy of the positions ``(n_agents, dim)``, float64 world units (privileged)."""
        self._require_reset()
        return self._positions[0].copy()

    @property
    def body_frames(self) -> np.ndarray:
        """A copy of the rotations ``(n_agents, dim, dim)`` from body to world axes."""
        self._require_reset()
        if self._frames is None:
            return np.broadcast_to(np.eye(self.dim), (self.n_agents, self.dim, self.dim)).copy()
        return self._frames.copy()

    def state(self) -> np.ndarray:
        """Positions relative to the centroid, units of V, float32, flat ``(n_agents * dim,)``.

        ``state().reshape(n_agents, dim)[i]`` is ``agent_i``. Privileged: agents sense only
        ranges; use the state for centralised critics.
        """
        self._require_reset()
        pos = self._positions[0]
        return ((pos - pos.mean(axis=0)) / self.visibility).astype(np.float32).ravel()

    def _require_reset(self) -> None:
        if self._positions is None:
            raise RuntimeError("call reset() first")

    # -- episode --------------------------------------------------------------------------

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        if seed is not None and (
            not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0
        ):
            raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}")
        given = None
        if options is not None:
            if not isinstance(options, dict):
                raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
            if options.get("positions") is not None:
                given = self._check_positions(options["positions"])
        if seed is not None:
            self.np_random, self.np_random_seed = seeding.np_random(int(seed))
        if given is None:
            rng = self.np_random
            topology = self._topologies[0]
            if len(self._topologies) > 1:  # "mixed": a class per episode
                topology = self._topologies[int(rng.integers(len(self._topologies)))]
            given = topology.sample(rng, 1, self.n_agents, self.dim, self.visibility)
        self._frames = (
            None if self.compass else draw_body_frames(self.np_random, self.n_agents, self.dim)
        )
        self._positions = given
        self._cycle = 0
        self._edges_lost = 0
        self._edges_gained = 0
        self._connected = bool(metrics.n_components(given, self.visibility)[0] == 1)
        if self.reward == "tree_stretch":
            self._tree = metrics.spanning_tree(given, self.visibility)
        self.agents = self.possible_agents[:]
        view = core.range_view(given, self.visibility, self.band)
        counts = view.n_neighbors[0]
        self._measure = self._reward_measure(view, counts)
        obs = self._encoder.reset(self._encoder.frame(view))[0]
        infos = self._infos(view, counts)
        if self.render_mode == "human":
            self.render()
        return dict(zip(self.agents, obs, strict=True)), infos

    def _check_positions(self, positions: Any) -> np.ndarray:
        pos = custom_positions(positions, self.visibility)
        if pos.shape != (1, self.n_agents, self.dim):
            raise ValueError(
                f"options['positions'] must have shape (n_agents, dim) = "
                f"({self.n_agents}, {self.dim}), got {np.shape(positions)}"
            )
        return pos

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError(
                "step() with no live agents: the episode is over (or never began); call reset()"
            )
        agents = self.agents
        body = self._decoder.requests(actions, agents, finite=False)
        world = body if self._frames is None else (self._frames @ body[:, :, None])[:, :, 0]
        try:
            result, view = core.observed_step(
                self._positions, world[None], self.visibility, self.band
            )
        except ValueError:
            # The core rejects non-finite requests before moving anything; name the agent.
            self._decoder.check_finite(body, agents)
            raise
        self._positions = result.positions
        self._cycle += 1
        lost = int(result.edges_lost[0])
        self._edges_lost += lost
        self._edges_gained += int(result.edges_gained[0])
        if lost:
            # Never happens (the core's no-loss check), but connectivity is then not implied.
            self._connected = bool(metrics.n_components(self._positions, self.visibility)[0] == 1)
        # Without a lost edge E(t) is a subset of E(t+1): connectivity carries over.

        counts = view.n_neighbors[0]
        measure = self._reward_measure(view, counts)
        change = measure - self._measure
        self._measure = measure
        if self.reward == "local":
            rewards = dict(zip(agents, change.tolist(), strict=True))
        else:
            rewards = dict.fromkeys(agents, float(change))
        obs = self._encoder.push(self._encoder.frame(view), body[None])[0]
        terminated = bool(result.absorbing[0])
        truncated = self._cycle >= self.max_cycles
        observations = dict(zip(agents, obs, strict=True))
        terminations = dict.fromkeys(agents, terminated)
        truncations = dict.fromkeys(agents, truncated)
        infos = self._infos(view, counts)
        if terminated or truncated:
            self.agents = []
        if self.render_mode == "human":
            self.render()
        return observations, rewards, terminations, truncations, infos

    def _reward_measure(self, view: core.RangeView, counts: np.ndarray):
        # The diameter in every mode: it is in the infos.
        self._diameter = float(view.ranges.max()) / self.visibility
        if self.reward == "diameter":
            return self._diameter
        if self.reward == "tree_stretch":
            lengths = metrics.tree_lengths(self._positions, self._tree)
            return float(lengths.mean()) / self.visibility
        total = (view.ranges[0] * view.visible[0]).sum(axis=1)
        return total / np.maximum(counts, 1) / self.visibility

    def _infos(self, view: core.RangeView, counts: np.ndarray) -> dict[str, dict[str, Any]]:
        far = view.farthest[0]
        locked = (far >= self._boundary_range).tolist()
        radius = view.radius[0]
        if self.visibility != 1.0:  # dividing by 1.0 is exact: skip it
            radius = radius / self.visibility
            far = far / self.visibility
        swarm = {
            "diameter": self._diameter,
            "edges_lost": self._edges_lost,
            "edges_gained": self._edges_gained,
            "connected": self._connected,
        }
        return {
            agent: dict(swarm, certified_radius=r, farthest_range=f, n_neighbors=k, locked=lk)
            for agent, r, f, k, lk in zip(
                self.agents, radius.tolist(), far.tolist(), counts.tolist(), locked, strict=True
            )
        }

    # -- rendering ------------------------------------------------------------------------

    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            logger.warn(
                "render() without a render_mode; construct with render_mode='rgb_array' or 'human'"
            )
            return None
        self._require_reset()
        from swarm_env.rendering import SwarmWindow, draw_swarm

        frame = draw_swarm(
            self._positions[0], self.visibility, self.band, self.render_size, self.render_disks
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


raw_env = RangeOnlyDispersion


def parallel_env(**kwargs: Any) -> RangeOnlyDispersion:
    """The environment with the Parallel API; see ``RangeOnlyDispersion`` for the arguments."""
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
            self.env._decoder.requests({agent: action}, [agent])
        super().step(action)


def env(**kwargs: Any) -> OrderEnforcingWrapper:
    """The environment with the AEC API (PettingZoo's ``parallel_to_aec``, order enforced)."""
    return OrderEnforcingWrapper(_CheckedAEC(RangeOnlyDispersion(**kwargs)))


def _register() -> None:
    """Register both APIs with PettingZoo's registry, where the installed PettingZoo has one."""
    try:
        from pettingzoo.env_registry import registration
    except ImportError:  # PettingZoo < 1.25 has no registry
        return
    for kind, entry in (("parallel", "parallel_env"), ("aec", "env")):
        registry = registration.aec_registry if kind == "aec" else registration.parallel_registry
        if ENV_ID.replace("_v0", "-v0") not in registry:
            registration.register(kind, ENV_ID, entry_point=f"swarm_env.dispersion:{entry}")


_register()
