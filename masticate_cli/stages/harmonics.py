"""``mastic harmonics``: lengths table -> Fourier series of each muscle length."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from ..analysis.cycles import chewing_window
from ..analysis.harmonics import fit_harmonics, harmonics_rows
from ..analysis.options import HarmonicsOptions
from ..columns import MM_PER_M, TIME, length_columns
from ..errors import BadDataError, UsageError
from ..formats.tables import read_lengths_table, write_table
from ..kinematics.geometry import load_geometry
from ..options import resolve
from ..outputs import TABLE_FORMATS, check_outputs
from ..provenance import provenance
from ..resources import default_pose_path
from .ik import sample_lengths
from .report import Report

# Longest synthesised series: ten million rows (some 500 MB of table).
MAX_SERIES_ROWS = 10_000_000


def fit_window(time_s: np.ndarray, lengths: np.ndarray, opts: HarmonicsOptions):
    """Choose the frames to fit: the window given, else the detected chewing part, else all.

    Parameters
    ----------
    time_s : (T,) float, s
    lengths : (T, M) float, m (NaN: invalid frames)
    opts : HarmonicsOptions
        ``start_s``/``end_s`` if given; else with ``chewing_only`` the chewing part
        (``analysis.cycles.chewing_window``).

    Returns
    -------
    start_s, end_s : float or None, s
    window : dict
        What the provenance records: the window and where it came from.
    """
    if opts.start_s is not None or opts.end_s is not None or not opts.chewing_only:
        how = "given" if opts.start_s is not None or opts.end_s is not None else "whole recording"
        return opts.start_s, opts.end_s, {"start_s": opts.start_s, "end_s": opts.end_s, "how": how}
    try:
        found = chewing_window(time_s, lengths)
    except BadDataError:  # not uniformly sampled: no cycles, the whole recording
        found = None
    if found is None:
        return None, None, {"start_s": None, "end_s": None, "how": "no chewing found: all"}
    return *found, {"start_s": found[0], "end_s": found[1], "how": "detected chewing part"}


def run(
    input_path: str | Path | None,
    output_path: str | Path,
    options: HarmonicsOptions | None = None,
    *,
    command: str = "mastic harmonics",
    **changes,
) -> Report:
    """Lengths table -> harmonics table (docs/formats.md); optionally the synthesised series.

    Parameters
    ----------
    input_path : path or None
        Lengths table; None: IK lengths of the bundled chewing pose table.
    output_path : path
        Harmonics table (.parquet or .csv): mm, deg, Hz.
    options : HarmonicsOptions, optional
        The settings; ``changes`` override them. With ``resample_hz`` the fitted
        series (``cycles`` cycles) goes to ``resampled_path`` (default
        ``<output>_series.parquet``).
    command : str
        The command recorded in the provenance.

    Returns
    -------
    Report
        ``summary``: ``f0_hz``, ``estimated``, ``rows`` (the table) and ``fit``
        (the ``HarmonicFit``, SI); ``table``: the harmonics table.
    """
    opts = resolve(HarmonicsOptions, options, changes)
    resampled_path = opts.resampled_path
    if opts.resample_hz is not None and resampled_path is None:
        resampled_path = Path(output_path).with_name(Path(output_path).stem + "_series.parquet")
    check_outputs(
        {"-o": output_path, "--series": resampled_path if opts.resample_hz is not None else None},
        inputs=[input_path, opts.config],
        formats={"-o": TABLE_FORMATS, "--series": TABLE_FORMATS},
    )
    geometry = load_geometry(opts.config)
    if input_path is None:
        input_path = default_pose_path()
        table = sample_lengths(geometry)
    else:
        table = read_lengths_table(input_path, geometry)
    lengths = table.lengths.copy()
    if table.valid is not None:
        lengths[~table.valid] = np.nan
    start_s, end_s, window = fit_window(table.time_s, lengths, opts)
    # Frames outside [start_s, end_s] (e.g. a rest window before chewing) are left out.
    lengths[table.time_s < (start_s if start_s is not None else -np.inf)] = np.nan
    lengths[table.time_s > (end_s if end_s is not None else np.inf)] = np.nan
    try:
        fit = fit_harmonics(table.time_s, lengths, harmonics=opts.harmonics_k, f0_hz=opts.f0_hz)
    except BadDataError as exc:
        raise BadDataError(f"{input_path}: {exc}") from None
    df = pd.DataFrame(harmonics_rows(fit, geometry.muscles))
    settings = {
        "harmonics": opts.harmonics_k,
        "f0_hz": fit.f0_hz,
        "f0_estimated": fit.f0_estimated,
        "series": "mean + sum_k a_k cos(2 pi k f0 t + phase_k)",
        "window": window,
    }
    meta = provenance(
        command,
        {"input": input_path, "output": output_path, **asdict(opts)},
        geometry=geometry,
        harmonics=settings,
    )
    if opts.resample_hz is not None:
        rows = float(np.ceil(opts.cycles / fit.f0_hz * opts.resample_hz))
        if rows > MAX_SERIES_ROWS:
            raise UsageError(
                f"cycles {opts.cycles} at resample_hz {opts.resample_hz:g} "
                f"(f0 {fit.f0_hz:.4g} Hz) gives {rows:.3g} rows, more than {MAX_SERIES_ROWS:,}",
                param=("cycles", "resample_hz"),
            )
    outputs = [write_table(df, output_path, meta)]
    if opts.resample_hz is not None:
        t = np.arange(int(rows)) / opts.resample_hz
        series = pd.DataFrame({TIME: t})
        for name, col in zip(length_columns(geometry.muscles), fit.evaluate(t).T, strict=True):
            series[name] = col * MM_PER_M
        extra = {"resample_hz": opts.resample_hz, "cycles": opts.cycles}
        outputs.append(write_table(series, resampled_path, meta | extra))
    invalid = 0 if table.valid is None else int((~table.valid).sum())
    warnings = [f"{input_path}: {invalid} invalid frame(s) left out of the fit"] if invalid else []
    return Report(
        outputs,
        {
            "f0_hz": fit.f0_hz,
            "estimated": fit.f0_estimated,
            "invalid_frames": invalid,
            "rows": df,
            "fit": fit,
            "window": window,
        },
        warnings,
        table=df,
    )
