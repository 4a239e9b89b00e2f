"""Usage errors name the Python parameter; the command line shows the flag instead."""

import pytest
import typer

from masticate_cli.cli import app
from masticate_cli.cli.app import flags_of
from masticate_cli.errors import UsageError

from .conftest import one_line_error


def test_for_flags_writes_each_named_parameter_once_as_its_flag():
    exc = UsageError(
        "start_s 3 must be before end_s 1 (start_s, end_s)", param=("start_s", "end_s")
    )
    assert str(exc) == "start_s 3 must be before end_s 1 (start_s, end_s)"
    got = exc.for_flags({"start_s": "--start-s", "end_s": "--end-s"})
    assert got == "--start-s 3 must be before --end-s 1 (start_s, end_s)"


def test_for_flags_leaves_paths_and_file_names_alone():
    exc = UsageError("cycles/x.csv and cycles.csv: give cycles N", param="cycles")
    assert exc.for_flags({"cycles": "--cycles"}) == "cycles/x.csv and cycles.csv: give --cycles N"
    assert exc.for_flags({}) == str(exc)  # no flag known: the Python name stays
    assert UsageError("plain").for_flags({"plain": "--plain"}) == "plain"  # no param named


def _command(name):
    return typer.main.get_command(app).commands[name]


def test_flags_of_a_command_are_its_long_options_and_argument_metavars():
    fk = flags_of(_command("fk"))
    assert fk["max_iter"] == "--max-iter" and fk["tol"] == "--tol" and fk["output"] == "--output"
    harmonics = flags_of(_command("harmonics"))
    assert harmonics["harmonics_k"] == "--harmonics" and harmonics["resampled_path"] == "--series"
    assert flags_of(_command("synth"))["kind"] == "KIND"


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (("fk", "--max-iter", "0"),
         "mastic: error: --max-iter must be a whole number in 1..10000, got 0"),
        (("harmonics", "--start-s", "3", "--end-s", "1"),
         "mastic: error: --start-s 3 must be before --end-s 1"),
        (("synth", "bogus"), "mastic: error: KIND must be one of chewing, opening, got 'bogus'"),
        (("robot", "--cycles", "0"), "mastic: error: --cycles must be a whole number >= 1, got 0"),
    ],
)  # fmt: skip
def test_the_terminal_line_names_the_flag(run, tmp_path, args, line):
    assert one_line_error(run(*args, "-o", tmp_path / "out.csv"), 2) == line
    assert not (tmp_path / "out.csv").exists()


def test_a_stage_parameter_the_command_lacks_is_spelt_as_its_own_flag(run, tmp_path):
    from .conftest import REPO

    trc = tmp_path / "m.trc"  # a TRC's rate is known only once read, by the robot stage
    assert run("ingest", "--markers-out", trc, "-o", tmp_path / "p.parquet").exit_code == 0
    cfg = REPO / "configs" / "robot_linear_actuators.toml"
    out = tmp_path / "out"
    args = ("run", trc, "--rate-hz", "100", "-c", cfg, "--no-figures", "-o", out)
    line = one_line_error(run(*args), 2)
    assert line == (
        "mastic: error: --rate-hz 100 is below the input's rate 250 Hz; "
        "give --allow-downsample to sample more coarsely than the recording"
    )
    assert not out.exists()


def test_a_batch_reason_names_flags_too():
    from masticate_cli.batch import _one_line
    from masticate_cli.errors import flag_of

    assert flag_of("allow_downsample") == "--allow-downsample"
    exc = UsageError(
        "rate_hz 5 is low; give allow_downsample", param=("rate_hz", "allow_downsample")
    )
    assert _one_line(exc) == "--rate-hz 5 is low; give --allow-downsample"
