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

from ..columns import MM_PER_M
from ..errors import BadDataError
from ..track import MarkerTrack, fps_grid

C3D_UNITS = {"mm": 1.0 / MM_PER_M, "m": 1.0}
BLOCK_BYTES = 512
# What ezc3d raises on a file it cannot parse (SWIG maps the C++ exceptions).
_EZC3D_ERRORS = (OSError, RuntimeError, ValueError, IndexError, TypeError, MemoryError)


def read_c3d(path: str | Path, *, fps: float | None = None):
    """Read a C3D file's 3D points as a marker track.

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
    try:
        import ezc3d
    except ImportError:  # pragma: no cover - a core dependency
        raise BadDataError(f"{path}: reading C3D needs ezc3d (pip install ezc3d)") from None
    source = str(path)
    n_frames = _check_layout(source)
    try:
        c = ezc3d.c3d(source)
    except _EZC3D_ERRORS as exc:
        reason = str(exc).split(":")[0].strip() or type(exc).__name__
        raise BadDataError(f"{source}: not a readable C3D file ({reason})") from None
    if "POINT" not in c["parameters"].keys():
        raise BadDataError(f"{source}: the C3D has no POINT parameter group")
    point = c["parameters"]["POINT"]
    n_points = int(c["header"]["points"]["size"])
    points = np.asarray(c["data"]["points"], dtype=float)
    if n_points == 0 or points.ndim != 3 or points.shape[1] == 0 or points.shape[2] == 0:
        raise BadDataError(f"{source}: the C3D holds no 3D points (POINT:USED is 0)")
    first = int(c["header"]["points"]["first_frame"])
    scale = float(_value(point, "SCALE", [-1.0])[0])
    if n_frames is not None and points.shape[2] != n_frames:
        what = "truncated C3D" if points.shape[2] < n_frames else "inconsistent C3D"
        raise BadDataError(
            f"{source}: {what}: {points.shape[2]} frames read, its header promises {n_frames}"
        )
    if points.shape[2] < 2:
        raise BadDataError(f"{source}: need at least 2 frames, the C3D has {points.shape[2]}")

    units = str(_value(point, "UNITS", [""])[0]).strip()
    if units.lower() not in C3D_UNITS:
        raise BadDataError(f"{source}: POINT:UNITS must be mm or m, got {units or '(none)'!r}")
    labels = _labels(point, n_points)  # a label twice is refused only if a marker set uses it

    residuals = np.asarray(c["data"]["meta_points"]["residuals"], dtype=float)
    xyz = points[:3].transpose(2, 1, 0) * C3D_UNITS[units.lower()]
    seen = np.isfinite(xyz).all(-1)
    if residuals.shape == (1, n_points, points.shape[2]):
        seen &= ~(residuals[0].T < 0)
    xyz[~seen] = np.nan

    file_rate = float(_value(point, "RATE", [c["header"]["points"]["frame_rate"]])[0])
    rate, rate_source = _rate(file_rate, fps, source)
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
    trial_start = _trial_start_frame(c["parameters"])
    if trial_start is not None:
        meta["trial_start_frame"] = trial_start
    time_s = fps_grid(0.0, xyz.shape[0], rate, source)
    return MarkerTrack(time_s, labels, xyz, rate, source, rate_source, meta)


def _rate(file_rate: float, fps: float | None, source: str) -> tuple[float, str]:
    """Choose the frame rate (Hz) and say where it came from: ``--fps``, else POINT:RATE."""
    if fps is not None:
        return fps, "--fps"
    if np.isfinite(file_rate) and file_rate > 0:
        return file_rate, "POINT:RATE"
    raise BadDataError(f"{source}: POINT:RATE is {file_rate:g}, not a positive rate; give --fps")


def _trial_start_frame(parameters) -> int | None:
    """Read TRIAL:ACTUAL_START_FIELD (two 16-bit words, low first, as Vicon writes them)."""
    if "TRIAL" not in parameters.keys():
        return None
    trial = parameters["TRIAL"]
    if "ACTUAL_START_FIELD" not in trial.keys():
        return None
    start = np.asarray(trial["ACTUAL_START_FIELD"]["value"], dtype=float).ravel()
    if not start.size:
        return None
    words = [int(w) % 65536 for w in start[:2]]
    return words[0] + (words[1] << 16 if len(words) > 1 else 0)


def _value(group, name: str, default):
    """Return a parameter's value, or ``default`` when the group lacks it or it is empty."""
    if name not in group.keys():
        return default
    value = group[name]["value"]
    return value if len(value) else default


def _labels(point, n_points: int) -> list[str]:
    """POINT:LABELS, LABELS2, ... stripped; points without a label get POINT<k> (from 1)."""
    labels = [str(s).strip() for s in _value(point, "LABELS", [])]
    k = 2
    while f"LABELS{k}" in point.keys():
        labels += [str(s).strip() for s in _value(point, f"LABELS{k}", [])]
        k += 1
    labels = labels[:n_points] + [""] * (n_points - len(labels))
    return [label or f"POINT{k + 1}" for k, label in enumerate(labels)]


def _check_parameters(section: bytes, order: str, source: str) -> dict:
    """Walk the parameter section's chain of groups and parameters (C3D manual, ch. 3).

    Each entry: name length (negative: locked), group id (negative: a group),
    the name, a 2-byte offset to the next entry (0: the last); a parameter then
    has its type (-1 char, 1 byte, 2 int, 4 float), dimensions and data; both
    end with a description. A corrupted entry can make ezc3d loop or crash, so
    every field must stay inside its entry and every parameter must belong to
    a group before ezc3d is given the file. Returns (group, name) -> (type,
    number of values, offset of the data in ``section``).
    """
    end, p = len(section), 4
    groups, members = {}, []
    while p + 2 <= end:
        nchar, gid = struct.unpack_from("bb", section, p)
        if nchar == 0 or gid == 0:
            break
        n = abs(nchar)
        name = section[p + 2 : p + 2 + n]
        if p + 4 + n > end or not all(0x20 < c < 0x7F for c in name):
            raise BadDataError(f"{source}: corrupted C3D parameter section (entry at byte {p})")
        q = p + 2 + n  # the offset field; the next entry starts at q + offset
        (offset,) = struct.unpack_from(order + "H", section, q)
        limit = q + offset if offset else end
        at = q + 2
        if gid > 0:  # a parameter: type, dimensions, data
            if at + 2 > limit:
                at = end + 1
            else:
                kind, ndim = struct.unpack_from("bB", section, at)
                dims = list(section[at + 2 : at + 2 + ndim])
                count = int(np.prod(dims, dtype=np.int64))
                members.append((gid, name, kind, count, at + 2 + ndim))
                at = at + 2 + ndim + abs(kind) * count if kind in (-1, 1, 2, 4) else end + 1
        else:
            groups[-gid] = name.decode()
        if limit > end or at >= limit or at + 1 + section[at] > limit:  # the description too
            raise BadDataError(
                f"{source}: corrupted C3D parameter section ({name.decode()} overruns its entry)"
            )
        if offset == 0:
            break
        p = limit
    orphans = [name.decode() for gid, name, *_ in members if gid not in groups]
    if orphans:
        raise BadDataError(
            f"{source}: corrupted C3D parameter section (parameter {orphans[0]} has no group)"
        )
    return {(groups[g], n.decode()): (kind, count, at) for g, n, kind, count, at in members}


def _check_analog_parameters(params: dict, section: bytes, order: str, source: str) -> None:
    """With analog data, ANALOG:SCALE and OFFSET must give every channel (ezc3d crashes else)."""
    kind, count, at = params.get(("ANALOG", "USED"), (0, 0, 0))
    used = struct.unpack_from(order + "h", section, at)[0] if kind == 2 and count else 0
    for name in ("SCALE", "OFFSET"):
        have = params.get(("ANALOG", name), (0, 0, 0))[1]
        if have < used:
            raise BadDataError(
                f"{source}: C3D with {used} analog channels has {have} ANALOG:{name} values"
            )


def _check_layout(source: str) -> int | None:
    """Refuse a file shorter than its own header says, before ezc3d reads it.

    ezc3d reads what is there: it shortens its copy of the header to the frames
    it found, and it can crash on a file cut inside its parameter section. So
    the header block, the parameter blocks and the data the header promises
    are checked against the bytes on disk. Returns the frame count the header
    gives (None above 65535 frames, where these 16-bit words saturate and the
    count cannot be checked).
    """
    size = os.path.getsize(source)
    with open(source, "rb") as fh:
        head = fh.read(BLOCK_BYTES)
        if len(head) < BLOCK_BYTES or head[1] != 0x50 or head[0] == 0:
            raise BadDataError(f"{source}: not a C3D file (no C3D header block)")
        fh.seek((head[0] - 1) * BLOCK_BYTES)
        params = fh.read(4)
    if len(params) < 4:
        raise BadDataError(f"{source}: truncated C3D: {size} bytes, no parameter section")
    n_blocks, processor = params[2], params[3]
    if processor not in (84, 85, 86):  # Intel, DEC, MIPS
        raise BadDataError(f"{source}: not a C3D file (processor type {processor})")
    if size < (head[0] - 1 + n_blocks) * BLOCK_BYTES:
        raise BadDataError(
            f"{source}: truncated C3D: {size} bytes, its parameter section needs "
            f"{(head[0] - 1 + n_blocks) * BLOCK_BYTES}"
        )
    order = ">" if processor == 86 else "<"
    with open(source, "rb") as fh:
        fh.seek((head[0] - 1) * BLOCK_BYTES)
        section = fh.read(n_blocks * BLOCK_BYTES)
    params = _check_parameters(section, order, source)
    n_points, analog, first, last = struct.unpack(order + "4H", head[2:10])
    if analog:
        _check_analog_parameters(params, section, order, source)
    (data_start,) = struct.unpack(order + "H", head[16:18])
    sign_byte = {84: 15, 85: 13, 86: 12}[processor]  # where the scale's sign bit sits
    integer = not head[sign_byte] & 0x80
    if last >= 65535 or last < first:
        return None
    frames = last - first + 1
    need = (data_start - 1) * BLOCK_BYTES + frames * (4 * n_points + analog) * (2 if integer else 4)
    if data_start > 0 and size < need:
        raise BadDataError(
            f"{source}: truncated C3D: {size} bytes, its header promises {need} ({frames} frames)"
        )
    return frames
