"""``mastic bench``: the paper's Tables 1 and 2 and the wider comparison, measured."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np

from ..analysis import bench
from ..columns import POSE_COLUMNS
from ..errors import BadDataError, ModelMismatchError
from ..formats.csvw import write_csv
from ..formats.tables import read_lengths_table, table_columns, write_parquet
from ..kinematics.fk import warm_up
from ..kinematics.geometry import Geometry, load_geometry
from ..kinematics.ik import inverse_kinematics
from ..kinematics.network import load_model
from ..options import STOP_RULES, BenchOptions, resolve
from ..outputs import check_output_folder, check_outputs, write_text
from ..progress import notice
from ..provenance import machine_info, provenance
from ..resources import paper_model_path, sample_track
from .ik import load_poses
from .report import Report

BENCH_TRACKS = ("chewing", "opening")
QUICK_STRIDE = 10  # --quick: every 10th frame
OUTPUT_FILES = ("bench.parquet", "bench.csv", "bench_frames.parquet", "bench.md")


def bench_inputs(paths, geometry: Geometry, *, quick: bool, fps: float | None = None) -> dict:
    """Name -> (lengths (T, 6) m, truth poses (T, 6) m/rad) for the bench.

    Parameters
    ----------
    paths : sequence of path or None
        Pose tables, marker tracks or lengths tables; empty: the bundled tracks.
        A pose table or marker track gives its poses as truth; a lengths table
        has no truth (errors against truth are then NaN).
    geometry : Geometry
        The platform.
    quick : bool
        Keep every ``QUICK_STRIDE``-th frame.
    fps : float or None, Hz
        Frame rate overriding a marker track's own.

    Returns
    -------
    dict
        Named by ``bench.track_names``; a track with no valid frame is bad data.
    """
    stride = QUICK_STRIDE if quick else 1
    tracks = {}
    if not paths:
        paths = [sample_track(k, truth=True) for k in BENCH_TRACKS]
    paths = [Path(p) for p in paths]
    for p, name in zip(paths, bench.track_names(paths), strict=True):
        df_cols = set(table_columns(p)) if p.suffix.lower() != ".trc" else set()
        if any(c.endswith("_mm") for c in df_cols) and not set(POSE_COLUMNS) <= df_cols:
            table = read_lengths_table(p, geometry)
            lengths = table.lengths
            if table.valid is not None:
                lengths = np.where(table.valid[:, None], lengths, np.nan)
            truth = np.full_like(lengths, np.nan)
        else:
            poses = load_poses(p, fps=fps)
            truth = np.where(poses.mask[:, None], poses.pose, np.nan)
            lengths = inverse_kinematics(poses, geometry, rates=False).lengths
        keep = np.isfinite(lengths).all(1)
        if not keep.any():
            raise BadDataError(f"track {p}: no valid frame to solve ({len(keep)} frames)")
        tracks[name] = (lengths[keep][::stride], truth[keep][::stride])
    return tracks


def paper_network(geometry: Geometry):
    """Load the bundled paper network for TOH-paper, or return None and why (another geometry)."""
    try:
        return load_model(paper_model_path(), geometry=geometry), ""
    except ModelMismatchError:
        return None, "the bundled paper network is for the default jaw, not this geometry"


def run(
    output_dir: str | Path | None = None,
    options: BenchOptions | None = None,
    *,
    progress: Callable[[str, int, int], None] | None = None,
    **changes,
) -> Report:
    """Measure the paper's Tables 1 and 2 and the wider comparison; files in ``output_dir``.

    Parameters
    ----------
    output_dir : path or None
        Folder for bench.parquet, bench.csv, bench_frames.parquet and bench.md;
        None: nothing is written.
    options : BenchOptions, optional
        The settings; ``changes`` override them.
    progress : callable, optional
        Called as ``progress(label, runs done, runs in all)``.

    Returns
    -------
    Report
        ``summary``: ``markdown`` (the report) and ``settings``; ``table``: the summary
        (one row per track, method and stop level).
    """
    opts = resolve(BenchOptions, options, changes)
    tracks = list(opts.tracks) if opts.tracks else None
    if output_dir is not None:  # before the minutes of timing, not after
        out = Path(output_dir)
        check_output_folder(out)
        check_outputs(
            {f"-o {name}": out / name for name in OUTPUT_FILES} if out.is_dir() else {},
            inputs=[*(tracks or []), opts.model, opts.config],
        )
    geometry = load_geometry(opts.config)
    net = load_model(opts.model, geometry=geometry)
    paper_net, paper_note = paper_network(geometry)
    inputs = bench_inputs(tracks, geometry, quick=opts.quick, fps=opts.fps)
    repeats = 1 if opts.quick else opts.repeats
    # The first run's compile, said before it.
    warm_up(scalar=True, sequential=True, announce=notice)
    summary, frames = bench.run_bench(
        inputs,
        geometry,
        net,
        repeats=repeats,
        stop=opts.stop,
        max_iter=opts.max_iter,
        progress=progress,
        paper_net=paper_net,
    )
    machine = machine_info()
    settings = {
        "quick": opts.quick,
        "repeats": repeats,
        "tolerances": list(bench.TOLERANCES),
        "stop": opts.stop,
        "stop_rule": STOP_RULES[opts.stop],
        "max_iter": opts.max_iter,
        "frames_stride": QUICK_STRIDE if opts.quick else 1,
        "tracks": {k: len(v[0]) for k, v in inputs.items()},
        "track_files": dict(
            zip(inputs, map(str, tracks or [f"bundled {k}" for k in BENCH_TRACKS]), strict=True)
        ),
        "paper_network": paper_net.describe() if paper_net is not None else paper_note,
    }
    report_md = bench.markdown(summary, settings, machine, net, paper_net)
    outputs = []
    if output_dir is not None:
        out = Path(output_dir)
        out.mkdir(parents=True, exist_ok=True)
        meta = provenance(
            "mastic bench",
            {"output_dir": out, **asdict(opts)},
            geometry=geometry,
            bench=settings,
            machine=machine,
            model=net.describe(),
        )
        outputs = [
            write_parquet(summary, out / "bench.parquet", meta),
            write_csv(summary, out / "bench.csv", meta),
            write_parquet(frames, out / "bench_frames.parquet", meta),
            write_text(report_md + "\n", out / "bench.md"),
        ]
    return Report(outputs, {"markdown": report_md, "settings": settings}, table=summary)
