"""The Bellman equation of the two-agent mean hitting time."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from baselines.experiments import bellman
from baselines.experiments.bellman import solve_bellman

CONTRACT = {"cells", "quadrature", "target", "h0", "residual", "seconds"}


def _next_distance(z: np.ndarray, th1: np.ndarray, th2: np.ndarray) -> np.ndarray:
    """The chain's ``F(z, th1, th2)``, written out literally."""
    a = (1.0 - z) / 2.0
    return np.sqrt(
        (z + a * (np.cos(th2) - np.cos(th1))) ** 2 + a**2 * (np.sin(th2) - np.sin(th1)) ** 2
    )


def _full_tensor_rows(z, cells, quadrature, target, scheme):
    """The rows by brute force over all ``Q^2`` angle pairs (no symmetry used)."""
    th = 2.0 * np.pi * np.arange(quadrature) / quadrature
    th1, th2 = (a.ravel() for a in np.meshgrid(th, th, indexing="ij"))
    dz = target / cells
    rows = np.zeros((len(z), cells))
    for r, zr in enumerate(z):
        f = _next_distance(np.full(th1.size, zr), th1, th2)
        f = f[f < target]
        if scheme == "cells":
            np.add.at(rows[r], np.minimum((f / dz).astype(int), cells - 1), 1.0)
        else:
            x = f / dz - 0.5
            c = np.clip(np.floor(x).astype(int), 0, cells - 2)
            np.add.at(rows[r], c, 1.0 - (x - c))
            np.add.at(rows[r], c + 1, x - c)
    return rows / quadrature**2


@pytest.mark.parametrize("scheme", bellman.SCHEMES)
@pytest.mark.parametrize("quadrature", [1, 2, 7, 8, 9, 16, 33])
def test_reduced_grid_is_the_full_tensor_grid(quadrature, scheme):
    """The symmetry reduction of the module docstring changes no row (up to rounding)."""
    z = np.array([0.0, 0.013, 0.3, 0.5, 0.77, 0.96])
    got = bellman.transition_rows(z, 20, quadrature, 0.97, scheme)
    want = _full_tensor_rows(z, 20, quadrature, 0.97, scheme)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("scheme", bellman.SCHEMES)
def test_start_row_is_the_exact_law_from_coincidence(scheme):
    """``start_row`` carries the arcsine law of ``D_1``: its mass is ``P(D_1 < b)``, that is
    ``(2/pi) arcsin b``, and tensor-grid rows at ``z = 0`` converge to it (cumulative weights
    within 3/Q)."""
    cells, target = 120, 0.97
    row = bellman.start_row(cells, target, scheme)
    assert row.sum() == pytest.approx(2.0 / math.pi * math.asin(target), abs=1e-13)
    for quadrature in (256, 1024, 4096):
        tensor = bellman.transition_rows(np.zeros(1), cells, quadrature, target, scheme)[0]
        gap = np.abs(np.cumsum(tensor) - np.cumsum(row)).max()
        assert gap < 3.0 / quadrature


def test_cell_rows_are_substochastic():
    z = (np.arange(50) + 0.5) * 0.97 / 50
    rows = bellman.transition_rows(z, 50, 64, 0.97, "cells")
    assert rows.min() >= 0.0
    assert np.all(rows.sum(axis=1) < 1.0)  # some mass is absorbed from every distance


@pytest.fixture(scope="module")
def ladder() -> dict:
    """Solutions at the paper's coarse size, its refinement and one size coarser, both schemes."""
    sizes = [(200, 128), (400, 256), (800, 512)]
    return {
        scheme: [solve_bellman(m, q, 0.97, scheme=scheme) for m, q in sizes]
        for scheme in bellman.SCHEMES
    }


@pytest.mark.slow
@pytest.mark.parametrize("scheme", bellman.SCHEMES)
def test_residual_is_tiny(ladder, scheme):
    for out in ladder[scheme]:
        assert out["residual"] < 1e-12


@pytest.mark.slow
def test_h0_is_about_nine_and_a_half(ladder):
    coarse = ladder["linear"][1]
    assert (coarse["cells"], coarse["quadrature"]) == (400, 256)
    assert abs(coarse["h0"] - 9.50) < 0.01


@pytest.mark.parametrize("scheme", bellman.SCHEMES)
def test_refinement_stays_within_the_coarse_error(ladder, scheme):
    """(400, 256) -> (800, 512) moves ``h0`` by less than the discretisation error of (400, 256).

    That error is estimated from the refinement step that led to (400, 256): if the error falls
    like ``2^-p`` per doubling of both sizes with ``p >= 1``, then
    ``|e(400)| = |h(400) - h(200)| / (2^p - 1) <= |h(400) - h(200)|``. The test fails if the
    changes stop shrinking (measured: 0.0042 then 0.0014 for "linear", 0.0099 then 0.0047 for
    "cells").
    """
    h = [out["h0"] for out in ladder[scheme]]
    coarse_error = abs(h[1] - h[0])
    assert abs(h[2] - h[1]) < coarse_error
    assert coarse_error < 0.02


@pytest.mark.slow
def test_cells_approach_the_linear_fine_grid_value(ladder):
    """The paper's protocol converges to the same ``h0`` as the default: at (800, 512) it lies
    within twice its last change of "linear" at (800, 512). For first-order convergence
    (changes halving per doubling) the remaining error is about the last change; the factor 2
    allows a slower ratio of up to 2/3 (measured: 0.0053 apart, last change 0.0047)."""
    cells = [out["h0"] for out in ladder["cells"]]
    fine = ladder["linear"][-1]
    assert (fine["cells"], fine["quadrature"]) == (800, 512)
    assert abs(cells[2] - fine["h0"]) < 2.0 * abs(cells[2] - cells[1])
    assert abs(cells[2] - fine["h0"]) < 0.01


@pytest.mark.slow
def test_cells_reads_h0_off_the_tensor_grid(ladder):
    """For "cells" ``h0`` is the tensor-grid start row's value; the exact start row's value on
    the same rows is reported beside it and lies above (the tensor grid overstates the one-step
    absorption from coincidence)."""
    for out in ladder["cells"]:
        assert out["scheme"] == "cells"
        assert out["h0"] == out["h0_tensor_row"]
        assert out["h0_exact_row"] > out["h0"]
    for out in ladder["linear"]:
        assert "h0_exact_row" not in out and out["h0"] != out["h0_tensor_row"]


def _cells_by_brute_force(cells: int, quadrature: int, target: float) -> float:
    """The paper's protocol written out independently: rows at the cell midpoints over all
    ``Q^2`` angle pairs, each ``F < b`` counted in the cell containing it, a dense solve, and
    ``h0`` from one step out of ``z = 0`` on the same pairs."""
    th = 2.0 * np.pi * np.arange(quadrature) / quadrature
    th1, th2 = (a.ravel() for a in np.meshgrid(th, th, indexing="ij"))
    dz = target / cells

    def row(z: float) -> np.ndarray:
        f = _next_distance(np.full(th1.size, z), th1, th2)
        out = np.zeros(cells)
        for value in f[f < target]:
            out[min(int(value // dz), cells - 1)] += 1.0 / quadrature**2
        return out

    P = np.array([row((i + 0.5) * dz) for i in range(cells)])
    h = np.linalg.solve(np.eye(cells) - P, np.ones(cells))
    return 1.0 + float(row(0.0) @ h)


@pytest.mark.parametrize(("cells", "quadrature"), [(8, 16), (5, 7), (12, 9)])
def test_cells_matches_a_brute_force_solve(cells, quadrature):
    want = _cells_by_brute_force(cells, quadrature, 0.97)
    got = solve_bellman(cells, quadrature, 0.97, scheme="cells")
    assert got["h0"] == pytest.approx(want, rel=0, abs=1e-12)


def test_default_scheme_unchanged():
    """The default is "linear" and gives the values it gave before "cells" existed (the
    committed ``baselines/results/bellman_sizes.json``), to rounding of the sparse solve."""
    out = solve_bellman(400, 256)
    assert out["scheme"] == "linear"
    assert out["h0"] == pytest.approx(9.498137433256685, rel=0, abs=1e-12)
    assert out["h0_tensor_row"] == pytest.approx(9.484227751570735, rel=0, abs=1e-12)
    assert out["nonzeros"] == 122382


def _chain_hitting_times(runs: int, target: float, seed: int) -> np.ndarray:
    """Direct Monte Carlo of the chain ``Z_{t+1} = F(Z_t, th1, th2)`` from ``Z_0 = 0``."""
    rng = np.random.default_rng(seed)
    z = np.zeros(runs)
    tau = np.zeros(runs, dtype=np.int64)
    alive = np.arange(runs)
    t = 0
    while alive.size:
        t += 1
        th1, th2 = rng.uniform(0.0, 2.0 * np.pi, size=(2, alive.size))
        z[alive] = _next_distance(z[alive], th1, th2)
        hit = z[alive] >= target
        tau[alive[hit]] = t
        alive = alive[~hit]
    return tau


def test_bellman_matches_a_direct_monte_carlo():
    """At a small size and another target (b = 0.9), against the chain simulated directly.

    Tolerance: 4 SE plus the discretisation error of (100, 64), bounded by twice its change to
    (200, 128): ``e(100) = (h(100) - h(200)) + e(200)`` with ``|e(200)| <= |e(100)| / 2``.
    """
    target = 0.9
    small = solve_bellman(100, 64, target)
    finer = solve_bellman(200, 128, target)
    tau = _chain_hitting_times(40_000, target, seed=2_024)
    se = tau.std(ddof=1) / math.sqrt(tau.size)
    discretisation = 2.0 * abs(finer["h0"] - small["h0"])
    assert abs(tau.mean() - small["h0"]) < 4.0 * se + discretisation


@pytest.mark.slow
def test_json_contract(ladder):
    out = ladder["linear"][1]
    assert CONTRACT <= set(out)
    assert (out["cells"], out["quadrature"], out["target"]) == (400, 256, 0.97)
    assert out["scheme"] == "linear"
    assert out["seconds"] >= 0
    assert json.loads(json.dumps(out, allow_nan=False)) == out


def test_default_is_the_papers_coarse_size():
    out = solve_bellman()
    assert (out["cells"], out["quadrature"], out["target"]) == (400, 256, 0.97)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"cells": 0}, "cells"),
        ({"cells": 1}, "cells"),
        ({"cells": 400.0}, "cells"),
        ({"cells": True}, "cells"),
        ({"quadrature": 0}, "quadrature"),
        ({"quadrature": -3}, "quadrature"),
        ({"quadrature": "256"}, "quadrature"),
        ({"target": 0.0}, "target"),
        ({"target": 1.0}, "target"),
        ({"target": -0.5}, "target"),
        ({"target": float("nan")}, "target"),
        ({"scheme": "spline"}, "scheme"),
    ],
)
def test_bad_inputs_raise_before_any_work(kwargs, name):
    args = {"cells": 10**6, "quadrature": 10**6, **kwargs}  # huge: any work first would hang
    with pytest.raises(ValueError, match=name):
        solve_bellman(**args)


def test_one_quadrature_point_is_refused_with_the_reason():
    with pytest.raises(ValueError, match=r"quadrature must be an integer >= 2: with Q = 1"):
        solve_bellman(cells=3, quadrature=1)


def test_a_grid_too_coarse_to_solve_is_a_clear_error():
    with pytest.raises(ValueError, match=r"\(M, Q\) = \(3, 3\) has no usable solution"):
        solve_bellman(cells=3, quadrature=3)
    with pytest.raises(ValueError, match=r"\(M, Q\) = \(3, 3\) has no usable solution"):
        solve_bellman(cells=3, quadrature=3, scheme="cells")  # exactly singular
    coarse = solve_bellman(cells=3, quadrature=2)  # coarse but well posed: an answer
    assert coarse["residual"] < 1e-12 and 1.0 < coarse["h0"] < 10.0


def test_cells_that_cannot_fit_are_refused_before_any_work():
    with pytest.raises(ValueError, match=r"M = 1000000 cells would need about .* available"):
        solve_bellman(cells=10**6, quadrature=10**6)


def test_cli_scheme(tmp_path, capsys):
    from swarm_env.run.cli import main

    rc = main(
        [
            "bellman",
            "--cells",
            "60",
            "--quadrature",
            "32",
            "--scheme",
            "cells",
            "--out",
            str(tmp_path / "c"),
        ]
    )
    assert rc == 0
    written = json.loads((tmp_path / "c" / "bellman.json").read_text())
    assert written["scheme"] == "cells"
    assert written["h0"] == pytest.approx(solve_bellman(60, 32, scheme="cells")["h0"], abs=1e-12)
    assert json.loads((tmp_path / "c" / "manifest.json").read_text())["scheme"] == "cells"
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:  # argparse's choices
        main(["bellman", "--scheme", "cell", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1
    assert "--scheme" in err and "'cells'" in err
    assert not (tmp_path / "x").exists()


def test_cli_coarse_grid_one_line(tmp_path, capsys):
    from swarm_env.run.cli import main

    for quadrature in ("1", "3"):
        out = tmp_path / quadrature
        rc = main(["bellman", "--cells", "3", "--quadrature", quadrature, "--out", str(out)])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
        assert not (out / "bellman.json").exists()
