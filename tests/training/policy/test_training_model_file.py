"""A saved model is evaluated without running any code from it.

``ModelPolicy.load`` (``swarm-env evaluate --policy X.zip``) reads the zip's JSON and
``policy.pth`` itself: a crafted pickle in the zip is never run, oversized members are refused
before they are inflated, and the numpy actor equals the one SB3's own load gives, bit for bit.
"""

import base64
import contextlib
import json
import pickle
import warnings
import zipfile

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from baselines.experiments.evaluate import evaluate  # noqa: E402
from baselines.experiments.study_config import StudyConfig  # noqa: E402
from baselines.policies import load_policy  # noqa: E402
from swarm_env.run.cli import main  # noqa: E402
from training.policy.model_file import (
    MAX_MEMBER_BYTES,  # noqa: E402
    env_options,  # noqa: E402
)
from training.policy.model_policy import ModelPolicy, extract_actor, load_model  # noqa: E402
from training.sb3.config import TrainConfig, validate  # noqa: E402
from training.sb3.train import train  # noqa: E402

SHIPPED = "training/models/sparse-n10/model.zip"
ENV = {"n_agents": 6, "topology": "sparse", "max_cycles": 20, "history": 1}


# Checkpoints are signed with a key of this test module, not the user's (conftest.py).
pytestmark = pytest.mark.usefixtures("signing_key")


@pytest.fixture(scope="module")
def model_zip(tmp_path_factory):
    """A tiny model trained by the pipeline, RangeChanges features (its extractor is a class,
    so SB3 pickles policy_kwargs)."""
    out = tmp_path_factory.mktemp("run")
    cfg = validate(
        TrainConfig(
            num_swarms=4,
            total_timesteps=800,
            env=dict(ENV),
            checkpoint_every=0,
            eval_runs=2,
            hyperparams={
                "n_steps": 16,
                "batch_size": 96,
                "n_epochs": 1,
                "policy_kwargs": {"net_arch": [16, 16], "features_extractor_class": "RangeChanges"},
            },
        )
    )
    train(cfg, out, progress=False)
    return out / "model.zip"


def members(path):
    with zipfile.ZipFile(path) as z:
        return {name: z.read(name) for name in z.namelist()}


def write_zip(path, contents):
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for name, blob in contents.items():
            z.writestr(name, blob)


def with_data(source, target, change):
    """``source`` rewritten to ``target`` with its ``data`` JSON passed through ``change``."""
    contents = members(source)
    data = json.loads(contents["data"])
    change(data)
    contents["data"] = json.dumps(data).encode()
    write_zip(target, contents)
    return target


class _Payload:
    """Unpickling this runs ``code`` (a pickle's ``__reduce__`` may name any callable)."""

    def __init__(self, code):
        self.code = code

    def __reduce__(self):
        return (exec, (self.code,))


def payload(marker) -> str:
    code = f"open({str(marker)!r}, 'w').write('ran')"
    return base64.b64encode(pickle.dumps(_Payload(code))).decode()


def same_actor(a, b) -> bool:
    """Equal layer for layer, arrays bit for bit (same dtype, same values)."""
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(map(same_actor, a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same_actor(a[k], b[k]) for k in a)
    return a == b


def test_a_crafted_model_evaluates_without_running_its_code(model_zip, tmp_path):
    marker = tmp_path / "code-ran"

    def poison(data):
        data["lr_schedule"][":serialized:"] = payload(marker)
        for item in data.values():  # and every other pickled item
            if isinstance(item, dict) and ":serialized:" in item:
                item[":serialized:"] = payload(marker)

    crafted = with_data(model_zip, tmp_path / "crafted.zip", poison)
    # The hole: SB3's own load unpickles the zip and runs the payload.
    with warnings.catch_warnings(), contextlib.suppress(Exception):
        warnings.simplefilter("ignore")
        load_model(crafted)
    assert marker.exists()
    marker.unlink()

    policy = ModelPolicy.load(crafted)
    assert load_policy(str(crafted)).describe() == str(crafted)
    assert not marker.exists()
    clean = ModelPolicy.load(model_zip)
    assert same_actor(policy.actor, clean.actor) and policy.meta == clean.meta
    code = main(
        [
            "evaluate",
            "--policy",
            str(crafted),
            "--topology",
            "sparse",
            "--n-agents",
            "6",
            "--runs",
            "8",
            "--rounds",
            "10",
            "--workers",
            "1",
            "--no-progress",
            "--out",
            str(tmp_path / "eval"),
        ]
    )
    assert code == 0 and not marker.exists()
    rows = json.loads((tmp_path / "eval" / "evaluate.json").read_text())["comparison"]
    direct = evaluate(
        clean, StudyConfig(n_agents=6, runs=8, rounds=10, groups=("sparse",)), progress=False
    )
    ours = rows["policies"]["sparse"][str(crafted)]
    assert ours == direct["comparison"]["policies"]["sparse"][str(model_zip)]


@pytest.mark.slow
def test_a_zip_bomb_is_refused_before_any_member_is_inflated(model_zip, tmp_path, monkeypatch):
    bomb = tmp_path / "bomb.zip"
    contents = members(model_zip)
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        for name, blob in contents.items():
            if name != "policy.optimizer.pth":
                z.writestr(name, blob)
        with z.open("policy.optimizer.pth", "w") as member:  # 100 MiB of zeros
            for _ in range(100):
                member.write(bytes(2**20))
    assert bomb.stat().st_size < 2 * 2**20 and MAX_MEMBER_BYTES == 64 * 2**20
    opened = []
    real_open = zipfile.ZipFile.open

    def spy(self, name, *args, **kwargs):
        opened.append(getattr(name, "filename", name))
        return real_open(self, name, *args, **kwargs)

    monkeypatch.setattr(zipfile.ZipFile, "open", spy)
    message = r"member 'policy.optimizer.pth' unpacks to 104,857,600 bytes, over the bound"
    with pytest.raises(ValueError, match=message):
        ModelPolicy.load(bomb)
    assert opened == []  # refused from the directory, nothing read
    code = main(["evaluate", "--policy", str(bomb), "--out", str(tmp_path / "o"), "--no-progress"])
    assert code == 2 and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_members_over_the_total_bound_are_refused(model_zip, tmp_path):
    bomb = tmp_path / "many.zip"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        for name, blob in members(model_zip).items():
            z.writestr(name, blob)
        for k in range(5):  # 5 x 60 MiB: each under the member bound, 300 MiB in all
            with z.open(f"extra_{k}.bin", "w") as member:
                for _ in range(60):
                    member.write(bytes(2**20))
    with pytest.raises(ValueError, match=r"unpack to 314,[0-9,]+ bytes, over the bound of"):
        ModelPolicy.load(bomb)


def test_the_shipped_model_loads_without_sb3_to_the_same_actor_and_table():
    safe = ModelPolicy.load(SHIPPED)
    model = load_model(SHIPPED)
    unsafe = ModelPolicy.from_model(model, safe.meta, label=SHIPPED)
    assert same_actor(safe.actor, unsafe.actor) and safe.obs_size == unsafe.obs_size == 22
    x = np.random.default_rng(8).uniform(-1, 1, (500, 22))
    safe.reset(1, 10, 2, np.random.default_rng(0))
    np.testing.assert_array_equal(safe._act(x, None), unsafe._act(x, None))
    np.testing.assert_allclose(
        safe._act(x, None), model.predict(x.astype(np.float32), deterministic=True)[0], atol=1e-5
    )
    config = StudyConfig(n_agents=10, runs=12, rounds=60, groups=("sparse",), seed=20260101)
    ours, theirs = (
        evaluate(p, config, progress=False, compare_with=())["per_run"]["sparse"]
        for p in (safe, unsafe)
    )
    for column in ("final_diameter", "edges_lost", "absorbed_round"):
        np.testing.assert_array_equal(ours[column], theirs[column])


def sb3_model(tmp_path, algo, options, policy_kwargs):
    """An untrained SB3 model saved as the pipeline saves one, but with the swarm_env block of
    the first format (no ``actor`` description): the loader reads policy_kwargs' readable part."""
    import stable_baselines3 as sb3

    from swarm_env.envs.sb3 import make_vec_env

    venv = make_vec_env(2, **options)
    cls = {"ppo": sb3.PPO, "a2c": sb3.A2C, "sac": sb3.SAC, "td3": sb3.TD3}[algo]
    extra = {"n_steps": 8} if algo in ("ppo", "a2c") else {"buffer_size": 100}
    if algo == "ppo":
        extra["batch_size"] = 48
    model = cls("MlpPolicy", venv, policy_kwargs=policy_kwargs, seed=3, device="cpu", **extra)
    model.swarm_env = {
        "algo": algo,
        "env": env_options(options),
        "full_radius": False,
        "setting": "",
        "format": 1,
    }
    path = tmp_path / f"{algo}.zip"
    model.save(path)
    return path


@pytest.mark.parametrize(
    ("algo", "options", "policy_kwargs"),
    [
        ("ppo", {}, None),  # SB3's defaults: Tanh, 64-64
        ("ppo", {}, "relu"),
        ("a2c", {"action_type": "discrete", "n_directions": 5}, "leaky"),
        ("sac", {}, "small"),
        ("td3", {"action_type": "angle"}, "small"),
    ],
)
def test_actor_from_the_readable_policy_kwargs_equals_sb3s(tmp_path, algo, options, policy_kwargs):
    import torch.nn as nn

    kwargs = {
        None: None,
        "relu": {"activation_fn": nn.ReLU, "net_arch": {"pi": [12, 7], "vf": [5]}},
        "leaky": {"activation_fn": nn.LeakyReLU, "net_arch": [9]},
        "small": {"net_arch": [10, 6]},
    }[policy_kwargs]
    options = dict(ENV, **options)
    path = sb3_model(tmp_path, algo, options, kwargs)
    safe = ModelPolicy.load(path)
    model = load_model(path)
    assert same_actor(safe.actor, extract_actor(model))
    x = np.random.default_rng(1).uniform(-1, 1, (64, safe.obs_size))
    safe.reset(1, 6, 2, np.random.default_rng(0))
    expected = model.predict(x.astype(np.float32), deterministic=True)[0]
    if safe.actor["kind"] == "categorical":
        np.testing.assert_array_equal(safe._act(x, None), expected)
    else:
        np.testing.assert_allclose(safe._act(x, None), expected, atol=1e-5)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d["swarm_env"]["env"].update(n_agents=1), "stored environment options are inv"),
        (lambda d: d["swarm_env"]["env"].update(colour=1), "unknown environment options"),
        (lambda d: d["swarm_env"].update(algo="dqn"), "algo must be one of"),
        (
            lambda d: d["swarm_env"]["actor"].update(activation_fn="<class 'os.system'>"),
            "activation \"<class 'os.system'>\" is not one ModelPolicy runs",
        ),
        (
            lambda d: d["swarm_env"]["actor"].update(features_extractor="NatureCNN"),
            "cannot run the features extractor 'NatureCNN'",
        ),
        (
            lambda d: d["swarm_env"]["actor"].update(net_arch=[16, 8]),
            r"layers are \[16, 16\] wide, its stored net_arch says \[16, 8\]",
        ),
        (
            lambda d: d["swarm_env"]["env"].update(n_agents=7),
            r"observes shape \(14,\), its stored environment options give \(16,\)",
        ),
        (lambda d: d.update(use_sde=True), "does not run gSDE"),
    ],
)
def test_stored_options_and_network_are_checked(model_zip, tmp_path, change, message):
    bad = with_data(model_zip, tmp_path / "bad.zip", change)
    with pytest.raises(ValueError, match=message):
        ModelPolicy.load(bad)


def test_a_model_with_unexpected_layers_is_refused(model_zip, tmp_path):
    import io

    import torch

    contents = members(model_zip)
    state = torch.load(io.BytesIO(contents["policy.pth"]), weights_only=True)
    for key, message in [
        ("mlp_extractor.policy_net.1.weight", "are not a plain MLP: \\[0, 1, 2\\]"),  # LayerNorm
        ("mlp_extractor.policy_net.0.scale", "a layer ModelPolicy does not run"),
        ("features_extractor.conv.weight", "a layer ModelPolicy does not run"),
    ]:
        changed = dict(state, **{key: torch.ones(16)})
        blob = io.BytesIO()
        torch.save(changed, blob)
        write_zip(tmp_path / "layers.zip", dict(contents, **{"policy.pth": blob.getvalue()}))
        with pytest.raises(ValueError, match=message):
            ModelPolicy.load(tmp_path / "layers.zip")


def test_a_pickle_in_the_weights_is_refused_in_one_line_of_ours(model_zip, tmp_path, capsys):
    """A pickle that calls something is refused by our reader of the weights before it looks the
    callable up: one line of ours, never torch's advice of weights_only=False."""
    import io

    import torch

    marker = tmp_path / "code-ran"
    contents = members(model_zip)
    blob = io.BytesIO()
    torch.save({"mlp_extractor.policy_net.0.weight": _Payload(f"open({str(marker)!r}, 'w')")}, blob)
    write_zip(tmp_path / "pickled.zip", dict(contents, **{"policy.pth": blob.getvalue()}))
    with pytest.raises(ValueError) as err:
        ModelPolicy.load(tmp_path / "pickled.zip")
    message = str(err.value)
    assert len(message.splitlines()) == 1 and "weights_only" not in message, message
    assert "exec" in message and "refused without importing it" in message, message
    code = main(
        [
            "evaluate",
            "--policy",
            str(tmp_path / "pickled.zip"),
            "--topology",
            "sparse",
            "--n-agents",
            "6",
            "--runs",
            "2",
            "--rounds",
            "2",
            "--no-progress",
            "--out",
            str(tmp_path / "eval"),
        ]
    )
    err_text = capsys.readouterr().err.strip()
    assert code == 2 and len(err_text.splitlines()) == 1 and "weights_only" not in err_text
    assert not marker.exists()
