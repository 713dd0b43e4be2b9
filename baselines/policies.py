"""Reference direction policies behind one interface, for the batched core and the environment.

A policy turns what agents sense into displacement requests ``(batch, n, dim)`` in the closed
unit ball (the core's convention: the shield scales them to the certified radius). Range-only
policies see the ``sorted`` observation of the environment with ``history = 0`` and
``max_neighbors = n - 1``, batched: ``obs[b, i] = [r_1, ..., r_{n-1}, c]``, the ranges to agent
``i``'s visible neighbours in units of V sorted descending, padded with -1, and ``c`` its neighbour
count over ``n - 1``; they answer in the agent's body frame. The privileged ``centroid`` policy
reads positions instead and answers in the world frame.

The same object drives a batch of swarms (``baselines.study`` runs it over the core) and an
environment episode (``act_in_env``). Call ``reset(batch, n, dim, rng)`` at the start of each
episode; ``act(obs, rng, positions=None)`` each round.

=========  ===========  ====================================================================
name       sees         rule
=========  ===========  ====================================================================
random     nothing      uniform random direction, full radius (the paper's rule)
alpha      nothing      uniform random direction at ``alpha`` of the radius (the ablation)
ballistic  nothing      a fixed heading, the body x axis, full radius (deterministic)
tumble     ranges       run-and-tumble: keep the heading while the mean range to visible
                        neighbours grew since the last round, else draw a new random heading
probe      ranges       probe and go: ``2 dim`` small steps along the body axes estimate the
                        nearest neighbour's bearing from how its range changed, then one step
                        of the full radius straight away from it
centroid   positions    privileged, not range-only: straight away from the swarm's centroid
stay       nothing      never move
=========  ===========  ====================================================================
"""

from __future__ import annotations

import numpy as np

from swarm_env import checks
from swarm_env.options import LARGE_SWARM_SLOTS
from swarm_env.sim.core import random_directions
from swarm_env.task.actions import VectorAction
from swarm_env.task.observations import encode_frames

__all__ = [
    "POLICIES",
    "Alpha",
    "Ballistic",
    "Centroid",
    "Policy",
    "RandomDirection",
    "Stay",
    "Tumble",
    "UnknownPolicyFormat",
    "act_in_env",
    "load_policy",
    "make_policy",
    "model_folders",
    "names_a_path",
    "register_policy",
    "run_env_episode",
    "shipped_models",
    "mean_visible_range",
    "nearest_range",
    "probe_axes",
    "nearest_visible_range",
    "frame_radius",
    "Probe",
]


def mean_visible_range(obs: np.ndarray) -> np.ndarray:
    """Mean range (units of V) to the visible neighbours from ``sorted`` observations (0: none)."""
    ranges = obs[..., :-1]
    seen = ranges >= 0.0
    count = seen.sum(axis=-1)
    return np.where(seen, ranges, 0.0).sum(axis=-1) / np.maximum(count, 1)


def nearest_visible_range(obs: np.ndarray) -> np.ndarray:
    """Smallest range (units of V) to the visible neighbours from ``sorted`` observations (NaN:
    none)."""
    return nearest_range(obs[..., :-1])


def nearest_range(ranges: np.ndarray) -> np.ndarray:
    """Smallest of ``ranges`` ``(..., slots)`` that is not padding (-1), NaN where all are: a
    frame's ranges without its neighbour count (``nearest_visible_range``)."""
    smallest = np.where(ranges >= 0.0, ranges, np.inf).min(axis=-1)
    return np.where(np.isfinite(smallest), smallest, np.nan)


def frame_radius(obs: np.ndarray) -> np.ndarray:
    """The certified radius ``(1 - d_max / V) / 2`` in units of V of ``sorted`` observations,
    whose first slot is the farthest visible range (-1 padding: no neighbour, radius 1/2)."""
    return np.maximum((1.0 - np.maximum(obs[..., 0], 0.0)) / 2.0, 0.0)


def _every_slot(view, visibility: float) -> np.ndarray:
    return encode_frames(view, visibility, "sorted")


def _farthest_slots(view, visibility: float) -> np.ndarray:
    return encode_frames(view, visibility, "sorted", max_neighbors=LARGE_SWARM_SLOTS)


class Policy:
    """The interface. Subclasses set the class attributes and implement ``act``.

    Attributes:
        name: the policy's name on the command line.
        observes: needs the range observation (else ``act`` gets ``obs=None`` from the core runner).
        privileged: needs world positions ``(batch, n, dim)`` (not range-only).
        body_frame: requests are in each agent's body frame (rotated into the world by the runner
            or the environment); False means world frame.
        isotropic: the requests' distribution is invariant under rotation, so the core runner may
            skip drawing body frames (the result is the same in distribution).
    """

    name = "policy"
    observes = False
    privileged = False
    body_frame = True
    isotropic = False

    def reset(self, batch: int, n: int, dim: int, rng: np.random.Generator) -> None:
        self.shape = (batch, n, dim)

    def observe(self, view, visibility: float) -> np.ndarray:
        """The observation ``act`` takes, from a batch's ``swarm_env.sim.core.RangeView``: by
        default the ``sorted`` frame with every neighbour slot, ``(batch, n, n)`` float32; from
        a large swarm's neighbour lists (``core.SparseView``) the farthest
        ``options.LARGE_SWARM_SLOTS`` (64), so that no ``n x n`` array is made. A policy that
        reads another encoding overrides this (a trained model does)."""
        return view.apply(_every_slot, _farthest_slots, visibility)

    def act(
        self, obs: np.ndarray | None, rng: np.random.Generator, positions: np.ndarray | None = None
    ) -> np.ndarray:
        raise NotImplementedError

    def describe(self) -> str:
        return self.name


class RandomDirection(Policy):
    """The paper's rule: a uniformly random direction at the full certified radius."""

    name = "random"
    isotropic = True

    def act(self, obs, rng, positions=None):
        return random_directions(rng, *self.shape)


class Alpha(Policy):
    """A uniformly random direction at a fraction ``alpha`` in [0, 1] of the radius."""

    name = "alpha"
    isotropic = True

    def __init__(self, alpha: float = 0.5):
        if not 0.0 <= float(alpha) <= 1.0:
            raise ValueError(f"alpha must lie in [0, 1], got {alpha!r}")
        self.alpha = float(alpha)

    def act(self, obs, rng, positions=None):
        return random_directions(rng, *self.shape) * self.alpha

    def describe(self) -> str:
        return f"alpha={self.alpha:g}"


class Ballistic(Policy):
    """Always the body x axis at full radius: memoryless and deterministic given the frames."""

    name = "ballistic"

    def act(self, obs, rng, positions=None):
        req = np.zeros(self.shape)
        req[..., 0] = 1.0
        return req


class Tumble(Policy):
    """Run and tumble, range-only, one round of memory.

    The statistic is the mean range to the visible neighbours (units of V). After each round an
    agent keeps its heading if the statistic grew strictly, otherwise it draws a new uniformly
    random heading (in its body frame, which persists between rounds). First round: random.
    """

    name = "tumble"
    observes = True

    def reset(self, batch, n, dim, rng):
        super().reset(batch, n, dim, rng)
        self.heading = random_directions(rng, batch, n, dim)
        self.last = None

    def statistic(self, obs: np.ndarray) -> np.ndarray:
        """What the agent keeps its heading for while it grows: the mean visible range. A
        subclass may read another (a NaN never counts as growth)."""
        return mean_visible_range(obs)

    def act(self, obs, rng, positions=None):
        if obs is None:
            raise ValueError("tumble needs the range observation")
        stat = self.statistic(np.asarray(obs, dtype=np.float64))
        if self.last is not None:
            tumble = ~(stat > self.last)
            fresh = random_directions(rng, *self.shape)
            self.heading = np.where(tumble[..., None], fresh, self.heading)
        self.last = stat
        return self.heading.copy()


class Probe(Policy):
    """Probe and go, range-only: estimate the nearest neighbour's bearing, then step away.

    Cycles of ``2 dim + 1`` rounds. In the first ``2 dim`` the agent probes: it asks for
    ``eps`` (default 5%) of its certified radius along its body axes ``+e_1, ..., +e_dim,
    -e_1, ..., -e_dim``, which brings it nearly back to where it started. A step ``s u`` changes the
    range of a neighbour at bearing ``b`` (a unit vector in the body frame) by about ``-s u.b``,
    so each probe gives one equation ``(r_new - r_old) / s = -u.b`` for the nearest visible
    range ``r``. The agent knows ``s``: it is ``eps`` times its radius ``(1 - d_max / V) / 2`` in
    units of V, which the frame gives. In the last round of the cycle it solves the equations by
    least squares and asks for the full radius straight away from the estimated bearing.

    The neighbours probe in the same rounds, by steps as small, and that is the estimate's
    noise. The probes barely move the swarm, so the equations of one cycle all describe one
    configuration, and the margins that the large steps spend are left for the step that uses
    the estimate. A probe with no visible neighbour before or after it gives no equation; where
    the equations do not span the space (no neighbour, a locked agent whose step is 0), the
    last round goes in a uniformly random direction instead. Range noise larger than the
    probes' range changes (``eps`` times the radius) drowns the estimate.
    """

    name = "probe"
    observes = True

    def __init__(self, eps: float = 0.05):
        if not 0.0 < float(eps) <= 1.0:
            raise ValueError(f"eps must lie in (0, 1], got {eps!r}")
        self.eps = float(eps)

    def reset(self, batch, n, dim, rng):
        super().reset(batch, n, dim, rng)
        self.round = 0
        self.normal = np.zeros((batch, n, dim, dim))  # sum of u u^T over the cycle's probes
        self.moment = np.zeros((batch, n, dim))  # sum of the range change over the step, times u
        self.probe = self.last = self.step = None

    def act(self, obs, rng, positions=None):
        if obs is None:
            raise ValueError("probe needs the range observation")
        obs = np.asarray(obs, dtype=np.float64)
        nearest = nearest_visible_range(obs)
        if self.probe is not None:  # the last round was a probe: its equation
            moved = self.eps * self.step
            change = (nearest - self.last) / np.where(moved > 0.0, moved, 1.0)
            known = np.isfinite(change) & (moved > 0.0)
            u = np.where(known[..., None], self.probe, 0.0)
            self.normal += u[..., :, None] * u[..., None, :]
            self.moment += np.where(known, change, 0.0)[..., None] * u
        dim = self.shape[-1]
        phase = self.round % (2 * dim + 1)
        self.round += 1
        self.last, self.step = nearest, frame_radius(obs)
        if phase < 2 * dim:
            if phase == 0:
                self.normal[:] = 0.0
                self.moment[:] = 0.0
            self.probe = np.broadcast_to(probe_axes(dim)[phase], self.shape)
            return self.eps * self.probe
        self.probe = None
        away, solved = _away_from_bearing(self.normal, self.moment)
        return np.where(solved[..., None], away, random_directions(rng, *self.shape))

    def window_requests(self, ranges, requests, radius):
        """The next request as a function of an observation window alone (what a network with
        ``history >= 2 dim`` sees), for imitation: ``(requests (M, dim), solved (M,))``.

        ``ranges`` ``(M, k + 1, slots)`` are the frames newest first (-1 padding),
        ``requests`` ``(M, k, dim)`` the agent's last requests newest first and ``radius``
        ``(M, k)`` the certified radius of each older frame. The place in the cycle is read from
        the last request: a short one (under half way from ``eps`` to a full step) is the probe
        of the schedule nearest it in direction, and the next probe follows, or after the last
        one the step away; after a long one comes the cycle's first probe. The step away is
        solved as ``act`` solves it, from the last ``2 dim`` requests as they were made (each
        its own length and direction), so a student whose probes are a little off is still
        told where to go; ``solved`` is False where the equations do not span the space
        (``act`` would go in a random direction). Run as a policy it takes ``act``'s steps."""
        ranges, requests = np.asarray(ranges, np.float64), np.asarray(requests, np.float64)
        m, k, dim = requests.shape
        if k < 2 * dim:
            raise ValueError(f"probe's window needs history >= {2 * dim}, got {k}")
        axes = probe_axes(dim)
        near = nearest_range(ranges)  # (M, k + 1)
        made = requests[:, : 2 * dim]  # the last 2 dim requests, newest first
        length = np.sqrt((made * made).sum(axis=-1))
        moved = length * radius[:, : 2 * dim]
        change = (near[:, : 2 * dim] - near[:, 1 : 2 * dim + 1]) / np.where(moved > 0, moved, 1.0)
        known = np.isfinite(change) & (moved > 0.0)
        u = np.where(known[..., None], made / np.where(length > 0, length, 1.0)[..., None], 0.0)
        normal = np.einsum("mki,mkj->mij", u, u)
        moment = (np.where(known, change, 0.0)[..., None] * u).sum(axis=1)
        away, solved = _away_from_bearing(normal, moment)
        short = (length[:, 0] > 0.0) & (length[:, 0] < (1.0 + self.eps) / 2.0)
        last = np.where(short, (made[:, 0] @ axes.T).argmax(axis=-1), -1)
        out = self.eps * axes[np.where(last + 1 < 2 * dim, last + 1, 0)]
        go = last == 2 * dim - 1
        out[go] = away[go]
        return out, ~go | solved

    def describe(self) -> str:
        return self.name if self.eps == 0.05 else f"probe(eps={self.eps:g})"


def probe_axes(dim: int) -> np.ndarray:
    """The directions of ``Probe``'s probes in one cycle, in order: ``+e_1, ..., +e_dim, -e_1,
    ..., -e_dim`` ``(2 dim, dim)``."""
    return np.concatenate([np.eye(dim), -np.eye(dim)])


def _away_from_bearing(normal, moment):
    """``(unit vectors (..., dim), solved (...))`` away from the bearing ``b`` that probes' range
    changes ``change = -u.b`` give by least squares: ``b = -normal^-1 moment``, with ``normal``
    the sum of ``u u^T`` and ``moment`` of ``change u``; not solved where ``normal`` is singular."""
    dim = normal.shape[-1]
    solved = np.linalg.det(normal) > 1e-6
    normal = np.where(solved[..., None, None], normal, np.eye(dim))
    away = np.linalg.solve(normal, moment[..., None])[..., 0]
    norm = np.sqrt((away * away).sum(axis=-1, keepdims=True))
    solved &= norm[..., 0] > 0.0
    return away / np.where(norm > 0.0, norm, 1.0), solved


class Centroid(Policy):
    """Privileged (reads positions, not range-only): straight away from the swarm's centroid."""

    name = "centroid"
    privileged = True
    body_frame = False

    def act(self, obs, rng, positions=None):
        if positions is None:
            raise ValueError(
                "the centroid policy is privileged: it needs positions (world frame), which a "
                "range-only setting does not provide"
            )
        pos = np.asarray(positions, dtype=np.float64)
        away = pos - pos.mean(axis=1, keepdims=True)
        norm = np.sqrt((away * away).sum(axis=-1, keepdims=True))
        return np.divide(away, norm, out=np.zeros_like(away), where=norm > 0)


class Stay(Policy):
    """Never move (zero requests)."""

    name = "stay"
    isotropic = True

    def act(self, obs, rng, positions=None):
        return np.zeros(self.shape)


POLICIES: dict[str, type[Policy]] = {}
"""Policies by name (``--policy NAME``, ``make_policy``); add one with ``register_policy``."""


def register_policy(cls: type[Policy]) -> type[Policy]:
    """Add a ``Policy`` subclass to ``POLICIES`` under its ``name`` (usable as a decorator)."""
    return checks.register(POLICIES, cls.name, cls, "policy")


for _cls in (RandomDirection, Alpha, Ballistic, Tumble, Probe, Centroid, Stay):
    register_policy(_cls)


def make_policy(name: str | Policy) -> Policy:
    """A policy by name (a fresh instance of the class registered in ``POLICIES``; ``alpha=0.25``
    style sets alpha), or a ``Policy`` instance, returned as it is. ValueError naming the
    choices."""
    if isinstance(name, Policy):
        return name
    if not isinstance(name, str):
        raise ValueError(f"a policy is a name or a Policy, got {name!r}")
    base, _, arg = name.partition("=")
    if base not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; choose one of {', '.join(POLICIES)}")
    if arg:
        if base != "alpha":
            raise ValueError(f"policy {base!r} takes no parameter, got {name!r}")
        try:
            return Alpha(float(arg))
        except ValueError as err:
            raise ValueError(f"bad policy {name!r}: {err}") from None
    return POLICIES[base]()


POLICY_LOADERS = "swarm_env.policy_loaders"
"""The entry-point group of loaders of trained policies: ``loader(path) -> Policy``."""
SHIPPED_MODELS = "swarm_env.shipped_models"
"""The entry-point group of the folders of shipped models: ``folder() -> Path | None``, each
folder holding one folder per model (``training`` registers ``training/models``)."""
MODEL_FILES = ("model.zip", "policy_numpy.npz")
"""What makes a folder a model's: one of these files in it."""
MODEL_SUFFIXES = (".zip", ".npz")
"""The suffixes that make a policy spec a path by themselves (``model.zip``,
``policy_numpy.npz``)."""


def names_a_path(spec: str) -> bool:
    """Whether the policy spec ``spec`` is a model's path: one with a ``/`` (``./run``,
    ``runs/ppo``) or a model file's suffix (``model.zip``, ``policy_numpy.npz``). Any other spec
    is a name: a registered baseline (``random``, ``alpha=0.5``) or a shipped model (``any-n``),
    never looked up in the working folder (a folder there named ``any-n`` does not replace the
    shipped model)."""
    import os

    return "/" in spec or os.sep in spec or spec.endswith(MODEL_SUFFIXES)


def _did_you_mean(spec: str) -> str:
    """``; did you mean ./spec`` where the working folder holds a file or folder ``spec``."""
    import os

    return f"; did you mean ./{spec} (a file or folder here)?" if os.path.lexists(spec) else ""


class UnknownPolicyFormat(ValueError):
    """What a loader of ``POLICY_LOADERS`` raises for a path that is not its kind of file:
    ``load_policy`` then tries the next loader (any other error is the answer)."""


def model_folders(folder) -> list:
    """The folders directly under ``folder`` that hold a name ``model.zip`` or
    ``policy_numpy.npz``, whatever it is, in name order (none when ``folder`` does not exist):
    a FIFO or a link under a model's name is then refused as the model loads, not passed over."""
    import os
    from pathlib import Path

    folder = Path(folder)
    if not folder.is_dir():
        return []
    return sorted(
        p
        for p in folder.iterdir()
        if p.is_dir() and any(os.path.lexists(p / f) for f in MODEL_FILES)
    )


def shipped_models() -> dict:
    """The models the installed packages ship, by name: ``{name: folder}``, from the folders
    of the entry-point group ``SHIPPED_MODELS`` (the installed package's own files, found with
    ``importlib.resources``: the same in a wheel and in a checkout). A name two packages ship
    is the first one's, in the order of the entry points' names."""
    from importlib.metadata import entry_points

    found: dict = {}
    for ep in sorted(entry_points(group=SHIPPED_MODELS), key=lambda ep: ep.name):
        try:
            folder = ep.load()()
        except ImportError:
            continue
        for path in model_folders(folder) if folder is not None else []:
            found.setdefault(path.name, path)
    return found


def _train_hint() -> str:
    from swarm_env.install import extra_hint

    return extra_hint("train")


def load_policy(spec: str | Policy) -> Policy:
    """A baseline by name (``make_policy``), a shipped model by name (``any-n``, ``sparse-n10``:
    ``shipped_models``), a trained model from a path (``names_a_path``: one with a ``/`` or a
    ``.zip`` / ``.npz`` suffix, a file or a folder), or a ``Policy`` instance (returned as it
    is). A bare name is never a file of the working folder: ``./NAME`` is.

    A model goes to the loaders registered under the entry-point group ``POLICY_LOADERS``
    (``training`` registers ``ModelPolicy.load``, which unpickles nothing: weights and options
    only, sizes bounded, so evaluating a zip never runs code from it, and the numpy export of
    an RLlib run); so ``baselines`` needs no import of ``training``. The loaders are tried in
    the order of their names; one that raises ``UnknownPolicyFormat`` passes the path on.
    ValueError for an unknown name, when no loader is installed or none can read it.
    """
    if isinstance(spec, Policy) or not isinstance(spec, str):
        return make_policy(spec)
    label = None
    if not names_a_path(spec):  # a name: the registry's or a shipped model's, nothing else
        if spec.partition("=")[0] in POLICIES:
            return make_policy(spec)
        shipped = shipped_models()
        if spec not in shipped:
            names = ", ".join(shipped) or "none installed"
            raise ValueError(
                f"unknown policy {spec!r}; choose one of {', '.join(POLICIES)}, a shipped model "
                f"({names}), or give a model's path (with a / or a .zip or .npz suffix)"
                + _did_you_mean(spec)
            )
        label, spec = spec, str(shipped[spec])
    from importlib.metadata import entry_points

    loaders = sorted(entry_points(group=POLICY_LOADERS), key=lambda ep: ep.name)
    errors, declined = [], []
    for ep in loaders:
        try:
            policy = ep.load()(spec)
        except UnknownPolicyFormat as err:  # not this loader's kind of file: the next one
            declined.append(f"{ep.name}: {err}")
            continue
        except ImportError as err:  # e.g. the train extra (torch) is not installed
            errors.append(f"{ep.name}: {err}")
            continue
        if label is not None and hasattr(policy, "label"):
            policy.label = label  # tables and records name a shipped model by its name
        return policy
    if not loaders:
        raise ValueError(f"{spec}: no loader of trained policies is installed (reinstall it)")
    if not errors:
        raise ValueError(f"{spec}: no installed loader reads it: " + "; ".join(declined))
    raise ValueError(
        f"{spec}: this model needs the train extra ({_train_hint()}): " + "; ".join(errors)
    )


def _check_env(policy: Policy, env) -> None:
    problems = []
    if type(env.engine.action) is not VectorAction:
        problems.append(f"action_type='vector' (got {env.options.action_type!r})")
    if (policy.privileged or not policy.body_frame) and not env.options.compass:
        problems.append("compass=True (it acts in the world frame)")
    if problems:
        raise ValueError(
            f"policy {policy.describe()!r} needs an environment with " + "; ".join(problems)
        )


def act_in_env(policy: Policy, env, observations: dict, rng: np.random.Generator) -> dict:
    """One round of ``policy`` in a ``swarm_env.parallel_env``: observations dict -> actions dict.

    Call ``policy.reset(1, o.n_agents, o.dim, rng)`` (``o = env.options``) after each
    ``env.reset``. A policy that observes encodes what the agents sense its own way
    (``policy.observe`` of the environment's ``range_view()``), whatever the environment's
    observation options, so ``observations`` is not read (it is kept for older callers).
    Privileged policies read ``env.state()`` (positions relative to the centroid, units of V)
    and need ``compass=True``; ValueError when the environment's options do not fit the policy.
    """
    _check_env(policy, env)
    agents = env.possible_agents
    obs = policy.observe(env.range_view(), env.options.visibility) if policy.observes else None
    positions = (
        env.state().reshape(1, env.options.n_agents, env.options.dim) if policy.privileged else None
    )
    req = np.asarray(policy.act(obs, rng, positions=positions), dtype=np.float64)[0]
    return {a: req[i].astype(np.float32) for i, a in enumerate(agents)}


def run_env_episode(policy: Policy, env, seed: int) -> dict:
    """Play one episode of ``policy`` in ``env`` from ``reset(seed=seed)``; the last infos."""
    rng = np.random.default_rng(seed)
    observations, infos = env.reset(seed=seed)
    policy.reset(1, env.options.n_agents, env.options.dim, rng)
    while env.agents:
        observations, _, _, _, infos = env.step(act_in_env(policy, env, observations, rng))
    return infos
