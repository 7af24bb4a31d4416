"""Fuzz campaign on the Python frame decoder (glove/protocol.py), with hypothesis.

Beyond tests/test_protocol.py (command streams, random bytes, bit flips): every message type
round-trips; payload decoding of any bytes under any type id raises only ProtocolError;
frames with a valid CRC around arbitrary payloads are dropped or accepted whole, one count
per block, in either direction; the result never depends on how the stream is chunked.

Case counts are bounded here; `bench/fuzz_long.py` runs the same properties far longer
(EXOGLOVE_FUZZ_EXAMPLES sets the examples per property).
"""

from __future__ import annotations

import os
import struct

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from glove import protocol as p

EXAMPLES = int(os.environ.get("EXOGLOVE_FUZZ_EXAMPLES", "0") or 0)


def fuzz_settings(default: int) -> settings:
    return settings(max_examples=EXAMPLES or default, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


_BITS = {"u8": 8, "u16": 16, "u32": 32, "u64": 64}
_ID_CHARS = "".join(map(chr, range(0x21, 0x7F)))  # a str field: printable ASCII, no space


def _field(f: p.FieldSpec) -> st.SearchStrategy:
    if f.type == "str":
        return st.text(alphabet=_ID_CHARS, max_size=f.count)
    one = (st.floats(width=32, allow_nan=False, allow_infinity=False) if f.type == "f32"
           else st.integers(0, (1 << _BITS[f.type]) - 1))
    return one if f.count == 1 else st.tuples(*[one] * f.count)


def _message(spec: p.MessageSpec) -> st.SearchStrategy:
    return st.builds(p.MESSAGES[spec.name], **{f.name: _field(f) for f in spec.fields})


ANY_MESSAGE = st.one_of(*[_message(m) for m in p.SPEC.messages])
SPECIAL_F32 = [struct.pack("<f", x) for x in (0.0, -0.0, 13.0, 1e30, -1e30, 3.4e38)] + [
    b"\x00\x00\xc0\x7f", b"\x00\x00\x80\x7f", b"\x00\x00\x80\xff", b"\x01\x00\x00\x00"]


def _receiver_for(msg: object) -> str:
    return "device" if p.spec_of(msg).sender == "host" else "host"


def crc_valid_frame(type_id: int, seq: int, body: bytes) -> bytes:
    raw = struct.pack("<BH", type_id, seq) + body
    return p.cobs_encode(raw + struct.pack("<H", p.crc16(raw))) + b"\0"


@fuzz_settings(300)
@given(msg=ANY_MESSAGE, seq=st.integers(0, 0xFFFF))
def test_every_message_type_round_trips_through_the_wire(msg, seq):
    wire = p.encode_frame(msg, seq)
    assert wire.count(0) == 1 and wire.endswith(b"\0")
    got = p.Receiver(_receiver_for(msg)).feed(wire)
    assert got == [(seq, msg)]


@fuzz_settings(500)
@given(type_id=st.integers(0, 255), data=st.binary(max_size=200))
def test_payload_decoding_raises_only_protocol_errors(type_id, data):
    try:
        msg = p.decode_payload(type_id, data)
    except p.ProtocolError:
        return
    spec = p.spec_of(msg)
    assert spec.id == type_id and len(data) == spec.struct.size
    assert p.payload(msg) == data or any(x in data for x in (b"\0",))  # str padding aside


def _payload_for(type_id: int) -> st.SearchStrategy:
    spec = p.SPEC.by_id(type_id)
    exact = spec.struct.size if spec else 0
    floats = st.lists(st.sampled_from(SPECIAL_F32), max_size=exact // 4 + 1).map(b"".join)
    sized = st.one_of(st.binary(min_size=exact, max_size=exact),
                      floats.map(lambda b: (b + bytes(exact))[:exact]))
    return st.one_of(sized, st.binary(max_size=p.MAX_FRAME_BYTES))


@st.composite
def crc_valid_frames(draw):
    ids = [m.id for m in p.SPEC.messages]
    type_id = draw(st.one_of(st.sampled_from(ids), st.integers(0, 255)))
    body = draw(_payload_for(type_id))
    return type_id, crc_valid_frame(type_id, draw(st.integers(0, 0xFFFF)), body)


@fuzz_settings(500)
@given(frame=crc_valid_frames(), receiver=st.sampled_from(["host", "device"]))
def test_crc_valid_frames_are_accepted_whole_or_counted_once(frame, receiver):
    _, wire = frame
    rx = p.Receiver(receiver)
    got = rx.feed(wire)
    assert len(got) + rx.stats.dropped() == 1
    assert rx.stats.drop_crc == 0
    for seq, msg in got:
        spec = p.spec_of(msg)
        assert spec.sender != receiver
        assert p.encode_frame(msg, seq) == wire     # accepted means exactly what was sent


def test_a_device_id_the_encoder_would_refuse_is_dropped_as_malformed():
    body = bytearray(p.encode_frame(p.HelloReply(device_id="EXO-1"), 0))
    raw = p.cobs_decode(bytes(body[:-1]))[3:-2]
    bad_id = b"EXO\x00\xff\x07 1" + bytes(8)
    payload = raw[:5] + bad_id + raw[5 + 16:]
    rx = p.Receiver("host")
    got = rx.feed(crc_valid_frame(p.MsgType.HELLO_REPLY, 1, payload))
    assert got == [] and rx.stats.drop_malformed == 1, got


def _pieces():
    good = st.builds(lambda m, s: p.encode_frame(m, s), ANY_MESSAGE, st.integers(0, 0xFFFF))
    return st.lists(st.one_of(good, crc_valid_frames().map(lambda f: f[1]),
                              st.binary(max_size=60), st.just(b"\x07" * 300)), max_size=10)


@fuzz_settings(200)
@given(pieces=_pieces(), receiver=st.sampled_from(["host", "device"]),
       cuts=st.lists(st.integers(0, 4000), max_size=6))
def test_decoding_does_not_depend_on_how_the_stream_is_chunked(pieces, receiver, cuts):
    data = b"".join(pieces)
    whole = p.Receiver(receiver)
    expect = whole.feed(data)
    chunked = p.Receiver(receiver)
    got, start = [], 0
    for cut in sorted(c % (len(data) + 1) for c in cuts) + [len(data)]:
        got += chunked.feed(data[start:cut])
        start = cut
    assert got == expect and chunked.stats == whole.stats
    one_by_one = p.Receiver(receiver)
    got = [m for i in range(len(data)) for m in one_by_one.feed(data[i:i + 1])]
    assert got == expect and one_by_one.stats == whole.stats


@fuzz_settings(300)
@given(data=st.binary(max_size=600))
def test_cobs_round_trips_and_its_decoder_refuses_cleanly(data):
    enc = p.cobs_encode(data)
    assert 0 not in enc and p.cobs_decode(enc) == data
    try:
        p.cobs_decode(data)
    except p.ProtocolError:
        pass
