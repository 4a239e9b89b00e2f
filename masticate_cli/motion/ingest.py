"""Markers in, incisor-point pose out: the first stage of the pipeline.

1. Read a marker track: the CSV of docs/formats.md, a TRC as OpenSim, Vicon or
   Qualisys write it, or a C3D (``formats/csv_track.py``, ``formats/trc.py``,
   ``formats/c3d_track.py``); mm or m. ``--fps`` overrides the file's rate.
   Marker-set names are matched to the labels in full (``Subject:Marker``) or
   by the part after the colon when that is unique (``motion/markerset.py``).
2. Rebuild a hidden marker from its cluster's rest shape while 3 or more of the
   cluster's markers are seen (a rigid fit of the seen ones), so every frame's fit
   uses the same markers and a dropout does not step the pose. Then fill the
   remaining short gaps (up to ``max_gap_s``, cubic spline, flagged); longer gaps
   stay missing and their frames invalid, never invented.
3. Zero-lag Butterworth low-pass (scipy ``butter(..., output="sos")`` +
   ``sosfiltfilt``) on each contiguous run of each coordinate. The design
   frequency is corrected (Winter) so the -3 dB point of the double pass is the
   cutoff asked for: with n the order of one pass,
   tan(pi f_design / fs) = tan(pi f_c / fs) / (sqrt(2) - 1)^(1 / (2 n)).
4. Per frame, a least-squares rigid fit (Soderkvist & Wedin; SVD of the
   weighted cross-covariance) of each cluster to its rest-window shape, batched
   over frames, with missing markers weighted 0. Skull fit removes head motion.
5. The mandible pose in {S}, as the IP pose (P, gamma, beta, alpha).

The steps live in ``formats/`` (the readers), ``motion/markerset.py``,
``motion/filtering.py`` and ``motion/rigid.py``; this module chains them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..columns import FRAME, MAX_ABS_MM, MM_PER_M, POSE_COLUMNS, TIME, VALID, pose_from_si
from ..errors import BadDataError, UsageError
from ..formats.c3d_track import read_c3d
from ..formats.csv_track import AXES, COORD, read_csv_track
from ..formats.tables import table_columns
from ..formats.trc import read_trc
from ..kinematics.rotation import matrix_to_euler
from ..options import check_fps
from ..track import MarkerTrack, PoseTable
from .filtering import (
    DEFAULT_CUTOFF_HZ,
    DEFAULT_FILTER_ORDER,
    DEFAULT_MAX_GAP_S,
    fill_short_gaps,
    lowpass,
)
from .markerset import MarkerSet, read_markerset, resolve_markers
from .rigid import (
    MIN_CLUSTER,
    MIN_SPREAD_MM,
    WARN_RMS_MM,
    check_fit_rms,
    cluster_reference,
    rebuild_hidden,
    rest_mean,
    rigid_fit,
)


def looks_like_marker_track(path: Path) -> bool:
    """Tell a marker track: a .trc or .c3d, or a CSV with <marker>_x/_y/_z and no pose columns."""
    if path.suffix.lower() in (".trc", ".c3d"):
        return True
    if path.suffix.lower() != ".csv" or not path.is_file():
        return False
    try:
        header = table_columns(path)  # skips leading '#' lines (older CSVs' provenance)
    except BadDataError:
        return False
    return not set(POSE_COLUMNS) & set(header) and any(COORD.match(c) for c in header)


def read_track(path: str | Path, *, fps: float | None = None) -> MarkerTrack:
    """Read a marker track by its extension: ``.trc``, ``.c3d``, else a CSV/Parquet table.

    Parameters
    ----------
    path : the file
    fps : Hz, or None; when given it overrides the file's own rate (time column,
        TRC DataRate, C3D POINT:RATE) and the track's ``rate_source`` says "--fps"

    Returns
    -------
    MarkerTrack, with ``rate_source`` and the reader's findings in ``meta``
    (format, units, and for C3D the first frame number and the analog channels ignored).
    """
    check_fps(fps)
    path = Path(path)
    if not path.is_file():
        raise BadDataError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".trc":
        return read_trc(path, fps=fps)
    if suffix == ".c3d":
        return read_c3d(path, fps=fps)
    return read_csv_track(path, fps=fps)


def check_ingest_options(*, max_gap_s: float, order: int, cutoff_hz: float, filter: bool) -> None:
    """Check the ingest options' ranges before any file is read."""
    if not (np.isfinite(max_gap_s) and max_gap_s >= 0):
        raise UsageError(
            f"max_gap_s must be a finite number >= 0 s, got {max_gap_s}", param="max_gap_s"
        )
    if order < 1 or order > 10:
        raise UsageError(f"filter_order must be in 1..10, got {order}", param="filter_order")
    if filter and not (np.isfinite(cutoff_hz) and cutoff_hz > 0):
        raise UsageError(f"cutoff_hz must be a positive number, got {cutoff_hz}", param="cutoff_hz")


def check_marker_values(track: MarkerTrack) -> None:
    """Refuse infinite or implausible coordinates (beyond +-MAX_ABS_MM) from any reader.

    NaN means "not seen" and passes; 1e300 or inf is bad data, named by marker and row.
    """
    with np.errstate(invalid="ignore"):
        bad = ~(np.abs(track.xyz) <= MAX_ABS_MM / MM_PER_M) & ~np.isnan(track.xyz)
    if bad.any():
        row, m, a = np.argwhere(bad)[0]
        raise BadDataError(
            f"{track.source}: marker {track.names[m]!r} row {row} has {AXES[a]} = "
            f"{track.xyz[row, m, a] * MM_PER_M:g} mm, beyond the plausible +-{MAX_ABS_MM:g} mm"
        )


@dataclass
class IngestResult:
    """What ingest produces: the poses, their table, and how they were made.

    Attributes
    ----------
    poses : PoseTable
        The IP poses (T, 6) in m/rad.
    table : DataFrame
        The pose table of docs/formats.md (mm, deg, valid, fit diagnostics).
    settings : dict
        What the provenance records: filter design, gap filling, marker set.
    summary : dict
        Counts for the report: frames, valid frames, filled samples, fit residuals.
    markers : MarkerTrack, optional
        The track after gap filling and low-pass (xyz (T, M, 3) metres).
    warnings : list of str
        One line each: rigid fits beyond the plausible residual, naming the cluster.
    """

    poses: PoseTable
    table: pd.DataFrame
    settings: dict
    summary: dict
    markers: MarkerTrack | None = None
    warnings: list[str] = field(default_factory=list)


def track_to_poses(
    path: str | Path,
    *,
    markers: str | Path | None = None,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    order: int = DEFAULT_FILTER_ORDER,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    fps: float | None = None,
    filter: bool = True,
) -> IngestResult:
    """Turn a marker-track file into the IP pose table (docs/formats.md), with fit diagnostics.

    Reads the track and the marker set, then ``markers_to_poses``.

    Parameters
    ----------
    path : str or Path
        The track: .csv (docs/formats.md), .trc or .c3d; mm or m.
    markers : str or Path, optional
        The marker-set TOML; None gives the bundled sample tracks' set.
    cutoff_hz, order, max_gap_s, filter
        As in ``markers_to_poses`` (Hz; per-pass order; seconds; on/off).
    fps : float, Hz, optional
        Overrides the file's frame rate.

    Returns
    -------
    IngestResult
    """
    check_ingest_options(max_gap_s=max_gap_s, order=order, cutoff_hz=cutoff_hz, filter=filter)
    check_fps(fps)
    track = read_track(path, fps=fps)
    if not track.names:  # an analog-only C3D: nothing to fit (`mastic markers` shows it)
        raise BadDataError(
            f"{path}: the recording holds no 3D points ({track.meta.get('analog', '')})"
        )
    mset = read_markerset(markers)
    return markers_to_poses(
        track, mset, cutoff_hz=cutoff_hz, order=order, max_gap_s=max_gap_s, filter=filter
    )


def markers_to_poses(
    track: MarkerTrack,
    markerset: MarkerSet,
    *,
    cutoff_hz: float = DEFAULT_CUTOFF_HZ,
    order: int = DEFAULT_FILTER_ORDER,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
    filter: bool = True,
) -> IngestResult:
    """Markers in memory -> IP poses: gap filling, zero-lag low-pass, rigid fits.

    Parameters
    ----------
    track : MarkerTrack -- time_s (T,) s, xyz (T, M, 3) metres in the lab, NaN unseen
    markerset : MarkerSet -- which markers are skull and mandible, rest window, IP
    cutoff_hz : float, Hz -- the -3 dB point of the zero-lag Butterworth low-pass
    order : int -- Butterworth order per pass (the double pass has twice it)
    max_gap_s : float, s -- gaps up to this long are filled; longer ones stay missing
    filter : bool -- low-pass the markers (False: the raw data)

    Returns
    -------
    IngestResult -- ``poses`` (PoseTable, SI), ``table`` (the pose table of
    docs/formats.md, mm/deg), settings, summary and the filtered ``markers``.
    """
    check_ingest_options(max_gap_s=max_gap_s, order=order, cutoff_hz=cutoff_hz, filter=filter)
    mset = markerset
    source = track.source
    check_marker_values(track)
    index = resolve_markers(
        track.names, mset.skull + mset.mandible, source=source, markerset=mset.source
    )
    rest = (track.time_s >= mset.rest_s[0]) & (track.time_s <= mset.rest_s[1])
    if rest.sum() < 1:
        raise BadDataError(f"{source}: no frames in the rest window {list(mset.rest_s)} s")
    columns = {
        "mandible": [index[n] for n in mset.mandible],
        "skull": [index[n] for n in mset.skull],
    }
    xyz, rebuilt = track.xyz.copy(), np.zeros(track.xyz.shape[:2], dtype=bool)
    for body, names in (("mandible", mset.mandible), ("skull", mset.skull)):
        if names:
            cols = columns[body]
            ref = cluster_reference(xyz[rest][:, cols], names, source=source)
            xyz[:, cols], rebuilt[:, cols] = rebuild_hidden(xyz[:, cols], ref)
    # A gap cannot be longer than the recording: the cap keeps a huge --max-gap-s finite.
    max_gap = round(float(min(max_gap_s, len(track.time_s) / track.rate_hz) * track.rate_hz))
    xyz, filled = fill_short_gaps(xyz, track.time_s, max_gap)
    design = None
    if filter:
        try:
            xyz, design = lowpass(xyz, track.rate_hz, cutoff_hz=cutoff_hz, order=order)
        except BadDataError as exc:
            raise BadDataError(f"{source}: {exc}") from None

    fits, warnings = {}, []
    absurd = np.zeros(len(track.time_s), dtype=bool)
    for body, names in (("mandible", mset.mandible), ("skull", mset.skull)):
        if names:
            pts = xyz[:, columns[body]]
            ref = cluster_reference(pts[rest], names, source=source)
            fits[body] = rigid_fit(ref, pts, min_spread=MIN_SPREAD_MM / MM_PER_M)
            lines, beyond = check_fit_rms(body, fits[body][2], ref, track.time_s, source=source)
            warnings += lines
            absurd |= beyond
    R_m, t_m, rms_m, seen_m = fits["mandible"]
    if mset.skull:
        R_s, t_s, rms_s, seen_s = fits["skull"]
    else:  # head-fixed data: the lab is the skull frame
        R_s = np.broadcast_to(np.eye(3), R_m.shape)
        t_s = np.zeros_like(t_m)
        rms_s = np.zeros(len(t_m))
        seen_s = np.full(len(t_m), MIN_CLUSTER)

    # Mandible relative to the skull, both from their rest shapes (lab axes).
    R_rel = np.einsum("tji,tjk->tik", R_s, R_m)
    t_rel = np.einsum("tji,tj->ti", R_s, t_m - t_s)
    # The IP: origin of {S} and {M} at the rest pose; skull axes = rows of mset.axes.
    ip = mset.incisor
    P_lab = np.einsum("tij,j->ti", R_rel, ip) + t_rel - ip
    A = mset.axes
    P = P_lab @ A.T
    R = np.einsum("ij,tjk,lk->til", A, R_rel, A)
    valid = np.isfinite(P).all(1) & np.isfinite(R).all((1, 2)) & ~absurd
    X = np.full((len(P), 6), np.nan)
    X[valid, :3] = P[valid]
    X[valid, 3:] = matrix_to_euler(R[valid])

    pose = pose_from_si(X)
    df = pd.DataFrame({TIME: track.time_s, FRAME: np.arange(len(P))})
    for k, c in enumerate(POSE_COLUMNS):
        df[c] = pose[:, k]
    df[VALID] = valid
    df["skull_rms_mm"] = rms_s * MM_PER_M
    df["mandible_rms_mm"] = rms_m * MM_PER_M
    df["skull_markers_seen"] = seen_s
    df["mandible_markers_seen"] = seen_m
    df["gap_filled"] = filled.any(1) | rebuilt.any(1)  # any marker sample not measured
    df["skull_markers_rebuilt"] = rebuilt[:, columns["skull"]].sum(1)
    df["mandible_markers_rebuilt"] = rebuilt[:, columns["mandible"]].sum(1)
    settings = {
        "rate_hz": track.rate_hz,
        "rate_source": track.rate_source,
        "track": track.meta,
        "labels": {n: track.names[k] for n, k in index.items()},
        "filter": design,
        "max_gap_s": max_gap_s,
        "max_gap_frames": max_gap,
        "markerset": {
            "path": mset.source,
            "skull": mset.skull,
            "mandible": mset.mandible,
            "rest_s": list(mset.rest_s),
            "incisor_mm": (mset.incisor * MM_PER_M).tolist(),
            "skull_axes": mset.axes.tolist(),
        },
        "rigid_fit": "Soderkvist & Wedin least squares (SVD), rest-window mean shapes",
        "gap_fill": "hidden markers rebuilt from the cluster's rest shape while 3 or more "
        "are seen; then cubic fill of gaps up to max_gap_s",
        "rms_warn_mm": WARN_RMS_MM,
    }
    summary = {
        "frames": len(df),
        "rate_hz": track.rate_hz,
        "rate_source": track.rate_source,
        "invalid_frames": int((~valid).sum()),
        "filled_samples": int(filled.sum()),
        "rebuilt_samples": int(rebuilt.sum()),
        "mandible_rms_mm_max": float(np.nanmax(df["mandible_rms_mm"], initial=0)),
        "skull_rms_mm_max": float(np.nanmax(df["skull_rms_mm"], initial=0)),
    }
    poses = PoseTable(track.time_s, X, valid, source, {"ingest": settings})
    filtered = MarkerTrack(track.time_s, track.names, xyz, track.rate_hz, source)
    return IngestResult(poses, df, settings, summary, markers=filtered, warnings=warnings)


def skull_frame_markers(track: MarkerTrack, mset: MarkerSet):
    """Express a marker track in the skull frame {S}; also each marker's rest position.

    The skull cluster's rigid fit to its rest-window shape (as in
    ``track_to_poses``) takes out head motion; the IP and the skull axes of the
    marker set then give {S}. So skull markers stay near their rest positions
    and mandible markers move with the mandible: the frame of the OpenSim model
    (ground = {S}), where OpenSim's IK can fit them.

    Returns
    -------
    track : MarkerTrack -- xyz (T, M, 3) metres in {S}; NaN where unseen or where the
        skull fit failed
    rest : (M, 3) float, metres -- each marker's rest-window mean in {S}, the
        reference shape the rigid fits use (NaN for a marker unseen at rest)
    """
    index = resolve_markers(track.names, mset.skull, source=track.source, markerset=mset.source)
    rest_rows = (track.time_s >= mset.rest_s[0]) & (track.time_s <= mset.rest_s[1])
    if not rest_rows.any():
        raise BadDataError(f"{track.source}: no frames in the rest window {list(mset.rest_s)} s")
    ref = rest_mean(track.xyz[rest_rows])  # (M, 3), lab frame at rest
    if mset.skull:
        cols = [index[n] for n in mset.skull]
        R_s, t_s, _, _ = rigid_fit(ref[cols], track.xyz[:, cols])
        xyz_rest = np.einsum("tji,tmj->tmi", R_s, track.xyz - t_s[:, None])
    else:  # head-fixed data: the lab is the skull frame
        xyz_rest = track.xyz
    A, ip = mset.axes, mset.incisor
    xyz = (xyz_rest - ip) @ A.T
    rest = (ref - ip) @ A.T
    return MarkerTrack(track.time_s, track.names, xyz, track.rate_hz, track.source), rest
