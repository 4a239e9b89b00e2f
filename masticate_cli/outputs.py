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
from contextlib import ExitStack, contextmanager
from pathlib import Path

from .errors import BadDataError, UsageError

TABLE_FORMATS = (".parquet", ".csv")
# What each kind of output accepts: OpenSim's own formats beside ours (formats/opensim.py).
POSE_FORMATS = (*TABLE_FORMATS, ".mot")
LENGTHS_FORMATS = (*TABLE_FORMATS, ".sto")
MARKER_FORMATS = (".trc", ".csv")
# A CSV's CSVW sidecar (formats.csvw): CSVW's own convention, <name>.csv-metadata.json.
SIDECAR_SUFFIX = "-metadata.json"
# The longest file name most file systems take (bytes).
NAME_MAX = 255


def sidecar_path(path: str | Path) -> Path:
    """Return the CSVW metadata file of a CSV: ``lengths.csv`` -> ``lengths.csv-metadata.json``."""
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def check_sidecar(path: str | Path, *, option: str = "-o") -> None:
    """Refuse a CSV output whose sidecar could not be written beside it (exit 2).

    Parameters
    ----------
    path : str or Path
        A ``.csv`` output.
    option : str
        The option that named it, for the message.
    """
    side = sidecar_path(path)
    if len(os.fsencode(side.name)) > NAME_MAX:
        raise UsageError(
            f"{option} {path}: the name is too long for its sidecar {side.name[:40]}... "
            f"(more than {NAME_MAX} bytes); use a shorter name"
        )
    check_writable(side, option=option)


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
        if Path(path).suffix.lower() == ".csv":
            check_sidecar(path, option=option)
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
        raise _naming_target(exc, {tmp: path}) from None
    finally:
        if tmp.exists():
            tmp.unlink()


@contextmanager
def atomic_write_pair(paths, *, option: str = "-o"):
    """Yield temporary paths beside each of ``paths``; rename them all on success.

    For files that belong together (a CSV and its CSVW sidecar): each is written
    whole to its temporary name first, so a failure while writing leaves none of
    them; the renames then run in order, and if a later one fails the earlier
    targets are removed again, so one is never left without the other.

    Parameters
    ----------
    paths : sequence of str or Path
        The targets, each checked with ``check_writable``.
    option : str
        The option that named the first, for messages.

    Yields
    ------
    list of Path
        The temporary files, in the order of ``paths``.
    """
    targets = [Path(p) for p in paths]
    done: list[Path] = []
    with ExitStack() as stack:
        tmps = [stack.enter_context(_temporary(p, option=option)) for p in targets]
        try:
            yield tmps
            for tmp, target in zip(tmps, targets, strict=True):
                check_writable(target, option=option)
                os.replace(tmp, target)
                done.append(target)
        except BaseException as exc:
            for target in done:
                target.unlink(missing_ok=True)
            if isinstance(exc, OSError):
                raise _naming_target(exc, dict(zip(tmps, targets, strict=True))) from None
            raise


def _naming_target(exc: OSError, targets: dict[Path, Path]) -> OSError:
    """Return the error naming the target a user knows, not a temporary file or nothing.

    A full disk names no file and a refused rename names the temporary one.
    """
    if exc.filename is not None and Path(exc.filename) not in targets:
        return exc
    target = targets.get(Path(exc.filename)) if exc.filename else next(iter(targets.values()))
    return OSError(exc.errno, exc.strerror or str(exc), str(target))


@contextmanager
def _temporary(path: Path, *, option: str):
    """Yield a temporary file beside ``path`` with a plain open()'s permissions; remove it after."""
    check_writable(path, option=option)
    fd, name = tempfile.mkstemp(prefix=_temp_prefix(path), suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)
        yield tmp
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
