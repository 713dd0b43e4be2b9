"""The generic path: PettingZoo + SuperSuit under SB3, its gaps, and their patch."""

import numpy as np
import pytest

pytest.importorskip("supersuit")
pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO  # noqa: E402

from swarm_env.envs.sb3 import make_vec_env  # noqa: E402
from training.sb3.supersuit_env import supersuit_vec_env  # noqa: E402

OPTIONS = {"n_agents": 6, "topology": "sparse", "max_cycles": 5, "history": 1}


def test_the_tutorial_recipe_runs_a_few_ppo_steps():
    venv = supersuit_vec_env(OPTIONS, 3, fix_gaps=False)
    assert venv.num_envs == 18
    model = PPO("MlpPolicy", venv, n_steps=8, batch_size=48, n_epochs=1, device="cpu")
    model.learn(total_timesteps=2 * 8 * 18)
    assert model.num_timesteps == 2 * 8 * 18


def test_supersuits_gaps_no_seed_no_truncation_flag():
    venv = supersuit_vec_env(OPTIONS, 2, fix_gaps=False)
    with pytest.raises(AttributeError, match="seed"):
        PPO("MlpPolicy", venv, seed=0, device="cpu")
    venv.reset()
    for _ in range(OPTIONS["max_cycles"]):
        _, _, dones, infos = venv.step(np.zeros((12, 2), np.float32))
    assert dones.all() and "terminal_observation" in infos[0]
    assert "TimeLimit.truncated" not in infos[0]


def test_patched_path_is_seeded_flags_truncation_and_matches_the_native_env():
    fixed = supersuit_vec_env(OPTIONS, 3)
    native = make_vec_env(3, **OPTIONS)
    fixed.seed(21)
    native.seed(21)
    np.testing.assert_array_equal(fixed.reset(), native.reset())
    rng = np.random.default_rng(0)
    for _ in range(2 * OPTIONS["max_cycles"] + 1):
        act = rng.uniform(-1, 1, (18, 2)).astype(np.float32)
        a, b = fixed.step(act), native.step(act)
        for x, y in zip(a[:3], b[:3], strict=True):
            np.testing.assert_array_equal(x, y)
        for ia, ib in zip(a[3], b[3], strict=True):
            if "terminal_observation" in ib:
                np.testing.assert_array_equal(
                    ia["terminal_observation"], ib["terminal_observation"]
                )
                assert ia["TimeLimit.truncated"] == ib["TimeLimit.truncated"] is True
    model = PPO("MlpPolicy", fixed, n_steps=8, batch_size=48, n_epochs=1, seed=3, device="cpu")
    model.learn(8 * 18)


def test_black_death_v3_never_ends_an_episode_at_max_cycles():
    # The trap (docs/training-sb3.md, docs/recipes.md): SuperSuit 3.11's black_death_v3 ends the
    # episode only when every agent is terminated AND truncated, `(terminations &
    # truncations).all()`, where OR is meant. A max_cycles cut truncates without terminating, so
    # the wrapper reports neither, keeps its agents, and the next step reaches an environment
    # whose episode is over. No agent ever dies here, so the wrapper has nothing to do. If
    # upstream fixes it, this test fails and the docs' note must change with it.
    import supersuit as ss

    import swarm_env

    rounds = OPTIONS["max_cycles"]
    stay = {f"agent_{i}": np.zeros(2, np.float32) for i in range(OPTIONS["n_agents"])}
    env = ss.black_death_v3(swarm_env.parallel_env(**OPTIONS))
    env.reset(seed=0)
    for _ in range(rounds):
        _, _, terminations, truncations, _ = env.step(stay)
    assert env.unwrapped.agents == []  # the environment itself ended the episode, truncated
    assert not any(terminations.values()) and not any(truncations.values())
    assert env.agents == env.possible_agents  # so `while env.agents:` goes on
    with pytest.raises(RuntimeError, match="no live agents"):
        env.step(stay)

    # The same through SuperSuit's vector env (PettingZoo's SB3 tutorials): never a done, then
    # the same error; without the wrapper, every slot is truncated at the cut.
    plain = ss.pettingzoo_env_to_vec_env_v1(swarm_env.parallel_env(**OPTIONS))
    trapped = ss.pettingzoo_env_to_vec_env_v1(ss.black_death_v3(swarm_env.parallel_env(**OPTIONS)))
    actions = np.zeros((OPTIONS["n_agents"], 2), np.float32)
    for venv in (plain, trapped):
        venv.reset(seed=0)
        for _ in range(rounds - 1):
            venv.step(actions)
    _, _, terminated, truncated, _ = plain.step(actions)
    assert truncated.all() and not terminated.any()
    _, _, terminated, truncated, _ = trapped.step(actions)
    assert not truncated.any() and not terminated.any()
    with pytest.raises(RuntimeError, match="no live agents"):
        trapped.step(actions)
