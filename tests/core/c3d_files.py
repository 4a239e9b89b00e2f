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
