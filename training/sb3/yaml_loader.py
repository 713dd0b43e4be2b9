"""The YAML reader of train configs and ``--set`` values: ``ConfigLoader``, a ``yaml.SafeLoader``
(plain data only, nothing constructed or run) that reads ``3e-4`` as a float and refuses a mapping
that repeats a key, aliases (a config needs none; an alias bomb expands into copies when the
config is copied) and integers longer than any config key takes."""

from __future__ import annotations

import re

import yaml

from training.sb3.config import MAX_INT
from training.sb3.rules import ConfigError

__all__ = ["MAX_INT_CHARS", "ConfigLoader"]

MAX_INT_CHARS = 64
"""The longest integer a config may write (digits, or ``0x``/``0b`` and their digits): every key
takes at most ``MAX_INT``, 19 digits (64 in binary); a longer one is refused as it is read."""

_FLOAT = re.compile(
    r"^[-+]?(?:[0-9][0-9_]*\.[0-9_]*(?:[eE][-+]?[0-9]+)?|\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?"
    r"|[0-9][0-9_]*[eE][-+]?[0-9]+)$"
)
"""A float as YAML 1.2 and a person read it: ``3e-4``, ``4.8e2``, ``1E6`` as well as YAML 1.1's
``3.0e-4`` (which alone PyYAML's resolver takes for a number; ``3e-4`` would be a string)."""


class ConfigLoader(yaml.SafeLoader):
    """``yaml.load(text, Loader=ConfigLoader)``: plain data, under the rules above; a broken rule
    is a ``ConfigError`` naming its line."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise ConfigError(f"line {mark.line + 1}: YAML aliases (*name) are not accepted")
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        self.flatten_mapping(node)
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                repeated = key in seen
                seen.add(key)
            except TypeError:  # an unhashable key: the constructor's own error follows
                break
            if repeated:
                line = key_node.start_mark.line + 1
                raise ConfigError(f"line {line}: key {key!r} appears twice in one mapping")
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node):
        # Python turns no text of over 4300 digits into an int (a ValueError of its own, a
        # traceback); a config key takes at most 2**63 - 1, 19 digits. A longer integer is
        # refused here, before it is converted (and it is never echoed whole).
        text = str(node.value).replace("_", "").lstrip("+-")
        if len(text) > MAX_INT_CHARS:
            line = node.start_mark.line + 1
            size = f"{len(text)} {'digits' if text.isdigit() else 'characters'}"
            raise ConfigError(
                f"line {line}: an integer of {size}; no config key takes one beyond "
                f"{MAX_INT:,} ({len(str(MAX_INT))} digits)"
            )
        return super().construct_yaml_int(node)


ConfigLoader.add_constructor("tag:yaml.org,2002:int", ConfigLoader.construct_yaml_int)
ConfigLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))
ConfigLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, ConfigLoader.construct_mapping
)
