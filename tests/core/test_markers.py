"""`mastic markers`: what a recording holds, and the marker-set template."""

import tomllib

import numpy as np
import pytest

from masticate_cli.columns import POSE_COLUMNS
from masticate_cli.motion.ingest import read_track, track_to_poses
from masticate_cli.motion.markers import marker_table, recording_summary
from masticate_cli.resources import data_path
from masticate_cli.synth import markerset_toml

from .c3d_files import write_c3d
from .conftest import one_line_error
from .recordings import DATA, MANDIBLE, SKULL, jaw_recording

RATE = 100.0
N = 200
GAPS = {"FH2": [(0, 4), (50, 7)], "CH3": [(120, 30)], "CH4": [(190, 10)]}  # start, end, middle


def _track_csv(tmp_path):
    rec = jaw_recording(RATE, N, gaps=GAPS)
    path = tmp_path / "rec.csv"
    rec.csv().to_csv(path, index=False, float_format="%.17g")
    return path, rec


def test_seen_percent_and_longest_gap_match_the_gaps_put_in_the_data(tmp_path):
    path, rec = _track_csv(tmp_path)
    table = marker_table(read_track(path)).set_index("marker")
    for name in rec.names:
        runs = [n for _, n in GAPS.get(name, [])]
        assert table.seen_pct[name] == pytest.approx(100.0 * (N - sum(runs)) / N, abs=1e-12)
        assert table.longest_gap_s[name] == pytest.approx(max(runs, default=0) / RATE, abs=1e-12)
    assert table.seen_pct["FH2"] == 94.5 and table.longest_gap_s["CH3"] == pytest.approx(0.3)


def test_summary_gives_format_rate_frames_duration_units(tmp_path):
    s = recording_summary(read_track(DATA / "qualisys_style.trc"))
    assert (s["format"], s["units"], s["rate_hz"], s["frames"]) == ("TRC", "m", 120.0, 180)
    assert s["duration_s"] == 1.5 and s["start_s"] == -0.5 and s["rate_source"] == "DataRate"


def test_markers_command_prints_the_numbers(run, tmp_path):
    path, _ = _track_csv(tmp_path)
    result = run("markers", path)
    assert result.exit_code == 0, result.stderr
    out = result.stdout
    assert "CSV, units mm, 100 Hz (time column), 200 frames, 2.000 s" in out
    rows = {ln.split()[0]: ln.split()[1:] for ln in out.splitlines()[3:]}
    assert rows["FH2"][:2] == ["94.5", "0.070"] and rows["CH3"][:2] == ["85.0", "0.300"]
    assert rows["CH4"][:2] == ["95.0", "0.100"] and rows["FH1"][:2] == ["100.0", "0.000"]


def test_markers_command_on_a_c3d_shows_storage_first_frame_and_analogs(run, tmp_path):
    rec = jaw_recording(RATE, 50, gaps={"CH1": [(10, 5)]})
    path = write_c3d(
        tmp_path / "t.c3d",
        [f"S1:{n}" for n in rec.names],
        rec.xyz_mm,
        RATE,
        first_frame=31,
        analog_channels=3,
    )
    result = run("markers", path)
    assert result.exit_code == 0, result.stderr
    assert "C3D (float storage), units mm, 100 Hz (POINT:RATE), 50 frames, 0.500 s" in result.stdout
    assert "first frame in the file: 31" in result.stdout
    assert "3 analog channels ignored" in result.stdout
    assert "S1:CH1" in result.stdout and "90.0" in result.stdout


def test_template_lists_every_label_and_once_sorted_ingests(run, tmp_path):
    trc = DATA / "vicon_style.trc"
    template = tmp_path / "set.toml"
    result = run("markers", trc, "--template", template)
    assert result.exit_code == 0, result.stderr
    doc = tomllib.loads(template.read_text())
    labels = read_track(trc).names
    assert doc["skull"] == [] and doc["mandible"] == labels
    assert doc["rest_s"] == [2.5, 2.9] and doc["incisor_mm"] == [0.0, 0.0, 0.0]
    # The user sorts it: head markers to skull, the IP measured.
    text = template.read_text()
    skull = [f"Jaw:{n}" for n in SKULL]
    for label in skull:
        text = text.replace(f'    "{label}",\n', "")
    text = text.replace("skull = []", f"skull = {skull!r}".replace("'", '"'))
    text = text.replace("incisor_mm = [0.0, 0.0, 0.0]", "incisor_mm = [150.0, 40.0, 1250.0]")
    template.write_text(text)
    out = tmp_path / "pose.csv"
    result = run("ingest", trc, "--markers", template, "-o", out, "--no-filter")
    assert result.exit_code == 0, result.stderr
    # The sorted template gives the pose of the marker set written by hand.
    hand = tmp_path / "hand.toml"
    mset = {"skull": list(SKULL), "mandible": list(MANDIBLE), "rest_s": [2.5, 2.9]}
    hand.write_text(markerset_toml({**mset, "incisor_mm": [150.0, 40.0, 1250.0]}))
    a = track_to_poses(trc, markers=hand, filter=False).table[list(POSE_COLUMNS)].to_numpy()
    b = track_to_poses(trc, markers=template, filter=False).table[list(POSE_COLUMNS)].to_numpy()
    np.testing.assert_array_equal(a, b)


def test_template_quotes_labels_toml_needs_escaped(tmp_path):
    rec = jaw_recording(RATE, 50)
    rec.names[0] = 'odd "name" \\ é'
    path = tmp_path / "odd.csv"
    rec.csv().to_csv(path, index=False)
    from masticate_cli.stages.markers import run as markers

    markers(path, template=tmp_path / "t.toml")
    assert tomllib.loads((tmp_path / "t.toml").read_text())["mandible"][0] == 'odd "name" \\ é'


@pytest.mark.parametrize(
    "target, code, words",
    [
        ("/dev/null", 2, "not a regular file"),
        ("set.txt", 2, "use .toml"),
        ("missing/set.toml", 1, "does not exist"),
    ],
)
def test_template_target_refused_before_anything_is_read(run, tmp_path, target, code, words):
    target = target if target.startswith("/") else tmp_path / target
    line = one_line_error(run("markers", tmp_path / "absent.trc", "--template", target), code)
    assert words in line


def test_template_is_not_written_when_the_input_is_bad(run, tmp_path):
    bad = tmp_path / "bad.trc"
    bad.write_text("PathFileType\t4\n")
    template = tmp_path / "set.toml"
    one_line_error(run("markers", bad, "--template", template), 1)
    assert not template.exists()
    assert not list(tmp_path.glob(".set.toml*"))


def test_markers_with_no_argument_describes_the_bundled_track(run):
    result = run("markers")
    assert result.exit_code == 0, result.stderr
    assert str(data_path("sample_tracks/chewing.csv")) in result.stdout
    assert "FH4" in result.stdout and "1000 frames" in result.stdout


def test_markers_fps_must_be_positive(run):
    assert "--fps must be positive" in one_line_error(run("markers", "--fps", "-1"), 2)


def test_positions_are_the_mean_over_the_first_window_where_all_are_seen(tmp_path):
    path, rec = _track_csv(tmp_path)
    # FH2 is gone in frames 0-3: the first complete window starts at frame 4 and
    # runs to frame 49 (FH2 gone again from 50), longer than 0.4 s at 100 Hz.
    summary = recording_summary(read_track(path))
    t = rec.time_s
    assert summary["complete_windows_s"][0] == (t[4], t[49])
    assert summary["complete_windows_s"][1] == (t[57], t[119])
    assert summary["rest_window_s"] == (t[4], t[4] + 0.4)
    table = marker_table(read_track(path)).set_index("marker")
    rows = (t >= t[4]) & (t <= t[4] + 0.4)
    for m, name in enumerate(rec.names):
        expected = rec.xyz_mm[rows, m].mean(axis=0)
        got = table.loc[name, ["x_mm", "y_mm", "z_mm"]].to_numpy(dtype=float)
        np.testing.assert_allclose(got, expected, atol=1e-9)


def test_template_explains_every_key_and_its_rest_window_sees_every_marker(run, tmp_path):
    path, rec = _track_csv(tmp_path)
    template = tmp_path / "set.toml"
    result = run("markers", path, "--template", template)
    assert result.exit_code == 0, result.stderr
    assert "every marker seen: " in result.stdout
    text = template.read_text()
    doc = tomllib.loads(text)
    for key in ("skull", "mandible", "rest_s", "incisor_mm", "skull_axes"):
        assert f"# {key}:" in text, key
    assert doc["rest_s"][0] == rec.time_s[4]
    # The Y-up example is a valid, right-handed set of skull axes.
    example = next(ln for ln in text.splitlines() if ln.startswith("# skull_axes = "))
    axes = np.array(tomllib.loads(example[2:])["skull_axes"])
    assert np.allclose(axes @ axes.T, np.eye(3)) and np.isclose(np.linalg.det(axes), 1.0)
    assert (axes[2] == [0, 1, 0]).all()  # z (superior) is the lab's Y
    # Sorted, it runs: the rest window sees every marker (FH2 is missing at the start).
    text = text.replace("skull = []", f"skull = {list(SKULL)!r}".replace("'", '"'))
    for name in SKULL:
        text = text.replace(f'    "{name}",\n', "")
    template.write_text(text)
    result = run("ingest", path, "--markers", template, "-o", tmp_path / "p.parquet", "--no-filter")
    assert result.exit_code == 0, result.stderr
