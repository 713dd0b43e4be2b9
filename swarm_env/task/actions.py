"""Actions of the PettingZoo environment: body frames, action spaces, and requests from actions.

An agent has no compass: it acts in its own *body frame*, a rotation drawn once per episode
(``draw_body_frames``). Every action type is turned into a *displacement request* in the body
frame, a vector in the closed unit ball whose length is the fraction of the certified radius used
(the core's convention, ``swarm_env.sim.core.step``); the environment rotates it into the world
frame and the core's shield scales it.

===========  ============================  =======================================================
type         space                         request in the body frame
===========  ============================  =======================================================
vector       ``Box(-1, 1, (dim,))``        the action itself; longer than 1 it is projected onto
                                           the unit sphere (so ``(1, 1)`` means full radius along
                                           the diagonal), however long (``shorten_huge``); zero
                                           means stay
angle (2-D)  ``Box(-1, 1, (1,))``          ``(cos(pi a), sin(pi a))``: heading ``pi a``, full
                                           radius (``|a| >= 2**53``, an even integer: heading 0)
discrete     ``Discrete(n_directions+1)``  0 means stay; ``k >= 1`` the unit heading ``k - 1``
                                           of ``headings(dim, n_directions)``, full radius
===========  ============================  =======================================================
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces

from swarm_env.sim import kernels
from swarm_env.task.component import Component, register

__all__ = [
    "ACTIONS",
    "ActionType",
    "AngleAction",
    "DiscreteAction",
    "VectorAction",
    "draw_body_frames",
    "headings",
    "register_action",
    "shorten_huge",
    "to_world",
    "unit_requests",
]


def draw_body_frames(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    """Independent uniformly random rotations, ``(n, dim, dim)``: body axes to world axes.

    dim 2: a uniform angle. dim 3: a uniform unit quaternion (four normals, normalised), which is
    exactly Haar-distributed on SO(3). Each matrix is orthogonal with determinant +1.
    """
    if dim == 2:
        angle = rng.random(n) * (2.0 * math.pi)
        c, s = np.cos(angle), np.sin(angle)
        out = np.empty((n, 2, 2))
        out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1] = c, -s, s, c
        return out
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


_TAME_SQ = 2.0**1000
"""Below this sum of squares (a ``vdot`` over a whole array) no entry is near overflow: every
row's squared norm is finite, and a rotation of it cannot overflow (``shorten_huge``,
``to_world``)."""


def to_world(frames: np.ndarray, body: np.ndarray) -> np.ndarray:
    """Body-frame vectors ``(..., dim)`` in world axes: ``frames (..., dim, dim) @ body``.

    One definition for every runner (the engine, the studies), so a policy's requests land the
    same everywhere. Written out, the products summed over the body axes in order
    (``f[..., :, 0] * x + f[..., :, 1] * y (+ f[..., :, 2] * z)``), so the bits depend on no
    library's loops; in 2-D compiled (``kernels.geometry.rotate_2d``, the same bits) when the
    shapes match without broadcasting.

    Finite vectors give finite ones: a vector whose rotation would overflow (a component beyond
    about ``1.7e308 / 3``) is rotated at a quarter of its length instead (exact, a power of two:
    the same direction, still far longer than 1, so the shield projects it onto the unit sphere
    all the same). Other vectors keep the bits above.
    """
    if body.shape[-1] == 2:
        if frames.shape[:-2] == body.shape[:-1] and frames.dtype == body.dtype == np.float64:
            out = np.empty(body.shape)
            # The quarter-length rule is in the kernel (a branch per row).
            kernels.geometry.rotate_2d(
                np.ascontiguousarray(frames).reshape(-1, 2, 2),
                np.ascontiguousarray(body).reshape(-1, 2),
                out.reshape(-1, 2),
            )
            return out
    if np.vdot(body, body) <= _TAME_SQ:  # also False for a NaN or an infinity
        return _rotate(frames, body)
    with np.errstate(over="ignore", invalid="ignore"):
        out = _rotate(frames, body)
        bad = ~np.isfinite(out).all(axis=-1)
        if bad.any():
            f = np.broadcast_to(frames, out.shape + out.shape[-1:])[bad]
            v = np.broadcast_to(body, out.shape)[bad] * 0.25
            out[bad] = _rotate(f, v)
    return out


def _rotate(frames: np.ndarray, body: np.ndarray) -> np.ndarray:
    # Summed over the body axes in order (x, then y, then z), written out: einsum's order of
    # the three products depends on its loops (it adds x and z first here), the torch engine's
    # rotation (task.torch_task.to_world) is the same sum.
    out = frames[..., :, 0] * body[..., 0, None]
    for k in range(1, body.shape[-1]):
        out = out + frames[..., :, k] * body[..., k, None]
    return out


def unit_requests(actions: np.ndarray) -> np.ndarray:
    """Rows scaled to unit length (zero rows stay zero): the whole certified radius in the same
    direction, what ``full_radius`` asks of a learner's requests (training, the exported
    policies, the TorchRL env)."""
    norm = np.sqrt((actions * actions).sum(axis=-1, keepdims=True))
    return np.divide(actions, norm, out=np.zeros_like(actions), where=norm > 0)


def shorten_huge(requests: np.ndarray) -> np.ndarray:
    """Finite requests ``(m, dim)`` float64 with every row's squared norm finite: a row whose
    squared norm overflows (a component beyond about ``1.3e154``) is divided by its largest
    ``|component|``, as the core's step does before projecting it (``kernels.shield._move``), so the
    step moves it by the same bits; other rows (and an array without such a row) are returned
    as they are. What the history of requests records then stays right, and no rotation of a
    row overflows (``to_world``). Costs one ``vdot`` over the array."""
    if np.vdot(requests, requests) <= _TAME_SQ:
        return requests
    with np.errstate(over="ignore"):
        sq = requests[:, 0] * requests[:, 0]
        for k in range(1, requests.shape[1]):
            sq = sq + requests[:, k] * requests[:, k]  # the kernel's order: x, then y, then z
    over = sq == np.inf
    if not over.any():
        return requests
    out = requests.copy()  # never the caller's array
    rows = out[over]
    out[over] = rows / np.abs(rows).max(axis=1, keepdims=True)
    return out


def headings(dim: int, n_directions: int) -> np.ndarray:
    """The discrete action's unit headings, ``(n_directions, dim)``.

    dim 2: angles ``2 pi k / n_directions``, evenly spaced starting along the body x axis.
    dim 3: the Fibonacci lattice on the sphere (``z = 1 - (2k + 1) / n``, azimuth ``k`` times the
    golden angle), the usual near-uniform spacing of ``n`` points.
    """
    k = np.arange(n_directions)
    if dim == 2:
        angle = 2.0 * math.pi * k / n_directions
        return np.stack([np.cos(angle), np.sin(angle)], axis=1)
    z = 1.0 - (2.0 * k + 1.0) / n_directions
    ring = np.sqrt(1.0 - z * z)
    azimuth = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([ring * np.cos(azimuth), ring * np.sin(azimuth), z], axis=1)


def _real(arr: np.ndarray) -> bool:
    """Integer or floating point (not bool, not complex, not object)."""
    return arr.dtype.kind in "iuf"


def _has_bool(values: list) -> bool:
    """A bool among the actions (numpy would silently turn it into 0 or 1)."""
    for v in values:
        t = type(v)
        if t is bool or t is np.bool_ or (t is np.ndarray and v.dtype.kind == "b"):
            return True
    return False


class ActionType(Component):
    """How one kind of action becomes a body-frame displacement request.

    Subclasses set ``name``, build their ``space`` and turn an array of ``m`` actions into
    requests ``(m, dim)`` (``decode``), naming the offending row in every ValueError. The
    ``action_type`` option takes an instance (for the options' ``dim``) or the name of a class
    registered in ``ACTIONS`` (``register_action``), which ``from_options`` builds.

    Attributes:
        name: the ``action_type=`` option that selects it once registered.
        dim: the dimension it acts in.
        n_directions: the headings of a discrete type (others ignore it).
        decodes_checked: ``decode`` always returns finite float64 requests ``(m, dim)`` with a
            finite squared norm, so the engine checks nothing (the built-in types). False (the
            default): the engine checks the shape and finiteness of what ``decode`` returned
            and shortens huge requests. Each class makes the promise for itself: it is not
            inherited (a subclass of ``VectorAction`` is checked unless it sets it again).
    """

    name = "action"
    decodes_checked: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "decodes_checked" not in cls.__dict__:  # a promise about its own decode only
            cls.decodes_checked = False

    def __init__(self, dim: int, n_directions: int = 8):
        self.dim = dim
        self.n_directions = n_directions

    @classmethod
    def from_options(cls, options: Any) -> ActionType:
        """The action type ``action_type="name"`` selects.

        Args:
            options: the ``EnvOptions`` (``dim`` and ``n_directions`` are read).

        Returns:
            ``cls(options.dim, options.n_directions)``.
        """
        return cls(options.dim, options.n_directions)

    @classmethod
    def check_dim(cls, dim: int) -> None:
        """Check that this action type exists in ``dim`` dimensions.

        Raises:
            ValueError: it does not.
        """

    def space(self) -> spaces.Space:
        """A new action space of one agent."""
        raise NotImplementedError

    @property
    def continuous(self) -> bool:
        """Whether an action is a point of a ``Box`` (what continuous-action learners need)."""
        return isinstance(self.space(), spaces.Box)

    @property
    def takes_length(self) -> bool:
        """Whether an action is a ``Box`` vector of one number per dimension whose length is
        the fraction of the certified radius taken (as ``"vector"``'s): so a learner's
        ``full_radius`` can set it to 1, and a teacher's short probes can be given."""
        space = self.space()
        return isinstance(space, spaces.Box) and space.shape == (self.dim,)

    def decode(self, actions: np.ndarray, name=None) -> np.ndarray:
        """Body-frame requests ``(m, dim)`` float64 from ``m`` actions; ``name(row)`` names a row
        in errors (default ``"slot {row}"``)."""
        raise NotImplementedError

    def stack(self, values: list, agents: list[str]) -> np.ndarray:
        """One action per agent (a dict's values, in agent order) as the array ``decode`` takes;
        ValueError naming the first agent whose action does not fit."""
        raise NotImplementedError


class _BoxAction(ActionType):
    width = 1

    def stack(self, values, agents):
        shape = (len(agents), self.width)
        try:
            arr = np.asarray(values)
        except ValueError:  # ragged
            arr = None
        if arr is not None and arr.shape == shape[:1] and self.width == 1:
            arr = arr[:, None]  # a scalar per agent
        if arr is None or arr.shape != shape or not _real(arr) or _has_bool(values):
            self._raise_bad(values, agents)
        return arr

    def _raise_bad(self, values, agents):
        shape = (self.width,)
        for agent, value in zip(agents, values, strict=True):
            try:
                v = np.asarray(value)
            except ValueError:
                v = None
            ok = v is not None and _real(v) and not _has_bool([value])
            ok = ok and (v.shape == shape or (self.width == 1 and not v.shape))
            if not ok:
                raise ValueError(
                    f"action of agent {agent!r} must be a real array of shape {shape}, "
                    f"got {value!r}"
                )
        raise ValueError(f"actions must stack into shape {(len(agents),) + shape}")

    def _checked(self, actions, name) -> tuple[np.ndarray, bool]:
        """The actions as ``(m, width)`` float64, every one finite (else ValueError naming the
        row), and whether they are calm: their sum of squares at most ``_TAME_SQ``, so no
        entry is near overflow (one ``vdot``, which also finds a NaN or an infinity)."""
        name = name or (lambda row: f"slot {row}")
        arr = np.asarray(actions)
        if not _real(arr):
            raise ValueError(
                f"actions must be real numbers (not bool or complex), got dtype {arr.dtype}"
            )
        m = arr.shape[0] if arr.ndim else 0
        if self.width == 1 and arr.ndim == 1:
            arr = arr[:, None]
        if arr.shape != (m, self.width):
            raise ValueError(f"actions must have shape ({m}, {self.width}), got {arr.shape}")
        arr = np.asarray(arr, dtype=np.float64)
        calm = bool(np.vdot(arr, arr) <= _TAME_SQ)  # False for a NaN, an infinity, a huge value
        if not calm:
            finite = np.isfinite(arr).all(axis=1)
            if not finite.all():
                row = int(np.argmin(finite))
                raise ValueError(f"action of {name(row)} must be finite, got {arr[row]}")
        return arr, calm


class VectorAction(_BoxAction):
    """``Box(-1, 1, (dim,))``: the request itself, projected onto the unit ball by the core
    (rows too long to square in float64 divided by their largest component first:
    ``shorten_huge``)."""

    name = "vector"
    decodes_checked = True

    def __init__(self, dim, n_directions=8):
        super().__init__(dim, n_directions)
        self.width = dim

    def space(self):
        return spaces.Box(-1.0, 1.0, (self.dim,), dtype=np.float32)

    def decode(self, actions, name=None):
        arr, calm = self._checked(actions, name)
        return arr if calm else shorten_huge(arr)


class AngleAction(_BoxAction):
    """``Box(-1, 1, (1,))`` in 2-D: heading ``pi * a`` at the full radius."""

    name = "angle"
    decodes_checked = True

    @classmethod
    def check_dim(cls, dim):
        if dim != 2:
            raise ValueError("action_type 'angle' needs dim = 2; use 'vector' or 'discrete'")

    def space(self):
        return spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)

    def decode(self, actions, name=None):
        arr, calm = self._checked(actions, name)
        a = arr[:, 0]
        if not calm:  # |a| >= 2**53 is an even integer: heading 0
            a = np.where(np.abs(a) < 2.0**53, a, 0.0)  # (pi a overflows from about 5.7e307)
        angle = a * math.pi
        return np.stack([np.cos(angle), np.sin(angle)], axis=-1)


class DiscreteAction(ActionType):
    """``Discrete(n_directions + 1)``: 0 stays, ``k`` is heading ``k - 1`` at the full radius."""

    name = "discrete"
    decodes_checked = True

    def __init__(self, dim, n_directions=8):
        super().__init__(dim, n_directions)
        # Row 0 is "stay"; row k the heading k - 1.
        self.table = np.concatenate([np.zeros((1, dim)), headings(dim, n_directions)])

    def space(self):
        return spaces.Discrete(self.n_directions + 1)

    def _bad(self, who: str, value) -> ValueError:
        return ValueError(
            f"action of {who} must be an integer in [0, {self.n_directions}] (0 = stay), "
            f"got {value!r}"
        )

    def stack(self, values, agents):
        try:
            arr = np.asarray(values)
        except ValueError:  # ragged
            arr = np.empty(0)
        if arr.shape != (len(agents),) or arr.dtype.kind not in "iu" or _has_bool(values):
            for agent, value in zip(agents, values, strict=True):
                v = np.asarray(value)
                if v.shape != () or v.dtype.kind not in "iu" or _has_bool([value]):
                    raise self._bad(f"agent {agent!r}", value)
            # Each is an integer scalar; mixed integer types may not have stacked as integers.
            arr = np.array([int(v) for v in values])
        return arr

    def decode(self, actions, name=None):
        """Integers, or integral floats as vectorised policies emit them; ``(m,)`` or ``(m, 1)``."""
        name = name or (lambda row: f"slot {row}")
        arr = np.asarray(actions)
        if arr.dtype.kind not in "iuf":
            raise ValueError(f"discrete actions must be integers (not bool), got dtype {arr.dtype}")
        if arr.ndim == 2 and arr.shape[1] == 1:
            arr = arr[:, 0]
        if arr.ndim != 1:
            raise ValueError(f"discrete actions must have shape (m,), got {arr.shape}")
        if arr.dtype.kind == "f":
            fits = np.abs(arr) <= self.n_directions + 1.0  # False for NaN: no cast overflows
            index = np.where(fits, arr, -1.0).astype(np.int64)
            bad = ~fits | (index != arr)
        else:
            index = arr.astype(np.int64)
            bad = np.zeros(arr.shape, dtype=bool)
        bad |= (index < 0) | (index > self.n_directions)
        if bad.any():
            row = int(np.argmax(bad))
            raise self._bad(name(row), arr[row].item())
        return self.table[index]


ACTIONS: dict[str, type[ActionType]] = {}
"""Action types by name: the values of the ``action_type`` option."""


def register_action(cls: type[ActionType]) -> type[ActionType]:
    """Add an action type class to ``ACTIONS`` under its ``name``; a class decorator too.

    ``action_type="name"`` then builds it with ``cls.from_options(options)``.

    Args:
        cls: an ``ActionType`` subclass.

    Returns:
        ``cls``.

    Raises:
        ValueError: ``cls`` is not an ``ActionType`` subclass, or its name is taken.
    """
    return register(ACTIONS, cls, ActionType, "action type")


for _cls in (VectorAction, AngleAction, DiscreteAction):
    register_action(_cls)


def action_values(actions: dict, agents: list[str]) -> list:
    """The actions of ``agents`` in order from a PettingZoo action dict; ValueError naming a
    missing or an unknown agent."""
    if not isinstance(actions, dict):
        raise ValueError(
            f"actions must be a dict keyed by agent name, got {type(actions).__name__}"
        )
    try:
        values = [actions[a] for a in agents]
    except KeyError as missing:
        raise ValueError(
            f"actions has no entry for agent {missing.args[0]!r}; every live agent acts"
        ) from None
    if len(actions) != len(agents):
        extra = sorted(map(str, set(actions) - set(agents)))
        raise ValueError(f"actions for unknown or finished agents: {', '.join(extra)}")
    return values
