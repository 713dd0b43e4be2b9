"""What a topology study simulates (``StudyConfig``): its runs, groups and seed, and the
environment options of its swarms, held as one ``EnvOptions``; the paper's seed and groups, and
the seed offset each group draws its streams with (``group_seed_offset``)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from swarm_env import checks
from swarm_env.options import EnvOptions
from swarm_env.sim.band import ToleranceBand
from swarm_env.sim.dynamics import Dynamics
from swarm_env.task.topologies import TOPOLOGIES, check_sampling, get_topology

__all__ = [
    "DERIVED_OFFSETS",
    "GROUPS",
    "MODEL_OPTIONS",
    "PAPER_SEED",
    "RECORD_EVERY",
    "STUDY_VISIBILITY",
    "StudyConfig",
    "group_seed_offset",
]

PAPER_SEED = 72_010_001
GROUPS = ("complete", "dense", "medium", "sparse", "path")
DERIVED_OFFSETS = (10_000, 1_000, 1_000_000)
"""``(first, step, slots)`` of the offsets derived from a group's name: ``first + step * (crc32
(name) mod slots)``, above every built-in offset and, like them, a multiple of 1000 apart (so
seeds 1000 apart never share a group's streams)."""


def group_seed_offset(group: str) -> int:
    """What a study adds to its seed for ``group``: the topology's own ``seed_offset`` (each
    built-in group's, what every committed result was drawn with), else one derived from the
    name (``DERIVED_OFFSETS``: a CRC-32, the same in every process, Python version and run,
    unlike ``hash``). ValueError for an unknown group or a ``seed_offset`` that is not an
    integer >= 0."""
    import zlib

    own = getattr(get_topology(group), "seed_offset", None)
    if own is not None:
        return checks.integer(f"topology {group!r} seed_offset", own, 0)
    first, step, slots = DERIVED_OFFSETS
    return first + step * (zlib.crc32(group.encode("utf-8")) % slots)


RECORD_EVERY = 10


MODEL_OPTIONS = (
    "n_agents",
    "dim",
    "visibility",
    "sampling",
    "band_margin",
    "band_lock",
    *Dynamics.names(),
    "backend",
    "device",
)
"""The environment options a study takes (``swarm_env.options.EnvOptions``): its swarms, the
starts' sampling, the tolerance band, the model (``swarm_env.sim.dynamics``) and what steps it
(``backend``, ``device``)."""
STUDY_VISIBILITY = 50.0
"""The visibility radius V of a study's swarms (world units; results are in units of V)."""


@dataclass(frozen=True, init=False)
class StudyConfig:
    """What a topology study simulates: the runs, the groups, the seed, and the environment
    options of its swarms (``options``, an ``EnvOptions``, which checks them).

    Build it from keywords: the study's own (``runs``, ``rounds``, ``groups``, ``seed``,
    ``record_every``) and the environment options of ``MODEL_OPTIONS`` (``n_agents``, ``dim``,
    ``visibility``, ``sampling``, ``band_margin``, ``band_lock``, ``range_noise``, ...), or
    ``band`` (a ``ToleranceBand``) and ``dynamics`` (a ``Dynamics``) for their options at once;
    ``options`` gives them all, as an ``EnvOptions`` (the keywords given with it replace its
    values). Lengths are in units of ``visibility`` (``STUDY_VISIBILITY``, 50, by default);
    ``sampling`` is ``"disk"`` or ``"square"`` (how the groups draw their starts: the module
    docstring). The options' topology is the group whose starts have the most neighbours (it
    sizes the engine's memory estimate; each group draws its own starts) and ``compass`` is on
    (the study rotates requests itself).

    Raises:
        ValueError: naming the option, for a bad value (``EnvOptions``' message for the
            environment options), an unknown or repeated group, a group that cannot hold
            ``n_agents``, or two groups of the same seed offset.
        TypeError: for an unknown keyword.
    """

    options: EnvOptions
    runs: int = 200
    rounds: int = 5000
    groups: Sequence[str] = GROUPS
    seed: int = PAPER_SEED
    record_every: int = RECORD_EVERY

    def __init__(
        self,
        *,
        runs: int = 200,
        rounds: int = 5000,
        groups: Sequence[str] = GROUPS,
        seed: int = PAPER_SEED,
        record_every: int = RECORD_EVERY,
        options: EnvOptions | None = None,
        band: ToleranceBand | None = None,
        dynamics: Dynamics | None = None,
        **model: Any,
    ) -> None:
        set_ = object.__setattr__  # frozen
        unknown = sorted(set(model) - set(MODEL_OPTIONS))
        if unknown:
            raise TypeError(
                f"StudyConfig got unknown keyword(s) {', '.join(map(repr, unknown))}; the "
                f"environment options of a study are {', '.join(MODEL_OPTIONS)}"
            )
        values: dict[str, Any] = {"n_agents": 10, "visibility": STUDY_VISIBILITY}
        if options is not None:
            if not isinstance(options, EnvOptions):
                raise ValueError(f"options must be an EnvOptions, got {options!r}")
            values = {name: getattr(options, name) for name in MODEL_OPTIONS}
        if band is not None:
            if not isinstance(band, ToleranceBand):
                raise ValueError(f"band must be a ToleranceBand, got {band!r}")
            values.update(band_margin=band.margin, band_lock=band.lock)
        if dynamics is not None:
            if not isinstance(dynamics, Dynamics):
                raise ValueError(f"dynamics must be a Dynamics, got {dynamics!r}")
            values.update(dynamics.options())
        values.update(model)
        for name, value, low in (
            ("runs", runs, 1),
            ("rounds", rounds, 1),
            ("record_every", record_every, 1),
            ("seed", seed, 0),
        ):
            set_(self, name, checks.integer(name, value, low))
        set_(self, "groups", groups)
        n_agents = checks.integer("n_agents", values["n_agents"], 2)  # the groups need it
        sampling = check_sampling(values.get("sampling", "disk"))
        if not groups:
            raise ValueError("groups must name at least one topology group")
        for group in groups:
            if group not in TOPOLOGIES:
                raise ValueError(f"unknown group {group!r}; choose from {', '.join(TOPOLOGIES)}")
            get_topology(group, sampling).check(n_agents)
        if len(set(groups)) != len(groups):
            raise ValueError(f"groups must not repeat, got {list(groups)}")
        offsets: dict[int, str] = {}
        for group in groups:
            other = offsets.setdefault(group_seed_offset(group), group)
            if other != group:
                raise ValueError(
                    f"groups {other!r} and {group!r} have the same seed offset, so they would "
                    "draw the same random streams; give one of them its own seed_offset"
                )
        dim = EnvOptions.declaration("dim").validate("dim", values.get("dim", 2))
        densest = max(groups, key=lambda g: get_topology(g).degree_bound(n_agents, dim))
        set_(self, "options", EnvOptions.from_kwargs(topology=densest, compass=True, **values))

    @property
    def n_agents(self) -> int:
        """Agents per swarm."""
        return self.options.n_agents

    @property
    def dim(self) -> int:
        """2 (plane) or 3 (space)."""
        return self.options.dim

    @property
    def visibility(self) -> float:
        """The visibility radius V (world units)."""
        return self.options.visibility

    @property
    def sampling(self) -> str:
        """How the groups draw their starts: ``"disk"`` or ``"square"``."""
        return self.options.sampling

    @property
    def band(self) -> ToleranceBand:
        """The tolerance band (``band_margin``, ``band_lock``)."""
        return self.options.band

    @property
    def dynamics(self) -> Dynamics:
        """The model (``swarm_env.sim.dynamics``; ``IDEAL``: the paper's)."""
        return self.options.dynamics
