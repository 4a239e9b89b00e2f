"""The C3D binary format, read the way the C3D specification lays it out (c3d.org manual).

A C3D file is 512-byte blocks: a header block, a parameter section (a chain
of groups and parameters) and the data (per frame, the 3D points and then
the analog samples). The numbers are little-endian (Intel, processor 84),
VAX (DEC, 85: little-endian integers, VAX F floats) or big-endian (SGI/MIPS,
86); each point is four words, int16 times POINT:SCALE (integer storage,
scale > 0) or float32 (scale < 0), the fourth being negative for a point
not seen.

The parser is plain Python and numpy on the bytes in memory: any byte
sequence ends in a result or a ``BadDataError``, never a crash or a hang
(every loop moves forward through a finite buffer, and nothing is allocated
before the file is known to hold it). It knows nothing of marker tracks:
``masticate_cli.formats.c3d_track`` turns its result into one.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np

from ..errors import BadDataError

BLOCK_BYTES = 512
PROCESSORS = {84: "Intel", 85: "DEC", 86: "SGI/MIPS"}
PARAMETER_TYPES = {-1: "char", 1: "byte", 2: "int16", 4: "float"}
# Header words past 16 bits: the frame count saturates there (the parameters then hold it).
HEADER_FRAME_LIMIT = 65535


@dataclass
class Parameter:
    """One parameter of the parameter section, undecoded.

    Attributes
    ----------
    kind : int
        The type byte: -1 char, 1 byte, 2 int16, 4 float (anything else: unusable).
    dims : tuple of int
        The dimensions as stored (first dimension fastest).
    data : bytes
        The values' bytes.
    complete : bool
        False when the values run past the end of the file (``data`` is then empty).
    """

    kind: int
    dims: tuple[int, ...]
    data: bytes
    complete: bool = True

    def check(self, what: str, kinds: tuple[int, ...]) -> None:
        """Refuse a parameter stored with another type than ``kinds``, or cut short."""
        if self.kind not in kinds:
            found = PARAMETER_TYPES.get(self.kind, f"type {self.kind}")
            wanted = " or ".join(PARAMETER_TYPES[k] for k in kinds)
            raise BadDataError(f"{what} is stored as {found}, not as {wanted}")
        if not self.complete:
            raise BadDataError(f"{what} runs past the end of the file")


@dataclass
class Header:
    """The header block's words that locate and describe the data (1-based C3D words)."""

    parameter_block: int
    processor: int
    points: int  # word 2
    analog_per_frame: int  # word 3: analog samples per 3D frame, all channels together
    first_frame: int  # word 4
    last_frame: int  # word 5
    scale: float  # words 7-8
    data_start: int  # word 9
    rate_hz: float  # words 11-12


@dataclass
class C3DContents:
    """What the header and the parameter section say, and the bytes of the file."""

    header: Header
    parameters: dict[tuple[str, str], Parameter]
    buffer: bytes
    notes: list[str] = field(default_factory=list)  # what the parser passed over

    @property
    def order(self) -> str:
        """The byte order of the file's integers: ``>`` for SGI/MIPS, else ``<``."""
        return ">" if self.header.processor == 86 else "<"

    def has(self, group: str, name: str) -> bool:
        """Tell whether the parameter ``group:name`` is present."""
        return (group, name) in self.parameters

    def numbers(self, group: str, name: str, *, unsigned: bool = False) -> np.ndarray | None:
        """Return a numeric parameter's values as floats, or None when it is absent.

        Parameters
        ----------
        group, name : str
            Upper case, as stored.
        unsigned : bool
            Read int16 values as unsigned: the counts (POINT:USED, POINT:FRAMES,
            POINT:DATA_START) go to 65535, as the specification allows.

        Raises
        ------
        BadDataError
            The parameter is stored as characters or with an unknown type.
        """
        p = self.parameters.get((group, name))
        if p is None:
            return None
        p.check(f"{group}:{name}", (1, 2, 4))
        if p.kind == 4:
            return decode_floats(p.data, self.header.processor).astype(float)
        dtype = {1: "u1" if unsigned else "i1", 2: self.order + ("u2" if unsigned else "i2")}
        return np.frombuffer(p.data, dtype=dtype[p.kind]).astype(float)

    def strings(self, group: str, name: str) -> list[bytes] | None:
        """Return a character parameter's strings (bytes, trailing blanks kept), or None."""
        p = self.parameters.get((group, name))
        if p is None:
            return None
        p.check(f"{group}:{name}", (-1,))
        if len(p.dims) < 2:  # one string (a scalar is one character)
            return [p.data]
        width = p.dims[0]
        return [p.data[k : k + width] for k in range(0, len(p.data), width)] if width else []


def decode_floats(raw: bytes, processor: int) -> np.ndarray:
    """Decode float32 words in the file's processor format.

    Parameters
    ----------
    raw : bytes, a multiple of 4
    processor : 84 Intel (IEEE, little-endian), 85 DEC (VAX F), 86 MIPS (IEEE, big-endian)

    Returns
    -------
    (N,) float32
    """
    if processor == 86:
        return np.frombuffer(raw, dtype=">f4").astype(np.float32)
    if processor != 85:
        return np.frombuffer(raw, dtype="<f4").astype(np.float32)
    # VAX F: the 16-bit halves swapped against IEEE, exponent bias 129 (IEEE / 4);
    # exponent 0 is zero.
    words = np.frombuffer(raw, dtype="<u2").reshape(-1, 2)[:, ::-1]
    ieee = np.ascontiguousarray(words).view("<f4").ravel()
    zero = (words[:, 1] & 0x7F80) == 0
    with np.errstate(over="ignore", invalid="ignore"):
        out = (ieee / np.float32(4.0)).astype(np.float32)
    out[zero] = 0.0
    return out


def parse(buffer: bytes, source: str) -> C3DContents:
    """Read the header block and the parameter section of a C3D file's bytes.

    Parameters
    ----------
    buffer : the whole file
    source : the file, for messages

    Returns
    -------
    C3DContents
        Parameters keyed by (GROUP, NAME) in upper case; parameters whose group
        is not in the file are skipped (as ezc3d does), a name given twice keeps
        its first entry.

    Raises
    ------
    BadDataError
        Not a C3D (no header block, unknown processor), or a parameter section
        that is cut short.
    """
    size = len(buffer)
    if size == 0:
        raise BadDataError(f"{source}: not a C3D file (the file is empty)")
    if size < BLOCK_BYTES or buffer[1] != 0x50 or buffer[0] == 0:
        raise BadDataError(f"{source}: not a C3D file (no C3D header block)")
    start = (buffer[0] - 1) * BLOCK_BYTES
    if start + 4 > size:
        raise BadDataError(
            f"{source}: truncated C3D: {size} bytes, the parameter section starts at byte {start}"
        )
    processor = buffer[start + 3]
    if processor not in PROCESSORS:
        raise BadDataError(f"{source}: not a C3D file (processor type {processor})")
    header = _header(buffer, buffer[0], processor)
    parameters, notes = _parameter_chain(buffer, start, "<>"[processor == 86])
    return C3DContents(header, parameters, buffer, notes)


def _header(buffer: bytes, parameter_block: int, processor: int) -> Header:
    order = ">" if processor == 86 else "<"
    points, analog, first, last = struct.unpack_from(order + "4H", buffer, 2)
    (data_start,) = struct.unpack_from(order + "H", buffer, 16)
    scale, rate = decode_floats(buffer[12:16] + buffer[20:24], processor)
    return Header(
        parameter_block,
        processor,
        points,
        analog,
        first,
        last,
        float(scale),
        data_start,
        float(rate),
    )


def _decode_name(raw: bytes) -> str:
    """Decode a group or parameter name, upper case (C3D names are case-blind); spaces allowed."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        text = raw.decode("latin-1")
    return text.strip().upper()


def _parameter_chain(buffer: bytes, start: int, order: str) -> tuple[dict, list[str]]:
    """Walk the chain of groups and parameters from ``start`` (the section's first byte).

    Each entry: name length (negative: locked; 0 ends the chain), group id
    (negative: a group; positive: a parameter of that group), the name, a
    16-bit offset from that word to the next entry (0: the last); a parameter
    then has its type, dimensions and values. Only those are read: the
    descriptions and the offsets' exact sizes vary between writers. The chain
    only moves forward, so any byte sequence ends it.
    """
    size = len(buffer)
    groups: dict[int, str] = {}
    members: list[tuple[int, str, Parameter]] = []
    notes: list[str] = []
    p = start + 4
    while p + 2 <= size:
        nchar, gid = struct.unpack_from("bb", buffer, p)
        if nchar == 0 or gid == 0:
            break
        name_end = p + 2 + abs(nchar)
        if name_end + 2 > size:
            notes.append(f"the parameter section is cut at byte {p}")
            break
        name = _decode_name(buffer[p + 2 : name_end])
        (offset,) = struct.unpack_from(order + "H", buffer, name_end)
        if gid < 0:
            groups.setdefault(-gid, name)
        else:
            members.append((gid, name, _parameter(buffer, name_end + 2)))
        if offset == 0:
            break
        p = name_end + offset
    parameters: dict[tuple[str, str], Parameter] = {}
    for gid, name, parameter in members:
        if gid not in groups:
            notes.append(f"parameter {name} has no group (skipped)")
            continue
        parameters.setdefault((groups[gid], name), parameter)
    return parameters, notes


def _parameter(buffer: bytes, at: int) -> Parameter:
    """Type, dimensions and values of the parameter whose type byte is at ``at``."""
    if at + 2 > len(buffer):
        return Parameter(0, (), b"", complete=False)
    kind, ndim = struct.unpack_from("bB", buffer, at)
    dims = tuple(buffer[at + 2 : at + 2 + ndim])
    count = math.prod(dims)
    data_at = at + 2 + ndim
    if kind not in PARAMETER_TYPES:
        return Parameter(kind, dims, b"")
    if data_at + abs(kind) * count > len(buffer):
        return Parameter(kind, dims, b"", complete=False)
    return Parameter(kind, dims, bytes(buffer[data_at : data_at + abs(kind) * count]))


@dataclass
class PointLayout:
    """Where the 3D points are and how they are stored, once header and parameters agree.

    Attributes
    ----------
    points : int
        Points per frame (POINT:USED).
    frames : int
        Frames to read.
    frames_source : str
        What gave ``frames``: ``"POINT:FRAMES"``, ``"header"``, ``"POINT:LONG_FRAMES"``,
        ``"TRIAL:ACTUAL_END_FIELD"`` or ``"stored data"`` (over 65535 frames).
    header_frames : int
        The count the header's 16-bit first/last frame words give.
    integer : bool
        Integer storage (POINT:SCALE > 0) or float (< 0).
    scale : float
        POINT:SCALE, the file's units per integer step.
    data_offset : int
        Byte of the first frame.
    frame_words : int
        Words per frame: 4 per point, then the analog samples.
    """

    points: int
    frames: int
    frames_source: str
    header_frames: int
    integer: bool
    scale: float
    data_offset: int
    frame_words: int


def _first(values: np.ndarray | None) -> float | None:
    return None if values is None or not values.size else float(values[0])


def count(c: C3DContents, group: str, name: str) -> int | None:
    """Return a count parameter's first value (POINT:USED, ANALOG:USED, ...), or None.

    Stored as int16 it is read unsigned; stored as a float it must be a whole
    number. A count of another kind shifts every frame, so it is refused.
    """
    value = _first(c.numbers(group, name, unsigned=True))
    if value is None:
        return None
    if not math.isfinite(value) or value < 0 or value != int(value) or value > 2**31:
        raise BadDataError(f"{group}:{name} is {value:g}, not a count")
    return int(value)


def point_layout(c: C3DContents, source: str) -> PointLayout:
    """Check the header against the parameters and the file size; where the points are.

    The parameters win where the specification says so (POINT:FRAMES over the
    header's 16-bit frame words); where header and parameters contradict each
    other on the layout (the number of points, the data start, float or
    integer storage), no reading of the file can be trusted and it is refused,
    naming both values.

    Raises
    ------
    BadDataError
        A contradiction, or fewer bytes than the frames need.
    """
    h = c.header
    used = count(c, "POINT", "USED")
    if used is not None and used != h.points:
        raise BadDataError(
            f"{source}: inconsistent C3D: POINT:USED is {int(used)}, "
            f"the header says {h.points} points"
        )
    data_start = count(c, "POINT", "DATA_START")
    if data_start and data_start != h.data_start:  # 0: not given (some writers)
        raise BadDataError(
            f"{source}: inconsistent C3D: the header's data start is block {h.data_start}, "
            f"POINT:DATA_START says {int(data_start)}"
        )
    if h.data_start <= h.parameter_block:
        raise BadDataError(
            f"{source}: inconsistent C3D: the data start (block {h.data_start}) is not after "
            f"the parameter section (block {h.parameter_block})"
        )
    integer, scale = _storage(c, source)
    frame_words = 4 * h.points + analog_words(c)
    offset = (h.data_start - 1) * BLOCK_BYTES
    frame_bytes = frame_words * (2 if integer else 4)
    stored = max(len(c.buffer) - offset, 0) // frame_bytes if frame_bytes else None
    frames, frames_source, header_frames = _frame_count(c, stored, offset, frame_bytes, source)
    return PointLayout(
        h.points, frames, frames_source, header_frames, integer, scale, offset, frame_words
    )


def _storage(c: C3DContents, source: str) -> tuple[bool, float]:
    """Integer or float storage and the scale; the header's and POINT:SCALE's signs must agree."""
    header = c.header.scale
    scale = _first(c.numbers("POINT", "SCALE"))
    if scale is None:
        scale = header
    elif (scale < 0) != (header < 0) or (
        scale > 0 and not math.isclose(scale, header, rel_tol=1e-6)  # float data is unscaled
    ):
        raise BadDataError(
            f"{source}: inconsistent C3D: the header's point scale is {header:g}, "
            f"POINT:SCALE is {scale:g} (the sign says float or integer storage)"
        )
    if not math.isfinite(scale) or scale == 0:
        raise BadDataError(f"{source}: POINT:SCALE is {scale:g}, not a usable scale")
    return scale > 0, scale


def analog_words(c: C3DContents) -> int:
    """Analog samples per 3D frame, all channels: ANALOG:USED x (ANALOG:RATE / POINT:RATE).

    The header's word 3 should hold the same product, but some writers put the
    number of channels there; ezc3d and the ``c3d`` package both go by the
    parameters, and so does this reader when they are there.
    """
    used = count(c, "ANALOG", "USED")
    try:
        analog_rate = _first(c.numbers("ANALOG", "RATE"))
        point_rate = _first(c.numbers("POINT", "RATE"))
    except BadDataError:
        return c.header.analog_per_frame
    if used is None or analog_rate is None or point_rate is None:
        return c.header.analog_per_frame
    with np.errstate(all="ignore"):
        ratio = np.float64(analog_rate) / np.float64(point_rate)
    if not np.isfinite(ratio) or ratio > 1e6 or (used > 0 and ratio < 1):
        return c.header.analog_per_frame  # channels without a rate: the header says
    return int(used) * int(ratio)


def _frame_count(
    c: C3DContents, stored: int | None, offset: int, frame_bytes: int, source: str
) -> tuple[int, str, int]:
    """Frames to read, what gave the count, and the header's own count.

    POINT:FRAMES (or POINT:LONG_FRAMES) wins over the header's words. At
    65535 both saturate: then TRIAL:ACTUAL_END_FIELD (two 16-bit words, as
    Vicon writes them) gives the count if present, else every frame stored,
    less the zero padding of the last block. A file that ends exactly after
    a whole frame, before the count (Optotrak writes such files), is read
    to its last frame, as ezc3d reads it, and the source says so; a file cut
    inside a frame or a block is truncated.
    """
    h = c.header
    header_frames = max(h.last_frame - max(h.first_frame, 1) + 1, 0)
    long = _first(c.numbers("POINT", "LONG_FRAMES"))
    frames = count(c, "POINT", "FRAMES")
    if long is not None and long > 0:
        declared, what = long, "POINT:LONG_FRAMES"
    elif frames is not None and frames > 0:
        declared, what = frames, "POINT:FRAMES"
    else:
        declared, what = float(header_frames), "header"
    if not math.isfinite(declared) or declared != int(declared):
        raise BadDataError(f"{source}: {what} is {declared:g}, not a frame count")
    declared = int(declared)
    if stored is None:  # no points and no analogs: nothing is stored per frame
        return declared, what, header_frames
    if declared >= HEADER_FRAME_LIMIT and what != "POINT:LONG_FRAMES" and stored > declared:
        declared, what = _long_count(c, stored, offset, frame_bytes)
    if 0 < stored < declared and len(c.buffer) == offset + stored * frame_bytes:
        return stored, f"stored data ({what} promises {declared})", header_frames
    if declared > stored:
        need = offset + declared * frame_bytes
        raise BadDataError(
            f"{source}: truncated C3D: {len(c.buffer)} bytes, {what} promises {declared} "
            f"frames ({need} bytes); {stored} stored"
        )
    return declared, what, header_frames


def _long_count(c: C3DContents, stored: int, offset: int, frame_bytes: int) -> tuple[int, str]:
    """Count the frames past the 16-bit words: TRIAL's 32-bit fields, else the stored data."""
    start = c.numbers("TRIAL", "ACTUAL_START_FIELD", unsigned=True)
    end = c.numbers("TRIAL", "ACTUAL_END_FIELD", unsigned=True)
    if start is not None and end is not None and start.size >= 2 and end.size >= 2:
        n = int(end[0] + end[1] * 65536) - int(start[0] + start[1] * 65536) + 1
        if 0 < n <= stored:
            return n, "TRIAL:ACTUAL_END_FIELD"
    # The last block is padded with zeros: a trailing frame of zero bytes inside it is padding.
    block_start = (len(c.buffer) - 1) // BLOCK_BYTES * BLOCK_BYTES
    n = stored
    while n > 0 and offset + (n - 1) * frame_bytes >= block_start:
        frame = c.buffer[offset + (n - 1) * frame_bytes : offset + n * frame_bytes]
        if frame.count(0) != len(frame):
            break
        n -= 1
    return n, "stored data"


def point_words(c: C3DContents, layout: PointLayout) -> np.ndarray:
    """Return the points as stored: (T, M, 4) float, the fourth word a point's residual word.

    Integer storage is returned as the int16 counts (not yet scaled); float
    storage as float32 values, VAX floats converted.
    """
    count = layout.frames * layout.frame_words
    if layout.integer:
        dtype = ">i2" if c.header.processor == 86 else "<i2"
        words = np.frombuffer(c.buffer, dtype=dtype, count=count, offset=layout.data_offset)
    else:
        raw = c.buffer[layout.data_offset : layout.data_offset + 4 * count]
        words = decode_floats(raw, c.header.processor)
    frames = words.reshape(layout.frames, layout.frame_words)
    return frames[:, : 4 * layout.points].reshape(layout.frames, layout.points, 4).astype(float)
