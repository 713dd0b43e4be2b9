"""Environment steps per second: swarm-env's parallel_env against mpe2's simple_spread_v3.

Both are timed the same way, in one process, through the full PettingZoo Parallel API (dicts of
observations, rewards, terminations, truncations and infos back from every ``step``): random
actions are drawn in advance, episodes never truncate during the run, and a terminated episode
is reset inside the timed loop.

    python examples/bench_vs_mpe.py [--n-agents 10] [--steps 20000] [--mpe-steps 2000]

mpe2 is optional (``pip install mpe2``, or the project's ``bench`` extra). Without it the script
says so, times swarm-env alone and exits 0.
"""

from __future__ import annotations

import argparse
import json

import swarm_env
from swarm_env.bench import env_row, env_steps_per_second


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n-agents", type=int, default=10)
    parser.add_argument("--steps", type=int, default=20_000, help="steps of swarm-env")
    parser.add_argument("--mpe-steps", type=int, default=2_000, help="steps of mpe2")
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
    try:
        from mpe2 import simple_spread_v3
    except ImportError:
        simple_spread_v3 = None
        print("mpe2 is not installed: `pip install mpe2` to compare; timing swarm-env only.")
    if simple_spread_v3 is not None:
        theirs = env_steps_per_second(
            lambda: simple_spread_v3.parallel_env(N=n, max_cycles=10 * args.mpe_steps),
            args.mpe_steps,
            args.seed,
        )
        rows.append(("mpe2.simple_spread_v3", theirs))

    print(f"N = {n} agents, full Parallel API, random actions drawn in advance")
    for name, rate in rows:
        print(f"  {name:24s} {rate:>12,.0f} env steps/s  {rate * n:>14,.0f} agent steps/s")
    if len(rows) == 2:
        print(f"  ratio swarm-env / mpe2: {rows[0][1] / rows[1][1]:,.1f}x")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump([env_row(name, n, rate) for name, rate in rows], fh, indent=2)


if __name__ == "__main__":
    main()
