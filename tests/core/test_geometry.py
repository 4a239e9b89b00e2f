import numpy as np
import pytest

from masticate_cli.errors import GeometryError
from masticate_cli.kinematics.geometry import load_geometry, parse_geometry
from masticate_cli.resources import default_config_text

from .conftest import REPO, one_line_error


def test_default_jaw_has_six_muscles_in_actuator_order(jaw):
    assert jaw.muscles == (
        "pterygoid_l",
        "pterygoid_r",
        "temporalis_l",
        "temporalis_r",
        "masseter_l",
        "masseter_r",
    )
    assert jaw.skull.shape == jaw.mandible.shape == (6, 3)


def test_closed_lengths_match_the_landmark_table(jaw):
    # Issue 2's table: 32.4, 90.4, 49.2 mm; the right side mirrors the left.
    np.testing.assert_allclose(
        jaw.rest_lengths() * 1000, [32.4, 32.4, 90.4, 90.4, 49.2, 49.2], atol=0.05
    )


def test_right_side_mirrors_left_in_y(jaw):
    mirror = np.array([1, -1, 1])
    np.testing.assert_allclose(jaw.skull[1::2], jaw.skull[0::2] * mirror)
    np.testing.assert_allclose(jaw.mandible[1::2], jaw.mandible[0::2] * mirror)
    np.testing.assert_allclose(jaw.condyles[1], jaw.condyles[0] * mirror)


def test_configs_folder_default_is_the_packaged_one():
    assert (REPO / "configs" / "jaw_default.toml").read_text() == default_config_text()


def test_fingerprint_depends_on_attachments_not_comments(jaw):
    text = default_config_text()
    assert parse_geometry("# extra comment\n" + text).fingerprint == jaw.fingerprint
    moved = text.replace("[-58.89, 23.22, 38.08]", "[-58.89, 23.22, 38.09]", 1)
    assert parse_geometry(moved).fingerprint != jaw.fingerprint


def _muscles(n, **override):
    out = []
    for i in range(n):
        m = {"name": f"m{i}", "skull": f"[{i}.0, 10.0, 20.0]", "mandible": f"[{i}.0, 0.0, 0.0]"}
        m.update(override if i == 0 else {})
        out.append(
            f'[[muscle]]\nname = "{m["name"]}"\nskull = {m["skull"]}\nmandible = {m["mandible"]}\n'
        )
    return 'units = "mm"\n' + "\n".join(out)


@pytest.mark.parametrize(
    "text, message",
    [
        (_muscles(5), "exactly 6"),
        (_muscles(7), "exactly 6"),
        (_muscles(6).replace('name = "m1"', 'name = "m0"'), "duplicate muscle name"),
        (_muscles(6, skull='["a", 1.0, 2.0]'), "list of 3 numbers"),
        (_muscles(6, skull="[1.0, 2.0]"), "list of 3 numbers"),
        (_muscles(6, mandible="[nan, 0.0, 0.0]"), "finite"),
        (_muscles(6, mandible="[0.0, inf, 0.0]"), "finite"),
        (_muscles(6, skull="[0.0, 0.0, 0.0]", mandible="[0.0, 0.0, 0.0]"), "zero length"),
        (_muscles(6).replace('units = "mm"', 'units = "cm"'), "units must be 'mm'"),
        (_muscles(6, name="Bad Name"), "[a-z0-9_]+"),
        ("this is = = not toml", "not valid TOML"),
    ],
)
def test_bad_configs_are_refused_with_the_reason(text, message):
    with pytest.raises(
        GeometryError, match=message.replace("[", r"\[").replace("]", r"\]").replace("+", r"\+")
    ):
        parse_geometry(text, origin="bad.toml")


def test_bad_config_on_the_command_line_is_one_line_exit_1(run, tmp_path):
    cfg = tmp_path / "five.toml"
    cfg.write_text(_muscles(5))
    out = tmp_path / "l.parquet"
    line = one_line_error(run("ik", "-o", out, "--config", cfg), 1)
    assert "five.toml" in line and "exactly 6" in line
    assert not out.exists()


def test_missing_config_file_is_bad_data(run, tmp_path):
    line = one_line_error(
        run("ik", "-o", tmp_path / "x.parquet", "--config", tmp_path / "no.toml"), 1
    )
    assert "no.toml" in line


def test_generic_platform_config_loads(hexapod):
    assert hexapod.name == "hexapod-generic"
    np.testing.assert_allclose(hexapod.rest_pose[:3], [0, 0, 0.2])
    assert np.all(hexapod.rest_lengths() > 0.2)


def test_example_configs_all_load():
    for path in sorted((REPO / "configs").glob("*.toml")):
        assert load_geometry(path).skull.shape == (6, 3)


@pytest.mark.parametrize("encoding", ["latin-1", "utf-8", "utf-8-sig"])
def test_a_config_with_a_legacy_code_page_comment_is_read(jaw, tmp_path, encoding):
    path = tmp_path / "mueller.toml"
    path.write_bytes(("# author: Müller\n" + default_config_text()).encode(encoding))
    got = load_geometry(path)
    assert got.fingerprint == jaw.fingerprint  # comments do not change the platform
    np.testing.assert_array_equal(got.skull, jaw.skull)
    np.testing.assert_array_equal(got.mandible, jaw.mandible)


def test_a_config_that_is_not_text_is_refused_in_one_line(run, tmp_path):
    path = tmp_path / "utf16.toml"
    path.write_bytes(default_config_text().encode("utf-16"))  # NUL bytes: not 8-bit text
    line = one_line_error(run("ik", "-c", path, "-o", tmp_path / "l.parquet"), 1)
    assert line == f"mastic: error: config {path}: not a text file (it holds a NUL byte)"
