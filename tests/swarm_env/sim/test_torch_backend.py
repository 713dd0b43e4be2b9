"""The torch backend against numba's: the same episodes bit for bit (PettingZoo env, vector env,
the engine's unobserved rounds, a study), no edge lost under the worst-case and huge requests,
the options that choose it, and the float32 rule at construction."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import swarm_env  # noqa: E402
from swarm_env.engine import Engine  # noqa: E402
from swarm_env.envs.sb3 import make_vec_env  # noqa: E402
from swarm_env.options import EnvOptions  # noqa: E402
from swarm_env.sim import core, torch_backend, torch_view  # noqa: E402
from swarm_env.sim.backend import TorchBackend, choose_backend  # noqa: E402
from swarm_env.sim.band import DEFAULT_BAND  # noqa: E402
from tests.conftest import (  # noqa: E402
    away_from_farthest,
    independent_edges,
    random_tree_configuration,
)


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """One torch thread (on a shared 2-core machine a second one waits on a busy core), and the
    compiled kernels loaded before the first test."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    for backend in ("numba", "torch"):  # load the kernels and torch's operators once, here
        env = swarm_env.parallel_env(n_agents=6, backend=backend)
        env.reset(seed=0)
        env.step({a: env.action_space(a).sample() for a in env.agents})
    yield
    torch.set_num_threads(threads)


def same(a, b) -> bool:
    """Equal bit for bit (arrays by value and dtype, dicts and sequences item by item)."""
    if dataclasses.is_dataclass(a):
        names = [f.name for f in dataclasses.fields(a)]
        return type(a) is type(b) and all(same(getattr(a, k), getattr(b, k)) for k in names)
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)
    return type(a) is type(b) and (a == b or (a != a and b != b))


def run_episodes(kwargs, rounds, seed=3):
    """``rounds`` rounds of ``parallel_env(**kwargs)`` on numba and on torch from the same seeds
    and actions (reset when an episode ends); asserts every output and the positions equal."""
    envs = [swarm_env.parallel_env(**kwargs), swarm_env.parallel_env(backend="torch", **kwargs)]
    assert envs[1].engine.backend.name == "torch"
    assert same(*[e.reset(seed=seed) for e in envs])
    space = envs[0].action_space(envs[0].possible_agents[0])
    space.seed(seed)
    episode = 0
    for _ in range(rounds):
        actions = {a: space.sample() for a in envs[0].agents}
        outs = [e.step(actions) for e in envs]
        assert same(*outs)
        assert same(envs[0].swarms.positions, envs[1].swarms.positions)
        if not envs[0].agents:
            episode += 1
            assert same(*[e.reset(seed=seed + episode) for e in envs])
    return envs


CONFIGS = [
    {},
    {"dim": 3},
    {"action_type": "angle"},
    {"action_type": "discrete", "n_directions": 6},
    {"history": 2},
    {"obs_mode": "histogram", "bins": 8},
    {"activation": 0.5},
    {"activation": "sequential", "dim": 3},
    {"range_noise": 0.02, "noise_margin": 2.0},
    {"range_noise": 0.05, "noise_model": "multiplicative", "dim": 3},
    {"range_noise": 0.05, "noise_model": "quantized"},
    {"shield": False, "max_step": 0.3},
    {"shield": False, "dim": 3, "range_noise": 0.02, "loss_penalty": 1.0},
    {"reward": "local", "topology": "path", "n_agents": 6},
    {"visibility": 50.0, "topology": "dense", "n_agents": 7},
]


@pytest.mark.slow
@pytest.mark.parametrize(
    "kwargs", CONFIGS, ids=lambda kw: ",".join(f"{k}={v}" for k, v in kw.items()) or "default"
)
def test_parallel_env_on_torch_replays_numba_bit_for_bit(kwargs):
    run_episodes(dict(kwargs, max_cycles=40), rounds=100)


def test_a_short_episode_on_torch_replays_numba():
    run_episodes({"n_agents": 6, "max_cycles": 10}, rounds=12)


@pytest.mark.slow
@pytest.mark.parametrize("kwargs", [{}, {"dim": 3, "range_noise": 0.03}, {"activation": 0.3}])
def test_vec_env_on_torch_replays_numba_bit_for_bit(kwargs):
    envs = [make_vec_env(8, agent_infos=True, max_cycles=30, **kwargs)]
    envs.append(make_vec_env(8, agent_infos=True, max_cycles=30, backend="torch", **kwargs))
    for e in envs:
        e.seed(11)
    assert same(*[e.reset() for e in envs])
    rng = np.random.default_rng(5)
    shape = (envs[0].num_envs, *envs[0].action_space.shape)
    for _ in range(70):
        actions = rng.uniform(-1.5, 1.5, shape)
        outs = [e.step(actions) for e in envs]
        for out in outs:
            for info in out[3]:
                info.get("episode", {}).pop("t", None)  # the episode's wall time
        for a, b in zip(*outs, strict=True):
            assert same(a, b)


def engines(**kwargs):
    return Engine(EnvOptions(**kwargs)), Engine(EnvOptions(backend="torch", **kwargs))


def test_unobserved_rounds_equal_numba():
    """``advance`` with and without ``observe`` (the held view between unobserved rounds)."""
    pair = engines(n_agents=8, dim=2)
    states = [e.new_state(6) for e in pair]
    for e, s in zip(pair, states, strict=True):
        e.seed(s, range(6))
        e.reset(s)
    rng = np.random.default_rng(2)
    for t in range(15):
        req = rng.uniform(-2.0, 2.0, (6, 8, 2))
        outs = [e.advance(s, req, observe=t % 3 == 0) for e, s in zip(pair, states, strict=True)]
        assert same(outs[0], outs[1])
        for name in ("positions", "view", "diameter", "edges", "absorbing"):
            assert same(getattr(states[0], name), getattr(states[1], name)), name


def test_inactive_swarms_keep_their_held_farthest():
    """A swarm left out of ``shielded_round`` keeps the held ``farthest`` as numba does."""
    numba = choose_backend(6, 2, 1.0, DEFAULT_BAND)
    on_torch = choose_backend(6, 2, 1.0, DEFAULT_BAND, backend="torch")
    rng = np.random.default_rng(4)
    pos = random_tree_configuration(rng, 4, 6, 2, 1.0, reach=0.9)
    req = rng.standard_normal(pos.shape)
    active = np.array([True, False, True, False])
    results = []
    for backend in (numba, on_torch):
        view = backend.view(pos)
        view.farthest[~active] = 7.0  # what a held view of the swarm says
        out = core.StepResult.empty(np.empty_like(pos))
        diameter = np.zeros(4)
        backend.shielded_round(view, pos, req, active, np.zeros((0, 0), bool), False, out, diameter)
        results.append(out)
    assert same(results[0], results[1])
    assert (results[1].farthest_next[~active] == 7.0).all()


@pytest.mark.slow
@pytest.mark.parametrize("dim", [2, 3])
def test_no_edge_lost_on_torch_under_worst_case_moves(dim):
    """Every agent requests straight away from its farthest neighbour, 300 rounds, and at the
    start requests of 1e300: no float64 edge is ever lost (recomputed with numpy)."""
    engine = Engine(EnvOptions(n_agents=12, dim=dim, backend="torch"))
    state = engine.new_state(16)
    rng = np.random.default_rng(dim)
    starts = random_tree_configuration(rng, 16, 12, dim, 1.0, reach=0.999)
    engine.reset(state, positions={b: starts[b] for b in range(16)})
    edges = independent_edges(state.positions, 1.0)
    for t in range(300):
        req = away_from_farthest(state.positions, 1.0)
        if t < 3:
            req = req * 1e300
        engine.advance(state, req, observe=t % 2 == 0)
        now = independent_edges(state.positions, 1.0)
        assert not (edges & ~now).any(), t
        edges = now
    assert (state.edges_lost == 0).all() and state.connected.all()


def test_no_edge_lost_on_torch_with_a_huge_random_request():
    engine = Engine(EnvOptions(n_agents=9, backend="torch"))
    state = engine.new_state(8)
    engine.seed(state, range(8))
    engine.reset(state)
    rng = np.random.default_rng(9)
    for _ in range(10):
        before = independent_edges(state.positions, 1.0)
        engine.advance(state, rng.standard_normal(state.positions.shape) * 1e200, observe=True)
        assert not (before & ~independent_edges(state.positions, 1.0)).any()
    assert (state.edges_lost == 0).all()


def test_the_options_choose_the_backend():
    assert Engine(EnvOptions()).backend.name == "dense"
    assert Engine(EnvOptions(backend="torch")).backend.name == "torch"
    assert EnvOptions(backend="torch", device=" cpu ").device == "cpu"
    with pytest.raises(ValueError, match="backend must be one of 'numba', 'torch'"):
        EnvOptions(backend="jax")
    with pytest.raises(ValueError, match="backend must be one of 'numba', 'torch'"):
        choose_backend(6, 2, 1.0, DEFAULT_BAND, backend="jax")
    with pytest.raises(ValueError, match="device must be a torch device name"):
        EnvOptions(device="")
    with pytest.raises(ValueError, match="cannot be used by torch"):
        EnvOptions(backend="torch", device="no-such-device")
    if torch.cuda.is_available():
        assert EnvOptions(device="cuda").backend == "torch"
    else:  # a device implies torch, which then says it cannot reach it
        with pytest.raises(ValueError, match="device 'cuda' cannot be used by torch"):
            EnvOptions(device="cuda")
    assert "``backend`` ('numba')" in EnvOptions.docs()
    assert "``device`` ('cpu')" in EnvOptions.docs()


def test_a_study_config_takes_the_backend():
    from baselines.experiments.study import study_engine
    from baselines.experiments.study_config import StudyConfig

    assert study_engine(StudyConfig(runs=1, rounds=2, backend="torch")).backend.name == "torch"


@pytest.mark.slow
def test_a_study_on_torch_equals_numba():
    from baselines.experiments.study import run_topology_study
    from baselines.experiments.study_config import StudyConfig

    results = [
        run_topology_study(StudyConfig(runs=2, rounds=40, backend=b), progress=False)
        for b in ("numba", "torch")
    ]
    for r in results:
        r.pop("seconds")
    assert results[0] == results[1]


def test_a_large_swarm_on_torch_holds_all_pairs_with_the_grid_bits(monkeypatch):
    """From core.GRID_MIN_AGENTS agents numba uses the grid index, torch all pairs: the same
    rounds; and a swarm whose pairs would not fit on the device is refused at construction."""
    n = core.GRID_MIN_AGENTS[2]
    grid, on_torch = engines(n_agents=n, max_cycles=5)
    assert (grid.backend.name, on_torch.backend.name) == ("grid", "torch")
    states = [e.new_state(2) for e in (grid, on_torch)]
    for e, s in zip((grid, on_torch), states, strict=True):
        e.seed(s, [1, 2])
        e.reset(s)
    rng = np.random.default_rng(0)
    for _ in range(4):
        actions = rng.uniform(-1, 1, (2 * n, 2))
        a, b = (e.step(s, actions) for e, s in zip((grid, on_torch), states, strict=True))
        assert same(a.observations, b.observations) and same(a.rewards, b.rewards)
        assert same(states[0].positions, states[1].positions)
    monkeypatch.setattr(torch_backend, "device_bytes", lambda device: 1000)
    with pytest.raises(ValueError, match="grid index .* numba's only"):
        EnvOptions(n_agents=n, backend="torch")


def test_float32_is_refused_without_a_float32_band_and_runs_with_one():
    with pytest.raises(ValueError, match="band_margin=0.0125"):
        TorchBackend(6, 2, 1.0, DEFAULT_BAND, dtype=torch.float32)
    with pytest.raises(ValueError, match="dtype must be"):
        TorchBackend(6, 2, 1.0, DEFAULT_BAND, dtype=torch.float16)
    band = torch_view.FLOAT32_BAND
    backend = TorchBackend(6, 2, 1.0, band, dtype=torch.float32)
    rng = np.random.default_rng(1)
    pos = random_tree_configuration(rng, 8, 6, 2, 1.0, reach=0.95).astype(np.float32)
    pos = pos.astype(np.float64)
    view = backend.view(pos)
    for _ in range(50):
        out = core.StepResult.empty(np.empty_like(pos))
        diameter = np.zeros(8)
        req = away_from_farthest(pos, 1.0)
        everyone = np.zeros((0, 0), bool)
        view = backend.shielded_round(
            view, pos, req, np.ones(8, bool), everyone, True, out, diameter
        )
        assert not (independent_edges(pos, 1.0) & ~independent_edges(out.positions, 1.0)).any()
        pos = out.positions.copy()
    with pytest.raises(ValueError, match="float32 numbers"):
        backend.view(pos + 1e-12)


@pytest.mark.slow
def test_backend_torch_without_torch_is_one_line_and_numba_imports_no_torch():
    code = (
        "import sys\n"
        "sys.modules['torch'] = None\n"
        "from swarm_env.options import EnvOptions\n"
        "EnvOptions(backend='numba')\n"
        "assert 'swarm_env.sim.torch_backend' not in sys.modules\n"
        "try:\n"
        "    EnvOptions(backend='torch')\n"
        "except ValueError as err:\n"
        "    assert 'needs torch' in str(err) and 'pip install' in str(err), err\n"
        "    print('refused')\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "refused", run.stderr
