"""Peak memory of `mastic fk` on long lengths tables, measured with /usr/bin/time -v.

Not part of `make test`. Run: `python benchmarks/memory_fk.py [--frames 2000000 10000000]`.
For each size it writes a lengths table (the bundled chewing track repeated,
IK lengths) to a temporary folder, runs `mastic fk` on it in a child process
under `/usr/bin/time -v`, and compares the peak resident set with the sizes of
the input and output tables in memory (their columns' bytes). Prints a table
and writes benchmarks/memory_fk.json.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from masticate_cli.columns import MM_PER_M, length_columns
from masticate_cli.geometry import load_geometry
from masticate_cli.kinematics import leg_lengths
from masticate_cli.pipeline import data_path
from masticate_cli.tables import read_pose_table


def write_lengths(path: Path, frames: int) -> int:
    """A lengths Parquet of ``frames`` rows; returns its in-memory size in bytes."""
    g = load_geometry()
    poses = read_pose_table(data_path("sample_tracks/chewing_truth.csv"))
    L = leg_lengths(poses.pose[poses.mask], g.skull, g.mandible) * MM_PER_M
    reps = int(np.ceil(frames / len(L)))
    cols = {"time_s": np.arange(frames) / 250.0}
    for k, name in enumerate(length_columns(g.muscles)):
        cols[name] = np.tile(L[:, k], reps)[:frames]
    table = pa.table(cols)
    pq.write_table(table, path)
    return table.nbytes


def table_bytes(path: Path) -> int:
    return pq.read_table(path).nbytes


def measure(frames: int, folder: Path) -> dict:
    src, out = folder / f"lengths_{frames}.parquet", folder / f"fk_{frames}.parquet"
    in_bytes = write_lengths(src, frames)
    mastic = Path(sys.executable).with_name("mastic")
    cmd = ["/usr/bin/time", "-v", str(mastic), "fk", str(src), "-o", str(out), "--guess", "nn"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"mastic fk failed on {frames} frames:\n{proc.stderr[-2000:]}")
    peak_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)[1])
    wall = re.search(r"Elapsed \(wall clock\) time .*: (\S+)", proc.stderr)[1]
    out_bytes = table_bytes(out)
    src.unlink()
    out.unlink()
    peak = peak_kb * 1024
    return {
        "frames": frames,
        "peak_rss_mb": peak / 1e6,
        "input_table_mb": in_bytes / 1e6,
        "output_table_mb": out_bytes / 1e6,
        "peak_over_tables": peak / (in_bytes + out_bytes),
        "peak_bytes_per_frame": peak / frames,
        "wall": wall,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, nargs="+", default=[2_000_000, 10_000_000])
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.frames:
            rows.append(measure(n, Path(tmp)))
            r = rows[-1]
            print(
                f"{n:>10} frames: peak RSS {r['peak_rss_mb']:.0f} MB, tables in "
                f"{r['input_table_mb']:.0f} + out {r['output_table_mb']:.0f} MB, "
                f"peak / tables {r['peak_over_tables']:.2f}, "
                f"{r['peak_bytes_per_frame']:.0f} B/frame, wall {r['wall']}"
            )
    Path(__file__).with_name("memory_fk.json").write_text(json.dumps(rows, indent=2) + "\n")


if __name__ == "__main__":
    main()
