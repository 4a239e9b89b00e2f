"""Marker tracks in, IP pose out: filter, gaps, rigid fits, bad tracks."""

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation

from masticate_cli.columns import POSE_COLUMNS, pose_to_si
from masticate_cli.errors import BadDataError
from masticate_cli.formats.tables import read_metadata
from masticate_cli.motion.filtering import butter_design, lowpass
from masticate_cli.motion.ingest import track_to_poses
from masticate_cli.motion.rigid import rigid_fit
from masticate_cli.resources import data_path
from masticate_cli.synth import markerset_toml, synth_track

from .conftest import one_line_error

FS = 250.0


def _write(tmp_path, markers, markerset, name="track.csv"):
    path = tmp_path / name
    markers.to_csv(path, index=False)
    mset = tmp_path / "markers.toml"
    mset.write_text(markerset_toml(markerset))
    return path, mset


def _errors(result, truth):
    v = result.poses.valid
    e = result.table[list(POSE_COLUMNS)].to_numpy()[v] - truth[list(POSE_COLUMNS)].to_numpy()[v]
    pos = np.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1)))
    ang = np.sqrt(np.mean(e[:, 3:] ** 2, axis=0)).max()
    return pos, ang


@pytest.mark.parametrize("kind", ["chewing", "opening"])
def test_pose_recovered_within_0_3_mm_and_deg_with_the_head_moving(jaw, tmp_path, kind):
    markers, truth, mset = synth_track(kind, jaw, seed=7)
    path, ms = _write(tmp_path, markers, mset)
    result = track_to_poses(path, markers=ms)
    pos, ang = _errors(result, truth)
    assert pos < 0.3 and ang < 0.3, (pos, ang)
    # The head really moved: the forehead markers travel several mm.
    fh = markers[["FH2_x", "FH2_y", "FH2_z"]].to_numpy()
    assert np.nanmax(np.linalg.norm(fh - fh[0], axis=1)) > 3.0


def test_pure_rigid_motion_without_noise_is_recovered_exactly(jaw, tmp_path):
    markers, truth, mset = synth_track(
        "opening", jaw, seed=3, noise_mm=0, jitter_mm=0, dropouts=False
    )
    path, ms = _write(tmp_path, markers, mset)
    markers.to_csv(path, index=False, float_format="%.12f")
    result = track_to_poses(path, markers=ms, filter=False)
    e = result.table[list(POSE_COLUMNS)].to_numpy() - truth[list(POSE_COLUMNS)].to_numpy()
    assert np.abs(e[:, :3]).max() < 1e-6  # mm
    assert np.abs(e[:, 3:]).max() < 1e-6  # deg


def test_head_fixed_recording_without_skull_markers(jaw, tmp_path):
    markers, truth, mset = synth_track("chewing", jaw, seed=2, head=False)
    assert mset["skull"] == [] and not any(c.startswith("FH") for c in markers.columns)
    path, ms = _write(tmp_path, markers, mset)
    pos, ang = _errors(track_to_poses(path, markers=ms), truth)
    assert pos < 0.3 and ang < 0.3


def test_long_gap_in_a_cluster_gives_invalid_frames_not_invented_data(jaw, tmp_path):
    markers, _truth, mset = synth_track("chewing", jaw, seed=1)
    path, ms = _write(tmp_path, markers, mset)
    result = track_to_poses(path, markers=ms)
    t = result.table.time_s
    gap = (t >= 3.0) & (t < 3.2)  # two of four mandible markers gone for 0.2 s
    assert not result.table.valid[gap].any()
    assert result.table.loc[gap, list(POSE_COLUMNS)].isna().all().all()
    assert result.table.valid[~gap].all()


def test_short_gap_is_filled_and_flagged(jaw, tmp_path):
    markers, _truth, mset = synth_track("chewing", jaw, seed=1)
    path, ms = _write(tmp_path, markers, mset)
    result = track_to_poses(path, markers=ms)
    t = result.table.time_s
    short = (t >= 1.3) & (t < 1.36)  # CH4 for 0.06 s
    assert result.table.gap_filled[short].all()
    assert result.table.valid[short].all()
    # Three of the four mandible markers stay in view: CH4 is rebuilt from the rest shape.
    assert (result.table.mandible_markers_rebuilt[short] == 1).all()
    assert (
        result.summary["rebuilt_samples"]
        == short.sum() + (result.table.skull_markers_rebuilt).sum()
    )


def test_filter_passes_3_hz_stops_20_hz_without_lag():
    t = np.arange(0, 8, 1 / FS)
    for f, check in ((3.0, "pass"), (20.0, "stop")):
        x = np.sin(2 * np.pi * f * t)
        y, _design = lowpass(x[:, None], FS, cutoff_hz=7.0)
        inner = slice(500, -500)
        gain = np.std(y[inner, 0]) / np.std(x[inner])
        if check == "pass":
            assert gain > 0.99
            lag = np.argmax(np.correlate(y[inner, 0], x[inner], "full")) - (len(x[inner]) - 1)
            assert lag == 0
            np.testing.assert_allclose(y[inner, 0], x[inner], atol=0.01)
        else:
            assert gain < 0.05


def test_winter_correction_puts_minus_3_db_at_the_cutoff():
    from scipy.signal import butter, sosfreqz

    design = butter_design(7.0, FS, 4)
    assert design["design_hz"] > 7.0
    sos = butter(4, design["design_hz"], fs=FS, output="sos")
    _, h = sosfreqz(sos, worN=[7.0], fs=FS)
    assert abs(np.abs(h[0]) ** 2 - 1 / np.sqrt(2)) < 1e-9  # double pass: |H|^2 = -3 dB


def test_rigid_fit_matches_scipy_align_vectors():
    rng = np.random.default_rng(0)
    ref = rng.uniform(-30, 30, (5, 3))
    R_true = Rotation.random(3, random_state=1).as_matrix()
    pts = np.einsum("tij,mj->tmi", R_true, ref) + rng.uniform(-5, 5, (3, 1, 3))
    pts += rng.normal(0, 0.1, pts.shape)
    R, _t, rms, n = rigid_fit(ref, pts)
    for k in range(3):
        rot, _ = Rotation.align_vectors(pts[k] - pts[k].mean(0), ref - ref.mean(0))
        np.testing.assert_allclose(R[k], rot.as_matrix(), atol=1e-9)
    assert (n == 5).all() and np.all(rms > 0.05) and np.all(rms < 0.3)


def test_rigid_fit_needs_three_markers():
    ref = np.array([[10.0, 0, 0], [0, 10, 0], [0, 0, 10], [5, 5, 5]])
    pts = np.stack([ref, ref, ref]) + 1.0
    pts[1, 0] = np.nan  # three seen
    pts[2, :2] = np.nan  # two seen
    R, t, rms, n = rigid_fit(ref, pts)
    assert n.tolist() == [4, 3, 2]
    np.testing.assert_allclose(R[:2], np.stack([np.eye(3)] * 2), atol=1e-12)
    np.testing.assert_allclose(t[:2], 1.0, atol=1e-12)
    assert np.isnan(R[2]).all() and np.isnan(rms[2])


def test_trc_and_csv_give_the_same_pose(jaw, tmp_path):
    markers, _truth, mset = synth_track("opening", jaw, seed=4, duration_s=2.0)
    path, ms = _write(tmp_path, markers, mset)
    names = [c[:-2] for c in markers.columns if c.endswith("_x")]
    lines = [
        "PathFileType\t4\t(X/Y/Z)\ttrack.trc",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames",
        f"250\t250\t{len(markers)}\t{len(names)}\tmm\t250\t1\t{len(markers)}",
        "Frame#\tTime\t" + "\t\t\t".join(names),
        "\t\t" + "\t".join(f"{a}{i + 1}" for i in range(len(names)) for a in "XYZ"),
        "",
    ]
    for k, row in markers.iterrows():
        cells = [
            "" if np.isnan(v) else f"{v:.6f}"
            for n in names
            for v in row[[f"{n}_x", f"{n}_y", f"{n}_z"]]
        ]
        lines.append(f"{k + 1}\t{row.time_s:.6f}\t" + "\t".join(cells))
    trc = tmp_path / "track.trc"
    trc.write_text("\n".join(lines) + "\n")
    a = track_to_poses(path, markers=ms).table
    b = track_to_poses(trc, markers=ms).table
    np.testing.assert_allclose(b[list(POSE_COLUMNS)], a[list(POSE_COLUMNS)], atol=1e-5)


def test_frame_column_with_fps(jaw, tmp_path, run):
    markers, _truth, mset = synth_track("chewing", jaw, seed=5, duration_s=2.0)
    markers = markers.rename(columns={"time_s": "frame"})
    markers["frame"] = np.arange(len(markers))
    path, ms = _write(tmp_path, markers, mset)
    out = tmp_path / "pose.parquet"
    line = one_line_error(run("ingest", path, "--markers", ms, "-o", out), 2)
    assert "--fps" in line
    result = run("ingest", path, "--markers", ms, "-o", out, "--fps", 250)
    assert result.exit_code == 0, result.stderr
    assert "250 Hz" in result.stdout


def test_ingest_command_records_filter_settings(run, tmp_path):
    out = tmp_path / "pose.parquet"
    result = run("ingest", "-o", out, "--cutoff-hz", 6)
    assert result.exit_code == 0, result.stderr
    meta = read_metadata(out)
    f = meta["ingest"]["filter"]
    assert f["cutoff_hz"] == 6 and f["order_per_pass"] == 4 and f["design_hz"] > 6
    assert meta["ingest"]["rate_hz"] == pytest.approx(250.0)
    df = pd.read_parquet(out)
    for c in ("valid", "skull_rms_mm", "mandible_rms_mm", *POSE_COLUMNS):
        assert c in df.columns


def test_ik_chains_ingest_for_a_marker_track(run, jaw, tmp_path):
    out = tmp_path / "l.parquet"
    result = run("ik", data_path("sample_tracks/chewing.csv"), "-o", out)
    assert result.exit_code == 0, result.stderr
    df = pd.read_parquet(out)
    truth = pd.read_csv(data_path("sample_tracks/chewing_truth.csv"))
    from masticate_cli.kinematics.legs import leg_lengths

    L_true = leg_lengths(pose_to_si(truth[list(POSE_COLUMNS)].to_numpy()), jaw.skull, jaw.mandible)
    got = df[[f"{m}_mm" for m in jaw.muscles]].to_numpy()
    ok = df.valid.to_numpy()
    assert np.sqrt(np.mean((got[ok] - L_true[ok] * 1000) ** 2)) < 0.3


BAD_TRACKS = {
    "missing a marker column": ("time_s,A_x,A_y\n0,1,2\n", "lacks one of its"),
    "marker of the set absent": (None, "is not in the track"),
    "non-numeric cell": ("time_s,{cols}\n0,{vals}\n0.004,{bad}\n", "not a number"),
    "time going backwards": (
        "time_s,{cols}\n0.004,{vals}\n0.0,{vals}\n",
        "not strictly increasing",
    ),
    "empty file": ("", "cannot read"),
}


@pytest.mark.parametrize("case", list(BAD_TRACKS))
def test_bad_tracks_exit_1_with_one_line_and_no_output(run, tmp_path, case):
    content, words = BAD_TRACKS[case]
    names = ["CH1", "CH2", "CH3", "CH4"]
    cols = ",".join(f"{n}_{a}" for n in names for a in "xyz")
    vals = ",".join(["1.0"] * 12)
    bad = ",".join(["1.0"] * 11 + ["x1"])
    if content is None:
        three = ",".join(f"{n}_{a}" for n in names[:3] for a in "xyz")
        content = f"time_s,{three}\n0,{vals[:35]}\n0.004,{vals[:35]}\n"
    track = tmp_path / "t.csv"
    track.write_text(content.format(cols=cols, vals=vals, bad=bad))
    ms = tmp_path / "m.toml"
    ms.write_text('skull = []\nmandible = ["CH1", "CH2", "CH3", "CH4"]\nrest_s = [0.0, 0.4]\n')
    out = tmp_path / "pose.parquet"
    line = one_line_error(run("ingest", track, "--markers", ms, "-o", out), 1)
    assert words in line, line
    assert not out.exists()


def test_cluster_of_fewer_than_three_markers_is_refused(run, tmp_path):
    ms = tmp_path / "m.toml"
    ms.write_text('skull = []\nmandible = ["CH1", "CH2"]\nrest_s = [0.0, 0.4]\n')
    line = one_line_error(run("ingest", "-o", tmp_path / "p.parquet", "--markers", ms), 1)
    assert "at least 3" in line


def test_cutoff_above_nyquist_is_usage_error(run, tmp_path):
    line = one_line_error(run("ingest", "-o", tmp_path / "p.parquet", "--cutoff-hz", 200), 2)
    assert "cutoff" in line


def test_synth_command_writes_a_track_its_truth_and_marker_set_into_a_new_folder(run, tmp_path):
    out = tmp_path / "new" / "tracks"
    result = run("synth", "opening", "-o", out, "--seed", 2, "--duration-s", 2)
    assert result.exit_code == 0, result.stderr
    markers = pd.read_csv(out / "opening.csv")
    truth = pd.read_csv(out / "opening_truth.csv")
    assert len(markers) == len(truth) == 500
    assert "skull" in (out / "opening_markers.toml").read_text()


def test_skull_frame_markers_take_out_head_motion(jaw):
    from masticate_cli.motion.ingest import read_track, skull_frame_markers
    from masticate_cli.motion.markerset import read_markerset
    from masticate_cli.resources import data_path

    track = read_track(data_path("sample_tracks/chewing.csv"))
    mset = read_markerset()
    in_skull, rest = skull_frame_markers(track, mset)
    skull = [track.names.index(n) for n in mset.skull]
    mandible = [track.names.index(n) for n in mset.mandible]

    def spread_mm(xyz):
        return np.nanmax(np.linalg.norm(xyz - np.nanmean(xyz, axis=0), axis=-1)) * 1000

    # The head moves by centimetres in the lab; in {S} its markers stay within the noise.
    assert spread_mm(track.xyz[:, skull]) > 10
    assert spread_mm(in_skull.xyz[:, skull]) < 2
    np.testing.assert_allclose(np.nanmean(in_skull.xyz[:, skull], axis=0), rest[skull], atol=5e-4)
    # Rigid: distances between mandible markers are those of the lab frame.
    d_lab = np.linalg.norm(track.xyz[:, mandible[0]] - track.xyz[:, mandible[1]], axis=-1)
    d_s = np.linalg.norm(in_skull.xyz[:, mandible[0]] - in_skull.xyz[:, mandible[1]], axis=-1)
    np.testing.assert_allclose(d_s, d_lab, atol=1e-12, equal_nan=True)


def _step(table, truth, edge_s):
    """Largest frame-to-frame IP move beyond the truth's within 0.1 s of an instant, mm."""
    got = table[list(POSE_COLUMNS[:3])].to_numpy()
    true = truth[list(POSE_COLUMNS[:3])].to_numpy()
    extra = np.linalg.norm(np.diff(got, axis=0), axis=1) - np.linalg.norm(
        np.diff(true, axis=0), axis=1
    )
    near = np.abs(table.time_s.to_numpy()[1:] - edge_s) < 0.1
    return float(np.nanmax(extra[near]))


def test_a_marker_hidden_for_half_a_second_is_rebuilt_without_a_step(jaw, tmp_path):
    markers, truth, mset = synth_track("chewing", jaw, seed=4, dropouts=False)
    complete = track_to_poses(_write(tmp_path, markers, mset)[0], markers=tmp_path / "markers.toml")
    gone = (markers.time_s >= 1.5) & (markers.time_s < 2.0)  # CH2 of four, 0.5 s
    holed = markers.copy()
    holed.loc[gone, ["CH2_x", "CH2_y", "CH2_z"]] = np.nan
    path, ms = _write(tmp_path, holed, mset, name="holed.csv")
    result = track_to_poses(path, markers=ms)  # the gap is 5 x --max-gap-s: no spline
    assert result.table.valid.all()
    assert (result.table.mandible_markers_rebuilt[gone] == 1).all()
    assert (result.table.mandible_markers_rebuilt[~gone] == 0).all()
    # Within the noise of the complete track's pose, and no step at either edge.
    pos_c, _ = _errors(complete, truth)
    diff = result.table[list(POSE_COLUMNS[:3])] - complete.table[list(POSE_COLUMNS[:3])]
    assert np.linalg.norm(diff.to_numpy(), axis=1).max() < 3 * pos_c
    for edge in (1.5, 2.0):
        assert _step(result.table, truth, edge) < 0.05, edge


def test_the_bundled_tracks_skull_dropout_no_longer_steps_the_pose():
    from masticate_cli.resources import sample_track

    path = sample_track("chewing")
    truth = pd.read_csv(path.parent / "chewing_truth.csv")
    result = track_to_poses(path)
    # FH4 (one of four skull markers) is gone from 2.0 s to 2.3 s: before the
    # rebuild, the pose stepped by 0.65 mm beyond the truth's own motion there.
    assert (
        result.table.skull_markers_rebuilt[(truth.time_s >= 2.0) & (truth.time_s < 2.3)] == 1
    ).all()
    assert _step(result.table, truth, 2.0) < 0.05
    assert _step(result.table, truth, 2.3) < 0.05


def test_a_cluster_with_fewer_than_3_seen_is_not_rebuilt(jaw, tmp_path):
    markers, _truth, mset = synth_track("chewing", jaw, seed=1)
    result = track_to_poses(_write(tmp_path, markers, mset)[0], markers=tmp_path / "markers.toml")
    gap = (result.table.time_s >= 3.0) & (result.table.time_s < 3.2)  # two of four gone
    assert (result.table.mandible_markers_rebuilt[gap] == 0).all()
    assert not result.table.valid[gap].any()


def test_a_slipping_marker_is_warned_naming_the_cluster(jaw, tmp_path):
    markers, _truth, mset = synth_track("chewing", jaw, seed=5, dropouts=False)
    slip = markers.time_s >= 2.5
    markers.loc[slip, "CH1_z"] += 8.0  # the chin marker slides 8 mm down the skin
    path, ms = _write(tmp_path, markers, mset)
    result = track_to_poses(path, markers=ms)
    assert len(result.warnings) == 1
    line = result.warnings[0]
    assert line.startswith("mandible rigid fit residual above 2 mm")
    rms = result.table.mandible_rms_mm
    assert rms[markers.time_s < 2.4].max() < 1.0  # the cluster fits to the noise before the slip
    assert f"in {(rms > 2.0).sum()} frame(s)" in line and (rms[slip] > 2.0).mean() > 0.9
    assert result.table.valid.all()  # far below the cluster's size: flagged, not dropped


def test_markers_that_are_not_one_rigid_body_are_refused(jaw, tmp_path):
    markers, _truth, mset = synth_track("chewing", jaw, seed=5, dropouts=False)
    # The unsorted template: every label under mandible, head and jaw mixed.
    mixed = {"skull": [], "mandible": mset["skull"] + mset["mandible"]}
    markers.loc[markers.time_s > 0.5, ["FH1_x", "FH2_x"]] += 400.0  # and a head that moves far
    path, ms = _write(tmp_path, markers, mset | mixed)
    with pytest.raises(BadDataError, match=r"the mandible markers do not move as one rigid body"):
        track_to_poses(path, markers=ms)


def test_the_low_pass_edge_transient_at_a_long_gap_is_small():
    from masticate_cli.resources import sample_track

    path = sample_track("chewing")
    truth = pd.read_csv(path.parent / "chewing_truth.csv")
    table = track_to_poses(path).table
    e = table[list(POSE_COLUMNS)].to_numpy() - truth[list(POSE_COLUMNS)].to_numpy()
    # CH2 and CH3 (two of four) are gone from 3.0 s to 3.2 s. sosfiltfilt's own end
    # reflection put 0.51 mm in the last 0.06 s before the gap and 0.84 deg after it.
    before = ((table.time_s >= 2.94) & (table.time_s < 3.0)).to_numpy()
    assert np.linalg.norm(e[before, :3], axis=1).max() < 0.4
    assert np.nanmax(np.abs(e[table.valid.to_numpy(), 3:])) < 0.6
