"""``mastic calibrate`` and ``ingest --landmarks`` on the command line; bad protocols.

Each bad input: one line on stderr, exit 1, nothing written.
"""

import re
import tomllib

import numpy as np
import pandas as pd
import pytest

from masticate_cli.formats.tables import read_table

from ..helpers import one_line_error
from ..sessions import write_session


@pytest.fixture(scope="module")
def folder(tmp_path_factory, jaw):
    folder = tmp_path_factory.mktemp("cal")
    write_session(folder, jaw)
    return folder


def test_calibrate_then_ingest_with_landmarks(run, folder, tmp_path):
    out = tmp_path / "LANDMARKS.toml"
    result = run("calibrate", folder / "protocol.toml", "-o", out)
    assert result.exit_code == 0, result.stderr
    assert "pivot" in result.stdout and "condyle_l (mandible): still" in result.stdout
    result = run(
        "ingest", folder / "chewing.csv", "--markers", folder / "set.toml",
        "--landmarks", out, "-o", tmp_path / "pose.csv", "--landmarks-out", tmp_path / "lm.csv",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    lm = read_table(tmp_path / "lm.csv")
    assert {"condyle_l_x_mm", "condyle_r_z_mm", "valid"} <= set(lm.columns)
    assert np.isfinite(lm.condyle_l_x_mm[lm.valid]).all()


def _protocol(folder, tmp_path, old, new):
    """A copy of the session's protocol beside its files, with one edit."""
    text = (folder / "protocol.toml").read_text()
    assert old in text
    path = folder / f"edited_{abs(hash((old, new)))}.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "fragment"),
    [
        ('"P3"]', '"P9"]', "marker 'P9' of marker set"),
        ('trial = "condyle_l.csv"', 'trial = "nowhere.csv"', "'nowhere.csv': no such file"),
        ('body = "mandible"', 'body = "maxilla"', "body must be mandible or skull, got 'maxilla'"),
        ('pivot = "pivot.csv"', 'pivot = "gone.csv"', "pivot 'gone.csv': no such file"),
        ('markers = "set.toml"', 'markers = "set.toml"\nextra = 1', "'extra' is not a key"),
        (
            'trial = "condyle_l.csv"',
            'trial = "condyle_l.csv"\nwindow_s = [0.0, 3.0]',  # the approach and the lift too
            "the tip is not still in condyle_l's hold",
        ),
        (
            'trial = "condyle_l.csv"',
            'trial = "condyle_l.csv"\nwindow_s = [-5.0, 1.5]',
            "window_s [-5, 1.5] s reaches outside the trial",
        ),
    ],
)
def test_a_bad_protocol_is_one_line_exit_1_nothing_written(
    run, folder, tmp_path, old, new, fragment
):
    out = tmp_path / "LANDMARKS.toml"
    line = one_line_error(run("calibrate", _protocol(folder, tmp_path, old, new), "-o", out), 1)
    assert fragment in line, line
    assert not out.exists()


def test_a_hold_where_the_tip_never_stays_still_is_refused(run, folder, tmp_path, jaw):
    from masticate_cli.synth import landmark_hold

    landmark_hold(jaw.condyles[0] * 1000, "mandible", still=False).to_csv(
        folder / "sliding.csv", index=False
    )
    protocol = _protocol(folder, tmp_path, 'trial = "condyle_l.csv"', 'trial = "sliding.csv"')
    out = tmp_path / "LANDMARKS.toml"
    line = one_line_error(run("calibrate", protocol, "-o", out), 1)
    assert "sliding.csv: the pointer tip never stays still" in line and "window_s" in line
    assert not out.exists()


def test_a_pointer_occluded_throughout_a_hold_is_refused(run, folder, tmp_path):
    hold = pd.read_csv(folder / "incisor.csv")
    hold[[c for c in hold.columns if c.startswith(("P1_", "P2_"))]] = np.nan
    hold.to_csv(folder / "occluded.csv", index=False)
    protocol = _protocol(folder, tmp_path, 'trial = "incisor.csv"', 'trial = "occluded.csv"')
    out = tmp_path / "LANDMARKS.toml"
    line = one_line_error(run("calibrate", protocol, "-o", out), 1)
    assert "occluded.csv: the pointer (P1, P2, P3) is not seen" in line
    assert not out.exists()


def test_landmarks_out_without_landmarks_is_a_usage_error(run, tmp_path):
    result = run("ingest", "-o", tmp_path / "p.parquet", "--landmarks-out", tmp_path / "lm.csv")
    line = one_line_error(result, 2)
    assert "--landmarks-out needs --landmarks" in line
    assert list(tmp_path.iterdir()) == []


def test_calibrate_has_help_in_the_setup_panel(run):
    import typer

    from masticate_cli.cli import app

    result = run("calibrate", "--help")
    assert result.exit_code == 0 and "Pivot-calibrate the pointer" in result.stdout
    assert typer.main.get_command(app).commands["calibrate"].rich_help_panel == "Setup"


def test_run_of_a_pose_table_with_landmarks_says_they_were_not_used(run, folder, tmp_path):
    lm = tmp_path / "LANDMARKS.toml"
    assert run("calibrate", folder / "protocol.toml", "-o", lm).exit_code == 0
    pose = tmp_path / "pose.parquet"
    args = ("ingest", folder / "chewing.csv", "--markers", folder / "set.toml", "-o", pose)
    assert run(*args).exit_code == 0
    result = run("run", pose, "--landmarks", lm, "-o", tmp_path / "out", "--no-figures")
    assert result.exit_code == 0, result.stderr
    assert "--landmarks" in result.stderr and "is a pose table" in result.stderr
    assert not (tmp_path / "out" / "landmarks.parquet").exists()


def test_ingest_flags_a_placeholder_ip_and_a_rest_window_in_motion(run, folder, tmp_path):
    lm = tmp_path / "LANDMARKS.toml"
    assert run("calibrate", folder / "protocol.toml", "-o", lm).exit_code == 0
    track, good = folder / "chewing.csv", folder / "set.toml"
    # The session's set has no IP of its own (the landmarks give it): [0, 0, 0] in
    # the lab is over a metre from the jaw's markers.
    placeholder = run("ingest", track, "--markers", good, "-o", tmp_path / "a.parquet")
    assert placeholder.exit_code == 0 and "is incisor_mm a placeholder?" in placeholder.stderr
    fine = run("ingest", track, "--markers", good, "--landmarks", lm, "-o", tmp_path / "b.parquet")
    assert fine.exit_code == 0 and "warning" not in fine.stderr, fine.stderr
    # A rest window at the first cycle's widest opening (the jaw moving fast there).
    text = good.read_text()
    moving = tmp_path / "moving.toml"
    moving.write_text(re.sub(r"rest_s = \[[^]]*\]", "rest_s = [1.1, 1.3]", text))
    args = ("ingest", track, "--markers", moving, "--landmarks", lm, "-o", tmp_path / "c.parquet")
    result = run(*args)
    assert result.exit_code == 0 and "the rest window 1.1-1.3 s is not still" in result.stderr


def _landmarks(run, folder, tmp_path):
    lm = tmp_path / "LANDMARKS.toml"
    assert run("calibrate", folder / "protocol.toml", "-o", lm).exit_code == 0
    return lm


def test_landmarks_that_do_not_fit_the_recording_are_refused(run, folder, tmp_path):
    lm = _landmarks(run, folder, tmp_path)
    track, mset = folder / "chewing.csv", folder / "set.toml"
    # Two jaw markers' labels swapped against the calibration: the cluster's shape at
    # rest no longer matches the shape the landmarks were digitised in.
    df = pd.read_csv(track)
    swapped = df.rename(
        columns={f"CH1_{a}": f"CH2_{a}" for a in "xyz"} | {f"CH2_{a}": f"CH1_{a}" for a in "xyz"}
    )
    swapped.to_csv(tmp_path / "swapped.csv", index=False)
    cases = {
        "swapped": (tmp_path / "swapped.csv", lm, "from their shape in"),
        # A skull landmark in a file with only a mandible cluster: lab coordinates?
        "no cluster": (track, _edit(lm, 'body = "mandible"', 'body = "skull"'), "no [clusters"),
        # The mandible cluster named with the head's markers.
        "other body": (track, _edit(lm, '"CH1", "CH2"', '"FH1", "FH2"'), "does not list under"),
    }
    for name, (rec, landmarks, fragment) in cases.items():
        out = tmp_path / f"{name}.parquet"
        line = one_line_error(
            run("ingest", rec, "--markers", mset, "--landmarks", landmarks, "-o", out), 1
        )
        assert fragment in line, (name, line)
        assert not out.exists()


def _edit(path, old, new):
    text = path.read_text()
    assert old in text
    edited = path.with_name(f"edited_{abs(hash((old, new)))}.toml")
    edited.write_text(text.replace(old, new, 1))
    return edited


def test_precision_takes_the_ip_from_the_landmarks_and_a_rate_from_fps(run, folder, tmp_path):
    lm = _landmarks(run, folder, tmp_path)
    hold, mset = folder / "incisor.csv", folder / "set.toml"  # the jaw at rest throughout
    # With the set's placeholder IP, 1.2 m away, every small head-fit rotation is levered
    # into metres of "IP" motion; with the calibrated incisor the trial is still.
    out = tmp_path / "noise.csv"
    result = run("precision", hold, "--markers", mset, "--landmarks", lm, "-o", out)
    assert result.exit_code == 0, result.stderr
    noise = pd.read_csv(out).set_index("quantity")
    assert 0 < noise.loc["noise_x", "value"] < 0.5  # mm: camera noise, not a lever arm
    # The same trial with a frame column instead of times: --fps gives its rate.
    df = pd.read_csv(hold)
    rate = 1.0 / np.median(np.diff(df.time_s))
    df.insert(0, "frame", np.arange(len(df)))
    df.drop(columns="time_s").to_csv(tmp_path / "frames.csv", index=False)
    args = ("precision", tmp_path / "frames.csv", "--markers", mset, "--landmarks", lm)
    result = run(*args, "--fps", f"{rate:g}", "-o", tmp_path / "noise2.csv")
    assert result.exit_code == 0, result.stderr
    again = pd.read_csv(tmp_path / "noise2.csv").set_index("quantity")
    assert again.loc["noise_x", "value"] == pytest.approx(noise.loc["noise_x", "value"], rel=1e-6)


def test_the_cohort_counts_a_recordings_warnings(run, folder, tmp_path):
    # The session's set without landmarks: the placeholder IP warns (and IK's band
    # then warns of every muscle); the recording is "ok", its warnings counted.
    rec = tmp_path / "data"
    rec.mkdir()
    (rec / "chewing.csv").write_bytes((folder / "chewing.csv").read_bytes())
    args = ("run", rec, "--markers", folder / "set.toml", "-o", tmp_path / "out", "--no-figures")
    result = run(*args)
    assert result.exit_code == 0, result.stderr
    cohort = pd.read_csv(tmp_path / "out" / "cohort.csv")
    printed = [line for line in result.stderr.splitlines() if "warning" in line]
    assert cohort.loc[0, "status"] == "ok" and cohort.loc[0, "warnings"] == len(printed) > 0


def test_calibrate_reads_trials_with_frame_numbers_at_fps(run, folder, tmp_path):
    # Every trial of the session rewritten with a frame column instead of times.
    rate = None
    for f in folder.glob("*.csv"):
        df = pd.read_csv(f)
        rate = 1.0 / np.median(np.diff(df.time_s))
        df.insert(0, "frame", np.arange(len(df)))
        df.drop(columns="time_s").to_csv(tmp_path / f.name, index=False)
    for name in ("protocol.toml", "set.toml"):
        (tmp_path / name).write_bytes((folder / name).read_bytes())
    without = run("calibrate", tmp_path / "protocol.toml", "-o", tmp_path / "a.toml")
    assert "--fps" in one_line_error(without, 2)
    result = run(
        "calibrate", tmp_path / "protocol.toml", "-o", tmp_path / "b.toml", "--fps", f"{rate:g}"
    )
    assert result.exit_code == 0, result.stderr
    reference = run("calibrate", folder / "protocol.toml", "-o", tmp_path / "c.toml")
    assert reference.exit_code == 0
    a = tomllib.loads((tmp_path / "b.toml").read_text())["landmark"]
    b = tomllib.loads((tmp_path / "c.toml").read_text())["landmark"]
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x["position_mm"], y["position_mm"], atol=1e-6)
