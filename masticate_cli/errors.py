"""Domain exceptions; the CLI turns each into one line and an exit code."""


class MasticError(Exception):
    """Base class: a failure that is the input's fault, not a bug."""

    exit_code = 1


class BadDataError(MasticError):
    """Unreadable file, missing column, NaN where a number is required (exit 1)."""


class GeometryError(BadDataError):
    """A geometry config that cannot describe a 6-6 platform (exit 1)."""


class ModelMismatchError(BadDataError):
    """A network model that does not belong to the geometry in use (exit 1)."""


class UsageError(MasticError):
    """An option value out of range or a bad combination of options (exit 2)."""

    exit_code = 2
