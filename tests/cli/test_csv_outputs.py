"""Every CSV every command writes is plain, with its CSVW sidecar beside it.

One row of ``CSV_WRITERS`` per command (and option) that writes CSV: the
arguments, then the CSV files it must leave. Each file is read with
``pandas.read_csv``, ``numpy.genfromtxt(names=True, delimiter=",")`` and the
``csv`` module, all with no options, and its sidecar is checked against the
W3C CSVW rules the project follows, and each column must be named in
docs/formats.md. A new command that writes CSV adds one row here (and its
columns to docs/formats.md).
"""

import re

import pytest
from typer.testing import CliRunner

from masticate_cli.cli import app
from masticate_cli.formats.csvw import read_csv_provenance
from masticate_cli.stages.synth import run as synth

from ..helpers import check_plain_csv, check_sidecar
from .conftest import DATA, REPO
from .test_analysis_cli import marker_track

ROBOT_CFG = REPO / "configs" / "robot_linear_actuators.toml"
POSE = DATA / "pose_small.csv"

# id -> (arguments, with {in} the shared inputs folder and {out} this test's folder;
#        the CSV files the command writes, relative to {out})
CSV_WRITERS = {
    "ingest": (
        ["ingest", "{in}/rec/chew.csv", "-o", "{out}/pose.csv", "--markers-out", "{out}/m.csv"],
        ["pose.csv", "m.csv"],
    ),
    "ik": (
        ["ik", POSE, "-o", "{out}/lengths.csv", "--summary", "{out}/summary.csv", "--no-rates"],
        ["lengths.csv", "summary.csv"],
    ),
    "fk": (["fk", "{in}/lengths.parquet", "-o", "{out}/fk.csv", "--guess", "rest"], ["fk.csv"]),
    "harmonics": (["harmonics", "-o", "{out}/harmonics.csv"], ["harmonics.csv"]),
    "robot": (
        [
            *("robot", "{in}/lengths.parquet", "-o", "{out}/setpoints.csv", "--rate-hz", "500"),
            *("-c", ROBOT_CFG, "--fit", "--report", "{out}/report.csv"),
        ],
        ["setpoints.csv", "report.csv"],
    ),
    "run cohort": (
        ["run", "{in}/rec", "-o", "{out}/batch", "--no-figures", "--jobs", "1"],
        ["batch/cohort.csv", "batch/chew/muscle_summary.csv"],
    ),
    "synth": (["synth", "opening", "-o", "{out}/synth"], ["synth/opening.csv"]),
    "rom": (["rom", "{in}/t/chewing_truth.csv", "-o", "{out}/rom.csv"], ["rom.csv"]),
    "cycles": (
        ["cycles", "{in}/t/chewing_truth.csv", "-o", "{out}/c.csv", "--summary", "{out}/cs.csv"],
        ["c.csv", "cs.csv"],
    ),
    "helical": (
        [
            "helical",
            "{in}/t/chewing_truth.csv",
            "-o",
            "{out}/h.parquet",
            "--summary",
            "{out}/a.csv",
        ],
        ["a.csv"],
    ),
    "precision": (
        ["precision", "{in}/rest.csv", "--movement", "{in}/move.csv", "-o", "{out}/noise.csv"],
        ["noise.csv"],
    ),
}
# bench.csv: tests/core/test_bench.py checks it the same way, on the bench its module runs
# anyway (a second bench here would cost half a minute).


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A short recording (with a pose table beside it) and a small lengths table."""
    root = tmp_path_factory.mktemp("csv_inputs")
    synth("chewing", root / "s", seed=5, duration_s=2.0)
    (root / "rec").mkdir()
    (root / "s" / "chewing.csv").rename(root / "rec" / "chew.csv")
    synth("chewing", root / "t", seed=6)  # chewing_truth.csv: a pose table with chewing
    marker_track(root / "rest.csv", 750, noise_mm=0.05)
    marker_track(root / "move.csv", 750, noise_mm=0.05, opening_mm=10.0)
    args = ["ik", POSE, "-o", root / "lengths.parquet", "-c", ROBOT_CFG]
    result = CliRunner().invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.stderr
    return root


def _expand(arg, inputs, out):
    return str(arg).replace("{in}", str(inputs)).replace("{out}", str(out))


FORMATS_DOC = REPO / "docs" / "formats.md"


def documented_name(column: str, muscles, markers) -> str:
    """The column as docs/formats.md spells it: ``<muscle>_mm``, ``a{k}_mm``, ``<marker>_x``."""
    for m in muscles:
        if column.startswith(m + "_"):
            return "<muscle>" + column[len(m) :]
    column = re.sub(r"^a\d+_mm$", "a{k}_mm", column)
    column = re.sub(r"^phase\d+_deg$", "phase{k}_deg", column)
    for name in markers:
        if column in (f"{name}_x", f"{name}_y", f"{name}_z"):
            return "<marker>" + column[len(name) :]
    return column


@pytest.mark.parametrize("case", list(CSV_WRITERS))
def test_every_csv_a_command_writes_reads_plainly_with_its_sidecar_and_is_documented(
    run, inputs, tmp_path, jaw, case
):
    args, files = CSV_WRITERS[case]
    result = run(*(_expand(a, inputs, tmp_path) for a in args))
    assert result.exit_code == 0, result.stderr
    doc = FORMATS_DOC.read_text(encoding="utf-8")
    for name in files:
        path = tmp_path / name
        df = check_plain_csv(path)
        check_sidecar(path, df)
        assert read_csv_provenance(path)["command"].startswith(f"mastic {args[0]}")
        markers = {c[:-2] for c in df.columns if c[-2:] in ("_x", "_y", "_z")}
        for column in df.columns:
            generic = documented_name(column, jaw.muscles, markers)
            assert f"`{generic}`" in doc, f"{name}: column {column} is not in docs/formats.md"


def _anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces as hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_every_anchor_link_of_the_formats_page_names_one_of_its_headings():
    doc = FORMATS_DOC.read_text(encoding="utf-8")
    headings = {_anchor(h) for h in re.findall(r"^#+ (.+)$", doc, flags=re.M)}
    links = re.findall(r"\]\(#([^)]+)\)", doc)
    assert links
    assert sorted(set(links) - headings) == []
