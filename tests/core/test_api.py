"""The notebook API of ``masticate_cli``: arrays in, arrays out, SI throughout."""

import subprocess
import sys

import numpy as np
import pytest

import masticate_cli as mc
from masticate_cli.columns import POSE_COLUMNS, length_columns
from masticate_cli.errors import UsageError
from masticate_cli.formats.tables import read_pose_table
from masticate_cli.motion.markerset import MarkerSet
from masticate_cli.resources import default_pose_path
from masticate_cli.synth import synth_track
from masticate_cli.track import MarkerTrack

from .conftest import REPO


@pytest.fixture(scope="module")
def truth():
    return read_pose_table(default_pose_path())


def test_fk_of_ik_round_trips_through_the_api(truth):
    X = truth.pose[truth.mask]
    fk = mc.forward_kinematics(mc.inverse_kinematics(X).lengths)
    assert set(fk.status) == {"converged"}
    np.testing.assert_allclose(fk.pose[:, :3], X[:, :3], rtol=0, atol=1e-12)  # 1e-9 mm
    np.testing.assert_allclose(fk.pose[:, 3:], X[:, 3:], rtol=0, atol=1e-11)


@pytest.mark.parametrize("guess", ["nn", "rest", "previous", "array"])
def test_every_guess_reaches_the_true_pose(truth, guess):
    X = truth.pose[truth.mask][::10]
    L = mc.inverse_kinematics(X).lengths
    start = X + 1e-4 if guess == "array" else guess
    fk = mc.forward_kinematics(L, guess=start, order=2)
    np.testing.assert_allclose(fk.pose, X, rtol=0, atol=1e-11)


def test_ingest_runs_on_arrays_without_files(jaw):
    markers, true, mset = synth_track(
        "opening", jaw, seed=3, noise_mm=0, jitter_mm=0, dropouts=False
    )
    names = [c[:-2] for c in markers.columns if c.endswith("_x")]
    xyz = np.stack(
        [markers[[f"{n}_{a}" for a in "xyz"]].to_numpy() for n in names], axis=1
    )  # (T, M, 3) mm
    t = markers["time_s"].to_numpy()
    track = MarkerTrack(t, names, xyz / 1000, 1 / (t[1] - t[0]), "<arrays>")
    markerset = MarkerSet(
        list(mset["skull"]),
        list(mset["mandible"]),
        tuple(mset["rest_s"]),
        np.asarray(mset["incisor_mm"]) / 1000,
        np.eye(3),
        "<in memory>",
    )
    poses = mc.markers_to_poses(track, markerset, filter=False)
    frame = poses.to_frame()
    np.testing.assert_allclose(
        frame[list(POSE_COLUMNS)].to_numpy(), true[list(POSE_COLUMNS)].to_numpy(), atol=1e-6
    )


def test_rates_of_an_array_match_finite_differences_of_its_lengths(jaw):
    t = np.arange(0, 2, 1 / 250)
    amp = np.array([2e-3, 1e-3, -4e-3, 0.03, 0.2, 0.02])
    X = amp * np.sin(2 * np.pi * 1.3 * t[:, None])
    ik = mc.inverse_kinematics(X, jaw, rates=True, rate_hz=250)
    fd = np.gradient(ik.lengths, t, axis=0)  # O(dt^2): about 4e-4 of the peak here
    inner = slice(20, -20)
    np.testing.assert_allclose(ik.speed[inner], fd[inner], atol=1e-3 * np.abs(fd).max())
    assert np.abs(ik.speed).max() > 0.01  # m/s: a real motion, not zeros
    df = ik.to_frame()
    assert list(df.columns[1:7]) == length_columns(jaw.muscles)
    np.testing.assert_allclose(df[f"{jaw.muscles[0]}_mm"], ik.lengths[:, 0] * 1000)


def test_fk_table_carries_the_ik_times_and_contract_columns(truth):
    ik = mc.inverse_kinematics(truth)
    table = mc.forward_kinematics(ik).to_frame()
    np.testing.assert_array_equal(table["time_s"], truth.time_s)
    for c in (*POSE_COLUMNS, "iterations", "status", "valid"):
        assert c in table.columns
    ok = truth.mask
    np.testing.assert_allclose(
        table.loc[ok, "beta_deg"], np.rad2deg(truth.pose[ok, 4]), rtol=0, atol=1e-9
    )
    assert not table.loc[~ok, "valid"].any()


def test_harmonics_through_the_api_find_the_chewing_frequency(truth):
    ik = mc.inverse_kinematics(truth)
    keep = truth.mask & (truth.time_s >= 1.0)
    fit = mc.fit_harmonics(truth.time_s[keep], ik.lengths[keep])
    assert fit.f0_hz == pytest.approx(1.25, abs=0.01)  # the sample track's true f0


def test_api_refuses_bad_arguments_with_the_domain_errors():
    with pytest.raises(UsageError, match="rate_hz"):
        mc.inverse_kinematics(np.zeros((30, 6)), rates=True)
    with pytest.raises(UsageError, match="guess"):
        mc.forward_kinematics(np.full((2, 6), 0.05), guess="bogus")
    with pytest.raises(UsageError, match=r"\(T, 6\)"):
        mc.inverse_kinematics(np.zeros((4, 5)))


def test_importing_the_package_loads_neither_numba_nor_pandas():
    code = "import sys, masticate_cli; print('numba' in sys.modules, 'pandas' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.split() == ["False", "False"], out.stderr


def test_the_notebook_example_runs_on_the_api_alone():
    source = (REPO / "examples" / "notebook.py").read_text()
    imports = {ln.split()[1] for ln in source.splitlines() if ln.startswith(("import ", "from "))}
    assert imports <= {"sys", "pathlib", "numpy", "masticate_cli"}, imports
    proc = subprocess.run(
        [sys.executable, str(REPO / "examples" / "notebook.py")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "950 of 950 valid frames converged" in proc.stdout
    err = float(proc.stdout.split("max position error ")[1].split()[0])
    assert err < 1e-9


def test_bad_arrays_are_refused_by_name_never_read_past_a_row():
    # The kernels read six lengths a row without bounds checks: a (T, 5) or (6, 1)
    # array, a scalar for a step, a non-integer cap must be refused, not solved.
    from masticate_cli.errors import UsageError

    g = mc.load_geometry()
    X = np.tile(g.rest_pose, (4, 1))
    L = mc.inverse_kinematics(X).lengths
    for bad in (L[:, :5].copy(), L[0].reshape(6, 1), np.c_[np.arange(4.0), L], L[None]):
        with pytest.raises(UsageError, match=r"^lengths must be \(T, 6\) metres") as err:
            mc.forward_kinematics(bad, guess="rest")
        assert err.value.params == ("lengths",)
    # Integral floats (order=2.0) are taken, as the CLI takes --order 2.0.
    for setting in ({"max_iter": 2.5}, {"max_iter": True}, {"order": 2.5}, {"tol": 0}):
        with pytest.raises(UsageError, match=rf"^{next(iter(setting))} must"):
            mc.forward_kinematics(L, **setting)
    # numpy scalars are numbers: the same result as Python ones.
    a = mc.forward_kinematics(L, order=np.int64(2), tol=np.float32(1e-10))
    b = mc.forward_kinematics(L, order=2, tol=float(np.float32(1e-10)))
    np.testing.assert_array_equal(a.pose, b.pose)
    solver = mc.FKSolver(g)
    for bad in (0.05, L[0][:5], np.r_[L[0], 1.0], L[:2], "abc"):
        with pytest.raises(UsageError, match=r"^lengths must be"):
            solver.step(bad)
    assert solver.step(list(L[0])).status == "converged"


def test_a_track_built_from_arrays_must_agree_with_itself():
    from masticate_cli.errors import BadDataError, UsageError
    from masticate_cli.resources import sample_track
    from masticate_cli.track import MarkerTrack

    tr = mc.read_markers(sample_track())
    cases = {
        "rate_hz 500 disagrees with the times": (tr.time_s, tr.rate_hz * 2, BadDataError),
        "not strictly increasing": (tr.time_s[::-1].copy(), tr.rate_hz, BadDataError),
        r"track.xyz must be \(T, M, 3\)": (tr.time_s[:-5], tr.rate_hz, UsageError),
    }
    for words, (time_s, rate_hz, error) in cases.items():
        with pytest.raises(error, match=words):
            mc.markers_to_poses(MarkerTrack(time_s, tr.names, tr.xyz, rate_hz, "<arrays>"), None)
    with pytest.raises(UsageError, match=r"^track must be a MarkerTrack"):
        mc.markers_to_poses(tr.xyz, None)


def test_a_stage_names_an_unknown_option_and_checks_ranges_before_files(tmp_path):
    from masticate_cli.errors import UsageError

    with pytest.raises(UsageError, match=r"^unknown option.s. maxiter; FKOptions has order"):
        mc.stages.fk.run(None, tmp_path / "fk.parquet", maxiter=5)
    with pytest.raises(UsageError, match=r"^options must be a FKOptions, got dict"):
        mc.stages.fk.run(None, tmp_path / "fk.parquet", options={"order": 2})
    with pytest.raises(UsageError, match=r"^harmonics_k must be a whole number"):
        mc.stages.harmonics.run(tmp_path / "missing.parquet", tmp_path / "h.parquet", harmonics_k=0)
    assert list(tmp_path.iterdir()) == []
