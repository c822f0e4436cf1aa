"""A run configuration (a ROS parameters file: one section per node, `/**/<node>: ros__parameters:`)
checked before a node reads it: a key given twice (rcl keeps the last one silently) and a section
whose node name is a near miss of a node's (`/**/fusion_nod`: ignored by every node, so the node
would run on its defaults) are errors naming the file and the line. Pure: PyYAML only."""

from __future__ import annotations

import difflib
from pathlib import Path

import yaml

from ll_description.core.strict_yaml import DuplicateKey, load_strict

from .interfaces import NODE_NAMES


class RunConfigError(ValueError):
    """The parameters file cannot be taken; the message names the file and the problem."""


def check_params_file(path: str | Path, node: str) -> None:
    """Refuse the parameters file `path` for the node named `node` (RunConfigError)."""
    try:
        tree = load_strict(Path(path).read_text())
    except OSError as exc:
        raise RunConfigError(f"parameters file {path}: cannot read it ({exc.strerror})") from None
    except (DuplicateKey, yaml.YAMLError) as exc:
        raise RunConfigError(f"parameters file {path}: {str(exc).splitlines()[0]}") from None
    if not isinstance(tree, dict):
        raise RunConfigError(f"parameters file {path}: the top level must map node names to sections")
    known = sorted(set(NODE_NAMES) | {node})
    for key in tree:
        name = str(key).rstrip("/").rsplit("/", 1)[-1]
        if name in known or name in ("**", "*", ""):
            continue
        near = difflib.get_close_matches(name, known, n=1, cutoff=0.8)
        if near:
            raise RunConfigError(f"parameters file {path}: section '{key}' names no node (did you mean '{near[0]}'?)")


def params_files(args: list[str]) -> list[str]:
    """The --params-file arguments of a node's command line."""
    return [args[i + 1] for i, a in enumerate(args[:-1]) if a == "--params-file"]


def node_name(args: list[str], default: str) -> str:
    """The node's name on a command line (`-r __node:=name`), else its default."""
    names = [a.split(":=", 1)[1] for a in args if a.startswith("__node:=")]
    return names[-1] if names else default
