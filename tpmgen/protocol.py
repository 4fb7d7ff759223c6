"""The host-to-target command messages (docs/protocol.md), encoded and decoded on the host.

Version 1 has one message type, MOVE: "go in a straight line to this platform-centre point in
this many seconds (quintic time scaling), with the gripper open or closed meanwhile". All
integers are little-endian:

    offset  size  field
    0       2     magic "TP"
    2       1     version (1)
    3       1     type (1: MOVE)
    4       2     payload length (17 for MOVE)
    6       4     sequence number (u32; the firmware accepts exactly the next one)
    10      12    target x, y, z (i32 each, micrometres)
    22      4     duration (u32, microseconds)
    26      1     gripper (0 open, 1 closed)
    27      4     CRC-32 (IEEE, as zlib.crc32) of bytes 0-26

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
VERSION = 1
TYPE_MOVE = 1
HEADER = struct.Struct("<2sBBHI")
MOVE_PAYLOAD = struct.Struct("<iiiIB")
CRC = struct.Struct("<I")
MOVE_BYTES = HEADER.size + MOVE_PAYLOAD.size + CRC.size   # 31
MAX_MESSAGE_BYTES = 256          # the parser looks at no more
POSITION_QUANTUM_M = 1e-6
DURATION_QUANTUM_S = 1e-6
MAX_DURATION_S = 600.0
REACH_SAMPLES = 64               # points the firmware checks along each segment
QUEUE_CAPACITY = 16

# Firmware status names (tpmgen.codegen.abi.STATUS_CODES) that a submit can return.
OK = "TPM_OK"
E_MESSAGE = "TPM_E_MESSAGE"
E_SEQUENCE = "TPM_E_SEQUENCE"
E_RANGE = "TPM_E_RANGE"
E_CAPACITY = "TPM_E_CAPACITY"
E_UNREACHABLE = "TPM_E_UNREACHABLE"


class ProtocolError(InputError):
    """A command cannot be encoded, or bytes are not a valid message."""


@dataclass(frozen=True)
class MoveCommand:
    seq: int
    target_m: tuple[float, float, float]
    duration_s: float
    gripper: bool

    def encode(self) -> bytes:
        return encode_move(self.seq, self.target_m, self.duration_s, self.gripper)


def _u32(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= int(value) < 2**32:
        raise ProtocolError(f"{name}: got {value!r}; expected an integer in 0..2^32-1")
    return int(value)


def encode_move(seq: int, target_m, duration_s: float, gripper: bool) -> bytes:
    """One MOVE message. Values are rounded to 1 um and 1 us; ProtocolError if one does not fit."""
    seq = _u32(seq, "seq")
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
    body = HEADER.pack(MAGIC, VERSION, TYPE_MOVE, MOVE_PAYLOAD.size, seq) + \
        MOVE_PAYLOAD.pack(um[0], um[1], um[2], us, int(bool(gripper)))
    return body + CRC.pack(zlib.crc32(body))


def decode(message: bytes) -> MoveCommand:
    """The command in ``message``; ProtocolError (naming what is wrong) if it is malformed."""
    data = bytes(message)
    if len(data) > MAX_MESSAGE_BYTES:
        raise ProtocolError(f"message of {len(data)} bytes; at most {MAX_MESSAGE_BYTES}")
    if len(data) < HEADER.size:
        raise ProtocolError(f"truncated: {len(data)} bytes, shorter than the {HEADER.size}-byte header")
    magic, version, kind, length, seq = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise ProtocolError(f"magic: got {magic!r}; expected {MAGIC!r}")
    if version != VERSION:
        raise ProtocolError(f"version: got {version}; expected {VERSION}")
    if kind != TYPE_MOVE:
        raise ProtocolError(f"type: got {kind}; expected {TYPE_MOVE} (MOVE)")
    if length != MOVE_PAYLOAD.size:
        raise ProtocolError(f"length: got {length}; a MOVE payload has {MOVE_PAYLOAD.size} bytes")
    if len(data) < MOVE_BYTES:
        raise ProtocolError(f"truncated: {len(data)} bytes; a MOVE message has {MOVE_BYTES}")
    if len(data) > MOVE_BYTES:
        raise ProtocolError(f"{len(data) - MOVE_BYTES} bytes after the CRC")
    (crc,) = CRC.unpack_from(data, MOVE_BYTES - CRC.size)
    if crc != zlib.crc32(data[:MOVE_BYTES - CRC.size]):
        raise ProtocolError(f"CRC: got {crc:#010x}; the bytes give {zlib.crc32(data[:MOVE_BYTES - CRC.size]):#010x}")
    x, y, z, us, grip = MOVE_PAYLOAD.unpack_from(data, HEADER.size)
    if grip > 1:
        raise ProtocolError(f"gripper: got {grip}; expected 0 or 1")
    return MoveCommand(seq, (x * POSITION_QUANTUM_M, y * POSITION_QUANTUM_M, z * POSITION_QUANTUM_M),
                       us * DURATION_QUANTUM_S, bool(grip))


class LinkModel:
    """What the firmware's link accepts, message by message (the firmware's order of checks):
    format, then sequence, duration range, queue space, and reach along the segment.

    ``reachable(p)`` decides reach (default: the reference kinematics of ``rig``). The model
    keeps no clock: ``pop()`` stands for the firmware finishing the oldest segment."""

    def __init__(self, start_m, control_period_s: float, reachable=None, rig=None):
        if reachable is None:
            from tpmgen.reference.kinematics import kinematics

            kin = kinematics(rig)
            reachable = lambda p: bool(np.all(kin.reachable(np.asarray(p, dtype=float))))  # noqa: E731
        self.reachable = reachable
        self.period = float(control_period_s)
        self.tail = np.asarray(start_m, dtype=float)
        self.next_seq = 0
        self.queue: list[MoveCommand] = []

    def submit(self, message: bytes) -> str:
        try:
            cmd = decode(message)
        except ProtocolError:
            return E_MESSAGE
        if cmd.seq != self.next_seq:
            return E_SEQUENCE
        if not self.period <= cmd.duration_s <= MAX_DURATION_S:
            return E_RANGE
        if len(self.queue) >= QUEUE_CAPACITY:
            return E_CAPACITY
        target = np.array(cmd.target_m)
        for k in range(1, REACH_SAMPLES + 1):
            p = target if k == REACH_SAMPLES else self.tail + (k / REACH_SAMPLES) * (target - self.tail)
            if not self.reachable(p):
                return E_UNREACHABLE
        self.queue.append(cmd)
        self.tail = target
        self.next_seq = (cmd.seq + 1) % 2**32
        return OK

    def pop(self) -> MoveCommand:
        return self.queue.pop(0)
