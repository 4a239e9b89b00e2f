"""The compiled kernels against the numpy reference (kinematics/legs.py) and extended precision."""

import math
import os
import subprocess
import sys
from decimal import Decimal, getcontext
from fractions import Fraction

import numpy as np
import pytest
from numba import njit

from masticate_cli.kinematics import kernels as K
from masticate_cli.kinematics import lanes
from masticate_cli.kinematics.fk import solve_fk
from masticate_cli.kinematics.legs import jacobian_pose, leg_lengths, residual_and_jacobian
from masticate_cli.kinematics.network import load_model
from masticate_cli.kinematics.workspace import sample_poses

from .conftest import random_poses


def test_kernel_residual_and_jacobian_equal_the_numpy_reference(jaw):
    X = random_poses(50, seed=3)
    L = leg_lengths(random_poses(50, seed=4), jaw.skull, jaw.mandible)
    F_ref, J_ref = residual_and_jacobian(X, L, jaw.skull, jaw.mandible)
    F, J, F2 = np.empty(6), np.empty((6, 6)), np.empty(6)
    for t in range(50):
        K.residual_jacobian_frame(X[t], L[t], jaw.skull, jaw.mandible, F, J)
        K.residual_frame(X[t], L[t], jaw.skull, jaw.mandible, F2)
        np.testing.assert_allclose(F, F_ref[t], rtol=0, atol=1e-16)
        np.testing.assert_allclose(F2, F_ref[t], rtol=0, atol=1e-16)
        np.testing.assert_allclose(J, J_ref[t], rtol=0, atol=1e-14)
        np.testing.assert_allclose(
            J, jacobian_pose(X[t : t + 1], jaw.skull, jaw.mandible)[0], atol=1e-14
        )


def test_kernel_jacobian_matches_finite_differences(jaw):
    x = random_poses(1, seed=5)[0]
    L = np.zeros(6)
    F, J = np.empty(6), np.empty((6, 6))
    K.residual_jacobian_frame(x, L, jaw.skull, jaw.mandible, F, J)
    h = 1e-7
    for j in range(6):
        Fp, Fm = np.empty(6), np.empty(6)
        e = np.zeros(6)
        e[j] = h
        K.residual_frame(x + e, L, jaw.skull, jaw.mandible, Fp)
        K.residual_frame(x - e, L, jaw.skull, jaw.mandible, Fm)
        np.testing.assert_allclose(J[:, j], (Fp - Fm) / (2 * h), atol=1e-8)


def test_lu_solve_and_condition_number_equal_numpy():
    rng = np.random.default_rng(0)
    for _ in range(20):
        A = rng.standard_normal((6, 6))
        b = rng.standard_normal(6)
        LU, piv, x, col = A.copy(), np.empty(6, dtype=np.int64), b.copy(), np.empty(6)
        assert K.lu_factor(LU, piv)
        K.lu_solve(LU, piv, x)
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-10)
        assert K.cond1(A, LU, piv, col) == pytest.approx(np.linalg.cond(A, 1), rel=1e-8)
    singular = np.ones((6, 6))
    assert not K.lu_factor(singular.copy(), np.empty(6, dtype=np.int64))


def test_condition_number_without_swaps_equals_six_solves_bit_for_bit(jaw):
    # The lanes' and the lean solve's condition number (lanes_lu.condition: the unit
    # vectors solved without the row swaps, the products with their zeros left out)
    # against cond1's six lu_solve calls on the swapped unit vectors: Jacobians of
    # workspace poses, random and badly scaled matrices, 16 a pass.
    from masticate_cli.kinematics import lanes_lu
    from masticate_cli.kinematics.legs import residual_and_jacobian
    from masticate_cli.kinematics.workspace import sample_poses

    rng = np.random.default_rng(4)
    X = sample_poses(jaw, 208, rng)
    _, Js = residual_and_jacobian(X, leg_lengths(X + 1e-3, jaw.skull, jaw.mandible),
                                  jaw.skull, jaw.mandible)  # fmt: skip
    scaled = rng.standard_normal((304, 6, 6)) * 10.0 ** rng.uniform(-6, 6, (304, 6, 1))
    mats = np.concatenate([Js, rng.standard_normal((304, 6, 6)), scaled])
    nl, swaps = lanes.LANES, 0
    S = lanes.scratch()
    rows = S.reshape(lanes.ROWS, nl)
    for g in range(0, len(mats), nl):
        group = mats[g : g + nl]
        LUs, pivs = group.copy(), np.empty((nl, 6), dtype=np.int64)
        for t in range(nl):
            assert K.lu_factor(LUs[t], pivs[t])
        swaps += int((pivs != np.arange(6)).any(axis=1).sum())
        rows[lanes._QJ : lanes._QJ + 36] = group.reshape(nl, 36).T
        rows[lanes._QLU : lanes._QLU + 36] = LUs.reshape(nl, 36).T
        lanes_lu.condition(S)
        for t in range(nl):
            assert rows[lanes._B, t] == K.cond1(group[t], LUs[t], pivs[t], np.empty(6))
    assert swaps > 500


@njit(error_model="numpy", fastmath=K.CONTRACT)
def _dense_one_input_per_pass(A, B, weights, off, n_in, n_out, m):
    # The dense layer as it was: B <- B + a_i w_i, one input per pass over B.
    bias = off + n_in * n_out
    for j in range(n_out):
        for t in range(m):
            B[j, t] = weights[bias + j]
    for i in range(n_in):
        for j in range(n_out):
            w = weights[off + i * n_out + j]
            for t in range(m):
                B[j, t] += A[i, t] * w


def test_four_inputs_per_pass_round_as_one_input_per_pass():
    # The dense layer blocks four inputs per pass for speed; every output must keep the
    # bits of one multiply-add per input, in order (the guesses, and so the iteration
    # counts, must not move). 30 inputs: seven blocks of four and a remainder of two.
    rng = np.random.default_rng(4)
    n_in, n_out, m = 30, 30, 200
    A = rng.normal(size=(n_in, m))
    weights = rng.normal(size=n_in * n_out + n_out)
    B4, B1 = np.empty((n_out, m)), np.empty((n_out, m))
    _dense_blocked(A, B4, weights, 0, n_in, n_out, m)
    _dense_one_input_per_pass(A, B1, weights, 0, n_in, n_out, m)
    np.testing.assert_array_equal(B4, B1)


@njit(error_model="numpy", fastmath=K.CONTRACT)
def _dense_blocked(A, B, weights, off, n_in, n_out, m):
    K._dense(A, B, weights, off, n_in, n_out, m)  # compiled as net_chunk compiles it


def test_kernel_network_equals_the_numpy_forward_pass(jaw):
    net = load_model(geometry=jaw)
    # Two chunks, the second one short; a NaN frame gives a NaN guess and no other.
    T = K.CHUNK + 44
    L = leg_lengths(random_poses(T, seed=6), jaw.skull, jaw.mandible)
    L[7, 2] = np.nan
    out = np.empty((T, 6))
    K.net_predict(L, *K.net_arrays(net), out)
    assert np.isnan(out[7]).all()
    good = np.isfinite(L).all(axis=1)
    np.testing.assert_allclose(out[good], net.predict(L[good]), rtol=0, atol=1e-13)


def test_the_network_in_long_runs_equals_it_a_chunk_at_a_time(jaw):
    # The flags' guesses run the network on runs of 16 chunks: the same numbers as a
    # chunk at a time, across the runs' ends (the second run short).
    net = load_model(geometry=jaw)
    T = 16 * K.CHUNK + 44
    L = leg_lengths(random_poses(T, seed=7), jaw.skull, jaw.mandible)
    runs, chunks = np.empty((T, 6)), np.empty((T, 6))
    K.net_predict(L, *K.net_arrays(net), runs, frames=16 * K.CHUNK)
    K.net_predict(L, *K.net_arrays(net), chunks)
    np.testing.assert_array_equal(runs, chunks)


@pytest.mark.parametrize("half_width", [np.pi / 4, 4.0, 100.0, 1e4, 1e6])
def test_written_out_sincos_is_within_an_ulp_of_numpy(half_width):
    # Jaw angles take the polynomials directly; the rest go through the pi/2 reduction,
    # and beyond 1e4 rad the libm functions (reached only by diverging iterates).
    x = np.random.default_rng(4).uniform(-half_width, half_width, 3000)
    x[:4] = [0.0, np.pi / 4, -np.pi / 4, np.pi / 2]
    got = np.array([K._sincos(v) for v in x])
    eps = np.finfo(float).eps
    assert np.abs(got[:, 0] - np.cos(x)).max() <= eps
    assert np.abs(got[:, 1] - np.sin(x)).max() <= eps
    for bad in (np.nan, np.inf, -np.inf):
        assert np.isnan(K._sincos(bad)).all()


def test_written_out_sigmoid_is_within_two_ulps_of_numpy():
    rng = np.random.default_rng(3)
    extremes = [-800.0, -745.0, -709.0, -40.0, -1e-300, 0.0, 1e-300, 40.0, 709.0, 800.0]
    z = np.concatenate([rng.normal(scale=8.0, size=4000), extremes, [np.inf, -np.inf]])
    Z = z.reshape(1, -1).copy()
    P, Kb = np.empty(z.size), np.empty(z.size, dtype=np.int64)
    K._sigmoid_rows(Z, 1, z.size, P, Kb)
    with np.errstate(over="ignore"):
        ref = 1.0 / (1.0 + np.exp(-z))
    got = Z[0]
    tiny = ref < 1e-300  # exp(-z) overflows: the kernel clips to about 1e-308, numpy to 0
    assert np.all(got[tiny] < 1e-300)
    np.testing.assert_allclose(got[~tiny], ref[~tiny], rtol=4 * np.finfo(float).eps, atol=0)
    nan = np.array([[np.nan, 1.0]])
    K._sigmoid_rows(nan, 1, 2, P, Kb)
    assert np.isnan(nan[0, 0]) and nan[0, 1] == pytest.approx(1 / (1 + np.exp(-1.0)), rel=1e-15)


def _ik_longdouble(x, skull, mandible):
    # Eq. 1-4 in numpy's extended precision (80-bit on x86 Linux), as the reference.
    x = np.asarray(x, dtype=np.longdouble)
    cg, sg = np.cos(x[3]), np.sin(x[3])
    cb, sb = np.cos(x[4]), np.sin(x[4])
    ca, sa = np.cos(x[5]), np.sin(x[5])
    R = np.array(
        [
            [cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa],
            [sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa],
            [-sb, cb * sa, cb * ca],
        ],
        dtype=np.longdouble,
    )
    s = x[:3] + mandible.astype(np.longdouble) @ R.T - skull.astype(np.longdouble)
    return np.sqrt((s**2).sum(1))


def test_double_double_residual_matches_extended_precision_ik(jaw):
    X = random_poses(40, seed=7, ang_deg=40)
    L = leg_lengths(X, jaw.skull, jaw.mandible)  # residuals near zero: all cancellation
    Fdd, Fd, zero = np.empty(6), np.empty(6), np.zeros(6)
    err_dd, err_d = [], []
    for t in range(40):
        K.residual_frame_dd(X[t], zero, L[t], jaw.skull, jaw.mandible, Fdd)
        K.residual_frame(X[t], L[t], jaw.skull, jaw.mandible, Fd)
        ref = _ik_longdouble(X[t], jaw.skull, jaw.mandible) - L[t].astype(np.longdouble)
        err_dd.append(float(np.abs(Fdd - ref).max()))
        err_d.append(float(np.abs(Fd - ref).max()))
    if np.finfo(np.longdouble).eps == np.finfo(float).eps:
        pytest.skip("no extended long double on this platform (e.g. Windows, macOS arm64)")
    # long double has 64-bit mantissas: about 5e-21 m at 50 mm legs.
    assert max(err_dd) < 5e-20
    assert max(err_d) > 100 * max(err_dd)  # plain double is not that close


def _exact(value) -> Fraction:
    return Fraction(float(value))


def test_double_double_residual_equals_exact_rational_arithmetic():
    # Mandible points at the origin: R drops out and F_i = |P - a_i| - L_i, which
    # exact rational arithmetic (and a 40-digit square root) gives independently.
    rng = np.random.default_rng(10)
    skull = rng.uniform(-0.06, 0.06, (6, 3))
    mandible = np.zeros((6, 3))
    x = np.r_[rng.uniform(-0.01, 0.01, 3), 0.3, -0.2, 0.1]
    L = np.linalg.norm(x[:3] - skull, axis=1)  # residual of round-off size only
    F = np.empty(6)
    K.residual_frame_dd(x, np.zeros(6), L, skull, mandible, F)
    getcontext().prec = 40
    for i in range(6):
        ss = sum((_exact(x[k]) - _exact(skull[i, k])) ** 2 for k in range(3))
        S = Decimal(ss.numerator) / Decimal(ss.denominator)
        exact = S.sqrt() - Decimal(_exact(L[i]).numerator) / Decimal(_exact(L[i]).denominator)
        assert abs(Decimal(F[i]) - exact) <= abs(exact) * Decimal("1e-15") + Decimal("1e-30")
    plain = np.empty(6)
    K.residual_frame(x, L, skull, mandible, plain)
    assert np.any(plain != F)  # the double residual gets these wrong


def _sin_series(t: Fraction, terms: int = 30) -> Fraction:
    return sum((-1) ** k * t ** (2 * k + 1) / math.factorial(2 * k + 1) for k in range(terms))


def test_double_double_sine_and_cosine_are_accurate():
    for t in (1e-3, 0.3, 1.0, -2.5, 3.0):
        sh, sl, ch, cl = K._dd_sincos(t)
        exact = _sin_series(Fraction(t))
        assert abs(Fraction(sh) + Fraction(sl) - exact) < Fraction(1, 10**29)
        exact_cos = 1 - 2 * _sin_series(Fraction(t) / 2) ** 2
        assert abs(Fraction(ch) + Fraction(cl) - exact_cos) < Fraction(1, 10**29)


@pytest.mark.parametrize("order", [2, 3, 5])
def test_kernel_fk_of_ik_round_trips(jaw, order):
    X = sample_poses(jaw, 100, np.random.default_rng(8))
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    r = solve_fk(L, jaw.skull, jaw.mandible, X + 1e-3, order=order, tol=1e-12, threads=1)
    assert r.converged.all()
    np.testing.assert_allclose(leg_lengths(r.pose, jaw.skull, jaw.mandible), L, atol=1e-15)
    np.testing.assert_allclose(r.pose, X, atol=1e-12)


def test_threads_do_not_change_results(jaw):
    # Long enough for the threaded batch; workspace poses, unreachable lengths, NaN rows.
    rng = np.random.default_rng(9)
    T = 2 * K.PARALLEL_MIN_FRAMES
    L = leg_lengths(sample_poses(jaw, T, rng), jaw.skull, jaw.mandible)
    L[::5] *= rng.choice([0.2, 3.0], (len(L[::5]), 1))
    L[3::11, 2] = np.nan
    net = load_model(geometry=jaw)
    one = solve_fk(L, jaw.skull, jaw.mandible, model=net, threads=1)
    two = solve_fk(L, jaw.skull, jaw.mandible, model=net, threads=2)
    assert {"converged", "no_solution", "invalid_input"} <= set(one.status)
    np.testing.assert_array_equal(one.pose, two.pose)
    np.testing.assert_array_equal(one.iterations, two.iterations)
    np.testing.assert_array_equal(one.status, two.status)
    np.testing.assert_array_equal(one.residual, two.residual)


def test_every_call_form_reuses_one_compiled_signature(jaw):
    # Stable argument types: one compilation (or cache load) per kernel per process.
    from masticate_cli.kinematics.fk import solve_fk_sequential
    from masticate_cli.kinematics.solver import FKSolver

    net = load_model(geometry=jaw)
    L = leg_lengths(random_poses(5, seed=1), jaw.skull, jaw.mandible)
    solve_fk(L, jaw.skull, jaw.mandible, np.zeros(6))
    solve_fk(L.tolist(), jaw.skull.tolist(), jaw.mandible, np.zeros((5, 6), dtype=np.float32))
    solve_fk(L[:, ::-1][:, ::-1], jaw.skull, jaw.mandible, model=net, record=True)
    solve_fk_sequential(L, jaw.skull, jaw.mandible, np.zeros(6))
    solve_fk_sequential(L, jaw.skull, jaw.mandible, model=net)
    s = FKSolver(jaw, net)
    s.step(L[0])
    s.step(list(L[1]))
    solve_fk(np.repeat(L, 1000, 0), jaw.skull, jaw.mandible, np.zeros(6), threads=2)
    # Threads share the one batch kernel; the iteration and the network are compiled
    # once for the batch, the warm start and step alike (a literal 0 once made two).
    for kernel in (K.solve_chunks, K.solve_sequential, K.step_packed):
        assert len(kernel.signatures) == 1, kernel
    for callee in (K.step_frame, K._solve_frame, K.net_chunk):
        # Compiled in this process, or loaded with its caller: then only the cache's
        # index knows its variants (a callee loaded from the cache registers none).
        variants = callee.signatures or callee._cache._cache_file._load_index()
        assert len(variants) == 1, callee


def test_the_lane_kernel_compiles_one_signature(jaw):
    # A batch from the network, from a guess table, on two threads: the lanes and their
    # finishing queue compiled once (a literal 0 once made _finish_queue twice).
    net = load_model(geometry=jaw)
    L = leg_lengths(random_poses(5, seed=1), jaw.skull, jaw.mandible)
    solve_fk(L, jaw.skull, jaw.mandible, model=net)
    solve_fk(L, jaw.skull, jaw.mandible, np.zeros((5, 6), dtype=np.float32))
    solve_fk(np.repeat(L, 1000, 0), jaw.skull, jaw.mandible, model=net, threads=2)
    assert len(lanes.solve_lanes.signatures) == 1
    callee = lanes._finish_queue
    variants = callee.signatures or callee._cache._cache_file._load_index()
    assert len(variants) == 1


def test_cache_check_reads_numba_index(tmp_path):
    # A cache=True function in a fresh module: not cached, then cached once compiled.
    (tmp_path / "tiny_kernel.py").write_text(
        "from numba import njit\n\n@njit(cache=True)\ndef twice(x):\n    return 2.0 * x\n"
    )
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import tiny_kernel as m; "
        "from masticate_cli.kinematics.kernels import in_cache; print(in_cache(m.twice)); "
        "m.twice(1.0)"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    runs = [
        subprocess.run([sys.executable, "-c", code, str(tmp_path)], env=env, check=True,
                       capture_output=True, text=True).stdout.strip()
        for _ in range(2)
    ]  # fmt: skip
    assert runs == ["False", "True"]
