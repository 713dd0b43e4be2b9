"""The Stable-Baselines3 vector environment: ``B`` swarms of ``n`` agents as ``B * n`` slots.

====================  ====================================================================
Import                ``from swarm_env.envs.sb3 import SwarmVecEnv`` (imports SB3: ``train``
                      extra)
Without SB3           ``swarm_env.envs.batch.SwarmBatch``: the same batch in plain numpy
Slots                 ``num_envs = num_swarms * n_agents``; slot ``b * n + i`` is agent ``i``
                      of swarm ``b`` (parameter sharing: one policy acts for every agent)
Options               every keyword of ``swarm_env.parallel_env`` (render: ``rgb_array``
                      only)
Observation, action   one agent's spaces of the PettingZoo environment, the same encodings
Auto-reset            per swarm: all ``n`` slots of a swarm are done together
====================  ====================================================================

The PettingZoo environment is the engine (``swarm_env.engine``) with one swarm; here the same
engine steps all ``B`` swarms at once, so the rules (start, actions, the shielded step,
observations, rewards, episode end, infos) are the same code, and both take exactly the same
options (``swarm_env.options.EnvOptions``) with the same errors.

Same seed, same actions, same episode: swarm ``b`` seeded with ``s`` (``seed(s)`` gives swarm
``b`` the seed ``s + b``) replays ``parallel_env(**options).reset(seed=s + b)`` step for step,
bit for bit: observations, rewards, terminations, truncations and infos
(``tests/swarm_env/envs/test_vec_env.py``).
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
``reset_swarms``). ``env_is_wrapped(Monitor)`` is True for every slot: the vector env writes
Monitor's ``episode`` infos itself, so SB3's ``evaluate_policy`` reads the returns from them and
does not warn about a missing Monitor; it is False for any other wrapper class. (A ``VecMonitor``
on top is not needed: SB3 warns that it would overwrite the Monitor statistics.)

Rendering: ``SwarmVecEnv(render_mode="rgb_array", render_size=..., render_disks=...)`` (the
PettingZoo environment's render options; ``"human"`` is refused: watch one swarm in
``parallel_env(render_mode="human")``). ``get_images()`` returns one frame per swarm
(``num_swarms`` frames, not ``num_envs``: the ``n`` slots of a swarm share one picture), each
the PettingZoo environment's ``render()`` of the same positions; ``render()`` tiles them (SB3's
``tile_images``) into one frame, which is what SB3's ``VecVideoRecorder`` records (at
``metadata["render_fps"]``, 15). The tiled frame is ``ceil(sqrt(B)) * render_size`` pixels high
(and at most as wide): keep ``render_size`` small for many swarms.

Evaluating: SB3's ``evaluate_policy`` and ``EvalCallback`` count every slot as an episode (a
swarm of 10 under a team reward gives 10 identical "episodes"). ``evaluate_swarms`` counts
swarms: one episode per swarm episode, its return the mean of its agents' returns (for a team
reward that is the team return: every agent gets the same); ``SwarmEvalCallback`` is
``EvalCallback`` with ``evaluate_swarms`` in place of ``evaluate_policy``.

``SwarmVecEnv`` is a plain ``VecEnv`` subclass over a ``swarm_env.envs.batch.SwarmBatch``; it adds
only SB3's conventions. This module imports Stable-Baselines3; ``import swarm_env`` does not.
"""

from __future__ import annotations

import inspect
import time
import warnings
from typing import Any

import numpy as np
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv

from swarm_env.envs.batch import SWARM_FIELDS, SwarmBatch
from swarm_env.options import EnvOptions

__all__ = ["SwarmVecEnv", "make_vec_env"]

OPTIONS = frozenset(EnvOptions.keywords())
"""The option names: ``get_attr`` reads them from the options, ``set_attr`` refuses them (but
``max_cycles``)."""


class SwarmVecEnv(VecEnv):
    """SB3 ``VecEnv``: ``num_swarms`` swarms x ``n_agents`` slots; slot ``b * n + i`` is agent
    ``i`` of swarm ``b`` (one policy acts for every agent).

    ``SwarmVecEnv(num_swarms=64, agent_infos=False, **parallel_env_options)``; with
    ``agent_infos=True`` every step's infos are the PettingZoo environment's per-agent dicts
    (slower: ``B * n`` dicts a step). The render options (``render_mode`` None or
    ``"rgb_array"``, ``render_size``, ``render_disks``) are the PettingZoo environment's.
    """

    metadata: dict[str, Any]  # VecEnv's holds render modes only; this one the frame rate too

    def __init__(self, num_swarms: int = 64, agent_infos: bool = False, **env_kwargs: Any):
        self.batch = SwarmBatch(num_swarms, **env_kwargs)
        self.agent_infos = bool(agent_infos)
        self.num_swarms = self.batch.num_swarms
        self.n_agents = self.batch.options.n_agents  # slots per swarm
        self.render_mode = self.batch.render_mode  # read by VecEnv.__init__ through get_attr
        self._slot_attrs: dict[int, dict[str, Any]] = {}
        super().__init__(
            self.num_swarms * self.n_agents, self.batch.observation_space, self.batch.action_space
        )
        # The PettingZoo environment's frame rate: what VecVideoRecorder writes videos at.
        self.metadata["render_fps"] = 15
        self._returns = np.zeros(self.num_envs)
        self._start = time.perf_counter()
        self._requests: np.ndarray | None = None  # the checked requests of the last step_async
        self._infos: list[dict] | None = None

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
        """Checks ``actions`` ``(num_envs, ...)`` now (ValueError naming the slot, or the shape
        expected), so that a refused step changes nothing."""
        self._requests = None
        self._requests = self.batch.decode(actions)

    def step_wait(self):
        batch, n = self.batch, self.n_agents
        if self._requests is None:
            raise RuntimeError("call step_async(actions) (or step) first")
        obs, rewards, terminated, truncated = batch.step_requests(self._requests)
        slot_rewards = np.repeat(rewards, n) if rewards.ndim == 1 else rewards.reshape(-1)
        self._returns += slot_rewards
        done = terminated | truncated
        if self.agent_infos:
            infos = [info for b in range(self.num_swarms) for info in batch.agent_infos(b)]
        else:
            infos = self._empty_infos()
        obs = obs.reshape(self.num_envs, -1)
        if done.any():
            ended = np.flatnonzero(done)
            elapsed = round(time.perf_counter() - self._start, 6)
            for b in ended.tolist():
                swarm = batch.swarm_info(b)
                cut = bool(truncated[b] and not terminated[b])
                length = int(batch.cycle[b])
                first = b * n
                terminal = obs[first : first + n].copy()
                returns = self._returns[first : first + n].tolist()
                for k in range(n):
                    # A new dict (the kept empty one stays empty): the ended slot's infos.
                    infos[first + k] = {
                        **infos[first + k],
                        **swarm,
                        "terminal_observation": terminal[k],
                        "TimeLimit.truncated": cut,
                        "episode": {"r": returns[k], "l": length, "t": elapsed},
                    }
                self._returns[first : first + n] = 0.0
            obs = batch.reset_swarms(ended).reshape(self.num_envs, -1)
            self.reset_infos = self._reset_infos(ended)
        return obs, slot_rewards.astype(np.float32), np.repeat(done, n), infos

    def _empty_infos(self) -> list[dict]:
        """A new list of ``num_envs`` empty dicts. Building 10,000 dicts a step costs about as
        much as the sorted observations, so the empty ones are kept from step to step (an ended
        slot gets a new dict of its own); one that a callback wrote into is replaced by a new
        one, so a step's infos never show another step's keys."""
        infos = self._infos
        if infos is None or len(infos) != self.num_envs:
            infos = self._infos = [{} for _ in range(self.num_envs)]
        if any(infos):  # a C-level scan: someone wrote into one
            for slot, info in enumerate(infos):
                if info:
                    infos[slot] = {}
        return list(infos)

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        out = []
        for slot in self._get_indices(indices):
            own = self._slot_attrs.get(slot, {})
            if attr_name in own:
                out.append(own[attr_name])
            elif attr_name in SWARM_FIELDS:
                value = getattr(self.batch, attr_name)[slot // self.n_agents]
                out.append(value.copy() if isinstance(value, np.ndarray) else value.item())
            elif attr_name in ("render_mode", "num_swarms", "agent_infos", "metadata"):
                out.append(getattr(self, attr_name, None))
            elif attr_name in OPTIONS:
                out.append(getattr(self.batch.options, attr_name))
            else:
                out.append(getattr(self.batch, attr_name))  # AttributeError if unknown
        return out

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        slots = list(self._get_indices(indices))
        if attr_name == "max_cycles":
            if len(set(slots)) != self.num_envs:
                raise ValueError("max_cycles is shared by every slot: set it with indices=None")
            self.batch.max_cycles = value  # the engine's options, validated
            return
        if attr_name in OPTIONS or hasattr(self.batch, attr_name) or attr_name in SWARM_FIELDS:
            raise ValueError(
                f"{attr_name} is fixed when the vector environment is built; make a new one"
            )
        for slot in slots:
            self._slot_attrs.setdefault(slot, {})[attr_name] = value

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        method = getattr(self.batch, method_name)
        per_swarm = "swarm" in inspect.signature(method).parameters
        out = []
        for slot in self._get_indices(indices):
            kwargs = (
                dict(method_kwargs, swarm=slot // self.n_agents) if per_swarm else method_kwargs
            )
            out.append(method(*method_args, **kwargs))
        return out

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        """True where a ``Monitor`` would be an instance of ``wrapper_class``: every slot
        behaves as if wrapped in SB3's ``Monitor`` (it writes the ``episode`` infos itself)."""
        wrapped = isinstance(wrapper_class, type) and issubclass(Monitor, wrapper_class)
        return [wrapped] * len(list(self._get_indices(indices)))

    @property
    def swarm_starts(self) -> np.ndarray:
        """``(num_envs,)`` bool: True at the first slot of each swarm (one per swarm episode)."""
        return np.arange(self.num_envs) % self.n_agents == 0

    def get_images(self) -> list[np.ndarray | None]:
        """One ``(render_size, render_size, 3)`` uint8 frame per swarm (not per slot), as the
        PettingZoo environment draws it; ``render_mode`` other than ``"rgb_array"``: a warning
        and ``None`` per swarm (as ``DummyVecEnv``)."""
        if self.render_mode != "rgb_array":
            warnings.warn(
                f"The render mode is {self.render_mode}, but get_images() needs "
                "SwarmVecEnv(render_mode='rgb_array')",
                stacklevel=2,
            )
            return [None] * self.num_swarms
        return [self.batch.render(b) for b in range(self.num_swarms)]


def make_vec_env(num_swarms: int = 64, agent_infos: bool = False, **env_kwargs: Any):
    """``num_swarms`` swarms of the environment as one Stable-Baselines3 ``VecEnv`` of
    ``num_swarms * n_agents`` slots (slot ``b * n + i`` is agent ``i`` of swarm ``b``), stepped
    together by the batched engine.

    Args:
        num_swarms: the swarms stepped together, >= 1.
        agent_infos: True for the PettingZoo environment's per-agent info dicts at every step
            (``B * n`` dicts a step: slower); False for the episode-end infos only.
        **env_kwargs: the options of ``swarm_env.parallel_env`` (``render_mode`` None or
            ``"rgb_array"``).

    Returns:
        A ``SwarmVecEnv``; ``seed(s)`` gives swarm ``b`` the seed ``s + b``.

    Raises:
        ValueError: ``num_swarms`` below 1, a bad option (as ``parallel_env``), or a batch
            larger than the memory allows (the message gives the size it would take).
        TypeError: a keyword that is not an option.
    """
    return SwarmVecEnv(num_swarms, agent_infos=agent_infos, **env_kwargs)
