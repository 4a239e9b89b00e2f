"""Core readers on the paths no other test takes (issue 15, item 7).

The marker-set reader (``motion.markerset.read_markerset``) and the TRC reader through the
notebook API (``mc.read_markers``, ``mc.markers_to_poses``): good files give the
values written into them, bad ones a ``BadDataError`` naming the file and the
problem. The same files through ``mastic ingest`` are in ``test_cli_paths.py``.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import masticate_cli as mc
from masticate_cli.errors import BadDataError
from masticate_cli.motion.markerset import MarkerSet, read_markerset

# ------------------------------------------------------------- a TRC of known motion

RATE_HZ = 100.0
FRAMES = 24
REST_S = (0.0, 0.04)  # frames 0..4 hold the closed pose
# Mandible markers in {M} (mm); the incisor point is the lab origin at rest and the
# data are head-fixed, so {S} is the lab frame.
MARKERS_MM = {"A": (10.0, 20.0, -5.0), "B": (-15.0, 25.0, 5.0), "C": (0.0, -20.0, 15.0)}
MARKERSET_TOML = f'skull = []\nmandible = ["A", "B", "C"]\nrest_s = [{REST_S[0]}, {REST_S[1]}]\n'


def true_pose_mm_deg() -> np.ndarray:
    """(FRAMES, 6) x, y, z (mm), gamma, beta, alpha (deg): rest, then a ramp."""
    t = np.arange(FRAMES) / RATE_HZ
    s = np.clip((t - REST_S[1]) / 0.15, 0.0, 1.0)[:, None]
    return s * np.array([2.0, -1.0, -3.0, 3.0, 10.0, -2.0])


def marker_rows_mm() -> np.ndarray:
    """(FRAMES, 3 markers, 3) lab positions, mm: p + R m, R = Rz(gamma) Ry(beta) Rx(alpha)."""
    pose = true_pose_mm_deg()
    # scipy's intrinsic "ZYX" is Rz @ Ry @ Rx: an independent rotation for the check.
    R = Rotation.from_euler("ZYX", pose[:, 3:], degrees=True).as_matrix()
    m = np.array(list(MARKERS_MM.values()))
    return pose[:, None, :3] + np.einsum("tij,mj->tmi", R, m)


HEADER = [
    "PathFileType\t4\t(X/Y/Z)\tjaw.trc",
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits",
    f"{RATE_HZ:g}\t{RATE_HZ:g}\t{FRAMES}\t3\tmm",
    "Frame#\tTime\tA\t\t\tB\t\t\tC\t\t",
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\tX3\tY3\tZ3",
    "",
]


def trc_rows() -> list[str]:
    xyz = marker_rows_mm().reshape(FRAMES, 9)
    return [
        "\t".join([str(k + 1), f"{k / RATE_HZ:.2f}", *(f"{v:.9f}" for v in row)])
        for k, row in enumerate(xyz)
    ]


def write_trc(path, lines) -> None:
    path.write_text("\n".join(lines) + ("\n" if lines else ""))


def drop_key(lines: list[str], key: str) -> list[str]:
    """The TRC lines without one header key (line 2) and its value (line 3)."""
    keys, values = lines[1].split("\t"), lines[2].split("\t")
    k = keys.index(key)
    return [lines[0], "\t".join(keys[:k] + keys[k + 1 :]), "\t".join(values[:k] + values[k + 1 :])]


def blank_time(row: str) -> str:
    cells = row.split("\t")
    return "\t".join([cells[0], "", *cells[2:]])


@pytest.fixture
def markerset(tmp_path):
    path = tmp_path / "markers.toml"
    path.write_text(MARKERSET_TOML)
    return path


def test_a_trc_of_known_motion_gives_that_motion_back(tmp_path, markerset):
    path = tmp_path / "jaw.trc"
    write_trc(path, [*HEADER, *trc_rows()])
    track = mc.read_markers(path)
    assert track.names == ["A", "B", "C"] and track.rate_hz == RATE_HZ
    assert track.rate_source == "DataRate"
    np.testing.assert_allclose(track.time_s, np.arange(FRAMES) / RATE_HZ, rtol=0, atol=1e-15)
    np.testing.assert_allclose(track.xyz, marker_rows_mm() / 1000, rtol=0, atol=1e-12)  # m
    poses = mc.markers_to_poses(track, markerset, filter=False)
    assert poses.valid is None or poses.valid.all()
    got = np.column_stack([poses.pose[:, :3] * 1000, np.rad2deg(poses.pose[:, 3:])])
    np.testing.assert_allclose(got, true_pose_mm_deg(), rtol=0, atol=1e-6)


def test_without_data_rate_the_time_column_gives_the_rate(tmp_path):
    path = tmp_path / "jaw.trc"
    write_trc(path, [*drop_key(HEADER, "DataRate"), *HEADER[3:], *trc_rows()])
    track = mc.read_markers(path)
    assert track.rate_source == "time column"
    assert track.rate_hz == pytest.approx(RATE_HZ, rel=1e-12)
    np.testing.assert_allclose(track.time_s, np.arange(FRAMES) / RATE_HZ, atol=1e-12)


def test_without_times_data_rate_places_the_frames_from_zero(tmp_path):
    path = tmp_path / "jaw.trc"
    write_trc(path, [*HEADER, *(blank_time(r) for r in trc_rows())])
    track = mc.read_markers(path)
    assert track.rate_source == "DataRate"
    np.testing.assert_allclose(track.time_s, np.arange(FRAMES) / RATE_HZ, atol=1e-15)


ROWS = trc_rows()
NO_RATE = [*drop_key(HEADER, "DataRate"), *HEADER[3:]]
BAD_TRC = {  # what the file holds, what the error says
    "empty file": ([], "not a TRC file"),
    "header only": (HEADER, "no data rows"),
    "header cut short": (HEADER[:3], "header incomplete (3 of its 5 lines)"),
    "NumMarkers too large": (
        [*HEADER[:2], HEADER[2].replace("\t3\tmm", "\t4\tmm"), *HEADER[3:], *ROWS],
        "NumMarkers is 4 but line 4 names 3 markers",
    ),
    "no DataRate and no times": (
        [*NO_RATE, *(blank_time(r) for r in ROWS)],
        "no Time values and no DataRate; give --fps",
    ),
    "one frame": (
        [*HEADER[:2], HEADER[2].replace(f"\t{FRAMES}\t", "\t1\t"), *HEADER[3:], ROWS[0]],
        "need at least 2 frames",
    ),
}


@pytest.mark.parametrize("case", list(BAD_TRC))
def test_a_bad_trc_is_bad_data_naming_the_file(tmp_path, case):
    lines, words = BAD_TRC[case]
    path = tmp_path / "bad.trc"
    write_trc(path, lines)
    with pytest.raises(BadDataError) as err:
        mc.read_markers(path)
    assert str(path) in str(err.value) and words in str(err.value), str(err.value)


# ------------------------------------------------------------------ the marker set


def test_a_marker_set_reads_as_written_in_si(tmp_path):
    path = tmp_path / "set.toml"
    path.write_text(
        'skull = ["H1", "H2", "H3"]\nmandible = ["J1", "J2", "J3", "J4"]\n'
        "rest_s = [0.25, 1.5]\nincisor_mm = [150.0, -40.0, 1250.0]\n"
        "skull_axes = [[0, 1, 0], [-1, 0, 0], [0, 0, 1]]\n"
    )
    m = read_markerset(path)
    assert isinstance(m, MarkerSet)
    assert m.skull == ["H1", "H2", "H3"] and m.mandible == ["J1", "J2", "J3", "J4"]
    assert m.rest_s == (0.25, 1.5) and m.source == str(path)
    np.testing.assert_array_equal(m.incisor, [0.150, -0.040, 1.250])  # metres
    np.testing.assert_array_equal(m.axes, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]])


def test_defaults_fill_what_the_marker_set_leaves_out(tmp_path):
    path = tmp_path / "set.toml"
    path.write_text('mandible = ["J1", "J2", "J3"]\nrest_s = [0, 0.4]\n')
    m = read_markerset(path)
    assert m.skull == [] and m.rest_s == (0.0, 0.4)
    np.testing.assert_array_equal(m.incisor, np.zeros(3))
    np.testing.assert_array_equal(m.axes, np.eye(3))


def test_no_path_gives_the_bundled_sample_tracks_set():
    from masticate_cli.resources import default_markerset_path

    m = read_markerset()
    assert m.source == str(default_markerset_path())
    assert m.skull == ["FH1", "FH2", "FH3", "FH4"] and m.mandible == ["CH1", "CH2", "CH3", "CH4"]
    assert m.rest_s == (0.0, 0.4)
    np.testing.assert_allclose(m.incisor, [0.150, 0.040, 1.250], rtol=1e-15)


GOOD = 'mandible = ["J1", "J2", "J3"]\nrest_s = [0, 0.4]\n'
BAD_SETS = {
    "not TOML": ('mandible = ["J1", "J2"\n', "not valid TOML"),
    "an unknown key, with the known ones": (
        GOOD + "incisor = [0, 0, 0]\n",
        "'incisor' is not a marker-set key (known: skull, mandible, rest_s, incisor_mm, "
        "skull_axes)",
    ),
    "skull a number": ("skull = 3\n" + GOOD, "skull must be a list of marker names, got 3"),
    "a number among the names": (
        'mandible = ["J1", 2, "J3"]\nrest_s = [0, 0.4]\n',
        "mandible must be a list of marker names",
    ),
    "mandible missing": ("rest_s = [0, 0.4]\n", "mandible is missing"),
    "two skull markers": (
        'skull = ["H1", "H2"]\n' + GOOD,
        "at least 3 markers (skull 2, mandible 3)",
    ),
    "rest_s infinite": (
        'mandible = ["J1", "J2", "J3"]\nrest_s = [0, inf]\n',
        "rest_s must be finite numbers",
    ),
    "rest_s of three numbers": (
        'mandible = ["J1", "J2", "J3"]\nrest_s = [0, 0.2, 0.4]\n',
        "rest_s must be 2 numbers",
    ),
    "rest_s an empty window": (
        'mandible = ["J1", "J2", "J3"]\nrest_s = [0.4, 0.4]\n',
        "start < end",
    ),
    "incisor_mm as strings": (GOOD + 'incisor_mm = ["0", "0", "0"]\n', "incisor_mm must be 3"),
    "skull_axes with a NaN": (
        GOOD + "skull_axes = [[1, 0, 0], [0, 1, 0], [0, 0, nan]]\n",
        "skull_axes must be finite numbers",
    ),
    "skull_axes sheared": (
        GOOD + "skull_axes = [[1, 0, 0], [0, 1, 0], [0, 0.5, 1]]\n",
        "skull_axes must be 3 orthonormal rows",
    ),
}


@pytest.mark.parametrize("case", list(BAD_SETS))
def test_a_bad_marker_set_is_bad_data_naming_file_and_key(tmp_path, case):
    text, words = BAD_SETS[case]
    path = tmp_path / "set.toml"
    path.write_text(text)
    with pytest.raises(BadDataError) as err:
        read_markerset(path)
    message = str(err.value)
    assert message.startswith(f"marker set {path}: ") and words in message, message
    assert "\n" not in message


def test_a_marker_set_that_is_not_text_or_not_there_is_bad_data(tmp_path):
    binary = tmp_path / "set.toml"
    binary.write_bytes(b"\xff\xfe\x00skull")
    with pytest.raises(BadDataError, match="not a text file"):
        read_markerset(binary)
    with pytest.raises(BadDataError, match="cannot read"):
        read_markerset(tmp_path / "absent.toml")
