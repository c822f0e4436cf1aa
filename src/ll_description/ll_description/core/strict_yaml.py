"""YAML as our configuration files must be read: safe, and a key given twice in one mapping is an
error naming both lines (plain YAML keeps the last one silently). The vehicle description and the
run configurations are read through it."""

from __future__ import annotations

import yaml


class DuplicateKey(ValueError):
    """A key given twice in one mapping."""


class _StrictLoader(yaml.SafeLoader):
    """safe_load that refuses a key given twice in one mapping (YAML would keep the last one)."""


def _mapping_without_duplicates(loader: _StrictLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise DuplicateKey(
                f"duplicate key '{key}' at line {key_node.start_mark.line + 1} (first at line {seen[key]})"
            )
        seen[key] = key_node.start_mark.line + 1
    return loader.construct_mapping(node, deep=deep)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_without_duplicates)


def load_strict(text: str):
    """safe_load that refuses duplicate keys (DuplicateKey) and bad YAML (yaml.YAMLError)."""
    return yaml.load(text, Loader=_StrictLoader)
