"""A calibration session on disk, from ``masticate_cli.synth``: pivot, holds, chewing.

The head, jaw and pointer are simulated with known truth (the landmark positions
in {S}, the IP pose per frame); this writes the files a lab would have after a
session: the marker set, the protocol, the pivot trial, one hold per landmark
and a chewing trial.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from masticate_cli.synth import landmark_hold, markerset_toml, pivot_trial, synth_track

POINTER = ["P1", "P2", "P3"]


def write_session(folder: Path, geometry, *, seed: int = 3, holds: dict | None = None) -> dict:
    """Write a session into ``folder``; return its truth.

    ``holds`` overrides per landmark the keyword arguments of ``landmark_hold``
    (e.g. ``{"condyle_r": {"still": False}}``).

    Returns
    -------
    dict -- ``protocol`` (path), ``markers`` (the marker set path), ``chewing`` (the
    track), ``truth`` (the chewing trial's pose table), ``landmarks_mm`` (name ->
    (3,) position in {S} at rest), ``incisor_lab_mm`` (the IP in the chewing trial's lab)
    """
    folder.mkdir(parents=True, exist_ok=True)
    markers, truth, mset = synth_track("chewing", geometry, seed=seed)
    incisor_lab = np.asarray(mset["incisor_mm"])
    mset["incisor_mm"] = [0.0, 0.0, 0.0]  # unknown: the pointer finds it
    markers.to_csv(folder / "chewing.csv", index=False)
    (folder / "set.toml").write_text(markerset_toml(mset))
    pivot_trial(seed=seed + 1)[0].to_csv(folder / "pivot.csv", index=False)
    landmarks = {
        "incisor": np.zeros(3),
        "condyle_l": geometry.condyles[0] * 1000.0,
        "condyle_r": geometry.condyles[1] * 1000.0,
    }
    lines = ['markers = "set.toml"', "[pointer]", f"markers = {POINTER!r}".replace("'", '"')]
    lines.append('pivot = "pivot.csv"')
    for k, (name, q) in enumerate(landmarks.items()):
        extra = (holds or {}).get(name, {})
        hold = landmark_hold(q, "mandible", seed=seed + 10 + k, **extra)
        hold.to_csv(folder / f"{name}.csv", index=False)
        lines += ["[[landmark]]", f'name = "{name}"', 'body = "mandible"', f'trial = "{name}.csv"']
    protocol = folder / "protocol.toml"
    protocol.write_text("\n".join(lines) + "\n")
    return {
        "protocol": protocol,
        "markers": folder / "set.toml",
        "chewing": folder / "chewing.csv",
        "truth": truth,
        "landmarks_mm": landmarks,
        "incisor_lab_mm": incisor_lab,
    }
