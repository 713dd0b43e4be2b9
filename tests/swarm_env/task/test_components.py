"""Components as names or instances: resolved once by the options, equal by value, picklable."""

import pickle

import numpy as np
import pytest

import swarm_env
from baselines.policies import Alpha, load_policy, make_policy
from swarm_env.engine import Engine
from swarm_env.options import EnvOptions
from swarm_env.task.actions import AngleAction, DiscreteAction, VectorAction
from swarm_env.task.component import Context
from swarm_env.task.observations import RangeHistogram, SortedRanges, make_encoding
from swarm_env.task.rewards import REWARDS, Diameter, LocalSpread, Reward, TreeStretch
from swarm_env.task.topologies import TOPOLOGIES, Complete


def test_names_resolve_to_the_registered_components():
    c = EnvOptions(
        n_agents=6,
        obs_mode="histogram",
        bins=5,
        action_type="discrete",
        n_directions=4,
        reward="local",
        topology="complete",
    ).components
    assert c.encoding == RangeHistogram(5) and c.encoding.frame_size == 7
    assert c.action == DiscreteAction(2, 4)
    assert c.reward == LocalSpread() and type(c.reward) is REWARDS["local"]
    assert c.topologies == (TOPOLOGIES["complete"](),)
    default = EnvOptions(n_agents=6).components
    assert default.encoding == SortedRanges(5) and type(default.action) is VectorAction


def test_instances_are_kept_in_the_fields_and_used_as_they_are():
    enc, reward, top = SortedRanges(3), Diameter(), Complete(radius=0.1)
    o = EnvOptions(n_agents=6, obs_mode=enc, reward=reward, topology=top)
    assert o.obs_mode is enc and o.components.encoding is enc
    assert o.reward is reward and o.components.reward is reward
    assert o.components.topologies == (top,)
    assert o.observation_size() == 4
    engine = Engine(o)
    assert engine.encoding is enc and engine.observation_space().shape == (4,)


def test_options_with_instances_round_trip_compare_and_pickle():
    o = EnvOptions(
        n_agents=6,
        obs_mode=RangeHistogram(4),
        action_type=DiscreteAction(2, 6),
        reward=TreeStretch(),
        topology=Complete(radius=0.15),
    )
    assert EnvOptions.from_kwargs(**o.as_dict()) == o
    copy = pickle.loads(pickle.dumps(o))  # what a worker process receives
    assert copy == o and copy.components.encoding == o.components.encoding
    assert copy.replace(n_agents=7).obs_mode == RangeHistogram(4)
    assert o != o.replace(obs_mode=RangeHistogram(5))
    assert o != o.replace(obs_mode="histogram", bins=4)  # a name is not its instance
    assert DiscreteAction(2, 6) != DiscreteAction(2, 7) and Diameter() != TreeStretch()
    assert repr(RangeHistogram(4)) == "RangeHistogram(bins=4)"


def test_a_pickled_engine_replays_the_original():
    o = EnvOptions(n_agents=6, reward=TreeStretch(), obs_mode=SortedRanges(4))
    engines = [Engine(o), pickle.loads(pickle.dumps(Engine(o)))]
    outs = []
    for engine in engines:
        state = engine.new_state(2)
        engine.seed(state, [5, 6])
        engine.reset(state)
        acts = np.random.default_rng(0).uniform(-1, 1, (12, 2))
        t = engine.step(state, acts)
        outs.append((t.observations, t.rewards))
    for a, b in zip(*outs, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"obs_mode": SortedRanges}, r"obs_mode must be one of 'sorted', .* instance of Encod"),
        ({"reward": LocalSpread}, r"reward must be one of .* instance of Reward"),
        ({"action_type": VectorAction(3)}, r"acts in dim = 3, the options' dim is 2"),
        ({"action_type": AngleAction(3), "dim": 3}, r"'angle' needs dim = 2"),
        ({"topology": 5}, r"topology must be one of .* or a Topology"),
        ({"obs_mode": RangeHistogram(10**9)}, r"would need about"),
    ],
)
def test_a_bad_component_is_a_value_error_naming_the_option(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EnvOptions(**kwargs)


def test_encoding_parameters_are_checked():
    with pytest.raises(ValueError, match="max_neighbors must be an integer >= 1"):
        SortedRanges(0)
    with pytest.raises(ValueError, match="bins must be an integer >= 1"):
        RangeHistogram(1.5)
    assert make_encoding("sorted", 5) == SortedRanges(4)
    assert make_encoding(RangeHistogram(3), 5) == RangeHistogram(3)


def test_the_engine_keeps_a_rewards_state_without_knowing_it():
    class Counted(Reward):
        """The number of rounds since reset: state of its own, one counter per swarm."""

        name = "counted"

        def new_state(self, num_swarms, options):
            return np.zeros(num_swarms)

        def reset(self, ctx):
            assert isinstance(ctx, Context) and ctx.options.n_agents == 5
            ctx.state[ctx.swarms] = 0.0

        def measure(self, ctx):
            ctx.state[ctx.swarms] += 1.0
            return ctx.state[ctx.swarms].copy()

    engine = Engine(EnvOptions(n_agents=5, topology="dense", reward=Counted()))
    state = engine.new_state(3)
    engine.seed(state, [0, 1, 2])
    engine.reset(state)
    for _ in range(3):
        t = engine.step(state, np.zeros((15, 2)))
        np.testing.assert_array_equal(t.rewards, 1.0)
    snapshot = state.copy()
    engine.reset(state, [1])
    np.testing.assert_array_equal(state.reward_state, [4.0, 1.0, 4.0])
    np.testing.assert_array_equal(snapshot.reward_state, [4.0, 4.0, 4.0])


def test_policies_are_names_or_instances():
    policy = Alpha(0.3)
    assert make_policy(policy) is policy and load_policy(policy) is policy
    assert make_policy("alpha=0.3").alpha == 0.3
    with pytest.raises(ValueError, match="a policy is a name or a Policy"):
        make_policy(3)
    env = swarm_env.parallel_env(n_agents=5, topology="dense", action_type=VectorAction(2))
    obs, _ = env.reset(seed=0)
    from baselines.policies import act_in_env

    policy.reset(1, 5, 2, np.random.default_rng(0))
    assert set(act_in_env(policy, env, obs, np.random.default_rng(0))) == set(env.agents)


def test_a_reward_reads_the_options_in_use_after_max_cycles_changes():
    """The round's context is reused; setting ``max_cycles`` replaces the engine's options, and
    the next round's context carries the new ones."""
    seen = []

    class Probe(Reward):
        name = "probe"

        def measure(self, ctx):
            seen.append(ctx.options.max_cycles)
            return np.zeros(ctx.positions.shape[0])

    env = swarm_env.parallel_env(n_agents=6, reward=Probe())
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    env.max_cycles = 7
    env.step({a: np.zeros(2) for a in env.agents})
    assert seen == [200, 200, 7]
