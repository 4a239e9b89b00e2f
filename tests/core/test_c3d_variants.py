"""C3D files as real systems write them: each quirk met in a public corpus, made small.

Every fixture is written here by ezc3d and byte-edited; the numbers a reader
must find come from ezc3d reading the file (or the unedited original), or
from the pure-Python ``c3d`` package where ezc3d cannot read it (SGI/MIPS).
"""

import struct
import tomllib
import warnings

import c3d
import ezc3d
import numpy as np
import pandas as pd
import pytest

from masticate_cli.columns import POSE_COLUMNS
from masticate_cli.errors import BadDataError
from masticate_cli.formats.c3d_track import read_c3d
from masticate_cli.synth import markerset_toml

from .c3d_files import (
    on_grid,
    parameter_entries,
    set_parameter,
    set_word,
    to_integer_storage,
    to_processor,
    write_c3d,
)
from .conftest import one_line_error
from .recordings import jaw_recording

LABELS = ["FH1", "FH2", "CH1"]


def _points(frames=6, markers=3, seed=1):
    rng = np.random.default_rng(seed)
    return rng.uniform(-800.0, 800.0, size=(frames, markers, 3))


def _file(tmp_path, name="t.c3d", frames=6, **options):
    xyz = _points(frames)
    labels = options.pop("labels", LABELS)
    return write_c3d(tmp_path / name, labels, xyz, 100.0, **options), xyz


def ezc3d_points(path):
    """(T, M, 3) mm as ezc3d reads the file, NaN where not seen."""
    pts = np.asarray(ezc3d.c3d(str(path))["data"]["points"], dtype=float)
    return pts[:3].transpose(2, 1, 0)


def c3d_package_points(path):
    """(T, M, 3) as the ``c3d`` package reads the file, NaN where not seen; and the labels."""
    with open(path, "rb") as fh, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reader = c3d.Reader(fh)
        frames = np.array([p[:, :4] for _, p, _ in reader.read_frames()], dtype=float)
        labels = [s.strip() for s in reader.point_labels]
    xyz = frames[..., :3]
    xyz[frames[..., 3] < 0] = np.nan
    return xyz, labels


def assert_same_points(track, expected_mm, *, atol=1e-9):
    ours = track.xyz * 1000
    np.testing.assert_array_equal(np.isnan(ours), np.isnan(expected_mm))
    np.testing.assert_allclose(ours, expected_mm, rtol=0, atol=atol, equal_nan=True)


@pytest.mark.parametrize("storage", ["float", "integer"])
@pytest.mark.parametrize("processor", [85, 86])
def test_dec_and_sgi_files_read_as_the_reference_and_the_intel_original(
    tmp_path, processor, storage
):
    path, xyz = _file(tmp_path, "pc.c3d")
    if storage == "integer":
        grid = on_grid(xyz, 0.1)
        to_integer_storage(path, grid, 0.1, np.ones(grid.shape[:2], bool))
    pc = read_c3d(path)
    other = to_processor(path, processor, out=tmp_path / f"p{processor}.c3d")
    track = read_c3d(other)
    if processor == 85:  # ezc3d reads DEC files
        expected, labels, atol = ezc3d_points(other), LABELS, 1e-9
    else:  # ezc3d cannot read SGI/MIPS files; the c3d package computes in float32
        expected, labels = c3d_package_points(other)
        atol = 1e-3
    assert track.meta["processor"] == {85: "DEC", 86: "SGI/MIPS"}[processor]
    assert track.meta["storage"] == storage and track.names == labels[:3] == LABELS
    assert_same_points(track, expected, atol=atol)
    assert_same_points(track, pc.xyz * 1000, atol=1e-9)
    assert_same_points(pc, ezc3d_points(path))
    assert track.rate_hz == pc.rate_hz == 100.0


def test_a_parameter_name_with_spaces_is_read(tmp_path):
    c = ezc3d.c3d(str(_file(tmp_path)[0]))
    c.add_parameter("PROCESSING", "Uncropped Measurement Length", [12.5])
    path = tmp_path / "qualisys.c3d"
    c.write(str(path))
    assert any(" " in name for _, name in parameter_entries(path.read_bytes()))
    assert_same_points(read_c3d(path), ezc3d_points(path))


def test_a_parameter_without_a_group_is_skipped_as_ezc3d_skips_it(tmp_path):
    c = ezc3d.c3d(str(_file(tmp_path)[0]))
    c.add_parameter("EXTRA", "NOTE", [1.0])
    path = tmp_path / "orphan.c3d"
    c.write(str(path))
    buf = bytearray(path.read_bytes())
    buf[parameter_entries(bytes(buf))[("EXTRA", "NOTE")]["name_at"] - 1] = 99  # group 99: none
    path.write_bytes(bytes(buf))
    track = read_c3d(path)
    assert_same_points(track, ezc3d_points(path))
    assert any("no group" in note for note in track.meta["parameters_skipped"])


def test_missing_or_empty_point_units_mean_mm_and_the_metadata_says_so(tmp_path):
    empty, _xyz = _file(tmp_path, "empty.c3d", units=None)
    missing, _ = _file(tmp_path, "missing.c3d")
    buf = bytearray(missing.read_bytes())
    buf[parameter_entries(bytes(buf))[("POINT", "UNITS")]["name_at"] + 4] = ord("Z")  # UNITZ
    missing.write_bytes(bytes(buf))
    for path, how in ((empty, "empty"), (missing, "missing")):
        track = read_c3d(path)
        assert track.meta["units"] == "mm" and how in track.meta["units_source"]
        assert_same_points(track, ezc3d_points(path))


def test_units_cut_to_four_characters_are_read_as_metres(tmp_path):
    path, _xyz = _file(tmp_path, units="mete")  # a Peak Performance export writes 'mete'
    track = read_c3d(path)
    assert track.meta["units"] == "m" and "'mete'" in track.meta["units_source"]
    np.testing.assert_allclose(track.xyz, ezc3d_points(path), atol=1e-12)


def test_a_one_frame_static_trial_is_inspected_and_ingested_unfiltered(run, tmp_path):
    rec = jaw_recording(100.0, 1)
    path = write_c3d(tmp_path / "static.c3d", rec.names, rec.xyz_mm, 100.0)
    ms = tmp_path / "m.toml"
    ms.write_text(markerset_toml(rec.markerset()))
    result = run("markers", path)
    assert result.exit_code == 0, result.stderr
    assert read_c3d(path).xyz.shape == (1, len(rec.names), 3)
    out = tmp_path / "pose.parquet"
    result = run("ingest", path, "--markers", ms, "-o", out, "--no-filter")
    assert result.exit_code == 0, result.stderr
    pose = pd.read_parquet(out)
    assert len(pose) == 1 and pose.valid.all()
    np.testing.assert_allclose(pose[list(POSE_COLUMNS)].to_numpy(), 0.0, atol=1e-6)


def _analog_only(tmp_path):
    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [100.0]
    c["parameters"]["ANALOG"]["RATE"]["value"] = [1000.0]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = ["EMG1", "EMG2"]
    c["data"]["points"] = np.zeros((4, 0, 10))
    c["data"]["analogs"] = np.zeros((1, 2, 100))
    path = tmp_path / "analog_only.c3d"
    c.write(str(path))
    return path


def test_an_analog_only_file_shows_0_points_and_its_channels_and_ingest_refuses(run, tmp_path):
    path = _analog_only(tmp_path)
    track = read_c3d(path)
    assert track.xyz.shape == (10, 0, 3) and track.meta["analog_labels"] == ["EMG1", "EMG2"]
    result = run("markers", path)
    assert result.exit_code == 0, result.stderr
    assert "0 points" in result.stdout and "EMG1" in result.stdout
    line = one_line_error(run("ingest", path, "-o", tmp_path / "p.parquet"), 1)
    assert "no 3D points" in line and str(path) in line


def test_over_65535_frames_every_stored_frame_is_read(tmp_path):
    n = 70_000
    xyz = np.zeros((n, 2, 3))
    xyz[:, 0, 0] = np.arange(n)  # frame k's x is k: a cut or a shift shows
    xyz[:, 1, 2] = 5.0
    path = write_c3d(tmp_path / "long.c3d", ["A", "B"], xyz, 1000.0)
    assert ezc3d_points(path).shape[0] == 65535  # ezc3d stops at the 16-bit count
    track = read_c3d(path)
    assert track.xyz.shape == (n, 2, 3) and track.meta["frames_source"] == "stored data"
    np.testing.assert_allclose(track.xyz * 1000, xyz, rtol=0, atol=1e-9)


def test_a_file_ending_after_a_whole_frame_is_read_to_it_as_ezc3d_reads_it(tmp_path):
    path, _ = _file(tmp_path, frames=40)
    buf = path.read_bytes()
    (start,) = struct.unpack_from("<H", buf, 16)
    path.write_bytes(buf[: (start - 1) * 512 + 29 * 3 * 16])  # Optotrak: 29 frames stored
    track = read_c3d(path)
    assert track.xyz.shape[0] == 29 and "promises 40" in track.meta["frames_source"]
    assert_same_points(track, ezc3d_points(path))


def test_analog_samples_per_frame_come_from_the_parameters(tmp_path):
    path, xyz = _file(tmp_path, analog_channels=2, analog_per_frame=10)
    set_word(path, 3, 2)  # MotionMonitor writes the channel count where 20 belongs
    assert_same_points(read_c3d(path), ezc3d_points(path))
    np.testing.assert_allclose(read_c3d(path).xyz * 1000, np.float32(xyz), atol=1e-9)


def test_point_data_start_0_means_not_given(tmp_path):
    path, _xyz = _file(tmp_path)
    set_parameter(path, "POINT", "DATA_START", "<h", 0)  # as Dance.c3d (c3d.org) has it
    expected, _ = c3d_package_points(path)
    assert_same_points(read_c3d(path), expected)


def test_a_latin1_label_is_decoded_and_the_template_is_valid_toml(run, tmp_path):
    path, _ = _file(tmp_path, labels=["M\xfcller1", "FH2", "CH1"])  # ezc3d writes UTF-8
    buf = path.read_bytes()
    latin = buf.replace("M\xfcller1".encode(), "M\xfcller1 ".encode("latin-1"), 1)
    path.write_bytes(latin)  # the same length: the label in Latin-1, one blank of padding
    track = read_c3d(path)
    assert track.names[0] == "M\xfcller1" and "latin-1" in track.meta["labels_encoding"]
    template = tmp_path / "set.toml"
    result = run("markers", path, "--template", template)
    assert result.exit_code == 0, result.stderr
    assert "M\xfcller1" in tomllib.loads(template.read_text(encoding="utf-8"))["mandible"]
    ms = tmp_path / "m.toml"
    ms.write_text('skull = []\nmandible = ["Muller1", "FH2", "CH1"]\nrest_s = [0, 0.02]\n')
    line = one_line_error(run("ingest", path, "--markers", ms, "-o", tmp_path / "p.csv"), 1)
    assert "M\xfcller1" in line and "\\udc" not in line and "\udcfc" not in line


def test_the_template_is_valid_toml_whatever_the_labels_hold(run, tmp_path):
    labels = ['A"1', "B\\2", "C\x7f3"]
    path, _ = _file(tmp_path, labels=labels)
    template = tmp_path / "set.toml"
    assert run("markers", path, "--template", template).exit_code == 0
    assert tomllib.loads(template.read_text(encoding="utf-8"))["mandible"] == labels


@pytest.mark.parametrize("rate", [float("inf"), float("nan"), 0.0, -100.0, 1e9])
def test_point_rate_not_a_camera_rate_is_refused(run, tmp_path, rate):
    path, _ = _file(tmp_path)
    set_parameter(path, "POINT", "RATE", "<f", rate)
    line = one_line_error(run("markers", path), 1)
    assert "POINT:RATE" in line and str(path) in line


def test_an_infinite_coordinate_is_refused_not_made_a_gap(run, tmp_path):
    xyz = _points()
    xyz[3, 1, 2] = np.inf
    path = write_c3d(tmp_path / "inf.c3d", LABELS, xyz, 100.0)
    line = one_line_error(run("markers", path), 1)
    assert "infinite coordinate (point 2, frame 4" in line


def _flip_scale_sign(path):
    buf = bytearray(path.read_bytes())
    buf[15] ^= 0x80  # the header's float scale, sign bit
    path.write_bytes(bytes(buf))


CONTRADICTIONS = {
    "data start": (
        lambda p: set_word(p, 9, struct.unpack_from("<H", p.read_bytes(), 16)[0] + 1),
        "data start is block",
    ),
    "scale sign": (_flip_scale_sign, "POINT:SCALE is -1"),
    "points": (
        lambda p: set_parameter(p, "POINT", "USED", "<h", 2),
        "POINT:USED is 2, the header says 3 points",
    ),
}


@pytest.mark.parametrize("case", list(CONTRADICTIONS))
def test_header_and_parameters_that_contradict_each_other_are_refused_naming_both(
    run, tmp_path, case
):
    edit, words = CONTRADICTIONS[case]
    path, _ = _file(tmp_path)
    edit(path)
    line = one_line_error(run("markers", path), 1)
    assert words in line and str(path) in line, line


def test_every_refusal_is_a_bad_data_error_naming_the_file(tmp_path):
    path = tmp_path / "zero.c3d"
    path.write_bytes(b"")
    with pytest.raises(BadDataError, match=r"zero\.c3d: not a C3D file"):
        read_c3d(path)
