"""The actor's forward pass in a fixed order of operations: the same bits on every CPU.

``ModelPolicy``'s default forward is numpy: a matrix product per layer (BLAS) and numpy's
activations. BLAS sums each product in an order that depends on the CPU's kernels (AVX2,
AVX-512), the number of threads and even the shape of the whole matrix (on a 2-core AVX2 machine
a row's outputs change with the number of rows in the product), and numpy's ``tanh`` has
CPU-specific SIMD versions; so a trained policy's evaluation is reproducible only on the machine
and in the batch it ran in. ``forward="fixed"`` runs the networks here instead:

- each dense layer by a numba kernel in float32 (as torch runs the networks) whose sums run in
  one written order (input by input, from the bias), compiled without fastmath: LLVM keeps IEEE
  order (it vectorises across a layer's outputs, never across a sum) and does not contract
  ``a * b + c`` into an FMA (``tests/training/policy/test_fixed_forward.py`` checks the
  kernel's machine code for FMA instructions and its outputs against plain Python floats);
- ``tanh`` from ``+ - * /`` and ``floor`` alone (``fixed_tanh``: Cephes' float32
  approximations, with an exponential of its own and an exact power of two), never the C
  library's or numpy's (within 1.3 units in the last place, as numpy's float32 ``tanh``);
- the ``NeighbourSet`` rows through ``phi`` block by block (about ``BLOCK`` rows of whole agents
  at a time, so they stay in the cache), pooled per agent (mean as sum over count, max), each
  row on its own: the outputs do not depend on the block, the batch or the swarm size.

Every operation is IEEE (``+ - * /``, ``floor``, compares and selects, exact conversions), so
whichever instructions numba compiles them to on a CPU (AVX2, AVX-512), the bits are the same.
Its outputs differ from the BLAS forward's in the last bits (another order of sums, another
``tanh``), so a run under it is another (equally valid) evaluation of the same network: results
committed under the BLAS forward stay as they are.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["BLOCK", "FIXED_ACTIVATIONS", "dense_layers", "fixed_forward", "fixed_tanh", "pool"]

BLOCK = 2048
"""Rows a dense kernel runs at a time (any number gives the same outputs)."""

FIXED_ACTIVATIONS = {"Tanh": 1, "ReLU": 2, "LeakyReLU": 3}
"""The activations the fixed forward runs, by the code its kernel takes (0: none)."""

# float32 constants (a float64 literal would promote the kernels' arithmetic to float64).
_F = np.float32
_ONE, _TWO, _HALF = _F(1.0), _F(2.0), _F(0.5)
_SMALL32, _BIG32 = _F(0.625), _F(9.0)  # float32 tanh rounds to 1 above 9
# Cephes' tanhf below 0.625: x + x z P(z), z = x^2.
_T0, _T1, _T2, _T3, _T4 = (
    _F(-5.70498872745e-3),
    _F(2.06390887954e-2),
    _F(-5.37397155531e-2),
    _F(1.33314422036e-1),
    _F(-3.33332819422e-1),
)
# Cephes' expf on |r| <= ln 2 / 2: 1 + r + r^2 P(r); ln 2 in two parts.
_E0, _E1, _E2, _E3, _E4, _E5 = (
    _F(1.9875691500e-4),
    _F(1.3981999507e-3),
    _F(8.3334519073e-3),
    _F(4.1665795894e-2),
    _F(1.6666665459e-1),
    _F(5.0000001201e-1),
)
_C1, _C2, _LOG2EF = _F(0.693359375), _F(-2.12194440e-4), _F(1.44269504088896341)


_P16, _P8, _P4, _P2 = _F(16.0), _F(8.0), _F(4.0), _F(2.0)
_S16, _S8, _S4 = _F(65536.0), _F(256.0), _F(16.0)


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _pow2(m):
    """``2 ** m`` for an integer-valued float32 ``m`` in ``[0, 31]``, exactly, by its binary
    digits as selects of float constants (no float-int conversion: AVX2 has no vector one for
    int64, so the loop would not vectorise)."""
    b = m >= _P16
    s = _S16 if b else _ONE
    m = m - _P16 if b else m
    b = m >= _P8
    s = s * (_S8 if b else _ONE)
    m = m - _P8 if b else m
    b = m >= _P4
    s = s * (_S4 if b else _ONE)
    m = m - _P4 if b else m
    b = m >= _P2
    s = s * (_P4 if b else _ONE)
    m = m - _P2 if b else m
    return s * (_P2 if m >= _ONE else _ONE)


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _tanh32(x):
    """float32 ``tanh`` from ``+ - * /``, ``floor`` and an exact power of two (``_pow2``):
    both of Cephes' branches computed and one selected, and numpy's error model (no
    zero-division check), so the loops over a layer's outputs vectorise."""
    a = min(abs(x), _BIG32)
    z = x * x
    small = x + x * z * ((((_T0 * z + _T1) * z + _T2) * z + _T3) * z + _T4)
    aa = a + a
    fn = np.floor(_LOG2EF * aa + _HALF)
    r = aa - fn * _C1
    r = r - fn * _C2
    rr = r * r
    e = (((((_E0 * r + _E1) * r + _E2) * r + _E3) * r + _E4) * r + _E5) * rr + r + _ONE
    e = e * _pow2(fn)
    t = _ONE - _TWO / (e + _ONE)
    large = np.float32(np.copysign(t, x))
    return small if a < _SMALL32 else large


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _tanh32_array(x, out):
    for i in range(x.shape[0]):
        out[i] = _tanh32(x[i])


def fixed_tanh(x) -> np.ndarray:
    """``tanh`` of ``x`` (any shape) in float32 as the fixed forward computes it: within a few
    units in the last place of the exact value, the same bits on every CPU."""
    x = np.ascontiguousarray(x, dtype=np.float32)
    out = np.empty_like(x)
    _tanh32_array(x.reshape(-1), out.reshape(-1))
    return out


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def _dense(x, w, b, act, slope, out):
    """``out = act(x @ w + b)`` for float32 ``x (rows, in)``, ``w (in, out)``: each output
    starts from its bias and adds ``x[r, i] * w[i, o]`` for ``i = 0, 1, ...`` in turn (a
    separate multiply and add, rounded to float32 each: no FMA)."""
    width = w.shape[1]
    acc = np.empty(width, dtype=np.float32)
    for r in range(x.shape[0]):
        for o in range(width):
            acc[o] = b[o]
        n_in = x.shape[1]
        i = 0
        while i + 4 <= n_in:  # four inputs a pass over the outputs: the same order of sums
            v0, v1, v2, v3 = x[r, i], x[r, i + 1], x[r, i + 2], x[r, i + 3]
            for o in range(width):
                acc[o] = (((acc[o] + v0 * w[i, o]) + v1 * w[i + 1, o]) + v2 * w[i + 2, o]) + (
                    v3 * w[i + 3, o]
                )
            i += 4
        while i < n_in:
            v = x[r, i]
            for o in range(width):
                acc[o] += v * w[i, o]
            i += 1
        if act == 1:
            for o in range(width):
                acc[o] = _tanh32(acc[o])
        elif act == 2:
            for o in range(width):
                acc[o] = max(acc[o], np.float32(0.0))
        elif act == 3:
            for o in range(width):
                acc[o] = acc[o] if acc[o] > 0 else slope * acc[o]
        for o in range(width):
            out[r, o] = acc[o]


@njit(cache=True, nogil=True, boundscheck=False, error_model="numpy")
def pool(hidden, counts, out):
    """``out[a] = [mean, max]`` of agent ``a``'s rows of ``hidden`` (the agents' rows
    one after the other, ``counts[a]`` each): the sum in row order over the count; zeros for an
    agent with none."""
    width = hidden.shape[1]
    r = 0
    for a in range(counts.shape[0]):
        c = counts[a]
        for h in range(2 * width):
            out[a, h] = 0.0
        if c == 0:
            continue
        for h in range(width):
            out[a, h] = hidden[r, h]
            out[a, width + h] = hidden[r, h]
        for i in range(r + 1, r + c):
            for h in range(width):
                out[a, h] += hidden[i, h]
                out[a, width + h] = max(out[a, width + h], hidden[i, h])
        for h in range(width):
            out[a, h] = out[a, h] / c
        r += c


def dense_layers(layers: list) -> list:
    """``ModelPolicy``'s layers (``(W, b)`` and activation names) as the fixed forward's
    ``(w (in, out), b, activation code, slope)`` float32 steps. ValueError for an activation it
    does not run (``FIXED_ACTIVATIONS``) or one that does not follow a linear layer."""
    out: list = []
    for layer in layers:
        if isinstance(layer, str) or isinstance(layer[0], str):
            name = layer if isinstance(layer, str) else layer[0]
            if name not in FIXED_ACTIVATIONS:
                raise ValueError(f"the fixed forward does not run {name} activations")
            if not out or out[-1][2] != 0:
                raise ValueError(f"the fixed forward needs a linear layer before {name}")
            slope = np.float32(layer[1] if name == "LeakyReLU" else 0.0)
            out[-1] = out[-1][:2] + (FIXED_ACTIVATIONS[name], slope)
            continue
        w = np.ascontiguousarray(np.asarray(layer[0], dtype=np.float32).T)
        b = np.broadcast_to(np.asarray(layer[1], dtype=np.float32), (w.shape[1],)).copy()
        out.append((w, b, 0, np.float32(0.0)))
    return out


def fixed_forward(steps: list, x: np.ndarray) -> np.ndarray:
    """The layers ``steps`` (``dense_layers``) on rows ``x`` ``(rows, in)``, float32: ``BLOCK``
    rows at a time through all the layers (the outputs of a row depend on that row alone)."""
    x = np.ascontiguousarray(x, dtype=np.float32)
    if not steps:
        return x
    result = np.empty((len(x), steps[-1][0].shape[1]), dtype=np.float32)
    for start in range(0, len(x), BLOCK):
        h = x[start : start + BLOCK]
        for k, (w, b, act, slope) in enumerate(steps):
            last = k == len(steps) - 1
            out = result[start : start + BLOCK] if last else np.empty((len(h), len(b)), np.float32)
            _dense(h, w, b, act, slope, out)
            h = out
    return result
