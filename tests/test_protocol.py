"""tpmgen.protocol: the command message format on the host (the C side: firmware_tests/test_command.py)."""

from __future__ import annotations

import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tpmgen import protocol as pr
from tpmgen.errors import InputError

targets = st.tuples(*[st.floats(-2000.0, 2000.0, allow_nan=False)] * 3)


@given(seq=st.integers(0, 2**32 - 1), target=targets, duration=st.floats(0.0, 4000.0), grip=st.booleans())
@settings(max_examples=300, deadline=None)
def test_round_trip_to_the_quantum(seq, target, duration, grip):
    msg = pr.encode_move(seq, target, duration, grip)
    assert len(msg) == pr.MOVE_BYTES == 31
    cmd = pr.decode(msg)
    assert cmd.seq == seq and cmd.gripper == grip
    assert np.allclose(cmd.target_m, target, atol=0.5e-6 + 1e-12, rtol=0)
    assert abs(cmd.duration_s - duration) <= 0.5e-6 + 1e-12
    assert cmd.encode() == msg


def test_layout_is_as_documented():
    msg = pr.encode_move(7, (0.001, -0.002, -0.6), 1.5, True)
    assert msg[:2] == b"TP" and msg[2] == 1 and msg[3] == 1
    assert int.from_bytes(msg[4:6], "little") == 17 and int.from_bytes(msg[6:10], "little") == 7
    assert int.from_bytes(msg[10:14], "little", signed=True) == 1000
    assert int.from_bytes(msg[14:18], "little", signed=True) == -2000
    assert int.from_bytes(msg[18:22], "little", signed=True) == -600000
    assert int.from_bytes(msg[22:26], "little") == 1_500_000 and msg[26] == 1
    assert int.from_bytes(msg[27:31], "little") == zlib.crc32(msg[:27])


@given(data=st.data())
@settings(max_examples=300, deadline=None)
def test_every_single_corruption_is_detected(data):
    msg = bytearray(pr.encode_move(data.draw(st.integers(0, 100)), (0.01, 0.02, -0.6), 1.0, False))
    i = data.draw(st.integers(0, len(msg) - 1))
    msg[i] ^= data.draw(st.integers(1, 255))
    with pytest.raises(pr.ProtocolError):
        pr.decode(bytes(msg))


@pytest.mark.parametrize("cut", [0, 5, 10, 20, 30])
def test_truncated_and_padded_messages_are_named(cut):
    msg = pr.encode_move(0, (0, 0, -0.6), 1.0, False)
    with pytest.raises(pr.ProtocolError, match="truncated"):
        pr.decode(msg[:cut])
    with pytest.raises(pr.ProtocolError, match="after the CRC"):
        pr.decode(msg + b"\0" * (cut + 1))


def test_field_errors_name_the_field():
    good = bytearray(pr.encode_move(0, (0, 0, -0.6), 1.0, False))
    for offset, value, field in [(0, 0x58, "magic"), (2, 9, "version"), (3, 4, "type"), (4, 3, "length"),
                                 (26, 5, "gripper")]:
        bad = bytearray(good)
        bad[offset] = value
        bad[-4:] = zlib.crc32(bytes(bad[:-4])).to_bytes(4, "little")
        with pytest.raises(pr.ProtocolError, match=field):
            pr.decode(bytes(bad))


@pytest.mark.parametrize("kwargs, field", [
    ({"seq": -1}, "seq"), ({"seq": 2**32}, "seq"), ({"seq": 1.5}, "seq"),
    ({"target_m": (0, 0)}, "target_m"), ({"target_m": (0, float("nan"), 0)}, "target_m"),
    ({"target_m": (3000.0, 0, 0)}, "target_m"), ({"duration_s": -1.0}, "duration_s"),
    ({"duration_s": float("inf")}, "duration_s"), ({"duration_s": 5000.0}, "duration_s"),
    ({"gripper": 2}, "gripper")])
def test_unencodable_values_raise_input_errors(kwargs, field):
    args = {"seq": 0, "target_m": (0, 0, -0.6), "duration_s": 1.0, "gripper": False, **kwargs}
    with pytest.raises(InputError, match=field):
        pr.encode_move(**args)


def test_link_model_statuses():
    link = pr.LinkModel((0, 0, -0.6), 0.005, reachable=lambda p: p[2] > -0.7)
    assert link.submit(b"junk") == pr.E_MESSAGE
    assert link.submit(pr.encode_move(1, (0, 0, -0.6), 1.0, False)) == pr.E_SEQUENCE
    assert link.submit(pr.encode_move(0, (0, 0, -0.6), 0.001, False)) == pr.E_RANGE
    assert link.submit(pr.encode_move(0, (0, 0, -0.8), 1.0, False)) == pr.E_UNREACHABLE
    for i in range(pr.QUEUE_CAPACITY):
        assert link.submit(pr.encode_move(i, (0, 0, -0.6), 1.0, False)) == pr.OK
    assert link.submit(pr.encode_move(pr.QUEUE_CAPACITY, (0, 0, -0.6), 1.0, False)) == pr.E_CAPACITY
    link.pop()
    assert link.submit(pr.encode_move(pr.QUEUE_CAPACITY, (0, 0, -0.6), 1.0, False)) == pr.OK
