"""Hostile marker tracks and marker sets: each refused in one line, nothing written.

Issue 14: huge coordinates (the SVD hang), degenerate or overlapping clusters,
an unvalidated marker set, duplicate columns, a too-short track, bad options.
"""

import warnings

import numpy as np
import pandas as pd
import pytest

from masticate_cli.motion.ingest import track_to_poses
from masticate_cli.motion.rigid import rigid_fit
from masticate_cli.synth import markerset_toml, synth_track

from .conftest import one_line_error

MANDIBLE = ["CH1", "CH2", "CH3", "CH4"]


@pytest.fixture(scope="module")
def base(jaw):
    """A 2 s synthetic opening track (DataFrame, mm) and its marker set (dict)."""
    markers, _truth, mset = synth_track("opening", jaw, seed=11, duration_s=2.0)
    return markers, mset


def write(tmp_path, markers, mset, name="track.csv"):
    track = tmp_path / name
    markers.to_csv(track, index=False)
    ms = tmp_path / "markers.toml"
    ms.write_text(markerset_toml(mset) if isinstance(mset, dict) else mset)
    return track, ms


def refused(run, tmp_path, track, ms, code=1, *extra):
    out = tmp_path / "pose.parquet"
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # a numpy warning would reach the user
        result = run("ingest", track, "--markers", ms, "-o", out, *extra)
    line = one_line_error(result, code)
    assert "internal error" not in line
    assert not out.exists()
    return line


# ------------------------------------------------------------- huge values


@pytest.mark.parametrize("value", [1e300, np.inf, -np.inf, 2e6])
def test_a_huge_or_infinite_coordinate_is_refused_naming_marker_and_row(run, tmp_path, base, value):
    markers, mset = base
    markers = markers.copy()
    markers.loc[100, "CH2_y"] = value
    line = refused(run, tmp_path, *write(tmp_path, markers, mset))
    assert "CH2" in line and "row 100" in line and "plausible" in line


def test_a_huge_coordinate_in_a_trc_is_refused_naming_marker_and_row(run, tmp_path, base):
    markers, mset = base
    names = [c[:-2] for c in markers.columns if c.endswith("_x")]
    lines = [
        "PathFileType\t4\t(X/Y/Z)\tt.trc",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits",
        f"250\t250\t{len(markers)}\t{len(names)}\tmm",
        "Frame#\tTime\t" + "\t\t\t".join(names),
        "\t\t" + "\t".join(f"{a}{i + 1}" for i in range(len(names)) for a in "XYZ"),
        "",
    ]
    values = markers[[f"{n}_{a}" for n in names for a in "xyz"]].to_numpy().copy()
    values[40, names.index("CH3") * 3 + 2] = 1e300
    for k, (t, row) in enumerate(zip(markers.time_s, values, strict=True)):
        cells = ["" if np.isnan(v) else repr(float(v)) for v in row]
        lines.append(f"{k + 1}\t{t:.6f}\t" + "\t".join(cells))
    trc = tmp_path / "t.trc"
    trc.write_text("\n".join(lines) + "\n")
    ms = tmp_path / "markers.toml"
    ms.write_text(markerset_toml(mset))
    line = refused(run, tmp_path, trc, ms)
    assert "'CH3'" in line and "row 40" in line and "z =" in line


def _checked(fn):
    def wrapper(a, *args, **kw):
        assert np.isfinite(a).all(), "LAPACK was given a non-finite matrix"
        return fn(a, *args, **kw)

    return wrapper


def test_rigid_fit_gives_nan_for_non_finite_frames_and_never_passes_them_to_lapack(
    monkeypatch,
):
    for name in ("svd", "det", "eigvalsh", "solve"):
        monkeypatch.setattr(np.linalg, name, _checked(getattr(np.linalg, name)))
    rng = np.random.default_rng(3)
    ref = rng.uniform(-30, 30, (4, 3))
    pts = np.stack([ref + np.array([1.0, 2.0, 3.0])] * 5)
    pts[1, 2, 0] = 1e300  # overflows the cross-covariance
    pts[2, 0, 1] = np.inf  # infinite but "finite-looking" to nobody
    pts[3, 1] = np.nan  # unseen: the frame is still fitted on the other three
    R, t, rms, n = rigid_fit(ref, pts)
    np.testing.assert_allclose(R[[0, 3, 4]], np.stack([np.eye(3)] * 3), atol=1e-9)
    np.testing.assert_allclose(t[[0, 3, 4]], [[1.0, 2.0, 3.0]] * 3, atol=1e-9)
    assert np.isnan(R[1]).all() and np.isnan(t[1]).all() and np.isnan(rms[1])
    # inf is not a sighting: frame 2 is fitted on its three finite markers.
    assert n[2] == 3 and n[3] == 3
    np.testing.assert_allclose(R[2], np.eye(3), atol=1e-9)


# ------------------------------------------------------------- degenerate clusters


def _with_marker(markers, name, xyz_mm):
    out = markers.copy()
    for k, a in enumerate("xyz"):
        out[f"{name}_{a}"] = xyz_mm[:, k]
    return out


def _xyz(markers, name):
    return markers[[f"{name}_{a}" for a in "xyz"]].to_numpy()


def test_collinear_mandible_markers_are_refused_at_the_rest_pose(run, tmp_path, base):
    markers, mset = base
    # MID rides on the line CH1-CH2 in every frame: three markers, one line.
    mid = 0.3 * _xyz(markers, "CH1") + 0.7 * _xyz(markers, "CH2")
    markers = _with_marker(markers, "MID", mid)
    mset = mset | {"mandible": ["CH1", "CH2", "MID"]}
    line = refused(run, tmp_path, *write(tmp_path, markers, mset))
    assert "collinear" in line and "CH1, CH2, MID" in line and "2 mm" in line


def test_coincident_mandible_markers_are_refused_naming_both(run, tmp_path, base):
    markers, mset = base
    markers = _with_marker(markers, "CH1B", _xyz(markers, "CH1") + 0.2)  # 0.35 mm away
    mset = mset | {"mandible": ["CH1", "CH2", "CH1B"]}
    line = refused(run, tmp_path, *write(tmp_path, markers, mset))
    assert "'CH1' and 'CH1B' coincide" in line


def test_a_marker_in_both_clusters_is_refused(run, tmp_path, base):
    markers, mset = base
    mset = mset | {"skull": ["FH1", "FH2", "CH1"], "mandible": ["CH1", "CH2", "CH3"]}
    line = refused(run, tmp_path, *write(tmp_path, markers, mset))
    assert "'CH1'" in line and "skull/mandible" in line


def test_the_same_marker_three_times_is_refused(run, tmp_path, base):
    markers, mset = base
    mset = mset | {"mandible": ["CH1", "CH1", "CH1"]}
    line = refused(run, tmp_path, *write(tmp_path, markers, mset))
    assert "'CH1' more than once" in line and "mandible" in line


def test_frames_where_only_collinear_markers_are_seen_are_invalid_not_garbage():
    # CH4 lies on the line CH1-CH2; without CH3 the cluster cannot give a rotation.
    ref = np.array([[0.0, 0, 0], [40, 0, 0], [10, 30, 0], [20, 0, 0]])
    rot = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    pts = np.stack([ref @ rot.T + 5.0] * 3)
    pts[1, 2] = np.nan  # CH3 unseen: three collinear markers left
    pts[2, 3] = np.nan  # CH4 unseen: a good triangle left
    R, t, _rms, n = rigid_fit(ref, pts, min_spread=2.0)
    assert n.tolist() == [4, 3, 3]
    assert np.isnan(R[1]).all() and np.isnan(t[1]).all()
    np.testing.assert_allclose(R[[0, 2]], np.stack([rot, rot]), atol=1e-12)


def test_cluster_checks_leave_a_good_track_alone(tmp_path, base):
    markers, mset = base
    track, ms = write(tmp_path, markers, mset)
    result = track_to_poses(track, markers=ms)
    # synth's only invalid frames are its long two-marker dropout (none in 2 s).
    assert result.summary["invalid_frames"] == 0


# ------------------------------------------------------------- the marker set

GOOD = 'skull = ["FH1", "FH2", "FH3"]\nmandible = ["CH1", "CH2", "CH3"]\n'
BAD_SETS = {
    "strings in rest_s": (GOOD + 'rest_s = ["0", "0.4"]\n', "rest_s"),
    "rest_s reversed": (GOOD + "rest_s = [0.4, 0.0]\n", "rest_s"),
    "rest_s missing": (GOOD, "rest_s"),
    "rest_s nan": (GOOD + "rest_s = [nan, 0.4]\n", "rest_s"),
    "incisor of length 2": (GOOD + "rest_s = [0, 0.4]\nincisor_mm = [1.0, 2.0]\n", "incisor_mm"),
    "nan incisor": (GOOD + "rest_s = [0, 0.4]\nincisor_mm = [nan, 0, 0]\n", "incisor_mm"),
    "bool incisor": (GOOD + "rest_s = [0, 0.4]\nincisor_mm = [true, 0, 0]\n", "incisor_mm"),
    "huge incisor": (GOOD + "rest_s = [0, 0.4]\nincisor_mm = [1e300, 0, 0]\n", "incisor_mm"),
    "left-handed skull_axes": (
        GOOD + "rest_s = [0, 0.4]\nskull_axes = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]\n",
        "left-handed",
    ),
    "ragged skull_axes": (
        GOOD + "rest_s = [0, 0.4]\nskull_axes = [[1, 0, 0], [0, 1], [0, 0, 1]]\n",
        "skull_axes",
    ),
    "huge skull_axes": (
        GOOD + "rest_s = [0, 0.4]\nskull_axes = [[0, 0, 0], [0, 0, 0], [0, 0, 1e200]]\n",
        "orthonormal",
    ),
    "skull_axes a string": (GOOD + 'rest_s = [0, 0.4]\nskull_axes = "eye"\n', "skull_axes"),
    "typo skul": (
        'skul = ["FH1", "FH2", "FH3"]\nmandible = ["CH1", "CH2", "CH3"]\nrest_s = [0, 0.4]\n',
        "'skul'",
    ),
    "mandible a string": ('mandible = "CH1"\nrest_s = [0, 0.4]\n', "mandible"),
    "mandible missing": ('skull = ["FH1", "FH2", "FH3"]\nrest_s = [0, 0.4]\n', "mandible"),
    "empty marker name": (
        'mandible = ["CH1", "", "CH3"]\nrest_s = [0, 0.4]\n',
        "mandible",
    ),
}


@pytest.mark.parametrize("case", list(BAD_SETS))
def test_a_bad_marker_set_is_exit_1_naming_the_key(run, tmp_path, base, case):
    markers, _ = base
    text, key = BAD_SETS[case]
    line = refused(run, tmp_path, *write(tmp_path, markers, text))
    assert key in line and "marker set" in line, line


# ------------------------------------------------------------- columns, frames, options


def test_a_second_column_of_one_name_is_refused(run, tmp_path, base):
    markers, mset = base
    track, ms = write(tmp_path, markers, mset)
    head, body = track.read_text().split("\n", 1)
    cols = head.split(",")
    cols[cols.index("CH2_x")] = "CH1_x"  # two CH1_x, no CH2_x
    track.write_text(",".join(cols) + "\n" + body)
    line = refused(run, tmp_path, track, ms)
    assert "'CH1_x' appears twice" in line


def test_two_spellings_of_one_axis_are_refused(run, tmp_path, base):
    markers, mset = base
    markers = markers.copy()
    markers["CH1_X"] = markers["CH1_x"] + 1.0
    line = refused(run, tmp_path, *write(tmp_path, markers, mset))
    assert "'CH1'" in line and "'CH1_x'" in line and "'CH1_X'" in line


def test_date_time_strings_in_the_time_column_are_refused(run, tmp_path, base):
    markers, mset = base
    markers = markers.head(50).copy()
    markers["time_s"] = [f"2026-01-01 00:00:{k:02d}" for k in range(50)]
    line = refused(run, tmp_path, *write(tmp_path, markers, mset))
    assert "time_s" in line


def test_a_time_of_1e300_is_refused(run, tmp_path, base):
    markers, mset = base
    markers = markers.copy()
    markers.loc[len(markers) - 1, "time_s"] = 1e300
    line = refused(run, tmp_path, *write(tmp_path, markers, mset))
    assert "time_s" in line and "plausible" in line


def test_a_track_too_short_for_the_filter_says_how_many_frames_it_needs(run, tmp_path, base):
    markers, mset = base
    track, ms = write(tmp_path, markers.head(2), mset)
    line = refused(run, tmp_path, track, ms)
    assert "2 frames are too few" in line and "more than 15" in line and "--no-filter" in line
    out = tmp_path / "pose.parquet"
    ok = run("ingest", track, "--markers", ms, "-o", out, "--no-filter")
    assert ok.exit_code == 0, ok.stderr


@pytest.mark.parametrize("value", ["nan", "inf", "-1"])
def test_max_gap_must_be_finite_and_is_checked_before_reading(run, tmp_path, value):
    out = tmp_path / "pose.parquet"
    line = one_line_error(
        run("ingest", tmp_path / "missing.csv", "-o", out, "--max-gap-s", value), 2
    )
    assert "--max-gap-s" in line and not out.exists()
    line = one_line_error(run("ingest", "-o", out, "--max-gap-s", value), 2)
    assert "--max-gap-s" in line


def test_cutoff_must_be_a_positive_number(run, tmp_path):
    line = one_line_error(run("ingest", "-o", tmp_path / "p.parquet", "--cutoff-hz", "nan"), 2)
    assert "--cutoff-hz" in line


def test_a_cutoff_too_low_for_a_stable_design_is_a_usage_error(run, tmp_path, base):
    markers, mset = base
    track, ms = write(tmp_path, markers, mset)
    line = refused(run, tmp_path, track, ms, 2, "--cutoff-hz", "1e-12")
    assert "--cutoff-hz" in line and "too low" in line


def test_a_huge_max_gap_means_fill_every_inner_gap(run, tmp_path, base):
    markers, mset = base
    markers = markers.copy()
    markers.loc[200:300, ["CH1_x", "CH1_y", "CH1_z"]] = np.nan  # 0.4 s gap
    track, ms = write(tmp_path, markers, mset)
    out = tmp_path / "pose.parquet"
    result = run("ingest", track, "--markers", ms, "-o", out, "--max-gap-s", "1e306")
    assert result.exit_code == 0, result.stderr
    assert pd.read_parquet(out).gap_filled[200:301].all()
