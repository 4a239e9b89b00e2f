"""The ``mastic`` command line: Typer commands over the stages.

``app`` (the root and its one-line error handler, ``cli/app.py``), the shared
option types (``cli/types.py``), the commands (``cli/commands.py``, ``cli/run.py``,
``cli/plot.py``, ``cli/analysis.py``) and the terminal renderings of the reports
(``cli/render.py``).
Commands only parse, call one stage and format.
"""

# Importing the command modules registers their commands on ``app``, in help order.
from . import analysis, commands, plot, run
from .app import MasticCommand, OneLineErrors, Signalled, app, main, signals_as_exceptions

__all__ = [
    "MasticCommand",
    "OneLineErrors",
    "Signalled",
    "analysis",
    "app",
    "commands",
    "main",
    "plot",
    "run",
    "signals_as_exceptions",
]
