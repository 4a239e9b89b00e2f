"""The FK iteration with frames side by side in SIMD lanes (numba): the batch kernel.

The scalar kernel (``kernels._solve_frame``) solves one frame at a time, in scalar
instructions. Here ``LANES`` (16) frames are solved together: every quantity of the
iteration (pose, lengths, residual, Jacobian, LU factors, ...) is a row of 16 numbers
in one flat scratch array ``S``, and every step is a loop over the lanes, which LLVM's
loop vectoriser turns into 4-wide AVX2 instructions. What keeps it so (each measured;
docs/performance.md):

- rows are addressed as ``S[(ROW + i) * LANES + lane]`` with ROW and LANES module
  constants, so every address is known to the compiler and the vectoriser needs no
  run-time overlap checks (an iteration took 364 ns per frame with a run-time lane
  count, 162 with the constant);
- per-lane decisions are selects (``a if c else b``, ``&`` and ``|``), never branches;
- the iteration's helpers take only ``S`` and numbers; the short ones are inlined,
  the written-out LU, solve and condition number (``lanes_lu.py``, generated) are
  called, once per 16 frames. No array view and no array argument sits inside a loop
  over the lanes, so reference counts are paid per call, never per frame.

Each lane runs the scalar kernel's expressions in the same order, with the same
multiply-adds written as fma (select.py; this module is compiled without contraction, so
LLVM fuses nothing else), and a frame gets the scalar kernel's result bit for bit:
status, iterations, pose, residual, condition number (tested on 10^5 frames). The lanes
run the common path only: the order-k (or Newton) steps with the double residual. A
frame that needs anything else -- the undo and Levenberg-Marquardt fallback, a Jacobian
whose pivots call for the exact condition number, a singular or non-finite one,
divergence, round-off stagnation, the iteration limit, an angle beyond the sine's
reduction range -- leaves its lane and is solved again from its starting guess by the
scalar kernel, so its result is the scalar kernel's by construction. The lanes only mark
such frames; ``solve_batch`` hands them over after the lanes are done, so that the
scalar kernel (a first-run compile of its own, about as long as the lanes') is compiled
only for a batch that needs it. A frame whose lengths or guess are not finite gets
invalid_input in the lanes, as the scalar kernel would give it. Tolerances below
``PRECISE_TOL`` (the double-double residual) and recorded iterates use the scalar kernel
throughout, as does the warm start (sequential by nature).

Lanes are refilled: when a frame converges its lane takes the next frame, so the lanes
stay busy whatever the iteration counts. Converged frames wait in a finishing queue of
16 slots (their pose, lengths, Jacobian and factors), which gets the condition number
and the final residual for 16 frames at once.
"""

# numba cache stamp (tools/cache_stamps.py): 7e1d43858341bcaf

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kernels import (
    CHUNK,
    CONVERGED,
    EPS,
    GROUPS,
    INVALID_INPUT,
    PARALLEL_MIN_FRAMES,
    PIVOT_SCREEN,
    ROUNDOFF_ULPS,
    RUNNING,
    STOP_RESIDUAL,
    STOP_SCALED,
    _maxabs2,
    _wrap,
    net_chunk,
    no_net,
    run_chunks,
    runaway_bound,
    solve_batch_serial,
    unpack_settings,
)
from .kernels import solve_batch as solve_batch_scalar
from .lanes_lu import condition, factor, solve
from .select import fma, fms, fnma
from .trig import (
    _COS_TAYLOR_D,
    _PIO2_1,
    _PIO2_2,
    _PIO2_3,
    _REDUCE_MAX,
    _SIN_TAYLOR_D,
    _TWO_OVER_PI,
)

# --- layout (tools/lanes_lu.py reads from here to the end marker)
# The scratch layout: rows of LANES numbers in one flat array, row r, lane t at
# S[r * LANES + t]. Here, in the file of the functions that use it: numba's cache
# knows a function's own file, not the modules its constants come from
# (tools/lanes_lu.py copies these numbers into lanes_lu.py).

# Lanes per batch group: 16 frames, four AVX2 vectors (two AVX-512 ones) per row.
# (8 and 32 lanes measured the same per frame, within 1 %.)
LANES = 16


def _offsets(*sizes: int) -> tuple[int, ...]:
    # The first row of each block of rows, and then the total.
    out, at = [], 0
    for n in sizes:
        out.append(at)
        at += n
    return (*out, at)


# The iteration: pose, lengths, F, J (row-major 6x6), its LU, the pivots, the step kept
# over a substep, the substep's point, cos and sin of the three angles, per leg q = R b
# (3), s (3) and |s|, the right-hand side of the solves, a scratch row (the NaN flag of
# max |F|).
# Per lane: the residual, the last one, iterations, the condition placeholder (NaN before
# the first LU, -1 after: the exact number is taken at the end), the residual's round-off
# floor, the runaway bound, busy, the verdict, the frame, its starting guess (6).
# The finishing queue (slots): pose, lengths, J, LU, condition placeholder,
# frame, iterations, final F, the flag row of its residual. Then the geometry, the same
# in every lane: per leg a_i then b_i (6 rows).
(
    _X, _L, _F, _J, _LU, _PIV, _STEP, _Y, _ANG, _QV, _SV, _NRM, _B, _MX,
    _RES, _PREV, _ITER, _COND, _FLOOR, _RUNAWAY, _BUSY, _VERDICT, _FRAME, _X0,
    _QX, _QL, _QJ, _QLU, _QCOND, _QFRAME, _QITER, _QF, _QFLAG,
    _GEO, ROWS,
) = _offsets(
    6, 6, 6, 36, 36, 6, 6, 6, 6, 18, 18, 6, 6, 1,
    1, 1, 1, 1, 1, 1, 1, 1, 1, 6,
    6, 6, 36, 36, 1, 1, 1, 6, 1,
    36,
)  # fmt: skip
# Verdicts of one iteration.
_GO, _DONE, _SCALAR = 0.0, 1.0, 2.0
# --- end of layout


_S1, _S2, _S3, _S4, _S5, _S6, _S7, _S8 = _SIN_TAYLOR_D[1:]
_C1, _C2, _C3, _C4, _C5, _C6, _C7, _C8, _C9 = _COS_TAYLOR_D[1:]


def scratch() -> np.ndarray:
    """Return the scratch array of the lanes (geometry filled by ``_fill_geometry``)."""
    return np.zeros(ROWS * LANES)


@njit(cache=True, error_model="numpy")
def _fill_geometry(S, skull, mandible):
    """Copy the attachment points (6, 3) m into every lane of S's geometry rows."""
    nl = LANES
    for i in range(6):
        for k in range(3):
            for t in range(nl):
                S[(_GEO + 6 * i + k) * nl + t] = skull[i, k]
                S[(_GEO + 6 * i + 3 + k) * nl + t] = mandible[i, k]


# ---------------------------------------------------------------- kinematics, per lane


@njit(cache=True, error_model="numpy", inline="always")
def _trig(S, nl, src, flag):
    # cos and sin of the three angles of the pose rows at src, as trig._sincos; an
    # angle beyond its reduction range (or NaN) sets the lane's flag row to _SCALAR.
    for a in range(3):
        for t in range(nl):
            x = S[(src + 3 + a) * nl + t]
            ok = abs(x) < _REDUCE_MAX
            x = x if ok else 0.0
            # Doubles throughout (np.floor, not math.floor's int64; the quadrant as k mod 4
            # in exact double arithmetic): AVX2 converts no vector of doubles to int64.
            k = np.floor(fma(x, _TWO_OVER_PI, 0.5))
            r = fnma(k, _PIO2_3, fnma(k, _PIO2_2, fnma(k, _PIO2_1, x)))
            z = r * r
            s = fma(fma(fma(fma(fma(fma(_S8, z, _S7), z, _S6), z, _S5), z, _S4), z, _S3), z, _S2)
            s = fma(s, z, _S1)
            c = fma(fma(fma(fma(fma(fma(_C9, z, _C8), z, _C7), z, _C6), z, _C5), z, _C4), z, _C3)
            c, s = fma(fma(fma(c, z, _C2), z, _C1), z, 1.0), fma(s * z, r, r)
            q = k - 4.0 * np.floor(k * 0.25)
            odd = (q == 1.0) | (q == 3.0)
            c, s = (-s if odd else c), (c if odd else s)
            neg = q >= 2.0
            S[(_ANG + 2 * a) * nl + t] = -c if neg else c
            S[(_ANG + 2 * a + 1) * nl + t] = -s if neg else s
            v = S[flag * nl + t]
            S[flag * nl + t] = v if ok else _SCALAR


@njit(cache=True, error_model="numpy", inline="always")
def _residual(S, nl, src, lrow, frow, flag):
    # F(X) of Eq. 7 at the pose rows src, lengths lrow, into frow; keeps q_i = R b_i,
    # s_i and |s_i| for the Jacobian. The expressions of trig._rotation and
    # residual_frame, their fma included, the legs inside the lane loop as there: R is
    # formed in registers, the geometry read from its lane rows.
    _trig(S, nl, src, flag)
    for t in range(nl):
        cg, sg = S[_ANG * nl + t], S[(_ANG + 1) * nl + t]
        cb, sb = S[(_ANG + 2) * nl + t], S[(_ANG + 3) * nl + t]
        ca, sa = S[(_ANG + 4) * nl + t], S[(_ANG + 5) * nl + t]
        cgsb, sgsb = cg * sb, sg * sb
        r00 = cg * cb
        r01 = fms(cgsb, sa, sg * ca)
        r02 = fma(cgsb, ca, sg * sa)
        r10 = sg * cb
        r11 = fma(sgsb, sa, cg * ca)
        r12 = fms(sgsb, ca, cg * sa)
        r20 = -sb
        r21 = cb * sa
        r22 = cb * ca
        x0, x1, x2 = S[src * nl + t], S[(src + 1) * nl + t], S[(src + 2) * nl + t]
        for i in range(6):
            a0, a1 = S[(_GEO + 6 * i) * nl + t], S[(_GEO + 6 * i + 1) * nl + t]
            a2, b0 = S[(_GEO + 6 * i + 2) * nl + t], S[(_GEO + 6 * i + 3) * nl + t]
            b1, b2 = S[(_GEO + 6 * i + 4) * nl + t], S[(_GEO + 6 * i + 5) * nl + t]
            q0 = fma(r02, b2, fma(r00, b0, r01 * b1))
            q1 = fma(r12, b2, fma(r10, b0, r11 * b1))
            q2 = fma(r22, b2, fma(r20, b0, r21 * b1))
            s0 = x0 + q0 - a0
            s1 = x1 + q1 - a1
            s2 = x2 + q2 - a2
            n = math.sqrt(fma(s2, s2, fma(s0, s0, s1 * s1)))
            S[(frow + i) * nl + t] = n - S[(lrow + i) * nl + t]
            S[(_QV + 3 * i) * nl + t], S[(_QV + 3 * i + 1) * nl + t] = q0, q1
            S[(_QV + 3 * i + 2) * nl + t] = q2
            S[(_SV + 3 * i) * nl + t], S[(_SV + 3 * i + 1) * nl + t] = s0, s1
            S[(_SV + 3 * i + 2) * nl + t] = s2
            S[(_NRM + i) * nl + t] = n


@njit(cache=True, error_model="numpy", inline="always")
def _jacobian(S, nl):
    # dF/dX (Eq. 8) from the last _residual, the expressions of residual_jacobian_frame.
    for i in range(6):
        for t in range(nl):
            cg, sg = S[_ANG * nl + t], S[(_ANG + 1) * nl + t]
            cb, sb = S[(_ANG + 2) * nl + t], S[(_ANG + 3) * nl + t]
            q0, q1 = S[(_QV + 3 * i) * nl + t], S[(_QV + 3 * i + 1) * nl + t]
            q2 = S[(_QV + 3 * i + 2) * nl + t]
            s0, s1 = S[(_SV + 3 * i) * nl + t], S[(_SV + 3 * i + 1) * nl + t]
            s2, n = S[(_SV + 3 * i + 2) * nl + t], S[(_NRM + i) * nl + t]
            u0, u1, u2 = s0 / n, s1 / n, s2 / n
            w0 = fms(q1, u2, q2 * u1)
            w1 = fms(q2, u0, q0 * u2)
            w2 = fms(q0, u1, q1 * u0)
            row = _J + 6 * i
            S[row * nl + t], S[(row + 1) * nl + t], S[(row + 2) * nl + t] = u0, u1, u2
            S[(row + 3) * nl + t] = w2
            S[(row + 4) * nl + t] = fms(cg, w1, sg * w0)
            S[(row + 5) * nl + t] = fnma(sb, w2, fma(cg * cb, w0, sg * cb * w1))


@njit(cache=True, error_model="numpy", inline="always")
def _maxabs(S, nl, v, n, out):
    # max |row| over rows v .. v + n - 1 into row out, NaN if any is NaN (kernels._maxabs).
    for t in range(nl):
        S[out * nl + t] = 0.0
        S[_MX * nl + t] = 0.0
    for i in range(n):
        for t in range(nl):
            a = abs(S[(v + i) * nl + t])
            m = S[out * nl + t]
            S[out * nl + t] = a if a > m else m
            S[_MX * nl + t] = 1.0 if a != a else S[_MX * nl + t]
    for t in range(nl):
        S[out * nl + t] = np.nan if S[_MX * nl + t] != 0.0 else S[out * nl + t]


# ---------------------------------------------------------------- the iteration, per lane


@njit(cache=True, error_model="numpy")
def iterate(S, order, tol, stop, max_iter, fallback, radius):  # noqa: C901
    """One iteration of ``kernels._solve_frame`` (its higher-order path) on every lane.

    Sets each busy lane's verdict row: _GO (iterate again), _DONE (converged) or
    _SCALAR (leave the lane: the scalar kernel solves the frame). Lanes not busy
    compute on whatever they hold and are ignored. One function, helpers inlined.
    """
    nl = LANES  # a compile-time constant: see the module's docstring
    for t in range(nl):
        S[_VERDICT * nl + t] = _GO
    _residual(S, nl, _X, _L, _F, _VERDICT)
    _jacobian(S, nl)
    _maxabs(S, nl, _F, 6, _RES)
    for t in range(nl):
        res, prev = S[_RES * nl + t], S[_PREV * nl + t]
        floor, runaway = S[_FLOOR * nl + t], S[_RUNAWAY * nl + t]
        # (& and |, not and / or: selects, not branches, in every lane loop)
        up = fallback & (not (res <= prev)) & (res > floor)  # the scalar undoes and damps
        big = (
            (abs(S[_X * nl + t]) > runaway)
            | (abs(S[(_X + 1) * nl + t]) > runaway)
            | (abs(S[(_X + 2) * nl + t]) > runaway)
        )
        leave = up | big | (not math.isfinite(res)) | (S[_VERDICT * nl + t] == _SCALAR)
        done = (stop == STOP_RESIDUAL) & (res < tol)
        S[_VERDICT * nl + t] = _SCALAR if leave else (_DONE if done else _GO)
    factor(S)  # rows _J into _LU, _PIV; a bad pivot: _VERDICT
    # The pivot ratio screen of the scalar kernel: above it, it takes the exact condition.
    for t in range(nl):
        lo, hi = np.inf, 0.0
        for i in range(6):
            a = abs(S[(_LU + 7 * i) * nl + t])
            lo, hi = min(lo, a), max(hi, a)
        v = S[_VERDICT * nl + t]
        screen = (hi / lo > PIVOT_SCREEN) & (v == _GO)
        S[_VERDICT * nl + t] = _SCALAR if screen else v
    for i in range(6):
        for t in range(nl):
            S[(_B + i) * nl + t] = -S[(_F + i) * nl + t]
    solve(S)
    for _sub in range(order - 2):
        for i in range(6):
            for t in range(nl):
                S[(_Y + i) * nl + t] = S[(_X + i) * nl + t] + S[(_B + i) * nl + t]
                S[(_STEP + i) * nl + t] = S[(_B + i) * nl + t]
        _residual(S, nl, _Y, _L, _B, _VERDICT)
        solve(S)
        for i in range(6):
            for t in range(nl):
                S[(_B + i) * nl + t] = S[(_STEP + i) * nl + t] - S[(_B + i) * nl + t]
    # The update, the stop rule, and what the scalar kernel would do next.
    for t in range(nl):
        v = S[_VERDICT * nl + t]
        go = v == _GO
        n = S[_ITER * nl + t] + (1.0 if go else 0.0)
        S[_ITER * nl + t] = n
        S[_PREV * nl + t] = S[_RES * nl + t] if go else S[_PREV * nl + t]
        S[_COND * nl + t] = -1.0 if go else S[_COND * nl + t]
        finite = True
        xmax = 0.0
        for i in range(6):
            s = S[(_B + i) * nl + t]
            x = S[(_X + i) * nl + t] + s
            S[(_X + i) * nl + t] = x if go else S[(_X + i) * nl + t]
            finite = finite & math.isfinite(s) & math.isfinite(x)
            xmax = max(xmax, abs(x))
        s0, s1, s2 = abs(S[_B * nl + t]), abs(S[(_B + 1) * nl + t]), abs(S[(_B + 2) * nl + t])
        s3, s4, s5 = abs(S[(_B + 3) * nl + t]), abs(S[(_B + 4) * nl + t]), abs(S[(_B + 5) * nl + t])
        scaled = max(max(s0, s1, s2), radius * max(s3, s4, s5))
        plain = max(max(s0, s1, s2), max(s3, s4, s5))  # finite here: NaN left above
        snorm = scaled if stop == STOP_SCALED else plain
        converged = (stop != STOP_RESIDUAL) & (snorm < tol)
        roundoff = ROUNDOFF_ULPS * EPS * max(1.0, xmax)
        # An angle beyond the sine's reduction range would reach the final residual
        # unchecked: the scalar kernel takes the frame (libm's sine there).
        huge = (
            (abs(S[(_X + 3) * nl + t]) >= _REDUCE_MAX)
            | (abs(S[(_X + 4) * nl + t]) >= _REDUCE_MAX)
            | (abs(S[(_X + 5) * nl + t]) >= _REDUCE_MAX)
        )
        leave = (not finite) | huge | ((not converged) & ((snorm <= roundoff) | (n >= max_iter)))
        verdict = _SCALAR if leave else (_DONE if converged else _GO)
        S[_VERDICT * nl + t] = verdict if go else v


# ---------------------------------------------------------------- batches


@njit(cache=True, error_model="numpy")
def _finish_queue(S, used, pose, iterations, residual, code, fellback, cond):
    # The queued converged frames (slots 0 .. used - 1): condition number, final
    # residual and wrapped pose, as kernels._finish and the end of _solve_frame.
    nl = LANES
    condition(S)  # of the queue's _QJ, _QLU into _B
    _residual(S, nl, _QX, _QL, _QF, _QFLAG)  # never set: huge angles left the lanes
    _maxabs(S, nl, _QF, 6, _RES)
    for q in range(used):
        t = int(S[_QFRAME * nl + q])
        for i in range(6):
            x = S[(_QX + i) * nl + q]
            pose[t, i] = x if i < 3 else _wrap(x)
        iterations[t] = int(S[_QITER * nl + q])
        residual[t] = S[_RES * nl + q]
        code[t] = CONVERGED
        fellback[t] = False
        cond[t] = S[_B * nl + q] if S[_QCOND * nl + q] < 0.0 else np.nan


@njit(cache=True, error_model="numpy", inline="always")
def _leave(S, nl, lane, t, pose, code):
    # The frame leaves its lane for the scalar kernel: its starting guess waits in its
    # pose row, RUNNING in its status (solve_batch hands these frames over).
    for i in range(6):
        pose[t, i] = S[(_X0 + i) * nl + lane]
    code[t] = RUNNING


@njit(cache=True, error_model="numpy", inline="always")
def _invalid(t, pose, iterations, residual, code, fellback, cond):
    # A length or guess that is not finite: kernels._solve_frame's invalid_input result.
    for i in range(6):
        pose[t, i] = np.nan
    iterations[t], residual[t], code[t] = 0, np.nan, INVALID_INPUT
    fellback[t], cond[t] = False, np.nan


@njit(cache=True, error_model="numpy", inline="always")
def _start_lane(S, nl, lane, t, guess_row, lengths, runaway_geo):
    # Put frame t in the lane, from its guess; False when an input is not finite.
    finite = True
    lmax = 0.0
    for i in range(6):
        g, li = guess_row[i], lengths[t, i]
        S[(_X0 + i) * nl + lane] = g
        S[(_X + i) * nl + lane] = g
        S[(_L + i) * nl + lane] = li
        finite = finite and math.isfinite(li) and math.isfinite(g)
        lmax = max(lmax, abs(li))
    S[_FRAME * nl + lane] = t
    S[_PREV * nl + lane] = np.inf
    S[_ITER * nl + lane] = 0.0
    S[_COND * nl + lane] = np.nan
    S[_FLOOR * nl + lane] = ROUNDOFF_ULPS * EPS * lmax
    S[_RUNAWAY * nl + lane] = runaway_bound(runaway_geo, lmax)
    return finite


@njit(cache=True, error_model="numpy", inline="always")
def _queue(S, nl, lane, slot):
    # A converged lane's pose, lengths, Jacobian and LU into a finishing slot (the
    # condition number needs no pivots: lanes_lu.condition).
    for i in range(6):
        S[(_QX + i) * nl + slot] = S[(_X + i) * nl + lane]
        S[(_QL + i) * nl + slot] = S[(_L + i) * nl + lane]
    for i in range(36):
        S[(_QJ + i) * nl + slot] = S[(_J + i) * nl + lane]
        S[(_QLU + i) * nl + slot] = S[(_LU + i) * nl + lane]
    S[_QCOND * nl + slot] = S[_COND * nl + lane]
    S[_QFRAME * nl + slot] = S[_FRAME * nl + lane]
    S[_QITER * nl + slot] = S[_ITER * nl + lane]


@njit(cache=True, error_model="numpy", nogil=True)
def solve_lanes(c0, c1, lengths, guess, skull, mandible, settings, weights, sizes, scalers,  # noqa: C901 (one loop: fill the lanes, iterate, empty them)
                use_net, pose, iterations, residual, code, fellback, cond):  # fmt: skip
    """Chunks c0 .. c1 - 1 (of CHUNK frames) of a batch, 16 frames side by side.

    The arguments and outputs of ``kernels.solve_chunks`` (no recorded iterates).
    The network guesses a chunk at a time; each lane takes the next frame when its
    frame has converged or left. A frame that leaves gets status RUNNING and its
    starting guess in its pose row, for ``solve_batch`` to hand to the scalar kernel.
    Returns the number of frames that left.
    """
    order, tol, stop, max_iter, fallback, radius = unpack_settings(settings)
    T = lengths.shape[0]
    nl = LANES  # a compile-time constant: see the module's docstring
    S = np.zeros(ROWS * nl)
    _fill_geometry(S, skull, mandible)
    guesses = np.empty((CHUNK, 6))
    nbuf = np.empty((2 * max(6, sizes.max()) + 1, CHUNK))
    nk = np.empty(CHUNK, dtype=np.int64)
    runaway_geo = _maxabs2(skull) + _maxabs2(mandible)  # as in _solve_frame
    t_next, t_end = c0 * CHUNK, min(T, c1 * CHUNK)
    chunk_at = -1  # the first frame of the chunk whose guesses are in `guesses`
    # np.int64, not the literal 0: a Literal[int] would compile _finish_queue twice.
    used = np.int64(0)  # slots taken in the finishing queue
    busy = 0
    handed = 0
    while True:
        for lane in range(nl):  # fill the free lanes with the next frames
            while S[_BUSY * nl + lane] == 0.0 and t_next < t_end:
                t = t_next
                t_next += 1
                if use_net and (chunk_at < 0 or t >= chunk_at + CHUNK):
                    chunk_at = t
                    net_chunk(lengths, t, min(CHUNK, T - t), weights, sizes, scalers, nbuf, nk,
                              guesses)  # fmt: skip
                row = guesses[t - chunk_at] if use_net else guess[t if guess.shape[0] > 1 else 0]
                if _start_lane(S, nl, lane, t, row, lengths, runaway_geo):
                    S[_BUSY * nl + lane] = 1.0
                    busy += 1
                else:
                    _invalid(t, pose, iterations, residual, code, fellback, cond)
        if busy == 0:
            break
        iterate(S, order, tol, stop, max_iter, fallback, radius)
        for lane in range(nl):
            v = S[_VERDICT * nl + lane]
            if S[_BUSY * nl + lane] == 0.0 or v == _GO:
                continue
            S[_BUSY * nl + lane] = 0.0
            busy -= 1
            if v == _SCALAR:
                handed += 1
                _leave(S, nl, lane, int(S[_FRAME * nl + lane]), pose, code)
                continue
            _queue(S, nl, lane, used)  # converged: condition number and final residual later
            used += 1
            if used == nl:
                _finish_queue(S, used, pose, iterations, residual, code, fellback, cond)
                used = 0
    if used > 0:
        _finish_queue(S, used, pose, iterations, residual, code, fellback, cond)
    return handed


GROUPS["batch"] = [solve_lanes]  # the first-run line's group


def solve_batch(lengths, guess, skull, mandible, settings, weights, sizes, scalers, use_net,
                pose, iterations, residual, code, fellback, cond, *, threads=1,
                before_scalar=None):  # fmt: skip
    """``kernels.solve_batch`` (without recorded iterates) on the lane kernel.

    One thread runs on the calling thread; more run ``solve_lanes`` (nogil) side by
    side. The frames that left the lanes are then solved by the scalar kernel from
    their starting guesses; ``before_scalar()``, when given, is called first (the
    scalar kernel may still have to be compiled: it is a separate first-run compile,
    which batches that never need it never pay). Returns the number of those frames.
    """
    args = (lengths, guess, skull, mandible, settings, weights, sizes, scalers, use_net,
            pose, iterations, residual, code, fellback, cond)  # fmt: skip
    n = (lengths.shape[0] + CHUNK - 1) // CHUNK
    if threads <= 1:
        handed = solve_lanes(0, n, *args)
    else:
        handed = sum(run_chunks(solve_lanes, n, args, threads=threads))
    if handed:
        if before_scalar is not None:
            before_scalar()
        left = np.flatnonzero(code == RUNNING)
        outputs = (pose, iterations, residual, code, fellback, cond)
        sub = tuple(np.empty((len(left), *a.shape[1:]), dtype=a.dtype) for a in outputs)
        scalar_args = (np.ascontiguousarray(lengths[left]), np.ascontiguousarray(pose[left]),
                       skull, mandible, settings, *no_net(), False, *sub,
                       np.empty((1, 1, 6)))  # fmt: skip
        if threads > 1 and len(left) >= PARALLEL_MIN_FRAMES:
            solve_batch_scalar(*scalar_args, threads=threads)
        else:
            solve_batch_serial(*scalar_args)
        for out, part in zip(outputs, sub, strict=True):
            out[left] = part
    return handed
