"""The letter's run through both drivers in real time (scripts/reproduce --hil): the vehicle stack of
vehicle.launch.xml, unchanged (module_driver, fusion, controller, thruster_driver, recorder, on
the wall clock), on the two emulated buses of the sim's hil mode (ll_sim.hil_buses). The sim holds
the vehicle at its initial state until the run's start stamp (the controller's reference_start),
while the stack starts and the thruster driver is armed (thruster_arm); from then on the physics
runs on the wall clock under the thrust the emulated electronics give.

The bag is the vehicle's: every topic the stack publishes, and the sim's odom, imu/data and true
wrench. The held ticks before the start are recorded too; the report takes the samples from the
start on (t = stamp - start)."""

from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import numpy as np

from ll_bringup.launch_xml import load_launch
from ll_common.diagnostics import NOT_RECEIVED_KEY
from ll_common.interfaces import (
    COMMAND,
    DIAGNOSTICS,
    HARDWARE_TOPICS,
    IMU,
    LL_WRENCH,
    ODOM,
    PRESSURE,
    TOPICS,
    TRUE_WRENCH,
    Topic,
)
from ll_recording.bag import iter_raw

from .bag_series import records_from_bag
from .graph_runner import Graph, check_domain, executable, recorded_counts, ros_env, share
from .scenario import Scenario, run_configuration

# The nodes of vehicle.launch.xml that publish (the recorder aside), by their names in the topic table.
STACK = ("module_driver", "fusion_node", "controller_node", "thruster_driver")


def stack_topics() -> list[Topic]:
    """Every topic the vehicle stack publishes, from the topic table (/diagnostics aside: every
    node writes it from its start, before the sim waits for anything; what a node said before the
    recorder's reader matched it reaches the bag from its writer's transient-local history; the
    recorder does not count it)."""
    return [
        t
        for t in TOPICS + HARDWARE_TOPICS
        if t is not DIAGNOSTICS and any(set(STACK) & set(re.findall(r"\w+", p)) for p in t.publishers)
    ]


def sim_wait_for() -> list[str]:
    """The HIL sim's wait_for: the recorder and the stack's readers of what the sim publishes, and
    a writer of each topic the stack publishes. With wait_for_recorder, the sim sends its first
    frame when the recorder's own reader has matched each of those writers too: a writer the
    recorder has not matched loses its first samples to the bag (the fusion's covariance, the
    controller's reference and control wrench publish from the first frame on, as its wrench
    and command do)."""
    subscribers = {ODOM: 2, IMU: 2, TRUE_WRENCH: 1}  # the recorder and the stack's readers
    return [f"{t.name}:0:{n}" for t, n in subscribers.items()] + [f"{t.name}:1:0" for t in stack_topics()]


def last_counters(bag: Path, node: str) -> dict[str, str]:
    """The key/values of a node's last /diagnostics status recorded in a bag."""
    from rosbags.highlevel import AnyReader

    out: dict[str, str] = {}
    with AnyReader([Path(bag)]) as r:
        conns = [c for c in r.connections if c.topic == DIAGNOSTICS.resolved("")]
        for c, _, raw in r.messages(connections=conns):
            for st in r.deserialize(raw, c.msgtype).status:
                if st.name == node:
                    out = {kv.key: kv.value for kv in st.values}
    return out


def _count_from(bag: Path, topic: str, start_ns: int) -> int:
    """Messages of a stamped topic whose stamp is at or after start_ns (the log time is the stamp)."""
    return sum(1 for t, _ty, log_ns, _ in iter_raw(bag) if t == topic and log_ns >= start_ns)


def _wait_settled(bag: Path, timeout: float, quiet: float = 1.0) -> None:
    """Until the recorder's counts of the run's topics (metadata.yaml, rewritten every 0.2 s) stop
    changing for `quiet` s (the diagnostics and the thruster telemetry go on while the stack runs)."""
    topics = [t.resolved("") for t in (ODOM, IMU, TRUE_WRENCH, PRESSURE, LL_WRENCH, COMMAND)]
    end = time.monotonic() + timeout
    last, since = None, time.monotonic()
    while time.monotonic() < end:
        counts = [recorded_counts(bag).get(t, 0) for t in topics]
        if counts != last:
            last, since = counts, time.monotonic()
        elif time.monotonic() - since >= quiet:
            return
        time.sleep(0.1)


def run_hil(
    controller: str,
    scenario: Scenario,
    out_dir: Path,
    domain_id: int,
    warmup: float = 20.0,
    timeout: float = 600.0,
    progress=None,
    composed: bool = False,
) -> tuple[Path, dict]:
    """One HIL run, recorded to out_dir/bag; returns the bag and the run's figures (the loop's
    latency, the held ticks, what was published and what the bag holds). composed: the launch's
    composed:=true (module driver, fusion and controller in one process). Raises RuntimeError
    naming the log to read when a node fails, the arming is refused or the bag is short."""
    out_dir = Path(out_dir)
    bag, links = out_dir / "bag", out_dir / "links"
    if bag.exists():
        raise FileExistsError(f"{bag} exists: choose another --out or remove it")
    check_domain(domain_id)
    links.mkdir(parents=True, exist_ok=True)
    module_link, thruster_link = links / "module_bus", links / "thruster_bus"
    start = round(time.time() + warmup, 2)  # on the control period's 10 ms grid
    start_ns = int(round(start * 1e9))
    cfg = run_configuration(scenario, controller)
    common = {"vehicle_config": scenario.vehicle_path or ""}
    desc = load_launch(
        share("ll_bringup", "launch/vehicle.launch.xml"),
        {
            "port": str(module_link),
            "thruster_port": str(thruster_link),
            "record": str(bag),
            "controller": controller,
            "reference_start": repr(float(start)),
            "composed": "true" if composed else "false",
        },
    )
    overrides = {
        "controller_node": dict(common, **cfg["controller_node"]),
        "fusion_node": dict(common, **cfg["fusion_node"]),
        "thruster_driver": dict(common),
        "recorder": {"metadata_period": 0.2},
    }
    if composed:  # one process: each node's parameters under its name, as the run configuration's
        import yaml

        (out_dir / "logs").mkdir(parents=True, exist_ok=True)
        layer = out_dir / "logs" / "vehicle.params.yaml"
        by_node = {n: overrides.pop(n) for n in ("controller_node", "fusion_node")}
        layer.write_text(yaml.safe_dump({f"/**/{n}": {"ros__parameters": ps} for n, ps in by_node.items()}))
        overrides["vehicle"] = layer
    sim = dict(
        common,
        **cfg["sim_node"],
        mode="hil",
        module_link=str(module_link),
        thruster_link=str(thruster_link),
        start_stamp=float(start),
        thruster_log=str(out_dir / "thruster_bus.jsonl"),
        wait_for=sim_wait_for(),
        wait_for_recorder="recorder",
        settle_time=1.0,
        startup_timeout=max(1.0, warmup - 1.0),
    )
    with Graph(domain_id, out_dir / "logs") as g:
        g.start("ll_sim", "sim_node", sim)  # first: it creates the two ports the drivers open
        for node in desc.nodes:
            g.start_node(node, overrides.get(node.name))

        def arm(before_start: float) -> None:
            r = subprocess.run(
                [str(executable("ll_thrusters", "thruster_arm")), "--timeout", f"{max(0.5, before_start):.2f}"],
                env=ros_env(domain_id),
                capture_output=True,
                text=True,
            )
            with open(out_dir / "logs" / "thruster_arm.log", "a") as f:
                f.write(r.stdout + r.stderr)
            if r.returncode != 0:
                raise RuntimeError(
                    f"HIL {controller}: the thruster driver was not armed before the start ({r.stderr.strip()}); "
                    f"see {out_dir / 'logs'}"
                )

        arm(max(1.0, start - time.time() - 1.0))  # the first: at least 1 s to ask, as before
        # An operator arms again when the stack is steady: a stream gone stale during the warm-up (a
        # loaded machine's first seconds: commands 0.1 s old) disarms the driver, as its fail-safe must
        # (CI: "disarmed: 5 commands refused in a row" 70 ms after the arming, then "not armed at
        # start_stamp"); so the bench arms again 6 s before the start (a no-op when still armed; a new
        # thruster_arm process takes 1-2 s to discover the service here).
        if start - time.time() > 6.0:  # else the first arming was itself within the last 6 s
            time.sleep(max(0.0, start - time.time() - 6.0))
            arm(start - time.time() - 0.5)
        proc = g.procs["sim_node"]
        t0 = last = time.monotonic()
        while proc.poll() is None:
            for name in [n for n in g.procs if n != "sim_node"]:
                if not g.alive(name):
                    raise RuntimeError(
                        f"{name} exited early (code {g.procs[name].returncode}); see {out_dir / 'logs' / (name + '.log')}"
                    )
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"HIL run of {controller} exceeded {timeout} s")
            if progress is not None and time.monotonic() - last > 5.0:
                last = time.monotonic()
                progress(time.monotonic() - t0)
            time.sleep(0.05)
        if proc.returncode != 0:
            raise RuntimeError(
                f"sim_node (hil) failed (code {proc.returncode}); see {out_dir / 'logs' / 'sim_node.log'}"
            )
        _wait_settled(bag, timeout=30.0)  # the last messages in flight reach the bag
        g.stop_all(["controller_node", "thruster_driver", "fusion_node", "module_driver", "recorder"])
    sim_c, rec_c = last_counters(bag, "sim_node"), last_counters(bag, "recorder")
    counts = recorded_counts(bag)
    steps, held = int(sim_c.get("steps", 0)), int(sim_c.get("held_ticks", 0))
    info = {
        "start_stamp": start,
        "held_ticks": held,
        "samples": steps,
        "odom_published": held + steps,
        "odom_recorded": counts.get(ODOM.resolved(""), 0),
        "frames_sent": int(sim_c.get("frames_sent", 0)),
        "clouds_recorded": counts.get(PRESSURE.resolved(""), 0),
        "commands_in_run": _count_from(bag, COMMAND.resolved(""), start_ns),
        "not_received_by_recorder": int(rec_c.get("not_received", 0)),
        "not_received_by_topic": {
            k[len(NOT_RECEIVED_KEY) :]: int(v) for k, v in rec_c.items() if k.startswith(NOT_RECEIVED_KEY)
        },
        "late_ticks": int(sim_c.get("late_ticks", 0)),
        **{k: float(sim_c[k]) for k in sim_c if k.startswith("latency_")},
        "deadline_misses": int(sim_c.get("deadline_misses", -1)),
        "commands_seen": int(sim_c.get("commands_seen", 0)),
    }
    return bag, info


def hil_records(bag: Path, start: float, period: float = 0.01) -> dict[str, np.ndarray]:
    """The run's records from its start on, t = stamp - start; the cloud and the lateral-line
    wrench matched to the odom within half a period (their stamps are the module bus's)."""
    rec = records_from_bag(bag, bus_tolerance_ns=int(period * 0.5e9))
    keep = rec["t"] >= start - 1e-6
    out = {k: v[keep] for k, v in rec.items()}
    out["t"] = out["t"] - start
    return out


def lost(info: dict) -> list[str]:
    """What the HIL bag lacks of what was published (empty: nothing lost)."""
    out = []
    if info["odom_recorded"] != info["odom_published"]:
        out.append(f"odom {info['odom_recorded']} of {info['odom_published']}")
    if info["clouds_recorded"] != info["frames_sent"]:
        out.append(f"clouds {info['clouds_recorded']} of {info['frames_sent']} module frames")
    if info["not_received_by_recorder"]:
        by_topic = ", ".join(f"{t} {n}" for t, n in sorted(info.get("not_received_by_topic", {}).items()))
        out.append(f"{info['not_received_by_recorder']} message(s) the recorder counts as not received ({by_topic})")
    return out
