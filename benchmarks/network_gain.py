"""What a better first guess buys: FK iterations against network size and samples.

Not part of `make test` (it trains several networks; about 10 minutes on 2 cores).
Run: `python benchmarks/network_gain.py`. Prints a table, writes network_gain.json.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from masticate_cli.fk import solve_fk
from masticate_cli.geometry import load_geometry
from masticate_cli.kinematics import leg_lengths
from masticate_cli.network import load_model, pose_errors, train
from masticate_cli.pipeline import data_path
from masticate_cli.tables import read_pose_table
from masticate_cli.workspace import sample_poses

VARIANTS = [
    ("lm", (15, 20), 500),  # the paper's, and the bundled model
    ("lbfgs", (15, 20), 500),
    ("lm", (15, 20), 1000),
    ("lbfgs", (15, 20), 2000),
    ("lbfgs", (30, 30), 2000),
]


def main():
    g = load_geometry()
    sets = {
        k: read_pose_table(data_path(f"sample_tracks/{k}_truth.csv")).pose
        for k in ("chewing", "opening")
    }
    sets["workspace"] = sample_poses(g, 2000, np.random.default_rng(2024))
    lengths = {k: leg_lengths(X, g.skull, g.mandible) for k, X in sets.items()}
    rows = []

    def measure(name, predict, fit_s):
        row = {"variant": name, "fit_time_s": fit_s}
        for k, L in lengths.items():
            guess = predict(L)
            row[f"{k}_guess_median_mm"] = pose_errors(guess, sets[k])["position_mm"]["median"]
            for tol in (1e-10, 1e-15):
                r = solve_fk(L, g.skull, g.mandible, guess, order=3, tol=tol)
                row[f"{k}_TOH_N_{tol:g}"] = float(r.iterations.mean())
                row[f"{k}_not_converged_{tol:g}"] = int((r.status != "converged").sum())
        rows.append(row)
        print(json.dumps(row))

    measure("rest pose (no network)", lambda L: np.broadcast_to(g.rest_pose, L.shape), 0.0)
    bundled = load_model(geometry=g)
    measure("bundled lm 15,20 x500", bundled.predict, bundled.meta["training"]["fit_time_s"])
    for alg, hidden, n in VARIANTS[1:]:
        t0 = time.perf_counter()
        net = train(g, samples=n, hidden=hidden, algorithm=alg, seed=0)
        measure(f"{alg} {','.join(map(str, hidden))} x{n}", net.predict, time.perf_counter() - t0)
    Path(__file__).with_name("network_gain.json").write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
