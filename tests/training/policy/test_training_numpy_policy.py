"""The numpy export of a trained actor (``training.policy.numpy_policy``): written, found by
``load_policy`` through its entry point, run exactly, and refused when it is not what it says.

These need neither Ray nor torch: the export is written from plain arrays here. That the arrays
an RLlib run writes act as RLlib's own module does is tested in ``tests/rllib``."""

import io
import json
import zipfile

import numpy as np
import pytest

import swarm_env
from baselines.policies import UnknownPolicyFormat, act_in_env, load_policy
from training.policy import numpy_policy
from training.policy.model_file import env_options

OPTIONS = {"n_agents": 6, "topology": "sparse", "max_cycles": 20, "history": 1}


def _export(folder, seed=0, hidden=(8, 8), full_radius=False, options=OPTIONS):
    """An export with random weights; returns its layers for an independent forward pass."""
    rng = np.random.default_rng(seed)
    env = swarm_env.parallel_env(**options)
    obs = env.observation_space(env.possible_agents[0]).shape[0]
    sizes = [obs, *hidden]
    body = []
    for a, b in zip(sizes[:-1], sizes[1:], strict=True):
        body += [(rng.normal(size=(b, a)), rng.normal(size=b)), "Tanh"]
    mean = (rng.normal(size=(2, sizes[-1])), rng.normal(size=2))
    log_std = (rng.normal(size=(2, sizes[-1])), rng.normal(size=2))
    meta = {"algo": "rllib_ppo", "env": env_options(options), "full_radius": full_radius}
    heads = {"mean": mean, "log_std": log_std}
    numpy_policy.write(folder, body, heads, meta, "gaussian", log_std_clip=0.5)
    return body, mean, log_std


def _forward(body, x):
    for layer in body:
        x = np.tanh(x) if layer == "Tanh" else x @ layer[0].T + layer[1]
    return x


def test_the_export_loads_through_load_policy_and_acts_as_its_arrays_say(tmp_path):
    body, mean, log_std = _export(tmp_path)
    policy = load_policy(str(tmp_path))
    assert policy.describe() == str(tmp_path)
    x = np.random.default_rng(1).normal(size=(50, policy.obs_size))
    latent = _forward(body, x)
    expected = np.clip(latent @ mean[0].T + mean[1], -1.0, 1.0)
    assert (np.abs(latent @ mean[0].T + mean[1]) > 1).any()  # the clip is exercised
    np.testing.assert_allclose(policy._act(x, None), expected, rtol=0, atol=1e-12)
    # Sampling adds the state-dependent standard deviation, clipped to +-log_std_clip.
    stochastic = numpy_policy.load(tmp_path, deterministic=False)
    noise = np.random.default_rng(7).standard_normal(expected.shape)
    std = np.exp(np.clip(latent @ log_std[0].T + log_std[1], -0.5, 0.5))
    sampled = np.clip(latent @ mean[0].T + mean[1] + std * noise, -1.0, 1.0)
    np.testing.assert_allclose(stochastic._act(x, np.random.default_rng(7)), sampled, atol=1e-12)


def _tanh_normal_export(folder, seed=0, algo="benchmarl_mappo"):
    """A ``tanh_normal`` export (BenchMARL's form) with random weights; returns its layers."""
    rng = np.random.default_rng(seed)
    env = swarm_env.parallel_env(**OPTIONS)
    obs = env.observation_space(env.possible_agents[0]).shape[0]
    body = [(rng.normal(size=(8, obs)), rng.normal(size=8)), "Tanh"]
    loc = (rng.normal(size=(2, 8)), rng.normal(size=2))
    scale = (rng.normal(size=(2, 8)), rng.normal(size=2))
    meta = {"algo": algo, "env": env_options(OPTIONS)}
    numpy_policy.write(folder, body, {"loc": loc, "scale": scale}, meta, "tanh_normal")
    return body, loc, scale


@pytest.mark.parametrize("algo", ["benchmarl_mappo", "benchmarl_masac"])
def test_a_tanh_normal_export_acts_as_torchrls_tanh_normal(tmp_path, algo):
    """The deterministic action is ``tanh(loc)``; a sample is ``tanh(loc + scale * noise)``
    with the scale through TensorDict's ``biased_softplus_1.0`` (0 maps to 1, floor 0.01)."""
    body, loc, scale = _tanh_normal_export(tmp_path, algo=algo)
    assert json.loads((tmp_path / numpy_policy.JSON_NAME).read_text())["algo"] == algo
    policy = load_policy(str(tmp_path))
    x = np.random.default_rng(1).normal(size=(50, policy.obs_size))
    latent = _forward(body, x)
    centre = latent @ loc[0].T + loc[1]
    np.testing.assert_allclose(policy._act(x, None), np.tanh(centre), rtol=0, atol=1e-12)
    raw = latent @ scale[0].T + scale[1]
    std = np.log1p(np.exp(raw + np.log(np.expm1(0.99)))) + 0.01
    noise = np.random.default_rng(7).standard_normal(centre.shape)
    stochastic = numpy_policy.load(tmp_path, deterministic=False)
    np.testing.assert_allclose(
        stochastic._act(x, np.random.default_rng(7)), np.tanh(centre + std * noise), atol=1e-12
    )


def test_the_scale_mapping_maps_zero_to_one_and_keeps_its_floor():
    from training.policy.model_policy import biased_softplus

    np.testing.assert_allclose(biased_softplus(np.array([0.0])), [1.0], atol=1e-12)
    assert biased_softplus(np.array([-50.0]))[0] == pytest.approx(0.01)
    np.testing.assert_allclose(
        biased_softplus(np.array([40.0])), [40.0 + 0.01 + np.log(np.expm1(0.99))]
    )


def test_in_the_environment_it_acts_on_the_environments_own_observation(tmp_path):
    body, mean, _ = _export(tmp_path, full_radius=True)
    policy = numpy_policy.load(tmp_path / numpy_policy.NPZ_NAME)
    env = swarm_env.parallel_env(**OPTIONS)
    observations, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    policy.reset(1, env.options.n_agents, env.options.dim, rng)
    for _ in range(3):
        actions = act_in_env(policy, env, observations, rng)
        for agent, action in actions.items():
            raw = np.clip(
                _forward(body, observations[agent].astype(np.float64)) @ mean[0].T + mean[1], -1, 1
            )
            want = raw / np.linalg.norm(raw)  # full_radius: unit length
            np.testing.assert_allclose(action, want, atol=1e-5)
        observations, *_ = env.step(actions)


def test_other_paths_are_passed_on_to_the_next_loader(tmp_path):
    with pytest.raises(UnknownPolicyFormat):
        numpy_policy.load(tmp_path)  # a folder without an export
    with pytest.raises(UnknownPolicyFormat):
        numpy_policy.load(tmp_path / "model.zip")
    # load_policy then asks the SB3 loader, whose error is the answer.
    with pytest.raises(ValueError, match="model.zip"):
        load_policy(str(tmp_path))


def _rewrite_npz(path, change):
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    change(arrays)
    np.savez(path, **arrays)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda a: a.update(extra=np.zeros(2)), "do not match its description"),
        (lambda a: a.pop("log_std_bias"), "do not match its description"),
        (lambda a: a.update(mean_weight=np.ones((3, 8)), mean_bias=np.ones(3)), "output 2 values"),
        (lambda a: a.update(body_0_weight=np.zeros((8, 5))), "takes 5 inputs where 14 arrive"),
        (lambda a: a.update(mean_bias=np.array([np.nan, 0.0])), "not all finite"),
        (lambda a: a.update(mean_bias=np.array(["a", "b"])), "not floating point"),
    ],
)
def test_arrays_that_do_not_fit_are_refused(tmp_path, change, message):
    _export(tmp_path)
    _rewrite_npz(tmp_path / numpy_policy.NPZ_NAME, change)
    with pytest.raises(ValueError, match=message):
        numpy_policy.load(tmp_path)


def test_pickled_arrays_are_never_loaded(tmp_path):
    _export(tmp_path)
    _rewrite_npz(
        tmp_path / numpy_policy.NPZ_NAME,
        lambda a: a.update(mean_bias=np.array([object(), object()], dtype=object)),
    )
    with pytest.raises(ValueError) as err:
        numpy_policy.load(tmp_path)
    message = str(err.value)  # one line naming the file and the array
    assert "\n" not in message and "allow_pickle" in message
    assert message.startswith(f"{tmp_path / numpy_policy.NPZ_NAME}: array 'mean_bias'")


def test_an_array_claiming_more_than_its_member_holds_is_refused_before_allocating(tmp_path):
    """numpy allocates what an array's header says before it finds the data missing: a header of
    shape (2**43,) float64 (64 TiB) over a few bytes is refused from the header alone."""
    _export(tmp_path)
    npz = tmp_path / numpy_policy.NPZ_NAME
    with zipfile.ZipFile(npz) as archive:
        members = {info.filename: archive.read(info) for info in archive.infolist()}
    header = {"descr": "<f8", "fortran_order": False, "shape": (2**43,)}
    fake = io.BytesIO()
    np.lib.format.write_array_header_1_0(fake, header)
    members["mean_bias.npy"] = fake.getvalue() + bytes(16)  # the magic, the header, 16 bytes
    with zipfile.ZipFile(npz, "w") as archive:
        for name, blob in members.items():
            archive.writestr(name, blob)
    with pytest.raises(ValueError, match=r"array 'mean_bias.npy' claims 70,368,744,177,664 bytes"):
        numpy_policy.load(tmp_path)


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d.update(format="other"), "is not a swarm-env-numpy-actor"),
        (lambda d: d.update(version=2), "version 2"),
        (lambda d: d.update(algo="ppo"), "algo must be one of rllib_ppo"),
        (lambda d: d.update(distribution="beta"), "distribution must be one of gaussian"),
        (lambda d: d.update(distribution="tanh_normal"), "do not match its description"),
        (lambda d: d.update(body=["linear", "Softmax"]), "does not run"),
        (lambda d: d["env"].update(n_agents=1), "invalid"),
        (lambda d: d["env"].update(warp_drive=True), "unknown environment options"),
        (lambda d: d.update(log_std_clip=-1), "log_std_clip"),
    ],
)
def test_descriptions_that_do_not_fit_are_refused(tmp_path, change, message):
    _export(tmp_path)
    path = tmp_path / numpy_policy.JSON_NAME
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message):
        numpy_policy.load(tmp_path)


def test_oversized_files_are_refused_before_reading(tmp_path, monkeypatch):
    _export(tmp_path)
    monkeypatch.setattr(numpy_policy, "MAX_JSON_BYTES", 100)
    with pytest.raises(ValueError, match="over 100 bytes"):
        numpy_policy.load(tmp_path)
    monkeypatch.undo()
    import training.policy.model_file as model_file

    monkeypatch.setattr(model_file, "MAX_MEMBER_BYTES", 64)
    with zipfile.ZipFile(tmp_path / numpy_policy.NPZ_NAME) as z:
        assert max(i.file_size for i in z.infolist()) > 64
    with pytest.raises(ValueError, match="refused before reading it"):
        numpy_policy.load(tmp_path)
