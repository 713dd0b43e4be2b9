"""Every input bounded before work starts: durations, quadrature, path starts, bins,
config files and hyperparameters, each refused at once with one line; and the CLI's parsing of
negative numbers and comma-separated lists."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import swarm_env
from baselines.experiments.bellman import MAX_QUADRATURE, check_bellman
from swarm_env.memory import format_bytes
from swarm_env.options import EnvOptions
from swarm_env.run.cli import main
from swarm_env.sim import kernels, metrics
from swarm_env.task.topologies import get_topology

pytest.importorskip("yaml")

CONFIGS = "training/configs"


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


# -- the command line ---------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["-inf", "-1e308", "-1e-3", "-nan", "-Infinity"])
def test_a_negative_number_in_any_spelling_reaches_the_option(value, tmp_path, capsys):
    # argparse alone took -inf for an option: "expected one argument"
    assert main(["topology", "--range-noise", value, "--out", str(tmp_path / "o")]) == 2
    assert "range_noise must be a finite number >= 0" in _error(capsys)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["activation", "--groups", ""], "--groups: expected comma-separated topology groups"),
        (["topology", "--groups", "path,"], "none empty; got 'path,'"),
        (["topology", "--n-agents", "6,,7"], "none empty; got '6,,7'"),
        (["leaderboard", "--policies", "random,,stay"], "none empty"),
        (["topology", "--runs", str(10**30)], "--runs: expected a positive integer <= 2**63 - 1"),
        (["bench", "--seconds", "1e308"], "(0, 86400] (a day at most)"),
    ],
)
def test_bad_lists_and_sizes_are_one_line_usage_errors(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit:
        main([*argv, "--out", str(tmp_path / "o")] if argv[0] != "bench" else argv)
    assert exit.value.code == 2
    assert message in _error(capsys)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("flag", ["--runs", "--rounds", "--n-agents"])
def test_activation_sizes_past_memory_are_refused_before_work(flag, tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["activation", flag, str(2**62), "--out", str(out)]) == 2
    assert "would need about" in _error(capsys)
    assert not out.exists()


def test_format_bytes_past_float_range():
    assert format_bytes(10**400) == "more than 1e308 EiB"
    assert format_bytes(1536) == "1.5 KiB"


# -- bellman, path starts, the hop diameter -----------------------------------------------------


def test_bellman_bounds_quadrature_and_work():
    check_bellman(400, MAX_QUADRATURE // 64, 0.97)  # the default-sized solve passes
    with pytest.raises(ValueError, match=r"quadrature must be an integer in \[2, 16384\]"):
        check_bellman(400, 100_000, 0.97)
    with pytest.raises(ValueError, match=r"\(M, Q\) = \(4000, 8192\) would evaluate about 6.7e"):
        check_bellman(4000, 8192, 0.97)


def test_a_path_holds_what_fits_within_the_coordinate_bound():
    path = get_topology("path")
    most = path.max_agents()
    path.check(most)
    ends = path.sample(np.random.default_rng(0), 1, most)[0, [0, -1], 0]  # checked coordinates
    assert ends[0] == -ends[-1] and ends[-1] <= 1e5
    with pytest.raises(ValueError, match="topology 'path' holds at most 222,223 agents"):
        path.check(most + 1)
    with pytest.raises(ValueError, match="holds at most"):  # at once, not after a long reset
        swarm_env.parallel_env(n_agents=10**6, topology="path")


def _comb(rng, teeth: int) -> np.ndarray:
    """A tree: a spine on the x axis 0.9 V apart, teeth of random length upward every third
    spine agent (teeth 2.7 V apart, so no other pair is visible)."""
    spine = 3 * teeth
    points = [(0.9 * i, 0.0) for i in range(spine)]
    for t in range(teeth):
        points += [(2.7 * t, 0.9 * k) for k in range(1, 1 + int(rng.integers(0, 60)))]
    return np.asarray(points)[None]


@pytest.mark.slow
def test_the_hop_diameter_of_a_tree_is_that_of_every_search():
    rng = np.random.default_rng(3)
    for teeth in (43, 60, 80):
        pos = _comb(rng, teeth)
        lists = metrics._lists(pos, 1.0)
        assert lists is not None  # large enough for the grid's lists
        n = pos.shape[1]
        assert lists.n_neighbors.sum() // 2 == n - 1  # a tree
        hops, parent, queue = (np.empty(n, dtype=np.int64) for _ in range(3))
        every = max(
            kernels.graph.csr_bfs(lists.indptr, lists.neighbors, 0, s, hops, parent, queue)
            for s in range(n)
        )
        assert metrics.hop_diameter(pos, 1.0)[0] == every
    path = get_topology("path").sample(rng, 2, 5000)
    assert list(metrics.hop_diameter(path, 1.0)) == [4999, 4999]


# -- environment options ------------------------------------------------------------------------


def test_an_environment_past_memory_is_refused_before_allocating():
    with pytest.raises(ValueError, match=r"n_agents=10, bins=1000000000 .* would need about"):
        swarm_env.parallel_env(n_agents=10, obs_mode="histogram", bins=10**9)
    with pytest.raises(ValueError, match="history=1000000000 would need about"):
        EnvOptions(history=10**9)
    assert EnvOptions().memory() < 2**20  # the default swarm: well under a MiB


# -- config files -------------------------------------------------------------------------------

pytest.importorskip("stable_baselines3")

from training.sb3.config_file import (  # noqa: E402
    MAX_CONFIG_BYTES,
    load_config,
    parse_override,
    read_yaml,
)
from training.sb3.rules import ConfigError  # noqa: E402
from training.sb3.yaml_loader import ConfigLoader  # noqa: E402

TINY = """\
algo: ppo
total_timesteps: 64
num_swarms: 1
eval_runs: 2
env: {n_agents: 4, topology: path, max_cycles: 4}
hyperparams: {n_steps: 8, batch_size: 8, learning_rate: 3e-4, gamma: 9.9e-1, n_epochs: 1e0}
"""


def test_yaml_numbers_read_as_a_person_means_them(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    cfg, _ = load_config(path)
    assert cfg.hyperparams["learning_rate"] == 3e-4 and cfg.hyperparams["gamma"] == 0.99
    assert cfg.hyperparams["n_epochs"] == 1 and type(cfg.hyperparams["n_epochs"]) is int
    cfg, _ = load_config(path, None, ["env.n_agents=1.2e1", "env.max_cycles=4e0"])
    assert cfg.env["n_agents"] == 12 and type(cfg.env["n_agents"]) is int
    assert type(cfg.env["max_cycles"]) is int
    with pytest.raises(ConfigError, match="n_agents must be an integer >= 2, got 12.5"):
        load_config(path, None, ["env.n_agents=1.25e1"])
    assert parse_override("hyperparams.learning_rate=3e-4") == (
        ["hyperparams", "learning_rate"],
        3e-4,
    )
    assert read_yaml_text(tmp_path, "a: 10\nb: 1_000\nc: 4.8e2\nd: 1E6\ne: -.5\nf: x1e3") == {
        "a": 10,
        "b": 1000,
        "c": 480.0,
        "d": 1e6,
        "e": -0.5,
        "f": "x1e3",
    }


def read_yaml_text(folder, text: str):
    path = folder / "t.yaml"
    path.write_text(text)
    return read_yaml(path)


@pytest.mark.slow
@settings(derandomize=True, max_examples=200, deadline=None)
@given(value=st.floats(allow_nan=False, allow_infinity=False))
def test_every_float_spelling_reads_back_as_the_number(value):
    import yaml

    for text in (repr(value), f"{value:.17e}", f"{value:.16E}".replace("E+", "E")):
        assert yaml.load(f"x: {text}", Loader=ConfigLoader) == {"x": value}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("algo: ppo\nalgo: a2c\n", "line 2: key 'algo' appears twice in one mapping"),
        ("env:\n  n_agents: 4\n  n_agents: 5\n", "line 3: key 'n_agents' appears twice"),
        ("a: &x [1, 2]\nb: *x\n", r"line 2: YAML aliases \(\*name\) are not accepted"),
        ("a: !!python/object:os.system x\n", "is not valid YAML"),
        ("a: [1\n", "is not valid YAML"),
    ],
)
def test_bad_yaml_is_one_line_naming_the_file(tmp_path, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message) as err:
        read_yaml(path)
    assert str(err.value).startswith(f"config file {path}") and "\n" not in str(err.value)


def test_a_config_that_is_not_a_regular_file_is_refused_unread(tmp_path):
    with pytest.raises(ConfigError, match="config file /dev/zero is not a regular file"):
        load_config("/dev/zero")
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")


def test_an_oversized_config_is_refused_unread(tmp_path):
    path = tmp_path / "huge.yaml"
    path.write_text("#" * (MAX_CONFIG_BYTES + 1))  # comments only: nothing to parse, still too big
    with pytest.raises(ConfigError, match="is larger than 1024 KiB"):
        load_config(path)


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("hyperparams.gamma=5.0", r"hyperparams.gamma must be a finite number in \[0, 1\]"),
        ("hyperparams.gae_lambda=-5", "hyperparams.gae_lambda must be a finite number in"),
        ("hyperparams.clip_range=nan", "hyperparams.clip_range must be a finite number in"),
        ("hyperparams.learning_rate=.inf", "hyperparams.learning_rate must be a finite number"),
        ("hyperparams.learning_rate=0", "hyperparams.learning_rate must be a finite number"),
        ("hyperparams.max_grad_norm=-.inf", "hyperparams.max_grad_norm must be"),
        ("hyperparams.ent_coef=.nan", "hyperparams.ent_coef must be"),
        ("hyperparams.vf_coef=1e308", "hyperparams.vf_coef must be"),
        ("hyperparams.n_steps=0", r"hyperparams.n_steps must be an integer in \[1,"),
        ("hyperparams.batch_size=1", "batch_size must be >= 2 with normalize_advantage"),
        ("hyperparams.policy_kwargs={net_arch: [100000, 100000]}", "10,000,000,000 weights"),
        ("hyperparams.policy_kwargs={net_arch: [64, x]}", "net_arch must be a list of layer"),
        ("hyperparams.policy_kwargs=5", "hyperparams.policy_kwargs must be a mapping, got 5"),
        ("torch_threads=100000", r"torch_threads must be an integer in \[1, "),
        ("total_timesteps=1e308", r"total_timesteps must be an integer in \[0, 1,000,000,000,000"),
        ("seed=1e20", "seed must be an integer in"),
        ("eval_runs=1e12", "eval_runs / eval_rounds: .* would need about"),
        ("num_swarms=1e15", "num_swarms: .* would need about"),
        ("env.bins=1000000000", "bins=1000000000 and history=0 would need about"),
    ],
)
def test_bad_hyperparameters_and_sizes_are_refused_at_load(tmp_path, override, message):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY.replace("{n_agents: 4,", "{obs_mode: histogram, n_agents: 4,"))
    with pytest.raises(ConfigError, match=message) as err:
        load_config(path, None, [override])
    assert "\n" not in str(err.value)


def test_sac_takes_an_automatic_entropy_coefficient():
    cfg, _ = load_config(f"{CONFIGS}/sac.yaml", "tiny", ["hyperparams.ent_coef=auto_0.1"])
    assert cfg.hyperparams["ent_coef"] == "auto_0.1"
    for bad in ("autox", "auto_0", "auto_nan", "auto_-1", "nan"):
        with pytest.raises(ConfigError, match="'auto', 'auto_<initial value in"):
            load_config(f"{CONFIGS}/sac.yaml", "tiny", [f"hyperparams.ent_coef={bad}"])


@pytest.mark.slow
def test_cli_train_refuses_bad_hyperparameters_before_out_is_touched(tmp_path, capsys):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    out = tmp_path / "run"
    argv = ["train", "--config", str(path), "--set", "hyperparams.gamma=5", "--out", str(out)]
    assert main(argv) == 2
    assert "hyperparams.gamma must be a finite number in [0, 1], got 5" in _error(capsys)
    assert not out.exists()


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("hyperparams.lr=.nan", r"hyperparams.lr must be a finite number in \(0, 1\], got nan"),
        ("hyperparams.lambda_=-5", r"hyperparams.lambda_ must be a finite number in \[0, 1\]"),
        ("hyperparams.entropy_coeff=1e308", "hyperparams.entropy_coeff must be"),
        ("torch_threads=100000", r"torch_threads must be an integer in \[1, "),
        ("eval_runs=1e12", "eval_runs / eval_rounds: .* would need about"),
        ("model.fcnet_hiddens=[100000, 100000]", "10,000,000,000 weights"),
        ("seed=1e20", "seed must be an integer <= 4,294,967,295"),
        ("iterations=1e308", "iterations must be an integer <= 1,000,000, got"),
        ("total_timesteps=1e13", "total_timesteps must be an integer <= 1,000,000,000,000"),
    ],
)
def test_rllib_configs_take_the_same_bounds(override, message):
    from training.rllib.config import load_rllib_config

    with pytest.raises(ConfigError, match=message):
        load_rllib_config(f"{CONFIGS}/rllib_ppo.yaml", "tiny", [override])


# -- huge integers and the upper bounds of the physical options ---------------------------------

HUGE = "9" * 5000  # past Python's limit for reading an integer from text (4300 digits)


@pytest.mark.parametrize("text", [HUGE, str(10**400), "0b" + "1" * 70])
def test_a_huge_integer_in_a_config_or_set_is_one_line(text, tmp_path, capsys):
    # A traceback before: "ValueError: Exceeds the limit (4300 digits) for integer string
    # conversion" from inside the YAML reader.
    from training.sb3.config_file import load_config
    from training.sb3.rules import ConfigError

    config = tmp_path / "big.yaml"
    config.write_text(f"algo: ppo\nseed: {text}\nenv: {{n_agents: 4}}\n")
    with pytest.raises(ConfigError, match="line 2: an integer of .* no config key takes one"):
        load_config(config)
    with pytest.raises(ConfigError, match="--set seed: line 1: an integer of"):
        load_config(f"{CONFIGS}/ppo.yaml", "tiny", [f"seed={text}"])
    for argv in (
        ["--config", str(config)],
        ["--config", "ppo", "--setting", "tiny", "--set", f"env.n_agents={text}"],
    ):
        assert main(["train", *argv, "--out", str(tmp_path / "o")]) == 2
        err = _error(capsys)
        assert "an integer of" in err and len(err) < 300, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text", [HUGE, str(10**400), "-" + HUGE])
def test_a_huge_integer_flag_is_one_short_line(text, tmp_path, capsys):
    for argv in (
        ["topology", "--runs", text],
        ["topology", "--n-agents", text],
        ["evaluate", "--policy", "random", "--seed", text],
    ):
        with pytest.raises(SystemExit) as exit:
            main([*argv, "--out", str(tmp_path / "o")])
        assert exit.value.code == 2
        err = _error(capsys)
        assert "characters)" in err and len(err) < 300, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("options", "flags", "message"),
    [
        (
            {"range_noise": 1e308},
            ["--range-noise", "1e308"],
            "range_noise must be at most 1 "
            "(units of V), got 1e+308: noise larger than the visibility radius V makes every "
            "measured range meaningless",
        ),
        ({"range_noise": 1.5}, ["--range-noise", "1.5"], "range_noise must be at most 1"),
        (
            {"range_noise": 10**400},
            None,
            "range_noise must be a finite number >= 0, got an integer of",
        ),
        (
            {"range_noise": 0.1, "noise_margin": 1e308},
            ["--range-noise", "0.1", "--noise-margin", "1e308"],
            "noise_margin must be at most 10, got 1e+308: kappa counts standard deviations",
        ),
        (
            {"range_noise": 0.2, "noise_margin": 5.0},
            ["--range-noise", "0.2", "--noise-margin", "5"],
            "noise_margin * range_noise must be below 1",
        ),
        (
            {"shield": False, "loss_penalty": 1e308},
            None,
            "loss_penalty must be at most 1000, got 1e+308: the diameter reward changes by about 1",
        ),
        ({"n_agents": 10**5000}, None, "n_agents"),
    ],
)
def test_physical_options_have_upper_bounds_that_say_why(options, flags, message, tmp_path, capsys):
    import re

    from swarm_env.sim.dynamics import Dynamics

    with pytest.raises(ValueError, match=re.escape(message)):
        EnvOptions(**options)
    with pytest.raises(ValueError, match=re.escape(message)):
        swarm_env.parallel_env(**options)
    if set(options) <= set(Dynamics.names()):  # the studies' own model, without an env
        with pytest.raises(ValueError, match=re.escape(message)):
            Dynamics(**options)
    if flags:  # the CLI reads the same declaration: the same refusal, one line, status 2
        assert main(["topology", *flags, "--out", str(tmp_path / "o")]) == 2
        assert message.split(",")[0] in _error(capsys)
        assert not (tmp_path / "o").exists()


def test_the_bounds_themselves_are_accepted():
    EnvOptions(range_noise=1.0)
    EnvOptions(range_noise=0.05, noise_margin=10.0)
    EnvOptions(shield=False, loss_penalty=1000.0)
