"""firmware/PROTOCOL.md is enough to implement the protocol: a codec written here from the
document's own text and tables (CRC parameters, COBS rules, message layouts, receiver
checks, replay window), sharing no code with glove.protocol or the firmware, decodes every
shared test vector to its stated content and every stream to its stated counters."""

from __future__ import annotations

import math
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "firmware" / "PROTOCOL.md").read_text(encoding="utf-8")
VECTORS = (ROOT / "firmware" / "test_vectors.txt").read_text(encoding="utf-8")


def _table_after(heading: str) -> list[list[str]]:
    """The rows (cells stripped of backquotes) of the first Markdown table after heading."""
    at = DOC.index(heading)
    rows: list[list[str]] = []
    for line in DOC[at:].splitlines()[1:]:
        if line.startswith("|"):
            cells = [c.strip().strip("`") for c in line.strip("|").split("|")]
            if not all(set(c) <= set("-:") for c in cells):
                rows.append(cells)
        elif rows:
            break
    return rows[1:]  # without the header row


def _int(text: str) -> int:
    return int(text, 0)


# --- what the document says -----------------------------------------------------------------

CRC = {k: v for k, v in _table_after("### CRC parameters")}
CONST = {row[0]: _int(row[1]) for row in _table_after("### Constants")}
FAULT_RESET = _int(re.search(r"`RESET` = (0x[0-9A-F]+)", DOC).group(1))


@dataclass(frozen=True)
class Field:
    name: str
    type: str
    count: int


@dataclass(frozen=True)
class Message:
    name: str
    id: int
    from_host: bool
    fields: tuple[Field, ...]

    @property
    def size(self) -> int:
        return sum(f.count * _SIZES[f.type] for f in self.fields)


_SIZES = {"u8": 1, "u16": 2, "u32": 4, "u64": 8, "f32": 4, "str": 1}
_FMT = {"u8": "B", "u16": "H", "u32": "I", "u64": "Q", "f32": "f"}


def _messages() -> dict[int, Message]:
    out = {}
    for m in re.finditer(r"^#### (\w+) \((\d+), 0x[0-9A-F]+, (host|device) → \w+\)$", DOC, re.M):
        end = DOC.find("\n#### ", m.end())
        section = DOC[m.end():end if end >= 0 else len(DOC)]
        fields: list[Field] = []
        if "No payload" not in section:
            rows = _table_after(m.group(0))
            offset = 0
            for off, name, ftype, count, nbytes, *_ in rows:
                assert int(off) == offset and int(nbytes) == int(count) * _SIZES[ftype], name
                fields.append(Field(name, ftype, int(count)))
                offset += int(nbytes)
        out[int(m.group(2))] = Message(m.group(1), int(m.group(2)), m.group(3) == "host",
                                       tuple(fields))
    return out


MESSAGES = _messages()


# --- a codec from that text -------------------------------------------------------------------

def crc(data: bytes) -> int:
    """The CRC with the table's parameters (reflection honoured, though CCITT-FALSE has none)."""
    width, poly, value = int(CRC["width"]), _int(CRC["poly"]), _int(CRC["init"])
    top, mask = 1 << (width - 1), (1 << width) - 1

    def reflect(v: int, bits: int) -> int:
        return int(format(v, f"0{bits}b")[::-1], 2)

    for b in data:
        value ^= (reflect(b, 8) if CRC["refin"] == "true" else b) << (width - 8)
        for _ in range(8):
            value = ((value << 1) ^ poly if value & top else value << 1) & mask
    if CRC["refout"] == "true":
        value = reflect(value, width)
    return value ^ _int(CRC["xorout"])


def cobs_decode(block: bytes) -> bytes | None:
    """Section 3: read a code c, copy c - 1 bytes, add 0x00 unless c is 0xFF or at the end."""
    out, i = bytearray(), 0
    while i < len(block):
        c = block[i]
        i += 1
        if c == 0 or i + c - 1 > len(block) or 0 in block[i:i + c - 1]:
            return None
        out += block[i:i + c - 1]
        i += c - 1
        if c != 0xFF and i < len(block):
            out.append(0)
    return bytes(out)


def cobs_encode(data: bytes) -> bytes:
    """Section 3: each run of k <= 253 non-zero bytes becomes k + 1, then the run (a frame of
    at most 160 bytes has no longer run)."""
    runs = data.split(b"\0")
    assert all(len(run) < 254 for run in runs)
    return b"".join(bytes([len(run) + 1]) + run for run in runs)


def fields_of(msg: Message, payload: bytes) -> dict[str, object] | None:
    """The payload's values by the document's layout; None where section 4 calls it bad."""
    values: dict[str, object] = {}
    at = 0
    for f in msg.fields:
        if f.type == "str":
            raw = payload[at:at + f.count]
            text = raw.split(b"\0", 1)[0]
            rest = raw[len(text):]
            if any(b < 0x21 or b > 0x7E for b in text) or rest.strip(b"\0"):
                return None
            values[f.name] = text.decode("ascii")
        else:
            got = struct.unpack_from(f"<{f.count}{_FMT[f.type]}", payload, at)
            if f.type == "f32" and not all(math.isfinite(x) for x in got):
                return None
            values[f.name] = got
        at += f.count * _SIZES[f.type]
    return values


class DocReceiver:
    """Section 4's checks in its order, section 5's window (and its RESET rule on a host)."""

    def __init__(self, receiver: str) -> None:
        self.device = receiver == "device"
        self.counts = dict(rx=0, crc=0, malformed=0, oversized=0, replayed=0)
        self.last: int | None = None
        self.accepted: list[tuple[int, Message, dict[str, object]]] = []

    def feed(self, data: bytes) -> None:
        limit = CONST["max_frame_bytes"] + CONST["max_frame_bytes"] // 254 + 1
        block, overflow = bytearray(), False
        for b in data:
            if b != 0:
                if not overflow and len(block) == limit:
                    overflow = True
                    self.counts["oversized"] += 1
                elif not overflow:
                    block.append(b)
                continue
            if not overflow:
                self._frame(bytes(block))
            block, overflow = bytearray(), False

    def _frame(self, block: bytes) -> None:
        frame = cobs_decode(block) if block else None
        if frame is None or len(frame) < 5:
            self.counts["malformed"] += 1
            return
        if crc(frame[:-2]) != struct.unpack("<H", frame[-2:])[0]:
            self.counts["crc"] += 1
            return
        type_id, seq = struct.unpack_from("<BH", frame)
        msg = MESSAGES.get(type_id)
        from_host = not type_id & 0x80
        values = None
        if from_host == self.device and msg is not None and len(frame) - 5 == msg.size:
            values = fields_of(msg, frame[3:-2])
        if msg is None or values is None:
            self.counts["malformed"] += 1
            return
        fresh = self.last is None or 0 < (seq - self.last) % 65536 < CONST["replay_window"]
        if not self.device and msg.name == "TELEMETRY" and values["faults"][0] & FAULT_RESET:
            fresh = True  # the device restarted: its seq counts from 0 again
        if not fresh:
            self.counts["replayed"] += 1
            return
        self.last = seq
        self.counts["rx"] += 1
        self.accepted.append((seq, msg, values))


def _text(seq: int, msg: Message, values: dict[str, object]) -> str:
    """The vectors' canonical text (section 13): floats to 9 significant digits."""
    parts = [f"seq={seq}", msg.name]
    for f in msg.fields:
        v = values[f.name]
        if isinstance(v, str):
            parts.append(f"{f.name}={v}")
        else:
            fmt = (lambda x: format(x, ".9g")) if f.type == "f32" else str
            parts.append(f"{f.name}=" + ",".join(fmt(x) for x in v))
    return " ".join(parts)


def _vectors(kind: str) -> list[tuple[str, str, bytes, str]]:
    out = []
    for line in VECTORS.splitlines():
        if line.startswith(kind + " "):
            _, receiver, name, hexdata, rest = line.split(" ", 4)
            out.append((receiver, name, bytes.fromhex(hexdata), rest))
    return out


# --- the tests ------------------------------------------------------------------------------

def test_the_documented_crc_has_its_documented_check_value():
    assert CRC["poly"] == "0x1021" and CRC["init"] == "0xFFFF"
    assert crc(b"123456789") == _int(CRC["check"]) == 0x29B1


def test_the_documented_cobs_examples():
    for plain, enc in ((b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"), (b"\0", b"\x01\x01"),
                       (b"", b"\x01")):
        assert cobs_encode(plain) == enc and cobs_decode(enc) == plain
    assert "`03 11 22 02 33`" in DOC and "`01 01`" in DOC
    run = bytes(range(1, 255))  # general COBS: 0xFF implies no 0x00
    assert cobs_decode(b"\xff" + run) == run and cobs_decode(b"\xff" + run + b"\x01") == run
    assert cobs_decode(b"\x05\x01") is None and cobs_decode(b"\x02\x00") is None


def test_the_document_lists_every_message_with_its_layout():
    assert {m.name for m in MESSAGES.values()} >= {"HELLO", "COMMAND", "TELEMETRY", "ACK"}
    assert MESSAGES[1].fields == (Field("protocol_version", "u16", 1),)  # frozen (section 6)
    assert [f.name for f in MESSAGES[131].fields] == ["acked_type", "acked_seq", "status"]
    assert MESSAGES[129].fields[0] == Field("protocol_version", "u16", 1)
    assert all(m.size + 5 <= CONST["max_frame_bytes"] for m in MESSAGES.values())


@pytest.mark.parametrize("vec", _vectors("frame"), ids=lambda v: v[1])
def test_each_frame_vector_decodes_by_the_document(vec):
    receiver, _, wire, text = vec
    assert wire.endswith(b"\0") and wire.count(0) == 1
    rx = DocReceiver(receiver)
    rx.feed(wire)
    assert rx.counts["rx"] == 1, rx.counts
    (seq, msg, values), = rx.accepted
    assert _text(seq, msg, values) == text
    frame = cobs_decode(wire[:-1])
    assert frame is not None and cobs_encode(frame) == wire[:-1]


@pytest.mark.parametrize("vec", _vectors("stream"), ids=lambda v: v[1])
def test_each_stream_vector_counts_by_the_document(vec):
    receiver, _, data, counts = vec
    rx = DocReceiver(receiver)
    rx.feed(data)
    assert " ".join(f"{k}={v}" for k, v in rx.counts.items()) == counts


def test_the_replay_window_edges_are_stated_and_hold():
    assert CONST["replay_window"] == 32768
    assert "d = 32767, the newest possible, is accepted" in DOC
    assert "32768 ahead" in DOC
    rx = DocReceiver("device")
    hb = MESSAGES[4]

    def frame(seq: int) -> bytes:
        raw = struct.pack("<BH", hb.id, seq)
        return cobs_encode(raw + struct.pack("<H", crc(raw))) + b"\0"

    rx.feed(frame(100) + frame(100 + 32767) + frame((100 + 32767 + 32768) % 65536))
    assert rx.counts["rx"] == 2 and rx.counts["replayed"] == 1
