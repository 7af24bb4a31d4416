"""The recorder: batched writes, periodic flush, trial end, events, drops, concurrent reads."""

from __future__ import annotations

import dataclasses
import sqlite3
import threading
import time

import numpy as np
import pytest

from glove.device import Command, Fault, Mode
from sessions import Recorder, SessionStore, SessionStoreError, trial_samples
from sessions.synthetic import observation


@pytest.fixture
def store(tmp_path):
    s = SessionStore(tmp_path / "s.db")
    s.create_patient("P-0001", "right")
    s.register_glove("sim", "n/a")
    yield s
    s.close()


@pytest.fixture
def session(store):
    return store.start_session("P-0001", "sim", operator="t", device_kind="sim")


def _wait_for(predicate, timeout_s: float = 10.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_records_every_sample_and_closes_trial(store, session) -> None:
    with Recorder(store) as rec:
        trial = rec.start_trial(session.id, "tip", "small box", policy_name="ddpg",
                                policy_version="1.0")
        obs = [observation(i * 0.01, grasp="tip") for i in range(500)]
        assert all(rec.record(trial.id, o) for o in obs)
        rec.log_event(session.id, "fault", "stall", trial_id=trial.id, t_s=2.0,
                      faults=int(Fault.STALL))
        done = rec.end_trial(trial.id, status="completed", success=True, slip_m=0.002).result(10)
        assert rec.stats.written == 500 and rec.stats.pending == 0
    assert done.status == "completed" and done.success is True
    assert done.duration_s == pytest.approx(4.99)
    samples = trial_samples(store, trial.id)
    assert len(samples) == 500
    # Exact trial time from the first sample: i * 10 ms, not the float i * 0.01 handed over.
    assert samples.t_us.tolist() == [i * 10_000 for i in range(500)]
    assert samples.t_s.tolist() == [i * 10_000 / 1_000_000 for i in range(500)]
    assert store.get_trial(trial.id).device_t0_us == 0
    np.testing.assert_array_equal(samples.measured, [o.force for o in obs])
    assert done.peak_force_n == pytest.approx(samples.measured[:, :5].max())
    assert done.peak_torque_nm == pytest.approx(samples.measured[:, 5].max())
    # Tip grasp: middle, ring and little hold a position, so they have no planned force.
    assert np.isnan(samples.planned[:, 2:5]).all() and not np.isnan(samples.planned[:, :2]).any()
    assert (samples.mode[:, 2] == 2).all()
    (event,) = store.events(trial_id=trial.id)
    assert (event.kind, event.faults) == ("fault", int(Fault.STALL))


def test_planned_command_given_beside_the_observation(store, session) -> None:
    with Recorder(store) as rec:
        trial = rec.start_trial(session.id, "cylinder", "jar", policy_name="p",
                                policy_version="1")
        bare = dataclasses.replace(observation(0.0), commanded=None)
        rec.record(trial.id, bare)
        rec.record(trial.id, dataclasses.replace(bare, time_s=0.1),
                   command=Command.all(Mode.FORCE, 4.5))
        rec.record(trial.id, observation(0.2, faults=Fault.OVER_FORCE | Fault.STALL))
        rec.end_trial(trial.id, status="completed").result(10)
    s = trial_samples(store, trial.id)
    assert np.isnan(s.planned[0]).all() and (s.mode[0] == -1).all()
    assert (s.planned[1] == 4.5).all() and (s.mode[1] == int(Mode.FORCE)).all()
    assert s.faults.tolist() == [0, 0, int(Fault.OVER_FORCE | Fault.STALL)]


def test_close_interrupts_open_trials(store, session) -> None:
    rec = Recorder(store)
    trial = rec.start_trial(session.id, "tip", "pen", policy_name="p", policy_version="1")
    rec.record(trial.id, observation(0.0))
    rec.close()
    rec.close()  # twice is harmless
    t = store.get_trial(trial.id)
    assert t.status == "interrupted" and "closed" in t.stop_reason
    assert len(trial_samples(store, trial.id)) == 1


def test_flushes_on_its_own_without_trial_end(store, session) -> None:
    with Recorder(store, flush_interval_s=0.1) as rec:
        trial = rec.start_trial(session.id, "sphere", "orange", policy_name="p",
                                policy_version="1")
        for i in range(20):
            rec.record(trial.id, observation(i * 0.01))
        reader = SessionStore(store.path, readonly=True)
        assert _wait_for(lambda: len(trial_samples(reader, trial.id)) == 20)
        reader.close()
        rec.end_trial(trial.id, status="stopped").result(10)


def test_refuses_unknown_or_closed_trials_and_bad_input(store, session) -> None:
    with Recorder(store) as rec:
        with pytest.raises(SessionStoreError, match="not open"):
            rec.record(12345, observation(0.0))
        trial = rec.start_trial(session.id, "tip", "pen", policy_name="p", policy_version="1")
        with pytest.raises(SessionStoreError, match="obs"):
            rec.record(trial.id, {"time_s": 0.0})  # type: ignore[arg-type]
        with pytest.raises(SessionStoreError, match="status"):
            rec.end_trial(trial.id, status="won")
        rec.end_trial(trial.id, status="completed").result(10)
        with pytest.raises(SessionStoreError, match="not open"):
            rec.record(trial.id, observation(0.0))
        with pytest.raises(SessionStoreError, match="event kind"):
            rec.log_event(session.id, "bogus")
        with pytest.raises(SessionStoreError, match="session 999 not found"):
            rec.log_event(999, "note")
    with pytest.raises(SessionStoreError, match="read-only"):
        Recorder(SessionStore(store.path, readonly=True))


def test_full_queue_drops_are_counted_logged_and_stored(store, session, caplog) -> None:
    rec = Recorder(store, max_pending=50)
    trial = rec.start_trial(session.id, "cylinder", "jar", policy_name="p", policy_version="1")
    # Stall the writer: another connection holds the write lock.
    blocker = sqlite3.connect(store.path, isolation_level=None)
    blocker.execute("BEGIN IMMEDIATE")
    try:
        rec.record(trial.id, observation(0.0))
        time.sleep(0.4)  # the writer takes that sample and blocks on the lock
        accepted = [rec.record(trial.id, observation(i * 0.01)) for i in range(1, 201)]
    finally:
        blocker.execute("ROLLBACK")
        blocker.close()
    dropped = accepted.count(False)
    assert dropped > 0
    done = rec.end_trial(trial.id, status="completed").result(20)
    rec.close()
    stats = rec.stats
    assert stats.dropped == dropped == done.samples_dropped
    assert stats.written + stats.dropped + stats.failed == stats.recorded == 201
    assert len(trial_samples(store, trial.id)) == stats.written
    assert any(e.kind == "samples_dropped" for e in store.events(trial_id=trial.id))
    assert "queue full" in caplog.text


def test_concurrent_reading_while_recording(store, session) -> None:
    rec = Recorder(store, flush_interval_s=0.05)
    trial = rec.start_trial(session.id, "cylinder", "bottle", policy_name="p",
                            policy_version="1")
    n = 3000
    t_given: list[float] = []

    def produce() -> None:
        for i in range(n):
            obs = observation(i * 0.01)
            # The exact time it is stored at (i * 10 ms), appended before handing it over:
            # readers never run ahead.
            t_given.append(i * 10_000 / 1_000_000)
            rec.record(trial.id, obs)
            if i % 100 == 0:
                time.sleep(0.01)

    producer = threading.Thread(target=produce)
    reader = SessionStore(store.path, readonly=True)
    producer.start()
    counts = []
    while producer.is_alive() or not counts or counts[-1] < n:
        s = trial_samples(reader, trial.id)
        counts.append(len(s))
        # Every snapshot is a prefix of what was handed over, in order.
        np.testing.assert_array_equal(s.t_s, t_given[:len(s)])
        if not producer.is_alive() and counts[-1] < n:
            rec.flush()
    producer.join()
    rec.end_trial(trial.id, status="completed").result(10)
    rec.close()
    assert counts == sorted(counts) and counts[-1] == n and len(set(counts)) > 2
    reader.close()


def test_a_batch_refused_while_the_database_is_locked_is_kept_and_committed_later(
        store, session, monkeypatch) -> None:
    """Another program holds the write lock past the busy timeout: the batch with a safety
    stop's event and the trial's end is tried again, not thrown away, and the trial closes
    once the lock is gone (before, the event and the end were lost and the trial stayed
    'running')."""
    import sessions.db as sdb

    monkeypatch.setattr(sdb, "BUSY_TIMEOUT_S", 0.2)
    with Recorder(store) as rec:
        trial = rec.start_trial(session.id, "cylinder", "glue_jar", policy_name="p",
                                policy_version="1")
        for i in range(20):
            rec.record(trial.id, observation(i / 10))
        rec.flush()
        other = sqlite3.connect(store.path, isolation_level=None)
        other.execute("BEGIN IMMEDIATE")            # a backup, a second program
        for i in range(20, 40):
            rec.record(trial.id, observation(i / 10))
        rec.log_event(session.id, "safety_stop", "over_force: index", trial_id=trial.id)
        done = rec.end_trial(trial.id, status="stopped", stop_reason="over_force: index")
        time.sleep(1.0)                             # several refused commits meanwhile
        assert not done.done()
        other.execute("ROLLBACK")
        other.close()
        closed = done.result(timeout=10)
        assert closed.status == "stopped" and closed.stop_reason == "over_force: index"
        assert rec.stats.written == 40 and rec.stats.failed == 0
    assert [e.kind for e in store.events(trial_id=trial.id)] == ["safety_stop"]
    assert len(trial_samples(store, trial.id)) == 40
