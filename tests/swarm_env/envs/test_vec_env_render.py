"""The vector env renders: one frame per swarm, the PettingZoo env's, and SB3's VecVideoRecorder."""

import sys
import types
import warnings

import numpy as np
import pytest

import swarm_env

pytest.importorskip("stable_baselines3")

from swarm_env.envs.sb3 import SwarmVecEnv  # noqa: E402

OPTIONS = {"n_agents": 5, "topology": "medium", "max_cycles": 6}


def test_get_images_gives_one_frame_per_swarm_and_render_tiles_them():
    venv = SwarmVecEnv(3, render_mode="rgb_array", render_size=96, **OPTIONS)
    venv.seed(4)
    venv.reset()
    images = venv.get_images()
    assert len(images) == 3  # swarms, not the 15 slots
    assert all(im.shape == (96, 96, 3) and im.dtype == np.uint8 for im in images)
    assert not np.array_equal(images[0], images[1])  # different swarms, different pictures
    big = venv.render()
    assert big.shape == (2 * 96, 2 * 96, 3)  # SB3's tile_images: 2 x 2, the fourth blank
    np.testing.assert_array_equal(big[:96, 96:], images[1])
    assert not big[96:, 96:].any()


def test_a_swarms_frame_is_the_pettingzoo_envs_frame_for_the_same_seed_and_steps():
    venv = SwarmVecEnv(2, render_mode="rgb_array", render_size=128, render_disks=False, **OPTIONS)
    venv.seed(11)
    venv.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(4, venv.num_envs, 2)).astype(np.float32)
    for b in range(2):
        env = swarm_env.parallel_env(
            render_mode="rgb_array", render_size=128, render_disks=False, **OPTIONS
        )
        env.reset(seed=11 + b)
        np.testing.assert_array_equal(venv.get_images()[b], env.render())
    envs = []
    for b in range(2):
        env = swarm_env.parallel_env(
            render_mode="rgb_array", render_size=128, render_disks=False, **OPTIONS
        )
        env.reset(seed=11 + b)
        envs.append(env)
    for act in actions:
        venv.step(act)
        for b, env in enumerate(envs):
            env.step({a: act[b * 5 + i] for i, a in enumerate(env.agents)})
    for b, env in enumerate(envs):
        np.testing.assert_array_equal(venv.get_images()[b], env.render())


def test_without_rgb_array_get_images_warns_and_render_options_stay_out_of_the_options():
    venv = SwarmVecEnv(2, **OPTIONS)
    venv.reset()
    with pytest.warns(UserWarning, match="render_mode='rgb_array'"):
        assert venv.get_images() == [None, None]
    with pytest.warns(UserWarning, match="render_mode"):
        assert venv.render() is None
    drawn = SwarmVecEnv(2, render_mode="rgb_array", render_size=64, **OPTIONS)
    assert "render_size" not in drawn.batch.options.keywords() and drawn.get_attr(
        "render_size", 0
    ) == [64]
    assert drawn.get_attr("render_mode", [0, 9]) == ["rgb_array", "rgb_array"]
    with pytest.raises(RuntimeError, match="reset"):
        drawn.get_images()


def test_vec_video_recorder_records_the_tiled_swarms(tmp_path, monkeypatch):
    # MoviePy is not a dependency: a stand-in ImageSequenceClip receives what the recorder saves.
    saved = {}

    class ImageSequenceClip:
        def __init__(self, frames, fps):
            saved["frames"], saved["fps"] = [np.array(f) for f in frames], fps

        def write_videofile(self, path):
            saved["path"] = path

    names = ["moviepy", "moviepy.video", "moviepy.video.io", "moviepy.video.io.ImageSequenceClip"]
    for name in names:
        monkeypatch.setitem(sys.modules, name, types.ModuleType(name))
    sys.modules[names[-1]].ImageSequenceClip = ImageSequenceClip
    from stable_baselines3.common.vec_env import VecVideoRecorder

    venv = SwarmVecEnv(2, render_mode="rgb_array", render_size=64, **OPTIONS)
    recorder = VecVideoRecorder(venv, str(tmp_path), lambda step: step == 0, video_length=4)
    recorder.reset()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "not a numpy array" warning: every frame came
        for _ in range(4):
            recorder.step(np.zeros((venv.num_envs, 2), np.float32))
    recorder.close()
    assert saved["fps"] == 15 and saved["path"].endswith(".mp4")
    assert len(saved["frames"]) == 5  # the reset's frame and one per step
    assert all(f.shape == (2 * 64, 64, 3) for f in saved["frames"])  # 2 swarms: 2 x 1 tiles
    np.testing.assert_array_equal(saved["frames"][-1], venv.render())
