"""C3D marker files in: what every motion-capture system exports, as a marker track.

The bytes are parsed by ``formats.c3d`` (the C3D specification, in Python:
Intel, DEC and SGI/MIPS files, integer and float storage), which never
crashes or hangs on a damaged file; this module turns its points into a
``MarkerTrack``. Only the 3D points are read; analog channels (force plates,
EMG) are counted and named in the metadata, not read.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..columns import MM_PER_M
from ..errors import BadDataError
from ..track import MarkerTrack, fps_grid
from .c3d import C3DContents, PointLayout, parse, point_layout, point_words

C3D_UNITS = {"mm": 1.0 / MM_PER_M, "m": 1.0}
# Units spelled out, as some writers do ("meters"), or cut to the parameter's width ("mete").
UNIT_WORDS = {"millimeters": "mm", "millimetres": "mm", "meters": "m", "metres": "m"}
DEFAULT_UNITS = "mm"  # the C3D convention when POINT:UNITS is missing or empty
# A frame rate outside this range is a damaged word, not a camera (Hz).
PLAUSIBLE_RATE_HZ = (1e-3, 1e6)


def read_c3d(path: str | Path, *, fps: float | None = None) -> MarkerTrack:
    """Read a C3D file's 3D points as a marker track.

    Parameters
    ----------
    path : the .c3d file
    fps : Hz, or None; overrides POINT:RATE when given

    Returns
    -------
    MarkerTrack
        Time 0 at the first stored frame; labels from POINT:LABELS (then
        LABELS2, LABELS3, ... for files of more than 255 points), stripped;
        xyz (T, M, 3) in metres with NaN where a point is not seen (its fourth
        word negative, or a NaN coordinate). M may be 0 (an analog-only file).
        ``meta`` holds the processor, storage, units (and where they came
        from), the frame count's source, the file's first frame number and the
        analog channels.

    Raises
    ------
    BadDataError
        Not a C3D, truncated, header and parameters that contradict each other,
        units other than mm or m, a rate that is not a camera's, or an infinite
        coordinate in a point that is seen.
    """
    source = str(path)
    try:
        buffer = Path(path).read_bytes()
    except OSError as exc:
        raise BadDataError(f"{source}: cannot read the file ({exc.strerror or exc})") from None
    contents = _parse(buffer, source)
    layout = _layout(contents, source)
    units, units_note = _units(contents, source)
    xyz = _points(contents, layout, source) * C3D_UNITS[units]
    labels, encoding = _labels(contents, layout.points, source)
    file_rate = _file_rate(contents, source)
    rate, rate_source = _rate(file_rate, fps, source)
    meta = _meta(contents, layout, units, file_rate)
    meta.update(units_note)
    if encoding != "utf-8":
        meta["labels_encoding"] = f"{encoding} (the labels are not UTF-8)"
    time_s = fps_grid(0.0, xyz.shape[0], rate, source)
    return MarkerTrack(time_s, labels, xyz, rate, source, rate_source, meta)


def _parse(buffer: bytes, source: str) -> C3DContents:
    try:
        return parse(buffer, source)
    except BadDataError as exc:
        raise _named(exc, source) from None


def _layout(contents: C3DContents, source: str) -> PointLayout:
    try:
        return point_layout(contents, source)
    except BadDataError as exc:
        raise _named(exc, source) from None


def _named(exc: BadDataError, source: str) -> BadDataError:
    """Return the error with the file's name in front, once."""
    text = str(exc)
    return exc if text.startswith(source + ":") else BadDataError(f"{source}: {text}")


def _points(contents: C3DContents, layout: PointLayout, source: str) -> np.ndarray:
    """(T, M, 3) coordinates in the file's units, NaN where a point is not seen."""
    words = point_words(contents, layout)
    xyz = words[..., :3] * layout.scale if layout.integer else words[..., :3]
    # The fourth word is negative for a point not seen; for float storage its sign
    # bit decides, as the residual half-word that ezc3d reads is negative.
    unseen = np.signbit(words[..., 3])
    bad = np.isinf(xyz).any(-1) & ~unseen
    if bad.any():
        frame, point = np.argwhere(bad)[0]
        raise BadDataError(
            f"{source}: the C3D has an infinite coordinate (point {point + 1}, frame "
            f"{frame + 1}; {int(bad.sum())} in all): not a position"
        )
    xyz[unseen | ~np.isfinite(xyz).all(-1)] = np.nan
    return xyz


def _units(contents: C3DContents, source: str) -> tuple[str, dict]:
    """POINT:UNITS (mm or m), and a note when the C3D default (mm) was used."""
    if contents.header.points == 0:
        return DEFAULT_UNITS, {}
    try:
        values = contents.strings("POINT", "UNITS")
    except BadDataError as exc:
        raise _named(exc, source) from None
    texts = {_decode(v)[0].strip().lower() for v in values or []}
    if len(texts) > 1:  # one string per point is allowed (Optotrak), but the same one
        shown = ", ".join(sorted(map(repr, texts))[:3])
        raise BadDataError(f"{source}: POINT:UNITS holds different units ({shown}, ...)")
    text = texts.pop() if texts else ""
    if not text:
        how = "missing" if values is None else "empty"
        return DEFAULT_UNITS, {"units_source": f"C3D default (POINT:UNITS {how})"}
    if text in C3D_UNITS:
        return text, {"units_source": "POINT:UNITS"}
    spelled = [u for word, u in UNIT_WORDS.items() if len(text) >= 4 and word.startswith(text)]
    if not spelled:
        raise BadDataError(f"{source}: POINT:UNITS must be mm or m, got {text!r}")
    return spelled[0], {"units_source": f"POINT:UNITS {text!r}, read as {spelled[0]}"}


def _decode(raw: bytes) -> tuple[str, str]:
    """Decode a blank- or NUL-padded C3D string: UTF-8, else Latin-1 (any byte is a character)."""
    raw = raw.rstrip(b" \0")
    try:
        return raw.decode("utf-8"), "utf-8"
    except UnicodeDecodeError:
        return raw.decode("latin-1"), "latin-1"


def _labels(contents: C3DContents, n_points: int, source: str) -> tuple[list[str], str]:
    """POINT:LABELS, LABELS2, ... stripped; unlabelled points are POINT<k> (from 1)."""
    raw: list[bytes] = []
    for key, p in contents.parameters.items():
        if key[0] == "POINT" and key[1].startswith("LABELS") and len(p.dims) not in (1, 2):
            raise BadDataError(
                f"{source}: POINT:{key[1]} has {len(p.dims)} dimensions; labels have 1 or 2"
            )
    try:
        raw += contents.strings("POINT", "LABELS") or []
        k = 2
        while contents.has("POINT", f"LABELS{k}"):
            raw += contents.strings("POINT", f"LABELS{k}") or []
            k += 1
    except BadDataError as exc:
        raise _named(exc, source) from None
    decoded = [_decode(r) for r in raw[:n_points]]
    labels = [text.strip() for text, _ in decoded] + [""] * (n_points - len(decoded))
    encoding = "latin-1" if any(e == "latin-1" for _, e in decoded) else "utf-8"
    return [label or f"POINT{k + 1}" for k, label in enumerate(labels)], encoding


def _file_rate(contents: C3DContents, source: str) -> float:
    """POINT:RATE, else the header's rate (Hz)."""
    try:
        values = contents.numbers("POINT", "RATE")
    except BadDataError as exc:
        raise _named(exc, source) from None
    return float(values[0]) if values is not None and values.size else contents.header.rate_hz


def _rate(file_rate: float, fps: float | None, source: str) -> tuple[float, str]:
    """Choose the frame rate (Hz) and say where it came from: ``--fps``, else POINT:RATE."""
    if fps is not None:
        return fps, "--fps"
    low, high = PLAUSIBLE_RATE_HZ
    if math.isfinite(file_rate) and low <= file_rate <= high:
        return file_rate, "POINT:RATE"
    raise BadDataError(
        f"{source}: POINT:RATE is {file_rate:g} Hz, not a frame rate "
        f"({low:g} to {high:g} Hz); give --fps"
    )


def _meta(contents: C3DContents, layout: PointLayout, units: str, file_rate: float) -> dict:
    """Gather what the reader found, for the provenance and ``mastic markers``."""
    h = contents.header
    channels = _analog_channels(contents)
    meta = {
        "format": "C3D",
        "processor": {84: "Intel", 85: "DEC", 86: "SGI/MIPS"}[h.processor],
        "storage": "integer" if layout.integer else "float",
        "point_scale": layout.scale,
        "units": units,
        "point_rate_hz": file_rate,
        "first_frame": h.first_frame,
        "frames_source": layout.frames_source,
        "analog": _analog_note(layout.points, channels),
        "analog_channels_ignored": len(channels),
        "analog_labels": channels,
    }
    if layout.header_frames != layout.frames:
        meta["header_frames"] = layout.header_frames
    if contents.notes:
        meta["parameters_skipped"] = contents.notes
    trial_start = _trial_start_frame(contents)
    if trial_start is not None:
        meta["trial_start_frame"] = trial_start
    return meta


def _analog_note(points: int, channels: list[str]) -> str:
    """Describe the analog channels in one line, for ``mastic markers``."""
    names = ", ".join(channels[:8]) + (", ..." if len(channels) > 8 else "")
    listed = f": {names}" if channels else ""
    if points == 0:
        return f"0 points (an analog-only file); {len(channels)} analog channels, not read{listed}"
    return f"{len(channels)} analog channels ignored (only 3D points are read){listed}"


def _analog_channels(contents: C3DContents) -> list[str]:
    """Return the analog channels' labels (ANALOG:LABELS, LABELS2, ...): ANALOG:USED of them."""
    try:
        used = contents.numbers("ANALOG", "USED", unsigned=True)
        n = int(used[0]) if used is not None and used.size else 0
        raw = contents.strings("ANALOG", "LABELS") or []
        k = 2
        while contents.has("ANALOG", f"LABELS{k}"):
            raw += contents.strings("ANALOG", f"LABELS{k}") or []
            k += 1
    except BadDataError:  # the analogs are not read: a damaged analog parameter is no matter
        return []
    labels = [_decode(r)[0].strip() for r in raw[:n]]
    return [label or f"ANALOG{k + 1}" for k, label in enumerate(labels + [""] * (n - len(labels)))]


def _trial_start_frame(contents: C3DContents) -> int | None:
    """Read TRIAL:ACTUAL_START_FIELD (two 16-bit words, low first, as Vicon writes them)."""
    try:
        start = contents.numbers("TRIAL", "ACTUAL_START_FIELD", unsigned=True)
    except BadDataError:
        return None
    if start is None or not start.size:
        return None
    words = [int(w) for w in start[:2]]
    return words[0] + (words[1] << 16 if len(words) > 1 else 0)
