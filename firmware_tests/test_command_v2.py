"""Protocol version 2 in C (tpm_motion_submit) against tpmgen.protocol: the epoch, STOP, FLUSH,
the on-target reference limits and the version byte (docs/protocol.md)."""

from __future__ import annotations

import ctypes
import zlib

import numpy as np
import pytest

from tpmgen import protocol as pr
from tpmgen.symbolic.supervisor import limits
from tpmgen.trajectory import Path, Segment

START = (0.0, 0.0, -0.60)
EPOCH = 0x1234ABCD


def state_without_counters(motion) -> bytes:
    copy = type(motion.struct).from_buffer_copy(motion.struct)
    copy.rejected = 0
    copy.last_status = 0
    return ctypes.string_at(ctypes.addressof(copy), ctypes.sizeof(copy))


def test_a_replay_across_a_reset_is_refused_with_its_own_status(fw):
    before_reset = fw.motion(START, epoch=EPOCH)
    msgs = [pr.encode_move(i, (0.01 * (i + 1), 0.0, -0.60), 0.5, False, epoch=EPOCH) for i in range(3)]
    msgs.append(pr.encode_stop(3, epoch=EPOCH))
    assert [before_reset.submit(m) for m in msgs] == ["TPM_OK"] * 4
    after_reset = fw.motion(START, epoch=EPOCH + 1)
    untouched = state_without_counters(after_reset)
    assert [after_reset.submit(m) for m in msgs] == ["TPM_E_EPOCH"] * 4
    assert state_without_counters(after_reset) == untouched and after_reset.rejected == 4
    # The new session's own messages go through from sequence 0.
    assert after_reset.submit(pr.encode_move(0, (0.01, 0.0, -0.60), 0.5, False, epoch=EPOCH + 1)) == "TPM_OK"


def test_a_version_1_message_is_refused_with_its_own_status(fw):
    motion = fw.motion(START, epoch=0)
    v2 = pr.encode_move(0, (0.01, 0.0, -0.60), 0.5, False)
    # The version 1 layout: no epoch field, 31 bytes.
    body = b"TP" + bytes([1, 1]) + (17).to_bytes(2, "little") + v2[10:31]
    v1 = body + zlib.crc32(body).to_bytes(4, "little")
    assert len(v1) == 31
    assert motion.submit(v1) == "TPM_E_VERSION"
    assert motion.count == 0 and motion.next_seq == 0
    assert fw.decode_command(v1) == ("TPM_E_VERSION", None)
    assert motion.submit(v2) == "TPM_OK"


def test_c_decodes_stop_and_flush(fw):
    for encode, kind in ((pr.encode_stop, pr.TYPE_STOP), (pr.encode_flush, pr.TYPE_FLUSH)):
        status, cmd = fw.decode_command(encode(2**32 - 1, epoch=EPOCH))
        assert status == "TPM_OK"
        assert (cmd["kind"], cmd["seq"], cmd["epoch"]) == (kind, 2**32 - 1, EPOCH)
        msg = bytearray(encode(0, epoch=EPOCH))
        for i in range(len(msg)):                       # every single-byte corruption
            bad = bytearray(msg)
            bad[i] ^= 0x41
            want = "TPM_E_VERSION" if i == 2 else "TPM_E_MESSAGE"
            assert fw.decode_command(bytes(bad))[0] == want, i
        assert fw.decode_command(bytes(msg[:-1]))[0] == "TPM_E_MESSAGE"
        assert fw.decode_command(bytes(msg) + b"\0")[0] == "TPM_E_MESSAGE"


def test_flush_keeps_the_executing_segment_and_stop_comes_to_rest(fw, rig):
    targets = [(0.02, 0.0, -0.60), (0.02, 0.02, -0.60), (0.0, 0.02, -0.60)]
    motion = fw.motion(START, epoch=EPOCH)
    for i, t in enumerate(targets):
        assert motion.submit(pr.encode_move(i, t, 0.5, True, epoch=EPOCH)) == "TPM_OK"
    for _ in range(20):
        motion.step()
    assert motion.submit(pr.encode_flush(3, epoch=EPOCH)) == "TPM_OK"
    assert motion.count == 1 and np.allclose(motion.tail_m, targets[0])
    # The executing segment finishes as planned, then the platform holds at its end.
    path = Path(START, (Segment(targets[0], 0.5),))
    n_left = int(round(0.5 / rig.control_period_s)) - 20
    for k in range(n_left + 5):
        cart, _, _ = motion.step()
        if k < n_left - 1:
            want = path.cartesian((20 + k) * rig.control_period_s)[0]
            assert np.allclose(cart[0], want, atol=1e-12 if fw.precision == "double" else 2e-6)
    assert motion.count == 0 and np.allclose(cart[0], targets[0]) and not np.any(cart[1:])

    # STOP in the middle of a segment: a planned stop (firmware_tests/test_stop_ramp.py), the
    # queue empties, and the platform comes to rest where the stop ends.
    motion = fw.motion(START, epoch=EPOCH)
    for i, t in enumerate(targets):
        assert motion.submit(pr.encode_move(i, t, 0.5, True, epoch=EPOCH)) == "TPM_OK"
    for _ in range(37):
        motion.step()
    assert motion.submit(pr.encode_stop(3, epoch=EPOCH)) == "TPM_OK"
    assert motion.count == 0 and motion.next_seq == 4 and motion.ramp_active == 1
    halt = motion.tail_m
    for _ in range(int(round(motion.ramp_duration_s / rig.control_period_s)) + 3):
        cart, ref, grip = motion.step()
        assert grip == 1                    # the gripper keeps its state
    assert motion.ramp_active == 0 and np.array_equal(motion.hold_m, halt)
    assert np.array_equal(cart[0], halt) and not np.any(cart[1:]) and not np.any(ref[:, 1:])
    # A STOP of a resting link changes nothing but the sequence number.
    rest = state_without_counters(motion)
    assert motion.submit(pr.encode_stop(4, epoch=EPOCH)) == "TPM_OK"
    assert motion.next_seq == 5 and motion.count == 0 and np.array_equal(motion.hold_m, halt)
    assert len(rest) == len(state_without_counters(motion))


def test_the_limit_check_switches_where_the_dense_joint_rates_cross_the_supervisor_limits(fw, rig):
    """Independent of the firmware's 65 samples: the joint rates of Path on 2001 samples."""
    lim = {x.name: float(x.value) for x in limits(rig)}
    scale = np.array([lim["REF_V_MAX"], lim["REF_A_MAX"], lim["REF_J_MAX"]])
    target = (0.10, -0.05, -0.63)
    seen = set()
    for duration in np.geomspace(0.02, 1.0, 25):
        path = Path(START, (Segment(target, float(duration)),))
        refs = path.joint_references(rig, np.linspace(0.0, float(duration), 2001))
        ratio = float(np.max(np.abs(refs[..., 1:]) / scale))
        motion = fw.motion(START, epoch=EPOCH)
        before = state_without_counters(motion)
        status = motion.submit(pr.encode_move(0, target, float(duration), False, epoch=EPOCH))
        if ratio > 1.02:
            assert status == "TPM_E_LIMIT", (duration, ratio)
            assert state_without_counters(motion) == before
        elif ratio < 0.98:
            assert status == "TPM_OK", (duration, ratio)
        seen.add(status)
    assert seen >= {"TPM_OK", "TPM_E_LIMIT"}


@pytest.mark.parametrize("kind", ["stop", "flush"])
def test_stop_and_flush_obey_epoch_and_sequence(fw, kind):
    encode = pr.encode_stop if kind == "stop" else pr.encode_flush
    motion = fw.motion(START, epoch=EPOCH)
    assert motion.submit(pr.encode_move(0, (0.01, 0.0, -0.60), 0.5, False, epoch=EPOCH)) == "TPM_OK"
    before = state_without_counters(motion)
    assert motion.submit(encode(1, epoch=EPOCH ^ 1)) == "TPM_E_EPOCH"
    assert motion.submit(encode(0, epoch=EPOCH)) == "TPM_E_SEQUENCE"     # a replay within the session
    assert motion.submit(encode(2, epoch=EPOCH)) == "TPM_E_SEQUENCE"
    assert state_without_counters(motion) == before and motion.count == 1
    assert motion.submit(encode(1, epoch=EPOCH)) == "TPM_OK"
