"""scripts/reproduce: the letter's experiment, its table and its plots.

scripts/reproduce --out DIR              the node graph (sim, fusion, controller, recorder as
                                         separate processes, lockstep), each run recorded to
                                         DIR/<controller>/bag/; the summary comes from the bags
scripts/reproduce --offline --out DIR    the cores in one Python loop (no ROS)
scripts/reproduce --hil --out DIR        hardware in the loop: vehicle.launch.xml on the two
                                         emulated buses in real time (ll_experiment.hil), beside
                                         the lockstep figures (the offline loop's, bit for bit)
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ll_control.core.controllers import CONTROLLERS
from ll_sim.core.flow import FLOWS, flow_parameters, make_flow

from .assumptions import run_variant, study_table, variants
from .bag_series import records_from_bag
from .figures import plots
from .graph_runner import hold_domain, run_graph
from .loop import run_offline
from .scenario import Scenario
from .summary import summarize, table, within_factor, write_summary


def _progress(name: str):
    def report(k: int, n: int) -> None:
        print(f"  {name}: {100 * k / n:5.1f} % ({k}/{n} steps)", flush=True)

    return report


def _interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def _offline_job(args):
    name, scenario = args
    t0 = time.perf_counter()
    rec = run_offline(name, scenario, progress=_progress(name))
    return name, rec, time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    """The command: one line, no traceback, for Ctrl-C/SIGTERM (exit 130), an existing --out bag,
    a recording found incomplete or a node that failed (exit 1)."""
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("reproduce: interrupted; every process it started is stopped", file=sys.stderr)
        return 130
    except (FileExistsError, RuntimeError, TimeoutError) as exc:
        print(f"reproduce: {exc}", file=sys.stderr)
        return 1


def _main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="scripts/reproduce", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, default=Path("results"), help="output directory (default: results)")
    ap.add_argument("--offline", action="store_true", help="run the cores in one Python loop instead of the node graph")
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run (default 60)")
    ap.add_argument(
        "--controllers", default=",".join(CONTROLLERS), help="comma-separated subset of " + ", ".join(CONTROLLERS)
    )
    ap.add_argument(
        "--flow", default="double_gyre", choices=list(FLOWS), help="background flow (default: the letter's double gyre)"
    )
    ap.add_argument(
        "--flow-file",
        type=Path,
        help="with --flow gridded: the flow's data file (CF NetCDF, Gazebo CSV or .npz; docs/flows.md); the "
        "origin, depth, time origin and outside policy as --flow-param gridded fields",
    )
    ap.add_argument(
        "--flow-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a parameter of the flow (repeatable), e.g. origin=43.1,5.9 or outside=hold",
    )
    ap.add_argument(
        "--hil",
        action="store_true",
        help="hardware in the loop: the vehicle stack on the emulated module and thruster buses, real time",
    )
    ap.add_argument(
        "--hil-warmup",
        type=float,
        default=20.0,
        help="--hil: wall seconds from the launch to the run's start (the stack starts, the thrusters are armed; "
        "6-9 s were needed here)",
    )
    ap.add_argument(
        "--hil-composed",
        action="store_true",
        help="--hil: the launch's composed:=true (module driver, fusion and controller in one process)",
    )
    ap.add_argument(
        "--composed",
        action="store_true",
        help="the graph's sim, fusion and controller in one process (sim.launch.xml composed:=true; the same "
        "numbers, about 3x faster here)",
    )
    ap.add_argument("--vehicle", type=Path, help="vehicle YAML instead of the installed description")
    ap.add_argument("--no-study", action="store_true", help="skip the assumption study")
    ap.add_argument(
        "--no-view",
        action="store_true",
        help="graph runs without live_view: no scene in the bags, no scene.png/scene.gif (docs/viewing.md)",
    )
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="parallel offline runs (default: 2)")
    ap.add_argument(
        "--domain-id",
        type=int,
        default=int(os.environ.get("ROS_DOMAIN_ID", "42") or 42),
        help="ROS_DOMAIN_ID of the graph (default: $ROS_DOMAIN_ID or 42); discovery stays on localhost",
    )
    args = ap.parse_args(argv)
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    bad = [c for c in names if c not in CONTROLLERS]
    if bad or not names:
        ap.error(f"unknown controller(s) {bad}; choose from {', '.join(CONTROLLERS)}")
    if not args.duration > 0:
        ap.error("--duration must be > 0")
    if not 0 <= args.domain_id <= 101:
        ap.error("--domain-id must be in 0..101")
    out = args.out
    if args.hil and args.offline:
        ap.error("--hil and --offline exclude each other")
    if args.composed and (args.hil or args.offline):
        ap.error("--composed is the lockstep graph's (--hil has --hil-composed)")
    if not args.offline:
        taken = [str(out / n / "bag") for n in names if (out / n / "bag").exists()]
        if taken:
            raise FileExistsError(f"{', '.join(taken)} exist(s): choose another --out or remove it")
    out.mkdir(parents=True, exist_ok=True)
    flow_params = {}
    kinds = {name: type(default) for name, default, *_ in flow_parameters(args.flow)}
    for item in args.flow_param:
        name, sep, value = item.partition("=")
        if not sep or name not in kinds:
            ap.error(f"--flow-param '{item}': expected NAME=VALUE, NAME one of {', '.join(kinds) or 'none'}")
        flow_params[name] = value if kinds[name] is str else float(value)
    if args.flow_file is not None:
        if args.flow != "gridded":
            ap.error("--flow-file needs --flow gridded")
        flow_params["file"] = str(args.flow_file.resolve())
    if args.flow == "gridded":
        make_flow(args.flow, **flow_params).check_span(0.0, args.duration)  # refused here, with both ranges
    vehicle = str(args.vehicle.resolve()) if args.vehicle else None
    scenario = Scenario(duration=args.duration, flow=args.flow, flow_params=flow_params, vehicle_path=vehicle)
    mode = (
        "offline loop"
        if args.offline
        else f"{'HIL (real time, emulated buses)' if args.hil else 'node graph (lockstep'}"
        f"{', composed' if args.composed else ''}, ROS_DOMAIN_ID {args.domain_id})"
    )
    print(f"reproduce: {len(names)} controller(s), {args.duration:g} s each, {mode} -> {out}/", flush=True)
    records, wall = {}, {}
    if args.offline:
        with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as ex:
            for name, rec, dt in ex.map(_offline_job, [(n, scenario) for n in names]):
                records[name], wall[name] = rec, dt
                (out / name).mkdir(exist_ok=True)
                np.savez_compressed(out / name / "offline.npz", **rec)
                print(f"  {name}: done in {dt:.1f} s ({args.duration / dt:.0f}x real time)", flush=True)
    elif args.hil:
        signal.signal(signal.SIGTERM, _interrupt)
        return _hil(names, scenario, out, args)
    else:
        # SIGTERM (e.g. a CI timeout) unwinds like Ctrl-C, so every process started is stopped.
        signal.signal(signal.SIGTERM, _interrupt)
        with hold_domain(args.domain_id):  # one look at the domain for every run, held between them
            for name in names:
                t0 = time.perf_counter()
                bag = run_graph(
                    name,
                    scenario,
                    out / name,
                    args.domain_id,
                    progress=lambda dt, name=name: print(f"  {name}: {dt:.0f} s ...", flush=True),
                    view=not args.no_view,
                    composed=args.composed,
                )
                wall[name] = time.perf_counter() - t0
                records[name] = records_from_bag(bag)
                print(
                    f"  {name}: recorded {bag} in {wall[name]:.1f} s ({args.duration / wall[name]:.1f}x real time)",
                    flush=True,
                )
    summary = summarize(
        {n: records[n] for n in names},
        meta={"mode": "offline" if args.offline else "graph", "duration_s": args.duration, "wall_s": wall},
    )
    if not args.no_study:
        vs = variants(scenario)
        print(f"reproduce: assumption study, {len(vs)} runs", flush=True)
        with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as ex:
            rows = []
            for i, row in enumerate(ex.map(run_variant, vs), 1):
                rows.append(row)
                print(f"  study {i}/{len(vs)}: {row['label']} / {row['controller']}", flush=True)
        summary["study"] = rows
    summary["within_factor_2"] = within_factor(summary)
    write_summary(summary, out)
    figs = plots(records, out, flow=make_flow(scenario.flow, **scenario.flow_params))
    if not args.offline and not args.no_view:
        from ll_viz.render import render

        for k, name in enumerate(names):  # the scene of each run; the animation of the first
            figs += render(out / name / "bag", out / name, gif=k == 0)
    text = table(summary)
    if "study" in summary:
        text += "\n\nAssumption study (each row changes one thing; default = the table above):\n\n" + study_table(
            summary["study"], summary
        )
    (out / "table.md").write_text(text + "\n")
    print("\n" + text + "\n")
    print(f"reproduce: wrote {out / 'summary.json'}, {out / 'table.md'}, " + ", ".join(str(p) for p in figs))
    return 0


def _hil(names: list[str], scenario: Scenario, out: Path, args) -> int:
    """The HIL runs, their table beside the lockstep figures (the offline loop's, which are the
    lockstep graph's bit for bit), their plots, and a failure if a bag lost a message."""
    from .hil import hil_records, lost, run_hil
    from .summary import hil_table

    print("reproduce: the lockstep figures (offline loop, bit for bit the graph's)", flush=True)
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as ex:
        lockstep = {n: rec for n, rec, _ in ex.map(_offline_job, [(n, scenario) for n in names])}
    records, info = {}, {}
    for name in names:
        bag, info[name] = run_hil(
            name,
            scenario,
            out / name,
            args.domain_id,
            warmup=args.hil_warmup,
            composed=args.hil_composed,
            progress=lambda dt, name=name: print(f"  {name}: {dt:.0f} s ...", flush=True),
        )
        records[name] = hil_records(bag, info[name]["start_stamp"], scenario.control_period)
        i = info[name]
        print(
            f"  {name}: recorded {bag}; command latency median {i.get('latency_median_ms')} ms, "
            f"p99 {i.get('latency_p99_ms')} ms, max {i.get('latency_max_ms')} ms, {i['deadline_misses']} deadline misses",
            flush=True,
        )
    summary = summarize(records, meta={"mode": "hil", "duration_s": args.duration, "hil": info})
    summary["lockstep"] = summarize(lockstep)["controllers"]
    summary["within_factor_2"] = within_factor(summary)
    write_summary(summary, out)
    figs = plots(records, out, flow=make_flow(scenario.flow, **scenario.flow_params))
    text = table(summary) + "\n\nHIL beside lockstep:\n\n" + hil_table(summary)
    (out / "table.md").write_text(text + "\n")
    print("\n" + text + "\n")
    print(f"reproduce: wrote {out / 'summary.json'}, {out / 'table.md'}, " + ", ".join(str(p) for p in figs))
    short = {n: lost(i) for n, i in info.items() if lost(i)}
    if short:
        raise RuntimeError("HIL bag(s) lost messages: " + "; ".join(f"{n}: {', '.join(v)}" for n, v in short.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
