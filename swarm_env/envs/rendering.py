"""Drawing a swarm: an ``H x W x 3`` uint8 frame in plain numpy, and a pygame window for it.

The frame needs only numpy (``rgb_array`` works without pygame); the ``human`` window blits the
same frame with pygame, imported only when a window is opened. 3-D swarms are drawn projected
onto their x-y plane. The view follows the swarm: it is centred on the centroid and scaled so that
every agent and its certified disk fit.

What is drawn:

- visibility edges, coloured by length over ``V`` from pale blue (short) to orange (close to V);
- boundary edges (length at least ``band.boundary_range(V)``) thick and black;
- the certified disks (optional), as grey circles of radius ``r_i``;
- agents as dots: blue when free, red with a black ring when locked (radius 0);
- a scale bar of length ``V`` in the lower left corner.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from swarm_env.sim.backend import choose_backend
from swarm_env.sim.band import DEFAULT_BAND, ToleranceBand
from swarm_env.sim.core import as_positions, validate_visibility

if TYPE_CHECKING:
    import pygame

__all__ = ["SwarmWindow", "draw_swarm"]

_BACKGROUND = np.array([255, 255, 255], dtype=np.uint8)
_SHORT = np.array([170, 200, 240.0])
_LONG = np.array([245, 140, 30.0])
_BOUNDARY = np.array([0, 0, 0], dtype=np.uint8)
_DISK = np.array([190, 190, 190], dtype=np.uint8)
_FREE = np.array([40, 80, 200], dtype=np.uint8)
_LOCKED = np.array([220, 30, 30], dtype=np.uint8)


def _segments(frame: np.ndarray, p0: np.ndarray, p1: np.ndarray, colors, width: int) -> None:
    """Draw the segments ``p0[k] -> p1[k]`` (pixel coordinates (x, y)) of ``width`` pixels."""
    if len(p0) == 0:
        return
    h, w = frame.shape[:2]
    steps = np.ceil(np.abs(p1 - p0).max(axis=1)).astype(np.intp) + 1
    seg = np.repeat(np.arange(len(p0)), steps)
    start = np.cumsum(steps) - steps
    t = (np.arange(steps.sum()) - start[seg]) / np.maximum(steps[seg] - 1, 1)
    pts = p0[seg] + t[:, None] * (p1 - p0)[seg]
    colors = np.broadcast_to(colors, (len(p0), 3))[seg]
    lo = -(width // 2)
    for dx in range(lo, lo + width):
        for dy in range(lo, lo + width):
            x = np.rint(pts[:, 0]).astype(np.intp) + dx
            y = np.rint(pts[:, 1]).astype(np.intp) + dy
            ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
            frame[y[ok], x[ok]] = colors[ok]


def _disk(frame: np.ndarray, center, radius: float, color, ring: float = 0.0) -> None:
    """Fill a disk (or, with ``ring > 0``, a ring of that width) at pixel ``center`` (x, y)."""
    h, w = frame.shape[:2]
    x0, x1 = int(max(center[0] - radius - 1, 0)), int(min(center[0] + radius + 2, w))
    y0, y1 = int(max(center[1] - radius - 1, 0)), int(min(center[1] + radius + 2, h))
    if x0 >= x1 or y0 >= y1:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    dist = np.hypot(xx - center[0], yy - center[1])
    mask = dist <= radius if ring <= 0 else np.abs(dist - radius) <= ring / 2
    frame[y0:y1, x0:x1][mask] = color


def draw_swarm(
    positions: np.ndarray,
    visibility: float,
    band: ToleranceBand = DEFAULT_BAND,
    size: int = 512,
    disks: bool = True,
) -> np.ndarray:
    """Draw one swarm, ``positions (n, dim)`` world units, as a ``(size, size, 3)`` uint8 frame."""
    n, dim = positions.shape
    # A large swarm as neighbour lists (memory linear in n), a small one as all pairs.
    vis = validate_visibility(visibility)
    view = choose_backend(n, dim, vis, band).view(as_positions(positions[None], visibility=vis))
    first, second, pair_ranges = view.edge_list(0)
    radius, farthest = view.radius[0], view.farthest[0]
    xy = positions[:, :2]
    centre = xy.mean(axis=0)
    half = np.abs(xy - centre).max() + 0.6 * visibility
    scale = (size / 2 - 8) / half
    # Screen y grows downwards: flip the world y axis.
    pix = np.column_stack(
        [size / 2 + (xy[:, 0] - centre[0]) * scale, size / 2 - (xy[:, 1] - centre[1]) * scale]
    )
    frame = np.empty((size, size, 3), dtype=np.uint8)
    frame[:] = _BACKGROUND
    if disks:
        for i in np.flatnonzero(radius > 0):
            _disk(frame, pix[i], radius[i] * scale, _DISK, ring=1.5)
    boundary = pair_ranges >= band.boundary_range(visibility)
    frac = (pair_ranges / visibility)[:, None]
    colors = np.rint(_SHORT + frac * (_LONG - _SHORT)).astype(np.uint8)
    width = max(1, size // 256)
    _segments(frame, pix[first[~boundary]], pix[second[~boundary]], colors[~boundary], width)
    _segments(frame, pix[first[boundary]], pix[second[boundary]], _BOUNDARY, 2 * width + 1)
    dot = max(3.0, size / 110)
    locked = farthest >= band.boundary_range(visibility)
    for k in range(len(pix)):
        if locked[k]:
            _disk(frame, pix[k], dot + 2, _BOUNDARY)
            _disk(frame, pix[k], dot, _LOCKED)
        else:
            _disk(frame, pix[k], dot, _FREE)
    bar = visibility * scale
    y = size - 12
    _segments(frame, np.array([[10.0, y]]), np.array([[10.0 + bar, y]]), _BOUNDARY, width)
    return frame


class SwarmWindow:
    """A pygame window that shows frames; pygame is imported when the first frame is shown."""

    def __init__(self, caption: str = "swarm-env", fps: int = 15):
        self.caption = caption
        self.fps = fps
        self._screen: pygame.Surface | None = None
        self._clock: pygame.time.Clock | None = None

    def show(self, frame: np.ndarray) -> None:
        import pygame

        if self._screen is None or self._clock is None:  # both None until the first frame
            pygame.init()
            pygame.display.set_caption(self.caption)
            self._screen = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
            self._clock = pygame.time.Clock()
        pygame.event.pump()
        surface = pygame.surfarray.make_surface(frame.swapaxes(0, 1))
        self._screen.blit(surface, (0, 0))
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            import pygame

            pygame.display.quit()
            pygame.quit()
            self._screen = None
            self._clock = None
