"""The command link in C (tpm_command_decode, tpm_motion_submit) against tpmgen.protocol.

Valid messages decode to what Python encoded; corrupted, truncated, padded, reordered and
unreachable messages are rejected with the right status and never change the queue; a short
libFuzzer run under ASan/UBSan (clang-14) finds no crash or undefined behaviour.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from tpmgen import protocol as pr
from tpmgen.reference.kinematics import kinematics

REPO = Path(__file__).resolve().parents[1]
START = (0.0, 0.0, -0.60)
HS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

# Reachable targets well inside the workspace around START (straight lines stay inside too).
inside = st.tuples(st.floats(-0.12, 0.12), st.floats(-0.12, 0.12), st.floats(-0.64, -0.56))
durations = st.floats(0.01, 60.0)


def state_without_counters(motion) -> bytes:
    """The struct's bytes with the reject counter and last status masked: what a reject may not change."""
    copy = type(motion.struct).from_buffer_copy(motion.struct)
    copy.rejected = 0
    copy.last_status = 0
    return ctypes.string_at(ctypes.addressof(copy), ctypes.sizeof(copy))


@given(seq=st.integers(0, 2**32 - 1), target=inside, duration=durations, grip=st.booleans())
@example(seq=0, target=(0.0, 0.0, -0.6), duration=16.890625, grip=False)   # float: 1.13e-7 off
@HS
def test_c_decodes_what_python_encodes(fw, seq, target, duration, grip):
    msg = pr.encode_move(seq, target, duration, grip)
    status, cmd = fw.decode_command(msg)
    assert status == "TPM_OK"
    ref = pr.decode(msg)
    assert cmd["seq"] == ref.seq and cmd["kind"] == pr.TYPE_MOVE and cmd["gripper"] == int(ref.gripper)
    # Float: (float)n * 1e-6F rounds three times (n above 2^24, the constant, the product),
    # each by at most 2^-24 relative: 2 float epsilons bound it (1e-7 was below one ulp).
    tol = 1e-15 if fw.precision == "double" else 2.0 * float(np.finfo(np.float32).eps)
    assert np.allclose(cmd["target_m"], ref.target_m, rtol=tol, atol=tol)
    assert cmd["duration_s"] == pytest.approx(ref.duration_s, rel=tol)


@given(target=inside, duration=durations, data=st.data())
@HS
def test_any_corruption_is_rejected_and_changes_nothing(fw, target, duration, data):
    msg = bytearray(pr.encode_move(0, target, duration, True))
    kind = data.draw(st.sampled_from(["flip", "truncate", "extend", "bytes"]))
    if kind == "flip":
        i = data.draw(st.integers(0, len(msg) - 1))
        msg[i] ^= data.draw(st.integers(1, 255))
    elif kind == "truncate":
        msg = msg[:data.draw(st.integers(0, len(msg) - 1))]
    elif kind == "extend":
        msg += data.draw(st.binary(min_size=1, max_size=300))
    else:
        msg = bytearray(data.draw(st.binary(max_size=400)))
    motion = fw.motion(START)
    before = state_without_counters(motion)
    status = motion.submit(bytes(msg))
    python_error = None
    try:
        pr.decode(bytes(msg))
        python_ok = True
    except pr.ProtocolError as e:
        python_ok, python_error = False, e
    if status == "TPM_OK":
        # Only a message Python also accepts (e.g. random bytes that happen to be valid) is queued.
        assert python_ok
        return
    assert not python_ok or status in ("TPM_E_SEQUENCE", "TPM_E_RANGE", "TPM_E_UNREACHABLE", "TPM_E_LIMIT",
                                       "TPM_E_EPOCH")
    if not python_ok:
        assert status == ("TPM_E_VERSION" if isinstance(python_error, pr.VersionError) else "TPM_E_MESSAGE")
    assert state_without_counters(motion) == before
    assert motion.rejected == 1 and motion.count == 0


def test_each_header_field_is_checked(fw):
    good = bytearray(pr.encode_move(0, START, 1.0, False))
    motion = fw.motion(START)
    cases = {"magic": (0, 0x55, "TPM_E_MESSAGE"), "version 1": (2, 1, "TPM_E_VERSION"),
             "version 3": (2, 3, "TPM_E_VERSION"), "type 4": (3, 4, "TPM_E_MESSAGE"),
             "type STOP with a MOVE payload": (3, 2, "TPM_E_MESSAGE"), "length": (4, 16, "TPM_E_MESSAGE")}
    for name, (offset, value, status) in cases.items():
        bad = bytearray(good)
        bad[offset] = value
        # A correct CRC over the bad header: the field check itself must reject it.
        bad[-4:] = pr.CRC.pack(__import__("zlib").crc32(bytes(bad[:-4])))
        assert motion.submit(bytes(bad)) == status, name
    gripper = bytearray(good)
    gripper[30] = 2
    gripper[-4:] = pr.CRC.pack(__import__("zlib").crc32(bytes(gripper[:-4])))
    assert motion.submit(bytes(gripper)) == "TPM_E_MESSAGE"
    assert motion.count == 0 and motion.rejected == 7
    assert motion.submit(bytes(good)) == "TPM_OK"


def test_sequence_order_is_enforced(fw):
    motion = fw.motion(START)
    m = [pr.encode_move(i, (0.01 * i, 0.0, -0.60), 0.5, False) for i in range(4)]
    assert motion.submit(m[1]) == "TPM_E_SEQUENCE"          # gap
    assert motion.submit(m[0]) == "TPM_OK"
    before = state_without_counters(motion)
    assert motion.submit(m[0]) == "TPM_E_SEQUENCE"          # duplicate
    assert motion.submit(m[2]) == "TPM_E_SEQUENCE"          # reordered
    assert state_without_counters(motion) == before
    assert motion.submit(m[1]) == "TPM_OK"
    assert [s["seq"] for s in motion.queue()] == [0, 1]
    assert motion.next_seq == 2


def test_ranges_capacity_and_reach(fw, rig):
    motion = fw.motion(START)
    assert motion.submit(pr.encode_move(0, START, 0.004, False)) == "TPM_E_RANGE"   # under one period
    assert motion.submit(pr.encode_move(0, START, 600.001, False)) == "TPM_E_RANGE"
    assert motion.submit(pr.encode_move(0, (0.0, 0.0, -0.80), 1.0, False)) == "TPM_E_UNREACHABLE"
    # Both ends reachable, the straight line between them not: the firmware checks the line.
    kin = kinematics(rig)
    a, b = np.array([0.2, 0.0, -0.60]), np.array([-0.1, 0.17, -0.60])
    line = a + np.linspace(0, 1, 201)[:, None] * (b - a)
    assert kin.reachable(a) and kin.reachable(b)
    if not kin.reachable(line).all():
        m2 = fw.motion(a)
        assert m2.submit(pr.encode_move(0, b, 1.0, False)) == "TPM_E_UNREACHABLE"
    assert motion.count == 0 and motion.rejected == 3
    for i in range(motion.capacity):
        assert motion.submit(pr.encode_move(i, (0.001 * i, 0.0, -0.60), 1.0, False)) == "TPM_OK"
    before = state_without_counters(motion)
    assert motion.submit(pr.encode_move(motion.capacity, START, 1.0, False)) == "TPM_E_CAPACITY"
    assert state_without_counters(motion) == before
    for _ in range(int(1.0 / rig.control_period_s) + 1):      # one segment finishes: room again
        motion.step()
    assert motion.count == motion.capacity - 1
    assert motion.submit(pr.encode_move(motion.capacity, START, 1.0, False)) == "TPM_OK"


ops = st.lists(st.tuples(st.sampled_from(["valid", "skip", "repeat", "corrupt", "far", "step", "stop", "flush",
                                          "epoch", "v1"]), inside,
                         st.floats(0.01, 1.0)), min_size=1, max_size=40)


@given(program=ops)
@HS
def test_link_agrees_with_the_python_model(fw_double, rig, program):
    """Random sequences of good and bad messages and steps: the C link and LinkModel agree."""
    kin = kinematics(rig)
    motion = fw_double.motion(START, epoch=0xC0FFEE)
    model = pr.LinkModel(START, rig.control_period_s, reachable=lambda p: bool(kin.reachable(p)), rig=rig,
                         epoch=0xC0FFEE)
    seg_done = 0
    for op, target, duration in program:
        if op == "step":
            for _ in range(20):
                motion.step()
            while seg_done < motion.completed:
                model.pop()
                seg_done += 1
            continue
        seq = model.next_seq + {"skip": 1, "repeat": -1}.get(op, 0)
        seq %= 2**32
        if op == "far":
            target = (0.0, 0.0, -0.9)
        epoch = 0xC0FFEE + (op == "epoch")          # a message of the session before a reset
        if op in ("stop", "flush"):
            msg = bytearray((pr.encode_stop if op == "stop" else pr.encode_flush)(seq, epoch=epoch))
        else:
            msg = bytearray(pr.encode_move(seq, target, duration, op == "valid", epoch=epoch))
        if op == "corrupt":
            msg[-1] ^= 0xFF
        if op == "v1":
            msg[2] = 1
            msg[-4:] = pr.CRC.pack(__import__("zlib").crc32(bytes(msg[:-4])))
        before = state_without_counters(motion)
        got = motion.submit(bytes(msg))
        expected = model.submit(bytes(msg), stop_at_m=list(motion.struct.hold_m))
        assert got == expected, (op, target, duration)
        if got != "TPM_OK":
            assert state_without_counters(motion) == before
        assert [s["seq"] for s in motion.queue()] == [c.seq for c in model.queue]


HARNESS = r"""
#include <stdint.h>
#include <string.h>
#include "tpm.h"

static uint32_t crc32_of(const uint8_t *p, size_t n)
{
    uint32_t c = 0xFFFFFFFFu;
    size_t i;
    int b;
    for (i = 0; i < n; ++i) {
        c ^= p[i];
        for (b = 0; b < 8; ++b) c = (c & 1u) ? (c >> 1) ^ 0xEDB88320u : c >> 1;
    }
    return c ^ 0xFFFFFFFFu;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const tpm_real start[3] = {0.0, 0.0, -0.6};
    uint8_t msg[300];
    tpm_motion m, before;
    tpm_command cmd;
    tpm_real cart[4][3], ref[3][4];
    int32_t grip;
    size_t n;
    if (size < 1 || size > sizeof msg + 1) return 0;
    n = size - 1;
    memcpy(msg, data + 1, n);
    /* Odd first byte: fix the CRC, so that mutations also reach the field and range checks. */
    if ((data[0] & 1u) && n >= 4) {
        uint32_t c = crc32_of(msg, n - 4);
        msg[n - 4] = (uint8_t)c; msg[n - 3] = (uint8_t)(c >> 8);
        msg[n - 2] = (uint8_t)(c >> 16); msg[n - 1] = (uint8_t)(c >> 24);
    }
    (void)tpm_command_decode(msg, (uint32_t)n, &cmd);
    if (tpm_motion_init(&m, start, 0u) != TPM_OK) __builtin_trap();
    m.next_seq = (uint32_t)(data[0] >> 1);
    memcpy(&before, &m, sizeof m);
    if (tpm_motion_submit(&m, msg, (uint32_t)n) != TPM_OK) {
        before.rejected = m.rejected;
        before.last_status = m.last_status;
        if (memcmp(&before, &m, sizeof m) != 0) __builtin_trap();   /* a reject changed the state */
    } else {
        int k;
        for (k = 0; k < 40; ++k) (void)tpm_motion_step(&m, cart, ref, &grip);
    }
    return 0;
}
"""


@pytest.mark.skipif(shutil.which("clang-14") is None, reason="clang-14 (libFuzzer) not installed")
def test_libfuzzer_under_asan_and_ubsan(tmp_path):
    src = REPO / "generated_c" / "double"
    harness = tmp_path / "fuzz_command.c"
    harness.write_text(textwrap.dedent(HARNESS))
    exe = tmp_path / "fuzz_command"
    sources = sorted(str(p) for p in src.glob("*.c"))
    build = subprocess.run(["clang-14", "-g", "-O0", "-fsanitize=fuzzer,address,undefined",
                            "-fno-sanitize-recover=undefined", "-I", str(src), str(harness), *sources, "-lm",
                            "-o", str(exe)], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    for i, (t, d, g) in enumerate([(START, 1.0, 0), ((0.1, 0.05, -0.62), 0.3, 1), ((0.0, 0.0, -0.9), 2.0, 0),
                                   ((0.1, 0.0, -0.6), 0.02, 0)]):
        (corpus / f"seed{i}").write_bytes(bytes([0]) + pr.encode_move(0, t, d, g))
    for i, msg in enumerate([pr.encode_stop(0), pr.encode_flush(0), pr.encode_stop(0, epoch=5)]):
        (corpus / f"control{i}").write_bytes(bytes([0]) + msg)
    # One run hit libFuzzer's default RSS limit (2 GB) with 24 MB of live heap: ASan's quarantine
    # of freed memory is part of the RSS. A single large allocation is still caught (64 MB).
    run = subprocess.run([str(exe), str(corpus), "-max_total_time=8", "-max_len=320", "-seed=1",
                          "-rss_limit_mb=4096", "-malloc_limit_mb=64"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "Done" in run.stderr
