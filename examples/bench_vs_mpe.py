"""Environment steps per second: swarm-env's parallel_env against mpe2's simple spread.

Both are timed the same way, in one process, through the full PettingZoo Parallel API (dicts of
observations, rewards, terminations, truncations and infos back from every ``step``): random
actions are drawn in advance, episodes never truncate during the run, and a terminated episode
is reset inside the timed loop.

    python examples/bench_vs_mpe.py [--n-agents 10] [--steps 20000] [--mpe-steps 2000]
                                    [--mpe-env auto|simple_spread_v4|simple_spread_v3]

mpe2 is optional (``pip install --no-deps mpe2``: its own pins would replace this project's
pettingzoo and gymnasium). mpe2 1.2 ships
``simple_spread_v4`` and no longer ``simple_spread_v3``, which earlier releases had; ``auto`` (the
default) times the first of the two that imports, v4 first, with its default options besides
``N`` and ``max_cycles``, and the output names the module and mpe2's version. Without mpe2 the
script says so, times swarm-env alone and exits 0; with an mpe2 that imports neither module (or
does not import at all) it says that, with the error, instead of calling mpe2 missing.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import json

import swarm_env
from swarm_env.run.bench import env_row, env_steps_per_second

MPE2_INSTALL = "pip install --no-deps mpe2"
"""How the docs install mpe2 (docs/environment.md): its own pins would replace this project's
pettingzoo and gymnasium."""
SPREAD_NAMES = ("simple_spread_v4", "simple_spread_v3")


def mpe2_version(module=None) -> str:
    version = getattr(module, "__version__", None)
    if version:
        return str(version)
    try:
        return importlib.metadata.version("mpe2")
    except importlib.metadata.PackageNotFoundError:
        return "(version unknown)"


def find_simple_spread(choice: str = "auto"):
    """``(name, module, version, None)`` for mpe2's simple spread, or ``(None, None, None, why)``.

    ``choice`` is ``auto`` (v4, then v3) or one module name. mpe2 counts as missing only when
    ``import mpe2`` fails and no mpe2 distribution is installed."""
    try:
        import mpe2
    except ImportError as exc:
        try:
            version = importlib.metadata.version("mpe2")
        except importlib.metadata.PackageNotFoundError:
            return (
                None,
                None,
                None,
                f"mpe2 is not installed: `{MPE2_INSTALL}` to compare",
            )
        return None, None, None, f"mpe2 {version} is installed but `import mpe2` failed: {exc}"
    version = mpe2_version(mpe2)
    names = SPREAD_NAMES if choice == "auto" else (choice,)
    errors = []
    for name in names:
        module = getattr(mpe2, name, None)
        if module is None:
            try:
                module = importlib.import_module(f"mpe2.{name}")
            except ImportError as exc:
                errors.append(f"{name}: {exc}")
                continue
        return name, module, version, None
    return None, None, None, f"mpe2 {version} is installed, but " + "; ".join(errors)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n-agents", type=int, default=10)
    parser.add_argument("--steps", type=int, default=20_000, help="steps of swarm-env")
    parser.add_argument("--mpe-steps", type=int, default=2_000, help="steps of mpe2")
    parser.add_argument(
        "--mpe-env",
        choices=("auto", *SPREAD_NAMES),
        default="auto",
        help="which mpe2 module to time (auto: simple_spread_v4, else simple_spread_v3)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="also write the rows (swarm-env bench format) here")
    args = parser.parse_args()
    n = args.n_agents

    rows = []
    ours = env_steps_per_second(
        lambda: swarm_env.parallel_env(n_agents=n, max_cycles=10 * args.steps),
        args.steps,
        args.seed,
    )
    rows.append(("parallel_env", ours))
    name, spread, version, why = find_simple_spread(args.mpe_env)
    if spread is None:
        print(f"{why}; timing swarm-env only.")
    else:
        theirs = env_steps_per_second(
            lambda: spread.parallel_env(N=n, max_cycles=10 * args.mpe_steps),
            args.mpe_steps,
            args.seed,
        )
        rows.append((f"mpe2.{name}", theirs))

    print(f"N = {n} agents, full Parallel API, random actions drawn in advance")
    if spread is not None:
        print(f"mpe2 {version}: timing {name} (default options besides N and max_cycles)")
    for label, rate in rows:
        print(f"  {label:24s} {rate:>12,.0f} env steps/s  {rate * n:>14,.0f} agent steps/s")
    if len(rows) == 2:
        print(f"  ratio swarm-env / {rows[1][0]}: {rows[0][1] / rows[1][1]:,.1f}x")
    else:
        print(f"mpe2 not timed; to compare: {MPE2_INSTALL}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump([env_row(label, n, rate) for label, rate in rows], fh, indent=2)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
