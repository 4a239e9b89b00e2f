"""Peak memory of `mastic ik` and `mastic fk` on long tables, against the tables' size.

Not part of `make test`. Run: `make memory` or
`python benchmarks/memory.py [--frames 2000000 10000000] [--commands ik fk]`;
`fk` solves the lengths `ik` wrote.
Each run is a separate `mastic` process measured with `/usr/bin/time -v` (maximum
resident set size). "Tables" is the in-memory size of the input and output tables
(8 bytes a number, 1 a flag), the issue's yardstick: peak RSS should stay within
twice that. Writes benchmarks/memory.json.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from masticate_cli.columns import POSE_COLUMNS

BIN = Path(sys.executable).with_name("mastic")


def pose_table(path: Path, frames: int) -> int:
    """A chewing-like pose table of ``frames`` rows at 250 Hz; returns its in-memory bytes."""
    t = np.arange(frames) / 250.0
    phase = 2 * np.pi * 1.25 * t
    cols = {"time_s": t}
    amp = (1.0, 0.5, -3.0, 1.0, 8.0, 0.5)  # mm and deg
    for k, (c, a) in enumerate(zip(POSE_COLUMNS, amp, strict=True)):
        cols[c] = a * np.sin(phase + k)
    pq.write_table(pa.table(cols), path)
    return frames * 8 * len(cols)


def peak_rss_mb(args: list[str]) -> tuple[float, float]:
    """Max RSS (MB) and wall time (s) of one mastic command."""
    proc = subprocess.run(
        ["/usr/bin/time", "-v", str(BIN), *args], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed: {proc.stderr.strip().splitlines()[-1]}")
    rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)[1])
    wall = re.search(r"Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)", proc.stderr)
    h, m, s = (float(x) if x else 0.0 for x in wall.groups())
    return rss_kb / 1024, 3600 * h + 60 * m + s


def table_bytes(path: Path, *, read_by_fk: bool = False) -> int:
    """In-memory size of a table's columns (8 bytes a number, 1 a flag).

    read_by_fk: count only what ``fk`` reads of a lengths table (time, lengths, valid).
    """
    meta = pq.read_metadata(path)
    fields = pq.read_schema(path)
    if read_by_fk:
        fields = [f for f in fields if f.name in ("time_s", "valid") or f.name.endswith("_mm")]
    width = sum(1 if pa.types.is_boolean(f.type) else 8 for f in fields)
    return meta.num_rows * width


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, nargs="+", default=[2_000_000, 10_000_000])
    ap.add_argument("--commands", nargs="+", default=["ik", "fk"])
    args = ap.parse_args()
    rows = []
    work = Path(tempfile.mkdtemp(prefix="mastic-mem-"))
    try:
        for n in args.frames:
            pose = work / "pose.parquet"
            in_bytes = pose_table(pose, n)
            lengths = work / "lengths.parquet"
            steps = {
                "ik": (["ik", str(pose), "-o", str(lengths)], pose, lengths, in_bytes),
                "fk": (["fk", str(lengths), "-o", str(work / "fk.parquet")], lengths, None, None),
            }
            for cmd in args.commands:
                argv, src, out, src_bytes = steps[cmd]
                out = out or work / "fk.parquet"
                rss, wall = peak_rss_mb(argv)
                read = src_bytes or table_bytes(src, read_by_fk=cmd == "fk")
                tables = read + table_bytes(out)
                row = {
                    "command": cmd,
                    "frames": n,
                    "peak_rss_mb": round(rss, 1),
                    "tables_mb": round(tables / 2**20, 1),
                    "ratio": round(rss * 2**20 / tables, 2),
                    "bytes_per_frame": round(rss * 2**20 / n),
                    "wall_s": wall,
                }
                rows.append(row)
                print(row, flush=True)
    finally:
        shutil.rmtree(work)
    Path(__file__).with_name("memory.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
