"""``--realtime``: run the driver loop as a real-time process where the OS permits it.

Four things, each tried and reported on its own (Linux; elsewhere each is a warning):

* **SCHED_FIFO priority** (`os.sched_setscheduler`): the loop preempts every normal
  process the moment its datagram arrives. Needs root or ``CAP_SYS_NICE`` (or an
  ``rtprio`` limit in ``/etc/security/limits.conf``).
* **CPU affinity** (`os.sched_setaffinity`): the loop stays on one core (``--cpu``, or the
  last one the process may use), its caches warm. Isolating that core from other work
  (``isolcpus``, ``taskset`` for the rest) is the system's part.
* **Locked memory** (``mlockall(MCL_CURRENT | MCL_FUTURE)``): no page of the process is
  swapped out or faulted in inside a cycle. Needs ``CAP_IPC_LOCK`` or a large enough
  ``memlock`` limit.
* **No transparent huge pages** (``prctl(PR_SET_THP_DISABLE)``): the kernel's
  ``khugepaged`` wakes every 10 s (``scan_sleep_millisecs``) and collapses the process's
  huge-page-advised memory (numpy advises it for arrays of 4 MB and more, such as a
  session's preallocated log) into 2-MB pages, stalling the process for tens of ms while
  it does. Measured on the docs' Benchmarks page: a bare RTDE echo against the UR
  emulator at 500 Hz had 74 late answers in 30,000 cycles with the collapses and 5
  without them. Needs no privilege.

Nothing here fails a session: what the OS refuses is returned as a warning to print.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

__all__ = ["DEFAULT_PRIORITY", "enter_realtime"]

#: SCHED_FIFO priority (1-99): above the kernel's threaded interrupts' 50, below its
#: watchdogs' 99.
DEFAULT_PRIORITY = 80
_MCL_CURRENT, _MCL_FUTURE = 1, 2
_PR_SET_THP_DISABLE = 41  # linux/prctl.h


def enter_realtime(cpu: int | None = None, priority: int = DEFAULT_PRIORITY) -> list[str]:
    """Make this process real-time as far as the OS permits; returns the warnings.

    Args:
        cpu: the core to run on; None: the last core this process may use.
        priority: the SCHED_FIFO priority, 1 to 99.
    """
    warnings: list[str] = []
    if not sys.platform.startswith("linux"):
        return [f"--realtime: not on Linux ({sys.platform}); the loop runs as a normal process"]
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as e:
        warnings.append(
            f"--realtime: SCHED_FIFO priority {priority} refused ({e}); run as root, give "
            "the interpreter CAP_SYS_NICE (setcap cap_sys_nice+ep), or raise rtprio in "
            "/etc/security/limits.conf"
        )
    try:
        allowed = sorted(os.sched_getaffinity(0))
        core = allowed[-1] if cpu is None else cpu
        os.sched_setaffinity(0, {core})
    except (OSError, AttributeError, IndexError) as e:
        warnings.append(f"--realtime: cannot pin the loop to core {cpu} ({e})")
    libc_name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(libc_name, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            errno = ctypes.get_errno()
            warnings.append(
                f"--realtime: memory not locked ({os.strerror(errno)}); give CAP_IPC_LOCK or "
                "raise memlock in /etc/security/limits.conf (ulimit -l unlimited)"
            )
    except (OSError, AttributeError) as e:
        warnings.append(f"--realtime: memory not locked (no mlockall: {e})")
    try:
        libc = ctypes.CDLL(libc_name, use_errno=True)
        if libc.prctl(_PR_SET_THP_DISABLE, 1, 0, 0, 0) != 0:
            errno = ctypes.get_errno()
            warnings.append(
                f"--realtime: transparent huge pages not disabled ({os.strerror(errno)}); "
                "khugepaged may stall the loop every 10 s (set "
                "/sys/kernel/mm/transparent_hugepage/enabled to never)"
            )
    except (OSError, AttributeError) as e:
        warnings.append(f"--realtime: transparent huge pages not disabled (no prctl: {e})")
    return warnings
