"""Write `firmware/test_vectors.txt`: frames on the wire that C++ and Python must agree on.

Run once when the protocol changes (`python -m firmware.vectors`); the file is committed and
then only read: the C++ tests (firmware/tests/test_framing.cpp) and the Python tests
(tests/test_protocol.py) each decode every vector with their own codec and compare.

Line formats (fields separated by single spaces):
  frame <receiver> <name> <hex> <canonical text>
  stream <receiver> <name> <hex> rx=<n> crc=<n> malformed=<n> oversized=<n> replayed=<n>
<receiver> is who decodes: device (frames the host sends) or host (frames the device sends).
"""

from __future__ import annotations

from pathlib import Path

from glove import protocol as p

PATH = Path(__file__).resolve().parent / "test_vectors.txt"


def _frames() -> list[tuple[str, str, int, object]]:
    tele = p.Telemetry(
        time_us=123456789012, state=1, faults=0x21, last_cmd_seq=41, last_rx_seq=43,
        mode=(1, 1, 2, 2, 0, 3), position=(0.0125, 0.01, 0.0071, 0.0, 0.000003125, 0.5236),
        current_a=(0.12, 0.3, -0.05, 0.0, 0.0, 0.2), force=(4.0, 10.0, -1.5, 0.0, 0.0, 0.16),
        speed=(0.001, -0.005, 0.0, 0.0, 0.0, -0.26), fsr_raw=(0, 4095), fsr_n=(0.0, 3.75),
        rx_frames=1000, drop_crc=1, drop_malformed=2, drop_oversized=3, drop_replayed=4,
        overruns=0)
    return [
        ("device", "hello", 0, p.Hello(protocol_version=p.PROTOCOL_VERSION)),
        ("device", "arm", 1, p.Arm()),
        ("device", "command_mixed", 2, p.CommandMsg(mode=(1, 1, 2, 2, 0, 3),
                                                    setpoint=(4.0, 2.5, 0.012, 0.007, 0.0, 0.0))),
        ("device", "command_zero_bytes", 256, p.CommandMsg(mode=(0,) * 6, setpoint=(0.0,) * 6)),
        ("device", "heartbeat", 65535, p.Heartbeat()),
        ("device", "stop", 7, p.Stop()),
        ("device", "set_telemetry", 8, p.SetTelemetry(rate_hz=100)),
        ("device", "cal_table", 9, p.CalTable(
            target=1, n_points=3, x=(0.0, 0.2, 0.5) + (0.0,) * 13,
            y=(0.0, 6.1, 16.0) + (0.0,) * 13)),
        ("device", "cal_request", 10, p.CalRequest(kind=1, target=2, arg=0.0)),
        ("device", "sim_set", 11, p.SimSet(kind=0, target=7, value=100.0)),
        ("device", "ping", 12, p.Ping(nonce=0xDEADBEEF)),
        ("host", "hello_reply", 0, p.HelloReply(
            protocol_version=p.PROTOCOL_VERSION, firmware_version=(1, 0, 0), device_id="EXOGLOVE-EMU-001",
            boot_id=0x12345678, n_actuators=6, control_hz=100, telemetry_hz=10,
            max_frame_bytes=160)),
        ("host", "telemetry", 1, tele),
        ("host", "ack", 2, p.Ack(acked_type=2, acked_seq=1, status=0)),
        ("host", "ack_bad_version", 5, p.Ack(acked_type=1, acked_seq=9,
                                             status=p.AckStatus["BAD_VERSION"])),
        ("host", "cal_data", 3, p.CalData(kind=2, target=6, count=3,
                                          values=(2730.0, 20.0, 0.25) + (0.0,) * 29)),
        ("host", "pong", 4, p.Pong(nonce=0xDEADBEEF, time_us=5)),
    ]


def _hb(seq: int) -> bytes:
    return p.encode_frame(p.Heartbeat(), seq)


def _hello(seq: int) -> bytes:
    return p.encode_frame(p.Hello(protocol_version=p.PROTOCOL_VERSION), seq)


RESET = p.FAULT_BITS["RESET"]


def _tele(seq: int, faults: int) -> bytes:
    zeros6, zeros2 = (0,) * 6, (0,) * 2
    return p.encode_frame(p.Telemetry(
        time_us=seq, state=0, faults=faults, last_cmd_seq=0, last_rx_seq=0, mode=zeros6, position=zeros6,
        current_a=zeros6, force=zeros6, speed=zeros6, fsr_raw=zeros2, fsr_n=zeros2,
        rx_frames=0, drop_crc=0, drop_malformed=0, drop_oversized=0, drop_replayed=0,
        overruns=0), seq)


def _bad_id_hello() -> bytes:
    """A CRC-valid HELLO_REPLY whose device_id holds a NUL, a space and a non-ASCII byte."""
    good = p.cobs_decode(p.encode_frame(p.HelloReply(device_id="EXO-1"), 0)[:-1])
    body = good[:8] + b"EXO\x00\xff 1\x00" + bytes(8) + good[8 + 16:-2]
    return p.cobs_encode(body + p.crc16(body).to_bytes(2, "little")) + b"\0"


def _streams() -> list[tuple[str, str, bytes, dict[str, int]]]:
    good = p.encode_frame(p.CommandMsg(mode=(2,) * 6, setpoint=(0.005,) * 6), 5)
    corrupt = bytearray(good)
    corrupt[10] ^= 0x01 if corrupt[10] != 1 else 0x02
    truncated = good[:12] + b"\0"
    oversized = bytes([0x05]) * (p.MAX_ENCODED_BYTES + 40) + b"\0"
    nan_cmd = bytearray(struct_frame_nan())
    unknown = p.cobs_encode(bytes([0x3F, 0, 0]) + (p.crc16(bytes([0x3F, 0, 0]))).to_bytes(
        2, "little")) + b"\0"
    wrong_dir = p.encode_frame(p.Ack(acked_type=1, acked_seq=1, status=0), 50)
    return [
        ("device", "empty_frames", b"\0\0" + _hb(1) + b"\0", dict(rx=1, malformed=3)),
        ("device", "cobs_of_nothing", b"\x01\0" + _hb(1), dict(rx=1, malformed=1)),
        ("device", "corrupted", _hb(1) + bytes(corrupt) + _hb(2), dict(rx=2, crc=1)),
        ("device", "truncated", _hb(1) + truncated + _hb(2), dict(rx=2, malformed=1)),
        ("device", "oversized", _hb(1) + oversized + _hb(2), dict(rx=2, oversized=1)),
        ("device", "replayed", _hb(10) + _hb(11) + _hb(11) + _hb(9) + _hb(12),
         dict(rx=3, replayed=2)),
        ("device", "seq_wraps", _hb(65534) + _hb(65535) + _hb(0) + _hb(1), dict(rx=4)),
        ("device", "window_edges", _hb(100) + _hb(100 + 32767) + _hb((100 + 2 * 32767 + 1) & 0xFFFF)
         + _hb(100 + 32767), dict(rx=2, replayed=2)),
        ("device", "nan_setpoint", _hb(1) + bytes(nan_cmd) + _hb(3), dict(rx=2, malformed=1)),
        ("device", "unknown_type", _hb(1) + unknown + _hb(2), dict(rx=2, malformed=1)),
        ("device", "wrong_direction", wrong_dir + _hb(1), dict(rx=1, malformed=1)),
        ("device", "replayed_hello", _hb(100) + _hello(3) + _hello(100) + _hello(101) + _hb(4),
         dict(rx=2, replayed=3)),
        ("host", "reset_telemetry_restarts_window", _tele(500, 0) + _tele(501, 0)
         + _tele(0, RESET) + _tele(1, RESET) + _tele(2, 0) + _tele(0, 0),
         dict(rx=5, replayed=1)),
        ("host", "device_id_not_text", _bad_id_hello() + _tele(1, 0), dict(rx=1, malformed=1)),
        ("device", "split_garbage", b"\x01\x02\x03" + b"\0" + _hb(1), dict(rx=1, malformed=1)),
    ]


def struct_frame_nan() -> bytes:
    import struct
    body = bytes([3]) + struct.pack("<H", 2) + bytes(6) + struct.pack("<6f", 0, 0, 0, 0, 0, 0)
    body = body[:-4] + struct.pack("<I", 0x7FC00000)  # last setpoint NaN
    return p.cobs_encode(body + p.crc16(body).to_bytes(2, "little")) + b"\0"


def build() -> str:
    lines = [line for line in (__doc__ or "").splitlines()]
    out = ["# " + line if line else "#" for line in lines]
    for receiver, name, seq, msg in _frames():
        wire = p.encode_frame(msg, seq)
        (got_seq, decoded), = p.Receiver(receiver).feed(wire)
        out.append(f"frame {receiver} {name} {wire.hex()} {p.to_text(got_seq, decoded)}")
    for receiver, name, data, expect in _streams():
        counts = " ".join(f"{k}={expect.get(k, 0)}"
                          for k in ("rx", "crc", "malformed", "oversized", "replayed"))
        out.append(f"stream {receiver} {name} {data.hex()} {counts}")
    return "\n".join(out) + "\n"


def main() -> int:
    PATH.write_text(build(), encoding="utf-8")
    print(f"wrote {PATH}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
