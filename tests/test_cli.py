"""The command layer: version, help, usage errors (CONTRACT.md exit codes)."""

import subprocess
import sys

from masticate_cli import __version__

from .conftest import one_line_error


def test_version(run):
    result = run("--version")
    assert result.exit_code == 0 and __version__ in result.stdout


def test_every_stage_has_a_subcommand_with_help(run):
    for cmd in ("ingest", "ik", "train", "fk", "bench", "harmonics", "plot", "run", "synth"):
        result = run(cmd, "--help")
        assert result.exit_code == 0, (cmd, result.stderr)
        assert "--" in result.stdout


def test_help_gives_units(run):
    assert "mm" in run("ik", "--help").stdout
    assert "Hz" in run("ingest", "--help").stdout
    assert "metres" in run("fk", "--help").stdout


def test_unknown_option_is_usage_error_exit_2_one_line(run):
    line = one_line_error(run("fk", "--bogus"), 2)
    assert "--bogus" in line


def test_value_out_of_range_is_exit_2(run, tmp_path):
    line = one_line_error(run("fk", "-o", tmp_path / "f.parquet", "--order", "9"), 2)
    assert "--order" in line
    assert not (tmp_path / "f.parquet").exists()


def test_wrong_type_is_exit_2(run):
    one_line_error(run("fk", "--tol", "small"), 2)


def test_console_script_runs_without_stdin():
    proc = subprocess.run(
        [sys.executable, "-m", "masticate_cli", "--version"],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=60,
    )
    assert proc.returncode == 0 and __version__ in proc.stdout
    proc = subprocess.run(
        [sys.executable, "-m", "masticate_cli", "ik", "missing.csv"],
        capture_output=True,
        text=True,
        stdin=subprocess.DEVNULL,
        timeout=60,
    )
    assert proc.returncode == 1
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_bare_command_shows_the_help(run):
    result = run()
    assert result.exit_code == 0
    assert "Commands" in result.stdout and "ingest" in result.stdout
