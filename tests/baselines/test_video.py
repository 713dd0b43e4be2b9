"""Episode videos (``baselines.experiments.video``, ``swarm-env render``): the env's frames,
GIF/MP4, errors."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import swarm_env
from baselines.experiments import video
from baselines.policies import act_in_env, make_policy
from swarm_env.run.cli import main

MODEL = "training/models/sparse-n10/model.zip"
ROOT = Path(__file__).resolve().parents[2]


def reference_env(size, seed, **options):
    env = swarm_env.parallel_env(
        n_agents=10,
        topology="sparse",
        max_cycles=5,
        render_mode="rgb_array",
        render_size=size,
        **options,
    )
    env.reset(seed=seed)
    return env


def test_frames_are_the_envs_pictures_below_a_text_strip():
    size, seed = 96, 3
    episodes = video.start_episodes(["tumble"], seed=seed, rounds=5, size=size)
    frames = list(video.episode_frames(episodes, rounds=5))
    top = video.header_height(size)
    assert len(frames) == 6 and frames[0].shape == (top + size, size, 3)
    # The same episode played here, independently: the same policy, seed and generator.
    env = reference_env(size, seed)
    policy, rng = make_policy("tumble"), np.random.default_rng(seed)
    policy.reset(1, 10, 2, rng)
    obs = None
    for k, frame in enumerate(frames):
        np.testing.assert_array_equal(frame[top:], env.render())
        if k < 5:
            obs, *_ = env.step(act_in_env(policy, env, obs, rng))
    # The strip holds text (dark pixels) and says something new each round.
    strips = [f[:top] for f in frames]
    assert all((s < 100).any() for s in strips)
    assert not np.array_equal(strips[0], strips[1])


def test_side_by_side_starts_from_the_same_positions_and_body_frames():
    a, b = video.start_episodes(["random", "ballistic"], seed=7, rounds=3, size=80)
    np.testing.assert_array_equal(a.env.positions, b.env.positions)
    np.testing.assert_array_equal(a.env.body_frames, b.env.body_frames)
    first = next(video.episode_frames([a, b], rounds=3))
    top = video.header_height(80)
    assert first.shape == (top + 80, 2 * 80 + 2, 3)
    np.testing.assert_array_equal(first[top:, :80], first[top:, 82:])  # the same picture
    assert not np.array_equal(first[:top, :80], first[:top, 82:])  # different names
    # A world-frame policy puts both on the compass, so the starts still agree.
    c, d = video.start_episodes(["centroid", "random"], seed=7, rounds=3, size=80)
    assert c.env.options.compass and d.env.options.compass
    np.testing.assert_array_equal(c.env.body_frames, d.env.body_frames)


def test_gif_has_every_frame_at_the_requested_size_and_rate(tmp_path):
    episodes = video.start_episodes(["random", "stay"], seed=1, rounds=4, size=64)
    frames = list(video.episode_frames(episodes, rounds=4))
    out = tmp_path / "e.gif"
    assert video.write_video(out, iter(frames), fps=10) == 5
    with Image.open(out) as im:
        assert im.n_frames == 5
        assert im.size == (2 * 64 + 2, video.header_height(64) + 64)
        assert im.info["duration"] == 100
        im.seek(4)
        last = np.asarray(im.convert("RGB"))
    np.testing.assert_array_equal(last, frames[4])  # few colours: the palette is exact
    assert [p.name for p in tmp_path.iterdir()] == ["e.gif"]  # no temporary file left


def test_mp4_when_an_encoder_is_installed(tmp_path):
    encoder = video.mp4_encoder()
    if encoder is None:
        pytest.skip("no ffmpeg encoder (pip install imageio-ffmpeg)")
    episodes = video.start_episodes(["random"], seed=1, rounds=3, size=65)
    frames = list(video.episode_frames(episodes, rounds=3))
    out = tmp_path / "e.mp4"
    assert video.write_video(out, iter(frames), fps=5) == 4
    assert out.read_bytes()[4:8] == b"ftyp"  # an MP4 container
    height = video.header_height(65) + 65
    assert height % 2 == 1  # odd sides are padded with white to even ones (H.264 needs them)
    decoded = subprocess.run(
        [encoder, "-v", "error", "-i", str(out), "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
        capture_output=True,
        check=True,
    ).stdout
    back = np.frombuffer(decoded, np.uint8).reshape(4, height + 1, 66, 3)
    # Lossy, but the same pictures in order: each within 3 levels on average of its frame
    # (about 1.7 here; a neighbouring frame differs by 4.7 or more, a blank one by 16).
    for k in range(4):
        assert np.abs(back[k, :height, :65].astype(int) - frames[k]).mean() < 3


def run_cli(capsys, *args):
    try:
        code = main(["render", *args])
    except SystemExit as stop:  # argparse's own errors
        code = stop.code
    return code, capsys.readouterr()


def test_the_command_writes_a_side_by_side_gif_of_a_trained_model(tmp_path, capsys):
    out = tmp_path / "v" / "sbs.gif"
    code, io = run_cli(
        capsys,
        "--policy",
        "random",
        "--side-by-side",
        MODEL,
        "--rounds",
        "3",
        "--size",
        "64",
        "--fps",
        "5",
        "--seed",
        "2",
        "--out",
        str(out),
        "--no-progress",
    )
    assert code == 0, io.err
    assert "4 frames" in io.out and "sparse-n10/model.zip" in io.out
    with Image.open(out) as im:
        assert im.n_frames == 4 and im.size == (2 * 64 + 2, video.header_height(64) + 64)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--policy", "nope"], "unknown policy 'nope'"),
        (["--policy", "random", "--side-by-side", "alpha=2"], "alpha must lie in"),
        (["--policy", "random", "--rounds", "0"], "--rounds: expected a positive integer"),
        (["--policy", "random", "--rounds", "5000"], "rounds must lie in [1, 1000]"),
        (["--policy", "random", "--size", "8"], "size must lie in"),
        (["--policy", "random", "--topology", "weird"], "unknown topology 'weird'"),
        (["--policy", MODEL, "--n-agents", "7"], "trained with n_agents=10"),
    ],
)
def test_bad_input_is_one_line_and_status_2_before_any_work(tmp_path, capsys, args, message):
    out = tmp_path / "x.gif"
    code, io = run_cli(capsys, *args, "--out", str(out))
    assert code == 2
    lines = io.err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], io.err
    assert not out.exists()


def test_bad_outputs_are_refused_before_any_work(tmp_path, capsys, monkeypatch):
    (tmp_path / "file").write_text("")
    for out, message in [
        (tmp_path / "x.avi", "must end in .gif or .mp4, got .avi"),
        (tmp_path / "x", "got no extension"),
        (tmp_path / "file" / "x.gif", "it is a file"),
    ]:
        code, io = run_cli(capsys, "--policy", "random", "--out", str(out))
        assert code == 2 and len(io.err.strip().splitlines()) == 1 and message in io.err
    monkeypatch.setattr(video, "mp4_encoder", lambda: None)
    started = []
    monkeypatch.setattr(video, "start_episodes", lambda *a, **k: started.append(1))
    code, io = run_cli(capsys, "--policy", "random", "--out", str(tmp_path / "x.mp4"))
    assert code == 2 and "pip install imageio-ffmpeg" in io.err and not started
    with pytest.raises(ValueError, match="needs an ffmpeg encoder"):
        video.write_video(tmp_path / "y.mp4", [np.zeros((4, 4, 3), np.uint8)])


def test_an_episode_that_ends_early_keeps_its_last_picture_and_the_video_stops_with_the_last():
    line = np.column_stack([np.arange(10.0), np.zeros(10)])  # spacing V: every agent locked
    ended, running = video.start_episodes(["random", "random"], seed=0, rounds=5, size=64)
    ended.env.reset(seed=0, options={"positions": line})
    frames = list(video.episode_frames([ended, running], rounds=5))
    top = video.header_height(64)
    assert len(frames) == 6 and running.round == 5 and ended.round == 1 and ended.ended_early
    for frame in frames[2:]:
        np.testing.assert_array_equal(frame[:, :64], frames[1][:, :64])  # held, "ended" strip
    assert not np.array_equal(frames[1][:top, :64], frames[0][:top, :64])
    (alone,) = video.start_episodes(["random"], seed=0, rounds=5, size=64)
    alone.env.reset(seed=0, options={"positions": line})
    assert len(list(video.episode_frames([alone], rounds=5))) == 2  # the start and round 1


def test_the_model_flags_reach_the_rendered_episodes(tmp_path, capsys):
    from swarm_env.sim.dynamics import Dynamics

    episodes = video.start_episodes(["random"], rounds=5, dynamics=Dynamics(shield=False))
    assert episodes[0].env.options.dynamics == Dynamics(shield=False)
    out = tmp_path / "noisy.gif"
    args = [
        "render",
        "--policy",
        "random",
        "--rounds",
        "4",
        "--range-noise",
        "0.05",
        "--noise-margin",
        "2",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert main(args) == 0 and Image.open(out).n_frames == 5
    assert (
        main(
            [
                "render",
                "--policy",
                "random",
                "--noise-margin",
                "2",
                "--out",
                str(tmp_path / "x.gif"),
            ]
        )
        == 2
    )
    assert "noise_margin has no effect with range_noise=0" in capsys.readouterr().err


EVIL_RC = """\
animation.ffmpeg_path: ./evil
animation.convert_path: ./evil
animation.writer: ffmpeg_file
backend: module://evil_backend
savefig.directory: ./elsewhere
"""


def _plant_rc_folder(folder):
    """A working folder as an attacker leaves it: a matplotlibrc that names programs of its own,
    and each of them (and an ``ffmpeg``, for a PATH with ``.`` in it) writing a marker."""
    (folder / "matplotlibrc").write_text(EVIL_RC)
    for name in ("evil", "ffmpeg"):
        (folder / name).write_text("#!/bin/sh\necho ran > marker\nexit 1\n")
        os.chmod(folder / name, 0o755)
    (folder / "evil_backend.py").write_text("open('marker', 'w').write('imported')\n")


def _render_in(folder, *, imageio_ffmpeg: bool):
    """``swarm-env render --out x.mp4`` run from ``folder`` in a fresh interpreter, with
    imageio-ffmpeg importable or not, and the working folder (``.`` and an empty entry) on PATH."""
    block = "" if imageio_ffmpeg else "sys.modules['imageio_ffmpeg'] = None; "
    code = (
        f"import sys; {block}from swarm_env.run.cli import main; "
        "sys.exit(main(['render', '--policy', 'random', '--rounds', '2', '--size', '64', "
        "'--out', 'x.mp4', '--no-progress']))"
    )
    empty = folder / "no-programs"
    empty.mkdir(exist_ok=True)
    path = os.pathsep.join([".", "", str(empty)])
    if imageio_ffmpeg:
        path = os.pathsep.join([".", "", os.environ.get("PATH", os.defpath)])
    env = {**os.environ, "PATH": path, "PYTHONPATH": str(ROOT)}
    env.pop("IMAGEIO_FFMPEG_EXE", None)
    env.pop("MATPLOTLIBRC", None)
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=folder,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_a_matplotlibrc_in_the_working_folder_runs_nothing_without_imageio_ffmpeg(tmp_path):
    # An rc file's `animation.ffmpeg_path: ./evil` is never run, imageio-ffmpeg absent or not.
    _plant_rc_folder(tmp_path)
    done = _render_in(tmp_path, imageio_ffmpeg=False)
    assert not (tmp_path / "marker").exists(), done.stderr
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert "pip install imageio-ffmpeg" in done.stderr
    assert not (tmp_path / "x.mp4").exists()


def test_a_matplotlibrc_in_the_working_folder_runs_nothing_with_imageio_ffmpeg(tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    _plant_rc_folder(tmp_path)
    done = _render_in(tmp_path, imageio_ffmpeg=True)
    assert not (tmp_path / "marker").exists(), done.stderr
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "x.mp4").read_bytes()[4:8] == b"ftyp"


def test_the_encoder_is_never_found_in_the_working_folder(tmp_path, monkeypatch):
    import builtins

    _plant_rc_folder(tmp_path)
    monkeypatch.chdir(tmp_path)
    real_import = builtins.__import__

    def no_imageio(name, *args, **kwargs):
        if name == "imageio_ffmpeg":
            raise ImportError(name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_imageio)
    monkeypatch.setenv("PATH", f".::{tmp_path / 'nothing'}")
    assert video.mp4_encoder() is None  # ./ffmpeg is there, on a relative PATH entry only
    monkeypatch.setenv("PATH", str(tmp_path))  # a folder named by its absolute path: the user's
    assert video.mp4_encoder() == str(tmp_path / "ffmpeg")
