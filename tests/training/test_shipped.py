"""The shipped models and configs are found by name in the installed package (importlib.resources
through the entry points), paths still work, and the hints name the extra as this install
needs it."""

from __future__ import annotations

import pytest

from baselines.experiments.leaderboard_entries import (
    discover_models,
    leaderboard_entries,
    models_found,
)
from baselines.policies import load_policy, shipped_models
from swarm_env import install
from swarm_env.run.cli import main
from training.shipped import config_names, configs_folder, models_folder, resolve_config


def test_the_shipped_models_are_found_by_name_where_the_package_is():
    found = shipped_models()
    assert set(found) == {"any-n", "sparse-n10", "sparse-n10-unshielded"}
    assert all(path.parent == models_folder() for path in found.values())
    assert [p.name for p in discover_models()] == sorted(found)


def test_a_shipped_model_loads_by_name_and_by_path_alike():
    by_name = load_policy("sparse-n10")
    by_path = load_policy(str(shipped_models()["sparse-n10"] / "model.zip"))
    assert by_name.describe() == "sparse-n10"  # tables name it as it was asked for
    assert by_name.meta == by_path.meta and by_name.obs_size == by_path.obs_size
    for a, b in zip(by_name.actor["body"], by_path.actor["body"], strict=True):
        assert (
            a == b if isinstance(a, str) else all((x == y).all() for x, y in zip(a, b, strict=True))
        )
    assert load_policy("tumble").name == "tumble"  # baselines come first


def test_an_unknown_name_lists_the_baselines_and_the_shipped_models():
    shipped = r"a shipped model \(any-n, sparse-n10, sparse-n10-unshielded\)"
    with pytest.raises(
        ValueError, match=r"unknown policy 'nope'; choose one of random, .*" + shipped
    ):
        load_policy("nope")


def test_configs_are_found_by_name_and_paths_pass_through(tmp_path):
    assert config_names() == ["ppo", "rllib_ppo", "sac"]
    assert resolve_config("ppo") == str(configs_folder() / "ppo.yaml")
    assert resolve_config("rllib_ppo").endswith("rllib_ppo.yaml")
    mine = tmp_path / "ppo"  # a file named ppo, given by its path
    mine.write_text("algo: ppo\n")
    assert resolve_config(str(mine)) == str(mine)
    assert resolve_config("missing/ppo.yaml") == "missing/ppo.yaml"  # the loader says it is missing
    with pytest.raises(
        ValueError,
        match=r"--config 'nope' is neither a file nor a shipped config"
        r".*\(ppo, rllib_ppo, sac\)",
    ):
        resolve_config("nope")


def test_train_refuses_an_unknown_config_name_in_one_line(tmp_path, capsys):
    assert main(["train", "--config", "nope", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "neither a file nor a shipped config" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_the_leaderboard_says_which_models_it_found(tmp_path):
    line = models_found()
    assert line.startswith("3 models shipped with the installed package (")
    assert str(models_folder()) in line and line.endswith(
        "any-n, sparse-n10, sparse-n10-unshielded"
    )
    assert models_found(tmp_path).startswith(f"no models found in {tmp_path}: the leaderboard runs")
    names = [e.name for e in leaderboard_entries(None, tmp_path)]
    assert "any-n" not in names and "random" in names


def test_the_hint_names_the_extra_as_this_install_needs_it(monkeypatch):
    monkeypatch.setattr(install, "editable", lambda: False)
    assert install.extra_hint("train") == 'pip install "swarm-env[train]"'
    monkeypatch.setattr(install, "editable", lambda: True)
    hint = install.extra_hint("train,rllib")
    assert hint.startswith('pip install "swarm-env[train,rllib]"')
    assert 'pip install -c constraints.txt -e ".[train,rllib]"' in hint


def test_this_checkout_is_read_as_an_editable_install():
    assert install.editable()  # the tests run from `pip install -e` (docs/testing.md)


def test_a_file_named_like_a_shipped_config_in_the_working_folder_is_not_used(
    tmp_path, monkeypatch
):
    # `--config ppo` is the shipped config, never a file named ppo in the working folder.
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ppo").write_text("algo: ppo\nseed: 12345\n")
    assert resolve_config("ppo") == str(configs_folder() / "ppo.yaml")
    assert resolve_config("./ppo") == "./ppo"  # the file, by its path
    (tmp_path / "mine.yml").write_text("algo: ppo\n")
    assert resolve_config("mine.yml") == "mine.yml"  # a YAML suffix names a file too


def test_a_bare_name_that_is_only_a_file_here_asks_did_you_mean(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine").write_text("algo: ppo\n")
    with pytest.raises(ValueError, match=r"did you mean ./mine \(a file here\)\?"):
        resolve_config("mine")
    assert main(["train", "--config", "mine", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "did you mean ./mine" in err, err
    assert not (tmp_path / "x").exists()


def test_train_says_first_which_config_file_it_used(tmp_path, monkeypatch, capsys):
    pytest.importorskip("stable_baselines3")
    import training.sb3.train

    def stop(*args, **kwargs):
        raise ValueError("stopped before training")

    monkeypatch.setattr(training.sb3.train, "train", stop)
    monkeypatch.chdir(tmp_path)
    shipped = configs_folder() / "ppo.yaml"
    (tmp_path / "ppo").write_text(shipped.read_text())
    for spec, line in [
        ("ppo", f"swarm-env train: shipped config 'ppo' ({shipped})"),
        ("./ppo", "swarm-env train: config file ./ppo"),
    ]:
        code = main(["train", "--config", spec, "--setting", "tiny", "--out", str(tmp_path / "o")])
        captured = capsys.readouterr()
        assert code == 2 and "stopped before training" in captured.err
        assert captured.out.splitlines()[0] == line


def test_a_folder_named_like_a_shipped_model_or_a_baseline_here_is_not_used(
    tmp_path, monkeypatch, capsys
):
    import shutil

    monkeypatch.chdir(tmp_path)
    for name in ("any-n", "random"):  # a planted folder holding a file that is no model
        (tmp_path / name).mkdir()
        (tmp_path / name / "model.zip").write_bytes(b"not a zip")
    assert load_policy("any-n").describe() == "any-n"  # the shipped one
    assert load_policy("random").name == "random"
    shutil.copytree(shipped_models()["sparse-n10"], tmp_path / "mine")
    assert load_policy("./mine").obs_size == load_policy("sparse-n10").obs_size
    with pytest.raises(ValueError, match=r"did you mean ./mine \(a file or folder here\)\?"):
        load_policy("mine")
    code = main(["evaluate", "--policy", "mine", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "did you mean ./mine" in err
    with pytest.raises(ValueError, match="did you mean ./mine"):
        leaderboard_entries(["mine"])


def test_init_names_a_shipped_model_or_a_path_never_a_folder_here(tmp_path, monkeypatch):
    pytest.importorskip("stable_baselines3")
    from training.sb3.config_file import load_config
    from training.sb3.rules import ConfigError

    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine").mkdir()
    ppo = str(configs_folder() / "ppo.yaml")
    with pytest.raises(ConfigError, match=r"init: 'mine' is not a shipped model .*did you mean"):
        load_config(ppo, "tiny", ["init=mine"])
    assert load_config(ppo, "tiny", ["init=./mine"])[0].init == "./mine"  # a path: train reads it
    assert load_config(ppo, "tiny", ["init=sparse-n10"])[0].init == "sparse-n10"
