"""Evaluation that counts swarms, not agent slots: evaluate_swarms and SwarmEvalCallback."""

import warnings

import numpy as np
import pytest

import swarm_env

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.evaluation import evaluate_policy  # noqa: E402

from swarm_env.envs.sb3 import SwarmEvalCallback, SwarmVecEnv, evaluate_swarms  # noqa: E402

OPTIONS = {"n_agents": 6, "topology": "sparse", "max_cycles": 8}


class RowModel:
    """A deterministic stand-in for a model: each row's action from that row alone (exact, so
    the vector env and the PettingZoo env see bit-identical actions)."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs, dtype=np.float32)
        return np.stack([2 * obs[:, 0] - 1, obs[:, 1] - obs[:, 2]], axis=1), None


def independent_return(options, seed):
    """One PettingZoo episode from reset(seed): the mean over agents of their summed rewards."""
    env = swarm_env.parallel_env(**options)
    obs, _ = env.reset(seed=seed)
    total = np.zeros(options["n_agents"])
    rounds = 0
    while env.agents:
        agents = list(env.agents)
        actions, _ = RowModel().predict(np.stack([obs[a] for a in agents]))
        obs, rewards, _, _, _ = env.step(dict(zip(agents, actions, strict=True)))
        total += [rewards[a] for a in agents]
        rounds += 1
    return float(total.mean()), rounds, total


@pytest.mark.parametrize("reward", ["diameter", "local"])
def test_one_episode_per_swarm_with_the_swarms_own_return(reward):
    options = dict(OPTIONS, reward=reward)
    venv = SwarmVecEnv(3, **options)
    returns, lengths = evaluate_swarms(RowModel(), venv, n_episodes=3, seed=40)
    assert len(returns) == len(lengths) == 3  # three swarms, not 18 slots
    assert lengths == [8, 8, 8]
    for b in range(3):
        expected, rounds, per_agent = independent_return(options, 40 + b)
        assert rounds == 8
        assert returns[b] == pytest.approx(expected, rel=1e-12, abs=1e-15)
        if reward == "diameter":  # a team reward: every agent's return is the team return
            assert np.ptp(per_agent) == 0.0
        else:
            assert np.ptp(per_agent) > 0.0  # per agent: the mean is not any one agent's
    assert len(set(returns)) == 3


def test_episodes_are_divided_among_the_swarms_and_bad_input_is_refused():
    venv = SwarmVecEnv(3, **OPTIONS)
    returns, lengths = evaluate_swarms(RowModel(), venv, n_episodes=7, seed=1)
    assert len(returns) == 7 and lengths == [8] * 7
    again, _ = evaluate_swarms(RowModel(), venv, n_episodes=7, seed=1)
    assert again == returns  # the seed gives the same starts every call
    with pytest.raises(ValueError, match="n_episodes"):
        evaluate_swarms(RowModel(), venv, n_episodes=0)
    from stable_baselines3.common.vec_env import DummyVecEnv

    from swarm_env.envs.sb3 import make_vec_env

    other = DummyVecEnv([lambda: __import__("gymnasium").make("CartPole-v1")])
    with pytest.raises(ValueError, match="needs a SwarmVecEnv"):
        evaluate_swarms(RowModel(), other, 2)
    with pytest.raises(ValueError, match="needs a SwarmVecEnv"):
        SwarmEvalCallback(other)
    from stable_baselines3.common.vec_env import VecNormalize

    # Wrapped in a reward normaliser: the returns are still the raw ones, from the infos.
    wrapped = VecNormalize(make_vec_env(3, **OPTIONS), norm_obs=False)
    assert evaluate_swarms(RowModel(), wrapped, n_episodes=7, seed=1)[0] == returns


def test_evaluate_policy_no_longer_warns_about_a_missing_monitor_but_counts_slots():
    venv = SwarmVecEnv(2, **OPTIONS)
    venv.seed(3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        returns, _ = evaluate_policy(
            RowModel(), venv, n_eval_episodes=12, return_episode_rewards=True
        )
    assert not [w for w in caught if "Monitor" in str(w.message)]
    # SB3 counts the 12 slots: two swarms' team returns, six copies each (why evaluate_swarms).
    assert len(returns) == 12 and len(set(returns)) == 2
    per_swarm, _ = evaluate_swarms(RowModel(), venv, n_episodes=2, seed=3)
    assert sorted(set(returns)) == pytest.approx(sorted(per_swarm))


@pytest.mark.slow
def test_swarm_eval_callback_picks_the_best_model_by_the_per_swarm_mean(tmp_path):
    torch = pytest.importorskip("torch")
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import configure

    model = PPO("MlpPolicy", SwarmVecEnv(2, **OPTIONS), n_steps=8, batch_size=16, device="cpu")
    model.set_logger(configure(str(tmp_path / "log"), ["csv"]))
    head = model.policy.action_net

    def set_head(bias):  # the deterministic action is the Gaussian mean: stay, or body x at full
        with torch.no_grad():
            head.weight.zero_()
            head.bias.copy_(torch.tensor(bias))

    eval_venv = SwarmVecEnv(3, **OPTIONS)
    callback = SwarmEvalCallback(
        eval_venv,
        n_eval_episodes=3,
        eval_freq=1,
        seed=9,
        verbose=0,
        best_model_save_path=str(tmp_path / "best"),
        log_path=str(tmp_path / "eval"),
    )
    callback.init_callback(model)
    means = []
    try:
        for bias in ([0.0, 0.0], [1.0, 0.0], [0.0, 0.0]):
            set_head(bias)
            callback.on_step()
            means.append(callback.last_mean_reward)
    finally:
        model.logger.close()
    set_head([1.0, 0.0])
    moving, _ = evaluate_swarms(model, SwarmVecEnv(3, **OPTIONS), 3, seed=9)
    assert means[0] == 0.0 and means[2] == 0.0  # staying keeps the diameter
    assert means[1] == pytest.approx(np.mean(moving)) and means[1] > 0.0
    assert callback.best_mean_reward == means[1]
    saved = np.load(tmp_path / "eval" / "evaluations.npz")
    assert saved["results"].shape == (3, 3)  # three evaluations of three swarm episodes
    best = PPO.load(tmp_path / "best" / "best_model.zip", device="cpu")
    np.testing.assert_array_equal(best.policy.action_net.bias.detach().numpy(), [1.0, 0.0])


# SB3's ``EvalCallback._on_step`` as ``SwarmEvalCallback._on_step`` mirrors it (stable-baselines3
# 2.9.2): the sha256 of its source normalised by ``ast.unparse`` (no comments, one layout).
MIRRORED_SB3 = "2.9.2"
MIRRORED_ON_STEP = "f5f86f96e3b6a15564d2b5ba5a4e8b7d46a7e82fa1f219ea1d6581040ddc2de1"


def test_the_callback_step_still_mirrors_sb3s():
    # SB3's step calls ``evaluate_policy`` as a global of its module, so a subclass cannot swap in
    # ``evaluate_swarms`` without patching SB3: SwarmEvalCallback copies the step instead, and this
    # test says when SB3's step has changed under the copy.
    import ast
    import hashlib
    import inspect
    import textwrap

    import stable_baselines3
    from stable_baselines3.common.callbacks import EvalCallback

    source = ast.unparse(ast.parse(textwrap.dedent(inspect.getsource(EvalCallback._on_step))))
    assert hashlib.sha256(source.encode()).hexdigest() == MIRRORED_ON_STEP, (
        f"stable-baselines3 {stable_baselines3.__version__}'s EvalCallback._on_step differs from "
        f"the one (of {MIRRORED_SB3}) that swarm_env.envs.sb3.callbacks.SwarmEvalCallback._on_step "
        "mirrors. Diff the two releases' step and carry each change into the copy (the "
        "VecNormalize sync, what is appended and saved to evaluations.npz, the logged keys, the "
        "best-model save, callback_on_new_best and the after-evaluation callback), then set "
        "MIRRORED_SB3 and MIRRORED_ON_STEP to the new release and this hash:\n"
        + hashlib.sha256(source.encode()).hexdigest()
    )
