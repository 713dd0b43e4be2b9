"""Older import path of the topology study, which lives in ``baselines.study`` since 0.2.

The experiment harness belongs with the experiments; ``swarm_env`` is the environment. Importing
names from here still works and warns (DeprecationWarning); this module goes in 0.3.
"""

from __future__ import annotations

import warnings


def __getattr__(name: str):
    import baselines.study as moved  # the one arrow up, for older code (tests/test_layers.py)

    if not hasattr(moved, name):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    warnings.warn(
        f"swarm_env.study.{name} moved to baselines.study.{name}; import it from there "
        "(swarm_env.study goes in 0.3)",
        DeprecationWarning,
        stacklevel=2,
    )
    return getattr(moved, name)
