"""Pivot calibration: the tip recovered to its noise; planar and small swings refused."""

import numpy as np
import pytest

from masticate_cli.errors import BadDataError
from masticate_cli.motion.pivot import MAX_CONDITION, MAX_RMS_MM, MIN_SWING_DEG, pivot_calibrate
from masticate_cli.synth import POINTER_MARKERS, pivot_trial

NAMES = list(POINTER_MARKERS)


def _points(df):
    cols = [f"{n}_{a}" for n in NAMES for a in "xyz"]
    return df[cols].to_numpy().reshape(len(df), len(NAMES), 3) / 1000.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pivot_recovers_the_divot_and_tip_within_a_few_sigma_over_root_n(seed):
    df, truth = pivot_trial(seed=seed, noise_mm=0.2)
    fit = pivot_calibrate(_points(df), NAMES, source="pivot")
    # sigma: the per-frame scatter of the tip that the 0.2 mm marker noise causes
    # (levered from markers 30-40 mm apart to a tip 100-140 mm away); N frames.
    bound = 5 * fit.rms / np.sqrt(fit.frames) * 1000.0
    divot_err = np.linalg.norm(fit.divot * 1000.0 - truth["divot_mm"])
    # The tip in the pointer frame, checked by its distance from each marker.
    dist = np.linalg.norm(fit.shape - fit.tip, axis=1) * 1000.0
    dist_err = np.abs(dist - np.array([truth["tip_distance_mm"][n] for n in NAMES])).max()
    assert divot_err < bound and dist_err < bound, (divot_err, dist_err, bound)
    assert fit.frames == len(df) and fit.condition < MAX_CONDITION


def test_pivot_without_noise_is_exact():
    df, truth = pivot_trial(seed=0, noise_mm=0.0)
    fit = pivot_calibrate(_points(df), NAMES, source="pivot")
    assert np.abs(fit.divot * 1000.0 - truth["divot_mm"]).max() < 1e-6
    assert fit.rms * 1000.0 < 1e-6


def test_a_planar_swing_is_refused_naming_the_angle():
    df, _ = pivot_trial(seed=0, swing_deg=(25.0, 0.0), twist_deg=0.0, noise_mm=0.0)
    with pytest.raises(BadDataError, match=rf"and 0.0 deg RMS .*must reach {MIN_SWING_DEG:g} deg"):
        pivot_calibrate(_points(df), NAMES, source="pivot")


def test_a_swing_of_a_few_degrees_is_refused():
    df, _ = pivot_trial(seed=0, swing_deg=(2.0, 2.0), twist_deg=2.0)
    with pytest.raises(BadDataError, match=r"pivot swing turns .* deg RMS"):
        pivot_calibrate(_points(df), NAMES, source="pivot")


def test_a_pointer_never_seen_whole_is_refused():
    df, _ = pivot_trial(seed=0)
    pts = _points(df)
    pts[::2, 0] = np.nan
    pts[1::2, 1] = np.nan
    with pytest.raises(BadDataError, match=r"pointer markers P1, P2, P3 are never all seen"):
        pivot_calibrate(pts, NAMES, source="pivot")


def test_an_ill_conditioned_pivot_is_refused_naming_the_number(monkeypatch):
    from masticate_cli.motion import pivot

    df, _ = pivot_trial(seed=0)
    # The trial's own condition number is about 8; a bound of 5 must refuse it.
    monkeypatch.setattr(pivot, "MAX_CONDITION", 5.0)
    with pytest.raises(
        BadDataError, match=r"ill-conditioned \(condition number 8\.\d+, more than 5\)"
    ):
        pivot_calibrate(_points(df), NAMES, source="pivot")


def test_a_tip_that_slides_is_refused_naming_the_rms():
    # The whole pointer drifts 20 mm back and forth in the lab while it swings: no
    # fixed divot, so the fit's tip strays far more than any camera noise explains.
    df, _ = pivot_trial(seed=0, noise_mm=0.0)
    pts = _points(df)
    drift = 0.02 * np.sin(np.linspace(0, 6 * np.pi, len(pts)))
    pts[:, :, 0] += drift[:, None]
    message = rf"mm RMS from the divot \(more than {MAX_RMS_MM:g} mm\)"
    with pytest.raises(BadDataError, match=message):
        pivot_calibrate(pts, NAMES, source="pivot")
