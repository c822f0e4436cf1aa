"""The offline reproduction of the letter's scenario (60 s, three controllers)."""

import pytest

from lltools.experiment import Scenario, lateral_line_metrics, position_metrics, run_offline
from lltools.report import LETTER, summarize, within_factor

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def records():
    return {c: run_offline(c, Scenario()) for c in ("rise_ll", "rise_baseline", "pd_ll")}


def test_letter_order_holds(records):
    rms = {c: position_metrics(r)["rms_error_m"] for c, r in records.items()}
    assert rms["rise_ll"] < rms["rise_baseline"] < rms["pd_ll"], rms
    mean = {c: position_metrics(r)["mean_error_m"] for c, r in records.items()}
    assert mean["rise_ll"] < mean["rise_baseline"] < mean["pd_ll"], mean


def test_position_errors_within_a_factor_of_two_of_the_letter(records):
    ok = within_factor(summarize(records))
    for key in (
        "rise_ll.rms_error_m",
        "rise_baseline.rms_error_m",
        "pd_ll.rms_error_m",
        "rise_ll.mean_error_m",
        "rise_baseline.mean_error_m",
        "pd_ll.mean_error_m",
        "lateral_line.max_abs_error_N",
    ):
        assert ok[key], key
    # The relative lateral-line error is the one figure outside 2x (1.8 % against 5.2 %): our peak
    # force is larger and our sensors quieter; README, "Reproduction", and the study say why.
    rel = summarize(records)["lateral_line"]["max_rel_error"]
    assert 0.01 < rel < LETTER["lateral_line"]["max_rel_error"]


def test_lateral_line_tracks_the_true_sway_force(records):
    ll = lateral_line_metrics(records["rise_ll"])
    assert ll["peak_force_N"] > 10.0 and ll["max_abs_error_N"] < 0.05 * ll["peak_force_N"]


def test_thrusters_never_exceed_10_N(records):
    for rec in records.values():
        assert abs(rec["thrust"]).max() <= 10.0 + 1e-9


def test_halving_the_time_step_changes_errors_by_less_than_one_percent(records):
    for c, rec in records.items():
        fine = position_metrics(run_offline(c, Scenario(substeps=2)))
        base = position_metrics(rec)
        for k in ("mean_error_m", "rms_error_m"):
            assert fine[k] == pytest.approx(base[k], rel=0.01), (c, k)


def test_same_seed_same_run():
    a = run_offline("rise_ll", Scenario(duration=3.0))
    b = run_offline("rise_ll", Scenario(duration=3.0))
    assert (a["eta"] == b["eta"]).all() and (a["readings"] == b["readings"]).all()
    c = run_offline("rise_ll", Scenario(duration=3.0, seed=2))
    assert (a["readings"] != c["readings"]).any()
