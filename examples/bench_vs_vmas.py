"""Agent-steps per second: VMAS's ``dispersion`` beside swarm-env's torch and numba cores, on one
device, in one process.

    python examples/bench_vs_vmas.py [--device cpu|cuda] [--num-envs 1 100 1000 4096]
                                     [--n-agents 10] [--seconds 1.5] [--json FILE]

For each number of environments B, in turn (alternating, so that the machine's drift falls on
all three alike):

- ``vmas``: ``vmas.make_env(scenario="dispersion", num_envs=B, device=..., continuous_actions=True,
  n_agents=N)``, ``env.step`` with random actions in ``[-1, 1]`` drawn on the device (VMAS's
  physics, rewards and observations, float32; no resets: ``dispersion`` never stops stepping);
- ``torch``: swarm-env's observed shielded round on the same device (``swarm-env bench --backend
  torch``: ``torch_round.observed_shielded_step``, float64, the round and the range view);
- ``numba``: the same round on the numba kernels, on the CPU (``--backend numba``).

The two are not the same task: VMAS integrates point-mass physics with landmarks and rewards,
swarm-env runs a range-only round with its exact no-loss shield; the figures say what one step
of each costs at the same B. On the CPU each runs on one thread (torch is set to one; the numba
kernels use one).

VMAS is not a dependency of swarm-env: ``pip install vmas`` (it pulls torch; in an environment
that already has the torch you want, ``pip install vmas`` keeps it). Without it the script says so
and exits 2.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from swarm_env.run.bench_backends import bench_backend_core, torch_device

VMAS_MISSING = "VMAS is not installed: `pip install vmas` to run this comparison"


def bench_vmas(num_envs: int, n: int, device: str, seconds: float, seed: int = 0) -> dict:
    """One row: VMAS ``dispersion`` of ``num_envs`` environments of ``n`` agents on ``device``,
    ``env.step`` with random actions, ``seconds`` after a warm-up."""
    import torch
    import vmas

    dev = torch_device(device)
    before = torch.get_num_threads()
    if dev.type == "cpu":
        torch.set_num_threads(1)
    try:
        env = vmas.make_env(
            scenario="dispersion",
            num_envs=num_envs,
            device=dev,
            continuous_actions=True,
            n_agents=n,
            seed=seed,
        )
        gen = torch.Generator(device=dev)
        gen.manual_seed(seed)

        def one() -> None:
            actions = [
                torch.rand((num_envs, 2), generator=gen, device=dev) * 2.0 - 1.0 for _ in range(n)
            ]
            env.step(actions)

        for _ in range(3):
            one()
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        steps, t0 = 0, time.perf_counter()
        while steps < 2 or time.perf_counter() - t0 < seconds:
            one()
            steps += 1
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)
        elapsed = time.perf_counter() - t0
    finally:
        torch.set_num_threads(before)
    rate = steps * num_envs * n / elapsed
    return {
        "component": "vmas_dispersion",
        "backend": "vmas",
        "vmas_version": getattr(vmas, "__version__", None),
        "device": str(dev),
        "dtype": "float32",
        "num_envs": num_envs,
        "n_agents": n,
        "batch": num_envs,
        "workers": 1,
        "threads": 1 if dev.type == "cpu" else None,
        "steps": steps,
        "seconds": elapsed,
        "agent_steps_per_s": rate,
        "env_steps_per_s": rate / n,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--device", default="cpu", help="torch device of VMAS and torch [cpu]")
    parser.add_argument(
        "--num-envs", type=int, nargs="+", default=[1, 100, 1000, 4096], metavar="B"
    )
    parser.add_argument("--n-agents", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=1.5, help="time per row [1.5]")
    parser.add_argument("--json", help="write the rows as a JSON list to this file")
    args = parser.parse_args(argv)
    try:
        import vmas  # noqa: F401
    except ImportError:
        print(VMAS_MISSING, file=sys.stderr)
        return 2
    try:
        torch_device(args.device)
    except ValueError as err:
        print(f"bench_vs_vmas: {err}", file=sys.stderr)
        return 2
    print(f"{'backend':>7}  {'device':>6}  num_envs  n_agents  agent-steps/s", flush=True)
    rows = []
    for b in args.num_envs:
        for name in ("vmas", "torch", "numba"):
            if name == "vmas":
                row = bench_vmas(b, args.n_agents, args.device, args.seconds)
            else:
                device = args.device if name == "torch" else "cpu"
                row = bench_backend_core(name, b, args.n_agents, device, "float64", args.seconds)
            rows.append(row)
            print(
                f"{row['backend']:>7}  {row['device']:>6}  {b:>8}  {args.n_agents:>8}"
                f"  {row['agent_steps_per_s']:>13,.0f}",
                flush=True,
            )
    for b in args.num_envs:
        rate = {r["backend"]: r["agent_steps_per_s"] for r in rows if r["num_envs"] == b}
        print(
            f"B = {b}: torch / vmas {rate['torch'] / rate['vmas']:.2f}, "
            f"numba / vmas {rate['numba'] / rate['vmas']:.2f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
