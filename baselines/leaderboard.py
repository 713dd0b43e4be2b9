"""``swarm-env leaderboard``: every baseline and every shipped model on a grid of sizes and starts.

The grid is swarm sizes ``N`` (``SIZES``) by topology groups (``GROUPS``). In each cell every
policy runs the topology study (``baselines.study``) on the same starts: run ``k`` of a cell
starts from the same configuration under every policy, drawn from ``LEADERBOARD_SEED``; only the
moves differ. A cell's numbers are ``baselines.evaluate``'s, computed by the same functions:

- the median final diameter (units of V) with its 95% percentile-bootstrap interval
  (``median_with_interval``);
- the median paired difference to ``random`` (policy minus random, run by run) with its interval
  (``paired_comparison``);
- the fraction of the random-to-centroid gap of medians the policy closes, with its interval
  (``gap_closed``): 0 is ``random``, 1 the privileged ``centroid``.

So a leaderboard cell equals ``swarm-env evaluate --n-agents N --topology GROUP --seed SEED`` of
the same policy with the same runs and rounds (tested).

Policies: every baseline of the registry (``baselines.policies.POLICIES``, privileged ones
labelled), and every shipped model, found at run time in the installed package
(``baselines.policies.shipped_models``: each folder under ``training/models/`` holding a
``model.zip`` or a ``policy_numpy.npz``, a wheel's as a checkout's), or in the folder
``models_dir``, loaded with ``load_policy`` (so this layer imports nothing of ``training``). A
model whose setting does not fit a size (``check_setting`` raises ValueError, e.g. a ``sorted``
observation with ``N - 1`` slots) gets ``n/a`` in that size's cells, with the reason. ``random``
and ``centroid`` always run: they are the pairing and the gap.

Runs: ``runs`` per cell below ``LARGE_N`` agents and ``runs_large`` from it on, where a run of
1000 agents costs 50 to 110 times one of 100. Rounds: ``ROUNDS`` (1000), by which ``random``
has reached an absorbing configuration in every run of the default grid (the paired reference
is final); each cell records how many runs of each policy had (``absorbed_runs``).

The chunks of the whole grid (every size, group and policy) go through one pool, the costliest
first, with the BLAS thread pool held to one thread per process (threadpoolctl): the models'
small matrix products run 10-20x slower when OpenBLAS threads compete with the workers for the
cores. Results do not depend on the number of workers (each chunk draws from its own seeds).
"""

from __future__ import annotations

import os
import platform
import re
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from baselines.evaluate import (
    BOOTSTRAP_RESAMPLES,
    BOOTSTRAP_SEED,
    gap_closed,
    median_with_interval,
    paired_comparison,
)
from baselines.policies import (
    MODEL_FILES,
    POLICIES,
    Policy,
    load_policy,
    make_policy,
    model_folders,
    names_a_path,
    shipped_models,
)
from baselines.study import (
    CHUNK_RUNS,
    StudyConfig,
    collect_study,
    group_seed_offset,
    simulate_chunk,
    study_chunks,
    study_memory,
)

__all__ = [
    "FORMAT",
    "GROUPS",
    "LARGE_N",
    "LEADERBOARD_SEED",
    "MODELS_DIR",
    "REFERENCES",
    "ROUNDS",
    "RUNS",
    "RUNS_LARGE",
    "SIZES",
    "Entry",
    "LeaderboardConfig",
    "discover_models",
    "leaderboard_entries",
    "models_found",
    "run_leaderboard",
]

FORMAT = "swarm-env-leaderboard/1"

LEADERBOARD_SEED = 31_415_927
"""The base seed of the leaderboard's starts, held out: no training or tuning uses it. Training
seeds its swarms with small integers (``seed + i`` for swarm ``i``: below 100 in the shipped
configs), its periodic evaluations and ``evaluate``'s default use ``baselines.study.PAPER_SEED``
(72010001), and the shipped model's fresh-start evaluations 20260101; a study offsets the seed by
at most 7000 per built-in group (``GROUP_SEED_OFFSETS``), and this one is over 10^7 from each."""

SIZES = (10, 20, 50, 100, 1000)
GROUPS = ("sparse", "medium", "dense", "path", "geometric")
RUNS = 200
"""Runs per cell below ``LARGE_N`` agents: enough that the intervals of the paired difference
decide most cells (at 40 many straddled 0); ``docs/leaderboard.md`` says what the grid costs."""
RUNS_LARGE = 8
"""Runs per cell from ``LARGE_N`` agents on: a run of 1000 agents costs 50 to 110 times one of
100, and ``tumble`` and ``any-n`` some 150 CPU-seconds a run each over the five groups. With 2
runs a cell the paired difference there was a coin toss (every policy is within 0.01 V of
``random`` on ``sparse``, ``medium`` and ``dense``); 8 let its interval say something."""
LARGE_N = 1000
ROUNDS = 1000
REFERENCES = ("random", "centroid")
"""The pairing (``random``) and the far end of the gap (``centroid``): they always run."""


def _shipped_dir() -> Path | None:
    folders = {p.parent for p in shipped_models().values()}
    return folders.pop() if len(folders) == 1 else None


MODELS_DIR = _shipped_dir()
"""The folder of the shipped models in the installed package (``training/models``, found with
``importlib.resources``), or None when none is installed."""


@dataclass
class Entry:
    """One policy of the leaderboard: its name in the tables, the policy, and what it is."""

    name: str
    policy: Policy
    kind: str  # "baseline" or "model"
    path: str | None = None

    @property
    def privileged(self) -> bool:
        return bool(getattr(self.policy, "privileged", False))

    def check(self, n_agents: int, dim: int) -> str | None:
        """Why this policy cannot run at ``n_agents`` and ``dim`` (a model's
        ``check_setting``), or None when it can."""
        if not hasattr(self.policy, "check_setting"):
            return None
        try:
            self.policy.check_setting(n_agents, dim)
        except ValueError as err:
            return str(err)
        return None

    def describe(self) -> dict:
        out = {
            "name": self.name,
            "kind": self.kind,
            "privileged": self.privileged,
            "policy": self.policy.describe(),
        }
        if self.path is not None:
            out["path"] = self.path
        options = getattr(self.policy, "options", None)
        if options is not None:  # a trained model: the setting it was trained in
            from swarm_env.sim.dynamics import Dynamics

            meta = getattr(self.policy, "meta", {})
            out["trained"] = {
                "setting": meta.get("setting"),
                "algo": meta.get("algo"),
                "n_agents": meta.get("sizes") or options.get("n_agents"),
                "topology": options.get("topology"),
                "obs_mode": options.get("obs_mode"),
                "dynamics": Dynamics.from_options(options).describe(),
            }
        return out


def discover_models(folder: str | Path | None = None) -> list[Path]:
    """The folders directly under ``folder`` that hold a ``model.zip`` or ``policy_numpy.npz``,
    in name order (none when ``folder`` does not exist); ``None``: the shipped models of the
    installed packages (``shipped_models``)."""
    if folder is None:
        return sorted(shipped_models().values(), key=lambda p: p.name)
    return model_folders(folder)


def models_found(models_dir: str | Path | None = None) -> str:
    """The line the command prints on stderr: which models the leaderboard found, and where."""
    found = discover_models(models_dir)
    where = f"in {models_dir}" if models_dir is not None else "shipped with the installed package"
    if not found:
        return f"no models found {where}: the leaderboard runs the baselines only"
    folders = sorted({str(p.parent) for p in found})
    return f"{len(found)} models {where} ({', '.join(folders)}): " + ", ".join(
        p.name for p in found
    )


MODEL_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,99}\Z")
"""What a model's name (its folder's, or its file's stem) may be: letters, digits and ``. _ + -``,
from a letter or a digit, at most 100 characters. The name is a row of ``LEADERBOARD.md`` (a
Markdown table), of ``leaderboard.csv`` and a label of the figure, so a folder named
``good | 9.999 | **best** |`` would rewrite the table's columns: such a name is refused when
the model is loaded, before any work."""


def check_model_name(name: str, where: str) -> str:
    """``name`` if it is a valid model name (``MODEL_NAME``), else ValueError naming ``where``."""
    if not MODEL_NAME.match(name):
        raise ValueError(
            f"{where}: a model's name {name!r} must be letters, digits and . _ + - (from a letter "
            "or digit, at most 100 characters): it names the model's rows in LEADERBOARD.md, "
            "leaderboard.csv and the figure; rename the folder"
        )
    return name


def _shown(path: Path) -> str:
    """``path`` as the tables show it: relative to the current folder when inside it."""
    try:
        text = str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)
    return text if "/" in text else f"./{text}"  # a path, never a baseline's name


def _load_model(path: Path) -> Policy:
    try:
        return load_policy(_shown(path))
    except ValueError as err:
        raise ValueError(
            f"shipped model {path.name}: {err}; --policies runs a subset without it"
        ) from None


def leaderboard_entries(
    names: Sequence[str] | None = None, models_dir: str | Path | None = None
) -> list[Entry]:
    """The leaderboard's policies: every baseline and every model of ``models_dir`` (None: the
    shipped models, ``discover_models``), or only
    ``names`` (baselines, ``alpha=A``, names of those models, or paths of other models) with
    ``random`` and ``centroid`` added. ValueError for an unknown name, a repeated one, or a model
    that cannot be loaded (before any work)."""
    models = {p.name: p for p in discover_models(models_dir)}
    for name in models:
        if name in POLICIES:
            raise ValueError(
                f"model folder {models[name]} has the name of the baseline {name!r}; rename it"
            )
    if names is None:
        wanted = list(POLICIES) + list(models)
    else:
        wanted = list(dict.fromkeys(REFERENCES)) + [n for n in names if n not in REFERENCES]
        if len(set(names)) != len(names):
            raise ValueError(f"--policies must not repeat a name, got {','.join(names)}")
    entries = []
    for name in wanted:
        if name in models:
            path = models[name]
            check_model_name(name, f"model folder {str(path)!r}")
            entries.append(Entry(name, _load_model(path), "model", _shown(path)))
        elif names_a_path(name):
            path = Path(name)
            label = path.parent.name if path.name in MODEL_FILES else path.stem or path.name
            check_model_name(label, f"--policies {name!r}")
            entries.append(Entry(label, load_policy(name), "model", name))
        else:
            if name.partition("=")[0] not in POLICIES:
                known = ", ".join(list(POLICIES) + list(models))
                here = (
                    f"; did you mean ./{name} (a file or folder here)?"
                    if (os.path.lexists(name))
                    else ""
                )
                raise ValueError(
                    f"unknown policy {name!r}; choose from {known}, or give a model's path (with "
                    f"a / or a .zip or .npz suffix){here}"
                )
            policy = make_policy(name)  # ValueError for a bad parameter, such as alpha=2
            entries.append(Entry(policy.describe(), policy, "baseline"))
    labels = [e.name for e in entries]
    if len(set(labels)) != len(labels):
        raise ValueError(f"two policies share a name in {', '.join(labels)}")
    return entries


@dataclass(frozen=True)
class LeaderboardConfig:
    """The grid: sizes, groups, runs per cell (``runs`` below ``LARGE_N`` agents,
    ``runs_large`` from it on), rounds, seed and dimension; every other setting is the
    topology study's default (the idealised model, disk sampling, V = 50)."""

    sizes: Sequence[int] = SIZES
    groups: Sequence[str] = GROUPS
    runs: int = RUNS
    runs_large: int = RUNS_LARGE
    rounds: int = ROUNDS
    seed: int = LEADERBOARD_SEED
    dim: int = 2
    studies: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.sizes or len(set(self.sizes)) != len(self.sizes):
            raise ValueError(f"sizes must be distinct and at least one, got {list(self.sizes)}")
        # StudyConfig checks everything else (groups at each size, counts, the seed, dim).
        studies = tuple(
            StudyConfig(
                n_agents=n,
                runs=self.runs_at(n),
                rounds=self.rounds,
                groups=tuple(self.groups),
                seed=self.seed,
                dim=self.dim,
            )
            for n in self.sizes
        )
        object.__setattr__(self, "studies", studies)

    def runs_at(self, n_agents: int) -> int:
        return self.runs_large if n_agents >= LARGE_N else self.runs


def leaderboard_memory(config: LeaderboardConfig, entries: Sequence[Entry], workers: int) -> int:
    """Estimated peak bytes: every study's results are held until the grid is done."""
    return sum(study_memory(s, workers, len(entries)) for s in config.studies)


def _cost(chunk) -> float:
    """A rough cost of a chunk, to hand out the costliest first (rounds are the same for all)."""
    from swarm_env.task.topologies import get_topology

    cfg = chunk.config
    degree = get_topology(chunk.group).degree_bound(cfg.n_agents, cfg.dim)
    observes = getattr(chunk.policy, "observes", False)
    return chunk.size * cfg.n_agents * (1.0 + min(degree, 64.0)) * (4.0 if observes else 1.0)


def _blas_one_thread():
    """One BLAS thread per process while the grid runs (the workers fork inside, so they
    inherit it); a no-op without threadpoolctl."""
    import contextlib

    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - a dependency
        return contextlib.nullcontext()
    return threadpool_limits(limits=1)


def _timed_chunk(chunk) -> tuple[dict, float]:
    """``simulate_chunk`` and the seconds it took (each cell reports what its runs cost)."""
    start = time.perf_counter()
    result = simulate_chunk(chunk)
    return result, time.perf_counter() - start


def _simulate(config: LeaderboardConfig, entries: Sequence[Entry], workers: int, progress: bool):
    """Every runnable (size, policy) study: ``{(n, name): study result}``, and the reasons of the
    ones that cannot run ``{(n, name): reason}``."""
    from tqdm.auto import tqdm

    from swarm_env.run.workers import map_all_chunks

    studies, skipped = [], {}
    for study in config.studies:
        for entry in entries:
            reason = entry.check(study.n_agents, study.dim)
            if reason is None:
                studies.append((study, entry, study_chunks(study, entry.policy)))
            else:
                skipped[(study.n_agents, entry.name)] = reason
    chunks = [c for _, _, cs in studies for c in cs]
    order = sorted(range(len(chunks)), key=lambda i: -_cost(chunks[i]))
    start = time.perf_counter()
    with (
        _blas_one_thread(),
        tqdm(total=len(chunks), desc="leaderboard", unit="chunk", disable=not progress) as bar,
    ):
        done = map_all_chunks(_timed_chunk, [chunks[i] for i in order], workers, bar.update)
    seconds = time.perf_counter() - start
    results = [None] * len(chunks)
    for i, result in zip(order, done, strict=True):
        results[i] = result
    out, k = {}, 0
    for study, entry, cs in studies:
        part = results[k : k + len(cs)]
        k += len(cs)
        result = collect_study(study, cs, [r for r, _ in part], 0.0, workers)
        result["chunk_seconds"] = {
            g: sum(t for c, (_, t) in zip(cs, part, strict=True) if c.group == g)
            for g in study.groups
        }
        out[(study.n_agents, entry.name)] = result
    return out, skipped, seconds


def _interval(pair) -> list[float]:
    return [float(pair[0]), float(pair[1])]


def _cell(values, random, centroid, runs: dict) -> dict:
    """One ok cell: ``evaluate``'s statistics of ``values`` against ``random`` (paired by run)
    and ``centroid``, and how many runs absorbed and what edges were lost (``runs``)."""
    cell = {"status": "ok", **_median(values)}
    paired = paired_comparison({"final_diameter": values}, {"final_diameter": random})
    cell["median_difference"] = paired["median_difference"]
    cell["difference_ci95"] = _interval(paired["ci95"])
    cell["fraction_better"] = paired["fraction_better"]
    gap = gap_closed(values, random, centroid)
    cell["gap_closed"] = gap["fraction"]
    cell["gap_closed_ci95"] = gap["ci95"]
    cell["absorbed_runs"] = int((np.asarray(runs["absorbed_round"]) >= 0).sum())
    cell["edges_lost"] = int(np.sum(runs["edges_lost"]))
    return cell


def _median(values) -> dict:
    row = median_with_interval(values)
    return {"median": row["median"], "median_ci95": _interval(row["ci95"])}


def versions() -> dict[str, str]:
    """The versions the numbers were computed with."""
    import numba
    import scipy

    import swarm_env

    return {
        "python": platform.python_version(),
        "swarm_env": swarm_env.__version__,
        "numpy": np.__version__,
        "numba": numba.__version__,
        "scipy": scipy.__version__,
    }


def run_leaderboard(
    entries: Sequence[Entry], config: LeaderboardConfig, workers: int = 1, progress: bool = True
) -> dict:
    """Run the grid; the ``leaderboard.json`` contract (see the module docstring and
    ``docs/leaderboard.md``). ``entries`` must hold ``random`` and ``centroid``."""
    names = [e.name for e in entries]
    for ref in REFERENCES:
        if ref not in names:
            raise ValueError(f"the leaderboard needs {ref!r} among its policies")
    studies, skipped, seconds = _simulate(config, entries, workers, progress)
    cells, best, cpu = [], {}, {}
    for n in config.sizes:
        best[str(n)] = {}
        for group in config.groups:
            final = {
                e.name: np.asarray(studies[(n, e.name)]["per_run"][group]["final_diameter"])
                for e in entries
                if (n, e.name) in studies
            }
            row = []
            for e in entries:
                cell = {
                    "n_agents": n,
                    "group": group,
                    "policy": e.name,
                    "runs": config.runs_at(n),
                    "rounds": config.rounds,
                }
                if e.name in final:
                    study = studies[(n, e.name)]
                    runs = study["per_run"][group]
                    cell.update(_cell(final[e.name], final["random"], final["centroid"], runs))
                    cost = cpu.setdefault(str(n), {}).setdefault(group, {})
                    cost[e.name] = round(study["chunk_seconds"][group], 2)
                else:
                    cell.update(status="n/a", reason=skipped[(n, e.name)])
                row.append((e, cell))
            ranked = [
                (c["median_difference"], e.name)
                for e, c in row
                if c["status"] == "ok" and not e.privileged
            ]
            top = max(d for d, _ in ranked)
            best[str(n)][group] = [name for d, name in ranked if d == top]
            for e, cell in row:
                cell["best"] = e.name in best[str(n)][group]
                cells.append(cell)
    study = config.studies[0]
    return {
        "format": FORMAT,
        "metric": "final_diameter",
        "units": "V",
        "baseline": "random",
        "gap": {
            "from": "random",
            "to": "centroid",
            "fraction": "(median(policy) - median(random)) / (median(centroid) - median(random))",
        },
        "best_by": "median_difference, among policies that are not privileged (random included)",
        "options": {
            "n_agents": [int(n) for n in config.sizes],
            "groups": list(config.groups),
            "runs": int(config.runs),
            "runs_large": int(config.runs_large),
            "large_from": LARGE_N,
            "runs_per_size": {str(n): config.runs_at(n) for n in config.sizes},
            "rounds": int(config.rounds),
            "seed": int(config.seed),
            "dim": int(config.dim),
            "visibility": float(study.visibility),
            "band": {"margin": study.band.margin, "lock": study.band.lock},
            "sampling": study.sampling,
            "dynamics": study.dynamics.describe() or "idealised",
            "workers": int(workers),
            "policies": names,
        },
        "seeds": {
            "leaderboard": int(config.seed),
            "starts": "chunk c of a group draws from SeedSequence(seed + group_offsets[group], "
            f"spawn_key=(N, c)); chunks of {CHUNK_RUNS} runs",
            "group_offsets": {g: group_seed_offset(g) for g in config.groups},
            "bootstrap_seed": BOOTSTRAP_SEED,
            "bootstrap_resamples": BOOTSTRAP_RESAMPLES,
        },
        "versions": versions(),
        "policies": [e.describe() for e in entries],
        "cells": cells,
        "best": best,
        "seconds": round(seconds, 1),
        "cell_seconds": cpu,
    }


# ---------------------------------------------------------------------------------------------
# the files

CSV_FIELDS = (
    "n_agents",
    "group",
    "policy",
    "kind",
    "privileged",
    "status",
    "runs",
    "rounds",
    "median",
    "median_lo",
    "median_hi",
    "median_difference",
    "difference_lo",
    "difference_hi",
    "fraction_better",
    "gap_closed",
    "gap_closed_lo",
    "gap_closed_hi",
    "absorbed_runs",
    "edges_lost",
    "best",
    "seconds",
    "reason",
)


def csv_rows(result: dict) -> list[list]:
    """One row per policy x size x group (``CSV_FIELDS``); n/a cells leave the numbers empty.
    ``seconds``: what the cell's runs of that policy took, summed over the chunks (CPU time of
    one worker each, on a shared machine)."""
    kinds = {p["name"]: p for p in result["policies"]}
    cpu = result.get("cell_seconds", {})
    rows = []
    for c in result["cells"]:
        ok = c["status"] == "ok"
        seconds = cpu.get(str(c["n_agents"]), {}).get(c["group"], {}).get(c["policy"], "")

        def get(key, i=None, c=c, ok=ok):
            if not ok:
                return ""
            value = c[key] if i is None else c[key][i]
            return "" if value is None else value

        rows.append(
            [
                c["n_agents"],
                c["group"],
                c["policy"],
                kinds[c["policy"]]["kind"],
                kinds[c["policy"]]["privileged"],
                c["status"],
                c["runs"],
                c["rounds"],
                get("median"),
                get("median_ci95", 0),
                get("median_ci95", 1),
                get("median_difference"),
                get("difference_ci95", 0),
                get("difference_ci95", 1),
                get("fraction_better"),
                get("gap_closed"),
                get("gap_closed_ci95", 0),
                get("gap_closed_ci95", 1),
                get("absorbed_runs"),
                get("edges_lost"),
                c["best"],
                seconds,
                c.get("reason", ""),
            ]
        )
    return rows


def _label(policy: dict) -> str:
    return policy["name"] + (" (privileged)" if policy["privileged"] else "")


def _diff(c: dict) -> str:
    lo, hi = c["difference_ci95"]
    return f"{c['median_difference']:+.3f} [{lo:+.3f}, {hi:+.3f}]"


def _gap(c: dict, interval: bool = True) -> str:
    if c["gap_closed"] is None:
        return "n/a (no gap)"
    lo, hi = c["gap_closed_ci95"]
    text = _percent(c["gap_closed"])
    return text + (f" [{_percent(lo)}, {_percent(hi)}]" if interval else "")


def _percent(value: float) -> str:
    """``value`` as a whole percentage, ``0%`` rather than ``-0%`` for a small negative one."""
    if round(value * 100) == 0:
        value = 0.0
    return f"{value:.0%}"


def _by_cell(result: dict) -> dict:
    out: dict = {}
    for c in result["cells"]:
        out.setdefault((c["n_agents"], c["group"]), {})[c["policy"]] = c
    return out


def best_table(result: dict) -> tuple[list[str], list[list[str]]]:
    """The headline: per size (rows) and group (columns) the best policy that is not
    privileged, its paired difference to random and the gap it closes."""
    cells = _by_cell(result)
    groups = result["options"]["groups"]
    rows = []
    for n in result["options"]["n_agents"]:
        row = [str(n)]
        for g in groups:
            names = result["best"][str(n)][g]
            c = cells[(n, g)][names[0]]
            row.append(f"{', '.join(names)} {c['median_difference']:+.3f} ({_gap(c, False)})")
        rows.append(row)
    return ["N", *groups], rows


def markdown(result: dict, command: str = "") -> str:
    """``LEADERBOARD.md``: how it was run, the headline, then per size and group every policy."""
    o = result["options"]
    policies = {p["name"]: p for p in result["policies"]}
    cells = _by_cell(result)
    by_runs: dict = {}
    for n, r in o["runs_per_size"].items():
        by_runs.setdefault(r, []).append(n)
    runs = "; ".join(f"{r} at N = {', '.join(ns)}" for r, ns in by_runs.items())
    lines = [
        "# Leaderboard",
        "",
        _md_code(command) if command else "",
        "",
        f"Final diameter of the swarm (units of V) after {o['rounds']} rounds, {o['dim']}-D, the "
        f"idealised model; runs per cell: {runs}; seed {o['seed']} (held out: no training or "
        "tuning used it); every policy on the same starts, paired with `random` run by run. "
        "Per cell: the median final diameter [95% bootstrap interval]; the median paired "
        "difference to `random` [95% interval]; the gap closed, the fraction of the "
        "random-to-centroid gap of medians [95% interval] (0: `random`, 100%: the privileged "
        "`centroid`, which reads positions); the runs that reached an absorbing configuration "
        "within the rounds. **Bold**: the best policy that is not privileged (the largest paired "
        "difference; `random` when none beats it). n/a: a model that cannot run at that size.",
        "",
        "## Best policy per cell (not privileged)",
        "",
        "Paired difference to `random` (gap closed).",
        "",
    ]
    head, rows = best_table(result)
    lines += _md_table(head, rows)
    models = [p for p in result["policies"] if p["kind"] == "model"]
    if models:
        lines += ["", "Models:", ""]
        for p in models:
            t = p.get("trained", {})
            dyn = t.get("dynamics") or {}
            how = _md_text(", ".join(f"{k}={v!r}" for k, v in dyn.items()))
            sizes = t.get("n_agents")
            sizes = _md_text(", ".join(map(str, sizes)) if isinstance(sizes, list) else sizes)
            lines.append(
                f"- `{p['name']}` ({_md_code(p.get('path', ''))}): trained at N = {sizes} on "
                f"{_md_code(t.get('topology'))} starts"
                + (
                    f" with {how}; here it runs in the idealised model, as every policy does."
                    if how
                    else " in the idealised model."
                )
            )
    for n in o["n_agents"]:
        lines += ["", f"## N = {n} ({o['runs_per_size'][str(n)]} runs per cell)", ""]
        absent = [
            p for p in o["policies"] if all(cells[(n, g)][p]["status"] != "ok" for g in o["groups"])
        ]
        if absent:
            lines += ["n/a at this size: " + ", ".join(f"`{p}`" for p in absent) + ".", ""]
        head = [
            "group",
            "policy",
            "median [95% CI]",
            "paired difference to random [95% CI]",
            "gap closed [95% CI]",
            "absorbed",
        ]
        rows = []
        for g in o["groups"]:
            for name in o["policies"]:
                c = cells[(n, g)][name]
                label = _label(policies[name])
                if name in absent:
                    continue
                if c["status"] != "ok":
                    rows.append([g, label, "n/a", "n/a", "n/a", ""])
                    continue
                lo, hi = c["median_ci95"]
                row = [
                    g,
                    label,
                    f"{c['median']:.3f} [{lo:.3f}, {hi:.3f}]",
                    "" if name == "random" else _diff(c),
                    _gap(c),
                    f"{c['absorbed_runs']}/{c['runs']}",
                ]
                if c["best"]:
                    row[1:4] = [f"**{v}**" if v else v for v in row[1:4]]
                rows.append(row)
        lines += _md_table(head, rows)
    skipped: dict = {}
    for c in result["cells"]:
        if c["status"] != "ok":
            sizes = skipped.setdefault(c["policy"], {})
            sizes.setdefault(c["n_agents"], c["reason"])
    if skipped:
        lines += ["", "## n/a", ""]
        for name, sizes in skipped.items():
            first = next(iter(sizes.values()))
            lines.append(f"- `{name}` at N = {', '.join(map(str, sizes))}: {_md_text(first)}")
    lines += ["", "![leaderboard](leaderboard.png)", ""]
    cost = result.get("cell_seconds")
    if cost:
        lines += [
            "## Time",
            "",
            f"{result['seconds']:.0f} s with {o['workers']} worker(s). Per policy and size, the "
            "seconds its chunks took, summed (each on one worker, on a shared machine):",
            "",
        ]
        head = ["policy", *(f"N = {n}" for n in o["n_agents"]), "all"]
        rows = []
        for name in o["policies"]:
            per = [
                [cost[str(n)][g][name] for g in o["groups"] if name in cost[str(n)][g]]
                for n in o["n_agents"]
            ]
            shown = [f"{sum(t):.0f}" if t else "n/a" for t in per]
            rows.append([name, *shown, f"{sum(map(sum, per)):.0f}"])
        lines += _md_table(head, rows) + [""]
    lines += [
        "Versions: " + ", ".join(f"{k} {v}" for k, v in result["versions"].items()) + ".",
        "",
    ]
    return "\n".join(lines)


def _one_line(text) -> str:
    """``text`` on one line: newlines and other control characters become spaces."""
    return "".join(" " if ord(c) < 32 or ord(c) == 127 else c for c in str(text))


_MD_SPECIAL = re.compile(r"([\\`*\[\]<>|])")


def _md_text(text) -> str:
    """Free text from a model's files or the command line (a reason, a setting) as Markdown
    shows it literally: on one line, with ``\\ ` * [ ] < > |`` escaped. The names of the tables
    need none of this: they are checked when loaded (``MODEL_NAME``)."""
    return _MD_SPECIAL.sub(r"\\\1", _one_line(text))


def _md_code(text) -> str:
    """``text`` as a Markdown code span, on one line, fenced by more backticks than it holds."""
    text = _one_line(text)
    runs = re.findall(r"`+", text)
    if not runs:
        return f"`{text}`"
    fence = "`" * (max(map(len, runs)) + 1)
    return f"{fence} {text} {fence}"


def _md_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    return [
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        *("| " + " | ".join(r) + " |" for r in rows),
    ]


def summary(result: dict) -> str:
    """The printed headline: the best policy per cell that is not privileged."""
    from swarm_env.run.cli import table

    o = result["options"]
    head, rows = best_table(result)
    return (
        f"leaderboard: N = {','.join(map(str, o['n_agents']))}, {o['rounds']} rounds, seed "
        f"{o['seed']}, {len(o['policies'])} policies, {result['seconds']:.1f} s\n"
        "best policy per cell (not privileged): paired difference to random (gap closed)\n"
        + table(head, rows)
    )


def write_leaderboard(out: Path, result: dict, command: str = "") -> None:
    """``leaderboard.json``, ``leaderboard.csv``, ``LEADERBOARD.md`` and ``leaderboard.png``."""
    from baselines.figures_leaderboard import plot_leaderboard
    from swarm_env.run.results import write_csv, write_json, write_text

    out = Path(out)
    write_json(out / "leaderboard.json", dict(result, command=command))
    write_csv(out / "leaderboard.csv", CSV_FIELDS, csv_rows(result))
    write_text(out / "LEADERBOARD.md", markdown(result, command))
    plot_leaderboard(result, out / "leaderboard.png")
