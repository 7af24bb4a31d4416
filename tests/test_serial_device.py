"""SerialDevice driving the emulator over its pseudo-terminal: the same firmware core, the same
bytes on the wire, the same driver a real glove on /dev/ttyACM0 gets."""

from __future__ import annotations

import gc
import os
import signal
import sys
import time

import pytest

from firmware.emulator_device import EmulatorDevice
from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove import protocol as p
from glove.device import (
    N_ACTUATORS,
    ActuatorSetpoint,
    Command,
    DeviceError,
    DeviceRefusedError,
    Fault,
    GloveDevice,
    GraspTask,
    LinkLostError,
    Mode,
)
from glove.kinematics import force_ratio
from glove.params import default_params
from glove.serial_config import list_ports
from glove.serial_device import STOP_SENDS, SerialConfig, SerialDevice
from tests.browser_util import wait_until

TASK = GraspTask("cylinder", "glue_jar")
INDEX, MIDDLE = 1, 2
HEARTBEAT_TIMEOUT_US = int(p.SPEC.heartbeat_timeout_s * 1e6)


def assert_watchdog_fired_at_300_ms(ev: dict) -> None:
    """The firmware's own clock: the release began at its first loop pass after 300 ms
    without a valid command (not earlier, and no pass after the deadline missed it)."""
    assert ev["t_us"] - ev["detail_us"] > HEARTBEAT_TIMEOUT_US
    assert ev["prev_poll_us"] - ev["detail_us"] <= HEARTBEAT_TIMEOUT_US


def one(axis: int, mode: Mode, value: float) -> Command:
    sp = [ActuatorSetpoint(Mode.OFF)] * N_ACTUATORS
    sp[axis] = ActuatorSetpoint(mode, value)
    return Command(tuple(sp))


@pytest.fixture(scope="module")
def emulator():
    emu = EmulatorProcess(EmulatorConfig(seed=2,
                                         link=_link_path()))
    emu.start()
    yield emu
    emu.stop()


def _link_path():
    from pathlib import Path
    return Path(f"/tmp/exoglove-test-{os.getpid()}")


@pytest.fixture
def device(emulator):
    dev = EmulatorDevice(SerialConfig(emulator.port))
    yield dev
    dev.close()


def test_hello_identifies_the_device(device):
    assert isinstance(device, GloveDevice)
    assert device.info.identity == "EXOGLOVE-EMU-001"
    assert device.info.firmware_version == "1.2.0"     # firmware.hpp's kFirmwareVersion
    assert device.control_period_s == pytest.approx(0.1)


def test_no_motion_until_reset_arms(device):
    # The last test's close released the glove (a homing, then its ease and opening, the
    # first time): a HELLO lets that release run on, so wait for it to end.
    wait_until(lambda: all(m == Mode.OFF for m in device.telemetry.mode), timeout_s=5,
               what="the release before this connection ended")
    obs = device.step(one(INDEX, Mode.POSITION, 0.008))
    for _ in range(5):
        obs = device.step(one(INDEX, Mode.POSITION, 0.008))
    assert obs.faults & Fault.NOT_ARMED
    assert obs.position[INDEX] < 0.0003


def test_position_control_closes_a_digit(device):
    obs = device.reset(TASK)
    assert obs.faults == Fault.NONE
    target = 0.007
    for _ in range(40):
        obs = device.step(one(INDEX, Mode.POSITION, target))
    assert obs.position[INDEX] == pytest.approx(target, abs=2e-4)
    assert obs.faults == Fault.NONE
    obs = device.stop()
    assert not obs.faults & Fault.LINK_LOST


def test_force_control_holds_within_ten_percent(device):
    device.reset(TASK)
    setpoint_n = 5.0
    cmd = one(MIDDLE, Mode.FORCE, setpoint_n)
    for _ in range(60):  # close to contact and settle
        device.step(cmd)
    forces = [device.step(cmd).force[MIDDLE] for _ in range(30)]  # 3 s of steady state
    assert all(abs(f - setpoint_n) <= 0.1 * setpoint_n for f in forces), forces
    # The load cell (emulated rig) sees the true force through the linkage: uncalibrated, the
    # nominal table is near but not exact (the calibration issue fits it).
    pos, current_a, load_cell_n = device.calibration_data(p.CalKind.LOAD_CELL_SAMPLE, MIDDLE)
    assert current_a > 0 and load_cell_n > 0
    # Eq. 18 with theta = 0: F_m = F_lc / R(p), R from the same kinematics the host uses.
    params = default_params()
    ratio = float(force_ratio(params.digit("middle"), params.joint_limits, pos * 1e3)[0])
    assert load_cell_n / ratio == pytest.approx(setpoint_n, rel=0.2)
    device.stop()


def test_bad_frames_are_dropped_counted_and_never_acted_on(device):
    device.reset(TASK)
    hold = one(INDEX, Mode.POSITION, 0.004)
    for _ in range(25):
        obs = device.step(hold)
    assert obs.position[INDEX] == pytest.approx(0.004, abs=3e-4)
    before = device.telemetry
    far = p.CommandMsg(mode=(0, 2, 0, 0, 0, 0), setpoint=(0, 0.012, 0, 0, 0, 0))
    seq = device.next_seq()
    good = bytearray(p.encode_frame(far, seq + 5))
    corrupted = bytes(good[:8]) + bytes([good[8] ^ 0x10 or 0x10]) + bytes(good[9:])
    truncated = bytes(good[:15]) + b"\0"
    oversized = b"\x07" * 400 + b"\0"
    replayed = p.encode_frame(far, (seq - 3) & 0xFFFF)
    device.send_raw(corrupted + truncated + oversized + replayed)
    for _ in range(10):
        obs = device.step(hold)
    after = device.telemetry
    assert after.drop_crc - before.drop_crc == 1
    assert after.drop_malformed - before.drop_malformed == 1
    assert after.drop_oversized - before.drop_oversized == 1
    assert after.drop_replayed - before.drop_replayed == 1
    assert obs.position[INDEX] == pytest.approx(0.004, abs=3e-4)  # 12 mm never commanded
    assert device.link_stats.dropped() == 0
    device.stop()


def test_a_command_frame_lost_on_the_wire_is_sent_again_not_taken_for_a_lost_link(device):
    """One COMMAND arrives corrupted (the firmware counts it under drop_crc and drops it):
    telemetry keeps coming, so the driver sends the command again instead of reporting the
    link lost after 0.5 s (which aborted the grasp with a false diagnosis)."""
    device.reset(TASK)
    hold = one(INDEX, Mode.POSITION, 0.004)
    for _ in range(5):
        device.step(hold)
    before = device.telemetry
    send = device._send
    corrupted: list[int] = []

    def lose_one_command(msg):
        if not isinstance(msg, p.CommandMsg) or corrupted:
            return send(msg)
        seq = device.next_seq()
        frame = bytearray(p.encode_frame(msg, seq))
        frame[8] = frame[8] ^ 0x10 or 0x10            # one bit flipped on the wire
        device._seq = (seq + 1) & 0xFFFF
        device.send_raw(bytes(frame))
        corrupted.append(seq)
        return seq

    device._send = lose_one_command
    t0 = time.monotonic()
    obs = device.step(one(INDEX, Mode.POSITION, 0.006))
    took = time.monotonic() - t0
    assert corrupted and device.telemetry.last_cmd_seq != corrupted[0]
    assert device.telemetry.drop_crc - before.drop_crc == 1
    assert took < device.config.silence_timeout_s, took
    for _ in range(15):
        obs = device.step(one(INDEX, Mode.POSITION, 0.006))
    assert obs.position[INDEX] == pytest.approx(0.006, abs=3e-4)
    device.stop()


def lose_on_the_wire(device, kind, times=1) -> list[int]:
    """From now on the next `times` frames of message class `kind` reach the firmware with one
    bit of their CRC flipped (it counts each under drop_crc and drops it). Returns the seqs
    they carried, as they are lost."""
    send = device._send
    lost: list[int] = []

    def send_or_lose(msg):
        if not isinstance(msg, kind) or len(lost) >= times:
            return send(msg)
        with device._tx_lock:   # the keep-alive may send meanwhile: one numbering
            seq = device._seq
            device._seq = (seq + 1) & 0xFFFF
            raw = bytearray(p.cobs_decode(p.encode_frame(msg, seq)[:-1]))
            raw[-1] ^= 0x10                              # one bit flipped on the wire
            device._ser.write(p.cobs_encode(bytes(raw)) + b"\0")
        lost.append(seq)
        return seq

    device._send = send_or_lose
    return lost


def hold_index(device):
    device.reset(TASK)
    for _ in range(10):
        device.step(one(INDEX, Mode.POSITION, 0.004))


def test_a_stop_frame_lost_on_the_wire_is_sent_again_and_releases_before_the_watchdog(
        device, emulator):
    """The STOP arrives corrupted (drop_crc): telemetry keeps coming without its ACK, so the
    driver sends it again, and the glove is disarmed by that STOP, not by the firmware's
    watchdog 300 ms after the last step (before, stop() waited 1 s for the ACK and returned
    telemetry saying HEARTBEAT_TIMEOUT: the wrong cause, and 0.3 s late)."""
    hold_index(device)
    before = device.telemetry
    n = len(emulator.events)
    lost = lose_on_the_wire(device, p.Stop)
    t0 = time.monotonic()
    obs = device.stop()
    took = time.monotonic() - t0
    assert len(lost) == 1 and device.telemetry.drop_crc - before.drop_crc == 1
    stops = emulator.events_named("stop", after=n)
    assert stops, "no STOP reached the firmware"
    fed_s = device._last_feed_s   # the last COMMAND or HEARTBEAT: the watchdog counts from it
    assert stops[0]["t_us"] / 1e6 - fed_s < p.SPEC.heartbeat_timeout_s, (stops, fed_s)
    assert took < p.SPEC.heartbeat_timeout_s, took
    assert obs.faults & Fault.NOT_ARMED and not obs.faults & Fault.HEARTBEAT_TIMEOUT, obs.faults
    assert device.telemetry.state != p.State.ARMED
    time.sleep(0.5)
    assert not emulator.events_named("watchdog", after=n)


def test_a_stop_whose_ack_is_lost_is_confirmed_by_telemetry(device, emulator):
    """The STOP is taken but its ACK does not reach this host: telemetry naming the STOP the
    last frame accepted, with the glove disarmed, confirms it (before, stop() waited out the
    1 s reply timeout)."""
    hold_index(device)
    feed = device._rx.feed

    def drop_stop_acks(data):
        return [(seq, m) for seq, m in feed(data)
                if not (isinstance(m, p.Ack) and m.acked_type == p.MsgType.STOP)]

    device._rx.feed = drop_stop_acks
    n = len(emulator.events)
    t0 = time.monotonic()
    obs = device.stop()
    took = time.monotonic() - t0
    device._rx.feed = feed
    assert took < 0.5 * device.config.reply_timeout_s, took
    assert emulator.events_named("stop", after=n)
    assert obs.faults & Fault.NOT_ARMED and not obs.faults & Fault.HEARTBEAT_TIMEOUT, obs.faults


def test_a_stop_never_taken_is_logged_and_left_to_the_watchdog(device, emulator, caplog):
    """Every STOP is lost while telemetry comes: after STOP_SENDS the driver says so in the log
    (an error) and returns the glove as its watchdog leaves it, released and saying
    HEARTBEAT_TIMEOUT, not a stale armed observation after a 1 s timeout."""
    hold_index(device)
    before = device.telemetry
    n = len(emulator.events)
    send = device._send
    lost = lose_on_the_wire(device, p.Stop, times=100)
    t0 = time.monotonic()
    with caplog.at_level("ERROR", logger="glove.serial_device"):
        obs = device.stop()
    took = time.monotonic() - t0
    device._send = send
    assert len(lost) == STOP_SENDS and device.telemetry.drop_crc - before.drop_crc == STOP_SENDS
    assert not emulator.events_named("stop", after=n)
    emulator.wait_for("watchdog", timeout_s=0.1, after=n)
    assert obs.faults & Fault.NOT_ARMED and obs.faults & Fault.HEARTBEAT_TIMEOUT, obs.faults
    assert took < device.config.reply_timeout_s, took
    errors = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert any("never answered" in m and "watchdog" in m for m in errors), errors


def test_a_refused_stop_is_not_sent_again_and_logged(device, emulator, caplog):
    """The firmware never refuses STOP (PROTOCOL.md §7); one that did (here its ACK is
    rewritten to BAD_STATE on the way in) is logged as an error, not retried, and stop()
    returns the glove as telemetry shows it."""
    from dataclasses import replace
    hold_index(device)
    feed = device._rx.feed

    def refuse_stop(data):
        return [(seq, replace(m, status=int(p.AckStatus.BAD_STATE))
                 if isinstance(m, p.Ack) and m.acked_type == p.MsgType.STOP else m)
                for seq, m in feed(data)]

    device._rx.feed = refuse_stop
    n = len(emulator.events)
    with caplog.at_level("ERROR", logger="glove.serial_device"):
        obs = device.stop()
    device._rx.feed = feed
    assert len(emulator.events_named("stop", after=n)) == 1
    assert obs.faults & Fault.NOT_ARMED   # the emulator did take it
    errors = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert any("refused STOP: BAD_STATE" in m for m in errors), errors


def test_a_stop_never_taken_while_something_feeds_the_watchdog_raises(device, emulator):
    """Every STOP lost, and the watchdog fed by someone else (here a thread sending HEARTBEAT):
    the glove still reports armed after the watchdog's time, and stop() says so (DeviceError,
    the runner's "stop failed" alarm), never an observation of a stop that did not happen."""
    import threading
    hold_index(device)
    send = device._send
    lose_on_the_wire(device, p.Stop, times=100)
    done = threading.Event()

    def feed_watchdog():
        while not done.wait(0.05):
            send(p.Heartbeat())

    feeder = threading.Thread(target=feed_watchdog, daemon=True)
    feeder.start()
    try:
        with pytest.raises(DeviceError, match="still reports armed") as err:
            device.stop()
        assert not isinstance(err.value, LinkLostError)
        assert device.telemetry.state == p.State.ARMED
    finally:
        done.set()
        feeder.join()
        device._send = send
    assert device.stop().faults & Fault.NOT_ARMED


def test_keepalive_bridges_a_slow_step_but_not_a_hung_runner(device, emulator):
    device.reset(TASK)
    cmd = one(INDEX, Mode.POSITION, 0.003)
    for _ in range(5):
        device.step(cmd)
    time.sleep(0.4)  # a slow policy step: heartbeats keep the glove armed
    obs = device.step(cmd)
    assert obs.faults == Fault.NONE
    n = len(emulator.events)
    time.sleep(1.2)  # the runner hangs: heartbeats stop, the firmware releases on its own
    emulator.wait_for("watchdog", timeout_s=1.0, after=n)
    obs = device.step(cmd)
    assert obs.faults & Fault.HEARTBEAT_TIMEOUT and obs.faults & Fault.NOT_ARMED
    device.stop()


def test_keepalive_is_not_held_off_by_frames_the_watchdog_ignores(device, emulator):
    """A step, then 0.45 s of load-cell requests (as a calibration reads them): CAL_REQUEST
    does not feed the firmware's watchdog, so the keep-alive must still send HEARTBEAT."""
    device.reset(TASK)
    cmd = one(INDEX, Mode.POSITION, 0.003)
    device.step(cmd)
    n = len(emulator.events)
    end = time.monotonic() + 0.45
    while time.monotonic() < end:
        device.calibration_data(p.CalKind.LOAD_CELL_SAMPLE, INDEX)
        time.sleep(0.03)
    assert device.step(cmd).faults == Fault.NONE
    assert not [e for e in emulator.events[n:] if e.get("event") == "watchdog"]
    device.stop()


def test_the_garbage_collector_waits_while_the_glove_is_armed(device):
    """A full collection on a large heap stops every thread of this process, the keep-alive
    included, for longer than the firmware's watchdog waits: none runs while armed."""
    assert gc.isenabled()
    device.reset(TASK)
    assert not gc.isenabled()
    device.reset(TASK)              # armed again: still one pause, ended by one stop
    device.step(one(INDEX, Mode.POSITION, 0.003))
    device.stop()
    assert gc.isenabled()
    device.reset(TASK)
    device.close()
    assert gc.isenabled()


def test_the_garbage_collector_runs_again_once_a_hung_runner_lost_the_glove(device, emulator):
    """No step for keepalive_hold_s: the keep-alive stops and the watchdog releases the
    glove, so nothing is gained by holding collections off until someone calls stop()."""
    device.reset(TASK)
    device.step(one(INDEX, Mode.POSITION, 0.003))
    n = len(emulator.events)
    time.sleep(0.2)                 # the keep-alive still feeds the glove: still held off
    assert not gc.isenabled()
    emulator.wait_for("watchdog", timeout_s=2.0, after=n)
    wait_until(gc.isenabled, timeout_s=1.0, what="the collector running again")
    device.step(one(INDEX, Mode.POSITION, 0.003))   # the runner steps on: held off again
    assert not gc.isenabled()
    device.stop()
    assert gc.isenabled()
    device.reset(TASK)              # armed anew: held off anew
    assert not gc.isenabled()
    device.stop()
    assert gc.isenabled()


def test_the_garbage_collector_runs_again_when_a_reconnect_finds_no_port(device, emulator):
    """A reconnect while armed whose port will not open leaves no link and no keep-alive
    to end the pause later: the reconnect ends it, and a reset then fails before it arms."""
    device.reset(TASK)
    assert not gc.isenabled()
    with pytest.raises(LinkLostError):
        device.reconnect(port="/dev/exoglove-no-such-port")
    assert gc.isenabled()
    with pytest.raises(DeviceError):
        device.reset(TASK)
    assert gc.isenabled()
    device.reconnect(port=emulator.port)


def test_clamped_commands_are_flagged(device):
    device.reset(TASK)
    obs = device.step(one(INDEX, Mode.FORCE, 40.0))  # above the 13 N limit
    assert obs.faults & Fault.BAD_COMMAND
    obs = device.step(one(INDEX, Mode.FORCE, 2.0))
    assert not obs.faults & Fault.BAD_COMMAND
    device.stop()


def test_calibration_table_upload_and_fsr_weight(device):
    device.reset(TASK)
    device.upload_table(6, (0.0, 100.0, 400.0), (0.0, 1.3, 4.4))
    values = device.calibration_data(p.CalKind.TABLE_READ, 6)
    assert values == pytest.approx((0.0, 100.0, 400.0, 0.0, 1.3, 4.4), rel=1e-6)
    with pytest.raises(DeviceError, match="BAD_VALUE"):
        device.upload_table(6, (0.0, 100.0), (1.0, 0.5))
    device.sim_set(p.SimKind.FSR_WEIGHT_G, 7, 100.0)  # FSR 1 (index): target 7 everywhere
    time.sleep(0.3)
    raw, conductance_us, force_n = device.calibration_data(p.CalKind.FSR_SAMPLE, 7)
    assert 0 < raw < 4095 and conductance_us > 0 and force_n > 0
    device.sim_set(p.SimKind.FSR_WEIGHT_G, 7, 0.0)
    device.stop()


def test_an_actuator_table_far_from_the_motor_is_refused_by_name(device):
    """The firmware refuses a table it cannot trust its duty cap and over-force trip to (a
    current in mA); the driver says which refusal, so the app can tell the technician to
    calibrate again rather than press Save again."""
    device.reset(TASK)
    device.stop()
    before = device.calibration_data(p.CalKind.TABLE_READ, INDEX)
    with pytest.raises(DeviceRefusedError, match="BAD_VALUE") as refused:
        device.upload_table(INDEX, (0.0, 750.0), (0.0, 25.0))
    assert refused.value.status == "BAD_VALUE"
    assert device.calibration_data(p.CalKind.TABLE_READ, INDEX) == before


def test_on_the_emulator_only_the_digits_a_grasp_closes_in_force_meet_the_object(device):
    from glove.grasps import grasp_type
    from glove.kinematics import stroke_range

    params = default_params()
    target_m = 0.8 * stroke_range(params.digit("middle"), params.joint_limits).max_mm / 1e3
    reached = {}
    for grasp in ("tip", "cylinder"):   # tip holds the middle finger in POSITION at 0.8
        device.reset(GraspTask(grasp, "small_box" if grasp == "tip" else "glue_jar"))
        for _ in range(30):
            obs = device.step(one(MIDDLE, Mode.POSITION, target_m))
        reached[grasp] = (obs.position[MIDDLE], obs.force[MIDDLE])
        device.stop()
    assert grasp_type("tip").control[MIDDLE] == Mode.POSITION
    (tip_m, tip_n), (jar_m, jar_n) = reached["tip"], reached["cylinder"]
    assert tip_m == pytest.approx(target_m, abs=3e-4) and tip_n < 1.0, reached  # nothing there
    # The jar is there: the middle rests on it at about POSITION's current limit (its share
    # of the force limit; the motor's gain differs from nominal by some %).
    rest_n = params.actuators.position_force_share * params.actuators.linear_force_max_n
    assert 0.5 * rest_n < jar_n < 1.5 * rest_n and jar_m < tip_m, reached


def test_host_closing_the_port_makes_the_firmware_release_within_300_ms(emulator):
    dev = SerialDevice(SerialConfig(emulator.port, kind="emulator"))
    dev.reset(TASK)
    for _ in range(20):
        dev.step(one(INDEX, Mode.POSITION, 0.006))
    n = len(emulator.events)
    dev._shutdown()  # the host dies: no STOP, no more heartbeats
    assert gc.isenabled()
    ev = emulator.wait_for("watchdog", timeout_s=2.0, after=n)
    assert_watchdog_fired_at_300_ms(ev)
    emulator.wait_for("released", timeout_s=5.0, after=n)


def test_pulling_the_link_stops_the_firmware_and_the_host_reports_it(emulator):
    # Through the emulator's stable link path, as an operator would use /dev/ttyACM0.
    dev = SerialDevice(SerialConfig(str(_link_path()), kind="emulator"))
    dev.reset(TASK)
    for _ in range(20):
        dev.step(one(INDEX, Mode.POSITION, 0.006))
    n = len(emulator.events)
    emulator.unplug()
    with pytest.raises(LinkLostError, match="lost"):
        for _ in range(20):
            dev.step(one(INDEX, Mode.POSITION, 0.006))
    assert gc.isenabled()  # disarmed by the loss: collections resume
    ev = emulator.wait_for("watchdog", timeout_s=2.0, after=n)
    assert_watchdog_fired_at_300_ms(ev)
    obs = dev.stop()  # never raises once telemetry was seen
    assert obs.faults & Fault.LINK_LOST
    # The operator plugs the cable back in and reconnects: the glove is disarmed.
    emulator.replug()
    dev.reconnect()
    obs = dev.observation()
    assert obs.faults & Fault.NOT_ARMED
    assert obs.faults & Fault.HEARTBEAT_TIMEOUT
    assert not obs.faults & Fault.LINK_LOST
    dev.reset(TASK)  # arming clears the latched timeout once its cause is gone
    assert dev.observation().faults == Fault.NONE
    dev.close()


def test_a_silent_device_is_reported(emulator):
    dev = SerialDevice(SerialConfig(emulator.port, kind="emulator"))
    dev.step(Command.all(Mode.OFF))
    pid = emulator.events[0]["pid"]
    os.kill(pid, signal.SIGSTOP)
    try:
        with pytest.raises(LinkLostError, match="silent|no telemetry"):
            for _ in range(20):
                dev.step(Command.all(Mode.OFF))
    finally:
        os.kill(pid, signal.SIGCONT)
    dev.close()


def test_a_stall_of_this_process_is_not_taken_for_a_silent_device(emulator):
    """This process holding the GIL past the silence limit (a full garbage collection does)
    leaves the glove's telemetry unread in the port: the link is alive, not lost. Seen in CI:
    "no telemetry for 0.51 s" while the emulator was streaming."""
    dev = SerialDevice(SerialConfig(emulator.port, kind="emulator"))
    try:
        count = dev.telemetry_count
        while dev.telemetry_count == count:    # just after a frame: the next read times out
            time.sleep(0.001)
        interval = sys.getswitchinterval()
        sys.setswitchinterval(10.0)            # no other thread of ours runs until we block
        try:
            end = time.monotonic() + 2.5 * dev.config.silence_timeout_s
            while time.monotonic() < end:
                pass
        finally:
            sys.setswitchinterval(interval)
        time.sleep(0.3)
        assert not dev.observation().faults & Fault.LINK_LOST
        assert dev.telemetry_count > count + 1
        dev.step(Command.all(Mode.OFF))
    finally:
        dev.close()


def test_writes_time_out_when_nobody_reads(emulator):
    dev = SerialDevice(SerialConfig(emulator.port, kind="emulator", write_timeout_s=0.2,
                                    silence_timeout_s=5.0))
    pid = emulator.events[0]["pid"]
    os.kill(pid, signal.SIGSTOP)
    try:
        with pytest.raises(LinkLostError, match="write timed out"):
            for _ in range(50):
                dev.send_raw(b"\x01" * 4096)
    finally:
        os.kill(pid, signal.SIGCONT)
    dev.close()


def test_list_ports_offers_the_emulator_link(emulator):
    ports = [x.device for x in list_ports()]
    assert str(_link_path()) in ports


def test_a_device_speaking_another_protocol_version_is_refused():
    """A fake device on a bare pty answers HELLO with version + 1."""
    import threading
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    stop = threading.Event()

    def fake_device():
        rx = p.Receiver("device")
        while not stop.is_set():
            try:
                data = os.read(master, 256)
            except OSError:
                return
            for _, msg in rx.feed(data):
                if isinstance(msg, p.Hello):
                    reply = p.HelloReply(protocol_version=p.PROTOCOL_VERSION + 1,
                                         firmware_version=(9, 0, 0), device_id="FAKE",
                                         boot_id=1, n_actuators=6, control_hz=100,
                                         telemetry_hz=10, max_frame_bytes=160)
                    os.write(master, p.encode_frame(reply, 0))

    t = threading.Thread(target=fake_device, daemon=True)
    t.start()
    try:
        want = rf"protocol version {p.PROTOCOL_VERSION + 1}, expected {p.PROTOCOL_VERSION}"
        with pytest.raises(DeviceError, match=want):
            SerialDevice(SerialConfig(path, hello_timeout_s=1.0))
    finally:
        stop.set()
        os.close(master)
        os.close(slave)


def test_a_firmware_restart_is_reported_after_reconnect():
    from pathlib import Path
    link = Path(f"/tmp/exoglove-restart-{os.getpid()}")
    first = EmulatorProcess(EmulatorConfig(link=link))
    first.start()
    dev = SerialDevice(SerialConfig(str(link), kind="emulator"))
    try:
        assert not dev.observation().faults & Fault.RESET
        first.stop()  # power cycle: a new firmware boot on the same port
        second = EmulatorProcess(EmulatorConfig(link=link))
        second.start()
        try:
            dev.reconnect()
            assert dev.observation().faults & Fault.RESET
            dev.reset(TASK)  # arming acknowledges it
            assert not dev.observation().faults & Fault.RESET
        finally:
            dev.close()
            second.stop()
    finally:
        first.stop()


def test_a_new_link_reports_reset_when_the_boot_id_differs_from_the_known_one():
    from pathlib import Path
    emu = EmulatorProcess(EmulatorConfig(link=Path(f"/tmp/exoglove-boot-{os.getpid()}")))
    port = emu.start()
    try:
        first = SerialDevice(SerialConfig(port, kind="emulator"))
        identity, boot = first.info.identity, first.boot_id
        first.close()
        assert boot is not None
        for known, reset in ((boot, False), (boot ^ 1, True)):
            dev = SerialDevice(SerialConfig(port, kind="emulator",
                                            known_boot_ids={identity: known}))
            try:
                assert bool(dev.observation().faults & Fault.RESET) is reset
            finally:
                dev.close()
    finally:
        emu.stop()



# --- the protocol fixes of issue 18, through the emulator -----------------------------------

def test_a_replayed_hello_is_dropped_counted_and_never_acted_on(device, emulator):
    device.reset(TASK)
    hold = one(INDEX, Mode.POSITION, 0.004)
    for _ in range(25):
        obs = device.step(hold)
    before = device.telemetry
    n = len(emulator.events)
    used = (device.next_seq() - 10) & 0xFFFF  # a seq this session already used
    device.send_raw(p.encode_frame(p.Hello(protocol_version=p.PROTOCOL_VERSION), used))
    for _ in range(5):
        obs = device.step(hold)
    after = device.telemetry
    assert after.drop_replayed - before.drop_replayed == 1
    assert after.state == p.State.ARMED and not obs.faults & Fault.NOT_ARMED
    assert obs.position[INDEX] == pytest.approx(0.004, abs=3e-4)
    assert not emulator.events_named("released", after=n)
    device.stop()


def test_a_new_host_numbers_its_frames_above_the_devices_last_rx_seq(emulator):
    with SerialDevice(SerialConfig(emulator.port, kind="emulator")) as first:
        first.step(Command.all(Mode.OFF))
        last = first.next_seq() - 1
        assert first.step(Command.all(Mode.OFF)).faults & Fault.NOT_ARMED
        assert first.telemetry.last_rx_seq == last + 1
    with SerialDevice(SerialConfig(emulator.port, kind="emulator")) as second:
        # The first host's seqs are spent: the second starts above them, and is answered.
        assert (second.next_seq() - last) & 0xFFFF < p.SPEC.replay_window
        assert second.info.identity == "EXOGLOVE-EMU-001"
        second.reset(TASK)
        second.stop()


def test_a_hello_of_another_version_is_refused_in_one_line(emulator, monkeypatch):
    theirs = p.PROTOCOL_VERSION
    monkeypatch.setattr(p, "PROTOCOL_VERSION", theirs + 1)  # a newer host
    with pytest.raises(DeviceError) as err:
        SerialDevice(SerialConfig(emulator.port, kind="emulator"))
    text = str(err.value)
    assert "\n" not in text
    assert f"speaks protocol version {theirs}, expected {theirs + 1}" in text, text


def test_empty_frames_are_counted_as_malformed(device):
    device.step(Command.all(Mode.OFF))
    before = device.telemetry
    device.send_raw(b"\0\0")
    for _ in range(3):
        device.step(Command.all(Mode.OFF))
    assert device.telemetry.drop_malformed - before.drop_malformed == 2


def test_fsr_targets_are_6_and_7_and_bad_sim_arguments_are_bad_value(device):
    for target in (0, 1, 8):
        with pytest.raises(DeviceError, match="BAD_VALUE"):
            device.calibration_data(p.CalKind.FSR_SAMPLE, target)
        with pytest.raises(DeviceError, match="BAD_VALUE"):
            device.sim_set(p.SimKind.FSR_WEIGHT_G, target, 100.0)
    with pytest.raises(DeviceError, match="BAD_VALUE"):
        device.sim_set(p.SimKind.FSR_WEIGHT_G, 6, -1.0)
    device.sim_set(p.SimKind.FSR_WEIGHT_G, 6, 100.0)  # FSR 0 (thumb)
    time.sleep(0.3)
    assert device.calibration_data(p.CalKind.FSR_SAMPLE, 6)[2] > 0
    assert device.observation().fingertip_force_n[0] > 0
    device.sim_set(p.SimKind.FSR_WEIGHT_G, 6, 0.0)


def test_force_setpoints_clamp_at_both_ends(device):
    device.reset(TASK)
    obs = device.step(one(INDEX, Mode.FORCE, -1.0))  # below 0 N: clamped to 0 (ACK CLAMPED)
    assert obs.faults & Fault.BAD_COMMAND
    device.stop()
