"""Configs of the wrong shape: exit 1 naming the key, never an internal error (issue 14)."""

import re

import pytest

from masticate_cli.errors import GeometryError
from masticate_cli.kinematics.geometry import parse_geometry
from masticate_cli.resources import default_config_text

from .conftest import DATA, one_line_error

# The six [[muscle]] tables of the default jaw, without its other tables, so a test
# can put its own top-level key or table in front.
_TEXT = default_config_text()
MUSCLES = _TEXT[_TEXT.index("[[muscle]]") : _TEXT.index("[condyles]")]

BAD_CONFIGS = {
    "rest a number": ("rest = 3\n" + MUSCLES, "rest must be a [rest] table"),
    "rest a list": ("rest = [0, 0, 0, 0, 0, 0]\n" + MUSCLES, "rest must be a [rest] table"),
    "rest.pose of 5": ("[rest]\npose = [0, 0, 0, 0, 0]\n" + MUSCLES, "rest.pose"),
    "rest.pose strings": ('[rest]\npose = ["0", 0, 0, 0, 0, 0]\n' + MUSCLES, "rest.pose"),
    "rest.pose missing": ("[rest]\nposes = [0, 0, 0, 0, 0, 0]\n" + MUSCLES, "rest.pose"),
    "muscle an int": ('name = "x"\nmuscle = 3\n', "muscle must be [[muscle]] tables, got 3"),
    "muscle a string": ('name = "x"\nmuscle = "a"\n', "muscle must be [[muscle]] tables"),
    "muscles strings": ('muscle = ["a", "b", "c", "d", "e", "f"]\n', "muscle 1 must be a"),
    "muscles ints": ("muscle = [1, 2, 3, 4, 5, 6]\n", "muscle 1 must be a"),
    "muscle of one string": ('muscle = ["a"]\n', "muscle"),
    "condyles a number": ("condyles = 1\n" + MUSCLES, "condyles must be a [condyles] table"),
    "workspace a string": ('workspace = "box"\n' + MUSCLES, "workspace must be a"),
    "huge attachment": (
        MUSCLES.replace("mandible = [-78.84, 48.60, 35.80]", "mandible = [0, 0, 1.3e157]", 1),
        "muscle 'pterygoid_l' mandible is beyond the plausible",
    ),
    "huge rest pose": ("[rest]\npose = [0, 0, 1e300, 0, 0, 0]\n" + MUSCLES, "rest.pose is beyond"),
}


@pytest.mark.parametrize("case", list(BAD_CONFIGS))
def test_a_config_of_the_wrong_shape_is_exit_1_naming_the_key(run, tmp_path, case):
    text, words = BAD_CONFIGS[case]
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    out = tmp_path / "l.parquet"
    line = one_line_error(run("ik", DATA / "pose_small.csv", "-o", out, "-c", cfg), 1)
    assert words in line and "internal error" not in line, line
    assert not out.exists()
    with pytest.raises(GeometryError, match=re.escape(words)):
        parse_geometry(text)


def test_the_muscle_tables_alone_are_a_valid_config():
    assert len(parse_geometry(MUSCLES).muscles) == 6
