import os

import numpy as np
import pytest
from hypothesis import settings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

# CI replays the same property-test examples every run (a failure there is reproducible);
# locally hypothesis explores new ones each time.
settings.register_profile("ci", derandomize=True, print_blob=True)
if os.environ.get("CI"):
    settings.load_profile("ci")


def independent_edges(positions: np.ndarray, visibility: float) -> np.ndarray:
    """Visibility adjacency recomputed with plain numpy (np.linalg.norm), not with the core."""
    pos = np.asarray(positions, dtype=np.float64)
    dist = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)
    adj = dist <= visibility
    n = pos.shape[1]
    adj[:, np.arange(n), np.arange(n)] = False
    return adj


def random_tree_configuration(rng, batch, n, dim, visibility, reach=1.0):
    """Connected configurations: agent k sits within ``reach * V`` of an earlier agent."""
    pos = np.zeros((batch, n, dim))
    for k in range(1, n):
        parent = rng.integers(0, k, size=batch)
        step = rng.standard_normal((batch, dim))
        step /= np.linalg.norm(step, axis=1, keepdims=True)
        step *= visibility * reach * rng.random((batch, 1)) ** (1 / dim)
        pos[:, k] = pos[np.arange(batch), parent] + step
    return pos


def away_from_farthest(positions: np.ndarray, visibility: float) -> np.ndarray:
    """The worst case: each agent's unit request points straight away from its farthest one."""
    pos = np.asarray(positions)
    adj = independent_edges(pos, visibility)
    dist = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)
    far = np.where(adj, dist, -1.0).argmax(axis=2)
    rows = np.arange(pos.shape[0])[:, None]
    away = pos - pos[rows, far]
    norm = np.linalg.norm(away, axis=-1, keepdims=True)
    return np.where(norm > 0, away / np.where(norm > 0, norm, 1.0), 0.0)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


@pytest.fixture(scope="module")
def signing_key(tmp_path_factory):
    """A checkpoint-signing key of the test module, not the user's (``SWARM_ENV_KEY_FILE``)."""
    path = tmp_path_factory.mktemp("key") / "checkpoint.key"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SWARM_ENV_KEY_FILE", str(path))
        yield path
