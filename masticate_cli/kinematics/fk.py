"""Forward kinematics: muscle lengths -> mandible pose, Newton-type of order k.

Order 2 is Newton (paper, Eq. 5). Order 3 is Darvishi-Barati (Eq. 13-14):
one Jacobian, one factorisation and two residuals per iteration. Order k in
general takes k-1 substeps that reuse the same factorisation, which raises the
order by one per substep (Li et al., the paper's ref. 41); the paper goes to
the fifth order.

The iteration itself is compiled (numba): batches run 16 frames side by side in
SIMD lanes (``lanes.py``), and the frames that need the fallback below, the
double-double residual or recorded iterates run on the per-frame kernel
(``kernels.py``), as does the warm start. This module checks arguments,
allocates the outputs, calls them (frames in parallel over ``threads``) and
names the statuses. A frame stops being updated (and counted) once it has a
status.

Safeguards the paper lacks:
- stop rules in consistent units beside Eq. 16 (``STOP_RULES``);
- fallback: when a step raises a frame's residual (the higher orders have a
  smaller basin than Newton, and Newton itself can overshoot), the step is
  undone and the frame continues with Levenberg-Marquardt, which falls back
  towards scaled gradient descent where the Jacobian is near singular.
  ``fallback`` records it. Measured on 2000 jaw-workspace poses solved from
  the closed pose: without fallback orders 2/3/5/8 converge on 1984/1836/
  1405/1287, with it on 1995/1999/2000/1995, from the network on 2000 (step
  halving on Newton's direction instead did worse than plain Newton: 1973 at
  order 2);
- Levenberg-Marquardt that stops lowering ||F|| at a non-zero residual (a
  local minimum: lengths no pose reaches) ends as ``no_solution`` within a few
  iterations, not at the cap;
- below ``kernels.PRECISE_TOL`` the final iterations evaluate the residual in
  double-double arithmetic, so tolerances down to 1e-15 are reached instead of
  stagnating at the round-off of the residual;
- a per-frame status instead of an exception (``STATUSES``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..columns import FRAME, MM_PER_M, POSE_COLUMNS, TIME, VALID
from ..errors import UsageError
from ..options import (
    STOP_RULES,
    FKOptions,
    check_kernel_inputs,
    check_solver_settings,
    check_threads,
)
from . import kernels, lanes

KERNEL_STATUSES = (
    "converged",  # the stop rule was met
    "max_iterations",  # still running when the iteration cap was reached
    "diverged",  # non-finite or runaway pose (possible only with fallback off)
    "singular",  # Jacobian 1-norm condition number above COND_MAX
    "stagnated",  # the step stopped shrinking at round-off before reaching tol
    "no_solution",  # Levenberg-Marquardt cannot lower a non-zero residual: unreachable
    "invalid_input",  # NaN lengths or guess: the frame was not solved
)
# Given after the kernels, by ``retry_failed``: a first guess ended in no_solution, no
# other start converged, and not every start stalled either, so "unreachable" is unproven.
STATUSES = (*KERNEL_STATUSES, "not_found")
CODE = {name: i for i, name in enumerate(STATUSES)}
assert all(  # the kernels' status codes are indices into STATUSES
    CODE[name] == getattr(kernels, name.upper()) for name in KERNEL_STATUSES
)

COND_MAX = kernels.COND_MAX
ROUNDOFF_ULPS = kernels.ROUNDOFF_ULPS


@dataclass
class FKResult:
    """Per-frame solution and diagnostics. Poses are SI (m, rad).

    pose : (T, 6) float
    iterations : (T,) int -- iterations taken (each: one Jacobian, order-1 substeps)
    residual : (T,) float, metres -- max |leg-length error| at the returned pose
    status : (T,) str -- one of STATUSES
    fallback : (T,) bool -- the frame switched to Levenberg-Marquardt
    cond : (T,) float -- 1-norm condition number of the last Jacobian
    history : list of (T, 6) arrays -- the iterates, when recorded
    time_s : (T,) float, s, or None -- the frames' times, when known
    flags : dict of str to (T,) arrays -- extra FK-table columns in table units
        (``restart``, ``in_workspace``, ``pose_jump``, ``guess_moved_mm``,
        ``guess_moved_deg``; see ``kinematics.plausibility``), when assessed
    compile_s : float, s -- time the solve spent compiling a kernel (a first run) or
        loading it from numba's cache (not part of the solve's own time)
    """

    pose: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    status: np.ndarray
    fallback: np.ndarray
    cond: np.ndarray
    settings: dict
    history: list = field(default_factory=list)
    time_s: np.ndarray | None = None  # the frames' times (s), when the input had them
    flags: dict = field(default_factory=dict)
    compile_s: float = 0.0

    @property
    def converged(self) -> np.ndarray:
        """Per frame: did the iteration converge? (T,) bool."""
        return self.status == "converged"

    def status_codes(self) -> np.ndarray:
        """Per-frame status as its index in STATUSES: (T,) int8."""
        return pd.Categorical(self.status, categories=STATUSES).codes.astype(np.int8)

    def columns(self, time_s=None, valid=None, *, codes=None, in_place=False) -> dict:
        """Return the FK table's columns (docs/formats.md) as arrays; ``status`` Categorical.

        Parameters
        ----------
        time_s : (T,) float, s, or None -- the frames' times (None: ``self.time_s``, or
            without it a ``frame`` column)
        valid : (T,) bool or None -- the input's own valid flags; ``valid`` is
            always written, false also where the frame did not converge (any other
            status: its pose is a failed iterate, never a result)
        codes : status codes, when already computed
        in_place : convert ``pose`` to mm/deg in place (no copy; the result is spent)
        """
        pose = self.pose if in_place else self.pose.copy()
        pose[:, :3] *= MM_PER_M
        np.rad2deg(pose[:, 3:], out=pose[:, 3:])
        codes = self.status_codes() if codes is None else codes
        converged = codes == CODE["converged"]
        time_s = self.time_s if time_s is None else time_s
        cols = {FRAME: np.arange(len(pose))} if time_s is None else {TIME: time_s}
        for k, c in enumerate(POSE_COLUMNS):
            cols[c] = pose[:, k]
        cols["iterations"] = self.iterations.astype("int64", copy=False)
        cols["residual_mm"] = self.residual * MM_PER_M
        cols["converged"] = converged
        cols["status"] = pd.Categorical.from_codes(codes, categories=STATUSES)
        cols["fallback"] = self.fallback
        cols["jacobian_cond"] = self.cond
        cols.update(self.flags)
        # Always a valid column, so readers of ik-style tables accept fk's output and
        # every later stage leaves the frames that did not converge out.
        cols[VALID] = converged if valid is None else (np.asarray(valid, dtype=bool) & converged)
        return cols

    def to_frame(self, time_s=None, valid=None) -> pd.DataFrame:
        """Return the FK table of docs/formats.md: pose (mm, deg), iterations, status, valid."""
        return pd.DataFrame(self.columns(time_s, valid), copy=False)


def available_threads() -> int:
    """Threads the kernels may use: all cores (or NUMBA_NUM_THREADS)."""
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def set_threads(threads: int | None) -> int:
    """Set the kernels' thread count (None: all cores); returns the count in use.

    Raises UsageError (a ValueError) for anything but a whole number >= 1.
    """
    import numba

    if threads is not None and not isinstance(threads, int | np.integer):
        raise UsageError(f"threads must be a whole number, got {threads!r}", param="threads")
    check_threads(threads)
    n = available_threads() if threads is None else int(threads)
    numba.set_num_threads(min(n, available_threads()))
    return numba.get_num_threads()


def kernel_settings(order, tol, stop, max_iter, fallback, radius, jump_m=np.inf) -> np.ndarray:
    """Pack the kernels' settings: [order, tol, stop code, max_iter, fallback, radius, jump]."""
    check_kernel_inputs(fallback=fallback, radius=radius, jump_m=jump_m)
    code = kernels.STOP_CODES[stop]
    return np.array([order, tol, code, max_iter, float(fallback), radius, jump_m], dtype=float)


def settings_dict(order, tol, stop, max_iter, fallback, radius) -> dict:
    """Describe the solver settings for the provenance (radius in metres)."""
    return {
        "order": order,
        "tol": tol,
        "stop": stop,
        "stop_rule": STOP_RULES[stop],
        "max_iter": max_iter,
        "fallback": fallback,
        "radius_m": radius,
        "cond_max": COND_MAX,
        "precise_residual_below_tol": kernels.PRECISE_TOL,
        "solver": "masticate_cli.kinematics.kernels (numba)",
    }


def _lengths_array(lengths) -> np.ndarray:
    # (T, 6) float64 in C order, or a UsageError: the kernels read six values a row
    # and do not check bounds, so a (T, 5) or (T, 7) array must never reach them.
    raw = np.asarray(lengths)
    if raw.dtype == bool or np.iscomplexobj(raw):  # read as 0/1 m, or a ComplexWarning
        raise UsageError(
            f"lengths must be real numbers in metres, got an array of {raw.dtype}",
            param="lengths",
        )
    try:
        L = np.asarray(lengths, dtype=np.float64)
    except (TypeError, ValueError):
        raise UsageError(
            f"lengths must be (T, 6) numbers in metres, got {type(lengths).__name__}",
            param="lengths",
        ) from None
    L = L.reshape(1, -1) if L.ndim == 1 else L
    if L.ndim != 2 or L.shape[1] != 6:
        raise UsageError(
            f"lengths must be (T, 6) metres (or one frame (6,)), got shape {np.shape(lengths)}",
            param="lengths",
        )
    return np.ascontiguousarray(L)


def _guess_array(first_guess) -> np.ndarray:
    # The warm start's first guess: one pose (6,), m/rad (a NaN one: invalid_input).
    try:
        return np.ascontiguousarray(np.asarray(first_guess, dtype=float).reshape(6))
    except (TypeError, ValueError):
        raise UsageError(f"first_guess must be one pose of 6 numbers (m, rad), got "
                         f"{first_guess!r:.60}", param="first_guess") from None  # fmt: skip


def _geometry_arrays(skull, mandible):
    return (
        np.ascontiguousarray(skull, dtype=np.float64),
        np.ascontiguousarray(mandible, dtype=np.float64),
    )


def _result(pose, iterations, residual, code, fellback, cond, settings, history=None):
    status = np.asarray(STATUSES, dtype=object)[code]
    return FKResult(pose, iterations, residual, status, fellback, cond, settings, history or [])


def _outputs(T):
    return (
        np.empty((T, 6)),
        np.empty(T, dtype=np.int64),
        np.empty(T),
        np.empty(T, dtype=np.int8),
        np.empty(T, dtype=bool),
        np.empty(T),
    )


def solve_fk(
    lengths: np.ndarray,
    skull: np.ndarray,
    mandible: np.ndarray,
    guess: np.ndarray | None = None,
    *,
    order: int = FKOptions.order,
    tol: float = FKOptions.tol,
    stop: str = FKOptions.stop,
    max_iter: int = FKOptions.max_iter,
    fallback: bool = True,
    radius: float | None = None,
    record: bool = False,
    model=None,
    threads: int | None = None,
    announce=None,
) -> FKResult:
    """Solve F(X) = 0 (Eq. 7) for every frame, frames in parallel.

    Parameters
    ----------
    lengths : (T, 6) float, metres -- leg lengths; NaN rows become invalid_input
    skull, mandible : (6, 3) float, metres
    guess : (T, 6) or (6,) float, m/rad -- initial poses (ignored with ``model``)
    order : int in 2..8 -- convergence order (2 Newton, 3 Darvishi-Barati)
    tol : float -- stop tolerance in the unit of ``stop`` (see STOP_RULES)
    stop : "step" | "scaled" | "residual"
    max_iter : int -- iteration cap
    fallback : bool -- Levenberg-Marquardt for frames whose residual grows
    radius : float, metres -- angle-to-length scale of the "scaled" rule
        (default: mean |b_i|)
    record : bool -- keep every iterate in ``history`` (for convergence plots;
        (max_iter + 1) x T x 6 floats, so for short tracks)
    model : network.MLP or None -- the initial-guess network, run inside the kernel
    threads : int or None -- threads for the batch (None: leave as set; see set_threads)
    announce : callable(str) or None -- given ``COMPILING`` before the scalar kernel
        compiles (a first run whose batch needs it); the result's ``compile_s`` says
        how long compiling it, or loading it from the cache, took
    """
    # tol = 0 runs every iteration up to max_iter (convergence measurements); the API,
    # FKSolver, the stages and the CLI refuse it.
    check_solver_settings(order=order, tol=tol, stop=stop, max_iter=max_iter, zero_tol=True)
    L = _lengths_array(lengths)
    T = L.shape[0]
    skull, mandible = _geometry_arrays(skull, mandible)
    if radius is None:
        radius = float(np.mean(np.linalg.norm(mandible, axis=1)))
    if threads is not None:
        set_threads(threads)
    if model is not None:
        net = kernels.net_arrays(model)
        start = np.zeros((1, 6))
    else:
        if guess is None:
            raise UsageError("solve_fk needs a guess or a model", param="guess")
        net = kernels.no_net()
        start = np.asarray(guess, dtype=np.float64)
        start = np.ascontiguousarray(start.reshape(1, 6) if start.size == 6 else start)
        if start.shape != (T, 6) and start.shape != (1, 6):
            raise UsageError(
                f"guess must be (6,) or ({T}, 6) poses in m/rad, got shape {start.shape}",
                param="guess",
            )
    out = _outputs(T)
    hist = np.empty((max_iter + 1, T, 6)) if record else np.empty((1, 1, 6))
    cfg = kernel_settings(order, tol, stop, max_iter, fallback, radius)
    import numba

    n_threads = numba.get_num_threads()
    args = (L, start, skull, mandible, cfg, *net, model is not None, *out)
    threads_used = n_threads if T >= kernels.PARALLEL_MIN_FRAMES else 1
    compile_s = _run_batch(args, hist, record=record, tol=tol, threads=threads_used,
                           announce=announce)  # fmt: skip
    history = []
    if record:
        n = int(out[1].max(initial=0)) + 1
        history = [hist[k] for k in range(min(n, max_iter + 1))]
    settings = settings_dict(order, tol, stop, max_iter, fallback, radius)
    result = _result(*out, settings, history)
    result.compile_s = compile_s
    return result


def _run_batch(args, hist, *, record, tol, threads, announce) -> float:
    # The lanes, or the scalar kernel where they cannot go; returns the seconds spent
    # compiling the scalar kernel, which is compiled here on a first run that needs it.
    compile_s = 0.0

    def scalar_kernel():
        # Not yet loaded in this process: compiled (announced) or loaded from the cache
        # here, and timed, so neither lands in the time a command prints.
        nonlocal compile_s
        if not kernels.is_loaded("scalar"):
            compile_s = _compile(["scalar"], announce)

    if not record and tol >= kernels.PRECISE_TOL:
        # Frames side by side in SIMD lanes; the frames that leave them (fallback,
        # limits) on the scalar kernel.
        lanes.solve_batch(*args, threads=threads, before_scalar=scalar_kernel)
    else:
        scalar_kernel()  # the double-double residual, or recorded iterates
        if threads > 1:
            kernels.solve_batch(*args, hist, threads=threads)
        else:
            kernels.solve_batch_serial(*args, hist)
    return compile_s


def solve_fk_sequential(
    lengths: np.ndarray,
    skull: np.ndarray,
    mandible: np.ndarray,
    first_guess: np.ndarray | None = None,
    *,
    order: int = FKOptions.order,
    tol: float = FKOptions.tol,
    stop: str = FKOptions.stop,
    max_iter: int = FKOptions.max_iter,
    fallback: bool = True,
    radius: float | None = None,
    model=None,
    jump_m: float = np.inf,
    announce=None,
) -> FKResult:
    """Warm start: each frame starts from the last converged frames (``kernels._guess``).

    Sequential by nature (one compiled loop, ``kernels.run_sequential``, on the
    kernel of ``FKSolver.step``). Without ``model`` the first frame starts from
    ``first_guess`` and a frame that does not converge hands on the last
    converged pose. With ``model`` the network starts the first frame, every
    frame after a failure, and frames whose lengths moved more than ``jump_m``
    (metres, on any leg) since the last converged one. ``announce`` as for
    ``solve_fk``: a first run compiles the warm start's kernels (and the scalar
    kernel, for frames that need the fallback), announced, and the result's
    ``compile_s`` says how long that took.
    """
    check_solver_settings(order=order, tol=tol, stop=stop, max_iter=max_iter)
    L = _lengths_array(lengths)
    skull, mandible = _geometry_arrays(skull, mandible)
    if radius is None:
        radius = float(np.mean(np.linalg.norm(mandible, axis=1)))
    if model is not None:
        net, first = kernels.net_arrays(model), np.zeros(6)
    else:
        if first_guess is None:
            raise UsageError("solve_fk_sequential needs a first guess or a model", param="guess")
        first = _guess_array(first_guess)
        net = kernels.no_net()
    out = _outputs(L.shape[0])
    cfg = kernel_settings(order, tol, stop, max_iter, fallback, radius, jump_m)
    compile_s = 0.0 if kernels.is_loaded("sequential") else _compile(["sequential"], announce)

    def scalar_kernel():
        # The frames the lean solve leaves: the scalar kernel, compiled (announced) or
        # loaded here on a first run that needs it, and timed apart as in solve_fk. Its
        # batch too, in the same compile: the retries of failed frames from other starts
        # (plausibility.trusted_fk) run there, and one line announces both.
        nonlocal compile_s
        if not (kernels.is_loaded("fallback") and kernels.is_loaded("scalar")):
            compile_s += _compile(["fallback", "scalar"], announce)

    kernels.run_sequential(L, first, skull, mandible, cfg, *net, model is not None, *out,
                           before_scalar=scalar_kernel)  # fmt: skip
    settings = settings_dict(order, tol, stop, max_iter, fallback, radius)
    settings["guess"] = "previous"
    result = _result(*out, settings)
    result.compile_s = compile_s
    return result


def retry_failed(
    result: FKResult,
    lengths: np.ndarray,
    skull: np.ndarray,
    mandible: np.ndarray,
    starts: np.ndarray,
    first_guess: np.ndarray,
    **solver,
) -> FKResult:
    """Solve the frames that failed again from other starts; name what stays unsolved.

    A failure from one guess says little about the lengths: Newton-type methods
    and Levenberg-Marquardt find the solution of the basin they start in, and a
    network guess far from the data, or the rest pose far from an open jaw, start
    in another basin (or at a local minimum of ||F||). So every solved frame that
    did not converge is solved again from each of ``starts`` (independently, frames
    in parallel); of the starts that converge, the solution nearest the frame's
    first guess is kept (the branch the guess aimed at: other branches meet the
    same lengths, and ``kinematics.plausibility.flag_fk`` flags them when they lie
    outside the workspace). A frame where nothing converges keeps
    its status, except ``no_solution``: it stays that only when every start stalled
    at a non-zero residual (no pose near any start reaches the lengths); otherwise
    it becomes ``not_found``.

    Parameters
    ----------
    result : FKResult -- updated in place and returned; ``flags["restart"]``
        (T,) int8 is 0 where the first guess did it, k + 1 where start k did, -1
        where nothing converged (and on frames not solved)
    lengths : (T, 6) float, metres
    skull, mandible : (6, 3) float, metres
    starts : (S, 6) float, m/rad -- the other starting poses (the rest pose and
        workspace samples, ``workspace.restart_poses``)
    first_guess : (T, 6) float, m/rad -- where each frame started, for the nearest pick
    **solver : the settings of ``solve_fk`` (order, tol, stop, max_iter, fallback, radius)

    Returns
    -------
    FKResult
    """
    codes = result.status_codes()
    conv, invalid = codes == CODE["converged"], codes == CODE["invalid_input"]
    restart = np.where(conv, 0, -1).astype(np.int8)
    failed = np.flatnonzero(~conv & ~invalid)
    result.flags["restart"] = restart
    if failed.size == 0 or len(starts) == 0:
        return result
    L = _lengths_array(lengths)[failed]
    status = np.array(result.status, dtype=object)
    S = len(starts)
    r = solve_fk(  # frame-major: (F * S, 6)
        np.repeat(L, S, axis=0), skull, mandible,
        np.tile(np.asarray(starts, float), (failed.size, 1)), **solver,
    )  # fmt: skip
    result.compile_s += r.compile_s  # the scalar kernel, when the warm start failed first
    rcodes = r.status_codes().reshape(failed.size, S)
    ok = rcodes == CODE["converged"]
    radius = solver.get("radius") or float(np.mean(np.linalg.norm(mandible, axis=1)))
    d = r.pose.reshape(failed.size, S, 6) - np.asarray(first_guess, float)[failed, None, :]
    dist = np.linalg.norm(d[..., :3], axis=2) / radius + np.abs(d[..., 3:]).max(axis=2)
    pick = np.argmin(np.where(ok, dist, np.inf), axis=1)
    found = ok.any(axis=1)
    _take(result, failed[found], r, np.flatnonzero(found) * S + pick[found], status)
    restart[failed[found]] = pick[found] + 1
    stalled = (rcodes == CODE["no_solution"]).all(axis=1)[~found]
    left = failed[~found]
    unproven = left[~stalled]
    status[unproven[status[unproven] == "no_solution"]] = "not_found"
    result.status = status
    result.settings["restarts"] = {
        "starts": len(starts),
        "frames_retried": int(failed.size),
    }
    return result


def _take(result: FKResult, frames, other: FKResult, rows, status) -> None:
    # Frames of ``result`` solved by a retry: its pose and diagnostics replace theirs.
    result.pose[frames] = other.pose[rows]
    result.residual[frames] = other.residual[rows]
    result.iterations[frames] += other.iterations[rows]
    result.fallback[frames] |= other.fallback[rows]
    result.cond[frames] = other.cond[rows]
    status[frames] = "converged"


COMPILING = "compiling FK kernels (first run only, about {seconds:.0f} s)"


def warm_up(
    *, scalar: bool = False, sequential: bool = False, step: bool = False, announce=None
) -> float:
    """Compile the FK kernels now (or load them from the cache), before any timing.

    The lane kernel always; the others when asked. ``solve_fk`` compiles the scalar
    kernel itself when a batch first needs it (and says so through its ``announce``).

    Parameters
    ----------
    scalar : bool -- also the scalar kernels: the batch's (frames that leave the
        lanes, recorded iterates, tolerances below 1e-12) and, with ``sequential``, the
        warm start's (frames its lean solve leaves)
    sequential : bool -- also the warm start's kernel (``guess="previous"``)
    step : bool -- also ``FKSolver.step``'s kernels (its lean solve and the scalar
        kernel's step for the frames the lean solve leaves)
    announce : callable(str) or None -- called with one line, ``COMPILING``, before
        a compilation (not when every kernel is in the cache)

    Returns
    -------
    float
        Seconds spent (compiling, or loading from the cache).
    """
    import numba

    numba.get_num_threads()  # starts numba's threading layer: 13 ms on a first call
    groups = ["batch"] + ["scalar"] * scalar + ["sequential"] * sequential + ["step"] * step
    if step or (scalar and sequential):
        # The scalar kernel's warm-start frame, for frames the lean solve leaves: with step
        # always, so that a control loop never compiles in the middle of its run.
        groups.append("fallback")
    return _compile(groups, announce)


def _compile(groups, announce) -> float:
    # Call the groups' kernels once on a tiny problem (compiling them, or loading them
    # from numba's cache); announce first when something must compile. Returns seconds.
    import time

    seconds = kernels.compile_estimate_s(groups)
    if seconds and announce is not None:
        announce(COMPILING.format(seconds=seconds))
    t0 = time.perf_counter()
    # A small hexapod at its rest pose, legs in a zigzag (well conditioned, cond 130: the
    # frame stays in the lanes, so "batch" compiles the lane kernel alone), with every
    # argument of the real calls' type.
    a, b = np.deg2rad([0, 100, 120, 220, 240, 340]), np.deg2rad([40, 80, 160, 200, 280, 320])
    skull = np.c_[0.06 * np.cos(a), 0.06 * np.sin(a), np.full(6, 0.05)]
    mandible = np.c_[0.04 * np.cos(b), 0.04 * np.sin(b), np.zeros(6)]
    L = np.linalg.norm(mandible - skull, axis=1)[None]
    net = kernels.net_arrays(_identity_net())
    out = _outputs(1)
    cfg = kernel_settings(3, 1e-10, "step", 10, True, 0.04, 2e-3)
    if "batch" in groups:
        lanes.solve_batch(L, np.zeros((1, 6)), skull, mandible, cfg, *net, True, *out)
    if "scalar" in groups:
        kernels.solve_batch_serial(L, np.zeros((1, 6)), skull, mandible, cfg, *net, True,
                                   *out, np.empty((1, 1, 6)))  # fmt: skip
    if "sequential" in groups:
        kernels.run_sequential(L, np.zeros(6), skull, mandible, cfg, *net, True, *out)
    if "step" in groups or "fallback" in groups:
        floats, ints, _views = kernels.step_workspace(np.zeros(6), skull, mandible, cfg, *net, 1)
        if "step" in groups:
            kernels.step_kernel()(L[0], floats, ints, np.empty(6))
        if "fallback" in groups:
            kernels.step_kernel(scalar=True)(L[0], floats, ints, np.empty(6))
    return time.perf_counter() - t0


def _identity_net():
    # A network of one linear layer (6 -> 6): the types of any trained one.
    from types import SimpleNamespace

    zeros, ones = np.zeros(6), np.ones(6)
    return SimpleNamespace(
        W=[np.zeros((6, 6))], b=[zeros], x_mean=zeros, x_scale=ones, y_mean=zeros, y_scale=ones
    )


def wrap_angles(X: np.ndarray) -> np.ndarray:
    """Return poses X (T, 6) m/rad with the angles wrapped into [-pi, pi)."""
    out = X.copy()
    out[:, 3:] = (out[:, 3:] + np.pi) % (2 * np.pi) - np.pi
    return out
