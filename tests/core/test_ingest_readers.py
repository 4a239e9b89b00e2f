"""The TRC and CSV readers as real files are written: TRC variants, --fps, marker names."""

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from masticate_cli.columns import POSE_COLUMNS
from masticate_cli.errors import BadDataError, UsageError
from masticate_cli.formats.tables import read_metadata
from masticate_cli.formats.trc import read_trc
from masticate_cli.motion.ingest import read_track, track_to_poses
from masticate_cli.motion.markerset import resolve_markers
from masticate_cli.synth import markerset_toml

from .conftest import one_line_error
from .recordings import DATA, VARIANTS, jaw_recording, trc_numbers_mm

VARIANT_FORMAT = {  # file -> (units, rate Hz, first time s, marker-name prefix in the file)
    "opensim_60hz.trc": ("mm", 60.0, 0.0, ""),
    "vicon_style.trc": ("mm", 100.0, 2.5, "Jaw:"),
    "qualisys_style.trc": ("m", 120.0, -0.5, ""),
}


def _csv(tmp_path, frame: pd.DataFrame, name="track.csv"):
    path = tmp_path / name
    frame.to_csv(path, index=False, float_format="%.17g")
    return path


def _markerset(tmp_path, mset: dict, name="markers.toml"):
    path = tmp_path / name
    path.write_text(markerset_toml(mset))
    return path


def _pose(table: pd.DataFrame) -> np.ndarray:
    return table[list(POSE_COLUMNS)].to_numpy()


@pytest.mark.parametrize("name", list(VARIANTS))
def test_committed_trc_fixture_is_what_the_generator_writes(name):
    text, _ = VARIANTS[name]()
    assert (DATA / name).read_bytes() == text.encode()


@pytest.mark.parametrize("name", list(VARIANTS))
def test_each_trc_variant_ingests_to_the_pose_of_the_csv_of_the_same_data(tmp_path, name):
    units, rate, start, _ = VARIANT_FORMAT[name]
    text, rec = VARIANTS[name]()
    numbers = trc_numbers_mm(text, units, len(rec.names))  # what the TRC text holds, in mm
    csv = _csv(tmp_path, rec.csv(numbers))
    ms = _markerset(tmp_path, rec.markerset())
    a = track_to_poses(csv, markers=ms, filter=False)
    b = track_to_poses(DATA / name, markers=ms, filter=False)
    diff = np.nanmax(np.abs(_pose(b.table) - _pose(a.table)))
    print(f"{name}: max pose difference TRC vs CSV {diff:.3g} (mm, deg)")
    assert diff < 1e-9
    np.testing.assert_array_equal(b.poses.valid, a.poses.valid)
    assert b.poses.valid.mean() > 0.85  # real poses, not NaN everywhere
    np.testing.assert_allclose(
        b.table.time_s, start + np.arange(len(rec.time_s)) / rate, atol=1e-12
    )
    assert b.settings["rate_hz"] == rate and b.settings["rate_source"] == "DataRate"
    assert b.settings["track"]["units"] == units


def test_opensim_time_to_3_decimals_at_60_hz_is_uniform_within_its_rounding():
    track = read_trc(DATA / "opensim_60hz.trc")
    steps = np.round(np.diff(np.round(np.arange(120) / 60.0, 3)), 3)
    assert set(steps) == {0.016, 0.017}  # the file really has uneven printed steps
    assert track.rate_hz == 60.0 and track.rate_source == "DataRate"
    np.testing.assert_allclose(track.time_s, np.arange(120) / 60.0, atol=1e-15)


def test_vicon_rows_that_stop_early_are_missing_trailing_markers():
    track = read_trc(DATA / "vicon_style.trc")
    names = track.names
    assert names[0] == "Jaw:FH1" and len(names) == 7
    gone = ~np.isfinite(track.xyz).all(-1)
    ch2, ch3, ch4 = (names.index(f"Jaw:{n}") for n in ("CH2", "CH3", "CH4"))
    assert gone[100:104, [ch3, ch4]].all() and not gone[100:104, ch2].any()
    assert gone[60:66, ch4].all() and gone[:, ch4].sum() == 10
    assert track.meta["first_frame"] == 251


def test_qualisys_space_separated_in_metres_with_a_negative_start():
    track = read_trc(DATA / "qualisys_style.trc")
    assert track.time_s[0] == -0.5 and track.meta["separator"] == "space"
    rec = jaw_recording(120.0, 180, start_s=-0.5)
    np.testing.assert_allclose(track.xyz[0] * 1000, rec.xyz_mm[0], atol=1e-4)  # 7 decimals in m


def test_fps_overrides_the_trc_rate_and_says_so(run, tmp_path):
    _, rec = VARIANTS["opensim_60hz.trc"]()
    ms = _markerset(tmp_path, rec.markerset())
    out = tmp_path / "pose.parquet"
    result = run("ingest", DATA / "opensim_60hz.trc", "--markers", ms, "-o", out, "--fps", 50)
    assert result.exit_code == 0, result.stderr
    assert "50 Hz (--fps)" in result.stdout
    meta = read_metadata(out)
    assert meta["ingest"]["rate_source"] == "--fps" and meta["ingest"]["rate_hz"] == 50
    t = pd.read_parquet(out).time_s.to_numpy()
    np.testing.assert_allclose(t, np.arange(120) / 50.0, atol=1e-12)


def test_fps_overrides_a_csv_time_column(tmp_path):
    rec = jaw_recording(100.0, 80)
    track = read_track(_csv(tmp_path, rec.csv()), fps=200.0)
    assert track.rate_hz == 200.0 and track.rate_source == "--fps"
    np.testing.assert_allclose(track.time_s, np.arange(80) / 200.0)
    assert read_track(_csv(tmp_path, rec.csv())).rate_source == "time column"


@pytest.mark.parametrize("fps", ["0", "-5", "inf", "nan", "-inf"])
def test_fps_not_positive_is_usage_error_before_reading(run, tmp_path, fps):
    out = tmp_path / "pose.parquet"
    for track in (DATA / "opensim_60hz.trc", tmp_path / "missing.trc"):
        line = one_line_error(run("ingest", track, "-o", out, f"--fps={fps}"), 2)
        assert "--fps must be positive" in line
    assert not out.exists()


def _trc(lines, tmp_path, name="bad.trc"):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


HEADER = [
    "PathFileType\t4\t(X/Y/Z)\tbad.trc",
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits",
    "100\t100\t3\t2\tmm",
    "Frame#\tTime\tA\t\t\tB\t\t",
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2",
    "",
]
ROWS = [f"{k + 1}\t{k / 100:.2f}\t1\t2\t3\t4\t5\t6" for k in range(3)]

BAD_TRC = {
    "NumMarkers disagrees with its columns": (
        [*HEADER[:2], "100\t100\t3\t3\tmm", *HEADER[3:], *ROWS],
        "NumMarkers is 3 but line 4 names 2",
    ),
    "coordinate labels disagree with the names": (
        [*HEADER[:4], "\t\tX1\tY1\tZ1", "", *ROWS],
        "3 coordinate labels for 2 markers",
    ),
    "space-separated with an empty cell": (
        [
            *[h.replace("\t", " ") for h in HEADER[:4]],
            "X1 Y1 Z1 X2 Y2 Z2",
            "",
            "1 0.00 1 2 3 4 5 6",
            "2 0.01 1 2 4 5 6",  # one cell empty: the others would shift left
            "3 0.02 1 2 3 4 5 6",
        ],
        "line 8 has 7 cells",
    ),
    "no time and DataRate abc": (
        [HEADER[0], HEADER[1], "abc\t100\t3\t2\tmm", *HEADER[3:]]
        + [f"{k + 1}\t\t1\t2\t3\t4\t5\t6" for k in range(3)],
        "DataRate 'abc' is not positive",
    ),
    "DataRate disagrees with the time column": (
        [*HEADER[:2], "60\t100\t3\t2\tmm", *HEADER[3:], *ROWS],
        "DataRate 60 Hz disagrees with the Time column (100 Hz)",
    ),
    "a row longer than the header": (
        [*HEADER, *ROWS[:2], ROWS[2] + "\t7"],
        "line 9 has 9 cells, more than",
    ),
    "units in cm": ([*HEADER[:2], "100\t100\t3\t2\tcm", *HEADER[3:], *ROWS], "'cm'"),
    "values and keys of unequal count": (
        [*HEADER[:2], "100\t100\t3\t2", *HEADER[3:], *ROWS],
        "4 values for the 5 keys",
    ),
    "fewer rows than NumFrames": ([*HEADER, *ROWS[:2]], "NumFrames is 3"),
    "a cell that is not a number": (
        [*HEADER, *ROWS[:2], ROWS[2].replace("\t5\t", "\t5,1\t")],
        "line 9 cell 7 is not a number",
    ),
    "a name twice": ([*HEADER[:3], "Frame#\tTime\tA\t\t\tA", *HEADER[4:], *ROWS], "named twice"),
}


@pytest.mark.parametrize("case", list(BAD_TRC))
def test_bad_trc_is_one_line_exit_1_naming_the_file_and_no_output(run, tmp_path, case):
    lines, words = BAD_TRC[case]
    trc = _trc(lines, tmp_path)
    ms = _markerset(tmp_path, {"skull": [], "mandible": ["A", "B", "A"], "rest_s": [0.0, 0.1]})
    out = tmp_path / "pose.parquet"
    line = one_line_error(run("ingest", trc, "--markers", ms, "-o", out), 1)
    assert words in line and str(trc) in line, line
    assert not out.exists()


def test_good_small_trc_reads_with_empty_cells_as_missing(tmp_path):
    rows = [*ROWS[:1], "2\t0.01\t1\t2\t3\t\t\t", ROWS[2]]
    track = read_trc(_trc([*HEADER, *rows], tmp_path))
    assert track.rate_hz == 100.0
    assert np.isnan(track.xyz[1, 1]).all() and np.isfinite(track.xyz[1, 0]).all()
    np.testing.assert_allclose(track.xyz[0] * 1000, [[1, 2, 3], [4, 5, 6]])


def test_trc_without_time_follows_data_rate_from_frame_numbers(tmp_path):
    rows = [f"{k + 11}\t\t1\t2\t3\t4\t5\t6" for k in range(3)]
    track = read_trc(_trc([*HEADER, *rows], tmp_path))
    np.testing.assert_allclose(track.time_s, [0.0, 0.01, 0.02])
    assert track.rate_source == "DataRate"


# ------------------------------------------------------------ marker names


def test_set_names_match_subject_prefixed_labels_when_unique():
    labels = ["Jaw:FH1", "Jaw:CH1", "Other:CH1", "CH2"]
    index = resolve_markers(labels, ["FH1", "Other:CH1", "CH2"], source="f", markerset="m")
    assert index == {"FH1": 0, "Other:CH1": 2, "CH2": 3}
    with pytest.raises(BadDataError, match="matches Jaw:CH1, Other:CH1; name it in full"):
        resolve_markers(labels, ["CH1"], source="f", markerset="m")
    with pytest.raises(BadDataError, match="names label 'Jaw:FH1' twice"):
        resolve_markers(labels, ["FH1", "Jaw:FH1"], source="f", markerset="m")
    with pytest.raises(BadDataError, match="label 'CH2' of marker set m appears 2 times"):
        resolve_markers([*labels, "CH2"], ["CH2"], source="f", markerset="m")


def test_absent_marker_names_list_the_closest_labels(run, tmp_path):
    _, rec = VARIANTS["vicon_style.trc"]()
    mset = rec.markerset()
    mset["mandible"] = ["CH1", "CH2", "CH3", "CHH4"]
    ms = _markerset(tmp_path, mset)
    out = tmp_path / "pose.parquet"
    line = one_line_error(run("ingest", DATA / "vicon_style.trc", "--markers", ms, "-o", out), 1)
    assert "'CHH4'" in line and "is not in the track" in line
    assert "closest labels: Jaw:CH4" in line
    assert not out.exists()


# ------------------------------------------------------------ property tests

_junk = st.one_of(
    st.sampled_from(["", " ", "nan", "NaN", "inf", "-inf", "1e400", "x", "0.016", "1,5", "-0"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(alphabet=" \t0123456789.-eE+abcXYZ:#", max_size=8),
    st.text(max_size=6),
)


@st.composite
def trc_texts(draw):
    """A well-formed TRC, then a few random mutations of its cells, lines or length."""
    sep = draw(st.sampled_from(["\t", "\t\t", " ", "  "]))
    data_sep = "\t" if "\t" in sep else " "
    names = draw(
        st.lists(
            st.sampled_from(["A", "B", "C", "S:D", "E E"]), min_size=1, max_size=3, unique=True
        )
    )
    rate = draw(st.sampled_from([100.0, 60.0, 250.0]))
    n = draw(st.integers(2, 6))
    decimals = draw(st.sampled_from([2, 3, 6]))
    rows = [
        [str(k + 1), f"{k / rate:.{decimals}f}"]
        + [repr(draw(st.floats(-2000, 2000))) for _ in range(3 * len(names))]
        for k in range(n)
    ]
    header = [
        ["PathFileType", "4", "(X/Y/Z)", "f.trc"],
        ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units"],
        [f"{rate:g}", f"{rate:g}", str(n), str(len(names)), draw(st.sampled_from(["mm", "m"]))],
        ["Frame#", "Time", *names],
        [f"{a}{k + 1}" for k in range(len(names)) for a in "XYZ"],
    ]
    for _ in range(draw(st.integers(0, 3))):
        table = draw(st.sampled_from(["header", "rows"]))
        target = header if table == "header" else rows
        line = draw(st.integers(0, len(target) - 1))
        how = draw(st.sampled_from(["replace", "delete", "insert", "drop line", "add line"]))
        cells = target[line]
        if how == "drop line" and len(target) > 1:
            del target[line]
        elif how == "add line":
            target.insert(line, draw(st.lists(_junk, max_size=8)))
        elif cells:
            k = draw(st.integers(0, len(cells) - 1))
            if how == "replace":
                cells[k] = draw(_junk)
            elif how == "delete":
                del cells[k]
            else:
                cells.insert(k, draw(_junk))
    lines = [sep.join(h) for h in header] + [""] + [data_sep.join(r) for r in rows]
    text = draw(st.sampled_from(["\n", "\r\n"])).join(lines) + "\n"
    if draw(st.booleans()):
        text = text[: draw(st.integers(0, len(text)))]
    return text


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(text=trc_texts(), fps=st.sampled_from([None, 50.0]))
def test_any_trc_text_gives_a_valid_track_or_a_one_line_error(tmp_path, text, fps):
    path = tmp_path / "h.trc"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    try:
        track = read_trc(path, fps=fps)
    except (BadDataError, UsageError) as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        return
    T, M = len(track.time_s), len(track.names)
    assert T >= 2 and M >= 1 and track.xyz.shape == (T, M, 3)
    assert np.all(np.isfinite(track.time_s)) and np.all(np.diff(track.time_s) > 0)
    assert math.isfinite(track.rate_hz) and track.rate_hz > 0


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(text=trc_texts())
def test_ingest_of_any_trc_text_exits_0_or_one_line_1_and_leaves_no_file_on_error(
    run, tmp_path, text
):
    path = tmp_path / "h.trc"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    ms = _markerset(tmp_path, {"skull": [], "mandible": ["A", "B", "C"], "rest_s": [0.0, 0.02]})
    out = tmp_path / "pose.csv"
    out.unlink(missing_ok=True)
    result = run("ingest", path, "--markers", ms, "-o", out, "--no-filter")
    if result.exit_code == 0:
        assert out.is_file()
        return
    line = one_line_error(result, 1)
    assert "internal error" not in line and not out.exists()


def test_trc_names_in_a_legacy_code_page_are_read(tmp_path):
    lines = [*HEADER[:3], "Frame#\tTime\tMüller\t\t\tB", *HEADER[4:], *ROWS]
    path = tmp_path / "latin1.trc"
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode("latin-1"))
    assert read_trc(path).names == ["Müller", "B"]


# ------------------------------------------------------------ TRC times as exporters write them


def _grid_trc(tmp_path, times, rate="60.00", name="grid.trc"):
    """A 2-marker TRC with the given Time cells (text), marker A at x = frame number."""
    rows = [f"{k + 1}\t{t}\t{k}\t2\t3\t4\t5\t6" for k, t in enumerate(times)]
    head = [HEADER[0], HEADER[1], f"{rate}\t{rate}\t{len(rows)}\t2\tmm", *HEADER[3:]]
    return _trc([*head, *rows], tmp_path, name)


def test_times_rounded_to_3_decimals_but_printed_with_6_lie_on_the_data_rate_grid(tmp_path):
    # OpenSim's example files: 60 Hz written as 0.017000, 0.033000, ... (steps 0.016/0.017 s).
    written = np.round(np.arange(90) / 60.0, 3)
    track = read_trc(_grid_trc(tmp_path, [f"{t:.6f}" for t in written]))
    assert track.rate_hz == 60.0 and track.rate_source == "DataRate"
    np.testing.assert_array_equal(track.time_s, np.arange(90) / 60.0)
    expected = np.abs(written - np.arange(90) / 60.0).max()  # 1/3 ms at 60 Hz
    assert track.meta["time_deviation_s"] == pytest.approx(expected, abs=1e-12)
    assert track.meta["missing_frames"] == 0


def test_times_that_skip_whole_periods_are_missing_frames(tmp_path):
    kept = np.r_[0:10, 13:20]  # frames 10, 11, 12 were not exported
    track = read_trc(_grid_trc(tmp_path, [f"{k / 100:.2f}" for k in kept], rate="100"))
    np.testing.assert_array_equal(track.time_s, np.arange(20) / 100)
    assert track.meta["missing_frames"] == 3
    assert np.isnan(track.xyz[10:13]).all()
    np.testing.assert_allclose(track.xyz[kept, 0, 0] * 1000, np.arange(len(kept)), atol=1e-12)


@pytest.mark.parametrize(
    ("times", "words"),
    [
        ([f"{k / 60 + (0.3 / 60 if k == 5 else 0):.6f}" for k in range(20)], "give --fps"),
        ([f"{k / 60:.6f}" for k in (*range(5), 4, *range(6, 20))], "give --fps"),
        ([f"{k * 10 / 60:.6f}" for k in range(20)], "is DataRate right?"),
    ],
    ids=["a time off the grid by 0.3 period", "a frame twice", "nine in ten frames missing"],
)
def test_times_off_the_data_rate_grid_are_refused_naming_the_header_rate(tmp_path, times, words):
    with pytest.raises(BadDataError, match=r"DataRate 60\.00 Hz") as err:
        read_trc(_grid_trc(tmp_path, times))
    assert words in str(err.value) and "resample" not in str(err.value)


def test_missing_frames_of_a_trc_are_filled_or_flagged_by_the_gap_rules(tmp_path):
    text, rec = VARIANTS["opensim_60hz.trc"]()
    lines = text.splitlines()
    dropped = [*lines[:6], *lines[6:46], *lines[48:]]  # frames 40 and 41 not exported
    path = tmp_path / "dropped.trc"
    path.write_text("\n".join(dropped) + "\n")
    ms = _markerset(tmp_path, rec.markerset())
    result = track_to_poses(path, markers=ms)
    assert len(result.table) == len(rec.time_s)
    assert result.table["gap_filled"].iloc[40:42].all()  # 2 frames: within max_gap_s
    assert result.settings["track"]["missing_frames"] == 2


def test_ingest_warns_of_the_frames_a_trc_skips(run, tmp_path):
    text, rec = VARIANTS["opensim_60hz.trc"]()
    lines = text.splitlines()
    path = tmp_path / "dropped.trc"
    path.write_text("\n".join([*lines[:46], *lines[48:]]) + "\n")
    ms = _markerset(tmp_path, rec.markerset())
    result = run("ingest", path, "--markers", ms, "-o", tmp_path / "p.parquet")
    assert result.exit_code == 0, result.stderr
    assert result.stderr.count("warning:") == 1 and "skip 2 frame(s)" in result.stderr
    shown = run("markers", path)
    assert shown.exit_code == 0 and "2 frame(s) missing" in shown.stdout
    expected = np.abs(np.round(np.arange(120) / 60, 3) - np.arange(120) / 60).max() * 1e3
    assert f"times within {expected:.3g} ms of the DataRate grid" in shown.stdout


def test_a_marker_set_with_a_latin_1_comment_is_read(tmp_path):
    mset = {"skull": [], "mandible": ["A", "B", "C"], "rest_s": [0.0, 0.1]}
    plain = _markerset(tmp_path, mset)
    latin = tmp_path / "mueller.toml"
    latin.write_bytes(("# author: Müller\n" + plain.read_text()).encode("latin-1"))
    from masticate_cli.motion.markerset import read_markerset

    a, b = read_markerset(plain), read_markerset(latin)
    assert (a.skull, a.mandible, a.rest_s) == (b.skull, b.mandible, b.rest_s)
