"""Progress bars for the long commands (``train``, ``bench``), drawn by rich.

A bar is drawn only when the stream (stderr by default) is a terminal, so
pipes, log files and tests see nothing of it; it is cleared when the work is
done, and the command's own output follows on a clean line.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import TextIO

Update = Callable[..., None]


@contextmanager
def progress_bar(
    description: str, total: float | None, *, stream: TextIO | None = None
) -> Iterator[Update]:
    """Show a progress bar on ``stream`` while the block runs; yield its update function.

    Parameters
    ----------
    description : label left of the bar
    total : units of work (None: a bar with no end, e.g. an optimiser without a count)
    stream : where to draw it; default sys.stderr. Not a terminal: nothing is drawn.

    Yields
    ------
    update(completed=None, *, advance=None, total=None, note=None, message=None) :
        set the units done, or add ``advance`` to them; ``total`` sets the end once
        it is known; ``note`` is a short text shown after the bar; ``message`` a
        line printed above it (printed plainly on ``stream`` when there is no bar).
    """
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    if not (callable(isatty) and isatty()):

        def plain(completed=None, *, advance=None, total=None, note=None, message=None) -> None:
            if message is not None:
                print(message, file=stream)

        yield plain
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = [
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[note]}"),
    ]
    console = Console(file=stream, force_terminal=True)
    with Progress(*columns, console=console, transient=True) as bar:
        task = bar.add_task(description, total=total, note="")

        def update(completed=None, *, advance=None, total=None, note=None, message=None) -> None:
            if message is not None:  # a line above the bar, which stays below it
                bar.console.print(message, markup=False, highlight=False, soft_wrap=True)
            fields = {}
            if total is not None:
                fields["total"] = total
            if completed is not None:
                fields["completed"] = completed
            if advance is not None:
                fields["advance"] = advance
            if note is not None:
                fields["note"] = str(note)
            bar.update(task, **fields)

        yield update


def notice(message: str) -> None:
    """Print one line of news on stderr (e.g. the first run's "compiling FK kernels").

    Written to ``sys.stderr`` as it is at the call, so a progress bar that redirects
    stderr shows it above the bar.
    """
    print(message, file=sys.stderr, flush=True)
