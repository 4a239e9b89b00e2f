import numpy as np
import pandas as pd
import pytest

from masticate_cli.analysis.harmonics import fit_harmonics, muscle_summary
from masticate_cli.errors import BadDataError, UsageError
from masticate_cli.formats.tables import read_metadata
from masticate_cli.kinematics.ik import inverse_kinematics
from masticate_cli.track import PoseTable

from .conftest import one_line_error


def known_series(t, f0, means, amps, phases):
    k = np.arange(1, amps.shape[1] + 1)
    return means + np.sum(
        amps[None] * np.cos(2 * np.pi * f0 * k * t[:, None, None] + phases[None]), axis=-1
    )


def test_known_harmonics_are_recovered():
    rng = np.random.default_rng(0)
    t = np.arange(0, 6, 1 / 250)
    f0 = 1.37
    means = rng.uniform(0.03, 0.09, 6)
    amps = rng.uniform(0.5e-3, 4e-3, (6, 3)) * [1, 0.4, 0.15]
    phases = rng.uniform(-np.pi, np.pi, (6, 3))
    fit = fit_harmonics(t, known_series(t, f0, means, amps, phases), harmonics=3)
    assert fit.f0_hz == pytest.approx(f0, abs=1e-6)
    np.testing.assert_allclose(fit.mean, means, atol=1e-9)
    np.testing.assert_allclose(fit.amplitude, amps, atol=1e-8)
    np.testing.assert_allclose(np.angle(np.exp(1j * (fit.phase - phases))), 0, atol=1e-5)
    assert np.all(fit.r2 > 1 - 1e-10)


def test_given_frequency_is_used_as_given():
    t = np.arange(0, 4, 1 / 250)
    y = 0.05 + 0.002 * np.cos(2 * np.pi * 1.2 * t)[:, None]
    fit = fit_harmonics(t, y, harmonics=2, f0_hz=1.2)
    assert fit.f0_hz == 1.2 and not fit.f0_estimated
    np.testing.assert_allclose(fit.evaluate(t), y, atol=1e-12)


def test_white_noise_has_no_periodic_component_and_a_low_r2_at_a_given_f0():
    rng = np.random.default_rng(1)
    t = np.arange(0, 4, 1 / 250)
    y = rng.standard_normal((len(t), 6)) * 1e-3
    with pytest.raises(BadDataError, match="no periodic component"):
        fit_harmonics(t, y)
    assert np.all(fit_harmonics(t, y, f0_hz=1.2).r2 < 0.05)


def test_a_constant_signal_has_no_periodic_component_and_no_r2():
    t = np.arange(0, 4, 1 / 250)
    y = np.full((len(t), 6), 0.05)
    with pytest.raises(BadDataError, match="no periodic component"):
        fit_harmonics(t, y)
    fit = fit_harmonics(t, y, f0_hz=1.2)
    assert np.all(np.isnan(fit.r2))
    np.testing.assert_allclose(fit.amplitude, 0, atol=1e-15)


def test_a_window_shorter_than_two_periods_is_refused():
    t = np.arange(0, 0.8, 1 / 250)
    y = 0.05 + 0.002 * np.cos(2 * np.pi * 1.2 * t)[:, None] * np.ones(6)
    with pytest.raises(BadDataError, match="shorter than 2 periods"):
        fit_harmonics(t, y, f0_hz=1.2)
    with pytest.raises(BadDataError, match="shorter than 2 periods"):
        fit_harmonics(t, y)  # f0 estimated from the window itself: still too short


def test_harmonics_at_or_above_nyquist_are_a_usage_error():
    t = np.arange(0, 4, 1 / 250)
    y = 0.05 + 0.002 * np.cos(2 * np.pi * 1.2 * t)[:, None] * np.ones(6)
    with pytest.raises(UsageError, match="Nyquist"):
        fit_harmonics(t, y, harmonics=4, f0_hz=40.0)  # 4 x 40 Hz >= 125 Hz
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(UsageError, match=r"^f0_hz must be a positive number"):
            fit_harmonics(t, y, f0_hz=bad)


def test_muscle_summary_ranks_ranges_as_measured(jaw):
    t = np.arange(0, 2, 1 / 250)
    X = np.zeros((len(t), 6))
    X[:, 4] = np.deg2rad(25) * (0.5 - 0.5 * np.cos(2 * np.pi * t))  # opening
    res = inverse_kinematics(PoseTable(t, X, None, "x", {}), jaw)
    rows = muscle_summary(res, jaw)
    ranges = [r["range_mm"] for r in rows]
    assert ranges == sorted(ranges, reverse=True) and [r["rank"] for r in rows] == list(range(1, 7))
    L = res.lengths * 1000
    for r in rows:
        k = jaw.muscles.index(r["muscle"])
        assert r["range_mm"] == pytest.approx(np.ptp(L[:, k]))
        assert r["range_pct"] == pytest.approx(
            100 * np.ptp(L[:, k]) / (jaw.rest_lengths()[k] * 1000)
        )


def test_harmonics_command_writes_the_contract_table_and_a_series(run, tmp_path):
    out = tmp_path / "fit.parquet"
    result = run(
        "harmonics",
        "-o",
        out,
        "--harmonics",
        3,
        "--start-s",
        1.0,
        "--resample-hz",
        100,
        "--cycles",
        2,
    )
    assert result.exit_code == 0, result.stderr
    df = pd.read_parquet(out)
    assert list(df.columns[:5]) == ["muscle", "f0_hz", "mean_mm", "r2", "rms_mm"]
    assert {"a1_mm", "phase1_deg", "a3_mm", "phase3_deg"} <= set(df.columns)
    assert df.f0_hz.iloc[0] == pytest.approx(1.25, abs=0.01)  # the sample track's chewing rate
    assert (df.r2 > 0.99).all()
    series = pd.read_parquet(tmp_path / "fit_series.parquet")
    assert len(series) == int(np.ceil(2 / df.f0_hz.iloc[0] * 100))
    assert read_metadata(out)["harmonics"]["f0_estimated"] is True


def test_harmonics_bad_k_is_exit_2(run, tmp_path):
    assert run("harmonics", "-o", tmp_path / "f.parquet", "--harmonics", 0).exit_code == 2


@pytest.mark.parametrize(
    "args",
    [("--resample-hz", "-5"), ("--resample-hz", "nan"), ("--resample-hz", "10", "--cycles", "0")],
)
def test_bad_series_options_leave_no_file(run, tmp_path, args):
    out = tmp_path / "h.parquet"
    one_line_error(run("harmonics", "-o", out, *args), 2)
    assert list(tmp_path.iterdir()) == []


def test_series_in_a_missing_folder_leaves_no_file(run, tmp_path):
    out = tmp_path / "h.parquet"
    args = ("--resample-hz", "100", "--series", tmp_path / "missing" / "s.parquet")
    one_line_error(run("harmonics", "-o", out, *args), 1)
    assert list(tmp_path.iterdir()) == []
