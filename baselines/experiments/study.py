"""The topology study: many swarms per initial-topology group under a policy.

Runs are simulated in fixed chunks of ``CHUNK_RUNS`` swarms. Chunk ``c`` of a group draws its
initial configurations and its directions from ``SeedSequence(seed + offset, spawn_key=(n_agents,
c))``, with the group's ``group_seed_offset`` (the topology's ``seed_offset``, or one derived
from its name), so results are a deterministic
function of the seed and the configuration, whatever the number of worker processes. A chunk
keeps drawing directions for all its swarms every round but skips the arithmetic of swarms that
are absorbing (frozen: their state cannot change), and stops once all of them are, which leaves
the results unchanged.

``StudyConfig.sampling`` chooses how the random-connected classes (and ``complete``) draw their
starts: ``"disk"`` (the default) or ``"square"``, the paper's (``swarm_env.task.topologies``,
``with_sampling``; ``path`` is the same either way). Both use the same seed streams.

Connectivity is known at every round without recomputation: with no edge lost in a round the new
graph contains the old one, so it stays connected; components are recounted only after a round
that lost an edge (which the exact shield never lets happen).

``StudyConfig.dynamics`` runs the study beyond the idealised model (range noise, asynchronous
activation, no shield: ``swarm_env.sim.dynamics``). Each swarm then has its own generator for the
round's activation draws and range noise, spawned from the chunk's seed, and the study reports
the edges lost per edge-round (``edge_rounds``: the visibility edges present at the start of each
round, summed over the rounds a swarm moved).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from baselines.experiments.study_config import (
    StudyConfig,
    group_seed_offset,
)
from swarm_env import checks
from swarm_env.engine import Engine
from swarm_env.run.results import write_csv, write_json
from swarm_env.run.workers import effective_workers, local_workers, map_chunks, report_progress
from swarm_env.sim.backend import choose_backend
from swarm_env.sim.core import random_directions
from swarm_env.sim.metrics import (
    boundary_edges,
    edge_density,
    hop_diameter,
    n_components,
    normalized_diameter,
    spanning_tree,
    tree_lengths,
)
from swarm_env.task.actions import draw_body_frames, to_world
from swarm_env.task.topologies import get_topology

CHUNK_RUNS = 50
STAT_KEYS = ("median", "q25", "q75", "p05", "p95")
_PERCENTILES = (50, 25, 75, 5, 95)

# Per-run quantities a chunk returns, in the order of the CSV columns.
RUN_FIELDS = (
    "final_diameter",
    "tree_stretch",
    "boundary_edges",
    "edges_lost",
    "edges_gained",
    "connectivity_lost",
    "reverted",
    "absorbed_round",
    "initial_density",
    "initial_diameter",
    "hop_diameter",
)


@dataclass(frozen=True)
class _Chunk:
    config: StudyConfig
    group: str
    index: int
    size: int
    policy: object = None


def study_chunks(config: StudyConfig, policy=None) -> list[_Chunk]:
    """The chunks of a study, in the order ``collect_study`` expects their results (each
    simulated by ``simulate_chunk``, in any process: a chunk carries its own seeds)."""
    out = []
    for group in config.groups:
        for index in range(math.ceil(config.runs / CHUNK_RUNS)):
            size = min(CHUNK_RUNS, config.runs - index * CHUNK_RUNS)
            out.append(_Chunk(config, group, index, size, policy))
    return out


class _Mover:
    """Requests for one chunk: random directions (the paper's rule) or a policy's.

    A policy (``baselines.policies.Policy`` interface) gets its observation of the swarms'
    range view (``policy.observe``) if it ``observes``, positions if it is ``privileged``, and
    its body-frame requests are rotated into the world by per-agent frames drawn once per run
    (skipped for ``isotropic`` policies, whose requests have the same law in every frame).
    """

    def __init__(self, policy, rng, engine, size):
        self.policy, self.rng, self.engine = policy, rng, engine
        n, dim = engine.n_agents, engine.dim
        self.shape = (size, n, dim)
        self.frames = None
        if policy is None:
            return
        policy.reset(size, n, dim, rng)
        if policy.body_frame and not policy.isotropic:
            self.frames = draw_body_frames(rng, size * n, dim).reshape(size, n, dim, dim)

    def __call__(self, state) -> np.ndarray:
        if self.policy is None:
            return random_directions(self.rng, *self.shape)
        obs = None
        if self.policy.observes:  # what the agents sense (measured ranges with range noise)
            obs = self.policy.observe(self.engine.sensed(state), self.engine.visibility)
        positions = state.positions if self.policy.privileged else None
        req = np.asarray(self.policy.act(obs, self.rng, positions=positions), dtype=np.float64)
        if self.frames is not None:
            req = to_world(self.frames, req)
        return req


def _densest_group(config: StudyConfig) -> str:
    """The group whose starts have the most neighbours (``Topology.degree_bound``)."""
    n, dim = config.n_agents, config.dim
    return max(config.groups, key=lambda g: get_topology(g).degree_bound(n, dim))


def study_engine(config: StudyConfig) -> Engine:
    """The engine whose model a study runs: that of its options (``StudyConfig.options``: its
    agents, dimension, visibility, band and dynamics; ``compass`` on, as the study draws its own
    starts and rotates requests itself; its topology, the group with the most neighbours, only
    sizes the memory estimate)."""
    return Engine(config.options)


def simulate_chunk(chunk: _Chunk) -> dict[str, np.ndarray]:
    """Simulate one chunk of runs; per-run arrays (``RUN_FIELDS``) and series every record."""
    cfg = chunk.config
    n, dim, vis, band = cfg.n_agents, cfg.dim, cfg.visibility, cfg.band
    seq = np.random.SeedSequence(
        cfg.seed + group_seed_offset(chunk.group), spawn_key=(n, chunk.index)
    )
    init_seq, move_seq, swarm_seq = seq.spawn(3)
    size = chunk.size
    topology = get_topology(chunk.group, cfg.sampling)
    initial = topology.sample(np.random.default_rng(init_seq), size, n, dim, vis)
    tree = spanning_tree(initial, vis)
    tree0 = tree_lengths(initial, tree).mean(axis=1)
    engine = study_engine(cfg)
    state = engine.new_state(size)
    if not cfg.dynamics.ideal:  # each swarm's activation draws and range noise
        state.rngs = [np.random.default_rng(s) for s in swarm_seq.spawn(size)]
    engine.reset(state, None, dict(enumerate(initial)))

    n_records = cfg.rounds // cfg.record_every + 1
    series = {
        "diameter": np.empty((n_records, size)),
        "tree_stretch": np.empty((n_records, size)),
        "boundary_edges": np.empty((n_records, size), dtype=np.int64),
    }

    def record(k: int) -> None:
        pos = state.positions
        series["diameter"][k] = normalized_diameter(pos, vis)
        series["tree_stretch"][k] = tree_lengths(pos, tree).mean(axis=1) / tree0
        series["boundary_edges"][k] = boundary_edges(pos, vis, band)

    record(0)
    rng = np.random.default_rng(move_seq)
    requests = _Mover(chunk.policy, rng, engine, size)
    conn_lost = np.zeros(size, dtype=bool)
    absorbed_round = np.where(state.absorbing, 0, -1)
    edge_rounds = np.zeros(size, dtype=np.int64)
    recorded = 0
    per_round = size / cfg.rounds
    for t in range(1, cfg.rounds + 1):
        if state.absorbing.all():
            break
        active = ~state.absorbing
        edge_rounds += state.edges * active
        engine.advance(state, requests(state), active=active)
        conn_lost |= ~state.connected
        absorbed_round[(absorbed_round < 0) & state.absorbing] = t
        if t % cfg.record_every == 0:
            recorded = t // cfg.record_every
            record(recorded)
        report_progress(per_round)  # the bar's runs (swarm_env.run.workers): no result changes
    for values in series.values():  # frozen from the last recorded round on
        values[recorded + 1 :] = values[recorded]
    if recorded + 1 < n_records:
        record(recorded + 1)
        for values in series.values():
            values[recorded + 2 :] = values[recorded + 1]
    pos = state.positions
    final = {
        "final_diameter": normalized_diameter(pos, vis),
        "tree_stretch": tree_lengths(pos, tree).mean(axis=1) / tree0,
        "boundary_edges": boundary_edges(pos, vis, band),
        "edges_lost": state.edges_lost.copy(),
        "edges_gained": state.edges_gained.copy(),
        "connectivity_lost": conn_lost | (n_components(pos, vis) > 1),
        "reverted": state.reverted.copy(),
        "absorbed_round": absorbed_round,
        "initial_density": edge_density(initial, vis),
        "initial_diameter": normalized_diameter(initial, vis),
        "hop_diameter": hop_diameter(initial, vis),
    }
    return {"runs": final, "series": series, "edge_rounds": edge_rounds}


def run_bar(total: int, desc: str, progress: bool = True):
    """A tqdm bar over ``total`` runs that the maps move by fractions of a run as the chunks
    report their rounds (``map_chunks``' ``weights``): a rate and an estimate from the first
    rounds, not from the first chunk of ``CHUNK_RUNS`` runs."""
    from tqdm.auto import tqdm

    return tqdm(
        total=total,
        desc=desc,
        unit="run",
        disable=not progress,
        bar_format="{l_bar}{bar}| {n:.0f}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}]",
    )


def stats(values: np.ndarray) -> dict[str, float]:
    """Median, interquartile range and 5th-95th percentiles of ``values``."""
    q = np.percentile(np.asarray(values, dtype=float), _PERCENTILES)
    return {key: float(v) for key, v in zip(STAT_KEYS, q, strict=True)}


# Bytes per number as the run holds it: a float64, a Python float in a list, a CSV/JSON cell.
_F64, _PYFLOAT, _TEXT = 8, 32, 24


def study_memory(config: StudyConfig, workers: int = 1, studies: int = 1) -> int:
    """Estimated peak bytes of ``studies`` runs of ``run_topology_study(config)`` kept together
    (``cmd_topology`` keeps every size for the figures; ``evaluate`` runs one per policy).

    Held by the parent: each chunk's per-run values and recorded series (3 metrics x records x
    runs float64) until all are in, one group's concatenated copy, the per-run lists and
    percentile series as Python floats, and the CSV rows; per worker, one chunk's
    ``(CHUNK_RUNS, n, n)`` pairwise matrices (a few float64 and bool arrays) and series, or for
    large swarms (the grid's neighbour lists, ``sim.backend.choose_backend``) lists bounded by
    twice the groups' ``Topology.degree_bound``.
    """
    groups = len(config.groups)
    records = config.rounds // config.record_every + 1
    per_run = len(RUN_FIELDS) * (_F64 + _PYFLOAT + _TEXT) + 3 * records * _F64 * 2
    series = records * (3 * len(STAT_KEYS)) * (_PYFLOAT + _TEXT) * 2
    held = groups * (config.runs * per_run + series)
    chunk = min(CHUNK_RUNS, config.runs)
    n = config.n_agents
    backend = choose_backend(n, config.dim, config.visibility, config.band, config.dynamics.exact)
    degree = get_topology(_densest_group(config)).degree_bound(n, config.dim)
    pairs = n * backend.listed_per_agent(min(2.0 * degree, n - 1.0)) * 4 * _F64
    worker = chunk * (pairs + n * config.dim * 12 * _F64 + 3 * records * _F64)
    return int(studies * held + max(1, workers) * worker)


def run_topology_study(
    config: StudyConfig,
    workers: int = 1,
    progress: bool = True,
    policy=None,
    run_series: bool = False,
) -> dict:
    """Run the topology study of ``config`` (``swarm-env topology``).

    Args:
        config: what to simulate (sizes, groups, seed, model).
        workers: worker processes (or a cluster's, ``swarm_env.run.workers``); the result does
            not depend on it.
        progress: show a progress bar over the runs, moved as their rounds go by (on stderr).
        policy: None for the paper's random rule, or an object with the
            ``baselines.policies.Policy`` interface (each worker gets its own copy).
        run_series: also return ``run_series[group][metric]``, each run's recorded values, an
            array ``(records, runs)`` (for analyses of single runs; not JSON).

    Returns:
        The ``topology.json`` contract plus ``per_run`` and ``series``. ``per_run[group]`` maps
        each of ``RUN_FIELDS`` to a list over runs; ``series[group]`` holds the rounds recorded
        and, per metric, the percentile bands over runs at each recorded round.

    Raises:
        ValueError: ``workers`` is not a positive integer, or the study would not fit in the
            memory available now (``study_memory``).
    """
    from swarm_env.memory import check_fits

    check_fits(
        study_memory(config, local_workers(checks.integer("workers", workers, 1))),
        f"the topology study (N = {config.n_agents}, {len(config.groups)} groups x "
        f"{config.runs} runs x {config.rounds} rounds)",
    )
    chunks = study_chunks(config, policy)
    workers = effective_workers(checks.integer("workers", workers, 1), len(chunks))
    start = time.perf_counter()
    with run_bar(sum(c.size for c in chunks), f"topology N={config.n_agents}", progress) as bar:
        results = map_chunks(simulate_chunk, chunks, workers, bar.update, [c.size for c in chunks])
    seconds = time.perf_counter() - start
    return collect_study(config, chunks, results, seconds, workers, run_series)


def collect_study(
    config: StudyConfig,
    chunks: list[_Chunk],
    results: list[dict],
    seconds: float,
    workers: int = 1,
    run_series: bool = False,
) -> dict:
    """The result of ``run_topology_study`` from its chunks' results (``study_chunks``, in
    order), for a caller that simulates the chunks of several studies together."""
    groups, per_run, series, kept = {}, {}, {}, {}
    for group in config.groups:
        parts = [r for c, r in zip(chunks, results, strict=True) if c.group == group]
        runs = {k: np.concatenate([p["runs"][k] for p in parts]) for k in RUN_FIELDS}
        per_run[group] = runs
        groups[group] = {
            "runs": int(config.runs),
            "final_diameter": stats(runs["final_diameter"]),
            "tree_stretch": stats(runs["tree_stretch"]),
            "edges_lost": int(runs["edges_lost"].sum()),
            "connectivity_lost_runs": int(runs["connectivity_lost"].sum()),
            "edges_gained": int(runs["edges_gained"].sum()),
            "boundary_edges": stats(runs["boundary_edges"]),
            "edges_gained_per_run": stats(runs["edges_gained"]),
            "reverted_moves": int(runs["reverted"].sum()),
            "absorbed_runs": int((runs["absorbed_round"] >= 0).sum()),
            "initial_density": stats(runs["initial_density"]),
            "diameter_bound": stats(runs["hop_diameter"]),
        }
        if not config.dynamics.ideal:  # the idealised model's JSON stays as it was
            edge_rounds = int(sum(int(p["edge_rounds"].sum()) for p in parts))
            groups[group]["edge_rounds"] = edge_rounds
            groups[group]["losses_per_million_edge_rounds"] = (
                1e6 * groups[group]["edges_lost"] / max(edge_rounds, 1)
            )
        metrics = {
            k: np.concatenate([p["series"][k] for p in parts], axis=1) for k in parts[0]["series"]
        }
        if run_series:
            kept[group] = metrics
        series[group] = {
            "round": list(range(0, config.rounds + 1, config.record_every)),
            **{
                k: {
                    s: np.percentile(v, q, axis=1).tolist()
                    for s, q in zip(STAT_KEYS, _PERCENTILES, strict=True)
                }
                for k, v in metrics.items()
            },
        }
    out = {
        "n_agents": int(config.n_agents),
        "runs": int(config.runs),
        "rounds": int(config.rounds),
        "seed": int(config.seed),
        "seconds": round(seconds, 3),
        "groups": groups,
        "dim": int(config.dim),
        "visibility": float(config.visibility),
        "band": {"margin": config.band.margin, "lock": config.band.lock},
        "sampling": config.sampling,
        "workers": int(workers),
        "per_run": {g: {k: v.tolist() for k, v in r.items()} for g, r in per_run.items()},
        "series": series,
    }
    if not config.dynamics.ideal:
        out["dynamics"] = config.dynamics.describe()
    if run_series:
        out["run_series"] = kept
    return out


def write_topology(out, result: dict, stem: str = "topology") -> None:
    """``{stem}.json`` (the contract), ``{stem}_runs.csv`` (one row per run) and
    ``{stem}_series.csv`` (per group and recorded round, percentiles over runs)."""
    rows = []
    for group, runs in result["per_run"].items():
        for i in range(len(runs["final_diameter"])):
            rows.append([group, i] + [runs[k][i] for k in RUN_FIELDS])
    write_csv(out / f"{stem}_runs.csv", ["group", "run", *RUN_FIELDS], rows)
    metrics = ("diameter", "tree_stretch", "boundary_edges")
    header = ["group", "round"] + [f"{m}_{s}" for m in metrics for s in STAT_KEYS]
    rows = []
    for group, series in result["series"].items():
        for k, rnd in enumerate(series["round"]):
            rows.append([group, rnd] + [series[m][s][k] for m in metrics for s in STAT_KEYS])
    write_csv(out / f"{stem}_series.csv", header, rows)
    write_json(
        out / f"{stem}.json", {k: v for k, v in result.items() if k not in ("per_run", "series")}
    )
