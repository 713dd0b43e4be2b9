"""The PettingZoo environment against PettingZoo's own API tests, its registry and its arguments."""

import subprocess
import sys
import types
import warnings

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import (
    api_test,
    max_cycles_test,
    parallel_api_test,
    parallel_seed_test,
    render_test,
    seed_test,
    state_test,
)

import swarm_env
from swarm_env.envs.pettingzoo import ENV_ID, RangeOnlyDispersion

# Every observation mode, action type, reward, dim, compass setting and history appears at
# least once, several in combination.
OPTION_SETS = [
    {},
    {"obs_mode": "histogram", "bins": 8},
    {"obs_mode": "sorted", "max_neighbors": 3, "history": 2},
    {"action_type": "angle", "reward": "local"},
    {"action_type": "discrete", "n_directions": 6, "compass": True},
    {"action_type": "discrete", "dim": 3, "obs_mode": "histogram", "history": 1},
    {"dim": 3, "reward": "tree_stretch", "compass": True},
    {"dim": 3, "reward": "local", "history": 3, "topology": "dense"},
    {"topology": "mixed", "n_agents": 6, "reward": "tree_stretch"},
    {"topology": "path", "n_agents": 4, "visibility": 2.5, "action_type": "angle"},
    {"topology": "complete", "n_agents": 2, "obs_mode": "histogram", "compass": True},
    # Beyond the idealised model: noise, asynchrony, no shield, the penalty.
    {"range_noise": 0.05, "noise_margin": 2.0, "activation": 0.5},
    {"range_noise": 0.05, "noise_model": "quantized", "activation": "sequential", "dim": 3},
    {"shield": False, "max_step": 0.4, "loss_penalty": 1.0, "reward": "local"},
    {"shield": False, "range_noise": 0.1, "noise_model": "multiplicative", "history": 1},
]


def _ids(options):
    return ",".join(f"{k}={v}" for k, v in options.items()) or "defaults"


@pytest.mark.slow
@pytest.mark.parametrize("options", OPTION_SETS, ids=_ids)
def test_parallel_api(options):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # PettingZoo reports API doubts as warnings
        parallel_api_test(swarm_env.parallel_env(**options), num_cycles=1000)


@pytest.mark.slow
@pytest.mark.parametrize("options", OPTION_SETS, ids=_ids)
def test_aec_api(options):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        api_test(swarm_env.env(**options), num_cycles=1000)


def test_max_cycles():
    max_cycles_test(types.SimpleNamespace(parallel_env=swarm_env.parallel_env, env=swarm_env.env))


@pytest.mark.slow
def test_render_rgb_array_and_human():
    # Both render modes of the metadata; SDL_VIDEODRIVER=dummy (conftest) makes "human" headless.
    render_test(swarm_env.env)


@pytest.mark.slow
def test_seed_tests():
    seed_test(swarm_env.env)
    parallel_seed_test(swarm_env.parallel_env)


def test_state_test():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        state_test(swarm_env.env(), swarm_env.parallel_env())


def test_metadata_and_factories():
    par = swarm_env.parallel_env()
    assert isinstance(par, pettingzoo.ParallelEnv)
    assert isinstance(par, RangeOnlyDispersion) and swarm_env.raw_env is RangeOnlyDispersion
    assert par.metadata["name"] == "range_only_dispersion_v0" == str(par)
    assert par.metadata["render_modes"] == ["human", "rgb_array"]
    assert par.metadata["render_fps"] > 0 and par.metadata["is_parallelizable"]
    aec = swarm_env.env(n_agents=4, topology="dense")
    assert isinstance(aec, pettingzoo.AECEnv)
    assert isinstance(aec.unwrapped, RangeOnlyDispersion)
    assert aec.possible_agents == ["agent_0", "agent_1", "agent_2", "agent_3"]


def test_registry_makes_both_apis():
    par = pettingzoo.make("parallel", ENV_ID, n_agents=6, max_cycles=7)
    assert isinstance(par, RangeOnlyDispersion)
    assert par.options.n_agents == 6 and par.max_cycles == 7
    aec = pettingzoo.make("aec", ENV_ID, dim=3)
    assert isinstance(aec, pettingzoo.AECEnv) and aec.unwrapped.options.dim == 3


def test_spaces_are_cached_float32_and_per_agent():
    par = swarm_env.parallel_env(n_agents=6, history=2)
    for agent in par.possible_agents:
        assert par.observation_space(agent) is par.observation_space(agent)
        assert par.action_space(agent) is par.action_space(agent)
        assert par.observation_space(agent).dtype == np.float32
        assert par.action_space(agent).dtype == np.float32
    a, b = par.possible_agents[:2]
    assert par.action_space(a) is not par.action_space(b)  # seeding one does not seed the other
    # sorted: 5 slots + count per frame, 3 frames, 2 past requests of dim 2.
    assert par.observation_space(a).shape == (3 * 6 + 2 * 2,)
    assert par.state_space.shape == (12,) and par.state_space.dtype == np.float32
    assert swarm_env.parallel_env(obs_mode="histogram", bins=5).observation_space(a).shape == (7,)
    assert swarm_env.parallel_env(action_type="discrete").action_space(a).n == 9
    assert swarm_env.parallel_env(action_type="angle").action_space(a).shape == (1,)
    assert swarm_env.parallel_env(dim=3).action_space(a).shape == (3,)


@pytest.mark.slow
def test_import_is_light():
    code = "import sys, swarm_env; print('pygame' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


def test_the_public_names_come_from_their_modules():
    from swarm_env.envs import pettingzoo
    from swarm_env.options import EnvOptions
    from swarm_env.task import actions, observations, rewards, topologies

    assert swarm_env.parallel_env is pettingzoo.parallel_env and swarm_env.env is pettingzoo.env
    assert swarm_env.raw_env is pettingzoo.raw_env and swarm_env.EnvOptions is EnvOptions
    assert swarm_env.TOPOLOGIES is topologies.TOPOLOGIES and "geometric" in swarm_env.TOPOLOGIES
    assert swarm_env.OBSERVATIONS is observations.OBSERVATIONS
    assert swarm_env.REWARDS is rewards.REWARDS and swarm_env.ACTIONS is actions.ACTIONS
    assert set(swarm_env.__all__) <= set(dir(swarm_env))
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        swarm_env.nope  # noqa: B018


@pytest.mark.slow
def test_make_vec_env_imports_sb3_on_first_use_only():
    code = (
        "import sys, swarm_env\n"
        "assert 'stable_baselines3' not in sys.modules\n"
        "from swarm_env.envs.sb3.vec_env import make_vec_env\n"
        "assert swarm_env.make_vec_env is make_vec_env\n"
    )
    pytest.importorskip("stable_baselines3")
    subprocess.run([sys.executable, "-c", code], check=True)
    code = "import sys\nsys.modules['stable_baselines3'] = None\nimport swarm_env\n"
    code += "swarm_env.make_vec_env\n"  # as if SB3 were not installed
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 1 and 'pip install "swarm-env[train]"' in out.stderr


@pytest.mark.slow
def test_make_torchrl_env_imports_torchrl_on_first_use_only():
    """``import swarm_env`` imports no TorchRL; without it, ``swarm_env.make_torchrl_env`` is an
    ImportError naming the extra (where TorchRL is installed, it is the module's function)."""
    code = "import sys\nsys.modules['torchrl'] = None\nimport swarm_env\n"
    code += "assert 'torchrl' not in dir(swarm_env)\nswarm_env.make_torchrl_env\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 1 and 'pip install "swarm-env[recipes]"' in out.stderr
    assert "make_torchrl_env needs TorchRL" in out.stderr
    code = (
        "import sys, swarm_env\n"
        "assert 'torchrl' not in sys.modules and 'torch' not in sys.modules\n"
        "from swarm_env.envs.torchrl import make_torchrl_env\n"
        "assert swarm_env.make_torchrl_env is make_torchrl_env\n"
    )
    pytest.importorskip("torchrl")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_unknown_keyword_is_a_type_error():
    with pytest.raises(TypeError, match="n_agent"):
        swarm_env.parallel_env(n_agent=10)
    with pytest.raises(TypeError):
        swarm_env.env(speed=2)


@pytest.mark.parametrize(
    "options, message",
    [
        ({"n_agents": 1}, r"n_agents must be an integer >= 2"),
        ({"n_agents": 2.5}, r"n_agents must be an integer >= 2"),
        ({"n_agents": True}, r"n_agents must be an integer >= 2"),
        ({"visibility": 0.0}, r"visibility must be finite and > 0"),
        ({"visibility": float("nan")}, r"visibility must be finite and > 0"),
        ({"dim": 4}, r"dim must be 2 or 3"),
        ({"topology": "ring"}, r"topology: unknown topology 'ring'.*mixed"),
        ({"topology": "sparse", "n_agents": 5}, r"'sparse' needs n_agents >= 6"),
        ({"topology": "medium", "n_agents": 3}, r"'medium' needs n_agents >= 4"),
        ({"max_cycles": 0}, r"max_cycles must be an integer >= 1"),
        ({"obs_mode": "raw"}, r"obs_mode must be one of 'sorted', 'histogram'"),
        ({"max_neighbors": 1025}, r"max_neighbors must be an integer in \[1, 1024\]"),
        ({"max_neighbors": 0}, r"max_neighbors must be an integer in \[1, 1024\]"),
        ({"bins": 0}, r"bins must be an integer >= 1"),
        ({"history": -1}, r"history must be an integer >= 0"),
        ({"action_type": "force"}, r"action_type must be one of 'vector', 'angle', 'discrete'"),
        ({"action_type": "angle", "dim": 3}, r"action_type 'angle' needs dim = 2"),
        ({"n_directions": 0}, r"n_directions must be an integer >= 1"),
        ({"compass": "yes"}, r"compass must be True or False"),
        ({"reward": "gain"}, r"reward must be one of 'diameter', 'tree_stretch', 'local'"),
        ({"band_margin": -1e-3}, r"band_margin / band_lock: .*margin must lie in \[0, 0.25\)"),
        ({"band_lock": 0.5}, r"band_margin / band_lock: .*lock must lie in \[0, 0.25\)"),
        ({"render_mode": "ansi"}, r"render_mode must be None, 'human' or 'rgb_array'"),
        ({"render_disks": 1}, r"render_disks must be True or False"),
        ({"render_size": 10}, r"render_size must be an integer >= 64"),
    ],
)
def test_bad_argument_values_are_value_errors(options, message):
    with pytest.raises(ValueError, match=message):
        swarm_env.parallel_env(**options)


def test_mixed_uses_only_possible_classes():
    env = swarm_env.parallel_env(topology="mixed", n_agents=3)
    names = {t.name for t in env.engine.topologies}
    # A connected graph on 3 agents has density >= 2/3: above medium's and sparse's windows.
    assert names == {"complete", "path", "dense"}
    assert {t.name for t in swarm_env.parallel_env(topology="mixed").engine.topologies} == {
        "complete",
        "path",
        "sparse",
        "medium",
        "dense",
    }
