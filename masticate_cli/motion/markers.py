"""What a marker recording holds, and a marker-set skeleton to sort: ``mastic markers``.

Per marker, the share of frames in which it was seen, its longest gap and its
mean position (mm) over the first window where every marker is seen; for the
recording, its format, rate, frames, duration, units and the windows where
every marker is seen. The template lists every label under ``mandible`` for
the user to sort into skull and mandible, with every key explained and its
rest window where every marker is seen (docs/recording.md).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..columns import MM_PER_M
from ..outputs import atomic_write
from ..track import MarkerTrack, runs

TEMPLATE_REST_S = 0.4  # length of the rest window the template proposes, s


def complete_windows(track: MarkerTrack) -> list[tuple[float, float]]:
    """Return the windows (start_s, end_s) where every marker is seen, in time order.

    A window runs from its first frame's time to its last frame's; a single
    frame gives a window of zero length.
    """
    whole = np.isfinite(track.xyz).all((1, 2))
    t = track.time_s
    return [(float(t[a]), float(t[b - 1])) for a, b in runs(whole)]


def rest_window(track: MarkerTrack) -> tuple[float, float] | None:
    """Propose a rest window: the first TEMPLATE_REST_S where every marker is seen.

    The first complete window that lasts TEMPLATE_REST_S, cut to that length; if
    none lasts so long, the longest. None when no frame sees every marker.
    """
    windows = complete_windows(track)
    if not windows:
        return None
    long = [w for w in windows if w[1] - w[0] >= TEMPLATE_REST_S]
    start, end = long[0] if long else max(windows, key=lambda w: w[1] - w[0])
    return start, min(end, start + TEMPLATE_REST_S)


def marker_table(track: MarkerTrack) -> pd.DataFrame:
    """One row per marker: ``marker``, ``seen_pct``, ``longest_gap_s``, ``x/y/z_mm``.

    A marker is seen in a frame when its three coordinates are finite. The
    longest gap is the longest run of frames without it, in seconds (frames /
    rate): the unit of ``ingest --max-gap-s``, so gaps up to that are filled.
    The position is the mean over ``rest_window`` (lab frame, mm; NaN when no
    frame sees every marker): what ``incisor_mm`` and ``skull_axes`` are read against.
    """
    seen = np.isfinite(track.xyz).all(-1)  # (T, M)
    longest = [max((b - a for a, b in runs(~seen[:, m])), default=0) for m in range(seen.shape[1])]
    mean = np.full((len(track.names), 3), np.nan)
    window = rest_window(track)
    if window is not None:
        rows = (track.time_s >= window[0]) & (track.time_s <= window[1])
        mean = track.xyz[rows].mean(axis=0) * MM_PER_M
    table = pd.DataFrame(
        {
            "marker": track.names,
            "seen_pct": 100.0 * seen.mean(axis=0),
            "longest_gap_s": np.asarray(longest, dtype=float) / track.rate_hz,
        }
    )
    for k, axis in enumerate("xyz"):
        table[f"{axis}_mm"] = mean[:, k]
    return table


def recording_summary(track: MarkerTrack) -> dict:
    """Format, units, rate (and where it came from), frames, start and duration (s)."""
    meta = dict(track.meta)
    fmt = meta.get("format", "?")
    if "storage" in meta:
        fmt = f"{fmt} ({meta['storage']} storage)"
    return {
        "input": track.source,
        "format": fmt,
        "units": meta.get("units", "?"),
        "rate_hz": float(track.rate_hz),
        "rate_source": track.rate_source,
        "frames": len(track.time_s),
        "start_s": float(track.time_s[0]),
        "duration_s": len(track.time_s) / float(track.rate_hz),
        "markers": len(track.names),
        "reader": meta,
        "complete_windows_s": complete_windows(track),
        "rest_window_s": rest_window(track),
    }


def template_toml(track: MarkerTrack) -> str:
    """Write a marker-set TOML with every label under ``mandible``, commented, to be sorted.

    Every key is explained; ``rest_s`` is the first window where every marker is
    seen (``rest_window``), so the set runs as written once the labels are sorted.
    """
    window = rest_window(track)
    if window is None:  # nothing to propose: the user must find one
        start = float(track.time_s[0])
        window = (start, min(start + TEMPLATE_REST_S, float(track.time_s[-1])))
        rest_note = "# No frame of this recording sees every marker: choose the window yourself.\n"
    else:
        rest_note = "# Proposed: the first 0.4 s in which every marker is seen.\n"
    # A JSON string is a TOML basic string once DEL (raw in JSON, a control in TOML) is escaped.
    quoted = [json.dumps(n).replace("\x7f", "\\u007f") for n in track.names]
    labels = "".join(f"    {q},\n" for q in quoted)
    return (
        f"# Marker set for {Path(track.source).name}, written by `mastic markers --template`\n"
        f"# (mastic {__version__}). `mastic markers` prints each marker's mean position\n"
        "# (mm, lab frame) over the rest window: use it to sort the labels and place the IP.\n"
        "# A label may be written in full (Subject:Marker) or as Marker alone when unique.\n"
        "# See docs/recording.md.\n"
        "\n"
        "# skull: 3 or more markers fixed to the head (forehead, nasion, a head band). Head\n"
        "# motion is taken out through them. Leave it [] when the recording is head-fixed.\n"
        "skull = []\n"
        "\n"
        "# mandible: 3 or more markers rigid with the mandible (chin, jaw line, a clutch).\n"
        "# Every label is listed here: move the head markers to skull and delete the\n"
        "# labels of neither (a pointer, a reference on the table).\n"
        f"mandible = [\n{labels}]\n"
        "\n"
        "# rest_s: [start, end] seconds on the file's time axis with the teeth in occlusion:\n"
        "# the reference pose, where {S} and {M} coincide. Every cluster marker must be\n"
        "# seen in it.\n"
        f"{rest_note}"
        f"rest_s = [{round(window[0], 6)!r}, {round(window[1], 6)!r}]\n"
        "\n"
        "# incisor_mm: the lower incisor point (IP) in the lab frame at the reference pose,\n"
        "# mm: the origin of {S}. With `ingest --landmarks LANDMARKS.toml` (mastic\n"
        "# calibrate) the incisor landmark replaces it.\n"
        "incisor_mm = [0.0, 0.0, 0.0]\n"
        "\n"
        "# skull_axes: the skull's x (anterior), y (subject's left), z (superior) as rows, in\n"
        "# lab coordinates at the reference pose. Default: the lab's own axes. For a lab\n"
        "# with Y up, the subject facing the lab's +X (then Z points to the subject's right):\n"
        "# skull_axes = [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]\n"
        "skull_axes = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]\n"
    )


def write_template(track: MarkerTrack, path: str | Path) -> Path:
    """Write ``template_toml(track)`` atomically (the caller has checked the path)."""
    with atomic_write(path, option="--template") as tmp:
        tmp.write_text(template_toml(track), encoding="utf-8")
    return Path(path)
