"""The warm start's lean solve (lean.py) against the scalar kernel, frame by frame."""

import importlib.util

import numpy as np
import pytest

import masticate_cli as mc
from masticate_cli.kinematics import kernels as K
from masticate_cli.kinematics import lean
from masticate_cli.kinematics.fk import (
    STATUSES,
    _outputs,
    kernel_settings,
    solve_fk,
    solve_fk_sequential,
)
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.network import load_model
from masticate_cli.kinematics.workspace import sample_poses

from ..helpers import REPO
from .test_lanes import _assert_same


def _track(jaw, T, seed, hard=True, jump_at=None):
    # A smooth path through workspace samples (a warm start's input: each frame near the
    # last), with, when hard, poses at large angles (near-singular Jacobians),
    # unreachable lengths (scaled legs) and NaN rows among them.
    rng = np.random.default_rng(seed)
    knots = sample_poses(jaw, T // 100 + 1, rng)
    s = np.linspace(0, len(knots) - 1, T)
    X = np.stack([np.interp(s, np.arange(len(knots)), knots[:, j]) for j in range(6)], axis=1)
    if jump_at is not None:
        X[jump_at:, 2] += 0.003  # 3 mm down at once: legs jump by more than 2 mm
    if hard:
        X[1::97, 3:] = rng.uniform(-1.4, 1.4, (len(X[1::97]), 3))
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    if hard:
        L[::89] *= rng.choice([0.2, 0.9, 1.05, 3.0], (len(L[::89]), 1))
        L[3::113, 2] = np.nan
    return np.ascontiguousarray(L)


def _setup(jaw, use_net, tol, stop, order, max_iter=50, fallback=True, mandible=None):
    mandible = np.ascontiguousarray(jaw.mandible if mandible is None else mandible)
    radius = float(np.mean(np.linalg.norm(mandible, axis=1)))
    cfg = kernel_settings(order, tol, stop, max_iter, fallback, radius, jaw.warm_start_jump_m)
    net = K.net_arrays(load_model(geometry=jaw)) if use_net else K.no_net()
    return (jaw.rest_pose, np.ascontiguousarray(jaw.skull), mandible, cfg, *net, use_net)


def _both(jaw, L, *, use_net, tol=1e-10, stop="step", order=3, **setup):
    # Every frame twice from the same start: on the lean solve (step_packed; a frame it
    # leaves on step_packed_scalar, as FKSolver.step does), and on the scalar kernel
    # alone, in a second workspace given the first one's warm start before each frame.
    # (The same start for both, from when the kernels differed in the last bits: two
    # whole runs would then start a frame from poses an ulp apart, and
    # Levenberg-Marquardt at an unreachable frame spread an ulp of its start over its
    # meaningless pose.)
    args = _setup(jaw, use_net, tol, stop, order, **setup)
    F, I, views = K.step_workspace(*args)  # noqa: E741
    G, _, ref = K.step_workspace(*args)
    lean_kernel, scalar_kernel = K.step_kernel(), K.step_kernel(scalar=True)
    lean, scalar = _outputs(len(L)), _outputs(len(L))
    handed = 0
    for t in range(len(L)):
        ref["state"][:] = views["state"]
        code = lean_kernel(L[t], F, I, lean[0][t])
        if code == K.RUNNING:
            handed += 1
            code = scalar_kernel(L[t], F, I, lean[0][t])
        scalar[3][t] = scalar_kernel(L[t], G, I, scalar[0][t])
        lean[3][t] = code
        for result, out in ((lean, views["out"]), (scalar, ref["out"])):
            result[1][t], result[2][t], result[4][t], result[5][t] = out[6], out[7], out[9], out[10]
    return scalar, lean, handed


@pytest.mark.parametrize("use_net", [True, False])
def test_lean_warm_start_equals_the_scalar_kernel_on_1e5_frames(jaw, use_net):
    L = _track(jaw, 100_000, seed=11)
    scalar, lean, handed = _both(jaw, L, use_net=use_net)
    codes = set(np.unique(scalar[3]))
    assert {K.CONVERGED, K.INVALID_INPUT} <= codes and len(codes) >= 3
    assert scalar[4].sum() > 100  # frames that fell back to Levenberg-Marquardt
    _assert_same(scalar, lean)
    # The compiled warm-start loop gives what the frame-by-frame calls give.
    whole = _outputs(len(L))
    assert K.run_sequential(L, *_setup(jaw, use_net, 1e-10, "step", 3), *whole) == handed
    for a, b in zip(whole, lean, strict=True):
        np.testing.assert_array_equal(a, b)
    # The lean solve leaves exactly the frames that need the scalar kernel's fallback or
    # limits (and a few more, at the pivot screen).
    failed = (scalar[3] != K.CONVERGED) & (scalar[3] != K.INVALID_INPUT)
    must_leave = int((failed | scalar[4]).sum())
    assert must_leave <= handed <= must_leave + len(L) // 100, (handed, must_leave)


def test_a_smooth_track_never_leaves_the_lean_solve(jaw):
    # Chewing-like frames and a gap: none needs the scalar kernel, so a lean solve that
    # handed every frame over (and so equalled the scalar kernel trivially) fails here.
    L = _track(jaw, 20_000, seed=12, hard=False)
    L[500:530] = np.nan
    scalar, lean, handed = _both(jaw, L, use_net=True)
    assert handed == 0
    assert (scalar[3][500:530] == K.INVALID_INPUT).all()
    assert (np.delete(scalar[3], np.s_[500:530]) == K.CONVERGED).all()
    _assert_same(scalar, lean)


@pytest.mark.parametrize("stop, order", [("residual", 3), ("scaled", 2), ("step", 5)])
def test_every_stop_rule_and_order(jaw, stop, order):
    L = _track(jaw, 5000, seed=13)
    scalar, lean, handed = _both(jaw, L, use_net=True, stop=stop, order=order)
    _assert_same(scalar, lean)
    assert handed < len(L) // 5  # the lean solve took most frames


@pytest.mark.parametrize("stop", ["step", "residual"])
def test_the_iteration_limit(jaw, stop):
    # Two iterations at most: frames that need a third are the scalar kernel's
    # max_iterations (a lean solve that stopped one iteration late converges them).
    L = _track(jaw, 3000, seed=16)
    scalar, lean, _ = _both(jaw, L, use_net=True, stop=stop, max_iter=2)
    assert (scalar[3] == K.MAX_ITERATIONS).sum() > 100
    assert (scalar[3] == K.CONVERGED).sum() > 100
    _assert_same(scalar, lean)


def test_a_frame_that_repeats_converges_in_no_iteration(jaw):
    # The same lengths twice: on the residual rule the second frame starts at its
    # solution and stops before a step, with no condition number (NaN), as the scalar
    # kernel gives it.
    L = np.repeat(_track(jaw, 200, seed=17, hard=False), 2, axis=0)
    scalar, lean, handed = _both(jaw, L, use_net=True, stop="residual", tol=1e-12)
    assert (scalar[1][1::2] == 0).mean() > 0.5 and np.isnan(scalar[5][1::2]).mean() > 0.5
    assert handed == 0
    _assert_same(scalar, lean)


@pytest.mark.parametrize("shrink", [None, 1e-6, 1e-9])
def test_without_the_fallback_and_on_singular_platforms(jaw, shrink):
    # No fallback: far unreachable lengths diverge. A mandible shrunk towards its
    # centroid: Jacobians near singular (the pivot screen, singular). The scalar
    # kernel's statuses, every one.
    L = _track(jaw, 3000, seed=18)
    L[::50] *= 100.0
    mandible = None
    if shrink is not None:
        c = jaw.mandible.mean(axis=0)
        mandible = c + shrink * (jaw.mandible - c)
    scalar, lean, _ = _both(jaw, L, use_net=False, fallback=False, mandible=mandible)
    codes = set(np.unique(scalar[3]))
    assert len(codes - {K.CONVERGED, K.INVALID_INPUT}) >= 1, codes
    _assert_same(scalar, lean)


def test_the_warm_start_state_matches_the_scalar_kernels(jaw):
    # Each on its own warm start (not copied between them, as _both does): on a smooth
    # track with gaps, where no frame needs the fallback, the lean warm start's choice
    # of start, frame after frame, must be the scalar kernel's (the network after a
    # jump; after a gap, the last converged pose before it).
    L = _track(jaw, 20_000, seed=19, hard=False, jump_at=5000)
    L[300:310] = np.nan
    args = _setup(jaw, True, 1e-10, "step", 3)
    lean = _outputs(len(L))
    assert K.run_sequential(L, *args, *lean) == 0
    scalar = _outputs(len(L))
    F, I, views = K.step_workspace(*args)  # noqa: E741
    kernel, out = K.step_kernel(scalar=True), views["out"]
    for t in range(len(L)):
        scalar[3][t] = kernel(L[t], F, I, scalar[0][t])
        scalar[1][t], scalar[2][t], scalar[4][t], scalar[5][t] = out[6], out[7], out[9], out[10]
    _assert_same(scalar, lean)
    # The rule itself, against batch solves from the starts it names, bit for bit: after
    # the jump the network's guess; after the gap the last converged pose before it (a
    # gap keeps the warm start; until this test compared bits, it had the network here,
    # and passed within 2e-14); after one converged frame its pose; after two, the pose
    # extrapolated from them (angles within pi here: no wrapping).
    assert np.abs(L[5000] - L[4999]).max() > jaw.warm_start_jump_m
    assert np.abs(L[310] - L[299]).max() < jaw.warm_start_jump_m
    net = load_model(geometry=jaw)
    for t, start in ((5000, None), (310, 299), (5001, 5000), (311, 310)):
        if start is None:
            ref = solve_fk(L[t : t + 1], jaw.skull, jaw.mandible, model=net)
        else:
            ref = solve_fk(L[t : t + 1], jaw.skull, jaw.mandible, lean[0][start])
        assert ref.iterations[0] == lean[1][t], t
        np.testing.assert_array_equal(ref.pose[0], lean[0][t])
    t = np.arange(7000, 8000)
    extrapolated = lean[0][t - 1] + (lean[0][t - 1] - lean[0][t - 2])  # as _guess rounds it
    # _guess's choice from the lengths' first and second differences: at the knots of
    # the path (every 100 frames) the last pose
    d1, d0 = L[t] - L[t - 1], L[t - 1] - L[t - 2]
    chosen = np.abs(d1 - d0).max(axis=1) < np.abs(d1).max(axis=1)
    assert 0.9 < chosen.mean() < 1
    start = np.where(chosen[:, None], extrapolated, lean[0][t - 1])
    ref = solve_fk(L[t], jaw.skull, jaw.mandible, start)
    np.testing.assert_array_equal(ref.iterations, lean[1][t])
    np.testing.assert_array_equal(ref.pose, lean[0][t])
    previous = solve_fk(L[t], jaw.skull, jaw.mandible, lean[0][t - 1])
    assert previous.iterations.mean() > lean[1][t].mean() + 0.5  # what the predictor buys


def test_the_warm_start_guess_and_its_state(jaw):
    # _guess and _settle on a hand-made state: the extrapolation (an angle's change
    # wrapped), a hold, a run of one, and the run and warm start that each outcome
    # leaves, with and without a network.
    X = np.array([[0.001, -0.002, -0.010, 0.02, 0.15, -0.01],
                  [0.0012, -0.0021, -0.0104, 0.021, 0.17, -0.012]])  # fmt: skip
    L = leg_lengths(np.vstack([X, 2 * X[1] - X[0]]), jaw.skull, jaw.mandible)
    far = L[2] + 2 * jaw.warm_start_jump_m * np.sign(L[2] - L[1])  # and on the same course

    def workspace(use_net):
        F, I, views = K.step_workspace(*_setup(jaw, use_net, 1e-10, "step", 3))  # noqa: E741
        state = views["state"]

        def guess(warm, run, last, lengths):
            state[0], state[1:7], state[7:13], state[13:19] = warm, last, L[1], X[0]
            state[19], state[20:26] = run, L[0]
            views["L"][:] = lengths
            K._guess(F, I)
            return views["x"].copy()

        def settle(code, *start):
            guess(*start)
            K._settle(F, I, code)
            return state[0], state[19]

        return guess, settle, state

    guess, settle, state = workspace(use_net=False)
    np.testing.assert_array_equal(guess(1, 2, X[1], L[2]), X[1] + (X[1] - X[0]))
    turned = X[1] + [0, 0, 0, 2 * np.pi, 0, 0]  # converged a turn away: one turn, not two
    np.testing.assert_allclose(guess(1, 2, turned, L[2]), turned + X[1] - X[0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(guess(1, 2, X[1], L[1]), X[1])  # the last lengths again
    np.testing.assert_array_equal(guess(1, 2, X[1], L[0]), X[1])  # back: second diff > first
    np.testing.assert_array_equal(guess(1, 1, X[1], L[2]), X[1])
    np.testing.assert_array_equal(guess(1, 0, X[1], L[2]), X[1])
    np.testing.assert_array_equal(guess(1, 2, X[1], far), X[1] + (X[1] - X[0]))  # no network
    np.testing.assert_array_equal(guess(0, 0, X[1], L[2]), jaw.rest_pose)  # first_guess
    assert settle(K.CONVERGED, 1, 1, X[1], L[2]) == (1, 2)
    np.testing.assert_array_equal(state[13:19], X[1])  # the frame before it moves up
    np.testing.assert_array_equal(state[20:26], L[1])
    np.testing.assert_array_equal(state[7:13], L[2])
    assert settle(K.CONVERGED, 1, 2, X[1], L[2]) == (1, 2)
    assert settle(K.CONVERGED, 1, 0, X[1], L[2]) == (1, 1)  # after a gap or a failure
    assert settle(K.CONVERGED, 0, 0, X[1], L[2]) == (1, 1)  # the first frame
    assert settle(K.CONVERGED, 1, 2, X[1], far) == (1, 1)  # a jump, without a network too
    assert settle(K.INVALID_INPUT, 1, 2, X[1], L[2]) == (1, 0)
    assert settle(K.NO_SOLUTION, 1, 2, X[1], L[2]) == (1, 0)  # the last pose stays
    # With a network: after a jump the network starts the frame; after a failure the
    # network starts the next one; NaN lengths keep the last pose.
    guess, settle, state = workspace(use_net=True)
    np.testing.assert_array_equal(guess(1, 2, X[1], far), guess(0, 0, X[1], far))
    assert settle(K.CONVERGED, 1, 2, X[1], far) == (1, 1)
    assert settle(K.NO_SOLUTION, 1, 2, X[1], L[2]) == (0, 0)
    assert settle(K.INVALID_INPUT, 1, 2, X[1], L[2]) == (1, 0)


def test_a_gap_restarts_the_run_on_the_lean_path_as_on_the_scalar_kernel(jaw):
    # Two converged frames, NaN lengths, then two more: each kernel on its own state.
    # The frame after the gap starts from the last pose, the one after it too (a run
    # of one), the next is extrapolated: the same iterations on both paths.
    X = jaw.rest_pose + np.outer(np.arange(6), [2e-5, 0, -1e-4, 0, 3e-3, 0])
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    L[2] = np.nan
    for use_net in (False, True):
        args = _setup(jaw, use_net, 1e-10, "step", 3)
        runs = []
        for kernel in (K.step_kernel(), K.step_kernel(scalar=True)):
            F, I, views = K.step_workspace(*args)  # noqa: E741
            pose, got = np.empty(6), []
            for t in range(len(L)):
                assert kernel(L[t], F, I, pose) != K.RUNNING
                got.append((views["state"][19], int(views["out"][6])))
            runs.append(got)
        assert runs[0] == runs[1], use_net
        assert [run for run, _ in runs[0]] == [1, 2, 0, 1, 2, 2], use_net


def test_a_step_without_the_condition_number_is_the_same_solve(jaw):
    # with_cond 0 (FKSolver.step's workspace) leaves cond NaN on the lean path and
    # changes nothing else: poses, iterations, residuals and statuses bit for bit.
    L = _track(jaw, 5_000, seed=23)
    args = _setup(jaw, True, 1e-10, "step", 3)
    lean_kernel, scalar_kernel = K.step_kernel(), K.step_kernel(scalar=True)
    runs = []
    for with_cond in (1.0, 0.0):
        F, I, views = K.step_workspace(*args)  # noqa: E741
        views["with_cond"][0] = with_cond
        pose, rows = np.empty((len(L), 6)), []
        for t in range(len(L)):
            code = lean_kernel(L[t], F, I, pose[t])
            handed = code == K.RUNNING
            if handed:
                code = scalar_kernel(L[t], F, I, pose[t])
            rows.append((code, handed, *views["out"][[6, 7, 10]]))
        runs.append((pose, np.array(rows)))
    (pose1, rows1), (pose0, rows0) = runs
    np.testing.assert_array_equal(pose1, pose0)
    np.testing.assert_array_equal(rows1[:, :4], rows0[:, :4])  # code, handed, its, residual
    lean = (rows1[:, 0] == K.CONVERGED) & (rows1[:, 1] == 0) & (rows1[:, 2] > 0)
    assert lean.mean() > 0.5
    assert np.isfinite(rows1[lean, 4]).all() and np.isnan(rows0[lean, 4]).all()
    np.testing.assert_array_equal(rows1[rows1[:, 1] == 1, 4], rows0[rows0[:, 1] == 1, 4])


def test_the_condition_number_equals_cond1_bit_for_bit(jaw):
    rng = np.random.default_rng(20)
    F, _, _ = K.step_workspace(*_setup(jaw, False, 1e-10, "step", 3))
    M = F[lean._M : lean._M + 144].reshape(4, 6, 6)
    for J in [*rng.standard_normal((300, 6, 6)), *(rng.standard_normal((300, 6, 6)) * 1e-4)]:
        LU, piv = J.copy(), np.empty(6, dtype=np.int64)
        assert K.lu_factor(LU, piv)
        M[0], M[1] = J, LU
        assert lean._cond(F) == K.cond1(J, LU, piv, np.empty(6))


def test_one_compiled_signature_per_warm_start_kernel(jaw):
    # Every call form reaches the same compiled kernels: the lean solve, the scalar
    # kernel's step, once each.
    L = _track(jaw, 300, seed=21)
    solve_fk_sequential(L, jaw.skull, jaw.mandible, jaw.rest_pose)
    net = load_model(geometry=jaw)
    solve_fk_sequential(L.tolist(), jaw.skull.tolist(), jaw.mandible, model=net)
    s = mc.FKSolver(jaw)
    for t in range(20):
        s.step(L[t])
        s.step_into(list(L[t]), np.empty(6))
    for kernel in (K.solve_sequential, K.step_packed, K.step_packed_scalar):
        assert len(kernel.signatures) == 1, kernel
    for callee in (lean.lean_frame, K.step_frame, K.step_frame_scalar):
        variants = callee.signatures or callee._cache._cache_file._load_index()
        assert len(variants) == 1, callee


def test_tolerances_below_double_go_to_the_scalar_kernel(jaw):
    # The double-double residual is the scalar kernel's alone: every frame is handed over.
    L = _track(jaw, 300, seed=14, hard=False)
    scalar, lean, handed = _both(jaw, L, use_net=True, tol=1e-14)
    assert handed == len(L)
    for a, b in zip(scalar, lean, strict=True):
        np.testing.assert_array_equal(a, b)


def test_step_hands_a_hard_frame_to_the_scalar_kernel(jaw):
    # FKSolver.step: an unreachable frame gets the scalar kernel's verdict, and the
    # frames after it are the warm start's.
    L = _track(jaw, 200, seed=15, hard=False)
    L[50] *= 3.0
    solver = mc.FKSolver(jaw)
    steps = [solver.step(L[t]) for t in range(len(L))]
    whole = solve_fk_sequential(L, jaw.skull, jaw.mandible, jaw.rest_pose,
                                model=solver.model, jump_m=jaw.warm_start_jump_m)  # fmt: skip
    scalar, _lean, _handed = _both(jaw, L, use_net=True)
    assert steps[50].status != "converged"
    assert [s.status for s in steps] == list(whole.status)
    for t, s in enumerate(steps):
        assert s.status == STATUSES[scalar[3][t]]
        np.testing.assert_array_equal(s.pose, scalar[0][t])
        assert s.iterations == scalar[1][t]


def test_lean_py_is_generated_from_the_current_generator():
    # lean.py is generated; a change to the generator (or to a constant it copies from
    # kernels.py) must be run.
    spec = importlib.util.spec_from_file_location("gen", REPO / "tools" / "lean_frame.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert gen.OUT.read_text(encoding="utf-8") == gen.source(), "run python tools/lean_frame.py"


def test_every_kernel_module_carries_the_stamp_of_the_files_it_calls():
    # numba's cache knows a function's own file only: each kernel module holds a hash of
    # the kernel files it calls into, so a change there recompiles it (tools/cache_stamps.py).
    spec = importlib.util.spec_from_file_location("stamps", REPO / "tools" / "cache_stamps.py")
    stamps = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(stamps)
    for module in stamps.DEPENDS:
        assert stamps.current(module) == stamps.stamp(module), (
            f"{module}: run python tools/cache_stamps.py"
        )


def test_a_first_hard_frame_compiles_the_scalar_kernels_under_one_line(jaw, monkeypatch):
    # The warm start's scalar frame and the batch kernel that the retries use, compiled
    # together when a warm start first has a frame its lean solve leaves: one line.
    from masticate_cli.kinematics import fk

    uncached = {"fallback", "scalar"}
    monkeypatch.setattr(K, "is_cached", lambda group: group not in uncached)
    monkeypatch.setattr(K, "is_loaded", lambda group: group not in uncached)
    said = []
    L = _track(jaw, 100, seed=22, hard=False)
    net = load_model(geometry=jaw)
    clean = solve_fk_sequential(L, jaw.skull, jaw.mandible, model=net, announce=said.append)
    assert clean.converged.all() and said == [] and clean.compile_s == 0.0
    L[40] *= 3.0
    hard = solve_fk_sequential(L, jaw.skull, jaw.mandible, model=net, announce=said.append)
    assert hard.status[40] != "converged"
    seconds = K.COMPILE_S["fallback"] + K.COMPILE_S["scalar"]
    assert said == [fk.COMPILING.format(seconds=seconds)]
    assert hard.compile_s > 0.0


def test_the_kernels_refuse_buffers_that_are_not_the_workspace(jaw):
    # The lean solve indexes its buffers unchecked: buffers too small for them are
    # refused before any frame is solved, never read or written past their end.
    F, I, _ = K.step_workspace(*_setup(jaw, True, 1e-10, "step", 3))  # noqa: E741
    L = leg_lengths(jaw.rest_pose[None], jaw.skull, jaw.mandible)[0]
    for kernel in (K.step_kernel(), K.step_kernel(scalar=True)):
        assert kernel(L, F[:10].copy(), I, np.empty(6)) == K.BAD_SHAPE
        assert kernel(L, F, I[:5].copy(), np.empty(6)) == K.BAD_SHAPE
        assert kernel(L, F, I, np.empty(6)) == K.CONVERGED
    out = _outputs(3)
    assert K.solve_sequential(0, np.zeros((3, 6)), F[:10].copy(), I, *out) == K.BAD_SHAPE
    assert K.solve_sequential(0, np.zeros((3, 5)), F, I, *out) == K.BAD_SHAPE


def test_warm_start_settings_are_checked_and_fixed(jaw):
    # Refused with the parameter's name, not turned into numbers the kernels take
    # silently; a solver's settings cannot change under its packed buffers.
    from masticate_cli.errors import UsageError

    L = _track(jaw, 5, seed=23, hard=False)
    a, b = jaw.skull, jaw.mandible
    bad = [
        dict(first_guess=np.zeros(5)),
        dict(first_guess="rest"),
        dict(fallback="no"),
        dict(fallback=None),
        dict(radius=np.nan),
        dict(radius=0.0),
        dict(radius=-0.04),
        dict(jump_m=np.nan),
        dict(jump_m=-1.0),
    ]
    for kw in bad:
        kw = {"first_guess": jaw.rest_pose, **kw}
        with pytest.raises(UsageError) as e:
            solve_fk_sequential(L, a, b, **kw)
        assert e.value.param == next(k for k in kw if k != "first_guess" or len(kw) == 1), kw
    solver = mc.FKSolver(jaw)
    for name in ("order", "tol", "stop", "max_iter", "fallback", "geometry"):
        with pytest.raises(AttributeError):
            setattr(solver, name, getattr(solver, name))
    with pytest.raises(UsageError, match="lengths must be six numbers"):
        solver.step([10**400] * 6)
