"""``core.range_view`` and ``core.observed_step``, the core helpers the environment steps with."""

import numpy as np
import pytest

from swarm_env.sim import core
from swarm_env.sim.band import ToleranceBand
from swarm_env.task.topologies import initial_positions
from tests.conftest import independent_edges


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("topology", ["complete", "path", "sparse", "medium", "dense"])
def test_range_view_equals_the_separate_functions_bit_for_bit(topology, dim, rng):
    band = ToleranceBand(margin=1e-8, lock=1e-7)
    pos = initial_positions(topology, rng, 16, 10, dim, 2.5)
    # Push some pairs onto the band and the boundary, where a different predicate would show.
    pos[:, 0] = 0.0
    pos[:, 1] = np.eye(dim)[0] * 2.5
    pos[:, 2] = -np.eye(dim)[0] * band.boundary_range(2.5)
    view = core.range_view(pos, 2.5, band)
    assert np.array_equal(view.ranges, core.pairwise_ranges(pos))
    assert np.array_equal(view.visible, core.visibility_graph(pos, 2.5))
    assert np.array_equal(view.visible, independent_edges(pos, 2.5))
    assert np.array_equal(view.n_neighbors, view.visible.sum(axis=2))
    assert np.array_equal(view.farthest, core.farthest_range(pos, 2.5))
    assert np.array_equal(view.radius, core.certified_radius(pos, 2.5, band))
    assert (view.radius[:, :3] == 0).all()  # agents 0, 1, 2 sit on boundary edges


def test_observed_step_is_step_then_view(rng):
    pos = initial_positions("dense", rng, 8, 12, 2, 1.0)
    req = core.random_directions(rng, 8, 12, 2)
    result, view = core.observed_step(pos, req, 1.0)
    plain = core.step(pos, req, 1.0)
    assert np.array_equal(result.positions, plain.positions)
    assert np.array_equal(result.farthest_next, plain.farthest_next)
    assert np.array_equal(view.farthest, plain.farthest_next)
    assert np.array_equal(view.ranges, core.pairwise_ranges(plain.positions))


def test_range_view_validates_like_the_core():
    with pytest.raises(ValueError, match="finite"):
        core.range_view(np.array([[[0.0, 0.0], [np.nan, 0.0]]]), 1.0)
    with pytest.raises(ValueError, match="visibility"):
        core.range_view(np.zeros((1, 2, 2)), -1.0)
    with pytest.raises(ValueError, match="requests must be finite"):
        core.observed_step(np.zeros((1, 2, 2)), np.full((1, 2, 2), np.inf), 1.0)
