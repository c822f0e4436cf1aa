"""The README's parameter tables are the nodes' own declarations (python -m ll_devtools.docs)."""

from conftest import REPO
from ll_devtools.docs import NODES, param_table


def test_parameter_tables_are_current():
    readme = (REPO / "README.md").read_text()
    for pkg, node in NODES:
        assert param_table(pkg, node) in readme, f"README table of {pkg} {node} is stale: python -m ll_devtools.docs"


def test_readme_names_the_two_commands_and_ci_calls_the_test_command():
    readme = (REPO / "README.md").read_text()
    assert "scripts/reproduce --out results" in readme and "scripts/test" in readme
    assert "scripts/test" in (REPO / ".ci" / "run").read_text()
