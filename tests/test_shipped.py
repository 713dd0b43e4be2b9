"""The shipped models and configs are found by name in the installed package (importlib.resources
through the entry points), paths still work, and the hints name the extra as this install
needs it."""

from __future__ import annotations

import pytest

from baselines.leaderboard import discover_models, leaderboard_entries, models_found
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
    mine = tmp_path / "ppo"  # a file of that name in the current folder wins
    mine.write_text("algo: ppo\n")
    assert resolve_config(str(mine)) == str(mine)
    assert resolve_config("missing/ppo.yaml") == "missing/ppo.yaml"  # the loader says it is missing
    with pytest.raises(ValueError, match=r"--config 'nope' is neither a file nor a shipped config"
                       r".*\(ppo, rllib_ppo, sac\)"):  # fmt: skip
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
