"""Motion: marker sets, filtering, gap filling, rigid fits, landmarks and calibration, the pose."""
