"""mastic from Python, as in a notebook: only the public API of ``masticate_cli``.

Run: python examples/notebook.py [TRACK [MARKERSET]]  (default: the bundled chewing
recording and its marker set). Everything inside is SI: metres, seconds, radians.
"""

import sys
from pathlib import Path

import numpy as np

import masticate_cli as mc

here = Path(__file__).resolve().parents[1] / "sample_tracks"
track_path = Path(sys.argv[1]) if len(sys.argv) > 1 else here / "chewing.csv"
markerset = Path(sys.argv[2]) if len(sys.argv) > 2 else here / "markers.toml"

# Markers -> incisor-point poses (7 Hz zero-lag low-pass, rigid fits).
geometry = mc.load_geometry()
track = mc.read_markers(track_path)
poses = mc.markers_to_poses(track, markerset, cutoff_hz=7.0)
print(
    f"{track_path.name}: {len(poses.time_s)} frames at {track.rate_hz:g} Hz, "
    f"{int((~poses.mask).sum())} invalid"
)

# Poses -> the six muscle lengths, with lengthening speed and acceleration.
ik = mc.inverse_kinematics(poses, geometry, rates=True)
ok = poses.mask
range_mm = np.ptp(ik.lengths[ok], axis=0) * 1000
print(
    "length range (mm): "
    + ", ".join(f"{m} {r:.2f}" for m, r in zip(geometry.muscles, range_mm, strict=True))
)

# Lengths -> poses again: the network's guess, then order 3 (Darvishi-Barati).
fk = mc.forward_kinematics(ik, geometry, order=3, tol=1e-10)
err_mm = np.abs(fk.pose[ok, :3] - poses.pose[ok, :3]).max() * 1000
print(
    f"FK: {int(fk.converged.sum())} of {int(ok.sum())} valid frames converged, "
    f"mean {fk.iterations[ok].mean():.2f} iterations, max position error {err_mm:.2e} mm"
)

# The robot controller's loop: one frame at a time, warm-started.
solver = mc.FKSolver(geometry, order=3, tol=1e-10)
steps = [solver.step(L) for L in ik.lengths[ok][:250]]
print(
    f"FKSolver.step: {sum(s.status == 'converged' for s in steps)} of {len(steps)} "
    f"converged, mean {np.mean([s.iterations for s in steps]):.2f} iterations"
)

# What the paper concludes: the lengths as a harmonic series of one chewing frequency.
chewing = poses.time_s >= 1.0  # after the rest window
fit = mc.fit_harmonics(poses.time_s[chewing & ok], ik.lengths[chewing & ok])
print(f"harmonics: f0 {fit.f0_hz:.3f} Hz, R^2 {fit.r2.min():.3f} to {fit.r2.max():.3f}")

# Contract tables (mm, deg) for pandas, files or plots.
table = fk.to_frame()
print(f"FK table: {len(table)} rows, columns {', '.join(table.columns[:7])}, ...")
