"""launch: start a launch XML file's nodes as `ros2 launch` would, where ros2launch is not installed.

    ros2_ws/install/ll_bringup/lib/ll_bringup/launch ll_bringup sim.launch.xml controller:=pd record:=run1/bag
    ros2_ws/install/ll_bringup/lib/ll_bringup/launch path/to/file.launch.xml name:=value ...

Each node is its package's installed executable with the arguments ros2 launch gives it
(--ros-args -r __node:= -r __ns:= --params-file ... -p name:=value). Ctrl-C (SIGINT) or SIGTERM is
passed on to every node, then SIGTERM and SIGKILL after a grace period; a node with
on_exit="shutdown" ends the launch when it exits. Exit code: 0, or the first failing node's."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ll_bringup.launch_xml import LaunchError, NodeSpec, load_launch
from ll_description.core.share import package_share


def die_with_parent() -> None:
    """In a child, before exec: SIGTERM it when the process that started it dies, however that
    dies (SIGKILL included: Linux prctl PR_SET_PDEATHSIG), so no node outlives its runner."""
    import ctypes

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


def executable(node: NodeSpec) -> Path:
    share = package_share(node.pkg)  # <prefix>/share/<pkg>
    exe = share.parent.parent / "lib" / node.pkg / node.exec
    if not exe.is_file():
        raise LaunchError(f"no executable '{node.exec}' in package '{node.pkg}' ({exe})")
    return exe


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    if len(argv) >= 2 and ":=" not in argv[1] and not argv[0].endswith(".xml"):
        path, rest = package_share(argv[0]) / "launch" / argv[1], argv[2:]
    else:
        path, rest = Path(argv[0]), argv[1:]
    args = {}
    for item in rest:
        key, sep, value = item.partition(":=")
        if not sep:
            print(f"launch: '{item}' is not name:=value", file=sys.stderr)
            return 2
        args[key] = value
    try:
        desc = load_launch(path, args)
        cmds = [(n, [str(executable(n))] + n.ros_args()) for n in desc.nodes]
    except (LaunchError, FileNotFoundError) as exc:
        print(f"launch: {exc}", file=sys.stderr)
        return 2
    stopping = []

    def on_signal(signum, frame):
        stopping.append(signum)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    procs = []
    for node, cmd in cmds:
        print(f"[launch] {node.namespace.rstrip('/')}/{node.name}: {' '.join(cmd)}", flush=True)
        env = {**os.environ, **node.env} if node.env else None
        procs.append((node, subprocess.Popen(cmd, preexec_fn=die_with_parent, env=env)))
    rc = 0
    while not stopping:
        done = [(n, p) for n, p in procs if p.poll() is not None]
        for _, p in done:
            if p.returncode not in (0, None) and rc == 0:
                rc = p.returncode
        if any(n.on_exit == "shutdown" for n, _ in done) or len(done) == len(procs):
            break
        time.sleep(0.05)
    for sig, grace in ((signal.SIGINT, 10.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
        alive = [p for _, p in procs if p.poll() is None]
        for p in alive:
            try:
                os.kill(p.pid, sig)
            except ProcessLookupError:
                pass
        end = time.monotonic() + grace
        while any(p.poll() is None for p in alive) and time.monotonic() < end:
            time.sleep(0.02)
    # Every node's exit, also after Ctrl-C: a node that failed or had to be killed is said and
    # makes the launch fail (a clean node exits 0 on SIGINT).
    for node, p in procs:
        code = p.poll()
        print(f"[launch] {node.namespace.rstrip('/')}/{node.name}: exit {code}", flush=True)
        if code not in (0, None) and rc == 0:
            rc = code if code > 0 else 128 - code
    return rc


if __name__ == "__main__":
    sys.exit(main())
