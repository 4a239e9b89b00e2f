"""Column names and unit conversion at the file edge: the one place for both.

Inside the library a pose is X = (x, y, z, gamma, beta, alpha) in metres and
radians, the order Newton's method updates (paper, Eq. 6 with Eq. 2's
angles). Files carry millimetres and degrees, and every column names its unit.
"""

import numpy as np

TIME = "time_s"
VALID = "valid"
FRAME = "frame"
POSE_COLUMNS = ("x_mm", "y_mm", "z_mm", "gamma_deg", "beta_deg", "alpha_deg")
POSE_UNITS = ("mm", "mm", "mm", "deg", "deg", "deg")

MM_PER_M = 1000.0

# Plausibility bounds at the file edge: beyond these a value is bad data (an
# overflow, a unit slip, a sentinel such as 1e300), refused before any numerics.
MAX_ABS_MM = 1e6  # 1 km: coordinates, positions
MAX_ABS_DEG = 1e4  # about 28 turns
MAX_ABS_S = 1e10  # about 300 years: Unix-epoch time stamps still pass


def pose_to_si(pose_mm_deg: np.ndarray) -> np.ndarray:
    """Convert poses (T, 6) from mm/deg to m/rad."""
    pose = np.asarray(pose_mm_deg, dtype=float)
    out = np.empty_like(pose)
    out[..., :3] = pose[..., :3] / MM_PER_M
    out[..., 3:] = np.deg2rad(pose[..., 3:])
    return out


def pose_from_si(pose_si: np.ndarray) -> np.ndarray:
    """Convert poses (T, 6) from m/rad to mm/deg."""
    pose = np.asarray(pose_si, dtype=float)
    out = np.empty_like(pose)
    out[..., :3] = pose[..., :3] * MM_PER_M
    out[..., 3:] = np.rad2deg(pose[..., 3:])
    return out


def length_columns(muscles) -> list[str]:
    """Return the length columns (mm) of the given muscle names, in order."""
    return [f"{m}_mm" for m in muscles]


def speed_columns(muscles) -> list[str]:
    """Return the lengthening-rate columns (mm/s) of the given muscle names, in order."""
    return [f"{m}_mm_s" for m in muscles]


def accel_columns(muscles) -> list[str]:
    """Return the length-acceleration columns (mm/s^2) of the given muscle names, in order."""
    return [f"{m}_mm_s2" for m in muscles]


def unit_of(column: str) -> str:
    """Return the unit a column name carries (its suffix), '' for flags and counts."""
    for suffix, unit in (
        ("_mm_s2", "mm/s^2"),
        ("_mm_s", "mm/s"),
        ("_mm2", "mm^2"),
        ("_mm", "mm"),
        ("_deg", "deg"),
        ("_hz", "Hz"),
        ("_s", "s"),
        ("_us", "us"),
    ):
        if column.endswith(suffix):
            return unit
    return ""
