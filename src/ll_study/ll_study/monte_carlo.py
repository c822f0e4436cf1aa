"""scripts/study: a Monte Carlo of the letter's claim and sweeps of what the lateral line pays, on the
batched loop (experiment.run_batch), in process or on a Dask cluster.

A draw is the letter's scenario (Sec. IV) with its unknowns drawn (RANGES): the start's offset from
eta_d(0) in x, y and heading, the gyre's A, epsilon, omega and phase, and the seed of the sensors'
bias and noise. Draw i depends on (seed, i) only, so the first K draws of any study are the same.
Every registered controller flies the same draws. The work is cut into units of at most `batch`
runs that share a batch key (same controller, same control period); a unit is computed the same
way wherever it runs, so a Dask cluster gives the in-process numbers bit for bit.

The hull integrals use SECTIONS Gauss points (the letter-table runs 20): on the letter's run every
controller's RMS error moves by at most 0.03 % between 8 and 20 points (docs/study.md),
against a spread between draws of a factor of three, and a step costs 40 % less.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from ll_control.core.controllers import CONTROLLERS
from ll_experiment.loop import run_batch
from ll_experiment.scenario import Scenario, batch_key
from ll_sim.core.flow import make_flow

from .malloc import keep_freed_memory

SCHEMA = "ll-study/1"
SECTIONS = 8
METRICS = ("rms_error_m", "mean_error_m", "max_error_m", "ll_rms_error_N", "saturated_fraction")
ORDER = ("rise_ll", "rise_baseline", "pd_ll")  # the letter's order, best first (Sec. IV-C)

# Uniform ranges of each draw: (low, high) and what it is. The letter gives one run: A, epsilon and
# omega as in eq. 18's caption, at rest on eta_d(0), no phase; the ranges are ours (docs/study.md).
RANGES = {
    "dx": (-0.1, 0.1, "initial offset from eta_d(0) along odom x [m]"),
    "dy": (-0.1, 0.1, "initial offset along odom y [m]"),
    "dpsi": (-math.radians(5.0), math.radians(5.0), "initial heading offset [rad] (+-5 deg)"),
    "A": (0.05, 0.15, "gyre amplitude A [m/s] (letter: 0.1)"),
    "epsilon": (0.15, 0.45, "gyre epsilon (letter: 0.3)"),
    "omega": (0.5, 1.5, "gyre omega [rad/s] (letter: 1)"),
    "phase": (0.0, 2.0 * math.pi, "gyre phase at t = 0 [rad] (letter: 0)"),
}
SEED_RANGE = (0, 2**31 - 1)  # the sensors' seed (bias and noise streams), uniform integer

# Sweeps: one parameter set on every draw of the sweep (the rest of each draw as drawn).
SWEEPS = {
    "flow_amplitude": ("gyre amplitude A [m/s]", [0.0, 0.05, 0.1, 0.15, 0.2, 0.3]),
    "sensor_noise": ("sensor noise (1 sigma) [Pa]", [0.0, 1.0, 2.0, 5.0, 10.0, 20.0]),
    "dead_modules": ("dead modules (random patterns, of 18)", [0, 2, 4, 6, 8, 10, 12]),
    "control_period": ("control period [ms]", [5.0, 10.0, 20.0, 50.0]),
    "trajectory_amplitude": ("trajectory amplitude [m] (letter: 1)", [0.25, 0.5, 1.0, 1.5, 2.0]),
}


def draw(seed: int, i: int) -> dict:
    """Draw i of a study seeded `seed` (its own generator: independent of how many are drawn)."""
    rng = np.random.default_rng([seed, i])
    out = {"index": i}
    for k, (lo, hi, _) in RANGES.items():
        out[k] = float(rng.uniform(lo, hi))
    out["sensor_seed"] = int(rng.integers(*SEED_RANGE))
    out["dead_order"] = [int(x) for x in rng.permutation(18)]  # the dead-module sweep kills the first k
    return out


def scenario(d: dict, base: Scenario | None = None, **sweep) -> Scenario:
    """The Scenario of draw d, with a sweep's parameter set (one of SWEEPS' names) if given."""
    base = base or Scenario()
    gyre = base.flow == "double_gyre"  # another flow (a gridded one) is the base's, not drawn
    flow = {k: d[k] for k in ("A", "epsilon", "omega", "phase")} if gyre else dict(base.flow_params)
    sensors: dict = {}
    traj = base.trajectory
    dead: tuple[int, ...] = ()
    period = base.control_period
    for name, value in sweep.items():
        if name == "flow_amplitude":
            if not gyre:
                raise ValueError(f"the flow_amplitude sweep is the double gyre's; the study's flow is '{base.flow}'")
            flow["A"] = float(value)
        elif name == "sensor_noise":
            sensors["noise_std"] = float(value)
        elif name == "dead_modules":
            dead = tuple(sorted(d["dead_order"][: int(value)]))
        elif name == "control_period":
            period = float(value) * 1e-3
        elif name == "trajectory_amplitude":
            traj = replace(traj, amplitude=float(value))
        else:
            raise ValueError(f"unknown sweep '{name}' (expected one of {', '.join(SWEEPS)})")
    ref = traj(0.0)
    eta0 = ref.eta + np.array([d["dx"], d["dy"], d["dpsi"]])
    return base.with_(
        seed=d["sensor_seed"],
        flow=base.flow,
        flow_params=flow,
        sensor_overrides=sensors,
        trajectory=traj,
        dead_modules=dead,
        control_period=period,
        initial_override=(*map(float, eta0), 0.0, 0.0, 0.0),
    )


@dataclass
class Unit:
    """One batch of runs: a controller on some (draw, sweep point) pairs that share a batch key."""

    controller: str
    jobs: list[tuple[str, float | None, dict]]  # (sweep name or "draws", value, draw)
    duration: float
    sections: int = SECTIONS
    flow_file: str = ""  # a gridded flow's file instead of the drawn double gyre

    def scenarios(self) -> list[Scenario]:
        base = base_scenario(self.duration, self.sections, self.flow_file)  # once: with_ copies, never changes it
        return [job_scenario(j, base) for j in self.jobs]


def base_scenario(duration: float, sections: int, flow_file: str = "") -> Scenario:
    """The scenario every run of a study starts from: the letter's, or a gridded flow's file."""
    base = Scenario(duration=duration).with_(n_sections=sections)
    return base.with_(flow="gridded", flow_params={"file": flow_file}) if flow_file else base


def job_scenario(job: tuple[str, float | None, dict], base: Scenario) -> Scenario:
    """The Scenario of a job (sweep name or "draws", value, draw)."""
    name, value, d = job
    return scenario(d, base, **({} if name == "draws" else {name: value}))


def run_unit(unit: Unit) -> dict[str, list]:
    """What a worker runs: the batch, its figures per run as plain lists."""
    keep_freed_memory()  # this process (a Dask worker's too): see ll_study.malloc
    res = run_batch(unit.controller, unit.scenarios())
    return {k: np.asarray(v).tolist() for k, v in res.items()}


def plan(
    draws: list[dict],
    sweep_draws: int,
    sweeps: list[str],
    batch: int,
    duration: float,
    sections: int = SECTIONS,
    flow_file: str = "",
) -> list[Unit]:
    """The units of a study, in a fixed order (the order they are reported in, wherever they run)."""
    jobs: list[tuple[str, float | None, dict]] = [("draws", None, d) for d in draws]
    for s in sweeps:
        for v in SWEEPS[s][1]:
            jobs += [(s, v, d) for d in draws[:sweep_draws]]
    base = base_scenario(duration, sections, flow_file)
    groups: dict[tuple, list] = {}  # the same for every controller: the law is not in the key
    for j in jobs:
        groups.setdefault(batch_key(job_scenario(j, base)), []).append(j)
    units = []
    for c in CONTROLLERS:
        for group in groups.values():
            for k in range(0, len(group), batch):
                units.append(Unit(c, group[k : k + batch], duration, sections, flow_file))
    return units


def percentiles(x) -> dict:
    a = np.asarray([v for v in x if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"median": None, "p5": None, "p95": None, "n": 0}
    p5, med, p95 = np.percentile(a, [5, 50, 95])
    return {"median": float(med), "p5": float(p5), "p95": float(p95), "n": int(a.size)}


class Progress:
    """A one-line progress bar on stderr: runs done, rate, time left."""

    def __init__(self, total: int, enabled: bool = True, out=sys.stderr) -> None:
        self.total, self.done, self.t0, self.enabled, self.out = total, 0, time.perf_counter(), enabled, out

    def add(self, n: int) -> None:
        self.done += n
        if not self.enabled:
            return
        el = time.perf_counter() - self.t0
        frac = self.done / self.total if self.total else 1.0
        eta = el / frac - el if frac > 0 else float("nan")
        bar = "#" * int(30 * frac)
        self.out.write(
            f"\r[{bar:30s}] {self.done}/{self.total} runs  {self.done / max(el, 1e-9):6.1f} runs/s  "
            f"{el:6.1f} s, {eta:6.1f} s left"
        )
        if self.done >= self.total:
            self.out.write("\n")
        self.out.flush()


def execute(units: list[Unit], client=None, progress: Progress | None = None) -> tuple[list[dict | None], bool]:
    """Run the units in process (client None) or on a Dask client; results in units' order and
    whether Ctrl-C stopped it (the finished units are kept, the others are None)."""
    results: list[dict | None] = [None] * len(units)
    try:
        if client is None:
            for i, u in enumerate(units):
                results[i] = run_unit(u)
                if progress:
                    progress.add(len(u.jobs))
        else:
            from distributed import as_completed

            futures = {client.submit(run_unit, u, pure=False): i for i, u in enumerate(units)}
            try:
                for fut in as_completed(futures):
                    i = futures[fut]
                    results[i] = fut.result()
                    if progress:
                        progress.add(len(units[i].jobs))
            finally:
                client.cancel(list(futures))
    except KeyboardInterrupt:
        return results, True
    return results, False


def summarise(draws: list[dict], units: list[Unit], results: list[dict | None], sweeps: list[str]) -> dict:
    """study.json's figures from the finished units."""
    per: dict[tuple, dict[str, float]] = {}  # (controller, sweep, value, draw index) -> metrics
    for u, r in zip(units, results):
        if r is None:
            continue
        for j, (s, v, d) in enumerate(u.jobs):
            per[(u.controller, s, v, d["index"])] = {k: r[k][j] for k in METRICS} | {
                "ll_available": r["ll_available"][j]
            }
    at_point: dict[tuple, list] = {}  # (controller, sweep, value) -> its runs' metrics
    for (c, s, v, _), m in per.items():
        at_point.setdefault((c, s, v), []).append(m)
    controllers = {}
    for c in CONTROLLERS:
        rows = [per.get((c, "draws", None, d["index"])) for d in draws]
        controllers[c] = {
            "title": CONTROLLERS[c].title,
            **{k: percentiles([r[k] for r in rows if r]) for k in METRICS},
            "runs": sum(1 for r in rows if r),
            "per_draw": {k: [r[k] if r else None for r in rows] for k in ("rms_error_m", "mean_error_m")},
        }

    def order_fraction(metric: str) -> tuple[float | None, int]:
        holds = []
        for d in draws:
            vals = [per.get((c, "draws", None, d["index"])) for c in ORDER]
            if all(vals):
                e = [v[metric] for v in vals]
                holds.append(e[0] < e[1] < e[2])
        return (float(np.mean(holds)) if holds else None), len(holds)

    frac, n_order = order_fraction("rms_error_m")
    frac_mean, _ = order_fraction("mean_error_m")
    ll_pays = []
    for d in draws:
        a, b = per.get(("rise_ll", "draws", None, d["index"])), per.get(("rise_baseline", "draws", None, d["index"]))
        if a and b:
            ll_pays.append(b["rms_error_m"] / a["rms_error_m"])
    sweep_out = {}
    for s in sweeps:
        label, values = SWEEPS[s]
        sw = {"parameter": label, "values": values, "controllers": {}}
        for c in CONTROLLERS:
            rows = {v: at_point.get((c, s, v), []) for v in values}
            sw["controllers"][c] = {
                "rms_error_m": [percentiles([r["rms_error_m"] for r in rows[v]]) for v in values],
                "saturated_fraction": [percentiles([r["saturated_fraction"] for r in rows[v]]) for v in values],
                "ll_available_fraction": [
                    float(np.mean([r["ll_available"] for r in rows[v]])) if rows[v] else None for v in values
                ],
            }
        sweep_out[s] = sw
    return {
        "controllers": controllers,
        "order": list(ORDER),
        "order_holds_fraction": frac,
        "order_holds_fraction_mean_error": frac_mean,
        "order_draws": n_order,
        "baseline_over_ll_rms_ratio": percentiles(ll_pays),
        "sweeps": sweep_out,
    }


@dataclass
class StudyResult:
    data: dict
    interrupted: bool = False
    figures: list[str] = field(default_factory=list)


def run_study(
    n_draws: int,
    out: Path,
    seed: int = 2026,
    sweeps: list[str] | None = None,
    sweep_draws: int = 100,
    batch: int = 1000,
    duration: float = 60.0,
    sections: int = SECTIONS,
    client=None,
    progress: bool = True,
    figures: bool = True,
    log: Callable[[str], None] = print,
    flow_file: str = "",
) -> StudyResult:
    sweeps = list(sweeps or [])
    for s in sweeps:
        if s not in SWEEPS:
            raise ValueError(f"unknown sweep '{s}' (expected one of {', '.join(SWEEPS)})")
    if n_draws < 1 or batch < 1 or sweep_draws < 0 or not duration > 0 or sections < 2:
        raise ValueError("draws and batch must be >= 1, sweep draws >= 0, duration > 0, sections >= 2")
    draws = [draw(seed, i) for i in range(n_draws)]
    if flow_file:  # refused here, in one line, before any batch: a bad file, or times that do not cover a run
        make_flow("gridded", file=flow_file).check_span(0.0, duration)
    units = plan(draws, min(sweep_draws, n_draws), sweeps, batch, duration, sections, flow_file)
    total = sum(len(u.jobs) for u in units)
    log(
        f"study: {n_draws} draws x {len(CONTROLLERS)} controllers"
        + (f", sweeps {', '.join(sweeps)} on {min(sweep_draws, n_draws)} draws" if sweeps else "")
        + f": {total} runs of {duration:g} s in {len(units)} batches of <= {batch}"
        + (" on a Dask cluster" if client is not None else " in process")
    )
    t0 = time.perf_counter()
    results, interrupted = execute(units, client, Progress(total, progress))
    wall = time.perf_counter() - t0
    done = sum(len(u.jobs) for u, r in zip(units, results) if r is not None)
    data = {
        "schema": SCHEMA,
        "complete": not interrupted and done == total,
        "runs_finished": done,
        "runs_planned": total,
        "seed": seed,
        "draws": n_draws,
        "duration_s": duration,
        "hull_sections": sections,
        "flow": {"name": "gridded", "file": flow_file} if flow_file else {"name": "double_gyre", "drawn": True},
        "batch": batch,
        "ranges": {k: {"low": lo, "high": hi, "what": what} for k, (lo, hi, what) in RANGES.items()}
        | {"sensor_seed": {"low": SEED_RANGE[0], "high": SEED_RANGE[1], "what": "sensors' bias and noise seed"}},
        "sweep_draws": min(sweep_draws, n_draws) if sweeps else 0,
        **summarise(draws, units, results, sweeps),
        "draw_values": [{k: v for k, v in d.items() if k != "dead_order"} for d in draws],
        "timing": {"wall_s": wall, "runs_per_s": done / wall if wall > 0 else None},
    }
    out.mkdir(parents=True, exist_ok=True)
    figs = plot(data, out) if figures and done else []
    data["figures"] = figs
    tmp = out / "study.json.tmp"
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(out / "study.json")
    return StudyResult(data, interrupted, figs)


def plot(data: dict, out: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(data["controllers"])
    files = []
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for c in names:
        x = np.array([v for v in data["controllers"][c]["per_draw"]["rms_error_m"] if v is not None]) * 100
        if x.size == 0:
            continue
        ax2.step(np.sort(x), np.arange(1, x.size + 1) / x.size, where="post", label=c)
    series = [
        np.array([v for v in data["controllers"][c]["per_draw"]["rms_error_m"] if v is not None]) * 100 for c in names
    ]
    ax1.boxplot(series, whis=(5, 95), showfliers=False)
    ax1.set_xticks(range(1, len(names) + 1), names)
    ax1.set_yscale("log")
    ax1.set_ylabel("RMS position error [cm]")
    ax1.set_title(f"{data['draws']} draws: median, quartiles, 5-95 %")
    ax2.set_xscale("log")
    ax2.set_xlabel("RMS position error [cm]")
    ax2.set_ylabel("fraction of draws")
    ax2.set_title("empirical CDF")
    ax2.legend()
    fig.tight_layout()
    fig.savefig(out / "study_distribution.png", dpi=110)
    plt.close(fig)
    files.append("study_distribution.png")
    for s, sw in data["sweeps"].items():
        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        xs = np.array(sw["values"], dtype=float)
        for c in names:
            rows = sw["controllers"][c]["rms_error_m"]
            ok = [i for i, r in enumerate(rows) if r["median"] is not None]
            if not ok:
                continue
            med = np.array([rows[i]["median"] for i in ok]) * 100
            lo = np.array([rows[i]["p5"] for i in ok]) * 100
            hi = np.array([rows[i]["p95"] for i in ok]) * 100
            (line,) = ax.plot(xs[ok], med, marker="o", label=c)
            ax.fill_between(xs[ok], lo, hi, color=line.get_color(), alpha=0.15)
        ax.set_yscale("log")
        ax.set_xlabel(sw["parameter"])
        ax.set_ylabel("RMS position error [cm] (median, 5-95 %)")
        ax.set_title(f"sweep: {s} ({data['sweep_draws']} draws per point)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        name = f"sweep_{s}.png"
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(name)
    return files


def table(data: dict) -> str:
    """The percentile table of docs/study.md."""
    rows = [
        "| controller | RMS error median (cm) | p5 | p95 | mean error median (cm) | p5 | p95 |",
        "|---|---|---|---|---|---|---|",
    ]
    for c, v in data["controllers"].items():
        r, m = v["rms_error_m"], v["mean_error_m"]
        if r["median"] is None:
            continue
        rows.append(
            f"| {c} | {r['median'] * 100:.2f} | {r['p5'] * 100:.2f} | {r['p95'] * 100:.2f} | "
            f"{m['median'] * 100:.2f} | {m['p5'] * 100:.2f} | {m['p95'] * 100:.2f} |"
        )
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="scripts/study", description=__doc__.split("\n\n")[0])
    ap.add_argument("--draws", type=int, default=1000, help="draws of the letter's scenario (default 1000)")
    ap.add_argument("--out", type=Path, required=True, help="directory for study.json and the figures")
    ap.add_argument("--seed", type=int, default=2026, help="the study's seed (draw i depends on seed and i only)")
    ap.add_argument(
        "--sweeps",
        default="",
        help=f"comma-separated sweeps, or 'all' ({', '.join(SWEEPS)}); none by default",
    )
    ap.add_argument("--sweep-draws", type=int, default=100, help="draws per sweep point (the first K draws)")
    ap.add_argument("--batch", type=int, default=1000, help="runs per batch (a Dask task; default 1000)")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run (the letter's 60)")
    ap.add_argument(
        "--sections", type=int, default=SECTIONS, help=f"Gauss points of the hull integrals (default {SECTIONS})"
    )
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--scheduler", help="address of a Dask scheduler (tcp://host:8786) to send the batches to")
    where.add_argument("--workers", type=int, help="start a local Dask cluster of K worker processes")
    ap.add_argument(
        "--flow-file",
        type=Path,
        help="run every draw in this gridded flow (CF NetCDF or .npz, docs/flows.md) instead of the drawn double "
        "gyre; the draws still set the start, the sensors and the sweeps (not flow_amplitude)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--no-figures", action="store_true", help="study.json only")
    a = ap.parse_args(argv)
    sweeps = list(SWEEPS) if a.sweeps == "all" else [s for s in a.sweeps.split(",") if s]
    client = cluster = None
    try:
        if a.scheduler or a.workers:
            from distributed import Client, LocalCluster

            if a.workers:
                if a.workers < 1:
                    ap.error("--workers must be >= 1")
                # One thread a worker, its BLAS too: OpenBLAS's idle threads spin after each call, on
                # the cores the other workers run on (docs/benchmarks.md: 2-3 % of a study here).
                for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
                    os.environ.setdefault(var, "1")
                cluster = LocalCluster(
                    n_workers=a.workers, threads_per_worker=1, processes=True, dashboard_address=None
                )
                client = Client(cluster)
            else:
                client = Client(a.scheduler, timeout=30)
        res = run_study(
            a.draws,
            a.out,
            seed=a.seed,
            sweeps=sweeps,
            sweep_draws=a.sweep_draws,
            batch=a.batch,
            duration=a.duration,
            sections=a.sections,
            client=client,
            progress=not a.no_progress,
            figures=not a.no_figures,
            flow_file=str(a.flow_file.resolve()) if a.flow_file else "",
        )
    except ValueError as exc:
        print(f"study: {exc}", file=sys.stderr)
        return 2
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    d = res.data
    print(table(d))
    if d["order_holds_fraction"] is not None:
        print(
            f"letter's order ({' < '.join(ORDER)}, RMS error) holds in {d['order_holds_fraction'] * 100:.1f} % "
            f"of {d['order_draws']} draws"
        )
    print(
        f"{d['runs_finished']} of {d['runs_planned']} runs in {d['timing']['wall_s']:.1f} s -> {a.out / 'study.json'}"
    )
    if res.interrupted:
        print("interrupted: study.json holds the finished batches (complete: false)", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
