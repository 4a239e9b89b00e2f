"""The ``mastic`` command line: Typer commands over the stages.

``app`` (the root and its one-line error handler, ``cli/app.py``), the shared
option types (``cli/types.py``), the commands by help panel (``cli/pipeline.py``,
``cli/run.py``, ``cli/analysis.py``, ``cli/setup.py``, ``cli/robot.py``,
``cli/plot.py``, ``cli/dev.py``) and the terminal renderings of the reports
(``cli/render.py``).
Commands only parse, call one stage and format.
"""

# Importing the command modules registers their commands on ``app``, in help order.
from . import analysis, dev, pipeline, plot, robot, run, setup
from .app import MasticCommand, OneLineErrors, Signalled, app, main, signals_as_exceptions

__all__ = [
    "MasticCommand",
    "OneLineErrors",
    "Signalled",
    "analysis",
    "app",
    "dev",
    "main",
    "pipeline",
    "plot",
    "robot",
    "run",
    "setup",
    "signals_as_exceptions",
]
