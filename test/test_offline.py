"""The offline reproduction of the letter's scenario (60 s, three controllers)."""

import pytest

from conftest import REPO
from ll_control.core.controllers import CONTROLLERS
from ll_experiment.loop import run_offline
from ll_experiment.metrics import lateral_line_metrics, position_metrics
from ll_experiment.scenario import Scenario
from ll_experiment.summary import LETTER, summarize, table, within_factor

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def records():
    return {c: run_offline(c, Scenario()) for c in CONTROLLERS}


def pinned_table() -> str:
    """The table of docs/reproduction.md (the one `scripts/reproduce` printed when it was written)."""
    lines = (REPO / "docs" / "reproduction.md").read_text().splitlines()
    start = lines.index("| quantity | letter | ours | ours / letter |")
    end = next(i for i in range(start, len(lines)) if not lines[i].startswith("|"))
    return "\n".join(lines[start:end])


def test_the_reproduction_table_is_pinned_to_the_printed_digit(records):
    """The letter's table, as printed, equals the one in docs/reproduction.md character for
    character: a change to any printed digit fails here until it is made on purpose (then the
    table in the docs is rewritten from `scripts/reproduce`'s table.md, in the same commit)."""
    ours = table(summarize(records))
    assert ours == pinned_table(), "the letter's table changed; it now reads:\n" + ours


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
    ):
        assert ok[key], key
    # The relative lateral-line error is the one figure outside 2x (1.8 % against 5.2 %): our peak
    # force is larger and our sensors quieter; docs/reproduction.md and the study say why.
    rel = summarize(records)["lateral_line"]["max_rel_error"]
    assert 0.01 < rel < LETTER["lateral_line"]["max_rel_error"]


def test_lateral_line_error_is_the_fits_own_error_plus_the_sensors_noise(records):
    """The lateral line's error on the letter's run, bounded from both sides by what it is made of:
    at least the fit's own error (the same run with perfect sensors: the sensors cannot make the
    fit better than that), at most that plus six standard deviations of the sensor part (the
    published covariance, noise and residual bias). Sway force and yaw moment both: the yaw moment
    against the truth too. A 1 % better figure passes; a 4x worse one, or a yaw moment of the
    wrong sign, fails."""
    import numpy as np

    from ll_fusion.core.fusion import LateralLineFusion

    noisy = records["rise_ll"]
    sc = Scenario()
    perfect = run_offline("rise_ll", sc.with_(sensor_overrides={"noise_std": 0.0, "bias_std": 0.0, "resolution": 0.0}))
    cov = LateralLineFusion(sc.vehicle(), model_error=False).estimate(noisy["readings"][0]).covariance
    for i, name in ((1, "sway force"), (5, "yaw moment")):
        err = np.abs(noisy["ll_wrench"][:, i] - noisy["true_wrench"][:, i]).max()
        own = np.abs(perfect["ll_wrench"][:, i] - perfect["true_wrench"][:, i]).max()
        sigma = float(np.sqrt(cov[i, i]))
        assert own <= err <= own + 6 * sigma, (name, own, err, sigma)
    # Sway: the error is small against the signal. Yaw: the gyre's peak yaw moment (0.08 N m) is
    # of the order of the sensors' sigma (0.018 N m), so no such claim there (docs/reproduction.md).
    assert lateral_line_metrics(noisy)["peak_force_N"] > 20 * lateral_line_metrics(noisy)["max_abs_error_N"]


def test_thrusters_never_exceed_10_N(records):
    for rec in records.values():
        assert abs(rec["thrust"]).max() <= 10.0 + 1e-9


def test_halving_the_time_step_changes_errors_by_less_than_one_percent(records):
    for c, rec in records.items():
        fine = position_metrics(run_offline(c, Scenario().with_(substeps=2)))
        base = position_metrics(rec)
        for k in ("mean_error_m", "rms_error_m"):
            assert fine[k] == pytest.approx(base[k], rel=0.01), (c, k)


def test_same_seed_same_run():
    a = run_offline("rise_ll", Scenario(duration=3.0))
    b = run_offline("rise_ll", Scenario(duration=3.0))
    assert (a["eta"] == b["eta"]).all() and (a["readings"] == b["readings"]).all()
    c = run_offline("rise_ll", Scenario(duration=3.0).with_(seed=2))
    assert (a["readings"] != c["readings"]).any()


def test_the_letters_table_in_the_gyre_read_from_a_grid_is_within_one_percent(records, tmp_path):
    """Issue 19: the double gyre written to a CF NetCDF grid (h = 5 cm, 0.1 s; the finest of
    docs/flows.md's sequence in space) and read back as `gridded` (outside:=error: the hull never
    leaves it) gives every figure of the letter's table within 1 % of the analytic run. The signed
    mean x errors are left out: near-zero signed means (0.02 cm for rise_ll), whose relative
    change says nothing (1.3 % of 0.02 cm here)."""
    import numpy as np

    from ll_sim.core.flow import DoubleGyre
    from ll_sim.flow_files import write_netcdf

    path = write_netcdf(
        DoubleGyre(),
        tmp_path / "gyre.nc",
        np.arange(-1.6, 1.6 + 1e-9, 0.05),
        np.arange(-0.9, 0.9 + 1e-9, 0.05),
        np.arange(0.0, 60.0 + 1e-9, 0.1),
    )
    sc = Scenario(flow="gridded", flow_params={"file": str(path)})
    gridded = {c: run_offline(c, sc) for c in CONTROLLERS}
    for c in CONTROLLERS:
        a, g = position_metrics(records[c]), position_metrics(gridded[c])
        for k in ("mean_error_m", "rms_error_m", "max_error_m"):
            assert g[k] == pytest.approx(a[k], rel=0.01), (c, k, a[k], g[k])
    a, g = lateral_line_metrics(records["rise_ll"]), lateral_line_metrics(gridded["rise_ll"])
    for k in ("max_abs_error_N", "max_rel_error", "peak_force_N"):
        assert g[k] == pytest.approx(a[k], rel=0.01), (k, a[k], g[k])
    rms = {c: position_metrics(r)["rms_error_m"] for c, r in gridded.items()}
    assert rms["rise_ll"] < rms["rise_baseline"] < rms["pd_ll"], rms
