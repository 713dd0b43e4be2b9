"""Reinforcement that keeps what imitation taught: a teacher's term in PPO's loss, a slow actor.

A config's ``guide`` mapping (``TrainConfig.guide``, checked and filled in by ``check_guide``)
changes how PPO's updates reach the actor, for a run that starts from an imitated model
(``init``)::

    guide: {teacher: probe, bc_coef: 0.5, bc_anneal: 2000000, actor_learning_rate: 3.0e-5,
            critic_warmup: 200000}

- **A behaviour-cloning term.** Every optimiser step of PPO's update adds to the gradient of
  PPO's loss that of ``c(t) * L_bc``, ``L_bc`` the imitation loss of ``training.sb3.imitation``
  (the squared error of the actor's mean against the teacher's request, each sample weighted by
  one over its target's squared length; a label the teacher cannot give weighs 0) on a minibatch
  of the rollout's own observations, labelled by the teacher when the rollout ends. ``c(t)``
  falls linearly from ``bc_coef`` at step 0 to 0 at ``bc_anneal`` agent steps (0: stays at
  ``bc_coef``). For a Gaussian actor of one standard deviation for all the term is, up to a
  constant, the KL divergence of the actor from a Gaussian of the same width around the
  teacher's request. It is added after SB3 clips the gradient's norm.
- **A slower actor.** The actor's parameters (the features extractor, which the critic shares,
  the policy MLP, the action layer and ``log_std``) move by ``actor_learning_rate / lr`` of
  Adam's step (a step of Adam is proportional to its learning rate, so this is Adam with that
  learning rate for them); the value MLP and head move at the full ``learning_rate``.
- **A critic warm-up.** For the first ``critic_warmup`` agent steps the actor does not move at
  all: the value head learns the imitated policy's returns before any advantage moves the
  policy.

Both work through hooks on the one optimiser SB3 builds (``register_step_pre_hook`` and
``register_step_post_hook``), registered when learning starts, so a checkpoint is an ordinary
PPO zip and a resumed run, whose step count is its checkpoint's, goes on where the schedules
were. ``log_std_init`` in ``policy_kwargs`` sets the exploration noise; with ``init`` it
replaces the initial model's ``log_std`` (``training.sb3.train._make_model``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from training.sb3.rules import (
    ConfigError,
    _integer,
    _number,
    _optional,
    check_rules,
    check_teacher,
    check_teacher_setting,
)

__all__ = ["GUIDE_DEFAULTS", "GuideCallback", "bc_coefficient", "bc_loss", "check_guide"]

GUIDE_DEFAULTS: dict[str, Any] = {
    "teacher": "probe",
    "bc_coef": 1.0,
    "bc_anneal": 0,
    "bc_batch_size": 4096,
    "actor_learning_rate": None,
    "critic_warmup": 0,
}
"""The keys of ``guide`` and the values a missing one takes (``actor_learning_rate`` None: the
actor moves at PPO's ``learning_rate``)."""

_GUIDE_RULES = {
    "bc_coef": _number(0.0, 1e6),
    "bc_anneal": _integer(0),
    "bc_batch_size": _integer(1),
    "critic_warmup": _integer(0),
    "actor_learning_rate": _optional(_number(0.0, 1.0, low_open=True)),
}


def check_guide(cfg, teachers: list[str], options: Any) -> dict[str, Any]:
    """``cfg.guide`` with its defaults filled in; ConfigError naming the key it refuses.
    ``teachers``: the names ``teacher`` may take (``training.sb3.config.teachers``);
    ``options``: the ``EnvOptions`` of ``cfg.env``, which the teacher must be able to label."""
    given = cfg.guide
    unknown = sorted(set(given) - set(GUIDE_DEFAULTS))
    if unknown:
        raise ConfigError(f"guide.{unknown[0]}: unknown key; known: {', '.join(GUIDE_DEFAULTS)}")
    spec = {**GUIDE_DEFAULTS, **given}
    check_teacher("guide", spec["teacher"], teachers)
    check_rules(spec, _GUIDE_RULES, "guide.")
    if spec["actor_learning_rate"] is not None:
        spec["actor_learning_rate"] = float(spec["actor_learning_rate"])
    spec["bc_coef"] = float(spec["bc_coef"])
    if cfg.algo != "ppo":
        raise ConfigError(f"guide: shapes PPO's updates, not {cfg.algo!r}'s")
    check_teacher_setting("guide", spec["teacher"], options, cfg.full_radius)
    if not isinstance(cfg.hyperparams.get("learning_rate", 3e-4), int | float):
        raise ConfigError("guide: needs a constant hyperparams.learning_rate (a number)")
    return spec


def bc_coefficient(spec: dict, timesteps: int) -> float:
    """``c(t)``: ``bc_coef`` falling linearly to 0 at ``bc_anneal`` agent steps (0: constant)."""
    if spec["bc_anneal"] <= 0:
        return spec["bc_coef"]
    return spec["bc_coef"] * max(0.0, 1.0 - timesteps / spec["bc_anneal"])


def bc_loss(mean, target, weight):
    """The imitation loss of ``training.sb3.imitation._fit``: ``mean(weight * (mean -
    target)^2)`` over the samples and the action's components (torch tensors); 0 exactly when
    the actor's mean is the teacher's request wherever the weight is not 0."""
    return (weight[:, None] * (mean - target) ** 2).mean()


def actor_parameters(policy) -> list:
    """The parameters the actor's mean and noise depend on (the shared features extractor
    among them), each once."""
    parts = [policy.pi_features_extractor, policy.mlp_extractor.policy_net, policy.action_net]
    params = [p for part in parts for p in part.parameters()]
    if hasattr(policy, "log_std"):
        params.append(policy.log_std)
    return list({id(p): p for p in params}.values())


def _callback_base():
    from stable_baselines3.common.callbacks import BaseCallback

    return BaseCallback


class GuideCallback(_callback_base()):
    """The SB3 callback that runs ``guide`` (the module docstring): labels each rollout's
    observations when it ends, and hooks PPO's optimiser while learning runs."""

    def __init__(self, spec: dict, env: dict, learning_rate: float, seed: int = 0):
        super().__init__(verbose=0)
        from baselines.policies import make_policy
        from training.sb3.imitation import _Labeller

        self.spec = spec
        self.labeller = _Labeller(make_policy(spec["teacher"]), env)
        self.learning_rate = float(learning_rate)
        self.rng = np.random.default_rng(seed)
        self.data: tuple | None = None
        self.handles: list = []
        self.saved: list = []
        self.bc_losses: list[float] = []

    # -- SB3's callback interface

    def _on_training_start(self) -> None:
        optimiser = self.model.policy.optimizer
        self.actor = actor_parameters(self.model.policy)
        self.handles = [
            optimiser.register_step_pre_hook(self._before_step),
            optimiser.register_step_post_hook(self._after_step),
        ]

    def _on_training_end(self) -> None:
        for handle in self.handles:
            handle.remove()
        self.handles = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        """Label the rollout just collected (what PPO's update next trains on)."""
        import torch

        if bc_coefficient(self.spec, self.model.num_timesteps) <= 0.0 or self._frozen():
            self.data = None
            return
        buffer = self.model.rollout_buffer
        obs = buffer.observations.reshape(-1, buffer.observations.shape[-1])
        target, weight = self.labeller(obs)
        keep = weight > 0.0
        self.data = tuple(
            torch.as_tensor(a[keep].astype(np.float32)) for a in (obs, target, weight)
        )
        if self.bc_losses:
            self.logger.record("train/bc_loss", float(np.mean(self.bc_losses)))
            self.logger.record("train/bc_coef", bc_coefficient(self.spec, self.num_timesteps))
            self.bc_losses = []

    # -- the optimiser's hooks

    def _frozen(self) -> bool:
        return self.model.num_timesteps < self.spec["critic_warmup"]

    def _before_step(self, optimiser, args, kwargs) -> None:
        """Add ``c(t)``'s share of the teacher's gradient, then remember the actor's weights."""
        import torch

        coef = bc_coefficient(self.spec, self.model.num_timesteps)
        if self.data is not None and coef > 0.0 and not self._frozen():
            obs, target, weight = self.data
            size = min(self.spec["bc_batch_size"], len(obs))
            if size:
                pick = torch.as_tensor(self.rng.choice(len(obs), size=size, replace=False))
                with torch.enable_grad():
                    from training.sb3.imitation import _mean_action

                    loss = bc_loss(_mean_action(self.model, obs[pick]), target[pick], weight[pick])
                    (coef * loss).backward()
                self.bc_losses.append(float(loss.detach()))
        self.saved = [p.detach().clone() for p in self.actor]

    def _after_step(self, optimiser, args, kwargs) -> None:
        """Scale the actor's step to ``actor_learning_rate`` (0 during the warm-up)."""
        import torch

        if self._frozen():
            scale = 0.0
        elif self.spec["actor_learning_rate"] is None:
            return
        else:
            lr = optimiser.param_groups[0]["lr"] or self.learning_rate
            scale = self.spec["actor_learning_rate"] / lr
        with torch.no_grad():
            for p, old in zip(self.actor, self.saved, strict=True):
                p.copy_(old + scale * (p - old))


def guide_callback(cfg, env: dict) -> GuideCallback:
    """The callback of ``cfg.guide`` (checked) for the environment options ``env``."""
    lr = float(cfg.hyperparams.get("learning_rate", 3e-4))
    return GuideCallback(cfg.guide, env, lr, seed=cfg.seed)
