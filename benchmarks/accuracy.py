"""Accuracy against known truth on the bundled recordings: the numbers docs/validation.md quotes.

- ingest: the pose from the bundled marker tracks (head moving, 0.2 mm marker
  noise, jitter, dropouts; see sample_tracks/README.md) against their truth
  tables: RMS of the 3D IP position error, mm, and of each angle, deg;
- the bundled networks: their held-out accuracy as recorded in the model files
  by `make model` / `make model-paper` (median, 95th percentile, max);
- harmonics: the chewing frequency and the R^2 of each muscle on the bundled
  chewing track from t = 1 s (after its rest window), true f0 1.25 Hz.

The tests bound these (tests/core/test_ingest.py, test_network.py,
test_harmonics.py); this script prints the values themselves. Seconds; not part
of `make test`. Run: `python benchmarks/accuracy.py`; writes accuracy.json.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

import masticate_cli as mc
from masticate_cli.columns import POSE_COLUMNS
from masticate_cli.kinematics.geometry import load_geometry
from masticate_cli.kinematics.network import load_model
from masticate_cli.motion.ingest import track_to_poses
from masticate_cli.provenance import machine_info
from masticate_cli.resources import data_path, default_model_path, paper_model_path

OUT = Path(__file__).with_name("accuracy.json")


def ingest_errors(kind: str) -> dict:
    result = track_to_poses(
        data_path(f"sample_tracks/{kind}.csv"), markers=data_path("sample_tracks/markers.toml")
    )
    truth = pd.read_csv(data_path(f"sample_tracks/{kind}_truth.csv"))
    ok = result.table["valid"].to_numpy(bool)
    e = result.table[list(POSE_COLUMNS)].to_numpy()[ok] - truth[list(POSE_COLUMNS)].to_numpy()[ok]
    rms = np.sqrt((e**2).mean(0))
    return {
        "frames": len(ok),
        "valid": int(ok.sum()),
        "position_rms_mm": float(np.sqrt((e[:, :3] ** 2).sum(1).mean())),
        "gamma_beta_alpha_rms_deg": [round(float(v), 4) for v in rms[3:]],
    }


def harmonics_chewing() -> dict:
    # The lengths of the ingested marker track (noise, dropouts), as `mastic run` has them.
    track = mc.read_markers(data_path("sample_tracks/chewing.csv"))
    poses = mc.markers_to_poses(track, data_path("sample_tracks/markers.toml"))
    lengths = mc.inverse_kinematics(poses, rates=False).lengths
    keep = poses.time_s >= 1.0
    fit = mc.fit_harmonics(poses.time_s[keep], lengths[keep])
    return {"f0_hz": float(fit.f0_hz), "r2": [round(float(r), 5) for r in fit.r2]}


def main() -> None:
    jaw = load_geometry()
    out = {"machine": machine_info()}
    out["ingest"] = {kind: ingest_errors(kind) for kind in ("chewing", "opening")}
    out["held_out"] = {
        p.name: load_model(p, geometry=jaw).meta["held_out"]
        for p in (default_model_path(), paper_model_path())
    }
    out["harmonics_chewing_from_1s"] = harmonics_chewing()
    for key in ("ingest", "held_out", "harmonics_chewing_from_1s"):
        print(json.dumps({key: out[key]}))
    OUT.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
