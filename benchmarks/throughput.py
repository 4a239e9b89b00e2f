"""Throughput of IK and FK on a long trajectory, with the scipy baseline beside them.

Not part of `make test` (timings depend on the machine). Run: `make speed` or
`python benchmarks/throughput.py [--frames 100000]`. Prints a table and writes
benchmarks/throughput.json.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from masticate_cli.bench import machine_info, scipy_root_solve
from masticate_cli.fk import solve_fk
from masticate_cli.geometry import load_geometry
from masticate_cli.kinematics import leg_lengths
from masticate_cli.network import load_model
from masticate_cli.pipeline import data_path
from masticate_cli.tables import read_pose_table


def best(fn, repeats=3):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--scipy-frames", type=int, default=2_000)
    args = ap.parse_args()
    g = load_geometry()
    net = load_model(geometry=g)
    # A long chewing trajectory: the bundled 4 s track repeated, with a slow drift so
    # frames are not copies of each other.
    poses = read_pose_table(data_path("sample_tracks/chewing_truth.csv")).pose
    reps = int(np.ceil(args.frames / len(poses)))
    X = np.tile(poses, (reps, 1))[: args.frames]
    X = X + 1e-4 * np.sin(np.arange(len(X)) / 5000.0)[:, None]
    n = len(X)
    rows = {}
    t_ik, L = best(lambda: leg_lengths(X, g.skull, g.mandible))
    rows["IK (Eq. 4)"] = t_ik
    t_nn, guess = best(lambda: net.predict(L))
    rows["network guess"] = t_nn
    for order in (2, 3, 5):
        t, r = best(lambda o=order: solve_fk(L, g.skull, g.mandible, guess, order=o, tol=1e-10))
        assert r.converged.all()
        rows[f"FK order {order}, nn guess, tol 1e-10 (incl. network)"] = t + t_nn
    t, r = best(lambda: solve_fk(L, g.skull, g.mandible, g.rest_pose, order=2, tol=1e-10))
    rows["FK NR from rest, tol 1e-10"] = t
    m = args.scipy_frames
    t_sp, _ = best(lambda: scipy_root_solve(L[:m], g.skull, g.mandible, guess[:m], tol=1e-10), 1)
    per_frame = {k: v / n for k, v in rows.items()}
    per_frame["scipy.optimize.root hybr, nn guess, xtol 1e-10"] = t_sp / m
    ik = per_frame["IK (Eq. 4)"]
    print(f"{n} frames ({m} for scipy); {machine_info().get('cpu', '')}")
    print(f"{'stage':<58}{'us/frame':>10}{'frames/s':>12}{'x IK':>8}")
    for k, v in per_frame.items():
        print(f"{k:<58}{v * 1e6:>10.3f}{1 / v:>12.0f}{v / ik:>8.1f}")
    out = Path(__file__).with_name("throughput.json")
    out.write_text(
        json.dumps(
            {
                "frames": n,
                "scipy_frames": m,
                "us_per_frame": {k: v * 1e6 for k, v in per_frame.items()},
                "machine": machine_info(),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
