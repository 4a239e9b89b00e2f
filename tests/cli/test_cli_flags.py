"""Usage errors name the Python parameter; the command line shows the flag instead."""

import re

import pandas as pd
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


def test_a_stage_parameter_the_command_lacks_is_spelt_with_the_command_that_has_it(run, tmp_path):
    from .conftest import REPO

    trc = tmp_path / "m.trc"  # a TRC's rate is known only once read, by the robot stage
    assert run("ingest", "--markers-out", trc, "-o", tmp_path / "p.parquet").exit_code == 0
    cfg = REPO / "configs" / "robot_linear_actuators.toml"
    out = tmp_path / "out"
    args = ("run", trc, "--rate-hz", "100", "-c", cfg, "--no-figures", "-o", out)
    line = one_line_error(run(*args), 2)
    assert line == (
        "mastic: error: --rate-hz 100 is below the input's rate 250 Hz; "
        "give mastic robot --allow-downsample to sample more coarsely than the recording"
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


# ------------------------------------------------------------ every hint names a flag one can give

SUGGESTED = re.compile(r"(?:mastic ([a-z]+) )?(?<![\w-])(--[a-z][a-z0-9-]*)")


def _options(command) -> set[str]:
    return {o for p in command.params for o in (*p.opts, *p.secondary_opts)}


def suggested_flags(text: str) -> list[tuple[str | None, str]]:
    """(command or None, flag) for every flag a message suggests."""
    return [(m.group(1), m.group(2)) for m in SUGGESTED.finditer(text)]


@pytest.fixture(scope="module")
def bad_inputs(tmp_path_factory):
    """Recordings each command refuses with a hint: uneven times, no rate, too short."""
    from masticate_cli.resources import data_path

    d = tmp_path_factory.mktemp("hints")
    (d / "uneven.csv").write_text("time_s,A_x,A_y,A_z\n0,1,2,3\n0.01,1,2,3\n0.03,1,2,3\n")
    (d / "frames.csv").write_text("frame,A_x,A_y,A_z\n0,1,2,3\n1,1,2,3\n2,1,2,3\n")
    track = pd.read_csv(data_path("sample_tracks/chewing.csv"))
    track.iloc[:8].to_csv(d / "short.csv", index=False)  # too short to low-pass
    track.iloc[:40].to_csv(d / "brief.csv", index=False)  # too short to be periodic
    return d


# Each row: a command that reads a recording, given one its message must hint about.
HINTED = [
    ("ingest", "{d}/uneven.csv", "-o", "{t}/p.parquet"),
    ("ingest", "{d}/frames.csv", "-o", "{t}/p.parquet"),
    ("ingest", "{d}/short.csv", "-o", "{t}/p.parquet"),
    ("markers", "{d}/uneven.csv"),
    ("ik", "{d}/uneven.csv", "-o", "{t}/l.parquet"),
    ("ik", "{d}/short.csv", "-o", "{t}/l.parquet"),
    ("osim", "--track", "{d}/uneven.csv", "-o", "{t}/m.osim"),
    ("osim", "--track", "{d}/short.csv", "-o", "{t}/m.osim"),
    ("run", "{d}/uneven.csv", "-o", "{t}/r", "--no-figures"),
    ("run", "{d}/short.csv", "-o", "{t}/r", "--no-figures"),
    ("run", "{d}/brief.csv", "-o", "{t}/r", "--no-figures"),  # a warning: harmonics skipped
    ("bench", "--quick", "--track", "{d}/uneven.csv"),
]


@pytest.mark.parametrize("args", HINTED, ids=lambda a: " ".join(a[:2]))
def test_every_flag_a_message_suggests_is_one_of_the_command_that_is_named(
    run, bad_inputs, tmp_path, args
):
    args = [a.format(d=bad_inputs, t=tmp_path) for a in args]
    result = run(*args)
    hints = suggested_flags(result.stderr)
    assert hints, result.stderr  # each row's input makes its command suggest a flag
    commands = typer.main.get_command(app).commands
    for named, flag in hints:
        owner = commands[named or args[0]]
        assert flag in _options(owner), f"{flag} is not a flag of {owner.name}: {result.stderr}"


def test_every_flag_the_library_suggests_belongs_to_some_command():
    # Messages are written in the library, which knows no command: name_flags finds the
    # command that has the flag, so each must be some command's.
    from .conftest import REPO

    everything = set().union(*map(_options, typer.main.get_command(app).commands.values()))
    for path in (REPO / "masticate_cli").rglob("*.py"):
        if "cli" in path.parts:
            continue
        for literal in re.findall(r'f?"[^"\n]*"', path.read_text(encoding="utf-8")):
            for _, flag in suggested_flags(literal):
                assert flag in everything, f"{path.name}: {flag} ({literal})"


@pytest.mark.parametrize(
    "command", ["ingest", "ik", "markers", "osim", "run", "bench", "calibrate", "precision"]
)
def test_every_command_that_reads_a_recording_has_fps(command):
    assert "--fps" in _options(typer.main.get_command(app).commands[command])


@pytest.mark.parametrize("args", [("-h",), ("ik", "-h"), ("plot", "fk", "-h")])
def test_h_is_help(run, args):
    result = run(*args)
    assert result.exit_code == 0 and "Usage: mastic" in result.stdout
    assert result.stdout == run(*args[:-1], "--help").stdout


def test_latin_1_config_and_marker_set_run_through_the_cli(run, tmp_path):
    from masticate_cli.resources import default_config_text, default_markerset_path

    cfg, ms = tmp_path / "cfg.toml", tmp_path / "set.toml"
    cfg.write_bytes(("# author: Müller\n" + default_config_text()).encode("latin-1"))
    ms.write_bytes(("# Müller\n" + default_markerset_path().read_text()).encode("latin-1"))
    result = run("ingest", "--markers", ms, "-o", tmp_path / "p.parquet", "--no-filter")
    assert result.exit_code == 0, result.stderr
    result = run("ik", tmp_path / "p.parquet", "-c", cfg, "-o", tmp_path / "l.parquet")
    assert result.exit_code == 0, result.stderr
