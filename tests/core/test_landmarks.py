"""Landmarks: a synthetic head, jaw and pointer; holds on the incisor and both condyles.

The truth is the simulation's: landmark positions in {S}, the IP pose per frame
of the chewing trial, and from them the condyles' paths P + R c.
"""

import numpy as np
import pandas as pd
import pytest

from masticate_cli.columns import POSE_COLUMNS, pose_to_si
from masticate_cli.errors import BadDataError
from masticate_cli.kinematics.rotation import euler_to_matrix
from masticate_cli.motion.holds import still_window
from masticate_cli.motion.ingest import track_to_poses
from masticate_cli.motion.landmarks import (
    calibrate,
    landmark_paths,
    read_landmarks,
    write_landmarks,
)
from masticate_cli.stages import ingest
from masticate_cli.synth import HOLD_S

from ..sessions import write_session


@pytest.fixture(scope="module")
def session(tmp_path_factory, jaw):
    folder = tmp_path_factory.mktemp("session")
    truth = write_session(folder, jaw)
    lms = calibrate(truth["protocol"])
    write_landmarks(lms, folder / "LANDMARKS.toml")
    return truth | {"folder": folder, "lms": lms}


def test_holds_are_found_inside_the_still_part(session):
    for lm in session["lms"].landmarks:
        a, b = lm.window_s
        assert HOLD_S[0] <= a < HOLD_S[0] + 0.2 and HOLD_S[1] - 0.2 < b <= HOLD_S[1], lm


def test_landmarks_file_round_trips(session):
    back = read_landmarks(session["folder"] / "LANDMARKS.toml")
    for a, b in zip(session["lms"].landmarks, back.landmarks, strict=True):
        assert (a.name, a.body) == (b.name, b.body)
        np.testing.assert_allclose(a.position, b.position, atol=1e-9)  # 6 decimals of mm
    for body, (names, shape) in session["lms"].clusters.items():
        assert back.clusters[body][0] == names
        np.testing.assert_allclose(back.clusters[body][1], shape, atol=1e-9)


def _pose_error(table, truth):
    v = table.valid.to_numpy()
    e = table[list(POSE_COLUMNS)].to_numpy()[v] - truth[list(POSE_COLUMNS)].to_numpy()[v]
    return np.sqrt(np.mean(np.sum(e[:, :3] ** 2, axis=1)))


def test_ingest_with_landmarks_gives_the_ip_pose_and_condyle_paths(session, jaw, tmp_path):
    folder = session["folder"]
    report = ingest.run(
        session["chewing"],
        tmp_path / "pose.parquet",
        markers=session["markers"],
        landmarks=folder / "LANDMARKS.toml",
        landmarks_out=tmp_path / "lm.parquet",
    )
    assert report.warnings == []
    pose = pd.read_parquet(tmp_path / "pose.parquet")
    truth = session["truth"]
    # The noise floor: the same track ingested with the IP typed in, exactly.
    typed = tmp_path / "typed.toml"
    text = (
        session["markers"]
        .read_text()
        .replace(
            "incisor_mm = [0.0, 0.0, 0.0]",
            "incisor_mm = [" + ", ".join(map(str, session["incisor_lab_mm"])) + "]",
        )
    )
    typed.write_text(text)
    floor = _pose_error(track_to_poses(session["chewing"], markers=typed).table, truth)
    assert _pose_error(pose, truth) < 1.2 * floor + 0.05, (_pose_error(pose, truth), floor)

    lm = pd.read_parquet(tmp_path / "lm.parquet")
    assert list(lm.columns) == [
        "time_s",
        *(f"{n}_{a}_mm" for n in ("incisor", "condyle_l", "condyle_r") for a in "xyz"),
        "valid",
    ]
    X = pose_to_si(truth[list(POSE_COLUMNS)].to_numpy())
    R = euler_to_matrix(X[:, 3:])
    v = lm.valid.to_numpy()
    assert (v == pose.valid.to_numpy()).all()
    for k, name in enumerate(("condyle_l", "condyle_r")):
        true = (X[:, :3] + R @ jaw.condyles[k]) * 1000.0
        got = lm[[f"{name}_{a}_mm" for a in "xyz"]].to_numpy()
        err = np.linalg.norm(got[v] - true[v], axis=1)
        assert np.sqrt(np.mean(err**2)) < 0.5 and err.max() < 1.5, (name, err.max())
        assert np.isnan(got[~v]).all()
    # The incisor landmark is the IP itself: its path is the pose's position.
    np.testing.assert_allclose(
        lm[[f"incisor_{a}_mm" for a in "xyz"]].to_numpy()[v],
        pose[["x_mm", "y_mm", "z_mm"]].to_numpy()[v],
        atol=1e-9,
    )


def test_landmark_paths_move_mandible_points_with_the_pose_and_keep_skull_points():
    from masticate_cli.track import PoseTable

    t = np.arange(3) * 0.1
    X = np.array([[0, 0, 0, 0, 0, 0], [1e-3, 0, 0, 0, 0, 0], [0, 0, 0, 0, np.pi / 2, 0]], float)
    poses = PoseTable(t, X, np.ones(3, bool), "<arrays>", {})
    q = np.array([0.0, 0.0, -0.01])
    df = landmark_paths(poses, {"chin": ("mandible", q), "nasion": ("skull", q)})
    chin = df[["chin_x_mm", "chin_y_mm", "chin_z_mm"]].to_numpy()
    # Ry(90 deg) carries (0, 0, -10) mm to (-10, 0, 0) mm.
    np.testing.assert_allclose(chin, [[0, 0, -10], [1, 0, -10], [-10, 0, 0]], atol=1e-12)
    assert (df[["nasion_x_mm", "nasion_y_mm", "nasion_z_mm"]].to_numpy() == [0, 0, -10]).all()


def test_landmarks_in_lab_coordinates_need_no_pointer(session, tmp_path):
    # A lab without a pointer: the incisor written in lab coordinates at rest.
    ip = ", ".join(f"{v:.6f}" for v in session["incisor_lab_mm"])
    path = tmp_path / "lab.toml"
    path.write_text(f'[[landmark]]\nname = "incisor"\nbody = "mandible"\nposition_mm = [{ip}]\n')
    report = ingest.run(
        session["chewing"],
        tmp_path / "pose.parquet",
        markers=session["markers"],
        landmarks=path,
    )
    got = pd.read_parquet(report.outputs[0])
    typed = track_to_poses(session["chewing"], markers=session["markers"]).table
    assert _pose_error(got, session["truth"]) < 0.3
    assert not np.allclose(got.x_mm, typed.x_mm, equal_nan=True)  # incisor_mm = 0 was not used


def test_a_tip_that_never_stays_still_is_refused():
    rate = 250.0
    t = np.arange(500) / rate
    local = np.column_stack([0.02 * np.sin(2 * np.pi * 0.5 * t), 0 * t, 0 * t])  # 63 mm/s peak
    local[:, 1] = 0.01 * t  # and a steady 10 mm/s drift
    with pytest.raises(BadDataError, match=r"never stays still for 0.3 s"):
        still_window(local, t, rate, source="hold.csv")


def test_the_notebook_api_calibrates_and_gives_si_paths(session, jaw):
    import masticate_cli as mc

    folder = session["folder"]
    fit = mc.calibrate_pointer(mc.read_markers(folder / "pivot.csv"), ["P1", "P2", "P3"])
    assert np.linalg.norm(fit.divot - np.array([300.0, -150.0, 900.0]) / 1000) < 1e-3  # metres
    lms = mc.read_landmarks(folder / "LANDMARKS.toml")
    track = mc.read_markers(session["chewing"])
    poses = mc.markers_to_poses(track, session["markers"], landmarks=lms)
    paths = mc.landmark_paths(poses, lms, track, session["markers"])
    np.testing.assert_allclose(paths["incisor"][poses.valid], poses.pose[poses.valid, :3])
    X = pose_to_si(session["truth"][list(POSE_COLUMNS)].to_numpy())
    true = X[:, :3] + euler_to_matrix(X[:, 3:]) @ jaw.condyles[0]
    v = poses.valid
    assert np.abs(paths["condyle_l"][v] - true[v]).max() < 1.5e-3  # metres


@pytest.mark.parametrize(
    "text",
    [
        '[[landmark]]\nname = "incisor"\nbody = "mandible"\nposition_mm = ["a", 0, 0]\n',
        '[[landmark]]\nname = "incisor"\nbody = "jaw"\nposition_mm = [0, 0, 0]\n',
        '[clusters]\nmandible = 3\n[[landmark]]\nname = "i"\nbody = "skull"\n'
        "position_mm = [0, 0, 0]\n",
        '[clusters.mandible]\nmarkers = ["A", "B", "C"]\nshape_mm = [[0, 0], [1, 1]]\n',
        "landmark = 3\n",
        "nothing = 1\n",
    ],
)
def test_a_bad_landmarks_file_is_bad_data(tmp_path, text):
    path = tmp_path / "lm.toml"
    path.write_text(text)
    with pytest.raises(BadDataError, match=rf"^landmarks {path}: "):
        read_landmarks(path)


def test_landmarks_record_their_provenance_and_need_an_incisor(session, tmp_path):
    import tomllib

    doc = tomllib.loads((session["folder"] / "LANDMARKS.toml").read_text())
    assert doc["provenance"]["tool"] == "mastic" and doc["provenance"]["command"]
    path = tmp_path / "no_ip.toml"
    path.write_text(
        '[[landmark]]\nname = "condyle_l"\nbody = "mandible"\nposition_mm = [0, 0, 0]\n'
    )
    with pytest.raises(BadDataError, match=r"no landmark named 'incisor' \(the IP\)"):
        ingest.run(session["chewing"], tmp_path / "p.parquet", landmarks=path)
    assert not (tmp_path / "p.parquet").exists()
