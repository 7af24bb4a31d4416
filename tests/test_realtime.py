"""Scheduling priority for deadline-bound threads, and the machine stall probe the soak
reads its deadline misses against."""

from __future__ import annotations

import gc
import os
import threading

import pytest

from bench.stall_probe import StallProbe
from glove.realtime import collector_paused, pause_collector, raise_priority, resume_collector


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


def test_collector_paused_holds_collections_off_and_gives_them_back():
    runs: list[int] = []

    def note(phase: str, info: dict[str, int]) -> None:
        if phase == "start":
            runs.append(info["generation"])

    assert gc.isenabled()
    gc.callbacks.append(note)
    try:
        with collector_paused():
            runs.clear()                    # the section's own opening collection
            with collector_paused():        # nested: still off
                cycles = [[] for _ in range(50_000)]
                for c in cycles:
                    c.append(c)             # containers in cycles: what triggers a collection
                del cycles
            assert not gc.isenabled()
            assert runs == []
        assert gc.isenabled()
        leftovers = [[] for _ in range(50_000)]
        for c in leftovers:
            c.append(c)
        assert runs, "no collection ran after the section"
    finally:
        gc.callbacks.remove(note)


def test_collector_paused_leaves_a_disabled_collector_disabled():
    gc.disable()
    try:
        with collector_paused():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()


def test_collector_paused_without_its_opening_collection_collects_nothing():
    runs: list[int] = []
    gc.callbacks.append(lambda phase, info: runs.append(1) if phase == "start" else None)
    try:
        with collector_paused(collect=False):
            assert not gc.isenabled()
        assert runs == [] and gc.isenabled()
    finally:
        gc.callbacks.pop()


def test_a_pause_taken_on_one_thread_ends_on_another():
    """A glove armed by the runner's thread may be released by the serial reader's (the
    link lost): the pause is the process's, not the thread's."""
    pause_collector(collect=False)
    ended: list[bool] = []
    try:
        assert not gc.isenabled()
        done = threading.Thread(target=lambda: (resume_collector(), ended.append(True)))
        done.start()
        done.join()
        assert ended and gc.isenabled()
    finally:
        if not ended:   # never leave the rest of the session without its collector
            resume_collector()


def test_a_resume_without_a_pause_is_refused():
    assert gc.isenabled()           # no pause left over from elsewhere, which this would end
    with pytest.raises(RuntimeError, match="without a pause_collector"):
        resume_collector()
    assert gc.isenabled()
