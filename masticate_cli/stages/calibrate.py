"""``mastic calibrate``: pivot-calibrate the pointer, digitise the landmarks -> LANDMARKS.toml."""

from __future__ import annotations

from pathlib import Path

from ..columns import MM_PER_M
from ..motion.landmarks import calibrate, read_protocol, write_landmarks
from ..options import check_fps
from ..outputs import check_outputs
from .report import Report


def run(protocol_path: str | Path, output_path: str | Path, *, fps: float | None = None) -> Report:
    """Calibrate from a protocol (TOML) and write LANDMARKS.toml.

    Parameters
    ----------
    protocol_path : path
        The protocol: marker set, pointer and pivot trial, one hold per landmark.
    output_path : path
        LANDMARKS.toml to write (.toml).
    fps : float or None, Hz
        Frame rate of trials without times, or overriding theirs.

    Returns
    -------
    Report
        ``summary``: the pivot fit (``tip_mm``, ``rms_mm``, ``max_residual_mm``,
        ``condition``, ``swing_deg``, ``frames``) and per landmark its window (s),
        frames and noise (MAD, mm).
    """
    protocol_path = Path(protocol_path)
    check_fps(fps)
    check_outputs({"-o": output_path}, inputs=[protocol_path], formats={"-o": (".toml",)})
    proto = read_protocol(protocol_path)
    check_outputs(
        {"-o": output_path},
        inputs=[protocol_path, proto.pivot, proto.markerset.source]
        + [lm["trial"] for lm in proto.landmarks],
    )
    lms = calibrate(proto, fps=fps)
    path = write_landmarks(lms, output_path)
    p = lms.pivot
    summary = {
        "protocol": str(protocol_path),
        "pivot": {
            "trial": str(proto.pivot),
            "tip_mm": (p.tip * MM_PER_M).tolist(),
            "rms_mm": p.rms * MM_PER_M,
            "max_residual_mm": p.max_residual * MM_PER_M,
            "condition": p.condition,
            "swing_deg": p.swing_deg.tolist(),
            "frames": p.frames,
        },
        "landmarks": [
            {
                "name": lm.name,
                "body": lm.body,
                "window_s": list(lm.window_s),
                "frames": lm.frames,
                "noise_mm": (lm.noise * MM_PER_M).tolist(),
            }
            for lm in lms.landmarks
        ],
    }
    return Report([path], summary)
