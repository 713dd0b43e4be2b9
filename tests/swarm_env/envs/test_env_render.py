"""Rendering: rgb_array frames in plain numpy and the pygame window (headless in tests)."""

import numpy as np
import pytest

import swarm_env
from swarm_env.envs.rendering import draw_swarm

BLACK, RED, BLUE, GREY = (0, 0, 0), (220, 30, 30), (40, 80, 200), (190, 190, 190)


def pixels(frame, color):
    return int((frame == np.array(color, dtype=np.uint8)).all(axis=-1).sum())


def test_rgb_array_frame_follows_the_swarm():
    env = swarm_env.parallel_env(render_mode="rgb_array", render_size=200)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (200, 200, 3) and frame.dtype == np.uint8
    assert pixels(frame, BLUE) > 0 and pixels(frame, RED) == 0  # free agents, none locked
    before = env.positions
    env.reset(seed=0, options={"positions": before + 1000.0})  # far away: same picture
    assert np.array_equal(env.render(), frame)
    env.step({a: np.ones(2, np.float32) for a in env.agents})
    assert not np.array_equal(env.render(), frame)


def test_boundary_edges_and_locked_agents_are_marked():
    locked = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])  # spacing exactly V
    free = np.array([[0.0, 0.0], [0.4, 0.0], [0.8, 0.0]])
    f_locked = draw_swarm(locked, 1.0, size=128)
    f_free = draw_swarm(free, 1.0, size=128)
    assert pixels(f_locked, RED) > 0 and pixels(f_free, RED) == 0
    assert pixels(f_locked, BLUE) == 0 and pixels(f_free, BLUE) > 0
    # Thick black boundary edges (beyond the scale bar, which both have).
    assert pixels(f_locked, BLACK) > pixels(f_free, BLACK) + 100


def test_certified_disks_are_optional_and_3d_is_projected():
    pos = np.array([[0.0, 0.0, 0.0], [0.3, 0.1, 0.5], [0.1, 0.4, -0.2]])
    with_disks = draw_swarm(pos, 1.0, size=160, disks=True)
    without = draw_swarm(pos, 1.0, size=160, disks=False)
    assert pixels(with_disks, GREY) > 0 and pixels(without, GREY) == 0
    flat = draw_swarm(pos[:, :2], 1.0, size=160, disks=False)
    assert pixels(flat, BLUE) == pixels(without, BLUE)  # the same dots, projected


def test_human_window_opens_and_close_releases_it():
    pygame = pytest.importorskip("pygame")
    env = swarm_env.parallel_env(render_mode="human", render_size=96)
    env.reset(seed=0)  # human mode renders on reset and on every step
    assert env.render() is None
    assert pygame.display.get_init() and pygame.display.get_surface().get_size() == (96, 96)
    env.step({a: np.zeros(2, np.float32) for a in env.agents})
    env.close()
    assert not pygame.display.get_init()
    env.close()  # twice is harmless


def test_render_without_a_mode_warns_and_returns_none():
    env = swarm_env.parallel_env()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_human_mode_without_pygame_is_refused_at_construction(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_pygame(name, *args, **kwargs):
        if name == "pygame" or name.startswith("pygame."):
            raise ImportError("No module named 'pygame'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_pygame)
    # The hint of this install: the package's extra, and the checkout's line where editable.
    with pytest.raises(
        ValueError,
        match=r"render_mode='human' needs pygame: pip install \"swarm-env\[render\]\" "
        r"\(in this checkout: pip install -c constraints.txt -e \".\[render\]\"\)",
    ):
        swarm_env.parallel_env(render_mode="human")
    swarm_env.parallel_env(render_mode="rgb_array").reset(seed=0)  # needs only numpy


def test_render_ignores_a_positional_mode_as_rllib_passes_it():
    env = swarm_env.parallel_env(render_mode="rgb_array", render_size=64)
    env.reset(seed=0)
    assert np.array_equal(env.render("rgb_array"), env.render())
