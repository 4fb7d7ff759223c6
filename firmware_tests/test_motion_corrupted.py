"""The motion queue refuses a corrupted struct before it uses it (docs/proof.md, "The motion
queue"): a segment, planned stop or clock offset outside the range the queue makes, and the
step returns TPM_E_RANGE with the struct unchanged; the submit and the STOP never compute from
one (the step's outputs are zeroed). Segments the submit accepted, at the ends of its range,
still run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tpmgen import protocol as pr
from tpmgen.model.formulas import reach_bound_m, stop_ramp_sigma_bounds

START = (0.0, 0.0, -0.60)
TARGET = (0.05, -0.02, -0.61)


def step_status(fw, motion) -> str:
    status, outputs = fw.call("tpm_motion_step", motion.struct)
    name = fw.status_names[status]
    if name == "TPM_E_RANGE":   # a refusal: every real output zeroed
        assert not np.any(outputs[0]) and not np.any(outputs[1])
    return name


def queued(fw, moves=((TARGET, 0.4), (START, 0.4))):
    motion = fw.motion(START)
    for seq, (target, duration) in enumerate(moves):
        assert motion.submit(pr.encode_move(seq, target, duration, False)) == "TPM_OK"
    return motion


@pytest.mark.parametrize("field,value", [
    ("seg_duration_s", 0.0), ("seg_duration_s", 601.0), ("seg_duration_s", math.nan),
    ("seg_start_m", "reach"), ("seg_delta_m", "two reach"), ("segment_offset_s", -1.0),
    ("segment_offset_s", 601.0)])
def test_a_corrupted_segment_is_refused_and_nothing_moves(fw, rig, field, value):
    motion = queued(fw)
    motion.step()
    s = motion.struct
    R = reach_bound_m(rig)
    if field == "seg_start_m":
        s.seg_start_m[s.head][1] = 1.01 * R
    elif field == "seg_delta_m":
        s.seg_delta_m[s.head][2] = -2.02 * R
    elif field == "seg_duration_s":
        s.seg_duration_s[s.head] = value
    else:
        setattr(s, field, value)
    before = motion.snapshot()
    assert step_status(fw, motion) == "TPM_E_RANGE"
    assert motion.snapshot() == before


def test_a_corrupted_segment_behind_the_head_does_not_leave_and_is_refused(fw, rig):
    motion = queued(fw)
    s = motion.struct
    s.seg_duration_s[(s.head + 1) % motion.capacity] = -0.4
    for _ in range(int(round(0.4 / rig.control_period_s)) + 2):
        if motion.completed == 1:
            break
        assert step_status(fw, motion) == "TPM_OK"
    # The first segment has run out and left; the corrupted one, now the head, did not leave
    # with it (the old queue subtracted its duration and dropped it), and the step refuses it.
    assert motion.count == 1 and motion.completed == 1
    before = motion.snapshot()
    assert step_status(fw, motion) == "TPM_E_RANGE"
    assert motion.snapshot() == before


def test_a_corrupted_planned_stop_is_refused(fw, rig):
    motion = queued(fw)
    for _ in range(20):
        motion.step()
    assert motion.submit(pr.encode_stop(2)) == "TPM_OK"
    assert motion.ramp_active == 1
    bounds = stop_ramp_sigma_bounds(rig)
    for k, b in enumerate(bounds):
        assert abs(motion.ramp_sigma[k]) <= b / 16.0 * 1.01 + 1e-9   # a real stop starts well inside
    s = motion.struct
    for corrupt in (lambda: s.ramp_sigma.__setitem__(1, 1.5 * bounds[1]),
                    lambda: setattr(s, "ramp_duration_s", 0.0),
                    lambda: setattr(s, "ramp_duration_s", 1025 * rig.control_period_s),
                    lambda: s.ramp_start_m.__setitem__(0, -1.5 * reach_bound_m(rig))):
        saved = motion.snapshot()
        corrupt()
        before = motion.snapshot()
        assert step_status(fw, motion) == "TPM_E_RANGE"
        assert motion.snapshot() == before
        ctypes_restore(motion, saved)
        assert step_status(fw, motion) == "TPM_OK"


def ctypes_restore(motion, data: bytes) -> None:
    import ctypes

    ctypes.memmove(ctypes.addressof(motion.struct), data, len(data))


def test_stop_and_submit_on_a_corrupted_struct(fw, rig):
    motion = queued(fw)
    for _ in range(10):
        motion.step()
    s = motion.struct
    hold = np.array(motion.hold_m)
    s.seg_delta_m[s.head][0] = math.inf
    assert motion.submit(pr.encode_stop(2)) == "TPM_OK"
    # A STOP on a corrupted segment halts where the last segment ended, without a ramp.
    assert motion.count == 0 and motion.ramp_active == 0
    assert np.array_equal(motion.tail_m, hold) and np.array_equal(motion.hold_m, hold)
    cart, ref, _ = motion.step()
    assert np.array_equal(cart[0], hold) and not np.any(cart[1:])
    # A tail beyond the reach (only a corrupted struct has one): a move from it is unreachable.
    s.tail_m[2] = -1.01 * reach_bound_m(rig)
    assert motion.submit(pr.encode_move(3, START, 0.4, False)) == "TPM_E_UNREACHABLE"


def test_segments_at_the_ends_of_the_accepted_range_still_run(fw, rig):
    T = rig.control_period_s
    motion = fw.motion(START)
    # One period (a micrometre: within the rate limits) and the longest duration.
    assert motion.submit(pr.encode_move(0, (START[0] + 1e-6, START[1], START[2]), T, False)) == "TPM_OK"
    assert motion.submit(pr.encode_move(1, TARGET, pr.MAX_DURATION_S, False)) == "TPM_OK"
    for _ in range(5):
        assert step_status(fw, motion) == "TPM_OK"
    assert motion.completed == 1
    assert motion.submit(pr.encode_stop(2)) == "TPM_OK" and motion.ramp_active == 1
    while motion.ramp_active:
        assert step_status(fw, motion) == "TPM_OK"


def test_the_link_model_refuses_a_stop_beyond_the_sigma_bounds(rig):
    model = pr.LinkModel(START, rig.control_period_s, rig=rig, reachable=lambda p: True)
    bounds = stop_ramp_sigma_bounds(rig)
    for k in range(3):
        sigma = [0.5, 0.0, 0.0]
        sigma[k] = np.nextafter(bounds[k], math.inf)
        assert model.plan_stop(START, np.subtract(TARGET, START), sigma) == (0.0, None)
