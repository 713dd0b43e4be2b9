"""The W&B output of an SB3 logger: each dump's numbers logged to a W&B run (``wandb: true``).
Imported where SB3 is (``training.sb3.tracking`` itself stays light: run logs import it)."""

from __future__ import annotations

from numbers import Real

from stable_baselines3.common.logger import KVWriter

__all__ = ["WandbOutput"]


class WandbOutput(KVWriter):
    """An SB3 logger output that logs each dump to the W&B ``run`` at the dump's step
    (``run.log(values, step=step)``): the numbers the TensorBoard output writes as scalars (none
    excluded from ``tensorboard``), so both trackers hold the same series."""

    def __init__(self, run):
        self.run = run

    def write(self, key_values, key_excluded, step=0) -> None:
        scalars = {
            key: value
            for key, value in key_values.items()
            if isinstance(value, Real)
            and not isinstance(value, bool)
            and not {"tensorboard", "wandb"} & set(key_excluded.get(key) or ())
        }
        if scalars:
            self.run.log(scalars, step=int(step))

    def close(self) -> None:
        """Nothing to close: ``train`` finishes the run."""
