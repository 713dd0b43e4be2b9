"""The model's other guarantees and the core's input checks."""

import numpy as np
import pytest

import swarm_env as se
from swarm_env.sim.band import ToleranceBand
from swarm_env.sim.metrics import boundary_edges, is_absorbing, locked_agents


def test_boundary_locking_freezes_both_endpoints_forever(rng):
    # Agents 0-1 exactly V apart (locked); agent 2 is free and keeps moving near agent 1.
    pos = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 0.3]]])
    radius = se.certified_radius(pos, 1.0)
    assert radius[0, 0] == 0.0 and radius[0, 1] == 0.0 and radius[0, 2] > 0.0
    start = pos.copy()
    for _ in range(500):
        out = se.step(pos, se.random_directions(rng, 1, 3, 2), 1.0)
        pos = out.positions
        assert (out.radius[0, :2] == 0.0).all()
    assert np.array_equal(pos[0, :2], start[0, :2])  # bit for bit
    assert not np.array_equal(pos[0, 2], start[0, 2])


def test_band_defines_locked_boundary_and_absorbing_consistently():
    band = ToleranceBand(margin=1e-6, lock=1e-5)
    edge = band.boundary_range(1.0)
    assert edge == pytest.approx(1.0 - 2 * (1e-6 + 1e-5))
    just_in, just_out = edge, np.nextafter(edge, 0.0)
    pos = np.array([[[0.0, 0.0], [just_in, 0.0]], [[0.0, 0.0], [just_out, 0.0]]])
    assert locked_agents(pos, 1.0, band).tolist() == [[True, True], [False, False]]
    assert boundary_edges(pos, 1.0, band).tolist() == [1, 0]
    radius = se.certified_radius(pos, 1.0, band)
    assert (radius[0] == 0.0).all()
    assert (radius[1] >= band.lock).all()  # never a radius below the lock threshold


def absorbing_configurations(rng, batch, n):
    """Every agent incident to an edge of length V: vertical pairs V apart whose bottom ends
    form a connected row 0.3 V apart, plus (n odd) one agent V below the first; translated by a
    random offset (rounding of the offset stays far inside the lock band)."""
    pos = np.zeros((batch, n, 2))
    for b in range(batch):
        pts = []
        for k in range(n // 2):
            base = np.array([0.3 * k, 0.0])
            pts += [base, base + np.array([0.0, 1.0])]
        if n % 2:
            pts.append(np.array([0.0, -1.0]))
        pos[b] = np.array(pts) + rng.random(2)
    return pos


@pytest.mark.parametrize("n", [2, 3, 6, 7])
def test_absorbing_configurations_have_at_least_n_over_2_boundary_edges(n, rng):
    pos = absorbing_configurations(rng, 5, n)
    assert is_absorbing(pos, 1.0).all()
    assert (boundary_edges(pos, 1.0) >= n / 2).all()
    out = se.step(pos, se.random_directions(rng, 5, n, 2), 1.0)
    assert out.absorbing.all()
    assert np.array_equal(out.positions, pos)  # frozen
    assert (out.radius == 0.0).all()


def test_absorbing_implies_n_over_2_on_random_simulations(rng):
    """Whatever the dynamics reaches: every absorbing state found has >= n/2 boundary edges."""
    from swarm_env.task.topologies import initial_positions

    pos = initial_positions("dense", rng, 100, 7)
    for _ in range(3000):
        out = se.step(pos, se.random_directions(rng, 100, 7, 2), 1.0)
        pos = out.positions
        if out.absorbing.all():
            break
    seen = int(out.absorbing.sum())
    assert seen > 50
    assert (boundary_edges(pos[out.absorbing], 1.0) >= 3.5).all()


def two_agent_step(rng, d, batch, visibility=1.0):
    pos = np.zeros((batch, 2, 2))
    pos[:, 1, 0] = d
    out = se.step(pos, se.random_directions(rng, batch, 2, 2), visibility)
    return np.linalg.norm(out.positions[:, 1] - out.positions[:, 0], axis=1)


def test_two_agents_first_round_moments_from_coincident(rng):
    v, batch = 2.0, 400_000
    d1 = two_agent_step(rng, 0.0, batch, v)
    se_d = d1.std(ddof=1) / np.sqrt(batch)
    se_d2 = (d1**2).std(ddof=1) / np.sqrt(batch)
    # Tolerance: 4 standard errors of the Monte Carlo mean (fixed seed).
    assert abs(d1.mean() - 2 * v / np.pi) < 4 * se_d
    assert abs((d1**2).mean() - v**2 / 2) < 4 * se_d2


@pytest.mark.parametrize("d", [0.1, 0.4, 0.7, 0.9, 0.99])
def test_drift_lemma(d, rng):
    batch = 300_000
    gain = two_agent_step(rng, d, batch) ** 2 - d**2
    se_gain = gain.std(ddof=1) / np.sqrt(batch)
    # Tolerance: 4 SE of the Monte Carlo mean.
    assert abs(gain.mean() - (1 - d) ** 2 / 2) < 4 * se_gain


# ---------------------------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_requests_are_rejected_and_change_nothing(bad):
    pos = np.array([[[0.0, 0.0], [0.5, 0.0]]])
    req = np.zeros_like(pos)
    req[0, 1, 1] = bad
    keep_pos, keep_req = pos.copy(), req.copy()
    with pytest.raises(ValueError, match="requests must be finite; swarm 0, agent 1"):
        se.step(pos, req, 1.0)
    assert np.array_equal(pos, keep_pos) and np.array_equal(req, keep_req, equal_nan=True)


@pytest.mark.parametrize(
    "pos_shape, req_shape, match",
    [
        ((1, 3, 2), (1, 3, 3), "requests must have the positions' shape"),
        ((3, 2), (3, 2), r"positions must have shape \(batch, n, dim\)"),
        ((1, 1, 2), (1, 1, 2), "n >= 2"),
        ((1, 3, 4), (1, 3, 4), "dim 2 or 3"),
    ],
)
def test_wrong_shapes(pos_shape, req_shape, match):
    with pytest.raises(ValueError, match=match):
        se.step(np.zeros(pos_shape), np.zeros(req_shape), 1.0)


@pytest.mark.parametrize("v", [0.0, -1.0, np.nan, np.inf, "a"])
def test_bad_visibility(v):
    with pytest.raises(ValueError, match="visibility"):
        se.step(np.zeros((1, 2, 2)), np.zeros((1, 2, 2)), v)


def test_non_finite_positions():
    pos = np.zeros((1, 2, 2))
    pos[0, 1, 0] = np.nan
    with pytest.raises(ValueError, match="positions must be finite"):
        se.step(pos, np.zeros_like(pos), 1.0)


@pytest.mark.parametrize("margin, lock", [(-1e-9, 0.0), (0.0, np.nan), (0.3, 0.0)])
def test_bad_band(margin, lock):
    with pytest.raises(ValueError, match="ToleranceBand"):
        ToleranceBand(margin=margin, lock=lock)


def test_random_directions_are_unit_and_uniform(rng):
    for dim in (2, 3):
        u = se.random_directions(rng, 2000, 50, dim)
        assert np.allclose(np.linalg.norm(u, axis=-1), 1.0, atol=1e-15)
        # Each coordinate of a uniform unit vector has mean 0 and variance 1/dim (4 SE).
        flat = u.reshape(-1, dim)
        m = flat.shape[0]
        assert (np.abs(flat.mean(axis=0)) < 4 * np.sqrt(1 / dim / m)).all()
        var_se = np.sqrt(((flat**2 - 1 / dim) ** 2).mean(axis=0) / m)
        assert (np.abs((flat**2).mean(axis=0) - 1 / dim) < 4 * var_se).all()
    with pytest.raises(TypeError, match="Generator"):
        se.random_directions(np.random.RandomState(0), 1, 2, 2)
