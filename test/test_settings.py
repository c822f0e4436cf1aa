"""Settings written once (ll_description.core.settings): every setting of a run's core dataclasses
is a parameter of its node with the declared default, description and bounds, a key of the run
configuration, and a key of the offline scenario, and the node's value reaches the core."""

from __future__ import annotations

import dataclasses
import importlib
import math

import pytest

from ll_common.parameters import Param
from ll_control.core.controllers import ControllerSettings, PdGains, RiseGains
from ll_control.core.trajectory import TRAJECTORY, SineSway
from ll_description.core import settings
from ll_experiment.scenario import GROUPS, NODES, Scenario, run_configuration
from ll_fusion.core.fusion import FusionSettings
from ll_sim.core.simulator import AttitudeMotion, SimConfig

NODE_MODULES = {
    "sim_node": "ll_sim.nodes.sim_node",
    "fusion_node": "ll_fusion.nodes.fusion_node",
    "controller_node": "ll_control.nodes.controller_node",
}


def all_specs():
    for group, prefix in GROUPS.items():
        for spec in settings.specs(getattr(Scenario(), group), prefix):
            yield group, spec


def test_every_setting_is_a_parameter_of_its_node_as_declared():
    seen = 0
    for group, spec in all_specs():
        params = {p.name: p for p in importlib.import_module(NODE_MODULES[NODES[group]]).PARAMS}
        assert spec.name in params, f"{spec.name} is not a parameter of {NODES[group]}"
        p: Param = params[spec.name]
        assert (p.default, p.description, p.lo, p.hi, p.length) == (
            spec.default,
            spec.description,
            spec.setting.lo,
            spec.setting.hi,
            spec.setting.length,
        ), spec.name
        assert spec.setting.choices is None or tuple(p.choices) == spec.setting.choices
        seen += 1
    assert seen >= 20  # the sim's 9, the fusion's 1, the controller's 9 and the trajectory's 3


def test_every_setting_is_a_key_of_the_run_configuration_and_of_the_scenario():
    cfg = run_configuration(Scenario(), "pd")
    for group, spec in all_specs():
        assert spec.name in cfg[NODES[group]], spec.name
        if spec.name != "initial_state":  # the scenario's start gives it
            assert cfg[NODES[group]][spec.name] == spec.default, spec.name
    assert cfg["controller_node"]["controller"] == "pd" and cfg["sim_node"]["double_gyre"]["A"] == 0.1


def _other(spec):
    """A valid value other than the default."""
    d, st = spec.default, spec.setting
    if st.choices:
        return next(c for c in st.choices if c != d)
    if isinstance(d, bool):
        return not d
    if isinstance(d, list):
        return [x * 0.5 + 0.25 for x in d]
    if isinstance(d, int):
        return d + 1
    return d * 0.5 + 0.125 if st.hi is None or d * 0.5 + 0.125 <= st.hi else d * 0.5


@pytest.mark.parametrize("name", [s.name for _, s in all_specs() if s.name not in ("initial_state",)])
def test_a_setting_set_by_name_reaches_its_dataclass_and_back(name):
    group, spec = next((g, s) for g, s in all_specs() if s.name == name)
    value = _other(spec)
    sc = Scenario().with_(**{name: value})
    assert settings.flatten(getattr(sc, group), GROUPS[group])[name] == value
    assert run_configuration(sc, "rise_ll")[NODES[group]][name] == value
    # what a node does with its parameters: the dataclass built back from the flat values
    built = settings.build(type(getattr(sc, group)), {name: value}, GROUPS[group])
    assert settings.flatten(built, GROUPS[group])[name] == value


def test_the_shared_control_period_moves_both_and_a_mismatch_is_refused():
    sc = Scenario().with_(control_period=0.02)
    assert sc.sim.control_period == sc.controller.control_period == 0.02
    with pytest.raises(ValueError, match="control_period"):
        Scenario(controller=ControllerSettings(control_period=0.02))
    with pytest.raises(ValueError, match="unknown scenario key"):
        Scenario().with_(K_S=30.0)


def test_groups_flatten_with_their_prefix_and_rebuild_with_their_checks():
    flat = settings.flatten(ControllerSettings(rise=RiseGains(K_s=30.0), pd=PdGains(K_p=(1.0, 2.0, 3.0))))
    assert flat["K_s"] == 30.0 and flat["pd_kp"] == [1.0, 2.0, 3.0] and "pd_K_p" not in flat
    assert settings.build(ControllerSettings, flat) == ControllerSettings(
        rise=RiseGains(K_s=30.0), pd=PdGains(K_p=(1.0, 2.0, 3.0))
    )
    assert settings.flatten(SineSway(amplitude=0.5), TRAJECTORY)["trajectory_amplitude"] == 0.5
    assert settings.build(SimConfig, {"roll_amplitude": 0.2, "n_sections": 8}).attitude == AttitudeMotion(0.2)
    with pytest.raises(ValueError, match="roll_amplitude"):  # the nested dataclass's own check runs
        settings.build(SimConfig, {"roll_amplitude": 2.0})
    assert settings.build(FusionSettings, {"axial_fit": "cubic", "other": 1}).axial_fit == "cubic"


def test_a_setting_says_why_a_value_does_not_fit():
    (spec,) = [s for s in settings.specs(SimConfig) if s.name == "substeps"]
    assert settings.check(spec, 0) == "0 is below 1" and settings.check(spec, 3) is None
    (spec,) = [s for s in settings.specs(SimConfig) if s.name == "initial_state"]
    assert settings.check(spec, [0.0] * 5) == "expected 6 values, got 5"
    assert settings.check(spec, [math.nan] * 6) == "nan is not finite"
    (spec,) = settings.specs(FusionSettings)
    assert "not one of" in settings.check(spec, "septic")
    assert [f.name for f in dataclasses.fields(FusionSettings)] == ["axial_fit"]
