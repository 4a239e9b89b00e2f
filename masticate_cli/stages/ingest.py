"""``mastic ingest``: marker track -> 7 Hz low-pass -> rigid fits -> pose table."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..columns import MM_PER_M, POSE_COLUMNS, TIME, VALID
from ..formats.tables import write_table
from ..motion.ingest import (
    check_ingest_options,
    markers_to_poses,
    read_track,
    skull_frame_markers,
    track_to_poses,
)
from ..motion.markerset import read_markerset
from ..options import IngestOptions, resolve
from ..outputs import MARKER_FORMATS, POSE_FORMATS, TABLE_FORMATS, check_outputs
from ..provenance import provenance
from ..resources import sample_track
from .report import Report


def run(
    input_path: str | Path | None,
    output_path: str | Path,
    options: IngestOptions | None = None,
    *,
    command: str = "mastic ingest",
    **changes,
) -> Report:
    """Marker track -> pose table, with the filter and fit settings in its metadata.

    Parameters
    ----------
    input_path : path or None
        Marker track (CSV, TRC or C3D); None: the bundled chewing track.
    output_path : path
        Pose table: .parquet, .csv or OpenSim .mot (mm, deg).
    options : IngestOptions, optional
        The settings; ``changes`` (keyword arguments named as its fields) override them.
        ``markers_out`` (.trc or .csv, mm) also writes the gap-filled, filtered
        markers, in the lab frame or (``markers_frame="skull"``) in {S}, the frame
        of the ``mastic osim`` model, where OpenSim's IK can fit them.
    command : str
        The command recorded in the provenance.

    Returns
    -------
    Report
        ``summary``: frames, rate, invalid frames, fit rms (mm) and the filter settings.
    """
    opts = resolve(IngestOptions, options, changes)
    input_path = Path(input_path) if input_path is not None else sample_track("chewing")
    check_outputs(
        {
            "-o": output_path,
            "--markers-out": opts.markers_out,
            "--landmarks-out": opts.landmarks_out,
        },
        inputs=[input_path, opts.markers, opts.landmarks],
        formats={
            "-o": POSE_FORMATS,
            "--markers-out": MARKER_FORMATS,
            "--landmarks-out": TABLE_FORMATS,
        },
    )
    result, at_rest = _poses(input_path, opts)
    meta = provenance(
        command,
        {"input": input_path, "output": output_path, **asdict(opts)},
        ingest=result.settings,
    )
    outputs = [write_table(result.table, output_path, meta)]
    if opts.landmarks_out is not None:
        from ..motion.landmarks import landmark_paths

        content = {"content": "landmark trajectories in {S}"}
        lm = landmark_paths(result.poses, at_rest)
        outputs.append(write_table(lm, opts.landmarks_out, meta | content))
    if opts.markers_out is not None:
        from ..formats.opensim import marker_frame

        track = result.markers
        if opts.markers_frame == "skull":
            track, _ = skull_frame_markers(track, read_markerset(opts.markers))
        frame = marker_frame(track.time_s, track.names, track.xyz)
        content = {"content": "filtered markers", "markers_frame": opts.markers_frame}
        outputs.append(write_table(frame, opts.markers_out, meta | content))
    return Report(
        outputs,
        {"input": str(input_path), **result.summary, "filter": result.settings["filter"]},
        warnings=track_warnings(result.settings["track"], input_path)
        + result.warnings
        + setup_warnings(result),
    )


def track_warnings(meta: dict, source) -> list[str]:
    """Say what the reader had to assume: frames a TRC's times skip (missing, treated as gaps)."""
    missing = meta.get("missing_frames") or 0
    if not missing:
        return []
    return [
        f"{source}: its times skip {missing} frame(s) of the DataRate grid; they are "
        "missing frames, filled as gaps up to --max-gap-s, else invalid"
    ]


def _poses(input_path: Path, opts: IngestOptions):
    """Ingest the track; with ``landmarks``, the IP from the incisor landmark.

    Returns the ``IngestResult`` and the landmarks at rest in {S} (name -> (body,
    (3,) metres); empty without ``landmarks``).
    """
    knobs = dict(cutoff_hz=opts.cutoff_hz, order=opts.filter_order, max_gap_s=opts.max_gap_s)
    if opts.landmarks is None:
        result = track_to_poses(
            input_path, markers=opts.markers, fps=opts.fps, filter=opts.filter, **knobs
        )
        return result, {}
    from ..motion.landmarks import read_landmarks, with_landmarks

    check_ingest_options(**knobs, filter=opts.filter)
    lms = read_landmarks(opts.landmarks)
    track = read_track(input_path, fps=opts.fps)
    mset, at_rest = with_landmarks(lms, track, read_markerset(opts.markers))
    result = markers_to_poses(track, mset, filter=opts.filter, **knobs)
    result.settings["landmarks"] = {
        "path": str(opts.landmarks),
        "at_rest_mm": {n: (q * 1000.0).tolist() for n, (_b, q) in at_rest.items()},
    }
    return result, at_rest


# The incisor lies within a jaw's reach of the mandible's markers (a chin or clutch
# cluster is 50-150 mm from it); farther, the IP is a placeholder or in other units.
MAX_IP_DISTANCE_MM = 250.0
# Within the rest window the jaw is still, in occlusion: the pose is its reference.
# Skin-marker noise moves it by tenths of a mm and deg; more is a window in motion.
REST_STILL_MM, REST_STILL_DEG = 1.0, 1.0


def setup_warnings(result) -> list[str]:
    """Flag a marker set whose IP or rest window cannot be right (docs/recording.md).

    - the IP (``incisor_mm``, or the incisor landmark) farther than
      ``MAX_IP_DISTANCE_MM`` from the mandible markers' centre at rest;
    - a rest window in which the pose moves more than ``REST_STILL_MM`` or
      ``REST_STILL_DEG`` (the jaw was not still there).
    """
    ms = result.settings["markerset"]
    lo, hi = ms["rest_s"]
    warnings = []
    track = result.markers
    rest = (track.time_s >= lo) & (track.time_s <= hi)
    index = [track.names.index(result.settings["labels"][n]) for n in ms["mandible"]]
    points = track.xyz[rest][:, index].reshape(-1, 3)
    points = points[np.isfinite(points).all(axis=1)]
    if len(points):
        distance = np.linalg.norm(points.mean(axis=0) * MM_PER_M - np.asarray(ms["incisor_mm"]))
        if distance > MAX_IP_DISTANCE_MM:
            warnings.append(
                f"the incisor point {_mm(ms['incisor_mm'])} mm lies {distance:.0f} mm from the "
                f"mandible markers at rest (more than {MAX_IP_DISTANCE_MM:g} mm): is incisor_mm "
                "a placeholder? Give it in lab mm at rest, or --landmarks"
            )
    table = result.table
    window = table[(table[TIME] >= lo) & (table[TIME] <= hi) & table[VALID]]
    if len(window) > 1 and not warnings:  # a wrong IP levers any rotation into translation
        pose = window[list(POSE_COLUMNS)].to_numpy()
        spread = pose.max(axis=0) - pose.min(axis=0)
        mm, deg = float(spread[:3].max()), float(spread[3:].max())
        if mm > REST_STILL_MM or deg > REST_STILL_DEG:
            warnings.append(
                f"the rest window {lo:g}-{hi:g} s is not still: the jaw moves {mm:.1f} mm and "
                f"{deg:.1f} deg within it (more than {REST_STILL_MM:g} mm or {REST_STILL_DEG:g} "
                "deg); every pose is relative to it: choose rest_s in occlusion, at rest"
            )
    return warnings


def _mm(values) -> str:
    return "[" + ", ".join(f"{v:g}" for v in values) + "]"
