"""The command layer: version, help, usage errors (docs/formats.md exit codes)."""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import typer

from masticate_cli import __version__
from masticate_cli.cli import Signalled, app, signals_as_exceptions
from masticate_cli.outputs import atomic_write

from .conftest import one_line_error


def test_version(run):
    result = run("--version")
    assert result.exit_code == 0 and __version__ in result.stdout


def _flat(text: str) -> str:
    """Help text with its line wrapping undone (a wrap after a hyphen leaves '- ')."""
    return " ".join(text.split()).replace("- ", "-")


def test_every_stage_has_a_subcommand_with_help(run):
    commands = typer.main.get_command(app).commands
    for cmd in ("ingest", "ik", "train", "fk", "bench", "harmonics", "plot", "run", "synth"):
        result = run(cmd, "--help")
        assert result.exit_code == 0, (cmd, result.stderr)
        assert result.stdout.startswith(f"Usage: mastic {cmd} "), (cmd, result.stdout)
        declared = commands[cmd]
        summary = declared.help.split("\n\n")[0]
        assert _flat(summary) in _flat(result.stdout), (cmd, summary)
        flags = [f for p in declared.params for f in (*p.opts, *p.secondary_opts) if f[0] == "-"]
        listed = set(re.findall(r"(?<![\w-])--?[a-z][\w-]*", result.stdout))
        assert set(flags) | {"--help"} <= listed, (cmd, set(flags) - listed)
    for sub in commands["plot"].commands:
        assert sub in run("plot", "--help").stdout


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
    line = one_line_error(run("fk", "--tol", "small"), 2)
    assert line.startswith("mastic fk: ") and "'--tol'" in line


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
    assert "Pipeline:" in result.stdout and "ingest" in result.stdout  # the grouped help


def _start_and_wait_for_handlers(args, cwd):
    """Start mastic in a subprocess; return once it catches SIGTERM (its handlers are set)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "masticate_cli", *args],
        cwd=cwd,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        with open(f"/proc/{proc.pid}/status") as fh:
            caught = next(ln for ln in fh if ln.startswith("SigCgt:")).split()[1]
        if int(caught, 16) & (1 << (signal.SIGTERM - 1)):
            return proc
        time.sleep(0.01)
    proc.kill()
    raise AssertionError("mastic did not start in time")


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize(
    ("signum", "code", "word"),
    [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")],
)
def test_a_signal_ends_the_command_with_one_line_and_no_temporary_file(
    tmp_path, signum, code, word
):
    proc = _start_and_wait_for_handlers(["bench", "-o", "out", "--repeats", "50"], tmp_path)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert err.strip() == f"mastic: {word}"
    assert not list(tmp_path.rglob("*.tmp"))


def test_sigterm_during_a_write_removes_the_temporary_file(tmp_path):
    target = tmp_path / "t.csv"
    with pytest.raises(Signalled), signals_as_exceptions(), atomic_write(target) as tmp:
        tmp.write_text("half")
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1)  # the handler raises at the next bytecode
    assert list(tmp_path.iterdir()) == []
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL


def test_a_first_fk_run_times_the_solve_without_any_compile(run, tmp_path):
    # A fresh numba cache, and an unreachable frame: the lane kernel compiles before
    # the clock, the scalar kernel when that frame leaves the lanes (announced, and
    # taken off the time), the retries' network in the batch's own compiled code.
    # The solve of 1000 frames takes milliseconds; compiling any kernel, seconds.
    import pandas as pd

    assert run("ik", "-o", tmp_path / "lengths.csv").exit_code == 0
    table = pd.read_csv(tmp_path / "lengths.csv")
    legs = [c for c in table.columns if c.endswith("_mm")]
    table.loc[100, legs] *= 3.0
    table.to_csv(tmp_path / "bad.csv", index=False)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.run(
        [sys.executable, "-m", "masticate_cli", "fk", "bad.csv", "-o", "fk.parquet"],
        cwd=tmp_path, env=env, capture_output=True, text=True, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("compiling")]
    assert len(lines) == 2, proc.stderr  # the lane kernel, then the scalar one
    assert "no_solution 1" in proc.stdout
    ms = float(re.search(r"time ([0-9.]+) ms", proc.stdout).group(1))
    assert ms < 1000.0, proc.stdout
    # Then a first warm start in the same cache: its lean solve compiles before the
    # clock, the scalar kernel's warm-start frame when the unreachable frame leaves it.
    proc = subprocess.run(
        [sys.executable, "-m", "masticate_cli", "fk", "bad.csv", "-o", "fk2.parquet",
         "--guess", "previous"],
        cwd=tmp_path, env=env, capture_output=True, text=True, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("compiling")]
    assert len(lines) == 2, proc.stderr  # the warm start's kernels, then the scalar frame
    assert "no_solution 1" in proc.stdout
    ms = float(re.search(r"time ([0-9.]+) ms", proc.stdout).group(1))
    assert ms < 1000.0, proc.stdout


def test_fk_says_it_compiles_before_a_first_run_and_times_only_the_solve(
    run, tmp_path, monkeypatch
):
    from masticate_cli.kinematics import kernels

    monkeypatch.setattr(kernels, "is_cached", lambda group: group != "batch")
    r = run("fk", "-o", tmp_path / "fk.parquet")
    assert r.exit_code == 0, r.stderr
    expected = f"compiling FK kernels (first run only, about {kernels.COMPILE_S['batch']:.0f} s)"
    assert r.stderr.splitlines()[0] == expected
    monkeypatch.setattr(kernels, "is_cached", lambda group: True)
    assert "compiling" not in run("fk", "-o", tmp_path / "fk2.parquet").stderr
