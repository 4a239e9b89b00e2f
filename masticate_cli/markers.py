"""What a marker recording holds, and a marker-set skeleton to sort: ``mastic markers``.

Per marker, the share of frames in which it was seen and its longest gap;
for the recording, its format, rate, frames, duration and units. The
template lists every label under ``mandible`` for the user to sort into
skull and mandible (CONTRACT.md, marker set).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from . import __version__
from .outputs import atomic_write
from .track import MarkerTrack, runs

TEMPLATE_REST_S = 0.4  # length of the rest window the template proposes, s


def marker_table(track: MarkerTrack) -> pd.DataFrame:
    """One row per marker: ``marker``, ``seen_pct`` and ``longest_gap_s``.

    A marker is seen in a frame when its three coordinates are finite. The
    longest gap is the longest run of frames without it, in seconds (frames /
    rate): the unit of ``ingest --max-gap-s``, so gaps up to that are filled.
    """
    seen = np.isfinite(track.xyz).all(-1)  # (T, M)
    longest = [max((b - a for a, b in runs(~seen[:, m])), default=0) for m in range(seen.shape[1])]
    return pd.DataFrame(
        {
            "marker": track.names,
            "seen_pct": 100.0 * seen.mean(axis=0),
            "longest_gap_s": np.asarray(longest, dtype=float) / track.rate_hz,
        }
    )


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
    }


def template_toml(track: MarkerTrack) -> str:
    """Write a marker-set TOML with every label under ``mandible``, commented, to be sorted."""
    start = float(track.time_s[0])
    rest = [start, min(start + TEMPLATE_REST_S, float(track.time_s[-1]))]
    # A JSON string is a TOML basic string once DEL (raw in JSON, a control in TOML) is escaped.
    quoted = [json.dumps(n).replace("\x7f", "\\u007f") for n in track.names]
    labels = "".join(f"    {q},\n" for q in quoted)
    return (
        f"# Marker set for {Path(track.source).name}, written by `mastic markers --template`\n"
        f"# (mastic {__version__}). Sort the labels before `mastic ingest --markers`:\n"
        "# - skull: markers fixed to the head (forehead, nasion, a head band), 3 or more;\n"
        "#   leave it [] when the recording is already head-fixed;\n"
        "# - mandible: markers rigid with the mandible (chin, jaw line), 3 or more;\n"
        "# - delete the labels that belong to neither.\n"
        "# A label may be written in full (Subject:Marker) or as Marker alone when unique.\n"
        "skull = []\n"
        f"mandible = [\n{labels}]\n"
        "# Time window (s, on the file's time axis) with the teeth in occlusion:\n"
        "# the reference pose. Check it against the recording.\n"
        f"rest_s = [{round(rest[0], 6)!r}, {round(rest[1], 6)!r}]\n"
        "# The lower incisor point (IP) in the lab frame at the reference pose, mm.\n"
        "incisor_mm = [0.0, 0.0, 0.0]\n"
    )


def write_template(track: MarkerTrack, path: str | Path) -> Path:
    """Write ``template_toml(track)`` atomically (the caller has checked the path)."""
    with atomic_write(path, option="--template") as tmp:
        tmp.write_text(template_toml(track), encoding="utf-8")
    return Path(path)
