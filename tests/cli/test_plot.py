"""Figures render to real PNG files; without matplotlib the tool says how to get it."""

import builtins

import pytest

pytest.importorskip("matplotlib")

from masticate_cli.resources import data_path

from .conftest import DATA, one_line_error

PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(path):
    data = path.read_bytes()
    return data[:8] == PNG and len(data) > 10_000


def test_every_figure_renders(run, tmp_path):
    truth = data_path("sample_tracks/chewing_truth.csv")
    assert run("ik", truth, "-o", tmp_path / "l.parquet").exit_code == 0
    assert run("fk", tmp_path / "l.parquet", "-o", tmp_path / "fk.parquet").exit_code == 0
    for args, name in (
        (("trajectory", truth), "t.png"),
        (("lengths", tmp_path / "l.parquet"), "l.png"),
        (("fk", tmp_path / "fk.parquet", "--truth", truth), "f.png"),
        (("convergence",), "c.png"),
    ):
        result = run("plot", *args, "-o", tmp_path / name)
        assert result.exit_code == 0, result.stderr
        assert _is_png(tmp_path / name)


def test_without_matplotlib_the_command_says_how_to_install(run, tmp_path, monkeypatch):
    real = builtins.__import__

    def no_mpl(name, *a, **k):
        if name.startswith("matplotlib"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_mpl)
    line = one_line_error(run("plot", "convergence", "-o", tmp_path / "c.png"), 1)
    assert "pip install" in line and "[plot]" in line
    assert not (tmp_path / "c.png").exists()
    # and the rest of the tool still works
    assert run("ik", "-o", tmp_path / "l.parquet").exit_code == 0


def test_a_figure_over_its_input_or_with_an_unknown_extension_is_refused(run, tmp_path):
    pose = tmp_path / "pose.csv"
    pose.write_bytes((DATA / "pose_small.csv").read_bytes())
    before = pose.read_bytes()
    one_line_error(run("plot", "trajectory", pose, "-o", pose), 2)
    one_line_error(run("plot", "trajectory", pose, "-o", tmp_path / "t.jpg"), 2)
    assert pose.read_bytes() == before and sorted(tmp_path.iterdir()) == [pose]


@pytest.mark.parametrize("frame", ["99999", "-1"])
def test_convergence_frame_out_of_range_is_exit_2(run, tmp_path, frame):
    line = one_line_error(run("plot", "convergence", "-o", tmp_path / "c.png", "--frame", frame), 2)
    assert "--frame" in line
    assert list(tmp_path.iterdir()) == []


def test_model_figure_renders_for_the_jaw_and_a_box_workspace(run, tmp_path):
    from .conftest import REPO

    for name, config in (("jaw.png", None), ("hexapod.png", REPO / "configs/hexapod_generic.toml")):
        args = ("plot", "model", "-o", tmp_path / name) + (("--config", config) if config else ())
        result = run(*args)
        assert result.exit_code == 0, result.stderr
        assert _is_png(tmp_path / name) and (tmp_path / name).stat().st_size < 200_000
