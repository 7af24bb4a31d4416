"""The emulator's fault injection itself: each SimKind 10-13 over the link (SIM_SET) and out
of band (stdin) does what the drills rely on, and bad injections are refused."""

from __future__ import annotations

import time

import pytest

from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove import protocol as p
from glove.device import (
    N_ACTUATORS,
    ActuatorSetpoint,
    Command,
    DeviceError,
    Fault,
    GraspTask,
    Mode,
)
from glove.serial_device import SerialConfig, SerialDevice

INDEX = 1


@pytest.fixture()
def rig():
    emu = EmulatorProcess(EmulatorConfig(seed=5, object_at=1.0))
    emu.start()
    dev = SerialDevice(SerialConfig(emu.port, kind="emulator"))
    yield emu, dev
    dev.close()
    emu.stop()


def _wait_frames(dev: SerialDevice, n: int) -> None:
    deadline = time.monotonic() + 10
    while dev.telemetry_count < n and time.monotonic() < deadline:
        time.sleep(0.05)
    assert dev.telemetry_count >= n


def _close_index(position_m: float) -> Command:
    sps = [ActuatorSetpoint(Mode.OFF)] * 6
    sps[INDEX] = ActuatorSetpoint(Mode.POSITION, position_m)
    return Command(tuple(sps))


def test_jam_over_the_link_stalls_the_release_and_freeing_lets_it_move(rig):
    emu, dev = rig
    dev.reset(GraspTask("tip", "small_box"))
    for _ in range(5):
        obs = dev.step(_close_index(0.004))
    closed = obs.position[INDEX]
    dev.sim_set(p.SimKind.JAM, INDEX, 1.0)                # in band, as a bench host would
    release = Command(tuple(ActuatorSetpoint(Mode.RELEASE if i == INDEX else Mode.OFF)
                            for i in range(N_ACTUATORS)))
    for _ in range(25):                                   # 2.5 s of commands at 10 Hz
        obs = dev.step(release)
        if obs.faults & Fault.STALL:
            break
    assert obs.faults & Fault.STALL
    assert abs(obs.position[INDEX] - closed) < 0.0003     # it could not open
    assert emu.events_named("stall")[0]["axis"] == INDEX
    emu.jam(INDEX, jammed=False)                          # out of band
    dev.reset(GraspTask("tip", "small_box"))              # re-arm clears the latched stall
    for _ in range(10):
        obs = dev.step(_close_index(0.004))
    assert obs.position[INDEX] > 0.001 and not obs.faults & Fault.STALL


def test_pinned_current_sense_releases_and_unpinning_clears_on_arm(rig):
    emu, dev = rig
    dev.reset(GraspTask("tip", "small_box"))
    dev.step(_close_index(0.004))
    emu.pin_sensor(INDEX)
    for _ in range(3):
        obs = dev.step(_close_index(0.004))
    assert obs.faults & Fault.SENSOR_RANGE
    emu.wait_for("sensor_range", timeout_s=2.0)
    emu.pin_sensor(INDEX, pinned=False)
    obs = dev.reset(GraspTask("tip", "small_box"))
    obs = dev.step(_close_index(0.0))
    assert not obs.faults & Fault.SENSOR_RANGE


def test_telemetry_stall_then_resume_keeps_the_link(rig):
    emu, dev = rig
    count = dev.telemetry_count
    emu.stall_telemetry(0.3)              # shorter than the host's 0.5 s silence timeout
    emu.stall_telemetry(0.0)              # and ended early
    dev.ping()
    assert dev.link_loss is None
    assert dev.telemetry_count >= count


def test_reset_gives_a_new_boot_id_disarmed_with_the_reset_flag(rig):
    emu, dev = rig
    dev.reset(GraspTask("cylinder", "glue_jar"))
    # Past 20 frames, the restarted device's seq (from 0 again) lies behind the host's replay
    # window: its RESET fault is what lets its telemetry through, with the link still up.
    _wait_frames(dev, 20)
    old = dev._boot_id
    ev = emu.reset_firmware()
    assert ev["detail_us"] != old
    deadline = time.monotonic() + 2.0
    while not dev.step(Command.all(Mode.OFF)).faults & Fault.RESET:
        assert time.monotonic() < deadline, "no RESET within 2 s of the restart"
    assert dev.link_loss is None
    assert dev.observation().faults & Fault.NOT_ARMED
    dev.reconnect()
    obs = dev.observation()
    assert obs.faults & Fault.RESET and obs.faults & Fault.NOT_ARMED
    assert dev._boot_id == ev["detail_us"]


def test_reset_with_a_link_gap_drops_the_port_like_native_usb(tmp_path):
    link = tmp_path / "glove"
    emu = EmulatorProcess(EmulatorConfig(link=link))
    emu.start()
    dev = SerialDevice(SerialConfig(str(link), kind="emulator"))
    try:
        n = len(emu.events)
        emu.reset_firmware(link_gap_s=0.5)
        emu.wait_for("unplugged", timeout_s=2.0, after=n)
        emu.wait_for("ready", timeout_s=3.0, after=n)
        dev.reconnect()
        assert dev.observation().faults & Fault.RESET
    finally:
        dev.close()
        emu.stop()


@pytest.mark.parametrize("kind,target,value", [
    (p.SimKind.JAM, 6, 1.0), (p.SimKind.JAM, INDEX, 0.5), (p.SimKind.SENSOR_PIN, 8, 1.0),
    (p.SimKind.TELEMETRY_STALL_S, 0, -1.0), (p.SimKind.TELEMETRY_STALL_S, 0, 61.0),
    (p.SimKind.RESET_FIRMWARE, 0, -0.5), (99, 0, 0.0)])
def test_bad_injections_are_refused_both_ways(rig, kind, target, value):
    emu, dev = rig
    with pytest.raises(DeviceError, match="BAD_VALUE"):  # UNSUPPORTED: a board's answer
        dev.sim_set(int(kind), target, value)
    with pytest.raises(ValueError, match="refused"):
        emu.inject(int(kind), target, value)
    assert not emu.events_named("reset")


def test_bad_emulator_config_is_refused():
    for kw in ({"telemetry_hz": 0}, {"telemetry_hz": 101}, {"object_at": float("nan")},
               {"object_at": 0.0}, {"seed": -1}):
        with pytest.raises(ValueError):
            EmulatorConfig(**kw)  # type: ignore[arg-type]
