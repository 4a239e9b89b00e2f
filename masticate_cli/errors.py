"""Domain exceptions; the CLI turns each into one line and an exit code."""

from __future__ import annotations

import re
from collections.abc import Mapping


class MasticError(Exception):
    """Base class: a failure that is the input's fault, not a bug."""

    exit_code = 1


class BadDataError(MasticError):
    """Unreadable file, missing column, NaN where a number is required (exit 1)."""


class GeometryError(BadDataError):
    """A geometry config that cannot describe a 6-6 platform (exit 1)."""


class ModelMismatchError(BadDataError):
    """A network model that does not belong to the geometry in use (exit 1)."""


class UsageError(MasticError, ValueError):
    """An option value out of range or a bad combination of options (exit 2).

    Parameters
    ----------
    message : str
        What was expected and what was found, naming the Python parameter(s).
    param : str or tuple of str, optional
        The parameter(s) the message names, in the order they first appear in it;
        the CLI writes each as its flag (``tol`` -> ``--tol``), see ``for_flags``.
    """

    exit_code = 2

    def __init__(self, message: str, *, param: str | tuple[str, ...] | None = None):
        super().__init__(message)
        self.param = param

    @property
    def params(self) -> tuple[str, ...]:
        """The parameters the message names (empty when it names none)."""
        return (self.param,) if isinstance(self.param, str) else tuple(self.param or ())

    def for_flags(self, flags: Mapping[str, str]) -> str:
        """Return the message with each named parameter's first mention written as its flag.

        Parameters
        ----------
        flags : mapping of str to str
            Python parameter name -> command-line flag (``{"max_iter": "--max-iter"}``).

        Returns
        -------
        str
            The message for the terminal; parameters without a flag stay as they are.
        """
        text = str(self)
        for name in self.params:
            if name in flags:
                # A whole word, not part of a path or a file name ("cycles/h.csv", "fit.csv").
                word = re.compile(rf"(?<![\w./\\-]){re.escape(name)}(?![\w/\\-]|\.\w)")
                text = word.sub(lambda _m, flag=flags[name]: flag, text, count=1)
        return text


def flag_of(name: str) -> str:
    """Spell a parameter the command-line way: ``allow_downsample`` -> ``--allow-downsample``.

    For a parameter the running command has no flag of its own for (one of a
    stage it calls, e.g. ``run`` calling ``robot``): the flag of the command
    that has it.

    Parameters
    ----------
    name : str
        The Python parameter name.

    Returns
    -------
    str
        ``--`` and the name with dashes for underscores.
    """
    return "--" + name.replace("_", "-")
