"""Property-based tests (hypothesis) of the readers and option checks (issue 14).

Malformed-but-plausible inputs: missing, extra, renamed and duplicate columns,
ragged rows, strings, NaN/inf/huge numbers in cells; TOML values of the wrong
type or shape. Whatever the input, the command either succeeds (exit 0, its
output written) or fails as docs/formats.md says: exit 1 or 2, exactly one line on
stderr, no "internal error", no traceback, no output file left behind; and no
numpy RuntimeWarning in either case.
"""

import json
import math
import tempfile
import warnings
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from masticate_cli.cli import app
from masticate_cli.motion.markerset import MARKERSET_KEYS
from masticate_cli.resources import default_config_text

from .conftest import DATA

RUNNER = CliRunner()
SETTINGS = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def invoke(args, out: Path):
    """Run mastic; assert the failure shape (docs/formats.md) or success with the output written."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = RUNNER.invoke(app, [str(a) for a in args])
    numpy_warnings = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not numpy_warnings, [str(w.message) for w in numpy_warnings]
    assert "internal error" not in result.stderr, result.stderr
    assert "Traceback" not in result.stderr
    if result.exit_code == 0:
        assert out.is_file(), result.stdout
    else:
        assert result.exit_code in (1, 2), (result.exit_code, result.stderr, result.exception)
        lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1, result.stderr
        assert not out.exists()
        leftovers = [p.name for p in out.parent.iterdir() if p.name.endswith(".tmp")]
        assert not leftovers
    return result


# ------------------------------------------------------------------ tables as text

CELLS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e7, max_value=1e7),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from(["", " ", "abc", "1e300", "-1e300", "inf", "nan", "True", "false", "0x10"]),
    st.sampled_from(["2026-01-01 00:00:00", "1,5", '"', "NA", "null", "1e-320"]),
)


def _cell(v) -> str:
    return repr(v) if isinstance(v, float) else str(v)


def mutations(names):
    """Edits of a CSV (header + rows): each a tuple, applied in order by ``apply``."""
    col = st.integers(min_value=0, max_value=len(names) - 1)
    row = st.integers(min_value=0, max_value=60)
    return st.lists(
        st.one_of(
            st.tuples(st.just("drop"), col),
            st.tuples(st.just("dup"), col),
            st.tuples(st.just("rename"), col, st.sampled_from([*names, "", "CH9_q", "valid"])),
            st.tuples(st.just("extra"), st.sampled_from(["valid", "frame", "note", "CH4_x"])),
            st.tuples(st.just("cell"), row, col, CELLS),
            st.tuples(st.just("truncate"), st.integers(min_value=0, max_value=20)),
            st.tuples(st.just("ragged"), row),
        ),
        max_size=4,
    )


def apply(header: list[str], rows: list[list[str]], edits) -> str:
    header, rows = list(header), [list(r) for r in rows]
    for edit in edits:
        if edit[0] in ("drop", "dup", "rename", "extra"):
            _edit_columns(header, rows, edit)
        else:
            rows = _edit_rows(header, rows, edit)
    return "\n".join(",".join(r) for r in [header, *rows]) + "\n"


def _edit_columns(header: list[str], rows: list[list[str]], edit) -> None:
    """Apply one column edit in place."""
    kind = edit[0]
    if kind == "drop" and edit[1] < len(header):
        del header[edit[1]]
        for r in rows:
            del r[edit[1]]
    elif kind == "dup" and edit[1] < len(header):
        header.append(header[edit[1]])
        for r in rows:
            r.append(r[edit[1]])
    elif kind == "rename" and edit[1] < len(header):
        header[edit[1]] = edit[2]
    elif kind == "extra":
        header.append(edit[1])
        for k, r in enumerate(rows):
            r.append("true" if edit[1] == "valid" else str(k))


def _edit_rows(header: list[str], rows: list[list[str]], edit) -> list[list[str]]:
    """Apply one row edit; returns the rows (a truncation makes a new list)."""
    kind = edit[0]
    if kind == "cell" and rows and edit[2] < len(header):
        rows[edit[1] % len(rows)][edit[2]] = _cell(edit[3])
    elif kind == "truncate":
        rows = rows[: edit[1]]
    elif kind == "ragged" and rows:
        rows[edit[1] % len(rows)].append("1.0")
    return rows


# ------------------------------------------------------------------ a small marker track


def _base_track(n: int = 40, rate_hz: float = 100.0):
    """Three mandible markers turning 0.1 rad about y; head-fixed; mm, lab frame."""
    t = np.arange(n) / rate_hz
    ref = np.array([[0.0, 0, 0], [40, 0, 0], [10, 30, 5]]) + np.array([100.0, 50, 1000])
    a = 0.1 * np.sin(2 * np.pi * t)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((n, 3, 3))
    R[:, 0, 0], R[:, 0, 2], R[:, 1, 1], R[:, 2, 0], R[:, 2, 2] = c, s, 1.0, -s, c
    xyz = np.einsum("tij,mj->tmi", R, ref - ref[0]) + ref[0]
    names = ["CH1", "CH2", "CH3"]
    header = ["time_s"] + [f"{m}_{ax}" for m in names for ax in "xyz"]
    rows = [[repr(float(t[k]))] + [repr(float(v)) for v in xyz[k].ravel()] for k in range(n)]
    return header, rows


TRACK_HEADER, TRACK_ROWS = _base_track()
MARKERSET = 'skull = []\nmandible = ["CH1", "CH2", "CH3"]\nrest_s = [0.0, 0.1]\n'


def test_the_base_track_ingests(tmp_path):
    track = tmp_path / "t.csv"
    track.write_text(apply(TRACK_HEADER, TRACK_ROWS, []))
    ms = tmp_path / "m.toml"
    ms.write_text(MARKERSET)
    result = invoke(
        ["ingest", track, "--markers", ms, "-o", tmp_path / "p.csv"], tmp_path / "p.csv"
    )
    assert result.exit_code == 0


@SETTINGS
@given(edits=mutations(TRACK_HEADER))
def test_csv_marker_track_reader_fails_cleanly_or_succeeds(edits):
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        track, ms, out = d / "t.csv", d / "m.toml", d / "pose.parquet"
        track.write_text(apply(TRACK_HEADER, TRACK_ROWS, edits))
        ms.write_text(MARKERSET)
        invoke(["ingest", track, "--markers", ms, "-o", out], out)


# ------------------------------------------------------------------ the pose-table reader

_POSE_LINES = (DATA / "pose_small.csv").read_text().splitlines()
POSE_HEADER = _POSE_LINES[0].split(",")
POSE_ROWS = [ln.split(",") for ln in _POSE_LINES[1:]]


@SETTINGS
@given(edits=mutations(POSE_HEADER), rates=st.booleans())
def test_pose_table_reader_fails_cleanly_or_succeeds(edits, rates):
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        src, out = d / "pose.csv", d / "lengths.parquet"
        src.write_text(apply(POSE_HEADER, POSE_ROWS, edits))
        invoke(["ik", src, "-o", out, "--rates" if rates else "--no-rates"], out)


# ------------------------------------------------------------------ TOML


def toml_value(v) -> str:
    """A Python value as TOML (inline tables and arrays; TOML 1.0 allows mixed arrays)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return _toml_string(v)
    if isinstance(v, list):
        return "[" + ", ".join(map(toml_value, v)) + "]"
    return "{" + ", ".join(f"{_toml_string(k)} = {toml_value(x)}" for k, x in v.items()) + "}"


def _toml_string(text: str) -> str:
    # JSON's escapes are TOML's, but \\uD8xx surrogate pairs are not: keep non-ASCII raw.
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def toml_doc(doc: dict) -> str:
    return "".join(f"{_toml_string(k)} = {toml_value(v)}\n" for k, v in doc.items())


NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-200, max_value=200),
    st.integers(min_value=-5, max_value=5),
)
SCALAR = st.one_of(NUMBER, st.booleans(), st.text(max_size=4))
ANY = st.recursive(SCALAR, lambda inner: st.lists(inner, max_size=4), max_leaves=12)
NAMES = st.lists(st.sampled_from(["CH1", "CH2", "CH3", "CH4", "FH1", ""]), max_size=5)
GOOD_MARKERSET = {
    "skull": [],
    "mandible": ["CH1", "CH2", "CH3"],
    "rest_s": [0.0, 0.1],
    "incisor_mm": [110.0, 60.0, 1000.0],
    "skull_axes": [[1, 0, 0], [0, 0, -1], [0, 1, 0]],
}
BAD_VALUES = {
    "skull": st.one_of(NAMES, ANY),
    "mandible": st.one_of(NAMES, ANY),
    "rest_s": st.one_of(st.lists(NUMBER, max_size=3), ANY),
    "incisor_mm": st.one_of(st.lists(NUMBER, min_size=2, max_size=4), ANY),
    "skull_axes": st.one_of(
        st.lists(st.lists(NUMBER, min_size=3, max_size=3), min_size=2, max_size=3), ANY
    ),
}


@st.composite
def markersets(draw):
    """The good set with a few keys dropped, replaced by bad values, or a typo added."""
    doc = dict(GOOD_MARKERSET)
    for key in draw(st.lists(st.sampled_from(list(GOOD_MARKERSET)), unique=True, max_size=2)):
        if draw(st.booleans()):
            doc[key] = draw(BAD_VALUES[key])
        else:
            del doc[key]
    if draw(st.integers(min_value=0, max_value=9)) == 0:
        doc["skul"] = doc.pop("skull", [])
    return doc


def test_the_markerset_strategy_knows_every_key():
    assert set(MARKERSET_KEYS) == set(GOOD_MARKERSET) == set(BAD_VALUES)


@SETTINGS
@given(doc=markersets())
def test_marker_set_reader_fails_cleanly_or_succeeds(doc):
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        track, ms, out = d / "t.csv", d / "m.toml", d / "pose.parquet"
        track.write_text(apply(TRACK_HEADER, TRACK_ROWS, []))
        ms.write_text(toml_doc(doc))
        invoke(["ingest", track, "--markers", ms, "-o", out], out)


_CFG = default_config_text()
_MUSCLE_TEXT = _CFG[_CFG.index("[[muscle]]") : _CFG.index("[condyles]")]


def _default_muscles() -> list[dict]:
    import tomllib

    return tomllib.loads(_MUSCLE_TEXT)["muscle"]


MUSCLE_FIELDS = {
    "name": st.one_of(st.sampled_from(["a", "pterygoid_l", "Bad Name", ""]), SCALAR),
    "skull": st.one_of(st.lists(NUMBER, min_size=2, max_size=4), ANY),
    "mandible": st.one_of(st.lists(NUMBER, min_size=3, max_size=3), ANY),
    "length_mm": st.one_of(st.lists(NUMBER, min_size=2, max_size=2), ANY),
}
TOP_LEVEL = {
    "units": st.one_of(st.just("mm"), st.just("mm"), st.just("mm"), SCALAR),
    "name": SCALAR,
    "rest": st.one_of(
        st.fixed_dictionaries({"pose": st.lists(NUMBER, min_size=5, max_size=7)}),
        ANY,
    ),
    "condyles": st.one_of(
        st.fixed_dictionaries({"left": ANY, "right": st.lists(NUMBER, min_size=3, max_size=3)}),
        ANY,
    ),
    "workspace": st.one_of(st.fixed_dictionaries({"kind": SCALAR}), ANY),
}


@st.composite
def configs(draw):
    muscles = _default_muscles()
    for _ in range(draw(st.integers(min_value=0, max_value=3))):
        k = draw(st.integers(min_value=0, max_value=len(muscles) - 1))
        field = draw(st.sampled_from(list(MUSCLE_FIELDS)))
        if draw(st.booleans()):
            muscles[k][field] = draw(MUSCLE_FIELDS[field])
        else:
            muscles[k].pop(field, None)
    how = draw(st.sampled_from(["keep"] * 6 + ["drop one", "add one", "replace"]))
    if how == "drop one":
        muscles = muscles[1:]
    elif how == "add one":
        muscles = [*muscles, dict(muscles[0], name="extra")]
    doc = {"muscle": draw(ANY) if how == "replace" else muscles}
    for key in draw(st.lists(st.sampled_from(list(TOP_LEVEL)), unique=True, max_size=3)):
        doc[key] = draw(TOP_LEVEL[key])
    return doc


@SETTINGS
@given(doc=configs())
def test_geometry_config_reader_fails_cleanly_or_succeeds(doc):
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        cfg, out = d / "cfg.toml", d / "lengths.parquet"
        cfg.write_text(toml_doc(doc))
        invoke(["ik", DATA / "pose_small.csv", "-o", out, "-c", cfg, "--no-rates"], out)


# ------------------------------------------------------------------ ingest options

OPTION = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1, max_value=60),
    st.integers(min_value=-3, max_value=12),
)


@SETTINGS
@given(
    max_gap=OPTION,
    cutoff=OPTION,
    order=st.integers(min_value=-2, max_value=14),
    filter_on=st.booleans(),
)
def test_ingest_options_fail_cleanly_or_succeed(max_gap, cutoff, order, filter_on):
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        track, ms, out = d / "t.csv", d / "m.toml", d / "pose.parquet"
        track.write_text(apply(TRACK_HEADER, TRACK_ROWS, []))
        ms.write_text(MARKERSET)
        args = ["ingest", track, "--markers", ms, "-o", out, "--max-gap-s", max_gap]
        args += ["--cutoff-hz", cutoff, "--filter-order", order]
        args += ["--filter" if filter_on else "--no-filter"]
        result = invoke(args, out)
        if not (math.isfinite(max_gap) and max_gap >= 0):
            assert result.exit_code == 2
