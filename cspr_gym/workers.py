"""Worker processes: how many a default takes, and that none outlives the process that made it."""

from __future__ import annotations

import ctypes
import os
import signal
import threading
import time

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def usable_cores() -> int:
    """The cores this process may run on (its affinity where the system says, else the machine's):
    what a default count of threads or worker processes follows."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def die_with_parent(parent: int) -> None:
    """A worker process's first call: it ends when `parent`, the process that made it, ends, however
    that ends (a SIGTERM or SIGKILL included). A forked worker holds both ends of its pool's
    pipes, so it would otherwise wait for its next job forever. Linux: the kernel sends it
    SIGKILL (PR_SET_PDEATHSIG); elsewhere a thread of its own checks its parent every second."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        armed = libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        armed = False
    if not armed:
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="die_with_parent").start()
    if os.getppid() != parent:  # it ended before the worker was armed
        os._exit(1)


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(1)
