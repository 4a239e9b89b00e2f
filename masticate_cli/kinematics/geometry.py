"""The platform geometry: six legs between skull {S} and mandible {M}.

A config (TOML, mm) names six muscles in actuator order with their skull
attachment a_i (in {S}) and mandible attachment b_i (in {M}); see docs/formats.md.
Any 6-6 platform written this way works; nothing here knows it is a jaw.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..columns import MAX_ABS_MM, MM_PER_M, pose_to_si
from ..errors import GeometryError, UsageError
from ..resources import default_config_text
from ..text import read_text
from .rotation import euler_to_matrix

N_LEGS = 6
NAME_RE = re.compile(r"^[a-z0-9_]+$")
# A leg shorter than this at the rest pose is taken as zero length.
MIN_LENGTH_MM = 1e-6
# [solver] warm_start_jump_mm: a warm-started FK frame (FKSolver.step, --guess previous)
# whose lengths moved further than this on some leg since the last converged frame
# starts from the network instead.
DEFAULT_WARM_START_JUMP_MM = 2.0
SOLVER_KEYS = ("warm_start_jump_mm",)


@dataclass(frozen=True, eq=False)
class ActuatorLimits:
    """Linear-actuator limits per muscle, SI; NaN where the config sets no limit.

    Attributes
    ----------
    length : (6, 2) float, metres -- [min, max] leg length (the stroke)
    speed : (6,) float, m/s -- peak |lengthening speed|
    accel : (6,) float, m/s^2 -- peak |lengthening acceleration|
    """

    length: np.ndarray
    speed: np.ndarray
    accel: np.ndarray

    @property
    def has_rate_limit(self) -> bool:
        """True when some speed or acceleration limit is set (what time scaling can fit to)."""
        return bool(np.isfinite(self.speed).any() or np.isfinite(self.accel).any())


@dataclass(frozen=True, eq=False)
class Geometry:
    """A 6-6 platform. Arrays are SI (metres).

    Attributes
    ----------
    skull : (6, 3) float, metres -- a_i in {S}
    mandible : (6, 3) float, metres -- b_i in {M}
    rest_pose : (6,) float, m/rad -- the closed pose (default all zero)
    length_limits : (6, 2) float, metres, or None
    condyles : (2, 3) float, metres, or None
    workspace : dict -- the raw [workspace] table (mm/deg), validated in ``workspace``
    actuators : ActuatorLimits or None -- the optional [actuators] table
    """

    name: str
    muscles: tuple[str, ...]
    skull: np.ndarray
    mandible: np.ndarray
    rest_pose: np.ndarray
    length_limits: np.ndarray | None = None
    condyles: np.ndarray | None = None
    workspace: dict = field(default_factory=dict)
    actuators: ActuatorLimits | None = None
    source: str = ""
    path: str = "<built-in>"
    warm_start_jump_mm: float = DEFAULT_WARM_START_JUMP_MM

    @property
    def fingerprint(self) -> str:
        """sha256 of what the kinematics depend on: names and attachments."""
        payload = {
            "muscles": list(self.muscles),
            "skull_mm": [[f"{v:.9g}" for v in row] for row in self.skull * MM_PER_M],
            "mandible_mm": [[f"{v:.9g}" for v in row] for row in self.mandible * MM_PER_M],
        }
        blob = json.dumps(payload, sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    @property
    def warm_start_jump_m(self) -> float:
        """``[solver] warm_start_jump_mm`` in metres, as the solver uses it."""
        return self.warm_start_jump_mm / MM_PER_M

    def rest_lengths(self) -> np.ndarray:
        """(6,) leg lengths at the rest pose, metres."""
        R = euler_to_matrix(self.rest_pose[3:])
        s = self.rest_pose[:3] + self.mandible @ R.T - self.skull
        return np.linalg.norm(s, axis=1)

    def size(self) -> float:
        """Return a characteristic radius (m): the mean distance of b_i from the {M} origin.

        Used to turn an angle into a displacement in consistent units.
        """
        return float(np.mean(np.linalg.norm(self.mandible, axis=1)))

    def metadata(self) -> dict:
        """Return what an output records of its geometry: name, path, fingerprint, muscles, text."""
        return {
            "name": self.name,
            "path": self.path,
            "fingerprint": self.fingerprint,
            "muscles": list(self.muscles),
            "content": self.source,
        }


def load_geometry(path: str | Path | None = None) -> Geometry:
    """Read and validate a geometry config; ``None`` gives the default jaw."""
    if path is None:
        return parse_geometry(default_config_text(), origin="<default jaw_default.toml>")
    path = Path(path)
    try:
        text, _ = read_text(path)  # a Latin-1 comment ("# author: Müller") is read too
    except OSError as exc:
        raise GeometryError(f"config {path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise GeometryError(f"config {path}: not a text file (it holds a NUL byte)") from None
    return parse_geometry(text, origin=str(path))


def _vector(value, *, what: str, origin: str, n: int = 3) -> np.ndarray:
    if (
        not isinstance(value, list)
        or len(value) != n
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise GeometryError(f"config {origin}: {what} must be a list of {n} numbers, got {value!r}")
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise GeometryError(f"config {origin}: {what} must be finite, got {value!r}")
    if np.abs(arr).max() > MAX_ABS_MM:  # 1 km: a unit slip or an overflow, not a platform
        raise GeometryError(
            f"config {origin}: {what} is beyond the plausible +-{MAX_ABS_MM:g}, got {value!r}"
        )
    return arr


def _solver_block(doc: dict, origin: str) -> float:
    """Read the optional [solver] table: warm_start_jump_mm (positive, mm)."""
    block = doc.get("solver", {})
    if not isinstance(block, dict):
        raise GeometryError(f"config {origin}: [solver] must be a table, got {block!r}")
    unknown = sorted(set(block) - set(SOLVER_KEYS))
    if unknown:
        raise GeometryError(
            f"config {origin}: unknown key(s) in [solver]: {', '.join(unknown)} "
            f"(known: {', '.join(SOLVER_KEYS)})"
        )
    value = block.get("warm_start_jump_mm", DEFAULT_WARM_START_JUMP_MM)
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value > 0)
    ):
        raise GeometryError(
            f"config {origin}: solver.warm_start_jump_mm must be a positive number (mm), "
            f"got {value!r}"
        )
    return float(value)


# The top-level keys a config may have (docs/formats.md and the tables this file reads).
CONFIG_KEYS = frozenset(
    {
        "name",
        "units",
        "muscle",
        "rest",
        "condyles",
        "workspace",
        "provenance",
        "actuators",
        "solver",
    }
)


def parse_geometry(text: str, *, origin: str = "<string>") -> Geometry:
    """Validate a config's TOML text and build the Geometry (mm -> m).

    Parameters
    ----------
    text : str
        The config (docs/formats.md): six ``[[muscle]]`` tables with ``skull`` and
        ``mandible`` points in mm, optional ``[rest]``, ``[condyles]``,
        ``[workspace]``, ``[actuators]`` and ``[solver]`` tables.
    origin : str
        Where the text came from, for messages.

    Returns
    -------
    Geometry
        Points in metres, the rest pose in m/rad.

    Raises
    ------
    GeometryError
        On the first thing that cannot describe a 6-6 platform, named.
    """
    doc = _config_document(text, origin)
    names, skull, mandible, limits = _muscles(doc, origin)
    rest, condyles = _rest_and_condyles(doc, origin)
    geometry = Geometry(
        warm_start_jump_mm=_solver_block(doc, origin),
        name=str(doc.get("name", "")),
        muscles=tuple(names),
        skull=np.stack(skull) / MM_PER_M,
        mandible=np.stack(mandible) / MM_PER_M,
        rest_pose=rest,
        length_limits=np.asarray(limits) / MM_PER_M if limits else None,
        condyles=condyles,
        workspace=dict(doc.get("workspace", {})),
        actuators=parse_actuators(doc.get("actuators"), tuple(names), origin=origin),
        source=text,
        path=origin,
    )
    lengths_mm = geometry.rest_lengths() * MM_PER_M
    short = np.flatnonzero(lengths_mm < MIN_LENGTH_MM)
    if short.size:
        raise GeometryError(
            f"config {origin}: muscle {names[short[0]]!r} has zero length at the rest pose "
            "(skull and mandible points coincide)"
        )
    if not math.isfinite(geometry.size()) or geometry.size() == 0:
        raise GeometryError(f"config {origin}: all mandible points are at the origin")
    return geometry


def _config_document(text: str, origin: str) -> dict:
    """Parse the TOML document; refuse an unknown top-level key and units other than mm."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise GeometryError(f"config {origin}: not valid TOML ({exc})") from None
    unknown = sorted(set(doc) - CONFIG_KEYS)
    if unknown:
        raise GeometryError(
            f"config {origin}: unknown key {unknown[0]!r} (a typo?); known keys: "
            + ", ".join(sorted(CONFIG_KEYS))
        )
    units = doc.get("units", "mm")
    if units != "mm":
        raise GeometryError(f"config {origin}: units must be 'mm', got {units!r}")
    return doc


def _muscles(doc: dict, origin: str) -> tuple[list, list, list, list]:
    """Read the names, skull and mandible points (mm) and length limits (mm) of the six legs."""
    muscles = doc.get("muscle")
    if "muscle" in doc and not isinstance(muscles, list):
        raise GeometryError(f"config {origin}: muscle must be [[muscle]] tables, got {muscles!r}")
    if not isinstance(muscles, list) or len(muscles) != N_LEGS:
        found = len(muscles) if isinstance(muscles, list) else 0
        raise GeometryError(
            f"config {origin}: expected exactly {N_LEGS} [[muscle]] tables, found {found}"
        )
    names, skull, mandible, limits = [], [], [], []
    for i, m in enumerate(muscles, start=1):
        name = _muscle_name(m, i, names, origin)
        names.append(name)
        skull.append(_vector(m["skull"], what=f"muscle {name!r} skull", origin=origin))
        mandible.append(_vector(m["mandible"], what=f"muscle {name!r} mandible", origin=origin))
        if "length_mm" in m:
            lo, hi = _vector(m["length_mm"], what=f"muscle {name!r} length_mm", origin=origin, n=2)
            if not 0 <= lo < hi:
                raise GeometryError(
                    f"config {origin}: muscle {name!r} length_mm must be [min, max] "
                    f"with 0 <= min < max, got {m['length_mm']!r}"
                )
            limits.append((lo, hi))
    if limits and len(limits) != N_LEGS:
        raise GeometryError(f"config {origin}: length_mm must be given for all muscles or none")
    return names, skull, mandible, limits


def _muscle_name(m, i: int, names: list[str], origin: str) -> str:
    """Check the i-th [[muscle]] table: a new, well-formed name and both points; return the name."""
    if not isinstance(m, dict):
        raise GeometryError(f"config {origin}: muscle {i} must be a [[muscle]] table, got {m!r}")
    name = m.get("name")
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise GeometryError(f"config {origin}: muscle {i} name must match [a-z0-9_]+, got {name!r}")
    if name in names:
        raise GeometryError(f"config {origin}: duplicate muscle name {name!r}")
    for key in ("skull", "mandible"):
        if key not in m:
            raise GeometryError(f"config {origin}: muscle {name!r} has no {key!r} point")
    return name


def _rest_and_condyles(doc: dict, origin: str) -> tuple[np.ndarray, np.ndarray | None]:
    """Read the rest pose (6,) m/rad (zeros by default) and the condyles (2, 3) m, or None."""
    for key in ("rest", "condyles", "workspace"):
        if key in doc and not isinstance(doc[key], dict):
            raise GeometryError(f"config {origin}: {key} must be a [{key}] table, got {doc[key]!r}")
    rest = np.zeros(6)
    if "rest" in doc:
        rest = pose_to_si(_vector(doc["rest"].get("pose"), what="rest.pose", origin=origin, n=6))
    condyles = None
    if "condyles" in doc:
        c = doc["condyles"]
        condyles = (
            np.stack(
                [
                    _vector(c.get("left"), what="condyles.left", origin=origin),
                    _vector(c.get("right"), what="condyles.right", origin=origin),
                ]
            )
            / MM_PER_M
        )
    return rest, condyles


ACTUATOR_KEYS = ("length_mm", "speed_mm_s", "accel_mm_s2")


def _actuator_values(table: dict, *, where: str, origin: str, shared: bool) -> dict:
    """Read the limits one [actuators] (or [actuators.<muscle>]) table sets, in mm units."""
    values = {}
    for key, value in table.items():
        if shared and isinstance(value, dict):
            continue  # a per-muscle table, handled by the caller
        if key not in ACTUATOR_KEYS:
            raise GeometryError(
                f"config {origin}: unknown key {key!r} in [{where}] "
                f"(expected {', '.join(ACTUATOR_KEYS)} or [actuators.<muscle>])"
            )
        if key == "length_mm":
            lo, hi = _vector(value, what=f"{where}.length_mm", origin=origin, n=2)
            if not 0 <= lo < hi:
                raise GeometryError(
                    f"config {origin}: {where}.length_mm must be [min, max] with "
                    f"0 <= min < max, got {value!r}"
                )
            values[key] = (lo, hi)
        else:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and value > 0):
                raise GeometryError(
                    f"config {origin}: {where}.{key} must be a positive finite number, "
                    f"got {value!r}"
                )
            values[key] = float(value)
    return values


def parse_actuators(table, muscles: tuple[str, ...], *, origin: str) -> ActuatorLimits | None:
    """Validate the optional [actuators] table: shared limits, then per-muscle overrides.

    A sub-table naming no muscle of the config is a usage error (exit 2): the
    limits would silently apply to nothing.
    """
    if table is None:
        return None
    if not isinstance(table, dict):
        raise GeometryError(f"config {origin}: [actuators] must be a table, got {table!r}")
    unknown = [k for k, v in table.items() if isinstance(v, dict) and k not in muscles]
    if unknown:
        raise UsageError(
            f"config {origin}: [actuators.{unknown[0]}] names no muscle of this config "
            f"(muscles: {', '.join(muscles)})"
        )
    shared = _actuator_values(table, where="actuators", origin=origin, shared=True)
    length = np.full((len(muscles), 2), np.nan)
    speed = np.full(len(muscles), np.nan)
    accel = np.full(len(muscles), np.nan)
    for i, name in enumerate(muscles):
        own = table.get(name, {})
        values = shared | _actuator_values(
            own, where=f"actuators.{name}", origin=origin, shared=False
        )
        if "length_mm" in values:
            length[i] = values["length_mm"]
        speed[i] = values.get("speed_mm_s", np.nan)
        accel[i] = values.get("accel_mm_s2", np.nan)
    return ActuatorLimits(length / MM_PER_M, speed / MM_PER_M, accel / MM_PER_M)
