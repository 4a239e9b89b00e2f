"""Real recordings, read by mastic and by a reference reader: one row per file.

Not part of `make test` (the corpora are not in the repository: their licences
differ). Run: `make realfiles DIR=folder` or `python benchmarks/real_files.py
FOLDER [FOLDER ...]`. Every .c3d and .trc under the folders (recursive) is read

- by mastic (``masticate_cli.motion.ingest.read_track``, as every command reads it);
- by the reference reader, in a child process with a timeout, since a
  damaged file can crash or hang it: ezc3d for C3D, else (ezc3d cannot read
  SGI/MIPS files) the pure-Python ``c3d`` package; OpenSim's TRC reader
  (``opensim.TimeSeriesTableVec3``) for TRC.

Columns: file; outcome (mastic against whichever reference reads the file);
mastic (ok, or refused: the one-line reason); frames (mastic's); then per
reference reader: same (largest coordinate difference where both see a
point, mm), differ (labels, points seen by one only, difference over 1e-3
mm), or fails (its error); ms (mastic's read time). The last line counts the
outcomes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from masticate_cli.errors import MasticError
from masticate_cli.motion.ingest import read_track

TIMEOUT_S = 60.0


def reference_ezc3d(path: str) -> dict:
    """Read a C3D with ezc3d: labels, (T, M, 3) in the file's units, the units."""
    import ezc3d

    try:
        c = ezc3d.c3d(path)
    except OSError:  # "the format is not standard": what its own option reads
        c = ezc3d.c3d(path, ignore_bad_formatting=True)
    point = c["parameters"]["POINT"]
    labels = [str(s).strip() for s in point["LABELS"]["value"]] if "LABELS" in point else []
    k = 2
    while f"LABELS{k}" in point:
        labels += [str(s).strip() for s in point[f"LABELS{k}"]["value"]]
        k += 1
    xyz = np.asarray(c["data"]["points"], dtype=float)[:3].transpose(2, 1, 0)
    units = "".join(point["UNITS"]["value"]).strip() if "UNITS" in point else ""
    labels = labels[: xyz.shape[1]]
    return {"reader": "ezc3d", "labels": labels, "xyz": xyz, "units": units}


def reference_c3d_package(path: str) -> dict:
    """Read a C3D with the pure-Python ``c3d`` package (it reads SGI/MIPS files too)."""
    import c3d

    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(fh)
        frames = [p[:, :4].copy() for _, p, _ in reader.read_frames()]
        labels = [s.strip() for s in reader.point_labels]
        units = reader.get("POINT:UNITS").string_value.strip() if reader.get("POINT:UNITS") else ""
    points = np.asarray(frames, dtype=float).reshape(len(frames), -1, 4)
    xyz = points[..., :3]
    xyz[points[..., 3] < 0] = np.nan
    labels = labels[: xyz.shape[1]]
    return {"reader": "c3d", "labels": labels, "xyz": xyz, "units": units}


def reference_trc(path: str) -> dict:
    """Read a TRC with OpenSim: labels, (T, M, 3) in the file's units, the units."""
    import opensim

    table = opensim.TimeSeriesTableVec3(path)
    labels = list(table.getColumnLabels())
    flat = table.flatten()  # columns <marker>_1, _2, _3 of doubles
    matrix = flat.getMatrix()
    values = np.array(
        [[matrix.getElt(r, c) for c in range(matrix.ncol())] for r in range(matrix.nrow())]
    )
    xyz = values.reshape(matrix.nrow(), len(labels), 3)
    units = table.getTableMetaDataAsString("Units") if table.hasTableMetaDataKey("Units") else ""
    return {"reader": "opensim", "labels": labels, "xyz": xyz, "units": units}


READERS = {"ezc3d": reference_ezc3d, "c3d": reference_c3d_package, "opensim": reference_trc}


def reference_in_child(path: Path, reader: str) -> dict:
    """One reference reading, in a child process (a crash or a hang is a row, not the end)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "ref"
        cmd = [sys.executable, __file__, "--reference", reader, str(path), str(out)]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            return {"reader": "none", "error": f"timed out after {TIMEOUT_S:g} s"}
        if proc.returncode != 0 or not out.with_suffix(".json").exists():
            tail = (proc.stderr.strip().splitlines() or [f"exit {proc.returncode}"])[-1]
            return {"reader": "none", "error": tail[:60]}
        info = json.loads(out.with_suffix(".json").read_text())
        info["xyz"] = np.load(out.with_suffix(".npy"), allow_pickle=False)
        return info


def write_reference(reader: str, path: str, out: str) -> None:
    info = READERS[reader](path)
    np.save(Path(out).with_suffix(".npy"), info.pop("xyz"), allow_pickle=False)
    Path(out).with_suffix(".json").write_text(json.dumps(info))


def to_mm(xyz: np.ndarray, units: str) -> np.ndarray:
    text = units.strip().lower()
    scale = 1000.0 if text == "m" or (len(text) >= 4 and "meters".startswith(text)) else 1.0
    return xyz * scale


def versus(track, ref: dict) -> str:
    """How mastic's reading compares with one reference reading: same, differ: ..., fails: ..."""
    if "error" in ref:
        return f"fails: {ref['error']}"
    if track is None:
        return f"reads {ref['xyz'].shape[0]} frames"
    ours, theirs = track.xyz * 1000, to_mm(ref["xyz"], ref.get("units", ""))
    if ours.shape != theirs.shape:
        return f"differ: shape {ours.shape} vs {theirs.shape}"
    labels = [b or f"POINT{k + 1}" for k, b in enumerate(ref["labels"])]
    seen_a, seen_b = np.isfinite(ours).all(-1), np.isfinite(theirs).all(-1)
    both = seen_a & seen_b
    diff = float(np.abs(ours[both] - theirs[both]).max()) if both.any() else 0.0
    problems = []
    if list(track.names) != labels:
        problems.append("labels")
    if not np.array_equal(seen_a, seen_b):
        problems.append(f"{int((seen_a != seen_b).sum())} points seen by one only")
    # the c3d package computes in float32: 1e-3 mm is far below any marker's noise
    if diff > 1e-3:
        problems.append(f"max diff {diff:.3g} mm")
    return "differ: " + ", ".join(problems) if problems else f"same ({diff:.1g} mm)"


def compare(path: Path) -> dict:
    row = {"file": str(path)}
    t0 = time.perf_counter()
    try:
        track = read_track(path)
        row["mastic"] = "ok"
    except MasticError as exc:
        track = None
        row["mastic"] = "refused: " + " ".join(str(exc).replace(str(path), "").split()).lstrip(": ")
    row["ms"] = 1000 * (time.perf_counter() - t0)
    row["frames"] = "-" if track is None else len(track.time_s)
    readers = ("opensim",) if path.suffix.lower() == ".trc" else ("ezc3d", "c3d")
    for reader in readers:
        row[reader] = versus(track, reference_in_child(path, reader))
    row["outcome"] = outcome(track is not None, [row[r] for r in readers])
    return row


def outcome(read: bool, results: list[str]) -> str:
    """The row's verdict: mastic against whichever reference readers read the file."""
    none_reads = all(r.startswith("fails") for r in results)
    if read:
        if any(r.startswith("same") for r in results):
            return "read, same as a reference"
        return "read, no reference reads it" if none_reads else "READ, DIFFERS"
    return "refused, no reference reads it" if none_reads else "REFUSED, a reference reads it"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--json", type=Path, help="also write the rows to this JSON file")
    args = parser.parse_args(argv)
    files = sorted(
        p
        for folder in args.folders
        for p in folder.rglob("*")
        if p.is_file() and p.suffix.lower() in (".c3d", ".trc")
    )
    if not files:
        print(f"no .c3d or .trc files under {', '.join(map(str, args.folders))}", file=sys.stderr)
        return 1
    rows = []
    cols = ("file", "outcome", "mastic", "frames", "ezc3d", "c3d", "opensim", "ms")
    print("\t".join(cols))
    for path in files:
        row = compare(path)
        rows.append(row)
        cells = [f"{row[c]:.1f}" if c == "ms" else str(row.get(c, "")) for c in cols]
        print("\t".join(cells), flush=True)
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
    print(f"{len(rows)} files: " + "; ".join(f"{n} {what}" for what, n in sorted(counts.items())))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--reference":
        write_reference(*sys.argv[2:])
    else:
        sys.exit(main())
