"""C3D files for the tests, written by ezc3d (float storage) and turned to integer storage.

ezc3d writes 3D points as floats only. ``to_integer_storage`` rewrites such a
file the way integer-storage writers lay it out (C3D manual: POINT:SCALE > 0,
each coordinate an int16 times the scale, the fourth word -1 for an invalid
point), and the tests check that ezc3d itself reads it back as integer
storage before using it.
"""

from __future__ import annotations

import struct
from pathlib import Path

import ezc3d
import numpy as np

BLOCK = 512


def write_c3d(
    path: Path,
    labels: list[str],
    xyz_mm: np.ndarray,
    rate_hz: float,
    *,
    units: str | None = "mm",
    first_frame: int = 1,
    occluded: np.ndarray | None = None,
    analog_channels: int = 0,
    analog_per_frame: int = 10,
    trial_start_frame: int | None = None,
) -> Path:
    """Write (T, M, 3) points (NaN allowed) with ezc3d; ``occluded`` (T, M) gets residual -1."""
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [float(rate_hz)]
    c["parameters"]["POINT"]["LABELS"]["value"] = list(labels)
    if units is not None:
        c["parameters"]["POINT"]["UNITS"]["value"] = [units]
    c["header"]["points"]["first_frame"] = first_frame - 1  # ezc3d counts from 0
    T, M, _ = xyz_mm.shape
    points = np.ones((4, M, T))
    points[:3] = xyz_mm.transpose(2, 1, 0)
    c["data"]["points"] = points
    residuals = np.zeros((1, M, T))
    if occluded is not None:
        residuals[0, occluded.T] = -1.0
    c["data"]["meta_points"]["residuals"] = residuals
    if analog_channels:
        c["parameters"]["ANALOG"]["RATE"]["value"] = [float(rate_hz * analog_per_frame)]
        c["parameters"]["ANALOG"]["LABELS"]["value"] = [
            f"EMG{k + 1}" for k in range(analog_channels)
        ]
        c["data"]["analogs"] = np.random.default_rng(0).normal(
            size=(1, analog_channels, T * analog_per_frame)
        )
    if trial_start_frame is not None:  # Vicon's TRIAL:ACTUAL_START_FIELD: two 16-bit words
        words = [trial_start_frame % 65536, trial_start_frame // 65536]
        c.add_parameter("TRIAL", "ACTUAL_START_FIELD", words)
    c.write(str(path))
    return path


def parameter_offsets(buf: bytearray, base: int, *, of: str = "data") -> dict:
    """Byte offset of each parameter's data (or ``of="name"``: its name), by (group, name)."""
    entries, groups = [], {}
    p = base + 4
    while p + 2 < len(buf):
        nchar, gid = struct.unpack_from("<bb", buf, p)
        if nchar == 0:
            break
        name = bytes(buf[p + 2 : p + 2 + abs(nchar)]).decode()
        q = p + 2 + abs(nchar)
        (offset,) = struct.unpack_from("<H", buf, q)
        if gid < 0:
            groups[-gid] = name
        else:
            ndim = buf[q + 3]
            entries.append((gid, name, q + 4 + ndim if of == "data" else p + 2))
        if offset == 0:
            break
        p = q + offset
    return {(groups[g], n): at for g, n, at in entries}


def to_integer_storage(path: Path, xyz_mm: np.ndarray, scale_mm: float, seen: np.ndarray) -> None:
    """Rewrite an ezc3d-written file (no analogs) with int16 points of ``scale_mm`` resolution.

    xyz_mm : (T, M, 3) the points, already on the grid k * float32(scale_mm)
    seen : (T, M) bool; the others are written as invalid (fourth word -1)
    """
    buf = bytearray(path.read_bytes())
    param_block, _ = struct.unpack_from("<BB", buf, 0)
    struct.pack_into("<f", buf, 12, scale_mm)  # header words 7-8: the point scale
    (data_start,) = struct.unpack_from("<H", buf, 16)
    at = parameter_offsets(buf, (param_block - 1) * BLOCK)[("POINT", "SCALE")]
    struct.pack_into("<f", buf, at, scale_mm)
    T, M, _ = xyz_mm.shape
    words = np.zeros((T, M, 4), dtype="<i2")
    grid = np.float64(np.float32(scale_mm))
    counts = np.where(seen[..., None], np.round(np.nan_to_num(xyz_mm) / grid), 0)
    assert np.abs(counts).max() < 32767, "points out of int16 range for this scale"
    words[..., :3] = counts
    words[~seen, 3] = -1
    data = words.tobytes()
    start = (data_start - 1) * BLOCK
    out = buf[:start] + data
    out += b"\0" * (-len(out) % BLOCK)
    path.write_bytes(bytes(out))


def on_grid(xyz_mm: np.ndarray, scale_mm: float) -> np.ndarray:
    """Points rounded to the integer-storage grid, as a reader computes them (int * scale)."""
    grid = np.float64(np.float32(scale_mm))
    return np.round(xyz_mm / grid) * grid


def parameter_entries(buf: bytes) -> dict:
    """Every parameter of an Intel C3D: (group, name) -> where its fields are and what they hold.

    Each value: ``name_at`` (first byte of the name), ``type_at`` (the type byte;
    the dimension count follows it), ``data_at``, ``kind`` and ``dims``.
    """
    base = (buf[0] - 1) * BLOCK
    entries, groups = [], {}
    p = base + 4
    while p + 2 < len(buf):
        nchar, gid = struct.unpack_from("<bb", buf, p)
        if nchar == 0:
            break
        name = bytes(buf[p + 2 : p + 2 + abs(nchar)]).decode()
        q = p + 2 + abs(nchar)
        (offset,) = struct.unpack_from("<H", buf, q)
        if gid < 0:
            groups[-gid] = name
        else:
            kind, ndim = struct.unpack_from("<bB", buf, q + 2)
            dims = tuple(buf[q + 4 : q + 4 + ndim])
            entry = {"name_at": p + 2, "type_at": q + 2, "data_at": q + 4 + ndim}
            entries.append((gid, name, entry | {"kind": kind, "dims": dims}))
        if offset == 0:
            break
        p = q + offset
    return {(groups[g], n): e for g, n, e in entries}


def vax_floats(values: np.ndarray) -> bytes:
    """IEEE floats written as DEC VAX F floats (the halves swapped, 4 times the IEEE value)."""
    ieee = (np.asarray(values, dtype="<f4") * np.float32(4.0)).astype("<f4")
    words = ieee.view("<u2").reshape(-1, 2)[:, ::-1]
    return np.ascontiguousarray(words).tobytes()


def _convert_floats(raw: bytes, processor: int) -> bytes:
    values = np.frombuffer(raw, dtype="<f4")
    return vax_floats(values) if processor == 85 else values.astype(">f4").tobytes()


def to_processor(path: Path, processor: int, *, out: Path) -> Path:
    """Rewrite an Intel C3D (no analogs) as a DEC (85) or SGI/MIPS (86) file, value for value.

    The header words, every parameter's offset word and numbers, and the
    point data are re-encoded; characters stay as they are.
    """
    buf = bytearray(path.read_bytes())
    ints, floats = ">h" if processor == 86 else "<h", processor
    for word in (1, 2, 3, 4, 5, 8, 9):  # 0-based 16-bit header words (not the float pairs)
        (v,) = struct.unpack_from("<h", buf, 2 * word)
        struct.pack_into(ints, buf, 2 * word, v)
    for at in (12, 20):  # the point scale and the frame rate
        buf[at : at + 4] = _convert_floats(bytes(buf[at : at + 4]), floats)
    base = (buf[0] - 1) * BLOCK
    for entry in parameter_entries(bytes(buf)).values():
        n = int(np.prod(entry["dims"], dtype=int))
        at = entry["data_at"]
        if entry["kind"] == 2:
            values = np.frombuffer(bytes(buf[at : at + 2 * n]), dtype="<i2")
            buf[at : at + 2 * n] = values.astype(ints[0] + "i2").tobytes()
        elif entry["kind"] == 4:
            buf[at : at + 4 * n] = _convert_floats(bytes(buf[at : at + 4 * n]), floats)
    _swap_offsets(buf, base, processor)
    buf[base + 3] = processor
    (data_start,) = struct.unpack_from("<H", path.read_bytes(), 16)
    start = (data_start - 1) * BLOCK
    (scale,) = struct.unpack_from("<f", path.read_bytes(), 12)
    data = bytes(buf[start:])
    if scale < 0:
        buf[start:] = _convert_floats(data[: len(data) // 4 * 4], floats)
    elif processor == 86:
        buf[start:] = np.frombuffer(data, dtype="<i2").astype(">i2").tobytes()
    out.write_bytes(bytes(buf))
    return out


def _swap_offsets(buf: bytearray, base: int, processor: int) -> None:
    """Re-encode the chain's offset words (walked while they are still little-endian)."""
    if processor != 86:
        return
    p = base + 4
    while p + 2 < len(buf):
        nchar = struct.unpack_from("<b", buf, p)[0]
        if nchar == 0:
            break
        q = p + 2 + abs(nchar)
        (offset,) = struct.unpack_from("<H", buf, q)
        struct.pack_into(">H", buf, q, offset)
        if offset == 0:
            break
        p = q + offset


def set_word(path: Path, word: int, value: int) -> None:
    """Set a 16-bit header word (1-based, as the C3D manual counts them) of an Intel C3D."""
    buf = bytearray(path.read_bytes())
    struct.pack_into("<H", buf, 2 * (word - 1), value)
    path.write_bytes(bytes(buf))


def set_parameter(path: Path, group: str, name: str, fmt: str, *values) -> None:
    """Overwrite a parameter's first values in place (``fmt``: struct format, e.g. ``"<h"``)."""
    buf = bytearray(path.read_bytes())
    at = parameter_entries(bytes(buf))[(group, name)]["data_at"]
    struct.pack_into(fmt, buf, at, *values)
    path.write_bytes(bytes(buf))
