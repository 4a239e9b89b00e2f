"""Throughput and latency of FK (compiled kernels) beside a lean scipy baseline, one process.

Not part of `make test` (timings depend on the machine). Run: `make speed` or
`python benchmarks/throughput.py [--frames 200000]`. Prints a table and writes
benchmarks/throughput.json.

Rows (all on a long chewing trajectory, the bundled 4 s track repeated with a
slow drift, tol 1e-10, step rule of Eq. 16):
- FKSolver.step: one frame per call, warm start, guess included; per-call
  median and p99 over every frame;
- scipy.optimize.root (MINPACK hybr, analytic Jacobian), warm-started from the
  previous frame: the same, per call;
- batched: TOH (order 3) with the network guess inside the kernel on one thread
  and on all threads, guess="previous" (sequential), NR from the rest pose;
  median and p99 of the per-frame time over the repeats;
- IK (numpy, Eq. 4) for scale.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.optimize import root

from masticate_cli.formats.tables import read_pose_table
from masticate_cli.kinematics.fk import (
    available_threads,
    set_threads,
    solve_fk,
    solve_fk_sequential,
)
from masticate_cli.kinematics.geometry import load_geometry
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.network import load_model
from masticate_cli.kinematics.solver import FKSolver
from masticate_cli.provenance import machine_info
from masticate_cli.resources import data_path


def lean_residual_jacobian(x, L, a, b):
    """F (6,) and dF/dX (6, 6) for one frame, plain numpy: the scipy baseline's function."""
    cg, sg, cb, sb = np.cos(x[3]), np.sin(x[3]), np.cos(x[4]), np.sin(x[4])
    ca, sa = np.cos(x[5]), np.sin(x[5])
    R = np.array(
        [
            [cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa],
            [sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa],
            [-sb, cb * sa, cb * ca],
        ]
    )
    Rb = b @ R.T
    s = x[:3] + Rb - a
    S = np.sqrt((s * s).sum(1))
    u = s / S[:, None]
    w = np.cross(Rb, u)
    E = np.array([[0.0, -sg, cg * cb], [0.0, cg, sg * cb], [1.0, 0.0, -sb]])
    return S - L, np.hstack([u, w @ E])


def scipy_warm(L, a, b, x0, tol):
    """scipy.optimize.root frame by frame, each from the previous solution: per-call times."""
    times = np.empty(len(L))
    X = np.empty((len(L), 6))
    x = x0.copy()
    for t in range(len(L)):  # sequential by nature (warm start); the baseline
        t0 = time.perf_counter()
        sol = root(
            lean_residual_jacobian, x, args=(L[t], a, b), jac=True, method="hybr",
            options={"xtol": tol},
        )  # fmt: skip
        times[t] = time.perf_counter() - t0
        X[t] = x = sol.x
    return times, X


def repeat(fn, n):
    """Wall-clock times of n runs, the last output, and the median CPU time of this process."""
    times, cpu, out = [], [], None
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return np.array(times), out, float(np.median(cpu))


def stats_us(per_frame_s, cpu_s=None):
    out = {
        "median_us": float(np.median(per_frame_s) * 1e6),
        "p99_us": float(np.percentile(per_frame_s, 99) * 1e6),
    }
    if cpu_s is not None:  # CPU seconds of this process: less sensitive to other load
        out["cpu_median_us"] = cpu_s * 1e6
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--step-frames", type=int, default=20_000)
    ap.add_argument("--scipy-frames", type=int, default=2_000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    g = load_geometry()
    net = load_model(geometry=g)
    poses = read_pose_table(data_path("sample_tracks/chewing_truth.csv"))
    P = poses.pose[poses.mask]
    reps = int(np.ceil(args.frames / len(P)))
    X = np.tile(P, (reps, 1))[: args.frames]
    X = X + 1e-4 * np.sin(np.arange(len(X)) / 5000.0)[:, None]
    n = len(X)
    L = leg_lengths(X, g.skull, g.mandible)
    a, b = g.skull, g.mandible
    tol = 1e-10

    # Compile (or load from the cache) once, outside every timing.
    t0 = time.perf_counter()
    solve_fk(L[:10], a, b, model=net)
    solve_fk_sequential(L[:10], a, b, model=net)
    warmup_s = time.perf_counter() - t0
    solver = FKSolver(g, net, order=3, tol=tol)
    solver.step(L[0])

    rows = {}
    m = min(args.step_frames, n)
    solver.reset()
    step_t = np.empty(m)
    for t in range(m):  # a control loop: one call per frame, sequential by nature
        t0 = time.perf_counter()
        r = solver.step(L[t])
        step_t[t] = time.perf_counter() - t0
        assert r.status == "converged", (t, r)
    rows["FKSolver.step, TOH, warm start (guess included), per call"] = stats_us(step_t)
    k = min(args.scipy_frames, n)
    sp_t, sp_X = scipy_warm(L[:k], a, b, X[0], tol)
    assert np.abs(sp_X - X[:k]).max() < 1e-8
    rows["scipy.optimize.root hybr, warm start, per call"] = stats_us(sp_t)

    set_threads(1)
    t_ik, _, c = repeat(lambda: leg_lengths(X, a, b), args.repeats)
    rows["IK (numpy, Eq. 4), batched"] = stats_us(t_ik / n, c / n)
    t_toh, r, c = repeat(lambda: solve_fk(L, a, b, model=net, order=3, tol=tol), args.repeats)
    assert r.converged.all()
    rows["TOH + network, batched, 1 thread"] = stats_us(t_toh / n, c / n)
    t_prev, r, c = repeat(
        lambda: solve_fk_sequential(L, a, b, model=net, order=3, tol=tol, jump_m=2e-3),
        args.repeats,
    )
    assert r.converged.all()
    rows['TOH, guess="previous" (sequential), 1 thread'] = stats_us(t_prev / n, c / n)
    t_nr, r, c = repeat(lambda: solve_fk(L, a, b, g.rest_pose, order=2, tol=tol), args.repeats)
    rows["NR from the rest pose, batched, 1 thread"] = stats_us(t_nr / n, c / n)
    threads = set_threads(None)
    t_all, r, _ = repeat(lambda: solve_fk(L, a, b, model=net, order=3, tol=tol), args.repeats)
    rows[f"TOH + network, batched, {threads} threads"] = stats_us(t_all / n)

    scipy_us = rows["scipy.optimize.root hybr, warm start, per call"]["median_us"]
    for v in rows.values():
        v["frames_per_s"] = 1e6 / v["median_us"]
        v["x_faster_than_scipy"] = scipy_us / v["median_us"]
    goals = {
        "step median <= 10 us": rows["FKSolver.step, TOH, warm start (guess included), per call"][
            "median_us"
        ]
        <= 10,
        "TOH + network >= 500000 frames/s on one core": rows["TOH + network, batched, 1 thread"][
            "frames_per_s"
        ]
        >= 5e5,
        "previous >= 500000 frames/s": rows['TOH, guess="previous" (sequential), 1 thread'][
            "frames_per_s"
        ]
        >= 5e5,
        ">= 100x scipy.root per frame (batched TOH, 1 thread)": rows[
            "TOH + network, batched, 1 thread"
        ]["x_faster_than_scipy"]
        >= 100,
    }
    load = open("/proc/loadavg").read().split()[:3] if Path("/proc/loadavg").exists() else None
    print(
        f"{n} frames batched, {m} step calls, {k} scipy calls; "
        f"{machine_info().get('cpu', '')}, {available_threads()} cores, load {load}"
    )
    print(f"first solve in this process (compile or cache load): {warmup_s:.2f} s")
    print(
        f"{'stage':<58}{'median us':>10}{'p99 us':>10}{'frames/s':>12}{'x scipy':>9}{'CPU us':>8}"
    )
    for name, v in rows.items():
        cpu = f"{v['cpu_median_us']:>8.3f}" if "cpu_median_us" in v else f"{'':>8}"
        print(
            f"{name:<58}{v['median_us']:>10.3f}{v['p99_us']:>10.3f}"
            f"{v['frames_per_s']:>12.0f}{v['x_faster_than_scipy']:>9.1f}{cpu}"
        )
    for goal, met in goals.items():
        print(f"goal {goal}: {'met' if met else 'NOT met'}")
    out = Path(__file__).with_name("throughput.json")
    out.write_text(
        json.dumps(
            {
                "frames": n,
                "step_frames": m,
                "scipy_frames": k,
                "repeats": args.repeats,
                "tol": tol,
                "first_solve_s": warmup_s,
                "rows": rows,
                "goals_met": goals,
                "load_average": load,
                "machine": machine_info(),
            },
            indent=2,
        )
        + "\n"
    )


if __name__ == "__main__":
    main()
