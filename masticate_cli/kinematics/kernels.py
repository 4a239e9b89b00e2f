"""Compiled per-frame kernels of forward kinematics (numba): the one FK iteration.

Everything ``fk.solve_fk`` and ``FKSolver`` do per frame happens here, in one
compiled function per frame (``_solve_frame``):

- the residual F(X) of Eq. 7 and its pose Jacobian (Eq. 8), with the rotation
  of Eq. 2, R = Rz(gamma) Ry(beta) Rx(alpha), exactly as ``legs.py`` and
  ``rotation.py`` write them (those numpy functions stay the readable reference,
  and the tests compare the two);
- a 6x6 LU factorisation with partial pivoting, written out, its solve, and the
  1-norm condition number from the factors (six solves);
- the order-k iteration: k-1 substeps reusing one factorisation (Eq. 5 for
  k = 2, Eq. 13-14 for k = 3), every stop rule, the undo-and-Levenberg-Marquardt
  fallback and the per-frame status codes;
- the residual in double-double arithmetic (TwoSum, Dekker's TwoProduct and a
  double-double sine and cosine) for the final iterations at tolerances below
  ``PRECISE_TOL``: the iterate stays in double, but the step is no longer
  drowned by the round-off of the residual, so 1e-15 is reached;
- the initial-guess network's forward pass (the MLP of ``network.py``), from
  flat weight arrays so any hidden layout works (``net_arrays``).

This module is longer than the package's 600-line limit by design: it is one
compiled FK iteration whose helpers numba inlines into ``_solve_frame`` (an
array passed to a helper costs a reference count per call), so they are read
and checked together.

Batches at tolerances of ``PRECISE_TOL`` and above run on ``lanes.py`` (16 frames
side by side), which hands the frames that need the fallback or the limits here;
this kernel runs every frame of the rest (recorded iterates, lower tolerances), in
parallel over chunks of frames. The warm start (``run_sequential``, ``step_frame``)
is sequential by nature: each frame starts from the ones before it. It runs on the lean
solve of ``lean.py`` (the same iteration on local numbers), which leaves the frames
that need the fallback or the limits to this kernel in the same way. Status codes
are indices into ``fk.STATUSES``.
"""

# numba cache stamp (tools/cache_stamps.py): 9e36392e234d8d64

from __future__ import annotations

import math
import threading

import numpy as np
from numba import njit

from .lean import POSE as LEAN_POSE
from .lean import lean_frame
from .select import fma, fms, fnma
from .trig import _rotation, _sincos  # noqa: F401 (_sincos: here for its tests)

# Fused multiply-adds where the scalar kernel and the network multiply and add (one
# rounding instead of two), wherever LLVM finds them. Never in the double-double
# functions, whose error-free transformations need every product rounded on its own:
# they are compiled apart. The residual, the Jacobian, the LU, its solves and the
# condition number write theirs out (select.fma, fms, fnma), as the lane kernel and
# the lean solve do, which are compiled without contraction: the three then compute
# the same numbers, bit for bit (select.py says why).
CONTRACT = {"contract"}

# Status codes: the order of fk.STATUSES (fk checks it).
RUNNING = -1
CONVERGED, MAX_ITERATIONS, DIVERGED, SINGULAR, STAGNATED, NO_SOLUTION, INVALID_INPUT = range(7)
STOP_STEP, STOP_SCALED, STOP_RESIDUAL = 0, 1, 2
STOP_CODES = {"step": STOP_STEP, "scaled": STOP_SCALED, "residual": STOP_RESIDUAL}

COND_MAX = 1e12
# Below this many ulps of the pose (or of the lengths) a step or a residual is round-off.
ROUNDOFF_ULPS = 1e3
MU_START, MU_MIN, MU_MAX = 1e-3, 1e-12, 1e12
# Tolerances below this get the double-double residual in the final iterations, which
# start once the step (or residual) is below PRECISE_FROM.
PRECISE_TOL = 1e-12
PRECISE_FROM = 1e-7
# Levenberg-Marquardt that lowers ||F|| by less than this fraction in each of STALL_ITERS
# iterations in a row, on a residual above round-off, has reached a local minimum
# of ||F|| that is not a solution: no pose gives these lengths.
STALL_DECREASE = 1e-2
STALL_ITERS = 3
EPS = 2.220446049250313e-16
# Pivot ratios above this get the exact condition number in the iteration (see
# _pivot_ratio): far enough below COND_MAX that no singular Jacobian slips through.
PIVOT_SCREEN = 1e-4 * COND_MAX
# Frames per parallel chunk (each chunk allocates its scratch once).
CHUNK = 256
# Shorter batches run on the calling thread: waking the pool costs more than it saves
# (milliseconds on a loaded machine).
PARALLEL_MIN_FRAMES = 4096
# Scratch sizes: vectors (rows of 6) and 6x6 matrices per frame.
N_VECS, N_MATS = 12, 4

_HIGH, _DAMPED = 0, 1


# ---------------------------------------------------------------- kinematics


@njit(cache=True, error_model="numpy", inline="always")
def residual_frame(x, L, skull, mandible, F):
    """F(X) of Eq. 7 for one frame into F (6,): |P + R b_i - a_i| - L_i, metres."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, _, _, _, _ = _rotation(x[3], x[4], x[5])
    for i in range(6):
        b0, b1, b2 = mandible[i, 0], mandible[i, 1], mandible[i, 2]
        s0 = x[0] + fma(r02, b2, fma(r00, b0, r01 * b1)) - skull[i, 0]
        s1 = x[1] + fma(r12, b2, fma(r10, b0, r11 * b1)) - skull[i, 1]
        s2 = x[2] + fma(r22, b2, fma(r20, b0, r21 * b1)) - skull[i, 2]
        F[i] = math.sqrt(fma(s2, s2, fma(s0, s0, s1 * s1))) - L[i]


@njit(cache=True, error_model="numpy", inline="always")
def residual_jacobian_frame(x, L, skull, mandible, F, J):
    """F(X) (Eq. 7) into F (6,) and dF/dX (Eq. 8) into J (6, 6), one frame.

    Row i: u_i = s_i / S_i, then (R b_i x u_i) times the angle-rate map E of
    ``rotation.angle_rate_matrix`` (columns gamma, beta, alpha).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22, cg, sg, cb, sb = _rotation(x[3], x[4], x[5])
    for i in range(6):
        b0, b1, b2 = mandible[i, 0], mandible[i, 1], mandible[i, 2]
        q0 = fma(r02, b2, fma(r00, b0, r01 * b1))
        q1 = fma(r12, b2, fma(r10, b0, r11 * b1))
        q2 = fma(r22, b2, fma(r20, b0, r21 * b1))
        s0 = x[0] + q0 - skull[i, 0]
        s1 = x[1] + q1 - skull[i, 1]
        s2 = x[2] + q2 - skull[i, 2]
        S = math.sqrt(fma(s2, s2, fma(s0, s0, s1 * s1)))
        F[i] = S - L[i]
        u0, u1, u2 = s0 / S, s1 / S, s2 / S
        w0 = fms(q1, u2, q2 * u1)
        w1 = fms(q2, u0, q0 * u2)
        w2 = fms(q0, u1, q1 * u0)
        J[i, 0], J[i, 1], J[i, 2] = u0, u1, u2
        J[i, 3] = w2
        J[i, 4] = fms(cg, w1, sg * w0)
        J[i, 5] = fnma(sb, w2, fma(cg * cb, w0, sg * cb * w1))


# ---------------------------------------------------------------- double-double

_SPLIT = 134217729.0  # 2^27 + 1, Dekker's splitter


@njit(cache=True, error_model="numpy")
def _two_sum(a, b):
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


@njit(cache=True, error_model="numpy")
def _two_prod(a, b):
    # Dekker's TwoProduct: a*b = p + e exactly.
    p = a * b
    t = _SPLIT * a
    ah = t - (t - a)
    al = a - ah
    t = _SPLIT * b
    bh = t - (t - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


@njit(cache=True, error_model="numpy")
def _dd_add(ah, al, bh, bl):
    s, e = _two_sum(ah, bh)
    e += al + bl
    return _two_sum(s, e)


@njit(cache=True, error_model="numpy")
def _dd_mul(ah, al, bh, bl):
    p, e = _two_prod(ah, bh)
    e += ah * bl + al * bh
    return _two_sum(p, e)


def _dd_constant(num: int, den: int):
    from fractions import Fraction

    exact = Fraction(num, den)
    hi = float(exact)
    return hi, float(exact - Fraction(hi))


def _taylor(first: int) -> np.ndarray:
    # (-1)^k / (first + 2k)! as double-double pairs, k = 0..9.
    out = np.empty((10, 2))
    for k in range(10):
        out[k] = _dd_constant((-1) ** k, math.factorial(first + 2 * k))
    return out


_SIN_TAYLOR = _taylor(1)
_COS_TAYLOR = _taylor(0)


@njit(cache=True, error_model="numpy")
def _dd_sincos(theta):
    """Return sin and cos of a double angle as double-double pairs (about 1e-30 absolute).

    Halve the angle until below 0.07 rad, sum ten Taylor terms, double back.
    """
    t = theta
    m = 0
    while abs(t) > 0.07 and m < 60:
        t *= 0.5
        m += 1
    t2h, t2l = _two_prod(t, t)
    sh, sl = _SIN_TAYLOR[9, 0], _SIN_TAYLOR[9, 1]
    ch, cl = _COS_TAYLOR[9, 0], _COS_TAYLOR[9, 1]
    for k in range(8, -1, -1):
        sh, sl = _dd_mul(sh, sl, t2h, t2l)
        sh, sl = _dd_add(sh, sl, _SIN_TAYLOR[k, 0], _SIN_TAYLOR[k, 1])
        ch, cl = _dd_mul(ch, cl, t2h, t2l)
        ch, cl = _dd_add(ch, cl, _COS_TAYLOR[k, 0], _COS_TAYLOR[k, 1])
    sh, sl = _dd_mul(sh, sl, t, 0.0)
    for _ in range(m):
        # sin 2t = 2 sin t cos t; cos 2t = 1 - 2 sin^2 t (accurate for small t).
        ph, pl = _dd_mul(sh, sl, ch, cl)
        qh, ql = _dd_mul(sh, sl, sh, sl)
        sh, sl = 2.0 * ph, 2.0 * pl
        ch, cl = _dd_add(1.0, 0.0, -2.0 * qh, -2.0 * ql)
    return sh, sl, ch, cl


@njit(cache=True, error_model="numpy")
def _dd_mul3(a, b, c):
    h, lo = _dd_mul(a[0], a[1], b[0], b[1])
    return _dd_mul(h, lo, c[0], c[1])


@njit(cache=True, error_model="numpy")
def _dd_sincos_sum(hi, lo):
    # sin, cos of hi + lo, |lo| below an ulp of hi: first order in lo is exact enough.
    sh, sl, ch, cl = _dd_sincos(hi)
    if lo != 0.0:
        ph, pl = _dd_mul(ch, cl, lo, 0.0)
        qh, ql = _dd_mul(sh, sl, -lo, 0.0)
        sh, sl = _dd_add(sh, sl, ph, pl)
        ch, cl = _dd_add(ch, cl, qh, ql)
    return sh, sl, ch, cl


@njit(cache=True, error_model="numpy")
def residual_frame_dd(x, lo, L, skull, mandible, F):
    """F(X) of Eq. 7 in double-double arithmetic at X = x + lo, rounded to double.

    F_i = (|s_i|^2 - L_i^2) / (|s_i| + L_i), with s_i and |s_i|^2 - L_i^2 carried
    as double-double, so the cancellation of |s_i| - L_i costs no digits. ``lo``
    (below an ulp of x) lets a substep be evaluated at a point that is not a double.
    """
    sg_h, sg_l, cg_h, cg_l = _dd_sincos_sum(x[3], lo[3])
    sb_h, sb_l, cb_h, cb_l = _dd_sincos_sum(x[4], lo[4])
    sa_h, sa_l, ca_h, ca_l = _dd_sincos_sum(x[5], lo[5])
    cg, sg = (cg_h, cg_l), (sg_h, sg_l)
    cb, sb = (cb_h, cb_l), (sb_h, sb_l)
    ca, sa = (ca_h, ca_l), (sa_h, sa_l)
    # R entries of Eq. 2 (as in rotation.euler_to_matrix), double-double.
    r00 = _dd_mul(cg[0], cg[1], cb[0], cb[1])
    p = _dd_mul3(cg, sb, sa)
    q = _dd_mul(sg[0], sg[1], ca[0], ca[1])
    r01 = _dd_add(p[0], p[1], -q[0], -q[1])
    p = _dd_mul3(cg, sb, ca)
    q = _dd_mul(sg[0], sg[1], sa[0], sa[1])
    r02 = _dd_add(p[0], p[1], q[0], q[1])
    r10 = _dd_mul(sg[0], sg[1], cb[0], cb[1])
    p = _dd_mul3(sg, sb, sa)
    q = _dd_mul(cg[0], cg[1], ca[0], ca[1])
    r11 = _dd_add(p[0], p[1], q[0], q[1])
    p = _dd_mul3(sg, sb, ca)
    q = _dd_mul(cg[0], cg[1], sa[0], sa[1])
    r12 = _dd_add(p[0], p[1], -q[0], -q[1])
    r20 = (-sb[0], -sb[1])
    r21 = _dd_mul(cb[0], cb[1], sa[0], sa[1])
    r22 = _dd_mul(cb[0], cb[1], ca[0], ca[1])
    rows = ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22))
    for i in range(6):
        ssh, ssl = 0.0, 0.0
        for k in range(3):
            r = rows[k]
            h, e = _dd_add(x[k], lo[k], -skull[i, k], 0.0)
            for j in range(3):
                ph, pl = _dd_mul(r[j][0], r[j][1], mandible[i, j], 0.0)
                h, e = _dd_add(h, e, ph, pl)
            qh, ql = _dd_mul(h, e, h, e)
            ssh, ssl = _dd_add(ssh, ssl, qh, ql)
        lh, ll = _two_prod(L[i], L[i])
        dh, dl = _dd_add(ssh, ssl, -lh, -ll)
        F[i] = (dh + dl) / (math.sqrt(ssh) + L[i])


# ---------------------------------------------------------------- linear algebra


@njit(cache=True, error_model="numpy", inline="always")
def lu_factor(A, piv):
    """LU with partial pivoting of a 6x6, in place (L unit lower, U upper).

    piv[k] is the row swapped with row k at step k. The diagonal holds 1 / u_kk,
    so the solves multiply instead of divide. Returns False on a zero or
    non-finite pivot (exactly singular).
    """
    for k in range(6):
        p = k
        m = abs(A[k, k])
        for i in range(k + 1, 6):
            a = abs(A[i, k])
            if a > m:
                m, p = a, i
        piv[k] = p
        if not (m > 0.0) or not math.isfinite(m):
            return False
        if p != k:
            for j in range(6):
                A[k, j], A[p, j] = A[p, j], A[k, j]
        inv = 1.0 / A[k, k]
        for i in range(k + 1, 6):
            f = A[i, k] * inv
            A[i, k] = f
            for j in range(k + 1, 6):
                A[i, j] = fnma(f, A[k, j], A[i, j])
        A[k, k] = inv
    return True


@njit(cache=True, error_model="numpy", inline="always")
def lu_solve(A, piv, b):
    """Solve (LU) x = b in place (b (6,)), with the factors of ``lu_factor``."""
    for k in range(6):
        p = piv[k]
        if p != k:
            b[k], b[p] = b[p], b[k]
    for i in range(6):
        acc = b[i]
        for j in range(i):
            acc = fnma(b[j], A[i, j], acc)
        b[i] = acc
    for i in range(5, -1, -1):
        acc = b[i]
        for j in range(i + 1, 6):
            acc = fnma(b[j], A[i, j], acc)
        b[i] = acc * A[i, i]


@njit(cache=True, error_model="numpy", inline="always")
def _pivot_ratio(LU):
    # max |u_ii| / min |u_ii| (the diagonal holds 1 / u_ii: the same ratio): for a 6x6
    # with partial pivoting the 1-norm condition number exceeds it by at most a modest
    # factor (about n 2^(n-1) = 192).
    lo, hi = np.inf, 0.0
    for i in range(6):
        a = abs(LU[i, i])
        lo, hi = min(lo, a), max(hi, a)
    return hi / lo


@njit(cache=True, error_model="numpy", inline="always")
def _norm1(A):
    # max column sum of |A| (6, 6), each column summed from row 0 down.
    n = 0.0
    for j in range(6):
        c = 0.0
        for i in range(6):
            c += abs(A[i, j])
        n = max(n, c)
    return n


@njit(cache=True, error_model="numpy", fastmath=CONTRACT)
def cond1(J, LU, piv, col):
    """1-norm condition number ||J||_1 ||J^-1||_1, the inverse's norm from six solves.

    LU and piv from ``lu_factor``; col (6,) is scratch. The lanes and the lean solve
    take the same number another way (``lanes_lu.condition``: the unit vectors solved
    without the row swaps, the products with their zeros left out), bit for bit
    (tests/core/test_kernels.py).
    """
    nI = 0.0
    for j in range(6):
        for i in range(6):
            col[i] = 0.0
        col[j] = 1.0
        lu_solve(LU, piv, col)
        c = 0.0
        for i in range(6):
            c += abs(col[i])
        nI = max(nI, c)
    out = _norm1(J) * nI
    return out if math.isfinite(out) else np.inf


# ---------------------------------------------------------------- small helpers


@njit(cache=True, error_model="numpy", inline="always")
def _maxabs(v):
    m = 0.0
    for i in range(v.shape[0]):
        a = abs(v[i])
        if a != a:
            return np.nan
        if a > m:
            m = a
    return m


@njit(cache=True, error_model="numpy")
def _maxabs2(a):
    m = 0.0
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            m = max(m, abs(a[i, j]))
    return m


@njit(cache=True, error_model="numpy")
def _norm2(v):
    # Scaled, so lengths of 1e300 m do not overflow.
    m = _maxabs(v)
    if not (m > 0.0) or not math.isfinite(m):
        return m
    s = 0.0
    for i in range(v.shape[0]):
        r = v[i] / m
        s += r * r
    return m * math.sqrt(s)


@njit(cache=True, error_model="numpy", inline="always")
def _step_norm(step, stop, radius):
    if stop == STOP_SCALED:
        a = max(abs(step[0]), abs(step[1]), abs(step[2]))
        b = radius * max(abs(step[3]), abs(step[4]), abs(step[5]))
        return max(a, b)
    return _maxabs(step)


@njit(cache=True, error_model="numpy", inline="always")
def _residual(x, lo, L, skull, mandible, F, precise):
    # F at x (+ lo when precise): double-double in the final iterations.
    if precise:
        residual_frame_dd(x, lo, L, skull, mandible, F)
    else:
        residual_frame(x, L, skull, mandible, F)


@njit(cache=True, error_model="numpy", inline="always")
def runaway_bound(geometry_max, Lmax):
    """Return the position (m) beyond which an iterate has diverged: 10 (max |a|, |b| + max L)."""
    return 10.0 * (geometry_max + Lmax)


@njit(cache=True, error_model="numpy")
def _wrap(a):
    # Only outside [-pi, pi]: adding pi to a small angle would cost it its last digits.
    if -math.pi <= a <= math.pi:
        return a
    return (a + math.pi) % (2 * math.pi) - math.pi


# ---------------------------------------------------------------- network


def net_arrays(net) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flatten a ``network.MLP`` into the kernels' arrays: (weights, sizes, scalers).

    weights : flat float64, per layer W (n_in, n_out) row-major then b (n_out,)
    sizes : int64 [6, h1, ..., 6]
    scalers : (4, 6) float64 -- x_mean, x_scale, y_mean, y_scale (SI)
    """
    weights = np.concatenate(
        [p for W, b in zip(net.W, net.b, strict=True) for p in (np.ravel(W), np.ravel(b))]
    ).astype(np.float64)
    sizes = np.array([6, *(w.shape[1] for w in net.W)], dtype=np.int64)
    scalers = np.ascontiguousarray(
        np.stack([net.x_mean, net.x_scale, net.y_mean, net.y_scale]), dtype=np.float64
    )
    return weights, sizes, scalers


def no_net() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return placeholder network arrays (same types) for calls without a network."""
    return np.zeros(1), np.array([6, 6], dtype=np.int64), np.ones((4, 6))


# exp(r) on |r| <= ln2 / 2: Taylor to degree 13, truncation below 1e-17 relative.
_EXP_TAYLOR = tuple(1.0 / math.factorial(k) for k in range(14))
_LOG2E = 1.4426950408889634
_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10  # fdlibm's split
_ROUND_MAGIC = 6755399441055744.0  # 1.5 * 2^52


def net_scratch(sizes: np.ndarray, frames: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Scratch of ``net_chunk`` for up to ``frames`` frames (default CHUNK)."""
    m = frames or CHUNK
    return np.empty((2 * max(6, int(sizes.max())) + 1, m)), np.empty(m, dtype=np.int64)


@njit(cache=True, error_model="numpy", inline="always")
def _sigmoid_rows(Z, n, m, P, K):
    """Z[:n, :m] <- 1 / (1 + exp(-Z)), in place.

    exp is written out (range reduction to r = x - k ln2, a polynomial, and 2^k
    built in the exponent bits) because numba's math.exp is a scalar libm call
    that no loop vectorises: measured 0.41 us of the network's 0.66 us per frame.
    Relative error within 2 ulps of ``np.exp``; NaN stays NaN.
    """
    S = K.view(np.float64)
    c0, c1, c2, c3, c4, c5, c6 = _EXP_TAYLOR[:7]
    c7, c8, c9, c10, c11, c12, c13 = _EXP_TAYLOR[7:]
    for j in range(n):
        for t in range(m):
            x = -Z[j, t]
            if x > 709.0:
                x = 709.0
            if x < -708.0:
                x = -708.0  # exp underflows to ~3e-308: the sigmoid is 1 either way
            k = np.floor(x * _LOG2E + 0.5)  # a double: math.floor's int64 kept the loop scalar
            r = (x - k * _LN2_HI) - k * _LN2_LO
            p = c13
            p = p * r + c12
            p = p * r + c11
            p = p * r + c10
            p = p * r + c9
            p = p * r + c8
            p = p * r + c7
            p = p * r + c6
            p = p * r + c5
            p = p * r + c4
            p = p * r + c3
            p = p * r + c2
            p = p * r + c1
            P[t] = p * r + c0
            # k + 1.5 * 2^52 holds the whole number k in its low bits: AVX2 has no
            # vector conversion of doubles to int64 (np.int64(k) kept this loop scalar:
            # 220 of the network's 330 ns per frame), but it adds and shifts int64s.
            S[t] = k + _ROUND_MAGIC
        for t in range(m):
            K[t] = (K[t] + 1023) << 52  # 2^k: NaN gives garbage bits, but P is NaN
        for t in range(m):
            Z[j, t] = 1.0 / (1.0 + P[t] * S[t])


@njit(cache=True, error_model="numpy", inline="always")
def _dense(A, B, weights, off, n_in, n_out, m):
    # B[:n_out, :m] = W' A + b for the layer whose W (n_in, n_out) starts at weights[off].
    bias = off + n_in * n_out
    for j in range(n_out):
        bj = weights[bias + j]
        for t in range(m):
            B[j, t] = bj
    # Four inputs per pass over B: B <- B + a_i w_i, one multiply-add each and in the
    # order of i, as one input per pass would round them, with a quarter of the loads
    # and stores of B (which bound the loop: measured 480 -> 300 ns per frame).
    i = 0
    while i + 4 <= n_in:
        for j in range(n_out):
            w0 = weights[off + i * n_out + j]
            w1 = weights[off + (i + 1) * n_out + j]
            w2 = weights[off + (i + 2) * n_out + j]
            w3 = weights[off + (i + 3) * n_out + j]
            for t in range(m):
                acc = B[j, t] + A[i, t] * w0
                acc = acc + A[i + 1, t] * w1
                acc = acc + A[i + 2, t] * w2
                B[j, t] = acc + A[i + 3, t] * w3
        i += 4
    for r in range(i, n_in):
        for j in range(n_out):
            w = weights[off + r * n_out + j]
            for t in range(m):
                B[j, t] += A[r, t] * w


@njit(cache=True, error_model="numpy", fastmath=CONTRACT)
def net_chunk(lengths, t0, m, weights, sizes, scalers, nbuf, nk, out):
    """Run the MLP of network.py on frames t0 .. t0 + m - 1 of lengths (T, 6) metres.

    Standardise, sigmoid layers, linear output, unscale: out[:m] (m, 6) in m/rad.
    The frames run side by side (activations stored unit by unit, frame-major),
    so every layer is a loop over frames that vectorises (bias first, then the
    inputs in order). nbuf, nk: ``net_scratch``.
    """
    width = (nbuf.shape[0] - 1) // 2
    A, B, P = nbuf[:width], nbuf[width : 2 * width], nbuf[2 * width]
    for i in range(6):
        mu, scale = scalers[0, i], scalers[1, i]
        for t in range(m):
            A[i, t] = (lengths[t0 + t, i] - mu) / scale
    off = 0
    n_layers = sizes.shape[0] - 1
    for layer in range(n_layers):
        n_in, n_out = sizes[layer], sizes[layer + 1]
        _dense(A, B, weights, off, n_in, n_out, m)
        if layer < n_layers - 1:
            _sigmoid_rows(B, n_out, m, P, nk)
        A, B = B, A
        off += (n_in + 1) * n_out
    for i in range(6):
        mean, scale = scalers[2, i], scalers[3, i]
        for t in range(m):
            out[t, i] = A[i, t] * scale + mean


def net_predict(lengths, weights, sizes, scalers, out, *, frames: int = CHUNK) -> None:
    """Run the network on every frame: lengths (T, 6) metres -> out (T, 6) m/rad.

    ``net_chunk`` on runs of ``frames`` frames (a chunk of the batch by default),
    called from Python: the batch kernels' own compiled network, so nothing more
    compiles (a parallel kernel of its own took 4 s to compile, inside the time
    ``mastic fk`` printed on a first run). At about 0.2 us per frame, one thread is
    enough. lengths and out: C-contiguous float64.
    """
    T = lengths.shape[0]
    nbuf, nk = net_scratch(sizes, max(1, min(frames, T)))
    for t0 in range(0, T, nbuf.shape[1]):
        m = min(nbuf.shape[1], T - t0)
        net_chunk(lengths, t0, m, weights, sizes, scalers, nbuf, nk, out[t0:])


# ---------------------------------------------------------------- the iteration


@njit(cache=True, error_model="numpy", inline="always")
def _normal_equations(J, F, JtJ, g):
    # J'J and J'F.
    for i in range(6):
        acc = 0.0
        for k in range(6):
            acc += J[k, i] * F[k]
        g[i] = acc
        for j in range(6):
            acc = 0.0
            for k in range(6):
                acc += J[k, i] * J[k, j]
            JtJ[i, j] = acc


@njit(cache=True, error_model="numpy", inline="always")
def _damped_system(JtJ, g, mu, A, dx):
    # A = J'J + mu diag(J'J), dx = -J'F: the right-hand side for the LM solve.
    for i in range(6):
        for j in range(6):
            A[i, j] = JtJ[i, j]
        A[i, i] += mu * JtJ[i, i]
        dx[i] = -g[i]


@njit(cache=True, error_model="numpy", fastmath=CONTRACT)
def _lm_step(x, F, J, step, L, skull, mandible, res_floor, mu, vecs, mats, piv):
    """One Levenberg-Marquardt step: (J'J + mu diag(J'J)) dx = -J'F.

    mu rises (x4) until ||F|| decreases and falls (/3) after a success, so the step
    turns from Gauss-Newton towards scaled gradient descent near singular or
    unreachable configurations. A residual at round-off keeps the Newton step in
    ``step``, for the stop rule to judge. Returns (accepted, mu, ||F(x + step)||).
    """
    if _maxabs(F) <= res_floor:
        return True, mu, -1.0
    JtJ, A = mats[2], mats[3]
    g, dx, xt, Ft = vecs[6], vecs[7], vecs[8], vecs[9]
    phi0 = _norm2(F)
    _normal_equations(J, F, JtJ, g)
    while mu <= MU_MAX:
        _damped_system(JtJ, g, mu, A, dx)
        if lu_factor(A, piv):
            lu_solve(A, piv, dx)
            for i in range(6):
                xt[i] = x[i] + dx[i]
            residual_frame(xt, L, skull, mandible, Ft)
            phi = _norm2(Ft)
            if phi < phi0:
                for i in range(6):
                    step[i] = dx[i]
                return True, max(mu / 3.0, MU_MIN), phi
        mu *= 4.0
    return False, mu, phi0


# One function on purpose (hence noqa C901): numba's inlined helpers add a reference
# count for every array they take, on every iteration. Split into linearise / step /
# verdict helpers, the batch cost 2.6 us per frame against 1.7 us as one function
# (same results, bit for bit), and 3.3 us as called (not inlined) helpers.
@njit(cache=True, error_model="numpy", fastmath=CONTRACT)
def _solve_frame(  # noqa: C901
    L, x, skull, mandible, order, tol, stop, max_iter, fallback, radius, vecs, mats, piv, hist, t
):
    """Solve F(X) = 0 for one frame, starting from x (updated in place).

    Returns (status code, iterations, fell back to LM, 1-norm cond of the last J,
    residual was double-double at the end). ``hist`` (max_iter + 1, T, 6) receives
    the iterates when it has more than one row.
    """
    record = hist.shape[0] > 1
    if record:
        for i in range(6):
            hist[0, t, i] = x[i]
    finite = True
    Lmax = 0.0
    for i in range(6):
        if not (math.isfinite(L[i]) and math.isfinite(x[i])):
            finite = False
        else:
            Lmax = max(Lmax, abs(L[i]))
    if not finite:
        if record:
            for k in range(1, hist.shape[0]):
                for i in range(6):
                    hist[k, t, i] = np.nan
        return INVALID_INPUT, 0, False, np.nan, False
    xp, F, step, y, Fy = vecs[0], vecs[1], vecs[2], vecs[3], vecs[4]
    col, zero, ylo = vecs[5], vecs[10], vecs[11]
    J, LU = mats[0], mats[1]
    for i in range(6):
        zero[i] = 0.0
    runaway = runaway_bound(_maxabs2(skull) + _maxabs2(mandible), Lmax)
    res_floor = ROUNDOFF_ULPS * EPS * Lmax
    allow_precise = tol < PRECISE_TOL
    precise = False
    code = RUNNING
    iterations = 0
    mode = _HIGH
    mu = MU_START
    cond = np.nan
    prev_res = np.inf
    prev_step = np.inf
    stall = 0
    lu_ok = False
    newton_norm = np.inf
    for i in range(6):
        xp[i] = x[i]
    for _ in range(max_iter):
        if code != RUNNING:
            break
        residual_jacobian_frame(x, L, skull, mandible, F, J)
        lu_ok = False  # LU no longer holds the factors of J
        if precise:
            residual_frame_dd(x, zero, L, skull, mandible, F)
        res = _maxabs(F)
        if fallback and mode == _HIGH and not (res <= prev_res) and res > res_floor:
            # A step that raised the residual (the higher orders have a smaller basin
            # than Newton) is undone; the frame goes on with Levenberg-Marquardt.
            mode = _DAMPED
            for i in range(6):
                x[i] = xp[i]
            residual_jacobian_frame(x, L, skull, mandible, F, J)
            _residual(x, zero, L, skull, mandible, F, precise)
            res = _maxabs(F)
        big = False
        for i in range(3):
            if abs(x[i]) > runaway:
                big = True
        if not math.isfinite(res) or big:
            code = DIVERGED
            break
        if stop == STOP_RESIDUAL and res < tol:
            code = CONVERGED
            break
        for i in range(6):
            for j in range(6):
                LU[i, j] = J[i, j]
        lu_ok = lu_factor(LU, piv)
        if lu_ok:
            # The exact condition number (six solves) only where the pivots say it may
            # be large; the last Jacobian's is computed once at the end, for the output.
            cond = cond1(J, LU, piv, col) if _pivot_ratio(LU) > PIVOT_SCREEN else -1.0
        else:
            cond = np.inf
        if cond > COND_MAX:
            code = SINGULAR
            break
        # Eq. 5 (k = 2), Eq. 13-14 (k = 3), and k-1 frozen-Jacobian substeps in general.
        for i in range(6):
            step[i] = -F[i]
        lu_solve(LU, piv, step)
        if mode == _HIGH and order > 2:
            # The step is the sum of the substeps, not the rounded difference y - x, so
            # the stop rule sees the step the method computes even below one ulp of x.
            for _sub in range(order - 2):
                for i in range(6):
                    y[i], ylo[i] = _two_sum(x[i], step[i])
                _residual(y, ylo, L, skull, mandible, Fy, precise)
                lu_solve(LU, piv, Fy)
                for i in range(6):
                    step[i] -= Fy[i]
        elif mode == _DAMPED:
            newton_norm = _step_norm(step, stop, radius)
            lu_ok = False  # the LM solve reuses piv
            ok, mu, phi = _lm_step(
                x, F, J, step, L, skull, mandible, res_floor, mu, vecs, mats, piv
            )
            if not ok:
                code = NO_SOLUTION
                break
            # A local minimum of ||F|| above round-off is no solution: LM creeps.
            phi0 = _norm2(F)
            if phi >= 0.0 and phi0 > res_floor and phi > (1.0 - STALL_DECREASE) * phi0:
                stall += 1
            else:
                stall = 0
        res_before = prev_res
        for i in range(6):
            xp[i] = x[i]
            x[i] += step[i]
        prev_res = res
        iterations += 1
        if record:
            for i in range(6):
                hist[iterations, t, i] = x[i]
        snorm = _step_norm(step, stop, radius)
        # A damped step below tol is not convergence while the Newton step is not: LM
        # creeping at a non-zero residual (the stall rule below ends it).
        if stop != STOP_RESIDUAL and snorm < tol and (mode == _HIGH or newton_norm < tol):
            code = CONVERGED
            break
        if stall >= STALL_ITERS:
            code = NO_SOLUTION
            break
        roundoff = ROUNDOFF_ULPS * EPS * max(1.0, _maxabs(x))
        # Stagnation: at round-off, and no longer shrinking (the step, or for the
        # residual rule the residual too).
        if snorm <= roundoff:
            if stop == STOP_RESIDUAL:
                stalled = res <= res_floor and res >= 0.5 * res_before
            else:
                stalled = snorm >= 0.5 * prev_step
            if stalled and allow_precise and not precise:
                stalled = False  # first confirm with the double-double residual
            if stalled:
                code = STAGNATED
                break
        prev_step = snorm
        if allow_precise and not precise and (snorm < PRECISE_FROM or res < PRECISE_FROM * 1e-3):
            precise = True
            prev_step = np.inf  # the first precise step is not compared with a noisy one
        for i in range(6):
            if not math.isfinite(x[i]):
                code = DIVERGED
        if code != RUNNING:
            break
    if code == RUNNING:
        code = MAX_ITERATIONS
    if cond < 0.0:
        if not lu_ok:
            for i in range(6):
                for j in range(6):
                    LU[i, j] = J[i, j]
            lu_ok = lu_factor(LU, piv)
        cond = cond1(J, LU, piv, col) if lu_ok else np.inf
    if record:
        for k in range(iterations + 1, hist.shape[0]):
            for i in range(6):
                hist[k, t, i] = x[i]
    return code, iterations, mode == _DAMPED, cond, precise


@njit(cache=True, error_model="numpy", fastmath=CONTRACT)
def _finish(x, L, skull, mandible, code, precise, F, zero, pose_out):
    """Return the final residual (max |F|, m) at x; write the pose, angles wrapped, to pose_out."""
    if code == INVALID_INPUT:
        for i in range(6):
            pose_out[i] = np.nan
        return np.nan
    _residual(x, zero, L, skull, mandible, F, precise)
    for i in range(6):
        pose_out[i] = x[i] if i < 3 else _wrap(x[i])
    return _maxabs(F)


@njit(cache=True, error_model="numpy", inline="always")
def unpack_settings(settings):
    """Return (order, tol, stop, max_iter, fallback, radius) from ``fk.kernel_settings``."""
    order, tol, stop = int(settings[0]), settings[1], int(settings[2])
    return order, tol, stop, int(settings[3]), settings[4] != 0.0, settings[5]


@njit(cache=True, error_model="numpy", nogil=True)
def solve_chunks(c0, c1, lengths, guess, skull, mandible, settings, weights, sizes, scalers,
                 use_net, pose, iterations, residual, code, fellback, cond, hist):  # fmt: skip
    """Chunks c0 .. c1 - 1 of ``solve_batch``, without the GIL (threads run it side by side).

    One function with the chunk loop inside: each compiled caller of _solve_frame
    optimises the whole linked iteration again (1.5 s of a first run per level, measured).
    """
    order, tol, stop, max_iter, fallback, radius = unpack_settings(settings)
    T = lengths.shape[0]
    vecs = np.empty((N_VECS, 6))
    mats = np.empty((N_MATS, 6, 6))
    piv = np.empty(6, dtype=np.int64)
    x = np.empty(6)
    if use_net:
        guesses = np.empty((CHUNK, 6))
        nbuf = np.empty((2 * max(6, sizes.max()) + 1, CHUNK))
        nk = np.empty(CHUNK, dtype=np.int64)
    for c in range(c0, c1):
        # Frames c*CHUNK .. (c+1)*CHUNK - 1, with the one set of scratch buffers.
        t0 = c * CHUNK
        m = min(T, t0 + CHUNK) - t0
        if use_net:
            net_chunk(lengths, t0, m, weights, sizes, scalers, nbuf, nk, guesses)
        for t in range(t0, t0 + m):
            L = lengths[t]
            if use_net:
                for i in range(6):
                    x[i] = guesses[t - t0, i]
            else:
                g = guess[t] if guess.shape[0] > 1 else guess[0]
                for i in range(6):
                    x[i] = g[i]
            k, n, fb, cn, precise = _solve_frame(
                L, x, skull, mandible, order, tol, stop, max_iter, fallback, radius, vecs,
                mats, piv, hist, t,
            )  # fmt: skip
            residual[t] = _finish(x, L, skull, mandible, k, precise, vecs[1], vecs[10], pose[t])
            code[t], iterations[t], fellback[t], cond[t] = k, n, fb, cn


def _chunks(lengths) -> int:
    return (lengths.shape[0] + CHUNK - 1) // CHUNK


def solve_batch(lengths, guess, skull, mandible, settings, weights, sizes, scalers, use_net,
                pose, iterations, residual, code, fellback, cond, hist, *, threads=2):  # fmt: skip
    """Every frame of lengths (T, 6) m, on ``threads`` threads; results into the given outputs.

    guess : (T, 6) or (1, 6) m/rad, used when ``use_net`` is false; else the
        network (weights, sizes, scalers; see ``net_arrays``) gives each guess.
    settings : float64 [order, tol, stop code, max_iter, fallback, radius_m, jump_m]
    outputs : pose (T, 6), iterations (T,) int64, residual (T,) m, code (T,) int8,
        fellback (T,) bool, cond (T,); hist (max_iter + 1, T, 6) or (1, 1, 6).

    Python threads over the one compiled ``solve_chunks`` (nogil), not numba's
    ``parallel=True``: the parallel variant was a second compilation of the whole
    iteration (10.8 s of a first run, measured), for the same speed. Each thread
    takes runs of chunks from a shared queue, so slow frames do not idle the others.
    """
    args = (lengths, guess, skull, mandible, settings, weights, sizes, scalers, use_net,
            pose, iterations, residual, code, fellback, cond, hist)  # fmt: skip
    run_chunks(solve_chunks, _chunks(lengths), args, threads=threads)


def run_chunks(kernel, n, args, *, threads):
    """Run ``kernel(c0, c1, *args)`` over chunks 0 .. n - 1 on ``threads`` threads.

    Returns the kernel's results, one per run of chunks.
    """
    from concurrent.futures import ThreadPoolExecutor

    per_task = max(1, n // (8 * threads))
    with ThreadPoolExecutor(max_workers=threads) as pool:
        tasks = [pool.submit(kernel, c, min(c + per_task, n), *args) for c in range(0, n, per_task)]
        return [task.result() for task in tasks]


def solve_batch_serial(lengths, guess, skull, mandible, settings, weights, sizes, scalers,
                       use_net, pose, iterations, residual, code, fellback, cond,
                       hist):  # fmt: skip
    """``solve_batch`` on the calling thread: short batches, or one thread."""
    solve_chunks(0, _chunks(lengths), lengths, guess, skull, mandible, settings, weights, sizes,
                 scalers, use_net, pose, iterations, residual, code, fellback, cond,
                 hist)  # fmt: skip


# ---------------------------------------------------------------- warm start

# state: [has a warm start, the last converged frame's pose (6) and lengths (6), the
# pose of the converged frame before it (6), the frames up to the last one that
# converged in a row with no jump between them (0, 1 or 2: capped), the lengths of the
# converged frame before the last (6)]
STATE_SIZE = 26
_FRUN = 19  # the run's place in the state

# The warm start's buffers (FKSolver.step, run_sequential) in two flat arrays, F (float64)
# and I (int64), so that a step passes two arguments: the dispatcher's type check costs
# about 0.1 us per argument (measured: 1.5-2 us of a 5 us step with 18). The lean solve
# reads F at these offsets, never through views (each costs two atomic reference counts
# per frame); the scalar kernel gets views of it.
_F_FIXED = {
    "L": 6,
    "first_guess": 6,
    "skull": 18,
    "mandible": 18,
    "settings": 7,
    "state": STATE_SIZE,
    "vecs": N_VECS * 6,
    "mats": N_MATS * 36,
    "x": 6,
    "out": 11,
    "hist": 6,
    "scalers": 24,
    "runaway_geo": 1,
    "with_cond": 1,
}
_F_OFF = {name: sum(list(_F_FIXED.values())[:k]) for k, name in enumerate(_F_FIXED)}
# The offsets as module constants, which numba compiles in.
_FL, _FG, _FS, _FM = _F_OFF["L"], _F_OFF["first_guess"], _F_OFF["skull"], _F_OFF["mandible"]
_FC, _FST, _FV, _FMA = _F_OFF["settings"], _F_OFF["state"], _F_OFF["vecs"], _F_OFF["mats"]
_FX, _FO, _FH, _FSC = _F_OFF["x"], _F_OFF["out"], _F_OFF["hist"], _F_OFF["scalers"]
_FGEO = _F_OFF["runaway_geo"]  # max |a|, |b|: the geometry's part of the runaway bound
_FCN = _F_OFF["with_cond"]  # 1: the lean solve computes the condition number (step: 0)
F_WEIGHTS = sum(_F_FIXED.values())  # then the network's weights, then net_scratch (1 frame)
# I: [weights, layers + 1, scratch rows, use_net, piv (6), nk (1), sizes]
I_SIZES = 11


def step_workspace(first_guess, skull, mandible, settings, weights, sizes, scalers, use_net):
    """Pack the warm start's inputs and buffers into (F float64, I int64).

    settings as ``fk.kernel_settings`` (with the jump); weights, sizes, scalers as
    ``net_arrays``. Returns the two arrays and a dict of named views into F (``L``,
    the lengths of the frame to solve; ``out``, its result: pose (6), iterations,
    residual (m), code, fell back, cond; ``state``, the warm start; ``with_cond``, 1.0,
    which 0.0 turns off: the lean solve then leaves cond NaN (frames on the scalar
    kernel still get one); ...).
    """
    rows = 2 * max(6, int(np.max(sizes))) + 1
    F = np.zeros(F_WEIGHTS + weights.size + rows)
    I = np.zeros(I_SIZES + sizes.size, dtype=np.int64)  # noqa: E741 (F floats, I ints)
    I[0], I[1], I[2], I[3] = weights.size, sizes.size, rows, int(bool(use_net))
    I[I_SIZES:] = sizes
    views = {name: F[_F_OFF[name] : _F_OFF[name] + n] for name, n in _F_FIXED.items()}
    views["first_guess"][:] = np.ravel(first_guess)
    views["skull"][:] = np.ravel(skull)
    views["mandible"][:] = np.ravel(mandible)
    views["settings"][:] = settings
    views["runaway_geo"][0] = np.abs(skull).max() + np.abs(mandible).max()  # as _maxabs2
    views["with_cond"][0] = 1.0
    views["scalers"][:] = np.ravel(scalers)
    F[F_WEIGHTS : F_WEIGHTS + weights.size] = weights
    return F, I, views


@njit(cache=True, error_model="numpy")
def _net_guess(F, I):  # noqa: E741 (F floats, I ints)
    # The network's guess for the lengths F[L] into F[x] (views: only when the network
    # starts a frame). np.int64, not the literals 0 and 1: a Literal[int] would compile
    # a second net_chunk (and once compiled a second _solve_frame: 20 s, measured).
    nw, nl, rows = I[0], I[1], I[2]
    o_w = F_WEIGHTS
    net_chunk(F[_FL : _FL + 6].reshape((1, 6)), np.int64(0), np.int64(1), F[o_w : o_w + nw],
              I[I_SIZES : I_SIZES + nl], F[_FSC : _FSC + 24].reshape((4, 6)),
              F[o_w + nw : o_w + nw + rows].reshape((rows, 1)), I[10:11],
              F[_FX : _FX + 6].reshape((1, 6)))  # fmt: skip


@njit(cache=True, error_model="numpy")
def _moved(F):
    # Some leg of the frame F[L] moved more than settings[6] metres (NaN: moved) since
    # the last converged frame.
    for i in range(6):
        if not (abs(F[_FL + i] - F[_FST + 7 + i]) <= F[_FC + 6]):
            return True
    return False


@njit(cache=True, error_model="numpy")
def _warm(F, I):  # noqa: E741 (F floats, I ints)
    # The frame F[L] starts from the warm state: there is one, and with a network the
    # legs did not jump (_moved) since it, for the network's guess is then the closer.
    return F[_FST] != 0.0 and not (I[3] != 0 and _moved(F))


@njit(cache=True, error_model="numpy", inline="always")
def _guess(F, I):  # noqa: E741 (F floats, I ints)
    # The first guess for the lengths F[L] into F[x]. From the warm state (_warm): after
    # a run of two converged frames, the pose extrapolated from them (x[t-1] + (x[t-1] -
    # x[t-2]), a constant-velocity predictor: a whole iteration fewer on a smooth track,
    # measured), an angle's change wrapped (a frame that converged a turn away would
    # otherwise add a turn to every guess after it), when it predicts the lengths
    # better than the last pose does: their errors, to first order, are the lengths'
    # second and first differences (max over the legs). Else that last pose: at a hold
    # it is the solution, on jittery lengths the closer start (measured: 3.09 against
    # 3.33 iterations a frame at 0.1 mm of noise). Without a warm state, the network,
    # or without one the first_guess.
    if _warm(F, I):
        extrapolate = F[_FST + _FRUN] >= 2.0
        if extrapolate:
            first = second = 0.0
            for i in range(6):
                d = F[_FL + i] - F[_FST + 7 + i]
                first = max(first, abs(d))
                second = max(second, abs(d - (F[_FST + 7 + i] - F[_FST + 20 + i])))
            extrapolate = second < first
        for i in range(6):
            last = F[_FST + 1 + i]
            change = last - F[_FST + 13 + i]
            F[_FX + i] = last + (change if i < 3 else _wrap(change)) if extrapolate else last
    elif I[3] != 0:
        _net_guess(F, I)
    else:
        for i in range(6):
            F[_FX + i] = F[_FG + i]


@njit(cache=True, error_model="numpy", inline="always")
def _settle(F, I, code):  # noqa: E741 (F floats, I ints)
    # The warm state after a frame solved into F[x] (every frame, NaN lengths too).
    # Converged: its pose starts the next frame, and the run grows to 2 unless the frame
    # before did not converge or the legs jumped (_moved) since it, whatever started it.
    # NaN lengths, or a failure without a network: the last converged pose stays, the
    # run restarts. A failure with a network: the network starts the next frame.
    if code == CONVERGED:
        fresh = F[_FST] == 0.0 or F[_FST + _FRUN] == 0.0 or _moved(F)
        for i in range(6):
            F[_FST + 13 + i], F[_FST + 20 + i] = F[_FST + 1 + i], F[_FST + 7 + i]
            F[_FST + 1 + i], F[_FST + 7 + i] = F[_FX + i], F[_FL + i]
        F[_FST], F[_FST + _FRUN] = 1.0, 1.0 if fresh else 2.0
    else:
        F[_FST + _FRUN] = 0.0
        if code != INVALID_INPUT and I[3] != 0:
            F[_FST] = 0.0


@njit(cache=True, error_model="numpy")
def step_frame_scalar(F, I):  # noqa: E741 (F floats, I ints)
    """One frame of the warm start on the scalar kernel (``_solve_frame``): any frame.

    The lengths in F's ``L``, the result into its ``out`` (``step_workspace``), the warm
    start in its ``state`` (``_guess``, ``_settle``): the pose extrapolated from the
    last two converged frames in a row, or the last one's. With a network, the network
    starts the first frame, the frame after a failure, and a frame whose lengths moved
    more than settings[6] metres on some leg since the last converged one; without,
    ``first_guess`` starts the first frame. NaN lengths give invalid_input and keep
    the last converged pose. Returns the status code.
    """
    order, tol, stop, max_iter, fallback, radius = unpack_settings(F[_FC : _FC + 7])
    _guess(F, I)
    L, x, out = F[_FL : _FL + 6], F[_FX : _FX + 6], F[_FO : _FO + 11]
    skull, mandible = F[_FS : _FS + 18].reshape((6, 3)), F[_FM : _FM + 18].reshape((6, 3))
    vecs = F[_FV : _FV + 6 * N_VECS].reshape((N_VECS, 6))
    k, n, fb, cn, precise = _solve_frame(
        L, x, skull, mandible, order, tol, stop, max_iter, fallback, radius, vecs,
        F[_FMA : _FMA + 36 * N_MATS].reshape((N_MATS, 6, 6)), I[4:10],
        F[_FH : _FH + 6].reshape((1, 1, 6)), np.int64(0),
    )  # fmt: skip
    out[7] = _finish(x, L, skull, mandible, k, precise, vecs[1], vecs[10], out[0:6])
    out[6], out[8], out[9], out[10] = n, k, fb, cn
    _settle(F, I, k)
    return k


@njit(cache=True, error_model="numpy", inline="always")
def _step_lean(F, I):  # noqa: E741 (F floats, I ints)
    # step_frame, inlined into solve_sequential's loop: the call cost 0.1-0.2 us of a
    # 1.4 us frame (measured).
    order, tol, stop, max_iter = int(F[_FC]), F[_FC + 1], int(F[_FC + 2]), int(F[_FC + 3])
    fallback, radius = F[_FC + 4] != 0.0, F[_FC + 5]
    if tol < PRECISE_TOL or max_iter < 1:
        return RUNNING
    _guess(F, I)
    finite = True
    Lmax = 0.0
    for i in range(6):
        finite = finite and math.isfinite(F[_FL + i]) and math.isfinite(F[_FX + i])
        Lmax = max(Lmax, abs(F[_FL + i]))
    if finite:
        runaway = runaway_bound(F[_FGEO], Lmax)
        res_floor = ROUNDOFF_ULPS * EPS * Lmax
        k, n, cn, res = lean_frame(F, order, tol, stop, max_iter, fallback, radius, runaway,
                                   res_floor, F[_FCN] != 0.0)  # fmt: skip
        if k != CONVERGED:
            return RUNNING
        for i in range(6):
            x = F[LEAN_POSE + i]
            F[_FX + i] = x
            F[_FO + i] = x if i < 3 else _wrap(x)
    else:  # _solve_frame's invalid_input
        k, n, cn, res = INVALID_INPUT, 0, np.nan, np.nan
        for i in range(6):
            F[_FO + i] = np.nan
    F[_FO + 6], F[_FO + 7], F[_FO + 8], F[_FO + 9], F[_FO + 10] = n, res, k, 0.0, cn
    _settle(F, I, k)  # one call site: each is inlined (compile time)
    return k


@njit(cache=True, error_model="numpy")
def step_frame(F, I):  # noqa: E741 (F floats, I ints)
    """One frame of the warm start on the lean solve (``lean.lean_frame``).

    ``step_frame_scalar``'s buffers, start and result; the lean solve takes 0.64 of the
    scalar kernel's time (measured). Returns the status code, or RUNNING, with nothing
    written and the warm start unchanged, for a frame the lean solve leaves to the
    scalar kernel (the fallback, the limits; every frame at tolerances below
    PRECISE_TOL): the caller then runs ``step_frame_scalar`` on the same buffers, which
    starts the frame from the same guess, so its result is the scalar kernel's.
    """
    return _step_lean(F, I)


# step_packed's status for lengths, a pose buffer or a workspace of the wrong size
# (nothing solved).
BAD_SHAPE = -2


@njit(cache=True, error_model="numpy", inline="always")
def _fits(F, I):  # noqa: E741 (F floats, I ints)
    # F and I as large as step_workspace made them for the network they hold: the lean
    # solve indexes them unchecked.
    return (
        I.shape[0] >= I_SIZES
        and I.shape[0] >= I_SIZES + I[1]
        and (F.shape[0] >= F_WEIGHTS + I[0] + I[2])
    )


_STEP_LOCK = threading.Lock()
STEP_SIGNATURE = "(float64[::1], float64[::1], int64[::1], float64[::1])"


@njit(cache=True, error_model="numpy")
def step_packed(L, F, I, pose):  # noqa: E741 (F floats, I ints)
    """``step_frame`` of lengths L (6,) m on the buffers of ``step_workspace``.

    Writes the pose (m/rad) into pose[:6] and returns the status code; RUNNING when the
    frame is left to ``step_packed_scalar`` (nothing written), BAD_SHAPE when L does
    not hold 6 numbers or pose fewer than 6. The rest of the result (iterations,
    residual, ...) is in F's ``out`` view: a small int back, not a tuple and a float,
    on every call of ``step_into``.
    """
    if L.shape[0] != 6 or pose.shape[0] < 6 or not _fits(F, I):
        return BAD_SHAPE
    for i in range(6):
        F[_FL + i] = L[i]
    k = step_frame(F, I)
    if k != RUNNING:
        for i in range(6):
            pose[i] = F[_FO + i]
    return k


# step_packed's twin, not one kernel with a flag: a flag would compile the scalar kernel
# into step_packed, and a first step would pay its compile whether a frame needs it or not.
@njit(cache=True, error_model="numpy")
def step_packed_scalar(L, F, I, pose):  # noqa: E741 (F floats, I ints)
    """``step_packed`` on the scalar kernel (``step_frame_scalar``): the frames left to it."""
    if L.shape[0] != 6 or pose.shape[0] < 6 or not _fits(F, I):
        return BAD_SHAPE
    for i in range(6):
        F[_FL + i] = L[i]
    k = step_frame_scalar(F, I)
    for i in range(6):
        pose[i] = F[_FO + i]
    return k


def step_kernel(*, scalar: bool = False):
    """Return ``step_packed`` (or ``step_packed_scalar``) compiled for its one signature.

    Compiling for any other argument types is then switched off: a call with another
    type raises TypeError instead of compiling a second kernel for seconds (callers
    pass only that type; the TypeError, which numba takes about 0.1 ms to build, is
    their safety net). Thread-safe: the first caller compiles (or loads it from the
    cache), the others wait.
    """
    kernel = step_packed_scalar if scalar else step_packed
    with _STEP_LOCK:
        if not kernel.signatures:  # compile() refuses once compiling is off
            kernel.compile(STEP_SIGNATURE)
        kernel.disable_compile()
    return kernel


@njit(cache=True, error_model="numpy")
def solve_sequential(t0, lengths, F, I, pose, iterations, residual, code, fellback, cond):  # noqa: E741
    """Frames t0, t0 + 1, ... of a warm start on the lean solve, in ``step_workspace``'s buffers.

    Sequential by nature: each frame starts from the ones before. Returns the first frame
    that the lean solve leaves to the scalar kernel (``run_sequential`` solves it and
    calls again from the next), the number of frames when every one is done, or
    BAD_SHAPE for lengths not (T, 6) or buffers not ``step_workspace``'s.
    """
    if lengths.shape[1] != 6 or not _fits(F, I):
        return BAD_SHAPE
    for t in range(t0, lengths.shape[0]):
        for i in range(6):  # a copy, not the view lengths[t]: no reference counts per frame
            F[_FL + i] = lengths[t, i]
        k = _step_lean(F, I)
        if k == RUNNING:
            return t
        for i in range(6):
            pose[t, i] = F[_FO + i]
        iterations[t], residual[t], code[t] = int(F[_FO + 6]), F[_FO + 7], k
        fellback[t], cond[t] = F[_FO + 9] != 0.0, F[_FO + 10]
    return lengths.shape[0]


def run_sequential(lengths, first_guess, skull, mandible, settings, weights, sizes, scalers,
                   use_net, pose, iterations, residual, code, fellback, cond, *,
                   before_scalar=None) -> int:  # fmt: skip
    """Every frame of lengths (T, 6) m in order, warm-started; results into the outputs.

    The arguments and outputs of ``solve_batch`` (no guess table: ``first_guess`` (6,)
    or the network starts it). The lean solve runs the frames in one compiled loop;
    a frame it leaves (the fallback, the limits) is solved here, between two calls
    of that loop, by ``step_packed_scalar`` on the same buffers. ``before_scalar()``,
    when given, is called before the first such frame (the scalar kernel may still
    have to be compiled: a first-run compile of its own, which a warm start that
    never needs it never pays). Returns the number of those frames.
    """
    F, I, views = step_workspace(first_guess, skull, mandible, settings, weights, sizes,  # noqa: E741
                                 scalers, use_net)  # fmt: skip
    lengths = np.ascontiguousarray(lengths, dtype=np.float64)
    out, T, t, handed = views["out"], lengths.shape[0], 0, 0
    scalar = None
    while True:
        t = solve_sequential(t, lengths, F, I, pose, iterations, residual, code, fellback, cond)
        if t == BAD_SHAPE:
            raise ValueError(f"lengths must be (T, 6), got {lengths.shape}")
        if t >= T:
            return handed
        if scalar is None:
            if before_scalar is not None:
                before_scalar()
            scalar = step_kernel(scalar=True)
        code[t] = scalar(lengths[t], F, I, pose[t])
        iterations[t], residual[t] = int(out[6]), out[7]
        fellback[t], cond[t] = out[9] != 0.0, out[10]
        handed += 1
        t += 1


# ---------------------------------------------------------------- first run

# Seconds to compile each group of kernels with an empty cache, an estimate for the
# "compiling" line: from benchmarks/throughput.py's cold start on a 2-core x86-64
# machine, otherwise idle (CPU s; docs/performance.md has the runs). "batch" is the
# lane kernel (lanes.py); "frame" the per-frame scalar kernel (_solve_frame), compiled
# with the first group that needs it; "scalar" the batch on it (the frames that leave
# the lanes, recorded iterates, tolerances below PRECISE_TOL); "lean" the warm start's
# lean solve (lean.py); "sequential" the warm start's loop on it, "warm" step_frame (one
# frame) on it for "step"; "fallback" step_frame_scalar, the frames the lean solve leaves.
# Measured per compile of a group with what it needs (three runs of the sixth round:
# batch 13.5-14.0, frame with scalar 11.7-12.0, lean with sequential 8.1-8.4, warm with
# step 2.3-2.4, fallback 2.8-2.9 s); how a group and what it needs split is estimated
# from profiles.
COMPILE_S = {
    "batch": 14.0,
    "frame": 9.0,
    "scalar": 3.0,
    "lean": 5.5,
    "sequential": 3.0,
    "warm": 1.0,
    "step": 1.4,
    "fallback": 2.8,
}
# The groups each group calls, compiled with it when not yet cached.
_NEEDS = {
    "scalar": ("frame",),
    "warm": ("lean",),
    "sequential": ("lean",),
    "step": ("lean", "warm"),
    "fallback": ("frame",),
}


# The kernels of each group; lanes.py puts its kernel in "batch" (it imports this
# module, so this one cannot import it).
GROUPS = {
    "batch": [],
    "frame": [_solve_frame],
    "scalar": [solve_chunks],
    "lean": [lean_frame],
    "warm": [step_frame],
    "sequential": [solve_sequential],
    "step": [step_packed],
    "fallback": [step_packed_scalar],
}


def _dispatchers(group: str):
    return GROUPS[group]


def in_cache(dispatcher) -> bool:
    """Tell whether a ``cache=True`` kernel is compiled in this process or in numba's cache.

    Read from the cache index (a private part of numba, hence the guard): an index
    that is missing, stale (the source changed) or empty means a compile. When the
    index cannot be read it says True, so no false "compiling" line is printed.
    """
    if dispatcher.signatures:
        return True
    try:
        return bool(dispatcher._cache._cache_file._load_index())
    except Exception:  # numba's private API changed: say nothing
        return True


def is_loaded(group: str) -> bool:
    """Tell whether a group's kernels are compiled, or loaded from the cache, in this process."""
    return all(d.signatures for d in _dispatchers(group))


def is_cached(group: str) -> bool:
    """Tell whether a group of kernels (a key of ``GROUPS``) needs no compile."""
    return all(in_cache(d) for d in _dispatchers(group))


def compile_estimate_s(groups) -> float:
    """Return the estimated compile time (s) of the groups not cached, 0 when all are."""
    groups = [*groups, *(n for g in groups for n in _NEEDS.get(g, ()))]
    return sum(COMPILE_S[g] for g in dict.fromkeys(groups) if not is_cached(g))
