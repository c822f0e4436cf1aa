"""scripts/study (issue 10): study.json's figures from its own draws, a local Dask cluster of two
workers equal to the in-process run bit for bit, and Ctrl-C keeping every finished batch."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO, source_env
from ll_control.core.controllers import CONTROLLERS
from ll_study.monte_carlo import ORDER, RANGES, SWEEPS, run_study


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    res = run_study(
        6, out, seed=5, sweeps=["flow_amplitude", "dead_modules"], sweep_draws=2, batch=4, duration=2.0, progress=False
    )
    return out, res.data


def test_study_json_holds_the_percentiles_of_its_own_draws(small):
    out, d = small
    assert json.loads((out / "study.json").read_text()) == d
    assert d["complete"] and d["runs_finished"] == d["runs_planned"] == 4 * (6 + 2 * (6 + 7))
    assert set(d["controllers"]) == set(CONTROLLERS)
    for v in d["controllers"].values():
        for metric in ("rms_error_m", "mean_error_m"):
            x = np.array(v["per_draw"][metric])
            assert x.shape == (6,) and np.all(x > 0)
            p5, med, p95 = np.percentile(x, [5, 50, 95])
            assert v[metric] == {"median": med, "p5": p5, "p95": p95, "n": 6}
    e = {c: np.array(d["controllers"][c]["per_draw"]["rms_error_m"]) for c in ORDER}
    holds = (e[ORDER[0]] < e[ORDER[1]]) & (e[ORDER[1]] < e[ORDER[2]])
    assert d["order_holds_fraction"] == holds.mean()
    assert [x["index"] for x in d["draw_values"]] == list(range(6))
    assert set(d["ranges"]) == set(RANGES) | {"sensor_seed"}
    for k, (lo, hi, _) in RANGES.items():
        assert d["ranges"][k]["low"] == lo and d["ranges"][k]["high"] == hi
        assert all(lo <= x[k] <= hi for x in d["draw_values"])
    for f in d["figures"]:
        assert (out / f).stat().st_size > 10_000
    assert d["figures"] == ["study_distribution.png", "sweep_flow_amplitude.png", "sweep_dead_modules.png"]


def test_sweeps_report_every_point_and_calm_water_gives_the_lateral_line_nothing_to_cancel(small):
    _, d = small
    sw = d["sweeps"]["flow_amplitude"]
    assert sw["values"] == SWEEPS["flow_amplitude"][1]
    for c in CONTROLLERS:
        rows = sw["controllers"][c]["rms_error_m"]
        assert len(rows) == len(sw["values"]) and all(r["n"] == 2 for r in rows)
    # A = 0: still water, the lateral line senses (almost) nothing, so rise_ll and rise_baseline are
    # close; at the letter's A the lateral line's controller is several times better.
    calm_ll = sw["controllers"]["rise_ll"]["rms_error_m"][0]["median"]
    calm_base = sw["controllers"]["rise_baseline"]["rms_error_m"][0]["median"]
    assert 0.5 < calm_base / calm_ll < 2.0
    dead = d["sweeps"]["dead_modules"]["controllers"]["rise_ll"]["ll_available_fraction"]
    assert dead[0] == 1.0 and len(dead) == len(SWEEPS["dead_modules"][1])


@pytest.mark.slow
def test_a_local_cluster_of_two_workers_equals_the_in_process_run_bit_for_bit(tmp_path):
    args = ["--draws", "5", "--duration", "2", "--batch", "3", "--sweeps", "sensor_noise", "--sweep-draws", "2"]
    args += ["--seed", "9", "--no-progress", "--no-figures"]
    env = source_env()
    for name, extra in (("inproc", []), ("dask", ["--workers", "2"])):
        subprocess.run(
            [sys.executable, "-m", "ll_study.monte_carlo", *args, *extra, "--out", str(tmp_path / name)],
            check=True,
            cwd=REPO,
            env=env,
            stdout=subprocess.DEVNULL,
            timeout=300,
        )
    a = json.loads((tmp_path / "inproc" / "study.json").read_text())
    b = json.loads((tmp_path / "dask" / "study.json").read_text())
    assert a["complete"] and b["complete"]
    for key in ("controllers", "sweeps", "order_holds_fraction", "draw_values", "ranges"):
        assert a[key] == b[key], key  # floats through JSON's repr: equal means bit for bit
    assert len({json.dumps(a["controllers"][c]["per_draw"]) for c in CONTROLLERS}) == len(CONTROLLERS)


@pytest.mark.slow
def test_ctrl_c_keeps_every_finished_batch_and_only_those(tmp_path):
    """SIGINT mid-study: study.json is written with the batches that finished, each equal to the
    complete study's, and the others absent (None), never half a batch. 60 batches of runs of 10 s
    (a compiled run takes a few ms; 3 s runs would be mostly start-up): the SIGINT, sent once 8
    runs are reported, lands while most are still to run."""
    args = ["--draws", "30", "--duration", "10", "--batch", "2", "--seed", "4", "--no-figures"]
    env = source_env(PYTHONUNBUFFERED="1")
    full = tmp_path / "full"
    subprocess.run(
        [sys.executable, "-m", "ll_study.monte_carlo", *args, "--no-progress", "--out", str(full)],
        check=True,
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        timeout=300,
    )
    cut = tmp_path / "cut"
    proc = subprocess.Popen(
        [sys.executable, "-m", "ll_study.monte_carlo", *args, "--out", str(cut)],
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        # Ctrl-C as a terminal gives it: a child inherits an ignored SIGINT, and Python then installs
        # no KeyboardInterrupt at all (two full-suite runs saw the study finish through the SIGINT,
        # exit 0, where it passed alone; that the suite's process had SIGINT ignored is not proven)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        seen = b""
        deadline = time.monotonic() + 120
        while b" 8/120 runs" not in seen and time.monotonic() < deadline:  # four batches of two finished
            chunk = proc.stderr.read1(256)
            if not chunk:
                break
            seen += chunk
        assert b" 8/120 runs" in seen, seen[-500:]
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130
    a = json.loads((full / "study.json").read_text())
    b = json.loads((cut / "study.json").read_text())
    assert a["complete"] and not b["complete"]
    assert 8 <= b["runs_finished"] < 120 and b["runs_finished"] % 2 == 0
    kept = 0
    for c in CONTROLLERS:
        for x, y in zip(a["controllers"][c]["per_draw"]["rms_error_m"], b["controllers"][c]["per_draw"]["rms_error_m"]):
            assert y is None or y == x
            kept += y is not None
    assert kept == b["runs_finished"]


def test_the_batched_study_runs_a_gridded_flow(tmp_path):
    """Issue 19: a batch of draws in the double gyre (phase 0, the letter's) read from a grid gives
    each run's figures within 1 % of the same draws in the analytic gyre; `scripts/study
    --flow-file` runs it and says so in study.json; a flow_amplitude sweep is refused (the
    gyre's)."""
    from ll_experiment.loop import run_batch
    from ll_sim.core.flow import DoubleGyre
    from ll_sim.flow_files import write_netcdf
    from ll_study.monte_carlo import SECTIONS, base_scenario, draw, scenario

    path = write_netcdf(
        DoubleGyre(),
        tmp_path / "gyre.nc",
        np.arange(-1.6, 1.6 + 1e-9, 0.05),
        np.arange(-0.9, 0.9 + 1e-9, 0.05),
        np.arange(0.0, 5.0 + 1e-9, 0.1),
    )
    draws = [draw(2026, i) for i in range(3)]
    gridded = [scenario(d, base_scenario(5.0, SECTIONS, str(path))) for d in draws]
    analytic = [sc.with_(flow="double_gyre", flow_params={}) for sc in gridded]
    assert all(sc.flow == "gridded" and sc.flow_params == {"file": str(path)} for sc in gridded)
    a, g = run_batch("rise_ll", analytic), run_batch("rise_ll", gridded)
    for k in ("mean_error_m", "rms_error_m", "max_error_m"):
        np.testing.assert_allclose(g[k], a[k], rtol=0.01, err_msg=k)
    res = run_study(2, tmp_path / "study", duration=2.0, progress=False, figures=False, flow_file=str(path))
    assert res.data["complete"] and res.data["flow"] == {"name": "gridded", "file": str(path)}
    with pytest.raises(ValueError, match="flow_amplitude sweep is the double gyre's"):
        run_study(2, tmp_path / "s2", duration=2.0, sweeps=["flow_amplitude"], progress=False, flow_file=str(path))
