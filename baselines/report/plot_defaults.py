"""Figures drawn on matplotlib's own defaults, whatever rc file the working folder holds.

matplotlib reads a ``matplotlibrc`` from the current folder (before ``$MATPLOTLIBRC`` and the
user's config folder) when it is imported, so a file planted where a command runs would choose
the figures' colours, fonts, ``savefig.*`` settings, ``text.usetex`` (which runs LaTeX) and the
programs of its animation writers (``animation.ffmpeg_path``). Every figure of the commands is
drawn and saved inside ``matplotlib_defaults()``: ``rcParams`` set to matplotlib's built-in
defaults (``rcParamsDefault``, the file shipped inside matplotlib, not any file found at import),
the backend left as set (the figure modules use Agg), and the previous values restored after.
Videos (``baselines.experiments.video``) use no matplotlib at all: their encoder is chosen in
``baselines.experiments.video.mp4_encoder``.
"""

from __future__ import annotations

import contextlib
import warnings

__all__ = ["matplotlib_defaults"]

_KEEP = ("backend", "backend_fallback", "interactive")
"""Keys not reset: the backend the figure modules chose (Agg) and whether pyplot is interactive."""


def _defaults() -> dict:
    import matplotlib

    with warnings.catch_warnings():  # deprecated keys, if any, were reported when matplotlib loaded
        warnings.simplefilter("ignore")
        return {k: v for k, v in dict.items(matplotlib.rcParamsDefault) if k not in _KEEP}


@contextlib.contextmanager
def matplotlib_defaults():
    """A block (or, as ``@matplotlib_defaults()``, a function) run on matplotlib's built-in
    ``rcParams``; those in force before are restored after it."""
    import matplotlib

    with matplotlib.rc_context(_defaults()):
        yield
