"""Output paths and atomic writes: everything checked before a byte is written.

Every output of every command goes through here: ``check_outputs`` refuses a bad
path (exit 2) or a missing folder (exit 1) before any input is read, and
``atomic_write`` writes to a temporary name beside the target and renames it, so
no half-written or overwritten file is ever left. A low module: it imports only
the domain errors, so the table and OpenSim writers both build on it.
"""

from __future__ import annotations

import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .errors import BadDataError, UsageError

TABLE_FORMATS = (".parquet", ".csv")
# What each kind of output accepts: OpenSim's own formats beside ours (opensim_files).
POSE_FORMATS = (*TABLE_FORMATS, ".mot")
LENGTHS_FORMATS = (*TABLE_FORMATS, ".sto")
MARKER_FORMATS = (".trc", ".csv")


def output_format(path: str | Path, accepted=TABLE_FORMATS, *, option: str = "-o") -> str:
    """Return the format of an output from its extension.

    Parameters
    ----------
    path : str or Path
        The output.
    accepted : tuple of str
        The extensions accepted, lower case with the dot (``TABLE_FORMATS``, ...).
    option : str
        The option that named the path, for the message.

    Returns
    -------
    str
        The extension, lower case (``".parquet"``).

    Raises
    ------
    UsageError
        Any other extension (exit 2).
    """
    suffix = Path(path).suffix.lower()
    if suffix not in accepted:
        raise UsageError(
            f"{option} {path}: unknown output extension {suffix or '(none)'!r}; "
            f"use {', '.join(accepted)}"
        )
    return suffix


def check_writable(path: str | Path, *, option: str = "-o") -> None:
    """Refuse an output that could not be replaced safely, before anything is written.

    An existing target must be a regular file: renaming over a device, fifo or
    socket (``-o /dev/null`` as root) would destroy it. The folder must exist.

    Parameters
    ----------
    path : str or Path
        The output file.
    option : str
        The option that named it, for the message.

    Raises
    ------
    UsageError
        A device, fifo, socket or read-only file in the way, or an unusable path (exit 2).
    BadDataError
        A folder given as the output, or a folder that does not exist (exit 1).
    """
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot use as output ({exc.strerror})") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise BadDataError(f"{option} {path}: is a folder; give a file name for the output")
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise UsageError(
            f"{option} {path}: exists and is not a regular file (device, fifo or socket); "
            "refusing to write over it"
        )
    if st is not None and not st.st_mode & 0o222:  # the rename would bypass it, even as root
        raise UsageError(f"{option} {path}: exists and is read-only; refusing to replace it")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise BadDataError(f"{option} {path}: folder {parent} does not exist")


def check_output_folder(path: str | Path, *, option: str = "-o") -> None:
    """Refuse an output folder that exists as something else (exit 2); a folder is fine."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"{option} {path}: exists and is not a folder")


def check_outputs(outputs: dict, *, inputs=(), formats: dict | None = None) -> None:
    """Validate every output path of a command before any input is read.

    Paths are compared resolved, so symlinks and ``./`` spellings count.

    Parameters
    ----------
    outputs : dict
        Option -> path (None: not requested), e.g. ``{"-o": p, "--summary": s}``.
    inputs : iterable of paths
        The files the command reads; an output may not be one of them.
    formats : dict, optional
        Option -> accepted extensions, for the outputs whose format follows the extension.

    Raises
    ------
    UsageError
        An output that is an input or another output, a bad extension, or a
        target ``check_writable`` refuses (exit 2).
    BadDataError
        A missing output folder, or a folder given as an output (exit 1).
    """
    ins = {Path(p).resolve(): str(p) for p in inputs if p is not None}
    seen: dict[Path, str] = {}
    for option, path in outputs.items():
        if path is None:
            continue
        check_writable(path, option=option)
        if formats and option in formats:
            output_format(path, formats[option], option=option)
        resolved = Path(path).resolve()
        if resolved in ins:
            raise UsageError(
                f"{option} {path} is the input {ins[resolved]}; refusing to overwrite an input"
            )
        if resolved in seen:
            raise UsageError(f"{option} {path} is the same file as {seen[resolved]}")
        seen[resolved] = f"{option} {path}"


@contextmanager
def atomic_write(path: str | Path, *, option: str = "-o"):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any failure (and on SIGINT/SIGTERM, which the CLI turns into exceptions)
    the temporary file is removed, so no half-written output is ever left.

    Parameters
    ----------
    path : str or Path
        The target; checked with ``check_writable`` before and again just before
        the rename.
    option : str
        The option that named it, for messages.

    Yields
    ------
    Path
        The temporary file (same folder, so the rename is atomic) to write.
    """
    path = Path(path)
    check_writable(path, option=option)
    fd, name = tempfile.mkstemp(prefix=_temp_prefix(path), suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        # mkstemp makes the file private; give it the permissions a plain open() would.
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        check_writable(path, option=option)  # again: the target may have changed meanwhile
        os.replace(tmp, path)
    except OSError as exc:
        # A full disk names no file, a refused rename names the temporary one: the
        # user knows the target, so the message names it.
        if exc.filename is None or Path(exc.filename) == tmp:
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
    finally:
        if tmp.exists():
            tmp.unlink()


# The temporary name (prefix, mkstemp's 8 random characters, ".tmp") must stay within
# the 255-byte limit of a file name even when the target's own name is near it.
TEMP_NAME_BYTES = 64


def _temp_prefix(path: Path) -> str:
    head = path.name.encode("utf-8")[:TEMP_NAME_BYTES].decode("utf-8", errors="ignore")
    return f".{head}."


def write_text(text: str, path: str | Path) -> Path:
    """Write ``text`` to ``path`` atomically (``atomic_write``); returns the path."""
    with atomic_write(path) as tmp:
        tmp.write_text(text)
    return Path(path)
