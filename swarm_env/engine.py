"""The engine: the rules of an episode, once, for a batch of ``B`` swarms.

Every adapter runs these rules and adds only its API's conventions: the PettingZoo environment
(``swarm_env.envs.pettingzoo``) is a batch of one seen through dicts, the SB3 vector environment
(``swarm_env.envs.sb3``) a batch of ``B`` seen as ``B * n`` slots, and the experiments
(``baselines.experiments.study``) advance the model with their own requests. The state is one
explicit dataclass, ``SwarmState``; the rules are an ``Engine`` built from ``EnvOptions``:

===============================  ==============================================================
``Engine.new_state(B)``          a state of ``B`` swarms (memory checked before allocating)
``Engine.reset(state, swarms)``  new episodes for some swarms: the start drawn from the topology
                                 with the swarm's own generator (or given positions), body
                                 frames, counters, the reward's own state, the first observations
``Engine.step(state, actions)``  one round: decode the actions (``Engine.decode``: checked,
                                 before any change), rotate them into the world, the model's
                                 round (``advance``), encode, reward, episode end
``Engine.advance(state, req)``   the model's round alone: the shielded core step on world-frame
                                 requests, edge counters, connectivity, absorption
``Engine.agent_infos`` ...       the infos and the privileged ``global_state``
===============================  ==============================================================

Arrays in the state are updated in place (a round allocates almost nothing); ``state.copy()``
takes a snapshot. Every array is batch-first; positions are float64 world units, observations
float32 in units of V.

Order of random draws (what makes swarm ``b`` seeded with ``s`` replay a PettingZoo environment
reset with seed ``s``): at reset, from the swarm's generator, the class of a ``"mixed"`` start,
then the start, then the body frames. Actions carry all the randomness of a round.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

from swarm_env import checks, memory
from swarm_env.options import EnvOptions
from swarm_env.sim import kernels, metrics
from swarm_env.sim.backend import choose_backend
from swarm_env.sim.core import (
    RangeView,
    SparseView,
    StepResult,
    check_coordinates,
    check_requests,
    coordinate_limit,
)
from swarm_env.task.actions import draw_body_frames, shorten_huge, to_world
from swarm_env.task.component import Context
from swarm_env.task.observations import History, observation_bounds
from swarm_env.task.topologies import custom_positions

__all__ = ["Engine", "SwarmState", "Transition"]


@dataclass
class SwarmState:
    """The state of ``B`` swarms of ``n`` agents, batch-first.

    Attributes:
        positions: ``(B, n, dim)`` float64, world units.
        frames: ``(B, n, dim, dim)`` rotations from each agent's body axes to the world's
            (the identity with ``compass``).
        cycle: ``(B,)`` rounds since the swarm's reset.
        edges: ``(B,)`` visibility edges now (true positions).
        edges_lost, edges_gained, reverted: ``(B,)`` since reset (``reverted``: moves the exact
            no-loss check shortened).
        agent_losses: ``(B, n)`` the edges each agent lost in the last round (kept only where
            edges can be lost: with range noise or without the shield).
        connected: ``(B,)`` the visibility graph is connected.
        degrees: ``(B, n)`` each agent's visibility edges now (true positions; kept only where
            edges can be lost).
        start_edges: the edges at the episode's start, ``(B,)`` of the swarm or ``(B, n)`` of
            each agent for a per-agent reward; ``missing``: how many of them were missing at
            the last round (``penalty="net_losses"`` charges its growth).
        absorbing: ``(B,)`` every agent is locked (or, below the band's floors, settled): the
            configuration cannot change.
        diameter: ``(B,)`` largest pairwise range over V.
        measure: ``(B,)`` or ``(B, n)`` the reward's quantity at the last round.
        reward_state: what the reward keeps of each episode (``Reward.new_state``; the
            ``tree_stretch`` reward's spanning trees of the starts), or None.
        view: the range view of the current positions: what the agents sense (with range noise,
            each visible ``ranges[b, i, j]`` is ``i``'s measurement of ``j``, and ``farthest``
            and ``radius`` come from the measured ranges).
        history: each agent's current frame and remembered frames and requests.
        rngs: one generator per swarm (starts, body frames, and each round's activation draws
            and range noise).
        beyond: ``(B,)`` a coordinate passed the bound in the last step (the episode ends).
    """

    positions: np.ndarray
    frames: np.ndarray
    cycle: np.ndarray
    edges: np.ndarray
    edges_lost: np.ndarray
    edges_gained: np.ndarray
    reverted: np.ndarray
    agent_losses: np.ndarray
    connected: np.ndarray
    degrees: np.ndarray
    start_edges: np.ndarray
    missing: np.ndarray
    absorbing: np.ndarray
    diameter: np.ndarray
    measure: np.ndarray
    reward_state: Any
    view: RangeView | SparseView
    history: History
    rngs: list
    beyond: np.ndarray
    started: bool = False
    spare_positions: np.ndarray | None = None
    _round: StepResult | None = None
    _spare_round: StepResult | None = None
    _context: Context | None = None

    def next_round(self) -> StepResult:
        """The buffers a round writes its outputs into (allocated once, then reused)."""
        if self.spare_positions is None:
            self.spare_positions = np.empty_like(self.positions)
        if self._round is None:
            self._round = StepResult.empty(self.spare_positions)
        # One result per positions buffer (they alternate), built once: a round is a hot path.
        if self._round.positions is not self.spare_positions:
            spare = self._spare_round
            if spare is not None and spare.positions is self.spare_positions:
                self._round, self._spare_round = spare, self._round
            else:
                self._spare_round = self._round
                self._round = dataclasses.replace(self._round, positions=self.spare_positions)
        return self._round

    def context(self, options: EnvOptions) -> Context:
        """The ``Context`` of a round (every swarm), made once and then reused (a round is a hot
        path): the engine sets what may change (``positions``, ``view``, ``diameter``,
        ``options``, ``state``) before each use."""
        if self._context is None:
            self._context = Context(
                self.positions,
                self.view,
                self.diameter,
                options.visibility,
                options,
                _ALL,
                self.reward_state,
            )
        return self._context

    @property
    def num_swarms(self) -> int:
        return self.positions.shape[0]

    def copy(self) -> SwarmState:
        """A deep copy (the generators too): stepping the copy leaves this state unchanged."""
        return copy.deepcopy(self)


@dataclass(frozen=True)
class Transition:
    """What one ``Engine.step`` returns, batch-first.

    Attributes:
        observations: ``(B, n, obs_size)`` float32.
        rewards: ``(B,)`` (team rewards) or ``(B, n)`` (per-agent rewards) float64.
        terminated: ``(B,)`` absorbing: nothing can move any more.
        truncated: ``(B,)`` ``max_cycles`` rounds since reset, or a coordinate past the bound.
        requests: ``(B, n, dim)`` the body-frame requests the actions decoded to.
        result: the core's ``StepResult`` of the round.
    """

    observations: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    requests: np.ndarray
    result: StepResult


class Engine:
    """The rules of ``options`` for batches of swarms; holds no per-swarm state.

    ``max_cycles`` may be changed on the engine (``engine.max_cycles = k``, which replaces
    ``options`` by a validated copy, so ``options.max_cycles`` is always the one in use); every
    other option is fixed at construction.
    """

    def __init__(self, options: EnvOptions):
        self.options = options
        o = options
        self.n_agents, self.dim, self.visibility, self.band = (
            o.n_agents,
            o.dim,
            o.visibility,
            o.band,
        )
        # The components, resolved once by the options (a name or an instance each).
        c = o.components
        self.topologies, self.encoding, self.action, self.reward, self.penalty = (
            list(c.topologies),
            c.encoding,
            c.action,
            c.reward,
            c.penalty,
        )
        # An action type says whether its requests are finite with finite squared norms
        # (``ActionType.decodes_checked``); the engine checks (and shortens) the others'.
        self._checked_types = type(self.action).decodes_checked
        self.action_shape = self.action.space().shape or ()
        self.dynamics = o.dynamics
        self.loss_penalty = o.loss_penalty
        # How the pairs are held and stepped, chosen once (sim.backend). On numba, large swarms
        # (from core.GRID_MIN_AGENTS) on the grid index with neighbour lists (SparseView),
        # memory linear in n; the others, and every swarm off the exact shield, on all pairs.
        # With backend="torch", all pairs on torch tensors on o.device, for every size.
        self.backend = choose_backend(
            o.n_agents, o.dim, o.visibility, o.band, self.dynamics.exact, o.backend, o.device
        )
        self._round = self._shielded_round if self.dynamics.exact else self._free_round
        self.obs_size = memory.observation_size(self.encoding.frame_size, o.history, o.dim)
        self.check_memory(1)  # before the observation bounds, which may be large themselves
        self.obs_low, self.obs_high = observation_bounds(self.encoding, o.history, o.dim)
        self.boundary_range = o.band.boundary_range(o.visibility)
        self.coordinate_limit = coordinate_limit(o.visibility)
        self._active: np.ndarray | None = None

    @property
    def max_cycles(self) -> int:
        """Rounds before truncation: ``options.max_cycles``."""
        return self.options.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.options = self.options.replace(max_cycles=value)  # validated: an integer >= 1

    # -- spaces ---------------------------------------------------------------------------------

    def observation_space(self) -> spaces.Box:
        """A new observation space of one agent."""
        return spaces.Box(self.obs_low, self.obs_high, dtype=np.float32)

    def action_space(self) -> spaces.Space:
        """A new action space of one agent."""
        return self.action.space()

    def state_space(self) -> spaces.Box:
        """The space of ``global_state`` of one swarm: bounded by ``n - 1`` since the graph
        stays connected (unbounded where edges can be lost)."""
        bound = float(self.n_agents - 1) if self.dynamics.exact else np.inf
        return spaces.Box(-bound, bound, (self.n_agents * self.dim,), np.float32)

    # -- state ----------------------------------------------------------------------------------

    def bytes_per_swarm(self) -> float:
        """An estimate of the memory one swarm of the state and a round's temporaries take
        (``swarm_env.memory.swarm_bytes``)."""
        return memory.swarm_bytes(self.options, self.backend, self.degree_bound())

    def degree_bound(self) -> float:
        """A bound on an agent's mean number of neighbours in an episode: twice its start's
        (``Topology.degree_bound``; edges are gained as a swarm spreads), at most ``n - 1``."""
        n = self.n_agents
        start = max(t.degree_bound(n, self.dim) for t in self.topologies)
        return min(2.0 * start, n - 1.0)

    def check_memory(self, num_swarms: int) -> None:
        """Check, before allocating, that ``num_swarms`` swarms fit in memory
        (``swarm_env.memory.check_swarms``: a state may take half of what is available).

        Raises:
            ValueError: they would not, naming how many such swarms fit.
        """
        memory.check_swarms(self.options, self.backend, self.degree_bound(), num_swarms)

    def new_state(self, num_swarms: int) -> SwarmState:
        """A state of ``num_swarms`` swarms, each with an unseeded generator; ``reset`` it."""
        self.check_memory(num_swarms)
        b, n, d = num_swarms, self.n_agents, self.dim
        measure_shape = (b, n) if self.reward.per_agent else (b,)
        return SwarmState(
            positions=np.zeros((b, n, d)),
            frames=np.broadcast_to(np.eye(d), (b, n, d, d)).copy(),
            cycle=np.zeros(b, dtype=np.int64),
            edges=np.zeros(b, dtype=np.int64),
            edges_lost=np.zeros(b, dtype=np.int64),
            edges_gained=np.zeros(b, dtype=np.int64),
            reverted=np.zeros(b, dtype=np.int64),
            agent_losses=np.zeros((b, n), dtype=np.int64),
            connected=np.ones(b, dtype=bool),
            degrees=np.zeros((b, n), dtype=np.int64),
            start_edges=np.zeros(measure_shape, dtype=np.int64),
            missing=np.zeros(measure_shape, dtype=np.int64),
            absorbing=np.zeros(b, dtype=bool),
            diameter=np.zeros(b),
            measure=np.zeros(measure_shape),
            reward_state=self.reward.new_state(b, self.options),
            view=self.backend.new_view(b),
            history=History.empty(b, n, self.encoding.frame_size, self.options.history, d),
            rngs=[seeding.np_random(None)[0] for _ in range(b)],
            beyond=np.zeros(b, dtype=bool),
        )

    def seed(self, state: SwarmState, seeds) -> None:
        """New generators from ``seeds`` (one per swarm; ``None`` keeps the swarm's)."""
        for b, s in enumerate(seeds):
            if s is not None:
                state.rngs[b] = seeding.np_random(check_seed(s))[0]

    def check_positions(self, positions: Any) -> np.ndarray:
        """Given start positions ``(n_agents, dim)`` as a batch of one; ValueError unless finite,
        of that shape, and connected."""
        pos = custom_positions(positions, self.visibility)
        if pos.shape != (1, self.n_agents, self.dim):
            raise ValueError(
                f"options['positions'] must have shape (n_agents, dim) = "
                f"({self.n_agents}, {self.dim}), got {np.shape(positions)}"
            )
        return pos

    # -- the rules ------------------------------------------------------------------------------

    def reset(self, state: SwarmState, swarms=None, positions: dict | None = None) -> np.ndarray:
        """New episodes for ``swarms`` (all if None; an index, indices or a bool mask).

        ``positions`` maps a swarm index to its start ``(n_agents, dim)`` in world units
        (checked: finite, connected); the others draw theirs from the topology. Returns the
        observations of the whole batch ``(B, n, obs_size)``.
        """
        idx = _indices(swarms, state.num_swarms)
        given = {
            int(b): self.check_positions(p)[0]
            for b, p in (positions or {}).items()
            if p is not None
        }
        n, d, vis = self.n_agents, self.dim, self.visibility
        starts = np.empty((idx.size, n, d))
        # Each swarm draws from its own generator, in this order: its class ("mixed"), its start
        # (the swarms of one class together: Topology.sample_each), its body frames.
        drawn: dict[int, list[int]] = {}
        for k, b in enumerate(idx.tolist()):
            if b in given:
                starts[k] = given[b]
                continue
            which = 0
            if len(self.topologies) > 1:  # "mixed": a class per episode
                which = int(state.rngs[b].integers(len(self.topologies)))
            drawn.setdefault(which, []).append(k)
        for which, rows in drawn.items():
            rngs = [state.rngs[b] for b in idx[rows].tolist()]
            starts[rows] = self.topologies[which].sample_each(rngs, n, d, vis)
        if not self.options.compass:
            for b in idx.tolist():
                state.frames[b] = draw_body_frames(state.rngs[b], n, d)
        state.positions[idx] = starts
        state.cycle[idx] = 0
        state.beyond[idx] = False
        state.edges_lost[idx] = 0
        state.edges_gained[idx] = 0
        state.reverted[idx] = 0
        view = self.backend.view(starts)
        connected, edges, diameter = self.backend.start_stats(starts, view)
        state.connected[idx] = connected
        state.edges[idx] = edges
        state.degrees[idx] = view.n_neighbors  # exact: the noise is measured below
        state.start_edges[idx] = state.degrees[idx] if self.reward.per_agent else edges
        state.missing[idx] = 0
        state.diameter[idx] = diameter
        if self.dynamics.exact:
            locked = (view.farthest >= self.boundary_range).all(axis=1)
            if not self.band.above_floors:  # below the floors a free agent may be settled
                locked = metrics.is_absorbing(starts, vis, self.band)
        else:
            self.dynamics.measure(view, [state.rngs[b] for b in idx.tolist()], vis, self.band)
            locked = self._stuck(view)
        state.view = self.backend.store(state.view, idx, view, state.positions)
        state.absorbing[idx] = locked
        ctx = Context(starts, view, diameter, vis, self.options, idx, state.reward_state)
        self.reward.reset(ctx)
        state.measure[idx] = self.reward.measure(ctx)
        state.started = True
        return state.history.reset(self.encoding.frames(view, vis), idx)

    def advance(
        self, state: SwarmState, world: np.ndarray, active=None, observe: bool = False
    ) -> StepResult:
        """The model's round on world-frame requests ``(B, n, dim)`` (finite; longer than 1 they
        are projected onto the unit sphere): every activated agent of an ``active`` swarm moves
        by its certified radius (its robust radius with range noise, ``max_step`` without the
        shield) times its request. Updates positions, ``cycle``, the edge counters,
        ``connected`` and ``absorbing``; with ``observe`` also ``view`` and ``diameter`` (in the
        same pass over the pairs; every swarm must then be active). Off the exact shield (range
        noise, or no shield) ``view`` and ``diameter`` are updated every round.

        ``active`` ``(B,)`` (default all): swarms left out must be absorbing; they stay as they
        are (their ``cycle`` still counts). The returned arrays are buffers of the state, valid
        until the next ``advance``: copy what you keep.

        Every check comes first (requests of the wrong shape or not finite, positions past the
        bound, ``observe`` with inactive swarms: ValueError), so a refused round changes nothing.
        """
        req = check_requests(world, state.positions.shape)
        return self._advance(state, req, active, observe)

    def _advance(self, state, req, active=None, observe=False) -> StepResult:
        """``advance`` on requests already checked: C float64 ``(B, n, dim)``, finite."""
        # As core.step: beyond the bound the band's rounding argument ends (``step`` truncates
        # an episode there and marks the swarm; a caller who goes on gets this ValueError).
        if state.beyond.any() or not observe:
            check_coordinates(state.positions, self.visibility)
        if active is None:
            active = self._all_active(state.num_swarms)
        elif observe and not np.all(active):
            raise ValueError("advance(observe=True) moves every swarm: active must be all")
        # Nothing has changed yet; from here on nothing raises (the kernels terminate on any
        # input, and finite requests keep every coordinate finite).
        out = state.next_round()
        movers = self.dynamics.movers(state.rngs, active, self.n_agents)
        self._round(state, req, active, movers, observe, out)
        state.positions, state.spare_positions = out.positions, state.positions
        state.cycle += 1
        state.edges += out.edges_gained
        state.edges -= out.edges_lost
        state.edges_lost += out.edges_lost
        state.edges_gained += out.edges_gained
        state.reverted += out.reverted
        # Without a lost edge E(t) is a subset of E(t + 1), and connectivity carries over. With
        # the exact shield no edge is lost; elsewhere a loss, or a gain while disconnected, may
        # change it: recount those swarms.
        recount = out.edges_lost > 0
        if not self.dynamics.exact:
            recount |= (out.edges_gained > 0) & ~state.connected
        if recount.any():
            state.connected[recount] = (
                metrics.n_components(out.positions[recount], self.visibility) == 1
            )
        state.absorbing[:] = out.absorbing
        return out

    def _shielded_round(self, state, req, active, movers, observe, out) -> None:
        """The shield on exact ranges: the certified radius and the exact no-loss check, on the
        backend's pairs (with ``observe`` the view and diameter of the new positions too)."""
        moving = kernels.shield.EVERYONE if movers is None else movers
        state.view = self.backend.shielded_round(
            state.view, state.positions, req, active, moving, observe, out, state.diameter
        )

    def _free_round(self, state, req, active, movers, observe, out) -> None:
        """Range noise or no shield: each agent moves by the radius it computed from what it
        measured (or by ``max_step``), unchecked; then what the agents sense is measured anew,
        every round (the next radius needs it). Only on all pairs (``choose_backend``: the
        noise is drawn for every pair), and kept here: the radii, the noise and the absorbing
        test are the dynamics' (``self.dynamics``), the move and the view the backend's."""
        view, vis = state.view, self.visibility
        if self.dynamics.shield:
            np.copyto(out.radius, view.radius)  # the robust radius of the measured ranges
        else:
            out.radius.fill(self.dynamics.max_step * vis)  # type: ignore[operator]  # a float off the shield (Dynamics)
        out.radius[~active] = 0.0
        if movers is not None:
            out.radius[~movers] = 0.0
        np.copyto(out.farthest, view.farthest)
        self.backend.free_round(view, state.positions, req, out, state.agent_losses, state.diameter)
        np.copyto(state.degrees, view.n_neighbors)  # exact: before the noise
        self.dynamics.measure(view, state.rngs, vis, self.band)
        np.copyto(out.farthest_next, view.farthest)
        out.absorbing[:] = self._stuck(view)

    def _stuck(self, view: RangeView | SparseView) -> np.ndarray:
        """``(B,)`` off the exact shield: nothing can move any more. Only quantized ranges with
        the shield on can get there (every measured radius 0, and the measurement is a function
        of the positions); random noise or no shield can always move an agent."""
        d = self.dynamics
        if d.shield and not d.random_noise:
            return (view.radius == 0.0).all(axis=1)
        return np.zeros(view.radius.shape[0], dtype=bool)

    def sensed(self, state: SwarmState) -> RangeView | SparseView:
        """What the agents of ``state`` sense at their current positions (measured ranges with
        range noise): the state's view where the engine keeps it current every round, else the
        range view of the positions."""
        return self.backend.view(state.positions) if self.dynamics.exact else state.view

    def decode(self, state: SwarmState, actions: np.ndarray, names=None) -> np.ndarray:
        """The body-frame requests ``(B, n, dim)`` of actions ``(B * n, ...)``, one row per
        agent (swarm ``b``'s agent ``i`` in row ``b * n + i``), ``names(row)`` naming a row in
        errors; changes nothing. Every row is finite, with a finite squared norm (a longer one
        is divided by its largest component, ``actions.shorten_huge``), so no rotation of it
        overflows. ValueError for a bad action or a wrong number of rows."""
        b, n, d = state.num_swarms, self.n_agents, self.dim
        check_rows(actions, b * n, self.action_shape, f"{b} swarm(s) of {n} agents")
        return self.requests(actions, names).reshape(b, n, d)

    def requests(self, actions: np.ndarray, names=None) -> np.ndarray:
        """``decode`` of any number ``m`` of actions: requests ``(m, dim)``, checked (the AEC
        form checks each agent's action so at its turn)."""
        body = self.action.decode(actions, names)
        if self._checked_types:
            return body
        # A registered type: the engine checks what it decoded to.
        body = np.asarray(body, dtype=np.float64)
        m, d = len(np.atleast_1d(actions)), self.dim
        if body.size != m * d:
            raise ValueError(
                f"action type {self.options.action_type!r} decoded requests of shape "
                f"{body.shape}; the engine needs one request per action, {(m, d)}"
            )
        body = body.reshape(m, d)
        finite = np.isfinite(body).all(axis=1)
        if not finite.all():
            row = int(np.argmin(finite))
            who = names(row) if names else f"slot {row}"
            raise ValueError(
                f"action type {self.options.action_type!r} decoded the action of {who} to "
                f"{body[row]}; requests must be finite"
            )
        return shorten_huge(body)

    def step(self, state: SwarmState, actions: np.ndarray, names=None) -> Transition:
        """One round of every swarm from actions ``(B * n, ...)``, one row per agent (swarm
        ``b``'s agent ``i`` in row ``b * n + i``); ``names(row)`` names a row in errors.

        A bad action is a ValueError before anything changes. No auto-reset: finished swarms
        are the caller's to reset.
        """
        if not state.started:
            raise RuntimeError("reset the swarms first")
        return self.step_requests(state, self.decode(state, actions, names))

    def step_requests(self, state: SwarmState, body: np.ndarray) -> Transition:
        """``step`` from the body-frame requests ``decode`` returned (so that several batches
        can all be checked before any of them moves)."""
        if not state.started:
            raise RuntimeError("reset the swarms first")
        world = body if self.options.compass else to_world(state.frames, body)
        # decode's requests and their rotations are finite: the checks of advance, but those
        # on the requests, remain.
        world = np.ascontiguousarray(world, dtype=np.float64)
        result = self._advance(state, world, observe=True)
        state.beyond = self.out_of_bounds(state)
        vis, view = self.visibility, state.view
        ctx = state.context(self.options)
        # Everything that may have changed since the last round, the options included
        # (``max_cycles`` replaces them): the context is reused, not rebuilt.
        ctx.positions, ctx.view, ctx.diameter, ctx.options, ctx.state = (
            state.positions,
            view,
            state.diameter,
            self.options,
            state.reward_state,
        )
        # A copy: a measure may be one of the state's arrays (the diameter), updated in place.
        measure = np.array(self.reward.measure(ctx))
        rewards = measure - state.measure
        state.measure = measure
        if self.loss_penalty:
            rewards -= self.loss_penalty * self.penalty.charge(state, result, self.reward.per_agent)
        obs = state.history.push(self.encoding.frames(view, vis), body)
        return Transition(
            observations=obs,
            rewards=rewards,
            terminated=result.absorbing.copy(),
            truncated=(state.cycle >= self.max_cycles) | state.beyond,
            requests=body,
            result=result,
        )

    def out_of_bounds(self, state: SwarmState) -> np.ndarray:
        """``(B,)`` swarms with a coordinate beyond ``core.COORDINATE_BOUND * V`` (``1e5 V``),
        where the tolerance band's rounding argument ends: their episode is truncated. A round
        moves an agent at most ``V / 2`` (``max_step V`` without the shield), so only ``2e5``
        rounds of drift (``1e5 / max_step``) can get there."""
        widest = np.empty(state.num_swarms)
        kernels.geometry.widest_coordinate(state.positions, widest)
        return widest > self.coordinate_limit

    def range_view(self, positions: np.ndarray) -> RangeView | SparseView:
        """What the agents of ``positions`` ``(B, n, dim)`` sense, in the backend's layout
        (``backend.view``: a ``core.RangeView``, or for large swarms neighbour lists, a
        ``core.SparseView``), with the engine's visibility and band; positions not re-checked."""
        return self.backend.view(positions)

    def _all_active(self, b: int) -> np.ndarray:
        if self._active is None or self._active.size != b:
            self._active = np.ones(b, dtype=bool)
        return self._active

    # -- what is reported -----------------------------------------------------------------------

    def swarm_info(self, state: SwarmState, swarm: int) -> dict[str, Any]:
        """``diameter``, ``edges_lost``, ``edges_gained`` (since reset) and ``connected``."""
        return {
            "diameter": float(state.diameter[swarm]),
            "edges_lost": int(state.edges_lost[swarm]),
            "edges_gained": int(state.edges_gained[swarm]),
            "connected": bool(state.connected[swarm]),
        }

    def agent_infos(self, state: SwarmState, swarm: int) -> list[dict[str, Any]]:
        """One info dict per agent of ``swarm``, in agent order: the swarm's ``swarm_info`` and
        the agent's ``certified_radius`` (for the next round, V), ``farthest_range`` (V),
        ``n_neighbors`` and ``locked``."""
        view = state.view
        far = view.farthest[swarm]
        locked = (far >= self.boundary_range).tolist()
        radius = view.radius[swarm]
        if self.visibility != 1.0:  # dividing by 1.0 is exact: skip it
            radius = radius / self.visibility
            far = far / self.visibility
        shared = self.swarm_info(state, swarm)
        return [
            dict(shared, certified_radius=r, farthest_range=f, n_neighbors=k, locked=lk)
            for r, f, k, lk in zip(
                radius.tolist(),
                far.tolist(),
                view.n_neighbors[swarm].tolist(),
                locked,
                strict=True,
            )
        ]

    def global_state(self, state: SwarmState, swarm: int | None = None) -> np.ndarray:
        """Positions relative to each centroid in units of V, float32 ``(B, n * dim)``, or one
        swarm's ``(n * dim,)``. Privileged (agents sense only ranges): for centralised critics."""
        pos = state.positions if swarm is None else state.positions[swarm : swarm + 1]
        rel = (pos - pos.mean(axis=1, keepdims=True)) / self.visibility
        out = rel.astype(np.float32).reshape(pos.shape[0], -1)
        return out if swarm is None else out[0]


_ALL = slice(None)  # a round's Context: every swarm of the state


def check_rows(actions: Any, rows: int, item: tuple, what: str) -> None:
    """ValueError unless ``actions`` has ``rows`` rows (one per agent of ``what``), naming the
    shape expected: ``(rows,) + item``, ``item`` one agent's action shape."""
    try:
        shape = np.shape(actions)
    except ValueError:  # ragged: the decoder names the bad row
        return
    if not shape or shape[0] != rows:
        raise ValueError(
            f"actions must have shape {(rows,) + tuple(item)}, one row per agent of {what}; "
            f"got shape {shape}"
        )


def check_seed(seed: Any) -> int:
    """``seed`` as an int; ValueError unless it is an integer >= 0 (not a bool)."""
    try:
        return checks.integer("seed", seed, 0)
    except ValueError:
        raise ValueError(f"seed must be None or an integer >= 0, got {seed!r}") from None


def _indices(swarms, batch: int) -> np.ndarray:
    if swarms is None:
        return np.arange(batch)
    arr = np.asarray(swarms)
    if arr.dtype == bool:
        return np.flatnonzero(arr)
    return np.atleast_1d(arr).astype(np.int64)
