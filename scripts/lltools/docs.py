"""Print the README's parameter tables from the nodes' own declarations (python -m lltools.docs)."""

from __future__ import annotations

import importlib

NODES = [
    ("ll_sim", "sim_node"),
    ("ll_fusion", "fusion_node"),
    ("ll_control", "controller_node"),
    ("ll_recording", "recorder"),
]


def param_table(pkg: str, node: str) -> str:
    mod = importlib.import_module(f"{pkg}.nodes.{node}")
    rows = [f"`{pkg} {node}`", "", "| parameter | default | meaning |", "|---|---|---|"]
    for p in mod.PARAMS:
        c = p.constraint()
        default = p.default if not isinstance(p.default, str) else (f"'{p.default}'" if p.default else "''")
        rows.append(f"| `{p.name}` | `{default}` | {p.description}{f' ({c})' if c else ''} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print("\n\n".join(param_table(*n) for n in NODES))
