"""Terminal renderings of the stages' reports: fixed-width tables and summary lines."""

from __future__ import annotations

import math

from ..columns import MM_PER_M


def muscle_summary(rows) -> str:
    """Render the IK muscle summary (min, max, range mm and %, peak mm/s), one muscle a line."""
    head = (
        f"{'muscle':<14}{'min mm':>9}{'max mm':>9}{'range mm':>10}{'range %':>9}{'peak mm/s':>11}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['muscle']:<14}{r['min_mm']:>9.2f}{r['max_mm']:>9.2f}{r['range_mm']:>10.2f}"
            f"{r['range_pct']:>9.1f}{r['peak_speed_mm_s']:>11.1f}"
        )
    return "\n".join(lines)


def fk_summary(s: dict, output, opts) -> list[str]:
    """Render the lines of ``mastic fk``: statuses, iterations, worst residual (mm), time."""
    return [
        f"mastic fk: {s['frames']} frames from {s['input']} -> {output}",
        f"  guess {opts.guess}, order {opts.order}, stop {opts.stop} < {opts.tol:g}, "
        f"threads {s['threads']}",
        f"  converged {s['converged']}/{s['frames']}   statuses: "
        + ", ".join(f"{k} {v}" for k, v in s["statuses"].items()),
        f"  iterations mean {s['iterations_mean']:.3f}, max {s['iterations_max']}; "
        f"worst residual {s['residual_max_mm']:.3g} mm; fallback {s['fallback_frames']}",
        f"  restarted from other starts {s.get('restarted_frames', 0)}; outside the "
        f"workspace {s.get('outside_workspace', 0)}; pose jumps {s.get('pose_jumps', 0)}",
        f"  time {s['time_s'] * 1e3:.1f} ms "
        f"({s['time_s'] / max(s['frames'], 1) * 1e6:.1f} us/frame)",
    ]


def marker_table(table) -> list[str]:
    """Render per marker the % of frames seen, the longest gap (s) and the rest position (mm)."""
    width = max([6, *(len(n) for n in table.marker)])
    lines = [f"  {'marker':<{width}}  seen %  longest gap s      x mm      y mm      z mm"]
    for row in table.itertuples():
        lines.append(
            f"  {row.marker:<{width}}  {row.seen_pct:6.1f}  {row.longest_gap_s:13.3f}"
            f"  {row.x_mm:8.1f}  {row.y_mm:8.1f}  {row.z_mm:8.1f}"
        )
    return lines


def complete_windows(windows, rest, *, shown: int = 8) -> list[str]:
    """Render the windows (s) where every marker is seen, and the proposed rest window."""
    if not windows:
        return ["  no frame sees every marker (positions: nan)"]
    spans = ", ".join(f"{a:.3f}-{b:.3f}" for a, b in windows[:shown])
    more = f" and {len(windows) - shown} more" if len(windows) > shown else ""
    return [
        f"  every marker seen: {spans}{more} s",
        f"  positions: mean over {rest[0]:.3f}-{rest[1]:.3f} s (lab frame)",
    ]


def harmonics_rows(rows) -> list[str]:
    """Render per muscle the mean (mm), first amplitude (mm), R^2 and rms residual (mm)."""
    return [
        f"  {r['muscle']:<14} mean {r['mean_mm']:8.3f} mm  a1 {r['a1_mm']:7.3f} mm  "
        f"R2 {r['r2']:.4f}  rms {r['rms_mm']:.3f} mm"
        for _, r in rows.iterrows()
    ]


def robot_report(df) -> str:
    """Render the feasibility report: range, stroke, peak speed and acceleration vs limits."""
    head = (
        f"{'muscle':<14}{'min mm':>8}{'max mm':>8}{'stroke mm':>14}{'margin':>8}"
        f"{'peak mm/s':>10}{'limit':>7}"
        f"{'margin':>8}{'peak mm/s2':>11}{'limit':>7}{'margin':>8}{'first viol. s':>15}"
    )
    lines = [head]
    for _, r in df.iterrows():
        stroke = (
            f"{r['length_min_mm']:.1f}..{r['length_max_mm']:.1f}"
            if r["length_max_mm"] == r["length_max_mm"]
            else "-"
        )
        viol = (
            f"{r['first_violation_s']:.3f} {r['first_violation_limit']}"
            if r["first_violation_limit"]
            else "-"
        )
        lines.append(
            f"{r['muscle']:<14}{r['min_mm']:>8.2f}{r['max_mm']:>8.2f}{stroke:>14}"
            f"{_pct(min(r['length_min_margin_pct'], r['length_max_margin_pct'])):>8}"
            f"{r['peak_speed_mm_s']:>10.1f}{_num(r['speed_limit_mm_s']):>7}"
            f"{_pct(r['speed_margin_pct']):>8}{r['peak_accel_mm_s2']:>11.0f}"
            f"{_num(r['accel_limit_mm_s2']):>7}{_pct(r['accel_margin_pct']):>8}{viol:>15}"
        )
    return "\n".join(lines)


def _num(value: float) -> str:
    # A limit the config does not set is NaN in the report file and "-" on the terminal.
    return "-" if value != value else f"{value:.0f}"


def _pct(value: float) -> str:
    return "-" if value != value else f"{value:.0f}%"


def time_scale_line(s: dict, fit: bool) -> str:
    """Say what ``mastic robot`` did about the speed and acceleration limits."""
    b = s["binding"]
    if b is None:
        return "  time scale k = 1: the config sets no speed or acceleration limit"
    if s["time_scale"] <= 1:
        return (
            f"  time scale k = 1: within every speed and acceleration limit (closest: "
            f"{b['muscle']} {b['limit']}, at {b['ratio']:.3f} of it)"
        )
    if fit:
        return f"  slowed by k = {s['time_scale']:.4f}: {b['muscle']} {b['limit']} limit binds"
    return (
        f"  time scale needed k = {s['time_scale']:.4f} ({b['muscle']} {b['limit']} "
        "limit binds; not applied, use --fit)"
    )


def coordinate_ranges(coordinates: dict) -> list[str]:
    """Render the OpenSim model's coordinate ranges, mm for x y z and degrees for the angles."""
    lines = []
    for name, (lo, hi) in coordinates.items():
        scale, unit = (MM_PER_M, "mm") if name in ("x", "y", "z") else (math.degrees(1), "deg")
        lines.append(f"  coordinate {name:<6} range {lo * scale:9.3f} .. {hi * scale:9.3f} {unit}")
    return lines


def analysis_summary(s: dict) -> list[str]:
    """Render the jaw-motion analysis lines of ``mastic run``: ROM, cycles, axes, notes."""
    lines = []
    if "rom" in s:
        lines.append(f"rom:    max opening {s['rom']['max_opening_mm']:.2f} mm")
    if "cycles" in s:
        c = s["cycles"]
        lines.append(
            f"cycles: {c['cycles']} ({c['flagged']} flagged), {c['frequency_hz']:.3f} Hz, "
            f"duration CV {cv_text(c['duration_cv'])}"
        )
    if "helical" in s:
        h = s["helical"]
        lines.append(
            f"helical: {h['windows']} axes, hinge RMS residual {h['hinge_rms_residual_mm']:.3f} mm"
        )
    return lines + [f"note:   {n}" for n in s.get("notes", [])]


def run_summary(s: dict) -> list[str]:
    """Render one line per stage of ``mastic run`` (the IK muscle summary after its line)."""
    lines = []
    if "ingest" in s:
        lines.append(
            f"ingest: {s['ingest']['frames']} frames, {s['ingest']['invalid_frames']} "
            f"invalid, low-pass {s['ingest']['filter']['cutoff_hz']:g} Hz"
        )
    lines.append(f"ik:     {s['ik']['frames']} frames")
    lines.append(muscle_summary(s["ik"]["muscles"]))
    f = s["fk"]
    invalid = f["statuses"].get("invalid_input", 0)
    lines.append(
        f"fk:     converged {f['converged']} of {f['frames'] - invalid} valid frames "
        f"({invalid} invalid), iterations mean "
        f"{f['iterations_mean']:.3f} max {f['iterations_max']}, worst residual "
        f"{f['residual_max_mm']:.2g} mm, {f['time_s'] * 1e3:.1f} ms"
    )
    if "harmonics" in s:
        lines.append(f"harmonics: f0 {s['harmonics']['f0_hz']:.3f} Hz")
    lines += analysis_summary(s)
    if "robot" in s:
        b = s["robot"]["binding"]
        lines.append(
            f"robot:  {s['robot']['frames']} setpoints at {s['robot']['rate_hz']:g} Hz, "
            f"time scale k = {s['robot']['applied_scale']:.4f}"
            + (f" ({b['muscle']} {b['limit']} limit binds)" if b else "")
        )
    return lines


def cohort_table(c) -> list[str]:
    """Render the batch's cohort: per recording its status, frames, valid % and f0 (Hz)."""
    width = max(12, *(len(n) + 2 for n in c["recording"]))
    lines = [f"{'recording':<{width}}{'status':<8}{'frames':>8}{'valid %':>9}{'f0 Hz':>8}"]
    for _, r in c.iterrows():
        numbers = (
            f"{r['frames']:>8}{r['valid_pct']:>9.1f}{r['f0_hz']:>8.3f}"
            if r["status"] == "ok"
            else f"{'-':>8}{'-':>9}{'-':>8}"
        )
        lines.append(f"{r['recording']:<{width}}{r['status']:<8}{numbers}")
    return lines


def cv_text(cv: float) -> str:
    """Render a coefficient of variation: "n/a" where one cycle gives none."""
    return "n/a (one cycle)" if cv != cv else f"{cv:.3f}"
