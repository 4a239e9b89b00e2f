"""``mastic osim``: geometry config -> OpenSim model (.osim) of the platform."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from ..formats.opensim import COORDINATES
from ..formats.osim import coordinate_ranges, model_markers, write_osim
from ..kinematics.geometry import load_geometry
from ..motion.ingest import skull_frame_markers, track_to_poses
from ..motion.markerset import read_markerset, resolve_markers
from ..options import OsimOptions, resolve
from ..outputs import check_outputs
from ..provenance import provenance
from .report import Report


def run(output_path: str | Path, options: OsimOptions | None = None, **changes) -> Report:
    """Geometry config -> OpenSim model (.osim) of the platform (``osim.model_tree``).

    Parameters
    ----------
    output_path : path
        The model file (.osim).
    options : OsimOptions, optional
        The settings; ``changes`` override them. With ``track`` (a marker track,
        ingested with the default filter) and its marker set, the model also gets
        the markers at their rest positions in {S}, for OpenSim's IK on
        ``ingest --markers-frame skull --markers-out`` files.

    Returns
    -------
    Report
        ``summary``: geometry name and fingerprint, coordinate ranges (m, rad),
        actuators and markers.
    """
    opts = resolve(OsimOptions, options, changes)
    check_outputs(
        {"-o": output_path},
        inputs=[opts.config, opts.track, opts.markers],
        formats={"-o": (".osim",)},
    )
    geometry = load_geometry(opts.config)
    placed = None
    if opts.track is not None:
        mset = read_markerset(opts.markers)
        filtered = track_to_poses(opts.track, markers=opts.markers, fps=opts.fps).markers
        _, rest = skull_frame_markers(filtered, mset)
        # The set's names, found among the labels as ingest finds them (``Subject:Marker``
        # too); the model's markers take the set's names.
        names = list(filtered.names)
        wanted = [*mset.skull, *mset.mandible]
        found = resolve_markers(names, wanted, source=str(opts.track), markerset=mset.source)
        for name, k in found.items():
            names[k] = name
        placed = model_markers(rest, names, mset.skull, mset.mandible)
    meta = provenance("mastic osim", {"output": output_path, **asdict(opts)}, geometry=geometry)
    path = write_osim(geometry, output_path, meta, markers=placed)
    ranges = coordinate_ranges(geometry)
    summary = {
        "geometry": geometry.name,
        "fingerprint": geometry.fingerprint,
        "coordinates": dict(zip(COORDINATES, ranges.tolist(), strict=True)),
        "actuators": list(geometry.muscles),
        "markers": {k: v[0] for k, v in (placed or {}).items()},
    }
    return Report([path], summary)
