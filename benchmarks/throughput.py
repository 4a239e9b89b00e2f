"""Throughput and latency of FK (compiled kernels) beside a lean scipy baseline, one process.

Not part of `make test` (timings depend on the machine). Run: `make speed` or
`python benchmarks/throughput.py [--frames 200000]`. Prints a table and writes
benchmarks/throughput.json; docs/performance.md's tables come from it.

Rows (all on a long chewing trajectory, the bundled 4 s track repeated with a
slow drift, tol 1e-10, step rule of Eq. 16):
- FKSolver.step and FKSolver.step_into: one frame per call, warm start, guess
  included; per-call median and p99 over every frame (the call alone: the row of
  lengths is made before the clock starts, the status read after it stops), of
  the pass with the lowest median among --repeats passes;
- scipy.optimize.root (MINPACK hybr, analytic Jacobian), warm-started from the
  previous frame: the same, per call;
- batched: TOH (order 3) with the network guess inside the kernel on one thread
  and on all threads, guess="previous" (sequential), NR from the rest pose;
  per frame, the minimum (and median) over the repeats;
- IK (numpy, Eq. 4) for scale;
- the cold start: a fresh process with an empty numba cache compiles the lane
  kernel (all a batch whose frames stay in the lanes needs), then the scalar one,
  then the warm start's lean solve, then the scalar kernel's warm-start frame (the
  frames the lean solve leaves), then step's (CPU and wall seconds of each).

The machine's load average is recorded with every row: on a shared machine the
minimum over repeats is the figure that load disturbs least, and per-call medians
of step are robust to it; wall-clock rows taken at a load above the core count are
flagged in the printout.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.optimize import root

from masticate_cli.formats.tables import read_pose_table
from masticate_cli.kinematics import kernels
from masticate_cli.kinematics.fk import (
    _outputs,
    available_threads,
    kernel_settings,
    set_threads,
    solve_fk,
    solve_fk_sequential,
    warm_up,
)
from masticate_cli.kinematics.geometry import load_geometry
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.network import load_model
from masticate_cli.kinematics.solver import FKSolver
from masticate_cli.options import FKOptions
from masticate_cli.provenance import machine_info
from masticate_cli.resources import data_path

GOALS = {  # issue 23, per frame or per call, us; the compile in s
    "batch, 1 thread": 0.6,
    "warm start": 0.9,
    "step median": 2.0,
    "first compile": 10.0,
}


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


def load() -> float:
    return os.getloadavg()[0]


def repeat(fn, n):
    """Per-run wall and CPU times (s) of n runs, the last output, the load at the start.

    CPU time of this process is what a loaded machine disturbs least on one thread
    (it leaves out the time other jobs held the core); on several threads it sums them.
    """
    times, out, at = [], None, load()
    for _ in range(n):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append((time.perf_counter() - t0, time.process_time() - c0))
    return np.array(times), out, at


def batch_row(times_s, frames, at):
    per = times_s / frames * 1e6
    return {
        "min_us": float(per[:, 0].min()),
        "median_us": float(np.median(per[:, 0])),
        "cpu_min_us": float(per[:, 1].min()),
        "load": at,
    }


def call_row(times_s, at):
    return {
        "min_us": float(times_s.min() * 1e6),
        "median_us": float(np.median(times_s) * 1e6),
        "p99_us": float(np.percentile(times_s, 99) * 1e6),
        "load": at,
    }


COLD = """
import json, sys, time
t0, c0 = time.perf_counter(), time.process_time()
from masticate_cli.kinematics.fk import warm_up
out = {}
for name, kw in (("batch", {}), ("scalar", {"scalar": True}), ("sequential", {"sequential": True}),
                 ("fallback", {"scalar": True, "sequential": True}), ("step", {"step": True})):
    t, c = time.perf_counter(), time.process_time()
    warm_up(**kw)
    out[name] = {"wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - c}
print(json.dumps(out))
"""


def cold_start() -> dict:
    """Compile every FK kernel in a fresh process with an empty numba cache."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        at = load()
        proc = subprocess.run(
            [sys.executable, "-c", COLD], env=env, capture_output=True, text=True, check=True
        )
    out = json.loads(proc.stdout)
    out["total_cpu_s"] = sum(v["cpu_s"] for v in out.values())
    out["total_wall_s"] = sum(v["wall_s"] for k, v in out.items() if k != "total_cpu_s")
    out["load"] = at
    return out


def step_rows(g, net, L, m, tol, rounds):
    """Per-call times of FKSolver.step and step_into over m frames, warm-started.

    ``rounds`` passes over the m frames, step and step_into alternately; each row is
    the pass with the lowest median (this machine has spells of seconds in which a
    call takes twice as long, as the minimum over repeats does for the batch rows),
    with the medians of every pass beside it.
    """
    solver = FKSolver(g, net, order=3, tol=tol)
    rows_in = list(L[:m])  # a control loop's lengths, one array a frame, made beforehand
    passes = {"step": [], "step_into": []}
    for _ in range(rounds):
        for name, calls in passes.items():
            solver.reset()
            out = np.empty(6)
            times = np.empty(m)
            at = load()
            for t in range(m):  # a control loop: one call per frame, sequential by nature
                lengths = rows_in[t]
                if name == "step":
                    t0 = time.perf_counter()
                    result = solver.step(lengths)
                    times[t] = time.perf_counter() - t0
                    ok = result.status == "converged"
                else:
                    t0 = time.perf_counter()
                    code = solver.step_into(lengths, out)
                    times[t] = time.perf_counter() - t0
                    ok = code == 0
                assert ok, t
            calls.append((times, at))
    rows = {}
    for name, calls in passes.items():
        times, at = min(calls, key=lambda c: np.median(c[0]))
        row = call_row(times, at)
        row["pass_medians_us"] = [float(np.median(c[0]) * 1e6) for c in calls]
        rows[f"FKSolver.{name}, TOH, warm start (guess included), per call"] = row
    return rows


def scalar_kernel(L, a, b, net, tol):
    """TOH with the network on kernels.solve_batch_serial: today's scalar kernel.

    The per-frame kernel the lanes hand their hard frames to, with today's network.
    It skips solve_fk's checks and result table. (docs/performance.md's "Before" gives
    1.77 us for the first compiled kernels, measured idle on this machine in an earlier
    session; this row, idle too, read 1.97: not explained, and not the lanes' doing,
    since this row does not run them.)
    """
    radius = float(np.mean(np.linalg.norm(b, axis=1)))
    cfg = kernel_settings(3, tol, "step", FKOptions.max_iter, True, radius)
    out = _outputs(len(L))
    kernels.solve_batch_serial(np.ascontiguousarray(L), np.zeros((1, 6)), np.ascontiguousarray(a),
                               np.ascontiguousarray(b), cfg, *kernels.net_arrays(net), True,
                               *out, np.empty((1, 1, 6)))  # fmt: skip
    assert (out[3] == kernels.CONVERGED).all()
    return out


def batch_rows(g, net, X, L, reps, tol):
    a, b = g.skull, g.mandible
    n, rows = len(L), {}
    set_threads(1)
    t, _, at = repeat(lambda: leg_lengths(X, a, b), reps)
    rows["IK (numpy, Eq. 4), batched"] = batch_row(t, n, at)
    t, r, at = repeat(lambda: solve_fk(L, a, b, model=net, order=3, tol=tol), reps)
    assert r.converged.all()
    rows["TOH + network, batched, 1 thread"] = batch_row(t, n, at)
    t, _, at = repeat(lambda: scalar_kernel(L, a, b, net, tol), reps)
    rows["the same on the scalar kernel (one frame at a time), 1 thread"] = batch_row(t, n, at)
    t, r, at = repeat(
        lambda: solve_fk_sequential(L, a, b, model=net, order=3, tol=tol, jump_m=2e-3), reps
    )
    assert r.converged.all()
    rows['TOH, guess="previous" (warm start, sequential), 1 thread'] = batch_row(t, n, at)
    t, r, at = repeat(lambda: solve_fk(L, a, b, g.rest_pose, order=2, tol=tol), reps)
    rows["NR from the rest pose, batched, 1 thread"] = batch_row(t, n, at)
    threads = set_threads(None)
    t, r, at = repeat(lambda: solve_fk(L, a, b, model=net, order=3, tol=tol), reps)
    rows[f"TOH + network, batched, {threads} threads"] = batch_row(t, n, at)
    return rows


def goals_met(rows, cold):
    # One thread: CPU time, which leaves out the time other jobs held the core.
    batch = rows["TOH + network, batched, 1 thread"]["cpu_min_us"]
    warm = rows['TOH, guess="previous" (warm start, sequential), 1 thread']["cpu_min_us"]
    step = rows["FKSolver.step, TOH, warm start (guess included), per call"]["median_us"]
    # The way to the step goal when step's own result object costs too much:
    # step_into, which writes into the caller's array. Both are reported.
    into = rows["FKSolver.step_into, TOH, warm start (guess included), per call"]["median_us"]
    return {
        f"batch <= {GOALS['batch, 1 thread']} us/frame on one core": batch
        <= GOALS["batch, 1 thread"],
        f"warm start <= {GOALS['warm start']} us/frame": warm <= GOALS["warm start"],
        f"step median <= {GOALS['step median']} us": step <= GOALS["step median"],
        f"step_into median <= {GOALS['step median']} us": into <= GOALS["step median"],
        f"first compile <= {GOALS['first compile']} s (CPU)": cold["total_cpu_s"]
        <= GOALS["first compile"],
    }


def report(rows, cold, goals, header):
    print(header)
    cores = available_threads()
    parts = ", + ".join(
        f"{name} {cold[key]['cpu_s']:.1f} / {cold[key]['wall_s']:.1f}"
        for key, name in (
            ("batch", "lane batch"),
            ("scalar", "scalar kernel"),
            ("sequential", "warm start"),
            ("fallback", "warm start's scalar frame"),
            ("step", "step"),
        )
    )
    print(f"cold start (empty cache), CPU / wall s: {parts}; load {cold['load']:.1f}")
    print(
        f"{'stage':<66}{'min us':>9}{'median us':>10}{'p99 us':>9}{'CPU us':>8}"
        f"{'x scipy':>9}{'load':>6}"
    )
    for name, v in rows.items():
        p99 = f"{v['p99_us']:>9.3f}" if "p99_us" in v else f"{'':>9}"
        cpu = f"{v['cpu_min_us']:>8.3f}" if "cpu_min_us" in v else f"{'':>8}"
        flag = " *" if v["load"] > cores else ""
        print(
            f"{name:<66}{v['min_us']:>9.3f}{v['median_us']:>10.3f}{p99}{cpu}"
            f"{v['x_faster_than_scipy']:>9.1f}{v['load']:>6.1f}{flag}"
        )
    print(f"* load average above the {cores} cores when the row was timed")
    for name, v in rows.items():
        if "pass_medians_us" in v:
            medians = ", ".join(f"{x:.2f}" for x in v["pass_medians_us"])
            print(f"{name.split(',')[0]}: the medians of its passes, us: {medians}")
    for goal, met in goals.items():
        print(f"goal {goal}: {'met' if met else 'NOT met'}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200_000)
    ap.add_argument("--step-frames", type=int, default=20_000)
    ap.add_argument("--scipy-frames", type=int, default=2_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-start compile")
    args = ap.parse_args()
    g = load_geometry()
    net = load_model(geometry=g)
    poses = read_pose_table(data_path("sample_tracks/chewing_truth.csv"))
    P = poses.pose[poses.mask]
    X = np.tile(P, (int(np.ceil(args.frames / len(P))), 1))[: args.frames]
    X = X + 1e-4 * np.sin(np.arange(len(X)) / 5000.0)[:, None]
    L = leg_lengths(X, g.skull, g.mandible)
    tol = 1e-10
    warm_s = warm_up(scalar=True, sequential=True, step=True)  # outside every timing below
    m, k = min(args.step_frames, len(L)), min(args.scipy_frames, len(L))
    rows = step_rows(g, net, L, m, tol, args.repeats)
    at = load()
    sp_t, sp_X = scipy_warm(L[:k], g.skull, g.mandible, X[0], tol)
    assert np.abs(sp_X - X[:k]).max() < 1e-8
    rows["scipy.optimize.root hybr, warm start, per call"] = call_row(sp_t, at)
    rows.update(batch_rows(g, net, X, L, args.repeats, tol))
    cold = {g: {} for g in _GROUPS} | {"total_cpu_s": np.nan, "load": np.nan}
    if not args.no_cold:
        cold = cold_start()
    scipy_us = rows["scipy.optimize.root hybr, warm start, per call"]["median_us"]
    for v in rows.values():
        v["x_faster_than_scipy"] = scipy_us / v["median_us"]
    goals = goals_met(rows, cold) if not args.no_cold else {}
    header = (
        f"{len(L)} frames batched, {m} step calls, {k} scipy calls; "
        f"{machine_info().get('cpu', '')}, {available_threads()} cores; "
        f"kernels loaded from the cache in {warm_s:.2f} s"
    )
    report(rows, cold if not args.no_cold else {**cold, **_NO_COLD}, goals, header)
    out = Path(__file__).with_name("throughput.json")
    out.write_text(
        json.dumps(
            {
                "frames": len(L),
                "step_frames": m,
                "scipy_frames": k,
                "repeats": args.repeats,
                "tol": tol,
                "cache_load_s": warm_s,
                "cold_start": cold,
                "rows": rows,
                "goals": GOALS,
                "goals_met": goals,
                "load_average_end": list(os.getloadavg()),
                "machine": machine_info(),
            },
            indent=2,
        )
        + "\n"
    )


_GROUPS = ("batch", "scalar", "sequential", "fallback", "step")
_NO_COLD = {k: {"cpu_s": np.nan, "wall_s": np.nan} for k in _GROUPS}


if __name__ == "__main__":
    main()
