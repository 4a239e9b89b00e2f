"""``mastic run`` with a marker set and landmarks per recording (``<stem>.markers.toml``).

Two sessions recorded in different lab places: the second's markers are 500 mm
along the lab's x and its IP with them. One ``--markers`` cannot serve both; each
session's own sidecar set does, and the cohort table names the set used.
"""

import numpy as np
import pandas as pd

from masticate_cli.columns import POSE_COLUMNS
from masticate_cli.synth import markerset_toml, synth_track

SHIFT_MM = 500.0


def test_each_recording_uses_its_own_sidecar_set_and_the_cohort_names_it(run, jaw, tmp_path):
    markers, truth, mset = synth_track("chewing", jaw, seed=6, duration_s=2.0)
    rec = tmp_path / "rec"
    rec.mkdir()
    markers.to_csv(rec / "here.csv", index=False)
    shared = tmp_path / "lab.toml"
    shared.write_text(markerset_toml(mset))
    moved = markers.copy()
    moved[[c for c in moved.columns if c.endswith("_x")]] += SHIFT_MM
    moved.to_csv(rec / "there.csv", index=False)
    ip = np.asarray(mset["incisor_mm"]) + np.array([SHIFT_MM, 0.0, 0.0])
    (rec / "there.markers.toml").write_text(markerset_toml(mset | {"incisor_mm": list(ip)}))
    # And that session's IP as a landmark in lab coordinates (no pointer).
    (rec / "there.landmarks.toml").write_text(
        '[[landmark]]\nname = "incisor"\nbody = "mandible"\n'
        f"position_mm = [{', '.join(map(str, ip))}]\n"
    )
    # A third session whose own set names a marker its recording lacks: it fails,
    # and the cohort still says which set it was given.
    markers.to_csv(rec / "wrong.csv", index=False)
    (rec / "wrong.markers.toml").write_text(markerset_toml(mset | {"skull": ["FH1", "FH2", "FH9"]}))
    out = tmp_path / "out"
    result = run("run", rec, "-o", out, "--markers", shared, "--jobs", 1, "--no-figures")
    assert result.exit_code == 1, result.stderr
    cohort = pd.read_parquet(out / "cohort.parquet").set_index("recording")
    assert cohort.status["wrong"] == "failed" and "'FH9'" in cohort.reason["wrong"]
    assert cohort.markerset["wrong"] == str(rec / "wrong.markers.toml")
    assert cohort.markerset["here"] == str(shared)
    assert cohort.markerset["there"] == str(rec / "there.markers.toml")
    assert cohort.landmarks["here"] == "" and cohort.landmarks["there"] == str(
        rec / "there.landmarks.toml"
    )
    for name in ("here", "there"):
        pose = pd.read_parquet(out / name / "pose.parquet")
        v = pose.valid.to_numpy()
        e = pose[list(POSE_COLUMNS[:3])].to_numpy()[v] - truth[list(POSE_COLUMNS[:3])].to_numpy()[v]
        assert np.sqrt(np.mean(np.sum(e**2, axis=1))) < 0.3, name
    assert (out / "there" / "landmarks.parquet").is_file()
    assert not (out / "here" / "landmarks.parquet").exists()
