"""``mastic markers``: what a marker recording holds, and a marker-set skeleton."""

from __future__ import annotations

from pathlib import Path

from ..errors import UsageError
from ..motion.ingest import read_track
from ..motion.markers import marker_table, recording_summary, write_template
from ..options import MarkersOptions, resolve
from ..outputs import check_outputs
from ..resources import sample_track
from .report import Report


def run(
    input_path: str | Path | None = None,
    options: MarkersOptions | None = None,
    **changes,
) -> Report:
    """Describe a marker recording (``Report.table``: per marker % seen, longest gap).

    Parameters
    ----------
    input_path : path or None
        Marker track (CSV, TRC or C3D); None: the bundled chewing track.
    options : MarkersOptions, optional
        The settings; ``changes`` override them. With ``template``, also writes a
        marker-set skeleton (TOML) listing every label, for the user to sort into
        skull and mandible; an existing file is never replaced.

    Returns
    -------
    Report
        ``summary``: format, units, rate (Hz), frames, duration (s); ``table``: one row
        per marker.
    """
    opts = resolve(MarkersOptions, options, changes)
    input_path = Path(input_path) if input_path is not None else sample_track("chewing")
    template = opts.template
    check_outputs({"--template": template}, inputs=[input_path], formats={"--template": (".toml",)})
    if template is not None and Path(template).exists():
        # A marker set is edited by hand: a skeleton never replaces one.
        raise UsageError(
            f"template {template}: exists; give the name of a new file", param="template"
        )
    track = read_track(input_path, fps=opts.fps)
    outputs = [write_template(track, template)] if template is not None else []
    return Report(outputs, recording_summary(track), table=marker_table(track))
