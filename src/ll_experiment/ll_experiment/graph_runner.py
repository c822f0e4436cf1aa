"""Start the node graph as separate processes, exactly as `ros2 run` would (the installed
executables of ros2_ws/install), record it, and stop every process again, also on Ctrl-C."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from ll_bringup.launch_runner import die_with_parent
from ll_bringup.launch_xml import load_launch
from ll_common.interfaces import (
    CLOCK,
    COMMAND,
    CONTROL_WRENCH,
    DIAGNOSTICS,
    IMU,
    LL_WRENCH,
    LL_WRENCH_COV,
    ODOM,
    PRESSURE,
    REFERENCE,
    TRUE_WRENCH,
    VIEW_TOPICS,
    typed_topics,
)
from ll_control.core.controllers import CONTROLLERS
from ll_description.core.share import package_share

from .scenario import Scenario, run_configuration


def installed(pkg: str) -> Path:
    """The install prefix of a package on AMENT_PREFIX_PATH (ros2_ws/install/<pkg> here)."""
    share = package_share(pkg)
    if share.parent.name != "share":
        raise FileNotFoundError(f"package '{pkg}' is not installed: run scripts/setup (colcon build) first")
    return share.parent.parent


class DomainBusy(RuntimeError):
    """Another graph is on the domain: one line naming it and what was seen there."""


_HELD: set[int] = set()  # the domains this process holds (hold_domain): its runs there need no look of their own


def _probe(domain_id: int, wait: float, hold: bool = False) -> list[str]:
    return [sys.executable, "-m", "ll_experiment.domain", "--domain-id", str(domain_id), "--wait", str(wait)] + (
        ["--hold"] if hold else []
    )


def _busy(domain_id: int, out: str) -> DomainBusy:
    seen = "; ".join(out.split("\n")).strip("; ")
    return DomainBusy(f"ROS_DOMAIN_ID {domain_id} is in use by another graph ({seen}): choose another --domain-id")


def check_domain(domain_id: int, wait: float = 20.0) -> None:
    """Refuse (DomainBusy) a domain on which another graph runs: its /clock, one of the graph's
    node names or another runner's hold (a second graph would mix its messages into this one's,
    silently). A domain this process holds (hold_domain) is not looked at again."""
    if domain_id in _HELD:
        return
    r = subprocess.run(
        _probe(domain_id, wait), env=ros_env(domain_id), capture_output=True, text=True, timeout=wait + 30
    )
    if r.returncode == 1:
        raise _busy(domain_id, r.stdout)
    if r.returncode != 0:
        raise RuntimeError(f"the domain probe failed (code {r.returncode}): {r.stderr.strip()[-300:]}")


@contextmanager
def hold_domain(domain_id: int, wait: float = 20.0):
    """check_domain once, then hold the domain until the block ends: the probe stays on it as a
    user (domain.HOLDER), so another runner's check refuses it between this runner's graph runs,
    and this process's runs there skip their own look (5-6 s each: scripts/reproduce's graph runs
    share one). The probe leaves when the block ends, or when this process dies (its stdin closes;
    and PR_SET_PDEATHSIG)."""
    if domain_id in _HELD:
        yield
        return
    proc = subprocess.Popen(
        _probe(domain_id, wait, hold=True),
        env=ros_env(domain_id),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=die_with_parent,
    )
    try:
        ready, _, _ = select.select([proc.stdout], [], [], wait + 30)
        line = proc.stdout.readline() if ready else ""
        if line.strip() != "free":  # the users seen, then its exit (1), or a failure
            try:
                out, err = proc.communicate(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                out, err = proc.communicate()
            if proc.returncode == 1:
                raise _busy(domain_id, line + out)
            raise RuntimeError(f"the domain probe failed (code {proc.returncode}): {err.strip()[-300:]}")
        _HELD.add(domain_id)
        yield
    finally:
        _HELD.discard(domain_id)
        if proc.poll() is None:
            proc.stdin.close()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def count_mismatches(counts: dict[str, int], want: dict[str, int]) -> list[str]:
    """Each topic whose recording does not hold exactly its number of messages (more means another
    writer: a second graph on the domain)."""
    return [f"{t} {counts.get(t, 0)} of {n}" for t, n in want.items() if counts.get(t, 0) != n]


def executable(pkg: str, node: str) -> Path:
    """The executable `ros2 run pkg node` starts."""
    path = installed(pkg) / "lib" / pkg / node
    if not path.is_file():
        raise FileNotFoundError(f"{path} is missing: run scripts/setup (colcon build) first")
    return path


def share(pkg: str, rel: str) -> Path:
    return installed(pkg) / "share" / pkg / rel


def ros_env(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("RCUTILS_LOGGING_BUFFERED_STREAM", "1")
    return env


@dataclass
class Graph:
    """Processes of one run; a context manager that stops them all on exit."""

    domain_id: int
    log_dir: Path
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    expected_dead: set = field(default_factory=set)
    specs: dict = field(default_factory=dict)  # launch-file node specs by name (restarts)
    overrides: dict = field(default_factory=dict)

    def start(
        self,
        pkg: str,
        node: str,
        params: dict | None = None,
        params_files: list[Path] = (),
        name: str | None = None,
        extra: list[str] = (),
        ros: bool = True,
        env: dict[str, str] | None = None,
    ) -> subprocess.Popen:
        """Start an installed executable; ros=False for a plain program (no --ros-args)."""
        name = name or node
        self.log_dir.mkdir(parents=True, exist_ok=True)
        cmd = [str(executable(pkg, node))] + (["--ros-args"] if ros else [])
        for f in params_files:
            cmd += ["--params-file", str(f)]
        if params:
            pf = self.log_dir / f"{name}.params.yaml"
            pf.write_text(yaml.safe_dump({"/**": {"ros__parameters": params}}, sort_keys=False))
            cmd += ["--params-file", str(pf)]
        cmd += list(extra)
        log = open(self.log_dir / f"{name}.log", "ab")  # a restarted node appends
        proc = subprocess.Popen(
            cmd,
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**ros_env(self.domain_id), **(env or {})},
            start_new_session=True,
            preexec_fn=die_with_parent,
        )
        log.close()
        self.procs[name] = proc
        return proc

    def start_node(self, node, override: dict | Path | None = None) -> subprocess.Popen:
        """Start a node of a launch file (ll_bringup.launch_xml.NodeSpec) with the arguments
        `ros2 launch` gives it; `override` adds parameters on top (a last params file: a dict for
        every node of the process, or the path of one keyed by node names)."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        files = []
        for i, layer in enumerate(node.params + ([override] if override else [])):
            if isinstance(layer, dict):
                pf = self.log_dir / f"{node.name}.params{i}.yaml"
                pf.write_text(yaml.safe_dump({"/**": {"ros__parameters": layer}}, sort_keys=False))
                layer = pf
            files.append(layer)
        extra = (["-r", f"__node:={node.name}"] if node.named else []) + ["-r", f"__ns:={node.namespace}"]
        for a, b in node.remaps:
            extra += ["-r", f"{a}:={b}"]
        extra += node.extra_ros_args
        return self.start(node.pkg, node.exec, None, files, name=node.name, extra=extra, env=node.env)

    def alive(self, name: str) -> bool:
        return self.procs[name].poll() is None

    def stop(self, name: str, timeout: float = 10.0) -> int | None:
        p = self.procs.get(name)
        if p is None:
            return None
        self.stop_together([name], timeout)
        return p.poll()

    def stop_together(self, names: list[str], timeout: float = 10.0) -> None:
        """Stop these processes at once: SIGINT to each, then SIGTERM and SIGKILL to those still
        running after timeout, 3 s and 3 s (one stop takes 0.3-0.5 s, mostly the process's own exit)."""
        live = [p for p in (self.procs.get(n) for n in names) if p is not None and p.poll() is None]
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            for p in list(live):
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    live.remove(p)
            end = time.monotonic() + wait
            for p in list(live):
                try:
                    p.wait(max(0.0, end - time.monotonic()))
                    live.remove(p)
                except subprocess.TimeoutExpired:
                    pass
            if not live:
                return

    def stop_all(self, order: list[str] | None = None) -> None:
        for name in (order or []) + [n for n in self.procs if n not in (order or [])]:
            self.stop(name)

    def __enter__(self) -> Graph:
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()


def scenario_params(sc: Scenario, controller: str) -> dict[str, dict]:
    """The node parameters that give the offline loop's run of this scenario: its run configuration
    (scenario.run_configuration), in lockstep, on sim time, with the vehicle it names, recorded by
    a recorder named 'recorder' that the sim waits for."""
    if sc.sensor_overrides or sc.vehicle_overrides or sc.dead_modules:
        raise ValueError(
            "graph runs take the scenario's vehicle from the YAML: no sensor/vehicle overrides, no dead modules"
        )
    common = {"vehicle_config": sc.vehicle_path or ""}
    cfg = run_configuration(sc, controller)
    return {
        # wait_for_recorder: the recorder's own side of each match (docs/decisions.md): under load
        # it matched the fusion's and the controller's writers seconds after they had matched it
        "sim": dict(common, **cfg["sim_node"], mode="lockstep", wait_for_recorder="recorder"),
        # pair_timeout: longer than a node's wait for its readers before its first output (wait_matched,
        # 2 s), so the first odom is not answered by the fallback law while the first wrench waits;
        # shorter than the sim's command_timeout (5 s)
        "controller": dict(common, **cfg["controller_node"], input_sync="exact", pair_timeout=4.0, use_sim_time=True),
        "fusion": dict(common, **cfg["fusion_node"], use_sim_time=True),
    }


def wait_for_list(controller: str) -> list[str]:
    """Graph readiness the sim waits for: every subscriber of the run matched, so nothing is lost."""
    ll = CONTROLLERS[controller].uses_lateral_line
    subscribers = {  # at least: the recorder, and the nodes of the run that read the topic
        COMMAND: 2,
        IMU: 2,
        PRESSURE: 2,
        LL_WRENCH: 2 if ll else 1,
        LL_WRENCH_COV: 1,
        ODOM: 2,
        TRUE_WRENCH: 1,
        CONTROL_WRENCH: 1,
        REFERENCE: 1,
        CLOCK: 3,
    }
    return [f"{t.name}:1:{n}" for t, n in subscribers.items()]


def run_graph(
    controller: str,
    scenario: Scenario,
    out_dir: Path,
    domain_id: int,
    timeout: float = 1800.0,
    progress=None,
    fault=None,
    namespace: str = "",
    require_complete: bool = True,
    extra: dict[str, dict] | None = None,
    view: bool = False,
    serve: bool = False,
    composed: bool = False,
) -> Path:
    """One lockstep run through the node graph, recorded to out_dir/bag. Returns the bag path.
    It fails naming each topic the recording is short of (require_complete; else it waits for the
    recording as long and returns). fault(graph, sample) is called while the sim runs, with the
    number of samples recorded so far (the recorder's /clock count; it stops growing while the
    recorder does not record): scripts/faults fires its faults at sample numbers, not wall times,
    so a loaded machine moves them in time, not in the run. A process the fault means to stop is
    named in graph.expected_dead.
    extra: more parameters per node name, on top of everything else (scripts/bench).
    view: live_view runs beside the graph and its scene is recorded (not waited for: the sim does
    not wait for a viewer); serve: it also serves the run on a Foxglove WebSocket, on a free port
    (its log says which). composed: sim, fusion and controller in one process (sim.launch.xml
    composed:=true, ll_bringup sim_graph), the hand-over between them a direct call."""
    out_dir = Path(out_dir)
    bag = out_dir / "bag"
    if bag.exists():
        raise FileExistsError(f"{bag} exists: choose another --out or remove it")
    params = scenario_params(scenario, controller)
    check_domain(domain_id)
    params["sim"]["wait_for"] = wait_for_list(controller)
    if view:  # the recorder holds every scene too: the sim starts once it has matched live_view's
        params["sim"]["wait_for"] += [f"{t.name}:1:1" for t in VIEW_TOPICS]
    params["sim"]["settle_time"] = 1.5  # graph discovery done; let DDS finish matching the endpoints
    # The graph is the one of sim.launch.xml; the scenario's values and the lockstep's readiness
    # list go on top of each node's parameters from the launch file.
    desc = load_launch(
        share("ll_bringup", "launch/sim.launch.xml"),
        {
            "controller": controller,
            "record": str(bag),
            "duration": repr(float(scenario.duration)),
            "flow": scenario.flow,
            "flow_file": str(scenario.flow_params.get("file", "")) if scenario.flow == "gridded" else "",
            "namespace": namespace,
            "view": "true" if view else "false",
            "serve": "true" if serve else "false",
            "view_port": "0",
            "composed": "true" if composed else "false",
        },
    )
    topics = typed_topics(namespace)  # the recorder subscribes to each, typed, before the sim starts
    recorded = dict(topics)
    if view:
        recorded.update({t.resolved(namespace): t.type for t in VIEW_TOPICS})
    overrides = {
        "sim_node": params["sim"],
        "fusion_node": params["fusion"],
        "controller_node": params["controller"],
        "recorder": {
            "topics": [f"{k}:{v}" for k, v in recorded.items()],
            "metadata_period": 0.2,
        },
    }
    for name, more in (extra or {}).items():
        overrides[name] = {**overrides.get(name, {}), **more}
    parts = ("sim_node", "fusion_node", "controller_node")
    if composed:  # one process of the three nodes: their overrides in one file, a section per node name
        (out_dir / "logs").mkdir(parents=True, exist_ok=True)
        keyed = out_dir / "logs" / "sim_graph.overrides.yaml"
        keyed.write_text(
            yaml.safe_dump({f"/**/{n}": {"ros__parameters": overrides.pop(n)} for n in parts}, sort_keys=False)
        )
        overrides["sim_graph"] = keyed
    with Graph(domain_id, out_dir / "logs") as g:
        g.specs, g.overrides = {node.name: node for node in desc.nodes}, overrides
        for node in desc.nodes:
            g.start_node(node, overrides.get(node.name))
        sim = g.procs["sim_graph" if composed else "sim_node"]
        t0 = time.monotonic()
        last = t0
        while sim.poll() is None:
            for name in ("recorder",) if composed else ("recorder", "fusion_node", "controller_node"):
                if name not in g.expected_dead and not g.alive(name):
                    raise RuntimeError(
                        f"{name} exited early (code {g.procs[name].returncode}); "
                        f"see {out_dir / 'logs' / (name + '.log')}"
                    )
            if time.monotonic() - t0 > timeout:
                raise TimeoutError(f"graph run of {controller} exceeded {timeout} s")
            if progress is not None and time.monotonic() - last > 5.0:
                last = time.monotonic()
                progress(time.monotonic() - t0)
            if fault is not None:
                fault(g, recorded_counts(bag).get(CLOCK.name, 0))
            time.sleep(0.05)
        if sim.returncode != 0:
            name = "sim_graph" if composed else "sim_node"
            raise RuntimeError(f"{name} failed (code {sim.returncode}); see {out_dir / 'logs' / (name + '.log')}")
        # Stop only when the recorder holds every sample of every topic (its metadata.yaml is
        # rewritten every 0.2 s); on a loaded machine the last messages can still be in flight.
        expected = int(round(scenario.duration / scenario.control_period)) + 1
        want = {t: expected for t in topics if t != DIAGNOSTICS.name}
        complete = wait_recorded(bag, want, timeout=30.0)
        time.sleep(0.3)  # anything more still in flight
        wrong = count_mismatches(recorded_counts(bag), want)
        if require_complete and (not complete or wrong):
            raise RuntimeError(
                f"recording of {controller} is not one message per sample: "
                + "; ".join(wrong)
                + (
                    " (more than the samples: another graph on the domain?)"
                    if any(recorded_counts(bag).get(t, 0) > n for t, n in want.items())
                    else f" (fewer: see {out_dir / 'logs' / 'recorder.log'}, which counts what it did not receive)"
                )
            )
        g.stop_together(["controller_node", "fusion_node", "live_view"])  # then the recorder, which hears them out
        g.stop("recorder")
    return bag


def recorded_counts(bag: Path) -> dict[str, int]:
    try:
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return {}
    return {t["topic_metadata"]["name"]: t["message_count"] for t in meta["topics_with_message_count"]}


def wait_recorded(bag: Path, expected: dict[str, int], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        counts = recorded_counts(bag)
        if all(counts.get(t, 0) >= n for t, n in expected.items()):
            return True
        time.sleep(0.1)
    return False
