"""Imitation (``imitate`` in a training config): the probe teacher read from an observation
window, the config's refusals, and a DAgger run's files and repeatability."""

from __future__ import annotations

import json

import numpy as np
import pytest

from baselines.policies import Probe, ProbeCrowd, probe_axes
from swarm_env.envs.sb3.vec_env import SwarmVecEnv
from training.sb3.config import TrainConfig, validate
from training.sb3.imitation import IMITATION_FIELDS, _Labeller
from training.sb3.rules import ConfigError

OPTIONS = {
    "n_agents": 10,
    "topology": "sparse",
    "obs_mode": "sorted",
    "history": 4,
    "max_cycles": 200,
}


@pytest.mark.parametrize("kwargs", [{}, {"away": 2, "crowd": 3}, {"away": 3}])
def test_the_window_teacher_takes_the_steps_probe_takes_on_a_live_swarm(kwargs):
    # Probe.act on each agent's current frame, and the teacher on the whole window the
    # environment keeps: the same request every round, where the step away is solved (where
    # not, probe goes at random and the teacher gives no label); also stepping away from more
    # than the nearest, from a crowd or always.
    venv = SwarmVecEnv(num_swarms=6, **OPTIONS)
    venv.seed(11)
    obs = venv.reset()
    probe, rng = Probe(**kwargs), np.random.default_rng(0)
    probe.reset(6, 10, 2, rng)
    labeller = _Labeller(Probe(**kwargs), {**OPTIONS, "max_neighbors": None, "dim": 2})
    solved_steps = 0
    for t in range(30):
        frames = obs[:, :10].reshape(6, 10, 10)
        acted = probe.act(frames, rng).reshape(60, 2)
        target, weight = labeller(obs)
        if t % 5 < 4:
            np.testing.assert_allclose(target, 0.05 * probe_axes(2)[t % 5][None].repeat(60, 0))
            np.testing.assert_allclose(weight, 400.0)  # 1 / 0.05^2
        else:
            solved = weight > 0
            solved_steps += solved.sum()
            np.testing.assert_allclose(target[solved], acted[solved], atol=1e-5)
            np.testing.assert_allclose(np.linalg.norm(target[solved], axis=1), 1.0)
        obs, _, _, _ = venv.step(acted.astype(np.float32))
    assert solved_steps >= 0.9 * 6 * 60  # six steps away, nearly all of them solved


def _window(requests, positions_of_neighbour):
    """Frames (newest first) of an agent at the origin probing with ``requests`` (oldest
    first) by its certified radius, one neighbour standing still at ``positions_of_neighbour``."""
    pos, ranges, radii = np.zeros(2), [], []
    for request in requests:
        r = np.linalg.norm(positions_of_neighbour - pos)
        ranges.append(r)
        radii.append((1.0 - r) / 2.0)
        pos = pos + np.asarray(request) * radii[-1]
    ranges.append(np.linalg.norm(positions_of_neighbour - pos))
    return (
        np.array(ranges[::-1])[None, :, None],
        np.array(requests[::-1], float)[None],
        np.array(radii[::-1])[None],
    )


def test_a_student_whose_probes_are_a_little_off_is_still_told_where_to_go():
    # Probes of 4% of the radius (not 5%), turned by 10 degrees: each is read as the probe of
    # the schedule nearest it, the next one follows, and after the fourth the step away is
    # solved from the requests as made, within 1 degree of the true opposite bearing.
    turn = np.deg2rad(10.0)
    rotation = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    made = [0.04 * rotation @ axis for axis in probe_axes(2)]
    bearing = np.array([np.cos(2.0), np.sin(2.0)])
    teacher = Probe()
    for last in range(1, 4):
        ranges, requests, radius = _window(made[:last] + [np.zeros(2)] * (4 - last), 0.6 * bearing)
        requests = np.roll(requests, -(4 - last), axis=1)  # the newest is the last probe made
        out, solved = teacher.window_requests(ranges, requests, radius)
        np.testing.assert_allclose(out[0], 0.05 * probe_axes(2)[last])
    out, solved = teacher.window_requests(*_window(made, 0.6 * bearing))
    assert solved[0]
    assert np.degrees(np.arccos(np.clip(out[0] @ -bearing, -1, 1))) < 1.0
    # After a full step, or no request at all, the cycle starts again.
    for first in ([0.9, 0.1], [0.0, 0.0]):
        window = _window(made[:3] + [first], 0.6 * bearing)
        assert np.allclose(teacher.window_requests(*window)[0][0], [0.05, 0.0])


def test_a_window_shorter_than_a_cycle_is_refused():
    with pytest.raises(ValueError, match="history >= 4"):
        Probe().window_requests(np.zeros((1, 4, 3)), np.zeros((1, 3, 2)), np.zeros((1, 3)))


def _config(**changes):
    fields = {
        "algo": "ppo",
        "num_swarms": 4,
        "sizes": [6, 9],
        "total_timesteps": 0,
        "seed": 0,
        "eval_group": "sparse",
        "eval_runs": 4,
        "checkpoint_every": 0,
        "env": {
            "n_agents": 6,
            "topology": "mixed",
            "obs_mode": "sorted",
            "max_neighbors": 8,
            "history": 4,
            "max_cycles": 30,
        },
        "hyperparams": {
            "n_steps": 8,
            "batch_size": 240,
            "n_epochs": 1,
            "policy_kwargs": {
                "net_arch": [16],
                "features_extractor_class": "NeighbourSet",
                "features_extractor_kwargs": {"hidden": 8, "requests": "scale-free"},
            },
        },
        "imitate": {"iterations": 2, "rounds": 12, "epochs": 2, "batch_size": 256},
    }
    fields.update(changes)
    return validate(TrainConfig(**fields))


def test_imitate_fills_in_its_defaults():
    assert _config(imitate={"rounds": 7}).imitate == {
        "teacher": "probe",
        "iterations": 4,
        "rounds": 7,
        "epochs": 4,
        "learning_rate": 1e-3,
        "batch_size": 4096,
    }


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"imitate": {"teacher": "tumble"}}, "imitate.teacher must be one of probe, probe-crowd"),
        ({"imitate": {"teacher": "tumble(eps=1)"}}, "imitate.teacher must be one of probe"),
        ({"imitate": {"teacher": 3}}, "imitate.teacher must be one of probe"),
        ({"imitate": {"teacher": "probe(foo=1)"}}, "imitate.teacher: bad policy 'probe"),
        ({"imitate": {"teacher": "probe(away=0)"}}, r"away must be an integer in \[1, 16\]"),
        ({"imitate": {"epochs": 0}}, r"imitate.epochs must be an integer in \[1, 1,000\]"),
        ({"imitate": {"teachers": "probe"}}, "imitate.teachers: unknown key"),
        ({"imitate": {"learning_rate": -1}}, "imitate.learning_rate must be a finite number"),
        ({"imitate": {"rounds": True}}, "imitate.rounds must be an integer"),
        ({"sizes": [], "env": {"n_agents": 6, "history": 3}}, "env.history >= 4"),
        ({"full_radius": True}, "full_radius false"),
        ({"imitate": {}}, r"total_timesteps must be >= 1 \(0 only with imitate\)"),
        (
            {"imitate": {"iterations": 100, "rounds": 100_000}},
            "imitate: imitate with iterations 100 and rounds 100000 would need about",
        ),
    ],
)
def test_a_bad_imitate_is_refused_by_name(changes, message):
    with pytest.raises(ConfigError, match=message):
        _config(**changes)


@pytest.mark.parametrize("teacher", ["probe-crowd", "probe(away=2, crowd=3)", "probe(eps=0.1)"])
def test_a_teacher_may_be_a_probe_rule_with_its_parameters(teacher):
    assert _config(imitate={"teacher": teacher}).imitate["teacher"] == teacher


def test_imitate_needs_an_on_policy_gaussian_actor():
    with pytest.raises(ConfigError, match="imitate: fits the Gaussian actor of ppo or a2c"):
        _config(algo="sac", hyperparams={})


@pytest.mark.slow
def test_a_dagger_run_writes_its_rows_and_repeats_under_its_seed(tmp_path):
    # Imitation only (total_timesteps 0): a row per iteration, the summary in train.json, the
    # model saved and evaluated as any other; the same config twice gives the same weights.
    import torch

    from training.policy.model_policy import ModelPolicy, load_model
    from training.sb3.train import train

    for run in ("a", "b"):
        train(_config(), tmp_path / run, setting="imitate", progress=False)
    rows = (tmp_path / "a" / "imitation.csv").read_text().splitlines()
    assert rows[0].split(",") == list(IMITATION_FIELDS) and len(rows) == 3
    samples = [int(row.split(",")[1]) for row in rows[1:]]
    slots = 4 * (6 + 9)
    assert samples == [12 * slots, 2 * 12 * slots]  # the teacher's rollout, then the student's
    summary = json.loads((tmp_path / "a" / "train.json").read_text())
    assert summary["imitation"]["teacher"] == "probe" and summary["timesteps"] == 0
    assert (
        "sparse"
        in json.loads((tmp_path / "a" / "evaluation.json").read_text())["comparison"]["groups"]
    )
    first, second = (load_model(tmp_path / run / "model.zip").policy.state_dict() for run in "ab")
    assert all(torch.equal(first[k], second[k]) for k in first)
    assert ModelPolicy.load(tmp_path / "a" / "model.zip").actor["features"]["requests"] == (
        "scale-free"
    )


def test_cli_train_with_imitate_says_what_it_did(tmp_path, capsys):
    # A smoke test of the command's report (the numbers are checked above and below).
    from swarm_env.run.cli import main

    sets = [
        "imitate.iterations=1",
        "imitate.rounds=3",
        "imitate.epochs=1",
        "num_swarms=1",
        "sizes=[6]",
        "eval_runs=2",
        "eval_rounds=5",
    ]
    args = [
        "train",
        "--config",
        "ppo",
        "--setting",
        "any-n",
        "--out",
        str(tmp_path / "run"),
        "--no-progress",
    ]
    assert main(args + [x for s in sets for x in ("--set", s)]) == 0
    out = capsys.readouterr().out
    assert "imitated probe(away=2, crowd=3) (DAgger, 1 iteration): 18 labels" in out
    assert "trained any-n: no ppo step after the imitation (total_timesteps 0)" in out
    assert "imitation.csv" in out.splitlines()[-1]


SHIPPED = "training/models/any-n/model.zip"


@pytest.mark.slow
def test_the_shipped_any_n_makes_its_teachers_requests_on_fresh_swarms():
    # The shipped model, run in numpy on swarms of a size it trained on (10) and of one it never
    # saw (50), against its teacher's (probe-crowd's) labels of the states it reaches: most of
    # its requests lie within 10% of the teacher's length of the teacher's (on its training
    # swarms, after its last iteration, imitation.csv says 78%), and half within 10% at N = 50.
    from swarm_env.envs.sb3.mixed import MixedSizeVecEnv
    from training.policy.model_policy import ModelPolicy

    policy = ModelPolicy.load(SHIPPED)
    options = {k: policy.options[k] for k in ("obs_mode", "max_neighbors", "history", "max_cycles")}
    for n in (10, 50):
        venv = MixedSizeVecEnv([n], 8, **options, topology="mixed")
        venv.seed(5)
        obs = venv.reset()
        labeller = _Labeller(ProbeCrowd(), {**policy.options, "n_agents": n})
        errors = []
        for _ in range(100):
            target, weight = labeller(obs.astype(np.float64))
            acted = policy._act(obs.astype(np.float64), None)
            labelled = weight > 0
            errors.append(
                np.linalg.norm(acted - target, axis=1)[labelled] * np.sqrt(weight[labelled])
            )
            obs, *_ = venv.step(acted.astype(np.float32))
        errors = np.concatenate(errors)
        assert np.mean(errors <= 0.1) >= 0.5, (n, np.mean(errors <= 0.1))


@pytest.mark.slow
def test_the_shipped_any_n_closes_most_of_its_teachers_gap_at_n10_sparse():
    # 400 runs of N = 10 sparse on the seed of the shipped models' fresh-start checks (20260101;
    # neither the leaderboard's held-out seed nor a training or tuning seed): the paired
    # difference to random has its 95% interval above 0, and the share of the random-to-centroid
    # gap closed has its 95% interval above 0.25 (the PPO-trained model's point estimate on the
    # leaderboard) and its estimate within the interval of its teacher, probe-crowd.
    from baselines.experiments.evaluate import compare_policies
    from baselines.experiments.study import run_topology_study
    from baselines.experiments.study_config import StudyConfig
    from baselines.policies import Centroid, RandomDirection
    from training.policy.model_policy import ModelPolicy

    config = StudyConfig(n_agents=10, runs=400, rounds=1000, groups=("sparse",), seed=20260101)
    policies = {
        "random": RandomDirection(),
        "centroid": Centroid(),
        "probe-crowd": ProbeCrowd(),
        "any-n": ModelPolicy.load(SHIPPED),
    }
    studies = {k: run_topology_study(config, progress=False, policy=p) for k, p in policies.items()}
    table = compare_policies(studies, ("sparse",))
    assert table["policies"]["sparse"]["any-n"]["difference_ci95"][0] > 0
    gap = table["gap_closed"]["sparse"]
    assert gap["any-n"]["ci95"][0] > 0.25
    teacher = gap["probe-crowd"]["ci95"]
    assert teacher[0] <= gap["any-n"]["fraction"] <= teacher[1]
