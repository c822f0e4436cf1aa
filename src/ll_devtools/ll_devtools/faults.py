"""scripts/faults: inject faults for real into the node graph and its recordings, and check what was
kept, message by message. Prints a table (fault, expected, observed, messages lost) and exits 1 if
any row loses data it promised to keep.

    scripts/faults [--duration S] [--only NAME[,NAME]] [--keep DIR]

Graph faults run a lockstep rise_ll run of --duration (20 s) simulated seconds through
sim.launch.xml, on a domain id of their own, localhost only: the recorder, the fusion stopped
(SIGSTOP) for 0.3 s and for 5 s and continued; the fusion or the controller killed (SIGKILL) and restarted 2 s
later; the recorder killed and its bag mended; the runner (scripts/reproduce) killed; a namespaced
run. File faults damage a clean run's bag: a flipped byte in the first, a middle and the last
chunk, and truncations at random offsets, each mended by recover_bag."""

from __future__ import annotations

import argparse
import io
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from ll_common.interfaces import (
    COMMAND,
    CONTROL_WRENCH,
    DIAGNOSTICS,
    LL_WRENCH,
    LL_WRENCH_COV,
    ODOM,
    REFERENCE,
    TOPICS,
    typed_topics,
)
from ll_experiment.graph_runner import executable, recorded_counts, ros_env, run_graph
from ll_experiment.scenario import Scenario

STEP_TOPICS = [t.resolved() for t in TOPICS if t is not DIAGNOSTICS]


@dataclass
class Row:
    fault: str
    expected: str
    observed: str
    lost: int  # messages lost that were promised
    ok: bool


DOMAIN: int | None = None  # --domain-id, else $ROS_DOMAIN_ID; None: a domain of its own per run


def _domain() -> int:
    if DOMAIN is not None:
        return DOMAIN
    return 10 + (os.getpid() * 13 + int(time.monotonic() * 1000)) % 90


def _counts_row(name: str, bag: Path, n: int, promised: list[str], expected: str, note: str = "") -> Row:
    counts = recorded_counts(bag)
    short = {t: counts.get(t, 0) for t in promised if counts.get(t, 0) != n}
    lost = sum(max(0, n - counts.get(t, 0)) for t in promised)
    extra = sum(max(0, counts.get(t, 0) - n) for t in promised)
    if not short:
        observed = f"{len(promised)} topics x {n}"
    else:
        observed = "; ".join(f"{t.rsplit('/', 1)[-1]} {c}" for t, c in short.items())
    if note:
        observed += f" ({note})"
    return Row(name, expected, observed, lost, lost == 0 and extra == 0)


def _said(bag: Path) -> str:
    """What the recorder said it did not receive (its log beside the bag), for a row's text."""
    from ll_recording.core.sequence import format_counts, parse_counts

    log = bag.parent / "logs" / "recorder.log"
    counts = parse_counts(log.read_text()) if log.exists() else {}
    counts.pop(DIAGNOSTICS.name, None)  # several writers: its first messages are not the fault's
    return f"; recorder: not received {format_counts(counts)}" if counts else "; recorder: received all"


def shm_ports(domain_id: int) -> dict[str, int]:
    """The shared-memory ports of a domain's participants with their files' inodes (Fast DDS:
    /dev/shm/fastrtps_port<N>, N in the domain's range 7400 + 250 d ...). A regenerated port is a
    new file: Fast DDS regenerates a port when its 1 s health check finds a listener frozen, and a
    writer process can then go on pushing into a port nobody reads (docs/faults.md)."""
    base = 7400 + 250 * domain_id
    paths = (Path(f"/dev/shm/fastrtps_port{p}") for p in range(base, base + 250))
    return {p.name: p.stat().st_ino for p in paths if p.exists()}


class PortWatch:
    """The domain's shared-memory ports watched over a window, not looked at once: a port being
    regenerated is for a moment no file at all (removed, not yet made again), and a single look then
    took it for unchanged; a storm of regenerations (seen after a 5 s stall: 103 new files in 30 s)
    can leave it missing at any one look. `poll` notes every file of each port seen; `regenerated`
    names the ports of the first look of which another file was seen at any poll (a port gone for
    good, its participant ended, is not regenerated), and `new_files` counts the other files."""

    def __init__(self, domain_id: int, ports=None) -> None:
        self._ports = ports or (lambda: shm_ports(domain_id))
        self.before = self._ports()
        self._seen: dict[str, set[int]] = {n: set() for n in self.before}

    def poll(self) -> None:
        now = self._ports()
        for n, ino in self.before.items():
            if n in now and now[n] != ino:
                self._seen[n].add(now[n])

    def watch(self, seconds: float, every: float = 0.02) -> None:
        end = time.monotonic() + seconds
        while True:
            self.poll()
            if time.monotonic() >= end:
                return
            time.sleep(every)

    def regenerated(self) -> list[str]:
        return sorted(n for n, files in self._seen.items() if files)

    def new_files(self) -> int:
        return sum(len(files) for files in self._seen.values())


class Stop:
    """SIGSTOP a node at sample `at` (of the recording) and SIGCONT it `hold` s (wall) later, on a
    timer of its own: the run may end meanwhile, and a stopped recorder counts no samples. Notes the
    domain's shared-memory ports just before the stop and watches them from the SIGCONT for
    `WATCH` s (`PortWatch`: every file each port had)."""

    WATCH = 1.5  # s after the SIGCONT: past the next health check of every writer

    def __init__(self, node: str, at: int = 500, hold: float = 5.0) -> None:
        self.node, self.at, self.hold, self.done = node, at, hold, False
        self.regenerated: list[str] | None = None  # None: not checked (the run ended first)
        self.new_files = 0
        self._resume = None  # the timer that continues the node and watches the ports

    def __call__(self, g, k: int) -> None:
        if not self.done and k >= self.at:
            import threading

            pgid = g.procs[self.node].pid
            ports = PortWatch(g.domain_id)
            os.killpg(pgid, signal.SIGSTOP)

            def resume() -> None:
                os.killpg(pgid, signal.SIGCONT)
                ports.watch(self.WATCH)
                self.new_files = ports.new_files()
                self.regenerated = ports.regenerated()

            self._resume = threading.Timer(self.hold, resume)
            self._resume.start()
            self.done = True

    def row(self, name: str, bag: Path, n: int) -> Row:
        """A stall shorter than the transport's health check: every data topic whole, and no
        shared-memory port regenerated. Longer: if the port was regenerated (the row names it),
        every data topic is whole or short by a count the row names, as the run's completeness check
        does (Fast DDS's race after the regeneration, docs/faults.md); if not (a listener stopped
        mid-message is not found frozen), every data topic whole."""
        if self._resume is not None:  # the run can end within the watch: the row waits for it
            self._resume.join(self.hold + self.WATCH + 10.0)
        short = self.hold < SHM_HEALTH_CHECK * 2 / 3  # a waiting listener's 1/3 s wait, less
        expected = (
            "every data topic: one message per sample; no port regenerated"
            if short
            else "the stalled reader's port regenerated; every data topic whole, or each short topic named"
        )
        row = _counts_row(name, bag, n, STEP_TOPICS, expected)
        if self.regenerated is None:
            row.observed += "; ports not checked"
            row.ok = False
        elif self.regenerated:
            row.observed += (
                f"; ports regenerated: {', '.join(self.regenerated)} ({self.new_files} new files in {self.WATCH:g} s)"
            )
            if short:
                row.ok = False
            else:  # a loss here is the race's, named per topic above: counted, not promised
                row.ok = True
        else:  # (a listener stopped while it processed a message is not found frozen)
            row.observed += "; 0 ports regenerated"
        return row


SHM_HEALTH_CHECK = 1.0  # s: Fast DDS's shared-memory health check (its default; rmw adds the transport)


class KillRestart:
    """SIGKILL a node at sample `at` and start the same node again `after` s (wall) later, or
    never (wall time: while the node is dead, lockstep samples may come slowly or not at all)."""

    def __init__(self, node: str, at: int = 500, after: float | None = 2.0) -> None:
        self.node, self.at, self.after, self.state, self.spec = node, at, after, 0, None
        self.killed_at = 0.0

    def __call__(self, g, k: int) -> None:
        if self.state == 0 and k >= self.at:
            g.expected_dead.add(self.node)
            os.killpg(g.procs[self.node].pid, signal.SIGKILL)
            g.procs[self.node].wait(10)
            self.state, self.killed_at = 1, time.monotonic()
        elif self.state == 1 and self.after is not None and time.monotonic() - self.killed_at >= self.after:
            g.start_node(g.specs[self.node], g.overrides.get(self.node))
            g.expected_dead.discard(self.node)
            self.state = 2


def graph_rows(tmp: Path, duration: float, only: set[str]) -> tuple[list[Row], Path | None]:
    n = int(round(duration / 0.01)) + 1
    sc = Scenario(duration=duration)
    rows: list[Row] = []
    clean_bag = None

    def run(name, fault=None, namespace="", complete=True):
        out = tmp / name.replace(" ", "_")
        return run_graph(
            "rise_ll", sc, out, _domain(), timeout=600, fault=fault, namespace=namespace, require_complete=complete
        )

    every = "every data topic: one message per sample"
    if not only or "clean" in only or "bytes" in only or "truncate" in only:
        clean_bag = run("clean")
        rows.append(_counts_row("none (a clean run)", clean_bag, n, STEP_TOPICS, every))
    # Each stall twice: shorter than the shared-memory health check can find a waiting listener frozen
    # (2/3 s at the earliest: promised whole), and 5 s (the port is regenerated; what a race then
    # loses is named, docs/faults.md).
    for key, node in (("recorder-stop", "recorder"), ("fusion-stop", "fusion_node")):
        for hold in (0.3, 5.0):
            if not only or key in only:
                stop = Stop(node, hold=hold)
                who = key.split("-")[0]
                bag = run(f"{who} stop {hold:g}", stop, complete=False)
                rows.append(stop.row(f"{who} SIGSTOP {hold:g} s at sample 500", bag, n))
    if not only or "fusion-kill" in only:
        bag = run("fusion kill", KillRestart("fusion_node"), complete=False)
        fusion = (LL_WRENCH.resolved(), LL_WRENCH_COV.resolved())
        promised = [t for t in STEP_TOPICS if t not in fusion]
        gap = n - recorded_counts(bag).get(LL_WRENCH.resolved(), 0)
        rows.append(
            _counts_row(
                "fusion SIGKILL at sample 500, restarted 2 s later",
                bag,
                n,
                promised,
                "every topic but the fusion's; its gap counted",
                f"wrench gap {gap} samples{_said(bag)}",
            )
        )
    if not only or "controller-kill" in only:
        bag = run("controller kill", KillRestart("controller_node"), complete=False)
        ctrl = (COMMAND.resolved(), CONTROL_WRENCH.resolved(), REFERENCE.resolved())
        promised = [t for t in STEP_TOPICS if t not in ctrl]
        gap = n - recorded_counts(bag).get(COMMAND.resolved(), 0)
        rows.append(
            _counts_row(
                "controller SIGKILL at sample 500, restarted 2 s later",
                bag,
                n,
                promised,
                "every topic but the controller's; its gap counted",
                f"command gap {gap} samples{_said(bag)}",
            )
        )
    if not only or "recorder-kill" in only:
        rows.append(recorder_kill_row(run, n))
    if not only or "namespace" in only:
        bag = run("namespaced", namespace="cephalobot")
        row = _counts_row(
            "namespaced run (cephalobot)",
            bag,
            n,
            [t for t in typed_topics("cephalobot") if t != DIAGNOSTICS.name],
            every,
        )
        import contextlib

        from ll_experiment.report import main as report

        with contextlib.redirect_stdout(io.StringIO()):
            rc = report([str(bag), "--out", str(bag.parent / "report")])
        row.observed += "; report reads it" if rc == 0 else f"; report failed ({rc})"
        row.ok = row.ok and rc == 0
        rows.append(row)
    if not only or "runner-kill" in only:
        rows.append(runner_kill_row(tmp, duration))
    if not only or "busy-domain" in only:
        rows.append(busy_domain_row(tmp, duration))
    return rows, clean_bag


def recorder_kill_row(run, n: int) -> Row:
    from ll_recording.bag import iter_raw, recover

    state = {}

    def fault(g, k):
        if not state and k >= 500:  # sample 500: 5 s of sim time
            g.expected_dead.add("recorder")
            os.killpg(g.procs["recorder"].pid, signal.SIGKILL)
            g.procs["recorder"].wait(10)
            state["killed"] = True

    bag = run("recorder kill", fault, complete=False)
    before = list(iter_raw(bag, allow_partial=True))  # what the intact chunks hold
    odom = [t for topic, _, t, _ in before if topic == ODOM.resolved()]
    prefix_ok = odom == [k * 10_000_000 for k in range(len(odom))]
    r = recover(bag)
    from ll_experiment.bag_series import topic_counts

    after = topic_counts(bag)  # rosbags reads the mended bag
    lost = abs(sum(after.values()) - len(before)) + (0 if prefix_ok else 1)
    return Row(
        "recorder SIGKILL at sample 500, then recover_bag",
        "every message of every chunk written before the kill",
        f"{len(before)} messages kept ({len(odom)} of {n} samples, a prefix), {r.lost_chunks} open chunk lost",
        lost,
        lost == 0,
    )


def _reproduce(out: Path, duration: float, domain: int, **popen) -> subprocess.Popen:
    """scripts/reproduce of one rise_ll run in the background, on a domain."""
    cmd = [sys.executable, "-m", "ll_experiment.reproduce", "--duration", str(duration), "--controllers", "rise_ll"]
    cmd += ["--no-study", "--domain-id", str(domain), "--out", str(out)]
    return subprocess.Popen(cmd, env=ros_env(domain), start_new_session=True, **popen)


def busy_domain_row(tmp: Path, duration: float) -> Row:
    """A second graph started on a domain a first one runs on: it must refuse within 30 s with one
    line, and the first run's bag must hold exactly one message per sample on every data topic."""
    from ll_experiment.graph_runner import DomainBusy, check_domain

    d = _domain()
    # The first graph must still run when the probe has watched it for its whole wait: a graph that
    # ends meanwhile has left the domain, and the probe rightly calls it free (seen once here: a 20 s
    # run at 2x real time ended 14.8 s into the probe's 20 s). So a run of at least 40 s, and a 10 s
    # wait (the graph runner's 20 s is for a dead participant's lease, not needed here).
    duration = max(duration, 40.0)
    first = _reproduce(tmp / "busy_first", duration, d, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    end = time.monotonic() + 120
    while time.monotonic() < end and not (tmp / "busy_first" / "rise_ll" / "logs" / "sim_node.log").exists():
        time.sleep(0.1)
    time.sleep(3.0)  # its graph up and running
    t0 = time.monotonic()
    try:
        check_domain(d, wait=10.0)
        said, refused = "not refused: the first graph had left", False
    except DomainBusy as exc:
        said, refused = str(exc), True
    took = time.monotonic() - t0
    first.wait(600)
    n = int(round(duration / 0.01)) + 1
    counts = recorded_counts(tmp / "busy_first" / "rise_ll" / "bag")
    wrong = [f"{t} {counts.get(t, 0)}" for t in STEP_TOPICS if counts.get(t, 0) != n]
    ok = refused and took < 30.0 and not wrong and first.returncode == 0
    return Row(
        "second graph on a busy domain",
        "refused within 30 s with one line; the first run's bag: one message per sample",
        f"refused in {took:.1f} s ({said.split(' (')[0]}); first run exit {first.returncode}, "
        + (f"every data topic {n} messages" if not wrong else "counts: " + ", ".join(wrong)),
        0 if not wrong else sum(abs(counts.get(t, 0) - n) for t in STEP_TOPICS),
        ok,
    )


def runner_kill_row(tmp: Path, duration: float) -> Row:
    """SIGKILL scripts/reproduce mid-run: every node it started must die with it."""
    out = tmp / "runner_kill"
    p = _reproduce(out, duration, _domain(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    end = time.monotonic() + 60
    while time.monotonic() < end and not (out / "rise_ll" / "logs" / "sim_node.log").exists():
        time.sleep(0.1)
    time.sleep(2.0)
    os.kill(p.pid, signal.SIGKILL)
    p.wait(10)
    time.sleep(3.0)
    left = [
        line
        for line in subprocess.run(["ps", "-eo", "pid,args"], capture_output=True, text=True).stdout.splitlines()
        if str(out) in line
    ]
    for line in left:  # do not leave them behind ourselves
        try:
            os.kill(int(line.split()[0]), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass
    return Row(
        "runner (scripts/reproduce) SIGKILL",
        "every node it started dies with it",
        f"{len(left)} process(es) left" + (": " + "; ".join(s[:60] for s in left) if left else ""),
        len(left),
        not left,
    )


def chunks_of(path: Path):
    """[(offset, length, messages)] per chunk, read with the mcap library (not the code under test)."""
    from mcap.data_stream import ReadDataStream
    from mcap.reader import make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import breakup_chunk

    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    out = []
    for ci in summary.chunk_indexes:
        body = data[ci.chunk_start_offset + 9 : ci.chunk_start_offset + ci.chunk_length]
        chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
        msgs = [(r.channel_id, r.log_time, r.data) for r in breakup_chunk(chunk, True) if isinstance(r, Message)]
        out.append((ci.chunk_start_offset, ci.chunk_length, msgs))
    return out


def _mended_messages(bag: Path):
    from mcap.reader import make_reader

    from ll_recording.bag import mcap_file

    with open(mcap_file(bag), "rb") as f:
        return [
            (m.log_time, m.data) for _, _, m in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False)
        ]


def file_rows(clean_bag: Path, tmp: Path, only: set[str]) -> list[Row]:
    from ll_recording.bag import mcap_file

    rows = []
    src = mcap_file(clean_bag)
    chunks = chunks_of(src)
    data = src.read_bytes()
    recover_bag = executable("ll_recording", "recover_bag")
    cases = []
    if not only or "bytes" in only:
        for k in (0, len(chunks) // 2, len(chunks) - 1):
            off, length, _ = chunks[k]
            cases.append((f"byte flip in chunk {k + 1} of {len(chunks)}", off + length - 64, None, k))
    if not only or "truncate" in only:
        rng = random.Random(7)
        for _ in range(3):
            cut = rng.randrange(chunks[0][0] + chunks[0][1], len(data))
            cases.append((f"truncated at byte {cut} of {len(data)}", None, cut, None))
    for name, flip, cut, k in cases:
        d = tmp / ("file_" + str(len(rows)))
        shutil.copytree(clean_bag, d / "bag")
        f = mcap_file(d / "bag")
        b = bytearray(data)
        if flip is not None:
            b[flip] ^= 0xA5
            expected = [(t, x) for i, (_, _, msgs) in enumerate(chunks) if i != k for _, t, x in msgs]
            promise = "every message of the other chunks"
        else:
            b = b[:cut]
            expected = [(t, x) for off, length, msgs in chunks if off + length <= cut for _, t, x in msgs]
            promise = "every message of every chunk before the cut"
        f.write_bytes(bytes(b))
        given = bytes(b)
        r = subprocess.run([str(recover_bag), str(d / "bag")], capture_output=True, text=True)
        got = _mended_messages(d / "bag")
        kept = sorted(got) == sorted(expected)
        damaged = f.with_name(f.name + ".damaged")
        original_kept = damaged.is_file() and damaged.read_bytes() == given
        lost = len(set(expected) - set(got))
        rows.append(
            Row(
                name,
                promise + "; the original kept",
                f"{len(got)} of {len(expected)} kept, recover_bag exit {r.returncode}"
                + ("" if original_kept else "; ORIGINAL NOT KEPT"),
                lost,
                kept and original_kept and r.returncode in (0, 1),
            )
        )
    return rows


def table(rows: list[Row]) -> str:
    out = ["| fault | expected | observed | messages lost | promise kept |", "|---|---|---|---|---|"]
    out += [f"| {r.fault} | {r.expected} | {r.observed} | {r.lost} | {'yes' if r.ok else '**NO**'} |" for r in rows]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="scripts/faults", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per graph run (default 20)")
    ap.add_argument(
        "--only",
        default="",
        help="comma-separated: clean, recorder-stop, fusion-stop, fusion-kill, "
        "controller-kill, recorder-kill, namespace, runner-kill, busy-domain, bytes, truncate, thrusters",
    )
    ap.add_argument(
        "--domain-id",
        type=int,
        default=int(os.environ["ROS_DOMAIN_ID"]) if os.environ.get("ROS_DOMAIN_ID", "").isdigit() else None,
        help="ROS domain of every run (default: $ROS_DOMAIN_ID; unset: one of its own per run); "
        "a run refuses a domain another graph is on",
    )
    ap.add_argument("--keep", type=Path, help="keep the runs here (default: a temporary directory)")
    args = ap.parse_args(argv)
    global DOMAIN
    DOMAIN = args.domain_id
    only = {s.strip() for s in args.only.split(",") if s.strip()}
    tmp = args.keep or Path(tempfile.mkdtemp(prefix="faults_"))
    tmp.mkdir(parents=True, exist_ok=True)
    try:
        rows, clean = graph_rows(tmp, args.duration, only)
        if clean is not None and (not only or only & {"bytes", "truncate"}):
            rows += file_rows(clean, tmp, only)
        if not only or "thrusters" in only:  # the thruster bus: time to zero thrust, from the bus
            from .thruster_faults import thruster_rows

            rows += [Row(r.fault, r.expected, r.observed, 0, r.ok) for r in thruster_rows(tmp / "thrusters", _domain())]
    except KeyboardInterrupt:
        print("faults: interrupted", file=sys.stderr)
        return 130
    finally:
        if args.keep is None:
            shutil.rmtree(tmp, ignore_errors=True)
    print(table(rows))
    bad = [r.fault for r in rows if not r.ok]
    print(
        f"faults: {len(rows) - len(bad)} of {len(rows)} kept their promise"
        + (f"; broken: {', '.join(bad)}" if bad else "")
    )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
