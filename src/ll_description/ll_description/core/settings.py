"""Settings written once: a core dataclass declares each of its settings as a field with its
default, meaning, unit and bounds (`setting`), and nests the settings of another dataclass as a
group (`group`). From that one declaration the nodes declare their ROS parameters (flat names:
the field's name, or the name it asks for, behind the group's prefix), the run configuration's
keys are the same names, the offline scenario sets them by name, and the docs' parameter tables
are printed. Pure: no ROS.

A setting's value is a number, a bool, a string or a list (a tuple in the dataclass)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Setting:
    """What a setting is, apart from its default: meaning, unit and bounds."""

    description: str
    unit: str = ""  # SI, as written in the docs ('s', 'm/s', 'rad'); '' for none
    lo: float | None = None  # inclusive bounds of a number (of each element of a list)
    hi: float | None = None
    choices: tuple[str, ...] | None = None
    length: int | None = None  # a list's exact length
    param: str | None = None  # the parameter's name, where it is not the field's

    def field(self, default: Any) -> Any:
        """The dataclass field of this setting with its default."""
        return dataclasses.field(default=default, metadata={"setting": self})


def setting(default: Any, description: str, unit: str = "", **kwargs) -> Any:
    """A dataclass field that is a setting (see Setting for the keywords)."""
    return Setting(description, unit, **kwargs).field(default)


def group(cls: type, prefix: str = "") -> Any:
    """A dataclass field holding another settings dataclass, its parameters named prefix + name."""
    return dataclasses.field(default_factory=cls, metadata={"group": prefix})


@dataclass(frozen=True)
class Spec:
    """One setting of a dataclass, flattened: its parameter name and where it sits."""

    name: str  # parameter name
    path: tuple[str, ...]  # attribute path from the dataclass
    default: Any
    setting: Setting

    @property
    def description(self) -> str:
        return self.setting.description + (f" [{self.setting.unit}]" if self.setting.unit else "")


def _plain(value: Any) -> Any:
    """A parameter's value: tuples and arrays as lists of plain numbers."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def specs(cls: type, prefix: str = "") -> list[Spec]:
    """Every setting of a dataclass (type or instance; groups flattened), in declaration order.
    An instance gives its own values as the defaults."""
    out: list[Spec] = []
    for f in dataclasses.fields(cls):
        if "group" in f.metadata:
            inner = getattr(cls, f.name) if not isinstance(cls, type) else f.default_factory
            for s in specs(inner, prefix + f.metadata["group"]):
                out.append(dataclasses.replace(s, path=(f.name, *s.path)))
        elif "setting" in f.metadata:
            st: Setting = f.metadata["setting"]
            default = getattr(cls, f.name) if not isinstance(cls, type) else f.default
            out.append(Spec(prefix + (st.param or f.name), (f.name,), _plain(default), st))
    return out


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """{parameter name: value} of a settings dataclass instance."""
    return {s.name: s.default for s in specs(obj, prefix)}


def names(cls: type, prefix: str = "") -> set[str]:
    return {s.name for s in specs(cls, prefix)}


def _coerce(value: Any, current: Any) -> Any:
    if isinstance(current, tuple) and isinstance(value, (list, tuple)):
        return tuple(value)
    if isinstance(current, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def with_values(obj: Any, values: dict[str, Any], prefix: str = "") -> Any:
    """A copy of a settings dataclass instance with the settings named in `values` (flat parameter
    names; others are left out) replaced; nested groups are rebuilt, so their checks run."""
    by_path: dict[tuple[str, ...], Any] = {}
    for s in specs(obj, prefix):
        if s.name in values:
            by_path[s.path] = values[s.name]
    return _replace(obj, by_path)


def _replace(obj: Any, by_path: dict[tuple[str, ...], Any]) -> Any:
    changes = {}
    for f in dataclasses.fields(obj):
        own = {p[1:]: v for p, v in by_path.items() if p[0] == f.name}
        if not own:
            continue
        current = getattr(obj, f.name)
        if () in own:
            changes[f.name] = _coerce(own[()], current)
        else:
            changes[f.name] = _replace(current, own)
    return dataclasses.replace(obj, **changes) if changes else obj


def build(cls: type, values: dict[str, Any], prefix: str = "") -> Any:
    """An instance of a settings dataclass from flat parameter values (missing ones: defaults)."""
    return with_values(cls(), values, prefix)


def value_problem(value: Any, lo=None, hi=None, choices=None, length=None) -> str | None:
    """Why a value does not fit these bounds (None when it does): the one check behind a
    setting's (`check`) and a node parameter's (ll_common.parameters.Param.check)."""
    if choices is not None and value not in choices:
        return f"'{value}' is not one of {', '.join(choices)}"
    values = list(value) if isinstance(value, (list, tuple)) or hasattr(value, "tolist") else [value]
    if length is not None and len(values) != length:
        return f"expected {length} values, got {len(values)}"
    for v in values:
        if isinstance(v, float) and not math.isfinite(v):
            return f"{v} is not finite"
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            if lo is not None and v < lo:
                return f"{v} is below {lo}"
            if hi is not None and v > hi:
                return f"{v} is above {hi}"
    return None


def check(spec: Spec, value: Any) -> str | None:
    """Why a value does not fit its setting (None when it does)."""
    st = spec.setting
    return value_problem(value, st.lo, st.hi, st.choices, st.length)


def problems(obj: Any, prefix: str = "") -> list[str]:
    """'name: why' for each setting of a dataclass instance (groups included) whose value does not
    fit its declaration; [] when all do."""
    out = []
    for s in specs(obj, prefix):
        if (why := check(s, s.default)) is not None:
            path = ".".join(s.path)
            out.append(f"{s.name}{f' ({path})' if path != s.name else ''}: {why}")
    return out


# A setting two nodes share (the sim's step and the controller's discrete law): declared once here,
# carried by both dataclasses.
CONTROL_PERIOD = Setting("one control period: one sim step, one step of the discrete law", "s", lo=1e-4, hi=1.0)
