"""Forward kinematics: checked against IK, measured convergence order, an external case."""

import numpy as np
import pandas as pd
import pytest

from masticate_cli.columns import length_columns
from masticate_cli.kinematics.fk import solve_fk, solve_fk_sequential
from masticate_cli.kinematics.geometry import load_geometry, parse_geometry
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.rotation import euler_to_matrix, matrix_to_euler
from masticate_cli.kinematics.workspace import sample_poses

from .conftest import REPO, one_line_error


@pytest.fixture(scope="module")
def workspace_case(jaw):
    X = sample_poses(jaw, 200, np.random.default_rng(11))
    rng = np.random.default_rng(12)
    guess = X + np.column_stack(
        [rng.uniform(-3, 3, (200, 3)) / 1000, np.deg2rad(rng.uniform(-3, 3, (200, 3)))]
    )
    return X, leg_lengths(X, jaw.skull, jaw.mandible), guess


@pytest.mark.parametrize("order", [2, 3, 5])
def test_fk_recovers_pose_from_ik_lengths(jaw, workspace_case, order):
    X, L, guess = workspace_case
    r = solve_fk(L, jaw.skull, jaw.mandible, guess, order=order, tol=1e-12)
    assert r.converged.all()
    assert np.abs(r.pose[:, :3] - X[:, :3]).max() * 1000 < 1e-9  # mm
    assert np.rad2deg(np.abs(r.pose[:, 3:] - X[:, 3:])).max() < 1e-9  # deg
    assert r.residual.max() * 1000 < 1e-9


@pytest.mark.parametrize("order", [2, 3, 5])
def test_measured_convergence_order(jaw, order):
    # One iteration from starts along a fixed direction at distances e0: e1 ~ C e0^p.
    # The slope of log e1 against log e0 is the local order p.
    X = sample_poses(jaw, 1, np.random.default_rng(3))
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    direction = np.random.default_rng(4).standard_normal(6)
    direction /= np.abs(direction).max()
    # In the asymptotic range and above round-off (e1 > 1e-14) for each order.
    e0 = np.geomspace(2e-4, 1.5e-3, 8) if order == 5 else np.geomspace(1e-5, 1e-3, 8)
    guesses = X + e0[:, None] * direction
    r = solve_fk(
        np.repeat(L, len(e0), 0),
        jaw.skull,
        jaw.mandible,
        guesses,
        order=order,
        tol=0.0,
        max_iter=1,
        fallback=False,
    )
    e1 = np.abs(r.pose - X).max(1)
    assert e1.min() > 1e-14  # above round-off, so the slope is the method's
    p = np.polyfit(np.log(e0), np.log(e1), 1)[0]
    assert abs(p - order) < 0.3, p


def test_higher_order_takes_fewer_iterations(jaw, workspace_case):
    _X, L, guess = workspace_case
    n = {
        k: solve_fk(L, jaw.skull, jaw.mandible, guess, order=k, tol=1e-12).iterations.mean()
        for k in (2, 3, 5)
    }
    assert n[5] < n[3] < n[2]


def test_frames_are_independent_in_the_batch(jaw, workspace_case):
    _X, L, guess = workspace_case
    batch = solve_fk(L[:20], jaw.skull, jaw.mandible, guess[:20], order=3, tol=1e-10)
    for i in range(20):
        one = solve_fk(L[i : i + 1], jaw.skull, jaw.mandible, guess[i], order=3, tol=1e-10)
        assert one.iterations[0] == batch.iterations[i]
        np.testing.assert_array_equal(one.pose[0], batch.pose[i])


def test_converged_frames_stop_counting(jaw, workspace_case):
    X, L, guess = workspace_case
    mixed = guess.copy()
    mixed[0] = X[0]  # exact start: converges in one step
    r = solve_fk(L[:5], jaw.skull, jaw.mandible, mixed[:5], order=2, tol=1e-10)
    assert r.iterations[0] == 1 and r.iterations[1:].min() > 1


DIETMAIER_R = np.array(
    [
        (-0.040450357031281, -0.932229494397471, 0.359599691867884),
        (0.983337493748685, 0.026695523074364, 0.179818582009314),
        (-0.177231887661606, 0.360881585597300, 0.915616371179918),
    ]
)
DIETMAIER_T = np.array([0.955868038233880, -0.046995628998516, -0.290013283037649])
DIETMAIER_L = np.array([1, 0.645275, 1.086284, 1.503439, 1.281933, 0.771071])


def test_dietmaier_general_platform_converges_to_its_published_pose():
    g = load_geometry(REPO / "configs" / "dietmaier_6-6.toml")
    published = np.r_[DIETMAIER_T / 1000, matrix_to_euler(DIETMAIER_R)]
    # Nearby: 0.01 units and 1 deg off (the platform has 40 real postures to fall into).
    guess = published + np.r_[np.full(3, 0.01e-3), np.deg2rad([1.0, -1.0, 1.0])]
    for order in (2, 3, 5):
        r = solve_fk(DIETMAIER_L[None] / 1000, g.skull, g.mandible, guess, order=order, tol=1e-14)
        assert r.status[0] == "converged"
        np.testing.assert_allclose(euler_to_matrix(r.pose[0, 3:]), DIETMAIER_R, atol=1e-10)
        np.testing.assert_allclose(r.pose[0, :3] * 1000, DIETMAIER_T, atol=1e-10)


def test_unreachable_lengths_end_as_a_status(jaw):
    L = leg_lengths(np.zeros((3, 6)), jaw.skull, jaw.mandible)
    L[0, 0] *= 3.0  # pterygoid three times its length: no pose has it
    L[1] *= 0.2  # all muscles at a fifth
    r = solve_fk(L, jaw.skull, jaw.mandible, np.zeros(6), order=3, tol=1e-10)
    assert list(r.status[:2]) != ["converged", "converged"]
    assert set(r.status[:2]) <= {"no_solution", "max_iterations", "singular", "stagnated"}
    assert r.status[2] == "converged"
    assert r.residual[0] > 1e-3  # the leftover leg error is reported, not hidden


def test_nan_lengths_are_invalid_input_and_the_rest_solve(jaw):
    L = leg_lengths(np.zeros((3, 6)), jaw.skull, jaw.mandible)
    L[1, 2] = np.nan
    r = solve_fk(L, jaw.skull, jaw.mandible, np.zeros(6), order=3)
    assert list(r.status) == ["converged", "invalid_input", "converged"]
    assert r.iterations[1] == 0


def test_singular_platform_is_reported_singular():
    # All mandible points at one spot: rotation about it leaves every length unchanged.
    text = 'units = "mm"\n' + "".join(
        f'[[muscle]]\nname = "l{i}"\nskull = [{c}]\nmandible = [0.0, 0.0, 10.0]\n'
        for i, c in enumerate(
            ["50, 0, 0", "0, 50, 0", "-50, 0, 0", "0, -50, 0", "30, 30, -20", "-30, 30, -20"]
        )
    )
    g = parse_geometry(text)
    L = leg_lengths(np.zeros((1, 6)), g.skull, g.mandible)
    r = solve_fk(L, g.skull, g.mandible, np.r_[1e-3, 0, 0, 0.1, 0, 0], order=3)
    assert r.status[0] == "singular"


def test_stagnation_at_round_off_is_reported_not_looped(jaw, workspace_case):
    _X, L, guess = workspace_case
    r = solve_fk(L, jaw.skull, jaw.mandible, guess, order=3, tol=1e-18, max_iter=50)
    # Unreachable tolerance: frames stop as stagnated (or converged when a step is exactly
    # zero), long before the iteration cap.
    assert set(r.status) <= {"stagnated", "converged"}
    assert (r.status == "stagnated").mean() > 0.5
    assert r.iterations.max() < 20  # the cap is 50
    assert r.residual.max() < 1e-15


@pytest.mark.parametrize("stop, tol", [("scaled", 1e-10), ("residual", 1e-12)])
def test_other_stop_rules_converge_in_their_units(jaw, workspace_case, stop, tol):
    X, L, guess = workspace_case
    r = solve_fk(L, jaw.skull, jaw.mandible, guess, order=3, tol=tol, stop=stop)
    assert r.converged.all()
    if stop == "residual":
        assert r.residual.max() < tol
    assert np.abs(r.pose - X).max() < 1e-9


def test_fallback_rescues_frames_the_higher_order_loses(jaw):
    # Opening poses solved from the closed pose: order 5 alone diverges on some.
    X = sample_poses(jaw, 300, np.random.default_rng(0))
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    plain = solve_fk(L, jaw.skull, jaw.mandible, np.zeros(6), order=5, fallback=False)
    safe = solve_fk(L, jaw.skull, jaw.mandible, np.zeros(6), order=5)
    lost = ~plain.converged
    assert lost.sum() > 10
    assert safe.converged[lost].mean() > 0.95 and safe.fallback[lost].all()
    assert not safe.fallback[plain.converged & (plain.iterations < 5)].all()


def test_previous_frame_warm_start_follows_a_trajectory(jaw):
    t = np.linspace(0, 1, 60)
    X = np.column_stack([np.zeros((60, 3)), np.zeros(60), np.deg2rad(20) * t, np.zeros(60)])
    X[:, :3] = sample_poses(jaw, 1, np.random.default_rng(1))[0, :3] * t[:, None]
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    warm = solve_fk_sequential(L, jaw.skull, jaw.mandible, np.zeros(6), order=3, tol=1e-10)
    cold = solve_fk(L, jaw.skull, jaw.mandible, np.zeros(6), order=3, tol=1e-10)
    assert warm.converged.all()
    assert np.abs(warm.pose - X).max() < 1e-9
    assert warm.iterations.mean() < cold.iterations.mean()


# ----------------------------------------------------------------- command


def write_lengths(path, jaw, L, valid=None):
    df = pd.DataFrame(L * 1000, columns=length_columns(jaw.muscles))
    df.insert(0, "time_s", np.arange(len(L)) / 250)
    if valid is not None:
        df["valid"] = valid
    df.to_parquet(path)
    return path


def test_fk_command_writes_the_contract_table(run, jaw, tmp_path):
    X = sample_poses(jaw, 30, np.random.default_rng(5))
    src = write_lengths(tmp_path / "l.parquet", jaw, leg_lengths(X, jaw.skull, jaw.mandible))
    out = tmp_path / "fk.parquet"
    result = run("fk", src, "-o", out, "--order", "3", "--guess", "rest")
    assert result.exit_code == 0, result.stderr
    df = pd.read_parquet(out)
    for c in ("x_mm", "alpha_deg", "iterations", "residual_mm", "converged", "status"):
        assert c in df.columns
    assert df.converged.all() and (df.status == "converged").all()
    np.testing.assert_allclose(df.x_mm, X[:, 0] * 1000, atol=1e-9)
    assert "converged 30/30" in result.stdout


def test_fk_command_warns_on_nan_and_unreachable_but_exits_0(run, jaw, tmp_path):
    L = leg_lengths(np.zeros((4, 6)), jaw.skull, jaw.mandible)
    L[1, 0] = np.nan
    L[2, 0] *= 3
    src = write_lengths(tmp_path / "l.parquet", jaw, L)
    out = tmp_path / "fk.parquet"
    result = run("fk", src, "-o", out, "--guess", "rest")
    assert result.exit_code == 0
    assert "warning" in result.stderr and "NaN" in result.stderr
    status = pd.read_parquet(out).status.tolist()
    assert status[1] == "invalid_input" and status[2] != "converged"
    assert status[0] == status[3] == "converged"


def test_fk_command_carries_valid_false_rows(run, jaw, tmp_path):
    L = leg_lengths(np.zeros((3, 6)), jaw.skull, jaw.mandible)
    L[1] = np.nan
    src = write_lengths(tmp_path / "l.parquet", jaw, L, valid=[True, False, True])
    result = run("fk", src, "-o", tmp_path / "fk.parquet", "--guess", "rest")
    assert result.exit_code == 0 and "NaN" not in result.stderr
    df = pd.read_parquet(tmp_path / "fk.parquet")
    assert df.valid.tolist() == [True, False, True] and np.isnan(df.x_mm[1])


def test_fk_bad_file_is_exit_1(run, jaw, tmp_path):
    bad = tmp_path / "l.csv"
    bad.write_text("time_s,pterygoid_l_mm\n0,30\n")
    line = one_line_error(run("fk", bad, "-o", tmp_path / "fk.parquet"), 1)
    assert "missing length column" in line


def test_fk_on_the_generic_platform_with_rest_guess(run, hexapod, tmp_path):
    X = hexapod.rest_pose + sample_poses(hexapod, 20, np.random.default_rng(2)) - hexapod.rest_pose
    L = leg_lengths(X, hexapod.skull, hexapod.mandible)
    df = pd.DataFrame(L * 1000, columns=length_columns(hexapod.muscles))
    df.insert(0, "time_s", np.arange(20) * 0.01)
    df.to_csv(tmp_path / "l.csv", index=False)
    out = tmp_path / "fk.parquet"
    result = run(
        "fk",
        tmp_path / "l.csv",
        "-o",
        out,
        "--guess",
        "rest",
        "--config",
        REPO / "configs" / "hexapod_generic.toml",
    )
    assert result.exit_code == 0, result.stderr
    np.testing.assert_allclose(pd.read_parquet(out).z_mm, X[:, 2] * 1000, atol=1e-6)


def test_guess_nn_with_no_matching_model_is_exit_1(run, hexapod, tmp_path):
    L = leg_lengths(hexapod.rest_pose[None], hexapod.skull, hexapod.mandible)
    df = pd.DataFrame(L * 1000, columns=length_columns(hexapod.muscles))
    df.insert(0, "time_s", [0.0])
    df.to_csv(tmp_path / "l.csv", index=False)
    line = one_line_error(
        run(
            "fk",
            tmp_path / "l.csv",
            "-o",
            tmp_path / "fk.parquet",
            "--config",
            REPO / "configs" / "hexapod_generic.toml",
        ),
        1,
    )
    assert "trained for geometry" in line


def test_singular_platform_via_the_command_is_a_status_and_exit_0(run, tmp_path):
    cfg = tmp_path / "singular.toml"
    cfg.write_text(
        'units = "mm"\n[rest]\npose = [1.0, 0.0, 0.0, 5.7, 0.0, 0.0]\n'
        + "".join(
            f'[[muscle]]\nname = "l{i}"\nskull = [{c}]\nmandible = [0.0, 0.0, 10.0]\n'
            for i, c in enumerate(
                ["50, 0, 0", "0, 50, 0", "-50, 0, 0", "0, -50, 0", "30, 30, -20", "-30, 30, -20"]
            )
        )
    )
    g = load_geometry(cfg)
    L = leg_lengths(np.zeros((2, 6)), g.skull, g.mandible)
    src = tmp_path / "l.csv"
    df = pd.DataFrame(L * 1000, columns=length_columns(g.muscles))
    df.insert(0, "time_s", [0.0, 0.01])
    df.to_csv(src, index=False)
    result = run("fk", src, "-o", tmp_path / "fk.parquet", "--guess", "rest", "--config", cfg)
    assert result.exit_code == 0
    assert "warning" in result.stderr and "singular" in result.stderr
    assert (pd.read_parquet(tmp_path / "fk.parquet").status == "singular").all()


def test_residual_rule_below_round_off_stagnates_instead_of_looping(jaw, workspace_case):
    _X, L, guess = workspace_case
    r = solve_fk(L, jaw.skull, jaw.mandible, guess, order=3, tol=1e-19, stop="residual")
    assert (r.status == "stagnated").mean() > 0.9
    assert r.iterations.max() < 20


# ----------------------------------------------------------------- issue 12 / 14


@pytest.mark.parametrize("track", ["chewing", "opening"])
@pytest.mark.parametrize("order, guess", [(2, "rest"), (3, "nn"), (3, "rest"), (5, "nn")])
def test_every_frame_converges_at_1e_15_on_the_bundled_tracks(jaw, track, order, guess):
    from masticate_cli.formats.tables import read_pose_table
    from masticate_cli.kinematics.network import load_model
    from masticate_cli.resources import data_path

    poses = read_pose_table(data_path(f"sample_tracks/{track}_truth.csv"))
    X = poses.pose[poses.mask]
    L = leg_lengths(X, jaw.skull, jaw.mandible)
    kw = {"model": load_model(geometry=jaw)} if guess == "nn" else {"guess": jaw.rest_pose}
    r = solve_fk(L, jaw.skull, jaw.mandible, order=order, tol=1e-15, **kw)
    assert (r.status == "converged").all(), np.unique(r.status, return_counts=True)
    assert np.abs(r.pose - X).max() < 1e-14


@pytest.mark.parametrize("case", ["all_50_mm", "ten_times", "zero"])
def test_unreachable_lengths_end_as_no_solution_well_before_the_cap(jaw, case):
    rest = jaw.rest_lengths()
    L = {"all_50_mm": np.full(6, 0.05), "ten_times": 10 * rest, "zero": np.zeros(6)}[case]
    for guess in (np.zeros(6), np.r_[0, 0, -0.01, 0, 0.3, 0]):
        r = solve_fk(L[None], jaw.skull, jaw.mandible, guess, order=3, max_iter=50)
        assert r.status[0] == "no_solution"
        assert r.iterations[0] <= 25
        assert r.residual[0] > 1e-3


def test_fk_output_always_has_valid(run, jaw, tmp_path):
    L = leg_lengths(np.zeros((30, 6)), jaw.skull, jaw.mandible)
    L[1, 0] = np.nan
    src = write_lengths(tmp_path / "l.parquet", jaw, L)  # no valid column
    out = tmp_path / "fk.parquet"
    assert run("fk", src, "-o", out, "--guess", "rest").exit_code == 0
    df = pd.read_parquet(out)
    assert df.valid.tolist() == [True, False] + [True] * 28
    # ... so ik reads fk's output back.
    result = run("ik", out, "-o", tmp_path / "l2.parquet")
    assert result.exit_code == 0, result.stderr


def test_negative_lengths_are_bad_data_naming_column_and_row(run, jaw, tmp_path):
    L = leg_lengths(np.zeros((3, 6)), jaw.skull, jaw.mandible)
    L[2, 3] = -0.01
    src = write_lengths(tmp_path / "l.parquet", jaw, L)
    out = tmp_path / "fk.parquet"
    line = one_line_error(run("fk", src, "-o", out), 1)
    assert f"{jaw.muscles[3]}_mm" in line and "row 2" in line and "negative" in line
    assert not out.exists()


def test_huge_lengths_are_bad_data_in_a_file_and_an_honest_residual_in_the_solver(
    run, jaw, tmp_path
):
    for bad in (1e300, np.inf):
        src = write_lengths(tmp_path / "l.parquet", jaw, np.full((2, 6), bad))
        line = one_line_error(run("fk", src, "-o", tmp_path / "fk.parquet"), 1)
        assert "row 0" in line and "_mm" in line
        assert not (tmp_path / "fk.parquet").exists()
    # Past the reader, the solver still says what happened instead of a 0 mm residual.
    r = solve_fk(np.full((2, 6), 1e297), jaw.skull, jaw.mandible, jaw.rest_pose)
    assert not r.converged.any() and not np.isfinite(r.residual).all()


@pytest.mark.parametrize("threads", ["0", "-2"])
def test_threads_below_one_is_exit_2(run, tmp_path, threads):
    out = tmp_path / "fk.parquet"
    one_line_error(run("fk", "-o", out, "--threads", threads), 2)
    assert not out.exists()


def test_threads_option_reaches_the_kernel(run, tmp_path):
    from masticate_cli.formats.tables import read_metadata

    out = tmp_path / "fk.parquet"
    result = run("fk", "-o", out, "--threads", "1")
    assert result.exit_code == 0 and "threads 1" in result.stdout
    assert read_metadata(out)["solver"]["threads"] == 1


def test_guess_previous_uses_the_warm_start_kernel(run, jaw, tmp_path):
    out = tmp_path / "fk.parquet"
    result = run("fk", "-o", out, "--guess", "previous")
    assert result.exit_code == 0, result.stderr
    df = pd.read_parquet(out)
    assert df.converged[df.valid].all()
    from masticate_cli.kinematics.fk import solve_fk_sequential
    from masticate_cli.kinematics.network import load_model
    from masticate_cli.stages.ik import sample_lengths

    t = sample_lengths(jaw)
    L = t.lengths if t.valid is None else np.where(t.valid[:, None], t.lengths, np.nan)
    ref = solve_fk_sequential(
        L, jaw.skull, jaw.mandible, model=load_model(geometry=jaw), jump_m=2e-3
    )
    np.testing.assert_array_equal(df.iterations, ref.iterations)


def test_no_frame_claims_convergence_with_a_leftover_residual(jaw):
    # Random lengths: most are no pose's. Converged must mean solved (the old solver
    # reported lengths all 50 mm "converged" with a 2 mm residual, LM creeping).
    L = np.random.default_rng(0).uniform(0.02, 0.12, (300, 6))
    r = solve_fk(L, jaw.skull, jaw.mandible, np.zeros(6), order=3, tol=1e-10)
    assert r.converged.sum() > 20 and (r.status == "no_solution").sum() > 100
    np.testing.assert_allclose(
        leg_lengths(r.pose[r.converged], jaw.skull, jaw.mandible), L[r.converged], atol=1e-12
    )
    assert r.residual[r.status == "no_solution"].min() > 1e-6
    single = solve_fk(np.full((1, 6), 0.05), jaw.skull, jaw.mandible, np.zeros(6))
    assert single.status[0] == "no_solution"


@pytest.mark.parametrize("suffix", [".csv", ".mot"])
def test_fk_writes_csv_and_mot_by_extension_with_the_true_poses(run, tmp_path, suffix):
    from masticate_cli.formats.tables import read_pose_table
    from masticate_cli.resources import default_pose_path

    out = tmp_path / f"fk{suffix}"
    result = run("fk", "-o", out)
    assert result.exit_code == 0, result.stderr
    assert not out.read_bytes().startswith(b"PAR1")
    got, truth = read_pose_table(out), read_pose_table(default_pose_path())
    ok = got.mask
    assert ok.sum() >= 0.99 * len(truth.time_s)  # .mot keeps the converged frames only
    idx = np.searchsorted(truth.time_s, got.time_s[ok])
    np.testing.assert_allclose(got.pose[ok], truth.pose[idx], atol=1e-9)


@pytest.mark.parametrize(
    ("setting", "param"),
    [({"order": 9}, "order"), ({"tol": -1.0}, "tol"), ({"stop": "steps"}, "stop"),
     ({"max_iter": 0}, "max_iter"), ({"threads": 0}, "threads")],
)  # fmt: skip
def test_core_fk_refuses_a_setting_by_its_python_name(jaw, setting, param):
    # One check for the CLI, the stages and the core: a UsageError (also a ValueError)
    # that names the Python parameter, which the CLI writes as the flag.
    from masticate_cli.errors import UsageError
    from masticate_cli.kinematics.solver import FKSolver

    L = leg_lengths(jaw.rest_pose[None], jaw.skull, jaw.mandible)
    with pytest.raises(UsageError, match=rf"^{param} must") as err:
        solve_fk(L, jaw.skull, jaw.mandible, jaw.rest_pose, **setting)
    assert err.value.params == (param,) and isinstance(err.value, ValueError)
    if param != "threads":
        with pytest.raises(UsageError, match=rf"^{param} must"):
            FKSolver(jaw, **setting)
