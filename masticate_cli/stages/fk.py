"""``mastic fk``: lengths table -> FK table, hybrid network + Newton-type of order k."""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd

from ..columns import MM_PER_M
from ..errors import ModelMismatchError
from ..formats.tables import arrow_table, read_lengths_table, write_parquet, write_table
from ..kinematics.fk import STATUSES, set_threads, solve_fk, solve_fk_sequential, warm_up
from ..kinematics.geometry import Geometry, load_geometry
from ..kinematics.network import load_model
from ..kinematics.plausibility import fk_warnings, trusted_fk
from ..options import FKOptions, resolve
from ..outputs import POSE_FORMATS, check_outputs
from ..progress import notice
from ..provenance import provenance
from ..resources import default_pose_path
from ..track import LengthsTable
from .ik import sample_lengths
from .report import Report


def worst_residual_mm(residual_m: np.ndarray) -> float:
    """Return the largest residual of the solved frames, mm (non-finite: inf; none: NaN).

    Parameters
    ----------
    residual_m : (N,) float, metres
        The residuals of the frames that were solved.

    Returns
    -------
    float, mm
    """
    if residual_m.size == 0:
        return float("nan")
    if not np.isfinite(residual_m).all():
        return float("inf")
    return float(residual_m.max() * MM_PER_M)


def geometry_warnings(source, table: LengthsTable, geometry: Geometry) -> list[str]:
    """Warn when the lengths were computed for another geometry than the one solving.

    Parameters
    ----------
    source : path
        The lengths table, for the message.
    table : LengthsTable
        Its metadata holds the geometry fingerprint of the IK that wrote it.
    geometry : Geometry
        The geometry FK solves with.

    Returns
    -------
    list of str
        Empty, or one line: a different fingerprint, or an unreadable one.
    """
    src_geometry = table.meta.get("geometry")
    if not table.meta and Path(source).suffix.lower() == ".csv":
        return [
            f"{source}: no {Path(source).name}-metadata.json beside it (a CSV keeps its "
            "provenance there), so the geometry its lengths came from is not checked"
        ]
    src_fp = src_geometry.get("fingerprint") if isinstance(src_geometry, dict) else None
    if src_geometry is not None and not isinstance(src_fp, str):
        return [f"{source}: its metadata has no readable geometry fingerprint; not checked"]
    if src_fp and src_fp != geometry.fingerprint:
        return [
            f"{source}: lengths were computed for geometry {src_fp}, solving with "
            f"{geometry.fingerprint} ({geometry.path})"
        ]
    return []


def status_warnings(statuses: dict[str, int]) -> list[str]:
    """One line for the solved frames that did not converge, counting exactly what it lists.

    ``invalid_input`` frames (NaN lengths) are not in it: the input marked them
    invalid, or the NaN-lengths warning names them.

    Parameters
    ----------
    statuses : dict of str to int
        Frames per status.

    Returns
    -------
    list of str
        Empty when every solved frame converged; every frame listed is ``valid = false``.
    """
    failed = {k: v for k, v in statuses.items() if k not in ("converged", "invalid_input")}
    if not failed:
        return []
    listed = ", ".join(f"{k} {v}" for k, v in failed.items())
    return [f"{sum(failed.values())} frame(s) did not converge (written valid = false): {listed}"]


def _solve(lengths: np.ndarray, geometry: Geometry, opts: FKOptions):
    """Solve every frame with the options' guess.

    Returns (FKResult, network used or None, seconds): the seconds are those of the
    kernels' solve of every frame from its first guess, without a kernel's compile
    (``FKResult.compile_s``), the network's loading, the retries of failed frames from
    other starts and the flags (``trusted_fk``), so that time per frame is the solver's.
    """
    kw = dict(
        order=opts.order,
        tol=opts.tol,
        stop=opts.stop,
        max_iter=opts.max_iter,
        fallback=opts.fallback,
    )
    g = geometry
    net = None
    if opts.guess == "nn":
        net = load_model(opts.model, geometry=g)
    elif opts.guess == "previous":
        # The kernel of FKSolver.step: the network restarts it where it has one for
        # this geometry; without one, the rest pose starts it.
        try:
            net = load_model(opts.model, geometry=g)
        except ModelMismatchError:
            if opts.model is not None:
                raise
    t0 = time.perf_counter()
    if opts.guess == "nn":
        result = solve_fk(lengths, g.skull, g.mandible, model=net, announce=notice, **kw)
    elif opts.guess == "rest":
        result = solve_fk(lengths, g.skull, g.mandible, g.rest_pose, announce=notice, **kw)
    else:
        result = solve_fk_sequential(
            lengths, g.skull, g.mandible, g.rest_pose, model=net, jump_m=g.warm_start_jump_m,
            announce=notice, **kw,
        )  # fmt: skip
    seconds = time.perf_counter() - t0 - result.compile_s
    trusted = trusted_fk(
        result, lengths, g, guess=opts.guess, model=net, solver=kw, announce=notice
    )
    return trusted, net, seconds


def run(
    input_path: str | Path | None,
    output_path: str | Path,
    options: FKOptions | None = None,
    *,
    command: str = "mastic fk",
    **changes,
) -> Report:
    """Lengths table -> FK table (docs/formats.md) with per-frame diagnostics.

    Parameters
    ----------
    input_path : path or None
        Lengths table (Parquet/CSV, ``<muscle>_mm``; OpenSim .sto, metres); None: IK
        lengths of the bundled chewing pose table.
    output_path : path
        FK table: .parquet, .csv or OpenSim .mot (poses only).
    options : FKOptions, optional
        The settings; ``changes`` override them (``threads``: threads of the
        compiled FK kernel, None: all cores).
    command : str
        The command recorded in the provenance.

    Returns
    -------
    Report
        ``summary``: frames, converged, statuses, iterations, worst residual (mm),
        time (s), threads, solver settings; ``warnings``: geometry mismatch, NaN
        lengths, frames that did not converge.
    """
    opts = resolve(FKOptions, options, changes)
    check_outputs(
        {"-o": output_path},
        inputs=[input_path, opts.model, opts.config],
        formats={"-o": POSE_FORMATS},
    )
    geometry = load_geometry(opts.config)
    if input_path is None:
        input_path = default_pose_path()
        table = sample_lengths(geometry)
    else:
        table = read_lengths_table(input_path, geometry)
    warnings = geometry_warnings(input_path, table, geometry)
    lengths = table.lengths
    if table.valid is not None:
        lengths[~table.valid] = np.nan
    nan_rows = ~np.isfinite(lengths).all(1)
    marked = ~table.valid if table.valid is not None else np.zeros(len(lengths), bool)
    if (nan_rows & ~marked).any():
        warnings.append(
            f"{input_path}: {int((nan_rows & ~marked).sum())} frame(s) with NaN lengths "
            "(status invalid_input)"
        )

    threads_used = set_threads(opts.threads)
    # Compile (first run) or load the kernels before the clock starts: time_s is the
    # solve alone (_solve).
    warm_up(sequential=opts.guess == "previous", announce=notice)
    result, net, elapsed = _solve(lengths, geometry, opts)
    model_info = net.describe() if net is not None else None
    del lengths
    table.lengths = None  # long tables: free the input before the output is built

    codes = result.status_codes()
    counts = np.bincount(codes, minlength=len(STATUSES))
    statuses = {STATUSES[k]: int(n) for k, n in enumerate(counts) if n}
    solved = codes != STATUSES.index("invalid_input")
    converged = codes == STATUSES.index("converged")
    warnings += status_warnings(statuses)
    warnings += fk_warnings(result, table.time_s)
    summary = {
        "input": str(input_path),
        "frames": len(codes),
        "converged": int(converged.sum()),
        "statuses": statuses,
        "iterations_mean": float(result.iterations[solved].mean()) if solved.any() else 0.0,
        "iterations_max": int(result.iterations.max(initial=0)),
        "solved": int(solved.sum()),
        # Of the converged frames: a failed frame's residual is no result (its status says so).
        "residual_max_mm": worst_residual_mm(result.residual[converged]),
        "fallback_frames": int(result.fallback.sum()),
        "restarted_frames": int((result.flags["restart"] > 0).sum()),
        "outside_workspace": int((converged & ~result.flags["in_workspace"]).sum()),
        "pose_jumps": int(result.flags["pose_jump"].sum()),
        "time_s": elapsed,
        "threads": threads_used,
        "settings": result.settings | {"guess": opts.guess},
    }
    meta = provenance(
        command,
        {"input": input_path, "output": output_path, **asdict(opts)},
        geometry=geometry,
        solver=result.settings | {"guess": opts.guess, "threads": threads_used},
        model=model_info,
    )
    # Straight from the result arrays to Arrow (no DataFrame copy): long tables fit.
    columns = result.columns(table.time_s, table.valid, codes=codes, in_place=True)
    del result
    if Path(output_path).suffix.lower() == ".parquet":
        write_parquet(arrow_table(columns), output_path, meta)
    else:
        write_table(pd.DataFrame(columns, copy=False), output_path, meta)
    return Report([Path(output_path)], summary, warnings)
