"""Results you can trust: statuses carried through, FK branch/workspace flags, IK bands, units.

Truth comes from outside the checks: IK of known poses (the lengths FK must
reproduce), leg lengths of the returned pose (does it meet the lengths?), and
hand-built trajectories with a known jump.
"""

import numpy as np
import pytest

import masticate_cli as mc
from masticate_cli.errors import UsageError
from masticate_cli.kinematics.fk import FKResult, solve_fk, wrap_angles
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.plausibility import (
    LENGTH_BAND,
    check_lengths_units,
    check_pose_units,
    flag_fk,
    length_warnings,
)
from masticate_cli.kinematics.workspace import workspace_box
from masticate_cli.stages.fk import status_warnings

from .conftest import REPO, random_poses


def closed_lengths(g):
    return leg_lengths(g.rest_pose[None], g.skull, g.mandible)[0]


def test_frames_that_do_not_converge_are_written_invalid(jaw):
    X = random_poses(6, seed=3)
    L = mc.inverse_kinematics(X, jaw).lengths
    L[[1, 4]] *= 3.0  # three times every muscle: no pose of the platform reaches them
    L[2] = np.nan
    r = mc.forward_kinematics(L, jaw, guess="rest")
    df = r.to_frame()
    assert list(r.status[[1, 4]]) == ["no_solution", "no_solution"]
    assert r.status[2] == "invalid_input"
    np.testing.assert_array_equal(df["valid"], r.status == "converged")
    assert not df["valid"][[1, 2, 4]].any()


def test_status_warning_counts_exactly_the_frames_it_lists():
    (line,) = status_warnings(
        {"converged": 10, "no_solution": 3, "stagnated": 2, "invalid_input": 9}
    )
    assert line.startswith("5 frame(s)") and "no_solution 3" in line and "stagnated 2" in line
    assert "invalid_input" not in line
    assert status_warnings({"converged": 4, "invalid_input": 2}) == []


def test_frames_lost_from_the_rest_pose_are_found_from_other_starts(jaw):
    # An open jaw (30-35 deg) from the rest pose: Newton-type steps alone fail on some;
    # the retries (rest pose + workspace samples) must find a pose meeting the lengths.
    X = np.zeros((4, 6))
    X[:, 4] = np.deg2rad([30, 32, 34, 35])
    X[:, 0], X[:, 2] = -0.010, -0.030
    L = mc.inverse_kinematics(X, jaw).lengths
    raw = solve_fk(L, jaw.skull, jaw.mandible, jaw.rest_pose)
    r = mc.forward_kinematics(L, jaw, guess="rest")
    assert r.converged.all(), r.status
    met = leg_lengths(r.pose, jaw.skull, jaw.mandible)
    np.testing.assert_allclose(met, L, atol=1e-9)
    assert ((r.flags["restart"] > 0) == ~raw.converged).all()


def test_lengths_no_start_reaches_stay_no_solution(jaw):
    L = np.tile(closed_lengths(jaw) * 3.0, (2, 1))
    r = mc.forward_kinematics(L, jaw, guess="nn")
    assert (r.status == "no_solution").all()
    assert (r.residual > 1e-3).all()  # a millimetre or more from every start
    assert (r.flags["restart"] == -1).all()


@pytest.mark.parametrize("guess", ["nn", "rest", "previous"])
def test_poses_far_outside_the_workspace_are_reproduced_or_flagged(jaw, guess):
    # Lengths from poses well outside the trained workspace (wide open, shifted,
    # turned): FK may meet them with another assembly mode; then it must say so.
    rng = np.random.default_rng(7)
    X = np.column_stack(
        [
            rng.uniform(-0.06, 0.06, (40, 3)),
            np.deg2rad(rng.uniform(-60, 60, (40, 2))),
            np.deg2rad(rng.uniform(-90, 90, 40)),
        ]
    )[:, [0, 1, 2, 3, 5, 4]]
    L = mc.inverse_kinematics(X, jaw).lengths
    r = mc.forward_kinematics(L, jaw, guess=guess)
    err = np.abs(wrap_angles(r.pose - X)).max(axis=1)
    reproduced = r.converged & (err < 1e-6)
    flagged = ~r.converged | ~r.flags["in_workspace"] | r.flags["pose_jump"]
    assert (reproduced | flagged).all(), np.flatnonzero(~(reproduced | flagged))
    assert flagged.sum() > 10  # these poses are outside: most are flagged


def test_workspace_poses_are_in_the_workspace_and_not_flagged(jaw):
    from masticate_cli.kinematics.workspace import sample_poses

    X = sample_poses(jaw, 30, np.random.default_rng(11))
    X = X[np.argsort(X[:, 4])]  # a smooth-ish sweep, so no frame-to-frame jump either
    r = mc.forward_kinematics(mc.inverse_kinematics(X, jaw).lengths, jaw, guess="nn")
    assert r.converged.all()
    assert r.flags["in_workspace"].all()


def test_a_jump_to_another_branch_between_frames_is_flagged(jaw):
    lo, hi = workspace_box(jaw)
    X = np.tile(jaw.rest_pose, (5, 1))
    X[3, 4] += 0.6 * (hi[4] - lo[4])  # one frame jumps by 0.6 of the beta range
    T = len(X)
    r = FKResult(X.copy(), np.ones(T, int), np.zeros(T), np.array(["converged"] * T, object),
                 np.zeros(T, bool), np.ones(T), {})  # fmt: skip
    flag_fk(r, X, jaw)
    np.testing.assert_array_equal(r.flags["pose_jump"], [False, False, False, True, True])
    np.testing.assert_allclose(r.flags["guess_moved_mm"], 0.0)


def test_guess_moved_is_the_distance_from_the_first_guess(jaw):
    X = random_poses(3, seed=5)
    L = mc.inverse_kinematics(X, jaw).lengths
    r = mc.forward_kinematics(L, jaw, guess="rest")
    d = r.pose - jaw.rest_pose
    np.testing.assert_allclose(r.flags["guess_moved_mm"], 1000 * np.linalg.norm(d[:, :3], axis=1))
    np.testing.assert_allclose(r.flags["guess_moved_deg"], np.rad2deg(np.abs(d[:, 3:]).max(1)))


def test_a_muscle_outside_its_band_gets_one_line_naming_range_and_frames(jaw):
    c = closed_lengths(jaw)
    L = np.tile(c, (10, 1))
    L[4:7, 0] = c[0] * 8.08  # pterygoid_l at 808 % in frames 4-6
    t = np.arange(10) * 0.01
    (line,) = length_warnings(L, jaw, None, t)
    assert line.startswith(f"{jaw.muscles[0]}: ") and "808 %" in line
    assert f"{c[0] * 8.08 * 1000:.1f} mm" in line and "3 frame(s), 0.040-0.060 s" in line
    L[:, 1] = c[1] * (LENGTH_BAND[0] + LENGTH_BAND[1]) / 2  # inside the band: no line
    assert len(length_warnings(L, jaw, None, t)) == 1
    valid = np.ones(10, bool)
    valid[4:7] = False
    assert length_warnings(L, jaw, valid, t) == []  # invalid frames are not looked at


def test_lengths_outside_the_actuator_stroke_warn():
    robot = mc.load_geometry(REPO / "configs" / "robot_linear_actuators.toml")
    stroke = robot.actuators.length
    L = np.tile(np.clip(closed_lengths(robot), stroke[:, 0], stroke[:, 1]), (3, 1))
    L[1, 0] = stroke[0, 1] + 0.001
    lines = length_warnings(L, robot)
    assert len(lines) == 1 and "actuator stroke" in lines[0] and "1 frame(s)" in lines[0]


def test_unit_slips_are_refused_saying_which_unit(jaw):
    L = mc.inverse_kinematics(random_poses(3), jaw).lengths
    with pytest.raises(UsageError, match="lengths look like millimetres: the API takes metres"):
        mc.forward_kinematics(L * 1000, jaw)
    X = random_poses(3, pos_mm=20)
    with pytest.raises(UsageError, match="positions look like millimetres"):
        mc.inverse_kinematics(np.column_stack([X[:, :3] * 1000, X[:, 3:]]), jaw)
    with pytest.raises(UsageError, match="angles look like degrees"):
        mc.inverse_kinematics(np.column_stack([X[:, :3], np.rad2deg(X[:, 3:])]), jaw)
    check_lengths_units(L, jaw)  # metres pass
    check_pose_units(X, jaw)


@pytest.mark.parametrize("bad", [np.ones((2, 6), bool), np.ones((2, 6)) * (0.05 + 1e-3j)])
def test_boolean_and_complex_arrays_are_refused(jaw, bad):
    with pytest.raises(UsageError, match="real numbers"):
        mc.forward_kinematics(bad, jaw)
    with pytest.raises(UsageError, match="real numbers"):
        mc.inverse_kinematics(bad, jaw)


def test_a_wrong_shape_guess_is_a_usage_error(jaw):
    L = mc.inverse_kinematics(random_poses(3), jaw).lengths
    with pytest.raises(UsageError, match=r"guess must be a \(6,\) or \(3, 6\)"):
        mc.forward_kinematics(L, jaw, guess=np.zeros((2, 6)))
    with pytest.raises(UsageError, match="guess must be"):
        mc.FKSolver(jaw).solve(L, guess=np.zeros(5))


def test_order_and_max_iter_as_integral_floats_are_taken(jaw):
    L = mc.inverse_kinematics(random_poses(2), jaw).lengths
    r = mc.forward_kinematics(L, jaw, order=3.0, max_iter=50.0, guess="rest")
    assert r.converged.all() and r.settings["order"] == 3
    with pytest.raises(UsageError, match="order"):
        mc.forward_kinematics(L, jaw, order=3.5)


def test_a_solver_for_a_geometry_without_a_network_solves_from_rest():
    g = mc.load_geometry(REPO / "configs" / "dietmaier_6-6.toml")
    solver = mc.FKSolver(g)
    X = np.tile(g.rest_pose, (2, 1))
    X[1, 0] += 0.002
    L = mc.inverse_kinematics(X, g).lengths
    r = solver.solve(L, guess="rest")
    assert r.converged.all()
    np.testing.assert_allclose(leg_lengths(r.pose, g.skull, g.mandible), L, atol=1e-9)
    # Dietmaier's platform has many assembly modes near its rest pose: a pose that is
    # not the source one must be flagged.
    off = np.abs(r.pose - X).max(axis=1) > 1e-6
    assert not (off & r.flags["in_workspace"] & ~r.flags["pose_jump"]).any()
    with pytest.raises(mc.errors.ModelMismatchError):
        solver.solve(mc.inverse_kinematics(X, g).lengths, guess="nn")


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.arange(10.0), np.ones(10)), r"lengths must be \(T, M\)"),
        ((np.arange(10.0), np.ones((9, 2))), r"T = 10 times"),
        ((np.ones((10, 2)), np.ones((10, 2))), r"time_s must be \(T,\)"),
        ((np.arange(10.0), np.ones((10, 2), bool)), "real numbers"),
    ],
)
def test_fit_harmonics_refuses_bad_arrays_by_name(args, match):
    with pytest.raises(UsageError, match=match):
        mc.fit_harmonics(*args)


def test_harmonics_above_nyquist_of_an_estimated_f0_are_refused():
    t = np.arange(400) / 50.0  # 50 Hz: Nyquist 25 Hz
    y = 0.03 + 0.002 * np.cos(2 * np.pi * 1.5 * t)[:, None]
    with pytest.raises(UsageError, match="Nyquist"):
        mc.fit_harmonics(t, y, harmonics=100)
    assert mc.fit_harmonics(t, y, harmonics=3).f0_hz == pytest.approx(1.5, rel=1e-3)


def test_the_network_first_guesses_are_those_the_iteration_started_from(jaw):
    from masticate_cli.kinematics.plausibility import first_guesses

    L = mc.inverse_kinematics(random_poses(8, seed=9), jaw).lengths
    net = mc.load_model()
    r = solve_fk(L, jaw.skull, jaw.mandible, model=net, record=True)
    np.testing.assert_array_equal(first_guesses(r, L, jaw, "nn", net), r.history[0])


def test_the_warm_start_first_guesses_are_those_the_iteration_started_from(jaw):
    # Batch solves from first_guesses' starts take the warm start's iterations, frame by
    # frame: on a smooth chewing-like track (extrapolated starts), a hold, a jump (the
    # network), a NaN gap and unreachable lengths (a failure: the network again).
    from masticate_cli.kinematics.fk import solve_fk_sequential
    from masticate_cli.kinematics.plausibility import first_guesses

    s = np.linspace(0, 8 * np.pi, 3000)[:, None]
    X = jaw.rest_pose + np.sin(s) * [0.001, 0.0005, -0.008, 0.01, 0.2, 0.02]
    X[1000:] += [0, 0, -0.003, 0, 0, 0]  # a jump of the legs above 2 mm
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    L[500:520] = L[500]  # a hold
    L[2000:2005] = np.nan
    L[2500] *= 3.0
    net = mc.load_model()
    r = solve_fk_sequential(L, jaw.skull, jaw.mandible, model=net, jump_m=jaw.warm_start_jump_m)
    assert r.status[2500] != "converged" and (r.status[2000:2005] == "invalid_input").all()
    first = first_guesses(r, L, jaw, "previous", net)
    ref = solve_fk(L, jaw.skull, jaw.mandible, first)
    np.testing.assert_array_equal(ref.status, r.status)
    same = ref.iterations == r.iterations
    assert same.mean() > 0.999, np.flatnonzero(~same)
    # The extrapolation is in use: from the last converged pose alone, more iterations.
    prev = solve_fk(L[1:], jaw.skull, jaw.mandible, r.pose[:-1])
    assert prev.iterations[1000:1900].mean() > r.iterations[1001:1901].mean() + 0.5


@pytest.mark.parametrize("guess", ["nn", "rest", "previous"])
def test_no_frames_give_an_empty_table_with_every_column(jaw, guess):
    r = mc.forward_kinematics(np.empty((0, 6)), jaw, guess=guess)
    df = r.to_frame()
    assert len(df) == 0 and {"in_workspace", "pose_jump", "restart", "valid"} <= set(df)
