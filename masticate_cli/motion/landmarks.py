"""Landmarks digitised with a pointer: ``mastic calibrate`` and ``ingest --landmarks``.

A protocol (TOML) names the marker set, the pointer and its pivot trial, and one
hold per landmark. Calibration:

1. pivot-calibrate the pointer (``pivot.py``): its tip in its own frame;
2. in each hold, put the tip in the frame of the landmark's cluster (mandible or
   skull) frame by frame, find the still part (given, or by the rule of
   ``still_window``) and take the median there; the median absolute deviation
   (MAD) is kept as the digitising noise.

A cluster's frame is its markers' shape in the first hold that uses it, centred
at their centroid. A recording then fits that shape to its own rest window,
which carries each landmark into the recording's lab frame at rest
(``landmarks_at_rest``), and from there into {S}; ``landmark_paths`` moves the
mandible's landmarks with the poses.
"""

from __future__ import annotations

import json
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .. import __version__
from ..columns import MAX_ABS_MM, MM_PER_M, TIME, VALID
from ..errors import BadDataError
from ..outputs import atomic_write
from ..track import MarkerTrack, PoseTable
from .holds import MAX_HOLD_MAD_MM, check_window, still_window
from .ingest import read_track
from .markerset import MarkerSet, read_markerset, resolve_markers
from .pivot import PivotFit, pivot_calibrate, pointer_shape, tip_positions
from .rigid import MIN_CLUSTER, WARN_RMS_MM, check_cluster_shape, rest_mean, rigid_fit

BODIES = ("mandible", "skull")
INCISOR = "incisor"  # the landmark that is the IP
PROTOCOL_KEYS = ("markers", "pointer", "landmark")
POINTER_KEYS = ("markers", "pivot")
LANDMARK_KEYS = ("name", "body", "trial", "window_s")


@dataclass
class Landmark:
    """One digitised landmark.

    Attributes
    ----------
    name : str
    body : str -- "mandible" or "skull": the cluster it is rigid with
    position : (3,) float, metres -- in the cluster's frame
    noise : (3,) float, metres -- MAD of the tip over the still part, per axis
    window_s : (float, float), seconds -- the still part of the hold
    trial : str -- the hold's recording
    frames : int -- frames in the still part
    """

    name: str
    body: str
    position: np.ndarray
    noise: np.ndarray
    window_s: tuple[float, float]
    trial: str
    frames: int


@dataclass
class LandmarkSet:
    """A calibration (LANDMARKS.toml, read or made), SI.

    Attributes
    ----------
    landmarks : list of Landmark
    clusters : dict of str to (list of str, (M, 3) float metres)
        Per body, its marker names and their shape in the cluster's frame. A
        skull with no markers (head-fixed data) has none: its frame is the lab's.
    pivot : PivotFit or None
        The pointer's calibration (None for landmarks given in lab coordinates).
    source : str
    """

    landmarks: list[Landmark]
    clusters: dict = field(default_factory=dict)
    pivot: PivotFit | None = None
    source: str = "<arrays>"

    def names(self) -> list[str]:
        """Return the landmark names, in order."""
        return [lm.name for lm in self.landmarks]


# ------------------------------------------------------------------ the protocol


@dataclass
class Protocol:
    """A calibration protocol (TOML), read: paths resolved against its folder."""

    markerset: MarkerSet
    pointer: list[str]
    pivot: Path
    landmarks: list[dict]
    source: str


def read_protocol(path: str | Path) -> Protocol:
    """Read a calibration protocol (see ``docs/recording.md``); every key is checked.

    Raises
    ------
    BadDataError
        Unreadable TOML, an unknown or missing key, a body neither mandible nor
        skull, a trial that does not exist, a landmark named twice.
    """
    path = Path(path)
    source = str(path)
    doc = _toml(path, f"protocol {source}")
    _known(doc, PROTOCOL_KEYS, f"protocol {source}")
    for key in PROTOCOL_KEYS:
        if key not in doc:
            raise BadDataError(f"protocol {source}: {key!r} is missing")
    base = path.parent
    mset = read_markerset(_existing(base, doc["markers"], source, "markers"))
    pointer = doc["pointer"]
    if not isinstance(pointer, dict):
        raise BadDataError(f"protocol {source}: [pointer] must be a table")
    _known(pointer, POINTER_KEYS, f"protocol {source}: [pointer]")
    names = pointer.get("markers")
    if (
        not isinstance(names, list)
        or len(names) < MIN_CLUSTER
        or not all(isinstance(n, str) and n for n in names)
    ):
        raise BadDataError(
            f"protocol {source}: [pointer] markers must list {MIN_CLUSTER} or more marker names"
        )
    pivot = _existing(base, pointer.get("pivot"), source, "[pointer] pivot")
    items = doc["landmark"]
    if not isinstance(items, list) or not items:
        raise BadDataError(f"protocol {source}: [[landmark]] must list one or more landmarks")
    landmarks = [_landmark_entry(item, base, source) for item in items]
    seen = [lm["name"] for lm in landmarks]
    twice = [n for k, n in enumerate(seen) if n in seen[:k]]
    if twice:
        raise BadDataError(f"protocol {source}: landmark {twice[0]!r} is named twice")
    return Protocol(mset, names, pivot, landmarks, source)


def _landmark_entry(item, base: Path, source: str) -> dict:
    if not isinstance(item, dict):
        raise BadDataError(f"protocol {source}: each [[landmark]] must be a table")
    _known(item, LANDMARK_KEYS, f"protocol {source}: [[landmark]]")
    name = item.get("name")
    if not isinstance(name, str) or not name.replace("_", "").isalnum():
        raise BadDataError(
            f"protocol {source}: landmark name must be letters, digits and _, got {name!r}"
        )
    body = item.get("body")
    if body not in BODIES:
        raise BadDataError(
            f"protocol {source}: landmark {name!r} body must be mandible or skull, got {body!r}"
        )
    window = item.get("window_s")
    if window is not None and not (
        isinstance(window, list)
        and len(window) == 2
        and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in window)
        and window[0] < window[1]
    ):
        raise BadDataError(
            f"protocol {source}: landmark {name!r} window_s must be [start, end] seconds, "
            f"got {window!r}"
        )
    trial = _existing(base, item.get("trial"), source, f"landmark {name!r} trial")
    return {"name": name, "body": body, "trial": trial, "window_s": window}


def _toml(path: Path, what: str) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise BadDataError(f"{what}: cannot read ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise BadDataError(f"{what}: not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise BadDataError(f"{what}: not valid TOML ({exc})") from None


def _known(doc: dict, keys: tuple, what: str) -> None:
    unknown = [k for k in doc if k not in keys]
    if unknown:
        raise BadDataError(f"{what}: {unknown[0]!r} is not a key here (known: {', '.join(keys)})")


def _existing(base: Path, value, source: str, key: str) -> Path:
    if not isinstance(value, str) or not value:
        raise BadDataError(f"protocol {source}: {key} must be a file name, got {value!r}")
    path = base / value
    if not path.is_file():
        raise BadDataError(f"protocol {source}: {key} {value!r}: no such file ({path})")
    return path


# ------------------------------------------------------------------ calibration


def calibrate(protocol: str | Path | Protocol, *, fps: float | None = None) -> LandmarkSet:
    """Pivot-calibrate the pointer and digitise every landmark of a protocol.

    Parameters
    ----------
    protocol : path or Protocol
        The calibration protocol (TOML).
    fps : float or None, Hz
        Frame rate of trials without times (a ``frame`` column), or overriding theirs.

    Returns
    -------
    LandmarkSet
        Positions relative to each landmark's cluster, noise, and the pivot fit.
    """
    proto = protocol if isinstance(protocol, Protocol) else read_protocol(protocol)
    pivot_track = read_track(proto.pivot, fps=fps)
    points = _markers(pivot_track, proto.pointer, proto.markerset.source, "pointer")
    fit = pivot_calibrate(points, proto.pointer, source=pivot_track.source)
    clusters: dict = {}
    landmarks = [_digitise(entry, proto, fit, clusters, fps) for entry in proto.landmarks]
    return LandmarkSet(landmarks, clusters, fit, proto.source)


def _markers(track: MarkerTrack, names: list[str], markerset: str, what: str) -> np.ndarray:
    """(T, M, 3) metres: the named markers of a trial (resolved as ingest resolves them)."""
    index = resolve_markers(track.names, names, source=track.source, markerset=markerset)
    return track.xyz[:, [index[n] for n in names]]


def _digitise(entry: dict, proto: Protocol, fit: PivotFit, clusters: dict, fps) -> Landmark:
    """One hold: the tip in the cluster's frame over the still part, median and MAD."""
    track = read_track(entry["trial"], fps=fps)
    source = track.source
    tip = tip_positions(_markers(track, proto.pointer, proto.markerset.source, "pointer"), fit)
    if not np.isfinite(tip).all(1).any():
        raise BadDataError(
            f"{source}: the pointer ({', '.join(proto.pointer)}) is not seen with 3 or more "
            "markers in any frame of the hold"
        )
    local = _in_cluster(tip, track, entry["body"], proto, clusters)
    window = entry["window_s"]
    if window is None:
        rows = still_window(local, track.time_s, track.rate_hz, source=source)
    else:
        check_window(window, track.time_s, source)
        rows = (track.time_s >= window[0]) & (track.time_s <= window[1])
    rows &= np.isfinite(local).all(1)
    if rows.sum() < 1:
        raise BadDataError(
            f"{source}: no frame in window_s {window} s with the pointer and the "
            f"{entry['body']} cluster both seen"
        )
    held = local[rows]
    median = np.median(held, axis=0)
    mad = np.median(np.abs(held - median), axis=0)
    if mad.max() * MM_PER_M > MAX_HOLD_MAD_MM:
        raise BadDataError(
            f"{source}: the tip is not still in {entry['name']}'s hold "
            f"{track.time_s[rows][0]:g}-{track.time_s[rows][-1]:g} s: it spreads "
            f"{mad.max() * MM_PER_M:.3g} mm (MAD; more than {MAX_HOLD_MAD_MM:g} mm); "
            "give window_s over the part where the tip rests on the landmark"
        )
    t = track.time_s[rows]
    return Landmark(
        entry["name"],
        entry["body"],
        median,
        mad,
        (float(t[0]), float(t[-1])),
        str(entry["trial"]),
        int(rows.sum()),
    )


def _in_cluster(
    tip: np.ndarray, track: MarkerTrack, body: str, proto: Protocol, clusters: dict
) -> np.ndarray:
    """(T, 3) metres: the tip in the cluster's frame; the frame is set by its first hold."""
    names = proto.markerset.mandible if body == "mandible" else proto.markerset.skull
    if not names:  # head-fixed data: the skull frame is the lab's
        clusters.setdefault(body, ([], np.zeros((0, 3))))
        return tip
    points = _markers(track, names, proto.markerset.source, body)
    if body not in clusters:
        clusters[body] = (list(names), pointer_shape(points, names, source=track.source))
    shape = clusters[body][1]
    R, t, _, _ = rigid_fit(shape, points)
    return np.einsum("tji,tj->ti", R, tip - t)


# ------------------------------------------------------------------ LANDMARKS.toml


def landmarks_toml(lms: LandmarkSet, *, command: str = "mastic calibrate") -> str:
    """Format a calibration as LANDMARKS.toml text (mm; documented in docs/recording.md).

    Its ``[provenance]`` table is ``provenance.provenance`` of the command (tool,
    version, options, time, platform), written as TOML strings.
    """
    from ..provenance import provenance

    def vec(v):
        return "[" + ", ".join(f"{float(x) * MM_PER_M:.6f}" for x in np.ravel(v)) + "]"

    def rows(shape):
        return "[" + ", ".join(vec(r) for r in shape) + "]"

    out = [
        f"# Landmarks written by `{command}` (mastic {__version__}) from {lms.source}.",
        "# Positions are in mm, relative to each landmark's cluster: the cluster's",
        "# markers in [clusters.<body>] shape_mm and the landmark in the same frame.",
        "# See docs/recording.md.",
        "",
        "[provenance]",
        *(
            f"{k} = {json.dumps(v if isinstance(v, str) else json.dumps(v, default=str))}"
            for k, v in provenance(command, {"protocol": lms.source}).items()
        ),
        "",
    ]
    if lms.pivot is not None:
        p = lms.pivot
        out += [
            "[pointer]",
            "# pivot fit: tip in the pointer frame, divot in the pivot trial's lab frame",
            f"tip_mm = {vec(p.tip)}",
            f"divot_mm = {vec(p.divot)}",
            f"shape_mm = {rows(p.shape)}",
            f"rms_mm = {p.rms * MM_PER_M:.6f}",
            f"max_residual_mm = {p.max_residual * MM_PER_M:.6f}",
            f"condition = {p.condition:.6g}",
            f"swing_deg = [{p.swing_deg[0]:.4f}, {p.swing_deg[1]:.4f}]",
            f"frames = {p.frames}",
            "",
        ]
    for body, (names, shape) in lms.clusters.items():
        out += [
            f"[clusters.{body}]",
            f"markers = {json.dumps(names)}",
            f"shape_mm = {rows(shape) if len(shape) else '[]'}",
            "",
        ]
    for lm in lms.landmarks:
        out += [
            "[[landmark]]",
            f"name = {json.dumps(lm.name)}",
            f"body = {json.dumps(lm.body)}",
            f"position_mm = {vec(lm.position)}",
            f"noise_mm = {vec(lm.noise)}  # MAD over the still part, per axis",
            f"window_s = [{lm.window_s[0]:.6f}, {lm.window_s[1]:.6f}]",
            f"frames = {lm.frames}",
            f"trial = {json.dumps(lm.trial)}",
            "",
        ]
    return "\n".join(out)


def write_landmarks(lms: LandmarkSet, path: str | Path, *, command: str = "mastic calibrate"):
    """Write LANDMARKS.toml atomically; returns the path."""
    with atomic_write(path) as tmp:
        tmp.write_text(landmarks_toml(lms, command=command), encoding="utf-8")
    return Path(path)


def read_landmarks(path: str | Path) -> LandmarkSet:
    """Read LANDMARKS.toml (as ``mastic calibrate`` writes it, or written by hand).

    A landmark without a cluster table for its body is in lab coordinates at
    rest (a lab without a pointer): ``[clusters.<body>]`` with ``markers = []``,
    or no such table at all.

    Returns
    -------
    LandmarkSet -- SI (metres)
    """
    path = Path(path)
    source = str(path)
    what = f"landmarks {source}"
    doc = _toml(path, what)
    _known(doc, ("provenance", "pointer", "clusters", "landmark"), what)
    try:
        clusters = _read_clusters(doc.get("clusters") or {}, what)
    except (AttributeError, TypeError, ValueError):
        raise BadDataError(
            f"{what}: [clusters.<body>] needs markers = [names] and shape_mm = [[x, y, z], ...]"
        ) from None
    items = doc.get("landmark") or []
    if not items:
        raise BadDataError(f"{what}: no [[landmark]] entries")
    if not isinstance(items, list) or not all(isinstance(i, dict) for i in items):
        raise BadDataError(f"{what}: [[landmark]] entries must be tables")
    landmarks = [_read_landmark(item, what) for item in items]
    names = [lm.name for lm in landmarks]
    if len(set(names)) != len(names):
        raise BadDataError(f"{what}: a landmark is named twice")
    return LandmarkSet(landmarks, clusters, None, source)


def _read_clusters(tables: dict, what: str) -> dict:
    clusters = {}
    for body, table in tables.items():
        if body not in BODIES:
            raise BadDataError(f"{what}: cluster {body!r} must be mandible or skull")
        names = table.get("markers", [])
        shape = np.asarray(table.get("shape_mm", []), dtype=float).reshape(-1, 3) / MM_PER_M
        if (
            not all(isinstance(n, str) for n in names)
            or len(names) != len(shape)
            or (names and len(names) < MIN_CLUSTER)
            or not np.isfinite(shape).all()
        ):
            raise BadDataError(
                f"{what}: [clusters.{body}] needs {MIN_CLUSTER}+ markers, one shape_mm row each"
            )
        clusters[body] = (list(names), shape)
    return clusters


def _read_landmark(item: dict, what: str) -> Landmark:
    name, body = item.get("name"), item.get("body")
    if not isinstance(name, str) or not name.replace("_", "").isalnum():
        raise BadDataError(f"{what}: landmark name must be letters, digits and _, got {name!r}")
    if body not in BODIES:
        raise BadDataError(
            f"{what}: landmark {name!r} body must be mandible or skull, got {body!r}"
        )
    try:
        pos = np.asarray(item["position_mm"], dtype=float).reshape(3)
        noise = np.asarray(item.get("noise_mm", [0.0, 0.0, 0.0]), dtype=float).reshape(3)
        window = tuple(float(v) for v in item.get("window_s", (np.nan, np.nan)))
        frames = int(item.get("frames", 0))
    except (KeyError, TypeError, ValueError):
        raise BadDataError(
            f"{what}: landmark {name!r} needs position_mm = [x, y, z] (and numbers for "
            "noise_mm, window_s, frames)"
        ) from None
    if not (np.isfinite(pos).all() and np.abs(pos).max() <= MAX_ABS_MM):
        raise BadDataError(f"{what}: landmark {name!r} position_mm is not a plausible position")
    return Landmark(
        name, body, pos / MM_PER_M, noise / MM_PER_M, window, str(item.get("trial", "")), frames
    )


# ------------------------------------------------------------------ use in a recording


def landmarks_at_rest(lms: LandmarkSet, track: MarkerTrack, mset: MarkerSet) -> dict:
    """Carry each landmark into a recording's lab frame at its rest pose.

    Each cluster's calibrated shape is fitted to the cluster's rest-window mean
    in the recording; that fit moves the landmark from the cluster's frame to the
    lab. A landmark with no cluster is already in lab coordinates at rest.

    Returns
    -------
    dict of str to (3,) float, metres -- landmark name -> lab position at rest
    """
    rest = (track.time_s >= mset.rest_s[0]) & (track.time_s <= mset.rest_s[1])
    if not rest.any():
        raise BadDataError(f"{track.source}: no frames in the rest window {list(mset.rest_s)} s")
    moves = {}
    for body, (names, shape) in lms.clusters.items():
        if not names:
            continue
        _check_cluster_names(lms, body, names, mset)
        ref = rest_mean(_markers(track, names, lms.source, body)[rest])
        if not np.isfinite(ref).all():
            raise BadDataError(
                f"{track.source}: the {body} markers of {lms.source} are not all seen at rest"
            )
        check_cluster_shape(shape * MM_PER_M, names, source=f"landmarks {lms.source}")
        check_cluster_shape(ref * MM_PER_M, names, source=track.source)
        R, t, rms, _ = rigid_fit(shape, ref[None])
        if not rms[0] * MM_PER_M <= WARN_RMS_MM:
            raise BadDataError(
                f"{track.source}: the {body} markers at rest are {rms[0] * MM_PER_M:.3g} mm RMS "
                f"from their shape in {lms.source} (more than {WARN_RMS_MM:g} mm): swapped "
                "labels, or markers moved since the calibration"
            )
        moves[body] = (R[0], t[0])
    for lm in lms.landmarks:
        if lms.clusters and lm.body not in lms.clusters:
            raise BadDataError(
                f"landmarks {lms.source}: {lm.name!r} is on the {lm.body} but the file has no "
                f"[clusters.{lm.body}]: its position would be read as lab coordinates"
            )
    eye = (np.eye(3), np.zeros(3))
    return {lm.name: _apply(moves.get(lm.body, eye), lm.position) for lm in lms.landmarks}


def _check_cluster_names(lms: LandmarkSet, body: str, names, mset: MarkerSet) -> None:
    # The landmarks were digitised relative to these markers: they must be the marker
    # set's markers of the same body, or the landmark rides on the wrong bone.
    own = mset.mandible if body == "mandible" else mset.skull
    other = [n for n in names if n not in own]
    if other:
        raise BadDataError(
            f"landmarks {lms.source}: its {body} cluster names {', '.join(other)}, which the "
            f"marker set {mset.source} does not list under {body}"
        )


def _apply(move, q):
    R, t = move
    return R @ q + t


def with_landmarks(lms: LandmarkSet, track: MarkerTrack, mset: MarkerSet):
    """Return the marker set with its IP from the ``incisor`` landmark, and the landmarks in {S}.

    Returns
    -------
    markerset : MarkerSet -- ``incisor`` replaced by the landmark's rest position
    at_rest : dict of str to (str, (3,) float metres) -- name -> (body, position in {S} at rest)
    """
    lab = landmarks_at_rest(lms, track, mset)
    if INCISOR not in lab:
        raise BadDataError(
            f"landmarks {lms.source}: no landmark named {INCISOR!r} (the IP); it has "
            f"{', '.join(lab)}"
        )
    ip = lab[INCISOR]
    bodies = {lm.name: lm.body for lm in lms.landmarks}
    at_rest = {n: (bodies[n], mset.axes @ (q - ip)) for n, q in lab.items()}
    return replace(mset, incisor=ip), at_rest


def landmark_paths(poses: PoseTable, landmarks: dict) -> pd.DataFrame:
    """Each landmark's trajectory in {S}: the LM table (mm).

    A mandible landmark at q (in {S} at rest, so in {M}) is at P + R q; a skull
    landmark stays at q. Invalid poses give NaN rows with ``valid`` false.

    Parameters
    ----------
    poses : PoseTable -- the IP poses (T, 6), m and rad
    landmarks : dict of str to (str, (3,) float metres) -- name -> (body, position in
        {S} at rest), as ``with_landmarks`` returns

    Returns
    -------
    DataFrame -- ``time_s``, then ``<name>_x_mm``, ``_y_mm``, ``_z_mm`` per landmark,
    and ``valid``
    """
    from ..kinematics.rotation import euler_to_matrix

    valid = poses.mask & np.isfinite(poses.pose).all(1)
    R = np.full((len(poses.time_s), 3, 3), np.nan)
    R[valid] = euler_to_matrix(poses.pose[valid, 3:])
    cols = {TIME: poses.time_s}
    for name, (body, q) in landmarks.items():
        q = np.asarray(q, dtype=float)
        if body == "mandible":
            path = poses.pose[:, :3] + np.einsum("tij,j->ti", R, q)
        else:
            path = np.broadcast_to(q, (len(valid), 3)).copy()
        path[~valid] = np.nan
        for k, axis in enumerate("xyz"):
            cols[f"{name}_{axis}_mm"] = path[:, k] * MM_PER_M
    cols[VALID] = valid
    return pd.DataFrame(cols)
