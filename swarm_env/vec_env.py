"""A Stable-Baselines3 vector environment over the batched core: B swarms of n agents.

| Import             | `from swarm_env.vec_env import SwarmVecEnv` (needs the `train` extra)  |
|--------------------|-----------------------------------------------------------------------|
| Without SB3        | `swarm_env.vec_env.SwarmBatch`: the same batch in plain numpy          |
| Slots              | `num_envs = num_swarms * n_agents`; slot `b * n + i` is agent `i` of  |
|                    | swarm `b` (parameter sharing: one policy acts for every agent)        |
| Options            | every keyword of `swarm_env.parallel_env` except the render ones      |
| Observation, action| one agent's spaces of the PettingZoo environment, the same encodings  |
| Auto-reset         | per swarm: all `n` slots of a swarm are done together                 |

The PettingZoo environment holds one swarm and steps it through the core; here one core call
steps all ``B`` swarms at once (``swarm_env.core.observed_step``), the encoders are the same
batch-first ``RangeEncoder`` and ``ActionDecoder``, and the rewards, episode end and infos are
the environment's. The options are checked by building the PettingZoo environment from them, so
both accept exactly the same arguments with the same errors.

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

Importing this module needs no torch and no Stable-Baselines3: ``SwarmVecEnv`` is built on first
access, which imports SB3's ``VecEnv`` base.
"""

from __future__ import annotations

import inspect
import time
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from swarm_env import core, metrics
from swarm_env.actions import draw_body_frames
from swarm_env.dispersion import RangeOnlyDispersion

# SwarmVecEnv is built on first access (module __getattr__, below).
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
    """``num_swarms`` independent swarms of the PettingZoo environment, stepped as one batch.

    Plain numpy, batch-first, no auto-reset (the vector env does that): ``reset_swarms``
    restarts a subset, ``step`` moves all of them. Each swarm has its own generator.

    Attributes (per swarm, batch-first): ``positions`` ``(B, n, dim)`` float64 world units,
    ``body_frames`` ``(B, n, dim, dim)`` (identity with ``compass``), ``cycle`` ``(B,)`` rounds
    since reset, ``diameter`` ``(B,)`` normalised, ``edges_lost`` / ``edges_gained`` ``(B,)``
    since reset, ``connected`` ``(B,)``; plus every option of the environment (``n_agents``,
    ``obs_mode``, ``reward``, ...) and one agent's ``observation_space`` / ``action_space``.
    """

    def __init__(self, num_swarms: int = 64, **env_kwargs: Any):
        if (
            not isinstance(num_swarms, (int, np.integer))
            or isinstance(num_swarms, bool)
            or num_swarms < 1
        ):
            raise ValueError(f"num_swarms must be an integer >= 1, got {num_swarms!r}")
        for name in _RENDER_OPTIONS:
            if name in env_kwargs:
                raise ValueError(
                    f"{name}: the vector environment does not render; use "
                    "swarm_env.parallel_env(render_mode=...) to watch a swarm"
                )
        proto = RangeOnlyDispersion(**env_kwargs)  # validates every option, names the bad one
        self.options = dict(env_kwargs)
        self.num_swarms = int(num_swarms)
        self.n_agents = proto.n_agents
        self.visibility = proto.visibility
        self.dim = proto.dim
        self.topology = proto.topology
        self._topologies = proto._topologies
        self.max_cycles = proto.max_cycles
        self.obs_mode = proto.obs_mode
        self.max_neighbors = proto.max_neighbors
        self.bins = proto.bins
        self.history = proto.history
        self.action_type = proto.action_type
        self.n_directions = proto.n_directions
        self.compass = proto.compass
        self.reward = proto.reward
        self.band = proto.band
        self.render_mode = None
        self.observation_space = proto.observation_space(proto.possible_agents[0])
        self.action_space = proto.action_space(proto.possible_agents[0])
        self._decoder = proto._decoder
        enc = proto._encoder
        self._encoder = type(enc)(
            enc.mode, enc.n, enc.dim, enc.visibility, enc.max_neighbors, enc.bins, enc.history,
            batch=self.num_swarms,
        )  # fmt: skip
        self._boundary_range = self.band.boundary_range(self.visibility)

        b, n, d = self.num_swarms, self.n_agents, self.dim
        self.rngs = [seeding.np_random(None)[0] for _ in range(b)]
        self.positions = np.zeros((b, n, d))
        self.body_frames = np.broadcast_to(np.eye(d), (b, n, d, d)).copy()
        self.cycle = np.zeros(b, dtype=np.int64)
        self.diameter = np.zeros(b)
        self.edges_lost = np.zeros(b, dtype=np.int64)
        self.edges_gained = np.zeros(b, dtype=np.int64)
        self.connected = np.ones(b, dtype=bool)
        self._measure = np.zeros((b, n) if self.reward == "local" else b)
        self._tree = np.zeros((b, n - 1, 2), dtype=np.int64)
        self._obs = np.zeros((b, n, self._encoder.size), dtype=np.float32)
        self._view: core.RangeView | None = None
        self._started = False

    # -- episode --------------------------------------------------------------------------

    def seed(self, seeds: list[int | None]) -> None:
        """Re-seed each swarm's generator (``None`` keeps it), as ``reset(seed=...)`` does."""
        for b, s in enumerate(seeds):
            if s is not None:
                if not isinstance(s, (int, np.integer)) or isinstance(s, bool) or s < 0:
                    raise ValueError(f"seed must be None or an integer >= 0, got {s!r}")
                self.rngs[b] = seeding.np_random(int(s))[0]

    def reset_swarms(self, swarm=None, positions: dict | None = None) -> np.ndarray:
        """Start new episodes of ``swarm`` (all if None; an index, indices or a bool mask).

        ``positions`` maps a swarm index to its own ``(n_agents, dim)`` start (world units,
        validated as ``reset(options={"positions": ...})``). Returns the observations of the
        whole batch ``(B, n, obs_dim)`` float32.
        """
        idx = self._indices(swarm)
        positions = positions or {}
        n, d, vis = self.n_agents, self.dim, self.visibility
        starts = np.empty((idx.size, n, d))
        for k, b in enumerate(idx):
            rng = self.rngs[b]
            if positions.get(int(b)) is not None:
                starts[k] = self._check_positions(positions[int(b)])[0]
            else:
                topology = self._topologies[0]
                if len(self._topologies) > 1:  # "mixed": a class per episode
                    topology = self._topologies[int(rng.integers(len(self._topologies)))]
                starts[k] = topology.sample(rng, 1, n, d, vis)[0]
            if not self.compass:
                self.body_frames[b] = draw_body_frames(rng, n, d)
        self.positions[idx] = starts
        self.cycle[idx] = 0
        self.edges_lost[idx] = 0
        self.edges_gained[idx] = 0
        self.connected[idx] = metrics.n_components(starts, vis) == 1
        if self.reward == "tree_stretch":
            self._tree[idx] = metrics.spanning_tree(starts, vis)
        view = core.range_view(starts, vis, self.band)
        self._measure[idx] = self._reward_measure(view, starts, idx)
        self._obs = self._encoder.reset(self._encoder.frame(view), idx)
        self._started = True
        self._view = self._merge_view(view, idx)
        return self._obs

    def _indices(self, swarm) -> np.ndarray:
        if swarm is None:
            return np.arange(self.num_swarms)
        arr = np.asarray(swarm)
        if arr.dtype == bool:
            return np.flatnonzero(arr)
        return np.atleast_1d(arr).astype(np.int64)

    def _check_positions(self, value: Any) -> np.ndarray:
        # The environment's own check: finite, the right shape, connected.
        return RangeOnlyDispersion._check_positions(self, value)

    def step(self, actions: np.ndarray):
        """Move every swarm one round; ``actions`` ``(B * n, ...)`` one row per slot.

        Returns ``(obs (B, n, obs_dim) float32, rewards (B,) or (B, n) float64, terminated (B,),
        truncated (B,))``; the range view of the new positions is kept for the infos.
        """
        if not self._started:
            raise RuntimeError("call reset_swarms() (or the vector env's reset()) first")
        b, n, d = self.num_swarms, self.n_agents, self.dim
        body = self._decoder.batch_requests(
            actions, names=lambda row: f"slot {row} (swarm {row // n}, agent_{row % n})"
        ).reshape(b, n, d)
        world = body if self.compass else (self.body_frames @ body[..., None])[..., 0]
        result, view = core.observed_step(self.positions, world, self.visibility, self.band)
        self.positions = result.positions
        self.cycle += 1
        self.edges_lost += result.edges_lost
        self.edges_gained += result.edges_gained
        if result.edges_lost.any():
            # Never happens (the core's no-loss check), but connectivity is then not implied.
            broke = result.edges_lost > 0
            self.connected[broke] = (
                metrics.n_components(self.positions[broke], self.visibility) == 1
            )
        measure = self._reward_measure(view, self.positions, slice(None))
        rewards = measure - self._measure
        self._measure = measure
        self._obs = self._encoder.push(self._encoder.frame(view), body)
        self._view = view
        return self._obs, rewards, result.absorbing.copy(), self.cycle >= self.max_cycles

    def _reward_measure(self, view: core.RangeView, positions: np.ndarray, idx) -> np.ndarray:
        # The environment's ``_reward_measure``, one value per swarm (per agent for "local").
        diameter = view.ranges.max(axis=(1, 2)) / self.visibility
        self.diameter[idx] = diameter
        if self.reward == "diameter":
            return diameter
        if self.reward == "tree_stretch":
            return metrics.tree_lengths(positions, self._tree[idx]).mean(axis=1) / self.visibility
        total = (view.ranges * view.visible).sum(axis=2)
        return total / np.maximum(view.n_neighbors, 1) / self.visibility

    def _merge_view(self, view: core.RangeView, idx: np.ndarray) -> core.RangeView:
        if self._view is None or idx.size == self.num_swarms:
            return view
        fields = {}
        for name in ("ranges", "visible", "n_neighbors", "farthest", "radius"):
            merged = getattr(self._view, name).copy()
            merged[idx] = getattr(view, name)
            fields[name] = merged
        return core.RangeView(**fields)

    # -- views ----------------------------------------------------------------------------

    def agent_infos(self, swarm: int) -> list[dict[str, Any]]:
        """The PettingZoo environment's info dicts of one swarm's agents, in agent order."""
        view = self._view
        far = view.farthest[swarm]
        locked = (far >= self._boundary_range).tolist()
        radius = view.radius[swarm]
        if self.visibility != 1.0:  # dividing by 1.0 is exact: skip it (as the environment)
            radius = radius / self.visibility
            far = far / self.visibility
        shared = self.swarm_info(swarm)
        return [
            dict(shared, certified_radius=r, farthest_range=f, n_neighbors=k, locked=lk)
            for r, f, k, lk in zip(
                radius.tolist(), far.tolist(), view.n_neighbors[swarm].tolist(), locked,
                strict=True,
            )
        ]  # fmt: skip

    def swarm_info(self, swarm: int) -> dict[str, Any]:
        """``diameter``, ``edges_lost``, ``edges_gained`` and ``connected`` of one swarm."""
        return {
            "diameter": float(self.diameter[swarm]),
            "edges_lost": int(self.edges_lost[swarm]),
            "edges_gained": int(self.edges_gained[swarm]),
            "connected": bool(self.connected[swarm]),
        }

    def state(self, swarm: int | None = None) -> np.ndarray:
        """Positions relative to each centroid in units of V, float32 ``(B, n * dim)``, or one
        swarm's ``(n * dim,)`` as ``parallel_env().state()`` (privileged)."""
        pos = self.positions if swarm is None else self.positions[swarm : swarm + 1]
        rel = (pos - pos.mean(axis=1, keepdims=True)) / self.visibility
        out = rel.astype(np.float32).reshape(pos.shape[0], -1)
        return out if swarm is None else out[0]


class _VecEnvBody:
    """The ``SwarmVecEnv`` methods; the class is completed with SB3's ``VecEnv`` base on demand."""

    def __init__(self, num_swarms: int = 64, agent_infos: bool = False, **env_kwargs: Any):
        self.batch = SwarmBatch(num_swarms, **env_kwargs)
        self.agent_infos = bool(agent_infos)
        self.num_swarms = self.batch.num_swarms
        self.n_agents = self.batch.n_agents
        self._slot_attrs: dict[int, dict[str, Any]] = {}
        super().__init__(
            self.num_swarms * self.n_agents, self.batch.observation_space, self.batch.action_space
        )
        n = self.num_envs
        self._returns = np.zeros(n)
        self._start = time.perf_counter()
        self._actions = None

    # -- the VecEnv API -------------------------------------------------------------------

    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seeds for the next ``reset()``: swarm ``b`` gets ``seed + b`` (a random base if None).

        Returns the seed of each slot (its swarm's).
        """
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        n = self.n_agents
        self._seeds = [seed + slot // n for slot in range(self.num_envs)]
        return list(self._seeds)

    def reset(self) -> np.ndarray:
        n = self.n_agents
        self.batch.seed([self._seeds[b * n] for b in range(self.num_swarms)])
        positions = {}
        for b in range(self.num_swarms):
            opts = self._options[b * n] or {}
            if opts.get("positions") is not None:
                positions[b] = opts["positions"]
        obs = self.batch.reset_swarms(None, positions)
        self._returns[:] = 0.0
        self.reset_infos = self._reset_infos(np.arange(self.num_swarms))
        self._reset_seeds()
        self._reset_options()
        return obs.reshape(self.num_envs, -1)

    def _reset_infos(self, swarms: np.ndarray) -> list[dict[str, Any]]:
        infos = self.reset_infos if len(self.reset_infos) == self.num_envs else []
        infos = infos or [{} for _ in range(self.num_envs)]
        n = self.n_agents
        for b in swarms:
            for i, info in enumerate(self.batch.agent_infos(int(b))):
                infos[b * n + i] = info
        return infos

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        batch, n = self.batch, self.n_agents
        obs, rewards, terminated, truncated = batch.step(self._actions)
        slot_rewards = np.repeat(rewards, n) if rewards.ndim == 1 else rewards.reshape(-1)
        self._returns += slot_rewards
        done = terminated | truncated
        if self.agent_infos:
            infos = [info for b in range(self.num_swarms) for info in batch.agent_infos(b)]
        else:
            infos = [{} for _ in range(self.num_envs)]
        obs = obs.reshape(self.num_envs, -1)
        if done.any():
            ended = np.flatnonzero(done)
            elapsed = round(time.perf_counter() - self._start, 6)
            for b in ended:
                swarm = batch.swarm_info(int(b))
                cut = bool(truncated[b] and not terminated[b])
                length = int(batch.cycle[b])
                for slot in range(b * n, (b + 1) * n):
                    info = infos[slot]
                    info.update(swarm)
                    info["terminal_observation"] = obs[slot].copy()
                    info["TimeLimit.truncated"] = cut
                    info["episode"] = {"r": float(self._returns[slot]), "l": length, "t": elapsed}
                self._returns[b * n : (b + 1) * n] = 0.0
            obs = batch.reset_swarms(ended).reshape(self.num_envs, -1)
            self.reset_infos = self._reset_infos(ended)
        dones = np.repeat(done, n)
        return obs, slot_rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        pass

    def _slots(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        out = []
        for slot in self._slots(indices):
            own = self._slot_attrs.get(slot, {})
            if attr_name in own:
                out.append(own[attr_name])
            elif attr_name in SWARM_FIELDS:
                value = getattr(self.batch, attr_name)[slot // self.n_agents]
                out.append(value.copy() if isinstance(value, np.ndarray) else value.item())
            elif attr_name in ("render_mode", "num_swarms", "agent_infos"):
                out.append(getattr(self, attr_name, None))
            else:
                out.append(getattr(self.batch, attr_name))  # AttributeError if unknown
        return out

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        slots = self._slots(indices)
        if attr_name == "max_cycles":
            if len(set(slots)) != self.num_envs:
                raise ValueError("max_cycles is shared by every slot: set it with indices=None")
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"max_cycles must be an integer >= 1, got {value!r}")
            self.batch.max_cycles = int(value)
            return
        if hasattr(self.batch, attr_name) or attr_name in SWARM_FIELDS:
            raise ValueError(
                f"{attr_name} is fixed when the vector environment is built; make a new one"
            )
        for slot in slots:
            self._slot_attrs.setdefault(slot, {})[attr_name] = value

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        method = getattr(self.batch, method_name)
        per_swarm = "swarm" in inspect.signature(method).parameters
        out = []
        for slot in self._slots(indices):
            kwargs = (
                dict(method_kwargs, swarm=slot // self.n_agents) if per_swarm else method_kwargs
            )
            out.append(method(*method_args, **kwargs))
        return out

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._slots(indices))

    def get_images(self):
        raise NotImplementedError(
            "the vector environment does not render; use swarm_env.parallel_env(render_mode=...)"
        )


_CLASS = None


def _vec_env_class():
    global _CLASS
    if _CLASS is None:
        from stable_baselines3.common.vec_env import VecEnv

        _CLASS = type(
            "SwarmVecEnv",
            (_VecEnvBody, VecEnv),
            {
                "__module__": __name__,
                "__qualname__": "SwarmVecEnv",
                "__doc__": "SB3 ``VecEnv``: ``num_swarms`` swarms x ``n_agents`` slots; "
                "see the module docstring.\n\n"
                "``SwarmVecEnv(num_swarms=64, agent_infos=False, **parallel_env_options)``",
            },
        )
    return _CLASS


def __getattr__(name: str):
    if name == "SwarmVecEnv":  # built on first access: imports stable_baselines3
        return _vec_env_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def make_vec_env(num_swarms: int = 64, agent_infos: bool = False, **env_kwargs: Any):
    """``SwarmVecEnv(num_swarms, agent_infos, **env_kwargs)``: B swarms as ``B * n`` SB3 slots."""
    return _vec_env_class()(num_swarms, agent_infos=agent_infos, **env_kwargs)
