"""Imitation before reinforcement: DAgger from a range-only teacher into the actor.

A config's ``imitate`` mapping (``training.sb3.config.TrainConfig.imitate``, checked and filled in
by ``training.sb3.config.check_imitate``) trains the actor's mean to copy a teacher's requests
before any reinforcement step::

    imitate: {teacher: probe, iterations: 4, rounds: 200, epochs: 4}

The teacher is a baseline whose next request is a function of the observation window alone
(``training.sb3.config.teachers``; ``probe``: ``baselines.policies.Probe.window_requests``), so it
can label any state the student reaches with what it would do there, from what the student
sees. DAgger (Ross, Gordon and Bagnell, 2011): the teacher drives the training swarms for
``rounds`` rounds and labels every agent's observation; then, ``iterations`` times, the actor
is fitted to every label gathered so far (``epochs`` passes of Adam, ``learning_rate``,
batches of ``batch_size``) and drives the swarms itself for ``rounds`` rounds while the
teacher labels the states it reaches (after the last fit, only to measure). The loss is the
squared error of the actor's mean, each sample weighted by one over its target's squared
length (a probe of 5% of the radius counts as much as a full step); a label the teacher cannot
give (a step of ``probe`` whose equations do not span the space: it would go at random)
weighs 0.

Every iteration writes a row of ``imitation.csv``: ``iteration``, ``samples`` (labels fitted),
``loss`` (the last epoch's mean), and on the swarms the actor then drives, ``agreement`` (the
fraction of agents whose request lies within 10% of the teacher's length of the teacher's),
``median_error`` (the median distance between the two over the teacher's length) and
``wall_s``. What follows is the usual run: ``total_timesteps`` of the algorithm from the imitated
weights (0: none; the model is saved and evaluated as it is).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["IMITATION_FIELDS", "imitate"]

IMITATION_FIELDS = ("iteration", "samples", "loss", "agreement", "median_error", "wall_s")


def _mean_action(model, obs):
    """The actor's mean request for observations ``obs`` (a torch tensor), with its graph."""
    policy = model.policy
    features = policy.extract_features(obs, policy.pi_features_extractor)
    return policy.action_net(policy.mlp_extractor.forward_actor(features))


def _actor_parameters(model) -> list:
    policy = model.policy
    parts = (policy.pi_features_extractor, policy.mlp_extractor.policy_net, policy.action_net)
    return list({id(p): p for part in parts for p in part.parameters()}.values())


class _Labeller:
    """The teacher's requests and their weights for a batch of observations."""

    def __init__(self, teacher, env: dict):
        self.teacher = teacher
        self.slots = (env["max_neighbors"] or env["n_agents"] - 1) + 1
        self.history, self.dim = env["history"], env["dim"]

    def __call__(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        from baselines.policies import frame_radius
        from training.inputs import _frames

        ranges, actions, _, _ = _frames(obs, self.slots, self.history)
        requests = actions.reshape(len(obs), self.history, self.dim)
        radius = frame_radius(ranges[:, 1:])  # of each older frame; 0 for a locked agent
        target, solved = self.teacher.window_requests(ranges, requests, radius)
        length2 = (target * target).sum(axis=-1)
        weight = np.where(solved & (length2 > 0.0), 1.0 / np.where(length2 > 0, length2, 1.0), 0)
        return target, weight


def _rollout(venv, labeller, rounds: int, model, rng) -> tuple[list, np.ndarray]:
    """``rounds`` rounds of the swarms driven by the teacher (``model`` None; a random
    direction where it has no label) or by the actor's mean: ``[obs, target, weight]`` of every
    agent and round, and the actor's requests (None for the teacher)."""
    import torch

    obs = venv.reset()
    seen, acted = [], []
    for _ in range(rounds):
        target, weight = labeller(obs)
        seen.append((obs.astype(np.float32), target.astype(np.float32), weight.astype(np.float32)))
        if model is None:
            action = target.copy()
            blind = weight == 0.0
            away = rng.normal(size=(int(blind.sum()), target.shape[1]))
            action[blind] = away / np.linalg.norm(away, axis=1, keepdims=True)
        else:
            with torch.no_grad():
                action = _mean_action(model, torch.as_tensor(obs)).numpy().astype(np.float64)
            action = np.clip(action, -1.0, 1.0)
            acted.append(action)
        obs, _, _, _ = venv.step(action.astype(np.float32))
    data = [np.concatenate(part) for part in zip(*seen, strict=True)]
    return data, (np.concatenate(acted) if acted else None)


def _fit(model, data: list, spec: dict, rng) -> float:
    """``epochs`` passes of Adam over ``data``; the last epoch's mean loss."""
    import torch

    optimiser = torch.optim.Adam(_actor_parameters(model), lr=spec["learning_rate"])
    obs, target, weight = (torch.as_tensor(a) for a in data)
    n, size = len(obs), spec["batch_size"]
    for _ in range(spec["epochs"]):
        order, total = torch.as_tensor(rng.permutation(n)), 0.0
        for start in range(0, n, size):
            batch = order[start : start + size]
            error = (_mean_action(model, obs[batch]) - target[batch]) ** 2
            loss = (weight[batch, None] * error).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            total += loss.item() * len(batch)
    return total / n


def _agreement(acted: np.ndarray, target: np.ndarray, weight: np.ndarray) -> tuple[float, float]:
    """``(fraction within 10%, median error)``: the actor's requests against the teacher's,
    each distance over the teacher's length, over the labelled samples."""
    labelled = weight > 0.0
    error = np.linalg.norm(acted - target, axis=-1)[labelled] * np.sqrt(weight[labelled])
    if not len(error):
        return float("nan"), float("nan")
    return float((error <= 0.1).mean()), float(np.median(error))


def imitate(model, venv, cfg, out: Path, progress: bool = True) -> dict[str, Any]:
    """Run ``cfg.imitate`` (checked, defaults filled) on ``model``'s actor with the training
    swarms ``venv``; writes ``out/imitation.csv`` and returns the last row with the seconds."""
    from tqdm.auto import tqdm

    from baselines.policies import make_policy
    from training.policy.model_file import env_options
    from training.sb3.run_logs import CsvLog

    spec = cfg.imitate
    labeller = _Labeller(make_policy(spec["teacher"]), env_options(cfg.env))
    rng = np.random.default_rng(cfg.seed)
    start = time.perf_counter()
    log = CsvLog(out / "imitation.csv", IMITATION_FIELDS, append=False)
    bar = tqdm(
        total=spec["iterations"],
        unit="iteration",
        desc=f"imitate {spec['teacher']}",
        disable=not progress,
    )
    try:
        data, _ = _rollout(venv, labeller, spec["rounds"], None, rng)
        for iteration in range(spec["iterations"]):
            loss = _fit(model, data, spec, rng)
            fresh, acted = _rollout(venv, labeller, spec["rounds"], model, rng)
            agreement, error = _agreement(acted, fresh[1], fresh[2])
            row = {
                "iteration": iteration,
                "samples": len(data[0]),
                "loss": loss,
                "agreement": agreement,
                "median_error": error,
                "wall_s": time.perf_counter() - start,
            }
            log.write(
                [f"{row[k]:.6g}" if isinstance(row[k], float) else row[k] for k in IMITATION_FIELDS]
            )
            bar.set_postfix(loss=f"{loss:.4f}", agreement=f"{agreement:.2f}")
            bar.update()
            if iteration < spec["iterations"] - 1:  # the last one's states only measure
                data = [np.concatenate(pair) for pair in zip(data, fresh, strict=True)]
    finally:
        bar.close()
        log.close()
    return dict(row, teacher=spec["teacher"])
