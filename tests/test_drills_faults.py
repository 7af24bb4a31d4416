"""Fault drills, end to end: the app runs a glove trial on the emulated firmware, a fault is
injected mid-grasp, and each drill asserts the safe outcome (trial stopped, glove released or
never driven again, alarm raised) and the event stored in the session database.

Faults come from the emulator (`EmulatorProcess`: unplug, firmware reset, telemetry stall,
jammed actuator, sensor pinned at full scale) or from a controller that misbehaves.
"""

from __future__ import annotations

import numpy as np
import pytest

from app import requests as rq
from glove.device import N_ACTUATORS, ActuatorSetpoint, Command, Fault, Mode
from policy.learned import LearnedController
from policy.runner import HoldController
from tests.browser_util import assert_plain_words, wait_until
from tests.drill_util import (
    GloveTrial,
    connect_glove,
    make_app,
    start_emulator,
    start_glove_trial,
    wait_trial_ended,
)

INDEX, MIDDLE = 1, 2


@pytest.fixture()
def app(tmp_path):
    a = make_app(tmp_path)
    yield a
    a.stop()


@pytest.fixture()
def emulator(request, tmp_path):
    cfg = getattr(request, "param", {})
    emu = start_emulator(tmp_path, **cfg)
    yield emu
    emu.stop()


def _assert_stopped_with_alarm(trial: GloveTrial, *kinds: str) -> None:
    app = trial.app
    wait_trial_ended(app)
    assert app.state.result is not None
    assert app.state.result.status in ("safety_stopped", "stopped"), app.state.result
    tid = app.state.result.trial
    assert app.store.get_trial(tid).status == "stopped"
    assert app.state.alarms, "the operator must see an alarm"
    for text in (*(a.message for a in app.state.alarms), app.state.message):
        assert_plain_words(text)
    stored = trial.kinds()
    for kind in kinds:
        assert kind in stored, stored
    # The alarm points at its stored event, so acknowledging it is recorded too.
    assert all(a.event_id is not None for a in app.state.alarms)


def _assert_no_motion_until_rearmed(trial: GloveTrial) -> None:
    """No actuator is driven: every mode OFF and no new run while the alarm stands."""
    app = trial.app
    app.submit(rq.RunOnGlove(client_id=-1, grasp="cylinder", object_name="glue_jar",
                             confirmed=True))
    assert app.wait_idle()
    assert app.state.trial.phase == "idle"
    assert "alarm" in app.state.message.lower() or "connect" in app.state.message.lower()


# --- 1. serial link lost mid-grasp -------------------------------------------------------

def test_link_lost_mid_grasp_stops_alarms_logs_and_the_firmware_releases(tmp_path):
    app = make_app(tmp_path, glove=None)
    try:
        trial = start_glove_trial(app, "emulator")
        emu = trial.emulator
        n = len(emu.events)
        emu.unplug()
        _assert_stopped_with_alarm(trial, "fault")
        wait_until(lambda: "link_lost" in trial.kinds(), timeout_s=5, what="link_lost event")
        assert not app.state.glove.connected
        ev = emu.wait_for("watchdog", timeout_s=5.0, after=n)
        assert ev["t_us"] - ev["detail_us"] <= 350_000   # 300 ms watchdog, checked every pass
        _assert_no_motion_until_rearmed(trial)
    finally:
        app.stop()


# --- 2. firmware reset mid-grasp -----------------------------------------------------------

def _past_the_silence_window(app) -> None:
    """Past 20 device frames, a restarted device's seq (from 0 again) lies behind the host's
    replay window: only the RESET fault it reports lets its frames through."""
    wait_until(lambda: app.hub.glove.telemetry_count >= 20, what="20 telemetry frames")


def test_firmware_reset_mid_grasp_stops_and_nothing_moves_until_rearmed(app, emulator):
    trial = start_glove_trial(app, emulator.port)
    _past_the_silence_window(app)
    old_boot = app.hub.glove._boot_id  # type: ignore[union-attr]
    mark = len(emulator.events)
    reset = emulator.reset_firmware()
    assert reset["detail_us"] != old_boot
    _assert_stopped_with_alarm(trial, "safety_stop")
    # The restarted core counts its encoders from where the reset left the fingers (closed
    # on the jar): the app's STOP homes every digit open to its end stop, and then the core
    # is disarmed and never drives an actuator again on its own. Each homing eases off the
    # end stop (it cannot tell it from a finger that will not extend) and then opens.
    def axes(name: str) -> set[int]:
        return {e["axis"] for e in emulator.events_named(name, after=mark)}

    wait_until(lambda: axes("homed") == axes("eased") == axes("released") == set(range(6)),
               timeout_s=10, what="every axis homed, eased off its end stop and opened")
    after = len(emulator.events)
    app.submit(rq.AcknowledgeAlarm(client_id=-1, alarm_id=app.state.alarms[0].id))
    for a in app.state.alarms[1:]:
        app.submit(rq.AcknowledgeAlarm(client_id=-1, alarm_id=a.id))
    assert app.wait_idle()
    connect_glove(app, emulator.port)          # the operator reconnects
    dev = app.hub.glove
    assert dev is not None
    assert dev.observation().faults & Fault.NOT_ARMED
    t = dev.telemetry  # type: ignore[attr-defined]
    assert all(m == Mode.OFF for m in t.mode)
    count = dev.telemetry_count  # type: ignore[attr-defined]
    wait_until(lambda: dev.telemetry_count >= count + 5, what="telemetry")  # type: ignore
    assert all(m == Mode.OFF for m in dev.telemetry.mode)  # type: ignore[attr-defined]
    assert not emulator.events_named("armed", after=after)
    acked = [e for e in trial.events() if e.acknowledged]
    assert acked, "acknowledging the alarm is stored"


def test_firmware_reset_is_reported_as_a_reset(app, emulator):
    trial = start_glove_trial(app, emulator.port)
    _past_the_silence_window(app)
    emulator.reset_firmware()
    wait_trial_ended(app)
    assert app.state.result is not None
    assert "RESET" in app.state.result.stop_reason, app.state.result.stop_reason
    del trial


def test_after_a_firmware_reset_the_reconnected_glove_reports_reset(app, emulator):
    trial = start_glove_trial(app, emulator.port)
    _past_the_silence_window(app)
    emulator.reset_firmware()
    wait_trial_ended(app)
    connect_glove(app, emulator.port)
    assert app.hub.glove.observation().faults & Fault.RESET  # type: ignore[union-attr]
    restarted = [e for e in trial.events() if e.kind == "fault" and "RESET" in e.detail]
    assert restarted, "the reconnect that finds a restarted firmware is logged"
    assert "restarted" in app.state.message


# --- 3. telemetry stalls while the link stays up -------------------------------------------

def test_telemetry_stall_is_detected_and_the_watchdog_releases(app, emulator):
    trial = start_glove_trial(app, emulator.port)
    n = len(emulator.events)
    emulator.stall_telemetry(3.0)
    _assert_stopped_with_alarm(trial, "fault")
    assert "telemetry" in app.state.result.stop_reason  # type: ignore[union-attr]
    # The host stops commanding once it declared the link lost: the firmware releases.
    ev = emulator.wait_for("watchdog", timeout_s=5.0, after=n)
    assert ev["t_us"] - ev["detail_us"] <= 350_000
    emulator.wait_for("released", timeout_s=10.0, after=n)


# --- 4. a motor stalls -------------------------------------------------------------------

def test_jammed_actuator_is_a_stall_fault_and_a_safety_stop(app, emulator):
    # Tip grasp: middle, ring and little close in POSITION mode to 0.8 of their stroke. A
    # seized middle finger is driven only gently there (POSITION's current limit: as a digit
    # blocked by the object); when the glove must open, its release cannot move and faults
    # STALL, which the runner, watching the glove open, makes a safety stop with an alarm.
    trial = start_glove_trial(app, emulator.port, grasp="tip", object_name="small_box",
                              min_samples=1)
    # Seized once it has closed a little: a middle finger seized still open is open when
    # the glove must open, and nothing stalls (the test raced the finger's first mm).
    wait_until(lambda: trial.samples[-1].observation.position[MIDDLE] > 0.001, timeout_s=10,
               what="the middle finger closing")
    n = len(emulator.events)
    emulator.jam(MIDDLE)
    _assert_stopped_with_alarm(trial, "safety_stop")
    ev = emulator.wait_for("stall", timeout_s=5.0, after=n)
    assert ev["axis"] == MIDDLE
    assert "STALL" in app.state.result.stop_reason  # type: ignore[union-attr]
    stop = [e for e in trial.events() if e.kind == "safety_stop"]
    assert stop and "STALL" in stop[-1].detail
    # The therapist reads which digit could not open, and to check the hand.
    assert any(a.message.startswith("The middle finger could not open: a motor was driven but "
                                    "did not move") and "Check the patient's hand" in a.message
               for a in app.state.alarms), app.state.alarms


# --- 5. a sensor reads out of range ----------------------------------------------------------

@pytest.mark.parametrize("target", [INDEX, 7], ids=["index_current_sense", "index_fsr"])
def test_sensor_pinned_out_of_range_is_a_safety_stop(app, emulator, target):
    trial = start_glove_trial(app, emulator.port)
    emulator.pin_sensor(target)
    _assert_stopped_with_alarm(trial, "safety_stop")
    assert "SENSOR_RANGE" in app.state.result.stop_reason  # type: ignore[union-attr]
    if target < N_ACTUATORS:   # current unknown: the firmware opens that actuator itself
        emulator.wait_for("sensor_range", timeout_s=5.0)
    obs = app.hub.glove.observation()  # type: ignore[union-attr]
    assert obs.faults & Fault.SENSOR_RANGE


# --- 6. the policy returns NaN or an out-of-range action ------------------------------------

class _NanAfter:
    name, version = "nan-after", "1"

    def __init__(self, k: int) -> None:
        self.k, self.n = k, 0

    def reset(self) -> None:
        self.n = 0

    def __call__(self, obs):
        self.n += 1
        a = np.full(N_ACTUATORS, 0.2, dtype=np.float32)
        if self.n > self.k:
            a[INDEX] = np.nan
        return a


def _over_range() -> HoldController:
    sps = [ActuatorSetpoint(Mode.FORCE, 2.0)] * N_ACTUATORS
    sps[INDEX] = ActuatorSetpoint(Mode.FORCE, 40.0)   # 13 N is the device's limit
    c = HoldController(Command(tuple(sps)))
    c.name, c.version = "over-range", "1"
    return c


@pytest.mark.parametrize("bad", ["nan", "over_range"])
def test_policy_nan_or_out_of_range_is_a_safety_stop(app, emulator, params, bad):
    ctl = LearnedController(_NanAfter(3), params) if bad == "nan" else _over_range()  # type: ignore[arg-type]
    app.hub.controller = ctl      # the glove runner is built with it on connect
    trial = start_glove_trial(app, emulator.port, min_samples=0)
    _assert_stopped_with_alarm(trial, "safety_stop")
    reason = app.state.result.stop_reason  # type: ignore[union-attr]
    assert ("finite" in reason) if bad == "nan" else ("outside" in reason), reason
    n = len(trial.samples)
    assert n == (3 if bad == "nan" else 0)       # the bad command never reached the glove
    stop = [e for e in trial.events() if e.kind == "safety_stop"]
    assert stop and "bad_command" in stop[-1].detail
    said = "The grasp controller failed" if bad == "nan" else \
        "asked the index finger for a force beyond what is allowed (40.00 N"
    assert said in app.state.message, app.state.message


# --- 7. the emulator's own physics blows up -------------------------------------------------

def test_a_blow_up_of_the_emulated_glove_is_a_void_trial_not_a_glove_fault(tmp_path):
    """The app's emulated glove (its physics plant): the simulated physics fails mid-grasp and
    the firmware reads the frozen world's pinned senses as SENSOR_RANGE and releases, as on a
    broken sensor. That is the emulator's failure, not the glove's: no alarm, no "Glove
    fault" in Review, no comparison with the simulation, nothing in the patient's progress."""
    from app.event_words import event_words
    from sessions.progress import patient_progress
    from sessions.review import session_events

    app = make_app(tmp_path, glove=None)
    try:
        trial = start_glove_trial(app, "emulator", min_samples=10)
        trial.emulator.poison()
        wait_trial_ended(app, timeout_s=30.0)
        result = app.state.result
        assert result is not None and result.void, (result.stop_reason, result.stop)
        assert result.success is None and not app.state.alarms, app.state.alarms
        assert app.state.message.startswith("The simulation's physics became unstable")
        assert_plain_words(app.state.message)
        assert "fault" not in trial.kinds(), trial.kinds()
        [stop] = [event_words(e) for e in session_events(app.store, app.state.session_id)
                  if e.event.kind == "safety_stop"]
        assert stop.sentence.startswith("On the emulated glove, the emulator's simulated "
                                        "physics became unstable"), stop
        assert stop.heading.startswith("Void trial"), stop.heading
        assert app.store.get_trial(result.trial).success is None
        assert app.store.trial_divergence(result.trial) is None
        assert patient_progress(app.store, app.state.patient) == []
    finally:
        app.stop()
