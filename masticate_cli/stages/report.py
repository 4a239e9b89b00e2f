"""What a stage returns: the files it wrote, a summary and any warnings."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd


@dataclass
class Report:
    """What a stage did.

    Attributes
    ----------
    outputs : list of Path
        The files written, in order.
    summary : dict
        The numbers the CLI prints (units in the key names: ``time_s``, ``rate_hz``).
    warnings : list of str
        One line each; the CLI prints them as ``<command>: warning: ...``.
    table : DataFrame or None
        A table the CLI renders (the bench summary, the robot report, ...).
    """

    outputs: list[Path]
    summary: dict
    warnings: list[str] = field(default_factory=list)
    table: pd.DataFrame | None = None
