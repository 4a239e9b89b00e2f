"""mastic: jaw-motion kinematics for a 6-UPS mastication robot.

Pipeline, one module per stage: ``ingest`` (markers -> pose), ``kinematics``
(pose -> muscle lengths, Jacobians), ``network`` (initial guess), ``fk``
(lengths -> pose), ``bench`` (the paper's tables, measured). Everything inside
is SI (m, s, rad); files speak mm, s and degrees (see ``columns``).
"""

__version__ = "0.1.0"

# Public names loaded on first use, so importing the package imports neither numba
# nor the compiled kernels.
_LAZY = {"FKSolver": "solver", "StepResult": "solver"}


def __getattr__(name: str):
    if name in _LAZY:
        from importlib import import_module

        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
