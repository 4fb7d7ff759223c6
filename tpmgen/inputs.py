"""Reading input files and checking output paths before any work is done.

Every input file is read with a size cap, and only if it is a regular file: a FIFO with no
writer would block the command forever and a device such as ``/dev/zero`` never ends. Images
are checked from their header (format, width, height, complete file) before they are
decoded, so that a truncated file or a header that claims 60000 x 60000 pixels (a
decompression bomb) is refused without allocating its pixels. Output folders are checked for
being creatable and writable before a long computation would fail on them.

The limits are documented in docs/cli.md.
"""

from __future__ import annotations

import contextlib
import math
import os
import stat
import struct
import tempfile
from pathlib import Path

from tpmgen.errors import TpmError

MAX_TEXT_BYTES = 1 * 1024 * 1024          # rig, trajectory, envelope TOML; calibration, template JSON
MAX_IMAGE_BYTES = 64 * 1024 * 1024        # an image file on disk
MAX_IMAGE_PIXELS = 40_000_000             # width x height after decoding (a 40 MP frame: 120 MB as BGR)
MAX_IMAGE_SIDE = 20_000                   # pixels along either side
MAX_JSON_DEPTH = 64                       # nesting of arrays and objects in a JSON input


def _fail(error: type[TpmError], message: str) -> TpmError:
    return error(message)


def regular_file(path, what: str, error: type[TpmError] = TpmError) -> Path:
    """``path`` as a Path if it names an existing regular file; else ``error`` naming it.

    Uses stat (which never blocks) before any open, so a FIFO is refused rather than waited on.
    """
    p = Path(os.fspath(path))
    try:
        st = p.stat()
    except FileNotFoundError:
        raise _fail(error, f"{p}: no such file (not found); expected {what}") from None
    except NotADirectoryError:
        raise _fail(error, f"{p}: a parent of it is not a folder; expected {what}") from None
    except OSError as exc:
        raise _fail(error, f"{p}: cannot read ({exc.strerror}); expected {what}") from None
    if stat.S_ISDIR(st.st_mode):
        raise _fail(error, f"{p}: is a directory; expected {what}")
    if stat.S_ISFIFO(st.st_mode):
        raise _fail(error, f"{p}: is a FIFO (named pipe); expected {what} (a regular file)")
    if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode):
        raise _fail(error, f"{p}: is a device; expected {what} (a regular file)")
    if not stat.S_ISREG(st.st_mode):
        raise _fail(error, f"{p}: is not a regular file; expected {what}")
    return p


def read_bytes(path, what: str, limit: int = MAX_TEXT_BYTES, error: type[TpmError] = TpmError) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes."""
    p = regular_file(path, what, error)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
    except OSError as exc:
        raise _fail(error, f"{p}: cannot read ({exc.strerror}); expected {what}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):       # replaced between stat and open
            raise _fail(error, f"{p}: is not a regular file; expected {what}")
        if st.st_size > limit:
            raise _fail(error, f"{p}: {st.st_size} bytes; expected {what} of at most {limit} bytes")
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, min(1 << 20, limit + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > limit:
                raise _fail(error, f"{p}: more than {limit} bytes; expected {what} of at most {limit} bytes")
    except OSError as exc:
        raise _fail(error, f"{p}: cannot read ({exc.strerror}); expected {what}") from None
    finally:
        os.close(fd)
    return b"".join(chunks)


def read_text(path, what: str, limit: int = MAX_TEXT_BYTES, error: type[TpmError] = TpmError) -> str:
    """UTF-8 text of a regular file of at most ``limit`` bytes."""
    data = read_bytes(path, what, limit, error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _fail(error, f"{os.fspath(path)}: not UTF-8 text (byte {exc.start}); expected {what}") from None


def json_depth_ok(text: str, limit: int = MAX_JSON_DEPTH) -> bool:
    """Whether the nesting of ``[`` and ``{`` outside strings stays within ``limit``."""
    depth, in_string, escape = 0, False, False
    for ch in text:
        if in_string:
            if escape:
                escape = False
            elif ch == "\\":
                escape = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            if depth > limit:
                return False
        elif ch in "]}":
            depth -= 1
    return True


def read_json(path, what: str, limit: int = MAX_TEXT_BYTES, error: type[TpmError] = TpmError):
    """A JSON document from a regular file, size- and depth-capped."""
    import json

    text = read_text(path, what, limit, error)
    if not json_depth_ok(text):
        raise _fail(error, f"{os.fspath(path)}: JSON nested deeper than {MAX_JSON_DEPTH} levels; expected {what}")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise _fail(error, f"{os.fspath(path)}: not valid JSON (line {exc.lineno}, column {exc.colno}: "
                           f"{exc.msg}); expected {what}") from None
    except (RecursionError, ValueError) as exc:
        raise _fail(error, f"{os.fspath(path)}: not valid JSON ({exc}); expected {what}") from None


# --------------------------------------------------------------------------- images


def image_header(data: bytes) -> tuple[str, int, int] | None:
    """(format, width, height) from the header of a PNG, JPEG or BMP file; None if unknown."""
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        if len(data) < 24 or data[12:16] != b"IHDR":
            return ("png", -1, -1)
        w, h = struct.unpack(">II", data[16:24])
        return ("png", w, h)
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 4 <= len(data):
            if data[i] != 0xFF:
                return ("jpeg", -1, -1)
            marker = data[i + 1]
            if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
                i += 2
                continue
            (length,) = struct.unpack(">H", data[i + 2:i + 4])
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
                if i + 9 > len(data):
                    return ("jpeg", -1, -1)
                h, w = struct.unpack(">HH", data[i + 5:i + 9])
                return ("jpeg", w, h)
            i += 2 + length
        return ("jpeg", -1, -1)
    if data[:2] == b"BM" and len(data) >= 26:
        w, h = struct.unpack("<ii", data[18:26])
        return ("bmp", w, abs(h))
    return None


def _complete(fmt: str, data: bytes) -> bool:
    if fmt == "png":
        return b"IEND" in data[-64:]
    if fmt == "jpeg":
        return data.rstrip(b"\x00\r\n ")[-2:] == b"\xff\xd9"
    return True


def check_image_bytes(data: bytes, name: str, error: type[TpmError] = TpmError) -> None:
    """Refuses truncated images, unknown formats and headers that claim too many pixels."""
    if not data:
        raise _fail(error, f"{name}: empty file; expected a PNG, JPEG or BMP image")
    head = image_header(data)
    if head is None:
        # Other formats OpenCV reads (TIFF, WebP, PNM, ...) are decoded under its own pixel limit.
        return
    fmt, w, h = head
    if w <= 0 or h <= 0:
        raise _fail(error, f"{name}: {fmt.upper()} header is truncated or invalid; expected a complete image")
    if w > MAX_IMAGE_SIDE or h > MAX_IMAGE_SIDE or w * h > MAX_IMAGE_PIXELS:
        raise _fail(error, f"{name}: {fmt.upper()} header claims {w} x {h} pixels; expected at most "
                           f"{MAX_IMAGE_SIDE} per side and {MAX_IMAGE_PIXELS} in all")
    if not _complete(fmt, data):
        raise _fail(error, f"{name}: {fmt.upper()} file is truncated (no end marker); expected a complete image")


def read_image_file(path, flags: int | None = None, error: type[TpmError] = TpmError):
    """An image file decoded by OpenCV (BGR by default) after the checks above."""
    import cv2
    import numpy as np

    what = "an image file (PNG, JPEG, BMP, ...)"
    name = os.fspath(path)
    data = read_bytes(path, what, MAX_IMAGE_BYTES, error)
    check_image_bytes(data, name, error)
    _quiet_opencv()
    with _native_stderr_silenced():       # libpng and libjpeg print their complaints on fd 2
        image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR if flags is None else flags)
    if image is None or image.size == 0:
        raise _fail(error, f"{name}: not a readable image; expected {what}")
    if image.shape[0] * image.shape[1] > MAX_IMAGE_PIXELS:
        raise _fail(error, f"{name}: {image.shape[1]} x {image.shape[0]} pixels; expected at most "
                           f"{MAX_IMAGE_PIXELS}")
    return image


@contextlib.contextmanager
def _native_stderr_silenced():
    import sys

    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _quiet_opencv() -> None:
    """OpenCV's own warnings (libpng, libjpeg) would add lines to a one-line error."""
    import cv2

    try:
        cv2.setLogLevel(1)        # errors only
    except AttributeError:        # pragma: no cover - older OpenCV
        pass


# --------------------------------------------------------------------------- outputs


def writable_dir(path, flag: str) -> Path:
    """Checks that folder ``path`` exists or can be created, and can be written; returns it.

    Raises TpmError naming ``flag`` and the path when it is a file, a parent of it is a file,
    or the nearest existing folder cannot be written (read-only, immutable, /proc ...).
    """
    p = Path(os.fspath(path))
    if p.exists() and not p.is_dir():
        raise TpmError(f"{flag}: {p} is a file, not a folder; expected a folder to write into")
    probe = p
    while not probe.exists():
        parent = probe.parent
        if parent == probe:
            break
        probe = parent
    if probe.exists() and not probe.is_dir():
        raise TpmError(f"{flag}: {probe} is a file, so {p} cannot be a folder; expected a folder path")
    try:
        tmp = tempfile.mkdtemp(prefix=".tpmgen-probe-", dir=probe)
        os.rmdir(tmp)
    except OSError as exc:
        raise TpmError(f"{flag}: cannot write in {probe} ({exc.strerror}); expected a writable folder") from None
    return p


def writable_file(path, flag: str) -> Path:
    """Checks that file ``path`` can be created or replaced (its folder writable, it not a folder)."""
    p = Path(os.fspath(path))
    if p.is_dir():
        raise TpmError(f"{flag}: {p} is a folder; expected a file path")
    if p.exists() and not p.is_file():
        raise TpmError(f"{flag}: {p} is not a regular file; expected a file path")
    writable_dir(p.parent if str(p.parent) else Path("."), flag)
    return p


# --------------------------------------------------------------------------- calibration files

MAX_GRID_DOTS_PER_SIDE = 1000
PITCH_RANGE_M = (1e-5, 1.0)            # dot spacing of a calibration grid: 10 um to 1 m
DIST_COEFF_COUNTS = (4, 5, 8, 12, 14)  # the lengths OpenCV's distortion models use


def _number(value, key: str, name: str, error, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(error, f"{name}: {key}: got {_short(value)}; expected a finite number")
    if not lo <= value <= hi:
        raise _fail(error, f"{name}: {key}: got {value!r}; expected a value in [{lo}, {hi}]")
    return float(value)


def _matrix(value, shape: tuple[int, ...], key: str, name: str, error) -> list:
    rows = value if isinstance(value, list) else None
    if len(shape) == 1:
        if rows is None or len(rows) != shape[0]:
            raise _fail(error, f"{name}: {key}: got {_short(value)}; expected {shape[0]} numbers")
        return [_number(v, f"{key}[{i}]", name, error) for i, v in enumerate(rows)]
    if rows is None or len(rows) != shape[0]:
        raise _fail(error, f"{name}: {key}: got {_short(value)}; expected a {shape[0]}x{shape[1]} array of numbers")
    return [_matrix(r, shape[1:], f"{key}[{i}]", name, error) for i, r in enumerate(rows)]


def _short(value, limit: int = 80) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def check_calibration_data(data, name: str, error: type[TpmError] = TpmError) -> None:
    """Types, shapes and ranges of a calibration file's fields (``vision calibrate``'s JSON)."""
    if not isinstance(data, dict):
        raise _fail(error, f"{name}: got a JSON {type(data).__name__}; expected an object")
    cam = data.get("camera")
    if not isinstance(cam, dict):
        raise _fail(error, f"{name}: camera: got {_short(cam)}; expected an object")
    size = cam.get("image_size")
    if (not isinstance(size, list) or len(size) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= MAX_IMAGE_SIDE for v in size)):
        raise _fail(error, f"{name}: camera.image_size: got {_short(size)}; expected [width, height], "
                           f"whole numbers in [1, {MAX_IMAGE_SIDE}]")
    k = _matrix(cam.get("camera_matrix"), (3, 3), "camera.camera_matrix", name, error)
    if not (k[0][0] > 0 and k[1][1] > 0):
        raise _fail(error, f"{name}: camera.camera_matrix: got fx {k[0][0]!r}, fy {k[1][1]!r}; expected both > 0")
    dist = cam.get("dist_coeffs")
    if not isinstance(dist, list) or len(dist) not in DIST_COEFF_COUNTS:
        raise _fail(error, f"{name}: camera.dist_coeffs: got {_short(dist)}; expected a list of "
                           f"{', '.join(map(str, DIST_COEFF_COUNTS))} numbers")
    _matrix(dist, (len(dist),), "camera.dist_coeffs", name, error)
    r = _matrix(cam.get("rotation"), (3, 3), "camera.rotation", name, error)
    rtr = [[sum(r[m][i] * r[m][j] for m in range(3)) for j in range(3)] for i in range(3)]
    if any(abs(rtr[i][j] - (1.0 if i == j else 0.0)) > 1e-6 for i in range(3) for j in range(3)):
        raise _fail(error, f"{name}: camera.rotation: not a rotation matrix (R^T R differs from I by more than 1e-6)")
    _matrix(cam.get("translation_m"), (3,), "camera.translation_m", name, error)
    grid = data.get("grid")
    if (not isinstance(grid, list) or len(grid) != 2 or not all(
            isinstance(v, int) and not isinstance(v, bool) and 2 <= v <= MAX_GRID_DOTS_PER_SIDE for v in grid)):
        raise _fail(error, f"{name}: grid: got {_short(grid)}; expected [cols, rows], whole numbers in "
                           f"[2, {MAX_GRID_DOTS_PER_SIDE}]")
    _number(data.get("pitch_m"), "pitch_m", name, error, *PITCH_RANGE_M)
    _number(data.get("rms_reprojection_px"), "rms_reprojection_px", name, error, 0.0, 1e6)
    for key, kind in (("per_view_rms_px", "numbers"), ("images", "strings"), ("skipped", "strings")):
        value = data.get(key, [])
        ok = isinstance(value, list) and all(
            (isinstance(v, (int, float)) and not isinstance(v, bool)) if kind == "numbers" else isinstance(v, (str, dict))
            for v in value)
        if not ok:
            raise _fail(error, f"{name}: {key}: got {_short(value)}; expected a list of {kind}")
