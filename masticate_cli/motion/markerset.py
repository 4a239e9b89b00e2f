"""Which markers are which: the marker set (a TOML, docs/formats.md) and its labels.

``read_markerset`` checks every key of the file; ``resolve_markers`` finds each
marker-set name among a track's labels, in full (``Subject:Marker``) or by the part
after the colon when that is unique.
"""

from __future__ import annotations

import difflib
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..columns import MAX_ABS_MM, MM_PER_M
from ..errors import BadDataError
from ..resources import default_markerset_path
from ..text import read_text
from .rigid import MIN_CLUSTER

MARKERSET_KEYS = ("skull", "mandible", "rest_s", "incisor_mm", "skull_axes")


@dataclass
class MarkerSet:
    """Which markers are which, and the frame they define (a marker-set TOML, read).

    Attributes
    ----------
    skull, mandible : list of str
        The labels of each cluster (``skull`` may be empty: head fixed).
    rest_s : (float, float), seconds
        The rest window: the clusters' reference shapes are their means over it.
    incisor : (3,) float, metres
        The incisor point in the lab frame at rest.
    axes : (3, 3) float
        Rows are the skull axes x, y, z in lab coordinates.
    source : str
        The file, for messages.
    """

    skull: list[str]
    mandible: list[str]
    rest_s: tuple[float, float]
    incisor: np.ndarray  # (3,) metres, lab frame
    axes: np.ndarray  # (3, 3): rows are the skull axes x, y, z in lab coordinates
    source: str


def label_text(label: str) -> str:
    """Write a marker label for a message: quoted when a space or comma would hide it."""
    return (
        repr(label)
        if (not label or label != label.strip() or any(c in label for c in " ,\t"))
        else label
    )


def resolve_markers(
    labels: list[str], wanted: list[str], *, source: str, markerset: str
) -> dict[str, int]:
    """Find the column of each marker-set name among a track's labels.

    A name matches a label in full, or the part of a label after its last
    colon (Vicon and C3D write ``Subject:Marker``) when exactly one label has
    it. A name not found is refused with the closest labels (difflib); two
    names that land on the same label are refused too.
    """
    full: dict[str, list[int]] = {}
    short: dict[str, list[int]] = {}
    for k, label in enumerate(labels):
        full.setdefault(label, []).append(k)
        short.setdefault(label.rsplit(":", 1)[-1], []).append(k)
    index: dict[str, int] = {}
    taken: dict[int, str] = {}
    for name in wanted:
        hits = full.get(name) or short.get(name) or []
        if len(hits) > 1 and name in full:
            raise BadDataError(
                f"{source}: label {name!r} of marker set {markerset} appears "
                f"{len(hits)} times in the file: ambiguous"
            )
        if len(hits) > 1:
            raise BadDataError(
                f"{source}: marker {name!r} of marker set {markerset} matches "
                f"{', '.join(label_text(labels[k]) for k in hits)}; name it in full"
            )
        if not hits:
            close = difflib.get_close_matches(name, labels, n=3, cutoff=0.5)
            close += [
                labels[short[s][0]]
                for s in difflib.get_close_matches(name, list(short), n=3, cutoff=0.5)
                if len(short[s]) == 1 and labels[short[s][0]] not in close
            ]
            hint = (
                f"closest labels: {', '.join(map(label_text, close[:3]))}"
                if close
                else f"it has {', '.join(map(label_text, labels[:8]))}"
                + (", ..." if len(labels) > 8 else "")
            )
            raise BadDataError(
                f"{source}: marker {name!r} of marker set {markerset} is not in the track; {hint}"
            )
        k = hits[0]
        if k in taken and taken[k] != name:
            raise BadDataError(
                f"{source}: marker set {markerset} names label {labels[k]!r} twice "
                f"({taken[k]!r} and {name!r})"
            )
        index[name], taken[k] = k, name
    return index


def read_markerset(path: str | Path | None = None) -> MarkerSet:
    """Read a marker set (TOML, docs/formats.md); None gives the bundled sample tracks' set.

    Every key is checked (type, shape, finiteness); an unknown key is refused,
    since a typo (``skul =``) would otherwise silently mean head-fixed data.
    """
    path = Path(path) if path is not None else default_markerset_path()
    source = str(path)
    doc = _markerset_document(path, source)
    skull = _marker_names(doc, "skull", source, required=False)
    mandible = _marker_names(doc, "mandible", source, required=True)
    if len(mandible) < MIN_CLUSTER or (skull and len(skull) < MIN_CLUSTER):
        raise BadDataError(
            f"marker set {source}: each cluster needs at least {MIN_CLUSTER} markers "
            f"(skull {len(skull)}, mandible {len(mandible)})"
        )
    both = [n for n in mandible if n in skull]
    if both:
        raise _markerset_error(
            source, "skull/mandible", f"share marker {both[0]!r}: a marker belongs to one body"
        )
    rest = _marker_numbers(doc, "rest_s", (2,), None, source)
    if not rest[0] < rest[1]:
        raise _markerset_error(
            source,
            "rest_s",
            f"must be [start, end] seconds with start < end, got {doc['rest_s']!r}",
        )
    incisor = _marker_numbers(doc, "incisor_mm", (3,), [0.0, 0.0, 0.0], source)
    if np.abs(incisor).max() > MAX_ABS_MM:
        raise _markerset_error(
            source,
            "incisor_mm",
            f"is beyond the plausible +-{MAX_ABS_MM:g} mm: {doc['incisor_mm']!r}",
        )
    axes = _skull_axes(doc, source)
    return MarkerSet(
        skull,
        mandible,
        (float(rest[0]), float(rest[1])),
        incisor / MM_PER_M,
        axes,
        source,
    )


def _markerset_error(source: str, key: str, message: str) -> BadDataError:
    """Build the error for a bad marker-set key."""
    return BadDataError(f"marker set {source}: {key} {message}")


def _markerset_document(path: Path, source: str) -> dict:
    """Read a marker-set TOML; refuse an unknown key."""
    try:
        doc = tomllib.loads(read_text(path)[0])  # UTF-8, else Latin-1 ("# Müller")
    except OSError as exc:
        raise BadDataError(f"marker set {source}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise BadDataError(f"marker set {source}: not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise BadDataError(f"marker set {source}: not valid TOML ({exc})") from None
    unknown = [k for k in doc if k not in MARKERSET_KEYS]
    if unknown:
        raise _markerset_error(
            source,
            repr(unknown[0]),
            f"is not a marker-set key (known: {', '.join(MARKERSET_KEYS)})",
        )
    return doc


def _marker_names(doc: dict, key: str, source: str, *, required: bool) -> list[str]:
    """Read a cluster's list of marker names: non-empty strings, each once."""
    if key not in doc and required:
        raise _markerset_error(source, key, "is missing (a list of marker names)")
    v = doc.get(key, [])
    if not isinstance(v, list) or not all(isinstance(s, str) and s.strip() for s in v):
        raise _markerset_error(source, key, f"must be a list of marker names, got {_short(v)}")
    twice = [n for k, n in enumerate(v) if n in v[:k]]
    if twice:
        raise _markerset_error(source, key, f"lists marker {twice[0]!r} more than once")
    return v


def _marker_numbers(doc: dict, key: str, shape: tuple, default, source: str) -> np.ndarray:
    """Read a key holding finite numbers of ``shape`` (``default`` when absent)."""
    v = doc.get(key, default)
    if v is None:
        raise _markerset_error(source, key, "is missing")
    if not _is_array(v, shape):
        raise _markerset_error(
            source, key, f"must be {' x '.join(map(str, shape))} numbers, got {_short(v)}"
        )
    arr = np.asarray(v, dtype=float)
    if not np.isfinite(arr).all():
        raise _markerset_error(source, key, f"must be finite numbers, got {_short(v)}")
    return arr


def _skull_axes(doc: dict, source: str) -> np.ndarray:
    """Read ``skull_axes`` (3, 3): orthonormal, right-handed rows (identity by default)."""
    axes = _marker_numbers(doc, "skull_axes", (3, 3), np.eye(3).tolist(), source)
    # Entries of an orthonormal matrix are within [-1, 1]; checked first, so the
    # product below cannot overflow.
    if np.abs(axes).max() > 1 + 1e-6 or not np.allclose(axes @ axes.T, np.eye(3), atol=1e-6):
        raise _markerset_error(
            source, "skull_axes", "must be 3 orthonormal rows (x, y, z of the skull in the lab)"
        )
    if np.linalg.det(axes) < 0:
        raise _markerset_error(
            source, "skull_axes", "is left-handed (det -1); the skull frame must be right-handed"
        )
    return axes


def _short(value, width: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def _is_array(value, shape) -> bool:
    """Tell whether a TOML value is a nested list of numbers (not booleans) of ``shape``."""
    if not shape:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return (
        isinstance(value, list)
        and len(value) == shape[0]
        and all(_is_array(v, shape[1:]) for v in value)
    )
