"""Marker recordings made for the reader tests: an analytic jaw motion, and TRC files
written the way OpenSim's samples, Vicon and Qualisys exports write them.

The motion is closed-form (no random numbers), so the fixtures in tests/data/
are reproducible byte for byte: ``python -m tests.recordings`` rewrites them and
``test_ingest_readers`` checks that the committed files are what this module writes.
Nothing here is copied from a real export; each variant imitates the features
the issue reports from real files (see tests/data/README.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

DATA = Path(__file__).resolve().parents[1] / "data"

SKULL = {"FH1": (10.0, 55.0, 95.0), "FH2": (25.0, 0.0, 105.0), "FH3": (10.0, -55.0, 95.0)}
MANDIBLE = {
    "CH1": (12.0, 0.0, -30.0),
    "CH2": (-30.0, 42.0, -22.0),
    "CH3": (-30.0, -42.0, -22.0),
    "CH4": (4.0, 0.0, -48.0),
}
IP_LAB_MM = np.array([150.0, 40.0, 1250.0])
CONDYLE_MM = np.array([-90.0, 0.0, 20.0])  # opening axis through here, along y
REST_S = 0.4


@dataclass
class Recording:
    """names (M,), xyz_mm (T, M, 3) with NaN where unseen, time_s (T,), rate_hz."""

    names: list[str]
    xyz_mm: np.ndarray
    time_s: np.ndarray
    rate_hz: float

    def markerset(self, prefix: str = "") -> dict:
        """The marker set, rest window placed off the frame times (no boundary ties)."""
        t0 = float(self.time_s[0])
        return {
            "skull": [prefix + n for n in SKULL],
            "mandible": [prefix + n for n in MANDIBLE],
            "rest_s": [round(t0 - 0.001, 6), round(t0 + REST_S + 0.0005, 6)],
            "incisor_mm": list(IP_LAB_MM),
        }

    def csv(self, xyz_mm: np.ndarray | None = None) -> pd.DataFrame:
        """The CSV of docs/formats.md for the same data (``xyz_mm`` as a reader should see it)."""
        xyz = self.xyz_mm if xyz_mm is None else xyz_mm
        cols = {"time_s": self.time_s}
        for m, name in enumerate(self.names):
            for a, axis in enumerate("xyz"):
                cols[f"{name}_{axis}"] = xyz[:, m, a]
        return pd.DataFrame(cols)


def _rot(axis: int, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.zeros((angle.size, 3, 3))
    R[:, axis, axis] = 1.0
    R[:, i, i], R[:, i, j], R[:, j, i], R[:, j, j] = c, -s, s, c
    return R


def jaw_recording(
    rate_hz: float, n_frames: int, *, start_s: float = 0.0, gaps: dict | None = None
) -> Recording:
    """Head turning and the jaw opening (20 deg about a condylar axis) from ``start_s``.

    gaps : marker name -> list of (first frame, number of frames) in which it is unseen
    """
    tau = np.arange(n_frames) / rate_hz
    head_R = _rot(2, np.deg2rad(2.0) * np.sin(2 * np.pi * 0.3 * tau))
    head_t = 3.0 * np.sin(2 * np.pi * 0.2 * tau)[:, None] * np.array([1.0, 0.5, 0.2])
    env = np.clip((tau - 0.5) / 0.3, 0.0, 1.0)
    opening = np.deg2rad(20.0) * env * (0.5 - 0.5 * np.cos(2 * np.pi * 1.0 * (tau - 0.5)))
    jaw_R = _rot(1, opening)
    names = list(SKULL) + list(MANDIBLE)
    xyz = np.empty((n_frames, len(names), 3))
    for m, name in enumerate(names):
        if name in SKULL:
            p_s = np.broadcast_to(np.asarray(SKULL[name]), (n_frames, 3))
        else:
            p_s = np.einsum("tij,j->ti", jaw_R, np.asarray(MANDIBLE[name]) - CONDYLE_MM)
            p_s = p_s + CONDYLE_MM
        wobble = 0.05 * np.sin(2 * np.pi * (17.0 + 3 * m + np.arange(3)) * tau[:, None] + m)
        xyz[:, m] = np.einsum("tij,tj->ti", head_R, p_s) + IP_LAB_MM + head_t + wobble
    for name, runs in (gaps or {}).items():
        for first, n in runs:
            xyz[first : first + n, names.index(name)] = np.nan
    return Recording(names, xyz, start_s + np.arange(n_frames) / rate_hz, rate_hz)


def _cell(value: float, fmt: str) -> str:
    return "" if np.isnan(value) else fmt % value


# ---------------------------------------------------------------- TRC variants


def opensim_trc() -> tuple[str, Recording]:
    """As OpenSim's example TRCs: 60 Hz, Time to 3 decimals (steps 0.016/0.017 s), header
    values separated by double tabs, a blank line 6, empty cells where a marker is unseen."""
    rec = jaw_recording(60.0, 120, gaps={"CH4": [(40, 3)], "FH3": [(70, 12)]})
    T, M = rec.xyz_mm.shape[:2]
    lines = [
        "PathFileType\t4\t(X/Y/Z)\topensim_60hz.trc",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames",
        "\t\t".join(["60.00", "60.00", str(T), str(M), "mm", "60.00", "1", str(T)]),
        "Frame#\tTime\t" + "\t\t\t".join(rec.names) + "\t\t",
        "\t\t" + "\t".join(f"{a}{m + 1}" for m in range(M) for a in "XYZ"),
        "",
    ]
    for k in range(T):
        cells = [_cell(v, "%.5f") for v in rec.xyz_mm[k].ravel()]
        lines.append(f"{k + 1}\t{rec.time_s[k]:.3f}\t" + "\t".join(cells))
    return "\n".join(lines) + "\n", rec


def vicon_trc() -> tuple[str, Recording]:
    """As a Vicon export: Subject:Marker names, CRLF and trailing tabs, a trial cropped to
    start at frame 251 (t = 2.5 s), rows that stop early when the last markers are unseen."""
    gaps = {"CH4": [(60, 6), (100, 4)], "CH3": [(100, 4)]}  # rows 100-103 end after CH2
    rec = jaw_recording(100.0, 150, start_s=2.5, gaps=gaps)
    T, M = rec.xyz_mm.shape[:2]
    names = [f"Jaw:{n}" for n in rec.names]
    lines = [
        "PathFileType\t4\t(X/Y/Z)\tC:\\Vicon\\Jaw\\Session 1\\Trial03.trc\t",
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\t"
        "OrigDataStartFrame\tOrigNumFrames\t",
        f"100\t100\t{T}\t{M}\tmm\t100\t251\t{T}\t",
        "Frame#\tTime\t" + "".join(f"{n}\t\t\t" for n in names),
        "\t\t" + "".join(f"X{m + 1}\tY{m + 1}\tZ{m + 1}\t" for m in range(M)),
        "",
    ]
    for k in range(T):
        cells = [_cell(v, "%.5f") for v in rec.xyz_mm[k].ravel()]
        while cells and cells[-1] == "":  # absent trailing markers are not written
            cells.pop()
        lines.append(f"{251 + k}\t{rec.time_s[k]:.5f}\t" + "".join(c + "\t" for c in cells))
    return "\r\n".join(lines) + "\r\n", rec


def qualisys_trc() -> tuple[str, Recording]:
    """As a Qualisys-style export: space-separated, metres, a pre-trigger start at
    t = -0.5 s, Time to 4 decimals at 120 Hz, no blank line 6, NaN where unseen."""
    rec = jaw_recording(120.0, 180, start_s=-0.5, gaps={"CH2": [(90, 5)]})
    T, M = rec.xyz_mm.shape[:2]
    lines = [
        "PathFileType 4 (X/Y/Z) qualisys_style.trc",
        "DataRate CameraRate NumFrames NumMarkers Units OrigDataRate OrigDataStartFrame "
        "OrigNumFrames",
        f"120 120 {T} {M} m 120 1 {T}",
        "Frame# Time " + " ".join(rec.names),
        " ".join(f"{a}{m + 1}" for m in range(M) for a in "XYZ"),
    ]
    for k in range(T):
        cells = ["NaN" if np.isnan(v) else "%.7f" % (v / 1000.0) for v in rec.xyz_mm[k].ravel()]
        lines.append(f"{k + 1} {rec.time_s[k]:.4f} " + " ".join(cells))
    return "\n".join(lines) + "\n", rec


VARIANTS = {
    "opensim_60hz.trc": opensim_trc,
    "vicon_style.trc": vicon_trc,
    "qualisys_style.trc": qualisys_trc,
}


def trc_numbers_mm(text: str, units: str, n_markers: int) -> np.ndarray:
    """(T, M, 3) the coordinates a TRC's text holds, in mm, read independently of the
    reader: each data row's cells after Frame# and Time; empty, absent or NaN as NaN."""
    width = 3 * n_markers
    rows = []
    for line in text.replace("\r\n", "\n").split("\n")[5:]:
        if not line.strip():
            continue
        cells = (line.split("\t") if "\t" in line else line.split())[2 : 2 + width]
        cells += [""] * (width - len(cells))
        rows.append([float(c) if c.strip() else np.nan for c in cells])
    scale = 1000.0 if units == "m" else 1.0
    return np.array(rows).reshape(len(rows), n_markers, 3) * scale


if __name__ == "__main__":  # rewrite the committed fixtures
    for name, make in VARIANTS.items():
        text, _ = make()
        (DATA / name).write_bytes(text.encode())
        print(f"wrote {DATA / name}")
