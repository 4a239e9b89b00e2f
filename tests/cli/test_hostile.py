"""The hostile-input pass as a table: input, command, expected exit, expected message.

Each row is one case a pass on the whole tool found (an internal error, a silent
wrong number, a misleading message). ``make`` writes the row's inputs into the
test's folder and returns them by name; ``args`` names them as ``{name}`` (and
``{out}`` for a fresh output folder). A row passes when the exit code is
``exit``, ``fragment`` is in the output (stderr, or stdout for exit 0 without a
warning), nothing in ``absent`` appears anywhere, and a failure is one stderr
line with no traceback. The next pass adds rows, not code.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import masticate_cli as mc
from masticate_cli.formats.tables import read_pose_table
from masticate_cli.kinematics.legs import leg_lengths

from .conftest import DATA, REPO, one_line_error

SAMPLES = REPO / "masticate_cli" / "data" / "sample_tracks"
JAW = mc.load_geometry()
MUSCLES = JAW.muscles


def storage(name: str, labels, rows, *, degrees: bool | None = True) -> str:
    """An OpenSim .mot/.sto text: header, tab-separated labels and rows."""
    head = [name, "version=1", f"nRows={len(rows)}", f"nColumns={len(labels)}"]
    if degrees is not None:
        head.append(f"inDegrees={'yes' if degrees else 'no'}")
    lines = [*head, "endheader", "\t".join(labels)]
    lines += ["\t".join(f"{v:.17g}" for v in row) for row in rows]
    return "\n".join(lines) + "\n"


def mot(times, pose_rows, labels=("x", "y", "z", "gamma", "beta", "alpha")):
    """A pose .mot (metres, degrees), rows of the six coordinates."""
    rows = [[t, *p] for t, p in zip(times, pose_rows, strict=True)]
    return lambda d: {"in": _write(d / "in.mot", storage("motion", ["time", *labels], rows))}


def sto(times, length_rows, labels=MUSCLES):
    """A lengths .sto (metres)."""
    rows = [[t, *L] for t, L in zip(times, length_rows, strict=True)]
    text = storage("lengths", ["time", *labels], rows, degrees=None)
    return lambda d: {"in": _write(d / "in.sto", text)}


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


CLOSED = leg_lengths(JAW.rest_pose[None], JAW.skull, JAW.mandible)[0]
T10 = np.arange(10) * 0.01
REST10 = np.zeros((10, 6))


def _with(values, row, col, value):
    out = np.array(values, dtype=float)
    out[row, col] = value
    return out


def lengths_table(d: Path, *, scale_rows=(), scale=3.0, rows=60) -> Path:
    """IK lengths of the bundled track (mm table); some rows scaled out of reach."""
    df = mc.inverse_kinematics(read_pose_table(SAMPLES / "chewing_truth.csv"))
    df = df.to_frame(MUSCLES).iloc[:rows].copy()
    cols = [f"{m}_mm" for m in MUSCLES]
    df.loc[list(scale_rows), cols] *= scale
    path = d / "lengths.parquet"
    df.to_parquet(path)
    return path


def unreachable(d: Path) -> dict:
    return {"in": lengths_table(d, scale_rows=(5, 6, 7))}


def fk_table_with_failures(d: Path) -> dict:
    from masticate_cli.stages import fk

    out = d / "fk.parquet"
    fk.run(lengths_table(d, scale_rows=(5, 6, 7)), out, guess="rest")
    return {"in": out}


def fk_table_and_truth(d: Path) -> dict:
    truth = d / "truth.csv"
    pd.read_csv(SAMPLES / "chewing_truth.csv").iloc[:60].to_csv(truth, index=False)
    return fk_table_with_failures(d) | {"truth": truth}


def lengths_with_invalid_frames(d: Path) -> dict:
    path = lengths_table(d, rows=None)
    df = pd.read_parquet(path)
    df["valid"] = True
    df.loc[[10, 11], "valid"] = False
    df.to_parquet(path)
    return {"in": path}


def badly_set_up_poses(d: Path) -> dict:
    # Markers labelled wrongly: the "IP" 60 mm off and the jaw turned 80 degrees.
    t = np.arange(50) * 0.01
    df = pd.DataFrame({"time_s": t, "x_mm": 60.0, "y_mm": 0.0, "z_mm": -40.0,
                       "gamma_deg": 0.0, "beta_deg": 80.0, "alpha_deg": 0.0})  # fmt: skip
    path = d / "poses.csv"
    df.to_csv(path, index=False)
    return {"in": path}


def slow_config(d: Path) -> dict:
    text = (REPO / "configs" / "jaw_default.toml").read_text()
    return {"cfg": _write(d / "slow.toml", text + "\n[actuators]\nspeed_mm_s = 1e-300\n")}


def subject_labels(d: Path) -> dict:
    df = pd.read_csv(SAMPLES / "chewing.csv")
    df.columns = [c if c in ("time_s", "frame") else f"Subj:{c}" for c in df.columns]
    path = d / "subject.csv"
    df.to_csv(path, index=False)
    return {"in": path}


def spaced_labels(d: Path) -> dict:
    df = pd.DataFrame({"time_s": [0.0, 0.01, 0.02]})
    for name in ("my marker", "B"):
        for axis in "xyz":
            df[f"{name}_{axis}"] = 1.0
    path = d / "spaced.csv"
    df.to_csv(path, index=False)
    return {"in": path}


def nothing(d: Path) -> dict:
    return {}


@dataclass(frozen=True)
class Case:
    """One hostile input: how to make it, the command, what must come back."""

    name: str
    make: Callable[[Path], dict]
    args: tuple
    exit: int
    fragment: str
    absent: tuple = ()
    env: dict = field(default_factory=dict)  # set: run as a process (checked at start-up)


CASES = [
    Case("mot coordinate 1e300", mot(T10, _with(REST10, 3, 2, 1e300)),
         ("ik", "{in}", "-o", "{out}/l.parquet", "--no-rates"), 1, "beyond the plausible"),
    Case("mot beta 1e20 deg", mot(T10, _with(REST10, 2, 4, 1e20)),
         ("ik", "{in}", "-o", "{out}/l.parquet", "--no-rates"), 1, "'beta' row 2 is 1e+20"),
    Case("mot x 1e5 m", mot(T10, _with(REST10, 0, 0, 1e5)),
         ("ik", "{in}", "-o", "{out}/l.parquet", "--no-rates"), 1, "'x' row 0 is 100000"),
    Case("mot duplicate beta", mot(T10, np.zeros((10, 7)), ("x", "y", "z", "gamma", "beta",
                                                           "beta", "alpha")),
         ("ik", "{in}", "-o", "{out}/l.parquet", "--no-rates"), 1, "'beta' appears 2 times"),
    Case("mot irregular 3 rows, huge span", mot([0, 1e-6, 1000], np.zeros((3, 6))),
         ("ik", "{in}", "-o", "{out}/l.parquet", "--no-rates"), 0, "3 frames"),
    Case("mot irregular 3 rows, rates", mot([0, 1e-6, 10], np.zeros((3, 6))),
         ("ik", "{in}", "-o", "{out}/l.parquet"), 1, "not uniformly spaced", ("MemoryError",)),
    Case("sto negative length", sto(T10, _with(np.tile(CLOSED, (10, 1)), 4, 1, -0.01)),
         ("fk", "{in}", "-o", "{out}/fk.parquet"), 1, "negative length"),
    Case("sto length 1e300", sto(T10, _with(np.tile(CLOSED, (10, 1)), 4, 1, 1e300)),
         ("fk", "{in}", "-o", "{out}/fk.parquet"), 1, "beyond the plausible"),
    Case("sto duplicate muscle", sto(T10, np.tile(np.r_[CLOSED, CLOSED[0]], (10, 1)),
                                     (*MUSCLES, MUSCLES[0])),
         ("fk", "{in}", "-o", "{out}/fk.parquet"), 1, f"'{MUSCLES[0]}' appears 2 times"),
    Case("fk of unreachable lengths", unreachable,
         ("fk", "{in}", "-o", "{out}/fk.parquet", "--guess", "rest"), 0,
         "3 frame(s) did not converge (written valid = false): no_solution 3"),
    Case("ik of an fk table with failures counts them", fk_table_with_failures,
         ("ik", "{in}", "-o", "{out}/l.parquet", "--no-rates"), 0, "(3 invalid)"),
    Case("plot fk leaves out and counts the failed frames", fk_table_and_truth,
         ("plot", "fk", "{in}", "--truth", "{truth}", "-o", "{out}/fk.png"), 0,
         "3 invalid frame(s) not drawn"),
    Case("harmonics counts invalid frames", lengths_with_invalid_frames,
         ("harmonics", "{in}", "-o", "{out}/h.csv", "--f0-hz", "1.25"), 0,
         "2 invalid frame(s) left out of the fit"),
    Case("ik of badly set-up poses", badly_set_up_poses,
         ("ik", "{in}", "-o", "{out}/l.parquet", "--no-rates"), 0, "% of its closed"),
    Case("harmonics -k 200 above Nyquist, f0 estimated", nothing,
         ("harmonics", "-o", "{out}/h.csv", "-k", "200"), 2, "Nyquist"),
    Case("robot without limits", nothing,
         ("robot", "-o", "{out}/sp.csv", "--rate-hz", "250"), 0, "setpoints", ("nan",)),
    Case("robot --fit with speed 1e-300", slow_config,
         ("robot", "-o", "{out}/sp.csv", "--rate-hz", "250", "--fit", "-c", "{cfg}"), 1,
         "speed limit slows the motion", ("--rate-hz",)),
    Case("osim --track with Subject:Marker labels", subject_labels,
         ("osim", "-o", "{out}/m.osim", "--track", "{in}"), 0, "FH1 (ground)"),
    Case("labels with spaces quoted", spaced_labels,
         ("ingest", "{in}", "-o", "{out}/p.parquet"), 1, "it has 'my marker', B"),
    Case("a 250-byte output name", nothing,
         ("ik", "-o", "{out}/" + "n" * 242 + ".parquet", "--no-rates"), 0, "frames"),
    Case("NUMBA_NUM_THREADS=0", nothing, ("fk", "-o", "{out}/fk.parquet"), 2,
         "NUMBA_NUM_THREADS must be a whole number", env={"NUMBA_NUM_THREADS": "0"}),
    Case("NUMBA_NUM_THREADS=abc", nothing, ("fk", "-o", "{out}/fk.parquet"), 2,
         "got 'abc'", ("Traceback",), env={"NUMBA_NUM_THREADS": "abc"}),
]  # fmt: skip


@dataclass
class Outcome:
    exit_code: int
    stdout: str
    stderr: str


def _invoke(run, args, env) -> Outcome:
    if not env:
        r = run(*args)
        return Outcome(r.exit_code, r.stdout, r.stderr)
    p = subprocess.run(
        [sys.executable, "-m", "masticate_cli", *map(str, args)],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=120,
    )
    return Outcome(p.returncode, p.stdout, p.stderr)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_hostile_input(run, tmp_path, case):
    inputs = tmp_path / "in"
    inputs.mkdir()
    out = tmp_path / "out"
    out.mkdir()
    names = {k: str(v) for k, v in case.make(inputs).items()} | {"out": str(out)}
    args = [a.format(**names) for a in case.args]
    result = _invoke(run, args, case.env)
    if case.exit != 0:
        line = one_line_error(result, case.exit)
        assert case.fragment in line, line
        assert not list(out.iterdir()), "a failure wrote an output"
    else:
        assert result.exit_code == 0, result.stderr
        assert case.fragment in result.stderr + result.stdout, (result.stdout, result.stderr)
    for text in case.absent:
        assert text not in result.stdout + result.stderr, text
    assert "Traceback" not in result.stderr


def test_a_pose_table_from_fk_failures_is_counted_invalid_by_ik(tmp_path):
    # The row above checks the message; here the lengths: NaN exactly on the failures.
    paths = fk_table_with_failures(tmp_path)
    fk = pd.read_parquet(paths["in"])
    poses = read_pose_table(paths["in"])
    ik = mc.inverse_kinematics(poses)
    np.testing.assert_array_equal(np.isnan(ik.lengths).all(1), ~fk["valid"].to_numpy())
    assert (~fk["valid"]).sum() == 3


def test_a_full_disk_and_a_refused_rename_name_the_target(tmp_path, monkeypatch):
    import errno

    from masticate_cli import outputs

    target = tmp_path / "out.csv"

    def full(*_args):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(outputs.os, "replace", full)
    with pytest.raises(OSError) as err:
        outputs.write_text("x", target)
    assert err.value.filename == str(target)

    def refused(src, dst):
        raise OSError(errno.EPERM, "Operation not permitted", str(src), None, str(dst))

    monkeypatch.setattr(outputs.os, "replace", refused)
    with pytest.raises(OSError) as err:
        outputs.write_text("x", target)
    assert err.value.filename == str(target)
    assert list(tmp_path.iterdir()) == []  # no temporary file left


def test_temporary_names_stay_within_255_bytes(tmp_path):
    from masticate_cli import outputs

    for n in (242, 247, 251, 255 - len(".csv")):
        target = tmp_path / ("é" * ((n - 4) // 2) + "a" * ((n - 4) % 2) + ".csv")
        assert len(target.name.encode()) <= 255
        outputs.write_text("x", target)
        assert target.read_text() == "x"


def test_matplotlib_gets_a_private_folder_when_home_is_not_writable(monkeypatch, tmp_path):
    from masticate_cli import plot

    monkeypatch.delenv("MPLCONFIGDIR", raising=False)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.delitem(sys.modules, "matplotlib")
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.delenv("XDG_CONFIG_HOME", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setattr(plot.os, "access", lambda p, mode: False)  # as on a read-only mount
    plot._writable_config_dir()
    folder = Path(os.environ["MPLCONFIGDIR"])
    assert folder.is_dir() and not str(folder).startswith(str(tmp_path))


def test_data_files_the_suite_reads_exist():
    assert (SAMPLES / "chewing_truth.csv").is_file() and DATA.is_dir()
