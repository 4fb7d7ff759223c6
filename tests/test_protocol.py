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
    msg = pr.encode_move(seq, target, duration, grip, epoch=seq ^ 0x5A5A5A5A)
    assert len(msg) == pr.MOVE_BYTES == 35
    cmd = pr.decode(msg)
    assert cmd.seq == seq and cmd.gripper == grip and cmd.epoch == seq ^ 0x5A5A5A5A
    assert np.allclose(cmd.target_m, target, atol=0.5e-6 + 1e-12, rtol=0)
    assert abs(cmd.duration_s - duration) <= 0.5e-6 + 1e-12
    assert cmd.encode() == msg


def test_layout_is_as_documented():
    msg = pr.encode_move(7, (0.001, -0.002, -0.6), 1.5, True, epoch=0xA1B2C3D4)
    assert msg[:2] == b"TP" and msg[2] == 2 and msg[3] == 1
    assert int.from_bytes(msg[4:6], "little") == 17 and int.from_bytes(msg[6:10], "little") == 0xA1B2C3D4
    assert int.from_bytes(msg[10:14], "little") == 7
    assert int.from_bytes(msg[14:18], "little", signed=True) == 1000
    assert int.from_bytes(msg[18:22], "little", signed=True) == -2000
    assert int.from_bytes(msg[22:26], "little", signed=True) == -600000
    assert int.from_bytes(msg[26:30], "little") == 1_500_000 and msg[30] == 1
    assert int.from_bytes(msg[31:35], "little") == zlib.crc32(msg[:31])


@pytest.mark.parametrize("encode, kind", [(pr.encode_stop, pr.TYPE_STOP), (pr.encode_flush, pr.TYPE_FLUSH)])
def test_stop_and_flush_layout_and_round_trip(encode, kind):
    msg = encode(9, epoch=3)
    assert len(msg) == pr.CONTROL_BYTES == 18
    assert msg[:4] == bytes([0x54, 0x50, 2, kind]) and msg[4:6] == b"\0\0"
    assert int.from_bytes(msg[6:10], "little") == 3 and int.from_bytes(msg[10:14], "little") == 9
    assert int.from_bytes(msg[14:18], "little") == zlib.crc32(msg[:14])
    assert pr.decode(msg) == pr.ControlCommand(kind, 9, 3) and pr.decode(msg).encode() == msg
    with pytest.raises(pr.ProtocolError, match="length"):
        bad = bytearray(msg[:4]) + b"\x11\0" + msg[6:14] + bytes(17)
        pr.decode(bytes(bad + zlib.crc32(bytes(bad)).to_bytes(4, "little")))


def test_a_version_1_message_is_a_version_error():
    v1 = bytearray(pr.encode_move(0, (0, 0, -0.6), 1.0, False))
    v1[2] = 1
    with pytest.raises(pr.VersionError, match="version: got 1"):
        pr.decode(bytes(v1))


@given(data=st.data())
@settings(max_examples=300, deadline=None)
def test_every_single_corruption_is_detected(data):
    msg = bytearray(pr.encode_move(data.draw(st.integers(0, 100)), (0.01, 0.02, -0.6), 1.0, False))
    i = data.draw(st.integers(0, len(msg) - 1))
    msg[i] ^= data.draw(st.integers(1, 255))
    with pytest.raises(pr.ProtocolError):
        pr.decode(bytes(msg))


@pytest.mark.parametrize("cut", [0, 5, 10, 20, 34])
def test_truncated_and_padded_messages_are_named(cut):
    msg = pr.encode_move(0, (0, 0, -0.6), 1.0, False)
    with pytest.raises(pr.ProtocolError, match="truncated"):
        pr.decode(msg[:cut])
    with pytest.raises(pr.ProtocolError, match="after the CRC"):
        pr.decode(msg + b"\0" * (cut + 1))


def test_field_errors_name_the_field():
    good = bytearray(pr.encode_move(0, (0, 0, -0.6), 1.0, False))
    for offset, value, field in [(0, 0x58, "magic"), (2, 9, "version"), (3, 4, "type"), (4, 3, "length"),
                                 (30, 5, "gripper")]:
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


def test_link_model_epoch_version_limits_stop_and_flush():
    link = pr.LinkModel((0, 0, -0.6), 0.005, reachable=lambda p: p[2] > -0.7, epoch=41)
    assert link.submit(pr.encode_move(0, (0.05, 0, -0.6), 1.0, False)) == pr.E_EPOCH        # epoch 0
    v1 = bytearray(pr.encode_move(0, (0.05, 0, -0.6), 1.0, False, epoch=41))
    v1[2] = 1
    assert link.submit(bytes(v1)) == pr.E_VERSION
    assert link.submit(pr.encode_move(0, (0.05, 0, -0.6), 0.02, False, epoch=41)) == pr.E_LIMIT
    for i in range(3):
        assert link.submit(pr.encode_move(i, (0.01 * (i + 1), 0, -0.6), 1.0, False, epoch=41)) == pr.OK
    assert link.submit(pr.encode_flush(3, epoch=41)) == pr.OK
    assert len(link.queue) == 1 and np.allclose(link.tail, (0.01, 0, -0.6))
    with pytest.raises(ValueError, match="stop_at_m"):
        link.submit(pr.encode_stop(4, epoch=41))
    assert link.submit(pr.encode_stop(4, epoch=41), stop_at_m=(0.004, 0, -0.6)) == pr.OK
    assert link.queue == [] and link.next_seq == 5 and np.allclose(link.tail, (0.004, 0, -0.6))
    assert link.submit(pr.encode_stop(4, epoch=41)) == pr.E_SEQUENCE                     # a replayed STOP

