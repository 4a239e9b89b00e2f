"""Rigid fits of marker clusters, and the rebuilding of hidden markers from them.

A least-squares rigid fit (Soderkvist & Wedin; SVD of the weighted
cross-covariance) of each cluster to its rest-window shape, batched over frames,
with missing markers weighted 0; a hidden marker is rebuilt from the fit of the
seen ones while 3 or more are seen. Degenerate clusters and implausible
residuals are refused or flagged.
"""

from __future__ import annotations

import numpy as np

from ..columns import MM_PER_M
from ..errors import BadDataError

MIN_CLUSTER = 3
# Degenerate clusters (checked at the rest pose, and per frame on the markers seen):
# two markers closer than DISTINCT_MM are one marker (a marker ball is >= 4 mm wide);
# a cluster whose centred rest shape (M, 3) has a second singular value below
# MIN_SPREAD_MM is (nearly) collinear, and its rotation about that line is undefined.
DISTINCT_MM = 1.0
MIN_SPREAD_MM = 2.0
# Rigid-fit plausibility. Skin markers on a good cluster fit their rest shape to well
# under 1 mm (soft-tissue motion, camera noise of 0.1-0.5 mm); above WARN_RMS_MM a
# marker is slipping, swapped or mislabelled, and the frames are named. A fit whose
# residual exceeds the cluster's own size (RMS distance of its markers from their
# centroid at rest) explains nothing: those frames are invalid, and a recording where
# most frames are so is refused (the markers are not one rigid body).
WARN_RMS_MM = 2.0


def rigid_fit(reference: np.ndarray, points: np.ndarray, *, min_spread: float = 0.0):
    """Least-squares rotation and translation with points ~ R reference + t, per frame.

    Soderkvist & Wedin (1993): SVD of the weighted cross-covariance of the centred
    clusters, with a sign fix so det R = +1. Missing markers (NaN) get weight 0.

    Parameters
    ----------
    reference : (M, 3) float -- the cluster's reference shape
    points : (T, M, 3) float -- the cluster per frame, NaN where unseen
    min_spread : float, unit of ``reference`` -- a frame whose seen markers have a
        centred reference shape with second singular value <= this (collinear or
        coincident markers: the rotation is undefined) gets NaN

    Returns
    -------
    R : (T, 3, 3); t : (T, 3); rms : (T,) fit residual; n_seen : (T,) int.
    Frames with fewer than 3 markers seen, degenerate ones (``min_spread``) and
    frames whose sums or residual overflow get NaN; LAPACK only ever sees finite
    matrices.
    """
    reference = np.asarray(reference, dtype=float)
    points = np.asarray(points, dtype=float)
    T = points.shape[0]
    ref_ok = np.isfinite(reference).all(-1)
    w = (np.isfinite(points).all(-1) & ref_ok).astype(float)
    n_seen = w.sum(1).astype(int)
    wsum = np.where(n_seen > 0, w.sum(1), 1.0)
    ref = np.where(ref_ok[:, None], reference, 0.0)
    P = np.where(w[..., None] > 0, points, 0.0)
    R = np.full((T, 3, 3), np.nan)
    t = np.full((T, 3), np.nan)
    rms = np.full(T, np.nan)
    with np.errstate(over="ignore", invalid="ignore"):  # huge points: caught as non-finite H
        ref_c = np.einsum("tm,mi->ti", w, ref) / wsum[:, None]
        pts_c = np.einsum("tm,tmi->ti", w, P) / wsum[:, None]
        A = ref[None] - ref_c[:, None]
        B = P - pts_c[:, None]
        H = np.einsum("tm,tmi,tmj->tij", w, A, B)
    ok = (n_seen >= MIN_CLUSTER) & np.isfinite(H).all((1, 2)) & np.isfinite(pts_c).all(1)
    # Second singular value of the seen, centred reference markers: 0 when collinear.
    cov = np.einsum("tm,tmi,tmj->tij", w, A, A)
    spread = np.zeros(T)
    spread[ok] = np.sqrt(np.clip(np.linalg.eigvalsh(cov[ok])[:, 1], 0.0, None))
    ok &= spread > min_spread
    if not ok.any():
        return R, t, rms, n_seen
    U, _, Vt = np.linalg.svd(H[ok])
    d = np.sign(np.linalg.det(np.einsum("tji,tkj->tik", Vt, U)))
    D = np.zeros_like(U)
    D[:, 0, 0] = D[:, 1, 1] = 1.0
    D[:, 2, 2] = np.where(d == 0, 1.0, d)
    R[ok] = np.einsum("tji,tjk,tlk->til", Vt, D, U)
    t[ok] = pts_c[ok] - np.einsum("tij,tj->ti", R[ok], ref_c[ok])
    fitted = np.einsum("tij,mj->tmi", R[ok], ref) + t[ok][:, None]
    with np.errstate(over="ignore"):
        err2 = np.where(w[ok] > 0, np.sum((fitted - P[ok]) ** 2, axis=-1), 0.0)
    rms[ok] = np.sqrt(err2.sum(1) / wsum[ok])
    lost = ~np.isfinite(rms)  # a residual that overflows: the frame is not a fit
    R[lost], t[lost], rms[lost] = np.nan, np.nan, np.nan
    return R, t, rms, n_seen


def check_cluster_shape(ref_mm: np.ndarray, names: list[str], *, source: str) -> None:
    """Refuse a cluster whose rest shape cannot define a rigid body.

    ref_mm : (M, 3) float, mm -- the rest-window mean position of each marker.
    Two markers closer than DISTINCT_MM are refused as coincident; a cluster whose
    centred shape has a second singular value below MIN_SPREAD_MM as collinear.
    """
    gap = np.linalg.norm(ref_mm[:, None] - ref_mm[None], axis=-1)
    i, j = np.triu_indices(len(names), 1)
    close = np.flatnonzero(gap[i, j] < DISTINCT_MM)
    if close.size:
        a, b = i[close[0]], j[close[0]]
        raise BadDataError(
            f"{source}: markers {names[a]!r} and {names[b]!r} coincide at the rest pose "
            f"({gap[a, b]:.3g} mm apart, less than {DISTINCT_MM:g} mm)"
        )
    spread = np.linalg.svd(ref_mm - ref_mm.mean(0), compute_uv=False)[1]
    if spread < MIN_SPREAD_MM:
        raise BadDataError(
            f"{source}: markers {', '.join(names)} are collinear at the rest pose "
            f"(second singular value of the centred cluster {spread:.3g} mm, "
            f"less than {MIN_SPREAD_MM:g} mm): their rotation is undefined"
        )


def cluster_reference(rest_points: np.ndarray, names: list[str], *, source: str) -> np.ndarray:
    """Return a cluster's reference shape: its markers' mean over the rest window.

    Parameters
    ----------
    rest_points : (T_rest, M, 3) float, metres -- the cluster in the rest frames, NaN unseen
    names : list of str -- the M marker names, for messages
    source : str -- the track, for messages

    Returns
    -------
    (M, 3) float, metres -- refused (BadDataError) when a marker is unseen at rest or
    the shape cannot define a rigid body (``check_cluster_shape``)
    """
    ref = rest_mean(rest_points)
    if not np.isfinite(ref).all():
        lost = [n for n, ok in zip(names, np.isfinite(ref).all(1), strict=True) if not ok]
        raise BadDataError(f"{source}: marker {lost[0]!r} is not seen in the rest window")
    check_cluster_shape(ref * MM_PER_M, names, source=source)
    return ref


def rebuild_hidden(points: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rebuild hidden markers of a cluster from its rest shape, where 3 or more are seen.

    In each such frame the seen markers are fitted to the reference shape
    (``rigid_fit``) and a hidden marker is put where that fit carries its
    reference position. The fit then uses the same markers in every frame, so a
    dropout changes the noise a little instead of stepping the pose.

    Parameters
    ----------
    points : (T, M, 3) float, metres -- the cluster per frame, NaN where unseen
    reference : (M, 3) float, metres -- its rest shape

    Returns
    -------
    points : (T, M, 3) float, metres -- a copy with the rebuilt markers filled in
    rebuilt : (T, M) bool -- the samples rebuilt
    """
    seen = np.isfinite(points).all(-1)
    hidden = ~seen & (seen.sum(1) >= MIN_CLUSTER)[:, None]
    out = points.copy()
    rows = np.flatnonzero(hidden.any(1))
    if rows.size == 0:
        return out, hidden
    R, t, _, _ = rigid_fit(reference, points[rows], min_spread=MIN_SPREAD_MM / MM_PER_M)
    model = np.einsum("tij,mj->tmi", R, reference) + t[:, None]
    out[rows] = np.where(hidden[rows][..., None], model, points[rows])
    return out, hidden & np.isfinite(out).all(-1)


def check_fit_rms(
    body: str, rms: np.ndarray, reference: np.ndarray, time_s: np.ndarray, *, source: str
) -> tuple[list[str], np.ndarray]:
    """Judge a cluster's rigid-fit residuals: warn above WARN_RMS_MM, refuse the absurd.

    Parameters
    ----------
    body : str -- "mandible" or "skull", for messages
    rms : (T,) float, metres -- the fit residual per frame (NaN where no fit)
    reference : (M, 3) float, metres -- the cluster's rest shape (its size is the RMS
        distance of its markers from their centroid)
    time_s : (T,) float, seconds

    Returns
    -------
    warnings : list of str -- one line when frames exceed WARN_RMS_MM
    absurd : (T,) bool -- frames whose residual exceeds the cluster's size (invalid)

    Raises
    ------
    BadDataError
        When most fitted frames are absurd: the markers are not one rigid body.
    """
    size_mm = float(np.sqrt(np.mean(np.sum((reference - reference.mean(0)) ** 2, -1)))) * MM_PER_M
    rms_mm = np.where(np.isfinite(rms), rms, 0.0) * MM_PER_M
    fitted = int(np.isfinite(rms).sum())
    absurd = rms_mm > size_mm
    if fitted and absurd.sum() > fitted / 2:
        raise BadDataError(
            f"{source}: the {body} markers do not move as one rigid body: fit residual "
            f"{np.median(rms_mm[np.isfinite(rms)]):.3g} mm (median) exceeds the cluster's own size "
            f"{size_mm:.3g} mm in {int(absurd.sum())} of {fitted} frames; check the marker set"
        )
    high = rms_mm > WARN_RMS_MM
    if not high.any():
        return [], absurd
    k = np.flatnonzero(high)
    line = (
        f"{body} rigid fit residual above {WARN_RMS_MM:g} mm in {k.size} frame(s) "
        f"(max {rms_mm.max():.3g} mm at t = {time_s[np.argmax(rms_mm)]:.3f} s, first "
        f"t = {time_s[k[0]]:.3f} s): a marker slipping or swapped, or head and jaw "
        "markers in one cluster?"
    )
    if absurd.any():
        line += (
            f"; {int(absurd.sum())} frame(s) beyond the cluster's size {size_mm:.3g} mm are invalid"
        )
    return [line], absurd


def rest_mean(values: np.ndarray) -> np.ndarray:
    """Mean over axis 0 of the seen (finite) samples; NaN where none was seen.

    np.nanmean would say "Mean of empty slice" on the terminal for a marker
    never seen at rest; here that marker is NaN, and the caller names it.
    """
    seen = np.isfinite(values)
    n = seen.sum(axis=0)
    total = np.where(seen, values, 0.0).sum(axis=0)
    return np.where(n > 0, total / np.maximum(n, 1), np.nan)
