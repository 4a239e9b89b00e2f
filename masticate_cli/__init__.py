"""mastic: jaw-motion kinematics for a 6-UPS mastication robot.

The pipeline: markers -> incisor-point pose (``motion.ingest``) -> muscle
lengths (``kinematics.ik``) -> pose again (``kinematics.fk``, from the
network's guess, ``kinematics.network``) -> the paper's tables (``analysis.bench``).
Everything inside is SI (m, s, rad); files speak mm, s and degrees (``columns``).

The layout, in layers from the bottom (a module imports only its own layer and
those below; ``tests/core/test_layers.py`` checks it):

- base: ``columns``, ``errors``, ``resources``, ``text``, ``track``, ``outputs``,
  ``provenance``, ``progress``, ``options``;
- ``kinematics/``: rotations, geometry, legs (IK and the Jacobians), IK, the
  compiled FK kernels, FK, the solver, the network, the workspace;
- ``formats/``: one module per file format (C3D, TRC, CSV tracks, tables, CSVW
  sidecars, OpenSim files and models); ``motion/``: marker sets and their templates, filtering and
  gap filling, rigid fits, ingest, landmarks and pivot calibration;
- ``analysis/`` (ROM, cycles, helical axes, precision, harmonics, plausibility,
  convergence, the bench), ``robot/`` (setpoints), ``synth``, ``plot``;
- ``stages/`` (one function per command), ``batch``;
- ``cli/`` (the commands, by help panel), ``api`` (the notebook functions below).
"""

__version__ = "0.1.0"

# The notebook API (docs/formats.md), loaded on first use: importing the package
# imports neither numba nor the compiled kernels, nor pandas.
_LAZY = {
    "FKSolver": "kinematics.solver",
    "StepResult": "kinematics.solver",
    "load_geometry": "api",
    "read_markers": "api",
    "markers_to_poses": "api",
    "inverse_kinematics": "api",
    "forward_kinematics": "api",
    "load_model": "api",
    "train_network": "api",
    "fit_harmonics": "api",
    "calibrate_pointer": "api",
    "calibrate_landmarks": "api",
    "read_landmarks": "api",
    "landmark_paths": "api",
    "range_of_motion": "api",
    "detect_cycles": "api",
    "helical_axes": "api",
    "noise_floor": "api",
}
_SUBMODULES = ("stages",)  # the command stages as Python functions, on first use
__all__ = ["__version__", *_LAZY, *_SUBMODULES]


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    if name in _SUBMODULES:
        from importlib import import_module

        return import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
