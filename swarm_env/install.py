"""How this package was installed, for the hints of errors that need an extra.

``extra_hint("train")`` is the command that adds the ``train`` extra to this install: the wheel
form ``pip install "swarm-env[train]"``, and for an editable checkout (``pip install -e .``, read
from the ``direct_url.json`` that pip records) the checkout's ``pip install -c constraints.txt
-e ".[train]"`` after it.
"""

from __future__ import annotations

import json
from importlib import metadata

__all__ = ["editable", "extra_hint"]

DISTRIBUTION = "swarm-env"


def editable() -> bool:
    """Whether swarm-env is installed editable from a checkout (pip's ``direct_url.json``)."""
    # Every distribution of the name: run from a checkout, its swarm_env.egg-info (on the path
    # as the current folder) comes before the installed record, which holds direct_url.json.
    for dist in metadata.distributions(name=DISTRIBUTION):
        try:
            info = json.loads(dist.read_text("direct_url.json") or "{}")
        except (ValueError, OSError):
            continue
        if isinstance(info, dict) and (info.get("dir_info") or {}).get("editable") is True:
            return True
    return False


def extra_hint(extras: str) -> str:
    """The install command of ``extras`` (``"train"`` or ``"train,rllib"``) for this install."""
    hint = f'pip install "swarm-env[{extras}]"'
    if editable():
        hint += f' (in this checkout: pip install -c constraints.txt -e ".[{extras}]")'
    return hint
