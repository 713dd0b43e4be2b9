"""The native SB3 vector env: SB3's expectations, parity with the PettingZoo env."""

import subprocess
import sys

import numpy as np
import pytest

import swarm_env

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import VecCheckNan, VecEnv  # noqa: E402

from swarm_env.envs.batch import SwarmBatch  # noqa: E402
from swarm_env.envs.sb3 import make_vec_env  # noqa: E402

OPTION_SETS = [
    {"n_agents": 6, "max_cycles": 12, "history": 2},
    {
        "n_agents": 6,
        "max_cycles": 9,
        "obs_mode": "histogram",
        "bins": 5,
        "reward": "local",
        "action_type": "angle",
    },
    {
        "n_agents": 5,
        "max_cycles": 7,
        "dim": 3,
        "topology": "dense",
        "action_type": "discrete",
        "n_directions": 6,
        "reward": "tree_stretch",
        "history": 1,
    },
    {
        "n_agents": 7,
        "max_cycles": 10,
        "topology": "mixed",
        "compass": True,
        "max_neighbors": 3,
        "visibility": 2.5,
    },
    # Beyond the idealised model: the round's draws come from each swarm's own generator.
    {
        "n_agents": 6,
        "max_cycles": 8,
        "range_noise": 0.05,
        "noise_margin": 1.0,
        "activation": 0.6,
        "reward": "local",
        "loss_penalty": 0.5,
        "obs_mode": "histogram",
        "sampling": "square",
    },
    {
        "n_agents": 6,
        "max_cycles": 8,
        "shield": False,
        "max_step": 0.3,
        "activation": "sequential",
        "loss_penalty": 1.0,
    },
]


def random_actions(venv, rng, steps):
    space = venv.action_space
    if hasattr(space, "n"):
        return rng.integers(0, space.n, size=(steps, venv.num_envs))
    return rng.uniform(-1.2, 1.2, size=(steps, venv.num_envs) + space.shape).astype(np.float32)


@pytest.mark.slow
def test_importing_swarm_env_needs_no_torch():
    code = (
        "import sys, swarm_env\n"
        "from swarm_env.envs.batch import SwarmBatch\n"
        "SwarmBatch(2, n_agents=4, topology='complete').reset_swarms()\n"
        "bad = [m for m in ('torch', 'stable_baselines3', 'supersuit') if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_shapes_dtypes_and_spaces():
    venv = make_vec_env(3, n_agents=6, max_cycles=5, history=1)
    assert isinstance(venv, VecEnv) and venv.num_envs == 18
    assert venv.observation_space == swarm_env.parallel_env(
        n_agents=6, history=1
    ).observation_space("agent_0")
    venv.seed(0)
    obs = venv.reset()
    assert obs.shape == (18, venv.observation_space.shape[0]) and obs.dtype == np.float32
    assert len(venv.reset_infos) == 18 and "certified_radius" in venv.reset_infos[0]
    rng = np.random.default_rng(0)
    checked = VecCheckNan(venv, raise_exception=True)
    for act in random_actions(venv, rng, 12):
        obs, rew, done, infos = checked.step(act)
        assert obs.shape == (18, venv.observation_space.shape[0]) and obs.dtype == np.float32
        assert rew.shape == (18,) and rew.dtype == np.float32
        assert done.shape == (18,) and done.dtype == bool
        assert isinstance(infos, list) and len(infos) == 18
        assert all(venv.observation_space.contains(o) for o in obs)


def test_auto_reset_terminal_observation_and_truncation_flag():
    venv = make_vec_env(2, n_agents=6, max_cycles=4)
    venv.seed(3)
    obs = venv.reset()
    zero = np.zeros((12, 2), np.float32)
    for t in range(1, 5):
        last = obs
        obs, _, done, infos = venv.step(zero)  # staying: nothing changes, no absorption
        if t < 4:
            assert not done.any() and infos[0] == {}
            np.testing.assert_array_equal(obs, last)
    assert done.all()
    for info in infos:
        assert info["TimeLimit.truncated"] is True
        assert info["episode"]["l"] == 4 and info["episode"]["r"] == 0.0
        assert {"diameter", "edges_lost", "edges_gained", "connected"} <= info.keys()
    # The terminal observation is the last one of the episode; the returned one the next's first.
    np.testing.assert_array_equal(np.stack([i["terminal_observation"] for i in infos]), last)
    assert not np.array_equal(obs, last)
    assert (venv.get_attr("cycle") == np.zeros(12)).all()


def test_termination_by_absorption_is_not_a_truncation():
    # Two agents exactly V apart are both locked: the configuration is absorbing.
    venv = make_vec_env(2, n_agents=2, topology="complete", max_cycles=50)
    venv.set_options([{"positions": np.array([[0.0, 0.0], [1.0, 0.0]])}] * 2 + [{}, {}])
    venv.reset()
    _, rew, done, infos = venv.step(np.ones((4, 2), np.float32))
    assert done[:2].all() and not done[2:].any()
    assert infos[0]["TimeLimit.truncated"] is False and infos[0]["episode"]["l"] == 1
    assert rew[0] == 0.0


@pytest.mark.parametrize("options", OPTION_SETS, ids=range(len(OPTION_SETS)))
def test_parity_with_the_pettingzoo_env(options):
    """Swarm b of a vec env seeded s replays parallel_env.reset(seed=s + b), across episodes."""
    swarms, seed = 3, 11
    venv = make_vec_env(swarms, agent_infos=True, **options)
    venv.seed(seed)
    obs = venv.reset()
    envs = [swarm_env.parallel_env(**options) for _ in range(swarms)]
    n = envs[0].options.n_agents
    ref = [env.reset(seed=seed + b) for b, env in enumerate(envs)]
    for b in range(swarms):
        np.testing.assert_array_equal(obs[b * n : (b + 1) * n], np.stack(list(ref[b][0].values())))
        assert venv.reset_infos[b * n : (b + 1) * n] == list(ref[b][1].values())
    rng = np.random.default_rng(5)
    episodes = 0
    for act in random_actions(venv, rng, 2 * options["max_cycles"] + 3):
        obs, rew, done, infos = venv.step(act)
        for b, env in enumerate(envs):
            s = slice(b * n, (b + 1) * n)
            o, r, term, trunc, inf = env.step(dict(zip(env.possible_agents, act[s], strict=True)))
            np.testing.assert_array_equal(rew[s], np.float32(list(r.values())))
            assert (done[s] == (np.array(list(term.values())) | list(trunc.values()))).all()
            expected_obs = np.stack(list(o.values()))
            got = infos[s] if done[s].any() else None
            for k, agent in enumerate(env.possible_agents):
                info = dict(infos[b * n + k])
                if got is not None:
                    np.testing.assert_array_equal(info.pop("terminal_observation"), o[agent])
                    assert info.pop("TimeLimit.truncated") == (trunc[agent] and not term[agent])
                    info.pop("episode")
                assert info == inf[agent]
            if done[s].any():
                episodes += 1
                new, _ = env.reset()  # no seed: the swarm's generator goes on
                np.testing.assert_array_equal(obs[s], np.stack(list(new.values())))
            else:
                np.testing.assert_array_equal(obs[s], expected_obs)
    assert episodes >= 2 * swarms


def test_same_seed_same_run_other_seed_other_run():
    def run(seed):
        venv = make_vec_env(4, n_agents=6, max_cycles=6, history=1)
        venv.seed(seed)
        out = [venv.reset()]
        rng = np.random.default_rng(0)
        for act in random_actions(venv, rng, 15):
            out.append(venv.step(act)[0])
        return np.stack(out)

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


def test_get_attr_set_attr_env_method_env_is_wrapped():
    venv = make_vec_env(2, n_agents=5, topology="complete", max_cycles=5)
    venv.seed(0)
    venv.reset()
    assert venv.get_attr("n_agents") == [5] * 10
    assert venv.get_attr("render_mode", [0, 3]) == [None, None]
    pos = venv.get_attr("positions", [0, 4, 5])
    np.testing.assert_array_equal(pos[0], pos[1])
    assert not np.array_equal(pos[0], pos[2])
    with pytest.raises(AttributeError):
        venv.get_attr("no_such_thing")
    venv.set_attr("max_cycles", 2)
    assert venv.get_attr("max_cycles") == [2] * 10
    with pytest.raises(ValueError, match="shared by every slot"):
        venv.set_attr("max_cycles", 3, indices=[0])
    with pytest.raises(ValueError, match="fixed when the vector environment is built"):
        venv.set_attr("reward", "local")
    venv.set_attr("tag", "x", indices=[1])
    assert venv.get_attr("tag", [1]) == ["x"]
    states = venv.env_method("state", indices=[0, 5])
    ref = swarm_env.parallel_env(n_agents=5, topology="complete")
    ref.reset(seed=1)
    np.testing.assert_array_equal(states[1], ref.state())
    from gymnasium.wrappers import TimeLimit
    from stable_baselines3.common.monitor import Monitor

    # It writes Monitor's episode infos itself: wrapped in a Monitor, and in nothing else.
    assert venv.env_is_wrapped(Monitor) == [True] * 10
    assert venv.env_is_wrapped(TimeLimit, indices=[0, 1]) == [False, False]
    _, _, done, _ = venv.step(np.zeros((10, 2), np.float32))
    _, _, done, _ = venv.step(np.zeros((10, 2), np.float32))
    assert done.all()  # max_cycles = 2 took effect


def test_bad_input_names_the_slot_and_option():
    venv = make_vec_env(2, n_agents=4, topology="complete")
    venv.reset()
    act = np.zeros((8, 2), np.float32)
    act[5, 1] = np.nan
    with pytest.raises(ValueError, match=r"slot 5 \(swarm 1, agent_1\) must be finite"):
        venv.step(act)
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((8, 3), np.float32))
    with pytest.raises(ValueError, match="max_cycles"):
        make_vec_env(2, max_cycles=0)
    with pytest.raises(TypeError):
        make_vec_env(2, no_such_option=1)
    with pytest.raises(ValueError, match=r"render_mode must be None or 'rgb_array'.*human"):
        SwarmBatch(2, render_mode="human")
    with pytest.raises(ValueError, match="render_size"):
        SwarmBatch(2, render_mode="rgb_array", render_size=10)
    discrete = make_vec_env(1, n_agents=3, topology="complete", action_type="discrete")
    discrete.reset()
    with pytest.raises(ValueError, match=r"slot 2 .* integer in \[0, 8\]"):
        discrete.step(np.array([0, 1, 9]))


def test_a_steps_infos_never_show_another_steps_keys():
    venv = make_vec_env(2, n_agents=4, topology="complete", max_cycles=2)
    venv.seed(0)
    venv.reset()
    act = np.zeros((8, 2), np.float32)
    first = venv.step(act)[3]
    first[3]["mine"] = 1  # a callback writing into an info
    ended = venv.step(act)[3]  # max_cycles: every slot ends
    assert ended is not first and all("episode" in info for info in ended)
    assert "mine" not in ended[3] and first[3] == {"mine": 1}
    after = venv.step(act)[3]
    assert after == [{}] * 8 and ended[0]["TimeLimit.truncated"] is True  # kept by its holder
