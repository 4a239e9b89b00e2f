"""The ``mastic`` application: its root, its error handler and its signal handling.

Exit codes (CONTRACT.md): 0 success, 1 bad data, 2 bad usage. Every failure
is one line on stderr, never a traceback (``MASTIC_DEBUG=1`` adds the trace).
"""

from __future__ import annotations

import os
import signal
import sys
from contextlib import contextmanager
from typing import Annotated

import typer
from typer.core import TyperCommand, TyperGroup

try:  # typer >= 0.24 vendors click
    from typer._click import exceptions as click_exc
except ImportError:  # pragma: no cover - older typer on top of click
    from click import exceptions as click_exc

from .. import __version__
from ..errors import MasticError, UsageError, flag_of


class Signalled(BaseException):
    """SIGINT or SIGTERM, raised in the main thread so ``finally`` blocks clean up.

    A BaseException that click does not intercept (it turns KeyboardInterrupt
    into Abort after printing an empty line).
    """

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


@contextmanager
def signals_as_exceptions():
    """While the command runs, SIGINT and SIGTERM raise ``Signalled``; restored after."""

    def handler(signum, _frame):
        raise Signalled(signum)

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def flags_of(command) -> dict[str, str]:
    """Map each Python parameter name to its flag (``max_iter`` -> ``--max-iter``).

    Parameters
    ----------
    command : click.Command
        The command whose parameters to map.

    Returns
    -------
    dict of str to str
        An option's first long flag (or its only one), an argument's metavar (``KIND``).
    """
    flags = {}
    for p in command.params:
        if p.name is None:
            continue
        if p.param_type_name == "argument":
            flags[p.name] = getattr(p, "metavar", None) or p.name.upper()
        else:
            flags[p.name] = next((o for o in p.opts if o.startswith("--")), p.opts[0])
    return flags


class MasticCommand(TyperCommand):
    """A command whose usage errors name its flags instead of the Python parameters.

    A parameter the command has no flag for (one of a stage it runs) is spelt
    ``errors.flag_of(name)``, the flag of the command that has it.
    """

    def invoke(self, ctx):
        """Run the command; a ``UsageError`` naming parameters is re-raised with their flags."""
        try:
            return super().invoke(ctx)
        except UsageError as exc:
            if not exc.params:
                raise
            flags = flags_of(self)
            named = {p: flags.get(p) or flag_of(p) for p in exc.params}
            raise UsageError(exc.for_flags(named)) from exc


class OneLineErrors(TyperGroup):
    """Turn usage errors and domain errors into one stderr line and an exit code."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):
        """Run the group; every failure ends as one stderr line and its exit code."""
        try:
            rv = super().main(
                args=args,
                prog_name=prog_name or "mastic",
                complete_var=complete_var,
                standalone_mode=False,
                **extra,
            )
        except getattr(click_exc, "NoArgsIsHelpError", ()) as exc:
            print(exc.format_message())  # a bare `mastic` or `mastic plot`: the help
            sys.exit(0)
        except click_exc.UsageError as exc:
            cmd = exc.ctx.command_path if exc.ctx is not None else "mastic"
            _fail(f"{cmd}: {exc.format_message()}", 2)
        except Signalled as exc:
            _fail_on_signal(exc.signum)
        except typer.Abort:
            _fail("mastic: interrupted", 130)
        except click_exc.ClickException as exc:
            _fail(f"mastic: {exc.format_message()}", exc.exit_code)
        except MasticError as exc:
            _fail(f"mastic: error: {exc}", exc.exit_code)
        except OSError as exc:
            _fail(f"mastic: error: {exc.filename or ''}: {exc.strerror or exc}", 1)
        except KeyboardInterrupt:
            _fail("mastic: interrupted", 130)
        except Exception as exc:  # a bug, not the input: still one line (MASTIC_DEBUG=1: trace)
            _fail(f"mastic: internal error: {type(exc).__name__}: {exc} (please report it)", 1)
        sys.exit(rv if isinstance(rv, int) else 0)


def _fail_on_signal(signum: int):
    if signum == signal.SIGTERM:
        _fail("mastic: terminated", 128 + signal.SIGTERM)
    _fail("mastic: interrupted", 128 + signal.SIGINT)


def _debug() -> bool:
    # MASTIC_DEBUG=1 (or yes, true): the traceback too; unset, empty, 0, no, false: not.
    return os.environ.get("MASTIC_DEBUG", "").strip().lower() not in ("", "0", "no", "false")


def _fail(message: str, code: int):
    if _debug() and sys.exc_info()[0] is not None:
        import traceback

        traceback.print_exc()
    print(" ".join(message.split()), file=sys.stderr)
    sys.exit(code)


app = typer.Typer(
    cls=OneLineErrors,
    name="mastic",
    help="Jaw-motion kinematics: markers -> incisor pose -> muscle lengths -> pose again.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def command(group: typer.Typer, name: str):
    """``group.command(name)`` with the flag-naming error handling of ``MasticCommand``."""
    return group.command(name, cls=MasticCommand)


def _version(value: bool):
    if value:
        typer.echo(f"mastic {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show the version.")
    ] = False,
):
    """mastic: jaw-motion kinematics for a 6-UPS mastication robot."""


def check_environment(environ=None) -> None:
    """Refuse environment settings the libraries would fail on later, as one line (exit 2).

    ``NUMBA_NUM_THREADS`` must be a whole number >= 1: numba reads it at import and
    prints a traceback for text, or fails inside the first FK call for 0.
    """
    env = os.environ if environ is None else environ
    value = env.get("NUMBA_NUM_THREADS")
    if value is not None and not (value.strip().isdigit() and int(value) >= 1):
        _fail(
            f"mastic: error: NUMBA_NUM_THREADS must be a whole number >= 1 (threads of the "
            f"FK kernel), got {value!r}; unset it to use every core",
            2,
        )


def main():
    """Run the console entry point (``mastic``), SIGINT and SIGTERM ending as one line."""
    check_environment()
    with signals_as_exceptions():
        try:
            app()
        except Signalled as exc:  # while typer builds the command, before OneLineErrors
            _fail_on_signal(exc.signum)
