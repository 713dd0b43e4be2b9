"""Actions of the PettingZoo environment: body frames, action spaces, and requests from actions.

An agent has no compass: it acts in its own *body frame*, a rotation drawn once per episode
(``draw_body_frames``). Every action type is turned into a *displacement request* in the body
frame, a vector in the closed unit ball whose length is the fraction of the certified radius used
(the core's convention, ``swarm_env.core.step``); the environment rotates it into the world frame
and the core's shield scales it.

===========  ==========================  =========================================================
type         space                       request in the body frame
===========  ==========================  =========================================================
vector       ``Box(-1, 1, (dim,))``      the action itself; longer than 1 it is projected onto the
                                         unit sphere (so ``(1, 1)`` means full radius along the
                                         diagonal); zero means stay
angle (2-D)  ``Box(-1, 1, (1,))``        ``(cos(pi a), sin(pi a))``: heading ``pi a``, full radius
discrete     ``Discrete(n_directions+1)``  0 means stay; ``k >= 1`` the unit heading ``k - 1`` of
                                         ``headings(dim, n_directions)``, full radius
===========  ==========================  =========================================================
"""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

__all__ = [
    "ACTION_TYPES",
    "ActionDecoder",
    "draw_body_frames",
    "headings",
]

ACTION_TYPES = ("vector", "angle", "discrete")


def draw_body_frames(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    """Independent uniformly random rotations, ``(n, dim, dim)``: body axes to world axes.

    dim 2: a uniform angle. dim 3: a uniform unit quaternion (four normals, normalised), which is
    exactly Haar-distributed on SO(3). Each matrix is orthogonal with determinant +1.
    """
    if dim == 2:
        angle = rng.random(n) * (2.0 * math.pi)
        c, s = np.cos(angle), np.sin(angle)
        return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)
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


class ActionDecoder:
    """Turns a PettingZoo action dict into body-frame displacement requests ``(n, dim)``.

    Every bad action raises ValueError naming the agent, before anything is changed.
    """

    def __init__(self, action_type: str, dim: int, n_directions: int = 8):
        self.action_type = action_type
        self.dim = dim
        self.n_directions = n_directions
        if action_type == "discrete":
            # Row 0 is "stay"; row k the heading k - 1.
            self.table = np.concatenate([np.zeros((1, dim)), headings(dim, n_directions)])

    def space(self) -> spaces.Space:
        """A new action space of one agent (float32 boxes)."""
        if self.action_type == "vector":
            return spaces.Box(-1.0, 1.0, (self.dim,), dtype=np.float32)
        if self.action_type == "angle":
            return spaces.Box(-1.0, 1.0, (1,), dtype=np.float32)
        return spaces.Discrete(self.n_directions + 1)

    def requests(self, actions: dict, agents: list[str], finite: bool = True) -> np.ndarray:
        """Body-frame requests ``(n, dim)`` float64, one row per agent of ``agents`` in order.

        With ``finite=False`` vector requests are not checked for NaN or infinity (the caller
        then passes them to ``core.step``, which checks, and calls ``check_finite`` on failure).
        """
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
        if self.action_type == "discrete":
            return self._discrete(values, agents)
        shape = (len(agents), self.dim) if self.action_type == "vector" else (len(agents), 1)
        try:
            arr = np.asarray(values, dtype=np.float64)
        except (TypeError, ValueError):
            arr = None
        if arr is None or arr.shape != shape:
            if arr is not None and self.action_type == "angle" and arr.shape == shape[:1]:
                arr = arr[:, None]
            else:
                self._raise_bad_shape(values, agents, shape[1:])
        if self.action_type == "vector":
            if finite:
                self.check_finite(arr, agents)
            return arr
        self.check_finite(arr, agents)
        return self._angle_requests(arr)

    @staticmethod
    def _angle_requests(arr: np.ndarray) -> np.ndarray:
        angle = arr[..., 0] * math.pi
        return np.stack([np.cos(angle), np.sin(angle)], axis=-1)

    def batch_requests(self, actions: np.ndarray, names=None) -> np.ndarray:
        """Body-frame requests ``(m, dim)`` float64 from an array of ``m`` actions.

        ``actions`` is ``(m, dim)`` (vector), ``(m, 1)`` or ``(m,)`` (angle), or ``(m,)`` integers
        (discrete; integral floats are accepted, as vectorised policies emit them). A bad array is
        a ValueError naming the row by ``names(row)`` (default ``"slot {row}"``).
        """
        name = names or (lambda row: f"slot {row}")
        arr = np.asarray(actions)
        if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
            raise ValueError(f"actions must be real numbers, got dtype {arr.dtype}")
        m = arr.shape[0] if arr.ndim else 0
        if self.action_type == "discrete":
            if arr.ndim == 2 and arr.shape[1] == 1:
                arr = arr[:, 0]
            if arr.ndim != 1:
                raise ValueError(f"discrete actions must have shape (m,), got {arr.shape}")
            if arr.dtype.kind == "f":
                finite = np.isfinite(arr)
                index = np.where(finite, arr, -1.0).astype(np.int64)
                bad = ~finite | (index != arr)
            else:
                index = arr.astype(np.int64)
                bad = np.zeros(arr.shape, dtype=bool)
            bad |= (index < 0) | (index > self.n_directions)
            if bad.any():
                row = int(np.argmax(bad))
                raise ValueError(
                    f"action of {name(row)} must be an integer in [0, {self.n_directions}] "
                    f"(0 = stay), got {arr[row]!r}"
                )
            return self.table[index]
        width = self.dim if self.action_type == "vector" else 1
        if self.action_type == "angle" and arr.ndim == 1:
            arr = arr[:, None]
        if arr.shape != (m, width):
            raise ValueError(f"actions must have shape ({m}, {width}), got {arr.shape}")
        arr = np.asarray(arr, dtype=np.float64)
        if not np.isfinite(arr).all():
            row = int(np.argmax(~np.isfinite(arr).all(axis=1)))
            raise ValueError(f"action of {name(row)} must be finite, got {arr[row]}")
        return arr if self.action_type == "vector" else self._angle_requests(arr)

    def check_finite(self, arr: np.ndarray, agents: list[str]) -> None:
        """ValueError naming the first agent whose row of ``arr`` is not finite."""
        if not np.isfinite(arr).all():
            i = int(np.argmax(~np.isfinite(arr).all(axis=1)))
            raise ValueError(f"action of agent {agents[i]!r} must be finite, got {arr[i]}")

    def _discrete(self, values: list, agents: list[str]) -> np.ndarray:
        try:
            arr = np.asarray(values)
        except ValueError:  # ragged
            arr = np.empty(0)
        if arr.shape != (len(agents),) or arr.dtype.kind not in "iu":
            for agent, value in zip(agents, values, strict=True):
                v = np.asarray(value)
                if v.shape != () or v.dtype.kind not in "iu":
                    raise ValueError(
                        f"action of agent {agent!r} must be an integer in "
                        f"[0, {self.n_directions}], got {value!r}"
                    )
            # Each is an integer scalar; mixed integer types may not have stacked as integers.
            arr = np.array([int(v) for v in values])
        bad = (arr < 0) | (arr > self.n_directions)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(
                f"action of agent {agents[i]!r} must be an integer in "
                f"[0, {self.n_directions}] (0 = stay), got {values[i]!r}"
            )
        return self.table[arr]

    def _raise_bad_shape(self, values: list, agents: list[str], shape: tuple[int, ...]):
        for agent, value in zip(agents, values, strict=True):
            try:
                v = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                v = None
            ok_angle = self.action_type == "angle" and v is not None and v.shape == ()
            if v is None or (v.shape != shape and not ok_angle):
                raise ValueError(
                    f"action of agent {agent!r} must be a real array of shape {shape}, "
                    f"got {value!r}"
                )
        raise ValueError(f"actions must stack into shape {(len(agents),) + shape}")
