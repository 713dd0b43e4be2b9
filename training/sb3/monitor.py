"""The callback that watches an SB3 run: progress rows, checkpoints, evaluations, a progress bar.

``TrainingMonitor`` is the ``BaseCallback`` that ``train`` passes to ``learn``: every
``log_every`` steps a row of ``progress.csv`` (and the trackers), every ``checkpoint_every`` a
signed checkpoint (``training.sb3.checkpoints``), every ``eval_every`` an evaluation
(``training.sb3.run_logs.Evaluator``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from tqdm.auto import tqdm

from swarm_env.files import Folder
from training.policy.model_policy import ModelPolicy
from training.sb3.checkpoints import Checkpoints, atomic_save
from training.sb3.run_logs import (
    EVAL_FIELDS,
    PROGRESS_FIELDS,
    CsvLog,
    cut_log,
    inside,
    write_eval_rows,
    write_progress_row,
)
from training.sb3.wandb_output import WandbOutput

__all__ = ["TrainingMonitor"]


class TrainingMonitor(BaseCallback):
    """Progress CSV, checkpoints, evaluations and the progress bar, by agent steps.

    Args:
        cfg: the run's ``TrainConfig``.
        out: the run folder's path, as the user named it (for messages).
        run: the run folder, held open (``swarm_env.files.Folder``).
        checkpoints: where the signed checkpoints go.
        evaluator: the ``Evaluator`` of the periodic evaluations.
        append: True when a resumed run appends to its CSVs.
        progress: whether to show the progress bar.
        start_wall: the CSVs' clock origin (``time.perf_counter()`` minus the seconds a
            resumed run has already trained).
        key: the checkpoints' signing key.
        run_id: the run's id in the checkpoints' signatures.
        episodes: the swarm episodes already run (a resumed run goes on from them).
        wandb_run: a W&B run that logs every dump too, or None.
    """

    def __init__(
        self,
        cfg,
        out: Path,
        run: Folder,
        checkpoints: Checkpoints,
        evaluator,
        append: bool,
        progress: bool,
        start_wall: float,
        key,
        run_id,
        episodes: int = 0,
        wandb_run=None,
    ):
        super().__init__()
        self.cfg, self.out, self.run_folder = cfg, out, run
        self.checkpoints, self.evaluator = checkpoints, evaluator
        self.append, self.show_progress, self.start_wall = append, progress, start_wall
        self.key, self.run_id = key, run_id
        self.start_episodes, self.wandb_run = episodes, wandb_run

    def _on_training_start(self) -> None:
        if self.wandb_run is not None:  # SB3 configures the logger in `learn`; W&B joins it
            self.logger.output_formats.append(WandbOutput(self.wandb_run))
        env = self.training_env
        self.n_slots = env.num_envs
        n = self.evaluator.meta["env"]["n_agents"]
        # One swarm episode ends where a swarm's first slot does (all its slots end together).
        starts = getattr(env, "swarm_starts", None)
        self.swarm_starts = np.arange(self.n_slots) % n == 0 if starts is None else starts
        self.returns = np.zeros(self.n_slots)
        self.ended_returns: list[float] = []
        self.ended_diameters: list[float] = []
        self.episodes = self.start_episodes  # swarm episodes (a resumed run goes on)
        at = inside(self.run_folder)
        self.progress = CsvLog(
            at / "progress.csv", PROGRESS_FIELDS, self.append, self.out / "progress.csv"
        )
        self.evals = CsvLog(
            at / "evaluations.csv", EVAL_FIELDS, self.append, self.out / "evaluations.csv"
        )
        t = self.num_timesteps
        self.next_log = (t // self.cfg.log_every + 1) * self.cfg.log_every
        every = self.cfg.checkpoint_every
        self.next_ckpt = (t // every + 1) * every if every else None
        self.checkpoint_due = False
        self.rollout_start, self.collecting = t, False
        every = self.cfg.eval_every
        self.next_eval = (t // every + 1) * every if every else None
        self.last_eval = None  # the step of the latest evaluation
        self.last = (t, time.perf_counter(), self._env_seconds())
        self.paused = 0.0  # seconds spent evaluating since the last row
        self.bar = tqdm(
            total=self.cfg.total_timesteps,
            initial=t,
            unit="step",
            unit_scale=True,
            desc=f"train {self.cfg.algo}",
            disable=not self.show_progress,
            smoothing=0.05,
        )

    def _env_seconds(self) -> float:
        return getattr(self.training_env, "env_seconds", 0.0)

    def _on_step(self) -> bool:
        rewards = np.asarray(self.locals["rewards"], dtype=np.float64).reshape(-1)
        dones = np.asarray(self.locals["dones"], dtype=bool).reshape(-1)
        self.returns += rewards
        if dones.any():
            infos = self.locals["infos"]
            for i in np.flatnonzero(dones):
                self.ended_returns.append(self.returns[i])
                if "diameter" in infos[i]:
                    self.ended_diameters.append(infos[i]["diameter"])
            self.returns[dones] = 0.0
            self.episodes += int(dones[self.swarm_starts].sum())
        t = self.num_timesteps
        self.bar.update(self.n_slots)
        if t >= self.next_log:
            self.log_row()
            self.next_log = (t // self.cfg.log_every + 1) * self.cfg.log_every
        if self.next_eval is not None and t >= self.next_eval:
            self.evaluate_now()
            self.next_eval = (t // self.cfg.eval_every + 1) * self.cfg.eval_every
        if self.next_ckpt is not None and t >= self.next_ckpt:
            self.checkpoint_due = True  # saved at the start of the next rollout
            self.next_ckpt = (t // self.cfg.checkpoint_every + 1) * self.cfg.checkpoint_every
        return True

    def _on_rollout_start(self) -> None:
        # A checkpoint is taken between rollouts (after the update): a run resumed from it
        # collects the same rollouts, at the same steps, as one that was never stopped; and
        # every CSV row up to its step is already written.
        t = self.num_timesteps
        self.rollout_start, self.collecting = t, True
        if self.checkpoint_due:
            atomic_save(
                self.model, self.checkpoints.path(f"step_{t:010d}.zip"), self.key, self.run_id
            )
            self.checkpoint_due = False

    def _on_rollout_end(self) -> None:
        self.collecting = False

    def resume_point(self) -> int:
        """The step an interrupted run resumes from: the current rollout's start while it
        is being collected (the weights change only between rollouts), else now."""
        return self.rollout_start if self.collecting else self.num_timesteps

    def log_row(self) -> None:
        t, now, env_s = self.num_timesteps, time.perf_counter(), self._env_seconds()
        t0, then, env_s0 = self.last
        steps = t - t0
        busy = max(now - then - self.paused, 1e-9)
        mean = lambda xs: float(np.mean(xs)) if xs else ""  # noqa: E731
        row = [
            t,
            round(now - self.start_wall, 3),
            round(steps / busy, 1),
            round(steps / max(env_s - env_s0, 1e-9), 1),
            self.episodes,
            mean(self.ended_returns),
            mean(self.ended_diameters),
        ]
        write_progress_row(self.progress, self.logger, row)  # and to the trackers
        self.ended_returns, self.ended_diameters = [], []
        self.last, self.paused = (t, now, env_s), 0.0
        self.bar.set_postfix_str(f"{steps / busy:,.0f} steps/s")

    def evaluate_now(self, compare_with=(), final: bool = False) -> dict:
        start = time.perf_counter()
        policy = ModelPolicy.from_model(self.model, self.evaluator.meta, label="model")
        result = self.evaluator(policy, compare_with)
        t = self.num_timesteps
        if final and self.last_eval == t:
            # An evaluation at this step ran before the last update (total_timesteps a
            # multiple of eval_every): the final model's rows replace it, one row a step.
            self.evals.close()
            at, shown = inside(self.run_folder) / "evaluations.csv", self.out / "evaluations.csv"
            cut_log(at, EVAL_FIELDS, t - 1, shown)
            self.evals = CsvLog(at, EVAL_FIELDS, True, shown)
        write_eval_rows(self.evals, self.logger, t, self.start_wall, result)
        self.last_eval = t
        self.paused += time.perf_counter() - start
        return result

    def _on_training_end(self) -> None:
        self.bar.close()

    def close(self) -> None:
        """Close the bar (ending its line) and the CSVs; safe to call more than once."""
        for name in ("bar", "progress", "evals"):
            if hasattr(self, name):
                getattr(self, name).close()
