"""main() of every node: parameters validated (exit 2 with one line and an ERROR on /diagnostics),
the node spun until Ctrl-C, SIGTERM or the end of its job, and a clean shutdown without a traceback."""

from __future__ import annotations

import signal
import sys
import threading
import time
from typing import Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .diagnostics import ERROR, Diagnostics
from .parameters import ParameterError
from .run_config import RunConfigError, check_params_file, node_name, params_files


def make_executor():
    """The single-threaded executor; LL_EXECUTOR=events: rclpy's experimental EventsExecutor, which
    vehicle.launch.xml gives the real-time path (module_driver, fusion_node, controller_node, the
    composed vehicle): there it cut the three processes' p99 from 117 to 12 ms; sim.launch.xml the
    lockstep's sim_node, fusion_node and controller_node (the lockstep in half the time). Wrapped
    in EventsSpin (signals). Not the default everywhere: the recorder fails under it (SystemError
    from spin_once), it has no guard conditions, and its spin() delivers nothing with these wheels
    (the nodes use spin_once)."""
    if events_executor():
        try:
            from rclpy.experimental import EventsExecutor

            return EventsSpin(EventsExecutor())
        except Exception:  # pragma: no cover - older rclpy
            pass
    return SingleThreadedExecutor()


def events_executor() -> bool:
    import os

    return os.environ.get("LL_EXECUTOR", "single") == "events"


class _Interrupt:
    in_events_spin = False  # the main thread is in EventsSpin.spin_once (in a callback it calls, if in Python)
    pending: int | None = None  # a signal that came meanwhile


class EventsSpin:
    """rclpy's EventsExecutor (its other methods its own) whose spin_once raises a SIGINT or
    SIGTERM that came during it once it has returned: a KeyboardInterrupt raised in a callback the
    EventsExecutor called is logged by it as that callback's FATAL failure, with its traceback,
    before it passes it on (the single-threaded executor passes it on silently). The callback
    ends first, on a live context: under the EventsExecutor rclpy's own signal handlers, which
    shut the context down at once, are not installed (main_composed; docs/decisions.md, "Shutdown")."""

    def __init__(self, executor) -> None:
        self._executor = executor

    def __getattr__(self, name: str):
        return getattr(self._executor, name)

    def spin_once(self, timeout_sec: float | None = None) -> None:
        if threading.current_thread() is not threading.main_thread():  # signals come to the main thread only
            self._executor.spin_once(timeout_sec=timeout_sec)  # (the HIL sim's executor thread)
            return
        _Interrupt.in_events_spin = True
        try:
            self._executor.spin_once(timeout_sec=timeout_sec)
        finally:
            _Interrupt.in_events_spin = False
        signum, _Interrupt.pending = _Interrupt.pending, None
        if signum is not None:
            raise KeyboardInterrupt(f"signal {signum}")


def apply_realtime(env=None) -> str:
    """Real-time scheduling for the process, off by default: LL_RT_PRIORITY=P (1..99) puts it on
    SCHED_FIFO at priority P, LL_CPUS=LIST (e.g. "1" or "0,1") pins it to those CPUs,
    LL_CPU_LATENCY_US=N (0..2000000000) asks the kernel's CPU latency QoS (/dev/cpu_dma_latency) for
    idle states that wake within N us while the process lives (0: idle CPUs poll instead of halting;
    the request is the machine's, held by an open descriptor, dropped by the kernel when the process
    ends however it ends). Applied before rclpy starts its threads (Fast DDS's), which inherit the
    first two. Returns what was applied, or why not (a machine that does not permit it keeps the
    default: a warning, not an error, so the vehicle still runs)."""
    import os

    env = os.environ if env is None else env
    done = []
    prio = env.get("LL_RT_PRIORITY", "").strip()
    if prio and prio != "0":
        try:
            p = int(prio)
            if not 1 <= p <= 99:
                raise ValueError
        except ValueError:
            raise RunConfigError(f"LL_RT_PRIORITY must be an integer 1..99 (0 or empty: off), got '{prio}'") from None
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(p))
            done.append(f"SCHED_FIFO priority {p}")
        except PermissionError as exc:
            done.append(f"SCHED_FIFO refused ({exc}): default scheduling")
    cpus = env.get("LL_CPUS", "").strip()
    if cpus:
        try:
            mask = {int(c) for c in cpus.split(",") if c.strip()}
        except ValueError:
            raise RunConfigError(f"LL_CPUS must be a comma-separated list of CPU numbers, got '{cpus}'") from None
        try:
            os.sched_setaffinity(0, mask)
            done.append(f"CPUs {sorted(mask)}")
        except (OSError, ValueError) as exc:
            raise RunConfigError(f"LL_CPUS={cpus}: {exc}") from None
    latency = env.get("LL_CPU_LATENCY_US", "").strip()
    if latency:
        done.append(_hold_cpu_latency(latency))
    return "; ".join(done)


CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
CPU_LATENCY_MAX = 2_000_000_000  # us: the kernel's own default, "no constraint"
_cpu_latency_fd: list[int] = []  # the open request (kept for the process's life)


def _hold_cpu_latency(value: str, device: str = CPU_LATENCY_DEVICE) -> str:
    """LL_CPU_LATENCY_US: write the request (a native-endian s32, in us) to the PM QoS device and
    keep it open. Validated before anything is opened."""
    import os
    import struct

    try:
        us = int(value)
        if not 0 <= us <= CPU_LATENCY_MAX:
            raise ValueError
    except ValueError:
        raise RunConfigError(
            f"LL_CPU_LATENCY_US must be an integer 0..{CPU_LATENCY_MAX} [us] (empty: off), got '{value}'"
        ) from None
    try:
        fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
    except OSError as exc:
        return f"CPU latency {us} us refused ({exc}): default idle states"
    os.write(fd, struct.pack("=i", us))
    _cpu_latency_fd.append(fd)
    return f"CPU latency at most {us} us ({device})"


REPORT_WAIT = 3.0  # s of wall time an invalid node waits for a /diagnostics reader before exiting
REPORT_SPAN = 1.5  # s of wall time it then repeats its ERROR (every 0.1 s) before exiting


def report_parameter_error(node: Node | None, name: str, exc: ParameterError) -> None:
    """A clear log line, and an ERROR on /diagnostics for whoever watches it, before exiting."""
    text = f"{name}: invalid parameters: {exc}"
    if node is None:
        print(f"[ERROR] {text}", file=sys.stderr, flush=True)
        return
    node.get_logger().error(text)
    try:
        diag = Diagnostics(node)
        # A reader that started with this process discovers it late on a loaded machine (1.3 s
        # seen): wait for one up to REPORT_WAIT. Then say it every 0.1 s for REPORT_SPAN, because
        # the publisher can match the reader before the reader has matched it, and a volatile
        # reader drops what came before its match (three sends over 0.3 s were all lost once, in
        # a loaded CI run).
        deadline = time.monotonic() + REPORT_WAIT
        while diag.pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        for _ in range(round(REPORT_SPAN / 0.1)):
            diag.set(ERROR, text, force=True)
            time.sleep(0.1)
    except Exception:  # pragma: no cover - diagnostics are best effort here
        pass


def _raise_interrupt(signum, frame):
    if _Interrupt.in_events_spin:  # in a callback of the EventsExecutor: raised once it returns (EventsSpin)
        _Interrupt.pending = signum
        return
    raise KeyboardInterrupt(f"signal {signum}")


def _ignore_further_signals() -> None:
    """During shutdown: a second Ctrl-C (ros2 launch sends SIGINT again a few ms after the
    terminal's) or a SIGTERM must not interrupt the clean-up."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)


def _shutdown(nodes: list[Node]) -> None:
    """Close the nodes' resources (a recorder's bag), destroy them and shut rclpy down, once,
    whatever signal or error comes in between; never a traceback."""
    steps = []
    for node in nodes:
        close = getattr(node, "close", None)
        if close is not None:
            steps.append(close)
        steps.append(node.destroy_node)
    steps.append(rclpy.try_shutdown)
    for step in steps:
        while True:
            try:
                _ignore_further_signals()
                step()
                break
            except KeyboardInterrupt:
                continue  # a signal before the ignore took hold: do the step again
            except Exception as exc:  # e.g. a context already invalid: nothing left to release
                print(f"[WARN] shutdown: {getattr(step, '__name__', step)}: {exc}", file=sys.stderr, flush=True)
                break
    _ignore_further_signals()  # rclpy's shutdown restores the previous handlers


def main_for(name: str, factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Run a node: build it (parameters validated), spin it (or its own run loop) until Ctrl-C,
    SIGTERM or the end of its job, and shut down cleanly: exit 0 on one or two SIGINTs or a SIGTERM,
    without a traceback. Exit code 2 for invalid parameters."""
    return main_composed([(name, factory)], args)


def main_composed(parts: list[tuple[str, Callable[[], Node]]], args: list[str] | None = None) -> int:
    """main_for for several nodes in one process (the composed vehicle): each node is built in
    turn (its own name, parameters and --params-file section), all spin on one executor (in the
    first node's run loop, if it has one: the module driver's waits on its port)."""
    # SIGINT and SIGTERM unwind the main thread (a KeyboardInterrupt between two bytecodes), set
    # here before rclpy.init so that rclpy's handlers (which shut the context down) chain to them
    # whatever the process inherited: a process started with SIGINT ignored (a shell's background
    # job; the nodes of the full test suite) otherwise got no KeyboardInterrupt at all, its
    # callbacks kept running on a context already shut down, and one that logged printed "Failed
    # to publish log message to rosout: publisher's context is invalid" (CI). rclpy's handlers stay
    # on under the single-threaded executor: with them off (SignalHandlerOptions.NO) the composed
    # vehicle's median latency was 0.2-0.4 ms longer in four paired runs (docs/decisions.md,
    # "Shutdown"). Under the EventsExecutor they are off: they shut the context down at the signal,
    # under a callback EventsSpin lets finish (its next log line or publication would fail).
    signal.signal(signal.SIGINT, _raise_interrupt)
    signal.signal(signal.SIGTERM, _raise_interrupt)
    argv = list(sys.argv[1:] if args is None else args)
    name = parts[0][0]
    try:
        realtime = apply_realtime()
        if realtime:
            print(f"[INFO] {name}: {realtime}", file=sys.stderr, flush=True)
        for path in params_files(argv):
            for part, _ in parts:
                check_params_file(path, part if len(parts) > 1 else node_name(argv, part))
    except RunConfigError as exc:
        report_parameter_error(None, name, exc)
        return 2
    nodes: list[Node] = []
    rc = 0
    try:
        try:
            rclpy.init(
                args=args,
                signal_handler_options=SignalHandlerOptions.NO if events_executor() else SignalHandlerOptions.ALL,
            )
        except Exception as exc:  # e.g. an unreadable --params-file: rcl refuses to start
            print(f"[ERROR] {name}: cannot start: {exc}", file=sys.stderr, flush=True)
            return 2
        for part, factory in parts:
            try:
                nodes.append(factory())
            except ParameterError as exc:
                probe = rclpy.create_node(part + "_parameter_error")
                report_parameter_error(probe, part, exc)
                probe.destroy_node()
                return 2
        # The process's first rclpy log call walks every loaded module's file for its call site (55 ms
        # here, 0.5 ms after): made now, not by the first frame's warning (the three-process vehicle's
        # first frame came 20-67 ms late for it; docs/decisions.md, "Logging on the per-frame path").
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        # "ready" once the executor is built: a signal sent on it (test_signals) cannot interrupt
        # the executor's constructor (it still may under a user's Ctrl-C: _quiet_rclpy_teardown)
        for node in nodes:
            node.get_logger().info("ready")
        run = getattr(nodes[0], "run", None)  # the first node's loop drives the executor of all
        if run is not None:
            rc = int(run(executor) or 0)
        else:
            while rclpy.ok():
                executor.spin_once(timeout_sec=0.2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        if rclpy.ok():  # not the shutdown race: a real error
            raise
        # Ctrl-C shut the context down while the executor was taking a message (rclpy raises
        # "Unable to convert call argument" from take_message): the node is stopping anyway.
    finally:
        sys.unraisablehook = _quiet_rclpy_teardown  # from here on: collected rclpy tasks
        _shutdown(nodes)
    return rc


def _quiet_rclpy_teardown(unraisable) -> None:
    """After shutdown: an object whose constructor a signal interrupted raises AttributeError in
    its __del__ when it is collected: rclpy's Task/Future ('no attribute _exception'), its executor
    ('no attribute _sigint_gc': CI, a SIGTERM while the controller built its executor), or
    llvmlite's (numba's compiler) OutputString ('no attribute _ptr') when Ctrl-C lands while a node
    loads its compiled kernels. That is the libraries' teardown, not the node's, and is not
    printed. Anything else is."""
    obj = getattr(unraisable, "object", None)
    module = getattr(obj, "__module__", "") or ""
    if isinstance(unraisable.exc_value, AttributeError) and module.startswith(("rclpy.", "llvmlite.")):
        return
    sys.__unraisablehook__(unraisable)
