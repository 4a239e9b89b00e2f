"""``mastic bench``: the paper's Tables 1 and 2, measured on this implementation.

For each track, IK of the true poses gives the lengths; every method then
solves FK for every frame, at every stop level. Iteration means are computed
from the per-frame counts, which are saved beside the summary so each mean can
be recomputed. Times are the best of ``repeats`` runs of the whole trajectory;
for the hybrid methods the network's time is included in ``total_time_s`` and
reported on its own in ``guess_time_s``.

The paper's own figures (Table 1 and 2, MATLAB R2010b on its machine) are
transcribed in PAPER_TABLE1 / PAPER_TABLE2 and shown in adjacent, labelled
columns, never mixed with ours.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import root

from ..columns import MM_PER_M
from ..kinematics.fk import FKResult, solve_fk, solve_fk_sequential, warm_up
from ..kinematics.geometry import Geometry
from ..kinematics.legs import leg_lengths, residual_and_jacobian
from ..options import FKOptions

TOLERANCES = (1e-3, 1e-6, 1e-10, 1e-15)


@dataclass(frozen=True)
class Method:
    """One FK method of the bench: Newton order, first guess, solver and network.

    ``order`` is None for the scipy baseline (it picks its own steps).
    """

    name: str
    order: int | None
    guess: str  # rest | nn | previous
    solver: str = "mastic"  # mastic | scipy-root
    network: str = "default"  # for guess nn: default (ours, or --model) | paper


METHODS = (
    Method("NR", 2, "rest"),
    Method("SOH", 2, "nn"),
    Method("TOH", 3, "nn"),
    Method("TOH-paper", 3, "nn", network="paper"),
    Method("O5", 5, "nn"),
    Method("NR-prev", 2, "previous"),
    Method("TOH-prev", 3, "previous"),
    Method("scipy-root", None, "nn", "scipy-root"),
)
# The per-frame time of every method is also given as a speed-up over this one.
BASELINE = "scipy-root"

# The paper's Table 1: mean iterations N and time t (s) for its recorded chewing
# trajectory of subject 2. Transcribed for comparison only.
PAPER_TABLE1 = {
    1e-3: {"NR": (4.7391, 1.874), "SOH": (1.4052, 0.51), "TOH": (1.3339, 0.5919)},
    1e-6: {"NR": (6.24, 2.679), "SOH": (3.9565, 1.404), "TOH": (2.8748, 1.2495)},
    1e-10: {"NR": (8.1391, 2.883), "SOH": (5.4904, 1.937), "TOH": (3.6626, 1.6114)},
    1e-15: {"NR": (10.2487, 3.65), "SOH": (7.6365, 2.692), "TOH": (5.3687, 2.3293)},
}
# The paper's Table 2 ("improvement", N_NR/N - 1 and t_NR/t - 1), percent.
PAPER_TABLE2 = {
    1e-3: {"SOH": (237, 267), "TOH": (255, 216)},
    1e-6: {"SOH": (58, 91), "TOH": (118, 114)},
    1e-10: {"SOH": (48, 49), "TOH": (122, 78)},
    1e-15: {"SOH": (34, 36), "TOH": (90, 56)},
}


# MINPACK hybrd's exit codes in our status words: 1 xtol met; 2 too many calls;
# 3 xtol too small to improve; 4, 5 not making progress.
HYBRD_STATUS = {1: "converged", 2: "max_iterations", 3: "stagnated", 4: "stagnated", 5: "stagnated"}


def scipy_root_solve(lengths, skull, mandible, guess, *, tol):
    """scipy.optimize.root (MINPACK hybrd, analytic Jacobian), one frame at a time.

    The off-the-shelf baseline; a Python loop over frames by its nature.
    ``iterations`` is its count of residual evaluations (hybrd reports no
    iteration count). ``tol`` goes to ``xtol`` (relative step between iterates).
    """
    T = len(lengths)
    X = np.full((T, 6), np.nan)
    nfev = np.zeros(T, dtype=int)
    status = np.full(T, "invalid_input", dtype=object)

    def fun(x, L):
        F, J = residual_and_jacobian(x[None], L[None], skull, mandible)
        return F[0], J[0]

    for i in range(T):
        if not (np.isfinite(lengths[i]).all() and np.isfinite(guess[i]).all()):
            continue
        sol = root(
            fun, guess[i], args=(lengths[i],), jac=True, method="hybr", options={"xtol": tol}
        )
        X[i], nfev[i] = sol.x, sol.nfev
        status[i] = HYBRD_STATUS.get(sol.status, "diverged")
    F = leg_lengths(X, skull, mandible) - lengths
    return FKResult(
        X,
        nfev,
        np.abs(F).max(1),
        status,
        np.zeros(T, bool),
        np.full(T, np.nan),
        {"solver": "scipy.optimize.root", "method": "hybr", "xtol": tol},
    )


def _nanmax(values) -> float:
    """Max over the frames that have a truth; NaN when none has."""
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else float("nan")


def _best_time(fn, repeats):
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def run_method(
    method: Method,
    lengths,
    truth,
    geometry: Geometry,
    net,
    tol,
    *,
    repeats=3,
    max_iter=FKOptions.max_iter,
    stop=FKOptions.stop,
):
    """One method at one stop level on one track: summary row and per-frame table.

    ``net`` is the network of the guess: the caller picks it by ``method.network``.
    """
    a, b = geometry.skull, geometry.mandible
    guess_time = 0.0
    if method.guess == "nn":
        guess_time, start = _best_time(lambda: net.predict(lengths), repeats)
    else:
        start = np.broadcast_to(geometry.rest_pose, lengths.shape)
    if method.solver == "scipy-root":
        solve = partial(scipy_root_solve, lengths, a, b, start, tol=tol)
        reps = 1  # seconds per run already; one run is enough to rank it
    elif method.guess == "previous":
        kw = dict(order=method.order, tol=tol, max_iter=max_iter, stop=stop)
        solve = partial(solve_fk_sequential, lengths, a, b, geometry.rest_pose, **kw)
        reps = max(1, repeats // 4)  # a Python loop over frames: slow to repeat
    else:
        solve = partial(
            solve_fk,
            lengths,
            a,
            b,
            start,
            order=method.order,
            tol=tol,
            max_iter=max_iter,
            stop=stop,
        )
        reps = repeats
    solve_time, result = _best_time(solve, reps)
    frames = len(lengths)
    err_mm = np.linalg.norm(result.pose[:, :3] - truth[:, :3], axis=1) * MM_PER_M
    d = (result.pose[:, 3:] - truth[:, 3:] + np.pi) % (2 * np.pi) - np.pi
    err_deg = np.rad2deg(np.abs(d).max(1))
    per_frame = pd.DataFrame(
        {
            "method": method.name,
            "tol": tol,
            "frame": np.arange(frames),
            "iterations": result.iterations.astype("int64"),
            "status": result.status.astype(str),
            "converged": result.converged,
            "fallback": result.fallback,
            "residual_mm": result.residual * MM_PER_M,
            "error_mm": err_mm,
            "error_deg": err_deg,
        }
    )
    total = solve_time + guess_time
    row = {
        "method": method.name,
        "order": method.order if method.order else 0,
        "guess": method.guess,
        "solver": method.solver,
        "tol": tol,
        "frames": frames,
        "iterations_mean": float(result.iterations.mean()),
        "iterations_max": int(result.iterations.max()),
        "not_converged": int((~result.converged).sum()),
        "fallback_frames": int(result.fallback.sum()),
        "max_error_mm": _nanmax(err_mm),
        "max_error_deg": _nanmax(err_deg),
        "max_residual_mm": float(np.nanmax(result.residual) * MM_PER_M),
        "time_per_frame_us": total / frames * 1e6,
        "total_time_s": total,
        "solve_time_s": solve_time,
        "guess_time_s": guess_time,
        "frames_per_s": frames / total,
        "repeats": reps,
    }
    return row, per_frame


def run_bench(
    tracks: dict[str, tuple[np.ndarray, np.ndarray]],
    geometry: Geometry,
    net,
    *,
    tolerances=TOLERANCES,
    methods=METHODS,
    repeats=3,
    stop=FKOptions.stop,
    max_iter=FKOptions.max_iter,
    progress: Callable[[str, int, int], None] | None = None,
    paper_net=None,
):
    """All methods x levels x tracks (scipy-root keeps its own xtol rule).

    Parameters
    ----------
    tracks : name -> (lengths (T, 6) m, truth poses (T, 6) m/rad; NaN truth allowed)
    net : the network of the hybrid methods (ours by default)
    paper_net : the paper's network, for methods with ``network="paper"``; those
        methods are left out when it is None
    progress : called as progress(label, runs done, runs in all) before each
        (track, method, level) run

    Returns
    -------
    summary : DataFrame, one row per (track, method, tol), with ``x_scipy``, the
        per-frame speed-up over scipy-root at the same track and level
    frames : DataFrame, one row per (track, method, tol, frame)
    """
    methods = [m for m in methods if m.network != "paper" or paper_net is not None]
    warm_up(scalar=True, sequential=True)  # no timing below includes a compilation
    nets = {"default": net, "paper": paper_net}
    rows, per_frame = [], []
    runs = len(tracks) * len(methods) * len(tolerances)
    for name, (lengths, truth) in tracks.items():
        for method in methods:
            for tol in tolerances:
                if progress:
                    progress(f"{name}: {method.name} tol {tol:g}", len(rows), runs)
                row, frames = run_method(
                    method,
                    lengths,
                    truth,
                    geometry,
                    nets[method.network],
                    tol,
                    repeats=repeats,
                    max_iter=max_iter,
                    stop=stop,
                )
                rows.append({"track": name, **row})
                frames.insert(0, "track", name)
                per_frame.append(frames)
    summary = pd.DataFrame(rows)
    summary["x_scipy"] = speedup_over(summary, BASELINE)
    return summary, pd.concat(per_frame, ignore_index=True)


def speedup_over(summary: pd.DataFrame, baseline: str) -> pd.Series:
    """Per-frame time of ``baseline`` / each row's, at the same track and level (NaN without it)."""
    base = summary[summary.method == baseline].set_index(["track", "tol"])["time_per_frame_us"]
    keys = pd.MultiIndex.from_arrays([summary.track, summary.tol])
    return pd.Series(
        base.reindex(keys).to_numpy() / summary.time_per_frame_us.to_numpy(), index=summary.index
    )


def table1(summary: pd.DataFrame, track: str) -> pd.DataFrame:
    """Table 1 in the paper's layout: N and t per level for NR, SOH, TOH; the paper's beside.

    Then our TOH with the paper's network (TOH-paper), when it was run.
    """
    s = summary[summary.track == track].set_index(["tol", "method"])
    rows = []
    for level, tol in enumerate(TOLERANCES, start=1):
        row = {"level": level, "stop": tol}
        for m in ("NR", "SOH", "TOH"):
            row[f"{m} N"] = s.loc[(tol, m), "iterations_mean"]
            row[f"{m} t (s)"] = s.loc[(tol, m), "total_time_s"]
            row[f"paper {m} N"], row[f"paper {m} t (s)"] = PAPER_TABLE1[tol][m]
        if (tol, "TOH-paper") in s.index:  # our TOH with the paper's network
            row["TOH-paper N"] = s.loc[(tol, "TOH-paper"), "iterations_mean"]
            row["TOH-paper t (s)"] = s.loc[(tol, "TOH-paper"), "total_time_s"]
        rows.append(row)
    return pd.DataFrame(rows)


def table2(summary: pd.DataFrame, track: str) -> pd.DataFrame:
    """Table 2: improvement over NR as the paper writes it (N_NR/N - 1) and as a reduction."""
    s = summary[summary.track == track].set_index(["tol", "method"])
    rows = []
    for level, tol in enumerate(TOLERANCES, start=1):
        n_nr, t_nr = s.loc[(tol, "NR"), "iterations_mean"], s.loc[(tol, "NR"), "total_time_s"]
        for m in ("SOH", "TOH"):
            n, t = s.loc[(tol, m), "iterations_mean"], s.loc[(tol, m), "total_time_s"]
            pn, pt = PAPER_TABLE2[tol][m]
            rows.append(
                {
                    "level": level,
                    "stop": tol,
                    "method": m,
                    "N: N_NR/N-1 %": 100 * (n_nr / n - 1),
                    "N: 1-N/N_NR %": 100 * (1 - n / n_nr),
                    "t: t_NR/t-1 %": 100 * (t_nr / t - 1),
                    "t: 1-t/t_NR %": 100 * (1 - t / t_nr),
                    "paper N: N_NR/N-1 %": pn,
                    "paper t: t_NR/t-1 %": pt,
                }
            )
    return pd.DataFrame(rows)


def format_table(df: pd.DataFrame, floatfmt: dict | None = None) -> str:
    """Format a table as Markdown (plain pipes; readable on a terminal too)."""
    floatfmt = floatfmt or {}
    cols = list(df.columns)

    def fmt(c, v):
        if isinstance(v, float):
            if c == "stop":
                return f"{v:g}"
            return format(v, floatfmt.get(c, ".4g"))
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(fmt(c, r[c]) for c in cols) + " |")
    return "\n".join(lines)


def methods_table(summary: pd.DataFrame, track: str) -> pd.DataFrame:
    """Return one track's rows of the summary, the columns the report shows, ``tol`` as ``stop``."""
    cols = [
        "method",
        "tol",
        "iterations_mean",
        "iterations_max",
        "not_converged",
        "fallback_frames",
        "max_error_mm",
        "max_error_deg",
        "time_per_frame_us",
        "x_scipy",
        "guess_time_s",
        "frames_per_s",
    ]
    return summary[summary.track == track][cols].rename(columns={"tol": "stop"})


def track_names(paths) -> list[str]:
    """Name each track file distinctly: its stem, then parent/stem, then stem-2, -3...

    ``chewing_truth.csv`` is named ``chewing``; two files ``a/t.csv`` and
    ``b/t.csv`` are ``a/t`` and ``b/t``; the same file given twice is ``t`` and ``t-2``.

    Parameters
    ----------
    paths : sequence of path
        The track files, in order.

    Returns
    -------
    list of str
        One name per path, all distinct.
    """
    paths = [Path(p) for p in paths]
    stems = [p.stem.removesuffix("_truth") for p in paths]
    names = [
        f"{p.parent.name}/{stem}" if stems.count(stem) > 1 and p.parent.name else stem
        for p, stem in zip(paths, stems, strict=True)
    ]
    seen: dict[str, int] = {}
    unique = []
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        unique.append(name if seen[name] == 1 else f"{name}-{seen[name]}")
    return unique


def markdown(summary: pd.DataFrame, settings: dict, machine: dict, net, paper_net=None) -> str:
    """Render the bench report (``bench.md``): machine, settings, per track Tables 1, 2, all.

    Parameters
    ----------
    summary : DataFrame
        ``run_bench``'s summary.
    settings : dict
        The bench settings: ``quick``, ``repeats``, ``stop``, ``stop_rule``, ``tracks``
        (name -> frames), ``track_files`` (name -> source) and ``paper_network`` (its
        description, or why it was left out).
    machine : dict
        ``machine_info()``.
    net, paper_net : MLP
        The networks of the hybrids and of TOH-paper (None: left out).

    Returns
    -------
    str
        Markdown, readable on a terminal too.
    """
    parts = []
    for name, source in settings["track_files"].items():
        t2 = table2(summary, name)
        parts += [
            f"## Track `{name}` ({source}, {settings['tracks'][name]} frames)",
            "",
            "### Table 1 (ours beside the paper's; paper: MATLAB R2010b, its machine)",
            "",
            format_table(table1(summary, name)),
            "",
            "### Table 2: improvement over NR, as the paper writes it and as a reduction",
            "",
            format_table(t2, {c: ".0f" for c in t2.columns if "%" in c}),
            "",
            "### All methods",
            "",
            format_table(methods_table(summary, name)),
            "",
        ]
    quick, repeats, stop = settings["quick"], settings["repeats"], settings["stop"]
    header = [
        "# mastic bench",
        "",
        f"Machine: {machine.get('cpu', machine['processor'])}, {machine['cpus']} cores, "
        f"{machine['platform']}; numpy {machine['numpy']}, scipy {machine['scipy']}.",
        f"Settings: {'quick (every 10th frame, 1 repeat)' if quick else f'best of {repeats}'}"
        f"; stop rule {stop!r} ({settings['stop_rule']}); times for the whole trajectory.",
        f"Networks: TOH and the other hybrids use {net.meta['path']} "
        f"({'-'.join(map(str, net.hidden))}, {net.meta.get('algorithm')}); "
        + (
            f"TOH-paper uses the paper's {paper_net.meta['path']} "
            f"({'-'.join(map(str, paper_net.hidden))}, {paper_net.meta.get('algorithm')})."
            if paper_net is not None
            else f"TOH-paper left out: {settings['paper_network']}."
        ),
        "x_scipy: per-frame speed-up over scipy-root on the same track and level.",
        "",
    ]
    return "\n".join(header + parts)
