"""``swarm-env bench --backend numba|torch``: the shielded round of ``num_envs`` swarms on the
numba kernels or on torch (``swarm_env.sim.torch_round``) on a chosen device.

Each setting keeps ``num_envs`` swarms of ``n`` agents from ``sparse`` starts (``complete`` for
n < 6) and steps all of them with random unit requests through the observed round, as the
environment does with ``observe=True``: the shielded round, then the range view of the new
positions (``kernels.shield.observed_shielded_step``, ``torch_round.observed_shielded_step``).
The torch rows keep every tensor on the device: the requests are drawn there, and a swarm that
becomes absorbing is put back at its start (a second copy of the starts held on the device, a
masked update in the rounds where one is, no transfer); the numba rows do the same with numpy.
The view of the new positions is written into buffers held from round to round, as an engine
holds them. A few rounds run first as a warm-up (numba's compile or cache load, CUDA's kernels
and allocator); on CUDA the timed rounds are bracketed by ``torch.cuda.synchronize()``.

float64 runs under ``DEFAULT_BAND`` (the numba kernels' and the torch round's bits are the same);
float32 runs only on torch, under ``torch_view.FLOAT32_BAND`` (the band with which the shield is
exact in float32, ``torch_view``).

Rows: ``component`` ("core"), ``backend``, ``device``, ``dtype``, ``num_envs``, ``n_agents``,
``batch`` (= ``num_envs``), ``workers`` (1), ``threads`` (1 for torch on the CPU, as the numba
kernels run, since a second OpenMP thread on a shared core slows every operation; None for numba
and on CUDA),
``steps`` (timed rounds), ``seconds``, ``agent_steps_per_s`` and ``env_steps_per_s``
(swarm-rounds per second).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

# The command line reads the constants here when it builds its parser: the kernels, the core
# and torch are imported by the functions that run a setting.

__all__ = [
    "BACKENDS",
    "DTYPES",
    "MAX_NUM_ENVS",
    "MAX_PAIR_VALUES",
    "bench_backend_core",
    "bench_torchrl_env",
    "check_backend_setting",
    "plan_backend_bench",
    "run_backend_bench",
]

BACKENDS = ("numba", "torch")
DTYPES = ("float64", "float32")
MAX_NUM_ENVS = 65_536
"""The most swarms one setting steps."""
MAX_PAIR_VALUES = 2**26
"""The most pair values ``num_envs * n (n - 1) / 2`` of one setting (a torch round holds about
six such buffers: 3 GB in float64 at the bound)."""
MAX_AGENTS = 1_000


def _start_topology(n: int) -> str:
    return "sparse" if n >= 6 else "complete"


def check_backend_setting(
    backend: str, device: str, num_envs: int, n: int, dtype: str
) -> str | None:
    """Why a setting cannot run (one line), or None. Checks the values only, not whether torch
    or CUDA is there (``torch_device``)."""
    if backend not in BACKENDS:
        return f"unknown backend {backend!r}: one of {', '.join(BACKENDS)}"
    if dtype not in DTYPES:
        return f"unknown dtype {dtype!r}: one of {', '.join(DTYPES)}"
    if not 1 <= num_envs <= MAX_NUM_ENVS:
        return f"--num-envs must be in [1, {MAX_NUM_ENVS:,}], got {num_envs}"
    if not 2 <= n <= MAX_AGENTS:
        return f"--n-agents must be in [2, {MAX_AGENTS:,}], got {n}"
    if num_envs * (n * (n - 1) // 2) > MAX_PAIR_VALUES:
        return (
            f"--num-envs {num_envs} x --n-agents {n} holds {num_envs * (n * (n - 1) // 2):,} pair "
            f"values, over the {MAX_PAIR_VALUES:,} a setting may: fewer swarms or agents"
        )
    if backend == "numba":
        if device != "cpu":
            return f"the numba backend runs on the CPU: --device {device} needs --backend torch"
        if dtype == "float32":
            return (
                "the numba kernels are float64 only: --dtype float32 needs --backend torch "
                "(under torch_view.FLOAT32_BAND)"
            )
    return None


def torch_device(device: str) -> Any:
    """``torch.device(device)`` after checking that torch imports and that the device is there.

    Raises:
        ImportError: torch is not installed.
        ValueError: a device name torch does not know, or CUDA asked for and not available.
    """
    import torch

    try:
        dev = torch.device(device)
    except RuntimeError as err:
        raise ValueError(f"unknown device {device!r}: {err}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(
            f"--device {device}: torch {torch.__version__} sees no CUDA device "
            f"(a CPU build, or no GPU here): use --device cpu"
        )
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(f"--device {device}: only {torch.cuda.device_count()} CUDA device(s)")
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"--device {device}: the bench runs on cpu or cuda")
    return dev


def _time_rounds(one: Callable[[], None], seconds: float, sync: Callable[[], None]) -> tuple:
    for _ in range(3):  # warm-up: compile or load the kernels, fill the allocator's caches
        one()
    sync()
    steps, t0 = 0, time.perf_counter()
    while steps < 2 or time.perf_counter() - t0 < seconds:
        one()
        steps += 1
    sync()
    return steps, time.perf_counter() - t0


def _numba_rounds(n: int, num_envs: int, seconds: float, seed: int) -> tuple:
    from swarm_env.sim import kernels
    from swarm_env.sim.band import DEFAULT_BAND
    from swarm_env.sim.core import RangeView, StepResult, random_directions, range_sq_threshold
    from swarm_env.task.topologies import initial_positions

    rng = np.random.default_rng(seed)
    start = initial_positions(_start_topology(n), rng, num_envs, n)
    pos = start.copy()
    out = StepResult.empty(np.empty_like(pos))
    view = RangeView(
        np.empty((num_envs, n, n)),
        np.empty((num_envs, n, n), dtype=bool),
        np.empty((num_envs, n), dtype=np.int64),
        np.empty((num_envs, n)),
        np.empty((num_envs, n)),
    )
    diameter = np.empty(num_envs)
    visibility, vis_sq = 1.0, range_sq_threshold(1.0)
    margin, boundary = DEFAULT_BAND.margin, DEFAULT_BAND.boundary_range(1.0)

    def one() -> None:
        req = random_directions(rng, num_envs, n, 2)
        kernels.shield.observed_shielded_step(
            pos,
            req,
            kernels.shield.EVERYONE,
            visibility,
            vis_sq,
            margin,
            boundary,
            out.positions,
            out.radius,
            out.farthest,
            out.farthest_next,
            out.edges_lost,
            out.edges_gained,
            out.reverted,
            out.absorbing,
            view.ranges,
            view.visible,
            view.n_neighbors,
            view.radius,
            diameter,
        )
        pos[...] = out.positions
        if out.absorbing.any():
            pos[out.absorbing] = start[out.absorbing]

    return _time_rounds(one, seconds, lambda: None)


def _torch_rounds(n: int, num_envs: int, seconds: float, seed: int, dev: Any, dtype: str):
    import torch

    from swarm_env.sim import torch_round, torch_view
    from swarm_env.sim.band import DEFAULT_BAND
    from swarm_env.task.topologies import initial_positions

    t_dtype = torch.float32 if dtype == "float32" else torch.float64
    band = torch_view.FLOAT32_BAND if dtype == "float32" else DEFAULT_BAND
    args = torch_view.shield_args(1.0, band, t_dtype)
    rng = np.random.default_rng(seed)
    start_np = initial_positions(_start_topology(n), rng, num_envs, n)
    start = torch.as_tensor(start_np, dtype=t_dtype, device=dev)
    state = {"pos": start.clone()}
    gen = torch.Generator(device=dev)
    gen.manual_seed(seed)
    held = torch_view.empty_view(num_envs, n, t_dtype, dev)  # the engine's view buffers

    def one() -> None:
        req = torch.randn((num_envs, n, 2), generator=gen, device=dev, dtype=t_dtype)
        req = req / torch.linalg.vector_norm(req, dim=2, keepdim=True)
        out, _view, _diameter = torch_round.observed_shielded_step(
            state["pos"], req, None, *args, view_out=held
        )
        state["pos"] = out.positions
        if bool(out.absorbing.any()):  # as the numba rows: put back only when one is absorbing
            state["pos"] = torch.where(out.absorbing[:, None, None], start, out.positions)

    def sync() -> None:
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    return _time_rounds(one, seconds, sync)


def bench_backend_core(
    backend: str,
    num_envs: int,
    n: int = 10,
    device: str = "cpu",
    dtype: str = "float64",
    seconds: float = 1.5,
    seed: int = 0,
) -> dict:
    """One row: the observed shielded round of ``num_envs`` swarms of ``n`` agents on ``backend``
    (``numba``, or ``torch`` on ``device`` in ``dtype``), ``seconds`` of rounds after a warm-up.

    Raises:
        ValueError: a setting that cannot run (``check_backend_setting``, ``torch_device``).
        ImportError: the torch backend without torch.
    """
    why = check_backend_setting(backend, device, num_envs, n, dtype)
    if why is not None:
        raise ValueError(why)
    threads = None
    if backend == "torch":
        import torch

        dev = torch_device(device)
        before = torch.get_num_threads()
        if dev.type == "cpu":  # one thread, as the numba kernels run
            torch.set_num_threads(1)
        try:
            threads = 1 if dev.type == "cpu" else None
            steps, elapsed = _torch_rounds(n, num_envs, seconds, seed, dev, dtype)
        finally:
            torch.set_num_threads(before)
        device_name = str(dev)
    else:
        steps, elapsed = _numba_rounds(n, num_envs, seconds, seed)
        device_name = "cpu"
    rate = steps * num_envs * n / elapsed
    return {
        "component": "core",
        "backend": backend,
        "device": device_name,
        "dtype": dtype,
        "num_envs": num_envs,
        "n_agents": n,
        "batch": num_envs,
        "workers": 1,
        "threads": threads,
        "steps": steps,
        "seconds": elapsed,
        "agent_steps_per_s": rate,
        "env_steps_per_s": rate / n,
    }


def bench_torchrl_env(
    backend: str,
    num_envs: int,
    n: int = 10,
    device: str = "cpu",
    seconds: float = 1.5,
    seed: int = 0,
) -> dict:
    """One ``component: "torchrl"`` row: ``swarm_env.make_torchrl_env(num_envs, device,
    backend=backend, n_agents=n)`` stepped as TorchRL's collectors step it
    (``step_and_maybe_reset``: the swarms cut at ``max_cycles`` or absorbed restart), random
    actions in ``[-1, 1]`` drawn on the device, one torch thread on the CPU; on the torch
    backend its state stays on the device (``resident`` True). float64 (the env's dtype).

    Raises:
        ValueError: a setting that cannot run.
        ImportError: TorchRL (or torch) not installed.
    """
    import torch

    from swarm_env.envs.torchrl import make_torchrl_env

    why = check_backend_setting(backend, device, num_envs, n, "float64")
    if why is not None:
        raise ValueError(why)
    dev = torch_device(device) if backend == "torch" else torch.device("cpu")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        env = make_torchrl_env(num_envs, device=dev, seed=seed, n_agents=n, backend=backend)
        spec = env.full_action_spec["agent", "action"]
        generator = torch.Generator(device=dev).manual_seed(seed)
        state = {"td": env.reset()}

        def one() -> None:
            td = state["td"]
            action = torch.rand(spec.shape, generator=generator, device=dev) * 2 - 1
            td.set(("agent", "action"), action)
            _, state["td"] = env.step_and_maybe_reset(td)

        def sync() -> None:
            if dev.type == "cuda":
                torch.cuda.synchronize(dev)

        steps, elapsed = _time_rounds(one, seconds, sync)
    finally:
        torch.set_num_threads(before)
    rate = steps * num_envs * n / elapsed
    return {
        "component": "torchrl",
        "backend": backend,
        "device": str(dev),
        "dtype": "float64",
        "num_envs": num_envs,
        "n_agents": n,
        "batch": num_envs,
        "workers": 1,
        "threads": 1 if dev.type == "cpu" else None,
        "resident": env.resident,
        "steps": steps,
        "seconds": elapsed,
        "agent_steps_per_s": rate,
        "env_steps_per_s": rate / n,
    }


def plan_backend_bench(
    backends: Sequence[str],
    num_envs: Sequence[int],
    n: int = 10,
    device: str = "cpu",
    dtypes: Sequence[str] = ("float64",),
) -> list[tuple[str, int, str, str]]:
    """The settings ``(backend, num_envs, dtype, device)`` of ``run_backend_bench``, in the
    order it measures them: each number of swarms in the order given, each dtype, each backend
    (alternating backends within a setting). Beside torch, numba runs on the CPU whatever
    ``device`` and its float32 settings are left out; alone, it refuses another device and
    float32.

    Raises:
        ValueError: a setting that cannot run (``check_backend_setting``).
    """
    plan = []
    for b in num_envs:
        for dtype in dtypes:
            for backend in backends:
                beside_torch = backend == "numba" and "torch" in backends
                if beside_torch and dtype == "float32":
                    continue
                on = "cpu" if beside_torch else device
                why = check_backend_setting(backend, on, b, n, dtype)
                if why is not None:
                    raise ValueError(why)
                plan.append((backend, b, dtype, on))
    return plan


def run_backend_bench(
    backends: Sequence[str],
    num_envs: Sequence[int],
    n: int = 10,
    device: str = "cpu",
    dtypes: Sequence[str] = ("float64",),
    seconds: float = 1.5,
    report: Callable[[dict], None] | None = None,
    torchrl: bool = False,
) -> list[dict]:
    """Rows of ``bench_backend_core`` for every setting of ``plan_backend_bench``, all checked
    (and torch's device found) before any is measured; with ``torchrl``, after each float64
    core row the ``bench_torchrl_env`` row of the same backend, device and size.

    Raises:
        ValueError: a setting that cannot run.
        ImportError: torch (or, with ``torchrl``, TorchRL) asked for and not installed.
    """
    plan = plan_backend_bench(backends, num_envs, n, device, dtypes)
    if "torch" in backends:
        torch_device(device)
    if torchrl:
        import torchrl as _  # noqa: F401  # before anything is measured
    rows = []
    for backend, b, dtype, on in plan:
        measured = [bench_backend_core(backend, b, n, on, dtype, seconds)]
        if torchrl and dtype == "float64":
            measured.append(bench_torchrl_env(backend, b, n, on, seconds))
        for row in measured:
            rows.append(row)
            if report:
                report(row)
    return rows
