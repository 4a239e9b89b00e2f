"""C3D input: files written by ezc3d (float storage) or rewritten to integer storage."""

import struct

import ezc3d
import numpy as np
import pandas as pd
import pytest

from masticate_cli.columns import POSE_COLUMNS
from masticate_cli.formats.c3d_track import read_c3d
from masticate_cli.formats.tables import read_metadata
from masticate_cli.motion.ingest import track_to_poses
from masticate_cli.synth import markerset_toml

from .c3d_files import on_grid, parameter_offsets, to_integer_storage, write_c3d
from .conftest import one_line_error
from .recordings import jaw_recording

RATE = 100.0
GAPS = {"CH4": [(60, 5)], "FH3": [(100, 20)]}  # short (filled) and long (invalid frames)
OCCLUDED = ("CH1", 80, 3)  # written with residual -1, coordinates finite


def _recording():
    rec = jaw_recording(RATE, 150, gaps=GAPS)
    occluded = np.zeros(rec.xyz_mm.shape[:2], bool)
    name, first, n = OCCLUDED
    occluded[first : first + n, rec.names.index(name)] = True
    return rec, occluded


def _c3d(tmp_path, storage, *, units="mm", name="t.c3d", **options):
    """A C3D of the jaw recording and the coordinates a reader must find in it (mm)."""
    rec, occluded = _recording()
    labels = [f"Jaw:{n}" for n in rec.names]
    path = tmp_path / name
    scale = 1000.0 if units == "m" else 1.0
    if storage == "float":
        write_c3d(path, labels, rec.xyz_mm / scale, RATE, units=units, occluded=occluded, **options)
        expected = np.float32(rec.xyz_mm / scale).astype(float) * scale
    else:
        grid = on_grid(rec.xyz_mm, 0.1)
        write_c3d(path, labels, grid, RATE, units=units, **options)
        seen = np.isfinite(grid).all(-1) & ~occluded
        to_integer_storage(path, grid, 0.1, seen)
        assert ezc3d.c3d(str(path))["parameters"]["POINT"]["SCALE"]["value"][0] > 0
        expected = grid
    expected = expected.copy()
    expected[occluded] = np.nan
    return path, rec, expected


def _files(tmp_path, rec, xyz_mm):
    csv = tmp_path / "same.csv"
    rec.csv(xyz_mm).to_csv(csv, index=False, float_format="%.17g")
    ms = tmp_path / "markers.toml"
    ms.write_text(markerset_toml(rec.markerset()))
    return csv, ms


@pytest.mark.parametrize("storage", ["float", "integer"])
def test_c3d_ingests_to_the_pose_of_the_csv_of_the_same_data(tmp_path, storage):
    path, rec, expected = _c3d(tmp_path, storage)
    csv, ms = _files(tmp_path, rec, expected)
    a = track_to_poses(csv, markers=ms, filter=False)
    b = track_to_poses(path, markers=ms, filter=False)
    pose_a, pose_b = (r.table[list(POSE_COLUMNS)].to_numpy() for r in (a, b))
    diff = np.nanmax(np.abs(pose_b - pose_a))
    print(f"C3D {storage} storage: max pose difference vs CSV {diff:.3g} (mm, deg)")
    assert diff < 1e-9
    np.testing.assert_array_equal(b.poses.valid, a.poses.valid)
    assert (~b.poses.valid).sum() == 20  # the long FH3 gap, one of three skull markers
    assert b.table.gap_filled[60:65].all() and b.table.gap_filled[80:83].all()
    assert b.settings["track"]["storage"] == storage
    assert b.settings["rate_source"] == "POINT:RATE" and b.settings["rate_hz"] == RATE


def test_occluded_points_are_missing_whether_residual_negative_or_nan(tmp_path):
    path, _rec, expected = _c3d(tmp_path, "float")
    track = read_c3d(path)
    gone = ~np.isfinite(track.xyz).all(-1)
    np.testing.assert_array_equal(gone, ~np.isfinite(expected).all(-1))
    name, first, n = OCCLUDED
    assert gone[first : first + n, track.names.index(f"Jaw:{name}")].all()
    np.testing.assert_allclose(track.xyz[~gone] * 1000, expected[~gone], rtol=0, atol=1e-9)


def test_metadata_has_first_frame_and_ignored_analogs_and_time_starts_at_0(run, tmp_path):
    path, rec, expected = _c3d(
        tmp_path, "float", first_frame=251, analog_channels=2, trial_start_frame=70251
    )
    _, ms = _files(tmp_path, rec, expected)
    out = tmp_path / "pose.parquet"
    result = run("ingest", path, "--markers", ms, "-o", out, "--no-filter")
    assert result.exit_code == 0, result.stderr
    assert "100 Hz (POINT:RATE)" in result.stdout
    track = read_metadata(out)["ingest"]["track"]
    assert track["format"] == "C3D" and track["first_frame"] == 251
    assert track["trial_start_frame"] == 70251
    assert track["analog_channels_ignored"] == 2 and "analog channels ignored" in track["analog"]
    assert pd.read_parquet(out).time_s.iloc[0] == 0.0


def test_c3d_in_metres_gives_the_pose_of_the_c3d_in_mm(tmp_path):
    mm, rec, _ = _c3d(tmp_path, "float", name="mm.c3d")
    m, _, _ = _c3d(tmp_path, "float", units="m", name="m.c3d")
    _, ms = _files(tmp_path, rec, rec.xyz_mm)
    a, b = (track_to_poses(p, markers=ms, filter=False).table for p in (mm, m))
    cols = list(POSE_COLUMNS)
    # float32 in m holds about 0.1 um at 1.3 m: the poses agree to that, not to 1e-9
    np.testing.assert_allclose(b[cols].to_numpy(), a[cols].to_numpy(), atol=1e-3)
    assert read_c3d(m).meta["units"] == "m"


def test_fps_overrides_point_rate(tmp_path):
    path, _, _ = _c3d(tmp_path, "integer")
    track = read_c3d(path, fps=50.0)
    assert track.rate_hz == 50.0 and track.rate_source == "--fps"
    assert track.meta["point_rate_hz"] == RATE
    np.testing.assert_allclose(track.time_s, np.arange(150) / 50.0)


def test_labels_continue_in_labels2_and_are_stripped(tmp_path):
    labels = [f" M{k} " if k % 2 else f"M{k}" for k in range(300)]  # ezc3d writes LABELS2
    xyz = np.zeros((2, 300, 3))
    path = write_c3d(tmp_path / "many.c3d", labels, xyz, RATE)
    point = ezc3d.c3d(str(path))["parameters"]["POINT"]
    assert "LABELS2" in point
    expected = [str(s).strip() for s in [*point["LABELS"]["value"], *point["LABELS2"]["value"]]]
    assert read_c3d(path).names == expected == [f"M{k}" for k in range(300)]


def test_damaged_analog_and_description_fields_leave_the_points_as_they_were(tmp_path):
    for make in (_corrupted_description, _analog_without_scale):
        path, original = make(tmp_path)
        np.testing.assert_array_equal(read_c3d(path).xyz, read_c3d(original).xyz)
        ours = read_c3d(original).xyz * 1000
        theirs = np.asarray(ezc3d.c3d(str(original))["data"]["points"])[:3].transpose(2, 1, 0)
        np.testing.assert_allclose(ours, theirs, atol=1e-9)


def _truncated(tmp_path):  # cut inside a frame
    path, _, _ = _c3d(tmp_path, "float", name="cut.c3d")
    data = path.read_bytes()
    start = (struct.unpack_from("<H", data, 16)[0] - 1) * 512
    path.write_bytes(data[: start + 40 * 7 * 16 + 5])
    return path


def _cut_in_parameters(tmp_path):  # ezc3d itself crashes on this one
    path, _, _ = _c3d(tmp_path, "float", name="cut_params.c3d")
    data = path.read_bytes()
    path.write_bytes(data[: (data[0] - 1) * 512 + 8])
    return path


def _corrupted_description(tmp_path):  # a description running into the next entry
    path, _, _ = _c3d(tmp_path, "float", name="corrupt.c3d")
    original = tmp_path / "corrupt_original.c3d"
    original.write_bytes(path.read_bytes())
    buf = bytearray(path.read_bytes())
    at = parameter_offsets(buf, (buf[0] - 1) * 512)[("POINT", "SCALE")]
    buf[at + 4] = 250  # after the float: the description length
    path.write_bytes(bytes(buf))
    return path, original


def _analog_without_scale(tmp_path):  # ezc3d itself crashes on this one
    path, _, _ = _c3d(tmp_path, "float", name="no_scale.c3d", analog_channels=2)
    original = tmp_path / "no_scale_original.c3d"
    original.write_bytes(path.read_bytes())
    buf = bytearray(path.read_bytes())
    at = parameter_offsets(buf, (buf[0] - 1) * 512, of="name")[("ANALOG", "SCALE")]
    buf[at] = ord("Q")  # ANALOG:QCALE
    path.write_bytes(bytes(buf))
    return path, original


def _junk(tmp_path):
    path = tmp_path / "junk.c3d"
    path.write_bytes(b"not a c3d file at all\n" * 40)
    return path


BAD_C3D = {
    "truncated": (_truncated, "truncated C3D"),
    "cut in its parameters": (_cut_in_parameters, "truncated C3D"),
    "not a C3D": (_junk, "not a C3D file"),
    "units in cm": (lambda p: _c3d(p, "float", units="cm")[0], "got 'cm'"),
}


@pytest.mark.parametrize("case", list(BAD_C3D))
def test_bad_c3d_is_one_line_exit_1_naming_the_file_and_no_output(run, tmp_path, case):
    make, words = BAD_C3D[case]
    path = make(tmp_path)
    out = tmp_path / "pose.parquet"
    for args in (("ingest", path, "-o", out), ("markers", path)):
        line = one_line_error(run(*args), 1)
        assert words in line and str(path) in line, line
    assert not out.exists()


def test_marker_set_names_absent_from_a_c3d_list_the_closest_labels(run, tmp_path):
    path, rec, _ = _c3d(tmp_path, "float")
    mset = rec.markerset()
    mset["skull"] = ["FH1", "FH2", "FH_3"]
    ms = tmp_path / "m.toml"
    ms.write_text(markerset_toml(mset))
    line = one_line_error(run("ingest", path, "--markers", ms, "-o", tmp_path / "p.csv"), 1)
    assert "'FH_3'" in line and "closest labels: Jaw:FH3" in line
