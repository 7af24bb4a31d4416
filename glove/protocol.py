"""The ExoGlove wire protocol in Python, read from its one specification (firmware/protocol.json).

A frame on the wire is COBS(type u8 | seq u16 | payload | crc16) followed by 0x00; integers
little-endian, floats IEEE-754 binary32, crc16 is CRC-16/CCITT-FALSE over type, seq and
payload (the whole protocol, for an implementer: firmware/PROTOCOL.md). Messages are frozen dataclasses built from the spec (`MESSAGES["COMMAND"]`, or the
aliases below); `encode_frame` and `Receiver` are the two halves of the codec. The firmware's
C++ codec is generated from the same file; `firmware/test_vectors.txt` holds bytes on the wire
both sides must agree on.
"""

from __future__ import annotations

import binascii
import json
import math
import struct
from dataclasses import dataclass, field, fields, make_dataclass
from enum import IntEnum
from importlib import resources
from typing import TYPE_CHECKING, Any

_FORMATS = {"u8": "B", "u16": "H", "u32": "I", "u64": "Q", "f32": "f"}
_INT_BITS = {"u8": 8, "u16": 16, "u32": 32, "u64": 64}
FRAME_OVERHEAD = 5  # type (1) + seq (2) + crc (2)
F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
"""The largest finite float32: the most an f32 field of the wire carries."""


class ProtocolError(ValueError):
    """A message or frame does not follow the protocol spec."""


@dataclass(frozen=True)
class FieldSpec:
    name: str
    type: str   # u8 u16 u32 u64 f32 str
    count: int  # array length (str: bytes)

    @property
    def fmt(self) -> str:
        return f"{self.count}s" if self.type == "str" else f"{self.count}{_FORMATS[self.type]}"


@dataclass(frozen=True)
class MessageSpec:
    name: str
    id: int
    sender: str  # "host" or "device"
    doc: str
    fields: tuple[FieldSpec, ...]

    @property
    def struct(self) -> struct.Struct:
        return struct.Struct("<" + "".join(f.fmt for f in self.fields))


@dataclass(frozen=True)
class ProtocolSpec:
    version: int
    max_frame_bytes: int
    replay_window: int
    heartbeat_timeout_s: float
    telemetry_hz_max: int
    n_actuators: int
    n_fsr: int
    cal_points_max: int
    cal_values_max: int
    crc_poly: int
    crc_init: int
    enums: dict[str, dict[str, int]]
    messages: tuple[MessageSpec, ...]
    cal_target_actuator_first: int
    """CAL_TABLE / CAL_REQUEST target of the first actuator's current table."""
    cal_target_fsr_first: int
    """CAL_TABLE / CAL_REQUEST target of the first FSR's conductance table."""

    def by_name(self, name: str) -> MessageSpec:
        for m in self.messages:
            if m.name == name:
                return m
        raise ProtocolError(f"unknown message {name!r}")

    def by_id(self, type_id: int) -> MessageSpec | None:
        for m in self.messages:
            if m.id == type_id:
                return m
        return None


def load_spec(text: str | None = None) -> ProtocolSpec:
    """Parse the protocol spec (the packaged firmware/protocol.json by default)."""
    if text is None:
        text = (resources.files("firmware") / "protocol.json").read_text(encoding="utf-8")
    raw = json.loads(text)
    msgs = []
    for m in raw["messages"]:
        sender = m["dir"]
        if sender not in ("host", "device") or (m["id"] & 0x80 == 0) != (sender == "host"):
            raise ProtocolError(f"message {m['name']}: id {m['id']} must have bit 7 set exactly "
                                "when the device sends it")
        fs = tuple(FieldSpec(n, t, c) for n, t, c in m["fields"])
        msgs.append(MessageSpec(m["name"], m["id"], sender, m["doc"], fs))
    return ProtocolSpec(
        version=raw["version"], max_frame_bytes=raw["max_frame_bytes"],
        replay_window=raw["replay_window"], heartbeat_timeout_s=raw["heartbeat_timeout_ms"] / 1e3,
        telemetry_hz_max=raw["telemetry_hz_max"], n_actuators=raw["n_actuators"],
        n_fsr=raw["n_fsr"], cal_points_max=raw["cal_points_max"],
        cal_values_max=raw["cal_values_max"], crc_poly=raw["crc"]["poly"],
        crc_init=raw["crc"]["init"], enums=raw["enums"], messages=tuple(msgs),
        cal_target_actuator_first=raw["cal_targets"]["actuator_first"],
        cal_target_fsr_first=raw["cal_targets"]["fsr_first"])


SPEC = load_spec()
PROTOCOL_VERSION = SPEC.version
MAX_FRAME_BYTES = SPEC.max_frame_bytes
MAX_ENCODED_BYTES = MAX_FRAME_BYTES + MAX_FRAME_BYTES // 254 + 1

if TYPE_CHECKING:  # the member names, for the type checker (values: the spec)
    from glove.protocol_types import AckStatus, CalKind, MsgType, SimKind, State
else:
    MsgType = IntEnum("MsgType", {m.name: m.id for m in SPEC.messages})
    State = IntEnum("State", SPEC.enums["State"])
    AckStatus = IntEnum("AckStatus", SPEC.enums["AckStatus"])
    CalKind = IntEnum("CalKind", SPEC.enums["CalKind"])
    SimKind = IntEnum("SimKind", SPEC.enums["SimKind"])
FAULT_BITS: dict[str, int] = dict(SPEC.enums["Fault"])
MODE_VALUES: dict[str, int] = dict(SPEC.enums["Mode"])


# --- messages -------------------------------------------------------------------------------

def _default(f: FieldSpec) -> Any:
    if f.type == "str":
        return ""
    zero = 0.0 if f.type == "f32" else 0
    return zero if f.count == 1 else tuple(zero for _ in range(f.count))


def _make_class(spec: MessageSpec) -> type:
    cls_name = "".join(p.capitalize() for p in spec.name.lower().split("_"))
    cls = make_dataclass(
        cls_name,
        [(f.name, Any, field(default=_default(f))) for f in spec.fields],
        frozen=True,
        namespace={"SPEC": spec, "__doc__": spec.doc},
    )
    return cls


MESSAGES: dict[str, type] = {m.name: _make_class(m) for m in SPEC.messages}
Hello = MESSAGES["HELLO"]
Arm = MESSAGES["ARM"]
CommandMsg = MESSAGES["COMMAND"]
Heartbeat = MESSAGES["HEARTBEAT"]
Stop = MESSAGES["STOP"]
SetTelemetry = MESSAGES["SET_TELEMETRY"]
CalTable = MESSAGES["CAL_TABLE"]
CalRequest = MESSAGES["CAL_REQUEST"]
SimSet = MESSAGES["SIM_SET"]
Ping = MESSAGES["PING"]
HelloReply = MESSAGES["HELLO_REPLY"]
Telemetry = MESSAGES["TELEMETRY"]
Ack = MESSAGES["ACK"]
CalData = MESSAGES["CAL_DATA"]
Pong = MESSAGES["PONG"]


def spec_of(msg: Any) -> MessageSpec:
    spec = getattr(type(msg), "SPEC", None)
    if not isinstance(spec, MessageSpec):
        raise ProtocolError(f"{msg!r} is not a protocol message")
    return spec


def _check_value(where: str, f: FieldSpec, v: Any) -> None:
    if f.type == "f32":
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ProtocolError(f"{where}: expected a finite number, got {v!r}")
        if abs(v) > F32_MAX:
            raise ProtocolError(f"{where}: {v!r} does not fit a float32")
        return
    if isinstance(v, bool) or not isinstance(v, int):
        raise ProtocolError(f"{where}: expected an integer, got {v!r}")
    if not 0 <= v < (1 << _INT_BITS[f.type]):
        raise ProtocolError(f"{where}: expected 0..{(1 << _INT_BITS[f.type]) - 1}, got {v}")


def _is_text(data: bytes, max_bytes: int) -> bool:
    """A str field's content: at most max_bytes of printable ASCII, no spaces (0x21-0x7E)."""
    return len(data) <= max_bytes and all(0x21 <= b <= 0x7E for b in data)


def payload(msg: Any) -> bytes:
    """The message's payload bytes; raises ProtocolError naming a bad field."""
    spec = spec_of(msg)
    values: list[Any] = []
    for f in spec.fields:
        v = getattr(msg, f.name)
        where = f"{spec.name}.{f.name}"
        if f.type == "str":
            if not isinstance(v, str) or not _is_text(v.encode("utf-8"), f.count):
                raise ProtocolError(f"{where}: expected printable ASCII without spaces, at "
                                    f"most {f.count} bytes, got {v!r}")
            values.append(v.encode("ascii"))
        elif f.count == 1:
            _check_value(where, f, v)
            values.append(v)
        else:
            if not isinstance(v, tuple | list) or len(v) != f.count:
                raise ProtocolError(f"{where}: expected {f.count} values, got {v!r}")
            for i, x in enumerate(v):
                _check_value(f"{where}[{i}]", f, x)
            values.extend(v)
    return spec.struct.pack(*values)


def decode_payload(type_id: int, data: bytes) -> Any:
    """Decode one payload; raises ProtocolError (unknown type, wrong size, non-finite float,
    bad text)."""
    spec = SPEC.by_id(type_id)
    if spec is None:
        raise ProtocolError(f"unknown message type {type_id}")
    st = spec.struct
    if len(data) != st.size:
        raise ProtocolError(f"{spec.name}: expected a {st.size}-byte payload, got {len(data)}")
    flat = list(st.unpack(data))
    kwargs: dict[str, Any] = {}
    for f in spec.fields:
        if f.type == "str":
            text = flat.pop(0).rstrip(b"\0")
            if not _is_text(text, f.count):
                raise ProtocolError(f"{spec.name}.{f.name}: expected printable ASCII without "
                                    f"spaces then NUL padding, got {text!r}")
            kwargs[f.name] = text.decode("ascii")
            continue
        vals = flat[:f.count]
        del flat[:f.count]
        if f.type == "f32" and not all(math.isfinite(x) for x in vals):
            raise ProtocolError(f"{spec.name}.{f.name}: non-finite value {vals}")
        kwargs[f.name] = vals[0] if f.count == 1 else tuple(vals)
    return MESSAGES[spec.name](**kwargs)


# --- framing --------------------------------------------------------------------------------

# binascii.crc_hqx is CRC-16 with polynomial 0x1021, unreflected, no final xor: with init
# 0xFFFF that is CRC-16/CCITT-FALSE. A spec naming another polynomial needs another function.
_CRC_HQX_POLY = 0x1021
if SPEC.crc_poly != _CRC_HQX_POLY:
    raise ProtocolError(f"protocol.json crc.poly is {SPEC.crc_poly:#06x}; crc16 computes "
                        f"{_CRC_HQX_POLY:#06x} only")


def crc16(data: bytes, crc: int = SPEC.crc_init) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final xor)."""
    return binascii.crc_hqx(data, crc)


def cobs_encode(data: bytes) -> bytes:
    """COBS without the delimiter (a 254-byte run starts a new block, as the firmware does)."""
    out = bytearray([0])
    code_at, code = 0, 1
    for b in data:
        if b == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
            if code == 0xFF:
                out[code_at] = code
                code_at, code = len(out), 1
                out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of cobs_encode; raises ProtocolError on a zero byte or a truncated block."""
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        i += 1
        if code == 0:
            raise ProtocolError("COBS block holds a zero byte")
        run = code - 1
        if run > len(data) - i:
            raise ProtocolError("COBS block truncated")
        chunk = data[i:i + run]
        if 0 in chunk:
            raise ProtocolError("COBS block holds a zero byte")
        out += chunk
        i += run
        if code != 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


def encode_frame(msg: Any, seq: int) -> bytes:
    """One frame on the wire: COBS block plus the 0x00 delimiter."""
    spec = spec_of(msg)
    if not 0 <= seq <= 0xFFFF:
        raise ProtocolError(f"seq: expected 0..65535, got {seq}")
    raw = struct.pack("<BH", spec.id, seq) + payload(msg)
    raw += struct.pack("<H", crc16(raw))
    if len(raw) > MAX_FRAME_BYTES:
        raise ProtocolError(f"{spec.name}: {len(raw)} bytes exceeds max_frame_bytes "
                            f"{MAX_FRAME_BYTES}")
    return cobs_encode(raw) + b"\0"


@dataclass
class LinkStats:
    """Receive counters (the firmware keeps the same ones and reports them in TELEMETRY)."""

    rx_frames: int = 0
    drop_crc: int = 0
    drop_malformed: int = 0
    drop_oversized: int = 0
    drop_replayed: int = 0

    def dropped(self) -> int:
        return self.drop_crc + self.drop_malformed + self.drop_oversized + self.drop_replayed


class SeqFilter:
    """Accepts a seq when (seq - last) mod 2^16 lies in [1, replay_window): with the window
    32768, a seq 32767 ahead of the last accepted is fresh, one 32768 ahead is a replay."""

    def __init__(self) -> None:
        self.last: int | None = None

    def fresh(self, seq: int) -> bool:
        if self.last is None:
            return True
        d = (seq - self.last) & 0xFFFF
        return 0 < d < SPEC.replay_window

    def reset(self) -> None:
        self.last = None


class Receiver:
    """Stream decoder for one direction: drops and counts what the firmware's Receiver drops.

    receiver: "host" decodes what the device sends, "device" what the host sends.
    """

    def __init__(self, receiver: str = "host") -> None:
        if receiver not in ("host", "device"):
            raise ValueError(f"receiver must be 'host' or 'device', got {receiver!r}")
        self.receiver = receiver
        self.stats = LinkStats()
        self.seq = SeqFilter()
        self._buf = bytearray()
        self._overflow = False

    def feed(self, data: bytes) -> list[tuple[int, Any]]:
        out: list[tuple[int, Any]] = []
        start = 0
        while True:
            end = data.find(b"\0", start)
            chunk = data[start:] if end < 0 else data[start:end]
            if not self._overflow:
                room = MAX_ENCODED_BYTES - len(self._buf)
                if len(chunk) > room:
                    self._overflow = True
                    self.stats.drop_oversized += 1
                    self._buf.clear()
                else:
                    self._buf += chunk
            if end < 0:
                return out
            block, overflow = bytes(self._buf), self._overflow
            self._buf.clear()
            self._overflow = False
            if not overflow:  # an oversized block was counted when it overflowed
                got = self._block(block)
                if got is not None:
                    out.append(got)
            start = end + 1

    def _block(self, block: bytes) -> tuple[int, Any] | None:
        if not block:  # an empty frame (0x00 right after 0x00 or at the start)
            self.stats.drop_malformed += 1
            return None
        try:
            raw = cobs_decode(block)
        except ProtocolError:
            self.stats.drop_malformed += 1
            return None
        if len(raw) < FRAME_OVERHEAD:
            self.stats.drop_malformed += 1
            return None
        if crc16(raw[:-2]) != struct.unpack_from("<H", raw, len(raw) - 2)[0]:
            self.stats.drop_crc += 1
            return None
        type_id, seq = struct.unpack_from("<BH", raw)
        from_host = type_id & 0x80 == 0
        if from_host != (self.receiver == "device"):
            self.stats.drop_malformed += 1
            return None
        try:
            msg = decode_payload(type_id, raw[3:-2])
        except ProtocolError:
            self.stats.drop_malformed += 1
            return None
        if not (self.seq.fresh(seq) or self._restarts_window(type_id, msg)):
            self.stats.drop_replayed += 1
            return None
        self.seq.last = seq
        self.stats.rx_frames += 1
        return seq, msg

    def _restarts_window(self, type_id: int, msg: Any) -> bool:
        """Only a device restarts its seq from 0 (a new boot), and says so with the RESET fault
        in TELEMETRY: the host's window restarts there. The device's window never restarts
        (a replayed HELLO is dropped like any frame); a new host numbers its frames from
        TELEMETRY.last_rx_seq + 1."""
        if self.receiver == "device":
            return False
        return type_id == MsgType.TELEMETRY and bool(msg.faults & FAULT_BITS["RESET"])


# --- canonical text (shared test vectors) ---------------------------------------------------

def _fmt(f: FieldSpec, v: Any) -> str:
    if f.type == "str":
        return str(v)
    vals = [v] if f.count == 1 else list(v)
    return ",".join(format(float(x), ".9g") if f.type == "f32" else str(int(x)) for x in vals)


def to_text(seq: int, msg: Any) -> str:
    """`seq=N NAME key=v key=v1,v2`, floats as %.9g: the C++ tool prints the same."""
    spec = spec_of(msg)
    parts = [f"seq={seq}", spec.name]
    parts += [f"{f.name}={_fmt(f, getattr(msg, f.name))}" for f in spec.fields]
    return " ".join(parts)


def from_text(text: str) -> tuple[int, Any]:
    """Inverse of to_text."""
    tokens = text.split()
    if len(tokens) < 2 or not tokens[0].startswith("seq="):
        raise ProtocolError(f"expected 'seq=N NAME ...', got {text!r}")
    seq = int(tokens[0][4:])
    spec = SPEC.by_name(tokens[1])
    kv = dict(t.split("=", 1) for t in tokens[2:])
    kwargs: dict[str, Any] = {}
    for f in spec.fields:
        if f.name not in kv:
            kwargs[f.name] = _default(f)
            continue
        s = kv[f.name]
        if f.type == "str":
            kwargs[f.name] = s
            continue
        conv = float if f.type == "f32" else int
        vals = tuple(conv(x) for x in s.split(","))
        kwargs[f.name] = vals[0] if f.count == 1 else vals
    return seq, MESSAGES[spec.name](**kwargs)


def message_fields(msg: Any) -> dict[str, Any]:
    return {f.name: getattr(msg, f.name) for f in fields(msg)}
