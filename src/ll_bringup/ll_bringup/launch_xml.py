"""Read a ROS 2 launch XML file (the subset our graphs use) into the nodes it starts, without ROS.

Supported, with the meaning `ros2 launch` gives them: <launch>, <arg name default description>,
<group> (scopes arguments' effects and namespaces), <push-ros-namespace namespace>,
<node pkg exec name namespace on_exit ros_args if unless> with <param name value [value-sep]>,
<param from>, <remap from to> and <env name value>; substitutions $(var NAME), $(find-pkg-share PKG),
$(env NAME [DEFAULT]) and $(eval EXPR). Anything else is refused with its line, so a file that runs
here runs unchanged under `ros2 launch`. Pure: the standard library, PyYAML and ll_description."""

from __future__ import annotations

import math
import os
import shlex
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ll_description.core.share import package_share


class LaunchError(ValueError):
    """The launch file is outside the supported subset, or an argument is missing or invalid."""


@dataclass
class NodeSpec:
    pkg: str
    exec: str
    name: str
    namespace: str = "/"
    params: list = field(default_factory=list)  # in order: Path (a params file) or dict (name -> value)
    remaps: list = field(default_factory=list)  # (from, to)
    on_exit: str = ""  # 'shutdown': the launch ends when this node exits
    named: bool = True  # a name was given: `-r __node:=name` (without one, a process of several nodes keeps theirs)
    extra_ros_args: list = field(default_factory=list)  # the ros_args attribute, split as a shell would
    env: dict = field(default_factory=dict)  # <env name value/>: added to the process's environment

    @property
    def param_names(self) -> list[str]:
        return [k for p in self.params if isinstance(p, dict) for k in p]

    def ros_args(self) -> list[str]:
        """The command-line arguments `ros2 launch` gives the executable (inline params as -p)."""
        out = (
            ["--ros-args"] + (["-r", f"__node:={self.name}"] if self.named else []) + ["-r", f"__ns:={self.namespace}"]
        )
        for p in self.params:
            if isinstance(p, dict):
                for k, v in p.items():
                    out += [
                        "-p",
                        f"{k}:={yaml.safe_dump(v, default_flow_style=True).strip().removesuffix('...').strip()}",
                    ]
            else:
                out += ["--params-file", str(p)]
        for a, b in self.remaps:
            out += ["-r", f"{a}:={b}"]
        return out + list(self.extra_ros_args)


@dataclass
class LaunchDescription:
    path: Path
    args: dict[str, dict]  # name -> {default, description}
    nodes: list[NodeSpec]
    used_vars: set[str]  # every $(var NAME) the file uses
    files: list[Path]  # every file a <param from> names


_ALLOWED = {
    "launch": set(),
    "arg": {"name", "default", "description"},
    "group": {"scoped", "if", "unless"},
    "push-ros-namespace": {"namespace"},
    "remap": {"from", "to"},
    "node": {"pkg", "exec", "name", "namespace", "on_exit", "ros_args", "if", "unless", "output"},
    "param": {"name", "value", "value-sep", "from"},
    "env": {"name", "value"},
}


class _Context:
    def __init__(self, values: dict[str, str]) -> None:
        self.values = values
        self.used: set[str] = set()

    def var(self, name: str) -> str:
        self.used.add(name)
        if name not in self.values:
            raise LaunchError(f"argument '{name}' is used but not declared or given")
        return self.values[name]


def _parse(text: str, i: int, ctx: _Context, stop: str) -> tuple[str, int]:
    """Substitute text from i up to (not including) a character in `stop` at nesting level 0."""
    out = []
    while i < len(text) and text[i] not in stop:
        if text.startswith("$(", i):
            value, i = _substitution(text, i + 2, ctx)
            out.append(value)
        else:
            out.append(text[i])
            i += 1
    return "".join(out), i


def _substitution(text: str, i: int, ctx: _Context) -> tuple[str, int]:
    j = i
    while j < len(text) and text[j] not in " \t)":
        j += 1
    name, i = text[i:j], j
    args = []
    while True:
        while i < len(text) and text[i] in " \t":
            i += 1
        if i >= len(text):
            raise LaunchError(f"unterminated substitution $({name} in '{text}'")
        if text[i] == ")":
            i += 1
            break
        if text[i] == "'":
            buf, i = [], i + 1
            while i < len(text) and text[i] != "'":
                if text.startswith("\\'", i):
                    buf.append("'")
                    i += 2
                elif text.startswith("$(", i):
                    value, i = _substitution(text, i + 2, ctx)
                    buf.append(value)
                else:
                    buf.append(text[i])
                    i += 1
            if i >= len(text):
                raise LaunchError(f"unterminated quote in '{text}'")
            args.append("".join(buf))
            i += 1
        else:
            value, i = _parse(text, i, ctx, " \t)")
            args.append(value)
    if name == "var" and len(args) == 1:
        return ctx.var(args[0]), i
    if name == "find-pkg-share" and len(args) == 1:
        return str(package_share(args[0])), i
    if name == "env" and len(args) in (1, 2):
        value = os.environ.get(args[0], args[1] if len(args) == 2 else None)
        if value is None:
            raise LaunchError(f"environment variable '{args[0]}' is not set")
        return value, i
    if name == "eval" and len(args) == 1:
        try:
            return str(eval(args[0], {"__builtins__": {}, "math": math}, {})), i
        except Exception as exc:
            raise LaunchError(f"$(eval {args[0]!r}): {exc}") from None
    raise LaunchError(f"substitution $({name} {' '.join(args)}) is not in the supported subset")


def _condition(el: ET.Element, ctx: _Context) -> bool:
    for attr, want in (("if", True), ("unless", False)):
        if attr in el.attrib:
            value = _parse(el.attrib[attr], 0, ctx, "")[0].strip().lower()
            if value not in ("true", "1", "false", "0"):
                raise LaunchError(f"<{el.tag} {attr}=...> must give true/false/1/0, got '{value}'")
            if (value in ("true", "1")) != want:
                return False
    return True


def _typed(value: str) -> Any:
    try:
        v = yaml.safe_load(value)
    except yaml.YAMLError:
        return value
    return "" if v is None else v if isinstance(v, (bool, int, float, str)) else value


def _join(ns: str, sub: str) -> str:
    if sub.startswith("/"):
        return "/" + sub.strip("/")
    parts = [p for p in (ns.strip("/"), sub.strip("/")) if p]
    return "/" + "/".join(parts)


def load_launch(path: str | Path, arguments: dict[str, str] | None = None) -> LaunchDescription:
    """The nodes that `ros2 launch PATH name:=value ...` starts."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise LaunchError(f"{path}: cannot read launch XML: {exc}") from None
    if root.tag != "launch":
        raise LaunchError(f"{path}: the root element must be <launch>, not <{root.tag}>")
    given = dict(arguments or {})
    ctx = _Context({})
    declared: dict[str, dict] = {}
    nodes: list[NodeSpec] = []
    files: list[Path] = []

    def check(el: ET.Element) -> None:
        if el.tag not in _ALLOWED:
            raise LaunchError(f"{path}: <{el.tag}> is not in the supported launch XML subset")
        extra = set(el.attrib) - _ALLOWED[el.tag]
        if extra:
            raise LaunchError(f"{path}: <{el.tag}> has unsupported attribute(s) {sorted(extra)}")

    def walk(parent: ET.Element, ns: str) -> None:
        for el in parent:
            check(el)
            if el.tag == "arg":
                name = el.attrib["name"]
                declared[name] = {"default": el.attrib.get("default"), "description": el.attrib.get("description", "")}
                if name in given:
                    ctx.values[name] = given[name]
                elif "default" in el.attrib:
                    ctx.values[name] = _parse(el.attrib["default"], 0, ctx, "")[0]
                else:
                    raise LaunchError(f"{path}: argument '{name}' has no default: give {name}:=VALUE")
            elif el.tag == "push-ros-namespace":
                ns = _join(ns, _parse(el.attrib.get("namespace", ""), 0, ctx, "")[0])
            elif el.tag == "group":
                if _condition(el, ctx):
                    walk(el, ns)
            elif el.tag == "node":
                if not _condition(el, ctx):
                    continue

                def sub(attr: str, el: ET.Element = el) -> str:
                    return _parse(el.attrib[attr], 0, ctx, "")[0]

                node = NodeSpec(
                    sub("pkg"),
                    sub("exec"),
                    sub("name") if "name" in el.attrib else sub("exec"),
                    _join(ns, sub("namespace")) if "namespace" in el.attrib else ns,
                    on_exit=sub("on_exit") if "on_exit" in el.attrib else "",
                    named="name" in el.attrib,
                    extra_ros_args=shlex.split(sub("ros_args")) if "ros_args" in el.attrib else [],
                )
                for child in el:
                    check(child)
                    if child.tag == "param" and "from" in child.attrib:
                        f = Path(_parse(child.attrib["from"], 0, ctx, "")[0])
                        files.append(f)
                        node.params.append(f)
                    elif child.tag == "param":
                        raw = _parse(child.attrib["value"], 0, ctx, "")[0]
                        sep = child.attrib.get("value-sep")
                        value = [_typed(v) for v in raw.split(sep)] if sep else _typed(raw)
                        if node.params and isinstance(node.params[-1], dict):
                            node.params[-1][child.attrib["name"]] = value
                        else:
                            node.params.append({child.attrib["name"]: value})
                    elif child.tag == "env":
                        node.env[child.attrib["name"]] = _parse(child.attrib["value"], 0, ctx, "")[0]
                    elif child.tag == "remap":
                        node.remaps.append(
                            (_parse(child.attrib["from"], 0, ctx, "")[0], _parse(child.attrib["to"], 0, ctx, "")[0])
                        )
                    else:
                        raise LaunchError(f"{path}: <{child.tag}> inside <node> is not supported")
                nodes.append(node)
            else:
                raise LaunchError(f"{path}: <{el.tag}> is not allowed here")

    walk(root, "/")
    unknown = sorted(set(given) - set(declared))
    if unknown:
        raise LaunchError(f"{path}: unknown launch argument(s) {unknown}; it declares {sorted(declared)}")
    return LaunchDescription(path, declared, nodes, set(ctx.used), files)
