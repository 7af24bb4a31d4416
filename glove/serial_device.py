"""`SerialDevice`: the `GloveDevice` over USB serial (a Teensy 4.1, or the emulator's pty).

Threads: a reader decodes telemetry and replies as they arrive; a keep-alive sends HEARTBEAT
while armed and no COMMAND or HEARTBEAT (the frames the firmware's watchdog counts: a
CAL_REQUEST, PING or SIM_SET does not feed it) went out for `keepalive_s`, for at most
`keepalive_hold_s` after the last step (it bridges a slow step, not a hung runner). While
armed, this process's cyclic garbage collector is held off (`glove.realtime.pause_collector`):
a full collection stops every thread, the keep-alive included, for as long as the firmware's
watchdog waits on a large heap. The pause ends at stop, close, reconnect or a lost link, and
once the watchdog has released a glove whose runner stopped stepping (taken again, without a
collection, if it steps on). `step()` sends a COMMAND and returns the first
telemetry that reflects it (the device applies commands at its next control tick and reports
at its telemetry rate, so one telemetry period later); `stop()` returns the first telemetry
that shows the device took its STOP, sent again while telemetry comes without that. A closed
port (unplugged cable) or a device silent for `silence_timeout_s` raises `LinkLostError`; the
firmware's own 300 ms watchdog releases the glove in that case, and `reconnect()` opens the
link again on request.

Connecting reads one TELEMETRY first: the device's replay window restarts only at its boot,
so this host numbers its frames from the device's `last_rx_seq` up (a stale or replayed
HELLO is dropped, never answered). A device of another protocol version refuses the HELLO
(ACK BAD_VERSION) and `DeviceError` says so in one line naming both versions
(firmware/PROTOCOL.md).

It speaks only the protocol: what a plant needs for a task (the emulator's object) is set
up by whoever owns that plant (`firmware.emulator_device.EmulatorDevice`).

The port list and the link's settings are in `glove.serial_config`.

`SerialDevice` is longer than our ~350-line guide for a class, on purpose: it is one protocol
session, and its handshake, reader thread, keep-alive, request/reply matching and the
`GloveDevice` calls share one sequence counter, one write lock and one link state that must
change together (a replayed or stale frame, a lost link); split across classes, each would
hold a view of that state another could invalidate.

Pseudo-terminals: pyserial ignores the baud rate, DTR/RTS ioctls fail (pyserial ignores
EINVAL/ENOTTY), writes block once nobody reads (hence `write_timeout`), and reads raise
`SerialException` when the other end closes.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, NoReturn

import serial

from glove import protocol as p
from glove.device import (
    N_ACTUATORS,
    Command,
    DeviceError,
    DeviceInfo,
    DeviceRefusedError,
    Fault,
    GraspTask,
    LinkLoss,
    LinkLostError,
    Mode,
    Observation,
)
from glove.realtime import pause_collector, raise_priority, resume_collector
from glove.serial_config import SerialConfig

log = logging.getLogger(__name__)
# What resets the firmware's 300 ms watchdog while armed (firmware/core/firmware.cpp).
_FEEDS_WATCHDOG = (p.CommandMsg, p.Heartbeat)
# The protocol's enums are built from protocol.json at import, so a type checker sees none of
# their members: the ones used here, looked up by name once (a KeyError at import if renamed).
_ACK_OK = p.AckStatus["OK"]
_STATE_ARMED = p.State["ARMED"]
_ACK_BAD_VERSION = p.AckStatus["BAD_VERSION"]
_MSG_COMMAND = p.MsgType["COMMAND"]
_MSG_CAL_REQUEST = p.MsgType["CAL_REQUEST"]
_MSG_HELLO = p.MsgType["HELLO"]
_MSG_STOP = p.MsgType["STOP"]
UNPLUGGED_WORDS = "the cable was unplugged or the glove lost power"
"""A port that fails to read or write: what the operator can check (the port's own words say
only that it closed)."""
COMMAND_RESEND_FRAMES = 2
"""Telemetry frames that may come after a COMMAND without reflecting it before it is sent
once more: one frame lost on the wire is no lost link."""
STOP_RESEND_FRAMES = 1
"""Telemetry frames that may come after a STOP without a sign the device took it (its ACK,
or telemetry naming it the last frame accepted with the glove disarmed) before it is sent
again. The firmware answers a STOP as it takes it, ahead of any telemetry built after, so one
such frame means it was lost on the wire (or its ACK was: a second STOP is harmless). NOTE:
not COMMAND_RESEND_FRAMES' two: at 10 Hz the last step's wait and two frames add up to the
watchdog's 300 ms, and the glove would be released by the watchdog, not by the STOP."""
STOP_SENDS = 3
"""How many times `stop()` sends STOP before it leaves the release to the firmware's watchdog
(no longer fed) and says so in the log."""
# The first frame goes this far above the TELEMETRY.last_rx_seq it was read from: room for
# frames a previous host sent after that telemetry was built (firmware/PROTOCOL.md).
_SEQ_MARGIN = 64
_HELLO_RESEND_S = 0.25


def _is(msg: Any, cls: type) -> bool:
    """isinstance for the spec-built message classes. They are typed `type`, so a plain
    isinstance would narrow `msg` to `object` and hide its fields from the type checker."""
    return isinstance(msg, cls)


class SerialDevice:
    """A glove on a serial port. Thread-safe; one runner thread drives it."""

    def __init__(self, config: SerialConfig | str) -> None:
        self.config = SerialConfig(config) if isinstance(config, str) else config
        self._ser: serial.Serial | None = None
        self._tx_lock = threading.Lock()
        self._cond = threading.Condition()
        self._seq = 0
        self._rx = p.Receiver("host")
        self._last_dev_seq: int | None = None
        self.frames_missed = 0  # gaps in the device's sequence numbers since connect
        self.telemetry_rx_time_s = 0.0  # host monotonic time the latest telemetry arrived
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._lost: LinkLoss | None = None
        self._telemetry: Any = None
        self._telemetry_count = 0
        self._last_rx_s = 0.0
        self._silence_s = self.config.silence_timeout_s  # the reader's limit (none at hello)
        self._last_feed_s = 0.0  # when the last frame that feeds the watchdog went out
        self._replies: list[tuple[float, Any]] = []
        self._hello: Any = None
        self._boot_id: int | None = None
        self._reset_seen = False
        self._armed = False
        self._holds_collector = False  # this device's pause of the collector, while armed
        self._collector_lock = threading.Lock()
        self._last_step_s = 0.0
        self._last_command: Command | None = None
        self._info = DeviceInfo(kind=self.config.kind, identity="?", firmware_version="?",
                                port=self.config.port)
        self.connect()

    # --- link ----------------------------------------------------------------------------

    def connect(self) -> None:
        """Open the port, say hello, check the protocol version, set the telemetry rate."""
        try:
            ser = serial.Serial(self.config.port, baudrate=115200, timeout=0.02,
                                write_timeout=self.config.write_timeout_s, exclusive=True)
        except (serial.SerialException, OSError) as exc:
            raise LinkLostError(f"cannot open serial port {self.config.port}: {exc}") from exc
        ser.reset_input_buffer()
        self._ser = ser
        self._rx = p.Receiver("host")
        self._last_dev_seq = None
        self.frames_missed = 0
        self.telemetry_rx_time_s = 0.0
        self._lost = None
        self._telemetry = None
        self._armed = False
        self._let_collector_run()
        self._stop.clear()
        self._last_rx_s = time.monotonic()
        # The handshake bounds its own waits (the device may still report at a previous
        # host's rate, or not in a layout this host reads): the reader's limit starts after.
        self._silence_s = math.inf
        self._threads = [threading.Thread(target=self._read_loop, daemon=True, name="serial-rx"),
                         threading.Thread(target=self._keepalive_loop, daemon=True,
                                          name="serial-keepalive")]
        for t in self._threads:
            t.start()
        try:
            self._handshake()
        except DeviceError:
            self._shutdown()
            raise

    def _handshake(self) -> None:
        self._seq = self._first_seq()
        mark = self._mark()
        reply = self._say_hello(mark)
        if _is(reply, p.Ack):
            self._refused_hello(reply, mark)
        if reply.protocol_version != p.PROTOCOL_VERSION:
            raise DeviceError(self._version_message(reply.device_id, reply.protocol_version))
        if reply.n_actuators != N_ACTUATORS:
            raise DeviceError(f"device reports {reply.n_actuators} actuators, expected "
                              f"{N_ACTUATORS}")
        known = (self._boot_id if self._boot_id is not None
                 else self.config.known_boot_ids.get(reply.device_id))
        if known is not None and reply.boot_id != known:
            self._reset_seen = True  # the firmware restarted while we were away
        self._boot_id = reply.boot_id
        self._hello = reply
        fw = ".".join(str(x) for x in reply.firmware_version)
        self._info = DeviceInfo(kind=self.config.kind, identity=reply.device_id,
                                firmware_version=fw, port=self.config.port)
        if reply.telemetry_hz != self.config.telemetry_hz:
            self._request(p.SetTelemetry(rate_hz=self.config.telemetry_hz))
        self._silence_s = self.config.silence_timeout_s
        self._wait_telemetry(self._telemetry_count, None)

    def _say_hello(self, since_s: float) -> Any:
        """HELLO until answered (HELLO_REPLY, or an ACK refusing it) within hello_timeout_s,
        resent every _HELLO_RESEND_S: the first may end a frame a previous host left half
        written (everything up to the next 0x00 belongs to that frame)."""
        deadline = since_s + self.config.hello_timeout_s
        sent: set[int] = set()

        def answer(m: Any) -> bool:
            return _is(m, p.HelloReply) or (_is(m, p.Ack) and m.acked_type == _MSG_HELLO
                                            and m.acked_seq in sent)

        while True:
            sent.add(self._send(p.Hello(protocol_version=p.PROTOCOL_VERSION)))
            wait_s = min(_HELLO_RESEND_S, deadline - time.monotonic())
            try:
                return self._wait_reply(answer, since_s, max(wait_s, 0.0), "HELLO_REPLY")
            except LinkLostError:
                raise
            except DeviceError:
                if time.monotonic() >= deadline:
                    raise DeviceError(f"no HELLO_REPLY from {self.config.port} within "
                                      f"{self.config.hello_timeout_s} s") from None

    def _first_seq(self) -> int:
        """Where this host's numbering starts: above the last frame the device accepted
        (TELEMETRY.last_rx_seq), since the device's replay window never restarts but at its
        boot. Without a readable TELEMETRY (a device of another protocol version) it keeps
        its own count, so that the HELLO still draws the device's version."""
        deadline = time.monotonic() + self.config.hello_timeout_s
        with self._cond:
            while self._telemetry is None and self._lost is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    return self._seq
                self._cond.wait(left)
            self._check_link()
            return (self._telemetry.last_rx_seq + 1 + _SEQ_MARGIN) & 0xFFFF

    def _version_message(self, device_id: str, device_version: int | None) -> str:
        theirs = ("another protocol version" if device_version is None
                  else f"protocol version {device_version}")
        return (f"device {device_id} on {self.config.port} speaks {theirs}, expected "
                f"{p.PROTOCOL_VERSION} (this host's): update the firmware or the host")

    def _refused_hello(self, ack: Any, since_s: float) -> NoReturn:
        """The device refused the HELLO (ACK): say why in one line, naming both versions when
        its HELLO_REPLY (sent after the ACK) is readable here."""
        if ack.status != _ACK_BAD_VERSION:
            raise DeviceError(f"device on {self.config.port} refused HELLO: "
                              f"{p.AckStatus(ack.status).name}")
        try:
            reply = self._wait_reply(lambda m: _is(m, p.HelloReply), since_s,
                                     self.config.reply_timeout_s, "HELLO_REPLY")
        except LinkLostError:
            raise
        except DeviceError:  # its HELLO_REPLY is laid out for its own version
            raise DeviceError(self._version_message("?", None)) from None
        raise DeviceError(self._version_message(reply.device_id, reply.protocol_version))

    def reconnect(self, port: str | None = None) -> None:
        """Operator's request after a lost link: close, reopen (optionally another port),
        hello again. The device comes back disarmed."""
        self._shutdown()
        if port is not None:
            self.config = replace(self.config, port=port)
        self.connect()

    def _shutdown(self) -> None:
        self._stop.set()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=1.0)
        self._threads = []
        if self._ser is not None:
            try:
                self._ser.close()
            except (serial.SerialException, OSError):
                pass
        self._ser = None
        self._armed = False
        self._let_collector_run()

    def _link_lost(self, words: str, detail: str) -> None:
        """The link is down: `words` as the operator reads them, `detail` as the port said."""
        with self._cond:
            if self._lost is None:
                self._lost = LinkLoss(words, detail)
                self._armed = False
                self._let_collector_run()  # before anyone waiting hears of the loss
            self._cond.notify_all()

    def _hold_collector(self, collect: bool) -> None:
        """No full collection may silence this host while the glove is armed: one pause per
        device, however many resets, and the step or arming that takes it is not idle.
        `collect` (at arming, while disarmed) opens it with a full collection; a step on an
        armed glove takes it again without one, if the keep-alive ended it (a runner that
        stalled past the watchdog and steps on)."""
        with self._collector_lock:
            if not self._holds_collector:
                pause_collector(collect=collect)
                self._holds_collector = True
            self._last_step_s = time.monotonic()  # after the opening collection's time

    def _let_collector_run(self, idle_for_s: float = 0.0) -> None:
        """Once disarmed (stopped, link lost, closed, or no step for `idle_for_s`): end this
        device's pause, if it holds one."""
        with self._collector_lock:
            if self._holds_collector and time.monotonic() - self._last_step_s >= idle_for_s:
                self._holds_collector = False
                resume_collector()

    @property
    def _released_idle_s(self) -> float:
        """How long without a step until the firmware's watchdog has released the glove: the
        keep-alive bridges `keepalive_hold_s`, the watchdog waits its timeout after that."""
        return self.config.keepalive_hold_s + p.SPEC.heartbeat_timeout_s

    def _silent_for(self, silent_s: float) -> None:
        self._link_lost(f"the glove sent nothing for {silent_s:.1f} s",
                        f"no telemetry for {silent_s:.2f} s")

    def _check_link(self) -> None:
        if self._lost is not None:
            raise LinkLostError(f"serial link to {self.config.port} lost: {self._lost.detail}")

    def _read_loop(self) -> None:
        ser = self._ser
        assert ser is not None
        raise_priority()  # telemetry is what step() waits for: read it without delay
        while not self._stop.is_set():
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError, TypeError) as exc:
                self._link_lost(UNPLUGGED_WORDS, f"read failed ({exc})")
                return
            now = time.monotonic()
            if not data:
                # Bytes that came in while this read timed out mean this process was late
                # (a collection, a busy core), not that the glove fell silent: read them.
                if now - self._last_rx_s > self._silence_s and not self._unread_bytes():
                    self._silent_for(now - self._last_rx_s)
                    return
                continue
            frames = self._rx.feed(data)
            if not frames:
                continue
            with self._cond:
                for seq, msg in frames:
                    if self._last_dev_seq is not None:
                        self.frames_missed += (seq - self._last_dev_seq - 1) & 0xFFFF
                    self._last_dev_seq = seq
                    if isinstance(msg, p.Telemetry):
                        self._telemetry = msg
                        self._telemetry_count += 1
                        self._last_rx_s = now
                        self.telemetry_rx_time_s = now
                    else:
                        self._replies.append((now, msg))
                        del self._replies[:-64]
                self._cond.notify_all()

    def _unread_bytes(self) -> int:
        """Bytes the port holds that the reader has not read yet (0 if it cannot tell)."""
        ser = self._ser
        try:
            return 0 if ser is None else int(ser.in_waiting)
        except (serial.SerialException, OSError, TypeError):
            return 0

    def _keepalive_loop(self) -> None:
        raise_priority()  # a heartbeat late by a CPU hog's time slice can trip the watchdog
        while not self._stop.wait(self.config.keepalive_s / 2):
            now = time.monotonic()
            idle_s = now - self._last_step_s
            if self._armed and self._lost is None and (
                    now - self._last_feed_s >= self.config.keepalive_s) and (
                    idle_s <= self.config.keepalive_hold_s):
                try:
                    self._send(p.Heartbeat())
                except DeviceError:
                    return
            if self._armed and idle_s > self._released_idle_s and (
                    now - self._last_feed_s > p.SPEC.heartbeat_timeout_s):
                self._let_collector_run(idle_for_s=self._released_idle_s)

    def _send(self, msg: Any) -> int:
        self._check_link()
        ser = self._ser
        if ser is None:
            raise LinkLostError(f"serial port {self.config.port} is closed")
        with self._tx_lock:
            seq = self._seq
            self._seq = (self._seq + 1) & 0xFFFF
            self._write(ser, p.encode_frame(msg, seq))
            if isinstance(msg, _FEEDS_WATCHDOG):
                self._last_feed_s = time.monotonic()
        return seq

    def _write(self, ser: serial.Serial, data: bytes) -> None:
        try:
            ser.write(data)
        except serial.SerialTimeoutException as exc:
            self._link_lost(f"the glove took no command for {self.config.write_timeout_s:g} s",
                            f"write timed out after {self.config.write_timeout_s} s")
            raise LinkLostError(f"serial link to {self.config.port} lost: write timed "
                                "out") from exc
        except (serial.SerialException, OSError) as exc:
            self._link_lost(UNPLUGGED_WORDS, f"write failed ({exc})")
            raise LinkLostError(f"serial link to {self.config.port} lost: {exc}") from exc

    def _mark(self) -> float:
        return time.monotonic()

    def _wait_reply(self, match: Callable[[Any], bool], since_s: float, timeout_s: float,
                    what: str) -> Any:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for t, msg in self._replies:
                    if t >= since_s and match(msg):
                        return msg
                self._check_link()
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DeviceError(f"no {what} from {self.config.port} within {timeout_s} s")
                self._cond.wait(left)

    def _request(self, msg: Any) -> Any:
        """Send a message answered by ACK; raise DeviceError unless the status is OK."""
        mark = self._mark()
        seq = self._send(msg)
        ack = self._wait_reply(lambda m: _is(m, p.Ack) and m.acked_seq == seq, mark,
                               self.config.reply_timeout_s, f"ACK to {p.spec_of(msg).name}")
        if ack.status != _ACK_OK:
            status = p.AckStatus(ack.status).name
            raise DeviceRefusedError(f"device refused {p.spec_of(msg).name}: {status}", status)
        return ack

    def _wait_telemetry(self, after_count: int, cmd_seq: int | None,
                        resend_after: int | None = None) -> Any:
        """The first telemetry after `after_count` that reflects COMMAND `cmd_seq` (any, for
        None; or one saying the glove is no longer armed); None once `resend_after` newer
        frames came that do not (the COMMAND was lost on the wire). LinkLostError after
        `silence_timeout_s` without one."""
        timeout = self.config.silence_timeout_s
        deadline = time.monotonic() + timeout
        extended = False
        with self._cond:
            while True:
                t = self._telemetry
                if t is not None and self._telemetry_count > after_count and (
                        cmd_seq is None or t.last_cmd_seq == cmd_seq
                        or not t.state == _STATE_ARMED):
                    return t
                if resend_after is not None and self._telemetry_count - after_count >= \
                        resend_after:
                    return None
                deadline, extended = self._wait_frames(deadline, extended)

    def _wait_frames(self, deadline: float, extended: bool) -> tuple[float, bool]:
        """Wait (holding `_cond`) for the reader to take frames, until `deadline`; past it,
        the link is lost (LinkLostError) unless bytes wait unread, which buys one more
        `silence_timeout_s` once. Returns the deadline and whether it was extended."""
        self._check_link()
        left = deadline - time.monotonic()
        if left <= 0 and not extended and self._unread_bytes():
            # The reader was held up, not the glove: give it one more period.
            return deadline + self.config.silence_timeout_s, True
        if left <= 0:
            self._silent_for(self.config.silence_timeout_s)
            self._check_link()
        self._cond.wait(left)
        return deadline, extended

    # --- GloveDevice ---------------------------------------------------------------------

    @property
    def info(self) -> DeviceInfo:
        return self._info

    @property
    def link_loss(self) -> LinkLoss | None:
        """Why the link was lost (None while it is up): for a UI that polls the link."""
        return self._lost

    @property
    def control_period_s(self) -> float:
        return 1.0 / self.config.telemetry_hz

    @property
    def telemetry(self) -> Any:
        """The latest raw TELEMETRY message (currents, FSR counts, link counters)."""
        return self._telemetry

    @property
    def boot_id(self) -> int | None:
        """The boot id of the firmware at the last handshake (None before one)."""
        return self._boot_id

    @property
    def telemetry_count(self) -> int:
        return self._telemetry_count

    @property
    def link_stats(self) -> p.LinkStats:
        """What this host dropped of the device's frames."""
        return self._rx.stats

    def observation(self) -> Observation:
        """The latest telemetry as an Observation (host-side faults added)."""
        with self._cond:
            t = self._telemetry
        if t is None:
            raise DeviceError(f"no telemetry received from {self.config.port} yet")
        return self._to_observation(t)

    def _to_observation(self, t: Any) -> Observation:
        faults = Fault(t.faults)
        if self._lost is not None:
            faults |= Fault.LINK_LOST
        if self._reset_seen:
            faults |= Fault.RESET
        return Observation(time_s=t.time_us / 1e6, position=tuple(t.position),
                           force=tuple(t.force), speed=tuple(t.speed),
                           fingertip_force_n=(t.fsr_n[0], t.fsr_n[1]), faults=faults,
                           commanded=self._last_command)

    def reset(self, task: GraspTask) -> Observation:
        """Arm, open every finger at the safe speed, and return once all actuators are off.
        The task itself means nothing to a glove (a real one has nothing to set)."""
        del task
        self._check_link()
        self._hold_collector(collect=True)
        try:
            self._request(p.Arm())
        except DeviceError:
            if not self._armed:
                self._let_collector_run()
            raise
        self._armed = True
        self._reset_seen = False
        self._last_command = None
        deadline = time.monotonic() + self.config.release_timeout_s
        obs = self._command(Command.release())
        while any(m != Mode.OFF for m in self._telemetry.mode):
            if time.monotonic() > deadline:
                raise DeviceError(f"fingers did not open within {self.config.release_timeout_s} s"
                                  f" (modes {list(self._telemetry.mode)})")
            obs = self._command(Command.release())
        return obs

    def step(self, command: Command) -> Observation:
        """Send the command; return the first telemetry that reflects it."""
        return self._command(command)

    def _command(self, command: Command) -> Observation:
        msg = p.CommandMsg(mode=tuple(int(s.mode) for s in command.setpoints),
                           setpoint=tuple(float(s.value) for s in command.setpoints))
        count = self._telemetry_count
        mark = self._mark()
        if self._armed:                 # before the frame goes out: not idle from here on
            self._hold_collector(collect=False)
        else:
            self._last_step_s = time.monotonic()
        seq = self._send(msg)
        self._last_command = command
        t = self._wait_telemetry(count, seq, resend_after=COMMAND_RESEND_FRAMES)
        if t is None:
            # Telemetry comes, but not for this COMMAND: its frame was lost on the wire (a
            # CRC error, which the firmware counts and drops). Send it once more.
            log.warning("COMMAND %d not reflected in %d telemetry frames: sent again", seq,
                        COMMAND_RESEND_FRAMES)
            count = self._telemetry_count
            seq = self._send(msg)
            t = self._wait_telemetry(count, seq)
        obs = self._to_observation(t)
        with self._cond:  # an ACK to a COMMAND means it was clamped or refused
            refused = any(t >= mark and _is(m, p.Ack) and m.acked_seq == seq
                          and m.acked_type == _MSG_COMMAND and m.status != _ACK_OK
                          for t, m in self._replies)
        if refused:
            obs = replace(obs, faults=obs.faults | Fault.BAD_COMMAND)
        return obs

    def stop(self) -> Observation:
        """Safe stop: release every actuator and disarm. Returns the first telemetry that shows
        the device took the STOP (its ACK OK, or telemetry naming it the last frame accepted,
        the glove disarmed), so the observation is the glove after the stop.

        A STOP lost on the wire (a corrupted frame, which the firmware drops) or whose ACK is
        lost is sent again once a telemetry frame comes without that sign
        (`STOP_RESEND_FRAMES`), up to `STOP_SENDS` times. Refused (an ACK other than OK) or still unanswered, the
        STOP is logged as an error and the firmware's watchdog, no longer fed, releases the
        glove: the observation is then the first telemetry saying it is disarmed (with
        HEARTBEAT_TIMEOUT, the watchdog's doing); DeviceError if it still says armed once the
        watchdog should have released it, and if no telemetry ever came.

        Never raises for a lost link (the firmware's watchdog releases on its own); the
        observation then carries LINK_LOST."""
        self._armed = False
        try:
            t, failure = self._send_stop()
            if failure is not None:
                log.error("%s (%s): the glove is left to the firmware's watchdog, which "
                          "releases it %.0f ms after the last frame that fed it", failure,
                          self.config.port, p.SPEC.heartbeat_timeout_s * 1e3)
                t = self._wait_released(failure)
        except LinkLostError:
            if self._telemetry is None:
                raise
            t = self._telemetry
        finally:
            self._let_collector_run()
        return self._to_observation(t)

    def _send_stop(self) -> tuple[Any, str | None]:
        """STOP, sent again while telemetry comes without a sign the device took it. Returns
        the telemetry that shows it took one, or None and why none was taken."""
        mark = self._mark()
        sent: list[int] = []
        for _ in range(STOP_SENDS):
            if sent:
                log.warning("STOP %d not answered in %d telemetry frame(s): sent again",
                            sent[-1], STOP_RESEND_FRAMES)
            count = self._telemetry_count
            sent.append(self._send(p.Stop()))
            t, refused = self._wait_stopped(sent, mark, count)
            if t is not None:
                return t, None
            if refused is not None:
                return None, f"device refused STOP: {p.AckStatus(refused).name}"
        return None, (f"STOP sent {STOP_SENDS} times and never answered while telemetry "
                      "came")

    def _wait_stopped(self, sent: list[int], since_s: float, after_count: int
                      ) -> tuple[Any, int | None]:
        """After a STOP (its seqs in `sent`): the first telemetry after `after_count` built
        once the device took one (it names a STOP the last frame accepted with the glove
        disarmed, or it came after the ACK OK), and None; (None, the status) for an ACK that
        refuses it; (None, None) once `STOP_RESEND_FRAMES` frames came without either.
        LinkLostError after `silence_timeout_s` without telemetry."""
        deadline = time.monotonic() + self.config.silence_timeout_s
        extended = False
        acked_at: int | None = None   # the telemetry count when the ACK OK was seen
        with self._cond:
            while True:
                t, count = self._telemetry, self._telemetry_count
                # The ACKs first: a refusal is reported even when a disarmed frame came too.
                for at_s, m in self._replies:
                    if at_s >= since_s and _is(m, p.Ack) and m.acked_type == _MSG_STOP \
                            and m.acked_seq in sent:
                        if m.status != _ACK_OK:
                            return None, int(m.status)
                        acked_at = count if acked_at is None else acked_at
                if count > after_count and t.last_rx_seq in sent and t.state != _STATE_ARMED:
                    return t, None
                if acked_at is not None and count > acked_at:
                    return t, None
                if acked_at is None and count - after_count >= STOP_RESEND_FRAMES:
                    return None, None
                deadline, extended = self._wait_frames(deadline, extended)

    def _wait_released(self, why: str) -> Any:
        """After a STOP the device did not take: the first telemetry saying the glove is not
        armed, which the firmware's watchdog brings `heartbeat_timeout_s` after the last
        COMMAND or HEARTBEAT (this host sends none once stopping). DeviceError when telemetry
        built after that (and a control tick) still says armed; LinkLostError when none
        comes for `silence_timeout_s`."""
        fed_s = self._last_feed_s
        due_s = fed_s + p.SPEC.heartbeat_timeout_s + self.control_period_s
        deadline = max(due_s, time.monotonic()) + self.config.silence_timeout_s
        extended = False
        with self._cond:
            while True:
                t = self._telemetry
                if t is not None and t.state != _STATE_ARMED:
                    return t
                if self.telemetry_rx_time_s > due_s + self.control_period_s:
                    raise DeviceError(f"{why}, and the glove on {self.config.port} still "
                                      f"reports armed {time.monotonic() - fed_s:.2f} s "
                                      "after this host last fed its watchdog")
                deadline, extended = self._wait_frames(deadline, extended)

    def close(self) -> None:
        if self._ser is not None and self._lost is None:
            try:
                self.stop()
            except DeviceError:
                pass
        self._shutdown()

    # --- bring-up and calibration ------------------------------------------------------------

    def ping(self) -> float:
        """Link round-trip time in seconds (PING -> PONG)."""
        nonce = int(time.monotonic_ns() & 0xFFFFFFFF)
        t0 = time.perf_counter()
        mark = self._mark()
        self._send(p.Ping(nonce=nonce))
        self._wait_reply(lambda m: _is(m, p.Pong) and m.nonce == nonce, mark,
                         self.config.reply_timeout_s, "PONG")
        return time.perf_counter() - t0

    def upload_table(self, target: int, x: tuple[float, ...], y: tuple[float, ...]) -> None:
        """A piecewise-linear table: targets 0-5 actuator current (A) -> force (N, N*m),
        6-7 FSR conductance (uS) -> force (N). x and y strictly increasing, 2-16 points."""
        n = len(x)
        if len(y) != n or not 2 <= n <= p.SPEC.cal_points_max:
            raise ValueError(f"calibration table needs 2..{p.SPEC.cal_points_max} x and y "
                             f"values of equal length, got {len(x)} and {len(y)}")
        pad = (0.0,) * (p.SPEC.cal_points_max - n)
        self._request(p.CalTable(target=target, n_points=n, x=tuple(map(float, x)) + pad,
                                 y=tuple(map(float, y)) + pad))

    def calibration_data(self, kind: int, target: int, arg: float = 0.0) -> tuple[float, ...]:
        """CAL_REQUEST -> CAL_DATA values (see the CalKind docs in firmware/protocol.json)."""
        mark = self._mark()
        self._send(p.CalRequest(kind=int(kind), target=target, arg=float(arg)))

        def match(m: Any) -> bool:
            return (_is(m, p.CalData) and m.kind == kind and m.target == target) or (
                _is(m, p.Ack) and m.acked_type == _MSG_CAL_REQUEST)

        reply = self._wait_reply(match, mark, self.config.reply_timeout_s, "CAL_DATA")
        if _is(reply, p.Ack):
            raise DeviceError(f"device refused CAL_REQUEST kind {kind} target {target}: "
                              f"{p.AckStatus(reply.status).name}")
        return tuple(reply.values[:reply.count])

    def send_message(self, msg: Any) -> int:
        """Send one protocol message without waiting; returns its sequence number."""
        return self._send(msg)

    def send_raw(self, data: bytes) -> None:
        """Write bytes as they are (link bring-up and tests: corrupted or replayed frames)."""
        self._check_link()
        ser = self._ser
        if ser is None:
            raise LinkLostError(f"serial port {self.config.port} is closed")
        with self._tx_lock:
            self._write(ser, data)

    def next_seq(self) -> int:
        """The sequence number the next frame will carry."""
        return self._seq

    def sim_set(self, kind: int, target: int, value: float) -> None:
        """Emulator-only plant settings (SimKind); a real glove refuses them."""
        self._request(p.SimSet(kind=int(kind), target=target, value=float(value)))

    def __enter__(self) -> SerialDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
