"""mastic robot: C2 setpoints at the controller rate, feasibility against actuator limits,
--fit time scaling; checked against analytic sinusoids and finite differences of the
written files, never against the code's own earlier output."""

import math
import re

import numpy as np
import pandas as pd
import pytest

from masticate_cli.errors import GeometryError, UsageError
from masticate_cli.formats.tables import read_metadata
from masticate_cli.kinematics.geometry import parse_geometry
from masticate_cli.resources import data_path, default_config_text
from masticate_cli.robot.setpoints import SplineMotion
from masticate_cli.stages.robot import run as robot

from .conftest import REPO, one_line_error

EXAMPLE = REPO / "configs" / "robot_linear_actuators.toml"


def write_config(tmp_path, actuators: str, name="robot.toml"):
    path = tmp_path / name
    path.write_text(default_config_text() + "\n" + actuators)
    return path


def sinusoid_lengths(tmp_path, jaw, *, amp_mm, f_hz=1.0, rate_hz=250.0, cycles=3, mean_mm=60.0):
    """A lengths table with L_i = mean + A_i sin(2 pi f t), sampled at rate_hz."""
    t = np.arange(int(cycles / f_hz * rate_hz) + 1) / rate_hz
    df = pd.DataFrame({"time_s": t})
    for m, a in zip(jaw.muscles, amp_mm, strict=True):
        df[f"{m}_mm"] = mean_mm + a * np.sin(2 * np.pi * f_hz * t)
    path = tmp_path / "sine.csv"
    df.to_csv(path, index=False)
    return path


def read_setpoints(path):
    return pd.read_csv(path, comment="#")


# ---------------------------------------------------------------- config


def test_actuator_limits_shared_then_overridden_per_muscle(jaw):
    g = parse_geometry(
        default_config_text()
        + "\n[actuators]\nlength_mm = [20.0, 120.0]\nspeed_mm_s = 80.0\naccel_mm_s2 = 2000\n"
        "[actuators.temporalis_l]\nspeed_mm_s = 60.0\nlength_mm = [80, 110]\n"
    )
    a = g.actuators
    i = jaw.muscles.index("temporalis_l")
    assert a.speed[i] == pytest.approx(0.060) and a.length[i] == pytest.approx([0.080, 0.110])
    others = [k for k in range(6) if k != i]
    assert np.allclose(a.speed[others], 0.080) and np.allclose(a.accel, 2.0)
    assert np.allclose(a.length[others], [0.020, 0.120])
    assert jaw.actuators is None  # the default jaw has no actuators


@pytest.mark.parametrize(
    "table, words",
    [
        ("[actuators]\nlength_mm = [50.0, 40.0]\n", "min < max"),
        ("[actuators]\nlength_mm = [40.0, 40.0]\n", "min < max"),
        ("[actuators]\nspeed_mm_s = -5.0\n", "positive"),
        ("[actuators]\naccel_mm_s2 = 0\n", "positive"),
        ("[actuators]\nspeed_mm_s = nan\n", "positive"),
        ("[actuators]\nspeed_mm_s = inf\n", "positive"),
        ("[actuators]\nspeed_mm_s = true\n", "positive"),
        ("[actuators]\nspeed_mm_s = '25'\n", "positive"),
        ("[actuators]\nlength_mm = [1.0]\n", "2 numbers"),
        ("[actuators]\nstroke_mm = 20\n", "'stroke_mm'"),
        ("[actuators.masseter_l]\nspeed = 20\n", "'speed'"),
        ("[actuators.masseter_l]\nspeed_mm_s = 0\n", "masseter_l"),
        ("actuators = 3\n", "table"),
    ],
)
def test_bad_actuator_table_is_a_config_error_naming_the_key(table, words):
    # a top-level key must come before the config's tables
    text = (
        table + default_config_text()
        if table.startswith("actuators =")
        else (default_config_text() + "\n" + table)
    )
    with pytest.raises(GeometryError) as info:
        parse_geometry(text, origin="c.toml")
    assert "c.toml" in str(info.value) and words in str(info.value)


def test_actuator_table_naming_an_unknown_muscle_is_usage_error_exit_2(run, tmp_path):
    with pytest.raises(UsageError, match="digastric"):
        parse_geometry(default_config_text() + "\n[actuators.digastric]\nspeed_mm_s = 5\n")
    cfg = write_config(tmp_path, "[actuators.digastric]\nspeed_mm_s = 5\n")
    line = one_line_error(run("robot", "-c", cfg, "-o", tmp_path / "s.csv"), 2)
    assert "digastric" in line
    assert not (tmp_path / "s.csv").exists()


def test_bad_config_value_is_exit_1_through_the_command(run, tmp_path):
    cfg = write_config(tmp_path, "[actuators]\nspeed_mm_s = -1\n")
    line = one_line_error(run("robot", "-c", cfg, "-o", tmp_path / "s.csv"), 1)
    assert "speed_mm_s" in line and not (tmp_path / "s.csv").exists()


# ---------------------------------------------------------------- time scale


@pytest.mark.parametrize(
    "v_lim, a_lim, binds",
    [(20.0, 1e6, "speed"), (1e6, 200.0, "accel"), (1e6, 1e6, None)],
)
def test_time_scale_matches_the_analytic_value_for_a_sinusoid(tmp_path, jaw, v_lim, a_lim, binds):
    f_hz = 1.5
    amp = np.array([2.0, 3.0, 5.0, 4.0, 1.0, 2.5])
    lengths = sinusoid_lengths(tmp_path, jaw, amp_mm=amp, f_hz=f_hz)
    cfg = write_config(tmp_path, f"[actuators]\nspeed_mm_s = {v_lim}\naccel_mm_s2 = {a_lim}\n")
    w = 2 * np.pi * f_hz
    v_max, a_max = w * amp.max(), w**2 * amp.max()  # L = A sin(wt): v = wA, a = w^2 A
    k = max(1.0, v_max / v_lim, math.sqrt(a_max / a_lim))

    plain = robot(lengths, tmp_path / "s1.csv", rate_hz=1000, config=cfg)
    slow = robot(lengths, tmp_path / "s2.csv", rate_hz=1000, config=cfg, fit=True)
    # The spline of a 1.5 Hz sine sampled at 250 Hz: derivatives to about 1e-4.
    assert slow.summary["time_scale"] == pytest.approx(k, rel=2e-4)
    assert plain.table.time_scale.iloc[0] == pytest.approx(k, rel=2e-4)
    assert (slow.table.time_scale == slow.table.time_scale.iloc[0]).all()
    assert plain.summary["applied_scale"] == 1.0
    assert plain.table.peak_speed_mm_s.max() == pytest.approx(v_max, rel=2e-4)
    assert plain.table.peak_accel_mm_s2.max() == pytest.approx(a_max, rel=2e-4)
    # slowed by k: speed / k, acceleration / k^2, duration k times longer
    assert slow.table.peak_speed_mm_s.max() == pytest.approx(v_max / k, rel=2e-4)
    assert slow.table.peak_accel_mm_s2.max() == pytest.approx(a_max / k**2, rel=2e-4)
    assert slow.summary["duration_s"] == pytest.approx(k * 2.0, abs=1e-3)  # 3 cycles at 1.5 Hz
    binding = slow.summary["binding"]
    if binds is None:
        assert k == 1.0 and slow.summary["time_scale"] == 1.0
    else:
        assert binding == {
            "muscle": jaw.muscles[2],
            "limit": binds,
            "ratio": pytest.approx(k, rel=2e-4),
        }


def test_harmonics_table_gives_the_exact_series_and_its_time_scale(tmp_path, jaw):
    """A hand-written one-harmonic table: mean + A cos(2 pi f t - 90 deg) = mean + A sin."""
    f_hz, amp = 1.25, np.array([1.0, 2.0, 3.0, 6.0, 2.0, 1.0])
    rows = [
        {"muscle": m, "f0_hz": f_hz, "mean_mm": 50.0 + i, "a1_mm": a, "phase1_deg": -90.0}
        for i, (m, a) in enumerate(zip(jaw.muscles, amp, strict=True))
    ]
    table = tmp_path / "harm.csv"
    pd.DataFrame(rows).to_csv(table, index=False)
    cfg = write_config(tmp_path, "[actuators]\nspeed_mm_s = 20.0\naccel_mm_s2 = 150.0\n")
    w = 2 * np.pi * f_hz
    k = max(1.0, w * 6.0 / 20.0, math.sqrt(w**2 * 6.0 / 150.0))
    rep = robot(table, tmp_path / "s.csv", rate_hz=500, config=cfg, cycles=3, fit=True)
    assert rep.summary["time_scale"] == pytest.approx(k, rel=1e-12)
    sp = read_setpoints(tmp_path / "s.csv")
    t = sp.time_s.to_numpy() / k  # back to the motion's own time
    for i, m in enumerate(jaw.muscles):
        assert np.abs(sp[f"{m}_mm"] - (50.0 + i + amp[i] * np.sin(w * t))).max() < 1e-9
        assert np.abs(sp[f"{m}_mm_s"] - amp[i] * w / k * np.cos(w * t)).max() < 1e-9
        assert np.abs(sp[f"{m}_mm_s2"] + amp[i] * w**2 / k**2 * np.sin(w * t)).max() < 1e-9
    assert sp.time_s.iloc[-1] == pytest.approx(3 / f_hz * k, abs=1 / 500)


# ---------------------------------------------------------------- written setpoints


def test_written_setpoints_respect_the_limits_by_finite_differences(run, tmp_path):
    out = tmp_path / "setpoints.csv"
    result = run("robot", "-c", EXAMPLE, "-o", out, "--rate-hz", 1000, "--fit")
    assert result.exit_code == 0, result.stderr
    sp = read_setpoints(out)
    t = sp.time_s.to_numpy()
    h = 1e-3
    assert np.allclose(np.diff(t), h)
    # A central difference is a mean of the derivative over [t - h, t + h] (and the second
    # difference a hat-weighted mean of the second derivative), so it cannot exceed the
    # true peak: the limits must hold for it up to rounding.
    L = sp[[c for c in sp.columns if c.endswith("_mm")]].to_numpy()
    v = (L[2:] - L[:-2]) / (2 * h)
    a = (L[2:] - 2 * L[1:-1] + L[:-2]) / h**2
    v_lim, a_lim = 25.0, 250.0
    assert np.abs(v).max() <= v_lim * (1 + 1e-6)
    assert np.abs(a).max() <= a_lim * (1 + 1e-6)
    # and k is the smallest: the binding limit is reached (to the discretisation)
    ratio = max(np.abs(v).max() / v_lim, math.sqrt(np.abs(a).max() / a_lim))
    assert ratio > 0.995
    # the speed and acceleration columns are the derivatives of the length columns
    V = sp[[c for c in sp.columns if c.endswith("_mm_s")]].to_numpy()
    A = sp[[c for c in sp.columns if c.endswith("_mm_s2")]].to_numpy()
    assert np.abs(v - V[1:-1]).max() < 1e-3 * v_lim
    assert np.abs(a - A[1:-1]).max() < 2e-2 * a_lim
    # the bundled track lasts 3.996 s; slowed, k times as long
    meta = read_metadata(out)
    k = meta["robot"]["time_scale"]
    assert k > 1 and t[-1] == pytest.approx(3.996 * k, abs=h)
    assert "binds" in result.stdout and meta["robot"]["binding"]["muscle"] in result.stdout


def test_interpolated_lengths_match_the_input_at_its_sample_times(run, tmp_path, jaw):
    """On the marker track's lengths, invalid frames included: the spline passes through
    every valid sample and bridges the invalid ones (and says so)."""
    lengths = tmp_path / "lengths.parquet"
    track = data_path("sample_tracks/chewing.csv")
    assert run("ik", track, "-o", lengths).exit_code == 0
    src = pd.read_parquet(lengths)
    result = run("robot", lengths, "-o", tmp_path / "s.parquet", "--rate-hz", 1000)
    assert result.exit_code == 0, result.stderr
    assert "bridged" in result.stderr and "50 invalid" in result.stderr
    sp = pd.read_parquet(tmp_path / "s.parquet")
    ok = src.valid.to_numpy()
    rows = np.rint(src.time_s.to_numpy()[ok] * 1000).astype(int)  # 250 Hz -> every 4th row
    assert np.allclose(sp.time_s.to_numpy()[rows], src.time_s.to_numpy()[ok], atol=1e-12)
    for m in jaw.muscles:
        col = f"{m}_mm"
        assert np.abs(sp[col].to_numpy()[rows] - src[col].to_numpy()[ok]).max() < 1e-6
    assert np.isfinite(sp.to_numpy(dtype=float)).all()
    assert read_metadata(tmp_path / "s.parquet")["robot"]["bridged_frames"] == 50


def test_spline_peaks_are_exact_for_a_cubic():
    """Between knots the spline is the cubic itself; its peak speed lies inside a piece."""
    t = np.linspace(0.0, 2.0, 9)
    L = (t**3 - 3 * t**2 + 2 * t)[:, None]  # speed 3t^2 - 6t + 2: |min| 1 at t = 1
    speed, accel = SplineMotion(t, L).peaks()
    assert speed[0] == pytest.approx(2.0, rel=1e-12)  # at the ends t = 0, 2
    assert accel[0] == pytest.approx(6.0, rel=1e-12)  # |6t - 6| at the ends
    L2 = (-(t**3) + 3 * t**2)[:, None]  # speed -3t^2 + 6t: peak 3 at t = 1, inside
    assert SplineMotion(t, L2).peaks()[0][0] == pytest.approx(3.0, rel=1e-12)


# ---------------------------------------------------------------- stroke


def test_stroke_violation_is_reported_with_its_first_time(run, tmp_path, jaw):
    """L = 60 + 4 sin(2 pi f t) crosses length_max = 62 first at t* = asin(1/2) / (2 pi f)."""
    f_hz, rate = 1.0, 1000.0
    lengths = sinusoid_lengths(tmp_path, jaw, amp_mm=[4.0] * 6, f_hz=f_hz)
    cfg = write_config(
        tmp_path,
        "[actuators]\nspeed_mm_s = 10.0\n[actuators.masseter_l]\nlength_mm = [50.0, 62.0]\n",
    )
    t_star = math.asin(0.5) / (2 * math.pi * f_hz)
    for fit in (False, True):
        extra = ("--fit",) if fit else ()
        rep = tmp_path / f"rep{fit}.csv"
        result = run("robot", lengths, "-c", cfg, "-o", tmp_path / "s.csv", "--report", rep, *extra)
        assert result.exit_code == 0, result.stderr
        df = pd.read_csv(rep, comment="#").set_index("muscle")
        assert df.time_scale.iloc[0] == pytest.approx(2 * math.pi * 4.0 / 10.0, rel=1e-3)
        k = df.time_scale.iloc[0] if fit else 1.0  # applied only with --fit
        # slowed by k, the crossing moves to k t*; found within one controller period
        stroke_lines = [ln for ln in result.stderr.splitlines() if "stroke" in ln]
        assert len(stroke_lines) == 1 and "masseter_l" in stroke_lines[0]
        t_warned = float(re.search(r"t = ([0-9.]+) s", stroke_lines[0]).group(1))
        assert k * t_star - 1e-4 <= t_warned < k * t_star + 1 / rate + 1e-4  # printed to 0.1 ms
        first = df.loc["masseter_l", "first_violation_s"]
        if fit:  # within the speed limit now: the stroke is the first (and only) violation
            assert k * t_star <= first < k * t_star + 1 / rate
            assert df.loc["masseter_l", "first_violation_limit"] == "length_max"
        else:  # at full speed the speed limit is exceeded from t = 0
            assert first == 0 and df.loc["masseter_l", "first_violation_limit"] == "speed"
        assert df.loc["masseter_l", "length_max_margin_pct"] == pytest.approx(-2 / 12 * 100)
        assert np.isnan(df.loc["masseter_r", "length_max_mm"])


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize("rate", ["0", "-100", "nan", "inf"])
def test_bad_rate_is_exit_2_before_anything_is_written(run, tmp_path, rate):
    line = one_line_error(
        run("robot", "-o", tmp_path / "s.csv", "--report", tmp_path / "r.csv", "--rate-hz", rate),
        2,
    )
    assert "--rate-hz" in line
    assert list(tmp_path.iterdir()) == []


def test_rate_too_high_to_write_is_exit_2(run, tmp_path):
    line = one_line_error(run("robot", "-o", tmp_path / "s.csv", "--rate-hz", 1e9), 2)
    assert "setpoints" in line and list(tmp_path.iterdir()) == []


def test_rate_below_the_input_needs_allow_downsample(run, tmp_path):
    out = tmp_path / "s.csv"
    line = one_line_error(run("robot", "-o", out, "--rate-hz", 100), 2)
    assert "--allow-downsample" in line and "250" in line and not out.exists()
    result = run("robot", "-o", out, "--rate-hz", 100, "--allow-downsample")
    assert result.exit_code == 0, result.stderr
    assert np.allclose(np.diff(read_setpoints(out).time_s), 0.01)


def test_fit_without_a_speed_or_accel_limit_is_exit_2(run, tmp_path):
    out = tmp_path / "s.csv"
    assert "nothing to fit" in one_line_error(run("robot", "-o", out, "--fit"), 2)
    cfg = write_config(tmp_path, "[actuators]\nlength_mm = [20.0, 120.0]\n")
    assert "nothing to fit" in one_line_error(run("robot", "-c", cfg, "-o", out, "--fit"), 2)
    assert not out.exists()


def test_harmonics_table_needs_cycles_and_lengths_table_refuses_them(run, tmp_path):
    harm = tmp_path / "h.csv"
    assert run("harmonics", "-o", harm, "--start-s", 1.0).exit_code == 0
    out = tmp_path / "s.csv"
    assert "--cycles" in one_line_error(run("robot", harm, "-o", out), 2)
    assert "--cycles" in one_line_error(run("robot", harm, "-o", out, "--cycles", 0), 2)
    assert "--cycles" in one_line_error(run("robot", "-o", out, "--cycles", 2), 2)
    assert not out.exists()
    result = run("robot", harm, "-o", out, "--cycles", 2, "--rate-hz", 200)
    assert result.exit_code == 0, result.stderr
    f0 = pd.read_csv(harm, comment="#").f0_hz.iloc[0]
    assert read_setpoints(out).time_s.iloc[-1] == pytest.approx(2 / f0, abs=1 / 200)


def test_nan_in_a_valid_row_is_bad_data(run, tmp_path, jaw):
    lengths = sinusoid_lengths(tmp_path, jaw, amp_mm=[1.0] * 6)
    df = pd.read_csv(lengths)
    df.loc[10, f"{jaw.muscles[0]}_mm"] = np.nan
    df.to_csv(lengths, index=False)
    line = one_line_error(run("robot", lengths, "-o", tmp_path / "s.csv"), 1)
    assert "row 10" in line and not (tmp_path / "s.csv").exists()


def test_output_equal_to_input_or_bad_extension_is_refused(run, tmp_path, jaw):
    lengths = sinusoid_lengths(tmp_path, jaw, amp_mm=[1.0] * 6)
    before = lengths.read_bytes()
    assert "input" in one_line_error(run("robot", lengths, "-o", lengths), 2)
    assert lengths.read_bytes() == before
    one_line_error(run("robot", lengths, "-o", tmp_path / "s.txt"), 2)
    one_line_error(run("robot", lengths, "-o", tmp_path / "s.csv", "--report", tmp_path / "r"), 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sine.csv"]


# ---------------------------------------------------------------- report, plot, run


def test_report_has_the_contract_columns_and_provenance(run, tmp_path):
    rep = tmp_path / "report.parquet"
    result = run("robot", "-c", EXAMPLE, "-o", tmp_path / "s.csv", "--report", rep)
    assert result.exit_code == 0, result.stderr
    df = pd.read_parquet(rep)
    for col in (
        "muscle",
        "min_mm",
        "max_mm",
        "peak_speed_mm_s",
        "peak_accel_mm_s2",
        "length_min_mm",
        "length_max_mm",
        "speed_limit_mm_s",
        "accel_limit_mm_s2",
        "length_min_margin_pct",
        "length_max_margin_pct",
        "speed_margin_pct",
        "accel_margin_pct",
        "first_violation_s",
        "time_scale",
    ):
        assert col in df.columns, col
    assert len(df) == 6 and df.time_scale.nunique() == 1
    # margins from the columns beside them
    assert np.allclose(df.speed_margin_pct, (1 - df.peak_speed_mm_s / df.speed_limit_mm_s) * 100)
    stroke = df.length_max_mm - df.length_min_mm
    assert np.allclose(df.length_max_margin_pct, (df.length_max_mm - df.max_mm) / stroke * 100)
    # unslowed, the bundled chewing is too fast for 25 mm/s: violations have a time
    over = df.peak_speed_mm_s > df.speed_limit_mm_s
    assert over.any() and df.first_violation_s[over].notna().all()
    assert "--fit" in result.stderr
    assert read_metadata(rep)["geometry"]["name"] == "human-jaw-linear-actuators"


def test_plot_robot_writes_a_png(run, tmp_path):
    pytest.importorskip("matplotlib")
    sp, rep, png = tmp_path / "s.csv", tmp_path / "r.csv", tmp_path / "robot.png"
    assert run("robot", "-c", EXAMPLE, "-o", sp, "--report", rep).exit_code == 0
    result = run("plot", "robot", sp, "--report", rep, "-o", png)
    assert result.exit_code == 0, result.stderr
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert run("plot", "robot", sp, "-o", tmp_path / "bare.png").exit_code == 0
    one_line_error(run("plot", "robot", sp, "-o", tmp_path / "robot.bmp"), 2)


def test_run_rate_hz_ends_with_setpoints_and_report(run, tmp_path):
    truth = data_path("sample_tracks/chewing_truth.csv")
    out = tmp_path / "out"
    result = run("run", truth, "-o", out, "-c", EXAMPLE, "--rate-hz", 500, "--no-figures")
    assert result.exit_code == 0, result.stderr
    sp = pd.read_parquet(out / "setpoints.parquet")
    rep = pd.read_csv(out / "robot_report.csv", comment="#")
    assert np.allclose(np.diff(sp.time_s), 1 / 500)
    assert (rep.peak_speed_mm_s <= rep.speed_limit_mm_s * (1 + 1e-9)).all()  # slowed to fit
    assert rep.time_scale.iloc[0] > 1 and "robot:" in result.stdout


def test_run_rate_hz_is_checked_before_anything_is_written(run, tmp_path):
    truth = data_path("sample_tracks/chewing_truth.csv")
    out = tmp_path / "out"
    one_line_error(run("run", truth, "-o", out, "-c", EXAMPLE, "--rate-hz", -1), 2)
    one_line_error(run("run", truth, "-o", out, "-c", EXAMPLE, "--rate-hz", 100), 2)
    assert not out.exists()
