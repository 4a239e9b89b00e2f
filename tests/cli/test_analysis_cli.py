"""mastic rom, cycles, helical, precision, the harmonics window and the analysis figures."""

import numpy as np
import pandas as pd
import pytest

from masticate_cli.synth import INCISOR_LAB_MM, MANDIBLE_MARKERS, SKULL_MARKERS

from ..core.chewing_motion import RATE_HZ, chewing, write_pose
from .conftest import one_line_error

PERIODS = [0.7, 0.9, 0.8, 1.0, 0.65]
AMPLITUDES = [15.0, 10.0, 18.0, 12.0, 16.0]
LATERALS = [3.0, -2.0, 4.0, 2.5, -3.0]
CYCLE_COLUMNS = [
    "cycle",
    "start_s",
    "peak_s",
    "end_s",
    "duration_s",
    "opening_mm",
    "lateral_mm",
    "opening_speed_mm_s",
    "closing_speed_mm_s",
    "frontal_area_mm2",
    "flags",
]
ROM_COLUMNS = [
    "max_opening_mm",
    "protrusion_mm",
    "retrusion_mm",
    "laterotrusion_l_mm",
    "laterotrusion_r_mm",
    "deviation_at_max_opening_mm",
]
FHA_COLUMNS = ["start_s", "end_s", "angle_deg", "translation_mm"]
FHA_COLUMNS += ["n_x", "n_y", "n_z", "p_x_mm", "p_y_mm", "p_z_mm"]


@pytest.fixture
def chewing_pose(tmp_path):
    t, pose, _ = chewing(PERIODS, AMPLITUDES, LATERALS)
    return write_pose(tmp_path / "chew.csv", t, pose)


def read(path):
    return pd.read_csv(path, comment="#", keep_default_na=False, na_values=[""])


def test_rom_cycles_and_helical_write_their_columns(run, tmp_path, chewing_pose):
    assert run("rom", chewing_pose, "-o", tmp_path / "rom.csv").exit_code == 0
    rom = read(tmp_path / "rom.csv")
    assert list(rom.columns) == ROM_COLUMNS and len(rom) == 1
    assert rom.max_opening_mm[0] == pytest.approx(max(AMPLITUDES), abs=1e-6)
    args = ("-o", tmp_path / "c.csv", "--summary", tmp_path / "s.csv")
    assert run("cycles", chewing_pose, *args).exit_code == 0
    cycles = read(tmp_path / "c.csv")
    assert list(cycles.columns) == CYCLE_COLUMNS and len(cycles) == len(PERIODS)
    assert list(read(tmp_path / "s.csv").columns) == [
        "cycles",
        "flagged",
        "frequency_hz",
        "duration_cv",
    ]
    args = ("-o", tmp_path / "fha.parquet", "--summary", tmp_path / "axis.csv")
    result = run("helical", chewing_pose, *args)
    assert result.exit_code == 0, result.stderr
    fha = pd.read_parquet(tmp_path / "fha.parquet")
    assert list(fha.columns) == FHA_COLUMNS and (fha.angle_deg >= 5).all()
    axis = read(tmp_path / "axis.csv")
    assert list(axis["axis"]) == ["mean", "hinge"]
    assert np.isnan(axis.rms_residual_mm[0]) and axis.rms_residual_mm[1] >= 0


def test_rom_reads_a_landmarks_table(run, tmp_path, chewing_pose):
    t = pd.read_csv(chewing_pose).time_s.to_numpy()
    phase = 2 * np.pi * t / t[-1]
    glide = 6.0 * (1 - np.cos(phase)) / 2  # mm: out 6 and back, once
    lm = pd.DataFrame({"time_s": t})
    for name, x in (("condyle_l", glide), ("condyle_r", 0.5 * glide)):
        lm[f"{name}_x_mm"] = -90.0 + x
        lm[f"{name}_y_mm"] = 50.0 if name.endswith("l") else -50.0
        lm[f"{name}_z_mm"] = 20.0 - 0.7 * x
    lm["valid"] = True
    lm.to_parquet(tmp_path / "lm.parquet")
    out = tmp_path / "rom.csv"
    assert (
        run("rom", chewing_pose, "--landmarks", tmp_path / "lm.parquet", "-o", out).exit_code == 0
    )
    rom = read(out)
    # Out and back along (1, 0, -0.7): twice the largest displacement (as sampled).
    reach = glide.max() * np.hypot(1.0, 0.7)
    assert rom.condyle_l_path_mm[0] == pytest.approx(2 * reach, rel=1e-6)
    assert rom.condyle_l_max_displacement_mm[0] == pytest.approx(reach, rel=1e-6)
    assert rom.condyle_r_path_mm[0] == pytest.approx(reach, rel=1e-6)
    # Another trial's table (cut short, or shifted in time) is refused, not read.
    for other in (lm.iloc[: len(lm) // 2], lm.assign(time_s=lm.time_s + 10.0)):
        other.to_parquet(tmp_path / "other.parquet")
        args = ("rom", chewing_pose, "--landmarks", tmp_path / "other.parquet", "-o", out)
        line = one_line_error(run(*args), 1)
        assert "are not those of" in line


@pytest.mark.parametrize("command", ["rom", "cycles", "helical"])
def test_a_pose_table_without_valid_frames_is_exit_1_and_writes_nothing(run, tmp_path, command):
    t, pose, _ = chewing(PERIODS, AMPLITUDES, LATERALS)
    path = write_pose(tmp_path / "p.csv", t, pose, valid=np.zeros(len(t), bool))
    line = one_line_error(run(command, path, "-o", tmp_path / "out.csv"), 1)
    assert "no valid frame" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv"]


def still_pose(tmp_path, n=600):
    rng = np.random.default_rng(0)
    pose = rng.normal(0, 5e-5, (n, 6))
    return write_pose(tmp_path / "still.csv", np.arange(n) / RATE_HZ, pose)


def test_cycles_without_chewing_says_so(run, tmp_path):
    path = still_pose(tmp_path)
    line = one_line_error(run("cycles", path, "-o", tmp_path / "c.csv"), 1)
    assert "no chewing" in line and str(path) in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["still.csv"]


def test_helical_on_a_jaw_that_never_turns_enough(run, tmp_path):
    path = still_pose(tmp_path)
    line = one_line_error(run("helical", path, "-o", tmp_path / "f.parquet"), 1)
    assert "never rotates 5 deg" in line
    one_line_error(run("helical", path, "-o", tmp_path / "f.parquet", "--min-angle-deg", "0"), 2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["still.csv"]


def marker_track(path, n, *, noise_mm, opening_mm=0.0):
    """A head-fixed marker track: the skull still, the mandible dropping by ``opening_mm``."""
    rng = np.random.default_rng(1)
    t = np.arange(n) / RATE_HZ
    df = pd.DataFrame({"time_s": t})
    drop = opening_mm * np.clip((t - 1.0) / 1.0, 0, 1)
    for markers, moves in ((SKULL_MARKERS, False), (MANDIBLE_MARKERS, True)):
        for name, xyz in markers.items():
            for k, axis in enumerate("xyz"):
                value = INCISOR_LAB_MM[k] + xyz[k] - (drop if moves and axis == "z" else 0)
                df[f"{name}_{axis}"] = value + rng.normal(0, noise_mm, n)
    df.to_csv(path, index=False, float_format="%.6f")
    return path


def test_precision_reports_the_noise_floor_and_winters_cutoff(run, tmp_path):
    rest = marker_track(tmp_path / "rest.csv", 750, noise_mm=0.05)
    moving = marker_track(tmp_path / "move.csv", 750, noise_mm=0.05, opening_mm=10.0)
    out = tmp_path / "noise.csv"
    result = run("precision", rest, "--movement", moving, "-o", out)
    assert result.exit_code == 0, result.stderr
    noise = read(out).set_index("quantity")
    for axis in ("x", "y", "z", "gamma", "beta", "alpha"):
        row = noise.loc[f"noise_{axis}"]
        assert 0 < row.ci_low < row.value < row.ci_high
    # Raw markers: white noise of 0.05 mm per coordinate is 0.05 sqrt(3) mm in 3D.
    jitter = noise[noise.index.str.startswith("jitter_")].value
    assert len(jitter) == 8
    np.testing.assert_allclose(jitter, 0.05 * np.sqrt(3), rtol=0.1)
    assert "Winter" in noise.loc["cutoff", "method"] and noise.loc["cutoff", "unit"] == "Hz"


def test_precision_refuses_a_rest_trial_that_moves(run, tmp_path):
    moving = marker_track(tmp_path / "move.csv", 750, noise_mm=0.05, opening_mm=10.0)
    line = one_line_error(run("precision", moving, "-o", tmp_path / "n.csv"), 1)
    assert "not still" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["move.csv"]


def lengths_table(path, muscles, *, f0=1.2, rest_s=0.8, chew_s=4.0):
    """Lengths at rest, then each muscle a pure raised cosine of f0: a 1-harmonic series."""
    t = np.arange(0, rest_s + chew_s + rest_s, 1 / RATE_HZ)
    chew = (t >= rest_s) & (t < rest_s + chew_s)
    wave = np.where(chew, (1 - np.cos(2 * np.pi * f0 * (t - rest_s))) / 2, 0.0)
    df = pd.DataFrame({"time_s": t})
    for k, m in enumerate(muscles):
        df[f"{m}_mm"] = 40.0 + 10 * k + (2.0 + k) * wave
    df.to_parquet(path)
    return path


def test_harmonics_fit_the_chewing_part_not_the_rest(run, tmp_path, jaw):
    lengths = lengths_table(tmp_path / "l.parquet", jaw.muscles)
    assert run("harmonics", lengths, "-o", tmp_path / "h.csv").exit_code == 0
    chewing_only = read(tmp_path / "h.csv")
    np.testing.assert_allclose(chewing_only.r2, 1.0, atol=1e-3)
    np.testing.assert_allclose(chewing_only.f0_hz, 1.2, rtol=2e-3)
    np.testing.assert_allclose(chewing_only.a1_mm, (2.0 + np.arange(6)) / 2, rtol=0.02)
    out = tmp_path / "whole.csv"
    assert run("harmonics", lengths, "-o", out, "--whole-recording").exit_code == 0
    assert (read(out).r2 < 0.95).all()


def test_the_analysis_figures(run, tmp_path, chewing_pose):
    pytest.importorskip("matplotlib")
    assert run("plot", "envelope", chewing_pose, "-o", tmp_path / "e.png").exit_code == 0
    fha, axis = tmp_path / "f.parquet", tmp_path / "a.csv"
    assert run("helical", chewing_pose, "-o", fha, "--summary", axis).exit_code == 0
    result = run("plot", "fha", fha, "--summary", axis, "-o", tmp_path / "f.png")
    assert result.exit_code == 0, result.stderr
    t = pd.read_csv(chewing_pose).time_s
    lm = pd.DataFrame({"time_s": t, "condyle_l_x_mm": t, "condyle_l_y_mm": 50.0})
    lm["condyle_l_z_mm"] = -t
    lm.to_csv(tmp_path / "lm.csv", index=False)
    assert run("plot", "condyles", tmp_path / "lm.csv", "-o", tmp_path / "c.png").exit_code == 0
    for name in ("e.png", "f.png", "c.png"):
        assert (tmp_path / name).stat().st_size > 1000


def test_a_landmarks_table_without_valid_frames_draws_nothing(run, tmp_path, chewing_pose):
    t = pd.read_csv(chewing_pose).time_s
    lm = pd.DataFrame({"time_s": t, "condyle_l_x_mm": t, "condyle_l_y_mm": 50.0})
    lm["condyle_l_z_mm"] = -t
    lm["valid"] = False
    lm.to_csv(tmp_path / "lm.csv", index=False)
    line = one_line_error(run("plot", "condyles", tmp_path / "lm.csv", "-o", tmp_path / "c.png"), 1)
    assert "no valid frame" in line and not (tmp_path / "c.png").exists()
