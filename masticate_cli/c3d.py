"""C3D marker files in, through ezc3d (pyomeca): what every motion-capture system exports.

Only the 3D points are read; analog channels (force plates, EMG) are left
alone and the metadata says how many there were. Float and integer storage
(POINT:SCALE < 0 and > 0) both come out of ezc3d in the file's units.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from .columns import MM_PER_M
from .errors import BadDataError

C3D_UNITS = {"mm": 1.0 / MM_PER_M, "m": 1.0}
BLOCK_BYTES = 512
# What ezc3d raises on a file it cannot parse (SWIG maps the C++ exceptions).
_EZC3D_ERRORS = (OSError, RuntimeError, ValueError, IndexError, TypeError, MemoryError)


def read_c3d(path: str | Path, *, fps: float | None = None):
    """A C3D file's 3D points as a marker track.

    Parameters
    ----------
    path : the .c3d file
    fps : Hz, or None; overrides POINT:RATE when given

    Returns
    -------
    MarkerTrack : time 0 at the first stored frame; labels from POINT:LABELS
        (then LABELS2, LABELS3, ... for files of more than 255 points), stripped;
        xyz in metres with NaN where a point is occluded (residual < 0, or NaN);
        ``meta`` holds the storage, units, the file's first frame number and the
        analog channels ignored.
    """
    from .ingest import MarkerTrack, _fps_grid

    try:
        import ezc3d
    except ImportError:  # pragma: no cover - a core dependency
        raise BadDataError(f"{path}: reading C3D needs ezc3d (pip install ezc3d)") from None
    source = str(path)
    try:
        c = ezc3d.c3d(source)
    except _EZC3D_ERRORS as exc:
        reason = str(exc).split(":")[0].strip() or type(exc).__name__
        raise BadDataError(f"{source}: not a readable C3D file ({reason})") from None
    point = c["parameters"]["POINT"]
    n_points = int(c["header"]["points"]["size"])
    points = np.asarray(c["data"]["points"], dtype=float)
    if n_points == 0 or points.ndim != 3 or points.shape[1] == 0 or points.shape[2] == 0:
        raise BadDataError(f"{source}: the C3D holds no 3D points (POINT:USED is 0)")
    first = int(c["header"]["points"]["first_frame"])
    scale = float(_value(point, "SCALE", [-1.0])[0])
    _check_complete(c, source, n_points, points.shape[2], scale)

    units = " ".join(str(u) for u in _value(point, "UNITS", [])).strip()
    if units.lower() not in C3D_UNITS:
        raise BadDataError(f"{source}: POINT:UNITS must be mm or m, got {units or '(none)'!r}")
    labels = _labels(point, n_points)
    twice = sorted({n for n in labels if labels.count(n) > 1})
    if twice:
        raise BadDataError(f"{source}: label {twice[0]!r} appears twice in POINT:LABELS")

    residuals = np.asarray(c["data"]["meta_points"]["residuals"], dtype=float)
    xyz = points[:3].transpose(2, 1, 0) * C3D_UNITS[units.lower()]
    seen = np.isfinite(xyz).all(-1)
    if residuals.shape == (1, n_points, points.shape[2]):
        seen &= ~(residuals[0].T < 0)
    xyz[~seen] = np.nan

    file_rate = float(_value(point, "RATE", [c["header"]["points"]["frame_rate"]])[0])
    if fps is not None:
        rate, rate_source = fps, "--fps"
    elif np.isfinite(file_rate) and file_rate > 0:
        rate, rate_source = file_rate, "POINT:RATE"
    else:
        raise BadDataError(
            f"{source}: POINT:RATE is {file_rate:g}, not a positive rate; give --fps"
        )
    n_analog = int(c["header"]["analogs"]["size"])
    meta = {
        "format": "C3D",
        "storage": "integer" if scale > 0 else "float",
        "point_scale": scale,
        "units": units,
        "point_rate_hz": file_rate,
        "first_frame": first + 1,  # ezc3d counts from 0, the file from 1
        "analog": f"{n_analog} analog channels ignored (only 3D points are read)",
        "analog_channels_ignored": n_analog,
    }
    trial = c["parameters"]["TRIAL"] if "TRIAL" in c["parameters"].keys() else None
    if trial is not None and "ACTUAL_START_FIELD" in trial.keys():
        start = np.asarray(trial["ACTUAL_START_FIELD"]["value"], dtype=float).ravel()
        if start.size:  # two 16-bit words, low first
            meta["trial_start_frame"] = int(start[0] + (start[1] * 65536 if start.size > 1 else 0))
    time_s = _fps_grid(0.0, xyz.shape[0], rate, source)
    return MarkerTrack(time_s, labels, xyz, rate, source, rate_source, meta)


def _value(group, name: str, default):
    """A parameter's value, or ``default`` when the group lacks it or it is empty."""
    if name not in group.keys():
        return default
    value = group[name]["value"]
    return value if len(value) else default


def _labels(point, n_points: int) -> list[str]:
    """POINT:LABELS, LABELS2, ... stripped; points past the labels get POINT<k>."""
    labels = [str(s).strip() for s in _value(point, "LABELS", [])]
    k = 2
    while f"LABELS{k}" in point.keys():
        labels += [str(s).strip() for s in _value(point, f"LABELS{k}", [])]
        k += 1
    labels = labels[:n_points]
    return labels + [f"POINT{k + 1}" for k in range(len(labels), n_points)]


def _header_frames(source: str) -> int | None:
    """The frame count the file's own header gives (words 4-5), or None when it cannot say.

    ezc3d shortens its copy of the header to the frames it could read, so a
    truncated file is only seen against the bytes on disk. Recordings of more
    than 65535 frames saturate these words; their count is then not checked.
    """
    with open(source, "rb") as fh:
        head = fh.read(BLOCK_BYTES)
        fh.seek(max(head[0] - 1, 0) * BLOCK_BYTES + 3)
        processor = fh.read(1)
    order = ">" if processor == b"V" else "<"  # 84 Intel, 85 DEC: little-endian; 86 MIPS
    first, last = struct.unpack(order + "HH", head[6:10])
    if last >= 65535 or last < first:
        return None
    return last - first + 1


def _check_complete(c, source: str, n_points: int, n_read: int, scale: float):
    """Refuse a file shorter than its header promises (ezc3d reads what is there)."""
    n_frames = _header_frames(source)
    if n_frames is not None and n_read != n_frames:
        raise BadDataError(
            f"{source}: truncated C3D: {n_read} of the {n_frames} frames its header promises"
        )
    start = int(_value(c["parameters"]["POINT"], "DATA_START", [0])[0])
    rate = float(c["header"]["points"]["frame_rate"])
    per_frame = 4 * n_points
    if rate > 0:
        sub = round(float(c["header"]["analogs"]["frame_rate"]) / rate)
        per_frame += int(c["header"]["analogs"]["size"]) * sub
    need = (start - 1) * BLOCK_BYTES + n_read * per_frame * (2 if scale > 0 else 4)
    size = os.path.getsize(source)
    if start > 0 and size < need:
        raise BadDataError(
            f"{source}: truncated C3D: {size} bytes, its header promises {need} ({n_read} frames)"
        )
