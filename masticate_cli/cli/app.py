"""The ``mastic`` application: its root, its error handler and its signal handling.

Exit codes (docs/formats.md): 0 success, 1 bad data, 2 bad usage. Every failure
is one line on stderr, never a traceback (``MASTIC_DEBUG=1`` adds the trace).
"""

from __future__ import annotations

import os
import re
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


def options_of(command) -> set[str]:
    """Every flag spelling a command takes: ``--fps``, ``--no-rates``, ``-o``, ..."""
    return {o for p in getattr(command, "params", ()) for o in (*p.opts, *p.secondary_opts)}


# A flag a message suggests, and the "mastic <command> " that may already name its command.
_SUGGESTED = re.compile(r"(mastic [a-z]+ )?(?<![\w-])(--[a-z][a-z0-9-]*)")


def name_flags(message: str, command, root) -> str:
    """Make every flag a message suggests one the reader can give.

    A library message names the flag of the stage that raised it (``--no-filter``
    of ingest); run from a command without that flag (``mastic run``), the flag
    is written with the command that has it (``mastic ingest --no-filter``).

    Parameters
    ----------
    message : str
        The error or warning.
    command : click.Command
        The running command.
    root : click.Group
        The application, whose commands are searched for the flag.

    Returns
    -------
    str
        The message, each flag the running command lacks prefixed by its command.
    """
    own = options_of(command)

    def owner(match: re.Match) -> str:
        qualified, flag = match.group(1), match.group(2)
        if qualified or flag in own:
            return match.group(0)
        for name, other in getattr(root, "commands", {}).items():
            if flag in options_of(other):
                return f"mastic {name} {flag}"
        return flag

    return _SUGGESTED.sub(owner, message)


class MasticCommand(TyperCommand):
    """A command whose usage errors name its flags instead of the Python parameters.

    A parameter the command has no flag for (one of a stage it runs) is spelt
    ``errors.flag_of(name)``, the flag of the command that has it.
    """

    def invoke(self, ctx):
        """Run the command; its errors name flags it has (or the command that has them).

        A ``UsageError`` naming parameters is re-raised with their flags; then
        every flag a message suggests goes through ``name_flags``.
        """
        try:
            try:
                return super().invoke(ctx)
            except UsageError as exc:
                if not exc.params:
                    raise
                flags = flags_of(self)
                named = {p: flags.get(p) or flag_of(p) for p in exc.params}
                raise UsageError(exc.for_flags(named)) from exc
        except MasticError as exc:
            text = name_flags(str(exc), self, ctx.find_root().command)
            if text != str(exc):
                exc.args = (text,)
            raise


# ``mastic --help`` lists the commands by panel (each command's ``rich_help_panel``),
# in pipeline order: the panels in this order, and within a panel the commands named
# here first, in this order, then any other in the order they were registered.
PANELS = ("Pipeline", "Analysis", "Setup", "Robot and OpenSim", "Figures", "Development")
COMMAND_ORDER = (
    *("ingest", "ik", "fk", "run"),
    *("rom", "cycles", "helical", "precision", "harmonics"),
    *("markers", "calibrate", "train"),
    *("robot", "osim", "plot", "bench", "synth"),
)


def _panel(cmd) -> str:
    return getattr(cmd, "rich_help_panel", None) or "Commands"


class OneLineErrors(TyperGroup):
    """Turn usage errors and domain errors into one stderr line and an exit code.

    The help lists the commands by panel, in pipeline order (``PANELS``,
    ``COMMAND_ORDER``), in the plain layout and in Typer's rich one alike.
    """

    def list_commands(self, ctx) -> list[str]:
        """Command names by panel, then by pipeline order, then by registration."""
        names = list(super().list_commands(ctx))

        def key(name: str) -> tuple[int, int, int]:
            panel = _panel(self.commands[name])
            rank = PANELS.index(panel) if panel in PANELS else len(PANELS)
            step = COMMAND_ORDER.index(name) if name in COMMAND_ORDER else len(COMMAND_ORDER)
            return rank, step, names.index(name)

        return sorted(names, key=key)

    def format_commands(self, ctx, formatter) -> None:
        """Write one help section per panel (the plain layout; Typer's rich one has its own)."""
        shown = [(n, self.get_command(ctx, n)) for n in self.list_commands(ctx)]
        shown = [(n, c) for n, c in shown if c is not None and not c.hidden]
        if not shown:
            return
        width = max(len(n) for n, _ in shown)
        limit = formatter.width - 6 - width
        panels: dict[str, list[tuple[str, str]]] = {}
        for name, cmd in shown:  # names padded: the columns align across the sections
            row = (name.ljust(width), cmd.get_short_help_str(limit))
            panels.setdefault(_panel(cmd), []).append(row)
        for panel, rows in panels.items():
            with formatter.section(panel):
                formatter.write_dl(rows)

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
    context_settings={"help_option_names": ["-h", "--help"]},  # -h as well: every command
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def command(group: typer.Typer, name: str, **kwargs):
    """``group.command(name, **kwargs)`` with the flag-naming error handling of ``MasticCommand``.

    ``rich_help_panel=`` (one of ``PANELS``) places a command of ``mastic`` in its help.
    """
    return group.command(name, cls=MasticCommand, **kwargs)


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
