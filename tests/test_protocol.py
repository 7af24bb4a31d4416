"""Wire protocol: Python codec vs the shared test vectors and the C++ codec, spec vs device.py,
a property test of the decoder, and the firmware's Butterworth filter against scipy."""

from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from firmware.build import build_firmware
from glove import protocol as p
from glove.device import Fault, Mode
from glove.params import default_params
from policy.safety import estimate_peak_gain

VECTORS = Path(__file__).resolve().parents[1] / "firmware" / "test_vectors.txt"


def _vectors(kind: str) -> list[tuple[str, str, str, str]]:
    out = []
    for line in VECTORS.read_text(encoding="utf-8").splitlines():
        if line.startswith(kind + " "):
            _, receiver, name, hexdata, rest = line.split(" ", 4)
            out.append((receiver, name, hexdata, rest))
    return out


def _counts(stats: p.LinkStats) -> str:
    return (f"rx={stats.rx_frames} crc={stats.drop_crc} malformed={stats.drop_malformed} "
            f"oversized={stats.drop_oversized} replayed={stats.drop_replayed}")


@pytest.fixture(scope="module")
def tool() -> Path:
    return build_firmware() / "exo_proto_tool"


def test_spec_enums_match_glove_device():
    assert {f.name: int(f) for f in Fault if f.name != "NONE"} == p.FAULT_BITS
    assert {m.name: int(m) for m in Mode} == p.MODE_VALUES
    assert p.SPEC.n_actuators == 6


def test_typed_enum_declarations_name_the_spec_members():
    """glove/protocol_types.py (what the type checker reads) names exactly the spec's members."""
    import ast
    import inspect

    from glove import protocol_types

    tree = ast.parse(inspect.getsource(protocol_types))
    declared = {node.name: [a.target.id for a in node.body if isinstance(a, ast.AnnAssign)
                            and isinstance(a.target, ast.Name)]
                for node in ast.walk(tree) if isinstance(node, ast.ClassDef)
                and node.name in ("MsgType", "State", "AckStatus", "CalKind", "SimKind")}
    expected = {"MsgType": [m.name for m in p.SPEC.messages],
                **{k: list(p.SPEC.enums[k]) for k in ("State", "AckStatus", "CalKind", "SimKind")}}
    assert declared == expected
    for name, members in expected.items():
        assert [m.name for m in getattr(p, name)] == members


@pytest.mark.parametrize("vec", _vectors("frame"), ids=lambda v: v[1])
def test_python_decodes_each_frame_vector_and_reencodes_its_bytes(vec):
    receiver, _, hexdata, text = vec
    got = p.Receiver(receiver).feed(bytes.fromhex(hexdata))
    assert len(got) == 1
    seq, msg = got[0]
    assert p.to_text(seq, msg) == text
    assert p.encode_frame(msg, seq).hex() == hexdata
    seq2, msg2 = p.from_text(text)
    assert p.encode_frame(msg2, seq2).hex() == hexdata


@pytest.mark.parametrize("vec", _vectors("stream"), ids=lambda v: v[1])
def test_python_stream_vectors_drop_and_count(vec):
    receiver, _, hexdata, expect = vec
    rx = p.Receiver(receiver)
    rx.feed(bytes.fromhex(hexdata))
    assert _counts(rx.stats) == expect


def test_cpp_and_python_agree_on_every_vector(tool):
    for receiver, name, hexdata, rest in _vectors("frame") + _vectors("stream"):
        out = subprocess.run([str(tool), "decode", receiver, hexdata], capture_output=True,
                             text=True, check=True).stdout.splitlines()
        rx = p.Receiver(receiver)
        py = [p.to_text(s, m) for s, m in rx.feed(bytes.fromhex(hexdata))]
        assert out[:-1] == py, name
        assert out[-1] == _counts(rx.stats), name
        if rest.startswith("seq="):
            assert out[0] == rest, name


def test_crc_and_cobs_reference_values():
    assert p.crc16(b"123456789") == 0x29B1
    assert p.cobs_encode(b"\x11\x22\x00\x33") == b"\x03\x11\x22\x02\x33"
    assert p.cobs_decode(b"\x03\x11\x22\x02\x33") == b"\x11\x22\x00\x33"


def test_encode_errors_name_the_field():
    with pytest.raises(p.ProtocolError, match=r"COMMAND.setpoint\[2\]: expected a finite"):
        p.encode_frame(p.CommandMsg(mode=(0,) * 6, setpoint=(0, 0, math.nan, 0, 0, 0)), 1)
    with pytest.raises(p.ProtocolError, match=r"COMMAND.mode: expected 6 values"):
        p.encode_frame(p.CommandMsg(mode=(0,) * 5, setpoint=(0.0,) * 6), 1)
    with pytest.raises(p.ProtocolError, match=r"SET_TELEMETRY.rate_hz: expected 0..65535"):
        p.encode_frame(p.SetTelemetry(rate_hz=70000), 1)


finite_f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
commands = st.builds(
    lambda m, s: p.CommandMsg(mode=tuple(m), setpoint=tuple(s)),
    st.lists(st.integers(0, 3), min_size=6, max_size=6),
    st.lists(finite_f32, min_size=6, max_size=6))


@settings(max_examples=200, deadline=None)
@given(msgs=st.lists(commands, min_size=1, max_size=8), seq0=st.integers(0, 0xFFFF),
       noise=st.binary(max_size=64))
def test_decoder_round_trips_any_command_stream_after_noise(msgs, seq0, noise):
    wire = noise + b"\0" + b"".join(p.encode_frame(m, (seq0 + i) & 0xFFFF)
                                   for i, m in enumerate(msgs))
    rx = p.Receiver("device")
    got = rx.feed(wire)
    assert [m for _, m in got][-len(msgs):] == msgs


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=600), cut=st.integers(0, 600))
def test_decoder_never_raises_and_accounts_for_every_block(data, cut):
    rx = p.Receiver("device")
    got = rx.feed(data[:cut]) + rx.feed(data[cut:])
    parts = data.split(b"\0")
    blocks = parts[:-1]  # every delimiter ends one frame, an empty one included
    trailing_oversized = len(parts[-1]) > p.MAX_ENCODED_BYTES
    assert len(got) + rx.stats.dropped() == len(blocks) + trailing_oversized
    assert len(got) == rx.stats.rx_frames


@settings(max_examples=100, deadline=None)
@given(msg=commands, seq=st.integers(0, 0xFFFF), pos=st.integers(0, 200), bit=st.integers(0, 7))
def test_a_flipped_bit_is_never_accepted_as_a_different_command(msg, seq, pos, bit):
    wire = bytearray(p.encode_frame(msg, seq))
    i = pos % (len(wire) - 1)
    wire[i] ^= 1 << bit
    got = p.Receiver("device").feed(bytes(wire) + b"\0")
    assert all(m == msg for _, m in got)


def _stream_pieces():
    frame = st.builds(lambda m, seq: p.encode_frame(m, seq), commands, st.integers(0, 40))
    mutated = st.builds(lambda f, i, b: f[:i % len(f)] + bytes([b]) + f[i % len(f) + 1:],
                        frame, st.integers(0, 200), st.integers(0, 255))
    return st.lists(st.one_of(frame, mutated, st.binary(max_size=40),
                              st.just(b"\x05" * 200 + b"\0")), max_size=12)


@settings(max_examples=60, deadline=None)
@given(pieces=_stream_pieces())
def test_cpp_and_python_receivers_agree_on_random_streams(tool, pieces):
    data = b"".join(pieces)
    out = subprocess.run([str(tool), "decode", "device", data.hex() or "00"],
                         capture_output=True, text=True, check=True).stdout.splitlines()
    rx = p.Receiver("device")
    py = [p.to_text(s, m) for s, m in rx.feed(data or b"\0")]
    assert out[:-1] == py
    assert out[-1] == _counts(rx.stats)


def test_butterworth_matches_scipy(tool):
    s = default_params().sensors
    order, fc, fs = s.current_filter_order, s.current_filter_cutoff_hz, s.current_loop_hz
    out = subprocess.run([str(tool), "butter", str(order), str(fc), str(fs), "400"],
                         capture_output=True, text=True, check=True).stdout.splitlines()
    sos_cpp = np.array([[float(x) for x in line.split()[1:]] for line in out if
                        line.startswith("sos")])
    impulse_cpp = np.array([float(x) for x in out if not x.startswith("sos")])
    sos_ref = signal.butter(order, fc, btype="low", fs=fs, output="sos")
    impulse_ref = signal.sosfilt(sos_ref, np.r_[1.0, np.zeros(399)])
    np.testing.assert_allclose(impulse_cpp, impulse_ref, rtol=0, atol=1e-12)
    # Same transfer function: compare the expanded polynomials.
    b_cpp, a_cpp = (np.trim_zeros(x, "b") for x in signal.sos2tf(sos_cpp))
    b_ref, a_ref = signal.butter(order, fc, btype="low", fs=fs)
    np.testing.assert_allclose(a_cpp, a_ref, atol=1e-12)
    np.testing.assert_allclose(b_cpp, b_ref, atol=1e-12)
    # The runner's over-force margin rests on this filter's ringing (policy.safety).
    ring = float(impulse_cpp[impulse_cpp > 0].sum())
    assert ring == pytest.approx(estimate_peak_gain(default_params()), abs=1e-6)
    assert ring > 1.1     # the 5th order rings well above a step's 1.128 x
