"""Damaged C3D files: each mutant is read with a reference's numbers, or refused in one line.

The mutation families of a hostile pass, sampled (fixed seed) to stay well
under a minute: truncation at any offset, single-byte changes of the header
and the parameter section, and the type and dimension bytes of every
parameter. A mutant that no reference reads passes when mastic finds the
undamaged file's numbers (its labels may be lost, then POINT1, POINT2, ...).
The reference is ezc3d (else the ``c3d`` package), run in a child
process, since these files crash or hang it; mastic runs in this process,
where a crash would end the test run.
"""

import json
import selectors
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from masticate_cli.errors import BadDataError
from masticate_cli.formats.c3d_track import read_c3d

from .c3d_files import parameter_entries, write_c3d

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_S = 10.0
SAMPLES = {"truncation": 25, "header byte": 30, "parameter byte": 50, "type or dimensions": 40}


class Child:
    """A reference child process reading a path per line; restarted after a crash or a hang."""

    def __init__(self, *flags):
        self.flags = flags
        self.proc = None
        self.restarts = 0

    def read(self, path: Path) -> dict | None:
        """The reading, or None when the child crashed or hung on this file."""
        if self.proc is None:
            cmd = [sys.executable, "-m", "tests.core.c3d_reference", *self.flags]
            self.proc = subprocess.Popen(
                cmd, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
            )
        self.proc.stdin.write(f"{path}\n")
        self.proc.stdin.flush()
        with selectors.DefaultSelector() as sel:
            sel.register(self.proc.stdout, selectors.EVENT_READ)
            ready = sel.select(TIMEOUT_S)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            self.close()
            self.restarts += 1
            return None
        info = json.loads(line)
        if "error" not in info:
            info["xyz"] = np.load(f"{path}.ref.npy", allow_pickle=False)
        return info

    def close(self):
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None


class Reference:
    """ezc3d, else the c3d package; the c3d package alone where ezc3d crashed or hung."""

    def __init__(self):
        self.both, self.c3d_only = Child(), Child("--c3d")

    def read(self, path: Path) -> dict:
        info = self.both.read(path)
        if info is None:
            info = self.c3d_only.read(path) or {"error": "every reference crashed"}
            info["ezc3d_crashed"] = True
        return info

    def close(self):
        self.both.close()
        self.c3d_only.close()


@pytest.fixture(scope="module")
def reference():
    ref = Reference()
    yield ref
    ref.close()


@pytest.fixture(scope="module")
def original(tmp_path_factory):
    rng = np.random.default_rng(3)
    xyz = rng.uniform(-900.0, 900.0, size=(5, 3, 3))
    xyz[2, 1] = np.nan  # one point not seen
    path = tmp_path_factory.mktemp("c3d") / "small.c3d"
    return write_c3d(path, ["FH1", "FH2", "CH1"], xyz, 100.0, analog_channels=1, analog_per_frame=2)


def mutants(buf: bytes):
    """(family, bytes) pairs, sampled with a fixed seed."""
    rng = np.random.default_rng(0)
    base = (buf[0] - 1) * 512
    params = parameter_entries(buf)
    section_end = base + 512 * buf[base + 2]
    cuts = rng.choice(len(buf), SAMPLES["truncation"], replace=False)
    for n in sorted({0, 1, len(buf) - 1, *cuts.tolist()}):
        yield "truncation", buf[:n]
    for family, lo, hi in (("header byte", 0, 512), ("parameter byte", base, section_end)):
        for at in rng.choice(np.arange(lo, hi), SAMPLES[family], replace=False):
            value = int(rng.integers(0, 256))
            if value != buf[at]:
                yield family, buf[:at] + bytes([value]) + buf[at + 1 :]
    edits = [
        (e["type_at"] + k, v)
        for e in params.values()
        for k, values in ((0, (0xFF, 1, 2, 4, 0, 7)), (1, (0, 1, 2, 3)))
        for v in values
        if buf[e["type_at"] + k] != v
    ]
    for k in rng.choice(len(edits), SAMPLES["type or dimensions"], replace=False):
        at, value = edits[k]
        yield "type or dimensions", buf[:at] + bytes([value]) + buf[at + 1 :]


def to_mm(xyz: np.ndarray, units: str) -> np.ndarray:
    text = units.strip().lower()
    return xyz * (1000.0 if text == "m" or (len(text) >= 4 and "meters".startswith(text)) else 1.0)


def same_numbers(track, ref: dict, *, generic_labels: bool = False) -> str | None:
    """None when mastic's reading is the reference's; else what differs.

    With ``generic_labels``, labels lost to the damage (POINT1, POINT2, ...) pass.
    """
    ours, theirs = track.xyz * 1000, to_mm(ref["xyz"], ref.get("units", ""))
    if ours.shape != theirs.shape:
        return f"shape {ours.shape} vs {theirs.shape}"
    if not np.array_equal(np.isnan(ours), np.isnan(theirs)):
        return "different points seen"
    if not np.allclose(ours, theirs, rtol=1e-6, atol=1e-6, equal_nan=True):
        return f"coordinates differ by {np.nanmax(np.abs(ours - theirs)):.3g} mm"
    labels = [b or f"POINT{k + 1}" for k, b in enumerate(ref["labels"])]
    generic = [f"POINT{k + 1}" for k in range(len(track.names))]
    if generic_labels and track.names == generic:
        return None
    if all(s.isascii() for s in labels + track.names) and labels != track.names:
        return f"labels {track.names} vs {labels}"
    return None


def test_every_mutant_is_read_as_a_reference_reads_it_or_refused_in_one_line(
    original, reference, tmp_path
):
    buf = original.read_bytes()
    as_original = reference.read(original)
    assert same_numbers(read_c3d(original), as_original) is None
    crashes = 0
    counts: dict[str, int] = {}
    failures = []
    start = time.perf_counter()
    for k, (family, data) in enumerate(mutants(buf)):
        path = tmp_path / f"m{k}.c3d"
        path.write_bytes(data)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a numpy warning on the terminal is a failure
            try:
                track, refused = read_c3d(path), None
            except BadDataError as exc:
                track, refused = None, str(exc)
        if time.perf_counter() - t0 > 2.0:
            failures.append((family, k, "mastic took over 2 s"))
        if refused is not None:
            ok = "\n" not in refused and refused.startswith(str(path)) and "\\udc" not in refused
            counts["refused"] = counts.get("refused", 0) + 1
            if not ok:
                failures.append((family, k, f"refusal not one line naming the file: {refused}"))
            continue
        ref = reference.read(path)
        crashes += bool(ref.get("ezc3d_crashed"))
        why = "no reference reads it" if "error" in ref else same_numbers(track, ref)
        if why and same_numbers(track, as_original, generic_labels="error" in ref) is None:
            why = None  # the mutation did not touch what is read: the undamaged file's numbers
            verdict = "read, the original's numbers"
        else:
            verdict = "read, a reference's numbers"
        counts[verdict] = counts.get(verdict, 0) + 1
        if why:
            failures.append((family, k, why))
    elapsed = time.perf_counter() - start
    print(f"C3D mutants: {counts}; ezc3d crashed or hung on {crashes}; {elapsed:.1f} s")
    for f in failures:
        print(f)
    assert not failures, failures[:10]
    assert counts.get("read, a reference's numbers", 0) > 20 and counts.get("refused", 0) > 20
