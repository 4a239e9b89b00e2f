"""A calibration session on disk (``mastic synth calibration``), and its truth.

The head, jaw and pointer are simulated with known truth (``synth.calibration_session``):
the landmark positions in {S}, the IP pose per frame of the chewing trial.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from masticate_cli.stages.synth import run as synth
from masticate_cli.synth import INCISOR_LAB_MM


def write_session(folder: Path, geometry, *, seed: int = 3) -> dict:
    """Write a session into ``folder``; return its paths and truth.

    Returns
    -------
    dict -- ``protocol``, ``markers`` (the marker set), ``chewing`` (paths), ``truth``
    (the chewing trial's pose table), ``landmarks_mm`` (name -> (3,) position in {S}
    at rest), ``incisor_lab_mm`` (the IP in the chewing trial's lab)
    """
    synth("calibration", folder, seed=seed)
    return {
        "protocol": folder / "protocol.toml",
        "markers": folder / "set.toml",
        "chewing": folder / "chewing.csv",
        "truth": pd.read_csv(folder / "chewing_truth.csv"),
        "landmarks_mm": {
            "incisor": np.zeros(3),
            "condyle_l": geometry.condyles[0] * 1000.0,
            "condyle_r": geometry.condyles[1] * 1000.0,
        },
        "incisor_lab_mm": np.asarray(INCISOR_LAB_MM),
    }
