"""Callbacks for Stable-Baselines3 training on the vector env: ``SwarmEvalCallback``."""

from __future__ import annotations

import os
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.vec_env import sync_envs_normalization

from swarm_env.envs.sb3.evaluation import _swarm_layout, evaluate_swarms

__all__ = ["SwarmEvalCallback"]


class SwarmEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` that counts swarms: ``n_eval_episodes`` swarm episodes per
    evaluation through ``evaluate_swarms``, so the mean return and ``best_model`` are chosen
    over swarms, not over ``n_agents`` copies of each swarm's team return.

    ``SwarmEvalCallback(eval_venv, n_eval_episodes=..., eval_freq=..., seed=None, ...)``: the
    arguments of ``EvalCallback`` (``eval_venv`` a ``SwarmVecEnv``; ``render`` is not supported),
    plus ``seed``: when given, every evaluation starts from the same swarms (``venv.seed``), so
    evaluations differ only by the model. Logs ``eval/mean_reward`` and ``eval/mean_ep_length``,
    writes ``evaluations.npz`` under ``log_path`` (one result per swarm episode) and saves
    ``best_model`` under ``best_model_save_path``, as ``EvalCallback`` does.
    """

    def __init__(self, eval_env, *args: Any, seed: int | None = None, **kwargs: Any):
        super().__init__(eval_env, *args, **kwargs)
        if self.render:
            raise ValueError("SwarmEvalCallback does not render; leave render=False")
        _swarm_layout(self.eval_env)
        self.seed = seed

    def _on_step(self) -> bool:
        # SB3's EvalCallback._on_step (2.9.2) with evaluate_swarms for evaluate_policy. SB3 calls
        # evaluate_policy as a global of its module, so a subclass cannot swap it in without
        # patching SB3; tests/swarm_env/envs/test_evaluate_swarms.py says when SB3's step changes
        # under this copy.
        if not (self.eval_freq > 0 and self.n_calls % self.eval_freq == 0):
            return True
        if self.model.get_vec_normalize_env() is not None:
            sync_envs_normalization(self.training_env, self.eval_env)
        returns, lengths = evaluate_swarms(
            self.model, self.eval_env, self.n_eval_episodes, self.deterministic, self.seed
        )
        if self.log_path is not None:
            self.evaluations_timesteps.append(self.num_timesteps)
            self.evaluations_results.append(returns)
            self.evaluations_length.append(lengths)
            np.savez(
                self.log_path,
                timesteps=self.evaluations_timesteps,
                results=self.evaluations_results,
                ep_lengths=self.evaluations_length,
            )
        mean_reward, std_reward = float(np.mean(returns)), float(np.std(returns))
        mean_length = float(np.mean(lengths))
        self.last_mean_reward = mean_reward
        if self.verbose >= 1:
            print(
                f"Eval num_timesteps={self.num_timesteps}, swarm episode_reward="
                f"{mean_reward:.2f} +/- {std_reward:.2f} over {len(returns)} swarm episodes"
            )
        self.logger.record("eval/mean_reward", mean_reward)
        self.logger.record("eval/mean_ep_length", mean_length)
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(self.num_timesteps)
        continue_training = True
        if mean_reward > self.best_mean_reward:
            if self.verbose >= 1:
                print("New best mean reward!")
            if self.best_model_save_path is not None:
                self.model.save(os.path.join(self.best_model_save_path, "best_model"))
            self.best_mean_reward = mean_reward
            if self.callback_on_new_best is not None:
                continue_training = self.callback_on_new_best.on_step()
        if self.callback is not None:
            continue_training = continue_training and self._on_event()
        return continue_training
