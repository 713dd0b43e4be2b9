"""swarm-env as a BenchMARL task: MAPPO, IPPO, MASAC (and ISAC) trained, exported, evaluated.

    python examples/benchmarl_recipe.py [--algorithms mappo,ippo,masac] [--settings sparse-n10]
        [--seeds 0,1] [--frames 600000] [--off-policy-frames 150000]
        [--on-policy-minibatch-iters 20] [--eval-runs 100] [--out runs/benchmarl]
        [--device cpu] [--backend numba]

Needs the ``benchmarl`` extra in a venv of its own (``docs/recipes.md``: BenchMARL 1.5.2 needs
torchrl < 0.12, the recipes extra pins 0.15). BenchMARL's documented way to add a task is a
``TaskClass`` (how to build the TorchRL env and read its specs) and a ``Task`` enum of its tasks,
each with a YAML config; here:

- ``SwarmTorchRLEnv`` (``swarm_env.envs.torchrl``, the package's TorchRL env, which
  ``swarm_env.make_torchrl_env`` builds): a TorchRL ``EnvBase`` over
  ``swarm_env.envs.batch.SwarmBatch``, the batched numpy core that the SB3 vector env also
  steps (with ``--device cuda``, or ``--backend torch``, over ``TorchSwarms``, its state on the
  device beside the policy): ``num_envs`` swarms in one env of batch size ``[num_envs]`` (a
  vectorised task, as BenchMARL's VMAS tasks are), one group ``"agent"`` of ``n_agents``; per agent
  ``("agent", "observation")`` (the range-only observation) and ``("agent", "reward")``; per
  swarm ``"state"`` (``parallel_env().state()``: positions relative to the centroid, units of V,
  privileged) and ``done`` / ``terminated`` / ``truncated`` (a ``max_cycles`` cut is a
  truncation). Partial resets restart only the swarms the collector names. Swarm ``k`` of an
  env seeded ``s`` is ``parallel_env(...).reset(seed=s + k)``, step for step
  (``tests/recipes/test_torchrl_env.py`` on TorchRL 0.15, ``tests/benchmarl`` on 0.11);
- ``SwarmEnvClass`` / ``SwarmEnvTask``: the task; its members read their options (those of
  ``swarm_env.parallel_env``, and ``full_radius``) from ``examples/benchmarl_tasks/<member>.yaml``.

MAPPO's critic reads ``state`` (centralised), IPPO's each agent's own observation; MASAC's Q
critics read ``state`` and every agent's action. Every actor is BenchMARL's ``Mlp`` shared by all
agents (``share_policy_params``), a ``TanhNormal`` over ``Box(-1, 1)``. After training, the
actor is exported with ``training.policy.numpy_policy`` (``distribution: tanh_normal``), so
``swarm-env evaluate --policy DIR`` runs it in numpy, and evaluated so here: on ``--eval-runs``
starts that no training used (``Args.eval_seed``), paired with ``random`` and ``centroid`` on
the same starts.
The table (``table.md``, ``table.json`` in ``--out``) has, per algorithm and setting, the
median over seeds of the median final diameter, of the paired difference to random and of the
gap closed, and the training agent-steps/s and wall time (imports and evaluation excluded).
Each cell's best seed is copied to ``--out/best/<setting>-<algorithm>/`` for
``swarm-env leaderboard --models``.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import shutil
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

try:
    import torch
    import yaml
    from benchmarl.algorithms import IppoConfig, IsacConfig, MappoConfig, MasacConfig
    from benchmarl.environments.common import Task, TaskClass
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig
    from torchrl.data import Composite
except ImportError as missing:  # without the benchmarl extra: say what to install
    if __name__ != "__main__":
        raise
    INSTALL = (
        "a venv of its own (docs/recipes.md): "
        'pip install -c constraints-benchmarl.txt -e ".[dev,benchmarl]" && '
        "pip install -c constraints-benchmarl.txt --no-deps benchmarl"
    )
    if {"-h", "--help"} & set(sys.argv[1:]):  # the docstring is the usage
        print(f"{__doc__}\n(needs the benchmarl extra, not installed: {INSTALL})")
        sys.exit(0)
    sys.exit(f"{sys.argv[0]}: {missing}; it needs the benchmarl extra: {INSTALL}")


from swarm_env.envs.torchrl import GROUP, SwarmTorchRLEnv

TASKS = Path(__file__).resolve().parent / "benchmarl_tasks"
"""The task configs: ``<member>.yaml`` each."""
ALGORITHMS = {"mappo": MappoConfig, "ippo": IppoConfig, "masac": MasacConfig, "isac": IsacConfig}
"""BenchMARL's algorithm configs by name; the export's ``algo`` is ``benchmarl_<name>``."""


class SwarmEnvClass(TaskClass):
    """swarm-env's tasks for BenchMARL: ``self.config`` holds ``parallel_env`` options."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        config = copy.deepcopy(self.config)
        return lambda: SwarmTorchRLEnv(num_envs, seed=seed, device=device, **config)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False  # action_type "discrete" exists; the recipe trains the default vector

    def has_render(self, env) -> bool:
        return False

    def max_steps(self, env) -> int:
        return int(self.config["max_cycles"])

    def group_map(self, env) -> dict[str, list[str]]:
        return env.group_map

    # Unbatched specs (no swarm dimension), as BenchMARL's vectorised VMAS tasks give them.
    def observation_spec(self, env) -> Composite:
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        return spec

    def info_spec(self, env) -> None:
        return None

    def state_spec(self, env) -> Composite:
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_spec(self, env) -> Composite:
        return env.full_action_spec_unbatched

    def action_mask_spec(self, env) -> None:
        return None

    @staticmethod
    def env_name() -> str:
        return "swarm_env"


class SwarmEnvTask(Task):
    """The settings, one fixed swarm size each (BenchMARL's groups have a fixed size)."""

    SPARSE_N10 = None
    MIXED_N6 = None
    MIXED_N16 = None

    @staticmethod
    def associated_class():
        return SwarmEnvClass

    def config_path(self) -> Path:
        """``examples/benchmarl_tasks/<member>.yaml``."""
        return TASKS / f"{self.name.lower()}.yaml"

    def load(self) -> SwarmEnvClass:
        """The task with its YAML config (BenchMARL's ``get_from_yaml`` reads the same file but
        warns that no typed config dataclass exists for a task outside its package)."""
        return self.get_task(config=yaml.safe_load(self.config_path().read_text()))

    @property
    def setting(self) -> str:
        """``sparse-n10``: the name the table and the export use."""
        return self.name.lower().replace("_", "-")


@dataclass
class Args:
    """One run of the recipe: every algorithm x setting x seed."""

    algorithms: tuple[str, ...] = ("mappo", "ippo", "masac")
    settings: tuple[str, ...] = ("sparse-n10",)
    """Members of ``SwarmEnvTask`` by ``setting`` name: sparse-n10, mixed-n6, mixed-n16."""
    seeds: tuple[int, ...] = (0, 1)
    frames: int = 600_000
    """Rounds of a swarm per on-policy run (BenchMARL's frames): ``frames * n_agents`` agent
    steps."""
    off_policy_frames: int = 150_000
    """The same for the off-policy algorithms (MASAC, ISAC: many more updates per frame)."""
    num_envs: int = 20
    """Swarms stepped together (on- and off-policy)."""
    on_policy_frames_per_batch: int = 4_000
    on_policy_minibatch_iters: int = 20
    """Minibatches per collected batch: 20 of 1,000 rounds over 4,000 is 5 epochs (SB3's PPO
    settings take 5)."""
    on_policy_minibatch_size: int = 1_000
    off_policy_frames_per_batch: int = 1_000
    off_policy_optimizer_steps: int = 100
    off_policy_batch_size: int = 256
    off_policy_memory: int = 100_000
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layers of the actor's and the critics' MLPs (Tanh)."""
    lr: float = 3e-4
    eval_runs: int = 100
    """Held-out starts per evaluation (each paired with ``random`` and ``centroid``)."""
    eval_rounds: int = 5000
    eval_seed: int = 72010001
    """``swarm-env evaluate``'s default seed; training starts come from the run's seed."""
    out: Path = Path("runs/benchmarl")
    threads: int = 1
    """torch threads (the machine is shared; the env steps in numpy)."""
    device: str = "cpu"
    """Where BenchMARL samples, trains and keeps its buffer, and the env's tensors lie: any but
    ``"cpu"`` (``"cuda"``) puts the env on the torch backend there, its state on the device
    beside the policy."""
    backend: str = "numba"
    """The env's backend on the CPU: ``"torch"`` keeps its state in tensors there too."""
    algorithm_overrides: dict = field(default_factory=dict)
    """Per algorithm, fields of its BenchMARL config to set: ``{"mappo": {"lmbda": 0.95}}``."""


def task_of(setting: str) -> SwarmEnvTask:
    """The ``SwarmEnvTask`` member named ``setting`` (``sparse-n10`` -> ``SPARSE_N10``)."""
    try:
        return SwarmEnvTask[setting.upper().replace("-", "_")]
    except KeyError:
        names = ", ".join(t.setting for t in SwarmEnvTask)
        raise ValueError(f"unknown setting {setting!r}; choose from {names}") from None


def experiment_config(args: Args, folder: Path) -> ExperimentConfig:
    """BenchMARL's default experiment config with the recipe's budget, on ``args.device``, no
    BenchMARL evaluation, logging or checkpoints (the recipe evaluates the export itself)."""
    cfg = ExperimentConfig.get_from_yaml()
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = args.device
    cfg.lr = args.lr
    cfg.on_policy_collected_frames_per_batch = args.on_policy_frames_per_batch
    cfg.on_policy_n_envs_per_worker = args.num_envs
    cfg.on_policy_n_minibatch_iters = args.on_policy_minibatch_iters
    cfg.on_policy_minibatch_size = args.on_policy_minibatch_size
    cfg.off_policy_collected_frames_per_batch = args.off_policy_frames_per_batch
    cfg.off_policy_n_envs_per_worker = args.num_envs
    cfg.off_policy_n_optimizer_steps = args.off_policy_optimizer_steps
    cfg.off_policy_train_batch_size = args.off_policy_batch_size
    cfg.off_policy_memory_size = args.off_policy_memory
    cfg.evaluation = False
    cfg.render = False
    cfg.loggers = []
    cfg.create_json = False
    cfg.checkpoint_interval = 0
    cfg.checkpoint_at_end = False
    folder.mkdir(parents=True, exist_ok=True)
    cfg.save_folder = str(folder)
    return cfg


def make_experiment(args: Args, algorithm: str, setting: str, seed: int, folder: Path):
    """BenchMARL's ``Experiment`` of ``algorithm`` on ``setting`` with ``seed``."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r}; choose from {', '.join(ALGORITHMS)}")
    algo = ALGORITHMS[algorithm].get_from_yaml()
    for key, value in args.algorithm_overrides.get(algorithm, {}).items():
        setattr(algo, key, value)
    model = MlpConfig.get_from_yaml()
    model.num_cells = list(args.hidden)
    config = experiment_config(args, folder)
    config.max_n_frames = args.frames if algo.on_policy() else args.off_policy_frames
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="max_n_frames and max_n_iters")
        task = task_of(setting).load()
        if args.backend != "numba":
            task.config["backend"] = args.backend
        return Experiment(
            task=task,
            algorithm_config=algo,
            model_config=model,
            critic_model_config=copy.deepcopy(model),
            seed=seed,
            config=config,
        )


# -- the numpy export ---------------------------------------------------------------------------


def numpy_actor(experiment) -> tuple[list, dict]:
    """``(body, {"loc": ..., "scale": ...})`` of the experiment's shared actor: BenchMARL's
    ``Mlp`` (TorchRL's ``MultiAgentMLP`` with shared parameters) as ``ModelPolicy`` layers, its
    last linear layer split as ``NormalParamExtractor`` splits the output (first half the
    location, second half the scale before its mapping)."""
    from training.policy.model_policy import _layers

    policy = experiment.group_policies[GROUP]
    mlp = policy.module[0].module[0].mlp  # ProbabilisticActor > TensorDictSequential > Mlp
    if not mlp.share_params:
        raise ValueError("the numpy export runs one actor shared by every agent")
    extractor = policy.module[0].module[1].module
    if extractor.scale_mapping.__class__.__name__ != "biased_softplus":
        raise ValueError("the numpy export runs the biased_softplus_1.0 scale mapping only")
    layers = _layers(mlp.get_stateful_net(copy=True))
    w, b = layers[-1]
    half = w.shape[0] // 2
    return layers[:-1], {"loc": (w[:half], b[:half]), "scale": (w[half:], b[half:])}


def export_actor(experiment, algorithm: str, setting: str, folder: Path) -> Path:
    """Write the actor to ``folder/policy_numpy.npz`` (``training.policy.numpy_policy``)."""
    from training.policy import numpy_policy
    from training.policy.model_file import env_options

    body, heads = numpy_actor(experiment)
    options = dict(experiment.task.config)
    full_radius = bool(options.pop("full_radius", False))
    meta = {
        "algo": f"benchmarl_{algorithm}",
        "env": env_options(options),
        "full_radius": full_radius,
        "setting": setting,
    }
    return numpy_policy.write(folder, body, heads, meta, "tanh_normal")


# -- evaluation and the table -------------------------------------------------------------------


def evaluate_export(folder: Path, args: Args) -> dict:
    """``swarm-env evaluate``'s comparison of the export at ``folder`` with ``random`` and
    ``centroid`` on the setting's own size and topology: median final diameter, the paired
    difference to random and the gap closed."""
    from baselines.experiments.evaluate import evaluate
    from baselines.experiments.study_config import StudyConfig
    from training.policy import numpy_policy

    policy = numpy_policy.load(folder)
    opts = policy.options
    group = opts["topology"] if opts["topology"] != "mixed" else "sparse"
    config = StudyConfig(
        n_agents=int(opts["n_agents"]),
        runs=args.eval_runs,
        rounds=args.eval_rounds,
        groups=(group,),
        seed=args.eval_seed,
    )
    result = evaluate(policy, config, workers=1, progress=False, compare_with=("centroid",))
    comparison = result["comparison"]
    row = comparison["policies"][group][policy.describe()]
    return {
        "group": group,
        "median_final_diameter": row["median"],
        "random_median": comparison["groups"][group]["random_median"],
        "median_difference": row["median_difference"],
        "difference_ci95": row["difference_ci95"],
        "gap_closed": comparison["gap_closed"][group][policy.describe()]["fraction"],
    }


def run_one(args: Args, algorithm: str, setting: str, seed: int, log=print) -> dict:
    """Train, export and evaluate one algorithm x setting x seed; its row of the table."""
    folder = args.out / setting / algorithm / f"seed{seed}"
    experiment = make_experiment(args, algorithm, setting, seed, folder / "benchmarl")
    n_agents = int(experiment.task.config["n_agents"])
    start = time.perf_counter()
    experiment.run()
    wall = time.perf_counter() - start
    export_actor(experiment, algorithm, setting, folder)
    row = {
        "algorithm": algorithm,
        "setting": setting,
        "seed": seed,
        "frames": int(experiment.total_frames),
        "agent_steps": int(experiment.total_frames) * n_agents,
        "train_wall_s": wall,
        "agent_steps_per_s": int(experiment.total_frames) * n_agents / wall,
        **evaluate_export(folder, args),
    }
    log(
        f"{algorithm} {setting} seed {seed}: {row['agent_steps']:,} agent steps in {wall:.0f} s "
        f"({row['agent_steps_per_s']:,.0f}/s); median final diameter "
        f"{row['median_final_diameter']:.3f} (random {row['random_median']:.3f}), "
        f"paired difference {row['median_difference']:+.3f}, gap closed {row['gap_closed']}"
    )
    return row


def table(rows: list[dict]) -> str:
    """The algorithm x setting table (Markdown): medians over seeds."""
    head = (
        "| algorithm | setting | seeds | median final diameter | paired difference to random "
        "| gap closed | agent-steps/s | train wall s |"
    )
    lines = [head, "|" + "---|" * 8]

    def median(cell: list[dict], key: str) -> float:
        values = [r[key] for r in cell if r[key] is not None]
        return float(np.median(values)) if values else float("nan")

    for algorithm, setting in sorted({(r["algorithm"], r["setting"]) for r in rows}):
        cell = [r for r in rows if (r["algorithm"], r["setting"]) == (algorithm, setting)]

        def med(key, cell=cell):
            return median(cell, key)

        lines.append(
            f"| {algorithm} | {setting} | {len(cell)} | {med('median_final_diameter'):.3f} "
            f"| {med('median_difference'):+.3f} | {med('gap_closed'):+.0%} "
            f"| {med('agent_steps_per_s'):,.0f} | {med('train_wall_s'):.0f} |"
        )
    return "\n".join(lines) + "\n"


def keep_best(rows: list[dict], out: Path) -> list[Path]:
    """Copy each algorithm x setting's best seed (largest paired difference to random on the
    evaluation's starts) to ``out/best/<setting>-<algorithm>/``: a folder of exports that
    ``swarm-env leaderboard --models`` reads, on starts of its own that no run here used."""
    kept = []
    for algorithm, setting in sorted({(r["algorithm"], r["setting"]) for r in rows}):
        cell = [r for r in rows if (r["algorithm"], r["setting"]) == (algorithm, setting)]
        best = max(cell, key=lambda r: r["median_difference"])
        source = out / setting / algorithm / f"seed{best['seed']}"
        target = out / "best" / f"{setting}-{algorithm}"
        target.mkdir(parents=True, exist_ok=True)
        for name in ("policy_numpy.npz", "policy_numpy.json"):
            shutil.copyfile(source / name, target / name)
        kept.append(target)
    return kept


def main(argv=None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    defaults = Args()
    for name in ("algorithms", "settings", "seeds"):
        parser.add_argument(f"--{name}", default=",".join(map(str, getattr(defaults, name))))
    numbers = (
        "frames",
        "off_policy_frames",
        "on_policy_minibatch_iters",
        "eval_runs",
        "eval_rounds",
        "num_envs",
    )
    for name in numbers:
        parser.add_argument(
            f"--{name.replace('_', '-')}", type=int, default=getattr(defaults, name)
        )
    parser.add_argument("--out", type=Path, default=defaults.out)
    parser.add_argument(
        "--device", default=defaults.device, help="BenchMARL's and the env's device [cpu]"
    )
    parser.add_argument("--backend", default=defaults.backend, choices=("numba", "torch"))
    parsed = parser.parse_args(argv)
    args = dataclasses.replace(
        defaults,
        algorithms=tuple(parsed.algorithms.split(",")),
        settings=tuple(parsed.settings.split(",")),
        seeds=tuple(int(s) for s in parsed.seeds.split(",")),
        out=parsed.out,
        device=parsed.device,
        backend=parsed.backend,
        **{name: getattr(parsed, name) for name in numbers},
    )
    for setting in args.settings:
        task_of(setting)  # an unknown name fails before any training
    torch.set_num_threads(args.threads)
    rows = []
    for setting in args.settings:
        for algorithm in args.algorithms:
            for seed in args.seeds:
                rows.append(run_one(args, algorithm, setting, seed))
                args.out.mkdir(parents=True, exist_ok=True)
                (args.out / "table.json").write_text(json.dumps(rows, indent=1) + "\n")
                (args.out / "table.md").write_text(table(rows))
    kept = keep_best(rows, args.out)
    print(table(rows))
    print(f"wrote {args.out / 'table.md'} and {args.out / 'table.json'}; each run in")
    print(f"{args.out}/<setting>/<algorithm>/seed<seed>/; each cell's best seed's export in:")
    for path in kept:
        print(f"  {path}")
    return rows


if __name__ == "__main__":
    main()
