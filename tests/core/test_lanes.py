"""The lane kernel (frames side by side) against the scalar kernel, frame by frame."""

import numpy as np
import pytest
from numba import njit

from masticate_cli.kinematics import kernels as K
from masticate_cli.kinematics import lanes
from masticate_cli.kinematics.fk import _outputs, kernel_settings
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.network import load_model
from masticate_cli.kinematics.workspace import sample_poses

from ..helpers import REPO


def _frames(jaw, T, seed):
    # Workspace samples; poses far outside it (large angles: near-singular Jacobians);
    # unreachable lengths (scaled legs); NaN rows.
    rng = np.random.default_rng(seed)
    X = sample_poses(jaw, T, rng)
    X[1::9, 3:] = rng.uniform(-1.4, 1.4, (len(X[1::9]), 3))
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    L[::7] *= rng.choice([0.2, 0.9, 1.05, 3.0], (len(L[::7]), 1))
    L[3::13, 2] = np.nan
    return L


def _both(L, skull, mandible, guess, net, use_net, order, tol, stop, max_iter=50, threads=1):
    # The scalar kernel's outputs, the lanes' outputs, and how many frames left the lanes.
    radius = float(np.mean(np.linalg.norm(mandible, axis=1)))
    cfg = kernel_settings(order, tol, stop, max_iter, True, radius)
    scalar, lane = _outputs(len(L)), _outputs(len(L))
    skull, mandible = np.ascontiguousarray(skull), np.ascontiguousarray(mandible)
    n = K._chunks(L)
    args = (L, guess, skull, mandible, cfg, *net, use_net)
    K.solve_chunks(0, n, *args, *scalar, np.empty((1, 1, 6)))
    handed = lanes.solve_batch(*args, *lane, threads=threads)
    return scalar, lane, handed


def _assert_same(scalar, lane):
    # Bit for bit: the same statuses, iterations and fallbacks, and the same numbers
    # (NaN where NaN). The kernels write their multiply-adds as fma and let LLVM fuse
    # nothing else in them (select.py), so the vector and the scalar code round alike.
    for a, b, what in zip(lane, scalar, ("pose", "iterations", "residual", "code", "fellback",
                                         "cond"), strict=True):  # fmt: skip
        np.testing.assert_array_equal(a, b, err_msg=what, strict=True)


def test_lanes_equal_the_scalar_kernel_on_1e5_frames(jaw):
    L = _frames(jaw, 100_000, seed=5)
    net = K.net_arrays(load_model(geometry=jaw))
    scalar, lane, handed = _both(L, jaw.skull, jaw.mandible, np.zeros((1, 6)), net, True, 3,
                                 1e-10, "step")  # fmt: skip
    codes = set(np.unique(scalar[3]))
    assert {K.CONVERGED, K.NO_SOLUTION, K.INVALID_INPUT} <= codes
    assert scalar[4].sum() > 1000  # frames that fell back to Levenberg-Marquardt
    _assert_same(scalar, lane)
    # The lanes solve the frames the scalar kernel converges without its fallback, and
    # mark the invalid ones; the rest (and a few more, at the pivot screen or a huge
    # angle) go to the scalar kernel.
    failed = (scalar[3] != K.CONVERGED) & (scalar[3] != K.INVALID_INPUT)
    must_leave = int((failed | scalar[4]).sum())
    assert must_leave <= handed <= must_leave + len(L) // 100, (handed, must_leave)


def test_workspace_frames_all_stay_in_the_lanes(jaw):
    # Chewing-like frames from the network's guess, and gaps (NaN rows): none needs the
    # scalar kernel, so a lane kernel that handed everything over would fail here, and
    # such a batch never compiles the scalar kernel on a first run.
    X = sample_poses(jaw, 5000, np.random.default_rng(7))
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    L[100:130] = np.nan
    net = K.net_arrays(load_model(geometry=jaw))
    scalar, lane, handed = _both(L, jaw.skull, jaw.mandible, np.zeros((1, 6)), net, True, 3,
                                 1e-10, "step")  # fmt: skip
    assert (scalar[3][100:130] == K.INVALID_INPUT).all()
    solved = scalar[3] != K.INVALID_INPUT
    assert (scalar[3][solved] == K.CONVERGED).all() and not scalar[4].any()
    assert handed == 0
    _assert_same(scalar, lane)


def test_a_batch_compiles_the_scalar_kernel_only_when_a_frame_needs_it(jaw, monkeypatch):
    # solve_fk asks for the scalar kernel (announced, timed apart) only for frames that
    # leave the lanes: here, from "not cached", announce is called only with them.
    from masticate_cli.kinematics import fk

    monkeypatch.setattr(K, "is_cached", lambda group: group != "scalar")
    monkeypatch.setattr(K, "is_loaded", lambda group: group != "scalar")
    said = []
    net = load_model(geometry=jaw)
    X = sample_poses(jaw, 200, np.random.default_rng(8))
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    clean = fk.solve_fk(L, jaw.skull, jaw.mandible, model=net, announce=said.append)
    assert clean.converged.all() and said == [] and clean.compile_s == 0.0
    L[5] *= 3.0  # unreachable: the scalar kernel's fallback decides it
    hard = fk.solve_fk(L, jaw.skull, jaw.mandible, model=net, announce=said.append)
    assert hard.status[5] != "converged" and hard.converged.sum() == 199
    assert said == [fk.COMPILING.format(seconds=K.COMPILE_S["scalar"])]
    assert hard.compile_s > 0.0


def test_retries_after_a_warm_start_count_their_compile_apart(jaw, monkeypatch):
    # A warm start that fails a frame: its retries from other starts run on the scalar
    # batch kernel, which a first run compiles then; announced, and in compile_s.
    from masticate_cli.kinematics import fk
    from masticate_cli.kinematics.plausibility import trusted_fk

    net = load_model(geometry=jaw)
    L = leg_lengths(sample_poses(jaw, 50, np.random.default_rng(9)), jaw.skull, jaw.mandible)
    L[20] *= 3.0
    solver = dict(order=3, tol=1e-10, stop="step", max_iter=50, fallback=True)
    result = fk.solve_fk_sequential(L, jaw.skull, jaw.mandible, model=net, **solver)
    assert result.status[20] != "converged" and result.compile_s == 0.0
    monkeypatch.setattr(K, "is_cached", lambda group: group != "scalar")
    monkeypatch.setattr(K, "is_loaded", lambda group: group != "scalar")
    said = []
    trusted_fk(result, L, jaw, guess="previous", model=net, solver=solver, announce=said.append)
    assert said == [fk.COMPILING.format(seconds=K.COMPILE_S["scalar"])]
    assert result.compile_s > 0.0


@pytest.mark.parametrize("max_iter", [1, 2, 3])
def test_lanes_stop_at_the_iteration_cap_as_the_scalar_kernel(jaw, max_iter):
    L = _frames(jaw, 4000, seed=max_iter)
    net = K.net_arrays(load_model(geometry=jaw))
    scalar, lane, _ = _both(L, jaw.skull, jaw.mandible, np.zeros((1, 6)), net, True, 3, 1e-10,
                            "step", max_iter=max_iter)  # fmt: skip
    assert K.MAX_ITERATIONS in set(np.unique(scalar[3]))
    _assert_same(scalar, lane)


def test_lanes_on_two_threads_equal_one(jaw):
    # Enough unreachable frames that the frames handed over are solved on two threads too.
    L = _frames(jaw, 3 * K.PARALLEL_MIN_FRAMES, seed=12)
    L[1::2] *= 3.0
    net = K.net_arrays(load_model(geometry=jaw))
    args = (L, jaw.skull, jaw.mandible, np.zeros((1, 6)), net, True, 3, 1e-10, "step")
    scalar, one, handed_one = _both(*args)
    _, two, handed_two = _both(*args, threads=2)
    _assert_same(scalar, two)
    for a, b in zip(one, two, strict=True):
        np.testing.assert_array_equal(a, b)
    assert handed_one == handed_two >= K.PARALLEL_MIN_FRAMES


@pytest.mark.parametrize(
    ("order", "stop", "use_net"),
    [(2, "step", True), (5, "scaled", True), (3, "residual", False), (3, "step", False)],
)
def test_lanes_equal_the_scalar_kernel_for_every_setting(jaw, order, stop, use_net):
    L = _frames(jaw, 6000, seed=order)
    net = K.net_arrays(load_model(geometry=jaw)) if use_net else K.no_net()
    guess = np.zeros((1, 6)) if use_net else np.zeros((len(L), 6)) + 1e-3
    tol = 1e-9 if stop != "residual" else 1e-11
    _assert_same(*_both(L, jaw.skull, jaw.mandible, guess, net, use_net, order, tol, stop)[:2])


def test_lanes_equal_the_scalar_kernel_on_a_singular_platform(point_platform):
    # All mandible points at one spot: every Jacobian is singular.
    g = point_platform
    rng = np.random.default_rng(3)
    X = np.c_[rng.normal(0, 2e-3, (300, 3)), rng.normal(0, 0.2, (300, 3))]
    L = leg_lengths(X, g.skull, g.mandible)
    guess = X + 1e-3
    scalar, lane, _ = _both(L, g.skull, g.mandible, guess, K.no_net(), False, 3, 1e-10, "step")
    assert K.SINGULAR in set(np.unique(scalar[3]))
    _assert_same(scalar, lane)


def test_the_written_out_lu_is_current():
    # lanes_lu.py is generated; a change to the generator must be run.
    import importlib.util

    spec = importlib.util.spec_from_file_location("gen", REPO / "tools" / "lanes_lu.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert gen.OUT.read_text(encoding="utf-8") == gen.source(), "run python tools/lanes_lu.py"


@njit(error_model="numpy", fastmath=K.CONTRACT)
def _scalar_lu(A, piv, b):
    # The scalar kernel's LU and solve, compiled as _solve_frame compiles them (with
    # contraction, which their written-out fma leave nothing to fuse).
    ok = K.lu_factor(A, piv)
    K.lu_solve(A, piv, b)
    return ok


def test_the_written_out_lu_equals_the_scalar_lu(jaw):
    # factor, solve and condition against kernels.lu_factor / lu_solve / cond1, bit for bit,
    # on Jacobians of workspace poses and on random matrices that need row swaps.
    from masticate_cli.kinematics import lanes_lu
    from masticate_cli.kinematics.legs import residual_and_jacobian

    rng = np.random.default_rng(11)
    nl = lanes.LANES
    X = sample_poses(jaw, nl // 2, rng)
    L = leg_lengths(X + 1e-3, jaw.skull, jaw.mandible)
    _, J = residual_and_jacobian(X, L, jaw.skull, jaw.mandible)
    mats = np.concatenate([J, rng.normal(size=(nl - len(J), 6, 6))])
    rhs = rng.normal(size=(nl, 6))
    S = lanes.scratch()
    rows = S.reshape(lanes.ROWS, nl)
    rows[lanes._J : lanes._J + 36] = mats.reshape(nl, 36).T
    rows[lanes._B : lanes._B + 6] = rhs.T
    lanes_lu.factor(S)
    lanes_lu.solve(S)
    rows[lanes._QJ : lanes._QJ + 36] = rows[lanes._J : lanes._J + 36]
    rows[lanes._QLU : lanes._QLU + 36] = rows[lanes._LU : lanes._LU + 36]
    solved = rows[lanes._B : lanes._B + 6].T.copy()
    lanes_lu.condition(S)
    swaps = 0
    for t in range(nl):
        A, piv, b = mats[t].copy(), np.empty(6, dtype=np.int64), rhs[t].copy()
        assert _scalar_lu(A, piv, b)
        swaps += int((piv != np.arange(6)).any())
        np.testing.assert_array_equal(rows[lanes._LU : lanes._LU + 36, t], A.ravel())
        np.testing.assert_array_equal(rows[lanes._PIV : lanes._PIV + 6, t], piv)
        np.testing.assert_array_equal(solved[t], b)
        assert rows[lanes._B, t] == K.cond1(mats[t], A, piv, np.empty(6))
    assert swaps > nl // 2
