"""A session's events and alarms for the Review tab: the store returns them in order with
their trial's grasp and object and who acknowledged each alarm; the Review tab says them in
plain words, with the stored technical line apart."""

from __future__ import annotations

import pytest

from app.event_words import event_words, events_table
from app.words import RAW_IDENTIFIERS, local_clock_words, local_time_words
from sessions import NotFoundError, SessionStore
from sessions.review import session_events
from tests.browser_util import assert_plain_words


@pytest.fixture()
def store(tmp_path):
    s = SessionStore(tmp_path / "s.db")
    s.create_patient("P-0801", "right")
    s.register_glove("glove-1", "1.0.0")
    yield s
    s.close()


def _session_with_events(store: SessionStore) -> tuple[int, int, list[int]]:
    """A session on the emulated glove: a trial stopped for over-force (the alarm as the app
    raises it, acknowledged), a lost link (not acknowledged), Stop pressed."""
    session = store.start_session("P-0801", "glove-1", operator="dr-a", device_kind="emulator")
    trial = store.start_trial(session.id, "cylinder", "glue_jar", policy_name="ddpg",
                              policy_version="1")
    stop = store.log_event(
        session.id, "safety_stop",
        "The index finger pressed too hard (13.20 N against its limit of 13.00 N), so the "
        "glove stopped and opened. [over_force actuator 1: 13.2 > 13.0]",
        trial_id=trial.id, t_s=12.5)
    store.acknowledge_event(stop.id, "dr-a")
    ack = store.log_event(session.id, "operator_action", "alarm acknowledged: The index ...")
    store.end_trial(trial.id, status="stopped", stop_reason="over_force")
    lost = store.log_event(session.id, "link_lost", "The glove link was lost (HEARTBEAT_TIMEOUT "
                                                    "missing). [serial read timeout]")
    pressed = store.log_event(session.id, "operator_action",
                              "stop: Stop pressed in the browser at 127.0.0.1")
    fault = store.log_event(session.id, "fault", "glove glove-1 reports RESET: restarted",
                            faults=64)
    return session.id, trial.id, [stop.id, ack.id, lost.id, pressed.id, fault.id]


def test_session_events_come_in_order_with_their_trial_and_acknowledgement(store):
    sid, trial_id, ids = _session_with_events(store)
    other = store.start_session("P-0801", "glove-1", operator="dr-a", device_kind="sim")
    store.log_event(other.id, "note", "another session's note")
    items = session_events(store, sid)
    assert [i.event.id for i in items] == ids
    stop = items[0]
    assert (stop.grasp_type, stop.object_name, stop.event.trial_id) == \
        ("cylinder", "glue_jar", trial_id)
    assert stop.event.acknowledged and stop.event.acknowledged_by == "dr-a"
    assert stop.event.acknowledged_at is not None
    assert items[2].event.kind == "link_lost" and not items[2].event.acknowledged
    assert items[2].grasp_type is None
    assert [i.event.detail for i in session_events(store, other.id)] == \
        ["another session's note"]
    with pytest.raises(NotFoundError, match="session 999"):
        session_events(store, 999)


def test_events_read_in_plain_words_with_the_technical_line_apart(store):
    sid, _, _ = _session_with_events(store)
    items = session_events(store, sid)
    words = [event_words(i) for i in items]
    stop, _, lost, pressed, fault = words
    assert stop.heading == "Safety stop (during the cylinder grasp of the glue jar)"
    assert stop.sentence.startswith("The index finger pressed too hard (13.20 N")
    assert "[" not in stop.sentence
    assert stop.acknowledged == (f"acknowledged by dr-a, "
                                 f"{local_time_words(items[0].event.acknowledged_at or '')}")
    assert "over_force actuator 1" in stop.technical and "12.500 s" in stop.technical
    # The lost link's alarm sentence names a code identifier (HEARTBEAT_TIMEOUT, a fault's name):
    # the kind's own sentence is said instead, and it was never acknowledged.
    assert lost.sentence == "The connection to the glove was lost; its own watchdog opens it."
    assert lost.acknowledged == ""
    assert pressed.heading == "Stop" and pressed.sentence.startswith("Stop was pressed")
    assert stop.when == local_clock_words(items[0].event.created_at)
    assert fault.sentence.startswith("The glove reported a fault: ")
    assert "RESET" in fault.technical
    plain, technical = events_table(items)
    assert_plain_words(plain)
    assert any(r in technical for r in RAW_IDENTIFIERS)   # the detail is all there
    assert plain.count("\n") == len(items) + 1             # header, rule, one row each


def test_an_alarms_technical_part_with_brackets_of_its_own_stays_off_the_sentence(store):
    """pyserial's error on a real port reads "[Errno 5] Input/output error": the sentence ends
    at the first " [" (the last one cut the technical part in two, onto the screen)."""
    session = store.start_session("P-0801", "glove-1", operator="dr-a", device_kind="hardware")
    said = ("The glove link was lost: the cable was unplugged or the glove lost power. Check "
            "the cable, then reconnect.")
    store.log_event(session.id, "link_lost",
                    f"{said} [read failed (read failed: [Errno 5] Input/output error)]")
    (item,) = session_events(store, session.id)
    words = event_words(item)
    assert words.sentence == said
    assert "Errno 5" in words.technical


def test_a_session_with_no_events_says_so(store):
    session = store.start_session("P-0801", "glove-1", operator="dr-a", device_kind="sim")
    plain, technical = events_table(session_events(store, session.id))
    assert plain.startswith("Nothing was recorded") and technical == ""


def test_local_time_words_read_a_stored_utc_time(monkeypatch):
    monkeypatch.setenv("TZ", "Europe/Berlin")
    import time

    time.tzset()
    try:
        assert local_time_words("2026-12-17T08:05:09.123456Z") == "17 Dec 2026, 09:05"
        assert local_clock_words("2026-12-17T08:05:09.923456Z") == "09:05:09"
        assert local_time_words("2026-07-01T23:30:00Z", with_time=False) == "2 Jul 2026"
        with pytest.raises(ValueError, match="iso_utc"):
            local_time_words("yesterday")
    finally:
        monkeypatch.delenv("TZ")
        time.tzset()


def test_each_event_says_who_was_in_control(store):
    session = store.start_session("P-0801", "glove-1", operator="dr-a", device_kind="sim")
    store.log_event(session.id, "operator_action", "browser 2 took control", operator="dr-b")
    store.log_event(session.id, "note", "samples dropped")   # the machine alone
    items = session_events(store, session.id)
    assert [event_words(i).who for i in items] == ["dr-b", ""]
    plain, _ = events_table(items)
    rows = plain.splitlines()[2:]
    assert "| dr-b |" in rows[0] and "| — |" in rows[1]
