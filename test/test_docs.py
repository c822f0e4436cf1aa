"""The docs follow the code: every generated part (each package README's parameter tables, the topic
table, the letter's run configuration) is what the code declares today, every link resolves, and
the README stays the front door."""

import re

from conftest import REPO
from ll_devtools import docs


def test_every_generated_part_is_current_and_placed():
    assert docs.stale() == {}, "stale: python -m ll_devtools.docs --write"
    assert set(docs.blocks()) <= docs.placed()


def test_a_stale_table_is_found():
    gen = docs.blocks()
    text = "x\n<!-- generated: topics -->\nold\n<!-- end generated -->\n"
    assert docs.rewrite(text, gen) == f"x\n<!-- generated: topics -->\n{gen['topics']}\n<!-- end generated -->\n"
    assert docs.rewrite(docs.rewrite(text, gen), gen) == docs.rewrite(text, gen)


def test_the_letters_run_configuration_is_the_default_scenarios():
    import yaml

    from ll_experiment.scenario import Scenario, run_configuration

    cfg = yaml.safe_load((REPO / docs.LETTER).read_text())
    assert {k: v["ros__parameters"] for k, v in cfg.items()} == {
        f"/**/{node}": params for node, params in run_configuration(Scenario(), "rise_ll").items()
    }


def test_readme_names_the_two_commands_and_ci_calls_the_test_command():
    readme = (REPO / "README.md").read_text()
    assert "scripts/reproduce --out results" in readme and "scripts/test" in readme
    assert "scripts/test" in (REPO / ".ci" / "run").read_text()
    assert len(readme.splitlines()) <= 250


def test_every_relative_link_of_the_docs_resolves():
    broken = []
    for path in docs.documents():
        for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", path.read_text()):
            if not (path.parent / target).exists():
                broken.append(f"{path.relative_to(REPO)}: {target}")
    assert not broken, broken
