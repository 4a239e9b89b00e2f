"""What a better first guess buys: TOH iterations against the network, on both bundled tracks.

Measures the first guesses of the bundled networks (the default, `make model`;
the paper's, `make model-paper`) and of the rest pose, and with ``--explore``
also trains the variants tried when choosing the default (the VARIANTS below,
seed 0, fit time measured here). For each: held-out accuracy, median guess
error, and mean TOH iterations (order 3, stop rule Eq. 16) with the
not-converged count at 1e-3 / 1e-6 / 1e-10 / 1e-15 on the chewing and opening
tracks (IK lengths of their truth poses) and on 2000 fresh workspace poses.

Not part of `make test` (with --explore it trains networks for 10-20 minutes
on 2 cores). Run: `python benchmarks/network_gain.py [--explore]`.
Prints one JSON line per guess, writes network_gain.json.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from masticate_cli.formats.tables import read_pose_table
from masticate_cli.kinematics.fk import solve_fk
from masticate_cli.kinematics.geometry import load_geometry
from masticate_cli.kinematics.legs import leg_lengths
from masticate_cli.kinematics.network import (
    default_model_path,
    load_model,
    paper_model_path,
    pose_errors,
    train,
)
from masticate_cli.kinematics.workspace import sample_poses
from masticate_cli.provenance import machine_info
from masticate_cli.resources import data_path

TOLERANCES = (1e-3, 1e-6, 1e-10, 1e-15)
# (algorithm, hidden, samples, max_nfev); None: the trainer's own cap.
VARIANTS = [
    ("lbfgs", (30, 30), 5000, None),  # the lead in issue 12
    ("lm-normal", (15, 20), 500, 100),
    ("lm-normal", (20, 20), 2000, 150),
    ("lm-normal", (30, 30), 2000, 150),
    ("lm-normal", (30, 30), 4000, 150),
]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--explore", action="store_true", help="also train the VARIANTS")
    args = parser.parse_args()
    g = load_geometry()
    sets = {
        k: read_pose_table(data_path(f"sample_tracks/{k}_truth.csv")).pose
        for k in ("chewing", "opening")
    }
    sets["workspace"] = sample_poses(g, 2000, np.random.default_rng(2024))
    lengths = {k: leg_lengths(X, g.skull, g.mandible) for k, X in sets.items()}
    rows = []

    def measure(name, predict, fit_s, net=None):
        row = {"variant": name, "fit_time_s": round(fit_s, 1)}
        if net is not None:
            row["held_out"] = net.meta["held_out"]
            row["hidden"] = list(net.hidden)
        for k, L in lengths.items():
            guess = predict(L)
            row[f"{k}_guess_median_mm"] = pose_errors(guess, sets[k])["position_mm"]["median"]
            row[f"{k}_TOH_N"], row[f"{k}_not_converged"] = [], []
            for tol in TOLERANCES:
                r = solve_fk(L, g.skull, g.mandible, guess, order=3, tol=tol)
                row[f"{k}_TOH_N"].append(round(float(r.iterations.mean()), 4))
                row[f"{k}_not_converged"].append(int((r.status != "converged").sum()))
        rows.append(row)
        print(json.dumps(row), flush=True)

    measure("rest pose (no network)", lambda L: np.broadcast_to(g.rest_pose, L.shape), 0.0)
    for label, path in (
        ("bundled default", default_model_path()),
        ("bundled paper", paper_model_path()),
    ):
        net = load_model(path, geometry=g)
        tr = net.meta["training"]
        name = f"{label}: {net.meta['algorithm']} {','.join(map(str, net.hidden))} x{tr['samples']}"
        measure(name, net.predict, tr["fit_time_s"], net)
    if args.explore:
        for alg, hidden, n, cap in VARIANTS:
            kw = {} if cap is None else {"max_nfev": cap}
            t0 = time.perf_counter()
            net = train(g, samples=n, hidden=hidden, algorithm=alg, seed=0, **kw)
            cap_note = f" ({cap} it)" if cap else ""
            name = f"{alg} {','.join(map(str, hidden))} x{n}{cap_note}"
            measure(name, net.predict, time.perf_counter() - t0, net)
    out = {
        "tolerances": list(TOLERANCES),
        "load_average_at_end": list(os.getloadavg()),
        "machine": machine_info(),
        "rows": rows,
    }
    Path(__file__).with_name("network_gain.json").write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
