"""A pseudo-terminal behind a symlink, the port a bus emulator offers a driver (the module bus's,
ll_sim.module_bus, and the thruster bus's, ll_thrusters.bus_emulator). `link` always points at
the current pty, so a vanishing port and its return can be emulated by closing and reopening it.
Not ROS."""

from __future__ import annotations

import os
import time
import tty
from pathlib import Path


class PtyLink:
    def __init__(self, link: Path) -> None:
        self.link = Path(link)
        self.master = self.slave = -1

    def open(self) -> None:
        """A new pty (raw, its master non-blocking) and the symlink moved to it atomically."""
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        tmp = self.link.with_name(self.link.name + ".tmp")
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        tmp.symlink_to(os.ttyname(self.slave))
        os.replace(tmp, self.link)

    def close(self) -> None:
        """Both ends closed and the symlink gone: to the driver, the port has vanished."""
        for fd in (self.master, self.slave):
            if fd >= 0:
                os.close(fd)
        self.master = self.slave = -1
        if self.link.is_symlink():
            self.link.unlink()

    def reader_attached(self) -> bool:
        """Whether another process has the pty open (Linux /proc): pyserial flushes the input on
        open, so frames written before the driver opened the port would be lost."""
        target = os.ttyname(self.slave)
        me = str(os.getpid())
        for pid in os.listdir("/proc"):
            if not pid.isdigit() or pid == me:
                continue
            try:
                for fd in os.listdir(f"/proc/{pid}/fd"):
                    if os.readlink(f"/proc/{pid}/fd/{fd}") == target:
                        return True
            except OSError:
                continue
        return False

    def wait_for_reader(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.reader_attached():
                return True
            time.sleep(0.05)
        return False
