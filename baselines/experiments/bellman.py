"""The Bellman (first-step) equation for the two-agent mean hitting time.

With ``V = 1`` and ``a(z) = (1 - z) / 2`` the distance after one round from distance ``z`` is

    F(z, th1, th2) = sqrt((z + a (cos th2 - cos th1))^2 + a^2 (sin th2 - sin th1)^2)

and ``h(z) = E[tau_b | Z_0 = z]`` (``tau_b`` the first round with ``Z >= b``) solves
``h(z) = 1 + E[h(F(z, th1, th2))]`` for ``z < b`` with ``h = 0`` on ``[b, 1]``.

Discretisation
--------------
``[0, b)`` is cut into ``M`` cells of width ``dz = b / M`` with centres ``z_i = (i + 1/2) dz``.
The angles are the periodic (trapezoidal) tensor grid ``th = 2 pi j / Q``, ``j = 0 .. Q - 1``,
each of the ``Q^2`` pairs with weight ``1 / Q^2``. A quadrature point whose next distance ``F``
is ``>= b`` is absorbed (``h = 0``); one with ``F < b`` carries its weight to the unknowns. The
rows give a matrix ``P`` and the system ``(I - P) h = 1`` for the values at the centres, solved
by a sparse direct LU (``scipy.sparse.linalg.splu``) with one step of iterative refinement. ``P``
is built in CSR form, block by block; it is about half full (from ``z`` the next distance lies in
``[|2z - 1|, 1]``), ``0.77 M^2`` nonzeros. ``h0 = h(0)`` is then read off the equation itself
(Nystroem): ``h0 = 1 + sum_j P_0j h_j`` with ``P_0`` a row from ``z = 0``.

Two schemes (``SCHEMES``, the ``scheme`` argument of ``solve_bellman``, ``swarm-env bellman
--scheme``) say how the weight reaches the unknowns and where ``P_0`` comes from:

``"linear"`` (the default, the more accurate)
    linear interpolation of ``h`` between the two nearest cell centres (linear extrapolation from
    the first two or last two centres on ``[0, z_0)`` and ``[z_{M-1}, b)``; the weights can be
    slightly negative there), and ``P_0`` exact in the angles (``start_row``, below).
``"cells"`` (the paper's protocol)
    the values are held at the cell midpoints and the whole weight goes to the cell that
    contains ``F`` (piecewise-constant ``h``, no interpolation; ``P`` is substochastic), and
    ``P_0`` is one step out of ``z = 0`` on the same tensor grid of ``Q^2`` angle pairs:
    ``h0 = 1 + (1 / Q^2) sum_{j,k} h(cell of F(0, th_j, th_k))``, 0 where ``F >= b``.

Why the default's start row is exact in the angles: from coincidence ``F = |sin(Delta / 2)|``
does not depend on the other angle, so the tensor grid collapses to ``Q`` distinct points and its
``O(1/Q)`` error at the absorption jump ``F = b`` does not average out (with ``Q`` a power of two
it overstates the one-step absorption by about ``1/Q``, biasing ``h0`` by about ``-3.5/Q``). The
law of ``F`` there is the arcsine law, so the row is computed in closed form (``start_row``). Each
solve reports the other start row's value too: ``h0_tensor_row`` (both schemes; for "cells" it is
``h0``) and, for "cells", ``h0_exact_row`` (its piecewise-constant rows with the exact start row).

Measured ``h0`` (``b = 0.97``) for ``(M, Q) = (100, 64), (200, 128), (400, 256), (800, 512),
(1200, 1024)``:

* "linear": 9.4736, 9.4939, 9.4981, 9.4996, 9.4998 (changes 0.020, 0.0042, 0.0014, 0.0003: about
  second order);
* "cells": 9.4478, 9.4797, 9.4896, 9.4943, 9.4964 (changes 0.032, 0.0099, 0.0047, 0.0021: first
  order, from below; 0.0035 short of "linear" at (1200, 1024));
* "cells" with the exact start row (``h0_exact_row``): 9.5152, 9.5076, 9.5023, 9.5008, 9.5004
  (first order, from above).

The two "cells" lines differ only in the start row: the tensor row lowers ``h0`` by 0.067,
0.028, 0.013, 0.0065, 0.0040 (about the ``-3.5/Q`` above), more than the rows' own first-order
overshoot. "linear" converges faster and is the default. The residual is ~1e-14 for both.

The tensor grid, re-indexed exactly
-----------------------------------
Write ``th2 = th1 + Delta`` with ``th1 = 2 pi j / Q`` and ``Delta = 2 pi m / Q`` (``m = k - j mod
Q``: a bijection of the ``Q^2`` index pairs). Since ``cos th2 - cos th1 = -2 sin((th1 + th2)/2)
sin(Delta/2)`` and ``(cos th2 - cos th1)^2 + (sin th2 - sin th1)^2 = 4 sin^2(Delta/2)``,

    F^2 = z^2 + 4 a^2 s_m^2 - 4 z a s_m S_p,   s_m = sin(pi m / Q),  S_p = sin(pi p / Q),

with ``p = 2 j + m (mod 2Q)``. For fixed ``m`` the ``Q`` values of ``p`` are the residues mod
``2Q`` of the parity of ``m``. Two exact symmetries of this multiset shrink the work by ~4:

* ``m -> Q - m``: ``s_{Q-m} = s_m``, and ``S_{2j + Q - m} = -S_{2j - m} = S_{m - 2j}``, i.e. the
  same values of ``S`` with ``j -> -j``; so ``m`` and ``Q - m`` give the same multiset of ``F``.
  Only ``m = 0 .. floor(Q/2)`` are evaluated, with weight 2 except ``m = 0`` (and ``m = Q/2``).
* for even ``Q``, ``p -> Q - p`` keeps the parity and ``S_{Q - p} = S_p``; so only
  ``p`` in ``[-Q/2, Q/2]`` are evaluated, weight 2 except the fixed points ``p = +-Q/2``.

The weights of the evaluated points sum to exactly ``Q^2`` (checked at run time), so the rows
are those of the full tensor grid, up to rounding in ``F``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from numba import njit

from swarm_env import checks

__all__ = [
    "MAX_QUADRATURE",
    "MAX_TRANSITIONS",
    "SCHEMES",
    "bellman_memory",
    "check_bellman",
    "solve_bellman",
    "transition_rows",
]

SCHEMES = ("linear", "cells")
"""The discretisations of ``solve_bellman`` (module docstring): the default first."""
MAX_QUADRATURE = 16_384
"""The most quadrature points per angle ``Q`` (64 times the default)."""
MAX_TRANSITIONS = 2e10
"""The most transitions the rows may evaluate, about ``M Q^2 / 4``: a few ns each, so a minute or
two (the default (M, Q) = (400, 256) evaluates 6.6e6)."""


def _check_scheme(scheme: Any) -> None:
    if not isinstance(scheme, str) or scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {', '.join(SCHEMES)}, got {scheme!r}")


def _angle_tables(quadrature: int) -> tuple[np.ndarray, ...]:
    """The reduced tensor grid as flat tables (see the module docstring).

    For each difference index ``m = 0 .. Q // 2`` (weight ``w_m``, ``s_m = sin(pi m / Q)``) the
    evaluated values are ``sin_p[start[m] + 2 i]`` with weights ``w_m * w_p[...]`` for
    ``i < count[m]``. Even ``Q``: ``sin_p[k] = sin(pi (k - Q/2) / Q)``, ``k = 0 .. Q`` (``p`` in
    ``[-Q/2, Q/2]``), weight 2 except the fixed points. Odd ``Q``: ``sin_p[k] = sin(pi k / Q)``
    for ``k < 3Q``, all ``Q`` values ``p = m + 2 j`` with weight 1.
    """
    q = quadrature
    m = np.arange(q // 2 + 1)
    w_m = np.where((m == 0) | (2 * m == q), 1, 2).astype(np.int64)
    if q % 2 == 0:
        k = np.arange(q + 1)
        sin_p = np.sin(np.pi * (k - q // 2) / q)
        w_p = np.where((k == 0) | (k == q), 1, 2).astype(np.int64)
        start = (m + q // 2) % 2  # p = start - Q/2 has the parity of m
        count = (q - start) // 2 + 1
    else:
        sin_p = np.sin(np.pi * np.arange(3 * q) / q)
        w_p = np.ones(3 * q, dtype=np.int64)
        start = m.copy()
        count = np.full(m.size, q)
    return np.sin(np.pi * m / q), w_m, sin_p, w_p, start.astype(np.int64), count.astype(np.int64)


@njit(cache=True, nogil=True)
def _rows(z, cells, target, s_m, w_m, sin_p, w_p, start, count, linear, out, total):
    """``out[r, c]``: weight (in units of 1/Q^2) that the reduced tensor grid carries from
    distance ``z[r]`` to unknown ``c``; weight landing at ``F >= target`` is dropped (absorbed).
    ``total[r]``: the summed weight of all evaluated points, absorbed or not (must be Q^2)."""
    per_cell = cells / target  # 1 / dz
    target_sq = target * target
    for r in range(z.shape[0]):
        zr = z[r]
        a = 0.5 * (1.0 - zr)
        acc = 0
        for k in range(s_m.shape[0]):
            sm = s_m[k]
            base = zr * zr + 4.0 * a * a * sm * sm
            lin = 4.0 * zr * a * sm
            for i in range(count[k]):
                idx = start[k] + 2 * i
                w = w_m[k] * w_p[idx]
                acc += w
                f2 = base - lin * sin_p[idx]
                if f2 >= target_sq:
                    continue  # absorbed
                f = np.sqrt(f2) if f2 > 0.0 else 0.0
                if linear:
                    x = f * per_cell - 0.5  # position in cells from the first centre, >= -0.5
                    c = min(int(x), cells - 2)  # truncation: 0 on [-0.5, 1)
                    frac = x - c
                    out[r, c] += w * (1.0 - frac)
                    out[r, c + 1] += w * frac
                else:
                    out[r, min(int(f * per_cell), cells - 1)] += w
        total[r] = acc


def transition_rows(
    z: np.ndarray, cells: int, quadrature: int, target: float, scheme: str = "linear"
) -> np.ndarray:
    """Dense rows ``P[z, :]``, shape ``(len(z), cells)``, of the discretised one-step operator:
    the reduced ``Q x Q`` tensor grid of angles from each distance in ``z``, each point's weight
    interpolated linearly between two centres (``"linear"``) or given whole to the cell that
    contains its ``F`` (``"cells"``). At ``z = 0`` this is the "cells" scheme's start row."""
    _check_scheme(scheme)
    if scheme == "linear" and cells < 2:
        raise ValueError(f"cells must be >= 2 for the linear scheme, got {cells!r}")
    z = np.ascontiguousarray(z, dtype=np.float64)
    out = np.zeros((len(z), cells))
    total = np.empty(len(z), dtype=np.int64)
    tables = _angle_tables(quadrature)
    _rows(z, cells, target, *tables, scheme == "linear", out, total)
    if np.any(total != quadrature * quadrature):  # the reduction must carry all Q^2 points
        raise AssertionError("reduced angle grid does not carry Q^2 points")
    out /= float(quadrature) ** 2
    return out


def start_row(cells: int, target: float, scheme: str = "linear") -> np.ndarray:
    """The row ``P_0`` of the first step from ``z = 0``, exact in the angles: the "linear"
    scheme's start row, and for ``"cells"`` the piecewise-constant one behind ``h0_exact_row``.

    From coincidence ``D_1 = |sin(Delta / 2)|`` has the arcsine law
    ``P(D_1 <= x) = (2 / pi) arcsin x``, so the weight each unknown receives under either scheme
    is an integral of a linear function against it, in closed form with
    ``int x dP = -(2 / pi) sqrt(1 - x^2)``.
    """
    _check_scheme(scheme)
    dz = target / cells
    if scheme == "cells":
        edges = np.arange(cells + 1) * dz
        edges[-1] = target
        return np.diff(np.arcsin(edges)) * (2.0 / np.pi)
    centres = (np.arange(cells) + 0.5) * dz
    # Segment k of h's interpolant uses centres k, k + 1; the end segments extrapolate.
    bounds = np.concatenate(([0.0], centres[1:-1], [target]))
    lo, hi = bounds[:-1], bounds[1:]
    m0 = (np.arcsin(hi) - np.arcsin(lo)) * (2.0 / np.pi)
    m1 = (np.sqrt(1.0 - lo * lo) - np.sqrt(1.0 - hi * hi)) * (2.0 / np.pi)
    row = np.zeros(cells)
    left, right = centres[:-1], centres[1:]
    row[:-1] += (right * m0 - m1) / dz
    row[1:] += (m1 - left * m0) / dz
    return row


def _transition_matrix(cells: int, quadrature: int, target: float, scheme: str) -> Any:
    """``P`` in CSR form, built in blocks of rows so that no dense copy of it is ever held."""
    centres = (np.arange(cells) + 0.5) * (target / cells)
    data, indices, indptr = [], [], [np.zeros(1, dtype=np.int64)]
    offset = 0
    for lo in range(0, cells, 128):
        block = transition_rows(centres[lo : lo + 128], cells, quadrature, target, scheme)
        rows, cols = np.nonzero(block)
        data.append(block[rows, cols])
        indices.append(cols)
        counts = np.bincount(rows, minlength=block.shape[0])
        indptr.append(offset + np.cumsum(counts))
        offset += int(counts.sum())
    return scipy.sparse.csr_array(
        (np.concatenate(data), np.concatenate(indices), np.concatenate(indptr)),
        shape=(cells, cells),
    )


def bellman_memory(cells: int) -> int:
    """Estimated peak bytes of ``solve_bellman`` with ``M = cells``: ``P`` holds up to
    ``0.77 M^2`` nonzeros (value and int64 index), copied while it is assembled, subtracted from
    the identity and converted to CSC, plus the LU factors; about 40 bytes per ``M^2`` (measured:
    33 at M = 2400), and the dense blocks of 128 rows."""
    return int(40 * cells * cells + 2 * 128 * cells * 8)


def _singular(cells: int, quadrature: int, why: str) -> ValueError:
    return ValueError(
        f"the discretised equation at (M, Q) = ({cells}, {quadrature}) has no usable solution "
        f"({why}): on so coarse a grid some distances never reach the target; use more cells "
        "or quadrature points (the default is M = 400, Q = 256)"
    )


def check_bellman(
    cells: Any, quadrature: Any, target: Any, scheme: Any = "linear"
) -> tuple[int, int, float, str]:
    """The arguments of ``solve_bellman`` checked as it checks them, without solving anything:
    ``(cells, quadrature, target, scheme)``, or a ValueError naming the argument."""
    from swarm_env.memory import check_fits

    cells = checks.integer("cells", cells, 2)
    quadrature = checks.integer("quadrature", quadrature, 1)
    target = checks.open_fraction("target", target)
    _check_scheme(scheme)
    if quadrature < 2:
        raise ValueError(
            "quadrature must be an integer >= 2: with Q = 1 both agents always draw the same "
            "angle and never move apart (the mean hitting time is infinite)"
        )
    check_fits(bellman_memory(cells), f"the Bellman solve with M = {cells} cells")
    if quadrature > MAX_QUADRATURE:
        raise ValueError(
            f"quadrature must be an integer in [2, {MAX_QUADRATURE}], got {quadrature!r} (the "
            f"rows evaluate about M Q^2 / 4 transitions; the default Q is 256)"
        )
    work = cells * quadrature * quadrature / 4
    if work > MAX_TRANSITIONS:
        raise ValueError(
            f"the Bellman solve with (M, Q) = ({cells}, {quadrature}) would evaluate about "
            f"{work:.2g} transitions (M Q^2 / 4), more than {MAX_TRANSITIONS:.0e} (a minute or "
            "two); lower the cells or the quadrature points"
        )
    return cells, quadrature, float(target), scheme


def solve_bellman(
    cells: int = 400,
    quadrature: int = 256,
    target: float = 0.97,
    scheme: str = "linear",
) -> dict[str, Any]:
    """Solve the discretised first-step equation and return ``h_b(0)``, the mean hitting time.

    Args:
        cells: ``M``, cells on ``[0, target)`` (>= 2).
        quadrature: ``Q``, periodic quadrature points per angle (>= 2).
        target: ``b``, in (0, 1) (units of V).
        scheme: ``"linear"`` (default: interpolated rows, exact start row) or ``"cells"`` (the
            paper's protocol: piecewise-constant rows, start row on the tensor grid); see the
            module docstring.

    Returns:
        A JSON-serialisable dict with ``cells``, ``quadrature``, ``target``, ``h0`` (rounds),
        ``residual`` (max-norm of ``(I - P) h - 1`` over the ``M`` equations), ``seconds``, and
        extras ``scheme``, ``nonzeros`` (of ``P``), ``h_max`` (the largest centre value) and
        ``h0_tensor_row`` (``h0`` with the ``z = 0`` row from the tensor grid: ``h0`` itself for
        "cells"); for "cells" also ``h0_exact_row`` (``h0`` with the exact start row).

    Raises:
        ValueError: naming the argument, before any work: a size out of range, ``Q = 1`` (both
            agents always draw the same angle, so they never move apart), or ``M`` too large
            for the memory available (``bellman_memory``); and, after the solve, a grid so
            coarse that the discretised system is singular (its residual is not small).
    """
    cells, quadrature, target, scheme = check_bellman(cells, quadrature, target, scheme)
    start = time.perf_counter()
    P = _transition_matrix(cells, quadrature, target, scheme)
    A = (scipy.sparse.identity(cells, format="csr") - P).tocsc()
    ones = np.ones(cells)
    try:
        lu = scipy.sparse.linalg.splu(A)
    except RuntimeError as err:  # "Factor is exactly singular"
        raise _singular(cells, quadrature, str(err).lower()) from None
    h = lu.solve(ones)
    h += lu.solve(ones - A @ h)  # one step of iterative refinement
    residual = float(np.max(np.abs(A @ h - ones)))
    if not (np.all(np.isfinite(h)) and residual <= 1e-8):
        raise _singular(cells, quadrature, f"residual {residual:.1e}")
    h0_exact_row = 1.0 + float(start_row(cells, target, scheme) @ h)
    tensor_row = transition_rows(np.zeros(1), cells, quadrature, target, scheme)[0]
    h0_tensor_row = 1.0 + float(tensor_row @ h)
    h0 = h0_tensor_row if scheme == "cells" else h0_exact_row
    out = {
        "cells": cells,
        "quadrature": quadrature,
        "target": target,
        "h0": h0,
        "residual": residual,
        "seconds": time.perf_counter() - start,
        "scheme": scheme,
        "nonzeros": int(P.nnz),
        "h_max": float(np.max(h)),
        "h0_tensor_row": h0_tensor_row,
    }
    if scheme == "cells":
        out["h0_exact_row"] = h0_exact_row
    return out
