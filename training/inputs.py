"""What the networks read, computed from the observation alone in numpy (no torch): how each
range changed, in units of the agent's own step, and the neighbour-set rows.

With ``history = k`` the ``sorted`` observation holds ``k + 1`` frames and the agent's last ``k``
requests. What an agent can learn from them (active sensing) is in how its ranges
*changed* after it moved, and those changes are tiny next to the ranges (at most the certified
radius, which shrinks to 0 as the agent locks). An MLP fed the raw frames has to amplify
differences of a few hundredths and gate its heading on their sign; in our trials
(docs/training-sb3.md) PPO on the raw frames learned little more than to keep a fixed heading,
and an MLP trained to imitate a run-and-tumble rule from them fitted it poorly. So the network
gets, per step back ``j = 1..k``:

- each slot's range change ``(f_{t-j+1} - f_{t-j}) / r_{t-j}``, where
  ``r = (1 - d_max / V) / 2`` is the step the agent could take (its certified radius in units of
  V, from the older frame's first slot), 0 where either slot is padding; clipped to ``[-3, 3]``;
- the change of the mean range to the visible neighbours over the same ``r``, clipped;
- the change of the neighbour count (already a fraction);

after the current frame, and followed by the past requests as they are. Everything is computed
from the observation alone (range-only), with no parameters: ``range_change_features`` (numpy)
is the one definition, used by the SB3 extractor ``RangeChanges`` (``training.features``) in
training and by
``training.policy.model_policy.ModelPolicy`` at evaluation.

``swarm-env train`` accepts ``hyperparams.policy_kwargs.features_extractor_class: RangeChanges``
and fills in its keyword arguments from the environment options (``sorted`` observations with
``history >= 1``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "EXTRACTORS",
    "neighbour_set_features",
    "neighbour_set_inputs",
    "neighbour_set_size",
    "packed_neighbour_inputs",
    "range_change_features",
    "range_change_size",
    "ranked_inputs",
    "row_size",
]

CLIP = 3.0
MIN_RADIUS = 1e-3


def range_change_size(frame_size: int, history: int, dim: int) -> int:
    """Length of the features of a ``sorted`` observation with ``frame_size`` and ``history``."""
    slots = frame_size - 1
    return frame_size + history * (slots + 2) + history * dim


def _mean_range(frames: np.ndarray) -> np.ndarray:
    ranges = frames[..., :-1]
    valid = ranges >= 0.0
    return np.where(valid, ranges, 0.0).sum(axis=-1) / np.maximum(valid.sum(axis=-1), 1)


def range_change_features(obs: np.ndarray, frame_size: int, history: int) -> np.ndarray:
    """The features of ``sorted`` observations ``(..., obs_dim)``, float32 ``(..., size)``."""
    obs = np.asarray(obs, dtype=np.float64)
    lead = obs.shape[:-1]
    k, f = history, frame_size
    frames = obs[..., : (k + 1) * f].reshape(lead + (k + 1, f))
    actions = obs[..., (k + 1) * f :]
    newer, older = frames[..., :-1, :], frames[..., 1:, :]  # pairs (t-j+1, t-j), j = 1..k
    radius = np.maximum((1.0 - np.maximum(older[..., 0], 0.0)) / 2.0, MIN_RADIUS)[..., None]
    both = (newer[..., :-1] >= 0.0) & (older[..., :-1] >= 0.0)
    slots = np.where(both, (newer[..., :-1] - older[..., :-1]) / radius, 0.0)
    mean = (_mean_range(newer) - _mean_range(older))[..., None] / radius
    count = newer[..., -1:] - older[..., -1:]
    changes = np.concatenate([np.clip(slots, -CLIP, CLIP), np.clip(mean, -CLIP, CLIP), count], -1)
    out = np.concatenate([frames[..., 0, :], changes.reshape(lead + (-1,)), actions], axis=-1)
    return out.astype(np.float32)


# -- the permutation-invariant network over the neighbours ---------------------------------------
#
# ``NeighbourSet`` reads the same ``sorted`` observation with history ``k >= 1``, but as a set:
# each visible slot ``s`` (range ``>= 0``) is one row of per-neighbour inputs
#     [r_s(t), dr_s(1), ..., dr_s(k)],  dr_s(j) = (r_s(t-j+1) - r_s(t-j)) / r(t-j), clipped,
# (the range and how it changed, RangeChanges' slot changes), a shared network ``phi`` (two
# Tanh layers) maps each row to ``hidden`` numbers, and the rows are pooled by their mean and
# their max over the visible slots. After the pools come the agent's own inputs, none of them
# tied to the swarm's size:
#     [d_max / V, mean-range change (k), neighbour-count change (k), 1 / (1 + count), requests]
# (the count in neighbours, not over n - 1 as the frame holds it). Padding slots never enter,
# so the features are the same for any order of the rows and any number of padding slots: one
# model runs at every ``max_neighbors`` and every ``n_agents``.
#
# With ``ranked = K > 0`` the pools are followed by the rows of the K farthest neighbours in
# rank order (the ``sorted`` frame's first K slots), each ``[r, dr(1), ..., dr(k), 1]``, zeros
# for a slot that is padding: what the fixed-size MLP of ``RangeChanges`` sees of a small swarm,
# in a size that does not grow with the swarm. The features then depend on the rank order of
# the neighbours (the order a ``sorted`` observation always has), not on the padding.
#
# With ``requests`` every row is followed by the agent's last ``k`` requests and each change
# times the request that made it, ``[..., a(1), ..., a(k), dr(1) a(1), ..., dr(k) a(k)]``: the
# requests are directions in one body frame for the whole episode, so ``phi`` can place a
# neighbour by the step that changed its range. With ``requests = "scale-free"`` the rows hold
# the requests' directions, and each change over its request's length times its direction, of
# order 1 however short the step (``_with_requests``).


def neighbour_set_size(hidden: int, history: int, dim: int, ranked: int = 0) -> int:
    """Length of ``NeighbourSet``'s features: two pools of ``hidden``, the ``ranked`` rows of
    ``2 + history`` each, then the agent's own."""
    return 2 * hidden + ranked * (2 + history) + 2 + 2 * history + history * dim


def _frames(obs, frame_size: int, history: int):
    """``(ranges, actions, radius, farthest)`` of ``sorted`` observations ``(..., obs_dim)``:
    the ranges ``(..., k + 1, slots)`` newest first, the requests, the step ``r`` of each older
    frame ``(..., k)`` and ``d_max / V`` of each frame ``(..., k + 1)`` (as the largest slot,
    not the first: any order of the rows)."""
    obs = np.asarray(obs, dtype=np.float64)
    lead = obs.shape[:-1]
    k, f = history, frame_size
    frames = obs[..., : (k + 1) * f].reshape(lead + (k + 1, f))
    ranges = np.ascontiguousarray(frames[..., :-1])  # the reductions below run along rows
    farthest = np.maximum(ranges.max(axis=-1), 0.0)
    radius = np.maximum((1.0 - farthest[..., 1:]) / 2.0, MIN_RADIUS)
    return ranges, obs[..., (k + 1) * f :], radius, farthest


def _own(ranges, actions, radius, farthest) -> np.ndarray:
    """The agent's own inputs, float32 ``(..., 2 + 2 history + history dim)``."""
    counts = (ranges >= 0.0).sum(axis=-1)  # (..., k + 1)
    valid = ranges >= 0.0
    mean_range = np.where(valid, ranges, 0.0).sum(axis=-1) / np.maximum(counts, 1)
    mean = np.clip((mean_range[..., :-1] - mean_range[..., 1:]) / radius, -CLIP, CLIP)
    own = np.concatenate(
        [
            farthest[..., :1],
            mean,
            (counts[..., :-1] - counts[..., 1:]) / 4.0,
            1.0 / (1.0 + counts[..., :1]),
            actions,
        ],
        axis=-1,
    )
    return own.astype(np.float32)


def _changes(newer, older, radius) -> np.ndarray:
    """Each slot's range change over the agent's step, 0 where either slot is padding, clipped."""
    both = (newer >= 0.0) & (older >= 0.0)
    return np.clip(np.where(both, (newer - older) / radius, 0.0), -CLIP, CLIP)


def row_size(history: int, dim: int, requests: bool | str = False) -> int:
    """Length of one neighbour's row: its range and ``history`` changes, and with ``requests``
    the agent's ``history`` requests and each change times its request (``dim`` numbers each)."""
    return 1 + history + (2 * history * dim if requests else 0)


def check_requests(requests, where: str = "NeighbourSet") -> None:
    """Refuse a ``requests`` value other than ``False`` (no requests in the rows), ``True`` (the
    requests and each change times its request) and ``"scale-free"`` (the requests and each
    change over its request's length times the request's direction; ``_with_requests``)."""
    if not (isinstance(requests, bool) or requests == "scale-free"):
        raise ValueError(f"{where}: requests must be true, false or 'scale-free', got {requests!r}")


def _with_requests(rows, changes, actions, history: int, requests: bool | str = True):
    """``rows`` ``(..., 1 + k)`` followed by the requests ``(..., k dim)`` that moved the agent
    between the frames of each change ``(..., k)``, and each change times its request: the
    change of a range over a step is about ``-cos`` of the angle between the step and the
    neighbour's bearing, so the products point, on average, away from the neighbour.

    With ``requests = "scale-free"`` the requests are replaced by their directions (0 for a
    zero request) and each change, over its request's length and clipped, multiplies its
    direction: about ``-cos`` times a unit vector however short the step, so that probes of a
    few percent of the radius reach the network at the scale of a full step (with ``True`` their
    products are of order the probe's length squared). The lengths are in the agent's own
    inputs."""
    steps = actions.reshape(actions.shape[:-1] + (history, -1))  # j-th newest first
    if requests == "scale-free":
        length = np.sqrt((steps * steps).sum(axis=-1))
        safe = np.where(length > 0.0, length, 1.0)
        ratio = np.clip(np.where(length > 0.0, changes / safe, 0.0), -CLIP, CLIP)
        steps = steps / safe[..., None]  # the directions (0 for a zero request)
        products = ratio[..., None] * steps
    else:
        products = changes[..., None] * steps
    flat = steps.shape[:-2] + (-1,)
    return np.concatenate([rows, steps.reshape(flat), products.reshape(flat)], axis=-1)


def neighbour_set_inputs(
    obs: np.ndarray, frame_size: int, history: int, requests: bool | str = False
):
    """``(rows, visible, own)`` of ``sorted`` observations ``(..., obs_dim)``: the per-slot rows
    float32 ``(..., slots, row_size)``, which slots hold a neighbour ``(..., slots)`` bool,
    and the agent's own inputs float32 ``(..., 2 + 2 history + history dim)``. Every slot, the
    padding too (``packed_neighbour_inputs`` gives the visible rows alone)."""
    ranges, actions, radius, farthest = _frames(obs, frame_size, history)
    changes = np.moveaxis(
        _changes(ranges[..., :-1, :], ranges[..., 1:, :], radius[..., None]), -2, -1
    )
    visible = ranges[..., 0, :] >= 0.0
    rows = np.concatenate([ranges[..., 0, :, None], changes], axis=-1)
    if requests:
        slots = ranges.shape[-1]
        per_slot = np.broadcast_to(
            actions[..., None, :], actions.shape[:-1] + (slots,) + actions.shape[-1:]
        )
        rows = _with_requests(rows, changes, per_slot, history, requests)
    return rows.astype(np.float32), visible, _own(ranges, actions, radius, farthest)


def packed_neighbour_inputs(
    obs: np.ndarray, frame_size: int, history: int, requests: bool | str = False
):
    """``(rows, agent, counts, own)`` of ``sorted`` observations ``(agents, obs_dim)``: the rows
    of the visible slots only, float32 ``(visible, row_size)``, agent by agent (each agent's
    in slot order: ``neighbour_set_inputs``' rows at its visible slots, bit for bit), the agent
    of each ``(visible,)``, each agent's count ``(agents,)`` and the agents' own inputs. At
    N = 10 an agent sees two to four of its slots: the padding's rows are never computed."""
    ranges, actions, radius, farthest = _frames(obs, frame_size, history)
    mode = 0 if not requests else (2 if requests == "scale-free" else 1)
    dim = actions.shape[-1] // history if history else 0
    counts = (ranges[:, 0, :] >= 0.0).sum(axis=-1)
    width = row_size(history, dim, bool(requests))
    rows = np.empty((int(counts.sum()), width), dtype=np.float32)
    agent = np.empty(len(rows), dtype=np.int64)
    _packed_rows(ranges, np.ascontiguousarray(actions), radius, mode, dim, rows, agent)
    return rows, agent, counts, _own(ranges, actions, radius, farthest)


@njit(cache=True, nogil=True, boundscheck=False)
def _packed_rows(ranges, actions, radius, mode, dim, rows, agent):
    """``packed_neighbour_inputs``' rows, one visible slot at a time in (agent, slot) order: the
    same float64 operations as ``_changes`` and ``_with_requests`` (``mode`` 0: no requests, 1:
    the requests, 2: scale-free), element by element, then float32 (bit for bit the same)."""
    k = ranges.shape[1] - 1
    steps = np.empty(k * dim)
    length = np.empty(k)
    r = 0
    for a in range(ranges.shape[0]):
        if mode != 0:
            for j in range(k):
                sq = 0.0
                for d in range(dim):
                    v = actions[a, j * dim + d]
                    sq += v * v
                length[j] = np.sqrt(sq)
                for d in range(dim):
                    v = actions[a, j * dim + d]
                    if mode == 2:
                        v = v / (length[j] if length[j] > 0.0 else 1.0)
                    steps[j * dim + d] = v
        for s in range(ranges.shape[2]):
            if not ranges[a, 0, s] >= 0.0:
                continue
            agent[r] = a
            rows[r, 0] = np.float32(ranges[a, 0, s])
            for j in range(k):
                newer, older = ranges[a, j, s], ranges[a, j + 1, s]
                change = 0.0
                if newer >= 0.0 and older >= 0.0:
                    change = min(max((newer - older) / radius[a, j], -CLIP), CLIP)
                rows[r, 1 + j] = np.float32(change)
                if mode == 0:
                    continue
                if mode == 2:
                    ratio = 0.0
                    if length[j] > 0.0:
                        ratio = min(max(change / length[j], -CLIP), CLIP)
                    change = ratio
                for d in range(dim):
                    rows[r, 1 + k + j * dim + d] = np.float32(steps[j * dim + d])
                    rows[r, 1 + k + k * dim + j * dim + d] = np.float32(change * steps[j * dim + d])
            r += 1


def ranked_inputs(obs: np.ndarray, frame_size: int, history: int, ranked: int) -> np.ndarray:
    """The rows of the ``ranked`` farthest neighbours of ``sorted`` observations ``(..., obs_dim)``
    in rank order, float32 ``(..., ranked * (2 + history))``: each slot's ``[r / V, its changes
    (as neighbour_set_inputs' rows), 1]``, zeros where the slot is padding."""
    ranges, _, radius, _ = _frames(obs, frame_size, history)
    top = ranges[..., :ranked]  # (..., k + 1, ranked): a sorted frame lists the farthest first
    present = top[..., 0, :] >= 0.0
    changes = _changes(top[..., :-1, :], top[..., 1:, :], radius[..., None])
    rows = np.concatenate(
        [
            np.where(present, top[..., 0, :], 0.0)[..., None],
            np.moveaxis(changes, -2, -1),
            present[..., None],
        ],
        axis=-1,
    )
    return rows.reshape(rows.shape[:-2] + (-1,)).astype(np.float32)


def neighbour_set_features(
    obs,
    frame_size: int,
    history: int,
    phi,
    ranked: int = 0,
    requests: bool | str = False,
    pool=None,
) -> np.ndarray:
    """``NeighbourSet``'s features in numpy, float64 ``(..., size)``: ``phi`` is a function of
    rows ``(k, row_size)`` (the network, as ``training.policy.model_policy`` runs its layers). Only
    the visible rows go through it (at N = 1000 most slots are padding), pooled per agent by
    the training forward's kernel (``_pool_forward``: mean and max in float32, in one pass);
    then the ``ranked`` farthest neighbours' rows (``ranked_inputs``) and the agent's own
    inputs. ``pool``, if given, replaces ``phi`` and the pooling: a function of the packed rows
    and the counts giving the pools ``(agents, 2 hidden)`` (``ModelPolicy``'s fixed forward)."""
    obs = np.asarray(obs)
    lead = obs.shape[:-1]
    rows, _, counts, own = packed_neighbour_inputs(
        obs.reshape(-1, obs.shape[-1]), frame_size, history, requests
    )
    if pool is None:
        # One product over all the rows: BLAS sums a row in an order that depends on the whole
        # matrix, so the committed evaluations hold only this way (``forward="fixed"``: pool).
        hidden = np.ascontiguousarray(phi(rows), dtype=np.float32)
        pooled = np.empty((len(counts), 2 * hidden.shape[-1]), dtype=np.float32)
        _pool_forward(hidden, counts, pooled)  # the training forward's pooling; none: zeros
    else:
        pooled = pool(rows, counts)
    pooled = pooled.astype(np.float64).reshape(lead + pooled.shape[-1:])
    parts = [pooled]
    if ranked:
        parts.append(ranked_inputs(obs, frame_size, history, ranked).astype(np.float64))
    return np.concatenate([*parts, own.reshape(lead + own.shape[-1:]).astype(np.float64)], -1)


# The pooling of the training forward: one pass over the packed rows each way (torch's
# segment_reduce and index_add read and write them several times, and were most of the
# extractor's backward). float32, as the rows; the max's gradient is shared evenly among ties,
# as torch's amax shares it.


@njit(cache=True, nogil=True, boundscheck=False)
def _pool_forward(hidden, counts, out):
    """``out[a] = [mean, max]`` of agent ``a``'s rows of ``hidden`` (the agents' rows one after
    the other, ``counts[a]`` each), zeros for an agent with none."""
    width = hidden.shape[1]
    r = 0
    for a in range(counts.shape[0]):
        c = counts[a]
        if c == 0:
            for h in range(2 * width):
                out[a, h] = 0.0
            continue
        for h in range(width):
            out[a, h] = hidden[r, h]
            out[a, width + h] = hidden[r, h]
        for i in range(r + 1, r + c):
            for h in range(width):
                out[a, h] += hidden[i, h]
                out[a, width + h] = max(out[a, width + h], hidden[i, h])
        inv = np.float32(1.0) / np.float32(c)
        for h in range(width):
            out[a, h] *= inv
        r += c


@njit(cache=True, nogil=True, boundscheck=False)
def _pool_backward(hidden, counts, pooled, grad, grad_hidden):
    """The gradient of ``_pool_forward``: each row gets its agent's mean gradient over the
    count, plus the max gradient of each feature where it is the maximum (over the ties)."""
    width = hidden.shape[1]
    ties = np.empty(width, dtype=np.float32)
    mean_g = np.empty(width, dtype=np.float32)
    max_g = np.empty(width, dtype=np.float32)
    r = 0
    for a in range(counts.shape[0]):
        c = counts[a]
        if c == 0:
            continue
        ties[:] = 0.0
        for i in range(r, r + c):
            for h in range(width):
                ties[h] += np.float32(hidden[i, h] == pooled[a, width + h])
        inv = np.float32(1.0) / np.float32(c)
        for h in range(width):
            mean_g[h] = grad[a, h] * inv
            max_g[h] = grad[a, width + h] / ties[h]
        for i in range(r, r + c):
            for h in range(width):
                top = np.float32(hidden[i, h] == pooled[a, width + h])
                grad_hidden[i, h] = mean_g[h] + top * max_g[h]
        r += c


EXTRACTORS = ("RangeChanges", "NeighbourSet")
"""Names ``hyperparams.policy_kwargs.features_extractor_class`` accepts: the classes of
``training.features`` (torch)."""
