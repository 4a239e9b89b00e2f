"""``mastic synth``: a synthetic marker track with known truth, and its marker set."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

from ..errors import BadDataError
from ..formats.csvw import write_csv
from ..kinematics.geometry import load_geometry
from ..options import SynthOptions, resolve
from ..outputs import write_text
from ..provenance import provenance
from ..synth import calibration_session, markerset_toml, synth_track
from .report import Report


def run(
    kind: str,
    output_dir: str | Path,
    options: SynthOptions | None = None,
    **changes,
) -> Report:
    """Write a synthetic marker track, its truth pose table and its marker set.

    Parameters
    ----------
    kind : str
        One of ``synth.KINDS`` ("chewing", "opening"), checked by ``synth_track``; or
        "calibration": a landmark session (``synth.calibration_session``: the
        protocol, marker set, pivot and hold trials, and a chewing trial with its
        truth) for ``mastic calibrate``.
    output_dir : path
        Folder for ``<kind>.csv``, ``<kind>_truth.csv`` and ``<kind>_markers.toml``.
    options : SynthOptions, optional
        The settings; ``changes`` override them.

    Returns
    -------
    Report
        ``summary``: frames, kind, seed.
    """
    opts = resolve(SynthOptions, options, changes)
    out = Path(output_dir)
    if out.exists() and not out.is_dir():
        raise BadDataError(f"{out}: exists and is not a folder")
    geometry = load_geometry(opts.config)
    if kind == "calibration":
        files = calibration_session(geometry, seed=opts.seed)
        out.mkdir(parents=True, exist_ok=True)
        paths = [write_text(text, out / name) for name, text in files.items()]
        return Report(paths, {"frames": len(files["chewing.csv"].splitlines()) - 1, "kind": kind})
    markers, truth, markerset = synth_track(
        kind, geometry, seed=opts.seed, duration_s=opts.duration_s, head=opts.head
    )
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{kind}.csv", out / f"{kind}_truth.csv", out / f"{kind}_markers.toml"]
    meta = provenance(
        "mastic synth", {"kind": kind, "output_dir": out, **asdict(opts)}, geometry=geometry
    )
    write_csv(markers, paths[0], meta, float_format="%.4f")
    write_csv(truth, paths[1], meta, float_format="%.6f")
    write_text(markerset_toml(markerset), paths[2])
    return Report(paths, {"frames": len(markers), "kind": kind, "seed": opts.seed})
