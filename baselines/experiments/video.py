"""Episode videos: a policy (or two side by side, from the same start) as a GIF or an MP4.

The frames are the PettingZoo environment's ``rgb_array`` renderer (``swarm_env.envs.rendering``,
``RangeOnlyDispersion.render``), each with a header strip above it that names the policy and
gives the round and the normalised diameter (drawn with Pillow, which matplotlib already
depends on); the environment's picture itself is left untouched below the strip.

- ``start_episodes(specs, ...)``: one environment per policy, all reset with the same seed, so
  side by side they start from the same positions and body frames.
- ``episode_frames(episodes, rounds)``: the composed frames, the start and one per round,
  until every episode has ended (at most ``rounds + 1``); an episode that ended early (an
  absorbing configuration) keeps its last picture, marked "ended".
- ``write_video(path, frames, fps)``: ``.gif`` with Pillow; ``.mp4`` with an ffmpeg encoder,
  imageio-ffmpeg's (``pip install imageio-ffmpeg``, the ``video`` extra), else an ``ffmpeg`` on
  ``PATH`` (``mp4_encoder``; no rc file has a say, and no matplotlib is used). Written
  atomically: the file appears whole or not at all.

Policies run through ``baselines.policies.act_in_env``, each with its own generator seeded with
the episode's seed. A policy that acts in the world frame (``centroid``) needs ``compass=True``;
then both panels of a side-by-side video use it, so their starts stay identical.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from baselines.policies import Policy, act_in_env, load_policy, names_a_path
from baselines.policies.rollout import check_env
from swarm_env.sim.dynamics import IDEAL, Dynamics

__all__ = [
    "FORMATS",
    "MAX_ROUNDS",
    "MP4_HELP",
    "SIZES",
    "Episode",
    "episode_frames",
    "header_height",
    "mp4_encoder",
    "start_episodes",
    "video_format",
    "write_video",
]

FORMATS = ("gif", "mp4")
MAX_ROUNDS = 1000
"""The most rounds a video holds (frames are kept in memory until written)."""
SIZES = (64, 1024)
"""The smallest and largest panel side, pixels."""
_DIVIDER = np.array([150, 150, 150], dtype=np.uint8)
_TEXT = (20, 20, 20)


def video_format(path: str | os.PathLike) -> str:
    """``"gif"`` or ``"mp4"`` from the file's extension; ValueError for any other."""
    ext = Path(path).suffix.lower().lstrip(".")
    if ext not in FORMATS:
        raise ValueError(
            f"{str(path)!r}: the video's name must end in .gif or .mp4, got "
            f"{'.' + ext if ext else 'no extension'}"
        )
    return ext


def mp4_encoder() -> str | None:
    """The ffmpeg executable an MP4 is encoded with, or None: imageio-ffmpeg's binary (the
    ``video`` extra; ``imageio_ffmpeg.get_ffmpeg_exe()``, which honours ``IMAGEIO_FFMPEG_EXE``),
    else an ``ffmpeg`` in a folder of ``PATH``. Chosen here and nowhere else: no rc file is read
    (a ``matplotlibrc`` in the working folder, whose ``animation.ffmpeg_path`` matplotlib's
    writer would run, has no say), and a relative entry of ``PATH`` (``.``, or an empty one,
    both meaning the working folder) is skipped."""
    try:
        import imageio_ffmpeg

        exe = imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):
        exe = "ffmpeg"
    if os.sep in exe:  # imageio-ffmpeg's own binary, or the user's IMAGEIO_FFMPEG_EXE
        return exe
    folders = os.environ.get("PATH", os.defpath).split(os.pathsep)
    return shutil.which(exe, path=os.pathsep.join(d for d in folders if os.path.isabs(d)))


def _label(spec: str, policy: Policy) -> str:
    """The name drawn on a panel: the baseline's name, or ``folder/model.zip`` for a file."""
    if names_a_path(spec):
        path = Path(spec)
        return f"{path.parent.name}/{path.name}" if path.parent.name else path.name
    return policy.describe()


@dataclass
class Episode:
    """One policy's episode: its environment, generator, label and the last round's values."""

    policy: Policy
    env: object
    rng: np.random.Generator
    label: str
    observations: dict
    diameter: float
    round: int = 0
    ended_early: bool = False


def start_episodes(
    specs: Iterable[str],
    n_agents: int = 10,
    topology: str = "sparse",
    seed: int = 0,
    rounds: int = 100,
    size: int = 256,
    disks: bool = True,
    dynamics: Dynamics = IDEAL,
) -> list[Episode]:
    """One reset environment per policy spec, all from ``reset(seed=seed)`` with the same
    options (``swarm-env render``): the same start positions and body frames (and, with
    ``dynamics`` beyond the idealised model, each its own draws of who moves and of the range
    noise from there on, since the policies' moves differ).

    Args:
        specs: policy specs (``load_policy``'s names or a model's path), one episode each.
        n_agents: agents.
        topology: the start's topology class.
        seed: the episodes' seed.
        rounds: rounds to play, in ``[1, MAX_ROUNDS]``.
        size: side of one panel in pixels, within ``SIZES``.
        disks: draw the certified disks.
        dynamics: the model (``IDEAL``: the paper's).

    Returns:
        The episodes, reset, in the order of ``specs``.

    Raises:
        ValueError: before any round, for an unknown policy, a model that does not fit
            ``n_agents``, bad environment options, ``rounds`` or ``size`` out of range.
    """
    import swarm_env

    if not 1 <= rounds <= MAX_ROUNDS:
        raise ValueError(f"rounds must lie in [1, {MAX_ROUNDS}], got {rounds}")
    if not SIZES[0] <= size <= SIZES[1]:
        raise ValueError(f"size must lie in [{SIZES[0]}, {SIZES[1]}] pixels, got {size}")
    specs = list(specs)
    policies = [load_policy(spec) for spec in specs]
    for policy in policies:
        if hasattr(policy, "check_setting"):  # a trained model: its setting must fit
            policy.check_setting(n_agents, 2)
    compass = any(p.privileged or not p.body_frame for p in policies)
    episodes = []
    for spec, policy in zip(specs, policies, strict=True):
        env = swarm_env.parallel_env(
            n_agents=n_agents,
            topology=topology,
            max_cycles=rounds,
            compass=compass,
            render_mode="rgb_array",
            render_size=size,
            render_disks=disks,
            **dynamics.options(),
        )
        check_env(policy, env)
        rng = np.random.default_rng(seed)
        observations, infos = env.reset(seed=seed)
        policy.reset(1, env.options.n_agents, env.options.dim, rng)
        diameter = float(next(iter(infos.values()))["diameter"])
        episodes.append(Episode(policy, env, rng, _label(spec, policy), observations, diameter))
    return episodes


def _font(pixels: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=pixels)
    except TypeError:  # Pillow < 10.1: one bitmap size
        return ImageFont.load_default()


def header_height(size: int) -> int:
    """Height in pixels of the text strip above a panel of side ``size``."""
    return 2 * (_font_pixels(size) + 4) + 4


def _font_pixels(size: int) -> int:
    return max(10, size // 20)


def _header(episode: Episode, rounds: int, size: int, font) -> np.ndarray:
    from PIL import Image, ImageDraw

    strip = Image.new("RGB", (size, header_height(size)), (255, 255, 255))
    draw = ImageDraw.Draw(strip)
    step = _font_pixels(size) + 4
    label = episode.label
    while draw.textlength(label, font=font) > size - 8 and len(label) > 2:
        label = "..." + label.lstrip(".")[2:]  # keep the end of a long path
    state = f"round {episode.round}/{rounds}  diameter {episode.diameter:.2f}"
    if episode.ended_early:
        state += "  ended"
    draw.text((4, 3), label, fill=_TEXT, font=font)
    draw.text((4, 3 + step), state, fill=_TEXT, font=font)
    return np.asarray(strip)


def _compose(episodes: list[Episode], pictures: list[np.ndarray], rounds: int, font):
    size = pictures[0].shape[1]
    panels = [
        np.concatenate([_header(e, rounds, size, font), p])
        for e, p in zip(episodes, pictures, strict=True)
    ]
    divider = np.broadcast_to(_DIVIDER, (panels[0].shape[0], 2, 3))
    parts = [panels[0]]
    for panel in panels[1:]:
        parts += [divider, panel]
    return np.ascontiguousarray(np.concatenate(parts, axis=1))


def episode_frames(
    episodes: list[Episode], rounds: int, on_round: Callable[[], None] | None = None
) -> Iterator[np.ndarray]:
    """The video's frames ``(header + size, k * size + 2 (k - 1), 3)`` uint8: the start, then
    one per round while any episode runs (at most ``rounds + 1``). Each panel is the
    environment's ``render()`` below a strip with the policy, the round and the diameter.
    ``on_round`` is called after each round (a progress bar)."""
    size = episodes[0].env.render_size
    font = _font(_font_pixels(size))
    pictures = [e.env.render() for e in episodes]
    yield _compose(episodes, pictures, rounds, font)
    while any(e.env.agents for e in episodes):
        for k, e in enumerate(episodes):
            if not e.env.agents:
                continue
            actions = act_in_env(e.policy, e.env, e.observations, e.rng)
            e.observations, _, terminations, _, infos = e.env.step(actions)
            e.round += 1
            e.diameter = float(next(iter(infos.values()))["diameter"])
            e.ended_early = any(terminations.values())
            pictures[k] = e.env.render()
        if on_round is not None:
            on_round()
        yield _compose(episodes, pictures, rounds, font)


@contextlib.contextmanager
def _atomic_path(path: Path):
    """A temporary file beside ``path`` (same suffix) that replaces it if the block succeeds."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def _write_gif(path: Path, frames: Iterable[np.ndarray], fps: float) -> int:
    from PIL import Image

    # Few colours (the renderer's palette and anti-aliased text): an exact adaptive palette
    # per frame, without dithering, keeps the file small.
    images = [
        Image.fromarray(f).quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=0)
        for f in frames
    ]
    duration = max(20, round(1000 / fps))
    images[0].save(
        path, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0
    )
    return len(images)


def _write_mp4(path: Path, frames: Iterable[np.ndarray], fps: float, encoder: str) -> int:
    frames = iter(frames)
    first = next(frames)
    h, w = first.shape[:2]
    even = (h + h % 2, w + w % 2)  # H.264 in yuv420p needs even sides: pad with white
    command = [
        encoder,
        "-y",
        "-loglevel",
        "error",
        "-f",
        "rawvideo",
        "-pix_fmt",
        "rgb24",
        "-s",
        f"{even[1]}x{even[0]}",
        "-r",
        f"{fps:g}",
        "-i",
        "-",
        "-an",
        "-vcodec",
        "libx264",
        "-pix_fmt",
        "yuv420p",
        "-f",
        "mp4",
        str(path),
    ]
    count = 0
    with subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        try:
            for frame in _chain(first, frames):
                padded = np.full((*even, 3), 255, dtype=np.uint8)
                padded[:h, :w] = frame
                proc.stdin.write(padded.tobytes())
                count += 1
        except BrokenPipeError:  # ffmpeg stopped: its message says why
            pass
        _, err = proc.communicate()
    if proc.returncode != 0:
        err = err.decode(errors="replace").strip()
        raise OSError(f"ffmpeg ({encoder}) failed: {err.splitlines()[-1] if err else 'no output'}")
    return count


def _chain(first, rest):
    yield first
    yield from rest


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float = 12) -> int:
    """Write ``frames`` (uint8 ``H x W x 3``) as ``path``'s format at ``fps``, atomically;
    returns the number of frames. ValueError for an unknown extension, or an ``.mp4`` when no
    ffmpeg encoder is installed (``mp4_encoder``)."""
    path = Path(path)
    fmt = video_format(path)
    if not fps > 0:
        raise ValueError(f"fps must be > 0, got {fps!r}")
    encoder = mp4_encoder() if fmt == "mp4" else None
    if fmt == "mp4" and encoder is None:
        raise ValueError(MP4_HELP)
    with _atomic_path(path) as tmp:
        if fmt == "gif":
            return _write_gif(tmp, frames, fps)
        return _write_mp4(tmp, frames, fps, encoder)


MP4_HELP = (
    "writing .mp4 needs an ffmpeg encoder: pip install imageio-ffmpeg (the video extra), or "
    "put ffmpeg on PATH; or write a .gif (Pillow, installed)"
)
