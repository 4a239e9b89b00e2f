"""A batch with a C3D that crashes ezc3d: the good recording completes, the bad one is one line."""

import subprocess
import sys

import ezc3d
import numpy as np
import pandas as pd
import pytest

from masticate_cli.stages.synth import run as synth
from tests.core.c3d_files import parameter_entries, write_c3d

RUN_FILES = ("pose.parquet", "lengths.parquet", "fk.parquet", "harmonics.parquet")


def _c3d_of(csv, path):
    """The synthetic track as a C3D (ezc3d), the same labels and mm coordinates."""
    track = pd.read_csv(csv)
    names = [c[:-2] for c in track.columns if c.endswith("_x")]
    xyz = np.stack([track[[f"{n}_{a}" for a in "xyz"]].to_numpy() for n in names], axis=1)
    rate = 1.0 / np.median(np.diff(track["time_s"]))
    return write_c3d(path, names, xyz, rate)


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    root = tmp_path_factory.mktemp("c3d_batch")
    synth("chewing", root / "s", seed=3, duration_s=2.0)
    good = _c3d_of(root / "s" / "chewing.csv", root / "good.c3d")
    bad = root / "bad.c3d"
    buf = bytearray(good.read_bytes())
    buf[parameter_entries(bytes(buf))[("POINT", "LABELS")]["type_at"] + 1] = 0  # LABELS ndim 0
    bad.write_bytes(bytes(buf))
    return good, bad


def test_the_bad_file_crashes_ezc3d_in_a_child(pair):
    _, bad = pair
    code = f"import ezc3d; ezc3d.c3d({str(bad)!r})"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
    assert proc.returncode < 0 or proc.returncode > 128, proc.returncode  # killed by a signal


@pytest.mark.parametrize("jobs", [1, 2])
def test_one_crashing_c3d_never_takes_down_the_other_recording(run, pair, tmp_path, jobs):
    good, bad = pair
    out = tmp_path / "batch"
    result = run("run", good, bad, "-o", out, "--jobs", jobs, "--no-figures")
    assert result.exit_code == 1, (result.stdout, result.stderr)
    cohort = pd.read_parquet(out / "cohort.parquet").set_index("recording")
    assert cohort.loc["good", "status"] == "ok" and cohort.loc["bad", "status"] == "failed"
    reason = cohort.loc["bad", "reason"]
    assert "\n" not in reason and str(bad) in reason and "POINT:LABELS" in reason, reason
    assert all((out / "good" / f).is_file() for f in RUN_FILES)
    assert not (out / "bad").exists()
    frames = ezc3d.c3d(str(good))["data"]["points"].shape[2]
    assert len(pd.read_parquet(out / "good" / "pose.parquet")) == frames
