"""The platform as an OpenSim model (``mastic osim``), written as plain XML.

- Ground is the skull frame {S}; one body ``mandible`` whose frame is {M}.
- One CustomJoint ``jaw`` (ground -> mandible). Its SpatialTransform turns
  about z (``gamma``), then the once-turned y (``beta``), then the twice-turned
  x (``alpha``) -- successive body-fixed rotations, so R = Rz(gamma) Ry(beta)
  Rx(alpha), the paper's Eq. 2 -- and translates the {M} origin (the IP) by
  ``x``, ``y``, ``z`` along the ground axes: P of docs/formats.md. Each axis has an
  identity LinearFunction of its coordinate.
- One PathActuator per muscle, named after it: a GeometryPath from the skull
  point a_i (on ground) to the mandible point b_i (on ``mandible``), metres.
- Coordinate ranges span the config's workspace (unclamped).
- Mass and inertia of the mandible are placeholders (kinematics do not use them).

No opensim import: the tests load the file with the ``opensim`` package.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .. import __version__
from ..columns import MM_PER_M, POSE_COLUMNS, pose_to_si
from ..kinematics.geometry import Geometry
from ..kinematics.rotation import euler_to_matrix
from ..kinematics.workspace import workspace_spec
from .opensim import COORDINATES

OSIM_VERSION = "40600"  # the file format of OpenSim 4.6
GRAVITY = (0.0, 0.0, -9.80665)  # z is superior in {S}
MANDIBLE_MASS_KG = 0.1  # placeholder
MANDIBLE_RADIUS_M = 0.03  # placeholder inertia: a solid sphere of this radius
# Coordinate -> SpatialTransform axis, in the transform's order.
ROTATION_AXES = (("gamma", (0, 0, 1)), ("beta", (0, 1, 0)), ("alpha", (1, 0, 0)))
TRANSLATION_AXES = (("x", (1, 0, 0)), ("y", (0, 1, 0)), ("z", (0, 0, 1)))
# Grid points per angle when bounding the condylar workspace's IP translation.
RANGE_GRID = 41


def coordinate_ranges(geometry: Geometry) -> np.ndarray:
    """[min, max] of each coordinate over the config's workspace.

    A box workspace is the rest pose plus its ranges. In a condylar workspace
    the angles are yaw, opening and roll directly, and the IP position
    P = C + d - R C separates into the condylar shift d (linear in its
    parameters: exact from its corners) and -R C (bounded on a grid of the
    three angle ranges, endpoints included).

    Returns
    -------
    (6, 2) float -- rows in the order x, y, z (m), gamma, beta, alpha (rad)
    """
    spec = workspace_spec(geometry)
    if spec["kind"] == "box":
        lo, hi = (pose_to_si(np.array([spec[c][j] for c in POSE_COLUMNS])) for j in (0, 1))
        return np.column_stack([geometry.rest_pose + lo, geometry.rest_pose + hi])
    deg = np.deg2rad(1.0)
    angles = [np.asarray(spec[k]) * deg for k in ("yaw_deg", "opening_deg", "roll_deg")]
    grid = np.stack(
        np.meshgrid(*[np.linspace(a[0], a[1], RANGE_GRID) for a in angles], indexing="ij"), -1
    ).reshape(-1, 3)
    C = geometry.condyles.mean(axis=0)
    RC = euler_to_matrix(grid) @ C
    forward = np.asarray(spec["condyle_forward_mm"]) / MM_PER_M
    lateral = np.asarray(spec["condyle_lateral_mm"]) / MM_PER_M
    vertical = np.asarray(spec["condyle_vertical_mm"]) / MM_PER_M
    slope = np.tan(np.deg2rad(spec["eminence_slope_deg"]))
    d_lo = np.array([forward[0], lateral[0], min(-slope * forward) + vertical[0]])
    d_hi = np.array([forward[1], lateral[1], max(-slope * forward) + vertical[1]])
    p_lo = C + d_lo - RC.max(axis=0)
    p_hi = C + d_hi - RC.min(axis=0)
    return np.vstack([np.column_stack([p_lo, p_hi]), np.asarray(angles)])


def _vec(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib) -> ET.Element:
    el = ET.SubElement(parent, tag, attrib)
    if text is not None:
        el.text = text
    return el


def _transform_axis(parent, name: str, coordinate: str, axis) -> None:
    ta = _sub(parent, "TransformAxis", name=name)
    _sub(ta, "coordinates", coordinate)
    _sub(ta, "axis", _vec(axis))
    fn = _sub(ta, "LinearFunction", name="function")
    _sub(fn, "coefficients", "1 0")  # identity: the axis value is the coordinate


def _comment(text: str) -> ET.Comment:
    # An XML comment may not hold '--'; in the JSON line it only occurs inside strings,
    # where the escape \u002d reads back as '-'.
    return ET.Comment(" " + text.replace("--", "-\\u002d") + " ")


def model_tree(
    geometry: Geometry, *, meta: dict | None = None, markers: dict | None = None
) -> ET.ElementTree:
    """Build the OpenSim 4.x model of the platform as an XML tree (see module docstring).

    ``meta`` (provenance) goes on a ``mastic: {json}`` comment at the top of the model.
    ``markers``: name -> (``"ground"`` or ``"mandible"``, (3,) location in metres in
    that frame), written as the model's MarkerSet (for OpenSim's IK).
    """
    from .opensim import metadata_json

    doc = ET.Element("OpenSimDocument", Version=OSIM_VERSION)
    model = _sub(doc, "Model", name=re.sub(r"[^A-Za-z0-9_-]+", "_", geometry.name or "mastic"))
    model.append(
        _comment(
            f"mastic {__version__}: 6-UPS platform, geometry fingerprint "
            f"{geometry.fingerprint}. Ground = skull frame (x anterior, y left, z superior), "
            "metres; mandible mass and inertia are placeholders."
        )
    )
    if meta is not None:
        model.append(_comment("mastic: " + metadata_json(meta)))
    _sub(
        model,
        "credits",
        f"Written by mastic {__version__} from geometry {geometry.name!r} ({geometry.path}); "
        f"geometry fingerprint {geometry.fingerprint}",
    )
    _sub(model, "publications", "Platform geometry: see the geometry config's [provenance].")
    _sub(model, "length_units", "meters")
    _sub(model, "force_units", "N")
    _sub(model, "gravity", _vec(GRAVITY))
    _sub(model, "Ground", name="ground")

    bodies = _sub(_sub(model, "BodySet", name="bodyset"), "objects")
    body = _sub(bodies, "Body", name="mandible")
    _sub(body, "mass", repr(MANDIBLE_MASS_KG))
    _sub(body, "mass_center", _vec(geometry.mandible.mean(axis=0)))
    inertia = 0.4 * MANDIBLE_MASS_KG * MANDIBLE_RADIUS_M**2
    _sub(body, "inertia", _vec([inertia] * 3 + [0.0] * 3))

    joints = _sub(_sub(model, "JointSet", name="jointset"), "objects")
    joint = _sub(joints, "CustomJoint", name="jaw")
    _sub(joint, "socket_parent_frame", "/ground")
    _sub(joint, "socket_child_frame", "/bodyset/mandible")
    coords = _sub(joint, "coordinates")
    ranges = coordinate_ranges(geometry)
    # Listed in the transform's order, the order OpenSim gives them in the model.
    for c, _axis in ROTATION_AXES + TRANSLATION_AXES:
        k = COORDINATES.index(c)
        co = _sub(coords, "Coordinate", name=c)
        _sub(co, "default_value", repr(float(geometry.rest_pose[k])))
        _sub(co, "default_speed_value", "0")
        _sub(co, "range", _vec(ranges[k]))
        _sub(co, "clamped", "false")
        _sub(co, "locked", "false")
    st = _sub(joint, "SpatialTransform")
    for k, (c, axis) in enumerate(ROTATION_AXES, start=1):
        _transform_axis(st, f"rotation{k}", c, axis)
    for k, (c, axis) in enumerate(TRANSLATION_AXES, start=1):
        _transform_axis(st, f"translation{k}", c, axis)

    forces = _sub(_sub(model, "ForceSet", name="forceset"), "objects")
    for m, a, b in zip(geometry.muscles, geometry.skull, geometry.mandible, strict=True):
        act = _sub(forces, "PathActuator", name=m)
        path = _sub(act, "GeometryPath", name="path")
        points = _sub(_sub(path, "PathPointSet"), "objects")
        for suffix, frame, loc in (("skull", "/ground", a), ("mandible", "/bodyset/mandible", b)):
            pp = _sub(points, "PathPoint", name=f"{m}_{suffix}")
            _sub(pp, "socket_parent_frame", frame)
            _sub(pp, "location", _vec(loc))
    if markers:
        frames = {"ground": "/ground", "mandible": "/bodyset/mandible"}
        objects = _sub(_sub(model, "MarkerSet", name="markerset"), "objects")
        for name, (frame, loc) in markers.items():
            mk = _sub(objects, "Marker", name=name)
            _sub(mk, "socket_parent_frame", frames[frame])
            _sub(mk, "location", _vec(loc))
    tree = ET.ElementTree(doc)
    ET.indent(tree, space="\t")
    return tree


def write_osim(
    geometry: Geometry, path: str | Path, meta: dict | None = None, markers: dict | None = None
) -> Path:
    """Write the model (``model_tree``) atomically."""
    from ..outputs import atomic_write

    tree = model_tree(geometry, meta=meta, markers=markers)
    with atomic_write(path) as tmp:
        tree.write(tmp, encoding="UTF-8", xml_declaration=True)
    return Path(path)


def opening_poses(geometry: Geometry) -> np.ndarray:
    """Return the rest pose and the maximal opening of the workspace, (2, 6) m/rad.

    Condylar workspace: the largest opening angle with the condyles at their
    most forward travel (down the eminence), no yaw, roll or side shift. Box
    workspace: the rest pose turned by the largest beta.
    """
    spec = workspace_spec(geometry)
    rest = geometry.rest_pose
    if spec["kind"] == "box":
        opened = rest.copy()
        opened[4] = rest[4] + np.deg2rad(spec["beta_deg"][1])
        return np.stack([rest, opened])
    from ..kinematics.workspace import condylar_pose

    forward = spec["condyle_forward_mm"][1] / MM_PER_M
    down = -np.tan(np.deg2rad(spec["eminence_slope_deg"])) * forward
    opened = condylar_pose(
        np.array([np.deg2rad(spec["opening_deg"][1])]),
        np.zeros(1),
        np.zeros(1),
        np.array([[forward, 0.0, down]]),
        geometry.condyles.mean(axis=0),
    )[0]
    return np.stack([rest, opened])


def model_markers(rest: np.ndarray, names, skull, mandible) -> dict:
    """Place the model markers from their rest positions (M, 3) metres in {S}.

    Skull markers go on ``ground``, mandible ones on ``mandible`` ({M} is {S} at
    rest, so the same coordinates).
    """
    index = {n: k for k, n in enumerate(names)}
    out = {n: ("ground", rest[index[n]]) for n in skull}
    out.update({n: ("mandible", rest[index[n]]) for n in mandible})
    return out
