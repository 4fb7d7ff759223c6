"""The host-to-target command messages (docs/protocol.md), encoded and decoded on the host.

Version 2 has three message types. MOVE: "go in a straight line to this platform-centre point
in this many seconds (quintic time scaling), with the gripper open or closed meanwhile"; STOP:
"halt the reference where it is and drop the queue"; FLUSH: "drop the segments queued after the
executing one". All integers are little-endian:

    offset  size  field
    0       2     magic "TP"
    2       1     version (2)
    3       1     type (1: MOVE, 2: STOP, 3: FLUSH)
    4       2     payload length (17 for MOVE, 0 for STOP and FLUSH)
    6       4     epoch (u32; the firmware accepts only the one it was reset with)
    10      4     sequence number (u32; the firmware accepts exactly the next one)
    14      12    MOVE: target x, y, z (i32 each, micrometres)
    26      4     MOVE: duration (u32, microseconds)
    30      1     MOVE: gripper (0 open, 1 closed)
    31      4     CRC-32 (IEEE, as zlib.crc32) of all bytes before it (STOP, FLUSH: bytes 14-17)

The firmware (templates/tpm_command.c.j2) parses the same layout; ``LinkModel`` states what it
accepts, so that tests can compare the two message by message.
"""

from __future__ import annotations

import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np

from tpmgen.errors import InputError

MAGIC = b"TP"
VERSION = 2
TYPE_MOVE = 1
TYPE_STOP = 2
TYPE_FLUSH = 3
TYPE_NAMES = {TYPE_MOVE: "MOVE", TYPE_STOP: "STOP", TYPE_FLUSH: "FLUSH"}
HEADER = struct.Struct("<2sBBHII")
MOVE_PAYLOAD = struct.Struct("<iiiIB")
CRC = struct.Struct("<I")
MOVE_BYTES = HEADER.size + MOVE_PAYLOAD.size + CRC.size   # 35
CONTROL_BYTES = HEADER.size + CRC.size                    # 18: STOP, FLUSH
LIMIT_SAMPLES = 64               # intervals at whose ends the firmware checks a move's joint rates
MAX_MESSAGE_BYTES = 256          # the parser looks at no more
POSITION_QUANTUM_M = 1e-6
DURATION_QUANTUM_S = 1e-6
MAX_DURATION_S = 600.0
REACH_SAMPLES = 64               # points the firmware checks along each segment
QUEUE_CAPACITY = 16
RAMP_MAX_PERIODS = 1024          # the longest planned stop a STOP may take, in control periods

# Firmware status names (tpmgen.codegen.abi.STATUS_CODES) that a submit can return.
OK = "TPM_OK"
E_MESSAGE = "TPM_E_MESSAGE"
E_SEQUENCE = "TPM_E_SEQUENCE"
E_RANGE = "TPM_E_RANGE"
E_CAPACITY = "TPM_E_CAPACITY"
E_UNREACHABLE = "TPM_E_UNREACHABLE"
E_EPOCH = "TPM_E_EPOCH"
E_VERSION = "TPM_E_VERSION"
E_LIMIT = "TPM_E_LIMIT"


class ProtocolError(InputError):
    """A command cannot be encoded, or bytes are not a valid message."""


class VersionError(ProtocolError):
    """A message of another protocol version (the firmware answers TPM_E_VERSION)."""


@dataclass(frozen=True)
class MoveCommand:
    seq: int
    target_m: tuple[float, float, float]
    duration_s: float
    gripper: bool
    epoch: int = 0
    kind = TYPE_MOVE

    def encode(self) -> bytes:
        return encode_move(self.seq, self.target_m, self.duration_s, self.gripper, epoch=self.epoch)


@dataclass(frozen=True)
class ControlCommand:
    """STOP or FLUSH."""
    kind: int
    seq: int
    epoch: int = 0

    def encode(self) -> bytes:
        return _encode_control(self.kind, self.seq, self.epoch)


def _u32(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= int(value) < 2**32:
        raise ProtocolError(f"{name}: got {value!r}; expected an integer in 0..2^32-1")
    return int(value)


def _encode_control(kind: int, seq: int, epoch: int) -> bytes:
    body = HEADER.pack(MAGIC, VERSION, kind, 0, _u32(epoch, "epoch"), _u32(seq, "seq"))
    return body + CRC.pack(zlib.crc32(body))


def encode_stop(seq: int, *, epoch: int = 0) -> bytes:
    """One STOP message: the firmware halts the reference where it is and drops its queue."""
    return _encode_control(TYPE_STOP, seq, epoch)


def encode_flush(seq: int, *, epoch: int = 0) -> bytes:
    """One FLUSH message: the firmware drops the segments queued after the executing one."""
    return _encode_control(TYPE_FLUSH, seq, epoch)


def encode_move(seq: int, target_m, duration_s: float, gripper: bool, *, epoch: int = 0) -> bytes:
    """One MOVE message. Values are rounded to 1 um and 1 us; ProtocolError if one does not fit."""
    seq = _u32(seq, "seq")
    epoch = _u32(epoch, "epoch")
    try:
        target = [float(v) for v in np.asarray(target_m, dtype=float).reshape(-1)]
    except (TypeError, ValueError):
        raise ProtocolError(f"target_m: got {target_m!r}; expected 3 numbers (m)") from None
    if len(target) != 3:
        raise ProtocolError(f"target_m: got {len(target)} values; expected 3 (x, y, z in m)")
    um = []
    for axis, v in zip("xyz", target):
        if not math.isfinite(v):
            raise ProtocolError(f"target_m: {axis} = {v!r}; expected a finite number (m)")
        q = round(v / POSITION_QUANTUM_M)
        if not -2**31 <= q < 2**31:
            raise ProtocolError(f"target_m: {axis} = {v!r} m does not fit the i32 micrometre field")
        um.append(q)
    d = float(duration_s)
    if not math.isfinite(d) or d < 0:
        raise ProtocolError(f"duration_s: got {duration_s!r}; expected a finite number of seconds >= 0")
    us = round(d / DURATION_QUANTUM_S)
    if us >= 2**32:
        raise ProtocolError(f"duration_s: {duration_s!r} s does not fit the u32 microsecond field")
    if gripper not in (0, 1, True, False):
        raise ProtocolError(f"gripper: got {gripper!r}; expected 0/False (open) or 1/True (closed)")
    body = HEADER.pack(MAGIC, VERSION, TYPE_MOVE, MOVE_PAYLOAD.size, epoch, seq) + \
        MOVE_PAYLOAD.pack(um[0], um[1], um[2], us, int(bool(gripper)))
    return body + CRC.pack(zlib.crc32(body))


def decode(message: bytes) -> MoveCommand | ControlCommand:
    """The command in ``message``; ProtocolError (naming what is wrong) if it is malformed,
    VersionError if its version byte is not 2 (checked before the CRC, as the firmware does)."""
    data = bytes(message)
    if len(data) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(data)} bytes; at most {MAX_MESSAGE_BYTES}")
    # Byte by byte as the firmware's parser: magic, version, type, then the rest.
    if data[:1] not in (b"", MAGIC[:1]) or data[1:2] not in (b"", MAGIC[1:2]):
        raise ProtocolError(f"magic: got {data[:2]!r}; expected {MAGIC!r}")
    if len(data) >= 3 and data[2] != VERSION:
        raise VersionError(f"version: got {data[2]}; this link speaks version {VERSION} only")
    if len(data) >= 4 and data[3] not in TYPE_NAMES:
        raise ProtocolError(f"type: got {data[3]}; expected one of {sorted(TYPE_NAMES)} (MOVE, STOP, FLUSH)")
    if len(data) < HEADER.size:
        raise ProtocolError(f"truncated: {len(data)} bytes, shorter than the {HEADER.size}-byte header")
    magic, version, kind, length, epoch, seq = HEADER.unpack_from(data)
    want_length = MOVE_PAYLOAD.size if kind == TYPE_MOVE else 0
    if length != want_length:
        raise ProtocolError(f"length: got {length}; a {TYPE_NAMES[kind]} payload has {want_length} bytes")
    total = HEADER.size + want_length + CRC.size
    if len(data) < total:
        raise ProtocolError(f"truncated: {len(data)} bytes; a {TYPE_NAMES[kind]} message has {total}")
    if len(data) > total:
        raise ProtocolError(f"{len(data) - total} bytes after the CRC")
    (crc,) = CRC.unpack_from(data, total - CRC.size)
    if crc != zlib.crc32(data[:total - CRC.size]):
        raise ProtocolError(f"CRC: got {crc:#010x}; the bytes give {zlib.crc32(data[:total - CRC.size]):#010x}")
    if kind != TYPE_MOVE:
        return ControlCommand(kind, seq, epoch)
    x, y, z, us, grip = MOVE_PAYLOAD.unpack_from(data, HEADER.size)
    if grip > 1:
        raise ProtocolError(f"gripper: got {grip}; expected 0 or 1")
    return MoveCommand(seq, (x * POSITION_QUANTUM_M, y * POSITION_QUANTUM_M, z * POSITION_QUANTUM_M),
                       us * DURATION_QUANTUM_S, bool(grip), epoch)


class LinkModel:
    """What the firmware's link accepts, message by message (the firmware's order of checks):
    format and version, epoch, sequence; for a MOVE then duration range, queue space, reach
    along the segment and the supervisor's reference limits (speed, acceleration, jerk of every
    joint) at 65 evenly spaced times of the segment.

    ``reachable(p)`` decides reach (default: the reference kinematics of ``rig``). The model
    keeps no clock: ``pop()`` stands for the firmware finishing the oldest segment, and a STOP
    with segments queued needs ``stop_at_m``, the point where the firmware halted."""

    def __init__(self, start_m, control_period_s: float, reachable=None, rig=None, epoch: int = 0):
        if rig is None:
            from tpmgen import config

            rig = config.load_rig()
        if reachable is None:
            from tpmgen.reference.kinematics import kinematics

            kin = kinematics(rig)
            reachable = lambda p: bool(np.all(kin.reachable(np.asarray(p, dtype=float))))  # noqa: E731
        from tpmgen.symbolic.supervisor import limits

        lim = {x.name: float(x.value) for x in limits(rig)}
        self.rate_limits = np.array([lim["REF_V_MAX"], lim["REF_A_MAX"], lim["REF_J_MAX"]])
        self.rig = rig
        self._rates = None
        self.reachable = reachable
        self.period = float(control_period_s)
        self.tail = np.asarray(start_m, dtype=float)
        self.epoch = _u32(epoch, "epoch")
        self.next_seq = 0
        self.queue: list[MoveCommand] = []

    def within_limits(self, start, target, duration_s: float) -> bool:
        """The joint reference rates of the quintic segment within the supervisor's limits at
        LIMIT_SAMPLES + 1 evenly spaced times, both ends included."""
        from tpmgen.trajectory import _joint_rates, quintic

        d = np.asarray(target, dtype=float) - np.asarray(start, dtype=float)
        if not np.any(d):
            return True          # a hold: every rate is 0 (each term of tpm_ik_rates has a rate factor)
        if self._rates is None:
            self._rates = _joint_rates(self.rig)   # compiled once (seconds)
        tau = np.arange(LIMIT_SAMPLES + 1) / LIMIT_SAMPLES
        s, ds, dds, ddds = quintic(tau)
        T = float(duration_s)
        refs = self._rates(np.asarray(start)[None, :] + s[:, None] * d, (ds / T)[:, None] * d,
                          (dds / T**2)[:, None] * d, (ddds / T**3)[:, None] * d)
        return bool(np.all(np.abs(refs[..., 1:]) <= self.rate_limits))

    def plan_stop(self, start, delta, sigma, max_periods: int = RAMP_MAX_PERIODS):
        """The firmware's planned stop (tpm_command.c, tpmgen.symbolic.stop_ramp) from the
        segment start + sigma(t) delta at path fraction, rate and acceleration ``sigma``: the
        shortest whole number of periods (doubling, then halving the interval) whose quartic
        keeps the joint rates within the limits at LIMIT_SAMPLES + 1 times and its line within
        reach. (duration_s, rest point), or (0.0, None) when none up to ``max_periods`` passes."""
        from tpmgen.trajectory import _joint_rates

        from tpmgen.model.formulas import stop_ramp_sigma_bounds

        p0, d = np.asarray(start, dtype=float), np.asarray(delta, dtype=float)
        s0, s1, s2 = (float(v) for v in sigma)
        if not all(-b <= s <= b for s, b in zip((s0, s1, s2), stop_ramp_sigma_bounds(self.rig))):
            return 0.0, None     # beyond what a quintic can start a stop from: tpm__ramp_state refuses it
        if self._rates is None:
            self._rates = _joint_rates(self.rig)

        def quartic(D, t):
            c3 = -(s1 + 2.0 * D * s2 / 3.0) / D**2
            c4 = (D * s2 + 2.0 * s1) / (4.0 * D**3)
            return (s0 + s1 * t + s2 * t**2 / 2 + c3 * t**3 + c4 * t**4, s1 + s2 * t + 3 * c3 * t**2 + 4 * c4 * t**3,
                    s2 + 6 * c3 * t + 12 * c4 * t**2, 6 * c3 + 24 * c4 * t)

        def passes(n):
            D = n * self.period
            sg, ds, dds, ddds = quartic(D, D * np.arange(LIMIT_SAMPLES + 1) / LIMIT_SAMPLES)
            refs = self._rates(p0[None, :] + sg[:, None] * d, ds[:, None] * d, dds[:, None] * d, ddds[:, None] * d)
            if not np.all(np.abs(refs[..., 1:]) <= self.rate_limits):
                return False
            a, b = p0 + sg[0] * d, p0 + sg[-1] * d
            return all(self.reachable(a + (k / REACH_SAMPLES) * (b - a)) for k in range(1, REACH_SAMPLES + 1))

        lo, hi = 0, 1
        while hi < max_periods and not passes(hi):
            lo, hi = hi, hi * 2
        if not passes(hi):
            return 0.0, None
        while hi - lo > 1:
            mid = lo + (hi - lo) // 2
            lo, hi = (lo, mid) if passes(mid) else (mid, hi)
        D = hi * self.period
        return D, p0 + quartic(D, D)[0] * d

    def submit(self, message: bytes, stop_at_m=None) -> str:
        try:
            cmd = decode(message)
        except VersionError:
            return E_VERSION
        except ProtocolError:
            return E_MESSAGE
        if cmd.epoch != self.epoch:
            return E_EPOCH
        if cmd.seq != self.next_seq:
            return E_SEQUENCE
        if isinstance(cmd, ControlCommand):
            if cmd.kind == TYPE_FLUSH and self.queue:
                del self.queue[1:]
                self.tail = np.array(self.queue[0].target_m)
            elif cmd.kind == TYPE_STOP and self.queue:
                if stop_at_m is None:
                    raise ValueError("stop_at_m: a STOP with segments queued needs the point where the firmware halted")
                self.queue.clear()
                self.tail = np.asarray(stop_at_m, dtype=float)
            self.next_seq = (cmd.seq + 1) % 2**32
            return OK
        if not self.period <= cmd.duration_s <= MAX_DURATION_S:
            return E_RANGE
        if len(self.queue) >= QUEUE_CAPACITY:
            return E_CAPACITY
        target = np.array(cmd.target_m)
        for k in range(1, REACH_SAMPLES + 1):
            p = target if k == REACH_SAMPLES else self.tail + (k / REACH_SAMPLES) * (target - self.tail)
            if not self.reachable(p):
                return E_UNREACHABLE
        if not self.within_limits(self.tail, target, cmd.duration_s):
            return E_LIMIT
        self.queue.append(cmd)
        self.tail = target
        self.next_seq = (cmd.seq + 1) % 2**32
        return OK

    def pop(self) -> MoveCommand:
        return self.queue.pop(0)
