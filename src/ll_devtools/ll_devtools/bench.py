"""scripts/bench: timings that print, never assert (docs/benchmarks.md)."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from ll_common.interfaces import COMMAND, LL_WRENCH, ODOM, PRESSURE
from ll_experiment.loop import run_offline
from ll_experiment.scenario import Scenario


def _time_per_call(fn, n: int) -> list[float]:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def bench_offline(duration: float, repeats: int = 3) -> dict:
    """Each controller's run, `repeats` times (median), after a 1 s run that loads the process's
    kernels (from the cache: printed as its own row), through the compiled loop where it applies."""
    from ll_control.core.controllers import CONTROLLERS

    t0 = time.perf_counter()
    run_offline("pd", Scenario(duration=1.0))
    print(f"offline loop  first 1 s run of the process (kernels loaded): {time.perf_counter() - t0:6.2f} s", flush=True)
    res = {}
    for name in CONTROLLERS:
        walls = _time_per_call(lambda n=name: run_offline(n, Scenario(duration=duration)), repeats)
        wall = statistics.median(walls)
        res[name] = wall
        print(
            f"offline loop  {name:14s} {duration:.0f} s simulated in {wall:6.3f} s wall (median of {repeats}): "
            f"{duration / wall:6.1f} simulated s per wall s",
            flush=True,
        )
    return res


def bench_gridded(duration: float, tmp: Path) -> None:
    """The offline loop in the double gyre read from a grid (h = 5 cm, 0.1 s; docs/flows.md) against
    the analytic gyre, back to back, each the faster of two runs; the file's load (reading, the
    splines) timed on its own. Issue 19's target: no slower than 2x."""
    from ll_sim.core import gridded
    from ll_sim.core.flow import DoubleGyre, make_flow
    from ll_sim.flow_files import write_netcdf

    path = write_netcdf(
        DoubleGyre(),
        tmp / "gyre.nc",
        np.arange(-1.6, 1.6 + 1e-9, 0.05),
        np.arange(-0.9, 0.9 + 1e-9, 0.05),
        np.arange(0.0, duration + 1e-9, 0.1),
    )
    gridded._FIELDS.clear()
    t0 = time.perf_counter()
    make_flow("gridded", file=str(path))
    load = time.perf_counter() - t0
    print(f"gridded flow  load of a {path.stat().st_size / 1e6:.0f} MB file (read, splines): {load:6.2f} s", flush=True)
    for name in ("rise_ll", "pd"):
        walls = {}
        for flow, params in (("double_gyre", {}), ("gridded", {"file": str(path)})):
            runs = []
            for _ in range(2):
                t0 = time.perf_counter()
                run_offline(name, Scenario(duration=duration, flow=flow, flow_params=params))
                runs.append(time.perf_counter() - t0)
            walls[flow] = min(runs)
        print(
            f"gridded flow  offline loop {name:8s} {duration:.0f} s: analytic {walls['double_gyre']:6.2f} s, "
            f"gridded {walls['gridded']:6.2f} s wall: {walls['gridded'] / walls['double_gyre']:4.2f}x",
            flush=True,
        )


def bench_batch(duration: float, sizes=(1, 10, 100, 1000)) -> None:
    """The batched loop (scripts/study's): runs per second and simulated seconds per wall second
    per batch size, rise_ll on the study's draws, one process (one core), set-up included; at the
    study's hull sections and, for the largest batch, at the letter table's 20."""
    from ll_experiment.loop import run_batch
    from ll_study.malloc import keep_freed_memory
    from ll_study.monte_carlo import SECTIONS, draw, scenario

    keep_freed_memory()
    for sections, ns in ((SECTIONS, sizes), (20, sizes[-1:])):
        for n in ns:
            scs = [scenario(draw(2026, i), Scenario(duration=duration).with_(n_sections=sections)) for i in range(n)]
            t0 = time.perf_counter()
            run_batch("rise_ll", scs)
            wall = time.perf_counter() - t0
            print(
                f"batched loop  rise_ll batch {n:5d}, {duration:.0f} s each, {sections:2d} hull sections: "
                f"{wall:7.2f} s wall, {n / wall:7.1f} runs per s, {n * duration / wall:8.0f} simulated s per wall s",
                flush=True,
            )


def warm_study(out: Path, cwd: Path, env: dict | None = None) -> None:
    """A 2-draw scripts/study, untimed, before a timed one: a run after an edit to any kernel source
    compiles every kernel in each worker (a timed row would then be mostly compilation: 66 against
    34 s on 2026-12-22, 102.8 against 44.2 s on 2026-12-24)."""
    import subprocess

    cmd = [
        sys.executable,
        "-m",
        "ll_study.monte_carlo",
        "--draws",
        "2",
        "--out",
        str(out),
        "--no-progress",
        "--no-figures",
    ]
    subprocess.run(cmd, check=True, capture_output=True, cwd=cwd, env=env)


def bench_study(draws: int, workers: int, tmp: Path) -> None:
    """scripts/study --draws N (all registered controllers, the letter's 60 s) on a local Dask
    cluster of `workers` processes, timed end to end (cluster start and figures included)."""
    import subprocess

    from ll_control.core.controllers import CONTROLLERS

    cmd = [sys.executable, "-m", "ll_study.monte_carlo", "--draws", str(draws), "--out", str(tmp / "study")]
    cmd += ["--workers", str(workers), "--no-progress"]
    warm_study(tmp / "study_warm", Path(__file__).resolve().parents[1])
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=Path(__file__).resolve().parents[1])
    wall = time.perf_counter() - t0
    runs = draws * len(CONTROLLERS)
    print(
        f"study         --draws {draws} --workers {workers}, {len(CONTROLLERS)} controllers ({runs} runs of 60 s): "
        f"{wall:6.1f} s wall, {runs / wall:6.1f} runs per s, {runs * 60.0 / wall:7.0f} simulated s per wall s",
        flush=True,
    )


def bench_cores() -> None:
    from ll_control.core.allocation import ThrusterAllocator
    from ll_description.core.vehicle import load_vehicle
    from ll_fusion.core.fusion import LateralLineFusion

    v = load_vehicle()
    fusion = LateralLineFusion(v)
    rng = np.random.default_rng(0)
    p = fusion.hydrostatic + rng.normal(0, 50, 18)
    t = _time_per_call(lambda: fusion.estimate(p), 20000)
    print(
        f"fusion        per sample: median {statistics.median(t) * 1e6:6.1f} us, "
        f"p99 {np.percentile(t, 99) * 1e6:6.1f} us",
        flush=True,
    )
    alloc = ThrusterAllocator(v.thruster_matrix(), *v.thruster_limits())
    taus = rng.normal(0, [3, 8, 1.5], (5000, 3))
    it = iter(taus)
    t = _time_per_call(lambda: alloc.solve(next(it)), len(taus))
    print(f"allocation    per call (active set, ours): median {statistics.median(t) * 1e6:6.1f} us", flush=True)
    try:
        from scipy.optimize import lsq_linear
    except ImportError:
        return
    lo, hi = v.thruster_limits()
    B = v.thruster_matrix()
    A = np.vstack([B, np.sqrt(1e-9) * np.eye(5)])
    it = iter(taus[:500])
    t = _time_per_call(lambda: lsq_linear(A, np.concatenate([next(it), np.zeros(5)]), bounds=(lo, hi)), 500)
    print(f"allocation    per call (scipy lsq_linear):  median {statistics.median(t) * 1e6:6.1f} us", flush=True)


def _run_wall(bag: Path) -> float | None:
    """The sim's `run_wall_s` in a recorded run (its last /diagnostics status); None if it has none."""
    from ll_experiment.hil import last_counters

    value = last_counters(bag, "sim_node").get("run_wall_s")
    return float(value) if value is not None else None


def bench_graph(duration: float, tmp: Path) -> None:
    """The 60 s scenario through the node graph in lockstep, against the offline loop in the same run."""
    from ll_experiment.graph_runner import run_graph

    run_offline("rise_ll", Scenario(duration=1.0))  # the kernels loaded
    t0 = time.perf_counter()
    run_offline("rise_ll", Scenario(duration=duration))
    offline = time.perf_counter() - t0
    for composed in (False, True):
        t0 = time.perf_counter()
        run_graph("rise_ll", Scenario(duration=duration), tmp / f"graph_{composed}", _domain(), composed=composed)
        graph = time.perf_counter() - t0
        print(
            f"graph         rise_ll lockstep{', composed' if composed else ''}, {duration:.0f} s simulated in "
            f"{graph:6.2f} s wall (start-up included): {duration / graph:5.1f} simulated s per wall s; "
            f"{graph / offline:5.1f}x the offline loop's {offline:.2f} s",
            flush=True,
        )
        run = _run_wall(tmp / f"graph_{composed}" / "bag")
        if run is not None:
            print(
                f"graph           of which the lockstep itself (the sim's first sample to its last): {run:6.2f} s, "
                f"{duration / run:5.1f} simulated s per wall s; the rest ({graph - run:5.2f} s) the domain check, "
                "the processes' start, the graph's settling, the drain and the stop",
                flush=True,
            )
    # The cost of the no-loss lockstep: in a baseline run nothing else waits for the fusion.
    walls = {}
    for wait in (False, True):
        t0 = time.perf_counter()
        run_graph(
            "rise_baseline",
            Scenario(duration=duration),
            tmp / f"graph_wait_{wait}",
            domain_id=_domain(),
            extra={"sim_node": {"wait_for_fusion": wait}},
            require_complete=wait,
        )
        walls[wait] = time.perf_counter() - t0
    print(
        f"graph         rise_baseline lockstep, {duration:.0f} s: {walls[True]:6.2f} s wall waiting for the fusion "
        f"(no-loss), {walls[False]:6.2f} s without: cost {100 * (walls[True] / walls[False] - 1):+.0f} %",
        flush=True,
    )


def _drain_foxglove(log: Path, stop: threading.Event, seen: list) -> None:
    """A viewer for bench_view: waits for live_view's port in its log, connects with the Foxglove
    WebSocket subprotocol, subscribes to every channel and reads everything until stop."""
    import json

    import websockets.sync.client as wsc

    port = None
    while port is None and not stop.is_set():
        m = re.search(r"ws://127\.0\.0\.1:(\d+)", log.read_text() if log.exists() else "")
        port = int(m.group(1)) if m else None
        time.sleep(0.05)
    if port is None:
        return
    with wsc.connect(f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"], open_timeout=30) as ws:
        sub_id = 0
        while not stop.is_set():
            try:
                m = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except Exception:  # the server went away: the run is over
                return
            if isinstance(m, str) and json.loads(m).get("op") == "advertise":  # one or more of these
                subs = []
                for c in json.loads(m)["channels"]:
                    sub_id += 1
                    subs.append({"id": sub_id, "channelId": c["id"]})
                ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif isinstance(m, bytes):
                seen[0] += 1


def bench_view(duration: float, tmp: Path, pairs: int = 2) -> None:
    """The live view's cost to the lockstep graph: rise_ll without live_view, with it (the scene
    recorded) and with its Foxglove server serving a viewer subscribed to every channel, in turns
    (pairs rounds), each the median of its runs."""
    from ll_experiment.graph_runner import run_graph

    configs = {"no view": (False, False), "scene": (True, False), "scene + server + viewer": (True, True)}
    walls: dict[str, list[float]] = {label: [] for label in configs}
    messages = []
    for k in range(pairs):
        for label, (view, serve) in configs.items():
            out = tmp / f"view_{k}_{label.replace(' ', '_').replace('+', '')}"
            stop, seen = threading.Event(), [0]
            viewer = None
            if serve:
                viewer = threading.Thread(target=_drain_foxglove, args=(out / "logs" / "live_view.log", stop, seen))
                viewer.start()
            t0 = time.perf_counter()
            try:
                run_graph("rise_ll", Scenario(duration=duration), out, domain_id=_domain(), view=view, serve=serve)
            finally:
                walls[label].append(time.perf_counter() - t0)
                stop.set()
                if viewer is not None:
                    viewer.join(10)
                    messages.append(seen[0])
    base = float(np.median(walls["no view"]))
    for label, w in walls.items():
        m = float(np.median(w))
        print(
            f"view          rise_ll lockstep {duration:.0f} s, {label:24s}: {m:6.2f} s wall (runs {', '.join(f'{x:.1f}' for x in w)}), "
            f"{100 * (m / base - 1):+5.1f} % against no view",
            flush=True,
        )
    print(f"view          the viewer received {', '.join(map(str, messages))} messages per run", flush=True)


def _domain() -> int:
    return 10 + os.getpid() % 90


def bench_latency_and_recorder(tmp: Path) -> None:
    """Pressure sample -> wrench latency through fusion_node (wall clock, one machine), and the
    recorder's dropped messages at 1 kHz."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import PointCloud2

    from ll_common.qos import DATA_QOS
    from ll_common.time_checks import ns_stamp
    from ll_description.core.vehicle import load_vehicle
    from ll_experiment.graph_runner import Graph
    from ll_fusion.core.fusion import LateralLineFusion
    from ll_recording.bag import iter_raw
    from ll_sensors.cloud_msg import pressure_cloud_msg

    v = load_vehicle()
    dom = _domain()
    os.environ["ROS_DOMAIN_ID"] = str(dom)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    rclpy.init()
    node = rclpy.create_node("bench")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    sent: dict[int, float] = {}
    lat: list[float] = []
    node.create_subscription(
        WrenchStamped,
        LL_WRENCH.resolved(),
        lambda m: lat.append(
            time.perf_counter() - sent.pop(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, np.nan)
        ),
        DATA_QOS,
    )
    pub = node.create_publisher(PointCloud2, PRESSURE.resolved(), DATA_QOS)
    pc = pressure_cloud_msg(
        ns_stamp(0),
        "base_link",
        v.port_positions(),
        LateralLineFusion(v).hydrostatic,
        np.ones(v.n_modules),
        v.module_ids,
        None,
    )
    with Graph(dom, tmp / "latency") as g:
        g.start("ll_fusion", "fusion_node", {"max_age": 0.0})
        g.start(
            "ll_recording", "recorder", {"output": str(tmp / "rec"), "topics": ["/bench:sensor_msgs/msg/PointCloud2"]}
        )
        end = time.monotonic() + 30
        while (pub.get_subscription_count() < 1 or node.count_subscribers("/bench") < 1) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        time.sleep(0.5)
        for k in range(1, 1001):  # 10 s of samples at 100 Hz
            t_ns = k * 10_000_000
            pc.header.stamp = ns_stamp(t_ns)
            sent[t_ns] = time.perf_counter()
            pub.publish(pc)
            deadline = time.perf_counter() + 0.01
            while time.perf_counter() < deadline:
                ex.spin_once(timeout_sec=max(0.0, deadline - time.perf_counter()))
        a = np.array([x for x in lat if np.isfinite(x)]) * 1e6
        print(
            f"latency       pressure sample -> lateral_line/wrench (fusion_node, {a.size} samples): "
            f"median {np.median(a):6.0f} us, p99 {np.percentile(a, 99):6.0f} us",
            flush=True,
        )
        bench_pub = node.create_publisher(PointCloud2, "/bench", DATA_QOS)
        end = time.monotonic() + 10
        while bench_pub.get_subscription_count() < 1 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        n = 5000
        t_next = time.perf_counter()
        for k in range(n):  # 5 s at 1 kHz
            pc.header.stamp = ns_stamp((k + 1) * 1_000_000)
            bench_pub.publish(pc)
            t_next += 0.001
            while time.perf_counter() < t_next:
                pass
        time.sleep(1.0)
        g.stop("recorder")
    got = sum(1 for topic, *_ in iter_raw(tmp / "rec") if topic == "/bench")
    print(f"recorder      {n} PointCloud2 at 1 kHz: {got} recorded, {n - got} dropped", flush=True)
    node.destroy_node()


def bench_driver(tmp: Path) -> None:
    """module_driver on the emulated bus: decoder throughput, and frame -> cloud latency."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import PointCloud2

    from ll_common.qos import DATA_QOS
    from ll_experiment.graph_runner import Graph
    from ll_sensors.core.wire import FrameDecoder, encode

    rng = np.random.default_rng(0)
    data = b"".join(encode(k, k * 10_000, rng.integers(1638, 14746, 18)) for k in range(20000))
    dec = FrameDecoder(18)
    t0 = time.perf_counter()
    for i in range(0, len(data), 4096):
        dec.feed(data[i : i + 4096])
    dt = time.perf_counter() - t0
    print(
        f"driver        decoder: {dec.stats.frames / dt:8.0f} frames/s ({dt / dec.stats.frames * 1e6:.1f} us per frame)",
        flush=True,
    )
    dom = _domain()
    os.environ["ROS_DOMAIN_ID"] = str(dom)
    if not rclpy.ok():
        rclpy.init()
    node = rclpy.create_node("bench_driver")
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    arrivals: list[tuple[int, float]] = []
    node.create_subscription(
        PointCloud2,
        PRESSURE.resolved(),
        lambda m: arrivals.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, time.time())),
        DATA_QOS,
    )
    link = tmp / "ttyLL0"
    with Graph(dom, tmp / "driver") as g:
        # bus timestamps on the wall clock's epoch: stamp = bus time, so latency = arrival - stamp
        g.start(
            "ll_sim",
            "module_emulator",
            ros=False,
            extra=["--link", str(link), "--seconds", "10", "--start-delay", "2", "--wall-clock"],
        )
        g.start("ll_sensors", "module_driver", {"port": str(link), "stamp": "bus"})
        end = time.monotonic() + 40
        while time.monotonic() < end and g.alive("module_emulator"):
            ex.spin_once(timeout_sec=0.05)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.05)
    if arrivals:
        lat = np.array([a - t * 1e-9 for t, a in arrivals]) * 1e6
        span = (arrivals[-1][1] - arrivals[0][1]) or 1.0
        print(
            f"driver        {len(arrivals)} clouds, {len(arrivals) / span:5.0f} per s; frame written -> cloud received: "
            f"median {np.median(lat):6.0f} us, p99 {np.percentile(lat, 99):6.0f} us",
            flush=True,
        )
    node.destroy_node()


def bench_chain(frames: int = 5000) -> None:
    """The composed vehicle's per-frame CPU (ll_devtools.chain), in its own process: its nodes take
    their parameters from that process's arguments."""
    import subprocess

    out = subprocess.run([sys.executable, "-m", "ll_devtools.chain", str(frames)], capture_output=True, text=True)
    lines = [line for line in out.stdout.splitlines() if line.startswith("chain")]
    print(*(lines or [f"chain         failed ({out.returncode}): {out.stderr.strip().splitlines()[-1:]}"]), sep="\n")


def bench_vehicle(
    tmp: Path,
    seconds: float,
    composed: bool = False,
    extra: tuple[str, ...] = (),
    launch_args: dict | None = None,
    executor: str | None = None,
) -> None:
    """vehicle.launch.xml's graph in real time: module_emulator writes a frame every 10 ms (wall-clock
    bus time), module_driver -> fusion_node -> controller_node (input_sync wrench: each wrench is
    answered at once with the newest odom), as three processes or (composed) as one (composed:=true,
    ll_bringup's vehicle). A navigation stub here publishes odom at 100 Hz on its own wall-clock
    timer, as the vehicle's navigation does; each command carries its frame's stamp, so latency =
    command received - frame written. A deadline miss: a frame written whose command did not come
    within one period (10 ms), or never. executor: the vehicle's LL_EXECUTOR instead of the launch
    file's (events), e.g. single."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    from ll_bringup.launch_xml import load_launch
    from ll_common.messages import odometry_msg
    from ll_common.qos import DATA_QOS
    from ll_common.time_checks import ns_stamp
    from ll_experiment.graph_runner import Graph, share

    dom = _domain()
    os.environ["ROS_DOMAIN_ID"] = str(dom)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if not rclpy.ok():
        rclpy.init()
    node = rclpy.create_node("bench_vehicle")
    ex = EventsExecutor()  # the stub's receive time is in every figure: the vehicle's executor
    ex.add_node(node)
    odom_pub = node.create_publisher(
        __import__("nav_msgs.msg", fromlist=["Odometry"]).Odometry, ODOM.resolved(), DATA_QOS
    )
    got: dict[int, float] = {}  # command stamp -> its arrival (wall, s)
    to_wrench: list[float] = []  # frame written -> wrench received [s]
    fused: set[int] = set()  # frame stamps (each wrench carries its frame's)

    def on_wrench(m: WrenchStamped) -> None:
        fused.add(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
        to_wrench.append(time.time() - (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9))

    def on_command(m: JointState) -> None:
        got.setdefault(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, time.time())

    def navigation() -> None:
        odom_pub.publish(
            odometry_msg(ns_stamp(time.time_ns()), "odom", "base_link", [0.0, 0.0, math.pi / 2], [0.0] * 3, -1.0)
        )

    node.create_subscription(WrenchStamped, LL_WRENCH.resolved(), on_wrench, DATA_QOS)
    node.create_subscription(JointState, COMMAND.resolved(), on_command, DATA_QOS)
    link = tmp / "ttyLLv"
    desc = load_launch(
        share("ll_bringup", "launch/vehicle.launch.xml"),
        {"port": str(link), "composed": str(composed).lower(), **(launch_args or {})},
    )
    with Graph(dom, tmp / ("vehicle_composed" if composed else "vehicle")) as g:
        for spec in desc.nodes:
            if spec.exec == "vehicle":  # bus timestamps on the wall clock's epoch: latency = arrival - stamp
                spec.extra_ros_args += ["-p", "module_driver:stamp:=bus", *extra]
            if executor:
                spec.env["LL_EXECUTOR"] = executor
            g.start_node(spec, {"stamp": "bus"} if spec.name == "module_driver" else None)
        matched_by = time.monotonic() + 120
        while node.count_subscribers(ODOM.resolved()) < 1 or node.count_publishers(COMMAND.resolved()) < 1:
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() > matched_by:
                print(
                    f"vehicle       {'composed' if composed else 'three processes'}: the graph never came up "
                    f"(120 s); see {g.log_dir}",
                    flush=True,
                )
                node.destroy_node()
                return
        node.create_timer(0.01, navigation)
        from .faults import PortWatch

        ports = PortWatch(dom)  # a port regenerated during the run loses a writer's messages (docs/faults.md)
        g.start(
            "ll_sim",
            "module_emulator",
            ros=False,
            extra=["--link", str(link), "--seconds", str(seconds), "--start-delay", "2", "--wall-clock"],
        )
        end = time.monotonic() + seconds + 120
        while time.monotonic() < end and g.alive("module_emulator"):
            ex.spin_once(timeout_sec=0.05)
        stop = time.monotonic() + 2
        while time.monotonic() < stop:
            ex.spin_once(timeout_sec=0.05)
        sent = int((g.log_dir / "module_emulator.log").read_text().split("sent ")[-1].split(" ")[0])
        ports.poll()  # one look at the end: not a watch's 20 ms polls, which would load the vehicle's cores
        n_regenerated = len(ports.regenerated())
    stamps = sorted(fused & set(got))  # commands for a frame (not the fallback's, on odom alone)
    lat = np.array([got[f] - f * 1e-9 for f in stamps]) * 1e3
    misses = sent - int(np.sum(lat <= 10.0))  # late, or never answered
    warm = lat[100:] if lat.size > 200 else lat  # the first second: DDS matching, first-call imports
    late = int(np.sum(warm > 10.0))  # after the first second (frames never answered: _gaps below says when)
    what = "composed (one process)" if composed else "three processes"
    what += "".join(f", {k}:={v}" for k, v in (launch_args or {}).items())
    what += f", LL_EXECUTOR={executor}" if executor else ""
    print(
        f"vehicle       {what}, {seconds:.0f} s at 100 Hz, {sent} frames written, {len(to_wrench)} wrenches, "
        f"{lat.size} commands; frame -> thrusters/command: median {np.median(warm):.2f} ms, "
        f"p99 {np.percentile(warm, 99):.2f} ms, max {warm.max():.2f} ms; deadline (10 ms) misses {misses} "
        f"({late} late after the first second, {sent - lat.size} never answered)",
        flush=True,
    )
    print(f"vehicle         {_gaps(sorted(fused), sorted(set(got)))}; shared-memory ports regenerated: {n_regenerated}")
    first = lat[:100]
    if first.size:
        slow = np.flatnonzero(first > 10.0)
        print(
            f"vehicle         the first second: worst {first.max():.2f} ms (frame {int(np.argmax(first))}); "
            f"frames over 10 ms: {', '.join(f'{k} ({first[k]:.1f} ms)' for k in slow) or 'none'}",
            flush=True,
        )
    a = np.array(to_wrench[100:] if len(to_wrench) > 200 else to_wrench) * 1e3
    print(
        f"vehicle         frame -> lateral_line/wrench (driver, fusion): median {np.median(a):.2f} ms, "
        f"p99 {np.percentile(a, 99):.2f} ms",
        flush=True,
    )
    node.destroy_node()


def _gaps(wrenches: list[int], commands: list[int], period_ns: int = 10_000_000) -> str:
    """Where frames went missing: runs of frames (period apart) between the wrenches the stub got,
    and of wrenches without their command; each as its count, the longest run and when (s after
    the first wrench). Losses in a few long runs point at a stall, spread ones at the path."""

    def runs(missing: list[int]) -> str:
        if not missing:
            return "none"
        starts, lengths = [missing[0]], [1]
        for a, b in zip(missing, missing[1:]):
            if b - a <= period_ns * 3 // 2:
                lengths[-1] += 1
            else:
                starts.append(b)
                lengths.append(1)
        k = int(np.argmax(lengths))
        t = (starts[k] - wrenches[0]) * 1e-9 if wrenches else 0.0
        return f"{len(missing)} in {len(lengths)} runs (longest {lengths[k]} frames, at {t:.1f} s)"

    no_wrench = []
    for a, b in zip(wrenches, wrenches[1:]):
        no_wrench += list(range(a + period_ns, b - period_ns // 2, period_ns))
    have = set(commands)
    return f"frames without a wrench: {runs(no_wrench)}; wrenches without a command: {runs([w for w in wrenches if w not in have])}"


@contextlib.contextmanager
def study_beside(tmp: Path):
    """`scripts/study --draws 200 --workers 2` in a loop, in its own process group, for as long as
    the block runs (the load the vehicle's computer may carry); stopped, group and all, after it."""
    import signal
    import subprocess

    out = tmp / "study_beside"
    loop = (
        f"while true; do rm -rf {out}; {sys.executable} -m ll_study.monte_carlo --draws 200 --workers 2 "
        f"--out {out} >/dev/null 2>&1; done"
    )
    proc = subprocess.Popen(["bash", "-c", loop], start_new_session=True)
    print("vehicle       with scripts/study --draws 200 --workers 2 running beside it, in a loop", flush=True)
    time.sleep(10.0)  # the workers up and busy
    try:
        yield
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def baseline_tree(ref: str, into: Path) -> Path:
    """The source tree of git REF (src/ only), unpacked under `into`; its packages' paths."""
    import subprocess

    from .source_tree import REPO

    sha = subprocess.run(["git", "-C", str(REPO), "rev-parse", ref], check=True, capture_output=True, text=True)
    root = into / f"base_{sha.stdout.strip()[:12]}"
    if not root.exists():
        root.mkdir(parents=True)
        archive = subprocess.run(["git", "-C", str(REPO), "archive", ref, "src"], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(root)], input=archive.stdout, check=True)
    return root


def run_against(ref: str, group: str, args, tmp: Path) -> None:
    """One in-process group on REF's tree, in a subprocess that imports only REF's packages
    (its own bench module: the same measurement, the code before), printed as 'before: ...'."""
    import subprocess

    root = baseline_tree(ref, tmp)
    pkgs = sorted(str(p.parent) for p in (root / "src").glob("*/package.xml"))
    keep = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and "/ll_" not in p]
    # REF reads its own share files (the vehicle YAML of its day), not this tree's install
    ament = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p and "/ll_" not in p]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(pkgs + keep), "LL_REPO": str(root)}
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(ament)
    if group == "study" and (root / "src/ll_description/ll_description/core/kernels.py").exists():
        # REF's kernels compiled into its fresh tree first (its own bench may not warm them): the
        # row compares the code, not a cold cache with a warm one
        warm_study(tmp / "study_warm_ref", root, env)
    cmd = [sys.executable, "-m", "ll_devtools.bench", "--only", group, "--duration", str(args.duration)]
    cmd += ["--batch-seconds", str(args.batch_seconds)]
    if group == "study":
        cmd += ["--study-draws", str(args.study_draws), "--study-workers", str(args.study_workers)]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=root)
    for line in out.stdout.splitlines()[1:]:
        print(f"before {ref[:10]}: {line}", flush=True)
    if out.returncode:
        print(f"before {ref[:10]}: failed ({out.returncode}): {out.stderr.strip().splitlines()[-1:]}", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="scripts/bench", description=__doc__)
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per offline run")
    ap.add_argument(
        "--only",
        choices=[
            "offline",
            "cores",
            "batch",
            "gridded",
            "study",
            "graph",
            "view",
            "latency",
            "driver",
            "chain",
            "vehicle",
        ],
        help="run one group only",
    )
    ap.add_argument("--batch-seconds", type=float, default=10.0, help="simulated seconds per run of the batch figures")
    ap.add_argument("--study-draws", type=int, default=1000, help="draws of the timed scripts/study run")
    ap.add_argument("--study-workers", type=int, default=2, help="local Dask workers of the timed scripts/study run")
    ap.add_argument("--view-seconds", type=float, default=20.0, help="simulated seconds per run of the view figures")
    ap.add_argument(
        "--vehicle-seconds", type=float, default=600.0, help="length of the real-time vehicle loop (10 minutes)"
    )
    ap.add_argument(
        "--vehicle-load",
        choices=["none", "study"],
        default="none",
        help="study: `scripts/study --draws 200 --workers 2` runs in a loop beside the vehicle rows",
    )
    ap.add_argument(
        "--vehicle-rt-priority", type=int, default=0, help="the vehicle rows' rt_priority:= (SCHED_FIFO; 0: off)"
    )
    ap.add_argument("--vehicle-cpus", default="", help="the vehicle rows' cpus:= (e.g. 1; empty: any)")
    ap.add_argument(
        "--vehicle-cpu-latency",
        default="",
        help="the vehicle rows' cpu_latency:= [us] (/dev/cpu_dma_latency, e.g. 0: idle CPUs poll; empty: off)",
    )
    ap.add_argument("--vehicle-composed-only", action="store_true", help="the composed vehicle row only")
    ap.add_argument(
        "--vehicle-executor",
        choices=["events", "single"],
        help="the vehicle's executor (LL_EXECUTOR) instead of vehicle.launch.xml's (events)",
    )
    ap.add_argument(
        "--against",
        metavar="REF",
        help="also run the in-process rows (cores, offline, batch) and the study on git REF's code, in this run, "
        "each right after this tree's (e.g. the commit before an issue's work)",
    )
    args = ap.parse_args(argv)
    print(f"bench: {time.strftime('%Y-%m-%d %H:%M')}, python {sys.version.split()[0]}, numpy {np.__version__}")
    with tempfile.TemporaryDirectory(prefix="ll_bench_") as tmp:
        for group, run in (
            ("cores", bench_cores),
            ("offline", lambda: bench_offline(args.duration)),
            ("batch", lambda: bench_batch(args.batch_seconds)),
        ):
            if args.only in (None, group):
                run()
                if args.against:
                    run_against(args.against, group, args, Path(tmp))
    with tempfile.TemporaryDirectory(prefix="ll_bench_") as tmp:
        if args.only in (None, "gridded"):
            bench_gridded(args.duration, Path(tmp))
        if args.only in (None, "study"):
            bench_study(args.study_draws, args.study_workers, Path(tmp))
            if args.against:
                run_against(args.against, "study", args, Path(tmp))
        if args.only in (None, "graph"):
            bench_graph(args.duration, Path(tmp))
        if args.only in (None, "view"):
            bench_view(args.view_seconds, Path(tmp))
        if args.only in (None, "latency"):
            bench_latency_and_recorder(Path(tmp))
        if args.only in (None, "driver"):
            bench_driver(Path(tmp))
        if args.only in (None, "chain"):
            bench_chain()
        if args.only in (None, "vehicle"):
            # only the settings asked for (the others keep vehicle.launch.xml's defaults: off)
            rt = {
                k: v
                for k, v in (
                    ("rt_priority", str(args.vehicle_rt_priority) if args.vehicle_rt_priority else ""),
                    ("cpus", args.vehicle_cpus),
                    ("cpu_latency", args.vehicle_cpu_latency),
                )
                if v != ""
            }
            with study_beside(Path(tmp)) if args.vehicle_load == "study" else contextlib.nullcontext():
                for composed in [True] if args.vehicle_composed_only else [False, True]:
                    bench_vehicle(
                        Path(tmp), args.vehicle_seconds, composed, launch_args=rt, executor=args.vehicle_executor
                    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
