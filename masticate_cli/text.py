"""Text files as people save them: UTF-8 (with or without BOM), else Latin-1.

Configs, marker sets and exports from Windows tools often carry a legacy
code-page byte (a comment "# author: Müller" saved as Latin-1). Every byte
sequence is valid Latin-1, so such a file is read, not refused with a decoding
error; the caller learns which encoding was used. A NUL byte, which no text
file holds (UTF-16, a binary file saved under a .toml name), is refused.
"""

from __future__ import annotations

from pathlib import Path


def decode_text(raw: bytes) -> tuple[str, str]:
    """Decode bytes as UTF-8 (a BOM dropped), else as Latin-1.

    Parameters
    ----------
    raw : bytes
        The file's content.

    Returns
    -------
    text : str
    encoding : str
        ``"utf-8"`` or ``"latin-1"``.

    Raises
    ------
    UnicodeDecodeError
        Bytes holding a NUL: not text in any 8-bit encoding.
    """
    nul = raw.find(b"\x00")
    if nul >= 0:
        raise UnicodeDecodeError("latin-1", raw, nul, nul + 1, "a NUL byte: not a text file")
    try:
        return raw.decode("utf-8-sig"), "utf-8"
    except UnicodeDecodeError:
        return raw.decode("latin-1"), "latin-1"


def read_text(path: str | Path) -> tuple[str, str]:
    """Read a text file with ``decode_text``; OSError as ``Path.read_bytes`` raises it.

    Raises UnicodeDecodeError for a file that is not text (``decode_text``).

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    text : str
    encoding : str
        ``"utf-8"`` or ``"latin-1"``.
    """
    return decode_text(Path(path).read_bytes())
