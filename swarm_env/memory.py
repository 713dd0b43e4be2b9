"""Memory checks made before any work: an estimate of what a run holds against what is free.

Each experiment estimates the bytes it would hold at its peak from its sizes alone (its module
says how: ``baselines.study.study_memory``, ``baselines.two_agent.two_agent_memory``,
``baselines.bellman.bellman_memory``) and calls ``check_fits``, which raises a ``ValueError``
naming both figures when the estimate exceeds the memory available now. The estimates are meant
to be of the right size (within a factor of about two), not exact: they decide between "runs"
and "cannot run here", not how close to the limit a run may go.
"""

from __future__ import annotations

import os

__all__ = ["available_bytes", "check_fits", "format_bytes"]


def available_bytes() -> int:
    """Bytes a new allocation can get now: ``MemAvailable`` on Linux, else free physical pages.

    Where neither can be read, a very large number (the check then never refuses).
    """
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 1 << 62


def format_bytes(nbytes: float) -> str:
    """``1536`` -> ``'1.5 KiB'``; three significant digits, binary units up to EiB."""
    try:
        value = float(nbytes)
    except OverflowError:  # an int past float's range (sizes like 10**400)
        return "more than 1e308 EiB"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(value) < 1024:
            return f"{value:.3g} {unit}"
        value /= 1024
    return f"{value:.3g} EiB"


def check_fits(needed: float, what: str, available: int | None = None) -> None:
    """Raise ValueError if ``needed`` bytes exceed the memory available (``available_bytes``).

    ``what`` names the request in the message, e.g. ``"two-agent with --rounds 1000000000"``.
    """
    free = available_bytes() if available is None else int(available)
    if needed > free:
        raise ValueError(
            f"{what} would need about {format_bytes(needed)} of memory, but only "
            f"{format_bytes(free)} is available; reduce the sizes"
        )
