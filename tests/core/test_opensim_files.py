"""OpenSim's .mot/.sto/.trc: what we write loads with OpenSim's own readers, and back."""

import json

import numpy as np
import opensim
import pandas as pd
import pytest

from masticate_cli.columns import POSE_COLUMNS, length_columns, pose_from_si
from masticate_cli.errors import BadDataError
from masticate_cli.formats.opensim import COORDINATES, marker_frame, read_mot
from masticate_cli.formats.tables import read_lengths_table, read_pose_table, write_table
from masticate_cli.kinematics.geometry import load_geometry
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.motion.ingest import read_track, track_to_poses
from masticate_cli.stages.fk import run as fk
from masticate_cli.stages.ik import run as ik
from masticate_cli.stages.ingest import run as ingest
from masticate_cli.stages.osim import run as osim

from .conftest import DATA, one_line_error, random_poses

# OpenSim logs to ./opensim.log by default: keep the suite from writing into the tree.
opensim.Logger.removeFileSink()
opensim.Logger.setLevelString("warn")


def table_values(table):
    """An opensim TimeSeriesTable's time, labels and values as numpy."""
    time = np.array(list(table.getIndependentColumn()))
    return time, list(table.getColumnLabels()), table.getMatrix().to_numpy()


def pose_frame(n=40, seed=0):
    X = random_poses(n, seed)
    df = pd.DataFrame({"time_s": np.arange(n) / 100.0})
    for k, c in enumerate(POSE_COLUMNS):
        df[c] = pose_from_si(X)[:, k]
    return df, X


def test_mot_loads_in_opensim_in_metres_and_degrees(tmp_path):
    df, X = pose_frame()
    df["valid"] = True
    df.loc[3, "valid"] = False
    path = write_table(df, tmp_path / "pose.mot", {"command": "test", "note": "a=b"})
    table = opensim.TimeSeriesTable(str(path))
    time, labels, values = table_values(table)
    assert labels == list(COORDINATES)
    keep = df["valid"].to_numpy()  # an invalid frame is left out
    np.testing.assert_array_equal(time, df["time_s"][keep])
    expected = np.column_stack([X[:, :3], np.rad2deg(X[:, 3:])])[keep]
    np.testing.assert_allclose(values, expected, rtol=1e-15, atol=0)
    assert table.getTableMetaDataString("inDegrees") == "yes"
    assert json.loads(table.getTableMetaDataString("mastic"))["note"] == "a=b"
    # The older reader the GUI's Load Motion and the tools use reads every row.
    storage = opensim.Storage(str(path))
    assert storage.isInDegrees() and storage.getSize() == keep.sum()
    last = storage.getStateVector(storage.getSize() - 1)
    assert last.getTime() == df["time_s"].iloc[-1]
    assert last.getData().get(4) == pytest.approx(df["beta_deg"].iloc[-1], rel=1e-15)
    # Read back, the left-out frame is an invalid frame again, the others exact.
    poses = read_mot(path)
    np.testing.assert_array_equal(poses.valid, keep)
    np.testing.assert_allclose(poses.time_s, df["time_s"], rtol=1e-15)
    np.testing.assert_allclose(poses.pose[keep], X[keep], rtol=1e-15, atol=1e-18)
    assert np.isnan(poses.pose[~keep]).all()


def test_our_mot_reads_back_exactly(tmp_path):
    df, X = pose_frame()
    poses = read_pose_table(write_table(df, tmp_path / "pose.mot", {}))
    np.testing.assert_allclose(poses.pose, X, rtol=1e-15, atol=1e-18)
    assert poses.valid is None


def test_we_read_a_mot_written_by_opensim(tmp_path):
    df, X = pose_frame(10, seed=2)
    labels = [f"/jointset/jaw/{c}/value" for c in COORDINATES]  # OpenSim's full paths
    table = opensim.TimeSeriesTable()
    table.setColumnLabels(labels)
    values = np.column_stack([X[:, :3], np.rad2deg(X[:, 3:])])
    for t, row in zip(df["time_s"], values, strict=True):
        table.appendRow(float(t), opensim.RowVector(row.tolist()))
    table.addTableMetaDataString("inDegrees", "yes")
    path = tmp_path / "opensim.mot"
    opensim.STOFileAdapter.write(table, str(path))
    poses = read_mot(path)
    np.testing.assert_allclose(poses.pose, X, rtol=1e-12, atol=1e-15)


def test_sto_loads_in_opensim_as_muscle_columns(tmp_path, jaw):
    out = tmp_path / "lengths.sto"
    ik(DATA / "pose_small.csv", out)
    ours = ik(DATA / "pose_small.csv", tmp_path / "lengths.parquet").outputs[0]
    ref = pd.read_parquet(ours)
    time, labels, values = table_values(opensim.TimeSeriesTable(str(out)))
    m = list(jaw.muscles)
    assert labels == m + [f"{x}_speed" for x in m] + [f"{x}_accel" for x in m]
    np.testing.assert_array_equal(time, ref["time_s"])
    for k, suffix in enumerate(("_mm", "_mm_s", "_mm_s2")):
        got = values[:, 6 * k : 6 * (k + 1)]
        np.testing.assert_allclose(got, ref[[x + suffix for x in m]] / 1000, rtol=1e-15)
    poses = read_pose_table(DATA / "pose_small.csv")  # and the lengths are the IK's
    np.testing.assert_allclose(
        values[:, :6], leg_lengths(poses.pose, jaw.skull, jaw.mandible), rtol=0, atol=1e-15
    )


def test_model_with_our_mot_reproduces_our_sto(tmp_path, jaw):
    """ingest -> .mot, ik .mot -> .sto; OpenSim drives our model with the .mot."""
    mot, sto, model_path = tmp_path / "pose.mot", tmp_path / "lengths.sto", tmp_path / "j.osim"
    ingest(None, mot)
    ik(mot, sto)
    osim(model_path)
    t_mot, labels, pose = table_values(opensim.TimeSeriesTable(str(mot)))
    t_sto, sto_labels, lengths = table_values(opensim.TimeSeriesTable(str(sto)))
    assert opensim.Storage(str(mot)).getSize() == len(t_mot)
    # The sample track has invalid frames: left out of the .mot, and of the .sto with
    # the frames beside them, where the rates are unknown.
    assert 900 < len(t_sto) < len(t_mot) < 1000
    rows = np.searchsorted(t_mot, t_sto)
    np.testing.assert_array_equal(t_mot[rows], t_sto)
    model = opensim.Model(str(model_path))
    state = model.initSystem()
    coords = [model.getCoordinateSet().get(c) for c in labels]
    actuators = [opensim.PathActuator.safeDownCast(model.getForceSet().get(m)) for m in jaw.muscles]
    cols = [sto_labels.index(m) for m in jaw.muscles]
    assert np.isfinite(pose).all() and np.isfinite(lengths).all()
    worst = 0.0
    for k in range(0, len(t_sto), 3):  # OpenSim's API works one state at a time
        for c, name, v in zip(coords, labels, pose[rows[k]], strict=True):
            c.setValue(state, np.deg2rad(v) if name in ("gamma", "beta", "alpha") else v, False)
        model.realizePosition(state)
        got = np.array([a.getLength(state) for a in actuators])
        worst = max(worst, np.abs(got - lengths[k, cols]).max())
    assert worst < 1e-12  # metres: 1e-9 mm


def test_fk_reads_sto_and_writes_mot(tmp_path, jaw):
    sto, mot = tmp_path / "lengths.sto", tmp_path / "fk.mot"
    ik(DATA / "pose_small.csv", sto)
    table = read_lengths_table(sto, jaw)
    truth = read_pose_table(DATA / "pose_small.csv")
    np.testing.assert_allclose(
        table.lengths, leg_lengths(truth.pose, jaw.skull, jaw.mandible), atol=1e-15
    )
    fk(sto, mot, guess="rest")
    _, labels, values = table_values(opensim.TimeSeriesTable(str(mot)))
    assert labels == list(COORDINATES)
    np.testing.assert_allclose(values[:, :3], truth.pose[:, :3], atol=1e-12)
    np.testing.assert_allclose(np.deg2rad(values[:, 3:]), truth.pose[:, 3:], atol=1e-10)


def test_markers_out_trc_loads_in_opensim_and_holds_the_filtered_markers(tmp_path):
    trc, pose = tmp_path / "filtered.trc", tmp_path / "pose.parquet"
    ingest(None, pose, markers_out=trc)
    table = opensim.TimeSeriesTableVec3(str(trc))
    assert table.getTableMetaDataString("Units") == "mm"
    assert float(table.getTableMetaDataString("DataRate")) == pytest.approx(250.0)
    raw = read_track(DATA.parents[1] / "masticate_cli/data/sample_tracks/chewing.csv")
    assert list(table.getColumnLabels()) == raw.names
    rows = [table.getRowAtIndex(i) for i in range(table.getNumRows())]
    xyz = np.array([[[r[j][a] for a in range(3)] for j in range(r.size())] for r in rows])
    filtered = track_to_poses(raw.source).markers.xyz * 1000
    np.testing.assert_allclose(xyz, filtered, rtol=1e-15, equal_nan=True)
    # Filtered and gap-filled: smoother than the raw track, and no gaps left that were short.
    seen = np.isfinite(raw.xyz).all(-1).all(-1) & np.isfinite(xyz).all(-1).all(-1)
    rough = np.abs(np.diff(raw.xyz[seen] * 1000, 2, axis=0)).mean()
    assert np.abs(np.diff(xyz[seen], 2, axis=0)).mean() < rough / 5
    assert np.isfinite(xyz).all(-1).sum() > np.isfinite(raw.xyz).all(-1).sum()
    # Poses from the written markers, unfiltered, are the poses ingest derived from them.
    again = track_to_poses(trc, filter=False, max_gap_s=0).table
    first = pd.read_parquet(pose)
    np.testing.assert_allclose(again[list(POSE_COLUMNS)], first[list(POSE_COLUMNS)], atol=1e-9)


def test_markers_out_csv_is_a_marker_track(tmp_path):
    csv, trc = tmp_path / "filtered.csv", tmp_path / "filtered.trc"
    ingest(None, tmp_path / "a.parquet", markers_out=csv)
    ingest(None, tmp_path / "b.parquet", markers_out=trc)
    a, b = read_track(csv), read_track(trc)
    assert a.names == b.names
    np.testing.assert_allclose(a.xyz, b.xyz, rtol=1e-15, equal_nan=True)


def test_marker_frame_is_the_contract_marker_track():
    xyz = np.arange(12, dtype=float).reshape(2, 2, 3) / 1000
    df = marker_frame(np.array([0.0, 0.1]), ["A", "B"], xyz)
    assert list(df.columns) == ["time_s", "A_x", "A_y", "A_z", "B_x", "B_y", "B_z"]
    np.testing.assert_allclose(df.iloc[1, 1:], np.arange(6, 12))


# ------------------------------------------------------------------ bad input


def write_storage(path, header, labels, rows):
    lines = [*header, "endheader", "\t".join(labels)]
    lines += ["\t".join(str(v) for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_mot_without_a_coordinate_is_exit_1_naming_it(run, tmp_path):
    labels = ["time", "x", "y", "z", "gamma", "alpha"]
    mot = write_storage(tmp_path / "p.mot", ["p", "inDegrees=yes"], labels, [[0, 0, 0, 0, 0, 0]])
    line = one_line_error(run("ik", mot, "-o", tmp_path / "l.parquet"), 1)
    assert "beta" in line and "p.mot" in line
    assert not (tmp_path / "l.parquet").exists()


def test_mot_without_in_degrees_is_exit_1(run, tmp_path):
    labels = ["time", *COORDINATES]
    mot = write_storage(tmp_path / "p.mot", ["p", "version=1"], labels, [[0] * 7, [0.01] + [0] * 6])
    line = one_line_error(run("ik", mot, "-o", tmp_path / "l.parquet", "--no-rates"), 1)
    assert "inDegrees" in line


def test_mot_in_radians_is_read_as_radians(tmp_path, jaw):
    labels = ["time", *COORDINATES]
    row = [0.0, 0.001, 0.002, -0.003, 0.1, 0.2, -0.05]
    mot = write_storage(tmp_path / "p.mot", ["p", "inDegrees=no"], labels, [row])
    np.testing.assert_allclose(read_mot(mot).pose[0], row[1:])


def test_mot_with_a_partly_nan_row_is_exit_1(run, tmp_path):
    labels = ["time", *COORDINATES]
    rows = [[0] * 7, [0.01, 0, "nan", 0, 0, 0, 0]]
    mot = write_storage(tmp_path / "p.mot", ["p", "inDegrees=yes"], labels, rows)
    line = one_line_error(run("ik", mot, "-o", tmp_path / "l.parquet", "--no-rates"), 1)
    assert "'y'" in line and "row 1" in line


def test_sto_without_a_muscle_is_exit_1(run, tmp_path, jaw):
    labels = ["time", *jaw.muscles[:5]]
    sto = write_storage(tmp_path / "l.sto", ["l", "inDegrees=no"], labels, [[0] + [0.05] * 5])
    line = one_line_error(run("fk", sto, "-o", tmp_path / "fk.parquet"), 1)
    assert jaw.muscles[5] in line


def test_storage_without_endheader_is_exit_1(run, tmp_path):
    mot = tmp_path / "p.mot"
    mot.write_text("time\tx\n0\t0\n")
    assert "endheader" in one_line_error(run("ik", mot, "-o", tmp_path / "l.parquet"), 1)


@pytest.mark.parametrize(
    "args",
    [
        ("ik", DATA / "pose_small.csv", "-o", "out.mot"),
        ("ik", DATA / "pose_small.csv", "-o", "out.trc"),
        ("fk", "-o", "out.sto"),
        ("ingest", "-o", "out.sto"),
        ("ingest", "-o", "out.trc"),
        ("ingest", "-o", "out.parquet", "--markers-out", "m.mot"),
        ("ingest", "-o", "out.parquet", "--markers-out", "m.parquet"),
    ],
)
def test_each_command_accepts_only_its_own_formats(run, tmp_path, args):
    args = [tmp_path / a if str(a).startswith(("out.", "m.")) else a for a in args]
    line = one_line_error(run(*args), 2)
    assert "unknown output extension" in line
    assert not list(tmp_path.iterdir())


def test_write_table_refuses_a_pose_table_as_sto(tmp_path):
    df, _ = pose_frame(3)
    with pytest.raises(BadDataError, match=r"a \.sto holds muscle lengths"):
        write_table(df, tmp_path / "x.sto", {})
    assert not list(tmp_path.iterdir())


def test_length_columns_helper_matches_sto_names(jaw):
    # The .sto names are the lengths table's columns without their unit.
    assert [c.removesuffix("_mm") for c in length_columns(jaw.muscles)] == list(jaw.muscles)


def test_frames_left_out_of_a_mot_come_back_as_invalid_frames(tmp_path):
    parquet, mot = tmp_path / "pose.parquet", tmp_path / "pose.mot"
    ingest(None, parquet)
    ingest(None, mot)
    valid = pd.read_parquet(parquet)["valid"].to_numpy()
    first, last = np.flatnonzero(valid)[[0, -1]]
    inside = valid[first : last + 1]
    assert (~inside).sum() > 10  # the sample track has gaps inside
    poses = read_mot(mot)
    np.testing.assert_array_equal(poses.valid, inside)
    report = ik(mot, tmp_path / "lengths.parquet")  # uniform again: rates work
    assert report.summary["invalid_frames"] == (~inside).sum()
    assert report.summary["rate_hz"] == pytest.approx(250.0)


def test_fk_mot_leaves_out_unconverged_frames(tmp_path):
    df, X = pose_frame(5)
    df["converged"] = [True, True, False, True, True]
    write_table(df, tmp_path / "fk.mot", {})
    time, _, values = table_values(opensim.TimeSeriesTable(str(tmp_path / "fk.mot")))
    np.testing.assert_array_equal(time, df["time_s"][df["converged"]])
    np.testing.assert_allclose(values[:, :3], X[df["converged"], :3], rtol=1e-15)


def test_markers_out_csv_is_taken_as_a_marker_track_by_ik(run, tmp_path):
    csv = tmp_path / "filtered.csv"
    ingest(None, tmp_path / "pose.parquet", markers_out=csv)
    result = run("ik", csv, "-o", tmp_path / "lengths.parquet")
    assert result.exit_code == 0, result.stderr
    # Read as markers (ingested again, so low-passed a second time), not as a table:
    # the same frames are invalid and the lengths are those of the first ingest's poses
    # up to what a second 7 Hz pass takes off the chewing (0.24 mm measured).
    got = pd.read_parquet(tmp_path / "lengths.parquet")
    poses = read_pose_table(tmp_path / "pose.parquet")
    np.testing.assert_array_equal(got["valid"], poses.mask)
    jaw = load_geometry()
    names = length_columns(jaw.muscles)
    ok = poses.mask
    want = leg_lengths(poses.pose[ok], jaw.skull, jaw.mandible) * 1000
    assert np.abs(got.loc[ok, names].to_numpy() - want).max() < 0.5


def test_fk_reads_a_sto_written_by_opensim(tmp_path, jaw):
    truth = read_pose_table(DATA / "pose_small.csv")
    L = leg_lengths(truth.pose, jaw.skull, jaw.mandible)
    table = opensim.TimeSeriesTable()
    table.setColumnLabels(list(jaw.muscles))
    for t, row in zip(truth.time_s, L, strict=True):
        table.appendRow(float(t), opensim.RowVector(row.tolist()))
    sto = tmp_path / "MuscleAnalysis_Length.sto"
    opensim.STOFileAdapter.write(table, str(sto))
    got = read_lengths_table(sto, jaw)
    np.testing.assert_allclose(got.lengths, L, rtol=1e-12)
    fk(sto, tmp_path / "fk.parquet", guess="rest")
    np.testing.assert_allclose(
        pd.read_parquet(tmp_path / "fk.parquet")[list(POSE_COLUMNS[:3])] / 1000,
        truth.pose[:, :3],
        atol=1e-10,
    )


def test_opensim_ik_on_our_skull_frame_trc_reproduces_our_poses(tmp_path):
    """OpenSim's own IK, on the model with markers and the filtered markers in {S}."""
    track = DATA.parents[1] / "masticate_cli/data/sample_tracks/chewing.csv"  # head moves
    trc, mot, model_path = tmp_path / "f.trc", tmp_path / "p.mot", tmp_path / "j.osim"
    ingest(track, mot, markers_out=trc, markers_frame="skull")
    report = osim(model_path, track=track)
    assert set(report.summary["markers"].values()) == {"ground", "mandible"}
    model = opensim.Model(str(model_path))
    state = model.initSystem()
    assert model.getMarkerSet().getSize() == 8
    reference = opensim.MarkersReference(str(trc), opensim.SetMarkerWeights())  # weight 1 each
    solver = opensim.InverseKinematicsSolver(
        model, reference, opensim.SimTKArrayCoordinateReference(), 0.0
    )
    solver.setAccuracy(1e-10)
    ours = read_mot(mot)
    coords = [model.getCoordinateSet().get(c) for c in COORDINATES]
    frames = np.flatnonzero(ours.mask)[::5]
    state.setTime(float(ours.time_s[frames[0]]))
    solver.assemble(state)
    got = np.empty((len(frames), 6))
    for i, k in enumerate(frames):  # OpenSim's IK tracks one frame at a time
        state.setTime(float(ours.time_s[k]))
        solver.track(state)
        got[i] = [c.getValue(state) for c in coords]
    # The same least-squares problem as our rigid fits: equal to the solver's accuracy.
    np.testing.assert_allclose(got[:, :3], ours.pose[frames, :3], rtol=0, atol=1e-8)
    np.testing.assert_allclose(got[:, 3:], ours.pose[frames, 3:], rtol=0, atol=1e-7)
    assert np.ptp(ours.pose[frames, 4]) > np.deg2rad(5)  # the jaw does move


def test_markers_frame_is_checked_before_anything_is_written(run, tmp_path):
    out = tmp_path / "pose.parquet"
    args = ("ingest", "-o", out, "--markers-out", tmp_path / "m.trc", "--markers-frame", "head")
    assert "--markers-frame" in one_line_error(run(*args), 2)
    assert not list(tmp_path.iterdir())
