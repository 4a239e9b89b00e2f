"""Reference readings of C3D files, in a child process: ezc3d, else the ``c3d`` package.

A damaged file can crash ezc3d (a segfault) or hang it, so the mutation test
runs this module as a child: it reads one path per line on stdin, writes
``<path>.ref.npy`` (the points, (T, M, 3) in the file's units, NaN where not
seen) and prints one JSON line (reader, labels, units, or the error). With
``--c3d`` it skips ezc3d (after ezc3d took a child down on that file).
"""

from __future__ import annotations

import json
import sys
import warnings

import numpy as np


def read_ezc3d(path: str) -> dict:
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
    return {"reader": "ezc3d", "labels": labels[: xyz.shape[1]], "units": units}, xyz


def read_c3d_package(path: str) -> dict:
    import c3d

    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(fh)
        frames = [p[:, :4].copy() for _, p, _ in reader.read_frames()]
        labels = [s.strip() for s in reader.point_labels]
        units_param = reader.get("POINT:UNITS")
        units = units_param.string_value.strip() if units_param is not None else ""
    points = np.asarray(frames, dtype=float).reshape(len(frames), -1, 4)
    xyz = points[..., :3].copy()
    xyz[points[..., 3] < 0] = np.nan
    return {"reader": "c3d", "labels": labels[: xyz.shape[1]], "units": units}, xyz


def read(path: str, *, skip_ezc3d: bool) -> dict:
    errors = []
    for name, reader in (("ezc3d", read_ezc3d), ("c3d", read_c3d_package)):
        if name == "ezc3d" and skip_ezc3d:
            errors.append("ezc3d: crashed")
            continue
        try:
            info, xyz = reader(path)
        except Exception as exc:  # a reference that refuses the file: try the next
            errors.append(f"{name}: {type(exc).__name__}")
            continue
        np.save(path + ".ref.npy", xyz, allow_pickle=False)
        return info
    return {"error": "; ".join(errors)}


def main() -> None:
    skip = "--c3d" in sys.argv
    for line in sys.stdin:
        print(json.dumps(read(line.strip(), skip_ezc3d=skip)), flush=True)


if __name__ == "__main__":
    main()
