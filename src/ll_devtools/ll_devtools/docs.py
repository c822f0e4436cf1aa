"""The README's parameter tables from the nodes' own declarations.

python -m ll_devtools.docs                 print them
python -m ll_devtools.docs --write FILE    replace each table in FILE (a line "`pkg node`", then the table)
"""

from __future__ import annotations

import importlib
import re
import sys
from pathlib import Path

NODES = [
    ("ll_sim", "sim_node"),
    ("ll_fusion", "fusion_node"),
    ("ll_control", "controller_node"),
    ("ll_recording", "recorder"),
    ("ll_recording", "replay"),
    ("ll_sensors", "module_driver"),
]


def param_table(pkg: str, node: str) -> str:
    mod = importlib.import_module(f"{pkg}.nodes.{node}")
    rows = [f"`{pkg} {node}`", "", "| parameter | default | meaning |", "|---|---|---|"]
    for p in mod.PARAMS:
        c = p.constraint()
        default = p.default if not isinstance(p.default, str) else (f"'{p.default}'" if p.default else "''")
        rows.append(f"| `{p.name}` | `{default}` | {p.description}{f' ({c})' if c else ''} |")
    return "\n".join(rows)


def rewrite(text: str) -> str:
    """Each "`<pkg> <node>`" heading line and the table under it, replaced by the current table."""
    tables = {node: param_table(pkg, node) for pkg, node in NODES}
    out, lines, i = [], text.split("\n"), 0
    while i < len(lines):
        m = re.fullmatch(r"`ll_\w+ (\w+)`", lines[i])
        if m and m.group(1) in tables:
            out.append(tables[m.group(1)])
            i += 1
            while i < len(lines) and (
                lines[i] == "" and i + 1 < len(lines) and lines[i + 1].startswith("|") or lines[i].startswith("|")
            ):
                i += 1
            continue
        out.append(lines[i])
        i += 1
    return "\n".join(out)


if __name__ == "__main__":
    if sys.argv[1:2] == ["--write"]:
        path = Path(sys.argv[2])
        path.write_text(rewrite(path.read_text()))
    else:
        print("\n\n".join(param_table(*n) for n in NODES))
