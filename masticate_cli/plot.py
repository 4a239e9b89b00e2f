"""Figures (optional extra ``mastic[plot]``): the views jaw researchers read.

matplotlib is imported only here and only when a figure is asked for, with
the non-interactive Agg backend; without it the command says how to install.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from .columns import MM_PER_M
from .errors import BadDataError

FIGURE_FORMATS = (".png", ".pdf", ".svg")


def _writable_config_dir() -> None:
    # matplotlib warns on stderr when it cannot write its cache under HOME (read-only
    # HOME, containers): give it a private temporary folder instead, before it loads.
    if "MPLCONFIGDIR" in os.environ or "matplotlib" in sys.modules:
        return
    home = Path(os.environ.get("HOME") or Path.home())
    dirs = [
        Path(os.environ.get("XDG_CONFIG_HOME") or home / ".config") / "matplotlib",
        Path(os.environ.get("XDG_CACHE_HOME") or home / ".cache") / "matplotlib",
    ]
    for d in dirs:
        probe = next((p for p in (d, *d.parents) if p.exists()), None)
        if probe is None or not os.access(probe, os.W_OK):
            os.environ["MPLCONFIGDIR"] = tempfile.mkdtemp(prefix="mastic-mpl-")
            return


def _pyplot():
    _writable_config_dir()
    try:
        import matplotlib
    except ImportError:
        raise BadDataError(
            "figures need matplotlib: pip install 'masticate_cli[plot]' (or pip install matplotlib)"
        ) from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    from .outputs import atomic_write

    try:
        with atomic_write(path) as tmp:
            fig.savefig(
                tmp, dpi=120, bbox_inches="tight", format=Path(path).suffix.lstrip(".") or "png"
            )
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)  # pyplot keeps every figure it made until it is closed
    return Path(path)


def trajectory(time_s, pose_mm_deg, path, *, title="Incisor-point trajectory") -> Path:
    """3D IP path with its sagittal (x-z), frontal (y-z) and horizontal (x-y) projections."""
    plt = _pyplot()
    P = pose_mm_deg[:, :3]
    fig = plt.figure(figsize=(12, 9))
    fig.subplots_adjust(wspace=0.45, hspace=0.3)
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    ax.plot(P[:, 0], P[:, 1], P[:, 2], lw=1)
    ax.set_xlabel("x anterior (mm)")
    ax.set_ylabel("y left (mm)")
    ax.set_zlabel("z superior (mm)")
    ax.set_title("3D")
    for k, (i, j, name) in enumerate(
        ((0, 2, "sagittal"), (1, 2, "frontal"), (0, 1, "horizontal")), start=2
    ):
        a = fig.add_subplot(2, 2, k)
        sc = a.scatter(P[:, i], P[:, j], c=time_s, s=2, cmap="viridis")
        a.set_xlabel(["x anterior (mm)", "y left (mm)", "z superior (mm)"][i])
        a.set_ylabel(["x anterior (mm)", "y left (mm)", "z superior (mm)"][j])
        a.set_title(name)
        a.set_aspect("equal", adjustable="datalim")
        a.grid(alpha=0.3)
    fig.colorbar(sc, ax=fig.axes[1:], label="time (s)", shrink=0.6)
    fig.suptitle(title)
    return _save(fig, Path(path))


def lengths(time_s, lengths_mm, muscles, path, *, fit=None) -> Path:
    """Plot the six muscles against time, one panel per muscle pair; harmonic fit dashed."""
    plt = _pyplot()
    pairs: dict[str, list[int]] = {}
    for k, m in enumerate(muscles):
        pairs.setdefault(m.rsplit("_", 1)[0] if m[-2:] in ("_l", "_r") else m, []).append(k)
    fig, axes = plt.subplots(
        len(pairs), 1, figsize=(10, 2.6 * len(pairs)), sharex=True, squeeze=False
    )
    model = fit.evaluate(time_s) * MM_PER_M if fit is not None else None
    for ax, (name, idx) in zip(axes[:, 0], pairs.items(), strict=True):
        for k in idx:
            (line,) = ax.plot(time_s, lengths_mm[:, k], lw=1.2, label=muscles[k])
            if model is not None:
                ax.plot(
                    time_s,
                    model[:, k],
                    "--",
                    lw=1,
                    color=line.get_color(),
                    label=f"{muscles[k]} fit (R2 {fit.r2[k]:.3f})",
                )
        ax.set_ylabel(f"{name} (mm)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("time (s)")
    fig.suptitle("Muscle lengths")
    return _save(fig, Path(path))


def fk_vs_truth(time_s, fk_pose, truth_pose, path) -> Path:
    """FK output against the recorded trajectory, with the per-frame error."""
    plt = _pyplot()
    labels = ["x (mm)", "y (mm)", "z (mm)", "gamma (deg)", "beta (deg)", "alpha (deg)"]
    fig, axes = plt.subplots(4, 2, figsize=(11, 9), sharex=True)
    for k in range(6):
        ax = axes[k % 3, k // 3]
        ax.plot(time_s, truth_pose[:, k], lw=2.5, alpha=0.5, label="recorded")
        ax.plot(time_s, fk_pose[:, k], lw=1, label="hybrid FK")
        ax.set_ylabel(labels[k])
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    err_mm = np.linalg.norm(fk_pose[:, :3] - truth_pose[:, :3], axis=1)
    err_deg = np.abs(fk_pose[:, 3:] - truth_pose[:, 3:]).max(1)
    floor = 1e-16
    axes[3, 0].semilogy(time_s, np.maximum(err_mm, floor))
    axes[3, 0].set_ylabel("position error (mm)")
    axes[3, 1].semilogy(time_s, np.maximum(err_deg, floor))
    axes[3, 1].set_ylabel("angle error (deg)")
    for ax in axes[3]:
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3, which="both")
    fig.suptitle("Forward kinematics against the recorded trajectory")
    return _save(fig, Path(path))


def convergence(errors: dict[int, np.ndarray], path) -> Path:
    """Error against iteration for several orders on one frame, log scale."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 5))
    for order, e in errors.items():
        ax.semilogy(np.arange(len(e)), np.maximum(e, 1e-17), "o-", label=f"order {order}")
    ax.set_xlabel("iteration")
    ax.set_ylabel("pose error, max(|dx| mm, |dangle| deg)")
    ax.set_title("Convergence from the same initial guess")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return _save(fig, Path(path))


def model(
    skull_mm,
    mandible_mm,
    ip_mm,
    muscles,
    path,
    *,
    labels=("rest", "maximal opening"),
    title="The platform: six muscle paths",
) -> Path:
    """Draw the six paths (skull point to mandible point) at several poses, three views.

    The mandible is drawn as thin spokes from the incisor point to its six points.

    Parameters
    ----------
    skull_mm : (6, 3) float, mm -- a_i in {S}
    mandible_mm : (P, 6, 3) float, mm -- the mandible points in {S} at each of P poses
    ip_mm : (P, 3) float, mm -- the incisor point (origin of {M}) at each pose
    muscles : six names
    labels : P pose names
    """
    plt = _pyplot()
    fig = plt.figure(figsize=(12, 4.2))
    fig.subplots_adjust(wspace=0.35)
    views = (
        (0, 2, "sagittal (from the left)"),
        (1, 2, "frontal (from the front)"),
        (0, 1, "horizontal (from above)"),
    )
    axis_names = ["x anterior (mm)", "y left (mm)", "z superior (mm)"]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (i, j, name) in enumerate(views, start=1):
        ax = fig.add_subplot(1, 3, k)
        ax.scatter(
            skull_mm[:, i], skull_mm[:, j], marker="s", s=18, color="k", label="skull", zorder=3
        )
        for p, (pts, ip, label) in enumerate(zip(mandible_mm, ip_mm, labels, strict=True)):
            c = colours[p % len(colours)]
            for m in range(len(muscles)):
                ax.plot(
                    [skull_mm[m, i], pts[m, i]],
                    [skull_mm[m, j], pts[m, j]],
                    color=c,
                    lw=1.5,
                    ls="-" if p == 0 else "--",
                    label=label if m == 0 else None,
                )
                ax.plot([ip[i], pts[m, i]], [ip[j], pts[m, j]], color=c, lw=0.5, alpha=0.5)
            ax.scatter(pts[:, i], pts[:, j], s=14, color=c, zorder=3)
            ax.plot(ip[i], ip[j], "+", color=c, ms=9, mew=1.5)
        if k == 1:
            for m, name_m in enumerate(muscles):
                if skull_mm[m, 1] >= 0:  # one label per left/right pair
                    ax.annotate(
                        name_m,
                        skull_mm[m, [i, j]],
                        fontsize=7,
                        xytext=(3, 3),
                        textcoords="offset points",
                    )
        ax.set_xlabel(axis_names[i])
        ax.set_ylabel(axis_names[j])
        ax.set_title(name, fontsize=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    fig.axes[1].legend(fontsize=7, loc="upper center")
    fig.suptitle(title + " (+: incisor point)")
    return _save(fig, Path(path))


def robot(time_s, setpoints, muscles, path, *, limits=None) -> Path:
    """Actuator setpoints against time: length, speed, acceleration per muscle, limits shaded.

    Parameters
    ----------
    time_s : (N,) s
    setpoints : dict with 'length' (N, M) mm, 'speed' (N, M) mm/s, 'accel' (N, M) mm/s^2
    muscles : M names
    limits : dict with 'length' (M, 2) mm, 'speed' (M,) mm/s, 'accel' (M,) mm/s^2
        (NaN: no limit), or None; the region beyond each limit is shaded red
    """
    plt = _pyplot()
    M = len(muscles)
    fig, axes = plt.subplots(M, 3, figsize=(13, 1.9 * M + 1), sharex=True, squeeze=False)
    units = {"length": "mm", "speed": "mm/s", "accel": "mm/s^2"}
    for col, key in enumerate(("length", "speed", "accel")):
        for m, name in enumerate(muscles):
            ax = axes[m, col]
            y = setpoints[key][:, m]
            ax.plot(time_s, y, lw=1)
            if limits is not None:
                bound = limits[key][m]
                lo, hi = (bound[0], bound[1]) if key == "length" else (-bound, bound)
                if np.isfinite(lo) and np.isfinite(hi):
                    pad = 0.15 * (max(hi, np.nanmax(y)) - min(lo, np.nanmin(y)))
                    bottom, top = min(lo, np.nanmin(y)) - pad, max(hi, np.nanmax(y)) + pad
                    ax.axhspan(hi, top, color="tab:red", alpha=0.15, lw=0)
                    ax.axhspan(bottom, lo, color="tab:red", alpha=0.15, lw=0)
                    ax.set_ylim(bottom, top)
            ax.grid(alpha=0.3)
            if col == 0:
                ax.set_ylabel(f"{name}\n({units[key]})", fontsize=8)
            else:
                ax.set_ylabel(units[key], fontsize=8)
            if m == 0:
                ax.set_title(key)
        axes[-1, col].set_xlabel("time (s)")
    fig.suptitle("Actuator setpoints (shaded: beyond the actuator limits)")
    return _save(fig, Path(path))


def condyles(points_mm: dict, path, *, title="Condylar paths") -> Path:
    """Landmark paths (condyles) in the sagittal (x-z) and horizontal (x-y) planes.

    Parameters
    ----------
    points_mm : dict of str to (T, 3) float, mm -- landmark paths in {S} (NaN: gaps)
    """
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    for ax, (i, j, name) in zip(axes, ((0, 2, "sagittal"), (0, 1, "horizontal")), strict=True):
        for label, p in points_mm.items():
            (line,) = ax.plot(p[:, i], p[:, j], lw=1.2, label=label)
            first = np.flatnonzero(np.isfinite(p).all(1))
            if first.size:
                ax.plot(*p[first[0], [i, j]], "o", color=line.get_color(), ms=5)
        ax.set_xlabel("x anterior (mm)")
        ax.set_ylabel(["", "y left (mm)", "z superior (mm)"][j])
        ax.set_title(name)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title + " (o: rest)")
    return _save(fig, Path(path))


def envelope(pose_mm_deg, bounds, flags, path, *, title="Chewing envelope, frontal plane") -> Path:
    """Overlay the IP's cycles in the frontal plane (y-z), each from its own onset.

    Parameters
    ----------
    pose_mm_deg : (T, 6) float, mm and deg
    bounds : sequence of (start, end) frame indices, one per cycle
    flags : sequence of str, one per cycle ('' clean; flagged cycles are dashed)
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 6))
    cmap = plt.get_cmap("viridis")
    n = max(len(bounds), 1)
    for k, ((s, e), flag) in enumerate(zip(bounds, flags, strict=True)):
        seg = pose_mm_deg[s : e + 1, :3]
        ax.plot(
            seg[:, 1],
            seg[:, 2],
            lw=1.2,
            ls="--" if flag else "-",
            color=cmap(k / n),
            label=f"cycle {k + 1}" + (f" ({flag})" if flag else ""),
        )
    ax.set_xlabel("y left (mm)")
    ax.set_ylabel("z superior (mm)")
    ax.set_title(title)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, Path(path))


def fha(points_mm, angle_deg, path, *, summary=None, title="Finite helical axes") -> Path:
    """Where each window's axis crosses the mid-sagittal plane (x-z), sized by its angle.

    Parameters
    ----------
    points_mm : (N, 3) float, mm -- crossing points (NaN: parallel axes, not drawn)
    angle_deg : (N,) float, deg
    summary : dict of str to (3,) float, mm, optional -- the mean and hinge points
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    ok = np.isfinite(points_mm).all(1)
    sc = ax.scatter(
        points_mm[ok, 0], points_mm[ok, 2], s=6 + 2 * angle_deg[ok], c=np.flatnonzero(ok), alpha=0.7
    )
    for (name, p), marker in zip((summary or {}).items(), ("X", "P"), strict=False):
        ax.plot(p[0], p[2], marker, ms=11, mec="k", label=f"{name} axis")
    ax.set_xlabel("x anterior (mm)")
    ax.set_ylabel("z superior (mm)")
    ax.set_title(title + " crossing y = 0")
    ax.set_aspect("equal", adjustable="datalim")
    ax.xaxis.set_major_locator(plt.MaxNLocator(6))  # whole ticks that do not overlap
    ax.grid(alpha=0.3)
    fig.colorbar(sc, ax=ax, label="window", shrink=0.8)
    if summary:
        ax.legend(fontsize=8)
    return _save(fig, Path(path))
