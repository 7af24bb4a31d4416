"""Scheduling priority for the threads and processes that keep the glove's deadlines.

On a shared two-core machine a browser rendering the 3D scene in software can starve the
control loop; the control thread, the serial reader and the emulated firmware (which stands
in for a microcontroller of its own) therefore ask for a higher priority than the rest. Linux
only, and only with the right to (root or CAP_SYS_NICE); without it they keep the default
and say so once in the log.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

log = logging.getLogger(__name__)

CONTROL_NICE = -10  # the niceness the deadline-bound threads and processes ask for
_warned = threading.Event()


def raise_priority(nice: int = CONTROL_NICE, pid: int | None = None) -> bool:
    """Set the niceness of this thread (pid None) or of process `pid`; False if refused."""
    if not -20 <= nice <= 19:
        raise ValueError(f"nice must be in -20..19, got {nice}")
    target = threading.get_native_id() if pid is None else pid
    try:
        os.setpriority(os.PRIO_PROCESS, target, nice)
    except (PermissionError, OSError, AttributeError) as exc:
        if not _warned.is_set():
            _warned.set()
            log.warning("could not raise scheduling priority to nice %d (%s): deadline-bound "
                        "threads run at the default priority", nice, exc)
        return False
    return True


SWITCH_INTERVAL_S = 0.001  # CPython's default 5 ms lets a busy thread hold a waker that long


def tune_interpreter_for_latency() -> None:
    """For a long-running process that hosts control loops beside a busy server (the app):
    hand the GIL over sooner, and move everything alive after start-up (the loaded libraries,
    meshes, the policy) out of the garbage collector's reach. A full collection then scans
    only what was made since (under a thousand objects in the soak) rather than the start-up
    heap, whose full collections paused every thread for 15-100 ms here."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    gc.collect()
    gc.freeze()
    # Every thread, not just the control loops: a thread that holds the GIL at the default
    # priority while a browser takes the core would keep a raised control thread waiting.
    for task in Path("/proc/self/task").iterdir():
        raise_priority(pid=int(task.name))


_pause_lock = threading.Lock()
_pauses = 0
_was_enabled = True


def pause_collector(collect: bool = True) -> None:
    """Hold the cyclic garbage collector off until as many `resume_collector` calls; for a
    deadline-bound stretch that no `with` block spans (a glove armed by one call and
    stopped by another). `collect` as in `collector_paused`."""
    global _pauses, _was_enabled
    with _pause_lock:
        if _pauses == 0:
            _was_enabled = gc.isenabled()
            if collect:
                gc.unfreeze()   # lets this collection free cycles among what was frozen
                gc.collect()
                gc.freeze()
            gc.disable()
        _pauses += 1


def resume_collector() -> None:
    """End one `pause_collector`; collections resume when the last one ends."""
    global _pauses
    with _pause_lock:
        if _pauses == 0:
            raise RuntimeError("resume_collector without a pause_collector to end")
        _pauses -= 1
        if _pauses == 0 and _was_enabled:
            gc.enable()


@contextlib.contextmanager
def collector_paused(collect: bool = True) -> Iterator[None]:
    """Hold the cyclic garbage collector off while a deadline-bound section runs (a grasp
    on the glove). A full collection holds every thread of the process, the glove's
    keep-alive included. Measured in the test process beside Chromium (2 cores): full
    collections of 0.1-0.30 s every few seconds, each a silence of the host as long, and
    the firmware's watchdog releases the glove after 0.3 s. Freezing the heap at the start
    alone left them at up to 0.3 s, from what the app made since.

    The section starts with a full collection and freezes what survives, so collections
    resume on a clean heap; `collect` False skips it, for a section that may begin with the
    glove already armed (a calibration's next step), which that collection would silence.
    Collections resume when the last paused section ends (sections nest, across threads).
    Reference counting still frees what is not in a cycle at once; only cycles wait the
    section's length (a grasp: at most a minute)."""
    pause_collector(collect)
    try:
        yield
    finally:
        resume_collector()
