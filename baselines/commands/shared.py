"""What the experiments' subcommands share: the size, sampling and dimension flags and
their parsers."""

from __future__ import annotations

import argparse

from swarm_env.run.cli import comma_items, positive_int, seed_int


def baseline_names() -> str:
    """The registered baselines for a help text: ``random, alpha[=A], ballistic, ...``."""
    from baselines.policies import POLICIES

    return ", ".join(f"{name}[=A]" if name == "alpha" else name for name in POLICIES)


def parse_sizes(text: str) -> list[int]:
    from swarm_env.run.cli import MAX_INT, int_at_least, shown_text

    size = int_at_least(2, "distinct integers >= 2")  # MAX_INT at most, however many digits
    items = comma_items(text, "integers like 10 or 10,20,50")  # none empty
    if not all(t.lstrip("+-").replace("_", "").isdigit() for t in items):
        raise argparse.ArgumentTypeError(
            f"expected integers like 10 or 10,20,50, got {shown_text(text)}"
        )
    try:
        sizes = [size(t) for t in items]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected distinct integers >= 2 (at most {MAX_INT}), got {shown_text(text)}"
        ) from None
    if len(set(sizes)) != len(sizes):
        raise argparse.ArgumentTypeError(f"expected distinct integers >= 2, got {text!r}")
    return sizes


def parse_target(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1), got {text!r}") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"the target must lie in (0, 1), got {text!r}")
    return value


def model_text(dynamics) -> str:
    options = dynamics.describe()
    if not options:
        return "the idealised model"
    return "the model with " + ", ".join(f"{k}={v!r}" for k, v in options.items())


def study_size_options(p) -> None:
    """``--runs``, ``--rounds`` and ``--seed`` of the studies that run the topology study."""
    from baselines.experiments.study_config import PAPER_SEED

    p.add_argument("--runs", type=positive_int, default=200, help="runs per group [200]")
    p.add_argument("--rounds", type=positive_int, default=5000, help="rounds per run [5000]")
    p.add_argument("--seed", type=seed_int, default=PAPER_SEED, help=f"base seed [{PAPER_SEED}]")
