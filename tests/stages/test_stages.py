"""The stages called as Python functions: their Reports and files against independent numbers.

Each stage is judged by something it does not compute itself: IK by the leg
lengths written out from Eq. 2 by hand, FK by the poses that made the lengths,
ingest by the noiseless truth of a synthetic recording, harmonics by a series
of known coefficients, run by IK of its own FK poses.
"""

import numpy as np
import pandas as pd
import pytest

from masticate_cli import stages
from masticate_cli.analysis.options import HarmonicsOptions
from masticate_cli.columns import POSE_COLUMNS, TIME, VALID, length_columns, pose_to_si
from masticate_cli.errors import UsageError
from masticate_cli.formats.tables import read_metadata, read_pose_table
from masticate_cli.kinematics.rotation import euler_to_matrix
from masticate_cli.options import FKOptions, IngestOptions
from masticate_cli.resources import default_pose_path, sample_track
from masticate_cli.synth import markerset_toml, synth_track


def hand_lengths(X, skull, mandible):
    """|p + R(angles) b_i - a_i| for every frame and muscle, metres (Eq. 1-2 written out)."""
    R = euler_to_matrix(X[:, 3:])  # (T, 3, 3)
    ends = X[:, None, :3] + np.einsum("tij,mj->tmi", R, mandible)
    return np.linalg.norm(ends - skull[None], axis=2)


@pytest.fixture(scope="module")
def truth():
    return read_pose_table(default_pose_path())


@pytest.fixture(scope="module")
def lengths_file(tmp_path_factory, truth):
    """The IK stage's lengths table of the bundled true poses, with its report."""
    out = tmp_path_factory.mktemp("ik") / "lengths.parquet"
    report = stages.ik.run(default_pose_path(), out, rates=False)
    return out, report


def test_ik_stage_writes_the_hand_computed_lengths_of_the_true_poses(jaw, truth, lengths_file):
    out, report = lengths_file
    df = pd.read_parquet(out)
    cols = length_columns(jaw.muscles)
    expected_mm = hand_lengths(truth.pose, jaw.skull, jaw.mandible) * 1000
    ok = truth.mask
    np.testing.assert_allclose(df[cols].to_numpy()[ok], expected_mm[ok], rtol=0, atol=1e-9)
    assert report.outputs == [out]
    s = report.summary
    assert s["frames"] == len(truth.time_s) == len(df)
    assert s["invalid_frames"] == int((~ok).sum())
    by_muscle = {r["muscle"]: r for r in s["muscles"]}
    for m, c in zip(jaw.muscles, cols, strict=True):
        assert by_muscle[m]["min_mm"] == pytest.approx(np.nanmin(expected_mm[ok][:, cols.index(c)]))
        assert by_muscle[m]["max_mm"] == pytest.approx(np.nanmax(expected_mm[ok][:, cols.index(c)]))
    # provenance records the options as given (asdict), the defaults filled in
    options = read_metadata(out)["options"]
    assert options["rates"] is False and options["config"] is None
    assert options["input"] == str(default_pose_path())


def test_fk_stage_with_previous_guess_recovers_the_poses_that_made_the_lengths(
    tmp_path, truth, lengths_file
):
    lengths, _ = lengths_file
    out = tmp_path / "fk.parquet"
    report = stages.fk.run(lengths, out, guess="previous", order=2)
    df = pd.read_parquet(out)
    ok = truth.mask
    assert df["status"][ok].eq("converged").all()
    X = pose_to_si(df[list(POSE_COLUMNS)].to_numpy())
    np.testing.assert_allclose(X[ok][:, :3], truth.pose[ok][:, :3], rtol=0, atol=1e-11)
    np.testing.assert_allclose(X[ok][:, 3:], truth.pose[ok][:, 3:], rtol=0, atol=1e-10)
    s = report.summary
    assert s["converged"] == int(ok.sum()) and s["frames"] == len(truth.time_s)
    assert s["settings"]["guess"] == "previous" and s["settings"]["order"] == 2
    assert s["residual_max_mm"] < 1e-6
    # warm starts: each frame starts from its neighbour, closer than the rest pose is
    cold = stages.fk.run(lengths, tmp_path / "rest.parquet", guess="rest", order=2)
    assert s["iterations_mean"] < cold.summary["iterations_mean"]
    meta = read_metadata(out)
    assert meta["options"]["guess"] == "previous" and meta["options"]["max_iter"] == 50
    assert meta["solver"]["guess"] == "previous"
    assert report.warnings == []


def test_fk_stage_takes_an_options_value_or_keywords_alike(tmp_path, lengths_file):
    lengths, _ = lengths_file
    a = stages.fk.run(lengths, tmp_path / "a.csv", FKOptions(guess="rest", order=5))
    b = stages.fk.run(lengths, tmp_path / "b.csv", FKOptions(guess="nn"), guess="rest", order=5)
    fa, fb = (
        pd.read_csv(tmp_path / "a.csv", comment="#"),
        pd.read_csv(tmp_path / "b.csv", comment="#"),
    )
    pd.testing.assert_frame_equal(fa, fb)
    assert a.summary["settings"]["order"] == b.summary["settings"]["order"] == 5


def test_fk_stage_warns_when_the_lengths_are_for_another_geometry(tmp_path, lengths_file):
    from masticate_cli.resources import default_config_text

    lengths, _ = lengths_file
    cfg = tmp_path / "moved.toml"  # the default jaw with one skull attachment 0.89 mm off
    text = default_config_text()
    assert "-58.89, 23.22, 38.08" in text
    cfg.write_text(text.replace("-58.89, 23.22, 38.08", "-58.0, 23.22, 38.08", 1))
    report = stages.fk.run(lengths, tmp_path / "fk.parquet", guess="rest", max_iter=3, config=cfg)
    assert any("lengths were computed for geometry" in w for w in report.warnings)


@pytest.mark.parametrize(
    ("option", "value", "param"),
    [("tol", 0.0, "tol"), ("max_iter", 0, "max_iter"), ("guess", "x", "guess"),
     ("stop", "x", "stop"), ("order", 9, "order"), ("threads", 0, "threads")],
)  # fmt: skip
def test_fk_stage_refuses_bad_options_by_their_python_name_before_writing(
    tmp_path, lengths_file, option, value, param
):
    lengths, _ = lengths_file
    out = tmp_path / "fk.parquet"
    with pytest.raises(UsageError) as info:
        stages.fk.run(lengths, out, **{option: value})
    assert str(info.value).startswith(f"{param} ")
    assert info.value.params == (param,)
    assert not out.exists()


def test_unknown_stage_option_is_a_usage_error_naming_it(tmp_path, lengths_file):
    with pytest.raises(UsageError, match=r"^unknown option\(s\) tolerance; FKOptions has") as err:
        stages.fk.run(lengths_file[0], tmp_path / "fk.parquet", tolerance=1e-9)
    assert err.value.params == ("tolerance",) and not (tmp_path / "fk.parquet").exists()


def test_ingest_stage_recovers_the_noiseless_truth_of_a_synthetic_recording(tmp_path, jaw):
    markers, true, mset = synth_track(
        "opening", jaw, seed=5, noise_mm=0, jitter_mm=0, dropouts=False
    )
    track, markerset = tmp_path / "t.csv", tmp_path / "m.toml"
    markers.to_csv(track, index=False)
    markerset.write_text(markerset_toml(mset))
    out = tmp_path / "pose.csv"
    report = stages.ingest.run(track, out, IngestOptions(markers=markerset, filter=False))
    got = pd.read_csv(out, comment="#")
    np.testing.assert_allclose(
        got[list(POSE_COLUMNS)].to_numpy(), true[list(POSE_COLUMNS)].to_numpy(), atol=1e-6
    )
    np.testing.assert_allclose(got[TIME], true[TIME], atol=1e-12)
    assert got[VALID].all()
    s = report.summary
    assert s["frames"] == len(true) and s["invalid_frames"] == 0
    assert not s["filter"]  # --no-filter: no filter settings
    assert s["mandible_rms_mm_max"] < 1e-6  # noiseless rigid clusters fit exactly
    meta = read_metadata(out)  # from the CSV's CSVW sidecar
    assert meta["options"]["filter"] is False
    assert meta["options"]["cutoff_hz"] == IngestOptions.cutoff_hz  # the default, recorded


def test_ingest_stage_filters_the_bundled_track_close_to_its_truth(tmp_path):
    out = tmp_path / "pose.parquet"
    report = stages.ingest.run(None, out)
    got = read_pose_table(out)
    true = read_pose_table(sample_track("chewing", truth=True))
    ok = got.mask & true.mask
    assert ok.mean() > 0.9
    err_mm = np.abs(got.pose[ok][:, :3] - true.pose[ok][:, :3]).max() * 1000
    assert err_mm < 1.0  # 0.2 mm marker noise, 7 Hz low-pass: well under a millimetre
    assert report.summary["filter"]["cutoff_hz"] == IngestOptions.cutoff_hz


def test_harmonics_stage_finds_the_coefficients_of_a_known_series(tmp_path, jaw):
    t = np.arange(0, 6, 1 / 200)
    f0, cols = 1.25, length_columns(jaw.muscles)
    mean = np.linspace(60, 85, 6)  # mm
    a1, a2 = np.linspace(1, 3, 6), np.linspace(0.2, 0.5, 6)
    ph1, ph2 = np.linspace(-1, 1, 6), np.linspace(0.3, -0.6, 6)
    y = (
        mean
        + a1 * np.cos(2 * np.pi * f0 * t[:, None] + ph1)
        + a2 * np.cos(2 * np.pi * 2 * f0 * t[:, None] + ph2)
    )
    src = tmp_path / "lengths.csv"
    pd.DataFrame({TIME: t, **dict(zip(cols, y.T, strict=True))}).to_csv(src, index=False)
    out, series = tmp_path / "h.csv", tmp_path / "series.csv"
    options = HarmonicsOptions(harmonics_k=3, resample_hz=100.0, resampled_path=series)
    report = stages.harmonics.run(src, out, options)
    h = pd.read_csv(out, comment="#")
    assert report.summary["estimated"] and report.summary["f0_hz"] == pytest.approx(f0, rel=1e-6)
    np.testing.assert_allclose(h["mean_mm"], mean, atol=1e-6)
    np.testing.assert_allclose(h["a1_mm"], a1, atol=1e-6)
    np.testing.assert_allclose(h["a2_mm"], a2, atol=1e-6)
    np.testing.assert_allclose(h["a3_mm"], 0, atol=1e-6)
    np.testing.assert_allclose(np.deg2rad(h["phase1_deg"]), ph1, atol=1e-6)
    np.testing.assert_allclose(h["r2"], 1, atol=1e-9)
    s = pd.read_csv(series, comment="#")
    ts = s[TIME].to_numpy()
    np.testing.assert_allclose(ts, np.arange(len(ts)) / 100.0)
    # One cycle of the fitted f0 at 100 Hz (f0 within 1e-6 of 1.25 Hz: 80 or 81 rows).
    assert len(ts) == int(np.ceil(1 / report.summary["f0_hz"] * 100))
    expect = (
        mean
        + a1 * np.cos(2 * np.pi * f0 * ts[:, None] + ph1)
        + a2 * np.cos(2 * np.pi * 2 * f0 * ts[:, None] + ph2)
    )
    np.testing.assert_allclose(s[cols].to_numpy(), expect, atol=1e-6)
    assert report.outputs == [out, series]


def test_harmonics_stage_names_both_window_ends(tmp_path):
    with pytest.raises(UsageError) as info:
        stages.harmonics.run(None, tmp_path / "h.csv", start_s=3.0, end_s=1.0)
    assert str(info.value) == "start_s 3 must be before end_s 1"
    msg = info.value.for_flags({"start_s": "--start-s", "end_s": "--end-s"})
    assert msg == "--start-s 3 must be before --end-s 1"
    assert not (tmp_path / "h.csv").exists()


def test_run_stage_fk_poses_give_back_its_lengths_and_follow_the_truth(tmp_path, jaw):
    out = tmp_path / "out"
    report = stages.run.run(sample_track("chewing"), out, figures=False)
    names = {p.name for p in report.outputs}
    expected = {"pose.parquet", "lengths.parquet", "muscle_summary.csv", "fk.parquet"}
    assert expected <= names and "harmonics.parquet" in names
    assert all(p.exists() for p in report.outputs)
    assert set(report.summary) >= {"ingest", "ik", "fk", "harmonics"}
    fk = pd.read_parquet(out / "fk.parquet")
    lengths = pd.read_parquet(out / "lengths.parquet")
    ok = fk["status"].eq("converged").to_numpy()
    assert ok.sum() == report.summary["fk"]["converged"] > 0.9 * len(fk)
    X = pose_to_si(fk[list(POSE_COLUMNS)].to_numpy())
    again_mm = hand_lengths(X[ok], jaw.skull, jaw.mandible) * 1000
    cols = length_columns(jaw.muscles)
    np.testing.assert_allclose(again_mm, lengths[cols].to_numpy()[ok], rtol=0, atol=1e-6)
    true = read_pose_table(sample_track("chewing", truth=True))
    both = ok & true.mask
    assert np.abs(X[both][:, :3] - true.pose[both][:, :3]).max() * 1000 < 1.0  # mm
    for name in ("pose.parquet", "lengths.parquet", "fk.parquet"):
        assert read_metadata(out / name)["command"] == "mastic run"


def test_run_stage_refuses_a_bad_tol_before_creating_its_folder(tmp_path):
    out = tmp_path / "never"
    with pytest.raises(UsageError, match=r"^tol must be a positive number"):
        stages.run.run(None, out, tol=-1.0)
    assert not out.exists()


def test_stages_are_modules_with_one_run_function():
    import masticate_cli as mc

    for name in stages.STAGES:
        module = getattr(mc.stages, name)
        assert module.__name__ == f"masticate_cli.stages.{name}"
        if name != "plot":  # plot: one function per figure
            assert callable(module.run)


def test_train_stage_checks_its_ranges_before_reading_the_config(tmp_path):
    # Several inputs wrong: the option is named first, and nothing is written.
    with pytest.raises(UsageError, match=r"^samples must be in 20\.\.") as err:
        stages.train.run(tmp_path / "m.npz", samples=3, config=tmp_path / "missing.toml")
    assert err.value.params == ("samples",) and list(tmp_path.iterdir()) == []
