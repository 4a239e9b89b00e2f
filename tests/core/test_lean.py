"""The warm start's lean solve (lean.py) against the scalar kernel, frame by frame."""

import importlib.util

import numpy as np
import pytest

import masticate_cli as mc
from masticate_cli.kinematics import kernels as K
from masticate_cli.kinematics.fk import STATUSES, _outputs, kernel_settings, solve_fk_sequential
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.network import load_model
from masticate_cli.kinematics.workspace import sample_poses

from ..helpers import REPO
from .test_lanes import _assert_same


def _track(jaw, T, seed, hard=True):
    # A smooth path through workspace samples (a warm start's input: each frame near the
    # last), with, when hard, poses at large angles (near-singular Jacobians),
    # unreachable lengths (scaled legs) and NaN rows among them.
    rng = np.random.default_rng(seed)
    knots = sample_poses(jaw, T // 100 + 1, rng)
    s = np.linspace(0, len(knots) - 1, T)
    X = np.stack([np.interp(s, np.arange(len(knots)), knots[:, j]) for j in range(6)], axis=1)
    if hard:
        X[1::97, 3:] = rng.uniform(-1.4, 1.4, (len(X[1::97]), 3))
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    if hard:
        L[::89] *= rng.choice([0.2, 0.9, 1.05, 3.0], (len(L[::89]), 1))
        L[3::113, 2] = np.nan
    return np.ascontiguousarray(L)


def _setup(jaw, use_net, tol, stop, order):
    radius = float(np.mean(np.linalg.norm(jaw.mandible, axis=1)))
    cfg = kernel_settings(order, tol, stop, 50, True, radius, jaw.warm_start_jump_m)
    net = K.net_arrays(load_model(geometry=jaw)) if use_net else K.no_net()
    skull, mandible = np.ascontiguousarray(jaw.skull), np.ascontiguousarray(jaw.mandible)
    return (jaw.rest_pose, skull, mandible, cfg, *net, use_net)


# Poses within 2e-14 (m, rad), not the lanes' 1e-14: in 10^5 frames of the test below
# one converged frame (cond 438) ends 1.4e-14 rad apart in one angle, its last step's
# rounding (LLVM fuses other multiply-adds in the written-out code) carried through
# J^-1 from metres to radians. Final residuals within 1e-15 m: two frames in 10^5 end
# 3.7e-16 apart, both residuals at round-off (below 1e-15 either way).
ATOL, RES_ATOL = 2e-14, 1e-15


def _both(jaw, L, *, use_net, tol=1e-10, stop="step", order=3):
    # Every frame twice from the same start: on the lean solve (step_packed; a frame it
    # leaves on step_packed_scalar, as FKSolver.step does), and on the scalar kernel
    # alone, in a second workspace given the first one's warm start before each frame.
    # (A warm start carries each pose to the next frame's start, so two whole runs would
    # start a frame from poses an ulp apart, and Levenberg-Marquardt at an unreachable
    # frame spreads an ulp of its start over its meaningless pose.)
    args = _setup(jaw, use_net, tol, stop, order)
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
    _assert_same(scalar, lean, ATOL, RES_ATOL)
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
    _assert_same(scalar, lean, ATOL, RES_ATOL)


@pytest.mark.parametrize("stop, order", [("residual", 3), ("scaled", 2), ("step", 5)])
def test_every_stop_rule_and_order(jaw, stop, order):
    L = _track(jaw, 5000, seed=13)
    scalar, lean, handed = _both(jaw, L, use_net=True, stop=stop, order=order)
    _assert_same(scalar, lean, ATOL, RES_ATOL)
    assert handed < len(L) // 5  # the lean solve took most frames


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
        np.testing.assert_allclose(s.pose, scalar[0][t], rtol=0, atol=1e-14)
        assert s.iterations == scalar[1][t]


def test_lean_py_is_generated_from_the_current_generator():
    # lean.py is generated; a change to the generator (or to a constant it copies from
    # kernels.py) must be run.
    spec = importlib.util.spec_from_file_location("gen", REPO / "tools" / "lean_frame.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert gen.OUT.read_text(encoding="utf-8") == gen.source(), "run python tools/lean_frame.py"
