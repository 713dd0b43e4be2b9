"""One policy for every swarm size: the set network over the neighbours (``NeighbourSet``), the
vector env of several sizes (``MixedSizeVecEnv``), and training across sizes end to end."""

import csv

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

import torch  # noqa: E402

import swarm_env  # noqa: E402
from baselines.experiments.evaluate import evaluate  # noqa: E402
from baselines.experiments.study_config import StudyConfig  # noqa: E402
from swarm_env.envs.sb3 import MixedSizeVecEnv, SwarmVecEnv  # noqa: E402
from training.features import NeighbourSet  # noqa: E402
from training.inputs import (  # noqa: E402
    neighbour_set_inputs,
    packed_neighbour_inputs,
    ranked_inputs,
    row_size,
)
from training.policy.model_policy import ModelPolicy, load_model, run_features  # noqa: E402
from training.sb3.config import TrainConfig, validate  # noqa: E402
from training.sb3.rules import ConfigError  # noqa: E402
from training.sb3.train import train  # noqa: E402

pytestmark = pytest.mark.usefixtures("signing_key")

SLOTS = 8
OPTIONS = {"topology": "mixed", "max_cycles": 15, "history": 1, "max_neighbors": SLOTS}


def _observations(sizes=(6, 9), swarms=2, rounds=3, seed=0):
    """Observations of swarms of several sizes a few random rounds in: every slot count."""
    venv = MixedSizeVecEnv(list(sizes), swarms, **OPTIONS)
    venv.seed(seed)
    obs = venv.reset()
    rng = np.random.default_rng(seed)
    for _ in range(rounds):
        obs, *_ = venv.step(rng.uniform(-1, 1, (venv.num_envs, 2)))
    return obs.astype(np.float64)


def _permute_slots(obs, perm, frame_size=SLOTS + 1, history=1):
    """The same neighbours listed in another order: both frames' slots moved together."""
    out = obs.copy()
    for k in range(history + 1):
        lo = k * frame_size
        out[:, lo : lo + frame_size - 1] = obs[:, lo : lo + frame_size - 1][:, perm]
    return out


def _pad(obs, extra, frame_size=SLOTS + 1, history=1):
    """The same observation with ``extra`` more padding slots in every frame."""
    parts = []
    for k in range(history + 1):
        frame = obs[:, k * frame_size : (k + 1) * frame_size]
        parts += [frame[:, :-1], -np.ones((len(obs), extra)), frame[:, -1:]]
    return np.concatenate([*parts, obs[:, (history + 1) * frame_size :]], axis=1)


def _extractor(frame_size=SLOTS + 1, seed=0, ranked=0, requests=False):
    from gymnasium import spaces

    torch.manual_seed(seed)
    space = spaces.Box(-1.0, 1.0, (2 * frame_size + 2,), np.float32)
    return NeighbourSet(
        space, frame_size=frame_size, history=1, dim=2, hidden=16, ranked=ranked, requests=requests
    )


def _torch_features(extractor, obs):
    with torch.no_grad():
        return extractor(torch.as_tensor(obs, dtype=torch.float32)).numpy()


@pytest.mark.parametrize("requests", [False, True])
def test_the_set_features_ignore_the_order_of_the_neighbours_and_the_padding(requests):
    obs = _observations()
    assert (obs[:, :SLOTS] == -1).any() and (obs[:, :SLOTS] >= 0).sum(axis=1).max() > 3
    extractor = _extractor(requests=requests)
    base = _torch_features(extractor, obs)
    for seed in range(5):
        perm = np.random.default_rng(seed).permutation(SLOTS)
        shuffled = _torch_features(extractor, _permute_slots(obs, perm))
        np.testing.assert_allclose(shuffled, base, rtol=0, atol=1e-6)
    wider = _extractor(SLOTS + 1 + 13, requests=requests)
    wider.load_state_dict(extractor.state_dict())  # phi's weights do not depend on the slots
    np.testing.assert_allclose(_torch_features(wider, _pad(obs, 13)), base, rtol=0, atol=1e-6)
    # ... while the ranges themselves matter: a neighbour moved changes the features.
    moved = obs.copy()
    moved[:, 0] = np.where(moved[:, 0] >= 0, moved[:, 0] * 0.5, moved[:, 0])
    assert np.abs(_torch_features(extractor, moved) - base).max() > 1e-3


def _random_set_observations(agents=300, frame_size=SLOTS + 1, seed=0):
    """``sorted`` observations (history 1) with random ranges and random visible slots, the
    first ten agents with no neighbour and the next ten with every slot visible."""
    rng = np.random.default_rng(seed)
    obs = rng.uniform(0.0, 1.0, (agents, 2 * frame_size + 2))
    visible = rng.uniform(size=(agents, frame_size - 1)) < rng.uniform(size=(agents, 1))
    visible[:10], visible[10:20] = False, True
    for k in range(2):
        lo = k * frame_size
        obs[:, lo : lo + frame_size - 1] = np.where(visible, obs[:, lo : lo + frame_size - 1], -1)
    return obs


@pytest.mark.parametrize(
    ("seed", "ranked", "requests"),
    [
        (0, 0, False),
        (1, 0, False),
        (2, 0, False),
        (3, 3, False),
        (4, 0, True),
        (5, 2, True),
        (6, 0, "scale-free"),
        (7, 2, "scale-free"),
    ],
)
def test_the_packed_forward_equals_the_masked_one(seed, ranked, requests):
    # phi runs on the visible rows only, pooled by segments: the features and their gradients
    # are those of the forward over every slot with the padding masked out.
    obs = torch.as_tensor(_random_set_observations(seed=seed), dtype=torch.float32)
    extractor = _extractor(seed=seed, ranked=ranked, requests=requests)
    packed, masked = extractor(obs), extractor.masked_forward(obs)
    assert (packed[:10, :32] == 0).all()  # no neighbour: both pools are zeros
    np.testing.assert_allclose(packed.detach().numpy(), masked.detach().numpy(), rtol=0, atol=1e-6)
    weights = torch.as_tensor(
        np.random.default_rng(seed).normal(size=packed.shape), dtype=torch.float32
    )
    grads = []
    for out in (packed, masked):
        extractor.zero_grad()
        (out * weights).sum().backward()
        grads.append([p.grad.clone() for p in extractor.parameters()])
    for a, b in zip(*grads, strict=True):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-4, atol=1e-5)


def test_tied_neighbours_share_the_max_gradient_as_the_masked_forward():
    # Two neighbours at the same range, with the same change, give equal rows: their maximum is
    # tied in every feature, and the packed pooling shares its gradient evenly among the ties,
    # as the masked forward's amax does (torch's segment_reduce gave each the whole of it).
    obs = _random_set_observations(seed=3)
    frame_size = SLOTS + 1
    for k in range(2):  # slot 1 := slot 0 in both frames, for the agents that see both
        lo = k * frame_size
        both = (obs[:, lo] >= 0) & (obs[:, lo + 1] >= 0)
        obs[both, lo + 1] = obs[both, lo]
    obs = torch.as_tensor(obs, dtype=torch.float32)
    extractor = _extractor(seed=3)
    size = extractor.features_dim
    weights = torch.as_tensor(
        np.random.default_rng(3).normal(size=(len(obs), size)), dtype=torch.float32
    )
    grads = []
    for forward in (extractor.forward, extractor.masked_forward):
        extractor.zero_grad()
        (forward(obs) * weights).sum().backward()
        grads.append([p.grad.clone() for p in extractor.parameters()])
    for a, b in zip(*grads, strict=True):
        np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-4, atol=1e-5)


def test_the_set_inputs_by_hand():
    # Two neighbours at 0.6 and 0.3 V, before at 0.5 and 0.3: radius (1 - 0.5) / 2 = 0.25.
    new, old = [0.3, -1.0, 0.6, 2 / 5], [0.5, 0.3, -1.0, 2 / 5]
    rows, visible, own = neighbour_set_inputs(np.array([*new, *old, 1.0, 0.0]), 4, 1)
    assert visible.tolist() == [True, False, True]
    # Slot changes pair the slots as listed (the env lists them sorted, so ranks pair up).
    np.testing.assert_allclose(rows, [[0.3, -0.8], [-1.0, 0.0], [0.6, 0.0]], atol=1e-6)
    mean_change = ((0.6 + 0.3) / 2 - (0.5 + 0.3) / 2) / 0.25
    np.testing.assert_allclose(own, [0.6, mean_change, 0.0, 1 / 3, 1.0, 0.0], atol=1e-6)


def test_the_request_rows_by_hand():
    # The observation above, after a request (0.6, -0.8): each row adds the request and each
    # change times it. The packed rows are the visible slots' rows, in slot order.
    new, old = [0.3, -1.0, 0.6, 2 / 5], [0.5, 0.3, -1.0, 2 / 5]
    obs = np.array([*new, *old, 0.6, -0.8])
    rows, visible, own = neighbour_set_inputs(obs, 4, 1, requests=True)
    np.testing.assert_allclose(
        rows,
        [
            [0.3, -0.8, 0.6, -0.8, -0.48, 0.64],
            [-1.0, 0.0, 0.6, -0.8, 0.0, 0.0],
            [0.6, 0.0, 0.6, -0.8, 0.0, 0.0],
        ],
        atol=1e-6,
    )
    np.testing.assert_array_equal(own, neighbour_set_inputs(obs, 4, 1)[2])
    packed, agent, counts, _ = packed_neighbour_inputs(obs[None], 4, 1, requests=True)
    np.testing.assert_array_equal(packed, rows[visible])
    assert agent.tolist() == [0, 0] and counts.tolist() == [2]
    assert _extractor(frame_size=4, requests=True).phi[0].in_features == row_size(1, 2, True) == 6


def test_the_scale_free_request_rows_by_hand():
    # The same frames after a request half as long, (0.3, -0.4): the rows hold its direction
    # and the change over its length (-0.8 / 0.5) times the direction. A tenth as long: the
    # ratio -8 is clipped to -3. A zero request: zeros.
    new, old = [0.3, -1.0, 0.6, 2 / 5], [0.5, 0.3, -1.0, 2 / 5]
    for request, ratio in (([0.3, -0.4], -1.6), ([0.06, -0.08], -3.0)):
        obs = np.array([*new, *old, *request])
        rows, visible, own = neighbour_set_inputs(obs, 4, 1, requests="scale-free")
        np.testing.assert_allclose(
            rows,
            [
                [0.3, -0.8, 0.6, -0.8, 0.6 * ratio, -0.8 * ratio],
                [-1.0, 0.0, 0.6, -0.8, 0.0, 0.0],
                [0.6, 0.0, 0.6, -0.8, 0.0, 0.0],
            ],
            atol=1e-6,
        )
        np.testing.assert_array_equal(own, neighbour_set_inputs(obs, 4, 1)[2])  # raw requests
        packed = packed_neighbour_inputs(obs[None], 4, 1, requests="scale-free")[0]
        np.testing.assert_array_equal(packed, rows[visible])
    rows = neighbour_set_inputs(np.array([*new, *old, 0.0, 0.0]), 4, 1, requests="scale-free")[0]
    np.testing.assert_array_equal(rows[:, 2:], 0.0)


@pytest.mark.parametrize("requests", [1, "yes", None, "Scale-free"])
def test_requests_must_be_a_bool_or_scale_free(requests):
    with pytest.raises(ValueError, match="requests must be true, false or 'scale-free'"):
        _extractor(requests=requests)


def test_the_ranked_rows_are_the_farthest_neighbours_in_rank_order():
    # Sorted frames: now 0.6, 0.3 V (two slots of padding), before 0.5, 0.3, 0.2; radius 0.25.
    new, old = [0.6, 0.3, -1.0, -1.0, 2 / 5], [0.5, 0.3, 0.2, -1.0, 3 / 5]
    obs = np.array([*new, *old, 1.0, 0.0])
    np.testing.assert_allclose(
        ranked_inputs(obs, 5, 1, 3), [0.6, 0.4, 1.0, 0.3, 0.0, 1.0, 0.0, 0.0, 0.0], atol=1e-6
    )
    extractor = _extractor(frame_size=5, ranked=3)
    base = _torch_features(extractor, obs[None])[0]
    assert base.shape == (extractor.features_dim,) == (2 * 16 + 9 + 6,)
    np.testing.assert_allclose(base[32:41], ranked_inputs(obs, 5, 1, 3), rtol=0, atol=1e-6)
    # More padding slots change nothing; the ranked rows read the rank order, the pools do not.
    wider = _extractor(frame_size=5 + 7, ranked=3)
    wider.load_state_dict(extractor.state_dict())
    np.testing.assert_array_equal(_torch_features(wider, _pad(obs[None], 7, 5))[0], base)
    swapped = obs.copy()
    swapped[[0, 1, 5, 6]] = swapped[[1, 0, 6, 5]]  # listed out of rank order, both frames
    moved = _torch_features(extractor, swapped[None])[0]
    np.testing.assert_allclose(moved[:32], base[:32], atol=1e-6)
    assert np.abs(moved[32:41] - base[32:41]).max() > 0.1


@pytest.mark.parametrize("ranked", [-1, 9, 2.0, True])
def test_ranked_beyond_the_slots_is_refused(ranked):
    with pytest.raises(ValueError, match=r"ranked must be an integer in \[0, 8\]"):
        _extractor(ranked=ranked)


@pytest.mark.parametrize(
    ("ranked", "requests"), [(0, False), (4, False), (0, True), (2, "scale-free")]
)
def test_numpy_set_features_equal_torchs(ranked, requests):
    obs = _observations(seed=3)
    extractor = _extractor(seed=3, ranked=ranked, requests=requests)
    features = {
        "name": "NeighbourSet",
        "frame_size": SLOTS + 1,
        "history": 1,
        "dim": 2,
        "ranked": ranked,
        "requests": requests,
        "phi": [
            (
                m.weight.detach().numpy().astype(np.float64),
                m.bias.detach().numpy().astype(np.float64),
            )
            if hasattr(m, "weight")
            else "Tanh"
            for m in extractor.phi
        ],
    }
    np.testing.assert_allclose(
        run_features(features, obs), _torch_features(extractor, obs), rtol=0, atol=1e-6
    )


def test_the_mixed_vec_env_is_each_sizes_own_vec_env_side_by_side():
    mixed = MixedSizeVecEnv([6, 9], [2, 3], **OPTIONS)
    assert mixed.num_envs == 2 * 6 + 3 * 9 and mixed.sizes == [6, 9]
    alone = [SwarmVecEnv(2, n_agents=6, **OPTIONS), SwarmVecEnv(3, n_agents=9, **OPTIONS)]
    mixed.seed(10)
    alone[0].seed(10)
    alone[1].seed(12)  # the next free seeds: no two swarms share one
    obs = mixed.reset()
    np.testing.assert_array_equal(obs, np.concatenate([v.reset() for v in alone]))
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(2 * OPTIONS["max_cycles"] + 1):
        actions = rng.uniform(-1, 1, (mixed.num_envs, 2))
        got = mixed.step(actions)
        want = [alone[0].step(actions[:12]), alone[1].step(actions[12:])]
        for k in range(3):
            np.testing.assert_array_equal(got[k], np.concatenate([w[k] for w in want]))
        returns = [(i["episode"]["r"], i["episode"]["l"]) for i in got[3] if "episode" in i]
        assert returns == [
            (i["episode"]["r"], i["episode"]["l"]) for w in want for i in w[3] if "episode" in i
        ]
        ended += int(got[2][mixed.swarm_starts].sum())
    assert ended == 2 * 5  # every swarm ended its episode twice
    assert mixed.swarm_starts.sum() == 5
    assert mixed.get_attr("n_agents", [0, 11, 12, 38]) == [6, 6, 9, 9]
    assert mixed.get_attr("cycle", [12])[0] == alone[1].get_attr("cycle", [0])[0]
    assert mixed.env_method("state", indices=[13])[0].shape == (9 * 2,)


def test_the_mixed_vec_env_refuses_what_it_cannot_batch():
    with pytest.raises(ValueError, match="set max_neighbors"):
        MixedSizeVecEnv([6, 9], 2, topology="mixed")
    with pytest.raises(ValueError, match="distinct"):
        MixedSizeVecEnv([6, 6], 2, **OPTIONS)
    with pytest.raises(ValueError, match="one per size"):
        MixedSizeVecEnv([6, 9], [2], **OPTIONS)


def _any_size_config(**changes):
    fields = {
        "algo": "ppo",
        "num_swarms": 4,
        "sizes": [6, 9],
        "total_timesteps": 3000,
        "seed": 0,
        "full_radius": True,
        "eval_group": "sparse",
        "eval_runs": 4,
        "checkpoint_every": 0,
        "log_every": 600,
        "env": {"n_agents": 6, **OPTIONS},
        "hyperparams": {
            "n_steps": 8,
            "batch_size": 240,
            "n_epochs": 1,
            "policy_kwargs": {
                "net_arch": [16],
                "features_extractor_class": "NeighbourSet",
                "features_extractor_kwargs": {"hidden": 8, "ranked": 3, "requests": True},
            },
        },
    }
    fields.update(changes)
    return validate(TrainConfig(**fields))


@pytest.fixture(scope="module")
def any_size_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("any-size")
    train(_any_size_config(), out, setting="any-size", progress=False)
    return out


@pytest.mark.slow
def test_a_model_trained_across_sizes_runs_at_any_size_as_sb3_predicts(any_size_model):
    model = load_model(any_size_model / "model.zip")
    assert type(model.policy.features_extractor).__name__ == "NeighbourSet"
    assert model.policy.features_extractor.ranked == 3  # the shipped any-n checks ranked 0
    assert model.policy.features_extractor.requests is True
    policy = ModelPolicy.load(any_size_model / "model.zip")
    assert policy.actor["features"]["ranked"] == 3 and policy.actor["features"]["requests"]
    assert policy.any_size and policy.meta["sizes"] == [6, 9]
    obs = _observations(sizes=(6, 9, 30), seed=5)  # 30: a size it never trained on
    np.testing.assert_allclose(
        policy._act(obs, None),
        model.predict(obs.astype(np.float32), deterministic=True)[0],
        atol=1e-5,
    )
    for n in (20, 200):  # evaluated at sizes it never saw, on the study's runner
        result = evaluate(
            policy, StudyConfig(n_agents=n, runs=2, rounds=5, groups=("sparse",)), progress=False
        )
        assert result["comparison"]["groups"]["sparse"]["policy_median"] > 0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("ranked", 9, r"ranked must be an integer in \[0, 8\]"),
        ("ranked", "3", "ranked must be an integer"),
        ("ranked", 2, "a layer takes 31 inputs where 28 arrive"),
        ("requests", "true", "requests must be true, false or 'scale-free'"),
        ("requests", False, "phi is not two layers over its 2 row inputs"),
    ],
)
def test_a_stored_set_option_that_does_not_fit_is_refused(
    any_size_model, tmp_path, key, value, message
):
    import json
    import zipfile

    with zipfile.ZipFile(any_size_model / "model.zip") as z:
        contents = {name: z.read(name) for name in z.namelist()}
    data = json.loads(contents["data"])
    data["swarm_env"]["actor"]["features_extractor_kwargs"][key] = value
    contents["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(tmp_path / "bad.zip", "w") as z:
        for name, blob in contents.items():
            z.writestr(name, blob)
    with pytest.raises(ValueError, match=message):
        ModelPolicy.load(tmp_path / "bad.zip")


@pytest.mark.slow
def test_training_across_sizes_counts_swarm_episodes(any_size_model):
    with open(any_size_model / "progress.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    # 4 swarms of each of 2 sizes, episodes of 15 rounds: 8 swarm episodes per 15 rounds.
    steps, episodes = int(rows[-1]["timesteps"]), int(rows[-1]["episodes"])
    slots = 4 * (6 + 9)
    assert episodes == 8 * (steps // slots // 15)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"sizes": [6, 6]}, "sizes must be a list of distinct integers >= 2"),
        ({"sizes": [6, 1]}, "sizes must be a list of distinct integers >= 2"),
        ({"sizes": [6, 9], "vec_env": "supersuit"}, "sizes: swarms of several sizes need"),
        ({"env": {"n_agents": 6, "topology": "mixed"}}, "sizes: set env.max_neighbors"),
        (
            {"sizes": [6, 3], "env": {"n_agents": 6, **OPTIONS, "topology": "sparse"}},
            r"sizes: n_agents=3: .*'sparse' needs n_agents >= 6",
        ),
    ],
)
def test_bad_sizes_name_the_key(changes, message):
    with pytest.raises(ConfigError, match=message):
        _any_size_config(**changes)


def test_max_neighbors_beyond_the_swarm_pads():
    env = swarm_env.parallel_env(n_agents=4, topology="complete", max_neighbors=6)
    obs, _ = env.reset(seed=0)
    frame = obs["agent_0"]
    assert frame.shape == (7,) and (frame[3:6] == -1).all() and (frame[:3] >= 0).all()


@pytest.mark.slow
def test_the_shipped_any_size_model_acts_as_sb3_at_sizes_it_never_trained_on():
    path = "training/models/any-n/model.zip"
    policy = ModelPolicy.load(path)
    assert policy.any_size and policy.options["max_neighbors"] == 24
    model = load_model(path)  # SB3's own load: a file this repository ships
    venv = MixedSizeVecEnv(
        [10, 50, 130], 2, **dict(OPTIONS, max_neighbors=24, history=policy.options["history"])
    )
    venv.seed(1)
    obs = venv.reset()
    for _ in range(3):
        obs, *_ = venv.step(model.predict(obs, deterministic=True)[0])
    np.testing.assert_allclose(
        policy._act(obs.astype(np.float64), None),
        model.predict(obs, deterministic=True)[0],
        atol=1e-5,
    )
    for n in (10, 50, 1000):
        policy.check_setting(n, 2)
    with pytest.raises(ValueError, match="trained in dim 2"):
        policy.check_setting(50, 3)
