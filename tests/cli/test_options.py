"""Option checks, property-based: any value either works or is one clean line.

Whatever number or word a user types for an option, the command ends with
exit 0 and its output written, or with exit 1 or 2, exactly one line on
stderr, no "internal error", no Python warning, and no output file.
"""

import os
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from masticate_cli.cli import app

from .conftest import DATA

RUNNER = CliRunner()

numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -1.0, 1e-300, 1e300, 0.5, 7.0, 250.0]),
    st.integers(-(10**20), 10**20),
).map(str)
counts = st.one_of(st.integers(-(10**6), 10**6), st.sampled_from([0, 1, 2, 3, 8, 9, 2**63])).map(
    str
)
words = st.one_of(st.text(max_size=8), st.sampled_from(["nn", "rest", "previous", "step"]))

# (command, option, values, input) for the quick commands; inputs are made once.
CASES = [
    ("fk", "--order", counts, "lengths"),
    ("fk", "--tol", numbers, "lengths"),
    ("fk", "--max-iter", counts, "lengths"),
    ("fk", "--stop", words, "lengths"),
    ("fk", "--guess", words, "lengths"),
    ("ingest", "--cutoff-hz", numbers, "track"),
    ("ingest", "--filter-order", counts, "track"),
    ("ingest", "--max-gap-s", numbers, "track"),
    ("ingest", "--fps", numbers, "track"),
    ("harmonics", "--harmonics", counts, "chewing_lengths"),
    ("harmonics", "--f0-hz", numbers, "chewing_lengths"),
    ("harmonics", "--start-s", numbers, "chewing_lengths"),
    ("harmonics", "--resample-hz", numbers, "chewing_lengths"),
    ("harmonics", "--cycles", counts, "chewing_lengths"),
    ("synth", "--seed", counts, None),
]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    out = {"track": DATA.parent.parent / "sample_tracks" / "chewing.csv"}
    r = RUNNER.invoke(app, ["ik", str(DATA / "pose_small.csv"), "-o", str(d / "l.parquet")])
    assert r.exit_code == 0, r.stderr
    out["lengths"] = d / "l.parquet"
    truth = DATA.parent.parent / "sample_tracks" / "chewing_truth.csv"
    r = RUNNER.invoke(app, ["ik", str(truth), "-o", str(d / "cl.parquet"), "--no-rates"])
    assert r.exit_code == 0, r.stderr
    out["chewing_lengths"] = d / "cl.parquet"
    return out


@settings(
    max_examples=int(os.environ.get("MASTIC_HYPOTHESIS_EXAMPLES", 60)),
    deadline=None,
    derandomize=True,  # the same examples in CI every time; raise the count to explore
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(case=st.sampled_from(CASES), data=st.data())
def test_any_option_value_works_or_fails_in_one_clean_line(inputs, case, data):
    command, option, values, source = case
    value = data.draw(values, label=option)
    work = Path(tempfile.mkdtemp())
    try:
        out = work / ("s" if command == "synth" else "out.parquet")
        args = [command, *([str(inputs[source])] if source else []), "-o", str(out)]
        result = RUNNER.invoke(app, [*args, option, value])
        assert result.exit_code in (0, 1, 2), (option, value, result.exit_code, result.stderr)
        assert "internal error" not in result.stderr, (option, value, result.stderr)
        assert "Warning:" not in result.stderr, (option, value, result.stderr)
        if result.exit_code == 0:
            assert out.exists()
        else:
            lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
            assert len(lines) == 1, (option, value, result.stderr)
            assert list(work.iterdir()) == [], (option, value, result.stderr)
    finally:
        shutil.rmtree(work)
