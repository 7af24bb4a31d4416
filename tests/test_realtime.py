"""Scheduling priority for deadline-bound threads, and the machine stall probe the soak
reads its deadline misses against."""

from __future__ import annotations

import os
import threading

import pytest

from bench.stall_probe import StallProbe
from glove.realtime import raise_priority


def test_raise_priority_sets_this_threads_niceness_or_says_it_could_not():
    got: dict[str, object] = {}

    def worker() -> None:   # a thread of its own, so the test process keeps its priority
        got["raised"] = raise_priority(5)
        got["nice"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert got["raised"] is True   # raising niceness (lowering priority) is always allowed
    assert got["nice"] == 5


@pytest.mark.parametrize("nice", [-21, 20])
def test_raise_priority_refuses_a_niceness_outside_linux_range(nice):
    with pytest.raises(ValueError, match="nice must be in -20..19"):
        raise_priority(nice)


def test_stall_probe_reports_its_wakeups():
    r = StallProbe(0.3, late_ms=5.0).result()
    assert r["wakeups"] > 10
    assert 0 <= r["stalls"] <= r["wakeups"]
    assert r["max_late_ms"] >= 0.0
