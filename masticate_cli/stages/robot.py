"""``mastic robot``: lengths (or harmonics) table -> actuator setpoints and feasibility."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..columns import TIME, length_columns
from ..errors import BadDataError, UsageError
from ..formats.tables import (
    check_finite,
    numeric_column,
    read_lengths_table,
    read_table,
    table_columns,
    write_table,
)
from ..kinematics.geometry import ActuatorLimits, Geometry, load_geometry
from ..options import RobotOptions, resolve
from ..outputs import TABLE_FORMATS, check_outputs
from ..provenance import provenance
from ..resources import default_pose_path
from ..robot.setpoints import (
    HarmonicMotion,
    SplineMotion,
    feasibility,
    first_violations,
    harmonics_from_table,
    sample,
    setpoint_count,
    time_scale,
)
from .ik import sample_lengths
from .report import Report

# Setpoint rows one robot call may write (10 million: about 2 GB of CSV).
MAX_SETPOINTS = 10_000_000


def robot_motion(input_path, geometry: Geometry, *, cycles: int | None, warnings: list):
    """Build the C2 motion of a lengths table (spline) or a harmonics table (``cycles``).

    Frames marked ``valid = false`` are left out and the spline bridges them (with a
    warning); a NaN in a frame not so marked is bad data.

    Parameters
    ----------
    input_path : path or None
        Lengths or harmonics table; None: IK lengths of the bundled chewing pose table.
    geometry : Geometry
        Names the muscles.
    cycles : int or None
        Cycles of the series, for a harmonics table (and only for one).
    warnings : list of str
        Appended to.

    Returns
    -------
    motion : SplineMotion or HarmonicMotion
    input_rate_hz : float or None, Hz
    settings : dict
    """
    if input_path is None:
        table = sample_lengths(geometry)
        source = str(default_pose_path())
    else:
        source = str(input_path)
        if "f0_hz" in table_columns(input_path):
            if cycles is None:
                raise UsageError(f"{source} is a harmonics table: give cycles N", param="cycles")
            fit = harmonics_from_table(read_table(input_path), geometry.muscles, source=source)
            return HarmonicMotion(fit, cycles), None, {"input_kind": "harmonics", "cycles": cycles}
        table = read_lengths_table(input_path, geometry)
    if cycles is not None:
        raise UsageError(
            f"cycles applies to a harmonics table; {source} is a lengths table", param="cycles"
        )
    t = table.time_s  # finite and strictly increasing: read_lengths_table saw to it
    check_finite(table.lengths, length_columns(geometry.muscles), table.valid, source=source)
    keep = np.ones(t.size, bool) if table.valid is None else table.valid
    if keep.sum() < 2:
        raise BadDataError(f"{source}: need at least 2 valid frames, got {int(keep.sum())}")
    idx = np.flatnonzero(keep)
    bridged = int((~keep[idx[0] : idx[-1] + 1]).sum())
    if bridged:
        gaps = np.diff(t[idx])
        warnings.append(
            f"{source}: {bridged} invalid frame(s) inside the motion bridged by the spline "
            f"(longest gap {gaps.max():.3g} s)"
        )
    trimmed = int(idx[0] + (t.size - 1 - idx[-1]))
    if trimmed:
        warnings.append(f"{source}: {trimmed} invalid frame(s) at the ends left out")
    rate = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else None
    settings = {"input_kind": "lengths", "bridged_frames": bridged, "trimmed_frames": trimmed}
    return SplineMotion(t[keep], table.lengths[keep]), rate, settings


def check_run_rate(input_path: Path, rate_hz: float, config) -> ActuatorLimits | None:
    """Check ``run``'s setpoint rate before anything is written; return the config's limits.

    Refuses a rate below the recording's own when its time column is readable
    up front (a CSV or Parquet table with time_s); a rate below a TRC's is
    refused later, by ``run``'s robot stage.

    Parameters
    ----------
    input_path : Path
        The recording.
    rate_hz : float, Hz
        The controller rate asked for (``RunOptions.validate`` checked its range).
    config : path or None
        Geometry config (TOML, mm).

    Returns
    -------
    ActuatorLimits or None
        The config's [actuators]; None: no setpoints are written.
    """
    actuators = load_geometry(config).actuators
    if input_path.suffix.lower() in TABLE_FORMATS and TIME in table_columns(input_path):
        t = numeric_column(read_table(input_path), TIME, source=str(input_path))
        t = t[np.isfinite(t)]
        if t.size and (t[-1] - t[0]) > MAX_SETPOINTS / rate_hz:
            raise UsageError(
                f"rate_hz {rate_hz:g}: {t[-1] - t[0]:.4g} s of recording would take more "
                f"than {MAX_SETPOINTS} setpoints; lower the rate",
                param="rate_hz",
            )
        dt = np.diff(t)
        if dt.size and np.median(dt) > 0 and rate_hz < (1 - 1e-9) / np.median(dt):
            raise UsageError(
                f"rate_hz {rate_hz:g} is below the rate of {input_path} "
                f"({1 / np.median(dt):.6g} Hz); mastic robot --allow-downsample can do that",
                param="rate_hz",
            )
    return actuators


def _stroke_warnings(first: dict, report, muscles) -> list[str]:
    """Warn once per stroke limit a muscle crosses (slowing cannot fix those)."""
    warnings = []
    for m, name in enumerate(muscles):
        for limit, side in (("length_min", "below"), ("length_max", "above")):
            if np.isfinite(first[limit][m]):
                r = report.iloc[m]
                warnings.append(
                    f"stroke: {name} goes {side} {limit} at t = {first[limit][m]:.4f} s "
                    f"(range {r['min_mm']:.2f}..{r['max_mm']:.2f} mm, limits "
                    f"{r['length_min_mm']:g}..{r['length_max_mm']:g} mm); "
                    "slowing the motion cannot fix this"
                )
    return warnings


def run(
    input_path: str | Path | None,
    output_path: str | Path,
    options: RobotOptions | None = None,
    *,
    command: str = "mastic robot",
    **changes,
) -> Report:
    """Lengths (or harmonics) table -> actuator setpoints at ``rate_hz`` and a feasibility report.

    Resamples with a C2 interpolant, speed and acceleration analytic from it;
    with ``fit`` the motion is slowed by the smallest k that respects every
    speed and acceleration limit of the config's [actuators]. Stroke violations
    cannot be fixed by slowing: they are reported as warnings.

    Parameters
    ----------
    input_path : path or None
        Lengths table, or a harmonics table with ``cycles``; None: IK lengths of the
        bundled chewing pose table.
    output_path : path
        Setpoints table (.csv or .parquet): mm, mm/s, mm/s^2.
    options : RobotOptions, optional
        The settings; ``changes`` override them.
    command : str
        The command recorded in the provenance.

    Returns
    -------
    Report
        ``summary``: frames, duration (s), rates (Hz), time scale k, binding limit;
        ``table``: the feasibility report, one row per muscle.
    """
    opts = resolve(RobotOptions, options, changes)
    rate_hz, fit = opts.rate_hz, opts.fit
    check_outputs(
        {"-o": output_path, "--report": opts.report_path},
        inputs=[input_path, opts.config],
        formats={"-o": TABLE_FORMATS, "--report": TABLE_FORMATS},
    )
    geometry = load_geometry(opts.config)
    limits = geometry.actuators
    if fit and (limits is None or not limits.has_rate_limit):
        raise UsageError(
            f"fit: config {geometry.path} sets no speed_mm_s or accel_mm_s2 in "
            "[actuators], so there is nothing to fit the motion to",
            param="fit",
        )
    warnings: list[str] = []
    motion, input_rate, settings = robot_motion(
        input_path, geometry, cycles=opts.cycles, warnings=warnings
    )
    if input_rate is not None and rate_hz < input_rate * (1 - 1e-9) and not opts.allow_downsample:
        raise UsageError(
            f"rate_hz {rate_hz:g} is below the input's rate {input_rate:.6g} Hz; "
            "give allow_downsample to sample more coarsely than the recording",
            param=("rate_hz", "allow_downsample"),
        )
    peak_speed, peak_accel = motion.peaks()
    scale = time_scale(peak_speed, peak_accel, limits)
    k = scale.k if fit else 1.0
    n = setpoint_count(motion, rate_hz, time_scale=k)
    duration = (motion.end_s - motion.start_s) * k
    if n > MAX_SETPOINTS and k > 1 and setpoint_count(motion, rate_hz) <= MAX_SETPOINTS:
        # The slowing, not the rate, is what overflows: say which limit asks for it.
        raise BadDataError(
            f"config {geometry.path}: with --fit the {geometry.muscles[scale.muscle]} "
            f"{scale.limit} limit slows the motion by k = {k:.3g} (to {duration:.3g} s: "
            f"{'more than 1e18' if n >= 2**62 else n} setpoints at {rate_hz:g} Hz, more than "
            f"{MAX_SETPOINTS}); check the [actuators] limits of the config"
        )
    if n > MAX_SETPOINTS:
        raise UsageError(
            f"rate_hz {rate_hz:g}: {n} setpoints ({(motion.end_s - motion.start_s) * k:.4g} s"
            f"{' slowed' if k > 1 else ''}) is more than {MAX_SETPOINTS}; lower the rate",
            param="rate_hz",
        )
    sp = sample(motion, rate_hz, time_scale=k)
    muscles = geometry.muscles
    report = feasibility(sp, limits, muscles, k=scale.k)

    binding = None
    if scale.muscle is not None:
        binding = {"muscle": muscles[scale.muscle], "limit": scale.limit, "ratio": scale.ratio}
    first = first_violations(sp, limits)
    warnings += _stroke_warnings(first, report, muscles)
    if not fit and scale.k > 1:
        times = np.fmin(first["speed"], first["accel"])
        where = "between samples"
        if np.isfinite(times).any():
            m = int(np.nanargmin(times))
            where = f"first {muscles[m]}, at t = {times[m]:.4f} s"
        warnings.append(
            f"the motion exceeds a speed or acceleration limit ({where}); "
            f"--fit slows it by k = {scale.k:.4g}"
        )
    robot_settings = settings | {
        "interpolant": motion.kind,
        "input_rate_hz": input_rate,
        "rate_hz": rate_hz,
        "time_scale": scale.k,
        "time_scale_applied": k,
        "binding": binding,
        "derivatives": "analytic, from the interpolant",
    }
    meta = provenance(
        command,
        {"input": input_path, "output": output_path, **asdict(opts)},
        geometry=geometry,
        robot=robot_settings,
    )
    outputs = [write_table(sp.to_frame(muscles), output_path, meta)]
    if opts.report_path is not None:
        outputs.append(write_table(report, opts.report_path, meta))
    summary = {
        "input": str(input_path if input_path is not None else default_pose_path()),
        "frames": len(sp.time_s),
        "duration_s": float(sp.time_s[-1] - sp.time_s[0]),
        "rate_hz": rate_hz,
        "input_rate_hz": input_rate,
        "time_scale": scale.k,
        "applied_scale": k,
        "binding": binding,
        "has_limits": limits is not None,
    }
    return Report(outputs, summary, warnings, report)
